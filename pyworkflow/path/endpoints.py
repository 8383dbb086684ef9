"""Endpoints of the path: uniform vapor (A) and a droplet (B) of the same mass, or,
in a scene with a ``[shear]`` table, their sheared versions: the sheared vapor III and
the sheared droplet IV of the seed's Fig. 5-6.

Each endpoint kind is an :class:`Endpoint` (``KINDS``: "vapor", "droplet",
"sheared-vapor", "sheared-droplet"); :func:`for_scene` picks the pair of a scene, so
the driver never branches on the scene.  All start as continuous fields remapped to
the Voronoi cells (seed step 1) and are relaxed with the downhill flow at fixed
positions (explicit Euler in pseudo-time; with the forcing in the flow for shear
scenes) until the remapped rate |b| falls below ``relax_tol`` times a reference rate,
so that both are stationary points of this discretization (DESIGN.md §3 (v): the
droplet comes from the flow, not from minimizing F_h over masses, which is ill-posed).

* vapor: uniform density rho_mean, at rest;
* droplet: a tanh droplet of radius :func:`droplet_radius` at the box centre, at rest;
* sessile-droplet (a scene with ``[wall]``): the tanh cap of radius :func:`droplet_radius`
  (the plan's cap radius) whose circle meets the lower wall at the contact angle, centred
  laterally (:func:`pyworkflow.physics.walls.cap_centre`), at rest; the vapor endpoint of
  a wall scene starts uniform and its relaxation makes the wall's layers;
* cassie, wenzel (a ``[wall.pattern]``, the wetting transition): a liquid film at rho_l
  above the pattern with vapor in its grooves, or the grooves filled and the film lower
  by their volume, vapor above up to the upper wall (:func:`pyworkflow.physics.pattern.state_field`);
* sheared-vapor (III): uniform density, momentum m u(y) e_x with u the Stokes profile
  of the forcing (:func:`pyworkflow.physics.shear.stokes_profile`, viscosity eta(rho_mean));
* sheared-droplet (IV): the tanh droplet centred at (X/2, Y/2[, Z/2]) (2Y = the y
  length of the box), midway between the forced layers at y = 0 and y = Y where the
  mean shear flow vanishes, with the same Stokes momentum.

Units: lj (masses, momenta mass*length/time, lengths).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pyworkflow.fixedpos.flow import Flow
from pyworkflow.errors import RelaxationBrokeDown
from pyworkflow.config.plan import droplet_radius_of
from pyworkflow.physics.models import eta_of


def droplet_radius(scene) -> float:
    """Radius (length) of a liquid droplet at rho_l in vapor at rho_v with the scene's
    mean density (mass balance; the relaxation adjusts it)."""
    return droplet_radius_of(scene)[0]


def droplet_field(scene, radius=None, centre=None):
    """rho(x) of a tanh droplet, as a function of (n, d) points; the vapor level is
    set so that the total mass equals rho_mean * volume exactly after remapping."""
    fl = scene.fluid
    R = droplet_radius(scene) if radius is None else radius
    c = np.asarray(scene.box) / 2 if centre is None else np.asarray(centre)
    box = np.asarray(scene.box)

    wrap = np.ones(len(box))
    if getattr(scene, "wall", None) is not None:  # no periodic image across the walls
        from pyworkflow.physics.walls import axis

        wrap[axis(scene)] = 0.0

    def rho(x):
        dx = x - c
        dx -= wrap * box * np.round(dx / box)
        r = np.sqrt(np.sum(dx * dx, axis=1))
        return 0.5 * (fl.rho_l + fl.rho_v) - 0.5 * (fl.rho_l - fl.rho_v) * np.tanh((r - R) / fl.width)

    return rho


def droplet_centre(scene) -> np.ndarray:
    """Centre of the droplet endpoint: the box centre, or (X/2, Y/2[, Z/2]) in a shear
    scene (midway between the forced layers at y = 0 and y = Y = L_y/2, where the
    mean shear flow of the forcing vanishes)."""
    c = np.asarray(scene.box, dtype=float) / 2
    if scene.shear is not None:
        c[1] = scene.box[1] / 4
    return c


def initial_masses(scene, geometry, kind):
    """Cell masses of endpoint ``kind`` ("vapor" or "droplet" and their sheared
    versions), total = rho_mean * V."""
    fl = scene.fluid
    base = kind.removeprefix("sheared-")
    if base == "vapor":
        m = fl.rho_mean * geometry.volume
    elif base == "droplet":
        m = geometry.sample(droplet_field(scene, centre=droplet_centre(scene)))
    elif base in ("cassie", "wenzel"):
        from pyworkflow.physics.pattern import state_field

        m = geometry.sample(state_field(scene, base))
    elif base == "sessile-droplet":
        from pyworkflow.physics.walls import cap_centre

        R = droplet_radius(scene)
        m = geometry.sample(droplet_field(scene, radius=R, centre=cap_centre(scene, R)))
    else:
        raise ValueError(f"unknown endpoint kind {kind!r} (known: {', '.join(KINDS)})")
    return m * (fl.rho_mean * geometry.volume.sum() / m.sum())


def stokes_momentum(scene, geometry, m):
    """Momenta m_j u(y_j) e_x of the Stokes shear flow of the scene's forcing (uniform
    density rho_mean, viscosity eta(rho_mean)), (N, d)."""
    from pyworkflow.physics import shear as SH

    sh, fl = scene.shear, scene.fluid
    y = geometry.positions[:, 1]
    u, _, _ = SH.stokes_profile(y, scene.box[0], scene.box[1], fl.rho_mean,
                                float(eta_of(fl, fl.rho_mean)), sh.c, sh.nx, sh.eps1, sh.eps2)
    P = np.zeros((len(m), scene.dimension))
    P[:, 0] = m * u
    return P


@dataclass(frozen=True)
class Endpoint:
    """One kind of endpoint: ``initial(scene, geometry) -> (m (N,), P (N, d))``."""

    kind: str
    description: str
    initial: Callable


def _at_rest(kind):
    def init(scene, geometry):
        m = initial_masses(scene, geometry, kind)
        return m, np.zeros((len(m), scene.dimension))
    return init


def _sheared(kind):
    def init(scene, geometry):
        if scene.shear is None:
            raise ValueError(f"endpoint kind {kind!r} needs a [shear] table")
        m = initial_masses(scene, geometry, kind)
        return m, stokes_momentum(scene, geometry, m)
    return init


KINDS = {
    "vapor": Endpoint("vapor", "uniform vapor", _at_rest("vapor")),
    "droplet": Endpoint("droplet", "droplet", _at_rest("droplet")),
    "sessile-droplet": Endpoint("sessile-droplet", "sessile droplet on the lower wall",
                                _at_rest("sessile-droplet")),
    "cassie": Endpoint("cassie", "Cassie state (vapor in the grooves, liquid film above)",
                       _at_rest("cassie")),
    "wenzel": Endpoint("wenzel", "Wenzel state (the grooves filled, the film above)",
                       _at_rest("wenzel")),
    "sheared-vapor": Endpoint("sheared-vapor", "sheared vapor (III)", _sheared("sheared-vapor")),
    "sheared-droplet": Endpoint("sheared-droplet", "sheared droplet (IV)", _sheared("sheared-droplet")),
}


def for_plan(plan) -> tuple[Endpoint, Endpoint]:
    """(A, B) of a :class:`pyworkflow.config.plan.Plan` (its ``endpoints`` kinds)."""
    return KINDS[plan.endpoints[0]], KINDS[plan.endpoints[1]]


def for_scene(scene) -> tuple[Endpoint, Endpoint]:
    """(A, B) of a scene: vapor -> droplet, or sheared vapor III -> sheared droplet IV
    when the scene has a ``[shear]`` table."""
    if scene.shear is not None:
        return KINDS["sheared-vapor"], KINDS["sheared-droplet"]
    if getattr(scene, "wall", None) is not None:
        if getattr(scene.wall, "pattern", None) is not None:
            return KINDS["cassie"], KINDS["wenzel"]
        return KINDS["vapor"], KINDS["sessile-droplet"]
    return KINDS["vapor"], KINDS["droplet"]


def initial_rate(flow: Flow, m, P):
    """|b| of the downhill flow at (m, P), as the first step of :func:`relax` computes it
    (the residual scale of the endpoint relaxations)."""
    M, PP = m[None, :], P[None]
    fr = flow.forces(M, PP)
    bm, bP = flow.rates(M, PP, fr, [1.0])
    return float(flow.norm(bm, bP)[0])


def relax(flow: Flow, m, P=None, dt=0.05, tol=1e-6, max_iter=20000, patience=500, ref=None,
          progress=None, stepper=None):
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

    ``stepper``: a :mod:`pyworkflow.path.stepper` stepper of the explicit step
    x -> x + dt b(x) (x = the masses and momenta; default: the plain step).  An
    accelerated fixed-point iteration alone may converge to an unstable stationary
    point (measured: a subcritical droplet that the downhill flow dissolves is held
    near the critical nucleus by plain Anderson mixing), so an accelerated step is
    kept only if H = F_h + kinetic energy did not rise (H falls along the downhill
    flow of an unforced scene and is highest at the nucleus); otherwise the plain step
    is taken and the stepper's history dropped (counted in ``info["rejected"]``).

    Returns (m, P, info): info = dict(residual (relative to scale), abs_residual,
    iterations, best_iteration, H (energy), history (|b| per iteration), converged,
    stop in {"tolerance", "plateau", "unstable", "max_iter"}).  m (N,), P (N, d).
    """
    # (one loop of about 70 lines on purpose: the four stop rules and the H guard share
    # the window state; split into functions they would pass it back and forth)
    n, d = m.shape[0], flow.g.dim
    P = np.zeros((n, d)) if P is None else P.copy()
    M, PP = m[None, :].copy(), P[None]
    scale = None
    hist = []
    stop = "max_iter"
    W = max(1, int(patience))
    best = None  # (|b|, M, P, forces, iteration)
    accel = stepper is not None and stepper.combines
    guard = None  # (H before, explicit candidate) of an accelerated step under test
    rejected = 0
    for it in range(max_iter + 1):
        fr = flow.forces(M, PP)
        bm, bP = flow.rates(M, PP, fr, [1.0])
        r = float(flow.norm(bm, bP)[0])
        if guard is not None:  # keep an accelerated step only if it went downhill in H
            Hn = float(fr.potential[0] + flow.kinetic(M, PP)[0])
            if not (np.isfinite(r) and Hn <= guard[0] + 1e-12 * abs(guard[0])):
                M, PP = guard[1], guard[2]  # the plain step instead, history dropped
                stepper.reset()
                rejected += 1
                fr = flow.forces(M, PP)
                bm, bP = flow.rates(M, PP, fr, [1.0])
                r = float(flow.norm(bm, bP)[0])
            guard = None
        if scale is None:
            scale = max(r, ref or 0.0) or 1.0
        hist.append(r)
        if progress is not None:
            progress(it, r / scale)
        if not np.isfinite(r) or r > 1e6 * scale:
            if best is not None:
                stop = "unstable"
                break
            raise RelaxationBrokeDown(f"endpoint relaxation diverged at iteration {it} "
                                      f"(|b| = {r:.3e}); lower path.relax_dt = {dt}", it * dt)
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
        Pn = PP + dt * bP
        if accel:
            v = stepper.next(np.concatenate([M.ravel(), PP.ravel()]),
                             np.concatenate([Mn.ravel(), Pn.ravel()]))
            Mx, Px = v[:n].reshape(M.shape), v[n:].reshape(PP.shape)
            if not (np.array_equal(Mx, Mn) and np.array_equal(Px, Pn)):
                guard = (float(fr.potential[0] + flow.kinetic(M, PP)[0]), Mn, Pn)
            Mn, Pn = Mx, Px
        if np.any(Mn <= 0):
            if best is not None:
                stop = "unstable"
                break
            raise RelaxationBrokeDown(f"endpoint relaxation produced a non-positive mass at "
                                      f"iteration {it}; lower path.relax_dt = {dt}", it * dt)
        M, PP = Mn, Pn
    if best is None:  # stopped before the first window ended
        best = (r, M, PP, fr, it)
    r, M, PP, fr, itb = best
    H = float(fr.potential[0] + flow.kinetic(M, PP)[0])
    return M[0], PP[0], dict(residual=r / scale, abs_residual=r, iterations=it, best_iteration=itb, H=H,
                             history=hist, converged=stop == "tolerance", stop=stop,
                             rejected=rejected)


