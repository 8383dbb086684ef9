/* ----------------------------------------------------------------------
   pair_style sph/korteweg

   Conservative part: exact force -dF_h/dr of the discrete Korteweg free energy
     F_h = sum_i m_i [ f(rho_i)/rho_i + kappa |g_i|^2 / (2 rho_i) ],
     rho_i = sum_j m_j W(r_ij),  g_i = sum_j m_j grad W(r_i - r_j),
   with the truncated Gaussian W(r) = c exp(-r^2/sigma^2), r < rc.
   Dissipative part: SDPD-type pair friction
     F_i += -c_ij eta_ij [ v_ij + (d+2) e_ij (e_ij . v_ij) ],
     c_ij = m_i m_j (-W'(r)/r) / (rho_i rho_j),
   and pair noise that satisfies fluctuation-dissipation for it.

   Two-pass many-body compute in the shape of pair eam:
     forward comm of masses -> pass 1 (rho, g) -> reverse comm (newton on)
     -> per-atom coefficients a_i, h_i -> forward comm -> pass 2 (forces).
   Documentation and derivations: lammps_plugin/doc/pair_sph_korteweg.md
------------------------------------------------------------------------- */

#include "pair_sph_korteweg.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "force.h"
#include "memory.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "update.h"

#include <cmath>
#include <cstring>

using namespace LAMMPS_NS;
using namespace SPHK;

/* ---------------------------------------------------------------------- */

PairSPHKorteweg::PairSPHKorteweg(LAMMPS *lmp) : Pair(lmp)
{
  single_enable = 0;
  restartinfo = 0;
  one_coeff = 1;
  manybody_flag = 1;

  sigma = -1.0;
  kappa = -1.0;
  cut_global = -1.0;
  friction_flag = 0;
  kT = 0.0;
  seed = 0;
  split_flag = 0;
  taper_flag = 0;
  wnorm = w0 = 0.0;

  nmax = 0;
  custom_nmax = 0;
  rho = nullptr;
  grad = nullptr;
  acoef = nullptr;
  hvec = nullptr;
  eta_at = nullptr;
  phi = nullptr;
  fcons = nullptr;
  ffric = nullptr;
  mu = nullptr;

  maxpair = maxfirst = 0;
  pair_j = nullptr;
  pair_w = nullptr;
  pair_first = nullptr;

  comm_forward = 5;
  comm_reverse = 7;
}

/* ---------------------------------------------------------------------- */

PairSPHKorteweg::~PairSPHKorteweg()
{
  if (copymode) return;
  memory->destroy(grad);
  memory->destroy(acoef);
  memory->destroy(hvec);
  memory->destroy(eta_at);
  memory->destroy(phi);
  memory->destroy(pair_j);
  memory->destroy(pair_w);
  memory->destroy(pair_first);
  if (allocated) {
    memory->destroy(setflag);
    memory->destroy(cutsq);
  }
}

/* ----------------------------------------------------------------------
   per-atom work arrays; rho, and with split the force parts and mu, live in
   custom atom arrays so that Python reads them with extract_atom
------------------------------------------------------------------------- */

