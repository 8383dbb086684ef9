"""Minimum action paths with a noise-free linear constraint (the fluid's structure).

The fixed-position fields are x = (q, p): q the cell masses (no noise), p the cell
momenta, with

    dq/dt = C p                                  (linear, noise-free: the mass equation)
    dp/dt = f(q, p) + sqrt(2 eps) sigma(q) dW,   a(q) = sigma sigma^T  (noise on p only),

so a path must satisfy dq/dt = C p exactly and its Freidlin-Wentzell action is

    S = (1/4) int xi^T a(q)^+ xi dt,   xi = dp/dt - f(q, p)

(probability ~ exp(-S / eps); with the fluid's eps = kT, a = B R B^T, the normalization
of :mod:`pyworkflow.path.action`).  The geometric method of
:mod:`pyworkflow.path.gmam` needs an invertible a; here a is degenerate and the time
cannot be eliminated pointwise, so the path carries its durations.

Discretization: images x_0 .. x_{K-1}, segment durations tau_k > 0; on each segment the
momenta are linear in time and the masses their exact integral (quadratic), so the
piecewise path is admissible (dq/dt = C p at every instant) and

    q_{k+1} - q_k = tau_k C pbar_k,   xi_k(s) = (p_{k+1} - p_k) / tau_k - f(q(s), p(s)),
    S = (1/4) sum_k tau_k sum_i w_i xi_k(s_i) . a(q(s_i))^+ xi_k(s_i),

with ``quad`` = 3 Gauss-Legendre nodes s_i per segment (the default, :data:`QUAD`,
:func:`quadrature`): the discrete action is the Freidlin-Wentzell action of that
admissible path up to the quadrature error (none for a linear drift and constant
metric: degree 4 in s), so S is an upper bound of the quasi-potential at the path's
end, and a segment is charged for everything it passes through.  ``quad = 0`` is the
former midpoint rule, xi_k = dp_k / tau_k - f(qbar_k, pbar_k) at the mean state only.
Why the midpoint rule was replaced: with the durations free it has a shortcut.  A
segment that straddles a saddle evaluates the drift where it (nearly) vanishes, and its
duration grows without bound at no cost (for a gradient system the midpoint rule's
chain rule grad V(xbar) . dx = dV is exact only for a quadratic V).  Measured: the double
well from one minimum across the saddle to the other (tests/test_mam.py: g = 2, barrier
1/4) gives S = 0.0000 x the barrier at 7 and 13 images (one segment 5x, 10x the mean
length); on the fluid's tiny scene at c = 0 S fell to 0.30, 0.14 x the barrier (one
segment 4.3x the mean, tau = 116, from vapor to droplet).  With Gauss-Legendre (3
nodes): the double well 1.039, 1.0105, 1.0026, 1.0012, 1.0003 x the barrier at 5, 7, 13,
25, 49 images (2 nodes: 1.093, 1.018, 1.0026, 1.0007; 1 node on the admissible path
takes the shortcut like the midpoint rule), and the fluid stays above its barrier and
approaches it as the images grow: 1.085, 1.028, 1.017 x at 7, 13, 25 images after 1600,
600, 600 iterations (13 and 25 not yet converged; analysis/study_mam_fluid.py).  The price: 3 drift and
metric evaluations per segment, and on the linear test systems, where the midpoint
rule's chain rule is exact, a larger (but one-sided) error: the damped oscillator
2.6e-4 above V at 20 images (midpoint rule 1.7e-9), the underdamped spiral 3.9e-3 at 40
(1.1e-4), the 4-D linear system 1.9e-2, 5.8e-3 at 20, 40 (1.0e-2, 7.7e-4).

The unknowns are the interior momenta p_1 .. p_{K-2} and s_k = ln tau_k; the masses
follow from the constraint, q_k = q_0 + sum_{j<k} tau_j C pbar_j, so every iterate
satisfies the mass equation exactly, and the end condition q_{K-1} = q_B is kept by an
augmented Lagrangian (or, ``exact=True``, built in: the last interior image's momentum
takes the correction C^+ v that lands on q_B, :meth:`Problem.unpack_exact`; measured on
the 4-D linear system with the midpoint rule: as accurate at 20 images in half the
iterations, but 7x less accurate at 40 within 20,000 iterations, so the Lagrangian is
the default).  Minimized by L-BFGS with the exact gradient of the discrete action
(:func:`objective`; the chain rule through the nodes' states and the adjoint of the
cumulative sum), the momenta preconditioned by the action's stiff part
(:meth:`System.preconditioner`: by default :class:`Preconditioner`, the tridiagonal of
the kinetic term in the images; the fluid's, per eigenmode of its friction matrix,
:class:`pyworkflow.path.mam_fluid.ModalPreconditioner`).  The durations are free, so the images place themselves
(measured: arc lengths within 0.04-5.5 of their mean on the linear test system);
:func:`redistribute` (equal arc length between rounds, ``spread=True``) is available but
measured worse there (the time interpolation perturbs the path more than the optimizer
gains).  From a stable point the optimal path takes infinite time: the discrete path's
total time is set by the resolution near that point.  The action has local minima for
underdamped systems (paths that spiral fewer times): start from a good path (the
fluid: the string's path, whose time comes from the mass equation).
pyworkflow.path.gmam_run still refuses to call a path converged while a segment is
longer than 3x the mean (under-resolved, whatever the rule).

A :class:`System` provides the drift, its vector-Jacobian products, the linear map C
and the metric solve; the systems with a known answer are in
:mod:`pyworkflow.testing.mam_systems`.  Units are those of q, p and t; S has the units
of eps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cholesky_banded, solve_banded


class System:
    """The constrained stochastic system, on batches of K points (leading axis).

    Shapes: Q (K, nq), P (K, np).  ``C(P)`` -> (K, nq) and ``CT(Y)`` -> (K, np) the
    linear map of the mass equation and its transpose; ``f(Q, P)`` -> (K, np) the drift
    of p; ``f_vjp(Q, P, W)`` -> (J_q^T W (K, nq), J_p^T W (K, np)); ``solve(Q, Xi)`` ->
    Y = a(q)^+ Xi (K, np) (Xi projected on the range of a first, if a is singular);
    ``quad_grad(Q, Y)`` -> d/dq (Y^T a(q) Y) at fixed Y (K, nq), zero for a constant
    metric; ``project_p(G)``: the momenta's gradient on the allowed directions; ``weights`` -> (wq (nq,), wp (np,)): the metric of the arc length."""

    def C(self, P):
        raise NotImplementedError

    def CT(self, Y):
        raise NotImplementedError

    def f(self, Q, P):
        raise NotImplementedError

    def f_vjp(self, Q, P, W):
        raise NotImplementedError

    def solve(self, Q, Xi):
        raise NotImplementedError

    def quad_grad(self, Q, Y):
        return np.zeros(Q.shape)

    def project_p(self, G):
        """The momenta's gradient G (K, np) on the directions a path may move in
        (default: all; the fluid keeps each image's total momentum)."""
        return G

    def C_solve(self, r, npp: int):
        """The smallest allowed momentum dp (npp,) with C dp = r (r (nq,) in the range
        of C): the correction that puts the last image's masses on q_B.  Default: the
        pseudo-inverse of the dense C (small systems)."""
        return self._C_pinv(npp) @ r

    def C_solve_T(self, g, npp: int):
        """The adjoint of :meth:`C_solve`: <g, C_solve(r)> = <C_solve_T(g), r>, (nq,)."""
        return self._C_pinv(npp).T @ g

    def _C_pinv(self, npp):
        if getattr(self, "_Cp", None) is None:
            self._Cp = np.linalg.pinv(self.C(np.eye(npp)).T)  # (npp, nq)
        return self._Cp

    def weights(self, nq, np_):
        return np.ones(nq), np.ones(np_)

    def preconditioner(self, path):
        """The change of variables of the interior momenta for a round that starts at
        ``path`` (an object with ``to_u``, ``to_p``, ``grad_u`` as :class:`Preconditioner`):
        by default :class:`Preconditioner` of its durations; the fluid's system returns
        its per-mode one (:class:`pyworkflow.path.mam_fluid.ModalPreconditioner`)."""
        return Preconditioner(path.tau)


