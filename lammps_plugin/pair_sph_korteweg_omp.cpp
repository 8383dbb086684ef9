/* ----------------------------------------------------------------------
   pair_style sph/korteweg/omp

   sph/korteweg (pair_sph_korteweg.cpp) with its pass driver on comm->nthreads
   OpenMP threads (set by 'package omp N' or '-sf omp -pk omp N'): each pass runs
   the shared range kernels on a static partition of the neighbor list, thread 0
   into the style's own arrays, threads 1.. into private buffers summed in a fixed
   order afterwards, so a run is deterministic for a given thread count and agrees
   with the serial style (the same driver on one thread) to round-off.
   Communication stays on the main thread.  The multi-image mode runs on one thread.

   Forces of other /omp styles: with the OPENMP package, atom->f holds one slice
   of nlocal+nghost rows per thread and the last /omp style of a step sums them.
   This style sums its own contributions into slice 0, and also folds slices
   1.. into slice 0 (and zeroes them), so the forces of /omp styles computed
   before it under pair hybrid are kept whichever style is last.
------------------------------------------------------------------------- */

#include "pair_sph_korteweg_omp.h"

#include "comm.h"
#include "error.h"
#include "modify.h"

using namespace LAMMPS_NS;

/* ---------------------------------------------------------------------- */

PairSPHKortewegOMP::PairSPHKortewegOMP(LAMMPS *lmp) : PairSPHKorteweg(lmp)
{
  respa_enable = 0;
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

int PairSPHKortewegOMP::pass_threads() const
{
#if defined(_OPENMP)
  return comm->nthreads > 0 ? comm->nthreads : 1;
#else
  return 1;
#endif
}
