"""The fixed-position fields as the constrained system of the minimum action method
(pyworkflow.path.mam_fluid.FluidSystem), against independent evaluations of the same
quantities on the tiny scene of conftest.py (400 particles), with and without [shear]:

* the drift b_P and the mass rate C P equal the downhill flow's remapped rates of
  pyworkflow.fixedpos.flow.Flow (scipy operators, the engine's forces) to 1e-12
  relative: the same sums in another order;
* the assembled friction matrix R applied to a velocity equals the engine's friction
  force -R v (1e-12);
* the noise metric's solve a^- xi (conjugate gradients) equals the direct sparse solve
  of B R B^T to 1e-9 (its tolerance 1e-10 times the condition of B);
* the exact gradient of the discrete action (vector-Jacobian products of JAX through
  the drift and the metric) against central differences along random directions, to
  1e-4 (the step's truncation: measured 5e-7 .. 3e-5 on shear-2d);
* each image keeps its total momentum (the noise conserves it)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

pytest.importorskip("jax")

from pyworkflow.path import mam as M  # noqa: E402
from pyworkflow.path.mam_fluid import FluidSystem  # noqa: E402
from pyworkflow.path.setup import setup  # noqa: E402

from conftest import TINY_SCENE, tiny_scene  # noqa: E402


def _images(su, K=5, seed=0):
    """K images between uniform vapor and a bump, with random momenta (non-trivial
    forces, friction and advection)."""
    rng = np.random.default_rng(seed)
    x = su.positions
    L = np.asarray(su.scene.box)
    r2 = np.sum((x - L / 2) ** 2, axis=1)
    m0 = su.flow.g.volume * su.scene.fluid.rho_mean
    bump = np.exp(-r2 / 4.0)
    M_ = np.stack([m0 * (1 + 0.3 * s * (bump - bump.mean())) for s in np.linspace(0, 1, K)])
    P_ = 0.02 * rng.standard_normal((K,) + x.shape) * m0[None, :, None]
    P_ -= P_.mean(axis=1, keepdims=True)
    return M_, P_


@pytest.fixture(scope="module", params=["plain", "shear"])
def system(request):
    if request.param == "plain":
        sc = tiny_scene(engine='"array"')
    else:
        from pyworkflow.config import scene as S

        sc = S.parse(TINY_SCENE.replace("[path]", 'engine = "array"\n[path]', 0)
                     .rstrip("\n") + '\nengine = "array"\n\n[shear]\nc = 0.05\nnx = 2\neps1 = 1.5\neps2 = 1.0\n')
    su = setup(sc)
    yield su, FluidSystem(su.flow)
    su.close()


def test_drift_and_mass_rate_equal_the_flow(system):
    su, fs = system
    M_, P_ = _images(su)
    K = len(M_)
    fr = su.flow.forces(M_, P_)
    bm, bP = su.flow.rates(M_, P_, fr, np.ones(K))
    f = fs.f(M_, P_.reshape(K, -1))
    assert np.max(np.abs(f - bP.reshape(K, -1))) < 1e-12 * np.max(np.abs(bP))
    assert np.max(np.abs(fs.C(P_.reshape(K, -1)) - bm)) < 1e-12 * np.max(np.abs(bm))
    R = fs.friction_matrix(M_[2])
    v = P_[2] / M_[2][:, None]
    assert np.max(np.abs(R @ v.ravel() + fr.ff[2].ravel())) < 1e-12 * np.max(np.abs(fr.ff[2]))


def test_metric_solve_equals_the_direct_solve(system):
    su, fs = system
    M_, _ = _images(su)
    n, d = fs.n, fs.d
    xi = np.random.default_rng(1).standard_normal((3, n * d))
    Y = fs.solve(M_[1:4], xi)
    B = su.flow.g.B.tocsc()
    for k in range(3):
        R = fs.friction_matrix(M_[1 + k])
        xp = spla.spsolve(B, xi[k].reshape(n, d))
        xp -= xp.mean(axis=0)
        y = np.zeros(n * d)
        y[d:] = spla.spsolve(R[d:, d:].tocsc(), xp.ravel()[d:])
        y = y.reshape(n, d)
        y -= y.mean(axis=0)
        exact = spla.spsolve(B.T.tocsc(), y).ravel()  # B^-T R^+ B^-1 xi
        assert np.max(np.abs(Y[k] - exact)) < 1e-9 * np.max(np.abs(exact))


def test_action_gradient_against_finite_differences(system):
    su, fs = system
    M_, P_ = _images(su)
    K = len(M_)
    P0 = P_.reshape(K, -1)
    path = M.Path(M.integrate_q(M_[0], P0, np.full(K - 1, 2.0), fs), P0, np.full(K - 1, 2.0))
    prob = M.Problem(fs, path.Q[0], P0[0], M_[-1], P0[-1], K, mu=1.0, lam=0.1 * np.ones(fs.n))
    z = prob.pack(path)
    L, g = M.objective(z, prob)
    n = (K - 2) * fs.n * fs.d
    rng = np.random.default_rng(2)
    for _ in range(3):
        v = rng.standard_normal(len(z))
        v[:n] = fs.project_p(v[:n].reshape(K - 2, -1)).ravel()
        v *= 1e-4 * np.linalg.norm(z) / np.linalg.norm(v)
        fd = (M.objective(z + v, prob)[0] - M.objective(z - v, prob)[0]) / 2
        assert abs(fd - g @ v) < 1e-4 * abs(fd)
    # the momenta's gradient has no total-momentum part: each image keeps its total
    gP = g[:n].reshape(K - 2, fs.n, fs.d)
    assert np.max(np.abs(gP.sum(axis=1))) < 1e-10 * np.max(np.abs(gP)) * fs.n


def _modal_setup(su, fs, K=5, seed=3):
    """A path of K images (tau random in [0.5, 3]) and its round's preconditioner, with
    the reference at the first image."""
    M_, P_ = _images(su, K)
    tau = np.random.default_rng(seed).uniform(0.5, 3.0, K - 1)
    P0 = P_.reshape(K, -1)
    path = M.Path(M.integrate_q(M_[0], P0, tau, fs), P0, tau)
    fs.reference(M_[0])
    return M_, path, fs.preconditioner(path)


def test_modal_preconditioner_is_the_dense_quadratic_form(system):
    """The per-mode change of variables (ModalPreconditioner, the fluid's default)
    against its definition written image by image with dense matrices: for a variation
    delta u (null modes zero) and delta p = to_p(u0 + delta u) - to_p(u0),

        |delta u|^2 = sum_k |dx_{k+1} - dx_k|^2_{R^+} / tau_k
                      + (tau_k / mbar^2) |(dx_k + dx_{k+1}) / 2|^2_R,

    dx = B^-1 delta p (the end images' variations zero; R^+ the dense pseudo-inverse of
    the assembled friction matrix at the reference, not its eigenvectors), so the
    preconditioner's metric is symmetric positive definite on the momenta of fixed
    totals; to_u inverts to_p; grad_u is the adjoint (grad_u(G) . delta u = G . delta p);
    a step along grad_u keeps every image's total momentum (the noise conserves it)."""
    from pyworkflow.path.mam_fluid import ModalPreconditioner

    su, fs = system
    M_, path, pre = _modal_setup(su, fs)
    assert isinstance(pre, ModalPreconditioner)
    K, n, d = len(path.P), fs.n, fs.d
    Pi = path.P[1:-1]
    u0 = pre.to_u(Pi)
    np.testing.assert_allclose(pre.to_p(u0), Pi, rtol=0, atol=1e-11 * np.max(np.abs(Pi)))
    rng = np.random.default_rng(4)
    du = rng.standard_normal(u0.shape)
    du[:, pre.null] = 0.0
    dP = pre.to_p(u0 + du) - pre.to_p(u0)
    R = fs.friction_matrix(M_[0]).toarray()
    Rp = np.linalg.pinv(R, rcond=1e-9, hermitian=True)
    mbar = float(M_[0].mean())
    B = su.flow.g.B.tocsc()
    X = np.zeros((K, n * d))
    X[1:-1] = [spla.spsolve(B, p.reshape(n, d)).ravel() for p in dP]
    dX, Xm = np.diff(X, axis=0), 0.5 * (X[1:] + X[:-1])
    form = sum(dX[k] @ Rp @ dX[k] / path.tau[k] + path.tau[k] / mbar**2 * (Xm[k] @ R @ Xm[k])
               for k in range(K - 1))
    assert abs(form - np.sum(du * du)) < 1e-8 * np.sum(du * du)
    G = rng.standard_normal(Pi.shape)
    gu = pre.grad_u(G)
    assert abs(np.sum(gu * du) - np.sum(G * dP)) < 1e-9 * np.sqrt(np.sum(gu * gu) * np.sum(du * du))
    step = pre.to_p(u0 - gu) - Pi  # the unpreconditioned-descent step in u, seen in p
    tot = step.reshape(K - 2, n, d).sum(axis=1)
    assert np.max(np.abs(tot)) < 1e-10 * np.max(np.abs(step)) * n


@pytest.mark.parametrize("system", ["plain"], indirect=True)
def test_modal_preconditioner_lowers_the_action_faster_than_the_images_one(system, tiny_path):
    """From the string's path of the tiny scene at c = 0 (7 images; its action 10.5x the
    barrier with the mass equation's durations), a few L-BFGS iterations with the
    per-mode preconditioner (the fluid's default) lower S further than as many with the
    images' tridiagonal one (pyworkflow.path.mam.Preconditioner): measured after 4, 6,
    8, 12 iterations of each 0.94, 0.89, 0.835, 0.80 x (8: S 0.5448 against 0.6522; the
    barrier 0.419; the start 10.5x the barrier by the Gauss rule)."""
    from pyworkflow.path.action import path_action

    su, fs = system
    st = tiny_path["state"]
    K = len(st.mass)
    fs.reference(st.mass[0])
    pa = path_action(su.flow, st.mass, st.momentum)
    tau = np.where(np.isfinite(pa.dt) & (pa.dt > 0), pa.dt, 1.0)
    P0 = np.array(st.momentum).reshape(K, -1)
    path = M.Path(M.integrate_q(st.mass[0], P0, tau, fs), P0, tau)
    kw = dict(qB=st.mass[-1], rounds=1, inner=8, mu=100.0)
    modal = M.minimize_action(path, fs, **kw)
    images = M.minimize_action(path, fs, preconditioner=lambda p: M.Preconditioner(p.tau), **kw)
    assert modal.S < 0.9 * images.S, (modal.S, images.S)