@dataclass
class Path:
    """A discrete path: masses Q (K, nq), momenta P (K, np), durations tau (K-1,)."""

    Q: np.ndarray
    P: np.ndarray
    tau: np.ndarray

    @property
    def time(self):
        """Time of each image from the first, (K,)."""
        return np.concatenate([[0.0], np.cumsum(self.tau)])


def integrate_q(q0, P, tau, system: System):
    """q_k = q_0 + sum_{j<k} tau_j C pbar_j, (K, nq): the masses the constraint gives."""
    inc = tau[:, None] * system.C(0.5 * (P[1:] + P[:-1]))
    return np.concatenate([q0[None], q0[None] + np.cumsum(inc, axis=0)])


QUAD = 3  # Gauss-Legendre points per segment (0: the midpoint rule at the mean state)


def quadrature(quad: int = QUAD):
    """The rule of one segment: nodes s (n,) in (0, 1), weights w (n,) (sum 1), and the
    masses' coefficients alpha, beta (n,): at node s the state is p(s) = (1 - s) p_k +
    s p_{k+1} and q(s) = q_k + tau_k C (alpha p_k + beta p_{k+1}).  ``quad`` >= 1: Gauss-
    Legendre on the segment's own admissible path (p linear in time, so q quadratic,
    alpha = s - s^2/2, beta = s^2/2: dq/dt = C p at every instant, and q(1) = q_{k+1});
    ``quad`` = 0: the midpoint rule at the mean state (qbar, pbar) (alpha = beta = 1/4)."""
    if quad == 0:
        h = np.array([0.5])
        return h, np.ones(1), np.array([0.25]), np.array([0.25])
    x, w = np.polynomial.legendre.leggauss(int(quad))
    s = 0.5 * (x + 1.0)
    return s, 0.5 * w, s - 0.5 * s * s, 0.5 * s * s