void PairSPHKorteweg::grow_peratom()
{
  if (atom->nmax > nmax) {
    nmax = atom->nmax;
    memory->destroy(grad);
    memory->destroy(acoef);
    memory->destroy(hvec);
    memory->destroy(eta_at);
    memory->destroy(phi);
    memory->create(grad, nmax, 3, "pair:grad");
    memory->create(acoef, nmax, "pair:acoef");
    memory->create(hvec, nmax, 3, "pair:hvec");
    memory->create(eta_at, nmax, "pair:eta");
    memory->create(phi, nmax, "pair:phi");
  }
  // custom atom arrays made with Atom::add_custom() are allocated at the atom->nmax
  // of that moment and not enlarged with it: grow them here (local + ghost)
  int flag, cols;
  const int irho = atom->find_custom("sphk_rho", flag, cols);
  const int ifc = split_flag ? atom->find_custom("sphk_fc", flag, cols) : -1;
  const int iff = split_flag ? atom->find_custom("sphk_ff", flag, cols) : -1;
  const int imu = split_flag ? atom->find_custom("sphk_mu", flag, cols) : -1;
  if (atom->nmax > custom_nmax) {
    custom_nmax = atom->nmax;
    memory->grow(atom->dvector[irho], custom_nmax, "pair:sphk_rho");
    if (split_flag) {
      memory->grow(atom->darray[ifc], custom_nmax, 3, "pair:sphk_fc");
      memory->grow(atom->darray[iff], custom_nmax, 3, "pair:sphk_ff");
      memory->grow(atom->dvector[imu], custom_nmax, "pair:sphk_mu");
    }
  }
  rho = atom->dvector[irho];
  if (split_flag) {
    fcons = atom->darray[ifc];
    ffric = atom->darray[iff];
    mu = atom->dvector[imu];
  }
}

/* ---------------------------------------------------------------------- */

void PairSPHKorteweg::compute(int eflag, int vflag)
{
  ev_init(eflag, vflag);
  grow_peratom();

  // masses may have been changed at fixed positions (path method):
  // ghosts get the current rmass from their owners on every call

  comm_stage = COMM_MASS;
  comm->forward_comm(this, 1);

  density_pass();
  if (force->newton_pair) {
    comm_stage = COMM_DENS;
    comm->reverse_comm(this, 4);
  }

  coefficients(eflag);
  comm_stage = COMM_COEF;
  comm->forward_comm(this, 5);

  const int evt = vflag_either ? 1 : 0;
  const int newton = force->newton_pair ? 1 : 0;
  const int fric = friction_flag;
  const int noise = (friction_flag && kT > 0.0) ? 1 : 0;
  const int split = split_flag;

  // 32 instantiations: only the terms a run uses are in its inner loop
#define SPHK_CALL(E, N, F, R, S)                                                        \
  if (evt == E && newton == N && fric == F && noise == R && split == S)                 \
    force_pass<E, N, F, R, S>();
#define SPHK_S(E, N, F, R) SPHK_CALL(E, N, F, R, 0) else SPHK_CALL(E, N, F, R, 1)
#define SPHK_R(E, N, F) SPHK_S(E, N, F, 0) else SPHK_S(E, N, F, 1)
#define SPHK_F(E, N) SPHK_R(E, N, 0) else SPHK_R(E, N, 1)
#define SPHK_N(E) SPHK_F(E, 0) else SPHK_F(E, 1)
  SPHK_N(0) else SPHK_N(1)
#undef SPHK_N
#undef SPHK_F
#undef SPHK_R
#undef SPHK_S
#undef SPHK_CALL

  if (split && newton) {
    comm_stage = COMM_SPLIT;
    comm->reverse_comm(this, 7);
  }

  if (vflag_fdotr) virial_fdotr_compute();
}

/* ----------------------------------------------------------------------
   pass 1: rho_i = sum_j m_j W(r_ij) (self term included), g_i = sum_j m_j grad W
------------------------------------------------------------------------- */

