"""Compiled kernels of the remapped rates (``libpwrates.so``, built from
lammps_plugin/remap_rates.cpp by ``make install`` and installed beside the plugin).

:class:`RateKernels` holds the remap operators of one :class:`pyworkflow.fixedpos.remap.Geometry`
on their common sparsity pattern and evaluates, for K images at once,

* :meth:`RateKernels.rate_parts`: (dm_odd, dP_odd, dP_even) of eq. (15), as
  :meth:`pyworkflow.fixedpos.flow.Flow.rate_parts_reference` computes them with scipy;
* :meth:`RateKernels.chemical_force`: F^mu = m Q^T mu.

One pass over the operators per call instead of three sparse products and their
transposed copies (measured in analysis/PERF.md); the results agree with the scipy
ones to round-off (tests/test_native_rates.py: 1e-12 relative).  :func:`kernels` returns
None when the library is not installed (a source checkout without ``make install``);
:class:`pyworkflow.fixedpos.flow.Flow` then uses the scipy reference.
"""

from __future__ import annotations

import ctypes
import functools

import numpy as np
import scipy.sparse as sp

LIBRARY = "libpwrates.so"
VERSION = 8

_dp = ctypes.c_void_p  # array arguments: their addresses (ints), 10x cheaper than data_as


@functools.lru_cache(maxsize=1)
def library():
    """The loaded library, or None if it is not installed or of another layout."""
    from pyworkflow._plugin_path import plugin_library

    try:
        lib = ctypes.CDLL(plugin_library(LIBRARY))
    except (FileNotFoundError, OSError):
        return None
    if lib.pw_rates_version() != VERSION:
        return None
    i64 = i32 = ctypes.c_void_p
    lib.pw_rate_parts.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, i64, i32, _dp,
                                  _dp, _dp, _dp, _dp, _dp, _dp, _dp]
    lib.pw_rates_width.restype = ctypes.c_int
    lib.pw_rates_isa.argtypes = [ctypes.c_int]
    n = ctypes.c_int64
    lib.pw_copy3.argtypes = [_dp, n, n, n, n, n, n, _dp, n, n, n, _dp, n, n]
    lib.pw_copy3.restype = None
    lib.pw_block.argtypes = [_dp, ctypes.c_int64, ctypes.c_int64, ctypes.c_int, ctypes.c_int64,
                             ctypes.c_int64, ctypes.c_int64, ctypes.c_int64, ctypes.c_double, _dp]
    for f in ("pw_wdot", "pw_kinetic", "pw_hdots", "pw_hcomb"):
        getattr(lib, f).restype = None
    lib.pw_wdot.argtypes = [n, n, _dp, n, _dp, n, _dp, _dp]
    lib.pw_kinetic.argtypes = [n, n, ctypes.c_int, _dp, _dp, _dp]
    lib.pw_hdots.argtypes = [n, _dp, n, n, n, n, _dp, _dp, _dp]
    lib.pw_hcomb.argtypes = [n, _dp, n, _dp, _dp, n, _dp]
    lib.pw_chemical_force.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, i64, i32, _dp,
                                      _dp, _dp, _dp]
    lib.pw_sph_kernel.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int,
                                  n, _dp, _dp, _dp, _dp]
    lib.pw_sph_kernel.restype = None
    return lib


def sph_kernel(dim: int, sigma: float, rc: float, taper: bool, rsq):
    """The pair style's own kernel (C++, ``SPHK::Kernel``) at squared distances ``rsq``
    (length^2, any shape): (W, g1 = -W'/r, g2 = (W'' - W'/r)/r^2), in 1/length^d,
    1/length^(d+2), 1/length^(d+4); zero at and beyond ``rc``."""
    lib = library()
    if lib is None:
        raise RuntimeError("libpwrates is not installed (make install)")
    r = np.ascontiguousarray(rsq, dtype=float)
    out = [np.empty_like(r) for _ in range(3)]
    lib.pw_sph_kernel(int(dim), float(sigma), float(rc), int(bool(taper)), r.size,
                      *(_ptr(a) for a in (r, *out)))
    return tuple(out)


