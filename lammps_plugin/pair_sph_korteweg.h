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

namespace SPHK {

// pass 2's inner loop, PairSPHKorteweg::force_range<EVTALLY, NEWTON, FRMODE, SPLIT, STAB>,
// is compiled for the terms in use: 2 x 2 x 3 x 2 x 2 = 48 variants, numbered by this
// one key (mixed radix, EVTALLY the most significant digit; the table of the
// instantiations, PairSPHKorteweg::ForceTable, is built from it)
enum FrictionMode { FR_NONE = 0, FR_FRICTION = 1, FR_NOISE = 2 };    // noise needs friction
constexpr int NFRMODE = 3;
constexpr int variant_key(int evtally, int newton, int frmode, int split, int stab)
{
  return (((evtally * 2 + newton) * NFRMODE + frmode) * 2 + split) * 2 + stab;
}
constexpr int NVARIANT = variant_key(1, 1, NFRMODE - 1, 1, 1) + 1;

}    // namespace SPHK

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

  // where one thread accumulates its contributions (thread 0: the style's own arrays;
  // threads 1..: their blocks of thr_buf)
  struct Accum {
    double *rho;              // pass 1: density
    double (*grad)[3];        // pass 1: density gradient
    double (*f)[3];           // pass 2: force
    double (*fc)[3];          // split: conservative force
    double (*ff)[3];          // split: friction force
    double *mu;               // split: dF_h/dm
    double (*vatom)[6];       // per-atom virial (or nullptr)
    double virial[6];         // pass 2: global virial
    double energy;            // coefficients: F_h of the thread's atoms
    double ewall;             // pass 2: wall energy eps_w m_i m_s W of the thread's pairs
  };

 protected:
  // parameters (pair_style arguments; their defaults: set_defaults)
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
  double **mimg = nullptr, **vimg = nullptr, **fcimg = nullptr, **ffimg = nullptr,
         **muimg = nullptr;
  double *eimage = nullptr;
  double nactive = 0.0;
  double energy_last = 0.0;    // F_h of this rank's atoms from the last compute_passes
  int own_image_fix = 0;
  int reuse_pairs = 0;         // density_range reads pair_j / pair_w of the previous image

  // derived
  SPHK::Kernel kern;
  double wnorm = 0.0, w0 = 0.0, inv_s2, cutsq_global;    // kernel constant c, W(0), 1/sigma^2, rc^2
  int warned_energy = 0, warned_min = 0, warned_cut = 0;

  // type pairs this style covers: init_one(i, j) is called for exactly those (pair
  // hybrid leaves out 'pair_coeff I J none'); pass 1 skips the others when any exist
  std::vector<char> pairuse;
  int pairuse_n = 0;    // ntypes + 1 (row length of pairuse)
  int all_pairs = -1;   // -1: not yet known for this run; 1: every listed pair is covered
  void check_type_pairs();

  // walls ('pair_coeff I I solid', 'pair_coeff I J wall eps_w'; doc "Walls and wetting"):
  // per type, set by coeff (allocate: ntypes + 1 entries, [1..ntypes] used)
  int *solidflag = nullptr;     // type is solid (frozen wall particles)
  double **epsw = nullptr;      // wetting strength eps_w of a fluid-solid type pair
  int **wallset = nullptr;      // eps_w given by 'wall' for this pair
  // the same, flattened for the loops (init_style): solid_t[t], epst[ti * nt1 + tj]
  int wall_flag = 0;            // some type is solid: the wall terms are on
  std::vector<char> solid_t;
  std::vector<double> epst;
  int restart_layout = 0;       // layout of the restart settings read (read_restart)
  // 'stabilize' with walls: the penalty's n_i, rho_i over fluid pairs only (fluid atoms)
  double *psiw = nullptr;       // psi_i = sum_s m_s W(r_is), the solid part of rho_i
  double *stabc = nullptr;      // c_i = -eps D_i/n_i, the penalty's part of a_i
  void wall_psi();
  void init_walls();
  void noise_step();
  uint64_t noise_seed() const;

  // pair-owned per-atom work arrays (local + ghost), sized atom->nmax as in pair eam
  int nmax = 0;
  double *mass = nullptr;      // m_i (rmass, or the per-type mass)
  double *rho = nullptr;       // density rho_i
  double **grad = nullptr;     // density gradient g_i
  double *acoef = nullptr;     // a_i = m_i (p + P0 - kappa |g|^2/2) / rho_i^2  (- eps D_i/n_i)
  double **hvec = nullptr;     // h_i = kappa m_i g_i / rho_i
  double *eta_at = nullptr;    // eta(rho_i)
  double *mudir = nullptr;     // explicit part of dF_h/dm_i: (f - P0 + kappa |g|^2/2)/rho (+ eps D_i)
  double *numd = nullptr;      // 'stabilize': number density n_i = sum_j W(r_ij)
  double *bcoef = nullptr;     // 'stabilize': b_i = eps (D_i m_i/n_i - D_i^2/(2 n_i^2))

  // output per-atom arrays readable by name (d_sphk_rho, d2_sphk_fc, d2_sphk_ff,
  // d_sphk_mu): custom properties of internal fix property/atom instances, so that
  // LAMMPS grows, sorts and migrates them with the atoms
  double *rho_out = nullptr;
  double **fcons = nullptr;    // split: conservative force F^C
  double **ffric = nullptr;    // split: friction force -(R v)
  double *mu = nullptr;        // split: dF_h/dm_i (chemical potential per unit mass)
  int own_rho_fix = 0, own_split_fix = 0;

  // pairs within the cutoff found by pass 1, reused by pass 2: for the ii-th atom
  // of the list, pair_j[k] and its kernel value pair_w[k] for
  // pair_first[ii] <= k < pair_last[ii]  (pair_first = prefix sum of numneigh)
  bigint maxpair = 0;
  int maxfirst = 0;
  int *pair_j = nullptr;
  double *pair_w = nullptr;
  bigint *pair_first = nullptr, *pair_last = nullptr;

  // accumulators of threads 1..nthreads-1 (thread 0 writes the style's arrays), NPER
  // doubles per atom and thread; allocated only when a call runs on several threads
  int nthr_alloc = 0;
  bigint nall_alloc = 0;
  double *thr_buf = nullptr;

  int comm_stage;    // which quantities pack/unpack move
  enum { COMM_MASS, COMM_DENS, COMM_COEF, COMM_SPLIT, COMM_VEL, COMM_NUMD, COMM_PSI };
  int ncoef() const { return stab > 0.0 ? (wall_flag ? 7 : 6) : 5; }    // values per atom of COMM_COEF

  // pair_style: the defaults, then the keywords by group, then the checks that
  // need all of them (SettingsArgs: the parse state, in the .cpp)
  struct SettingsArgs;
  void set_defaults();
  int settings_energy(SettingsArgs &, int iarg);
  int settings_model(SettingsArgs &, int iarg);
  int settings_dissipation(SettingsArgs &, int iarg);
  int settings_output(SettingsArgs &, int iarg);
  void settings_finish(SettingsArgs &);

  void allocate();
  void make_storage();
  void grow_peratom();
  void fill_masses();
  void prepare_pairs();
  void zero_outputs(int n);
  void check_densities();
  void number_density();
  void energy_warnings();

  // the pass driver: one call's passes and communication on nthreads threads (the
  // serial style: one; sph/korteweg/omp: comm->nthreads)
  virtual int pass_threads() const { return 1; }
  void compute_passes(int nthreads);
  void compute_images();
  void grow_thread_buffers(int nthreads, int nall);
  Accum thread_accum(int tid);
  void pass_density(int nthreads, std::vector<Accum> &acc);
  double pass_coefficients(int nthreads, std::vector<Accum> &acc);
  void pass_forces(int nthreads, std::vector<Accum> &acc);

  // the shared range kernels: list entries [iifrom, iito) into an accumulator
  void density_range(int iifrom, int iito, Accum &acc);
  void coefficients_range(int iifrom, int iito, Accum &acc);
  int friction_mode() const;
  void dispatch_force(int iifrom, int iito, Accum &acc);
  struct ForceTable;
  template <int EVTALLY, int NEWTON, int FRMODE, int SPLIT, int STAB>
  void force_range(int iifrom, int iito, Accum &acc);
};

}    // namespace LAMMPS_NS

#endif
