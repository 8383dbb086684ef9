"""The constrained minimum action method (pyworkflow.path.mam: noise on p only, the
noise-free linear constraint dq/dt = C p, the fluid's structure) against systems whose
quasi-potential is known independently (pyworkflow.testing.mam_systems):

* the damped oscillator q' = p, p' = -k q - g p with noise on p (a = g): V = k q^2/2 +
  p^2/2 exactly (fluctuation-dissipation), overdamped (g = 4) and underdamped (g = 0.7:
  the minimum action path spirals out of the origin);
* a linear non-normal system in 4 dimensions (2 q, 2 p) with degenerate noise: V =
  x^T Sigma^-1 x / 2 with Sigma from the Lyapunov equation (scipy);
* the double well q' = p, p' = q - q^3 - g p: barrier U(0) - U(-1) = 1/4 exactly;
* the exact gradient of the discrete augmented Lagrangian against central differences;
* every path satisfies the mass equation exactly (it is built from it).

Tolerances are the measured discretization errors with a margin (the action converges
from above as the images grow: second order on the overdamped oscillator, 4.5e-3,
1.1e-3, 2.6e-4 at 20, 40, 80 images)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_lyapunov
from scipy.optimize import approx_fprime

from pyworkflow.path import mam as M
from pyworkflow.testing.mam_systems import DoubleWell, LinearSystem, oscillator

LIN = LinearSystem(np.array([[1.0, 0.5], [0.0, 1.0]]), np.array([[-2.0, 0.3], [0.5, -1.0]]),
                   np.array([[-1.0, 3.0], [0.0, -1.5]]), np.array([[1.0, 0.3], [0.3, 0.5]]))
LIN_Q, LIN_P = np.array([1.0, 0.5]), np.array([0.3, -0.2])


def bump_path(system, K, T, q0, q1, p0, p1, Cm):
    """A first path: p linear between the ends plus a sine bump that brings q to q1
    (least squares through C), equal durations T / (K - 1)."""
    s = np.linspace(0.0, 1.0, K)
    P = (1 - s)[:, None] * p0 + s[:, None] * p1
    tau = np.full(K - 1, T / (K - 1))
    end = M.integrate_q(q0, P, tau, system)[-1]
    need = np.linalg.lstsq(Cm, (q1 - end) / (2 * T / np.pi), rcond=None)[0]
    P = P + np.sin(np.pi * s)[:, None] * need[None]
    return M.Path(M.integrate_q(q0, P, tau, system), P, tau)


def scalar_bump(system, K, q0, q1, T=5.0):
    return bump_path(system, K, T, np.array([q0]), np.array([q1]), np.zeros(1), np.zeros(1),
                     np.eye(1))


@pytest.mark.parametrize("quad", [0, 3])
def test_objective_gradient_against_finite_differences(quad):
    """The exact gradient of S + lam.g + mu/2 |g|^2 in (interior p, ln tau) against
    central differences (step 1e-6: truncation ~1e-12, round-off ~1e-10 of the
    objective): 1e-5 relative to the largest entry, for the linear system and for the
    nonlinear, non-gradient double well (c != 0), with the midpoint rule (quad 0) and
    with Gauss-Legendre on each segment's admissible path (quad 3)."""
    rng = np.random.default_rng(0)
    for system, path in ((LIN, bump_path(LIN, 12, 4.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm)),
                         (DoubleWell(g=0.5, c=0.7), scalar_bump(DoubleWell(g=0.5, c=0.7), 12, -1.0, 0.0))):
        prob = M.Problem(system, path.Q[0], path.P[0], path.Q[-1] + 0.1, path.P[-1], len(path.P),
                         lam=0.3 * np.ones(len(path.Q[0])), mu=2.0, quad=quad)
        z = prob.pack(path) + 0.05 * rng.standard_normal(len(prob.pack(path)))
        fd = approx_fprime(z, lambda x: M.objective(x, prob)[0], 1e-6)
        g = M.objective(z, prob)[1]
        assert np.max(np.abs(g - fd)) < 1e-5 * np.max(np.abs(fd))