void PairSPHKorteweg::density_pass()
{
  double **x = atom->x;
  double *rmass = atom->rmass;
  const int nlocal = atom->nlocal;
  const int nall = nlocal + atom->nghost;
  const int newton = force->newton_pair;
  const int n = newton ? nall : nlocal;

  for (int i = 0; i < n; i++) {
    rho[i] = 0.0;
    grad[i][0] = grad[i][1] = grad[i][2] = 0.0;
  }

  const int inum = list->inum;
  const int *ilist = list->ilist;
  const int *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;

  // room for every listed pair (those within the cutoff are kept for pass 2)
  if (inum + 1 > maxfirst) {
    maxfirst = inum + 1;
    memory->destroy(pair_first);
    memory->create(pair_first, maxfirst, "pair:pair_first");
  }
  bigint npairs = 0;
  for (int ii = 0; ii < inum; ii++) npairs += numneigh[ilist[ii]];
  if (npairs > MAXSMALLINT)
    error->one(FLERR, "Pair sph/korteweg: too many neighbor pairs ({}) on one rank", npairs);
  if (npairs > maxpair) {
    maxpair = (int) npairs;
    memory->destroy(pair_j);
    memory->destroy(pair_w);
    memory->create(pair_j, maxpair, "pair:pair_j");
    memory->create(pair_w, maxpair, "pair:pair_w");
  }
  int k = 0;

  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const double xi = x[i][0], yi = x[i][1], zi = x[i][2];
    const double mi = rmass[i];
    double ri = mi * w0, gx = 0.0, gy = 0.0, gz = 0.0;
    const int *jlist = firstneigh[i];
    const int jnum = numneigh[i];
    pair_first[ii] = k;

    for (int jj = 0; jj < jnum; jj++) {
      const int j = jlist[jj] & NEIGHMASK;
      const double dx = xi - x[j][0], dy = yi - x[j][1], dz = zi - x[j][2];
      const double rsq = dx * dx + dy * dy + dz * dz;
      if (rsq >= cutsq_global) continue;
      const double w = kern.w(rsq);
      pair_j[k] = j;
      pair_w[k] = w;
      k++;
      const double mj = rmass[j];
      double dw, g2;    // grad W(r_i - r_j) = -dw * (x_i - x_j)
      kern.derivs(rsq, w, dw, g2);
      ri += mj * w;
      gx -= mj * dw * dx;
      gy -= mj * dw * dy;
      gz -= mj * dw * dz;
      if (newton || j < nlocal) {
        rho[j] += mi * w;
        grad[j][0] += mi * dw * dx;
        grad[j][1] += mi * dw * dy;
        grad[j][2] += mi * dw * dz;
      }
    }
    rho[i] += ri;
    grad[i][0] += gx;
    grad[i][1] += gy;
    grad[i][2] += gz;
  }
  pair_first[inum] = k;
}

/* ----------------------------------------------------------------------
   per-atom coefficients of the force and the energy phi_i of atom i
------------------------------------------------------------------------- */

void PairSPHKorteweg::coefficients(int /*eflag*/)
{
  double *rmass = atom->rmass;
  const int nlocal = atom->nlocal;

  for (int i = 0; i < nlocal; i++) {
    const double r = rho[i];
    if (!(r > 0.0))
      error->one(FLERR, "Pair sph/korteweg: density {} of atom {} is not positive (mass {})", r,
                 atom->tag[i], rmass[i]);
    if (fe.model == 1 && fe.b * r >= 1.0)
      error->one(FLERR,
                 "Pair sph/korteweg: density {} of atom {} reaches the van der Waals "
                 "limit 1/b = {}",
                 r, atom->tag[i], 1.0 / fe.b);
    double df;
    const double f = fe.eval(r, df);
    const double p = r * df - f;
    const double g2 = grad[i][0] * grad[i][0] + grad[i][1] * grad[i][1] + grad[i][2] * grad[i][2];
    const double m = rmass[i];
    const double ir = 1.0 / r;
    acoef[i] = m * (p - 0.5 * kappa * g2) * ir * ir;
    const double hk = kappa * m * ir;
    hvec[i][0] = hk * grad[i][0];
    hvec[i][1] = hk * grad[i][1];
    hvec[i][2] = hk * grad[i][2];
    phi[i] = m * (f + 0.5 * kappa * g2) * ir;
    if (friction_flag) eta_at[i] = visc.eval(r);
  }

  if (eflag_either) {
    for (int i = 0; i < nlocal; i++) {
      if (eflag_global) eng_vdwl += phi[i];
      if (eflag_atom) eatom[i] += phi[i];
    }
  }
}

