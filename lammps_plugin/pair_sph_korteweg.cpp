/* ----------------------------------------------------------------------
   pair_style sph/korteweg

   Conservative part: exact force -dF_h/dr of the discrete Korteweg free energy
     F_h = sum_i m_i [ (f(rho_i) - P0)/rho_i + kappa |g_i|^2 / (2 rho_i) ],
     rho_i = sum_j m_j W(r_ij),  g_i = sum_j m_j grad W(r_i - r_j),
   with the truncated (or tapered) Gaussian W, r < rc, and P0 the optional
   background pressure ("pb", default 0); with 'stabilize eps' (default 0) plus
     (eps/2) sum_i D_i^2 / n_i,  D_i = m_i n_i - rho_i,  n_i = sum_j W(r_ij),
   a penalty on the grid-scale mass modes that F_h leaves (nearly) free: it vanishes
   for equal masses and is O(sigma^4) for smooth mass fields (see the doc).
   Dissipative part: SDPD-type pair friction
     F_i += -c_ij eta_ij [ v_ij + (d+2) e_ij (e_ij . v_ij) ],
     c_ij = m_i m_j (-W'(r)/r) / (rho_i rho_j),
   and pair noise that satisfies fluctuation-dissipation for it.
   Walls ('pair_coeff I I solid', 'pair_coeff I J wall eps_w'): the masses of solid
   atoms s count in the density and gradient of fluid atoms (rho_i, g_i above run over
   fluid and solid j), solid atoms carry no free energy of their own (a_s = h_s = 0),
   and each fluid-solid pair adds eps_w m_i m_s W(r_is), i.e. sum_i m_i eps_w psi_i
   with psi_i = sum_s m_s W(r_is); fluid-solid pairs have the friction and noise of
   fluid pairs (with the fluid's eta), solid-solid pairs no force at all.
   'pair_coeff I I solid mirror': the solid atoms stand for mirror images of fluid
   atoms (the driver gives them their partners' masses; the doc's "Mirror walls"): the
   same, except that the grid-scale penalty ('stabilize') counts them like fluid
   neighbors, so F_h is that of the fluid continued evenly across the wall.

   Two-pass many-body compute in the shape of pair eam:
     forward comm of masses -> pass 1 (rho, g) -> reverse comm (newton on)
     -> per-atom coefficients a_i, h_i -> forward comm -> pass 2 (forces).
   Every per-atom loop runs over the atoms of the neighbor list (under pair
   hybrid, types left out of this style are not in it and are never touched).
   One pass driver (compute_passes) runs the passes on N threads: the range
   kernels (density_range, coefficients_range, force_range) work on a range of
   the list into an accumulator (Accum); thread 0 accumulates into the style's
   arrays, threads 1.. into buffers summed in a fixed order.  This style runs it
   on one thread, sph/korteweg/omp on comm->nthreads.
   Documentation and derivations: lammps_plugin/doc/pair_sph_korteweg.md
------------------------------------------------------------------------- */

#include "pair_sph_korteweg.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "fix.h"
#include "force.h"
#include "memory.h"
#include "modify.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "update.h"

#include <array>
#include <cmath>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

#if defined(_OPENMP)
#include <omp.h>
#endif

using namespace LAMMPS_NS;
using namespace SPHK;

// internal fix property/atom instances that hold the named per-atom outputs
static const char *const RHO_FIX = "SPHK_RHO";
static const char *const SPLIT_FIX = "SPHK_SPLIT";
static const char *const IMAGE_FIX = "SPHK_IMAGES";

/* ---------------------------------------------------------------------- */

PairSPHKorteweg::PairSPHKorteweg(LAMMPS *lmp) : Pair(lmp)
{
  // no single(): the energy is not a sum of pair terms and the pair forces are not
  // central (see the doc, "Restrictions"); pair_write, compute pair/local and
  // compute group/group then stop with LAMMPS's own error
  single_enable = 0;
  restartinfo = 1;
  one_coeff = 0;    // pair_coeff I J for subsets of types (pair hybrid)
  manybody_flag = 1;
  writedata = 1;    // write_data / write_coeff write the type pairs (no values)
  respa_enable = 0;
  // the pair forces are not central, so sum_i r_i f_i (fdotr) is not the momentum flux:
  // the virial is tallied pair by pair (force_range, EVTALLY: tally_flux)
  no_virial_fdotr_compute = 1;

  set_defaults();    // the pair_style settings; work arrays and state: initializers in the header

  comm_forward = 7;    // COMM_COEF with stabilize and walls
  comm_reverse = 7;
}

/* ---------------------------------------------------------------------- */

PairSPHKorteweg::~PairSPHKorteweg()
{
  if (copymode) return;
  memory->destroy(mass);
  memory->destroy(rho);
  memory->destroy(grad);
  memory->destroy(acoef);
  memory->destroy(hvec);
  memory->destroy(eta_at);
  memory->destroy(mudir);
  memory->destroy(numd);
  memory->destroy(bcoef);
  memory->destroy(psiw);
  memory->destroy(stabc);
  memory->destroy(pair_j);
  memory->destroy(pair_w);
  memory->destroy(pair_first);
  memory->destroy(pair_last);
  memory->sfree(thr_buf);
  delete[] eimage;
  if (allocated) {
    memory->destroy(setflag);
    memory->destroy(cutsq);
    memory->destroy(solidflag);
    memory->destroy(epsw);
    memory->destroy(wallset);
  }
  // the internal fixes go with the style that made them (modify outlives force)
  if (modify) {
    if (own_split_fix && modify->get_fix_by_id(SPLIT_FIX)) modify->delete_fix(SPLIT_FIX);
    if (own_image_fix && modify->get_fix_by_id(IMAGE_FIX)) modify->delete_fix(IMAGE_FIX);
    if (own_rho_fix && modify->get_fix_by_id(RHO_FIX)) modify->delete_fix(RHO_FIX);
  }
}

/* ----------------------------------------------------------------------
   named per-atom outputs: custom properties d_sphk_rho (always) and, with split,
   d2_sphk_fc, d2_sphk_ff, d_sphk_mu, held by internal fix property/atom instances
   (LAMMPS grows them with atom->nmax, sorts and migrates them); needs the box
------------------------------------------------------------------------- */

void PairSPHKorteweg::make_storage()
{
  if (!domain->box_exist) return;
  int flag, cols;
  if (atom->find_custom("sphk_rho", flag, cols) < 0) {
    modify->add_fix(std::string(RHO_FIX) + " all property/atom d_sphk_rho writedata no");
    own_rho_fix = 1;
  }
  if (split_flag && atom->find_custom("sphk_fc", flag, cols) < 0) {
    modify->add_fix(std::string(SPLIT_FIX) +
                    " all property/atom d2_sphk_fc 3 d2_sphk_ff 3 d_sphk_mu writedata no");
    own_split_fix = 1;
  }
  if (nimages > 1 && atom->find_custom("sphk_mimg", flag, cols) < 0) {
    const int K = nimages;
    modify->add_fix(fmt::format("{} all property/atom d2_sphk_mimg {} d2_sphk_vimg {} "
                                "d2_sphk_fcimg {} d2_sphk_ffimg {} d2_sphk_muimg {} writedata no",
                                IMAGE_FIX, K, 3 * K, 3 * K, 3 * K, K));
    own_image_fix = 1;
  }
}

/* ----------------------------------------------------------------------
   pair-owned work arrays at atom->nmax (local + ghost), and the current
   addresses of the named outputs (their fixes may have reallocated them)
------------------------------------------------------------------------- */

void PairSPHKorteweg::grow_peratom()
{
  if (atom->nmax > nmax) {
    nmax = atom->nmax;
    // atoms outside this style's list are never written: keep them defined (zero)
    auto vec = [&](double *&p, const char *name) {
      memory->destroy(p);
      memory->create(p, nmax, name);
      memset(p, 0, sizeof(double) * nmax);
    };
    auto vec3 = [&](double **&p, const char *name) {
      memory->destroy(p);
      memory->create(p, nmax, 3, name);
      memset(&p[0][0], 0, sizeof(double) * 3 * nmax);
    };
    vec(mass, "pair:mass");
    vec(rho, "pair:rho");
    vec3(grad, "pair:grad");
    vec(acoef, "pair:acoef");
    vec3(hvec, "pair:hvec");
    vec(eta_at, "pair:eta");
    vec(mudir, "pair:mudir");
    vec(numd, "pair:numd");
    vec(bcoef, "pair:bcoef");    // 13 doubles per atom in all (memory_usage)
    vec(psiw, "pair:psiw");      // walls with 'stabilize' (2 more)
    vec(stabc, "pair:stabc");
  }
  make_storage();
  int flag, cols;
  const int irho = atom->find_custom("sphk_rho", flag, cols);
  if (irho < 0) error->all(FLERR, "Pair sph/korteweg: per-atom property sphk_rho was deleted");
  rho_out = atom->dvector[irho];
  if (split_flag) {
    const int ifc = atom->find_custom("sphk_fc", flag, cols);
    const int iff = atom->find_custom("sphk_ff", flag, cols);
    const int imu = atom->find_custom("sphk_mu", flag, cols);
    if (ifc < 0 || iff < 0 || imu < 0)
      error->all(FLERR, "Pair sph/korteweg: per-atom properties of 'split yes' were deleted");
    fcons = atom->darray[ifc];
    ffric = atom->darray[iff];
    mu = atom->dvector[imu];
  }
  if (nimages > 1) {
    const char *names[5] = {"sphk_mimg", "sphk_vimg", "sphk_fcimg", "sphk_ffimg", "sphk_muimg"};
    const int want[5] = {nimages, 3 * nimages, 3 * nimages, 3 * nimages, nimages};
    double **arr[5];
    for (int q = 0; q < 5; q++) {
      const int idx = atom->find_custom(names[q], flag, cols);
      if (idx < 0 || flag != 1 || cols != want[q])
        error->all(FLERR, "Pair sph/korteweg: per-atom property {} of 'images {}' was deleted "
                          "or changed", names[q], nimages);
      arr[q] = atom->darray[idx];
    }
    mimg = arr[0];
    vimg = arr[1];
    fcimg = arr[2];
    ffimg = arr[3];
    muimg = arr[4];
  }
}

/* ----------------------------------------------------------------------
   m_i: per-atom rmass when the atom style has it, else the per-type mass
   (atom_style sph); ghosts get the current rmass from their owners on every
   call (masses may be changed at fixed positions, as in the path method)
------------------------------------------------------------------------- */

void PairSPHKorteweg::fill_masses()
{
  const int nlocal = atom->nlocal;
  if (atom->rmass) {
    const double *rmass = atom->rmass;
    for (int i = 0; i < nlocal; i++) mass[i] = rmass[i];
    comm_stage = COMM_MASS;
    comm->forward_comm(this, 1);
  } else {
    const double *tmass = atom->mass;
    const int *type = atom->type;
    const int nall = nlocal + atom->nghost;
    for (int i = 0; i < nall; i++) mass[i] = tmass[type[i]];
  }
}

/* ----------------------------------------------------------------------
   room for every listed pair; the ii-th atom's pairs start at the prefix sum
   of numneigh so that ranges of the list can be filled independently
------------------------------------------------------------------------- */

