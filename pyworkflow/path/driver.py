"""End-to-end path search for a scene: geometry, LAMMPS engine, endpoints, string,
path file, checkpoints and progress bar.

``run_path(scene, out)`` is what ``python -m pyworkflow path SCENE.toml -o OUT.h5`` does.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from pyworkflow.config import resources
from pyworkflow.config.plan import Plan, resolve
from pyworkflow.config.scene import Scene, advice, check_path
from pyworkflow.errors import Interrupted, PathDiverged, UserError  # noqa: F401 (PathDiverged: API)
from pyworkflow.io import pathfile
from pyworkflow.io.atomic import check_writable
from pyworkflow.path.pathstring import PathString, StringStep, linear_string
from pyworkflow.path.relaxation import (  # noqa: F401 (the driver's API for scripts and tests)
    STEP_RETRIES, check_endpoints, make_relax_stepper, relax_endpoints, relax_endpoints_at,
    scaled, scaled_scene)
from pyworkflow.path.setup import Setup, measure_dt, resolve_dt, same_problem, setup, wall_plan  # noqa: F401
from pyworkflow.path.stepper import make_stepper
from pyworkflow.runtime import native, parallel
from pyworkflow.runtime.interrupt import SignalGuard
from pyworkflow.runtime.progress import root_bar, say, warn


def _write(out, state):
    """Write the path file (rank 0 only under mpirun; every rank calls it, and an error
    of the write, such as WriteFailed with the file keeping its previous content, is
    raised on every rank: :meth:`pyworkflow.runtime.parallel.Context.settle`)."""
    err = None
    if parallel.world().root:
        try:
            pathfile.write(out, state)
        except Exception as e:  # noqa: BLE001 - raised on every rank by settle
            err = e
    parallel.world().settle(err, signals=False)


def make_path_stepper(su: Setup, sc: Scene, st: PathString, plan: Plan | None = None):
    """The stepper of the string (the kind of ``plan``, default the scene's:
    :func:`pyworkflow.path.stepper.make_stepper`), in the string's metric over this
    process's block of interior images (``st.own``; all of them when serial; masses
    must stay positive)."""
    lo, hi = st.own
    K, n, d = hi - lo, su.geometry.n, su.geometry.dim
    w = su.flow.w
    weights = np.concatenate([np.tile(w, K), su.flow.lam * np.tile(np.repeat(w, d), K)])
    kind = (resolve(sc) if plan is None else plan).stepper
    return make_stepper(kind, weights, memory=sc.path.anderson_memory, positive=slice(0, K * n),
                        layout=(K, n, n * d), ctx=st.ctx, images=sc.path.images - 2)


def _pack(M, P, lo=1, hi=-1):
    """Images lo .. hi-1 (default the interior ones) as one flat vector (masses first)."""
    return np.concatenate([M[lo:hi].ravel(), P[lo:hi].ravel()])


def advance(st: PathString, stepper):
    """One iteration of the string: G(x) by :meth:`PathString.step`, then the stepper's
    next iterate from x and G(x), each process on its block of images (``st.own``;
    with the Anderson stepper the blocks stay with their processes until
    :meth:`PathString.whole`).  Returns (the step's StringStep, x: the interior images
    of this process's block before it, :func:`_pack`, for :func:`_restore`)."""
    lo, hi = st.own  # this process's block of the interior images (all when serial)
    x_prev = _pack(st.M, st.P, lo, hi)
    if not stepper.combines:
        return st.step(), x_prev
    step = st.step(share=False)  # G(x) on this process's block only
    xn = stepper.next(x_prev, _pack(st.M, st.P, lo, hi), key=(int(st.climbing), int(step.saddle)))
    _unpack(xn, st)  # (under mpirun the string stays in blocks: PathString.whole gathers it)
    return step, x_prev


def _restore(v, st: PathString):
    """The string as it was before :func:`advance` returned ``v`` (every process
    restores its block exactly as :func:`_pack` stored it, then the blocks are
    gathered)."""
    lo, hi = st.own
    k, n = hi - lo, st.M.shape[1]
    st.M[lo:hi] = v[: k * n].reshape(k, n)
    st.P[lo:hi] = v[k * n:].reshape(st.P[lo:hi].shape)
    st.stale = st.ctx.parallel
    st.whole()


def _unpack(v, st: PathString):
    """This process's block of images (``st.own``) from the stepper's vector of it,
    each image's total mass kept exactly what the plain step gave it (the Anderson
    combination conserves it only up to the round-off of its coefficients, ~1e-10
    relative when they are large: measured); row sums in a fixed order
    (:func:`pyworkflow.runtime.native.rowsum`: the same bits in any block)."""
    lo, hi = st.own
    k, n = hi - lo, st.M.shape[1]
    M = st.M[lo:hi]
    totals = native.rowsum(M)
    M[...] = v[: k * n].reshape(k, n)
    M *= (totals / native.rowsum(M))[:, None]
    st.P[lo:hi] = v[k * n:].reshape(st.P[lo:hi].shape)


def _state(su: Setup, sc: Scene, st: PathString, step, hist, ends, converged, ref, stepper=None,
           step_scale=1.0, plan: Plan | None = None):
    fl = su.flow
    st.whole()  # (a collective under mpirun, as stepper.state() below)
    H, F = step.H, step.F
    kin = fl.kinetic(st.M, st.P)
    ext = np.zeros_like(F) if step.Phi is None else step.Phi
    return pathfile.PathState(
        mass=st.M.copy(), momentum=st.P.copy(), positions=su.positions,
        energy=H, free_energy=F, external=ext, kinetic=kin, vmax=fl.vmax(st.M, st.P),
        iteration=st.iteration, converged=converged,
        barrier=float(H[step.saddle] - H[0]), residual=step.residual / ref, residual_ref=ref,
        saddle_index=step.saddle, residual_A=ends["A"], residual_B=ends["B"],
        method=sc.path.method, update=sc.path.update, climbing=st.climbing, scene=sc.source,
        history={k: list(v) for k, v in hist.items()},
        stepper=None if stepper is None else stepper.state(),
        step_scale=step_scale, dt=float(sc.path.dt),
        climb_image=-1 if st.climb_prev is None else int(st.climb_prev),
        stabilize=su.engine.stabilize,
        plan="" if plan is None else plan.with_stabilize(su.engine.stabilize).to_json(),
    )


def check_output(out, resume=False, scene: Scene | None = None):
    """Fail early (UserError) on an output path that cannot be written: a directory, a
    missing or read-only folder, an existing file that is not a path file (never
    overwritten), or with ``resume`` a checkpoint that is unreadable or belongs to
    another scene."""
    p = os.path.abspath(os.fspath(out))
    check_writable(p, f"output {out}",
                   dir_hint=f" (e.g. -o {os.path.join(os.fspath(out), 'path.h5')})")
    if os.path.exists(p):
        if resume:
            old = pathfile.read_checked(p)
            if scene is not None and old.scene != scene.source:
                raise UserError(f"--resume: {out} was computed for a different scene file")
        elif not pathfile.is_path_file(p):
            raise UserError(f"{out} exists and is not a path file: refusing to overwrite it "
                            f"(remove it or choose another -o)")


def run_path(scene: Scene, out, resume=False, quiet=False, max_iter=None, su: Setup | None = None):
    """Compute the minimum action path of ``scene`` and write it to ``out`` (HDF5).

    Returns the final :class:`pathfile.PathState`.

    Before anything is computed: the path physics of the scene
    (:func:`pyworkflow.config.scene.check_path`), the output path (:func:`check_output`) and,
    when it builds its own set-up, the memory estimate
    (:func:`pyworkflow.config.resources.require`) are checked (UserError).

    Checkpoints (atomic: a temporary file, then a rename) go to ``out`` once the
    endpoints are relaxed (phase "relaxed", iteration 0), then every
    ``path.checkpoint_every`` iterations or ``path.checkpoint_seconds`` seconds,
    whichever comes first (phase "string", ``converged = False``); with ``resume`` the
    computation continues from that file and gives the same result bit for bit as an
    uninterrupted run (a missing file: it starts from the beginning, with a warning).
    SIGINT and SIGTERM write a checkpoint at the end of the current iteration and raise
    :class:`pyworkflow.errors.Interrupted`; during the set-up and the endpoint
    relaxation there is nothing to save half-way and they raise it at once.
    If the endpoint relaxation or the iteration blows up (NaN, a non-positive mass, the
    residual growing by ``path.blowup_factor``), the last good state is kept in ``out``
    and :class:`PathDiverged` is raised; if endpoint B dissolves, a UserError.
    """
    check_path(scene)
    if max_iter is not None and (isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer))
                                 or max_iter < 1):
        raise UserError(f"--max-iter must be an integer >= 1, got {max_iter!r}")
    check_output(out, resume, scene)
    for w in advice(scene):
        warn(w)
    own = su is None
    if own:
        resources.require(scene)
    ctx = {"phase": "set-up", "checkpoint": resume and os.path.exists(out)}
    # under mpirun a signal is taken at the phases' agreed checks (every rank together)
    with SignalGuard(defer=parallel.world().parallel) as guard:
        try:
            su = setup(scene) if own else su
            try:
                if not own:
                    if not same_problem(su.scene, scene):
                        raise ValueError("run_path: the given setup was built for another box, "
                                         "fluid or particles")
                return _run(su, scene, out, resume, quiet, max_iter, guard, ctx)
            finally:
                if own:
                    su.close()
        except Interrupted as e:
            if ctx.get("message"):
                raise Interrupted(e.signum, ctx["message"]) from None
            kept = (f"the checkpoint in {out} is kept: continue with --resume" if ctx["checkpoint"]
                    else "nothing is saved before the endpoints are relaxed: --resume starts "
                         "again from the beginning")
            raise Interrupted(e.signum, f"interrupted by {e.signame} during the {ctx['phase']}; "
                                        f"{kept}") from None


