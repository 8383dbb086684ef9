/* -*- c++ -*- ----------------------------------------------------------
   pair_style sph/korteweg/omp: the OpenMP variant of sph/korteweg
   (the same passes on per-thread ranges of the neighbor list).
   Documentation: lammps_plugin/doc/pair_sph_korteweg.md ("Accelerator variant")
------------------------------------------------------------------------- */

#ifndef LMP_PAIR_SPH_KORTEWEG_OMP_H
#define LMP_PAIR_SPH_KORTEWEG_OMP_H

#include "pair_sph_korteweg.h"

namespace LAMMPS_NS {

class PairSPHKortewegOMP : public PairSPHKorteweg {
 public:
  PairSPHKortewegOMP(class LAMMPS *);
  ~PairSPHKortewegOMP() override;

  void compute(int, int) override;
  void init_style() override;
  double memory_usage() override;

 protected:
  // per-thread accumulators of threads 1..nthreads-1 (thread 0 writes the real arrays);
  // forces go to the thread slices of atom->f as in the OPENMP package
  int nthr_alloc;
  bigint nall_alloc;
  double *thr_buf;    // per thread: rho, grad[3], fc[3], ff[3], mu, vatom[6]

  void grow_thread_buffers(int nthreads, int nall);
};

}    // namespace LAMMPS_NS

#endif
