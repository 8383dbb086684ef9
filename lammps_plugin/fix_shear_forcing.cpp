/* ----------------------------------------------------------------------
   fix shear/forcing

   Potential per unit mass, eq. (17) of the seed, on the periodic box
   [0,X] x [0,2Y] (coordinates measured from boxlo):

     phi(x,y) = c sum_{i=1..nx} G1(x - x_i) [ GU(y) H(x - x_i) + GL(y) H(x_i - x) ],
     G1(s) = exp(-s^2/eps1^2),  GU(y) = exp(-(y-Y)^2/eps2^2),
     GL(y) = exp(-y^2/eps2^2) + exp(-(y-2Y)^2/eps2^2),  x_i = (i - 1/2) X/nx.

   Force on atom k: F_k = -m_k grad(phi) of the smooth parts (H is a switch,
   not differentiated).  x - x_i is the minimum-image distance in [-X/2, X/2);
   y is wrapped into [0, 2Y), where the formula already holds both copies of
   the lower layer.  Energy sum_k m_k phi(r_k) (fix_modify energy yes).
   Documentation: lammps_plugin/doc/fix_shear_forcing.md
------------------------------------------------------------------------- */

#include "fix_shear_forcing.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "memory.h"
#include "update.h"

#include <cmath>
#include <cstring>
#include <string>

using namespace LAMMPS_NS;
using namespace FixConst;

static const char *const SYNTAX = "c C nx N eps1 E1 eps2 E2";

/* ---------------------------------------------------------------------- */

FixShearForcing::FixShearForcing(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  scalar_flag = 1;
  vector_flag = 1;
  size_vector = 4;
  global_freq = 1;
  extscalar = 1;
  extvector = 1;
  energy_global_flag = 1;
  dynamic_group_allow = 1;
  // per-atom array: phi(r_k) (energy/mass) and the force on k (x, y, z), zero outside
  // the group; atom-based so that it migrates with the atoms (grow/copy/exchange)
  peratom_flag = 1;
  size_peratom_cols = 4;
  peratom_freq = 1;
  c = eps1 = eps2 = 0.0;
  nx = 0;
  peratom = nullptr;

  // keyword/value pairs after "fix ID group shear/forcing", in any order, each once
  const int nargs = narg - 3;
  bool have_c = false, have_nx = false, have_e1 = false, have_e2 = false;
  for (int iarg = 3; iarg < narg; iarg += 2) {
    const std::string kw = arg[iarg];
    bool *have = nullptr;
    if (kw == "c")
      have = &have_c;
    else if (kw == "nx")
      have = &have_nx;
    else if (kw == "eps1")
      have = &have_e1;
    else if (kw == "eps2")
      have = &have_e2;
    else
      error->all(FLERR, "Fix shear/forcing: unknown keyword '{}' (syntax: {}; got {} arguments)",
                 kw, SYNTAX, nargs);
    if (*have) error->all(FLERR, "Fix shear/forcing: keyword '{}' given twice", kw);
    if (iarg + 1 >= narg)
      error->all(FLERR,
                 "Fix shear/forcing: keyword '{}' has no value (syntax: {}; expected 8 "
                 "arguments, got {})",
                 kw, SYNTAX, nargs);
    *have = true;
    const char *val = arg[iarg + 1];
    if (kw == "c") {
      c = utils::numeric(FLERR, val, false, lmp);
    } else if (kw == "nx") {
      nx = utils::inumeric(FLERR, val, false, lmp);
      if (nx < 1) error->all(FLERR, "Fix shear/forcing: nx = {} must be >= 1", val);
    } else if (kw == "eps1") {
      eps1 = utils::numeric(FLERR, val, false, lmp);
      if (!(eps1 > 0.0)) error->all(FLERR, "Fix shear/forcing: eps1 = {} must be > 0", val);
    } else {
      eps2 = utils::numeric(FLERR, val, false, lmp);
      if (!(eps2 > 0.0)) error->all(FLERR, "Fix shear/forcing: eps2 = {} must be > 0", val);
    }
  }
  const char *missing = nullptr;
  if (!have_c)
    missing = "c C";
  else if (!have_nx)
    missing = "nx N";
  else if (!have_e1)
    missing = "eps1 E1";
  else if (!have_e2)
    missing = "eps2 E2";
  if (missing)
    error->all(FLERR,
               "Fix shear/forcing: missing '{}' (syntax: {}; expected 8 arguments, got {})",
               missing, SYNTAX, nargs);

  check_box();

  for (int k = 0; k < 5; k++) esum[k] = esum_all[k] = 0.0;
  sum_flag = 0;

  FixShearForcing::grow_arrays(atom->nmax);
  atom->add_callback(Atom::GROW);
  for (int i = 0; i < atom->nlocal; i++)
    for (int k = 0; k < 4; k++) peratom[i][k] = 0.0;
}