void PairSPHKorteweg::prepare_pairs()
{
  const int inum = list->inum;
  const int *ilist = list->ilist;
  const int *numneigh = list->numneigh;
  if (inum + 1 > maxfirst) {
    maxfirst = inum + 1;
    memory->destroy(pair_first);
    memory->destroy(pair_last);
    memory->create(pair_first, maxfirst, "pair:pair_first");
    memory->create(pair_last, maxfirst, "pair:pair_last");
  }
  bigint npairs = 0;
  for (int ii = 0; ii < inum; ii++) {
    pair_first[ii] = npairs;
    pair_last[ii] = npairs;
    npairs += numneigh[ilist[ii]];
  }
  pair_first[inum] = pair_last[inum] = npairs;
  if (npairs > maxpair) {
    maxpair = npairs;
    memory->destroy(pair_j);
    memory->destroy(pair_w);
    pair_j = (int *) memory->smalloc(sizeof(int) * maxpair, "pair:pair_j");
    pair_w = (double *) memory->smalloc(sizeof(double) * maxpair, "pair:pair_w");
  }
}

/* ----------------------------------------------------------------------
   one force call, for both styles: the set-up (covered type pairs, noise epoch,
   arrays), then the pass driver on pass_threads() threads (sph/korteweg: 1)
------------------------------------------------------------------------- */

void PairSPHKorteweg::compute(int eflag, int vflag)
{
  ev_init(eflag, vflag);
  check_type_pairs();
  noise_step();
  grow_peratom();
  if (nimages > 1 && nactive != 0.0) {
    compute_images();
  } else {    // one image: rmass (or per-type masses) and v
    fill_masses();
    prepare_pairs();
    compute_passes(pass_threads());
  }
}

/* ----------------------------------------------------------------------
   which listed pairs this style covers, once per run (init_one has been called
   for the covered type pairs by then)
------------------------------------------------------------------------- */

void PairSPHKorteweg::check_type_pairs()
{
  if (all_pairs >= 0) return;
  all_pairs = 1;
  const int nt = atom->ntypes;
  if ((int) pairuse.size() != (nt + 1) * (nt + 1)) {
    pairuse.assign((size_t) (nt + 1) * (nt + 1), 1);    // no init_one seen: cover all
    pairuse_n = nt + 1;
    return;
  }
  // a pair of two types that are both in the style but not covered (hybrid 'none')
  for (int i = 1; i <= nt; i++)
    for (int j = 1; j <= nt; j++)
      if (pairuse[i * pairuse_n + i] && pairuse[j * pairuse_n + j] &&
          !pairuse[i * pairuse_n + j])
        all_pairs = 0;
}

/* ----------------------------------------------------------------------
   the noise numbers are keyed by (seed, step, tags): a timestep that goes back
   (reset_timestep) would draw the numbers of steps already run again, so the key
   gets a new epoch instead (stock DPD styles draw from a stream that never repeats
   either); the same step evaluated again (setup of the next run) keeps its numbers
------------------------------------------------------------------------- */

void PairSPHKorteweg::noise_step()
{
  if (!(kT > 0.0) || !friction_flag || update->whichflag == 2 || nimages > 1) return;
  const bigint step = update->ntimestep;
  if (noise_last >= 0 && step < noise_last) {
    noise_epoch++;
    if (comm->me == 0 && !warned_epoch) {
      error->warning(FLERR,
                     "Pair sph/korteweg: the timestep went back from {} to {} "
                     "(reset_timestep): the pair noise continues with fresh numbers (epoch "
                     "{}) instead of repeating those of the steps already run",
                     noise_last, step, noise_epoch);
      warned_epoch = 1;
    }
  }
  noise_last = step;
}

// the seed of the noise key: the user's seed in epoch 0, a hash of (seed, epoch) after
// a backward timestep reset
uint64_t PairSPHKorteweg::noise_seed() const
{
  const uint64_t s = (uint64_t) seed;
  if (noise_epoch == 0) return s;
  return splitmix64(s ^ splitmix64(0x5bd1e9955bd1e995ULL + (uint64_t) noise_epoch));
}

/* ----------------------------------------------------------------------
   multi-image mode ('images K'): the first nactive images of the per-atom columns,
   one after the other, at the same positions: image k's masses m_i = mimg[i][k] and
   velocities v_i = vimg[i][3k..3k+2] (local atoms; ghosts by forward communication)
   give fcimg, ffimg, muimg (local atoms) and eimage[k] = F_h.  The pairs within the
   cutoff and their kernel values are found once (first image) and reused.  nactive = 0
   (the default) gives the ordinary call on rmass and v instead.  On return
   atom->f, rmass-independent outputs and the energy tally hold the last image.
   The images run on one thread (also under sph/korteweg/omp: the numbers of the
   serial style).
------------------------------------------------------------------------- */

void PairSPHKorteweg::compute_images()
{
  const int K = nimages;
  const int nact = (int) nactive;
  if (nact < 1 || nact > K || (double) nact != nactive)
    error->one(FLERR, "Pair sph/korteweg: nactive = {} must be an integer in [1, {}]", nactive, K);
  const int nlocal = atom->nlocal;
  const int nall = nlocal + atom->nghost;
  double **v = atom->v;
  double **f = atom->f;
  prepare_pairs();
  for (int k = 0; k < nact; k++) {
    if (k > 0) {
      // every image starts from a clean tally; the last image's stays
      eng_vdwl = 0.0;
      if (vflag_global)
        for (int q = 0; q < 6; q++) virial[q] = 0.0;
      if (nall > 0) {
        memset(&f[0][0], 0, sizeof(double) * 3 * nall);
        if (eflag_atom && eatom) memset(eatom, 0, sizeof(double) * nall);
        if (vflag_atom && vatom) memset(&vatom[0][0], 0, sizeof(double) * 6 * nall);
      }
    }
    for (int i = 0; i < nlocal; i++) {
      mass[i] = mimg[i][k];
      v[i][0] = vimg[i][3 * k];
      v[i][1] = vimg[i][3 * k + 1];
      v[i][2] = vimg[i][3 * k + 2];
    }
    comm_stage = COMM_MASS;
    comm->forward_comm(this, 1);
    if (friction_flag) {
      comm_stage = COMM_VEL;
      comm->forward_comm(this, 3);
    }
    reuse_pairs = k > 0;
    compute_passes(1);
    reuse_pairs = 0;
    eimage[k] = energy_last;    // this rank's part of F_h (one rank: all of it)
    for (int i = 0; i < nlocal; i++) {
      for (int a = 0; a < 3; a++) {
        fcimg[i][3 * k + a] = fcons[i][a];
        ffimg[i][3 * k + a] = ffric[i][a];
      }
      muimg[i][k] = mu[i];
    }
  }
}

/* ----------------------------------------------------------------------
   the pass driver: the two passes and their communication on nthreads threads
   (communication, the checks and the stabilize sum on the calling thread)
------------------------------------------------------------------------- */

void PairSPHKorteweg::compute_passes(int nthreads)
{
  const int nall = atom->nlocal + atom->nghost;
  const int newton = force->newton_pair;
  // per-atom energies of wall pairs are written to both atoms of a pair: one thread
  if (wall_flag && eflag_atom) nthreads = 1;
  grow_thread_buffers(nthreads, nall);
  std::vector<Accum> acc(nthreads);
  for (int t = 0; t < nthreads; t++) acc[t] = thread_accum(t);

  // pass 1 (ghost entries collect contributions with newton on)
  pass_density(nthreads, acc);
  if (newton) {
    comm_stage = COMM_DENS;
    comm->reverse_comm(this, 4);
  }
  if (stab > 0.0 && !reuse_pairs) number_density();
  if (stab > 0.0 && wall_flag) wall_psi();

  check_densities();
  const double energy = pass_coefficients(nthreads, acc);
  if (eflag_global) eng_vdwl += energy;
  energy_last = energy;
  comm_stage = COMM_COEF;
  comm->forward_comm(this, ncoef());

  // pass 2
  zero_outputs(nall);
  pass_forces(nthreads, acc);
  if (wall_flag) {
    // the fluid-solid pair energies eps_w m_i m_s W (pass 2), in thread order
    double ewall = 0.0;
    for (int t = 0; t < nthreads; t++) ewall += acc[t].ewall;
    if (eflag_global) eng_vdwl += ewall;
    energy_last += ewall;
  }
  if (vflag_global)
    for (int t = 0; t < nthreads; t++)
      for (int k = 0; k < 6; k++) virial[k] += acc[t].virial[k];

  if (split_flag && newton) {
    comm_stage = COMM_SPLIT;
    comm->reverse_comm(this, 7);
  }
}

/* ----------------------------------------------------------------------
   threads: body(tid) on nthreads OpenMP threads (on the calling thread alone when
   nthreads = 1), and the static partition of the list entries among them
------------------------------------------------------------------------- */

template <class Body> static void on_threads(int nthreads, Body body)
{
#if defined(_OPENMP)
#pragma omp parallel num_threads(nthreads) if (nthreads > 1)
  body(omp_get_thread_num());
#else
  body(0);
#endif
}

static void thread_range(int tid, int nthreads, int inum, int &from, int &to)
{
  const int chunk = (inum + nthreads - 1) / nthreads;
  from = tid * chunk < inum ? tid * chunk : inum;
  to = from + chunk < inum ? from + chunk : inum;
}

// the thread buffer of one thread: NPER doubles per atom, in blocks of nall_alloc rows
enum { BUF_RHO = 0, BUF_GRAD = 1, BUF_F = 4, BUF_FC = 7, BUF_FF = 10, BUF_MU = 13, BUF_VATOM = 14,
       NPER = 20 };

void PairSPHKorteweg::grow_thread_buffers(int nthreads, int nall)
{
  if (nthreads < 2) return;
  if (nthreads - 1 > nthr_alloc || nall > nall_alloc) {
    nthr_alloc = nthreads - 1 > nthr_alloc ? nthreads - 1 : nthr_alloc;
    nall_alloc = nall > nall_alloc ? nall : nall_alloc;
    memory->sfree(thr_buf);
    thr_buf = (double *) memory->smalloc(sizeof(double) * NPER * nall_alloc * nthr_alloc,
                                         "pair:thr_buf");
  }
}

// thread 0: the style's arrays; thread t > 0: its block of thr_buf
PairSPHKorteweg::Accum PairSPHKorteweg::thread_accum(int tid)
{
  Accum acc;
  memset(&acc, 0, sizeof(acc));
  const int vatomf = vflag_atom;
  if (tid == 0) {
    acc.rho = rho;
    acc.grad = (double(*)[3]) & grad[0][0];
    acc.f = (double(*)[3]) & atom->f[0][0];
    if (split_flag) {
      acc.fc = (double(*)[3]) & fcons[0][0];
      acc.ff = (double(*)[3]) & ffric[0][0];
      acc.mu = mu;
    }
    acc.vatom = vatomf ? (double(*)[6]) & vatom[0][0] : nullptr;
  } else {
    double *b = thr_buf + (tid - 1) * NPER * nall_alloc;
    acc.rho = b + BUF_RHO * nall_alloc;
    acc.grad = (double(*)[3])(b + BUF_GRAD * nall_alloc);
    acc.f = (double(*)[3])(b + BUF_F * nall_alloc);
    acc.fc = (double(*)[3])(b + BUF_FC * nall_alloc);
    acc.ff = (double(*)[3])(b + BUF_FF * nall_alloc);
    acc.mu = b + BUF_MU * nall_alloc;
    acc.vatom = vatomf ? (double(*)[6])(b + BUF_VATOM * nall_alloc) : nullptr;
  }
  return acc;
}