/* ----------------------------------------------------------------------
   pass 2: pair forces
   EVTALLY: pairwise virial tally (newton off, or per-atom virial requested)
   NEWTON: newton_pair; FRICTION: eta given; NOISE: kT > 0; SPLIT: keep parts
------------------------------------------------------------------------- */

template <int EVTALLY, int NEWTON, int FRICTION, int NOISE, int SPLIT>
void PairSPHKorteweg::force_pass()
{
  double **x = atom->x;
  double **v = atom->v;
  double **f = atom->f;
  double *rmass = atom->rmass;
  tagint *tag = atom->tag;
  const int nlocal = atom->nlocal;
  const int nall = nlocal + atom->nghost;
  const int dim = domain->dimension;

  if (SPLIT) {
    const int n = NEWTON ? nall : nlocal;
    for (int i = 0; i < n; i++) {
      fcons[i][0] = fcons[i][1] = fcons[i][2] = 0.0;
      ffric[i][0] = ffric[i][1] = ffric[i][2] = 0.0;
      mu[i] = 0.0;
    }
    // explicit part and self term of dF_h/dm_i
    for (int i = 0; i < nlocal; i++) mu[i] = phi[i] / rmass[i] + acoef[i] * w0;
  }

  const int inum = list->inum;
  const int *ilist = list->ilist;

  // friction tensor alpha I + beta e e with alpha = 1, beta = d + 2 (see doc)
  const double alpha = 1.0, beta = dim + 2.0;
  const double sq_a = std::sqrt(alpha), sq_ab = std::sqrt(alpha + beta);
  const double noise_pref = NOISE ? std::sqrt(2.0 * kT / update->dt) : 0.0;
  const uint64_t useed = (uint64_t) seed;
  const uint64_t step = (uint64_t) update->ntimestep;

  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const double xi = x[i][0], yi = x[i][1], zi = x[i][2];
    const double mi = rmass[i];
    const double ai = acoef[i];
    const double hix = hvec[i][0], hiy = hvec[i][1], hiz = hvec[i][2];
    const double rhoi = rho[i];
    const double etai = FRICTION ? eta_at[i] : 0.0;
    double fxi = 0.0, fyi = 0.0, fzi = 0.0;
    double fdxi = 0.0, fdyi = 0.0, fdzi = 0.0;
    double mui = 0.0;
    const int kend = pair_first[ii + 1];

    // the pairs of atom i within the cutoff and their kernel values, from pass 1
    for (int k = pair_first[ii]; k < kend; k++) {
      const int j = pair_j[k];
      const double dx = xi - x[j][0], dy = yi - x[j][1], dz = zi - x[j][2];
      const double rsq = dx * dx + dy * dy + dz * dz;
      const double w = pair_w[k];
      const double mj = rmass[j];

      // conservative pair force on i (antisymmetric): with u = m_j h_i - m_i h_j,
      // F = [ g1 (a_i m_j + a_j m_i) - g2 (r.u) ] r + g1 u   (g1 = -W'/r; for the
      // plain Gaussian g1 = 2W/s^2, g2 = 4W/s^4)
      double cu, g2;
      kern.derivs(rsq, w, cu, g2);
      const double ux = mj * hix - mi * hvec[j][0];
      const double uy = mj * hiy - mi * hvec[j][1];
      const double uz = mj * hiz - mi * hvec[j][2];
      const double rdu = dx * ux + dy * uy + dz * uz;
      const double cr = cu * (ai * mj + acoef[j] * mi) - g2 * rdu;
      const double fcx = cr * dx + cu * ux;
      const double fcy = cr * dy + cu * uy;
      const double fcz = cr * dz + cu * uz;
      double fx = fcx, fy = fcy, fz = fcz;

      if (SPLIT) {
        mui += acoef[j] * w + cu * (hvec[j][0] * dx + hvec[j][1] * dy + hvec[j][2] * dz);
        if (NEWTON || j < nlocal) mu[j] += ai * w - cu * (hix * dx + hiy * dy + hiz * dz);
      }

      if (FRICTION) {
        // gamma = c_ij eta_ij, c_ij = m_i m_j (-W'/r) / (rho_i rho_j), -W'/r = g1
        const double gam = mi * mj * cu / (rhoi * rho[j]) * 0.5 * (etai + eta_at[j]);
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
          if (NEWTON || j < nlocal) {
            ffric[j][0] -= fdx;
            ffric[j][1] -= fdy;
            ffric[j][2] -= fdz;
          }
        }

        if (NOISE) {
          // B xi with B B^T = alpha (I - e e) + (alpha + beta) e e
          double g[3];
          const tagint ti = tag[i], tj = tag[j];
          const bool lo = ti < tj;    // the pair's numbers belong to (min tag, max tag)
          const double sgn = lo ? 1.0 : -1.0;
          const uint64_t ta = (uint64_t) (lo ? ti : tj), tb = (uint64_t) (lo ? tj : ti);
          if (dim == 2)
            pair_gauss<2>(useed, step, ta, tb, g);    // g[2] = 0
          else
            pair_gauss<3>(useed, step, ta, tb, g);
          const double amp = sgn * noise_pref * std::sqrt(gam);
          const double eg = rsq > 0.0 ? (dx * g[0] + dy * g[1] + dz * g[2]) / rsq : 0.0;
          const double cpar = (sq_ab - sq_a) * eg;
          fx += amp * (sq_a * g[0] + cpar * dx);
          fy += amp * (sq_a * g[1] + cpar * dy);
          fz += amp * (sq_a * g[2] + cpar * dz);
        }
      }

      fxi += fx;
      fyi += fy;
      fzi += fz;
      if (SPLIT) {
        fcons[i][0] += fcx;
        fcons[i][1] += fcy;
        fcons[i][2] += fcz;
      }
      if (NEWTON || j < nlocal) {
        f[j][0] -= fx;
        f[j][1] -= fy;
        f[j][2] -= fz;
        if (SPLIT) {
          fcons[j][0] -= fcx;
          fcons[j][1] -= fcy;
          fcons[j][2] -= fcz;
        }
      }
      if (EVTALLY) ev_tally_xyz(i, j, nlocal, NEWTON, 0.0, 0.0, fx, fy, fz, dx, dy, dz);
    }
    f[i][0] += fxi;
    f[i][1] += fyi;
    f[i][2] += fzi;
    if (SPLIT) {
      ffric[i][0] += fdxi;
      ffric[i][1] += fdyi;
      ffric[i][2] += fdzi;
      mu[i] += mui;
    }
  }
}

