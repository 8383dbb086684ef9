"""The relaxation of the endpoints A and B, with its two retry policies: a smaller step
when the explicit flow blows up (:func:`relax_endpoints`), a stronger grid-scale penalty
when the minimization of F_h runs away (:func:`relax_one`); the checks of the result
(:func:`check_endpoints`).

Each function takes the scene's :class:`pyworkflow.config.plan.Plan` and the scene with
the plan written in (:func:`pyworkflow.path.setup.planned`); the public entry points
resolve both when they are not given.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pyworkflow.config.choices import RelaxStepper
from pyworkflow.config.plan import Plan
from pyworkflow.config.scene import Scene
from pyworkflow.errors import PathDiverged, RelaxationBrokeDown, UserError
from pyworkflow.fixedpos.flow import Flow
from pyworkflow.path import endpoints
from pyworkflow.path.setup import Setup, planned
from pyworkflow.path.stepper import make_stepper
from pyworkflow.physics.stabilize import raised_penalty
from pyworkflow.runtime.progress import root_bar, say, warn
from pyworkflow.runtime.parallel import world

STEP_RETRIES = 3  # an unstable endpoint relaxation is retried at dt/4, dt/16, dt/64
STABILIZE_RAISES = 3  # "auto" penalty: doubled up to 3 times (x 8) when B's minimization runs away


def scaled(sc: Scene, plan: Plan, f: float) -> tuple:
    """(scene, plan) with the relaxation step multiplied by ``f`` and its iteration limit
    divided by it (the same pseudo-time): path.relax_dt alone, or, when the relaxation
    follows path.dt (relax_dt "auto"), path.dt and max_iter as well.  The scene text
    (``source``) is unchanged."""
    if f == 1.0:
        return sc, plan
    pa = sc.path
    kw = dict(relax_max_iter=int(round(pa.relax_max_iter / f)))
    if plan.relax_dt is None:
        kw.update(dt=pa.dt * f, max_iter=int(round(pa.max_iter / f)))
        plan = replace(plan, dt=plan.dt * f)
    else:
        kw.update(relax_dt=pa.relax_dt * f)
        plan = replace(plan, relax_dt=plan.relax_dt * f)
    return replace(sc, path=replace(pa, **kw)), plan


def scaled_scene(sc: Scene, f: float, plan: Plan | None = None) -> Scene:
    """The scene of :func:`scaled` (``plan`` default: the scene's own)."""
    from pyworkflow.config.plan import resolve

    return scaled(sc, resolve(sc) if plan is None else plan, f)[0]


def relax_endpoints(su: Setup, quiet=False, scene: Scene | None = None, plan: Plan | None = None):
    """:func:`relax_endpoints_at` with an automatic step: when a relaxation blows up
    before reaching any usable state (a non-positive mass, a non-finite rate: the
    explicit step is above the stability limit, which scales as spacing^2 / eta and
    with the interface stiffness), both endpoints are relaxed again with the step
    divided by 4 (path.relax_dt, or path.dt when the relaxation follows it: then the
    string's step too; :func:`scaled`), up to :data:`STEP_RETRIES` times, with a
    warning.  ``plan``: the plan of ``scene`` (already written in); default: both
    resolved on ``su`` (:func:`pyworkflow.path.setup.planned`).  Returns the endpoints
    as :func:`relax_endpoints_at` and ``"step_scale"``: the factor used (1 when the
    scene's step was stable)."""
    if plan is None:
        plan, sc = planned(su, scene)
    else:
        sc = su.scene if scene is None else scene
    f = 1.0
    times = []  # pseudo-time of each breakdown
    for attempt in range(STEP_RETRIES + 1):
        try:
            out = relax_endpoints_at(su, quiet, *scaled(sc, plan, f))
            out["step_scale"] = f
            return out
        except FloatingPointError as e:  # RelaxationBrokeDown, or the flow's own
            times.append(e.pseudo_time if isinstance(e, RelaxationBrokeDown) else None)
            if attempt == STEP_RETRIES:
                if None not in times[1:] and max(times[1:]) < 2.0 * min(times[1:]):
                    # the breakdown time stopped shrinking with the step: not the step
                    raise FloatingPointError(
                        f"the endpoint relaxation breaks down at the same pseudo-time "
                        f"(t = {min(times[1:]):.3g} ... {max(times[1:]):.3g}) whatever the step "
                        f"(path.dt x 1/4 ... 1/{4 ** STEP_RETRIES}): an instability of the "
                        f"discrete flow, not of the time step; this discretization cannot "
                        f"hold the scene's droplet (refine particles.spacing or raise "
                        f"particles.sigma / spacing)") from e
                raise
            dt = scaled(sc, plan, f)[1].relax_step
            key = "path.dt (relax_dt = \"auto\")" if plan.relax_dt is None else "path.relax_dt"
            if world().root:
                warn(f"{e}; retrying the endpoint relaxation with a step of {dt / 4:.4g} "
                     f"({key} x {f / 4:g}; set a smaller one in the scene to skip this)")
            f /= 4


def relax_endpoints_at(su: Setup, quiet=False, scene: Scene | None = None, plan: Plan | None = None):
    """Relaxed endpoints A and B of the plan's kinds (vapor and droplet, or sheared
    vapor III and sheared droplet IV): dict name -> dict(m, P, info, kind).

    B is relaxed first; its initial rate |b_0| is the scale of both residuals.
    ``scene`` (default: the setup's) gives the [path] settings; ``plan`` as in
    :func:`relax_endpoints`.
    """
    if plan is None:
        plan, sc = planned(su, scene)
    else:
        sc = su.scene if scene is None else scene
    if su.engine.ctx.parallel:
        return _relax_endpoints_parallel(su, quiet, sc, plan)
    out = {}
    ref = None
    epA, epB = endpoints.for_plan(plan)
    for name, ep in (("B", epB), ("A", epA)):
        m0, P0 = ep.initial(sc, su.geometry)
        m, P, info = relax_one(su.flow, sc, plan, name, ep, m0, P0, ref, quiet)
        if ref is None:
            ref = info["history"][0]
        _say_stop(name, info, sc.path)
        out[name] = dict(m=m, P=P, info=info, kind=ep.kind)
    _refresh_b(su.flow, sc, plan, out, epB, quiet, show=True)
    return out


def _refresh_b(flow: Flow, sc: Scene, plan: Plan, out, epB, quiet, show):
    """B again, from its relaxed state, when A's relaxation raised the penalty after B's
    (a Cassie state's runaway, measured): both endpoints are then stationary points of
    the same discretization.  B's residual keeps its first initial rate as scale."""
    info = out["B"]["info"]
    if not flow.engine.stabilize > info["stabilize"]:
        return
    h0 = info["history"][0]
    m, P, new = relax_one(flow, sc, plan, "B", epB, out["B"]["m"], out["B"]["P"], h0, quiet,
                          show=show)
    new["history"] = [h0] + list(new["history"])
    if show:
        _say_stop("B", new, sc.path)
    out["B"] = dict(m=m, P=P, info=new, kind=epB.kind)


def relax_one(flow: Flow, sc: Scene, plan: Plan, name, ep, m0, P0, ref, quiet, show=True):
    """One endpoint relaxation with the scene's [path] settings and a progress display
    (none if not ``show``): (m, P, info) of :func:`endpoints.relax` (or
    :func:`endpoints.minimize`); info["stabilize"]: the penalty eps the engine has after
    it (raised from "auto" when the minimization ran away)."""
    pa = sc.path
    bar = root_bar(pa.relax_max_iter, f"relax {name} ({ep.description})", quiet) if show else None
    last = [0]

    def prog(it, r):
        world().poll()  # mpirun: a signal, or another rank's failure, stops it here
        if bar is not None:
            bar.update(it - last[0])
            last[0] = it
            bar.set_postfix_str(f"|b|/|b0| {r:.2e}")

    try:
        got = None
        if plan.relax_stepper == RelaxStepper.MINIMIZE and not np.any(P0):
            got = _minimized(flow, sc, plan, name, ep, m0, ref, prog, show)
        if got is None:
            dt = plan.relax_step
            got = endpoints.relax(flow, m0, P0, dt=dt, tol=pa.relax_tol, max_iter=pa.relax_max_iter,
                                  patience=plan.patience(dt), ref=ref, progress=prog,
                                  stepper=make_relax_stepper(flow, plan, pa.anderson_memory))
    finally:
        if bar is not None:
            bar.close()
    got[2]["stabilize"] = flow.engine.stabilize
    return got


def _minimized(flow: Flow, sc: Scene, plan: Plan, name, ep, m0, ref, prog, show):
    """The endpoint at rest as the minimum of F_h (:func:`endpoints.minimize`), the
    penalty raised (x 2, up to STABILIZE_RAISES times, when it is "auto") while the
    minimization runs away along grid-scale mass modes; None when the flow must relax
    it instead (no minimum found, or one outside the droplet's basin)."""
    pa = sc.path
    auto = plan.is_auto("particles.stabilize")
    for attempt in range(STABILIZE_RAISES + 1 if auto else 1):
        m, P, info = endpoints.minimize(flow, m0, tol=pa.relax_tol, ref=ref, progress=prog,
                                        max_iter=pa.relax_max_iter)
        if info["converged"] and not left_droplet(sc, flow, ep, m):
            return m, P, info
        if info["converged"]:  # L-BFGS is no flow: it can step over a shallow barrier
            if show:
                say(f"endpoint {name}: the minimization of F_h left the droplet's basin "
                    f"(measured on a shallow van der Waals droplet); relaxing with the "
                    f"flow instead")
            return None
        if info["stop"] == "max_iter":  # the limit, not a runaway: no stronger penalty
            if show:
                say(f"endpoint {name}: the minimization of F_h reached path.relax_max_iter = "
                    f"{pa.relax_max_iter} evaluations at relative residual "
                    f"{info['residual']:.2e}; relaxing with the flow instead")
            return None
        eps = flow.engine.stabilize
        nxt = raised_penalty(sc, eps)
        if attempt < STABILIZE_RAISES and auto and nxt > eps:
            # F_h + the penalty has no minimum near the droplet: the penalty is too weak
            # for this interface (measured: 3x the uniform-state criterion holds the
            # shipped scenes, density ratio 100 needs 6x)
            if show:
                warn(f"endpoint {name}: the minimization of F_h ran away along grid-scale "
                     f"mass modes with particles.stabilize = \"auto\" = {eps:.4g}; "
                     f"retrying with {nxt:.4g}")
            flow.engine.set_stabilize(nxt)
        else:
            break
    if show:  # no minimum near m0: the flow relaxes it
        say(f"endpoint {name}: the minimization of F_h stopped at relative residual "
            f"{info['residual']:.2e} after {info['iterations']} evaluations "
            f"(particles.stabilize = {flow.engine.stabilize:.4g}); relaxing with the "
            f"flow instead (raise particles.stabilize to get the minimum)")
    return None


def left_droplet(sc: Scene, flow: Flow, ep, m) -> bool:
    """A droplet endpoint whose masses hold no cell above the mid density any more."""
    if ep.kind != "droplet":
        return False
    fl = sc.fluid
    return float(np.max(m / flow.g.volume)) < 0.5 * (fl.rho_v + fl.rho_l)


def _say_stop(name, info, pa):
    if info["stop"] != "tolerance":
        say(f"endpoint {name}: stopped at the {info['stop']} after {info['iterations']} iterations, "
            f"relative residual {info['residual']:.2e} (path.relax_tol = {pa.relax_tol})")


def _relax_endpoints_parallel(su: Setup, quiet, sc: Scene, plan: Plan):
    """The two relaxations side by side under mpirun: B on rank 0, A on rank 1 (each
    with its own LAMMPS instance), the others wait; the same arithmetic as the serial
    :func:`relax_endpoints_at` (A's residual scale is B's initial rate, recomputed on
    rank 1), so the results are the same bit for bit.  Results are broadcast from their
    owners.  An error or a signal on any rank stops the other relaxation within an
    iteration (:meth:`Context.poll` in the progress callback) and is raised on every rank
    (:meth:`Context.settle`)."""
    ctx = su.engine.ctx
    flow = Flow(su.geometry, su.engine.local, su.flow.lam, plan.force)
    epA, epB = endpoints.for_plan(plan)
    owner = {"B": 0, "A": 1 % ctx.size}
    mine, err = {}, None
    with ctx.apart():
        for name, ep in (("B", epB), ("A", epA)):
            if ctx.rank != owner[name] or err is not None:
                continue
            try:
                m0, P0 = ep.initial(sc, su.geometry)
                ref = None
                if name == "A":
                    mB, PB = epB.initial(sc, su.geometry)
                    ref = endpoints.initial_rate(flow, mB, PB)
                m, P, info = relax_one(flow, sc, plan, name, ep, m0, P0, ref, quiet,
                                       show=ctx.root)
                mine[name] = dict(m=m, P=P, info=info, kind=ep.kind)
            except Exception as e:  # noqa: BLE001 - raised on every rank by settle
                err = e
    ctx.settle(err)  # an error or a signal of any rank, on every rank
    out = {}
    for name in ("B", "A"):
        out[name] = val = ctx.bcast(mine.get(name), root=owner[name])
        _say_stop(name, val["info"], sc.path)
    eps = out["B"]["info"]["stabilize"]
    su.engine.set_stabilize(eps)  # as B's owner raised it
    if eps != out["A"]["info"]["stabilize"]:
        # the serial run relaxes A after B, with B's raised penalty and B's initial rate as
        # its scale: do the same on every rank (A is the uniform state: a few evaluations)
        m0, P0 = epA.initial(sc, su.geometry)
        m, P, info = relax_one(flow, sc, plan, "A", epA, m0, P0, out["B"]["info"]["history"][0],
                               quiet, show=ctx.root)
        out["A"] = dict(m=m, P=P, info=info, kind=epA.kind)
    _refresh_b(flow, sc, plan, out, epB, quiet, show=ctx.root)
    return out


def make_relax_stepper(flow: Flow, plan: Plan, memory: int = 20):
    """A fresh stepper for one endpoint relaxation (the plan's ``relax_stepper``), in
    the metric of one image (masses must stay positive); None for the plain step
    (explicit, and minimize, whose fallback is the flow)."""
    if plan.relax_stepper != RelaxStepper.ANDERSON:
        return None
    n, d = flow.g.n, flow.g.dim
    w = np.concatenate([flow.w, flow.lam * np.repeat(flow.w, d)])
    return make_stepper("anderson", w, memory=memory, positive=slice(0, n))


def unrelaxed(name, r, stop, pa, dt) -> str:
    """The message of endpoint ``name`` left at relative residual ``r`` > path.tol."""
    return (f"endpoint {name} is not a stationary state: its relaxation stopped at the {stop} "
            f"with relative residual {r:.3g}, above path.tol = {pa.tol}, and a path to a state "
            f"that still moves is no minimum action path ({_relax_hint(pa, stop, dt)})")


def _relax_hint(pa, stop, dt) -> str:
    """What to change when an endpoint relaxation stopped at ``stop`` above path.tol."""
    if stop == "tolerance":
        return f"lower path.relax_tol = {pa.relax_tol} (default 1e-6) below path.tol"
    if stop == "max_iter":
        return f"raise path.relax_max_iter = {pa.relax_max_iter} (default 20000)"
    if stop == "plateau":
        return (f"the flow stalled on a plateau of its residual: raise path.relax_patience "
                f"or lower path.relax_dt = {dt}")
    return f"lower path.relax_dt = {dt}"


def check_endpoints(su: Setup, sc: Scene, plan: Plan, e):
    """Relaxed endpoints must be finite, positive, settled, and B still a droplet
    (PathDiverged, or UserError naming the key to change); one whose relative residual
    is above path.tol (the accuracy the path claims) is said (:func:`unrelaxed`), and the
    driver does not call the path converged."""
    pa, fl = sc.path, sc.fluid
    dt = plan.relax_step
    for name in ("A", "B"):
        m, P, info = e[name]["m"], e[name]["P"], e[name]["info"]
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(P)) and np.all(m > 0)):
            raise PathDiverged(f"the relaxation of endpoint {name} blew up (non-finite or "
                               f"non-positive masses): lower path.relax_dt = {dt}")
        r = float(info.get("residual", 0.0))
        if not np.isfinite(r) or r > 1.0:
            raise PathDiverged(f"the relaxation of endpoint {name} did not settle: its residual "
                               f"grew to {r:.3g} times the initial rate (stopped at the "
                               f"{info.get('stop', '?')}): lower path.relax_dt = {dt}")
        if r > pa.tol and world().root:
            warn(unrelaxed(name, r, info.get("stop", "?"), pa, dt) + "; the path will not be "
                 "called converged")
    if sc.wall is not None and sc.wall.pattern is not None:
        from pyworkflow.physics.pattern import check_states

        check_states(sc, su.geometry.positions, e["A"]["m"] / su.geometry.volume,
                     e["B"]["m"] / su.geometry.volume)
        return
    rho = e["B"]["m"] / su.geometry.volume
    mid = 0.5 * (fl.rho_v + fl.rho_l)
    if rho.max() < mid:
        auto = plan.is_auto("path.droplet_radius")
        key = "fluid.rho_mean" if auto else "path.droplet_radius"
        val = fl.rho_mean if auto else pa.droplet_radius
        raise UserError(f"'{key}' = {val!r}: endpoint B dissolved during its relaxation (densest "
                        f"cell {rho.max():.4g} < (rho_v + rho_l)/2 = {mid:.4g}), so there is no "
                        f"droplet to reach; raise fluid.rho_mean, enlarge the box or raise "
                        f"path.droplet_radius")
