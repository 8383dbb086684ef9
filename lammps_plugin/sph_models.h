/* Small inline helpers of the sph/korteweg style: the truncated Gaussian kernel,
   the bulk free-energy models, the density-dependent viscosity, and a
   counter-based random number generator for the pair noise.  Header-only so
   that the inner loops inline them. */

#ifndef SPHK_SPH_MODELS_H
#define SPHK_SPH_MODELS_H

#include <cmath>
#include <cstdint>

namespace SPHK {

/* Truncated Gaussian kernel, in u = r^2/sigma^2, Q = (rc/sigma)^2:
     gaussian: W = c exp(-u)                                    for r < rc
     tapered:  W = c [exp(-u) - e^-Q (1 - (u-Q) + (u-Q)^2/2)]   for r < rc
   (the tapered form subtracts the second-order Taylor polynomial of exp(-u) at Q,
   so W, W' and W'' vanish at rc: F_h is C^2 when pairs cross the cutoff).
   c normalizes the integral of W over the d-dimensional ball of radius rc to 1.
   Used per pair: g1 = -W'(r)/r and g2 = (W'' - W'/r)/r^2, with which
   grad W(r) = -g1 r and grad grad W(r) = g2 r r^T - g1 I.

   Tapered, near the cutoff.  With x = Q - u = (rc^2 - r^2)/sigma^2 > 0 inside,
   exp(-u) = e^-Q e^x and
     W  = c e^-Q R3(x),   g1 = (2/s^2) c e^-Q R2(x),   g2 = (2/s^2)^2 c e^-Q R1(x),
   R_n(x) = e^x - sum_{k<n} x^k/k!, the Taylor remainders of exp at 0 (all > 0 for
   x > 0).  Written as differences of exp(-u) and the polynomial they lose every
   digit as r -> rc (at r = rc (1 - 1e-9) g1 came out negative, the friction
   coefficient with it, and the noise took its square root: NaN).  Here x is formed
   from rc^2 - r^2 (exact to a rounding for r near rc, and > 0 whenever r^2 < rc^2, the
   test that admits a pair), R3 from its power series for x < 1 (18 terms: relative
   error < 1e-17) and from expm1 beyond (x >= 1: at most a factor 8 of cancellation),
   and R2 = R3 + x^2/2, R1 = R2 + x as sums of positive terms: W, g1, g2 keep their
   sign and their relative accuracy down to r = rc, so the friction coefficient
   c_ij = m_i m_j g1 / (rho_i rho_j) is >= 0 by construction (with the plain Gaussian
   g1 = 2 W/s^2 > 0 as well). */
struct Kernel {
  int taper = 0;
  double c = 0.0, inv_s2 = 0.0, Q = 0.0, eQ = 0.0, ceQ = 0.0, cutsq = 0.0;

  void init(int dim, double sigma, double rc, int tapered)
  {
    taper = tapered;
    inv_s2 = 1.0 / (sigma * sigma);
    Q = rc * rc * inv_s2;
    cutsq = rc * rc;
    eQ = std::exp(-Q);
    const double q = std::sqrt(Q);
    double integral;    // of the kernel shape (c = 1) over the ball, in units of sigma^d
    if (dim == 2) {
      integral = M_PI * (1.0 - eQ);
      if (taper) integral -= M_PI * eQ * (Q + 0.5 * Q * Q + Q * Q * Q / 6.0);
    } else {
      const double g32 = 0.5 * std::sqrt(M_PI) * std::erf(q) - q * eQ;    // gamma(3/2, Q)
      double poly = 0.0;
      if (taper)
        poly = (1.0 + Q + 0.5 * Q * Q) * (2.0 / 3.0) * Q * q - (1.0 + Q) * 0.4 * Q * Q * q +
            (1.0 / 7.0) * Q * Q * Q * q;
      integral = 2.0 * M_PI * (g32 - eQ * poly);
    }
    c = 1.0 / (integral * std::pow(sigma, dim));
    ceQ = c * eQ;
  }

