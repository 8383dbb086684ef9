// Remapped field rates of K images at fixed particle positions (pyworkflow.flow), as
// one pass over the sparse remap operators instead of several scipy products.
//
// Not part of LAMMPS: a small C library (libpwrates.so) loaded by pyworkflow.native
// with ctypes.  It computes exactly what pyworkflow.flow.Flow.rate_parts_reference
// computes with scipy (DESIGN.md eq. 15; tests/test_native_rates.py checks 1e-12):
//
//   dm_odd_j  = - sum_k sum_b Q_b,jk P_k,b                       (mass flux m v = P)
//   dP_odd_j  =   sum_k [ B_jk F^C_k - P_k (sum_b Q_b,jk v_k,b) ]  (v = P/m)
//   dP_even_j =   sum_k B_jk F^f_k                                (friction -R v)
//
// and the chemical-potential force F^mu_k,a = m_k sum_j Q_a,jk mu_j.  The operators
// B, Q_0 .. Q_{d-1} are stored on their common sparsity pattern (CSR, rows = cells j,
// values (nnz, 1 + d) = B, Q_0, ...); the transposed pattern (rows = particles k,
// values (nnz, d)) serves the chemical force.  Per-particle inputs are blocked by W
// images (W = pw_rates_width(), K a multiple of it): masses and mu (K/W, n, W), vectors
// (K/W, n, d, W), so that one block of W images of a particle is one contiguous piece
// (a cache line in 2D) and the innermost operations are vectors over those W images;
// each block of images is one sweep over the operators (its working set stays in the
// L1 cache).  The rates come out image-major, (K, n) and (K, n, d), as the string holds
// its images.  Each image's sums are done in the same order whatever K is, so splitting
// the images over MPI ranks changes nothing (the 2-rank path file is the serial one bit
// for bit, tests/test_mpi_path.py).

#include "sph_models.h"    // the kernel of the pair style (header-only, no LAMMPS)

#include <algorithm>
#include <cstdint>
#include <vector>