/* ----------------------------------------------------------------------
   pair_style sph/korteweg sigma S kappa K fe doublewell A rv rl | fe vdw kT a b
                           [cutoff rc] [eta ev el] [etarho r1 r2] [temp kT seed N]
                           [split yes|no]
------------------------------------------------------------------------- */

void PairSPHKorteweg::settings(int narg, char **arg)
{
  sigma = -1.0;
  kappa = -1.0;
  cut_global = -1.0;
  friction_flag = 0;
  kT = 0.0;
  seed = 0;
  split_flag = 0;
  taper_flag = 0;
  fe = FreeEnergy();
  visc = Viscosity();
  int have_fe = 0, have_etarho = 0, have_seed = 0;
  double eta1 = 0.0, eta2 = 0.0, er1 = 0.0, er2 = 0.0;

  auto need = [&](int iarg, int n, const char *kw) {
    if (iarg + n >= narg)
      error->all(FLERR, "Pair style sph/korteweg: keyword '{}' needs {} value(s)", kw, n);
  };

  int iarg = 0;
  while (iarg < narg) {
    const std::string kw = arg[iarg];
    if (kw == "sigma") {
      need(iarg, 1, "sigma");
      sigma = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      if (sigma <= 0.0)
        error->all(FLERR, "Pair style sph/korteweg: sigma = {} must be > 0", arg[iarg + 1]);
      iarg += 2;
    } else if (kw == "kappa") {
      need(iarg, 1, "kappa");
      kappa = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      if (kappa < 0.0)
        error->all(FLERR, "Pair style sph/korteweg: kappa = {} must be >= 0", arg[iarg + 1]);
      iarg += 2;
    } else if (kw == "fe") {
      need(iarg, 1, "fe");
      const std::string model = arg[iarg + 1];
      if (model == "doublewell") {
        need(iarg, 4, "fe doublewell");
        fe.model = 0;
        fe.A = utils::numeric(FLERR, arg[iarg + 2], false, lmp);
        fe.rv = utils::numeric(FLERR, arg[iarg + 3], false, lmp);
        fe.rl = utils::numeric(FLERR, arg[iarg + 4], false, lmp);
        if (fe.A <= 0.0)
          error->all(FLERR, "Pair style sph/korteweg: double-well A = {} must be > 0",
                     arg[iarg + 2]);
        if (fe.rv < 0.0)
          error->all(FLERR, "Pair style sph/korteweg: vapor density rho_v = {} must be >= 0",
                     arg[iarg + 3]);
        if (fe.rv >= fe.rl)
          error->all(FLERR,
                     "Pair style sph/korteweg: vapor density rho_v = {} must be smaller than "
                     "liquid density rho_l = {}",
                     arg[iarg + 3], arg[iarg + 4]);
        iarg += 5;
      } else if (model == "vdw") {
        need(iarg, 4, "fe vdw");
        fe.model = 1;
        fe.kT = utils::numeric(FLERR, arg[iarg + 2], false, lmp);
        fe.a = utils::numeric(FLERR, arg[iarg + 3], false, lmp);
        fe.b = utils::numeric(FLERR, arg[iarg + 4], false, lmp);
        if (fe.kT <= 0.0)
          error->all(FLERR, "Pair style sph/korteweg: van der Waals kT = {} must be > 0",
                     arg[iarg + 2]);
        if (fe.a < 0.0)
          error->all(FLERR, "Pair style sph/korteweg: van der Waals a = {} must be >= 0",
                     arg[iarg + 3]);
        if (fe.b <= 0.0)
          error->all(FLERR, "Pair style sph/korteweg: van der Waals b = {} must be > 0",
                     arg[iarg + 4]);
        iarg += 5;
      } else
        error->all(FLERR,
                   "Pair style sph/korteweg: unknown free-energy model '{}' (use doublewell "
                   "or vdw)",
                   model);
      have_fe = 1;
    } else if (kw == "cutoff") {
      need(iarg, 1, "cutoff");
      cut_global = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      iarg += 2;
    } else if (kw == "eta") {
      need(iarg, 2, "eta");
      eta1 = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      eta2 = utils::numeric(FLERR, arg[iarg + 2], false, lmp);
      if (eta1 < 0.0 || eta2 < 0.0)
        error->all(FLERR, "Pair style sph/korteweg: eta values {} {} must be >= 0",
                   arg[iarg + 1], arg[iarg + 2]);
      friction_flag = 1;
      iarg += 3;
    } else if (kw == "etarho") {
      need(iarg, 2, "etarho");
      er1 = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      er2 = utils::numeric(FLERR, arg[iarg + 2], false, lmp);
      if (er1 >= er2)
        error->all(FLERR, "Pair style sph/korteweg: etarho {} {} must be increasing",
                   arg[iarg + 1], arg[iarg + 2]);
      have_etarho = 1;
      iarg += 3;
    } else if (kw == "temp") {
      need(iarg, 3, "temp");
      kT = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      if (kT < 0.0)
        error->all(FLERR, "Pair style sph/korteweg: noise temperature kT = {} must be >= 0",
                   arg[iarg + 1]);
      if (strcmp(arg[iarg + 2], "seed") != 0)
        error->all(FLERR, "Pair style sph/korteweg: expected 'temp kT seed N', got '{}'",
                   arg[iarg + 2]);
      seed = utils::inumeric(FLERR, arg[iarg + 3], false, lmp);
      if (seed <= 0)
        error->all(FLERR, "Pair style sph/korteweg: seed = {} must be a positive integer",
                   arg[iarg + 3]);
      have_seed = 1;
      iarg += 4;
    } else if (kw == "kernel") {
      need(iarg, 1, "kernel");
      const std::string kind = arg[iarg + 1];
      if (kind == "gaussian")
        taper_flag = 0;
      else if (kind == "tapered")
        taper_flag = 1;
      else
        error->all(FLERR, "Pair style sph/korteweg: unknown kernel '{}' (use gaussian or tapered)",
                   kind);
      iarg += 2;
    } else if (kw == "split") {
      need(iarg, 1, "split");
      split_flag = utils::logical(FLERR, arg[iarg + 1], false, lmp);
      iarg += 2;
    } else
      error->all(FLERR, "Pair style sph/korteweg: unknown keyword '{}'", kw);
  }

  if (sigma < 0.0) error->all(FLERR, "Pair style sph/korteweg: missing 'sigma' keyword");
  if (kappa < 0.0) error->all(FLERR, "Pair style sph/korteweg: missing 'kappa' keyword");
  if (!have_fe)
    error->all(FLERR, "Pair style sph/korteweg: missing 'fe doublewell A rho_v rho_l' "
                      "(or 'fe vdw kT a b')");
  if (cut_global < 0.0) cut_global = 3.0 * sigma;
  if (cut_global <= sigma)
    error->all(FLERR, "Pair style sph/korteweg: cutoff = {} must be larger than sigma = {}",
               cut_global, sigma);
  if (kT > 0.0 && !friction_flag)
    error->all(FLERR, "Pair style sph/korteweg: noise (temp {}) needs friction: add 'eta'", kT);
  (void) have_seed;

  if (friction_flag) {
    if (!have_etarho) {
      if (fe.model == 0) {
        er1 = fe.rv;
        er2 = fe.rl;
      } else if (eta1 != eta2)
        error->all(FLERR, "Pair style sph/korteweg: with 'fe vdw' and eta {} != {} give the "
                          "densities of the two viscosities with 'etarho r1 r2'",
                   eta1, eta2);
      else {
        er1 = 0.0;
        er2 = 1.0;
      }
    }
    visc.eta1 = eta1;
    visc.eta2 = eta2;
    visc.r1 = er1;
    visc.r2 = er2;
    visc.etamin = eta1 < eta2 ? eta1 : eta2;
  }

  // per-atom storage readable from Python (extract_atom "d_sphk_rho", "d2_sphk_fc", ...),
  // allocated by add_custom() at the current atom->nmax
  int flag, cols;
  custom_nmax = atom->nmax;
  if (atom->find_custom("sphk_rho", flag, cols) < 0) atom->add_custom("sphk_rho", 1, 0);
  if (split_flag) {
    if (atom->find_custom("sphk_fc", flag, cols) < 0) atom->add_custom("sphk_fc", 1, 3);
    if (atom->find_custom("sphk_ff", flag, cols) < 0) atom->add_custom("sphk_ff", 1, 3);
    if (atom->find_custom("sphk_mu", flag, cols) < 0) atom->add_custom("sphk_mu", 1, 0);
  }
}

