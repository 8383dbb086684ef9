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