namespace {

// The layout blocks W = 4 images (one cache line per 2D vector in 2D).  The kernels
// below work on vectors of L doubles (GCC/clang vector extensions), W / L of them per
// block: L = 4 in the AVX2/FMA build (one register) picked at run time where the CPU
// has it, L = 2 otherwise (SSE2, NEON: the native width; 32-byte vectors lowered to
// 16-byte ones go through the stack there, measured 10x slower).
constexpr int W = 4;
typedef double vec2 __attribute__((vector_size(2 * sizeof(double))));
typedef double vec4 __attribute__((vector_size(4 * sizeof(double))));

// unaligned loads and stores (the alignment attribute of a typedef does not survive as
// a template argument: memcpy, which compiles to one unaligned vector move)
template <class V> __attribute__((always_inline)) inline V load(const double *p)
{
  V v;
  __builtin_memcpy(&v, p, sizeof(V));
  return v;
}
template <class V> __attribute__((always_inline)) inline void store(double *p, V v)
{
  __builtin_memcpy(p, &v, sizeof(V));
}

// The accumulators of a cell j (one block of images) stay in registers while the loop
// runs over its particles k; each block of images is one sweep over the operators.
template <int D, class V>
__attribute__((always_inline)) inline void rate_parts_body(
    int64_t n, int64_t K, const int64_t *indptr, const int32_t *indices, const double *vals,
    const double *__restrict M, const double *__restrict P, const double *__restrict FC,
    const double *__restrict FF, double *__restrict dm, double *__restrict dPodd,
    double *__restrict dPeven, double *__restrict V_)
{
  constexpr int L = sizeof(V) / sizeof(double), NV = W / L, DW = D * W;
  for (int64_t c = 0; c < K / W; ++c)
    for (int64_t k = 0; k < n; ++k)
      for (int l = 0; l < NV; ++l) {
        const V m = load<V>(M + (c * n + k) * W + l * L);
        for (int a = 0; a < D; ++a) {
          const int64_t o = (c * n + k) * DW + a * W + l * L;
          store<V>(V_ + o, load<V>(P + o) / m);
        }
      }
  for (int64_t c = 0; c < K / W; ++c) {
    const double *__restrict Pc = P + c * n * DW;
    const double *__restrict Vc = V_ + c * n * DW;
    const double *__restrict Cc = FC + c * n * DW;
    const double *__restrict Fc = FF + c * n * DW;
    for (int64_t j = 0; j < n; ++j) {
      V am[NV] = {}, ao[D][NV] = {}, ae[D][NV] = {};
      for (int64_t p = indptr[j]; p < indptr[j + 1]; ++p) {
        const int64_t o = static_cast<int64_t>(indices[p]) * DW;
        const double *w = vals + p * (1 + D);
        const double b = w[0];
        for (int l = 0; l < NV; ++l) {
          V qv = {}, qp = {}, Pa[D];
          for (int a = 0; a < D; ++a) {
            const int64_t e = o + a * W + l * L;
            Pa[a] = load<V>(Pc + e);
            qv += w[1 + a] * load<V>(Vc + e);
            qp += w[1 + a] * Pa[a];
          }
          am[l] -= qp;
          for (int a = 0; a < D; ++a) {
            const int64_t e = o + a * W + l * L;
            ao[a][l] += b * load<V>(Cc + e) - Pa[a] * qv;
            ae[a][l] += b * load<V>(Fc + e);
          }
        }
      }
      for (int i = 0; i < W; ++i) {
        const int64_t o = (c * W + i) * n + j;
        dm[o] = am[i / L][i % L];
        for (int a = 0; a < D; ++a) {
          dPodd[o * D + a] = ao[a][i / L][i % L];
          dPeven[o * D + a] = ae[a][i / L][i % L];
        }
      }
    }
  }
}

template <int D, class V>
__attribute__((always_inline)) inline void chemical_force_body(
    int64_t n, int64_t K, const int64_t *indptr, const int32_t *indices, const double *vals,
    const double *__restrict M, const double *__restrict mu, double *__restrict F)
{
  constexpr int L = sizeof(V) / sizeof(double), NV = W / L;
  for (int64_t c = 0; c < K / W; ++c) {
    const double *__restrict muc = mu + c * n * W;
    for (int64_t k = 0; k < n; ++k) {
      V ac[D][NV] = {};
      for (int64_t p = indptr[k]; p < indptr[k + 1]; ++p) {
        const double *mj = muc + static_cast<int64_t>(indices[p]) * W;
        for (int l = 0; l < NV; ++l) {
          const V m = load<V>(mj + l * L);
          for (int a = 0; a < D; ++a) ac[a][l] += vals[p * D + a] * m;
        }
      }
      for (int l = 0; l < NV; ++l) {
        const V Mk = load<V>(M + (c * n + k) * W + l * L);
        for (int a = 0; a < D; ++a) store<V>(F + ((c * n + k) * D + a) * W + l * L, Mk * ac[a][l]);
      }
    }
  }
}

#define PW_RATE_ARGS                                                                          \
  int64_t n, int64_t K, const int64_t *indptr, const int32_t *indices, const double *vals, \
      const double *M, const double *P, const double *FC, const double *FF, double *dm,      \
      double *dPodd, double *dPeven, double *Vb
#define PW_RATE_CALL n, K, indptr, indices, vals, M, P, FC, FF, dm, dPodd, dPeven, Vb
#define PW_CHEM_ARGS                                                                          \
  int64_t n, int64_t K, const int64_t *indptr, const int32_t *indices, const double *vals, \
      const double *M, const double *mu, double *F
#define PW_CHEM_CALL n, K, indptr, indices, vals, M, mu, F

template <int D> void rate_parts_base(PW_RATE_ARGS) { rate_parts_body<D, vec2>(PW_RATE_CALL); }
template <int D> void chemical_force_base(PW_CHEM_ARGS) { chemical_force_body<D, vec2>(PW_CHEM_CALL); }

#if defined(__x86_64__) && defined(__GNUC__)
#define PW_HAVE_AVX2 1
template <int D> __attribute__((target("avx2,fma"))) void rate_parts_avx2(PW_RATE_ARGS)
{
  rate_parts_body<D, vec4>(PW_RATE_CALL);
}
template <int D> __attribute__((target("avx2,fma"))) void chemical_force_avx2(PW_CHEM_ARGS)
{
  chemical_force_body<D, vec4>(PW_CHEM_CALL);
}
bool cpu_avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
bool use_avx2 = cpu_avx2;
bool cpu_has_avx2() { return use_avx2; }
#endif

template <int D> void rate_parts(PW_RATE_ARGS)
{
#ifdef PW_HAVE_AVX2
  if (cpu_has_avx2()) return rate_parts_avx2<D>(PW_RATE_CALL);
#endif
  rate_parts_base<D>(PW_RATE_CALL);
}

template <int D> void chemical_force(PW_CHEM_ARGS)
{
#ifdef PW_HAVE_AVX2
  if (cpu_has_avx2()) return chemical_force_avx2<D>(PW_CHEM_CALL);
#endif
  chemical_force_base<D>(PW_CHEM_CALL);
}

}    // namespace