/* ----------------------------------------------------------------------
   pass 1 on every thread: zero, density_range on the thread's entries, then
   the buffers of threads 1.. added to the style's arrays in thread order
------------------------------------------------------------------------- */

void PairSPHKorteweg::pass_density(int nthreads, std::vector<Accum> &acc)
{
  const int nlocal = atom->nlocal;
  const int nall = nlocal + atom->nghost;
  const int inum = list->inum;
  const int *ilist = list->ilist;
  on_threads(nthreads, [&](int tid) {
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
      memset(acc[tid].rho, 0, sizeof(double) * nall);
      memset(&acc[tid].grad[0][0], 0, sizeof(double) * 3 * nall);
    }
    // no barrier: each thread writes only what it zeroed itself (thread 0 the style's
    // arrays, the others their buffers) and its own range of pair_j, pair_w, pair_last
    int from, to;
    thread_range(tid, nthreads, inum, from, to);
    density_range(from, to, acc[tid]);
    if (nthreads > 1) {
#if defined(_OPENMP)
#pragma omp barrier
#pragma omp for schedule(static) nowait
#endif
      for (int i = 0; i < nall; i++) {
        for (int t = 1; t < nthreads; t++) {
          rho[i] += acc[t].rho[i];
          grad[i][0] += acc[t].grad[i][0];
          grad[i][1] += acc[t].grad[i][1];
          grad[i][2] += acc[t].grad[i][2];
        }
      }
    }
  });
}

// the per-atom coefficients, each thread its own atoms; F_h of the call's atoms
// (the threads' energies summed in thread order)
double PairSPHKorteweg::pass_coefficients(int nthreads, std::vector<Accum> &acc)
{
  const int inum = list->inum;
  on_threads(nthreads, [&](int tid) {
    int from, to;
    thread_range(tid, nthreads, inum, from, to);
    coefficients_range(from, to, acc[tid]);
  });
  double energy = 0.0;
  for (int t = 0; t < nthreads; t++) energy += acc[t].energy;
  return energy;
}

/* ----------------------------------------------------------------------
   pass 2 on every thread: the force variant on the thread's entries, then the
   buffers of threads 1.. (and, under the OPENMP package, the forces other /omp
   styles left in the thread slices of atom->f) added to the style's arrays
------------------------------------------------------------------------- */

void PairSPHKorteweg::pass_forces(int nthreads, std::vector<Accum> &acc)
{
  const int nall = atom->nlocal + atom->nghost;
  const int inum = list->inum;
  const int split = split_flag;
  const int vatomf = vflag_atom;
  double **f = atom->f;
  on_threads(nthreads, [&](int tid) {
    Accum &a = acc[tid];
    if (tid > 0) {
      memset(&a.f[0][0], 0, sizeof(double) * 3 * nall);
      if (split) {
        memset(&a.fc[0][0], 0, sizeof(double) * 3 * nall);
        memset(&a.ff[0][0], 0, sizeof(double) * 3 * nall);
        memset(a.mu, 0, sizeof(double) * nall);
      }
      if (vatomf) memset(&a.vatom[0][0], 0, sizeof(double) * 6 * nall);
    }
    int from, to;
    thread_range(tid, nthreads, inum, from, to);
    dispatch_force(from, to, a);
    if (nthreads > 1) {
#if defined(_OPENMP)
#pragma omp barrier
#pragma omp for schedule(static) nowait
#endif
      for (int i = 0; i < nall; i++) {
        for (int t = 1; t < nthreads; t++) {
          const Accum &b = acc[t];
          f[i][0] += b.f[i][0];
          f[i][1] += b.f[i][1];
          f[i][2] += b.f[i][2];
          if (split) {
            fcons[i][0] += b.fc[i][0];
            fcons[i][1] += b.fc[i][1];
            fcons[i][2] += b.fc[i][2];
            ffric[i][0] += b.ff[i][0];
            ffric[i][1] += b.ff[i][1];
            ffric[i][2] += b.ff[i][2];
            mu[i] += b.mu[i];
          }
          if (vatomf)
            for (int k = 0; k < 6; k++) vatom[i][k] += b.vatom[i][k];
          // the thread slice t of atom->f (OPENMP package): fold into slice 0
          double *fs = f[t * nall + i];
          f[i][0] += fs[0];
          f[i][1] += fs[1];
          f[i][2] += fs[2];
          fs[0] = fs[1] = fs[2] = 0.0;
        }
      }
    }
  });
}

/* ----------------------------------------------------------------------
   split outputs: zero, and the explicit part and self term of dF_h/dm_i
------------------------------------------------------------------------- */

void PairSPHKorteweg::zero_outputs(int nall)
{
  if (!split_flag) return;
  const int nlocal = atom->nlocal;
  const int inum = list->inum;
  const int *ilist = list->ilist;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    fcons[i][0] = fcons[i][1] = fcons[i][2] = 0.0;
    ffric[i][0] = ffric[i][1] = ffric[i][2] = 0.0;
    mu[i] = mudir[i] + acoef[i] * w0;
  }
  for (int i = nlocal; i < nall; i++) {
    fcons[i][0] = fcons[i][1] = fcons[i][2] = 0.0;
    ffric[i][0] = ffric[i][1] = ffric[i][2] = 0.0;
    mu[i] = 0.0;
  }
}

/* ----------------------------------------------------------------------
   pass 1 on list entries [iifrom, iito):
   rho_i = sum_j m_j W(r_ij) (self term included), g_i = sum_j m_j grad W
------------------------------------------------------------------------- */

void PairSPHKorteweg::density_range(int iifrom, int iito, Accum &acc)
{
  double **x = atom->x;
  const int nlocal = atom->nlocal;
  const int newton = force->newton_pair;
  const int *ilist = list->ilist;
  const int *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;
  double *arho = acc.rho;
  double(*agrad)[3] = acc.grad;
  const int *atype = atom->type;

  for (int ii = iifrom; ii < iito; ii++) {
    const int i = ilist[ii];
    const double xi = x[i][0], yi = x[i][1], zi = x[i][2];
    const double mi = mass[i];
    double ri = mi * w0, gx = 0.0, gy = 0.0, gz = 0.0;
    // walls: a fluid atom sums fluid and solid masses, a solid atom solid masses only
    // (its own density, for the friction with the fluid)
    const int si = wall_flag ? solid_t[atype[i]] : 0;

    // one pair (i, j) within the cutoff with kernel value w
    auto add = [&](int j, double w, double dx, double dy, double dz, double rsq) {
      const double mj = mass[j];
      double dw, g2;    // grad W(r_i - r_j) = -dw * (x_i - x_j)
      kern.derivs(rsq, w, dw, g2);
      const int sj = wall_flag ? solid_t[atype[j]] : 0;
      if (!si || sj) {
        ri += mj * w;
        gx -= mj * dw * dx;
        gy -= mj * dw * dy;
        gz -= mj * dw * dz;
      }
      if ((newton || j < nlocal) && (!sj || si)) {
        arho[j] += mi * w;
        agrad[j][0] += mi * dw * dx;
        agrad[j][1] += mi * dw * dy;
        agrad[j][2] += mi * dw * dz;
      }
    };

    if (reuse_pairs) {
      // the same positions as the previous image: the pairs and W from pair_j, pair_w
      for (bigint k = pair_first[ii]; k < pair_last[ii]; k++) {
        const int j = pair_j[k];
        const double dx = xi - x[j][0], dy = yi - x[j][1], dz = zi - x[j][2];
        add(j, pair_w[k], dx, dy, dz, dx * dx + dy * dy + dz * dz);
      }
    } else {
      const int *jlist = firstneigh[i];
      const int jnum = numneigh[i];
      const int *type = atom->type;
      const char *use = all_pairs ? nullptr : &pairuse[(size_t) type[i] * pairuse_n];
      bigint k = pair_first[ii];
      for (int jj = 0; jj < jnum; jj++) {
        const int j = jlist[jj] & NEIGHMASK;
        const double dx = xi - x[j][0], dy = yi - x[j][1], dz = zi - x[j][2];
        const double rsq = dx * dx + dy * dy + dz * dz;
        if (rsq >= cutsq_global) continue;
        if (use && !use[type[j]]) continue;    // 'pair_coeff I J none' under hybrid
        const double w = kern.w(rsq);
        pair_j[k] = j;
        pair_w[k] = w;
        k++;
        add(j, w, dx, dy, dz, rsq);
      }
      pair_last[ii] = k;
    }
    arho[i] += ri;
    agrad[i][0] += gx;
    agrad[i][1] += gy;
    agrad[i][2] += gz;
  }
}

/* ----------------------------------------------------------------------
   number density n_i = sum_j W(r_ij) (self term included) of the list atoms, from
   the pairs and kernel values pass 1 stored ('stabilize' only; it depends on the
   positions alone, so the multi-image mode computes it for the first image only)
------------------------------------------------------------------------- */

void PairSPHKorteweg::number_density()
{
  const int nlocal = atom->nlocal;
  const int nall = nlocal + atom->nghost;
  const int newton = force->newton_pair;
  const int inum = list->inum;
  const int *ilist = list->ilist;
  const int *type = atom->type;
  for (int i = 0; i < nall; i++) numd[i] = 0.0;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    double ni = w0;
    // walls: fluid pairs only (the penalty is on the fluid's mass modes); mirror images
    // count as fluid neighbors of fluid atoms
    const int si = wall_flag ? solid_t[type[i]] : 0;
    for (bigint k = pair_first[ii]; k < pair_last[ii]; k++) {
      const int j = pair_j[k];
      const int sj = wall_flag ? solid_t[type[j]] : 0;
      if (si == 1 || sj == 1 || (si && sj)) continue;    // true solids, solid-solid pairs
      if (!si) ni += pair_w[k];
      if (!sj && (newton || j < nlocal)) numd[j] += pair_w[k];
    }
    numd[i] += ni;
  }
  if (newton) {
    comm_stage = COMM_NUMD;
    comm->reverse_comm(this, 1);
  }
}

/* ----------------------------------------------------------------------
   walls with 'stabilize': psi_i = sum_s m_s W(r_is) of the fluid atoms (the solid part
   of rho_i, which the penalty's D_i = m_i n_i - (rho_i - psi_i) leaves out), from the
   pairs of pass 1; every call (the solid masses may change with the images)
------------------------------------------------------------------------- */

void PairSPHKorteweg::wall_psi()
{
  const int nlocal = atom->nlocal;
  const int nall = nlocal + atom->nghost;
  const int newton = force->newton_pair;
  const int inum = list->inum;
  const int *ilist = list->ilist;
  const int *type = atom->type;
  for (int i = 0; i < nall; i++) psiw[i] = 0.0;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const int si = solid_t[type[i]];
    for (bigint k = pair_first[ii]; k < pair_last[ii]; k++) {
      const int j = pair_j[k];
      const int sj = solid_t[type[j]];
      if (si == sj || si == 2 || sj == 2) continue;    // mirror images count as fluid
      if (!si)
        psiw[i] += mass[j] * pair_w[k];
      else if (newton || j < nlocal)
        psiw[j] += mass[i] * pair_w[k];
    }
  }
  if (newton) {
    comm_stage = COMM_PSI;
    comm->reverse_comm(this, 1);
  }
}