def isa(force: int | None = None) -> str:
    """The instruction set of the kernels: "avx2" (AVX2 and FMA, where the CPU has
    them) or "baseline"; ``force`` = "avx2" / "baseline" selects one (the tests run
    both)."""
    code = -1 if force is None else int(force == "avx2")
    return "avx2" if library().pw_rates_isa(code) else "baseline"


def copy3(dst, src, div=None):
    """dst[...] = src (/ div[..., None]) for 3D float64 arrays (views with any strides;
    ``div`` 2D, broadcast over the last axis), in C; numpy where the library is missing.
    Exactly numpy's result (a true division)."""
    lib = library()
    if (lib is None or dst.dtype != np.float64 or src.dtype != np.float64 or dst.shape != src.shape
            or (div is not None and (div.dtype != np.float64 or div.shape != src.shape[:2]))):
        dst[...] = src if div is None else src / div[..., None]
        return
    ss, ds = [st // 8 for st in src.strides], [st // 8 for st in dst.strides]
    vs = [0, 0] if div is None else [st // 8 for st in div.strides]
    lib.pw_copy3(_ptr(src), *src.shape, *ss, _ptr(dst), *ds,
                 None if div is None else _ptr(div), *vs)


# -- reductions per image in a fixed order (the same bits in any block of images) ------
#
# The string's per-image inner products and Anderson's sums are computed image by image
# in C with one summation order, so that a block of images (an MPI rank's share) gives
# each image the bits the whole array gives it; the sums over images are then taken
# by the caller over the gathered per-image values (pyworkflow.runtime.parallel).  numpy's
# BLAS products do not promise that (measured: 21,009 of 1.1e5 row results of a
# matrix-vector product changed with the rows around them).  The numpy expressions
# below are the fallbacks without the library.


def _rows(a):
    """A float64 array whose rows (first axis) have unit-stride entries."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < 2 or not a[0].flags.c_contiguous or a.strides[0] % 8:
        a = np.ascontiguousarray(a)
    return a


def wdot(a, b, w):
    """Per-row weighted dot products sum_j a[k, j] b[k, j] w[j]: a, b (K, ...) with
    w.size entries per row; (K,)."""
    lib = library()
    K = len(a)
    if lib is None or K == 0:
        return (a.reshape(K, -1) * b.reshape(K, -1)) @ w if K else np.zeros(0)
    a, b = _rows(a), _rows(b)
    w = np.ascontiguousarray(w, dtype=np.float64)
    n = w.size
    if a[0].size != n or b[0].size != n:
        raise ValueError(f"wdot: rows of {a[0].size} and {b[0].size} entries for {n} weights")
    out = np.empty(K)
    lib.pw_wdot(K, n, _ptr(a), a.strides[0] // 8, _ptr(b), b.strides[0] // 8, _ptr(w), _ptr(out))
    return out


def rowsum(a):
    """Sums of the rows of a (K, n) array, each in :func:`wdot`'s fixed order; (K,)."""
    lib = library()
    if lib is None or len(a) == 0:
        return np.sum(a, axis=1)
    a = _rows(a)
    K, n = a.shape
    one = _ones(n)
    out = np.empty(K)
    lib.pw_wdot(K, n, _ptr(a), a.strides[0] // 8, _ptr(one), 0, _ptr(one), _ptr(out))
    return out


@functools.lru_cache(maxsize=8)
def _ones(n):
    o = np.ones(n)
    o.flags.writeable = False
    return o


def kinetic(M, P):
    """sum_j |P_kj|^2 / (2 M_kj) per image: M (K, N), P (K, N, d) -> (K,)."""
    lib = library()
    if lib is None or len(M) == 0:
        return 0.5 * np.einsum("kn,kn->k", np.einsum("knd,knd->kn", P, P), 1.0 / M)
    M = np.ascontiguousarray(M, dtype=np.float64)
    P = np.ascontiguousarray(P, dtype=np.float64)
    K, n = M.shape
    out = np.empty(K)
    lib.pw_kinetic(K, n, P.shape[2], _ptr(M), _ptr(P), _ptr(out))
    return out


def hdots(H, m, K, n, nd, u, v):
    """Per-image dot products of the first ``m`` rows of ``H`` (rows laid out as the
    stepper's vectors of K images: [masses (K, n) | momenta (K, nd)]) with u and v:
    (m, K, 2), [..., 0] with u, [..., 1] with v."""
    lib = library()
    L = K * (n + nd)
    if L == 0 or m == 0:  # no images in this block (more processes than images), no rows
        return np.zeros((m, K, 2))
    if lib is None:
        out = np.empty((m, K, 2))
        for c, x in enumerate((u, v)):
            hm = H[:m, :K * n].reshape(m, K, n) * x[:K * n].reshape(K, n)
            hp = H[:m, K * n:L].reshape(m, K, nd) * x[K * n:L].reshape(K, nd)
            out[..., c] = hm.sum(axis=2) + hp.sum(axis=2)
        return out
    if H.dtype != np.float64 or H.strides[1] != 8 or H.shape[1] < L:
        raise ValueError("hdots: H must be a float64 array with unit-stride rows of the vectors' length")
    u = np.ascontiguousarray(u, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    if u.size != L or v.size != L:
        raise ValueError(f"hdots: vectors of {u.size}, {v.size} entries for {L}")
    out = np.empty((m, K, 2))
    lib.pw_hdots(m, _ptr(H), H.strides[0] // 8, K, n, nd, _ptr(u), _ptr(v), _ptr(out))
    return out


def hcomb(H, m, gamma, g):
    """g - gamma @ H[:m] with every entry summed over the rows in order: (L,)."""
    lib = library()
    g = np.ascontiguousarray(g, dtype=np.float64)
    if lib is None or g.size == 0:
        return g - gamma @ H[:m]
    gamma = np.ascontiguousarray(gamma, dtype=np.float64)
    if H.dtype != np.float64 or H.strides[1] != 8 or H.shape[1] != g.size or len(gamma) < m:
        raise ValueError("hcomb: H must be float64 with unit-stride rows of g's length")
    out = np.empty(g.size)
    lib.pw_hcomb(m, _ptr(H), H.strides[0] // 8, _ptr(gamma), _ptr(g), g.size, _ptr(out))
    return out


def _ptr(a):
    """The address of a numpy array's data (the caller keeps the array alive)."""
    return a.ctypes.data


def _on_pattern(pattern, mats):
    """Values of the sparse matrices ``mats`` on the CSR ``pattern`` (sorted indices),
    (nnz, len(mats)); every entry of every matrix must lie on the pattern."""
    n = pattern.shape[1]
    rows = np.repeat(np.arange(pattern.shape[0]), np.diff(pattern.indptr))
    keys = rows.astype(np.int64) * n + pattern.indices
    out = np.zeros((pattern.nnz, len(mats)))
    for c, X in enumerate(mats):
        X = X.tocoo()
        keep = X.data != 0
        X = sp.coo_matrix((X.data[keep], (X.row[keep], X.col[keep])), shape=X.shape)
        pos = np.searchsorted(keys, X.row.astype(np.int64) * n + X.col)
        np.add.at(out[:, c], pos, X.data)  # duplicates of a COO entry add up, as in X
    return out


class RateKernels:
    """The compiled rates of one geometry (B, Q_0 .. Q_{d-1}, all N x N)."""

    def __init__(self, geometry, lib=None):
        self.lib = library() if lib is None else lib
        g = geometry
        self.n, self.d = g.n, g.dim
        mats = [g.B] + list(g.Q)
        pat = abs(mats[0])
        for X in mats[1:]:
            pat = pat + abs(X)
        pat = sp.csr_matrix(pat)
        pat.sort_indices()
        self.indptr = pat.indptr.astype(np.int64)
        self.indices = pat.indices.astype(np.int32)
        self.vals = np.ascontiguousarray(_on_pattern(pat, mats))  # (nnz, 1 + d)
        pt = sp.csr_matrix(pat.T)
        pt.sort_indices()
        self.indptr_t = pt.indptr.astype(np.int64)
        self.indices_t = pt.indices.astype(np.int32)
        self.vals_t = np.ascontiguousarray(_on_pattern(pt, [Q.T for Q in g.Q]))  # (nnz, d)
        self.width = int(self.lib.pw_rates_width())  # W: images per block

    def padded(self, K: int) -> int:
        """K rounded up to the kernels' width (images are processed W at a time)."""
        return -(-int(K) // self.width) * self.width

    def blocked(self, X, Kp, fill=0.0):
        """Image-major (K, N) -> (Kp/W, N, W), or (K, N, d) -> (Kp/W, N, d, W): the layout
        of the kernels (blocks of W images, images innermost), padded with ``fill`` to
        Kp images (Kp a multiple of W).  Any strides (views of the engine's atom-major
        buffers included): one pass in C."""
        if X.dtype != np.float64:
            X = X.astype(np.float64)
        if any(st % 8 for st in X.strides):
            X = np.ascontiguousarray(X)
        K, n = X.shape[:2]
        d = 0 if X.ndim == 2 else X.shape[2]
        s = [st // 8 for st in X.strides] + [0]
        out = np.empty((Kp // self.width, n) + ((d,) if d else ()) + (self.width,))
        if self.lib.pw_block(_ptr(X), K, n, d, s[0], s[1], s[2] if d else 0, Kp, float(fill),
                             _ptr(out)):
            raise ValueError(f"pw_block: {Kp} images is not a multiple of {self.width} >= {K}")
        return out

    def rate_parts(self, Ma, Pa, FCa, FFa, K):
        """Blocked inputs (:meth:`blocked`): M (Kp/W, N, W) (padding 1), P, F^C, F^f
        (Kp/W, N, d, W); returns the first K images, image-major: (dm_odd (K, N), dP_odd
        (K, N, d), dP_even (K, N, d))."""
        n, Kp = Ma.shape[1], Ma.shape[0] * Ma.shape[2]
        d = self.d
        args = [np.ascontiguousarray(x, dtype=float) for x in (Ma, Pa, FCa, FFa)]
        dm, do, de = np.empty((Kp, n)), np.empty((Kp, n, d)), np.empty((Kp, n, d))
        rc = self.lib.pw_rate_parts(d, n, Kp, _ptr(self.indptr),
                                    _ptr(self.indices),
                                    _ptr(self.vals), *(_ptr(a) for a in args),
                                    _ptr(dm), _ptr(do), _ptr(de))
        if rc:
            raise ValueError(f"pw_rate_parts: unsupported dimension {d} or images {Kp}")
        return dm[:K], do[:K], de[:K]

    def chemical_force(self, Ma, mua):
        """F^mu (Kp/W, N, d, W) from blocked M, mu (Kp/W, N, W) (:meth:`blocked`)."""
        n, Kp = Ma.shape[1], Ma.shape[0] * Ma.shape[2]
        Ma = np.ascontiguousarray(Ma, dtype=float)
        mua = np.ascontiguousarray(mua, dtype=float)
        F = np.empty((Ma.shape[0], n, self.d, Ma.shape[2]))
        rc = self.lib.pw_chemical_force(self.d, n, Kp, _ptr(self.indptr_t),
                                        _ptr(self.indices_t),
                                        _ptr(self.vals_t), _ptr(Ma), _ptr(mua), _ptr(F))
        if rc:
            raise ValueError(f"pw_chemical_force: unsupported dimension {self.d} or images {Kp}")
        return F


def kernels(geometry):
    """The :class:`RateKernels` of ``geometry`` (built once and cached on it), or None
    without the compiled library."""
    if library() is None:
        return None
    rk = getattr(geometry, "_rate_kernels", None)
    if rk is None:
        rk = geometry._rate_kernels = RateKernels(geometry)
    return rk