def _nodes(Q, P, tau, system: System, quad: int):
    """The states at the quadrature nodes, (K-1, n, nq) and (K-1, n, np), and C p_k (K, nq)."""
    s, w, al, be = quadrature(quad)
    CP = system.C(P)
    Qn = Q[:-1, None] + tau[:, None, None] * (al[None, :, None] * CP[:-1, None] + be[None, :, None] * CP[1:, None])
    Pn = (1.0 - s)[None, :, None] * P[:-1, None] + s[None, :, None] * P[1:, None]
    return Qn, Pn, CP


def segment_actions(path: Path, system: System, quad: int = QUAD):
    """(1/4) tau_k sum_i w_i xi_ki . a^+ xi_ki per segment (K-1,) (:func:`quadrature`),
    with xi (K-1, n, np) and y = a^+ xi (K-1, n, np) at the nodes."""
    Q, P, tau = path.Q, path.P, path.tau
    K1 = len(tau)
    Qn, Pn, _ = _nodes(Q, P, tau, system, quad)
    n = Qn.shape[1]
    Qf, Pf = Qn.reshape(K1 * n, -1), Pn.reshape(K1 * n, -1)
    xi = (np.diff(P, axis=0) / tau[:, None])[:, None] - system.f(Qf, Pf).reshape(K1, n, -1)
    y = system.solve(Qf, xi.reshape(K1 * n, -1)).reshape(K1, n, -1)
    w = quadrature(quad)[1]
    return 0.25 * tau * np.einsum("kni,kni,n->k", xi, y, w), xi, y


def action(path: Path, system: System, quad: int = QUAD) -> float:
    """The discrete action S of a path (units of eps)."""
    return float(np.sum(segment_actions(path, system, quad)[0]))