def _evaluated(st: PathString, residual, climbing) -> StringStep:
    """Energies of the string as it is now, as a StringStep (saddle = highest interior)."""
    st.whole()
    fr, H, F, Phi = st.evaluate()
    return StringStep(residual, H, F, int(np.argmax(H[1:-1])) + 1, climbing, Phi)


def _run(su: Setup, sc: Scene, out, resume, quiet, max_iter, guard=None, ctx=None):
    """Set-up or resume (:func:`_start`), the string iteration with its restarts at a
    smaller step (:func:`_iterate`), the final state (:func:`_finish`)."""
    guard = SignalGuard() if guard is None else guard  # (not entered: no handlers)
    ctx = {} if ctx is None else ctx
    run = _start(su, sc, out, resume, quiet, guard, ctx)
    if isinstance(run, pathfile.PathState):  # resumed a converged file: nothing to do
        return run
    guard.defer = True
    loop, sc = _iterate(su, run, out, quiet, max_iter, guard, ctx)
    return _finish(su, sc, loop, run, out)


@dataclass
class _Run:
    """Where the string iteration starts: the string (M, P), the history, the endpoint
    residuals, the residual scale, the iteration, the climbing state, the last good
    state written (None: none yet), the step factor f of path.dt, the scene with its
    plan written in and the plan (path.dt a number), the checkpoint resumed from (or
    None) and the clock's origin."""

    M: np.ndarray
    P: np.ndarray
    hist: dict
    ends: dict
    ref: float | None
    it0: int
    climbing: bool
    climb_prev: int | None
    good: object
    f: float
    sc: Scene
    plan: Plan
    old: object
    t0: float


