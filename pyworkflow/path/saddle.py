"""Independent checks of the transition state of a path (DESIGN.md §3, item (ix) and
"Cross-check"): a Newton-Krylov solve for the mass-constrained critical point of the
discrete F_h, and the downhill flow started on either side of the transition state.

Newton-Krylov saddle
--------------------
At P = 0 the transition state is a critical point of F_h(m) on the constant-mass set:
mu_k(m) = dF_h/dm_k = lambda for every particle k, sum(m) = sum(m0), with the chemical
potential lambda as the extra unknown.  :func:`newton_krylov_saddle` solves these N + 1
equations with :func:`scipy.optimize.newton_krylov` (LGMRES inner solver,
finite-difference Jacobian-vector products: one LAMMPS evaluation of mu each),
started from the string's transition-state image.  Newton converges to any
non-degenerate critical point, whatever its index, so the start decides which one.

What works (measured on ``inputs/scenes/droplet-2d-small.toml``, N = 1600):

* the full space of masses (``space="full"``, the default).  Started from the string's
  highest image, 10 Newton steps (~360 evaluations, 0.5 s) bring the residual
  max|mu - mean(mu)| down by 1e-4 and 26 steps (~1000 evaluations) by 1e-6; F_h agrees
  with the string's H at the transition state to 2e-4 of the barrier.  Starts from the
  two images on either side give the same point to 4e-6 in the masses.
* The near-singular grid-scale directions of DESIGN.md §3 (v) do not stall Newton, but
  they explain the index of the point.  At grid scale the mass Hessian of F_h is about
  2 (p(rho)/rho^2) W_hat(k), with p = rho f' - f the thermal pressure: small (W_hat of the
  checkerboard is ~3 % of W_hat(0)) and *negative* where p < 0 (1.87 < rho < 2.99 for the
  double well, the nucleus core).  So the discrete critical point has one smooth unstable
  mode (the nucleus growth, eigenvalue -2.9 in the Euclidean mass metric) and a handful
  of grid-scale ones localized in the core (-0.2 ... -0.1); the droplet endpoint B has
  the same grid-scale ones (it is a critical point of the flow, not a minimum of F_h over
  masses).  They cost almost nothing in F_h, so the energy check is unaffected.
  :func:`hessian_modes` measures this.  (Measured with 0.2's plain F_h.  The grid-scale
  mass penalty of 0.3, ``particles.stabilize``, removes them: the critical point has
  one unstable mode beyond the two translations, B is a minimum, and with the
  chemical-potential force the flow's stationary points at rest are exactly these
  critical points; tests/test_path_saddle.py, README "Grid-scale mass modes".)
* Restricting the unknowns to remapped (smooth) increments, m = m0 + B c with the
  Galerkin equations B^T (mu - lambda) = 0, sum(c) = 0 (``space="remap"``), has the same
  solution (B is invertible) but the Jacobian B^T H B, whose grid-scale eigenvalues are
  smaller by W_hat^2 more: LGMRES stalls (no convergence in 60 Newton steps, 2500
  evaluations).  It is kept only to reproduce that measurement.

Downhill check
--------------
:func:`downhill_from` integrates the downhill flow (sign +1, explicit Euler, as in
:func:`pyworkflow.path.endpoints.relax`) and records F_h, H and two droplet measures: the
largest cell density m_j/|V_j| and the mass of the cells denser than
(rho_v + rho_l)/2.  From the image just past the transition state the droplet must grow
to endpoint B, from the image just before it the state must return to the vapor
(DESIGN.md §3, "A solid check...").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import NoConvergence, newton_krylov


@dataclass
class SaddleResult:
    """Result of :func:`newton_krylov_saddle`.

    mass (N,): the critical point; free_energy: F_h there (= H, since P = 0);
    chemical_potential: lambda; residual: max|mu - mean(mu)| at the end relative to its
    value at the start ``residual0`` (energy/mass); mass_error: |sum(m) - sum(m0)|;
    flow_residual: |b| of the downhill flow at (mass, P = 0) in the flow's norm (the
    string's stationarity measure, for comparison: the two discretizations of
    stationarity, mu = const and B F^C = 0, differ at the discretization level);
    iterations (Newton steps), evaluations (LAMMPS calls), converged, wall_time (s).
    """

    mass: np.ndarray
    free_energy: float
    chemical_potential: float
    residual: float
    residual0: float
    mass_error: float
    flow_residual: float
    iterations: int
    evaluations: int
    converged: bool
    wall_time: float
    space: str


def _zeros(setup, n):
    return np.zeros((n, setup.geometry.dim))


def chemical_potential(setup, m):
    """(F_h, mu (N,)) at masses m and P = 0."""
    _, _, F, mu = setup.engine.evaluate(np.asarray(m, dtype=float), _zeros(setup, len(m)))
    return F, mu


def newton_krylov_saddle(setup, m0, *, rtol=1e-6, maxiter=60, space="full", method="lgmres",
                         verbose=False) -> SaddleResult:
    """Mass-constrained critical point of F_h at P = 0 near ``m0``.

    Solves mu_k(m) = lambda (all k), sum(m) = sum(m0) for (m, lambda) with
    :func:`scipy.optimize.newton_krylov` until max|mu - lambda| <= rtol * r0, r0 =
    max|mu(m0) - mean(mu(m0))| (with ``space="remap"`` the Galerkin residual
    B^T(mu - lambda) is what the tolerance bounds).  ``m0`` should be the string's
    transition-state image (``mass[saddle_index]``); its momentum is dropped.

    ``space``: ``"full"`` (unknowns m, recommended) or ``"remap"`` (m = m0 + B c; stalls,
    see the module docstring).  Does not raise on non-convergence: ``converged`` is
    False and the last iterate is returned.
    """
    import time

    t0 = time.perf_counter()
    m0 = np.asarray(m0, dtype=float).copy()
    n = len(m0)
    total = float(m0.sum())
    eng = setup.engine
    calls0 = eng.calls
    _, mu0 = chemical_potential(setup, m0)
    r0 = float(np.max(np.abs(mu0 - mu0.mean())))
    if r0 == 0.0:
        r0 = 1.0
    B = setup.geometry.B

    if space == "full":
        def to_mass(x):
            return x[:-1]

        def G(x):
            m = x[:-1]
            _, mu = chemical_potential(setup, m)
            return np.concatenate([mu - x[-1], [m.sum() - total]])

        x0 = np.concatenate([m0, [mu0.mean()]])
    elif space == "remap":
        BT = B.T.tocsr()

        def to_mass(x):
            return m0 + B @ x[:-1]

        def G(x):
            _, mu = chemical_potential(setup, to_mass(x))
            return np.concatenate([BT @ (mu - x[-1]), [x[:-1].sum()]])

        x0 = np.concatenate([np.zeros(n), [mu0.mean()]])
    else:
        raise ValueError(f"unknown space {space!r} (use 'full' or 'remap')")

    steps = [0]

    def count(x, f):
        steps[0] += 1

    converged = True
    try:
        x = newton_krylov(G, x0, method=method, f_tol=rtol * r0, maxiter=maxiter,
                          callback=count, verbose=verbose)
    except NoConvergence as e:
        converged = False
        x = np.asarray(e.args[0])
    except ValueError:  # line search failure / NaN
        converged = False
        x = x0
    m = to_mass(x)
    F, mu = chemical_potential(setup, m)
    fr = setup.flow.forces(m[None], _zeros(setup, n)[None])
    bm, bP = setup.flow.rates(m[None], _zeros(setup, n)[None], fr, [1.0])
    return SaddleResult(
        mass=m, free_energy=float(F), chemical_potential=float(x[-1]),
        residual=float(np.max(np.abs(mu - mu.mean()))) / r0, residual0=r0,
        mass_error=abs(float(m.sum()) - total),
        flow_residual=float(setup.flow.norm(bm, bP)[0]),
        iterations=steps[0], evaluations=eng.calls - calls0, converged=converged,
        wall_time=time.perf_counter() - t0, space=space,
    )


def hessian_modes(setup, m, k=4, h=1e-6, tol=1e-8):
    """Lowest ``k`` eigenpairs of the mass Hessian of F_h at (m, P = 0) on the
    constant-mass set (Euclidean metric in m; the number of negative eigenvalues, the
    index, does not depend on the metric).  Hessian-vector products by central
    differences of mu (2 LAMMPS calls each), Lanczos (:func:`scipy.sparse.linalg.eigsh`).

    Returns (eigenvalues (k,), smoothness (k,), vectors (N, k)); smoothness =
    |B v| / |v| is near 1 for a mode smooth on the kernel scale and small (~0.03 for the
    checkerboard) for a grid-scale mode.
    """
    from scipy.sparse.linalg import LinearOperator, eigsh

    m = np.asarray(m, dtype=float)
    n = len(m)

    def php(v):
        v = v - v.mean()
        _, mp = chemical_potential(setup, m + h * v)
        _, mm = chemical_potential(setup, m - h * v)
        w = (mp - mm) / (2 * h)
        return w - w.mean()

    A = LinearOperator((n, n), matvec=php, dtype=float)
    w, V = eigsh(A, k=k, which="SA", tol=tol)
    order = np.argsort(w)
    w, V = w[order], V[:, order]
    B = setup.geometry.B
    smooth = np.linalg.norm(B @ V, axis=0) / np.linalg.norm(V, axis=0)
    return w, smooth, V


def droplet_measure(setup, m, threshold=None):
    """(largest cell density max_j m_j/|V_j|, mass of the cells with m_j/|V_j| above
    ``threshold``, default (rho_v + rho_l)/2)."""
    fl = setup.scene.fluid
    thr = 0.5 * (fl.rho_v + fl.rho_l) if threshold is None else threshold
    rho = np.asarray(m) / setup.geometry.volume
    return float(rho.max()), float(np.sum(np.asarray(m)[rho > thr]))


@dataclass
class DownhillResult:
    """Trajectory summary of :func:`downhill_from`, sampled every ``every`` steps
    (step 0 and the last step included): step, F (F_h), H, rho_max, droplet_mass,
    rate (|b| in the flow's norm), all (S,); final state m (N,), P (N, d)."""

    step: np.ndarray
    F: np.ndarray
    H: np.ndarray
    rho_max: np.ndarray
    droplet_mass: np.ndarray
    rate: np.ndarray
    m: np.ndarray
    P: np.ndarray


def downhill_from(setup, m, P=None, steps=600, dt=None, every=10, threshold=None) -> DownhillResult:
    """Downhill flow (Flow.rates, sign +1; explicit Euler with step ``dt``, default the
    scene's path.dt, like :func:`pyworkflow.path.endpoints.relax`) for ``steps`` steps from
    (m, P) (P = 0 if None).  Raises FloatingPointError on NaN or a non-positive mass."""
    fl = setup.flow
    if dt is None:
        from pyworkflow.path.driver import resolve_dt

        dt = resolve_dt(setup, setup.scene).path.dt
    dt = float(dt)
    M = np.asarray(m, dtype=float)[None].copy()
    PP = (np.zeros((M.shape[1], setup.geometry.dim)) if P is None
          else np.asarray(P, dtype=float))[None].copy()
    rec = {k: [] for k in ("step", "F", "H", "rho_max", "droplet_mass", "rate")}
    for it in range(steps + 1):
        fr = fl.forces(M, PP)
        bm, bP = fl.rates(M, PP, fr, [1.0])
        if it % every == 0 or it == steps:
            rmax, md = droplet_measure(setup, M[0], threshold)
            rec["step"].append(it)
            rec["F"].append(fr.free_energy[0])
            rec["H"].append(fr.free_energy[0] + fl.kinetic(M, PP)[0])
            rec["rho_max"].append(rmax)
            rec["droplet_mass"].append(md)
            rec["rate"].append(float(fl.norm(bm, bP)[0]))
        if it == steps:
            break
        M = M + dt * bm
        PP = PP + dt * bP
        if not np.all(np.isfinite(M)) or np.any(M <= 0):
            raise FloatingPointError(f"downhill flow broke down at step {it + 1} (dt = {dt})")
    return DownhillResult(**{k: np.asarray(v) for k, v in rec.items()}, m=M[0], P=PP[0])
