/* -*- c++ -*- ----------------------------------------------------------
   pair_style sph/korteweg: Korteweg SPH free-energy force (exact gradient of the
   discrete free energy F_h), SDPD-type pair friction and pair noise.
   Documentation: lammps_plugin/doc/pair_sph_korteweg.md
------------------------------------------------------------------------- */

#ifndef LMP_PAIR_SPH_KORTEWEG_H
#define LMP_PAIR_SPH_KORTEWEG_H

#include "pair.h"
#include "sph_models.h"

#include <vector>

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

  void write_restart(FILE *) override;
  void read_restart(FILE *) override;
  void write_restart_settings(FILE *) override;
  void read_restart_settings(FILE *) override;
  void write_data(FILE *) override;
  void write_data_all(FILE *) override;

  int pack_forward_comm(int, int *, double *, int, int *) override;
  void unpack_forward_comm(int, int, double *) override;
  int pack_reverse_comm(int, int, double *) override;
  void unpack_reverse_comm(int, int *, double *) override;

  double memory_usage() override;
  void *extract(const char *, int &) override;
  void *extract_peratom(const char *, int &) override;

  // where one thread (or the serial style) accumulates its contributions
  struct Accum {
    double *rho;              // pass 1: density
    double (*grad)[3];        // pass 1: density gradient
    double (*f)[3];           // pass 2: force
    double (*fc)[3];          // split: conservative force
    double (*ff)[3];          // split: friction force
    double *mu;               // split: dF_h/dm
    double (*vatom)[6];       // per-atom virial (or nullptr)
    double virial[6];         // global virial
  };

 protected:
  // parameters (pair_style arguments)
  double sigma, kappa, cut_global;
  SPHK::FreeEnergy fe;
  SPHK::Viscosity visc;
  int friction_flag;     // eta given
  double kT;             // noise temperature as an energy, k_B T (0: no noise)
  double temp_T;         // 'temp T': the temperature (k_B T = force->boltz T); < 0 with 'kt'
  int seed;
  int noise_epoch;       // backward timestep resets seen (reset_timestep): mixed into the
                         // noise key so that a reused step number draws fresh numbers
  bigint noise_last;     // the last step at which noise was drawn (-1: none yet)
  int warned_epoch;
  int split_flag;        // keep F^C, friction and mu in separate per-atom arrays
  int taper_flag;        // kernel tapered (C^2 at the cutoff) instead of the cut Gaussian
  int noise_uniform;     // pair noise from uniform numbers (default) or Box-Muller ('noise gaussian')
  double pb;             // background pressure P0 added to p (f -> f - P0)
  double stab;           // 'stabilize eps': grid-scale mass penalty (eps/2) sum D_i^2/n_i
  int nimages;           // 'images K': K images (mass, velocity columns) per force call

  // multi-image mode (images K > 1, at fixed positions): per-atom columns
  // d2_sphk_mimg (K) and d2_sphk_vimg (3K) in, d2_sphk_fcimg (3K), d2_sphk_ffimg (3K),
  // d2_sphk_muimg (K) out; eimage[k] = F_h of image k; the first nactive images are
  // evaluated (library interface: extract("nactive"), a double, 1 <= nactive <= K;
  // 0, the default, is the ordinary call on rmass and v)
  double **mimg, **vimg, **fcimg, **ffimg, **muimg;
  double *eimage;
  double nactive;
  double energy_last;    // F_h of this rank's atoms from the last compute_serial_passes
  int own_image_fix;
  int reuse_pairs;       // density_range reads pair_j / pair_w of the previous image

  // derived
  SPHK::Kernel kern;
  double wnorm, w0, inv_s2, cutsq_global;    // kernel constant c, W(0), 1/sigma^2, rc^2
  int warned_energy, warned_min, warned_cut;

  // type pairs this style covers: init_one(i, j) is called for exactly those (pair
  // hybrid leaves out 'pair_coeff I J none'); pass 1 skips the others when any exist
  std::vector<char> pairuse;
  int pairuse_n;    // ntypes + 1 (row length of pairuse)
  int all_pairs;    // -1: not yet known for this run; 1: every listed pair is covered
  void check_type_pairs();
  void noise_step();
  uint64_t noise_seed() const;

  // pair-owned per-atom work arrays (local + ghost), sized atom->nmax as in pair eam
  int nmax;
  double *mass;       // m_i (rmass, or the per-type mass)
  double *rho;        // density rho_i
  double **grad;      // density gradient g_i
  double *acoef;      // a_i = m_i (p + P0 - kappa |g|^2/2) / rho_i^2  (- eps D_i/n_i)
  double **hvec;      // h_i = kappa m_i g_i / rho_i
  double *eta_at;     // eta(rho_i)
  double *mudir;      // explicit part of dF_h/dm_i: (f - P0 + kappa |g|^2/2)/rho (+ eps D_i)
  double *numd;       // 'stabilize': number density n_i = sum_j W(r_ij)
  double *bcoef;      // 'stabilize': b_i = eps (D_i m_i/n_i - D_i^2/(2 n_i^2))

  // output per-atom arrays readable by name (d_sphk_rho, d2_sphk_fc, d2_sphk_ff,
  // d_sphk_mu): custom properties of internal fix property/atom instances, so that
  // LAMMPS grows, sorts and migrates them with the atoms
  double *rho_out;
  double **fcons;     // split: conservative force F^C
  double **ffric;     // split: friction force -(R v)
  double *mu;         // split: dF_h/dm_i (chemical potential per unit mass)
  int own_rho_fix, own_split_fix;

  // pairs within the cutoff found by pass 1, reused by pass 2: for the ii-th atom
  // of the list, pair_j[k] and its kernel value pair_w[k] for
  // pair_first[ii] <= k < pair_last[ii]  (pair_first = prefix sum of numneigh)
  bigint maxpair;
  int maxfirst;
  int *pair_j;
  double *pair_w;
  bigint *pair_first, *pair_last;

  int comm_stage;    // which quantities pack/unpack move
  enum { COMM_MASS, COMM_DENS, COMM_COEF, COMM_SPLIT, COMM_VEL, COMM_NUMD };
  int ncoef() const { return stab > 0.0 ? 6 : 5; }    // values per atom of COMM_COEF

  void allocate();
  void make_storage();
  void grow_peratom();
  void fill_masses();
  void prepare_pairs();
  void zero_outputs(int n);
  void check_densities();
  void number_density();
  void coefficients_range(int iifrom, int iito, double &energy);
  void density_range(int iifrom, int iito, Accum &acc);
  void compute_serial_passes();
  void compute_images();
  void dispatch_force(int iifrom, int iito, Accum &acc);
  void energy_warnings();

  template <int EVTALLY, int NEWTON, int FRMODE, int SPLIT, int STAB>
  void force_range(int iifrom, int iito, Accum &acc);
};

}    // namespace LAMMPS_NS

#endif