extern "C" {

// layout version of the functions below (pyworkflow.native checks it)
int pw_rates_version() { return 8; }

// the instruction set used: 1 AVX2/FMA, 0 the baseline; force = 0 or 1 selects it (1
// only where the CPU has it; for the tests of both builds), -1 only asks
int pw_rates_isa(int force)
{
#ifdef PW_HAVE_AVX2
  if (force >= 0) use_avx2 = force && cpu_avx2;
  return use_avx2 ? 1 : 0;
#else
  return 0;
#endif
}

// the caller pads the images to a multiple of this (inputs and outputs)
int pw_rates_width() { return W; }

// The pair style's kernel (SPHK::Kernel of sph_models.h, the code the style runs) at n
// squared distances: W, g1 = -W'/r and g2 = (W'' - W'/r)/r^2, zero at and beyond rc
// (tests/test_kernel_cutoff.py checks them against high-precision values)
void pw_sph_kernel(int dim, double sigma, double rc, int taper, int64_t n, const double *rsq,
                   double *w, double *g1, double *g2)
{
  SPHK::Kernel k;
  k.init(dim, sigma, rc, taper);
  for (int64_t i = 0; i < n; i++) {
    if (!(rsq[i] < rc * rc)) {
      w[i] = g1[i] = g2[i] = 0.0;
      continue;
    }
    w[i] = k.w(rsq[i]);
    k.derivs(rsq[i], w[i], g1[i], g2[i]);
  }
}

// the blocked layout of K images of per-particle values, from any strided layout: src
// element (image i, particle k, component a) at src[i s_img + k s_atom + a s_comp];
// dst (Kp/W, n, W) for d = 0 (one value per particle) or (Kp/W, n, d, W), the images
// K .. Kp-1 set to fill.  Returns 1 if Kp is not a multiple of W or Kp < K.
int pw_block(const double *src, int64_t K, int64_t n, int d, int64_t s_img, int64_t s_atom,
             int64_t s_comp, int64_t Kp, double fill, double *dst)
{
  if (Kp % W || Kp < K || d < 0) return 1;
  const int dd = d ? d : 1;
  for (int64_t c = 0; c < Kp / W; ++c)
    for (int64_t k = 0; k < n; ++k)
      for (int a = 0; a < dd; ++a) {
        double *o = dst + ((c * n + k) * dd + a) * W;
        for (int i = 0; i < W; ++i) {
          const int64_t img = c * W + i;
          o[i] = img < K ? src[img * s_img + k * s_atom + a * s_comp] : fill;
        }
      }
  return 0;
}

// a strided 3D copy, dst[i,j,a] = src[i,j,a] / div[i,j] (div may be null: no division),
// for the engine's transfers to and from the LAMMPS per-atom columns (numpy's copies of
// rows of 2 or 3 doubles at a stride are 3-4x slower, measured)
void pw_copy3(const double *src, int64_t n0, int64_t n1, int64_t n2, int64_t s0, int64_t s1,
              int64_t s2, double *dst, int64_t d0, int64_t d1, int64_t d2, const double *div,
              int64_t v0, int64_t v1)
{
  for (int64_t i = 0; i < n0; ++i)
    for (int64_t j = 0; j < n1; ++j) {
      const double *x = src + i * s0 + j * s1;
      double *y = dst + i * d0 + j * d1;
      if (div) {    // a true division, as numpy's P / m (the per-image engine's): same bits
        const double m = div[i * v0 + j * v1];
        for (int64_t a = 0; a < n2; ++a) y[a * d2] = x[a * s2] / m;
      } else {
        for (int64_t a = 0; a < n2; ++a) y[a * d2] = x[a * s2];
      }
    }
}

// returns 0, or 1 for an unsupported dimension or a K that is not a multiple of W
int pw_rate_parts(int d, int64_t n, int64_t K, const int64_t *indptr, const int32_t *indices,
                  const double *vals, const double *M, const double *P, const double *FC,
                  const double *FF, double *dm, double *dPodd, double *dPeven)
{
  if (d < 1 || d > 3 || K % W) return 1;
  std::vector<double> Vb(static_cast<size_t>(n * K * d));    // v = P/m, blocked as P
  switch (d) {
    case 1: rate_parts<1>(n, K, indptr, indices, vals, M, P, FC, FF, dm, dPodd, dPeven, Vb.data()); break;
    case 2: rate_parts<2>(n, K, indptr, indices, vals, M, P, FC, FF, dm, dPodd, dPeven, Vb.data()); break;
    default: rate_parts<3>(n, K, indptr, indices, vals, M, P, FC, FF, dm, dPodd, dPeven, Vb.data());
  }
  return 0;
}

int pw_chemical_force(int d, int64_t n, int64_t K, const int64_t *indptr, const int32_t *indices,
                      const double *vals, const double *M, const double *mu, double *F)
{
  if (d < 1 || d > 3 || K % W) return 1;
  switch (d) {
    case 1: chemical_force<1>(n, K, indptr, indices, vals, M, mu, F); break;
    case 2: chemical_force<2>(n, K, indptr, indices, vals, M, mu, F); break;
    default: chemical_force<3>(n, K, indptr, indices, vals, M, mu, F);
  }
  return 0;
}

// ---------------------------------------------------------------------------------
// Reductions of the string method per image, in a fixed order: each image's sum runs
// over its own entries with four interleaved partial sums, combined as (s0 + s1) +
// (s2 + s3), then the tail, whatever the image's place in the array or its alignment.
// So an image's value is the same bits whether the array holds all images (serial) or
// a block of them (one MPI rank's share), which BLAS does not promise (measured: its
// matrix-vector products change the last bit with a row's position).  Baseline build
// only (no target clones), the same code on every rank, and no contraction into fused
// multiply-adds (which a -march build could apply to a loop's body and not its tail).
#define PW_EXACT __attribute__((optimize("fp-contract=off")))

namespace {
PW_EXACT inline double dot3(const double *a, const double *b, const double *w, int64_t n)
{
  double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
  int64_t j = 0;
  for (; j + 4 <= n; j += 4) {
    s0 += a[j] * b[j] * w[j];
    s1 += a[j + 1] * b[j + 1] * w[j + 1];
    s2 += a[j + 2] * b[j + 2] * w[j + 2];
    s3 += a[j + 3] * b[j + 3] * w[j + 3];
  }
  double s = (s0 + s1) + (s2 + s3);
  for (; j < n; ++j) s += a[j] * b[j] * w[j];
  return s;
}

// sum_j h_j u_j and sum_j h_j v_j in one pass over h
PW_EXACT inline void dot2(const double *h, const double *u, const double *v, int64_t n, double *su,
                 double *sv)
{
  double a0 = 0, a1 = 0, a2 = 0, a3 = 0, b0 = 0, b1 = 0, b2 = 0, b3 = 0;
  int64_t j = 0;
  for (; j + 4 <= n; j += 4) {
    a0 += h[j] * u[j];
    a1 += h[j + 1] * u[j + 1];
    a2 += h[j + 2] * u[j + 2];
    a3 += h[j + 3] * u[j + 3];
    b0 += h[j] * v[j];
    b1 += h[j + 1] * v[j + 1];
    b2 += h[j + 2] * v[j + 2];
    b3 += h[j + 3] * v[j + 3];
  }
  double a = (a0 + a1) + (a2 + a3), b = (b0 + b1) + (b2 + b3);
  for (; j < n; ++j) {
    a += h[j] * u[j];
    b += h[j] * v[j];
  }
  *su = a;
  *sv = b;
}
}    // namespace

// out[k] = sum_j a[k lda + j] b[k ldb + j] w[j], j < n, for the K images k
PW_EXACT void pw_wdot(int64_t K, int64_t n, const double *a, int64_t lda, const double *b, int64_t ldb,
             const double *w, double *out)
{
  for (int64_t k = 0; k < K; ++k) out[k] = dot3(a + k * lda, b + k * ldb, w, n);
}

// the kinetic energy sum_j |P_kj|^2 / (2 M_kj) of K images, M (K, n), P (K, n, d)
PW_EXACT void pw_kinetic(int64_t K, int64_t n, int d, const double *M, const double *P, double *out)
{
  for (int64_t k = 0; k < K; ++k) {
    const double *m = M + k * n, *p = P + k * n * d;
    double s0 = 0, s1 = 0;
    int64_t j = 0;
    for (; j + 2 <= n; j += 2) {
      double q0 = 0, q1 = 0;
      for (int a = 0; a < d; ++a) {
        q0 += p[j * d + a] * p[j * d + a];
        q1 += p[(j + 1) * d + a] * p[(j + 1) * d + a];
      }
      s0 += q0 / m[j];
      s1 += q1 / m[j + 1];
    }
    double s = s0 + s1;
    for (; j < n; ++j) {
      double q = 0;
      for (int a = 0; a < d; ++a) q += p[j * d + a] * p[j * d + a];
      s += q / m[j];
    }
    out[k] = 0.5 * s;
  }
}

// Anderson's history against two vectors, per image.  A vector of the string's
// stepper holds K images as [masses (K, n) | momenta (K, nd)]; for each of the m rows
// of H (row r at H + r ldh, the same layout) and each image k, out[(r K + k) 2 + c] =
// <H_r, V_c> over image k's entries (its masses, then its momenta), V_0 = u, V_1 = v.
PW_EXACT void pw_hdots(int64_t m, const double *H, int64_t ldh, int64_t K, int64_t n, int64_t nd,
              const double *u, const double *v, double *out)
{
  for (int64_t r = 0; r < m; ++r) {
    const double *h = H + r * ldh;
    for (int64_t k = 0; k < K; ++k) {
      double mu, mv, pu, pv;
      dot2(h + k * n, u + k * n, v + k * n, n, &mu, &mv);
      const int64_t o = K * n + k * nd;
      dot2(h + o, u + o, v + o, nd, &pu, &pv);
      out[(r * K + k) * 2] = mu + pu;
      out[(r * K + k) * 2 + 1] = mv + pv;
    }
  }
}

// out[j] = g[j] - sum_{r < m} gamma[r] H[r ldh + j], j < L, the rows summed in order
// (an entry's value does not depend on j or L); chunks of entries keep the partial
// sums in cache
PW_EXACT void pw_hcomb(int64_t m, const double *H, int64_t ldh, const double *gamma, const double *g,
              int64_t L, double *out)
{
  constexpr int64_t C = 512;
  double acc[C];
  for (int64_t j0 = 0; j0 < L; j0 += C) {
    const int64_t c = L - j0 < C ? L - j0 : C;
    for (int64_t j = 0; j < c; ++j) acc[j] = 0.0;
    for (int64_t r = 0; r < m; ++r) {
      const double *h = H + r * ldh + j0;
      const double gr = gamma[r];
      for (int64_t j = 0; j < c; ++j) acc[j] += gr * h[j];
    }
    for (int64_t j = 0; j < c; ++j) out[j0 + j] = g[j0 + j] - acc[j];
  }
}

}    // extern "C"
