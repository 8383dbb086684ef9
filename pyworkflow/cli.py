"""Command line: ``python -m pyworkflow [--debug] SUBCOMMAND ...``.

* ``path SCENE.toml -o OUT.h5 [--resume] [--max-iter N] [--quiet] [--report [DIR]]``: minimum
  action path (``--report``: then its figures, as ``report``);
* ``report OUT.h5 [-o DIR]``: figures of a path file (snapshots, H and max|v| along it);
* ``check SCENE.toml``: validate a scene file for the path and print what it sets up,
  with the memory and time estimates;
* ``dynamics SCENE.toml [-o OUTDIR] [--steps N] [--quiet]``: particle dynamics of a scene
  (trajectory.lammpstrj and summary.h5 in OUTDIR, default ./dynamics-NAME);
* ``action OUT.h5 [-o OUT.json]``: Freidlin-Wentzell action of a path file against its
  barrier, and the residual of the recipe's adjoint flow at endpoint A
  (:mod:`pyworkflow.path.action`); a file of the relaxed endpoints only is refused, an
  unconverged one gives a warning and exit 2.
* ``continuum SCENE.toml [-o OUT.json] [--points-per-width P] [--images K]``: the
  continuum reference of the scene's physics (:mod:`pyworkflow.continuum.solver`): barrier,
  F_uniform, F_droplet, F_saddle, grid, wall time;
* ``refine SCENE.toml [-o OUT.json] [--factors R ...] [--order P] [--relax-tol T] [--resume]``:
  the path at two to four resolutions (their path files kept in OUT.levels/, or
  ./refine-NAME.levels/ without -o; ``--resume`` continues from them) and the
  Richardson-extrapolated barrier, droplet depth H_B - H_A and reverse barrier
  H_TS - H_B with error estimates, against the continuum values
  (:mod:`pyworkflow.path.refine`).

Exit codes: 0 done; 1 bad input (one line ``error: ...`` naming the key, file or
option; also an unusable command line, an output another run holds
(:mod:`pyworkflow.io.lock`), a write that failed: the file keeps its previous content,
:mod:`pyworkflow.io.atomic`); 2 not converged, or interrupted by SIGINT /
SIGTERM after writing a checkpoint (continue with ``--resume``); 3 blew up (the
message names the setting to change); 4 internal error (a bug: rerun with
``--debug`` and report the traceback).  ``--debug`` (anywhere on the line) prints
the traceback of any error, the exit code stays the same.  Under ``mpirun`` an error or
a signal on any rank ends every rank with that exit code and one message, printed by
rank 0 (``[MPI rank R]`` at its end when it came from rank R); a rank whose error the
others cannot hear of in time prints it itself and ends the run with ``MPI_Abort``
(:mod:`pyworkflow.runtime.parallel`).  Progress bars are drawn
only on a terminal; in a log a status line is written every
``PYWORKFLOW_STATUS_EVERY`` seconds (default 60).  ``--quiet`` hides progress,
never warnings.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shlex
import sys
import traceback

EXIT_OK, EXIT_INPUT, EXIT_NOT_CONVERGED, EXIT_BLEW_UP, EXIT_INTERNAL = 0, 1, 2, 3, 4


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as exit 1 (bad input) and a one-line message."""

    def error(self, message):
        raise _UsageError(f"{message} (see {self.prog} --help)")


def _warn(msg):
    print(f"warning: {msg}", file=sys.stderr, flush=True)


def _positive(name, value):
    from pyworkflow.errors import UserError

    if value is not None and value < 1:
        raise UserError(f"{name} must be >= 1, got {value}")
    return value


