/* Small inline helpers of the sph/korteweg style: the truncated Gaussian kernel,
   the bulk free-energy models, the density-dependent viscosity, and a
   counter-based random number generator for the pair noise.  Header-only so
   that the inner loops inline them. */

#ifndef SPHK_SPH_MODELS_H
#define SPHK_SPH_MODELS_H

#include <cmath>
#include <cstdint>

namespace SPHK {

/* Truncated Gaussian W(r) = c exp(-r^2/sigma^2) for r < rc, with c chosen so that
   the integral of W over the d-dimensional ball of radius rc is 1. */
inline double kernel_norm(int dim, double sigma, double rc)
{
  const double q = rc / sigma;
  const double eq = std::exp(-q * q);
  if (dim == 2) return 1.0 / (M_PI * sigma * sigma * (1.0 - eq));
  const double m = std::erf(q) - 2.0 * q / std::sqrt(M_PI) * eq;
  return 1.0 / (std::pow(M_PI, 1.5) * sigma * sigma * sigma * m);
}

/* Bulk free-energy density f(rho) (energy / volume) and its derivative.
   model 0: double well  f = A (rho - rv)^2 (rho - rl)^2
   model 1: van der Waals f = kT rho ln(rho / (1 - b rho)) - a rho^2 */
struct FreeEnergy {
  int model = 0;
  double A = 0.0, rv = 0.0, rl = 0.0;    // double well
  double kT = 0.0, a = 0.0, b = 0.0;     // van der Waals

  // returns f(rho), stores f'(rho) in df
  inline double eval(double rho, double &df) const
  {
    if (model == 0) {
      const double u = rho - rv, w = rho - rl;
      df = 2.0 * A * u * w * (u + w);
      return A * u * u * w * w;
    }
    const double br = 1.0 - b * rho;
    const double lg = std::log(rho / br);
    df = kT * (lg + 1.0 + b * rho / br) - 2.0 * a * rho;
    return kT * rho * lg - a * rho * rho;
  }
};

/* eta(rho): linear between (r1, eta1) and (r2, eta2), never below min(eta1, eta2). */
struct Viscosity {
  double eta1 = 0.0, eta2 = 0.0, r1 = 0.0, r2 = 1.0;
  double etamin = 0.0;
  inline double eval(double rho) const
  {
    const double e = eta1 + (eta2 - eta1) * (rho - r1) / (r2 - r1);
    return e < etamin ? etamin : e;
  }
};

/* Counter-based Gaussian random numbers: the value depends only on
   (seed, timestep, the two atom tags, component), so a pair gets the same
   number on every MPI rank that computes it, with newton on or off, and a run
   reproduces for the same seed whatever the decomposition. */
inline uint64_t splitmix64(uint64_t z)
{
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// three (NG = 3) or the first two (NG = 2, for 2D: g[2] = 0) independent standard
// normal numbers for the ordered pair (ta < tb); g[0], g[1] do not depend on NG
template <int NG>
inline void pair_gauss(uint64_t seed, uint64_t step, uint64_t ta, uint64_t tb, double g[3])
{
  uint64_t key = splitmix64(seed ^ splitmix64(step ^ splitmix64(ta ^ (tb << 32) ^ (tb >> 32))));
  const double inv = 1.0 / 9007199254740992.0;    // 2^-53
  constexpr int NU = NG == 3 ? 4 : 2;
  double u[4];
  for (int k = 0; k < NU; ++k) {
    key = splitmix64(key);
    u[k] = ((key >> 11) + 0.5) * inv;    // in (0,1)
  }
  const double r1 = std::sqrt(-2.0 * std::log(u[0]));
  g[0] = r1 * std::cos(2.0 * M_PI * u[1]);
  g[1] = r1 * std::sin(2.0 * M_PI * u[1]);
  if (NG == 3)
    g[2] = std::sqrt(-2.0 * std::log(u[2])) * std::cos(2.0 * M_PI * u[3]);
  else
    g[2] = 0.0;
}

}    // namespace SPHK

#endif
