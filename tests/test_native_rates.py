"""The compiled remapped rates (pyworkflow.runtime.native, lammps_plugin/remap_rates.cpp)
against the scipy reference of pyworkflow.fixedpos.flow (Flow.rate_parts_reference,
chemical_force_reference; those are checked against eq. (15) and the energy law in
test_flow.py and against analytic fields in test_remap_analytic.py).

Tolerance 1e-12 of each part's largest entry: both sum the same ~45 (1 + d) products
per entry, in a different order and with FMA in the AVX2 build, so they differ by a
few hundred ulp at most (measured 3e-15 .. 1e-15); a wrong index, sign, layout or
padding is O(1).  Images: 5 (not a multiple of the kernels' width 4, so the padding is
exercised), 2D and 3D, with the chemical-potential force, the particle force and the
forcing of a [shear] table (mu - phi and F^ext), in both instruction sets the build has
(the AVX2/FMA one where this CPU has it, and the baseline one).  Real LAMMPS forces of
perturbed, moving images.
"""

from __future__ import annotations

import numpy as np
import pytest

from pyworkflow.path import driver, endpoints
from pyworkflow.runtime import native
from pyworkflow.config import scene as S
from pyworkflow.path.pathstring import linear_string

from conftest import TINY_SCENE
from test_dynamics import SHEAR  # the [shear] table of the shipped shear scene

TOL = 1e-12

TINY_3D = (TINY_SCENE.replace("dimension = 2", "dimension = 3")
           .replace("box = [10.0, 10.0]", "box = [5.0, 5.0, 5.0]")
           .replace("rho_mean = 1.38", "rho_mean = 1.6"))


def test_library_is_built_and_loaded():
    """`make install` builds libpwrates.so beside the plugin, and the flows use it."""
    assert native.library() is not None, "libpwrates.so not installed: make install"
    assert native.isa() in ("avx2", "baseline")


def _images(su, K, seed):
    """K interior images between the (unrelaxed) endpoints with random mass and momentum
    perturbations (a state far from any stationary point)."""
    sc, g = su.scene, su.geometry
    A, B = endpoints.for_scene(sc)
    (mA, PA), (mB, PB) = A.initial(sc, g), B.initial(sc, g)
    M, P = linear_string(mA, PA, mB, PB, K + 2)
    rng = np.random.default_rng(seed)
    M = M[1:-1] * rng.uniform(0.9, 1.1, M[1:-1].shape)
    P = P[1:-1] + 0.05 * M[..., None] * rng.standard_normal(P[1:-1].shape)
    return M, P


@pytest.mark.parametrize("case", ["2d-chemical", "2d-particle", "2d-shear", "3d-chemical"])
def test_native_rates_equal_the_scipy_reference(case):
    if case == "3d-chemical":
        sc = S.parse(TINY_3D)
    elif case == "2d-particle":
        sc = S.parse(TINY_SCENE + 'force = "particle"\n')
    elif case == "2d-shear":
        sc = S.parse(TINY_SCENE + SHEAR)
    else:
        sc = S.parse(TINY_SCENE)
    su = driver.setup(sc)
    try:
        fl = su.flow
        assert fl.kernels is not None
        assert fl.chemical == (case != "2d-particle")
        M, P = _images(su, 5, seed=3)
        fr = fl.forces(M, P)
        if case == "2d-shear":
            assert fr.fext is not None and fr.phi is not None
        ref = fl.rate_parts_reference(M, P, fr)
        ref_mu = fl.chemical_force_reference(M, fr) if fl.chemical else None
        for isa in sorted({"baseline", native.isa()}):
            assert native.isa(isa) == isa  # the build really switched
            try:
                got = fl.rate_parts(M, P, fr)
                for name, a, b in zip(("dm_odd", "dP_odd", "dP_even"), got, ref):
                    assert a.shape == b.shape
                    scale = np.abs(b).max()
                    assert scale > 0
                    err = np.abs(a - b).max() / scale
                    assert err < TOL, f"{isa} {name}: {err:.2e}"
                if ref_mu is not None:
                    F = fl.chemical_force(M, fr)
                    err = np.abs(F - ref_mu).max() / np.abs(ref_mu).max()
                    assert err < TOL, f"{isa} chemical force: {err:.2e}"
            finally:
                native.isa("avx2")  # back to the best the CPU has
    finally:
        su.close()