def _path(a):
    from pyworkflow.config import scene as S

    _positive("--max-iter", a.max_iter)
    sc = S.load(a.scene)
    if a.method is not None:
        import dataclasses

        sc = S.validate(dataclasses.replace(sc, path=dataclasses.replace(sc.path, method=a.method)))
    S.check_path(sc)  # physics first: a refused scene never imports LAMMPS
    from pyworkflow.path.methods import runner, summary

    from pyworkflow.io import lock
    from pyworkflow.path.driver import check_output

    a._resume_cmd = shlex.join(["python", "-m", "pyworkflow", "path", a.scene, "-o", a.output]
                               + (["--method", a.method] if a.method else []) + ["--resume"])
    check_output(a.output, a.resume, sc)
    if a.report is not None:  # the figures' folder is checked before anything runs
        _outdir(a.report or os.path.dirname(os.path.abspath(a.output)), "--report")
    from pyworkflow.config import resources
    from pyworkflow.io import atomic

    from pyworkflow.errors import UserError
    from pyworkflow.runtime.parallel import world

    err = None
    if world().root:  # (rank 0 writes the file; under mpirun it alone reserves its space)
        size = 8 * sc.path.images * resources.estimate(sc).particles * (1 + sc.dimension)
        # a checkpoint and its atomic replacement side by side (one more beside an
        # existing file): so the last write, the result's, has room when the first had
        copies = 1 if os.path.exists(a.output) else 2
        try:
            atomic.require_space(os.path.dirname(os.path.abspath(a.output)),
                                 copies * (size + size // 16 + atomic.MARGIN),
                                 f"the path file {a.output} and its next checkpoint"
                                 if copies == 2 else f"the path file {a.output}")
        except UserError as e:
            err = str(e)
    err = world().bcast(err)
    if err is not None:
        raise UserError(err)
    with lock.hold(a.output):  # one run per output file
        res = runner(sc.path.method)(sc, a.output, resume=a.resume, quiet=a.quiet,
                                     max_iter=a.max_iter)
    print(summary(res, sc, a.output))
    if a.report is not None and world().root:
        from pyworkflow.report.figures import report

        for f in report(a.output, a.report or None):
            print(f)
    return EXIT_OK if res.converged else EXIT_NOT_CONVERGED


def _outdir(path, what="-o"):
    """An output folder that exists or can be made, and is writable (UserError)."""
    import tempfile

    from pyworkflow.errors import UserError

    if os.path.exists(path) and not os.path.isdir(path):
        raise UserError(f"{what} {path} exists and is not a folder")
    try:
        os.makedirs(path, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".pyworkflow-probe-")
        os.close(fd)
        os.remove(probe)
    except OSError as e:
        raise UserError(f"cannot write in the output folder {path}: {e.strerror or e}") from None


@contextlib.contextmanager
def _made_folder(path, what="-o"):
    """:func:`_outdir` for the block; the folders it made are removed again, if they are
    still empty, when the block raises (a refused or failed run leaves no empty folder)."""
    made, p = [], os.path.abspath(path)
    while not os.path.exists(p):
        made.append(p)
        p = os.path.dirname(p)
    _outdir(path, what)
    try:
        yield path
    except BaseException:
        for d in made:  # deepest first
            try:
                os.rmdir(d)
            except OSError:
                break
        raise


def _report(a):
    from pyworkflow.io import pathfile
    from pyworkflow.report.figures import report

    pathfile.read_checked(a.pathfile)
    if a.outdir is not None:
        _outdir(a.outdir)
    else:
        _outdir(os.path.dirname(os.path.abspath(a.pathfile)), "the folder of")
    files = report(a.pathfile, a.outdir)
    for f in files:
        print(f)
    return EXIT_OK


def _action(a):
    import numpy as np

    from pyworkflow.io import atomic, pathfile
    from pyworkflow.config import scene as S
    from pyworkflow.errors import PathFileError
    from pyworkflow.path.action import endpoint_residuals, path_action
    from pyworkflow.path.driver import setup

    st = pathfile.read_checked(a.pathfile)
    if a.output:
        atomic.check_file_output(a.output)
    if st.phase == "relaxed" or (st.iteration == 0 and not st.history["residual"]):
        raise PathFileError(f"{a.pathfile} holds only the relaxed endpoints (phase \"relaxed\", "
                            f"the string not iterated yet): it is no path to take the action of; "
                            f"continue it with path --resume")
    sc = S.parse(st.scene)
    su = setup(sc)
    try:
        act = path_action(su.flow, st.mass, st.momentum, st.saddle_index)
        down, adj = endpoint_residuals(su.flow, st.mass[0], st.momentum[0])
        fr, *parts = su.flow.evaluate(st.mass, st.momentum)
        sign = np.where(np.arange(len(st.mass)) < st.saddle_index, -1.0, 1.0)
        bmax = float(su.flow.norm(*su.flow.combine(*parts, sign)).max())
    finally:
        su.close()
    ratio = act.S_uphill / st.barrier if st.barrier > 0 else float("nan")
    print(f"{sc.name}: barrier {st.barrier:.6g}; Freidlin-Wentzell action of the path: uphill "
          f"{act.S_uphill:.6g} ({ratio:.3f} x barrier), identity sum v.Rv dt {act.S_identity_uphill:.6g}, "
          f"downhill {act.S_downhill:.3g} (energy, lj units; rate exponent S/kT)")
    print(f"endpoint A: |b| downhill {down:.3g}, adjoint {adj:.3g} = {adj / bmax:.3g} of the largest "
          f"rate along the path (0 for a gradient system); segments at the geometric duration: "
          f"{act.geometric}")
    if st.method == "gmam":
        print(f"minimum action path (gmam): its own discrete action S {st.action:.6g} over time "
              f"{st.time[-1]:.4g} (the mass equation exact), the string's path "
              f"{st.mam['action_string']:.6g}, quasi-potential to image {st.mam['crossing']} "
              f"{st.mam['quasi_potential']:.6g}, {st.iteration} rounds")
    if not st.converged and st.method == "gmam":
        _warn(f"{a.pathfile} is not converged ({st.iteration} rounds of the minimum action "
              f"method): continue it with path --method gmam --resume")
    elif not st.converged:
        _warn(f"{a.pathfile} is not converged (phase {st.phase or 'unknown'!r}, iteration "
              f"{st.iteration}, relative residual {st.residual:.3g} > path.tol = "
              f"{sc.path.tol}): this is the action of an unconverged string, not of the minimum "
              f"action path; continue it with path --resume")
    if a.output:
        d = act.summary()
        d.update(barrier=st.barrier, endpoint_A_downhill=down, endpoint_A_adjoint=adj, max_rate=bmax,
                 pathfile=str(a.pathfile), converged=bool(st.converged), iteration=int(st.iteration))
        atomic.write_json(a.output, d, what="the action")
        print(a.output)
    return EXIT_OK if st.converged else EXIT_NOT_CONVERGED


def _check(a):
    from pyworkflow.config import resources
    from pyworkflow.config import scene as S

    sc = S.load(a.scene)
    fl, pa = sc.fluid, sc.particles
    est = resources.estimate(sc)
    print(f"{sc.name}: {sc.dimension}D box {sc.box}, {est.particles} particles "
          f"({pa.lattice}, spacing {pa.spacing}, sigma {pa.sigma}, "
          f"cutoff {pa.rc:.6g}, {pa.kernel} kernel)")
    params = ", ".join(f"{k} {v:g}" for k, v in fl.free_energy.params.items())
    print(f"fluid: {fl.model} ({params}), rho_v {fl.rho_v:.6g}, rho_l {fl.rho_l:.6g}, kappa {fl.kappa}, "
          f"rho_mean {fl.rho_mean} (spinodal {fl.spinodal[0]:.4g}), width {fl.width:.4g}, "
          f"tension {fl.tension:.4g}")
    for w in S.advice(sc):
        _warn(w)
    S.check_path(sc)
    patterned = sc.wall is not None and sc.wall.pattern is not None
    if patterned:
        win = None  # the wetting transition: no droplet
    elif sc.wall is not None:  # the nucleus on the wall: half of the mirror picture's
        from pyworkflow.physics.walls import mirrored

        win = S.droplet_window(mirrored(sc))
    else:
        win = S.droplet_window(sc)
    from pyworkflow.config.plan import resolve

    plan = resolve(sc)
    if sc.wall is not None:
        from pyworkflow.path.setup import wall_plan

        plan = wall_plan(plan, sc)
    where = "the mirror picture of this box" if sc.wall is not None else "this box"
    if win is not None:
        print(f"droplet (classical nucleation in {where}): critical radius {win['R_star']:.3g}, "
              f"stable radius {win['R_B']:.3g}, initial radius {plan.droplet_radius:.3g}")
    print("plan (every automatic choice; the path file stores it as attribute 'plan'):")
    for line in plan.lines():
        print(f"  {line}")
    if plan.engine == "array":
        from pyworkflow.arrays.engine import describe_device

        print(f"engine: {describe_device(sc.path.device)}")
    from pyworkflow.fixedpos.timestep import SAFETY_WAVE, wave_limit

    if plan.dt is None:
        print(f"pseudo-time step: path.dt = \"auto\", at most {SAFETY_WAVE * wave_limit(fl):.4g} "
              f"({SAFETY_WAVE:g} x the limit {wave_limit(fl):.4g} of long sound waves); the run "
              f"measures the fastest modes and says the step")
    else:
        print(f"pseudo-time step: path.dt = {sc.path.dt} (the sound-wave limit is "
              f"{wave_limit(fl):.4g})")
    avail = resources.available_bytes()
    print(f"estimate: {est.describe()}; {est.seconds_per_iteration:.3g} s per string iteration "
          f"(up to {est.seconds_per_iteration * sc.path.max_iter / 60:.3g} min for "
          f"path.max_iter = {sc.path.max_iter}); memory available now: "
          f"{resources.gb(avail) if avail is not None else 'unknown'}")
    if sc.shear is not None:
        sh = sc.shear
        print(f"shear: fix shear/forcing c {sh.c} nx {sh.nx} eps1 {sh.eps1} eps2 {sh.eps2}; "
              f"the path runs from the sheared vapor III to the sheared droplet IV "
              f"(README, Shear flow)")
    if sc.wall is not None:
        _print_wall(sc, plan)
    resources.require(sc)
    print("ok")
    return EXIT_OK


def _print_wall(sc, plan):
    """The wall lines of ``check``: geometry, wall atoms, eps_w and the continuum's angle."""
    from pyworkflow.physics import walls as WL

    w, a = sc.wall, WL.axis(sc)
    L, t = sc.box[a], WL.thickness(sc)
    ns = len(WL.solid_positions(sc))
    lb = " x ".join(f"{v:g}" for v in WL.lammps_box(sc))
    head = f"wall: normal {w.normal}, walls at {w.normal} = 0 and {L:g} (not periodic for the fluid); "
    if WL.is_mirror(sc):
        print(head + f"mirror model: {WL.rows(sc)} rows of mirror images ({ns} atoms of type "
              f"{WL.SOLID_TYPE}, 'pair_coeff {WL.SOLID_TYPE} {WL.SOLID_TYPE} solid mirror', their "
              f"partners' masses), one slab in the periodic LAMMPS box {lb}")
        knob = f"the wetting potential eps_w v(distance / {WL.field_range(sc):g}) per unit mass"
    else:
        print(head + f"solid model: {WL.rows(sc)} rows (thickness {t:g}"
              f"{', auto: ceil(cutoff/spacing) rows' if w.thickness == 'auto' else ''}), "
              f"{ns} atoms of type {WL.SOLID_TYPE}, density rho_s {WL.solid_density(sc):g} "
              f"(mass {WL.solid_masses(sc)[0]:g} each), one slab in the periodic LAMMPS box {lb}")
        knob = f"pair_coeff 1 {WL.SOLID_TYPE} wall eps_w"
    src = (f"eps_w = {plan.wall_eps:.6g} (set in the scene; {knob})"
           if w.eps_w is not None else
           f"contact_angle {w.contact_angle:g} -> eps_w = {plan.wall_eps:.6g} "
           f"({knob}; the continuum's Young map of this fluid and wall)")
    note = ("the particles converge to it under refinement, README \"Walls\"" if WL.is_mirror(sc)
            else "the particle wall: a few degrees more, README \"Walls\"")
    ends = ("the Cassie state (vapor in the grooves, a liquid film above them) and the Wenzel "
            "state (the grooves filled)" if w.pattern is not None else
            "uniform vapor between the walls, a sessile droplet on the lower wall")
    print(f"wall: {src}, which realizes {plan.wall_angle:.4f} degrees in the continuum "
          f"({note}); endpoints: {ends}")
    if w.pattern is not None:
        import math

        from pyworkflow.physics import pattern as PT

        p = w.pattern
        what = (f"grooves of width {p.width:g}" if p.kind == "grooves" else f"pillars of width {p.width:g}")
        nb = len(PT.block_sites(sc))
        top_c, top_w = PT.film_levels(sc)
        cos = math.cos(math.radians(plan.wall_angle))
        sides, men = PT.sharp_areas(sc)
        g = sc.fluid.tension
        print(f"pattern: {what}, depth {p.depth:g}, period {p.period:g} on the lower wall; "
              f"{nb} solid sites within the cutoff of its faces hold mirror images (type "
              f"{WL.SOLID_TYPE}): every face is a mirror wall with the wall's potential, so "
              f"the wall's contact angle")
        print(f"pattern: the film ends at {w.normal} = {top_c:.3g} (Cassie) and {top_w:.3g} "
              f"(Wenzel); sharp-interface estimates (gamma_lv {sc.fluid.tension:.4g}, the "
              f"solid's sides {sides:g} per unit depth, the meniscus {men:g}): barrier slope "
              f"against the depth -gamma cos(theta) x sides = {-g * cos * sides:.4g}, H_Wenzel - "
              f"H_Cassie = {-g * (p.depth * cos * sides + men):.4g} (README \"Walls\")")


def _mirror_walls_only(sc, command):
    """``command`` handles mirror walls (``wall.model = "mirror"``) but not the solid model:
    a one-line error (exit 1) for the latter."""
    if sc.wall is not None and sc.wall.model != "mirror":
        from pyworkflow.errors import SceneError

        raise SceneError(f"'wall.model' = \"{sc.wall.model}\": `{command}` handles the mirror wall "
                         f"only (wall.model = \"mirror\", the default; its continuum is the "
                         f"project's functional with the wall's potential)")


def _no_pattern(sc, command, hint=""):
    """``command`` has no continuum for a patterned wall (``[wall.pattern]``): a one-line
    error (exit 1)."""
    if sc.wall is not None and sc.wall.pattern is not None:
        from pyworkflow.errors import SceneError

        raise SceneError(f"'wall.pattern': `{command}` has no continuum reference for a patterned "
                         f"wall yet (the spectral solver holds flat mirror walls only){hint}")


def _no_wall(sc, command):
    """``command`` does not handle a [wall] table yet: a one-line error (exit 1)."""
    if sc.wall is not None:
        from pyworkflow.errors import SceneError

        raise SceneError(f"'wall': `{command}` does not handle a scene with a [wall] table yet "
                         f"(`path`, `check` and `report` do)")


def _dynamics(a):
    from pyworkflow.config import resources
    from pyworkflow.config import scene as S
    from pyworkflow.dynamics.run import run_dynamics

    from pyworkflow.io import atomic, lock

    _positive("--steps", a.steps)
    sc = S.load(a.scene)
    _no_wall(sc, "dynamics")
    out = a.outdir or f"dynamics-{atomic.safe_name(sc.name)}"
    resources.require(sc, images=1, what="dynamics")
    with _made_folder(out), lock.hold(out):  # one run per output folder
        res = run_dynamics(sc, out, steps=a.steps, quiet=a.quiet)
    if res.rank != 0:
        return EXIT_OK
    th = res.thermo
    print(f"{sc.name}: {int(th['step'][-1])} steps of dt {sc.dynamics.dt} "
          f"({'noise kT ' + repr(sc.fluid.kT) if sc.fluid.kT > 0 else 'deterministic'}"
          f"{', shear' if sc.shear is not None else ''}), pe {th['pe'][0]:.8g} -> "
          f"{th['pe'][-1]:.8g}, ke {th['ke'][-1]:.4g} (lj units), {res.wall_time:.1f} s "
          f"-> {res.trajectory}, {res.summary}")
    return EXIT_OK


def _json_out(path):
    """An output JSON file that can be written (UserError otherwise), before computing."""
    from pyworkflow.io import atomic

    atomic.check_file_output(path)


def _finite(name, value, low=None, high=None, what=""):
    """A finite number within [low, high] (UserError naming the option otherwise)."""
    import math

    from pyworkflow.errors import UserError

    ok = value is not None and math.isfinite(value) and (low is None or value >= low) and (
        high is None or value <= high)
    if not ok:
        rng = (f"between {low:g} and {high:g}" if low is not None and high is not None
               else f">= {low:g}" if low is not None else f"<= {high:g}")
        raise UserError(f"{name} must be a finite number {rng}{what}, got {value}")
    return value


def _continuum(a):
    from pyworkflow.continuum import solver as C
    from pyworkflow.io import atomic
    from pyworkflow.config import scene as S

    if a.images < C.MIN_IMAGES:
        from pyworkflow.errors import UserError

        raise UserError(f"--images must be >= {C.MIN_IMAGES} (the endpoints and at least one "
                        f"interior image to climb to the saddle), got {a.images}")
    _finite("--points-per-width", a.points_per_width, C.MIN_POINTS_PER_WIDTH,
            what=" (grid points per interface half-width; default 4)")
    sc = S.load(a.scene)
    _mirror_walls_only(sc, "continuum")
    _no_pattern(sc, "continuum", "; the particles' barriers are checked against the sharp-interface "
                "slope, analysis/study_wall_grooves.py")
    S.check_path(sc)
    if a.output:
        _json_out(a.output)
    C.require_memory(sc, a.points_per_width, a.images)
    out = C.scene_reference(sc, points_per_width=a.points_per_width, images=a.images)
    print(f"{sc.name}: continuum barrier {out['barrier']:.10g} (F_saddle - F_uniform, energy, lj "
          f"units); F_uniform {out['F_uniform']:.10g}, F_droplet {out['F_droplet']:.10g}, "
          f"F_saddle {out['F_saddle']:.10g}; grid {'x'.join(map(str, out['grid']['shape']))}, "
          f"grid error {out.get('grid_error', float('nan')):.1e}; saddle index "
          f"{out['saddle_index']}, {out['wall_time_total']:.1f} s")
    if sc.wall is not None:
        from pyworkflow.physics.walls import axis

        print(f"{sc.name}: walls at {sc.wall.normal} = 0 and {sc.box[axis(sc)]:g}, contact angle "
              f"{out['wall']['contact_angle']:.4f} degrees (eps_w {out['wall']['eps_w']:.6g}); the "
              f"homogeneous barrier of the doubled periodic box {out['homogeneous_barrier']:.10g}, "
              f"ratio {out['ratio']:.6g} (classical nucleation f(theta) = {out['cnt_factor']:.6g})")
    if a.output:
        atomic.write_json(a.output, out, what="the continuum reference")
        print(a.output)
    return EXIT_OK


def _refine(a):
    from pyworkflow.path import refine as RF
    from pyworkflow.config import scene as S
    from pyworkflow.errors import UserError
    from pyworkflow.io import atomic, lock

    _positive("--max-iter", a.max_iter)
    RF.check_order(a.order)
    if a.relax_tol is not None and not 0 < a.relax_tol < 1:
        raise UserError(f"--relax-tol must lie between 0 and 1, got {a.relax_tol}")
    factors = a.factors
    if factors is not None and not 2 <= len(factors) <= 4:
        raise UserError(f"--factors takes two to four refinement factors, got {len(factors)}")
    for f in factors or ():
        if not (math.isfinite(f) and f > 0):
            raise UserError(f"--factors takes finite refinement factors > 0, got {f}")
    sc = S.load(a.scene)
    _mirror_walls_only(sc, "refine")
    if not a.no_continuum:
        _no_pattern(sc, "refine", ": add --no-continuum for the particle levels and their "
                    "extrapolation")
    S.check_path(sc)
    if a.output:
        _json_out(a.output)
    for f in factors or RF.default_factors(sc):
        RF.level_scene(sc, f)  # every level fits the box: fail before making any folder
    levels = RF.levels_folder(a.output, sc)
    if os.path.exists(levels) and not os.path.isdir(levels):
        raise UserError(f"the levels folder {levels} of refine exists and is not a folder")
    cmd = ["python", "-m", "pyworkflow", "refine", a.scene]
    if a.output:
        cmd += ["-o", a.output]
    for k in ("factors", "order", "max_iter", "relax_tol"):
        v = getattr(a, k)
        if v is not None:
            cmd += [f"--{k.replace('_', '-')}", *map(repr, v if isinstance(v, list) else [v])]
    a._resume_cmd = shlex.join(cmd + (["--no-continuum"] if a.no_continuum else []) + ["--resume"])

    def show(lv):
        print(f"  spacing {lv.spacing:.6g} (x{lv.factor:g}, sigma {lv.sigma:.6g}, {lv.particles} "
              f"particles): barrier {lv.barrier:.6g}, droplet depth {lv.droplet_depth:.6g}, reverse "
              f"barrier {lv.reverse_barrier:.6g}, {lv.iterations} iterations, converged "
              f"{lv.converged}, {lv.wall_time:.1f} s", flush=True)

    with _made_folder(levels, "the levels folder"), lock.hold(levels):  # one refinement per folder
        res = RF.refine(sc, factors=factors, order=a.order, continuum=not a.no_continuum,
                        quiet=a.quiet, max_iter=a.max_iter, progress=show, workdir=levels,
                        relax_tol="auto" if a.relax_tol is None else a.relax_tol,
                        resume=a.resume)
    manual = a.order is not None
    for q, label in (("barrier", "barrier"), ("droplet_depth", "droplet depth"),
                     ("reverse_barrier", "reverse barrier")):
        r = res[q]
        how = "observed" if r["order_observed"] is not None and not manual else "assumed"
        print(f"{sc.name}: extrapolated {label} {r['extrapolated']:.6g} +- {r['error_estimate']:.2g} "
              f"(Richardson, order {r['order']:.3g}, {how}; energy, lj units)"
              + (f", {res['wall_time']:.1f} s" if q == "barrier" else ""))
    if "continuum" in res:
        for q, label in (("barrier", "barrier"), ("droplet_depth", "droplet depth"),
                         ("reverse_barrier", "reverse barrier")):
            r = res[q]
            fin = res["levels"][-1]["error" if q == "barrier" else f"error_{q}"]
            print(f"continuum {label} {r['continuum']:.6g}: error of the finest level "
                  f"{fin:+.3%}, of the extrapolation {r['error_extrapolated']:+.3%}")
    for w in res["warnings"]:
        _warn(w)
    res["levels_folder"] = levels
    print(f"levels (path files) kept in {levels}")
    if a.output:
        atomic.write_json(a.output, res, what="the refinement")
        print(a.output)
    return EXIT_OK if all(lv["converged"] for lv in res["levels"]) else EXIT_NOT_CONVERGED


def _parser():
    p = _Parser(prog="python -m pyworkflow", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true", help="show the traceback of any error")
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("path", help="compute the minimum action path of a scene")
    q.add_argument("scene")
    q.add_argument("-o", "--output", required=True, help="path file (HDF5)")
    q.add_argument("--resume", action="store_true", help="continue from the checkpoint in OUTPUT")
    q.add_argument("--max-iter", type=int, default=None,
                   help="override path.max_iter (with --method gmam: path.gmam_rounds)")
    q.add_argument("--method", choices=["string", "gmam"], default=None,
                   help="override path.method: the string (the seed's recipe) or the minimum "
                        "action path (gmam, from the string's path)")
    q.add_argument("--quiet", action="store_true", help="no progress (warnings are still shown)")
    q.add_argument("--report", nargs="?", const="", default=None, metavar="DIR",
                   help="then draw the path's figures (`report`) into DIR (default: beside OUTPUT)")
    q.set_defaults(func=_path)
    r = sub.add_parser("report", help="figures of a path file")
    r.add_argument("pathfile")
    r.add_argument("-o", "--outdir", default=None, help="folder for the figures (default: beside the file)")
    r.set_defaults(func=_report)
    c = sub.add_parser("check", help="validate a scene file, estimate memory and time")
    c.add_argument("scene")
    c.set_defaults(func=_check)
    y = sub.add_parser("dynamics", help="particle dynamics of a scene (trajectory + summary)")
    y.add_argument("scene")
    y.add_argument("-o", "--outdir", default=None,
                   help="output folder (default: ./dynamics-NAME)")
    y.add_argument("--steps", type=int, default=None, help="override dynamics.steps")
    y.add_argument("--quiet", action="store_true", help="no progress (warnings are still shown)")
    y.set_defaults(func=_dynamics)
    w = sub.add_parser("action", help="Freidlin-Wentzell action of a path file")
    w.add_argument("pathfile")
    w.add_argument("-o", "--output", default=None, help="write the per-segment numbers (JSON)")
    w.set_defaults(func=_action)
    k = sub.add_parser("continuum", help="continuum reference of a scene's physics (JSON)")
    k.add_argument("scene")
    k.add_argument("-o", "--output", default=None, help="JSON file")
    k.add_argument("--points-per-width", type=float, default=4.0,
                   help="grid points per interface half-width (default 4)")
    k.add_argument("--images", type=int, default=16, help="images of the continuum string")
    k.set_defaults(func=_continuum)
    f = sub.add_parser("refine", help="barrier extrapolated over particle resolutions")
    f.add_argument("scene")
    f.add_argument("-o", "--output", default=None, help="JSON file")
    f.add_argument("--factors", type=float, nargs="+", default=None,
                   help="refinement factors of the spacing (default: 1 and the smallest of "
                        "1.25, 4/3, 1.5, 5/3, 2 that fits the box)")
    f.add_argument("--order", type=float, default=None,
                   help="assumed order (default: observed with three levels, else 2)")
    f.add_argument("--max-iter", type=int, default=None, help="override path.max_iter")
    f.add_argument("--relax-tol", type=float, default=None,
                   help="path.relax_tol of every level when larger than the scene's (default: 1e-3 where "
                        "the endpoints are minimized, the scene's where the flow relaxes them)")
    f.add_argument("--no-continuum", action="store_true", help="skip the continuum reference")
    f.add_argument("--resume", action="store_true",
                   help="continue from the levels kept in OUTPUT.levels (or refine-NAME.levels)")
    f.add_argument("--quiet", action="store_true", help="no progress (warnings are still shown)")
    f.set_defaults(func=_refine)
    return p


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [x for x in argv if x != "--debug"]
    from pyworkflow.io import provenance
    from pyworkflow.errors import BlewUp, Interrupted, UserError, WriteFailed

    provenance.set_command(argv)
    from pyworkflow.runtime.parallel import launched_size

    if launched_size() > 1:
        # under mpirun: every rank computes, rank 0 alone prints (and writes files)
        from pyworkflow.runtime.parallel import world

        if not world().root:
            sys.stdout = sys.stderr = open(os.devnull, "w")
    try:
        a = _parser().parse_args(argv)
    except _UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT

    from pyworkflow.errors import PeerStopped
    from pyworkflow.runtime.parallel import world

    def fail(msg, code, e=None):
        if debug:
            traceback.print_exc()
        rank = getattr(e, "mpi_rank", 0)
        if rank:  # an error of another rank, raised here by the agreed check
            msg = f"{msg} [MPI rank {rank}]"
        # a rank whose LAMMPS failed alone: the others wait inside LAMMPS, never to return
        return ctx.finish(code, msg, e, grace=0.0 if getattr(e, "peers_stuck", False) else None)

    ctx = world() if launched_size() > 1 else None
    if ctx is None:
        from pyworkflow.runtime.parallel import SERIAL as ctx
    from pyworkflow.runtime.interrupt import SignalGuard

    try:
        # SIGTERM as SIGINT (exit 2) from here on; commands refine it.  Under mpirun a
        # signal is only recorded here, and every rank takes it at the same agreed check
        with SignalGuard(defer=launched_size() > 1):
            code = a.func(a)
        return ctx.finish(code)
    except UserError as e:
        hint = getattr(a, "_resume_cmd", None)
        more = f" ({hint})" if hint and isinstance(e, WriteFailed) and "--resume" in str(e) else ""
        return fail(f"error: {e}{more}", EXIT_INPUT, e)
    except (BlewUp, FloatingPointError) as e:
        return fail(f"error: {e}", EXIT_BLEW_UP, e)
    except Interrupted as e:
        hint = getattr(a, "_resume_cmd", None)
        more = f" ({hint})" if hint and "--resume" in str(e) else ""
        return fail(f"{e}{more}", EXIT_NOT_CONVERGED, e)
    except PeerStopped as e:  # rank 0 prints the other rank's message
        return fail(f"error: {e}", EXIT_INTERNAL, e)
    except KeyboardInterrupt as e:
        return fail("interrupted", EXIT_NOT_CONVERGED, e)
    except OSError as e:  # a file the user named or the disk (permissions, full)
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        return fail(f"error:{where} {e.strerror or e}", EXIT_INPUT, e)
    except Exception as e:  # a bug: one line, the traceback with --debug
        return fail(f"internal error: {type(e).__name__}: {e} (rerun with --debug for the "
                    f"traceback and report it)", EXIT_INTERNAL, e)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
