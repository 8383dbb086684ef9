/* -*- c++ -*- ----------------------------------------------------------
   fix shear/forcing: the extra potential of eq. (17) of the seed (half-Gaussian
   bumps in two layers), applied as the body force -m grad(phi) of its smooth
   parts (the Heaviside switches are not differentiated).
   Documentation: lammps_plugin/doc/fix_shear_forcing.md
------------------------------------------------------------------------- */

#ifndef LMP_FIX_SHEAR_FORCING_H
#define LMP_FIX_SHEAR_FORCING_H

#include "fix.h"

namespace LAMMPS_NS {

class FixShearForcing : public Fix {
 public:
  FixShearForcing(class LAMMPS *, int, char **);
  ~FixShearForcing() override;

  int setmask() override;
  void init() override;
  void setup(int) override;
  void min_setup(int) override;
  void post_force(int) override;
  void min_post_force(int) override;
  double compute_scalar() override;
  double compute_vector(int) override;
  void *extract(const char *, int &) override;
  void grow_arrays(int) override;
  void copy_arrays(int, int, int) override;
  int pack_exchange(int, double *) override;
  int unpack_exchange(int, double *) override;
  double memory_usage() override;

  // phi(x, y) per unit mass and its smooth gradient (dphi/dx, dphi/dy), at a
  // position given relative to boxlo (any value: it is wrapped into the box)
  void potential(double x, double y, double &phi, double &dphidx, double &dphidy) const;

 protected:
  double c, eps1, eps2;
  int nx;

  // box in use by the last call (set in check_box)
  double xprd, yprd;

  double esum[5];        // energy, Fx, Fy, Fz, power (this rank)
  double esum_all[5];    // summed over ranks
  int sum_flag;          // esum_all is up to date

  // per-atom output of the last call: phi (energy/mass), Fx, Fy, Fz (force)
  double **peratom;

  void check_box();
};

}    // namespace LAMMPS_NS

#endif