@dataclass
class Problem:
    """Fixed data of a minimization: the end images (q_A, p_A), (q_B, p_B), the number
    of images K and the constraint's multiplier ``lam`` (nq,) and penalty ``mu``."""

    system: System
    qA: np.ndarray
    pA: np.ndarray
    qB: np.ndarray
    pB: np.ndarray
    K: int
    lam: np.ndarray = None
    mu: float = 1.0

    def __post_init__(self):
        if self.lam is None:
            self.lam = np.zeros_like(self.qA)

    exact: bool = False  # the end masses by construction (unpack_exact) instead of the
    # augmented Lagrangian
    quad: int = QUAD  # the segment's quadrature (:func:`quadrature`)

    def unpack(self, z) -> Path:
        if self.exact:
            return self.unpack_exact(z)[0]
        npp = len(self.pA)
        n = (self.K - 2) * npp
        P = np.concatenate([self.pA[None], z[:n].reshape(self.K - 2, npp), self.pB[None]])
        tau = np.exp(z[n:])
        return Path(integrate_q(self.qA, P, tau, self.system), P, tau)

    def unpack_exact(self, z):
        """The path of z with the end condition built in: the last interior image's
        momentum p_{K-2} = Pi u_{K-2} + C_solve(v), v the mass rate that brings q_{K-1}
        to q_B exactly (Pi: the projector on the allowed momenta with C dp = 0).
        Returns (path, v)."""
        sysm, K = self.system, self.K
        npp = len(self.pA)
        n = (K - 2) * npp
        P = np.concatenate([self.pA[None], z[:n].reshape(K - 2, npp), self.pB[None]])
        tau = np.exp(z[n:])
        Q = integrate_q(self.qA, P[:-2], tau[:-2], sysm) if K > 3 else self.qA[None]
        ta, tb = tau[-2], tau[-1]
        X = self.qB - Q[-1] - 0.5 * ta * sysm.C(P[-3][None])[0] - 0.5 * tb * sysm.C(P[-1][None])[0]
        v = 2.0 * X / (ta + tb)
        u = P[-2]
        P[-2] = u - sysm.C_solve(sysm.C(u[None])[0], npp) + sysm.C_solve(v, npp)
        return Path(integrate_q(self.qA, P, tau, sysm), P, tau), v

    def pack(self, path: Path):
        return np.concatenate([path.P[1:-1].ravel(), np.log(path.tau)])

    def end_gap(self, path: Path):
        """q_{K-1} - q_B (nq,): the residual of the end condition."""
        return path.Q[-1] - self.qB


def objective(z, prob: Problem):
    """The augmented Lagrangian S + lam . g + (mu/2) |g|^2 (g = q_{K-1} - q_B) and its
    exact gradient with respect to z = (interior p, ln tau)."""
    sysm = prob.system
    path = prob.unpack(z)
    Q, P, tau = path.Q, path.P, path.tau
    K1 = len(tau)
    s, w, al, be = quadrature(prob.quad)
    n = len(s)
    Qn, Pn, CP = _nodes(Q, P, tau, sysm, prob.quad)
    Qf, Pf = Qn.reshape(K1 * n, -1), Pn.reshape(K1 * n, -1)
    dP = np.diff(P, axis=0)
    xi = (dP / tau[:, None])[:, None] - sysm.f(Qf, Pf).reshape(K1, n, -1)
    y = sysm.solve(Qf, xi.reshape(K1 * n, -1)).reshape(K1, n, -1)
    e = np.einsum("kni,kni->kn", xi, y)  # xi . a^+ xi at each node
    S = 0.25 * float(np.sum(tau * (e @ w)))
    g = Q[-1] - prob.qB
    L = S + float(prob.lam @ g) + 0.5 * prob.mu * float(g @ g)
    # d(xi^T a^+ xi) = 2 y . dxi - y^T da y
    yf = y.reshape(K1 * n, -1)
    gJq, gJp = sysm.f_vjp(Qf, Pf, yf)
    qg = sysm.quad_grad(Qf, yf)
    tw = (tau[:, None] * w[None, :])[:, :, None]  # tau_k w_i
    gPn = -0.5 * tw * gJp.reshape(K1, n, -1)  # d/d p(s_i)
    gQn = -0.5 * tw * gJq.reshape(K1, n, -1) - 0.25 * tw * qg.reshape(K1, n, -1)  # d/d q(s_i)
    ybar = np.einsum("kni,n->ki", y, w)
    gtau = 0.25 * (e @ w) - 0.5 * np.einsum("ki,ki->k", ybar, dP) / tau
    gdP = 0.5 * ybar  # d/d(dP_k)
    gP = np.zeros_like(P)
    gP[1:] += gdP + np.einsum("kni,n->ki", gPn, s)
    gP[:-1] += -gdP + np.einsum("kni,n->ki", gPn, 1.0 - s)
    # q(s_i) = q_k + tau_k C (alpha_i p_k + beta_i p_{k+1})
    ga, gb = np.einsum("kni,n->ki", gQn, al), np.einsum("kni,n->ki", gQn, be)
    gtau = gtau + np.einsum("ki,ki->k", ga, CP[:-1]) + np.einsum("ki,ki->k", gb, CP[1:])
    gP[:-1] += tau[:, None] * sysm.CT(ga)
    gP[1:] += tau[:, None] * sysm.CT(gb)
    gQ = np.zeros_like(Q)
    gQ[:-1] += gQn.sum(axis=1)
    gQ[-1] += prob.lam + prob.mu * g
    # q_k = q_0 + sum_{j<k} tau_j C pbar_j: segment j feeds every q_k with k > j
    H = np.cumsum(gQ[:0:-1], axis=0)[::-1]  # H_j = sum_{k>j} gQ_k, (K-1, nq)
    gtau = gtau + np.einsum("ki,ki->k", H, 0.5 * (CP[1:] + CP[:-1]))
    CH = tau[:, None] * sysm.CT(H)
    gP[1:] += 0.5 * CH
    gP[:-1] += 0.5 * CH
    grad = np.concatenate([sysm.project_p(gP[1:-1]).ravel(), tau * gtau])
    return L, grad


