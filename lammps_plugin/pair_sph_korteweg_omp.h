/* -*- c++ -*- ----------------------------------------------------------
   pair_style sph/korteweg/omp: the OpenMP variant of sph/korteweg
   (the style's pass driver on comm->nthreads threads).
   Documentation: lammps_plugin/doc/pair_sph_korteweg.md ("Accelerator variant")
------------------------------------------------------------------------- */

#ifndef LMP_PAIR_SPH_KORTEWEG_OMP_H
#define LMP_PAIR_SPH_KORTEWEG_OMP_H

#include "pair_sph_korteweg.h"

namespace LAMMPS_NS {

class PairSPHKortewegOMP : public PairSPHKorteweg {
 public:
  PairSPHKortewegOMP(class LAMMPS *);

  void init_style() override;

 protected:
  int pass_threads() const override;
};

}    // namespace LAMMPS_NS

#endif