/* ---------------------------------------------------------------------- */

void PairSPHKorteweg::check_densities()
{
  const int inum = list->inum;
  const int *ilist = list->ilist;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const double r = rho[i];
    if (!(r > 0.0))
      error->one(FLERR, "Pair sph/korteweg: density {} of atom {} is not positive (mass {})", r,
                 atom->tag[i], mass[i]);
    if (fe.model == Model::VDW && fe.b * r >= 1.0 && !(wall_flag && solid_t[atom->type[i]]))
      error->one(FLERR,
                 "Pair sph/korteweg: density {} of atom {} reaches the van der Waals "
                 "limit 1/b = {}",
                 r, atom->tag[i], 1.0 / fe.b);
  }
}

/* ----------------------------------------------------------------------
   per-atom coefficients of the force and the energy phi_i of atom i, for the
   list entries [iifrom, iito); the energy of these atoms is added to acc.energy
------------------------------------------------------------------------- */

void PairSPHKorteweg::coefficients_range(int iifrom, int iito, Accum &acc)
{
  const int *ilist = list->ilist;
  double *arho = atom->rho_flag ? atom->rho : nullptr;    // atom_style sph
  const int fric = friction_flag;

  double esum = 0.0;
  for (int ii = iifrom; ii < iito; ii++) {
    const int i = ilist[ii];
    const double r = rho[i];
    if (wall_flag && solid_t[atom->type[i]]) {
      // a solid atom has no free energy: no a_s, h_s, mu_s part, energy 0
      acoef[i] = 0.0;
      hvec[i][0] = hvec[i][1] = hvec[i][2] = 0.0;
      mudir[i] = 0.0;
      if (stab > 0.0) bcoef[i] = stabc[i] = 0.0;
      if (fric) eta_at[i] = 0.0;    // fluid-solid pairs use the fluid's eta
      rho_out[i] = r;
      if (arho) arho[i] = r;
      continue;
    }
    double df;
    const double f = fe.eval(r, df) - pb;    // background pressure: f - P0, p + P0
    const double p = r * df - f;
    const double g2 = grad[i][0] * grad[i][0] + grad[i][1] * grad[i][1] + grad[i][2] * grad[i][2];
    const double m = mass[i];
    const double ir = 1.0 / r;
    acoef[i] = m * (p - 0.5 * kappa * g2) * ir * ir;
    const double hk = kappa * m * ir;
    hvec[i][0] = hk * grad[i][0];
    hvec[i][1] = hk * grad[i][1];
    hvec[i][2] = hk * grad[i][2];
    mudir[i] = (f + 0.5 * kappa * g2) * ir;    // explicit part of dF_h/dm_i
    double phi = m * mudir[i];
    if (stab > 0.0) {
      // (eps/2) D^2/n, D = m n - rho: dE/dm_i = eps D (explicit), dE/drho_i = -eps D/n
      // (joins a_i), dE/dn_i = eps (D m/n - D^2/(2 n^2)) = b_i (pair force term)
      const double n = numd[i];
      // walls: the fluid's own density rho_i - psi_i (n_i: fluid pairs only)
      const double D = wall_flag ? m * n - (r - psiw[i]) : m * n - r;
      const double Dn = D / n;
      acoef[i] -= stab * Dn;
      if (wall_flag) stabc[i] = -stab * Dn;
      bcoef[i] = stab * Dn * (m - 0.5 * Dn);
      mudir[i] += stab * D;
      phi += 0.5 * stab * D * Dn;
    }
    if (fric) eta_at[i] = visc.eval(r);
    rho_out[i] = r;
    if (arho) arho[i] = r;
    esum += phi;
    if (eflag_atom) eatom[i] += phi;
  }
  acc.energy += esum;
}

/* ----------------------------------------------------------------------
   pass 2 for list entries [iifrom, iito): the variant with only the terms in use
   (48 instantiations: noise implies friction; no friction or noise while minimizing)
------------------------------------------------------------------------- */

// the instantiations of force_range by variant key: entry K has the template
// arguments whose variant_key is K (the digits of K, checked against the key)
struct PairSPHKorteweg::ForceTable {
  using Fn = void (PairSPHKorteweg::*)(int, int, Accum &);
  template <int K> static constexpr Fn entry()
  {
    constexpr int STAB = K % 2, SPLIT = K / 2 % 2, FRMODE = K / 4 % NFRMODE;
    constexpr int NEWTON = K / (4 * NFRMODE) % 2, EVTALLY = K / (8 * NFRMODE);
    static_assert(variant_key(EVTALLY, NEWTON, FRMODE, SPLIT, STAB) == K,
                  "force variant: the digits do not give the key back");
    return &PairSPHKorteweg::force_range<EVTALLY, NEWTON, FRMODE, SPLIT, STAB>;
  }
  template <std::size_t... K>
  static constexpr std::array<Fn, sizeof...(K)> make(std::index_sequence<K...>)
  {
    return {{entry<(int) K>()...}};
  }
  static const std::array<Fn, NVARIANT> table;
};
const std::array<PairSPHKorteweg::ForceTable::Fn, NVARIANT> PairSPHKorteweg::ForceTable::table =
    PairSPHKorteweg::ForceTable::make(std::make_index_sequence<NVARIANT>{});

// FR_NONE without eta and while minimizing, FR_NOISE with eta and k_B T > 0
int PairSPHKorteweg::friction_mode() const
{
  const int minimizing = update->whichflag == 2;
  if (!friction_flag || minimizing) return FR_NONE;
  return kT > 0.0 ? FR_NOISE : FR_FRICTION;
}

void PairSPHKorteweg::dispatch_force(int iifrom, int iito, Accum &acc)
{
  const int key = variant_key(vflag_either ? 1 : 0, force->newton_pair ? 1 : 0, friction_mode(),
                              split_flag ? 1 : 0, stab > 0.0 ? 1 : 0);
  (this->*ForceTable::table[key])(iifrom, iito, acc);
}

/* ----------------------------------------------------------------------
   the pair noise of one call (FR_NOISE): the force on i of the pair (i, j),
   sqrt(2 kT gamma/dt) B xi with B B^T = alpha (I - e e) + (alpha + beta) e e;
   the numbers xi belong to the pair (min tag, max tag), so j gets the opposite
------------------------------------------------------------------------- */

namespace {
struct PairNoise {
  double pref;             // sqrt(2 kT / dt)
  double sq_a, sq_ab;      // sqrt(alpha), sqrt(alpha + beta)
  uint64_t seed, step, skey;    // the key of the numbers: seed (epoch), step, step_key
  int uniform, dim;

  // inlined into force_range as the code it replaces was (GCC would call it otherwise)
  [[gnu::always_inline]] inline void force(tagint ti, tagint tj, double dx, double dy, double dz,
                                           double rsq, double gam, double fn[3]) const
  {
    double g[3];
    const bool lo = ti < tj;    // the pair's numbers belong to (min tag, max tag)
    const double sgn = lo ? 1.0 : -1.0;
    const uint64_t ta = (uint64_t) (lo ? ti : tj), tb = (uint64_t) (lo ? tj : ti);
    if (uniform) {    // default: uniform numbers of unit variance (cheap)
      if (dim == 2)
        pair_uniform<2>(skey, ta, tb, g);    // g[2] = 0
      else
        pair_uniform<3>(skey, ta, tb, g);
    } else if (dim == 2)    // 'noise gaussian': Box-Muller
      pair_gauss<2>(seed, step, ta, tb, g);
    else
      pair_gauss<3>(seed, step, ta, tb, g);
    const double amp = sgn * pref * std::sqrt(gam);
    const double eg = rsq > 0.0 ? (dx * g[0] + dy * g[1] + dz * g[2]) / rsq : 0.0;
    const double cpar = (sq_ab - sq_a) * eg;
    fn[0] = amp * (sq_a * g[0] + cpar * dx);
    fn[1] = amp * (sq_a * g[1] + cpar * dy);
    fn[2] = amp * (sq_a * g[2] + cpar * dz);
  }
};

/* the momentum flux of the pair (i, j) with force (fx, fy, fz) on i into the global
   (vir) and per-atom (va) virial: component (a, b) = r_b f_a is the flux of
   a-momentum through planes normal to b, so xy = y f_x is the shear stress of a
   flow u_x(y) (fix deform xy, Green-Kubo of pxy).  The pair forces are not central
   (friction's alpha term, the Korteweg h-term): Pair::ev_tally_xyz's x f_y would
   miss the alpha part of the viscous stress.  Diagonal as usual.  Per atom: half
   to i, half to j (of those this rank owns with newton off). */
template <int NEWTON>
inline void tally_flux(int i, int j, int nlocal, bool jown, double dx, double dy, double dz,
                       double fx, double fy, double fz, int vglobal, int vatomf, double vir[6],
                       double (*va)[6])
{
  const double v0 = dx * fx, v1 = dy * fy, v2 = dz * fz;
  const double v3 = dy * fx, v4 = dz * fx, v5 = dz * fy;
  if (vglobal) {
    const double s = NEWTON ? 1.0 : 0.5 * ((i < nlocal) + (j < nlocal));
    vir[0] += s * v0;
    vir[1] += s * v1;
    vir[2] += s * v2;
    vir[3] += s * v3;
    vir[4] += s * v4;
    vir[5] += s * v5;
  }
  if (vatomf) {
    if (NEWTON || i < nlocal) {
      va[i][0] += 0.5 * v0;
      va[i][1] += 0.5 * v1;
      va[i][2] += 0.5 * v2;
      va[i][3] += 0.5 * v3;
      va[i][4] += 0.5 * v4;
      va[i][5] += 0.5 * v5;
    }
    if (jown) {
      va[j][0] += 0.5 * v0;
      va[j][1] += 0.5 * v1;
      va[j][2] += 0.5 * v2;
      va[j][3] += 0.5 * v3;
      va[j][4] += 0.5 * v4;
      va[j][5] += 0.5 * v5;
    }
  }
}
}    // namespace

/* ----------------------------------------------------------------------
   pair forces
   EVTALLY: pairwise virial tally (newton off, or per-atom virial requested)
   NEWTON: newton_pair; FRMODE: FR_NONE, FR_FRICTION, FR_NOISE (friction + noise);
   SPLIT: keep the parts; STAB: the 'stabilize' pair term (b_i + b_j) g1 r
   One function (about 140 lines) on purpose: the loop over the pairs is the cost of
   the style, and each term of a pair (conservative, mu, friction, noise, virial) is
   a compile-time branch of the same loop body that reuses the pair's dx, rsq, g1;
   the noise draw and the virial tally are inlined helpers (PairNoise, tally_flux).
------------------------------------------------------------------------- */