def objective_exact(z, prob: Problem):
    """The action S of :meth:`Problem.unpack_exact` (the end condition exact) and its
    gradient with respect to z = (interior u, ln tau): :func:`objective` of the built
    path, then the chain rule through the last interior image's correction."""
    sysm, K = prob.system, prob.K
    npp = len(prob.pA)
    n = (K - 2) * npp
    path, v = prob.unpack_exact(z)
    P, tau = path.P, path.tau
    free = Problem(sysm, prob.qA, prob.pA, prob.qB, prob.pB, K, lam=np.zeros_like(prob.qA), mu=0.0,
                   quad=prob.quad)
    S, g = objective(free.pack(path), free)
    gP = g[:n].reshape(K - 2, npp).copy()
    gtau = g[n:] / tau
    g2 = gP[-1].copy()
    # p_{K-2} = u - G C u + G v: d/du = (I - C^T G^T) g2, and g_v = G^T g2
    gv = sysm.C_solve_T(g2, npp)
    gP[-1] = g2 - sysm.CT(gv[None])[0]
    # v = 2 (q_B - q_{K-3} - ta/2 C p_{K-3} - tb/2 C p_{K-1}) / (ta + tb)
    ta, tb = tau[-2], tau[-1]
    s = ta + tb
    Cp3, Cp1 = sysm.C(P[-3][None])[0], sysm.C(P[-1][None])[0]
    gtau[-2] += float(gv @ (-v / s - Cp3 / s))
    gtau[-1] += float(gv @ (-v / s - Cp1 / s))
    if K > 3:
        gP[-2] += -(ta / s) * sysm.CT(gv[None])[0]  # p_{K-3} is interior
    eq = -(2.0 / s) * gv  # d/dq_{K-3}; q_{K-3} = q_0 + sum_{j < K-3} tau_j C pbar_j
    if K > 3:  # segments j = 0 .. K-4 feed q_{K-3}; image i is row i - 1 of gP
        Pm = 0.5 * (P[1:K - 2] + P[:K - 3])
        gtau[:K - 3] += sysm.C(Pm) @ eq
        CTe = sysm.CT(eq[None])[0]
        gP[:K - 3] += 0.5 * tau[:K - 3, None] * CTe[None]  # image j + 1 of segment j
        gP[:K - 4] += 0.5 * tau[1:K - 3, None] * CTe[None]  # image j (>= 1) of segment j
    gP = sysm.project_p(gP)
    return S, np.concatenate([gP.ravel(), tau * gtau])


def redistribute(path: Path, system: System) -> Path:
    """The images moved to equal arc length of the (q, p) polygon in the metric
    ``system.weights``: p and the time interpolated linearly at the new positions, the
    masses integrated again from the constraint (so it stays exact)."""
    Q, P = path.Q, path.P
    wq, wp = system.weights(Q.shape[1], P.shape[1])
    dl = np.sqrt(np.sum(wq * np.diff(Q, axis=0) ** 2, axis=1) + np.sum(wp * np.diff(P, axis=0) ** 2, axis=1))
    s = np.concatenate([[0.0], np.cumsum(dl)])
    if s[-1] <= 0:
        return path
    snew = np.linspace(0.0, s[-1], len(P))
    t = np.interp(snew, s, path.time)
    Pn = np.stack([np.interp(snew, s, P[:, i]) for i in range(P.shape[1])], axis=1)
    Pn[0], Pn[-1] = P[0], P[-1]
    tau = np.maximum(np.diff(t), 1e-12 * max(t[-1], 1e-300))
    return Path(integrate_q(Q[0], Pn, tau, system), Pn, tau)