def minimize(flow: Flow, m, tol=1e-6, max_iter=2000, ref=None, progress=None):
    """The endpoint at rest as a minimum of F_h over the masses at fixed total mass
    (L-BFGS-B in z > 0 with m = z total / sum(z), gradient from mu = dF_h/dm), then checked as a stationary point of the flow.

    Only meaningful with ``path.force = "chemical"``: there the flow's states at rest
    are stationary exactly where mu is uniform, so the minimum of F_h is the relaxed
    endpoint, reached in ~10^2 evaluations instead of ~10^4 flow steps.  F_h must have
    a minimum over the masses for this (the grid-scale mass modes of the plain F_h
    make it unbounded below: DESIGN.md §3 (v)); ``particles.stabilize`` provides it.

    Returns (m, P = 0, info) as :func:`relax` (info["stop"] = "tolerance" when the
    flow's residual |b| at the result is <= tol x scale, scale = max(|b| at the start,
    ``ref``), "max_iter" when L-BFGS-B stopped at ``max_iter`` iterations or twice as
    many evaluations, else "minimize": the caller relaxes further with the flow).
    """
    from scipy.optimize import minimize as sp_minimize

    n, d = m.shape[0], flow.g.dim
    P0 = np.zeros((1, n, d))
    total = float(np.sum(m))
    floor = 1e-12 * total / n
    calls = [0]

    def full(z):  # masses of total mass `total` from positive z
        return z * (total / z.sum())

    def fun(z):
        mm = full(z)
        fr = flow.forces(mm[None], P0)
        mu = fr.mu[0]
        calls[0] += 1
        if progress is not None:
            progress(calls[0], float(np.ptp(mu)))
        # dF/dz_i = (total / sum z) (mu_i - sum_j mu_j m_j / total)
        return float(fr.potential[0]), (total / z.sum()) * (mu - mu @ mm / total)

    r0 = initial_rate(flow, m, P0[0])
    scale = max(r0, ref or 0.0) or 1.0
    res = sp_minimize(fun, m.copy(), jac=True, method="L-BFGS-B",
                      bounds=[(floor, None)] * n,
                      options=dict(maxiter=max_iter, maxfun=2 * max_iter, gtol=0.0,
                                   ftol=1e-15, maxcor=20))
    mm = full(res.x)
    r = initial_rate(flow, mm, P0[0])
    H = float(flow.forces(mm[None], P0).potential[0])
    # L-BFGS-B status 1: the iteration or evaluation limit (path.relax_max_iter), not a
    # minimum that the tolerance rejects
    stop = "tolerance" if r <= tol * scale else "max_iter" if res.status == 1 else "minimize"
    return mm, P0[0].copy(), dict(residual=r / scale, abs_residual=r, iterations=calls[0],
                                  best_iteration=calls[0], H=H, history=[r0, r],
                                  converged=stop == "tolerance", stop=stop, rejected=0)
