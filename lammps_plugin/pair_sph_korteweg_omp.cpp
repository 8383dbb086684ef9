/* ----------------------------------------------------------------------
   pair_style sph/korteweg/omp

   The passes of sph/korteweg (pair_sph_korteweg.cpp) on a static partition of
   the neighbor list over comm->nthreads OpenMP threads (set by 'package omp N'
   or '-sf omp -pk omp N').  Thread 0 accumulates into the style's own arrays,
   threads 1.. into private buffers that are summed in a fixed order afterwards,
   so a run is deterministic for a given thread count and agrees with the serial
   style to round-off.  Communication stays on the main thread.

   Forces of other /omp styles: with the OPENMP package, atom->f holds one slice
   of nlocal+nghost rows per thread and the last /omp style of a step sums them.
   This style sums its own contributions into slice 0, and also folds slices
   1.. into slice 0 (and zeroes them), so the forces of /omp styles computed
   before it under pair hybrid are kept whichever style is last.
------------------------------------------------------------------------- */

#include "pair_sph_korteweg_omp.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "force.h"
#include "memory.h"
#include "modify.h"
#include "neigh_list.h"
#include "update.h"

#include <cstring>

#if defined(_OPENMP)
#include <omp.h>
#endif

using namespace LAMMPS_NS;

static constexpr int NPER = 20;    // doubles per atom and thread: rho, grad, f, fc, ff, mu, vatom

/* ---------------------------------------------------------------------- */

PairSPHKortewegOMP::PairSPHKortewegOMP(LAMMPS *lmp) : PairSPHKorteweg(lmp)
{
  respa_enable = 0;
  nthr_alloc = 0;
  nall_alloc = 0;
  thr_buf = nullptr;
}

PairSPHKortewegOMP::~PairSPHKortewegOMP()
{
  if (copymode) return;
  memory->sfree(thr_buf);
}

/* ---------------------------------------------------------------------- */

void PairSPHKortewegOMP::init_style()
{
  if (!modify->get_fix_by_id("package_omp"))
    error->all(FLERR, "Pair style sph/korteweg/omp needs the OPENMP package settings: use "
                      "'-sf omp' on the command line or 'package omp N' in the input");
#if !defined(_OPENMP)
  if (comm->me == 0)
    error->warning(FLERR, "Pair style sph/korteweg/omp was compiled without OpenMP: one thread");
#endif
  PairSPHKorteweg::init_style();
}

/* ---------------------------------------------------------------------- */

void PairSPHKortewegOMP::grow_thread_buffers(int nthreads, int nall)
{
  if (nthreads - 1 > nthr_alloc || nall > nall_alloc) {
    nthr_alloc = nthreads - 1 > nthr_alloc ? nthreads - 1 : nthr_alloc;
    nall_alloc = nall > nall_alloc ? nall : nall_alloc;
    memory->sfree(thr_buf);
    thr_buf = (double *) memory->smalloc(sizeof(double) * NPER * nall_alloc * (nthr_alloc > 0 ? nthr_alloc : 1),
                                         "pair:thr_buf");
  }
}

/* ---------------------------------------------------------------------- */

