"""Endpoints of the path: uniform vapor (A) and a droplet (B) of the same mass.

Both start as continuous fields remapped to the Voronoi cells (seed step 1) and are
relaxed with the downhill flow at fixed positions (explicit Euler in pseudo-time)
until the remapped rate |b| falls below ``relax_tol`` times its initial value, so
that both are critical points of this discretization (DESIGN.md §3 (v): the droplet
comes from the flow, not from minimizing F_h over masses, which is ill-posed).
"""

from __future__ import annotations

import math

import numpy as np

from .flow import Flow


def droplet_radius(scene) -> float:
    """Radius (length) of a liquid droplet at rho_l in vapor at rho_v with the scene's
    mean density (mass balance; the relaxation adjusts it)."""
    fl = scene.fluid
    if scene.path.droplet_radius != "auto":
        return float(scene.path.droplet_radius)
    frac = (fl.rho_mean - fl.rho_v) / (fl.rho_l - fl.rho_v) * scene.volume
    if scene.dimension == 2:
        return math.sqrt(frac / math.pi)
    return (3 * frac / (4 * math.pi)) ** (1 / 3)


def droplet_field(scene, radius=None, centre=None):
    """rho(x) of a tanh droplet, as a function of (n, d) points; the vapor level is
    set so that the total mass equals rho_mean * volume exactly after remapping."""
    fl = scene.fluid
    R = droplet_radius(scene) if radius is None else radius
    c = np.asarray(scene.box) / 2 if centre is None else np.asarray(centre)
    box = np.asarray(scene.box)

    def rho(x):
        dx = x - c
        dx -= box * np.round(dx / box)
        r = np.sqrt(np.sum(dx * dx, axis=1))
        return 0.5 * (fl.rho_l + fl.rho_v) - 0.5 * (fl.rho_l - fl.rho_v) * np.tanh((r - R) / fl.width)

    return rho


def initial_masses(scene, geometry, kind):
    """Cell masses of endpoint ``kind`` ("vapor" or "droplet"), total = rho_mean * V."""
    fl = scene.fluid
    if kind == "vapor":
        m = fl.rho_mean * geometry.volume
    elif kind == "droplet":
        m = geometry.sample(droplet_field(scene))
    else:
        raise ValueError(f"unknown endpoint {kind!r}")
    return m * (fl.rho_mean * geometry.volume.sum() / m.sum())


def patience(scene, dt) -> int:
    """Iterations without a 1 % gain before the relaxation counts as stalled: at least
    500, and at least 4 sound crossings of the box (sound speed of the vapor,
    c^2 = rho f''(rho) at rho_mean), since acoustic rebounds make |b| rise for about
    a crossing time in large boxes."""
    pa = scene.path
    if pa.relax_patience != "auto":
        return int(pa.relax_patience)
    fl = scene.fluid
    c = math.sqrt(max(fl.rho_mean * fl.d2f(fl.rho_mean), 1e-12))
    return max(500, int(math.ceil(4 * max(scene.box) / (c * dt))))


def relax(flow: Flow, m, P=None, dt=0.05, tol=1e-6, max_iter=20000, patience=500, ref=None,
          progress=None):
    """Downhill flow from (m, P) (explicit Euler, step ``dt``) until |b| <= tol * scale,
    scale = max(|b_0|, ref) (``ref`` lets an already stationary state, such as the
    uniform vapor on a lattice, count as relaxed at once).

    The flow at fixed positions has a floor: the relaxed droplet keeps small spurious
    currents, and masses slowly drift along grid-scale directions that F_h hardly sees
    (DESIGN.md §3 (v), (vi)); in stiff scenes that drift grows until a mass becomes
    negative.  So the iteration also stops at a plateau: when the smallest |b| of the
    last ``patience`` iterations is not 1 % below the smallest of the ``patience``
    iterations before (windows, because |b| is not monotone: sound waves make it dip
    and rebound), or when the drift makes a mass non-positive.  It returns the state
    of smallest |b| after the first window (earlier dips are transients).

    Returns (m, P, info): info = dict(residual (relative to scale), abs_residual,
    iterations, best_iteration, H (energy), history (|b| per iteration), converged,
    stop in {"tolerance", "plateau", "unstable", "max_iter"}).  m (N,), P (N, d).
    """
    n, d = m.shape[0], flow.g.dim
    P = np.zeros((n, d)) if P is None else P.copy()
    M, PP = m[None, :].copy(), P[None]
    scale = None
    hist = []
    stop = "max_iter"
    W = max(1, int(patience))
    best = None  # (|b|, M, P, forces, iteration)
    for it in range(max_iter + 1):
        fr = flow.forces(M, PP)
        bm, bP = flow.rates(M, PP, fr, [1.0])
        r = float(flow.norm(bm, bP)[0])
        if scale is None:
            scale = max(r, ref or 0.0) or 1.0
        hist.append(r)
        if progress is not None:
            progress(it, r / scale)
        if not np.isfinite(r) or r > 1e6 * scale:
            if best is not None:
                stop = "unstable"
                break
            raise FloatingPointError(f"endpoint relaxation diverged at iteration {it} "
                                     f"(|b| = {r:.3e}); lower path.relax_dt = {dt}")
        if r <= tol * scale:
            best = (r, M, PP, fr, it)
            stop = "tolerance"
            break
        if (it >= W or it == max_iter) and (best is None or r < best[0]):
            best = (r, M, PP, fr, it)
        if it >= 2 * W and min(hist[-W:]) > 0.99 * min(hist[-2 * W : -W]):
            stop = "plateau"
            break
        if it == max_iter:
            break
        Mn = M + dt * bm
        if np.any(Mn <= 0):
            if best is not None:
                stop = "unstable"
                break
            raise FloatingPointError(f"endpoint relaxation produced a non-positive mass at "
                                     f"iteration {it}; lower path.relax_dt = {dt}")
        M, PP = Mn, PP + dt * bP
    if best is None:  # stopped before the first window ended
        best = (r, M, PP, fr, it)
    r, M, PP, fr, itb = best
    H = float(fr.free_energy[0] + flow.kinetic(M, PP)[0])
    return M[0], PP[0], dict(residual=r / scale, abs_residual=r, iterations=it, best_iteration=itb, H=H,
                             history=hist, converged=stop == "tolerance", stop=stop)