def _start(su: Setup, sc: Scene, out, resume, quiet, guard, ctx):
    """A fresh run (step estimate, endpoint relaxation, the initial string) or the state
    of a checkpoint (``--resume``); a converged checkpoint is returned as it is."""
    pa = sc.path
    plan = wall_plan(resolve(sc), sc)
    t0 = time.perf_counter()
    if resume and not os.path.exists(out):
        warn(f"--resume: no checkpoint {out} yet; starting from the beginning")
        resume = False
    if resume:
        ctx["phase"] = "reading of the checkpoint"
        old = parallel.world().agreed(pathfile.read_checked, out)
        if old.scene != sc.source:
            raise UserError(f"--resume: {out} was computed for a different scene file")
        if old.mass.shape != (pa.images, su.geometry.n):
            raise UserError(f"--resume: {out} has images of shape {old.mass.shape}, the scene "
                            f"{(pa.images, su.geometry.n)}")
        if old.converged:
            say(f"{out} is already a converged path (iteration {old.iteration}); nothing to do")
            return old
        if np.isfinite(old.stabilize):
            su.engine.set_stabilize(old.stabilize)  # as the endpoint minimization left it
        f = old.step_scale  # the step the run was started with (automatic reduction)
        _check_resumed_step(sc, old, out)
        _check_resumed_mass(su, sc, old, out)
        if plan.dt is None:  # the step the run found, or for a file without the
            # attribute "dt" (written before it existed) the default of then, 0.05
            plan = plan.with_dt(old.dt / f if np.isfinite(old.dt) else 0.05,
                                "auto: the step the run measured, read from the checkpoint")
        sc = plan.apply(sc)
        hist = {k: list(v) for k, v in old.history.items()}
        t0 -= hist["wall_time"][-1] if hist["wall_time"] else 0.0
        say(f"resuming {out} at iteration {old.iteration}"
            + (" (endpoints relaxed)" if old.iteration == 0 else ""))
        return _Run(old.mass, old.momentum, hist, {"A": old.residual_A, "B": old.residual_B},
                    old.residual_ref if np.isfinite(old.residual_ref) else None, old.iteration,
                    old.climbing, None if old.climb_image < 0 else old.climb_image, old, f, sc,
                    plan, old, t0)
    ctx["phase"] = "estimate of the stable step"
    if plan.dt is None:
        plan = parallel.world().agreed(measure_dt, su, plan, sc, quiet=False)
    sc = plan.apply(sc)
    ctx["phase"] = "endpoint relaxation"
    e = relax_endpoints(su, quiet, sc, plan)
    f = e.pop("step_scale")
    guard.defer = True
    check_endpoints(su, *scaled(sc, plan, f), e)
    M, P = linear_string(e["A"]["m"], e["A"]["P"], e["B"]["m"], e["B"]["P"], pa.images)
    ends = {"A": e["A"]["info"]["residual"], "B": e["B"]["info"]["residual"]}
    hist = {"residual": [], "barrier": [], "wall_time": []}
    return _Run(M, P, hist, ends, None, 0, False, None, None, f, sc, plan, None, t0)