@dataclass
class Result:
    """A minimized path, its action ``S`` (units of eps), the end condition's residual
    ``gap`` (|q_{K-1} - q_B| / |q_B - q_A|), the L-BFGS iterations, ``converged`` and the
    action after each round (``history``)."""

    path: Path
    S: float
    gap: float
    iterations: int
    converged: bool
    history: list = field(default_factory=list)
    lam: np.ndarray | None = None  # the multiplier and penalty to continue with
    mu: float = 0.0


class Preconditioner:
    """The change of variables u = U p on the interior momenta, U^T U = T / scale with
    T the tridiagonal Hessian of sum_k |p_{k+1} - p_k|^2 / tau_k over the images (the
    stiff part of the action's Hessian, the same for every component; banded Cholesky
    once per round); ln tau is left as it is."""

    def __init__(self, tau):
        w = 1.0 / tau  # (K-1,)
        diag = w[:-1] + w[1:]  # interior images 1 .. K-2
        ab = np.zeros((2, len(diag)))
        ab[1] = diag
        ab[0, 1:] = -w[1:-1]
        self.scale = float(np.mean(diag))
        self.cb = cholesky_banded(ab / self.scale, lower=False)  # upper: U^T U = T / scale

    def to_p(self, U):
        """p = U^-1 u (rows: images), (K-2, np)."""
        return solve_banded((0, 1), self.cb, U) / np.sqrt(self.scale)

    def to_u(self, P):
        """u = U p, (K-2, np)."""
        ab = self.cb
        out = ab[1][:, None] * P
        out[:-1] += ab[0, 1:][:, None] * P[1:]
        return out * np.sqrt(self.scale)

    def grad_u(self, G):
        """d/du of a function whose gradient in p is G: U^-T G, (K-2, np)."""
        ab = self.cb
        lower = np.zeros((2, G.shape[0]))
        lower[0] = ab[1]
        lower[1, :-1] = ab[0, 1:]
        return solve_banded((1, 0), lower, G) / np.sqrt(self.scale)


class Infeasible(ArithmeticError):
    """A trial point where the system cannot be evaluated (a mass or density not
    positive, a metric solve that fails): the line search steps back."""


def lbfgs(fun, x0, maxiter: int, gtol: float = 1e-12, memory: int = 20):
    """Minimize ``fun(x) -> (f, grad)`` by L-BFGS (two-loop recursion) with a backtracking
    (Armijo) line search that also steps back from non-finite values and from
    :class:`Infeasible`; returns (x, f, iterations).  Stops after ``maxiter`` steps, when
    the largest gradient entry is below ``gtol``, or when no step decreases f."""
    x = np.array(x0, dtype=float)
    f, g = fun(x)
    if not np.isfinite(f):
        raise FloatingPointError("the action is not finite at the start of the minimization")
    S, Y = [], []
    it = 0
    for it in range(1, maxiter + 1):
        if np.max(np.abs(g)) < gtol:
            return x, f, it - 1
        q = g.copy()
        al = []
        for s_, y_ in zip(reversed(S), reversed(Y)):
            a_ = (s_ @ q) / (y_ @ s_)
            al.append(a_)
            q -= a_ * y_
        if S:
            q *= (S[-1] @ Y[-1]) / (Y[-1] @ Y[-1])
        else:
            q *= min(1.0, 1.0 / max(np.max(np.abs(g)), 1e-300))
        for (s_, y_), a_ in zip(zip(S, Y), reversed(al)):
            q += s_ * (a_ - (y_ @ q) / (y_ @ s_))
        d = -q
        slope = g @ d
        if slope >= 0:  # not a descent direction: restart from the gradient
            S, Y = [], []
            d = -g * min(1.0, 1.0 / max(np.max(np.abs(g)), 1e-300))
            slope = g @ d
        step = 1.0
        for _ in range(40):
            try:
                fn, gn = fun(x + step * d)
                ok = np.isfinite(fn) and fn <= f + 1e-4 * step * slope
            except Infeasible:
                ok = False
            if ok:
                break
            step *= 0.5
        else:
            return x, f, it - 1
        s_, y_ = step * d, gn - g
        if s_ @ y_ > 1e-12 * np.sqrt((s_ @ s_) * (y_ @ y_)):
            S.append(s_)
            Y.append(y_)
            if len(S) > memory:
                S.pop(0)
                Y.pop(0)
        x, f, g = x + s_, fn, gn
    return x, f, it


