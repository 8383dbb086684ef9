"""Freidlin-Wentzell action of a path at fixed particle positions (seed eq. 10 in the
particle variables, DESIGN.md §4) and the non-gradient residual of the seed's recipe.

The fluctuating dynamics of the fixed-position fields (cell masses m, cell momenta P)
is the downhill flow b = (b_m, b_P) of :class:`pyworkflow.fixedpos.flow.Flow` plus noise in the
momenta only: the pair noise of ``sph/korteweg`` has covariance 2 kT R dt on the
particle momenta (R the pair-friction matrix, -R v the friction force), and the remap
carries it to the cells as B (noise), covariance 2 kT B R B^T.  The masses have no noise:
a path must satisfy dm/dt = b_m exactly.  The action of a path X(t) is then

    S = (1/4) int xi^T (B R B^T)^+ xi dt,   xi = dP/dt - b_P,   dm/dt = b_m,

in energy units (the large-deviation rate is S / kT).  For a path given as images (no
time), each segment X_k -> X_{k+1} gets its duration from the mass equation,
dt = <dX_m, b_m> / <b_m, b_m> (least squares in the flow's metric); the drift b is taken
where the string's own (upwind) tangent is that chord: at X_k on the uphill branch
(k >= 1), at X_{k+1} on the downhill branch, and at the chord's midpoint on the two
segments that touch the stationary endpoints (``at = "upwind"``, the default, first-order
consistent with the converged string; ``at = "midpoint"`` everywhere); the mismatch |dX_m - b_m dt| / |dX_m| is reported (zero on an admissible
path).  Where the mass equation cannot fix the duration (mismatch above
``max_mismatch`` = 0.5, or dt <= 0: a segment along which the masses hardly change, such
as the loss of the shear flow next to III, or one that ends on an endpoint at the floor
of its relaxation), the segment is taken at the duration that minimizes its momentum
action, dt = |dX_P| / |b_P|, which gives the geometric action (Heymann and
Vanden-Eijnden 2008) (1/2)(|dX_P| |b_P| - <dX_P, b_P>) in the noise metric; such
segments are listed in ``geometric``.  The noise is xi_p = B^{-1} xi per particle, projected on
zero total momentum (the noise conserves momentum; what is removed is reported), and
(R^+ xi_p) comes from conjugate gradients with R x = -ff(v = x) evaluated by LAMMPS.

Exact identity used as a check: along the time reversal of the adjoint flow (the uphill
recipe (13) of the seed), xi = 2 B R v, so the action rate is v^T R v: the dissipation.
For a gradient system this integrates to H_TS - H_A; with the shear forcing it does not,
and the difference measures how far the seed's recipe is from a minimum action path.

Units: lj; the action has energy units.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.sparse.linalg as spla


@dataclass
class PathAction:
    """Action of a path (energy units), per segment and summed.

    ``S_uphill``, ``S_downhill``: sums over the segments before / after the transition
    state image ``saddle``; ``S_identity_uphill``: the sum of v^T R v dt over the same
    uphill segments (equal to S_uphill on an exact reversed adjoint trajectory);
    per-segment arrays (K - 1,): ``dS``, ``dS_identity``, ``dt`` (time), ``mass_mismatch``
    (relative), ``momentum_removed`` (|total noise momentum| / |noise| per segment),
    ``cg_iterations``.
    """

    S_uphill: float
    S_downhill: float
    S_identity_uphill: float
    saddle: int
    dS: np.ndarray
    dS_identity: np.ndarray
    dt: np.ndarray
    mass_mismatch: np.ndarray
    momentum_removed: np.ndarray
    cg_iterations: np.ndarray
    geometric: list = field(default_factory=list)  # segments at the geometric duration

    def summary(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
        return d


def friction(engine, m, x):
    """R x (N, d) for particle velocities x (N, d) at masses m (N,): -ff of LAMMPS."""
    fr = engine.evaluate_images(m[None], (m[:, None] * x)[None])
    return -fr.ff[0]


def solve_friction(engine, m, rhs, tol=1e-8, maxiter=2000):
    """y with R y = rhs (rhs of zero total, (N, d)), by CG; returns (y, iterations)."""
    n, d = rhs.shape
    count = [0]

    def mv(v):
        count[0] += 1
        return friction(engine, m, v.reshape(n, d)).ravel()

    op = spla.LinearOperator((n * d, n * d), matvec=mv, dtype=float)
    y, info = spla.cg(op, rhs.ravel(), rtol=tol, maxiter=maxiter)
    if info != 0:
        raise RuntimeError(f"CG for R y = xi did not converge ({info} iterations)")
    y = y.reshape(n, d)
    return y - y.mean(axis=0), count[0]


def _noise_solve(lu, engine, m, xi, tol):
    """Particle noise xi_p = B^{-1} xi projected on zero total, R^+ xi_p, the removed
    fraction and the CG count."""
    N = len(m)
    xp = np.stack([lu.solve(xi[:, a]) for a in range(xi.shape[1])], axis=1)
    tot = xp.mean(axis=0)
    removed = np.linalg.norm(tot) * np.sqrt(N) / max(np.linalg.norm(xp), 1e-300)
    xp = xp - tot
    y, it = solve_friction(engine, m, xp, tol=tol)
    return xp, y, removed, it


def path_action(flow, M, P, saddle=None, tol=1e-8, at="midpoint", max_mismatch=0.5) -> PathAction:
    """Action of the path of images M (K, N), P (K, N, d) (see the module docstring).

    ``flow``: a :class:`pyworkflow.fixedpos.flow.Flow` with the scene's engine (forcing included).
    ``saddle``: index of the transition state (default: the highest-H image).
    ``at``: where the drift of a segment is evaluated, "upwind" or "midpoint".
    """
    M = np.asarray(M, dtype=float)
    P = np.asarray(P, dtype=float)
    K, N = M.shape
    g, eng = flow.g, flow.engine
    if saddle is None:
        fr = flow.forces(M, P)
        H = fr.potential + flow.kinetic(M, P)
        saddle = int(np.argmax(H[1:-1])) + 1
    Bt = g.B.tocsc()
    lu = spla.splu(Bt)
    Mm, Pm = 0.5 * (M[1:] + M[:-1]), 0.5 * (P[1:] + P[:-1])
    if at == "upwind":
        for k in range(1, K - 2):
            j = k if k + 1 <= saddle else k + 1
            Mm[k], Pm[k] = M[j], P[j]
    elif at != "midpoint":
        raise ValueError(f"at must be 'upwind' or 'midpoint', got {at!r}")
    dM, dP = np.diff(M, axis=0), np.diff(P, axis=0)
    fr = flow.forces(Mm, Pm)
    bm, bP = flow.rates(Mm, Pm, fr, np.ones(K - 1))
    w = flow.w
    out = {k: np.zeros(K - 1) for k in ("dS", "dS_id", "dt", "mis", "mom", "cg")}
    geometric = []
    for k in range(K - 1):
        m = Mm[k]
        den = float(np.sum(w * bm[k] * bm[k]))
        dt = float(np.sum(w * dM[k] * bm[k])) / den if den > 0 else 0.0
        nrm = np.sqrt(np.sum(w * dM[k] ** 2))
        mis = np.sqrt(np.sum(w * (dM[k] - bm[k] * dt) ** 2)) / nrm if nrm > 0 else 0.0
        if dt > 0 and mis <= max_mismatch:
            xi = (dP[k] - bP[k] * dt) / dt  # cell-momentum noise rate (N, d)
            xp, y, out["mom"][k], out["cg"][k] = _noise_solve(lu, eng, m, xi, tol)
            out["dS"][k] = 0.25 * float(np.sum(xp * y)) * dt
        else:
            u, yu, r1, c1 = _noise_solve(lu, eng, m, dP[k], tol)
            b_, yb, r2, c2 = _noise_solve(lu, eng, m, bP[k], tol)
            nu, nb = np.sqrt(max(np.sum(u * yu), 0.0)), np.sqrt(max(np.sum(b_ * yb), 0.0))
            out["dS"][k] = 0.5 * (nu * nb - float(np.sum(u * yb)))
            dt = nu / nb if nb > 0 else np.inf
            mis = np.sqrt(np.sum(w * (dM[k] - bm[k] * dt) ** 2)) / nrm if nrm > 0 else 0.0
            out["mom"][k], out["cg"][k] = max(r1, r2), c1 + c2
            geometric.append(k)
        out["dt"][k], out["mis"][k] = dt, mis
        v = Pm[k] / m[:, None]
        out["dS_id"][k] = float(np.sum(v * -fr.ff[k])) * dt if np.isfinite(dt) else 0.0
    up = slice(0, saddle)
    down = slice(saddle, K - 1)
    return PathAction(
        S_uphill=float(np.sum(out["dS"][up])), S_downhill=float(np.sum(out["dS"][down])),
        S_identity_uphill=float(np.sum(out["dS_id"][up])), saddle=int(saddle),
        dS=out["dS"], dS_identity=out["dS_id"], dt=out["dt"], mass_mismatch=out["mis"],
        momentum_removed=out["mom"], cg_iterations=out["cg"].astype(int), geometric=geometric)


def endpoint_residuals(flow, m, P):
    """|b| of the downhill and of the adjoint flow at one state (m (N,), P (N, d)),
    in the flow's norm: (downhill, adjoint).  At a stationary point of a gradient system
    both vanish; at the sheared vapor III only the downhill one does."""
    fr, dm, dPo, dPe = flow.evaluate(m[None], P[None])
    bd = flow.combine(dm, dPo, dPe, [1.0])
    ba = flow.combine(dm, dPo, dPe, [-1.0])
    return float(flow.norm(*bd)[0]), float(flow.norm(*ba)[0])