/* ---------------------------------------------------------------------- */

FixShearForcing::~FixShearForcing()
{
  atom->delete_callback(id, Atom::GROW);
  memory->destroy(peratom);
}

/* ---------------------------------------------------------------------- */

int FixShearForcing::setmask()
{
  int mask = 0;
  mask |= POST_FORCE;
  mask |= MIN_POST_FORCE;
  return mask;
}

/* ---------------------------------------------------------------------- */

void FixShearForcing::check_box()
{
  if (!domain->xperiodic || !domain->yperiodic)
    error->all(FLERR,
               "Fix shear/forcing needs a box periodic in x and y (boundary p p ...), got "
               "x {} and y {}",
               domain->xperiodic ? "periodic" : "non-periodic",
               domain->yperiodic ? "periodic" : "non-periodic");
  if (domain->triclinic)
    error->all(FLERR, "Fix shear/forcing needs an orthogonal box, not a triclinic one");
  xprd = domain->xprd;
  yprd = domain->yprd;
}

/* ---------------------------------------------------------------------- */

void FixShearForcing::init()
{
  check_box();
  // under rRESPA forces are computed and integrated per level through
  // post_force_respa(), which this fix does not implement: it would add no force at all
  if (update->whichflag == 1 && update->integrate_style &&
      utils::strmatch(update->integrate_style, "^respa"))
    error->all(FLERR, "Fix shear/forcing {} does not support run_style respa (the forcing "
                      "would not be applied): use run_style verlet", id);
  if (comm->me == 0) {
    // size of what the minimum image (x) and the two lower-layer copies (y) leave out
    const double lostx = std::exp(-0.25 * xprd * xprd / (eps1 * eps1));
    const double losty = std::exp(-0.25 * yprd * yprd / (eps2 * eps2));
    if (lostx > 1.0e-4)
      error->warning(FLERR,
                     "Fix shear/forcing: eps1 = {} is not small against half the box length X/2 "
                     "= {}: each bump is cut at x - x_i = +-X/2 where it still has {:.3g} of its peak",
                     eps1, 0.5 * xprd, lostx);
    if (losty > 1.0e-4)
      error->warning(FLERR,
                     "Fix shear/forcing: eps2 = {} is not small against Y = {}: the layers "
                     "overlap (exp(-Y^2/eps2^2) = {:.3g})",
                     eps2, 0.5 * yprd, losty);
  }
}

/* ---------------------------------------------------------------------- */

void FixShearForcing::setup(int vflag)
{
  post_force(vflag);
}

void FixShearForcing::min_setup(int vflag)
{
  post_force(vflag);
}

void FixShearForcing::min_post_force(int vflag)
{
  post_force(vflag);
}

/* ---------------------------------------------------------------------- */

void FixShearForcing::potential(double x, double y, double &phi, double &dphidx,
                                double &dphidy) const
{
  const double X = xprd, L = yprd, Y = 0.5 * yprd;
  const double inv1 = 1.0 / (eps1 * eps1), inv2 = 1.0 / (eps2 * eps2);

  x -= X * std::floor(x / X);
  y -= L * std::floor(y / L);

  // y factors of the upper (y = Y) and lower (y = 0 and y = 2Y) layers
  const double du = y - Y, d0 = y, d2 = y - L;
  const double gu = std::exp(-du * du * inv2);
  const double g0 = std::exp(-d0 * d0 * inv2), g2 = std::exp(-d2 * d2 * inv2);
  const double gl = g0 + g2;
  const double dgu = -2.0 * inv2 * du * gu;
  const double dgl = -2.0 * inv2 * (d0 * g0 + d2 * g2);

  double p = 0.0, px = 0.0, py = 0.0;
  const double dxi = X / nx, halfX = 0.5 * X;
  for (int i = 0; i < nx; i++) {
    double dx = x - (i + 0.5) * dxi;
    if (dx >= halfX)
      dx -= X;
    else if (dx < -halfX)
      dx += X;
    const double g1 = std::exp(-dx * dx * inv1);
    const double dg1 = -2.0 * inv1 * dx * g1;
    double gy, dgy;
    if (dx > 0.0) {
      gy = gu;
      dgy = dgu;
    } else if (dx < 0.0) {
      gy = gl;
      dgy = dgl;
    } else {    // H(0) = 1/2
      gy = 0.5 * (gu + gl);
      dgy = 0.5 * (dgu + dgl);
    }
    p += g1 * gy;
    px += dg1 * gy;
    py += g1 * dgy;
  }
  phi = c * p;
  dphidx = c * px;
  dphidy = c * py;
}