def _objective_u(z, prob: Problem, pre):
    npp = len(prob.pA)
    n = (prob.K - 2) * npp
    U = z[:n].reshape(prob.K - 2, npp)
    zp = np.concatenate([pre.to_p(U).ravel(), z[n:]])
    if np.any(zp[n:] > 700.0):  # exp would overflow: a duration beyond any scale
        raise Infeasible("a segment duration overflowed")
    L, g = (objective_exact if prob.exact else objective)(zp, prob)
    if not (np.isfinite(L) and np.all(np.isfinite(g))):  # an overflow far out on a line search
        raise Infeasible("the action or its gradient is not finite")
    gu = pre.grad_u(g[:n].reshape(prob.K - 2, npp)).ravel()
    return L, np.concatenate([gu, g[n:]])


def minimize_action(path0: Path, system: System, qB=None, rounds: int = 30, inner: int = 300,
                    gtol: float = 1e-9, gap_tol: float = 1e-8, stol: float = 1e-10,
                    mu: float = None, spread: bool = False, lam=None, exact: bool = False,
                    quad: int = QUAD, preconditioner=None) -> Result:
    """Minimize the discrete action from ``path0`` (its first and last momenta and its
    first masses stay; the last masses are held at ``qB``, default ``path0.Q[-1]``).

    Rounds of L-BFGS (:func:`lbfgs`, ``inner`` iterations at most; momenta preconditioned by
    ``preconditioner``, default :meth:`System.preconditioner`) on the augmented Lagrangian, each followed by the
    multiplier update lam += mu g (mu raised 10x when the gap fell by less than 4x) and,
    with ``spread``, :func:`redistribute`.  Converged when the relative end gap is below
    ``gap_tol`` and the action changed by less than ``stol`` (relative) over a round.  ``mu``: the
    initial penalty (default 10 S_0 / |q_B - q_A|^2); ``lam`` the initial multiplier
    (default 0): a run continued from a :class:`Result` passes its ``lam`` and ``mu``,
    and gives the same numbers as one run with the rounds together.  ``quad``: the
    segments' quadrature (:func:`quadrature`).  ``preconditioner``: a callable path ->
    the change of variables of the momenta for the round that starts there (to_u, to_p,
    grad_u as :class:`Preconditioner`); default ``system.preconditioner``
    (:meth:`System.preconditioner`)."""
    make_pre = system.preconditioner if preconditioner is None else preconditioner
    qB = np.asarray(path0.Q[-1] if qB is None else qB, dtype=float)
    K = len(path0.P)
    span = max(float(np.linalg.norm(qB - path0.Q[0])), 1e-300)
    S0 = max(abs(action(path0, system, quad)), 1e-12)
    prob = Problem(system, path0.Q[0].copy(), path0.P[0].copy(), qB, path0.P[-1].copy(), K,
                   mu=(10.0 * S0 / span**2) if mu is None else mu,
                   lam=None if lam is None else np.array(lam, dtype=float), exact=exact, quad=quad)
    path = redistribute(path0, system) if spread else path0
    hist, its, prev = [], 0, None
    gap = np.inf if lam is None else float(np.linalg.norm(prob.end_gap(path0))) / span
    npp = len(prob.pA)
    n = (K - 2) * npp
    for _ in range(rounds):
        pre = make_pre(path)
        z0 = prob.pack(path)
        z0[:n] = pre.to_u(path.P[1:-1]).ravel()
        x, _, nit = lbfgs(lambda v: _objective_u(v, prob, pre), z0, inner, gtol)
        its += nit
        z = x.copy()
        z[:n] = pre.to_p(z[:n].reshape(K - 2, npp)).ravel()
        path = prob.unpack(z)
        g = prob.end_gap(path)
        new_gap = float(np.linalg.norm(g)) / span
        if not exact:
            prob.lam = prob.lam + prob.mu * g
            if new_gap > 0.25 * gap:
                prob.mu *= 10.0
        if spread:
            path = redistribute(path, system)
        gap = new_gap
        S = action(path, system, quad)
        if not np.isfinite(S):
            raise FloatingPointError("the action of the path is not finite: the minimization blew up")
        hist.append(S)
        if prev is not None and gap < gap_tol and abs(S - prev) <= stol * max(abs(S), 1e-300):
            return Result(path, S, gap, its, True, hist, prob.lam, prob.mu)
        prev = S
    return Result(path, hist[-1], gap, its, False, hist, prob.lam, prob.mu)
