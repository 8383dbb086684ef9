"""Constrained stochastic systems with a known quasi-potential, for
:mod:`pyworkflow.path.mam` (noise on p only, dq/dt = C p).

* :class:`LinearSystem`: dq = C p dt, dp = (Aq q + Ap p) dt + sqrt(2 eps) sigma dW.  With
  the full matrix A = [[0, C], [Aq, Ap]] and the degenerate noise a_full = diag(0, a), the
  stationary covariance eps Sigma solves A Sigma + Sigma A^T + 2 a_full = 0 (Lyapunov) and
  the quasi-potential is V(x) = x^T Sigma^-1 x / 2 (for a controllable pair (A, a_full):
  Sigma is then positive definite).  The damped oscillator q' = p, p' = -k q - g p with
  a = g is the case V = k q^2/2 + p^2/2, the energy, for any damping g (underdamped: the
  path spirals out of the origin).
* :class:`DoubleWell`: q' = p, p' = -U'(q) - g p + c q p^2 with U = (q^2 - 1)^2/4 and
  a = g: for c = 0 (a fluctuation-dissipation pair) V = U + p^2/2 and the barrier from
  q = -1 to the saddle (0, 0) is U(0) - U(-1) = 1/4 for every g; c != 0 adds a
  non-conservative force for the non-gradient checks (no closed form: the minimum can
  only lie below the action of the c = 0 path evaluated with the forcing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pyworkflow.path.mam import System


@dataclass
class LinearSystem(System):
    """Linear drift with constant noise on p: C (nq, np), Aq (np, nq), Ap (np, np),
    a (np, np) positive definite."""

    Cm: np.ndarray
    Aq: np.ndarray
    Ap: np.ndarray
    a: np.ndarray

    def __post_init__(self):
        self._ainv = np.linalg.inv(self.a)

    def C(self, P):
        return P @ self.Cm.T

    def CT(self, Y):
        return Y @ self.Cm

    def f(self, Q, P):
        return Q @ self.Aq.T + P @ self.Ap.T

    def f_vjp(self, Q, P, W):
        return W @ self.Aq, W @ self.Ap

    def solve(self, Q, Xi):
        return Xi @ self._ainv.T

    def full(self):
        """(A, a_full): the matrices of the whole state x = (q, p)."""
        nq, npp = self.Cm.shape
        A = np.block([[np.zeros((nq, nq)), self.Cm], [self.Aq, self.Ap]])
        a = np.zeros((nq + npp, nq + npp))
        a[nq:, nq:] = self.a
        return A, a

    def quasi_potential(self, x):
        """V(x) = x^T Sigma^-1 x / 2 from the Lyapunov equation (scipy)."""
        from scipy.linalg import solve_continuous_lyapunov

        A, a = self.full()
        Sig = solve_continuous_lyapunov(A, -2 * a)
        return 0.5 * float(x @ np.linalg.solve(Sig, x))


def oscillator(k: float = 2.0, g: float = 0.7) -> LinearSystem:
    """The damped oscillator q' = p, p' = -k q - g p, a = g (V = k q^2/2 + p^2/2)."""
    return LinearSystem(np.eye(1), np.array([[-k]]), np.array([[-g]]), np.array([[g]]))


@dataclass
class DoubleWell(System):
    """q' = p, p' = -U'(q) - g p + c q p^2 (q, p scalars, batches (K, 1)), a = g,
    U = (q^2 - 1)^2 / 4: minima q = +-1, saddle (0, 0), barrier 1/4 at c = 0."""

    g: float = 0.5
    c: float = 0.0

    def C(self, P):
        return P

    def CT(self, Y):
        return Y

    def f(self, Q, P):
        return -(Q**3 - Q) - self.g * P + self.c * Q * P**2

    def f_vjp(self, Q, P, W):
        return W * (-(3 * Q**2 - 1) + self.c * P**2), W * (-self.g + 2 * self.c * Q * P)

    def solve(self, Q, Xi):
        return Xi / self.g