@pytest.mark.parametrize("quad", [0, 3])
def test_exact_end_condition_and_its_gradient(quad):
    """With the end masses built in (Problem.exact: the last interior image's momentum
    absorbs the mass mismatch through C's pseudo-inverse) q_{K-1} = q_B to round-off,
    and the gradient equals central differences (step 1e-5: truncation ~1e-10) to 1e-8
    relative (measured 2e-11)."""
    rng = np.random.default_rng(3)
    for system, path in ((LIN, bump_path(LIN, 12, 4.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm)),
                         (DoubleWell(g=0.5, c=0.7), scalar_bump(DoubleWell(g=0.5, c=0.7), 12, -1.0, 0.0)),
                         (LIN, bump_path(LIN, 4, 4.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm))):
        prob = M.Problem(system, path.Q[0], path.P[0], path.Q[-1] + 0.1, path.P[-1], len(path.P),
                         exact=True, quad=quad)
        z = prob.pack(path) + 0.05 * rng.standard_normal(len(prob.pack(path)))
        built = prob.unpack(z)
        assert np.max(np.abs(built.Q[-1] - prob.qB)) < 1e-13
        f = lambda x: M.objective_exact(x, prob)[0]  # noqa: E731
        fd = np.array([(f(z + 1e-5 * e) - f(z - 1e-5 * e)) / 2e-5 for e in np.eye(len(z))])
        g = M.objective_exact(z, prob)[1]
        assert np.max(np.abs(g - fd)) < 1e-8 * np.max(np.abs(fd))


def _end_value(system, r):
    """V at the path's own last image (the end masses are the start path's, which the
    bump puts near, not exactly at, the target)."""
    return system.quasi_potential(np.concatenate([r.path.Q[-1], r.path.P[-1]]))


def test_gauss_rule_is_the_action_of_the_admissible_path():
    """The default rule (3 Gauss-Legendre nodes per segment) is the Freidlin-Wentzell
    action of the admissible path through the images (momenta linear in time on each
    segment, masses their integral: dq/dt = C p at every instant), exactly for a linear
    drift (the integrand is a polynomial of degree 4 in time): against composite
    Simpson on 4000 intervals per segment of that path, written out here (1e-12
    relative; Simpson's error ~1e-14), on a random path of the 4-D linear system; every
    segment's masses land on the next image."""
    rng = np.random.default_rng(5)
    K = 9
    P = rng.standard_normal((K, 2))
    tau = rng.uniform(0.2, 3.0, K - 1)
    path = M.Path(M.integrate_q(rng.standard_normal(2), P, tau, LIN), P, tau)
    a_inv = np.linalg.inv(LIN.a)
    total = 0.0
    for k in range(K - 1):
        t = np.linspace(0.0, tau[k], 4001)[:, None]
        dp = (P[k + 1] - P[k]) / tau[k]
        p = P[k] + t * dp
        q = path.Q[k] + (t * P[k] + 0.5 * t * t * dp) @ LIN.Cm.T  # q_k + int_0^t C p
        assert np.allclose(q[-1], path.Q[k + 1], rtol=0, atol=1e-12)
        xi = dp - (q @ LIN.Aq.T + p @ LIN.Ap.T)
        e = 0.25 * np.einsum("ti,ij,tj->t", xi, a_inv, xi)
        h = tau[k] / 4000
        total += h / 3 * (e[0] + e[-1] + 4 * e[1:-1:2].sum() + 2 * e[2:-1:2].sum())
    assert abs(M.action(path, LIN) - total) < 1e-12 * total