def _iterate(su: Setup, run: _Run, out, quiet, max_iter, guard, ctx):
    """The string iteration (:class:`pyworkflow.path.loop.StringLoop` with its observers);
    a blow-up of a fresh run's string restarts it from the relaxed endpoints at a quarter
    of the step (the string's explicit limit ~ spacing^2/eta can lie below path.dt), up
    to :data:`STEP_RETRIES` times.  Returns (the loop, the scene at the step used)."""
    relaxed_good = run.good is None  # a fresh run: the string may restart at a smaller step
    while True:
        # path.dt as the relaxation (or a restart) found it stable
        sc, plan = scaled(run.sc, run.plan, run.f)
        try:
            return _iterate_at(su, sc, plan, run, out, quiet, max_iter, guard, ctx), sc
        except PathDiverged as e:
            if not (relaxed_good and run.f > 0.25 ** STEP_RETRIES):
                raise
            run.f /= 4
            if parallel.world().root:
                warn(f"{e}; restarting the string from the relaxed endpoints with path.dt = "
                     f"{scaled(run.sc, run.plan, run.f)[0].path.dt:.4g} (x {run.f:g}; set a "
                     f"smaller path.dt in the scene to skip this)")
            run.hist = {k: [] for k in run.hist}
            run.good = None


def _iterate_at(su: Setup, sc: Scene, plan: Plan, run: _Run, out, quiet, max_iter, guard, ctx):
    """One attempt of the string iteration at the scene's step: the string, its stepper,
    the first checkpoint (of a fresh or restarted run) and the loop to the end."""
    from pyworkflow.path import loop as L

    pa = sc.path
    ctx["phase"] = "string iteration"
    fend = su.flow.forces(run.M[[0, -1]], run.P[[0, -1]])
    FA, FB = fend.free_energy
    PhiA, PhiB = (None, None) if fend.external is None else fend.external
    st = PathString(su.flow, run.M, run.P, pa, FA, FB, PhiA, PhiB)
    st.iteration, st.climbing, st.climb_prev = run.it0, run.climbing, run.climb_prev
    if run.good is None:  # checkpoint of the relaxed endpoints and the initial string
        run.good = _state(su, sc, st, _evaluated(st, np.nan, False), run.hist, run.ends, False,
                          np.nan, step_scale=run.f, plan=plan)
        run.good.phase = "relaxed"
        _write(out, run.good)
        ctx["checkpoint"] = True
    stepper = make_path_stepper(su, sc, st, plan)
    if run.old is not None:
        _restore_stepper(stepper, run.old, out)
    total = pa.max_iter if max_iter is None else max_iter
    loop = L.StringLoop(st, stepper, advance, run.hist, ref=run.ref, t0=run.t0, good=run.good)
    bar = root_bar(total, f"path {sc.name}", quiet)
    if bar is not None:
        bar.update(min(run.it0, total))

    def state(lp):
        return _state(su, sc, lp.st, lp.step, lp.hist, run.ends, False, lp.ref, lp.stepper,
                      step_scale=run.f, plan=plan)

    loop.attach(L.stop_on_signal(out, ctx), when="before")
    loop.attach(L.climb_switch(pa), when="before")
    loop.attach(L.blowup_guard(pa, out, _write, _restore))
    loop.attach(L.record)
    loop.attach(L.progress(bar))
    loop.attach(L.convergence(pa))
    loop.attach(L.checkpoint(pa, out, su.engine.ctx, guard, state, _write))
    try:
        loop.run(total)
    except PathDiverged:
        run.ref = loop.ref  # a restart keeps the residual scale of the first attempt
        raise
    finally:
        if bar is not None:
            bar.close()
    return loop


