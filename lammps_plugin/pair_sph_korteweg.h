/* -*- c++ -*- ----------------------------------------------------------
   pair_style sph/korteweg: Korteweg SPH free-energy force (exact gradient of the
   discrete free energy F_h), SDPD-type pair friction and pair noise.
   Documentation: lammps_plugin/doc/pair_sph_korteweg.md
------------------------------------------------------------------------- */

#ifndef LMP_PAIR_SPH_KORTEWEG_H
#define LMP_PAIR_SPH_KORTEWEG_H

#include "pair.h"
#include "sph_models.h"

namespace LAMMPS_NS {

class PairSPHKorteweg : public Pair {
 public:
  PairSPHKorteweg(class LAMMPS *);
  ~PairSPHKorteweg() override;

  void compute(int, int) override;
  void settings(int, char **) override;
  void coeff(int, char **) override;
  void init_style() override;
  double init_one(int, int) override;

  int pack_forward_comm(int, int *, double *, int, int *) override;
  void unpack_forward_comm(int, int, double *) override;
  int pack_reverse_comm(int, int, double *) override;
  void unpack_reverse_comm(int, int *, double *) override;

  double memory_usage() override;
  void *extract(const char *, int &) override;
  void *extract_peratom(const char *, int &) override;

 protected:
  // parameters
  double sigma, kappa, cut_global;
  SPHK::FreeEnergy fe;
  SPHK::Viscosity visc;
  int friction_flag;     // eta given
  double kT;             // noise temperature (0: no noise)
  int seed;
  int split_flag;        // keep F^C, friction and mu in separate per-atom arrays
  int taper_flag;        // kernel tapered (C^2 at the cutoff) instead of the cut Gaussian

  // derived
  SPHK::Kernel kern;
  double wnorm, w0, inv_s2, cutsq_global;    // kernel constant c, W(0), 1/sigma^2, rc^2

  // per-atom arrays (local + ghost)
  int nmax;
  int custom_nmax;    // allocated length of the custom atom arrays below
  double *rho;        // density rho_i
  double **grad;      // density gradient g_i
  double *acoef;      // a_i = m_i (p - kappa |g|^2/2) / rho_i^2
  double **hvec;      // h_i = kappa m_i g_i / rho_i
  double *eta_at;     // eta(rho_i)
  double *phi;        // m_i [f/rho + kappa |g|^2/(2 rho)]  (energy of atom i)
  double **fcons;     // split: conservative force F^C
  double **ffric;     // split: friction force -(R v)
  double *mu;         // split: dF_h/dm_i (chemical potential per unit mass)

  // pairs within the cutoff found by pass 1, reused by pass 2: for the ii-th atom
  // of the list, pair_j[k] and its kernel value pair_w[k] for
  // pair_first[ii] <= k < pair_first[ii + 1]
  int maxpair, maxfirst;
  int *pair_j;
  double *pair_w;
  int *pair_first;

  int comm_stage;    // which quantities pack/unpack move
  enum { COMM_MASS, COMM_DENS, COMM_COEF, COMM_SPLIT };

  void allocate();
  void grow_peratom();
  void density_pass();
  void coefficients(int eflag);

  template <int EVTALLY, int NEWTON, int FRICTION, int NOISE, int SPLIT> void force_pass();
};

}    // namespace LAMMPS_NS

#endif