void PairSPHKortewegOMP::compute(int eflag, int vflag)
{
  if (nimages > 1 && nactive != 0.0) {    // the multi-image mode runs on one thread
    PairSPHKorteweg::compute(eflag, vflag);
    return;
  }
  ev_init(eflag, vflag);
  grow_peratom();
  fill_masses();
  prepare_pairs();

  const int nthreads = comm->nthreads > 0 ? comm->nthreads : 1;
  const int nlocal = atom->nlocal;
  const int nall = nlocal + atom->nghost;
  const int newton = force->newton_pair;
  const int inum = list->inum;
  const int *ilist = list->ilist;
  const int split = split_flag;
  const int vatomf = vflag_atom;
  grow_thread_buffers(nthreads, nall);

  const bigint stride = NPER * nall_alloc;
  auto buffer = [&](int tid, Accum &acc) {
    // thread 0: the style's arrays; thread t > 0: its block of thr_buf
    memset(&acc, 0, sizeof(acc));
    if (tid == 0) {
      acc.rho = rho;
      acc.grad = (double(*)[3]) & grad[0][0];
      acc.f = (double(*)[3]) & atom->f[0][0];
      if (split) {
        acc.fc = (double(*)[3]) & fcons[0][0];
        acc.ff = (double(*)[3]) & ffric[0][0];
        acc.mu = mu;
      }
      acc.vatom = vatomf ? (double(*)[6]) & vatom[0][0] : nullptr;
    } else {
      double *b = thr_buf + (tid - 1) * stride;
      acc.rho = b;
      acc.grad = (double(*)[3])(b + nall_alloc);
      acc.f = (double(*)[3])(b + 4 * nall_alloc);
      acc.fc = (double(*)[3])(b + 7 * nall_alloc);
      acc.ff = (double(*)[3])(b + 10 * nall_alloc);
      acc.mu = b + 13 * nall_alloc;
      acc.vatom = vatomf ? (double(*)[6])(b + 14 * nall_alloc) : nullptr;
    }
  };
  auto range = [&](int tid, int &from, int &to) {
    const int chunk = (inum + nthreads - 1) / nthreads;
    from = tid * chunk < inum ? tid * chunk : inum;
    to = from + chunk < inum ? from + chunk : inum;
  };

  // ---- pass 1: densities and gradients
#if defined(_OPENMP)
#pragma omp parallel num_threads(nthreads)
#endif
  {
#if defined(_OPENMP)
    const int tid = omp_get_thread_num();
#else
    const int tid = 0;
#endif
    Accum acc;
    buffer(tid, acc);
    if (tid == 0) {
      for (int ii = 0; ii < inum; ii++) {
        const int i = ilist[ii];
        rho[i] = 0.0;
        grad[i][0] = grad[i][1] = grad[i][2] = 0.0;
      }
      for (int i = nlocal; i < nall; i++) {
        rho[i] = 0.0;
        grad[i][0] = grad[i][1] = grad[i][2] = 0.0;
      }
    } else {
      memset(acc.rho, 0, sizeof(double) * nall);
      memset(&acc.grad[0][0], 0, sizeof(double) * 3 * nall);
    }
    // no barrier: each thread writes only what it zeroed itself (thread 0 the shared
    // arrays, the others their buffers) and its own range of pair_j, pair_w, pair_last
    int from, to;
    range(tid, from, to);
    density_range(from, to, acc);
#if defined(_OPENMP)
#pragma omp barrier
#pragma omp for schedule(static) nowait
#endif
    for (int i = 0; i < nall; i++) {
      for (int t = 1; t < nthreads; t++) {
        const double *b = thr_buf + (t - 1) * stride;
        rho[i] += b[i];
        grad[i][0] += b[nall_alloc + 3 * i];
        grad[i][1] += b[nall_alloc + 3 * i + 1];
        grad[i][2] += b[nall_alloc + 3 * i + 2];
      }
    }
  }

  if (newton) {
    comm_stage = COMM_DENS;
    comm->reverse_comm(this, 4);
  }
  if (stab > 0.0) number_density();
  check_densities();

  // ---- per-atom coefficients (each thread its own atoms; energies summed in order)
  double *ethr = new double[nthreads];
#if defined(_OPENMP)
#pragma omp parallel num_threads(nthreads)
#endif
  {
#if defined(_OPENMP)
    const int tid = omp_get_thread_num();
#else
    const int tid = 0;
#endif
    int from, to;
    range(tid, from, to);
    ethr[tid] = 0.0;
    coefficients_range(from, to, ethr[tid]);
  }
  double energy = 0.0;
  for (int t = 0; t < nthreads; t++) energy += ethr[t];
  delete[] ethr;
  if (eflag_global) eng_vdwl += energy;
  comm_stage = COMM_COEF;
  comm->forward_comm(this, ncoef());

  // ---- pass 2: forces
  zero_outputs(nall);
  double *virthr = new double[6 * nthreads];
  double **f = atom->f;
  const int fold = nthreads > 1;    // fold the thread slices of atom->f (OPENMP package)
#if defined(_OPENMP)
#pragma omp parallel num_threads(nthreads)
#endif
  {
#if defined(_OPENMP)
    const int tid = omp_get_thread_num();
#else
    const int tid = 0;
#endif
    Accum acc;
    buffer(tid, acc);
    if (tid > 0) {
      memset(&acc.f[0][0], 0, sizeof(double) * 3 * nall);
      if (split) {
        memset(&acc.fc[0][0], 0, sizeof(double) * 3 * nall);
        memset(&acc.ff[0][0], 0, sizeof(double) * 3 * nall);
        memset(acc.mu, 0, sizeof(double) * nall);
      }
      if (vatomf) memset(&acc.vatom[0][0], 0, sizeof(double) * 6 * nall);
    }
    int from, to;
    range(tid, from, to);
    dispatch_force(from, to, acc);
    for (int k = 0; k < 6; k++) virthr[6 * tid + k] = acc.virial[k];
#if defined(_OPENMP)
#pragma omp barrier
#pragma omp for schedule(static) nowait
#endif
    for (int i = 0; i < nall; i++) {
      for (int t = 1; t < nthreads; t++) {
        const double *b = thr_buf + (t - 1) * stride;
        const double *bf = b + 4 * nall_alloc + 3 * i;
        f[i][0] += bf[0];
        f[i][1] += bf[1];
        f[i][2] += bf[2];
        if (split) {
          const double *bc = b + 7 * nall_alloc + 3 * i;
          const double *bd = b + 10 * nall_alloc + 3 * i;
          fcons[i][0] += bc[0];
          fcons[i][1] += bc[1];
          fcons[i][2] += bc[2];
          ffric[i][0] += bd[0];
          ffric[i][1] += bd[1];
          ffric[i][2] += bd[2];
          mu[i] += b[13 * nall_alloc + i];
        }
        if (vatomf) {
          const double *bv = b + 14 * nall_alloc + 6 * i;
          for (int k = 0; k < 6; k++) vatom[i][k] += bv[k];
        }
        if (fold) {
          double *fs = f[t * nall + i];
          f[i][0] += fs[0];
          f[i][1] += fs[1];
          f[i][2] += fs[2];
          fs[0] = fs[1] = fs[2] = 0.0;
        }
      }
    }
  }
  if (vflag_global)
    for (int t = 0; t < nthreads; t++)
      for (int k = 0; k < 6; k++) virial[k] += virthr[6 * t + k];
  delete[] virthr;

  if (split && newton) {
    comm_stage = COMM_SPLIT;
    comm->reverse_comm(this, 7);
  }
  if (vflag_fdotr) virial_fdotr_compute();
}

/* ---------------------------------------------------------------------- */

double PairSPHKortewegOMP::memory_usage()
{
  return PairSPHKorteweg::memory_usage() + (double) NPER * nall_alloc * nthr_alloc * sizeof(double);
}