def _check_resumed_step(sc: Scene, old, out):
    """The step of a checkpoint of a scene with path.dt = "auto" lies below its
    closed-form bound (SAFETY_WAVE x the sound-wave limit; PathFileError otherwise)."""
    from pyworkflow.errors import PathFileError
    from pyworkflow.fixedpos.timestep import SAFETY_WAVE, wave_limit

    if sc.path.dt != "auto" or not np.isfinite(old.dt):
        return
    bound = SAFETY_WAVE * wave_limit(sc.fluid)
    if old.dt / old.step_scale > bound * (1 + 1e-9):
        raise PathFileError(f"{out} is corrupt: its step dt = {old.dt:g} exceeds the bound "
                            f"{bound:.4g} of path.dt = \"auto\" (0.75 x the sound-wave limit); run "
                            f"the path again without --resume")


MASS_TOL = 1e-8  # relative: every image holds rho_mean x volume (the relaxations and the
# string conserve it to round-off, ~1e-12; the Anderson combination is renormalized)


def _check_resumed_mass(su: Setup, sc: Scene, old, out):
    """Every image of a checkpoint holds the scene's total mass rho_mean x volume
    (PathFileError naming the image otherwise: the file was changed)."""
    from pyworkflow.errors import PathFileError

    total = sc.fluid.rho_mean * float(su.geometry.volume.sum())
    dev = np.abs(old.mass.sum(axis=1) / total - 1.0)
    k = int(np.argmax(dev))
    if not dev[k] <= MASS_TOL:
        raise PathFileError(f"{out} is corrupt: image {k} holds a total mass of "
                            f"{old.mass[k].sum():.10g}, not rho_mean x volume = {total:.10g} "
                            f"(relative {dev[k]:.2g}; every image holds the same mass); run the "
                            f"path again without --resume")


