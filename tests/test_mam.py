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


def test_objective_gradient_against_finite_differences():
    """The exact gradient of S + lam.g + mu/2 |g|^2 in (interior p, ln tau) against
    central differences (step 1e-6: truncation ~1e-12, round-off ~1e-10 of the
    objective): 1e-5 relative to the largest entry, for the linear system and for the
    nonlinear, non-gradient double well (c != 0)."""
    rng = np.random.default_rng(0)
    for system, path in ((LIN, bump_path(LIN, 12, 4.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm)),
                         (DoubleWell(g=0.5, c=0.7), scalar_bump(DoubleWell(g=0.5, c=0.7), 12, -1.0, 0.0))):
        prob = M.Problem(system, path.Q[0], path.P[0], path.Q[-1] + 0.1, path.P[-1], len(path.P),
                         lam=0.3 * np.ones(len(path.Q[0])), mu=2.0)
        z = prob.pack(path) + 0.05 * rng.standard_normal(len(prob.pack(path)))
        fd = approx_fprime(z, lambda x: M.objective(x, prob)[0], 1e-6)
        g = M.objective(z, prob)[1]
        assert np.max(np.abs(g - fd)) < 1e-5 * np.max(np.abs(fd))


def test_exact_end_condition_and_its_gradient():
    """With the end masses built in (Problem.exact: the last interior image's momentum
    absorbs the mass mismatch through C's pseudo-inverse) q_{K-1} = q_B to round-off,
    and the gradient equals central differences (step 1e-5: truncation ~1e-10) to 1e-8
    relative (measured 2e-11)."""
    rng = np.random.default_rng(3)
    for system, path in ((LIN, bump_path(LIN, 12, 4.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm)),
                         (DoubleWell(g=0.5, c=0.7), scalar_bump(DoubleWell(g=0.5, c=0.7), 12, -1.0, 0.0)),
                         (LIN, bump_path(LIN, 4, 4.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm))):
        prob = M.Problem(system, path.Q[0], path.P[0], path.Q[-1] + 0.1, path.P[-1], len(path.P),
                         exact=True)
        z = prob.pack(path) + 0.05 * rng.standard_normal(len(prob.pack(path)))
        built = prob.unpack(z)
        assert np.max(np.abs(built.Q[-1] - prob.qB)) < 1e-13
        f = lambda x: M.objective_exact(x, prob)[0]  # noqa: E731
        fd = np.array([(f(z + 1e-5 * e) - f(z - 1e-5 * e)) / 2e-5 for e in np.eye(len(z))])
        g = M.objective_exact(z, prob)[1]
        assert np.max(np.abs(g - fd)) < 1e-8 * np.max(np.abs(fd))


@pytest.mark.parametrize("K, tol", [(20, 6e-3), (40, 1.5e-3)])
def test_overdamped_oscillator_reaches_its_energy(K, tol):
    """V(1, 0) = k/2 = 1: measured 4.5e-3 (20 images), 1.1e-3 (40); the error of the
    discrete action is positive there and falls with the images."""
    system = oscillator(2.0, 4.0)
    r = M.minimize_action(scalar_bump(system, K, 0.0, 1.0), system, rounds=40, inner=500)
    assert r.converged and r.gap < 1e-8
    assert abs(r.S - 1.0) < tol


def test_underdamped_oscillator_from_the_exact_spiral():
    """g = 0.7: the path spirals out of the origin.  From the exact path (the time
    reversal of the uphill flow x' = (A + 2 a Sigma^-1) x, images at equal arc length,
    masses integrated from the momenta, so the end is off by 0.22) the minimizer reaches
    V = 1 within 5e-4 at 40 images (measured 1.1e-4; 7.7e-5 at 80, 4.7e-6 at 160).  The
    one-bump path is a local minimum there (measured 7.5e-3 above V): the fluid starts
    from the string's path."""
    system = oscillator(2.0, 0.7)
    A, a = system.full()
    Sig = solve_continuous_lyapunov(A, -2 * a)
    Mu = A + 2 * a @ np.linalg.inv(Sig)
    T, K = 25.0, 40
    s = np.linspace(0.0, T, 2001)
    X = np.array([expm(-Mu * si) @ np.array([1.0, 0.0]) for si in s])[::-1]
    t = T - s[::-1]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    tk = np.interp(np.linspace(0.0, arc[-1], K), arc, t)
    P = np.array([expm(-Mu * (T - ti)) @ np.array([1.0, 0.0]) for ti in tk])[:, 1:]
    P[0] = 0.0
    tau = np.diff(tk)
    path0 = M.Path(M.integrate_q(np.zeros(1), P, tau, system), P, tau)
    r = M.minimize_action(path0, system, qB=np.array([1.0]), rounds=40, inner=500)
    assert r.converged and r.gap < 1e-8
    assert abs(r.S - 1.0) < 5e-4


def test_linear_non_normal_degenerate_system_against_lyapunov():
    """V(x*) = x*^T Sigma^-1 x* / 2 = 0.95784 (Lyapunov, with the degenerate noise
    diag(0, a)); the minimized action within 1e-3 relative at 40 images (measured
    2.9e-4), from the bump path; the mass equation holds on every segment to round-off."""
    V = LIN.quasi_potential(np.concatenate([LIN_Q, LIN_P]))
    path0 = bump_path(LIN, 40, 5.0, np.zeros(2), LIN_Q, np.zeros(2), LIN_P, LIN.Cm)
    r = M.minimize_action(path0, LIN, rounds=40, inner=500)
    assert r.converged and r.gap < 1e-8
    assert abs(r.S - V) < 1e-3 * V
    p = r.path
    mass = np.diff(p.Q, axis=0) - p.tau[:, None] * LIN.C(0.5 * (p.P[1:] + p.P[:-1]))
    assert np.max(np.abs(mass)) < 1e-12


def test_double_well_barrier_and_the_non_gradient_force_lowers_nothing_below_it():
    """g = 2: S(-1 -> saddle (0, 0)) = 1/4 within 1e-3 relative at 40 images (measured
    4.8e-4).  With the non-conservative force (c = 0.7) the minimum lies below the
    action of the c = 0 path under that force (the minimum can only lower it)."""
    dw = DoubleWell(g=2.0)
    r = M.minimize_action(scalar_bump(dw, 40, -1.0, 0.0), dw, rounds=40, inner=500)
    assert r.converged and abs(r.S - 0.25) < 1e-3 * 0.25
    forced = DoubleWell(g=2.0, c=0.7)
    rc = M.minimize_action(r.path, forced, rounds=40, inner=500)
    assert rc.converged and rc.gap < 1e-8
    assert rc.S <= M.action(r.path, forced) + 1e-12
    assert abs(rc.S - 0.25) > 1e-3  # the force changes the answer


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