/* ---------------------------------------------------------------------- */

void FixShearForcing::post_force(int /*vflag*/)
{
  check_box();    // box may have changed (fix deform, change_box)

  double **x = atom->x;
  double **v = atom->v;
  double **f = atom->f;
  int *mask = atom->mask;
  int *type = atom->type;
  double *rmass = atom->rmass;
  double *mass = atom->mass;
  const int nlocal = atom->nlocal;
  const double xlo = domain->boxlo[0], ylo = domain->boxlo[1];

  for (int k = 0; k < 5; k++) esum[k] = 0.0;
  sum_flag = 0;

  for (int i = 0; i < nlocal; i++) {
    double *out = peratom[i];
    out[0] = out[1] = out[2] = out[3] = 0.0;
    if (!(mask[i] & groupbit)) continue;
    const double m = rmass ? rmass[i] : mass[type[i]];
    double phi, px, py;
    potential(x[i][0] - xlo, x[i][1] - ylo, phi, px, py);
    const double fx = -m * px, fy = -m * py;
    f[i][0] += fx;
    f[i][1] += fy;
    out[0] = phi;
    out[1] = fx;
    out[2] = fy;
    esum[0] += m * phi;
    esum[1] += fx;
    esum[2] += fy;
    esum[4] += fx * v[i][0] + fy * v[i][1];
  }
}

/* ----------------------------------------------------------------------
   energy sum_k m_k phi(r_k) of the last call
------------------------------------------------------------------------- */

double FixShearForcing::compute_scalar()
{
  if (!sum_flag) {
    MPI_Allreduce(esum, esum_all, 5, MPI_DOUBLE, MPI_SUM, world);
    sum_flag = 1;
  }
  return esum_all[0];
}

/* ----------------------------------------------------------------------
   1-3: total added force (x, y, z); 4: power sum_k F_k . v_k
------------------------------------------------------------------------- */

double FixShearForcing::compute_vector(int n)
{
  if (!sum_flag) {
    MPI_Allreduce(esum, esum_all, 5, MPI_DOUBLE, MPI_SUM, world);
    sum_flag = 1;
  }
  return esum_all[n + 1];
}

/* ---------------------------------------------------------------------- */

void *FixShearForcing::extract(const char *name, int &dim)
{
  dim = 0;
  if (strcmp(name, "c") == 0) return (void *) &c;
  if (strcmp(name, "eps1") == 0) return (void *) &eps1;
  if (strcmp(name, "eps2") == 0) return (void *) &eps2;
  if (strcmp(name, "nx") == 0) return (void *) &nx;
  return nullptr;
}

/* ----------------------------------------------------------------------
   per-atom array: allocation and migration with the atoms
------------------------------------------------------------------------- */

void FixShearForcing::grow_arrays(int nmax)
{
  memory->grow(peratom, nmax, 4, "shear/forcing:peratom");
  array_atom = peratom;
}

void FixShearForcing::copy_arrays(int i, int j, int /*delflag*/)
{
  for (int k = 0; k < 4; k++) peratom[j][k] = peratom[i][k];
}

int FixShearForcing::pack_exchange(int i, double *buf)
{
  for (int k = 0; k < 4; k++) buf[k] = peratom[i][k];
  return 4;
}

int FixShearForcing::unpack_exchange(int nlocal, double *buf)
{
  for (int k = 0; k < 4; k++) peratom[nlocal][k] = buf[k];
  return 4;
}

double FixShearForcing::memory_usage()
{
  return 4.0 * atom->nmax * sizeof(double);
}