/* ---------------------------------------------------------------------- */

void PairSPHKorteweg::allocate()
{
  allocated = 1;
  const int n = atom->ntypes + 1;
  memory->create(setflag, n, n, "pair:setflag");
  memory->create(cutsq, n, n, "pair:cutsq");
  for (int i = 0; i < n; i++)
    for (int j = 0; j < n; j++) setflag[i][j] = 0;
}

/* ----------------------------------------------------------------------
   pair_coeff * *   (one set of parameters for all types)
------------------------------------------------------------------------- */

void PairSPHKorteweg::coeff(int narg, char **arg)
{
  if (narg != 2)
    error->all(FLERR, "Pair style sph/korteweg takes 'pair_coeff * *' with no other values "
                      "(all parameters are in pair_style)");
  if (!allocated) allocate();
  if (strcmp(arg[0], "*") != 0 || strcmp(arg[1], "*") != 0)
    error->all(FLERR, "Pair style sph/korteweg: use 'pair_coeff * *', not '{} {}'", arg[0],
               arg[1]);
  const int n = atom->ntypes;
  for (int i = 1; i <= n; i++)
    for (int j = i; j <= n; j++) setflag[i][j] = 1;
}

/* ---------------------------------------------------------------------- */

void PairSPHKorteweg::init_style()
{
  if (!atom->rmass_flag)
    error->all(FLERR, "Pair style sph/korteweg needs per-atom masses (rmass): use e.g. "
                      "'fix ID all property/atom rmass ghost yes' or an atom style with rmass");
  if (friction_flag && !comm->ghost_velocity)
    error->all(FLERR, "Pair style sph/korteweg with friction (eta) needs ghost velocities: "
                      "add 'comm_modify vel yes'");
  if (kT > 0.0 && update->dt <= 0.0)
    error->all(FLERR, "Pair style sph/korteweg: noise needs a positive timestep, got {}",
               update->dt);

  const int dim = domain->dimension;
  kern.init(dim, sigma, cut_global, taper_flag);
  wnorm = kern.c;
  w0 = kern.w(0.0);
  inv_s2 = 1.0 / (sigma * sigma);
  cutsq_global = cut_global * cut_global;

  neighbor->add_request(this);
}