def test_one_image_and_many_images_agree():
    """The rates of an image do not depend on the other images evaluated with it (the
    images of a block are independent columns; MPI ranks split the images): 1 image
    alone equals the same image inside a stack of 9, to 1e-15 of the largest entry
    (identical operations, only the position in the vector differs)."""
    su = driver.setup(S.parse(TINY_SCENE))
    try:
        fl = su.flow
        M, P = _images(su, 9, seed=5)
        fr = fl.forces(M, P)
        allp = fl.rate_parts(M, P, fr)
        k = 6
        one = fl.rate_parts(M[k:k + 1], P[k:k + 1], fl.forces(M[k:k + 1], P[k:k + 1]))
        for a, b in zip(allp, one):
            assert np.abs(a[k] - b[0]).max() <= 1e-15 * np.abs(a[k]).max()
    finally:
        su.close()


def test_per_image_sums_are_the_same_bits_in_any_block_of_images():
    """The string's sums per image (pyworkflow.runtime.native: wdot for the metric, kinetic,
    rowsum, Anderson's hdots and hcomb) equal their numpy formulas (1e-13 of the
    largest value: the same products summed in another order) and give each image the same bits in
    every contiguous block of 18 images (all 171 blocks; rows of 1,600 and 1,601
    entries, so the loops' tails are used; blocks copied, so their alignment moves).
    This is what makes the block-distributed string of a run under mpirun the serial
    one bit for bit (test_mpi_path.py); BLAS's (a * b) @ w is not split-invariant
    (measured here: thousands of its row results change with the rows around them).
    (Planted by hand in C++: a first loop over the entries up to the next 32-byte
    boundary, as BLAS kernels peel: fails.)"""
    rng = np.random.default_rng(1)
    K, d, m = 18, 2, 5
    for N in (1600, 1601):
        a, b = rng.standard_normal((K, N)), rng.standard_normal((K, N))
        w = rng.random(N)
        A, B = rng.standard_normal((K, N, d)), rng.standard_normal((K, N, d))
        wd = np.repeat(w, d)
        M = rng.random((K, N)) + 0.5
        full = [native.wdot(a, b, w), native.wdot(A, B, wd), native.kinetic(M, A), native.rowsum(M)]
        ref = [(a * b) @ w, (A * B).reshape(K, -1) @ wd,
               0.5 * np.sum(np.sum(A * A, axis=2) / M, axis=1), M.sum(axis=1)]
        for f, r in zip(full, ref):  # (relative to the largest: the dots cancel)
            np.testing.assert_allclose(f, r, rtol=0, atol=1e-13 * np.abs(r).max())
        n, nd = N, N * d
        H = rng.standard_normal((m, K * (n + nd)))
        u, v = rng.standard_normal(K * (n + nd)), rng.standard_normal(K * (n + nd))
        hd = native.hdots(H, m, K, n, nd, u, v)
        for c, x in enumerate((u, v)):
            r = (np.einsum("rkn,kn->rk", H[:, :K * n].reshape(m, K, n), x[:K * n].reshape(K, n))
                 + np.einsum("rkn,kn->rk", H[:, K * n:].reshape(m, K, nd), x[K * n:].reshape(K, nd)))
            np.testing.assert_allclose(hd[..., c], r, rtol=1e-13, atol=1e-13 * np.abs(r).max())
        g = rng.standard_normal(m)
        hc = native.hcomb(H, m, g, u)
        np.testing.assert_allclose(hc, u - g @ H, rtol=0, atol=1e-13 * np.abs(hc).max())

        def part(X, lo, hi):  # block lo..hi-1 of the stepper's layout [masses | momenta]
            return np.concatenate([X[..., lo * n:hi * n], X[..., K * n + lo * nd:K * n + hi * nd]], axis=-1)

        for lo in range(K):
            for hi in range(lo + 1, K + 1):
                s = slice(lo, hi)
                got = [native.wdot(a[s].copy(), b[s], w), native.wdot(A[s], B[s].copy(), wd),
                       native.kinetic(M[s].copy(), A[s]), native.rowsum(M[s].copy())]
                for f, gblock in zip(full, got):
                    assert np.array_equal(gblock, f[s]), (N, lo, hi)
                Hb = np.ascontiguousarray(part(H, lo, hi))
                assert np.array_equal(native.hdots(Hb, m, hi - lo, n, nd, part(u, lo, hi), part(v, lo, hi)),
                                      hd[:, s]), (N, lo, hi)
                assert np.array_equal(native.hcomb(Hb, m, g, part(u, lo, hi)), part(hc, lo, hi)), (N, lo, hi)