  // x = (rc^2 - r^2)/sigma^2 (> 0 for the pairs within the cutoff)
  inline double depth(double rsq) const { return (cutsq - rsq) * inv_s2; }

  // R3(x) = e^x - 1 - x - x^2/2 for x > 0, to full relative precision
  static inline double remainder3(double x)
  {
    if (x >= 1.0) return std::expm1(x) - x - 0.5 * x * x;
    // x^3/3! (1 + x/4 (1 + x/5 (1 + ... (1 + x/20)))): truncation < x^18 3!/21! < 1e-19
    double s = 1.0;
    for (int n = 20; n >= 4; --n) s = 1.0 + s * x / n;
    return x * x * x * (1.0 / 6.0) * s;
  }

  inline double w(double rsq) const
  {
    if (!taper) return c * std::exp(-rsq * inv_s2);
    const double x = depth(rsq);
    return x > 0.0 ? ceQ * remainder3(x) : 0.0;
  }

  // g1 = -W'/r, g2 = (W'' - W'/r)/r^2 from W(r) = w(rsq) and r^2 (no exp)
  inline void derivs(double rsq, double wv, double &g1, double &g2) const
  {
    const double two_s2 = 2.0 * inv_s2;
    if (!taper) {
      g1 = two_s2 * wv;
      g2 = two_s2 * two_s2 * wv;
      return;
    }
    const double x = depth(rsq);
    const double r2 = wv + ceQ * (0.5 * x * x);    // c e^-Q R2(x)
    g1 = two_s2 * r2;
    g2 = two_s2 * two_s2 * (r2 + ceQ * x);          // c e^-Q R1(x)
  }
};

/* The bulk models of 'fe'; the numbers are those of the restart files. */
enum class Model : int {
  DOUBLEWELL = 0,    // f = A (rho - rv)^2 (rho - rl)^2
  VDW = 1            // van der Waals: f = kT rho ln(rho / (1 - b rho)) - a rho^2
};

/* Bulk free-energy density f(rho) (energy / volume) of the model and its derivative. */
struct FreeEnergy {
  Model model = Model::DOUBLEWELL;
  double A = 0.0, rv = 0.0, rl = 0.0;    // double well
  double kT = 0.0, a = 0.0, b = 0.0;     // van der Waals

  // returns f(rho), stores f'(rho) in df
  inline double eval(double rho, double &df) const
  {
    if (model == Model::DOUBLEWELL) {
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

// the per-step part of the key of pair_uniform (computed once per force call)
inline uint64_t step_key(uint64_t seed, uint64_t step)
{
  return splitmix64(seed ^ splitmix64(step + 0x632be59bd9b4e019ULL));
}

// three (NG = 3) or the first two (NG = 2: g[2] = 0) independent uniform numbers on
// (-sqrt 3, sqrt 3), mean 0 and variance 1 - 2^-42, for the ordered pair (ta < tb):
// the 64 bits of one hash split into three 21-bit fields (2,097,152 levels each).
// Two splitmix64 calls per pair instead of the five, two logarithms, a cosine and a
// sine of pair_gauss<3>.  Only the first two moments of the pair noise enter the
// fluctuation-dissipation balance (its increments sum over pairs and steps).
template <int NG>
inline void pair_uniform(uint64_t skey, uint64_t ta, uint64_t tb, double g[3])
{
  const uint64_t z = splitmix64(skey ^ splitmix64(ta ^ (tb << 32) ^ (tb >> 32)));
  constexpr double s3 = 1.7320508075688772;              // sqrt 3
  constexpr double scale = 2.0 * s3 / 2097152.0;         // 2 sqrt 3 / 2^21
  constexpr double off = 0.5 * scale - s3;
  g[0] = (double) (z & 0x1FFFFFULL) * scale + off;
  g[1] = (double) ((z >> 21) & 0x1FFFFFULL) * scale + off;
  g[2] = NG == 3 ? (double) ((z >> 42) & 0x1FFFFFULL) * scale + off : 0.0;
}

}    // namespace SPHK

#endif