@pytest.mark.parametrize("quad, K, tol", [(0, 20, 6e-3), (0, 40, 1.5e-3), (3, 20, 5e-4)])
def test_overdamped_oscillator_reaches_its_energy(quad, K, tol):
    """V(1, 0) = k/2 = 1, from the one-bump path, whose end masses (0.9977 at 20 images)
    the minimizer keeps.  The midpoint rule (quad 0): 4.5e-3 (20 images), 1.1e-3 (40)
    below V(1, 0), and that is the end's offset: 1.7e-9 above V at the path's own end
    (for a quadratic V the midpoint rule's chain rule is exact, grad V(xbar) . dx = dV).
    Gauss-Legendre (quad 3, exact for a linear drift: the discrete action is the action
    of an admissible path) is an upper bound of V at the end: measured 2.6e-4 above it
    at 20 images (7.4e-5 at 40)."""
    system = oscillator(2.0, 4.0)
    r = M.minimize_action(scalar_bump(system, K, 0.0, 1.0), system, rounds=40, inner=500, quad=quad)
    assert r.converged and r.gap < 1e-8
    if quad == 0:
        assert abs(r.S - 1.0) < tol
    else:
        V = _end_value(system, r)
        assert -1e-10 < r.S - V < tol


def _spiral_path(system, K, T=25.0):
    """The exact path (the time reversal of the uphill flow x' = (A + 2 a Sigma^-1) x)
    sampled at K images of equal arc length, the masses integrated from the momenta."""
    A, a = system.full()
    Sig = solve_continuous_lyapunov(A, -2 * a)
    Mu = A + 2 * a @ np.linalg.inv(Sig)
    s = np.linspace(0.0, T, 2001)
    X = np.array([expm(-Mu * si) @ np.array([1.0, 0.0]) for si in s])[::-1]
    t = T - s[::-1]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    tk = np.interp(np.linspace(0.0, arc[-1], K), arc, t)
    P = np.array([expm(-Mu * (T - ti)) @ np.array([1.0, 0.0]) for ti in tk])[:, 1:]
    P[0] = 0.0
    tau = np.diff(tk)
    return M.Path(M.integrate_q(np.zeros(1), P, tau, system), P, tau)


@pytest.mark.parametrize("quad, tol", [(0, 5e-4), (3, 6e-3)])
def test_underdamped_oscillator_from_the_exact_spiral(quad, tol):
    """g = 0.7: the path spirals out of the origin.  From the exact path (images at
    equal arc length, masses integrated from the momenta, so the end is off by 0.22)
    the minimizer reaches V = 1 at 40 images: the midpoint rule within 5e-4 (measured
    1.1e-4; 7.7e-5 at 80, 4.7e-6 at 160), Gauss-Legendre from above (an admissible
    path), measured 3.9e-3 (1.1e-3 at 80: the piecewise-linear momenta of 8 images per
    half turn).  The one-bump path is a local minimum there (measured 7.5e-3 above V
    with the midpoint rule): the fluid starts from the string's path."""
    system = oscillator(2.0, 0.7)
    r = M.minimize_action(_spiral_path(system, 40), system, qB=np.array([1.0]), rounds=40,
                          inner=500, quad=quad)
    assert r.converged and r.gap < 1e-8
    if quad == 0:
        assert abs(r.S - 1.0) < tol
    else:
        assert -1e-10 < r.S - 1.0 < tol


@pytest.mark.parametrize("quad, K, tol", [(0, 40, 1e-3), (3, 20, 3e-2)])
def test_linear_non_normal_degenerate_system_against_lyapunov(quad, K, tol):
    """V(x*) = x*^T Sigma^-1 x* / 2 = 0.95784 (Lyapunov, with the degenerate noise
    diag(0, a)), from the bump path: the midpoint rule within 1e-3 relative at 40
    images (measured 3.4e-4; 7.7e-4 above V at the path's own end, 1.0e-2 at 20);
    Gauss-Legendre from above V at the path's own end, measured 1.9e-2 relative at 20
    images (5.8e-3 at 40); the mass equation holds on every segment to round-off."""
    path0 = bump_path(LIN, K, 5.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm)
    r = M.minimize_action(path0, LIN, rounds=40, inner=500, quad=quad)
    assert r.converged and r.gap < 1e-8
    if quad == 0:
        V = LIN.quasi_potential(np.concatenate([LIN_Q, LIN_P]))
        assert abs(r.S - V) < tol * V
    else:
        V = _end_value(LIN, r)
        assert -1e-10 < r.S - V < tol * V
    p = r.path
    mass = np.diff(p.Q, axis=0) - p.tau[:, None] * LIN.C(0.5 * (p.P[1:] + p.P[:-1]))
    assert np.max(np.abs(mass)) < 1e-12