template <int EVTALLY, int NEWTON, int FRMODE, int SPLIT, int STAB>
void PairSPHKorteweg::force_range(int iifrom, int iito, Accum &acc)
{
  double **x = atom->x;
  double **v = atom->v;
  tagint *tag = atom->tag;
  const int nlocal = atom->nlocal;
  const int dim = domain->dimension;
  const int *ilist = list->ilist;
  constexpr int FRICTION = FRMODE >= FR_FRICTION;
  constexpr int NOISE = FRMODE == FR_NOISE;

  double(*f)[3] = acc.f;
  double(*fc)[3] = acc.fc;
  double(*ffr)[3] = acc.ff;
  double *amu = acc.mu;
  double(*va)[6] = acc.vatom;
  const int vglobal = vflag_global, vatomf = vflag_atom && va;
  double vir[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  const int walls = wall_flag;
  const int *atype = atom->type;
  const int nt1 = atom->ntypes + 1;
  const int eatomf = eflag_atom && eatom;
  double ewall = 0.0;

  // friction tensor alpha I + beta e e with alpha = 1, beta = d + 2 (see doc)
  const double alpha = 1.0, beta = dim + 2.0;
  PairNoise noise;
  noise.pref = NOISE ? std::sqrt(2.0 * kT / update->dt) : 0.0;
  noise.sq_a = std::sqrt(alpha);
  noise.sq_ab = std::sqrt(alpha + beta);
  noise.seed = noise_seed();
  noise.step = (uint64_t) update->ntimestep;
  noise.skey = step_key(noise.seed, noise.step);
  noise.uniform = noise_uniform;
  noise.dim = dim;

  for (int ii = iifrom; ii < iito; ii++) {
    const int i = ilist[ii];
    const double xi = x[i][0], yi = x[i][1], zi = x[i][2];
    const double mi = mass[i];
    const double ai = acoef[i];
    const double ali = STAB ? bcoef[i] : 0.0;
    const double hix = hvec[i][0], hiy = hvec[i][1], hiz = hvec[i][2];
    const double rhoi = rho[i];
    const double etai = FRICTION ? eta_at[i] : 0.0;
    double fxi = 0.0, fyi = 0.0, fzi = 0.0;
    double fcxi = 0.0, fcyi = 0.0, fczi = 0.0;
    double fdxi = 0.0, fdyi = 0.0, fdzi = 0.0;
    double mui = 0.0;
    const bigint kend = pair_last[ii];
    const int ti = atype[i];
    const int si = walls ? solid_t[ti] : 0;

    // the pairs of atom i within the cutoff and their kernel values, from pass 1
    for (bigint k = pair_first[ii]; k < kend; k++) {
      const int j = pair_j[k];
      // walls: solid-solid pairs have no force; a fluid-solid pair has eps_w
      int sj = 0;
      double epsij = 0.0;
      if (walls) {
        sj = solid_t[atype[j]];
        if (si && sj) continue;
        if (si || sj) epsij = epst[ti * nt1 + atype[j]];
      }
      const double dx = xi - x[j][0], dy = yi - x[j][1], dz = zi - x[j][2];
      const double rsq = dx * dx + dy * dy + dz * dz;
      const double w = pair_w[k];
      const double mj = mass[j];
      const bool jown = NEWTON || j < nlocal;

      // conservative pair force on i (antisymmetric): with u = m_j h_i - m_i h_j,
      // F = [ g1 (a_i m_j + a_j m_i) - g2 (r.u) ] r + g1 u   (g1 = -W'/r; for the
      // plain Gaussian g1 = 2W/s^2, g2 = 4W/s^4)
      double cu, g2;
      kern.derivs(rsq, w, cu, g2);
      const double ux = mj * hix - mi * hvec[j][0];
      const double uy = mj * hiy - mi * hvec[j][1];
      const double uz = mj * hiz - mi * hvec[j][2];
      const double rdu = dx * ux + dy * uy + dz * uz;
      double cr = cu * (ai * mj + acoef[j] * mi) - g2 * rdu;
      if (STAB) {
        if (si == sj || si == 2 || sj == 2)    // fluid pairs; mirror images count as fluid
          cr += cu * (ali + bcoef[j]);
        else {
          // fluid-solid: the penalty does not see the pair (n_i, rho_i - psi_i are fluid
          // sums): take its c part out of the a-term (c_s = 0)
          const double ci = stabc[i], cj = stabc[j];
          cr -= cu * (ci * mj + cj * mi);
          if (SPLIT) {
            mui -= cj * w;
            if (jown) amu[j] -= ci * w;
          }
        }
      }
      if (epsij != 0.0) {
        // the wall energy eps_w m_i m_j W(r): force eps_w m_i m_j (-W'/r) r on i
        const double emm = epsij * mi * mj;
        cr += cu * emm;
        const double e = emm * w;
        ewall += NEWTON || j < nlocal ? e : 0.5 * e;
        if (eatomf) {
          eatom[i] += 0.5 * e;
          if (jown) eatom[j] += 0.5 * e;
        }
        if (SPLIT) {    // d/dm_i and d/dm_j of eps_w m_i m_j W
          mui += epsij * mj * w;
          if (jown) amu[j] += epsij * mi * w;
        }
      }
      const double fcx = cr * dx + cu * ux;
      const double fcy = cr * dy + cu * uy;
      const double fcz = cr * dz + cu * uz;
      double fx = fcx, fy = fcy, fz = fcz;

      if (SPLIT) {
        mui += acoef[j] * w + cu * (hvec[j][0] * dx + hvec[j][1] * dy + hvec[j][2] * dz);
        if (jown) amu[j] += ai * w - cu * (hix * dx + hiy * dy + hiz * dz);
      }

      if (FRICTION) {
        // gamma = c_ij eta_ij, c_ij = m_i m_j (-W'/r) / (rho_i rho_j), -W'/r = g1
        // (fluid-solid: the fluid's eta; the solid's rho is its own, of solid atoms)
        const double gam = si == sj ? mi * mj * cu / (rhoi * rho[j]) * 0.5 * (etai + eta_at[j])
                                    : mi * mj * cu / (rhoi * rho[j]) * (si ? eta_at[j] : etai);
        const double vx = v[i][0] - v[j][0], vy = v[i][1] - v[j][1], vz = v[i][2] - v[j][2];
        const double evr = rsq > 0.0 ? (dx * vx + dy * vy + dz * vz) / rsq : 0.0;
        const double fdx = -gam * (alpha * vx + beta * evr * dx);
        const double fdy = -gam * (alpha * vy + beta * evr * dy);
        const double fdz = -gam * (alpha * vz + beta * evr * dz);
        fx += fdx;
        fy += fdy;
        fz += fdz;
        if (SPLIT) {
          fdxi += fdx;
          fdyi += fdy;
          fdzi += fdz;
          if (jown) {
            ffr[j][0] -= fdx;
            ffr[j][1] -= fdy;
            ffr[j][2] -= fdz;
          }
        }

        if (NOISE) {
          double fn[3];
          noise.force(tag[i], tag[j], dx, dy, dz, rsq, gam, fn);
          fx += fn[0];
          fy += fn[1];
          fz += fn[2];
        }
      }

      fxi += fx;
      fyi += fy;
      fzi += fz;
      if (SPLIT) {
        fcxi += fcx;
        fcyi += fcy;
        fczi += fcz;
      }
      if (jown) {
        f[j][0] -= fx;
        f[j][1] -= fy;
        f[j][2] -= fz;
        if (SPLIT) {
          fc[j][0] -= fcx;
          fc[j][1] -= fcy;
          fc[j][2] -= fcz;
        }
      }
      if (EVTALLY)
        tally_flux<NEWTON>(i, j, nlocal, jown, dx, dy, dz, fx, fy, fz, vglobal, vatomf, vir, va);
    }
    f[i][0] += fxi;
    f[i][1] += fyi;
    f[i][2] += fzi;
    if (SPLIT) {
      fc[i][0] += fcxi;
      fc[i][1] += fcyi;
      fc[i][2] += fczi;
      ffr[i][0] += fdxi;
      ffr[i][1] += fdyi;
      ffr[i][2] += fdzi;
      amu[i] += mui;
    }
  }
  for (int k = 0; k < 6; k++) acc.virial[k] += vir[k];
  acc.ewall += ewall;
}

/* ----------------------------------------------------------------------
   the pair_style defaults (doc "Default"), for the constructor and each pair_style
   command; sigma, kappa < 0: not given (required); cut_global < 0: not given
   (3 sigma, settings_finish); etarho: not given (settings_finish)
------------------------------------------------------------------------- */

void PairSPHKorteweg::set_defaults()
{
  sigma = -1.0;
  kappa = -1.0;
  cut_global = -1.0;
  fe = FreeEnergy();
  taper_flag = 1;    // kernel tapered (C^2 at the cutoff, energy-conserving)
  pb = 0.0;
  stab = 0.0;
  friction_flag = 0;
  visc = Viscosity();
  kT = 0.0;    // no noise
  temp_T = -1.0;
  seed = 0;
  noise_uniform = 1;    // pair noise from uniform numbers of unit variance
  noise_epoch = 0;
  noise_last = -1;
  warned_epoch = 0;
  split_flag = 0;
  nimages = 1;
}

/* ----------------------------------------------------------------------
   pair_style sph/korteweg sigma S kappa K fe doublewell A rv rl | fe vdw kT a b
                           [cutoff rc] [kernel tapered|gaussian] [eta ev el]
                           [etarho r1 r2] [temp T seed N | kt E seed N]
                           [noise uniform|gaussian] [pb P0] [stabilize eps]
                           [images K] [split yes|no]
   each keyword at most once; each group of keywords has its function, which
   returns the number of arguments it took (0: not one of its keywords)
------------------------------------------------------------------------- */

// one pair_style command: its arguments, the keywords seen, and the values that
// settings_finish needs
struct PairSPHKorteweg::SettingsArgs {
  LAMMPS *lmp;
  int narg;
  char **arg;
  std::string seen = " ";
  int have_fe = 0, have_etarho = 0, have_cutoff = 0;
  double eta1 = 0.0, eta2 = 0.0, er1 = 0.0, er2 = 0.0;

  bool saw(const char *kw) const { return seen.find(std::string(" ") + kw + " ") != std::string::npos; }
  // keyword arg[iarg] needs n values
  void need(int iarg, int n, const char *kw) const
  {
    if (iarg + n >= narg)
      lmp->error->all(FLERR, "Pair style sph/korteweg: keyword '{}' needs {} value(s)", kw, n);
  }
  double number(int i) const { return utils::numeric(FLERR, arg[i], false, lmp); }
  // a keyword with two values: 1 for 'yes', 0 for 'no'
  int either(int iarg, const char *kw, const char *yes, const char *no) const
  {
    need(iarg, 1, kw);
    const std::string v = arg[iarg + 1];
    if (v == yes) return 1;
    if (v == no) return 0;
    lmp->error->all(FLERR, "Pair style sph/korteweg: unknown {} '{}' (use {} or {})", kw, v, yes,
                    no);
    return 0;
  }
};

void PairSPHKorteweg::settings(int narg, char **arg)
{
  set_defaults();
  SettingsArgs a{lmp, narg, arg};
  int iarg = 0;
  while (iarg < narg) {
    const std::string kw = arg[iarg];
    if (a.saw(kw.c_str()))
      error->all(FLERR, "Pair style sph/korteweg: keyword '{}' given twice", kw);
    a.seen += kw + " ";
    int used = settings_energy(a, iarg);
    if (!used) used = settings_model(a, iarg);
    if (!used) used = settings_dissipation(a, iarg);
    if (!used) used = settings_output(a, iarg);
    if (!used) error->all(FLERR, "Pair style sph/korteweg: unknown keyword '{}'", kw);
    iarg += used;
  }
  settings_finish(a);
  make_storage();
}

// F_h but the bulk model: sigma, kappa, cutoff, kernel, pb, stabilize
int PairSPHKorteweg::settings_energy(SettingsArgs &a, int iarg)
{
  const std::string kw = a.arg[iarg];
  char **arg = a.arg;
  if (kw == "sigma") {
    a.need(iarg, 1, "sigma");
    sigma = a.number(iarg + 1);
    if (sigma <= 0.0)
      error->all(FLERR, "Pair style sph/korteweg: sigma = {} must be > 0", arg[iarg + 1]);
    return 2;
  }
  if (kw == "kappa") {
    a.need(iarg, 1, "kappa");
    kappa = a.number(iarg + 1);
    if (kappa < 0.0)
      error->all(FLERR, "Pair style sph/korteweg: kappa = {} must be >= 0", arg[iarg + 1]);
    return 2;
  }
  if (kw == "cutoff") {
    a.need(iarg, 1, "cutoff");
    cut_global = a.number(iarg + 1);
    a.have_cutoff = 1;
    return 2;
  }
  if (kw == "kernel") {
    taper_flag = a.either(iarg, "kernel", "tapered", "gaussian");
    return 2;
  }
  if (kw == "pb") {
    a.need(iarg, 1, "pb");
    pb = a.number(iarg + 1);
    return 2;
  }
  if (kw == "stabilize") {
    a.need(iarg, 1, "stabilize");
    stab = a.number(iarg + 1);
    if (!(stab >= 0.0))
      error->all(FLERR, "Pair style sph/korteweg: stabilize = {} must be >= 0", arg[iarg + 1]);
    return 2;
  }
  return 0;
}

// the bulk model: fe doublewell A rho_v rho_l | fe vdw kT a b
int PairSPHKorteweg::settings_model(SettingsArgs &a, int iarg)
{
  if (strcmp(a.arg[iarg], "fe") != 0) return 0;
  char **arg = a.arg;
  a.need(iarg, 1, "fe");
  const std::string model = arg[iarg + 1];
  if (model == "doublewell") {
    a.need(iarg, 4, "fe doublewell");
    fe.model = Model::DOUBLEWELL;
    fe.A = a.number(iarg + 2);
    fe.rv = a.number(iarg + 3);
    fe.rl = a.number(iarg + 4);
    if (fe.A <= 0.0)
      error->all(FLERR, "Pair style sph/korteweg: double-well A = {} must be > 0", arg[iarg + 2]);
    if (fe.rv < 0.0)
      error->all(FLERR, "Pair style sph/korteweg: vapor density rho_v = {} must be >= 0",
                 arg[iarg + 3]);
    if (fe.rv >= fe.rl)
      error->all(FLERR,
                 "Pair style sph/korteweg: vapor density rho_v = {} must be smaller than "
                 "liquid density rho_l = {}",
                 arg[iarg + 3], arg[iarg + 4]);
  } else if (model == "vdw") {
    a.need(iarg, 4, "fe vdw");
    fe.model = Model::VDW;
    fe.kT = a.number(iarg + 2);
    fe.a = a.number(iarg + 3);
    fe.b = a.number(iarg + 4);
    if (fe.kT <= 0.0)
      error->all(FLERR, "Pair style sph/korteweg: van der Waals kT = {} must be > 0",
                 arg[iarg + 2]);
    if (fe.a < 0.0)
      error->all(FLERR, "Pair style sph/korteweg: van der Waals a = {} must be >= 0",
                 arg[iarg + 3]);
    if (fe.b <= 0.0)
      error->all(FLERR, "Pair style sph/korteweg: van der Waals b = {} must be > 0",
                 arg[iarg + 4]);
  } else
    error->all(FLERR,
               "Pair style sph/korteweg: unknown free-energy model '{}' (use doublewell "
               "or vdw)",
               model);
  a.have_fe = 1;
  return 5;
}

// friction and noise: eta, etarho, temp | kt, noise
int PairSPHKorteweg::settings_dissipation(SettingsArgs &a, int iarg)
{
  const std::string kw = a.arg[iarg];
  char **arg = a.arg;
  if (kw == "eta") {
    a.need(iarg, 2, "eta");
    a.eta1 = a.number(iarg + 1);
    a.eta2 = a.number(iarg + 2);
    if (a.eta1 < 0.0 || a.eta2 < 0.0)
      error->all(FLERR, "Pair style sph/korteweg: eta values {} {} must be >= 0", arg[iarg + 1],
                 arg[iarg + 2]);
    friction_flag = 1;
    return 3;
  }
  if (kw == "etarho") {
    a.need(iarg, 2, "etarho");
    a.er1 = a.number(iarg + 1);
    a.er2 = a.number(iarg + 2);
    if (a.er1 >= a.er2)
      error->all(FLERR, "Pair style sph/korteweg: etarho {} {} must be increasing",
                 arg[iarg + 1], arg[iarg + 2]);
    a.have_etarho = 1;
    return 3;
  }
  if (kw == "temp" || kw == "kt") {
    // temp T: a temperature (k_B T = force->boltz T, as pair dpd and sdpd take it);
    // kt E: the same noise with k_B T given as an energy (what 'temp' meant before 0.6)
    const bool as_temp = kw == "temp";
    const char *form = as_temp ? "temp T seed N" : "kt E seed N";
    if (a.saw(as_temp ? "kt" : "temp"))
      error->all(FLERR, "Pair style sph/korteweg: give the noise temperature once, with "
                        "'temp T' (a temperature) or 'kt E' (an energy), not both");
    a.need(iarg, 3, kw.c_str());
    const double val = a.number(iarg + 1);
    if (!(val >= 0.0) || !std::isfinite(val))
      error->all(FLERR, "Pair style sph/korteweg: noise {} {} = {} must be finite and >= 0",
                 as_temp ? "temperature" : "energy", as_temp ? "T" : "kT", arg[iarg + 1]);
    if (as_temp) {
      temp_T = val;
      kT = force->boltz * val;    // again in init_style, with the units of the run
    } else {
      temp_T = -1.0;
      kT = val;
    }
    if (strcmp(arg[iarg + 2], "seed") != 0)
      error->all(FLERR, "Pair style sph/korteweg: expected '{}', got '{}'", form, arg[iarg + 2]);
    seed = utils::inumeric(FLERR, arg[iarg + 3], false, lmp);
    if (seed <= 0)
      error->all(FLERR, "Pair style sph/korteweg: seed = {} must be a positive integer",
                 arg[iarg + 3]);
    return 4;
  }
  if (kw == "noise") {
    noise_uniform = a.either(iarg, "noise", "uniform", "gaussian");
    return 2;
  }
  return 0;
}

// what a call writes: split, images
int PairSPHKorteweg::settings_output(SettingsArgs &a, int iarg)
{
  const std::string kw = a.arg[iarg];
  char **arg = a.arg;
  if (kw == "images") {
    a.need(iarg, 1, "images");
    nimages = utils::inumeric(FLERR, arg[iarg + 1], false, lmp);
    if (nimages < 1)
      error->all(FLERR, "Pair style sph/korteweg: images = {} must be a positive integer",
                 arg[iarg + 1]);
    return 2;
  }
  if (kw == "split") {
    a.need(iarg, 1, "split");
    split_flag = utils::logical(FLERR, arg[iarg + 1], false, lmp);
    return 2;
  }
  return 0;
}

// the required keywords, the defaults that depend on other values, the
// combinations, the multi-image buffers and the viscosity law
void PairSPHKorteweg::settings_finish(SettingsArgs &a)
{
  if (sigma < 0.0) error->all(FLERR, "Pair style sph/korteweg: missing 'sigma' keyword");
  if (kappa < 0.0) error->all(FLERR, "Pair style sph/korteweg: missing 'kappa' keyword");
  if (!a.have_fe)
    error->all(FLERR, "Pair style sph/korteweg: missing 'fe doublewell A rho_v rho_l' "
                      "(or 'fe vdw kT a b')");
  if (!a.have_cutoff) cut_global = 3.0 * sigma;
  if (nimages > 1 && !split_flag)
    error->all(FLERR, "Pair style sph/korteweg: 'images {}' needs 'split yes' (the per-image "
                      "outputs are the split forces)", nimages);
  if (nimages > 1 && kT > 0.0)
    error->all(FLERR, "Pair style sph/korteweg: 'images {}' evaluates images at fixed "
                      "positions and has no noise: drop 'temp'", nimages);
  delete[] eimage;
  eimage = nullptr;
  if (nimages > 1) {
    eimage = new double[nimages];
    for (int k = 0; k < nimages; k++) eimage[k] = 0.0;
  }
  nactive = 0.0;    // until set through extract("nactive"): the ordinary one-image call
  if (!(cut_global > sigma))
    error->all(FLERR, "Pair style sph/korteweg: cutoff = {} must be larger than sigma = {}",
               cut_global, sigma);
  if (kT > 0.0 && !friction_flag)
    error->all(FLERR, "Pair style sph/korteweg: noise (k_B T = {}) needs friction: add 'eta'", kT);

  if (friction_flag) {
    // etarho not given: the double well's rho_v, rho_l; with vdw only one viscosity
    if (!a.have_etarho) {
      if (fe.model == Model::DOUBLEWELL) {
        a.er1 = fe.rv;
        a.er2 = fe.rl;
      } else if (a.eta1 != a.eta2)
        error->all(FLERR, "Pair style sph/korteweg: with 'fe vdw' and eta {} != {} give the "
                          "densities of the two viscosities with 'etarho r1 r2'",
                   a.eta1, a.eta2);
      else {
        a.er1 = 0.0;
        a.er2 = 1.0;
      }
    }
    visc.eta1 = a.eta1;
    visc.eta2 = a.eta2;
    visc.r1 = a.er1;
    visc.r2 = a.er2;
    visc.etamin = a.eta1 < a.eta2 ? a.eta1 : a.eta2;
  }
  warned_energy = warned_min = warned_cut = 0;
}

/* ---------------------------------------------------------------------- */

void PairSPHKorteweg::allocate()
{
  allocated = 1;
  const int n = atom->ntypes + 1;
  memory->create(setflag, n, n, "pair:setflag");
  memory->create(cutsq, n, n, "pair:cutsq");
  memory->create(solidflag, n, "pair:solidflag");
  memory->create(epsw, n, n, "pair:epsw");
  memory->create(wallset, n, n, "pair:wallset");
  for (int i = 0; i < n; i++) {
    solidflag[i] = 0;
    for (int j = 0; j < n; j++) {
      setflag[i][j] = 0;
      epsw[i][j] = 0.0;
      wallset[i][j] = 0;
    }
  }
}

/* ----------------------------------------------------------------------
   pair_coeff I J                 the types (pairs) this style covers, fluid by default
   pair_coeff I I solid           types I are solid (wall particles, frozen by the user)
   pair_coeff I I solid mirror    the same, standing for mirror images of fluid atoms
                                  (the penalty 'stabilize' counts them as fluid)
   pair_coeff I J wall eps_w      the wetting strength of the fluid-solid pairs I J
   (I, J may be ranges or * as in every LAMMPS pair style; the bulk parameters are
   those of pair_style; a fluid-solid pair without 'wall' has eps_w = 0)
------------------------------------------------------------------------- */

void PairSPHKorteweg::coeff(int narg, char **arg)
{
  const char *usage = "use 'pair_coeff I J', 'pair_coeff I I solid [mirror]' or 'pair_coeff I J wall eps_w'";
  if (narg < 2) error->all(FLERR, "Pair style sph/korteweg: pair_coeff needs two types ({})", usage);
  int role = 0;    // 0: plain, 1: solid, 2: wall
  int solidkind = 1;    // 1: solid, 2: solid mirror
  double eps = 0.0;
  if (narg > 2) {
    const std::string kw = arg[2];
    if (kw == "solid") {
      if (narg == 4 && std::string(arg[3]) == "mirror")
        solidkind = 2;
      else if (narg != 3)
        error->all(FLERR, "Pair style sph/korteweg: 'pair_coeff {} {} solid' takes no value or "
                          "'mirror', got '{}'", arg[0], arg[1], arg[3]);
      role = 1;
    } else if (kw == "wall") {
      if (narg != 4)
        error->all(FLERR, "Pair style sph/korteweg: 'pair_coeff {} {} wall eps_w' takes one value, "
                          "got {}", arg[0], arg[1], narg - 3);
      eps = utils::numeric(FLERR, arg[3], false, lmp);
      if (!std::isfinite(eps))
        error->all(FLERR, "Pair style sph/korteweg: wall eps_w = {} must be a finite number", arg[3]);
      role = 2;
    } else
      error->all(FLERR, "Pair style sph/korteweg: unknown pair_coeff keyword '{}': pair_coeff I J "
                        "takes no other values than 'solid' or 'wall eps_w' ({}; all bulk "
                        "parameters are in pair_style)", kw, usage);
  }
  if (!allocated) allocate();
  int ilo, ihi, jlo, jhi;
  utils::bounds(FLERR, arg[0], 1, atom->ntypes, ilo, ihi, error);
  utils::bounds(FLERR, arg[1], 1, atom->ntypes, jlo, jhi, error);
  if (role == 1 && (ilo != jlo || ihi != jhi))
    error->all(FLERR, "Pair style sph/korteweg: 'solid' declares types: give the same types twice, "
                      "'pair_coeff I I solid' (got {} {})", arg[0], arg[1]);
  if (role == 1)
    for (int i = ilo; i <= ihi; i++) solidflag[i] = solidkind;
  int count = 0;
  for (int i = ilo; i <= ihi; i++)
    for (int j = (jlo > i ? jlo : i); j <= jhi; j++) {
      setflag[i][j] = 1;
      if (role == 2) {
        epsw[i][j] = epsw[j][i] = eps;
        wallset[i][j] = wallset[j][i] = 1;
      }
      count++;
    }
  if (count == 0) error->all(FLERR, "Pair style sph/korteweg: pair_coeff {} {} sets no pair", arg[0], arg[1]);
  make_storage();
}

/* ----------------------------------------------------------------------
   walls: the per-type tables of the loops, and the checks of the wall settings
------------------------------------------------------------------------- */

void PairSPHKorteweg::init_walls()
{
  const int nt = atom->ntypes, nt1 = nt + 1;
  solid_t.assign(nt1, 0);
  epst.assign((size_t) nt1 * nt1, 0.0);
  wall_flag = 0;
  if (!allocated) return;
  for (int t = 1; t <= nt; t++)
    if (solidflag[t]) {
      solid_t[t] = solidflag[t];    // 1: solid, 2: mirror images
      wall_flag = 1;
    }
  for (int i = 1; i <= nt; i++)
    for (int j = i; j <= nt; j++) {
      if (!wallset[i][j]) continue;
      if ((solidflag[i] != 0) == (solidflag[j] != 0))
        error->all(FLERR, "Pair style sph/korteweg: 'pair_coeff {} {} wall {}' needs one fluid and "
                          "one solid type, but types {} and {} are both {} (declare the wall type "
                          "with 'pair_coeff J J solid')", i, j, epsw[i][j], i, j,
                   solidflag[i] ? "solid" : "fluid");
      epst[i * nt1 + j] = epst[j * nt1 + i] = epsw[i][j];
    }
}

/* ---------------------------------------------------------------------- */

void PairSPHKorteweg::init_style()
{
  if (!atom->rmass_flag && !atom->mass_setflag)
    error->all(FLERR, "Pair style sph/korteweg needs masses: per-atom rmass (e.g. "
                      "'fix ID all property/atom rmass ghost yes') or per-type masses");
  if (!atom->rmass_flag) {
    for (int t = 1; t <= atom->ntypes; t++)
      if (!atom->mass_setflag[t])
        error->all(FLERR, "Pair style sph/korteweg: the mass of type {} is not set", t);
  }
  if (friction_flag && !comm->ghost_velocity)
    error->all(FLERR, "Pair style sph/korteweg with friction (eta) needs ghost velocities: "
                      "add 'comm_modify vel yes'");
  const int minimizing = update->whichflag == 2;
  if (kT > 0.0 && !minimizing && update->dt <= 0.0)
    error->all(FLERR, "Pair style sph/korteweg: noise needs a positive timestep, got {}",
               update->dt);
  if (kT > 0.0 && !minimizing && update->integrate_style &&
      utils::strmatch(update->integrate_style, "^respa"))
    error->all(FLERR, "Pair style sph/korteweg: the pair noise (temp) needs run_style verlet "
                      "(its amplitude uses the outer timestep)");
  if (comm->me == 0 && (offset_flag || tail_flag))
    error->warning(FLERR, "Pair style sph/korteweg: pair_modify shift and tail have no effect");

  init_walls();
  pairuse_n = atom->ntypes + 1;
  pairuse.assign((size_t) pairuse_n * pairuse_n, 0);    // set by init_one
  all_pairs = -1;
  if (temp_T >= 0.0) kT = force->boltz * temp_T;    // 'temp T': units of the run
  if (kT > 0.0 && !std::isfinite(std::sqrt(2.0 * kT)))
    error->all(FLERR, "Pair style sph/korteweg: noise temperature k_B T = {} is not finite", kT);

  const int dim = domain->dimension;
  kern.init(dim, sigma, cut_global, taper_flag);
  wnorm = kern.c;
  w0 = kern.w(0.0);
  inv_s2 = 1.0 / (sigma * sigma);
  cutsq_global = cut_global * cut_global;

  make_storage();
  energy_warnings();
  neighbor->add_request(this);
}

/* ----------------------------------------------------------------------
   one-time warnings for settings that cannot conserve the energy
------------------------------------------------------------------------- */

void PairSPHKorteweg::energy_warnings()
{
  if (comm->me != 0) return;
  if (cut_global < 2.0 * sigma && !warned_cut) {
    error->warning(FLERR,
                   "Pair style sph/korteweg: cutoff {} is below 2 sigma = {}: the kernel is cut "
                   "where it still has {:.3g} of its peak, so the sums are a poor quadrature of "
                   "the continuum (its moments and normalization are off; the pyworkflow scene "
                   "checks refuse such a cutoff); use cutoff >= 2 sigma (default 3 sigma)",
                   cut_global, 2.0 * sigma, std::exp(-cut_global * cut_global / (sigma * sigma)));
    warned_cut = 1;
  }
  const int minimizing = update->whichflag == 2;
  if (minimizing && friction_flag && !warned_min) {
    error->warning(FLERR, "Pair style sph/korteweg: friction{} off during minimization (the "
                          "minimizer needs the gradient of the energy F_h)",
                   kT > 0.0 ? " and noise are" : " is");
    warned_min = 1;
  }
  if (taper_flag || minimizing || warned_energy) return;
  int integrating = 0;
  for (auto &ifix : modify->get_fix_list())
    if (ifix->time_integrate) integrating = 1;
  if (!integrating) return;
  const double q2 = cut_global * cut_global / (sigma * sigma);
  error->warning(FLERR,
                 "Pair style sph/korteweg: the cut Gaussian kernel jumps by {:.3g} of its peak "
                 "at the cutoff, so F_h + kinetic energy is not conserved in dynamics (a drift "
                 "that does not shrink with the timestep); 'kernel tapered' conserves it",
                 std::exp(-q2));
  warned_energy = 1;
}

/* ---------------------------------------------------------------------- */

double PairSPHKorteweg::init_one(int i, int j)
{
  // called for the type pairs the style covers (all of them alone; under pair hybrid
  // those mapped to it, not those set to 'none')
  if (i < pairuse_n && j < pairuse_n) pairuse[i * pairuse_n + j] = pairuse[j * pairuse_n + i] = 1;
  return cut_global;
}

/* ----------------------------------------------------------------------
   restart: the pair_style settings and which type pairs are set
------------------------------------------------------------------------- */

void PairSPHKorteweg::write_restart(FILE *fp)
{
  write_restart_settings(fp);
  for (int i = 1; i <= atom->ntypes; i++)
    for (int j = i; j <= atom->ntypes; j++) fwrite(&setflag[i][j], sizeof(int), 1, fp);
  // layout 4: the wall settings
  for (int i = 1; i <= atom->ntypes; i++) fwrite(&solidflag[i], sizeof(int), 1, fp);
  for (int i = 1; i <= atom->ntypes; i++)
    for (int j = i; j <= atom->ntypes; j++) {
      fwrite(&wallset[i][j], sizeof(int), 1, fp);
      fwrite(&epsw[i][j], sizeof(double), 1, fp);
    }
}

void PairSPHKorteweg::read_restart(FILE *fp)
{
  read_restart_settings(fp);
  allocate();
  const int me = comm->me;
  for (int i = 1; i <= atom->ntypes; i++)
    for (int j = i; j <= atom->ntypes; j++) {
      if (me == 0) utils::sfread(FLERR, &setflag[i][j], sizeof(int), 1, fp, nullptr, error);
      MPI_Bcast(&setflag[i][j], 1, MPI_INT, 0, world);
    }
  if (restart_layout >= 4) {
    for (int i = 1; i <= atom->ntypes; i++) {
      if (me == 0) utils::sfread(FLERR, &solidflag[i], sizeof(int), 1, fp, nullptr, error);
      MPI_Bcast(&solidflag[i], 1, MPI_INT, 0, world);
    }
    for (int i = 1; i <= atom->ntypes; i++)
      for (int j = i; j <= atom->ntypes; j++) {
        if (me == 0) {
          utils::sfread(FLERR, &wallset[i][j], sizeof(int), 1, fp, nullptr, error);
          utils::sfread(FLERR, &epsw[i][j], sizeof(double), 1, fp, nullptr, error);
        }
        MPI_Bcast(&wallset[i][j], 1, MPI_INT, 0, world);
        MPI_Bcast(&epsw[i][j], 1, MPI_DOUBLE, 0, world);
        wallset[j][i] = wallset[i][j];
        epsw[j][i] = epsw[i][j];
      }
  }
  make_storage();
}

void PairSPHKorteweg::write_restart_settings(FILE *fp)
{
  // layout version, then the doubles and the ints in a fixed order
  // 2: + stabilize (d[13]); 3: + temp T, noise epoch and step; 4: + the wall settings
  // (after the setflags, write_restart)
  const int version = 4;
  const double d[14] = {sigma, kappa, cut_global, fe.A,      fe.rv,     fe.rl, fe.kT,
                        fe.a,  fe.b,  kT,         visc.eta1, visc.eta2, pb,    stab};
  const double dv[3] = {visc.r1, visc.r2, visc.etamin};
  const int n[6] = {static_cast<int>(fe.model), friction_flag, seed, split_flag, taper_flag,
                    noise_uniform};
  fwrite(&version, sizeof(int), 1, fp);
  fwrite(d, sizeof(double), 14, fp);
  fwrite(dv, sizeof(double), 3, fp);
  fwrite(n, sizeof(int), 6, fp);
  fwrite(&offset_flag, sizeof(int), 1, fp);
  fwrite(&tail_flag, sizeof(int), 1, fp);
  fwrite(&temp_T, sizeof(double), 1, fp);
  fwrite(&noise_epoch, sizeof(int), 1, fp);
  fwrite(&noise_last, sizeof(bigint), 1, fp);
}

void PairSPHKorteweg::read_restart_settings(FILE *fp)
{
  int version = 0;
  double d[14], dv[3];
  int n[6];
  d[13] = 0.0;    // layout 1 (0.1, 0.2) has no 'stabilize'
  double tT = -1.0;    // layouts 1, 2: kT was given as an energy (today's 'kt')
  int epoch = 0;
  bigint last = -1;
  if (comm->me == 0) {
    utils::sfread(FLERR, &version, sizeof(int), 1, fp, nullptr, error);
    if (version < 1 || version > 4)
      error->one(FLERR, "Pair sph/korteweg: restart settings of layout {} not understood",
                 version);
    utils::sfread(FLERR, d, sizeof(double), version == 1 ? 13 : 14, fp, nullptr, error);
    utils::sfread(FLERR, dv, sizeof(double), 3, fp, nullptr, error);
    utils::sfread(FLERR, n, sizeof(int), 6, fp, nullptr, error);
    utils::sfread(FLERR, &offset_flag, sizeof(int), 1, fp, nullptr, error);
    utils::sfread(FLERR, &tail_flag, sizeof(int), 1, fp, nullptr, error);
    if (version >= 3) {
      utils::sfread(FLERR, &tT, sizeof(double), 1, fp, nullptr, error);
      utils::sfread(FLERR, &epoch, sizeof(int), 1, fp, nullptr, error);
      utils::sfread(FLERR, &last, sizeof(bigint), 1, fp, nullptr, error);
    }
  }
  MPI_Bcast(&version, 1, MPI_INT, 0, world);
  restart_layout = version;
  MPI_Bcast(&tT, 1, MPI_DOUBLE, 0, world);
  MPI_Bcast(&epoch, 1, MPI_INT, 0, world);
  MPI_Bcast(&last, 1, MPI_LMP_BIGINT, 0, world);
  temp_T = tT;
  noise_epoch = epoch;
  noise_last = last;
  warned_epoch = 0;
  MPI_Bcast(d, 14, MPI_DOUBLE, 0, world);
  MPI_Bcast(dv, 3, MPI_DOUBLE, 0, world);
  MPI_Bcast(n, 6, MPI_INT, 0, world);
  MPI_Bcast(&offset_flag, 1, MPI_INT, 0, world);
  MPI_Bcast(&tail_flag, 1, MPI_INT, 0, world);
  sigma = d[0];
  kappa = d[1];
  cut_global = d[2];
  fe = FreeEnergy();
  fe.A = d[3];
  fe.rv = d[4];
  fe.rl = d[5];
  fe.kT = d[6];
  fe.a = d[7];
  fe.b = d[8];
  kT = d[9];
  visc.eta1 = d[10];
  visc.eta2 = d[11];
  pb = d[12];
  stab = d[13];
  visc.r1 = dv[0];
  visc.r2 = dv[1];
  visc.etamin = dv[2];
  if (n[0] != static_cast<int>(Model::DOUBLEWELL) && n[0] != static_cast<int>(Model::VDW))
    error->all(FLERR, "Pair sph/korteweg: restart settings name free-energy model {}, not one "
                      "of this version", n[0]);
  fe.model = static_cast<Model>(n[0]);
  friction_flag = n[1];
  seed = n[2];
  split_flag = n[3];
  taper_flag = n[4];
  noise_uniform = n[5];    // 0 in files of 0.1 (Box-Muller noise then)
  warned_energy = warned_min = warned_cut = 0;
}

/* ----------------------------------------------------------------------
   data files and write_coeff: the type pairs this style covers, no values
   (read_data then issues 'pair_coeff I I' / 'pair_coeff I J')
------------------------------------------------------------------------- */

void PairSPHKorteweg::write_data(FILE *fp)
{
  for (int i = 1; i <= atom->ntypes; i++)
    fprintf(fp, solidflag[i] == 2 ? "%d solid mirror\n" : solidflag[i] ? "%d solid\n" : "%d\n", i);
}

void PairSPHKorteweg::write_data_all(FILE *fp)
{
  for (int i = 1; i <= atom->ntypes; i++)
    for (int j = i; j <= atom->ntypes; j++) {
      if (i == j && solidflag[i])
        fprintf(fp, solidflag[i] == 2 ? "%d %d solid mirror\n" : "%d %d solid\n", i, j);
      else if (wallset[i][j])
        fprintf(fp, "%d %d wall %.17g\n", i, j, epsw[i][j]);
      else
        fprintf(fp, "%d %d\n", i, j);
    }
}

/* ---------------------------------------------------------------------- */

int PairSPHKorteweg::pack_forward_comm(int n, int *list, double *buf, int /*pbc_flag*/,
                                       int * /*pbc*/)
{
  int m = 0;
  if (comm_stage == COMM_MASS) {
    for (int k = 0; k < n; k++) buf[m++] = mass[list[k]];
  } else if (comm_stage == COMM_VEL) {
    double **v = atom->v;
    for (int k = 0; k < n; k++) {
      const int j = list[k];
      buf[m++] = v[j][0];
      buf[m++] = v[j][1];
      buf[m++] = v[j][2];
    }
  } else {
    for (int k = 0; k < n; k++) {
      const int j = list[k];
      buf[m++] = acoef[j];
      buf[m++] = hvec[j][0];
      buf[m++] = hvec[j][1];
      buf[m++] = hvec[j][2];
      buf[m++] = rho[j];
      if (stab > 0.0) buf[m++] = bcoef[j];
      if (stab > 0.0 && wall_flag) buf[m++] = stabc[j];
    }
  }
  return m;
}

void PairSPHKorteweg::unpack_forward_comm(int n, int first, double *buf)
{
  int m = 0;
  const int last = first + n;
  if (comm_stage == COMM_MASS) {
    for (int i = first; i < last; i++) mass[i] = buf[m++];
  } else if (comm_stage == COMM_VEL) {
    double **v = atom->v;
    for (int i = first; i < last; i++) {
      v[i][0] = buf[m++];
      v[i][1] = buf[m++];
      v[i][2] = buf[m++];
    }
  } else {
    double *arho = atom->rho_flag ? atom->rho : nullptr;
    for (int i = first; i < last; i++) {
      acoef[i] = buf[m++];
      hvec[i][0] = buf[m++];
      hvec[i][1] = buf[m++];
      hvec[i][2] = buf[m++];
      rho[i] = buf[m++];
      if (stab > 0.0) bcoef[i] = buf[m++];
      if (stab > 0.0 && wall_flag) stabc[i] = buf[m++];
      if (friction_flag) eta_at[i] = visc.eval(rho[i]);
      if (arho) arho[i] = rho[i];
    }
  }
}

int PairSPHKorteweg::pack_reverse_comm(int n, int first, double *buf)
{
  int m = 0;
  const int last = first + n;
  if (comm_stage == COMM_DENS) {
    for (int i = first; i < last; i++) {
      buf[m++] = rho[i];
      buf[m++] = grad[i][0];
      buf[m++] = grad[i][1];
      buf[m++] = grad[i][2];
    }
  } else if (comm_stage == COMM_NUMD) {
    for (int i = first; i < last; i++) buf[m++] = numd[i];
  } else if (comm_stage == COMM_PSI) {
    for (int i = first; i < last; i++) buf[m++] = psiw[i];
  } else {
    for (int i = first; i < last; i++) {
      buf[m++] = fcons[i][0];
      buf[m++] = fcons[i][1];
      buf[m++] = fcons[i][2];
      buf[m++] = ffric[i][0];
      buf[m++] = ffric[i][1];
      buf[m++] = ffric[i][2];
      buf[m++] = mu[i];
    }
  }
  return m;
}

void PairSPHKorteweg::unpack_reverse_comm(int n, int *list, double *buf)
{
  int m = 0;
  if (comm_stage == COMM_DENS) {
    for (int k = 0; k < n; k++) {
      const int j = list[k];
      rho[j] += buf[m++];
      grad[j][0] += buf[m++];
      grad[j][1] += buf[m++];
      grad[j][2] += buf[m++];
    }
  } else if (comm_stage == COMM_NUMD) {
    for (int k = 0; k < n; k++) numd[list[k]] += buf[m++];
  } else if (comm_stage == COMM_PSI) {
    for (int k = 0; k < n; k++) psiw[list[k]] += buf[m++];
  } else {
    for (int k = 0; k < n; k++) {
      const int j = list[k];
      fcons[j][0] += buf[m++];
      fcons[j][1] += buf[m++];
      fcons[j][2] += buf[m++];
      ffric[j][0] += buf[m++];
      ffric[j][1] += buf[m++];
      ffric[j][2] += buf[m++];
      mu[j] += buf[m++];
    }
  }
}

/* ---------------------------------------------------------------------- */

double PairSPHKorteweg::memory_usage()
{
  return (double) nmax * 15 * sizeof(double) +
      (double) maxpair * (sizeof(int) + sizeof(double)) +
      (double) maxfirst * 2 * sizeof(bigint) +
      (double) NPER * nall_alloc * nthr_alloc * sizeof(double) + Pair::memory_usage();
}

/* ---------------------------------------------------------------------- */

void *PairSPHKorteweg::extract(const char *str, int &dim)
{
  dim = 0;
  if (strcmp(str, "sigma") == 0) return (void *) &sigma;
  if (strcmp(str, "kappa") == 0) return (void *) &kappa;
  if (strcmp(str, "cutoff") == 0) return (void *) &cut_global;
  if (strcmp(str, "wnorm") == 0) return (void *) &wnorm;
  if (strcmp(str, "pb") == 0) return (void *) &pb;
  if (strcmp(str, "stabilize") == 0) return (void *) &stab;
  if (strcmp(str, "nactive") == 0) return (void *) &nactive;    // writable: images to evaluate
  if (strcmp(str, "eimage") == 0 && eimage) return (void *) eimage;    // K energies (F_h)
  return nullptr;
}

// per-atom arrays for fix pair (e.g. 'fix ID all pair 1 sph/korteweg rho 0')
void *PairSPHKorteweg::extract_peratom(const char *str, int &ncol)
{
  if (strcmp(str, "rho") == 0) {
    ncol = 0;
    return (void *) rho;
  }
  if (strcmp(str, "grad_rho") == 0) {
    ncol = 3;
    return (void *) grad;
  }
  if (strcmp(str, "mass") == 0) {
    ncol = 0;
    return (void *) mass;
  }
  if (split_flag && strcmp(str, "f_conservative") == 0) {
    ncol = 3;
    return (void *) fcons;
  }
  if (split_flag && strcmp(str, "f_friction") == 0) {
    ncol = 3;
    return (void *) ffric;
  }
  if (split_flag && strcmp(str, "mu") == 0) {
    ncol = 0;
    return (void *) mu;
  }
  return nullptr;
}