def _restore_stepper(stepper, old, out):
    """The stepper's history from a checkpoint; a missing or unreadable group is rebuilt
    (a fresh history, with a warning: the result then differs from an uninterrupted
    run's in the last digits, the path is the same)."""
    state = old.stepper
    if state is None:
        if stepper.combines and old.iteration > 0 and parallel.world().root:
            warn(f"--resume: {out} holds no stepper history (group 'stepper'); the Anderson "
                 f"stepper starts afresh from iteration {old.iteration}")
        return
    try:
        stepper.restore(state)
    except (KeyError, ValueError, IndexError, TypeError) as e:
        stepper.reset()
        if parallel.world().root:
            warn(f"--resume: the stepper history in {out} is unreadable ({type(e).__name__}: "
                 f"{e}); the stepper starts afresh from iteration {old.iteration}")


def _finish(su: Setup, sc: Scene, loop, run: _Run, out):
    """The final state (energies after the last update), written; a result that cannot be
    right (non-finite, a barrier <= 0) is never a converged file."""
    pa, st, step, converged = sc.path, loop.st, loop.step, loop.converged
    final = _evaluated(st, step.residual if step else np.nan, step.climbing if step else False)
    res = _state(su, sc, st, final, loop.hist, run.ends, converged, loop.ref if loop.ref else 1.0,
                 None if converged else loop.stepper, step_scale=run.f,
                 plan=scaled(run.sc, run.plan, run.f)[1])
    res.phase = "final"
    finite = all(np.all(np.isfinite(np.asarray(a, dtype=float)))
                 for a in (res.energy, res.vmax, res.mass, res.momentum))
    if not finite:
        _write(out, loop.good)
        raise PathDiverged(f"the string has non-finite energies or velocities after iteration "
                           f"{st.iteration}: lower path.dt = {pa.dt}; last good state "
                           f"(iteration {loop.good.iteration}) kept in {out}")
    loose = {k: r for k, r in run.ends.items() if not r <= pa.tol}
    if converged and loose:
        res.converged = False
        name, r = max(loose.items(), key=lambda kv: kv[1])
        warn(f"the string converged, but endpoint {name} is not stationary (relative residual "
             f"{r:.3g} > path.tol = {pa.tol}): written as not converged; lower path.relax_tol = "
             f"{pa.relax_tol} or raise path.relax_max_iter = {pa.relax_max_iter} and run again")
    if converged and not res.barrier > 0:
        # a result that cannot be right is never a converged file
        res.converged = False
        why = ("the kinetic energy of the steady flow at III exceeds the nucleation barrier, "
               "so the recipe's H has no maximum above H_III (README, Shear flow: lower shear.c)"
               if sc.shear is not None else
               "H falls from endpoint A, which is then not a metastable state of this "
               "discretization")
        warn(f"the converged string has barrier {res.barrier:.3g} <= 0: {why}; written as "
              f"not converged")
    _write(out, res)
    if not converged:
        warn(_not_converged(sc, loop, res))
    return res


def _not_converged(sc: Scene, loop, res) -> str:
    """Why the run stopped unconverged, and what to change (one line)."""
    from pyworkflow.path import loop as L

    pa, it = sc.path, loop.st.iteration
    if loop.stalled and res.residual < pa.tol:
        if loop.stalled == "not moved":
            what = (f"the string did not move from its initial state (largest mass displacement "
                    f"{loop.moved:.2g} of |M_B - M_A|, below {L.MOVED_MIN:g})")
        else:
            what = (f"its barrier still drifts ({loop.drift:.2g} of its change so far would "
                    f"follow at the present rate, above {L.DRIFT_MAX:g})")
        return (f"not converged after {it} iterations: the relative residual {res.residual:.2e} "
                f"is below path.tol = {pa.tol}, but {what}: the momenta settle much faster than "
                f"the masses move (fluid.eta = {list(sc.fluid.eta)}, path.dt = {pa.dt:.4g}); "
                f"raise path.max_iter = {pa.max_iter} and continue with --resume, or lower "
                f"fluid.eta")
    return (f"not converged after {it} iterations (relative residual {res.residual:.2e} > "
            f"path.tol = {pa.tol}); resume with --resume")