@pytest.mark.parametrize("quad, K", [(0, 40), (3, 20)])
def test_double_well_barrier_and_the_non_gradient_force_lowers_nothing_below_it(quad, K):
    """g = 2: S(-1 -> saddle (0, 0)) = 1/4 within 1e-3 relative (measured: the midpoint
    rule 4.8e-4 at 40 images, Gauss-Legendre 3.0e-4 at 20).  With the non-conservative
    force (c = 0.7) the minimum lies below the action of the c = 0 path under that
    force (the minimum can only lower it)."""
    dw = DoubleWell(g=2.0)
    r = M.minimize_action(scalar_bump(dw, K, -1.0, 0.0), dw, rounds=40, inner=500, quad=quad)
    assert r.converged and abs(r.S - 0.25) < 1e-3 * 0.25
    forced = DoubleWell(g=2.0, c=0.7)
    rc = M.minimize_action(r.path, forced, rounds=40, inner=500, quad=quad)
    assert rc.converged and rc.gap < 1e-8
    assert rc.S <= M.action(r.path, forced, quad) + 1e-12
    assert abs(rc.S - 0.25) > 1e-3  # the force changes the answer


def test_a_long_segment_cannot_cross_the_barrier_unseen():
    """From one well (-1, 0) across the saddle to the other (1, 0) (g = 2: barrier 1/4)
    at 7 images.  The midpoint rule sees one point per segment: a segment that straddles
    the saddle evaluates the drift where it vanishes, and its duration grows without
    bound (measured: S = 1e-6 x the barrier, the segment 5x the mean; 0.0000x at 13
    images too).  The default rule (Gauss-Legendre on each segment's admissible path)
    sees the barrier along every segment: S stays above 1/4 (measured 1.0105x at 7
    images, 1.0026x at 13, 1.0012x at 25, 1.0003x at 49)."""
    dw = DoubleWell(g=2.0)
    start = scalar_bump(dw, 7, -1.0, 1.0)
    cheat = M.minimize_action(start, dw, rounds=4, inner=300, quad=0)
    assert cheat.S < 0.01 * 0.25  # the shortcut exists in this discretization
    r = M.minimize_action(start, dw, rounds=4, inner=300)
    assert r.gap < 1e-4
    assert 0.25 < r.S < 1.05 * 0.25


def test_redistribute_keeps_the_mass_equation_and_the_ends():
    """Equal arc length between rounds: ends kept, the mass equation exact, the
    segments far more even than before."""
    path = bump_path(LIN, 15, 5.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm)
    path = M.Path(path.Q, path.P, path.tau * np.linspace(0.2, 3.0, 14))
    path = M.Path(M.integrate_q(path.Q[0], path.P, path.tau, LIN), path.P, path.tau)
    r = M.redistribute(path, LIN)
    def spread(p):
        seg = np.linalg.norm(np.diff(np.hstack([p.Q, p.P]), axis=0), axis=1)
        return seg.max() / seg.min()

    assert np.array_equal(r.P[0], path.P[0]) and np.array_equal(r.P[-1], path.P[-1])
    mass = np.diff(r.Q, axis=0) - r.tau[:, None] * LIN.C(0.5 * (r.P[1:] + r.P[:-1]))
    assert np.max(np.abs(mass)) < 1e-12
    assert spread(r) < 0.5 * spread(path)  # measured: 1.5 against 12 (the masses are
    # integrated again, so the arc lengths are not exactly equal)