/* ---------------------------------------------------------------------- */

double PairSPHKorteweg::init_one(int, int)
{
  return cut_global;
}

/* ---------------------------------------------------------------------- */

int PairSPHKorteweg::pack_forward_comm(int n, int *list, double *buf, int /*pbc_flag*/,
                                       int * /*pbc*/)
{
  int m = 0;
  if (comm_stage == COMM_MASS) {
    double *rmass = atom->rmass;
    for (int k = 0; k < n; k++) buf[m++] = rmass[list[k]];
  } else {
    for (int k = 0; k < n; k++) {
      const int j = list[k];
      buf[m++] = acoef[j];
      buf[m++] = hvec[j][0];
      buf[m++] = hvec[j][1];
      buf[m++] = hvec[j][2];
      buf[m++] = rho[j];
    }
  }
  return m;
}

void PairSPHKorteweg::unpack_forward_comm(int n, int first, double *buf)
{
  int m = 0;
  const int last = first + n;
  if (comm_stage == COMM_MASS) {
    double *rmass = atom->rmass;
    for (int i = first; i < last; i++) rmass[i] = buf[m++];
  } else {
    for (int i = first; i < last; i++) {
      acoef[i] = buf[m++];
      hvec[i][0] = buf[m++];
      hvec[i][1] = buf[m++];
      hvec[i][2] = buf[m++];
      rho[i] = buf[m++];
      if (friction_flag) eta_at[i] = visc.eval(rho[i]);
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
  return (double) nmax * 9 * sizeof(double) + (double) maxpair * (sizeof(int) + sizeof(double)) +
      (double) maxfirst * sizeof(int) + Pair::memory_usage();
}

/* ---------------------------------------------------------------------- */

void *PairSPHKorteweg::extract(const char *str, int &dim)
{
  dim = 0;
  if (strcmp(str, "sigma") == 0) return (void *) &sigma;
  if (strcmp(str, "kappa") == 0) return (void *) &kappa;
  if (strcmp(str, "cutoff") == 0) return (void *) &cut_global;
  if (strcmp(str, "wnorm") == 0) return (void *) &wnorm;
  return nullptr;
}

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
