"""Richardson extrapolation of the barrier, the droplet's depth and the reverse barrier
over particle resolutions.

``python -m pyworkflow refine SCENE.toml`` runs the path of the scene at two to four
spacings h_i = h_0 / r_i (the refinement factors r_i, default 1 and the smallest of
1.25, 4/3, 1.5, 5/3, 2 that fits the box), with the
kernel width, the cutoff and the quadrature fixed relative to the spacing (sigma/h,
rc/h, points per spacing as in the scene), so that the discrete problem tends to the
continuum one as h -> 0.  Numeric pseudo-time steps (``path.dt``, ``path.relax_dt``)
are scaled with (h/h_0)^2, the viscous stability limit of the explicit iteration.
``path.relax_tol`` is loosened to 1e-3 where the endpoints are minima of F_h
(the plan's ``relax_stepper`` = "minimize", every unforced scene with the chemical force) and
kept where they are relaxed by the flow; see :func:`refine` for the measured
sensitivity of the depth to it (``--relax-tol`` sets it for every level).

Three numbers per level, H = F_h (+ forcing energy + kinetic energy) of the path file:

* ``barrier`` = H_TS - H_A (nucleation);
* ``droplet_depth`` = H_B - H_A (the droplet's free energy below the uniform vapor,
  negative when the droplet is the stable state);
* ``reverse_barrier`` = H_TS - H_B (the droplet's evaporation) = barrier - depth.

For each of them, with values B_i:

* the observed order p = ln((B_1 - B_2)/(B_2 - B_3)) / ln(r) (three levels in a
  constant ratio r; unequal ratios are solved for p numerically), otherwise the
  assumed order (``order``, default 2: the kernel's smoothing of the free energy is
  O(sigma^2) = O(h^2), measured 2.0-2.4 on the shipped 2D scenes);
* the extrapolated value B_inf = B_n + (B_n - B_{n-1}) / ((h_{n-1}/h_n)^p - 1) from
  the two finest levels;
* an error estimate: with three levels, the largest of |B_inf - B_inf'| (B_inf' from
  the coarser pair with the same p) and |B_inf(p) - B_inf(p_assumed)|; with two levels
  the spread of B_inf over p in [p - 0.5, p + 0.5] (the order is not measured, so its
  uncertainty is the error bar);
* the continuum value of the same box, fluid and mean density
  (:mod:`pyworkflow.continuum.solver`: F_saddle - F_uniform, F_droplet - F_uniform,
  F_saddle - F_droplet), for comparison, and the relative error of each level and of
  B_inf against it.

Each quantity is extrapolated on its own (its own observed order, from the three finest
levels when there are three or more); an observed order outside [1, 4] is reported in
``warnings`` (the levels are then probably not in the asymptotic range).

Units: lj (energy).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from pyworkflow.config import scene as S
from pyworkflow.errors import Interrupted, UserError

DEFAULT_ORDER = 2.0
QUANTITIES = ("barrier", "droplet_depth", "reverse_barrier")  # extrapolated, in this order


# -- scenes at other resolutions ---------------------------------------------------------

def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def to_toml(scene) -> str:
    """TOML text of a validated scene (every key with a value; parse(to_toml(s)) == s)."""
    lines = [f"name = {_toml_value(scene.name)}", f"dimension = {scene.dimension}",
             f"box = {_toml_value(tuple(float(L) for L in scene.box))}"]
    for table in ("fluid", "particles", "path", "shear", "dynamics", "wall"):
        obj = getattr(scene, table)
        if obj is None:
            continue
        lines.append(f"\n[{table}]")
        sub = []
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if v is None:
                continue
            if dataclasses.is_dataclass(v):  # a sub-table: [wall.pattern]
                sub.append((f.name, v))
                continue
            lines.append(f"{f.name} = {_toml_value(v)}")
        for name, v in sub:
            lines.append(f"\n[{table}.{name}]")
            lines.extend(f"{g.name} = {_toml_value(getattr(v, g.name))}"
                         for g in dataclasses.fields(v) if getattr(v, g.name) is not None)
    return "\n".join(lines) + "\n"


def factors_that_fit(scene, candidates=(1.25, 4 / 3, 1.5, 5 / 3, 2.0)):
    """Refinement factors r > 1 for which every box length is a whole number of
    lattice periods at spacing h_0 / r."""
    out = []
    for r in candidates:
        try:
            level_scene(scene, r)
        except UserError:
            continue
        out.append(r)
    return out


def level_scene(scene, factor: float):
    """The scene at spacing h_0 / factor: sigma, cutoff scaled with the spacing, numeric
    dt and relax_dt with its square.  Raises SceneError (naming the factor) when the box
    is not a whole number of lattice periods at the new spacing."""
    if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor > 0):
        raise UserError(f"refinement factor must be a positive number, got {factor!r}")
    sc = S.parse(scene.source) if scene.source else copy.deepcopy(scene)
    p, pa = sc.particles, sc.path
    h0 = p.spacing
    p.spacing = h0 / factor
    p.sigma = p.sigma / factor
    if p.cutoff is not None:
        p.cutoff = p.cutoff / factor
    s2 = (1.0 / factor) ** 2
    if isinstance(pa.dt, (int, float)) and not isinstance(pa.dt, bool):
        pa.dt = pa.dt * s2
    if isinstance(pa.relax_dt, (int, float)) and not isinstance(pa.relax_dt, bool):
        pa.relax_dt = pa.relax_dt * s2
    try:
        S.validate(sc)
        return S.parse(f"# {scene.name} refined by {factor:g} (pyworkflow refine)\n" + to_toml(sc))
    except S.SceneError as e:
        raise S.SceneError(f"refinement factor {factor:g} (spacing {p.spacing:.6g}): {e}") from None


# -- extrapolation ------------------------------------------------------------------------

def observed_order(h, B):
    """Order p of B(h) = B_inf + c h^p through three levels (h decreasing); None when the
    differences do not have one sign (not in the asymptotic range)."""
    from scipy.optimize import brentq

    h = np.asarray(h, float)
    B = np.asarray(B, float)
    d1, d2 = B[0] - B[1], B[1] - B[2]
    if d1 == 0 or d2 == 0 or np.sign(d1) != np.sign(d2):
        return None
    q = d1 / d2

    def g(p):
        return (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - q

    try:
        return float(brentq(g, 0.05, 20.0, xtol=1e-12))
    except ValueError:
        return None


def extrapolate(h_coarse, h_fine, B_coarse, B_fine, p):
    """Richardson: B_fine + (B_fine - B_coarse) / ((h_coarse/h_fine)^p - 1)."""
    return B_fine + (B_fine - B_coarse) / ((h_coarse / h_fine) ** p - 1.0)


def richardson(h, B, order=None, assumed=DEFAULT_ORDER) -> dict:
    """Extrapolated value and error estimate from levels (h_i, B_i), h decreasing.

    Returns dict(extrapolated, order, order_observed (None with two levels or outside
    the asymptotic range), error_estimate, correction (B_inf - B_finest))."""
    h = [float(x) for x in h]
    B = [float(x) for x in B]
    if len(h) < 2:
        raise ValueError("Richardson extrapolation needs two levels or more")
    p_obs = observed_order(h[-3:], B[-3:]) if len(h) >= 3 else None
    p = order if order is not None else (p_obs if p_obs is not None else assumed)
    Binf = extrapolate(h[-2], h[-1], B[-2], B[-1], p)
    if len(h) >= 3:
        other = extrapolate(h[-3], h[-2], B[-3], B[-2], p)
        err = max(abs(Binf - other), abs(Binf - extrapolate(h[-2], h[-1], B[-2], B[-1], assumed)))
    else:
        lo = extrapolate(h[-2], h[-1], B[-2], B[-1], max(p - 0.5, 0.5))
        hi = extrapolate(h[-2], h[-1], B[-2], B[-1], p + 0.5)
        err = max(abs(Binf - lo), abs(Binf - hi))
    return dict(extrapolated=Binf, order=p, order_observed=p_obs, error_estimate=err,
                correction=Binf - B[-1])


# -- the command ---------------------------------------------------------------------------

@dataclass
class Level:
    factor: float
    spacing: float
    sigma: float
    particles: int
    barrier: float  # H_TS - H_A
    droplet_depth: float  # H_B - H_A
    reverse_barrier: float  # H_TS - H_B
    H_A: float
    H_B: float
    H_saddle: float
    converged: bool
    iterations: int
    residual: float
    wall_time: float

    def as_dict(self):
        return dataclasses.asdict(self)


def level_relax_tol(sc, relax_tol="auto"):
    """path.relax_tol of a level: ``relax_tol`` = "auto" gives FAST_RELAX_TOL where the
    endpoints are minimized (the plan's ``relax_stepper`` is "minimize",
    :func:`pyworkflow.config.plan.relax_stepper_of`) and
    the scene's own value where the flow relaxes them; None the scene's; a number that
    number (each only when larger than the scene's)."""
    from pyworkflow.config.choices import RelaxStepper
    from pyworkflow.config.plan import relax_stepper_of

    if relax_tol == "auto":
        minimized = relax_stepper_of(sc)[0] == RelaxStepper.MINIMIZE
        relax_tol = FAST_RELAX_TOL if minimized else None
    if relax_tol is None:
        return sc.path.relax_tol
    return max(float(relax_tol), sc.path.relax_tol)


def level_file(scene, factor, workdir) -> str:
    """The path file of the level ``factor`` in ``workdir``: NAME-rFACTOR.h5 (the scene
    name as one file-name component, :func:`pyworkflow.io.atomic.safe_name`)."""
    from pyworkflow.io.atomic import safe_name

    return os.path.join(os.fspath(workdir), f"{safe_name(scene.name)}-r{factor:g}.h5")


def run_level(scene, factor, workdir, quiet=True, max_iter=None, relax_tol="auto",
              resume=False) -> Level:
    """Path of the scene refined by ``factor`` in ``workdir`` (:func:`level_file`);
    path.relax_tol as :func:`level_relax_tol` gives it.  With ``resume`` an existing
    level file is continued (``run_path(resume=True)``: a checkpoint goes on from its
    iteration; a final file that is converged or has reached the iteration limit is
    taken as it is, without a LAMMPS set-up); without ``resume`` it is computed afresh."""
    from pyworkflow.io import pathfile
    from pyworkflow.path.driver import run_path

    sc = level_scene(scene, factor)
    relax_tol = level_relax_tol(sc, relax_tol)
    if relax_tol > sc.path.relax_tol:
        sc.path.relax_tol = float(relax_tol)
        sc = S.parse(f"# {scene.name} refined by {factor:g}, relax_tol {relax_tol:g} (pyworkflow refine)\n"
                     + to_toml(sc))
    out = level_file(scene, factor, workdir)
    again = resume and os.path.exists(out)
    if again:
        old = pathfile.read_checked(out)
        if old.scene != sc.source:
            raise UserError(f"--resume: the level file {out} was computed for another scene or "
                            f"another --relax-tol; run without --resume to compute it again")
        limit = sc.path.max_iter if max_iter is None else max_iter
        if old.phase == "final" and (old.converged or old.iteration >= limit):
            print(f"refine: level x{factor:g} taken from {out} (iteration {old.iteration}, "
                  f"converged {old.converged})", file=sys.stderr, flush=True)
            wall = float(old.history["wall_time"][-1]) if old.history["wall_time"] else float("nan")
            return level_of(old, factor, sc, wall)
    elif os.path.exists(out):
        os.remove(out)
    t = time.perf_counter()
    st = run_path(sc, out, quiet=quiet, max_iter=max_iter, resume=again)
    wall = time.perf_counter() - t
    if again and st.history["wall_time"]:
        wall = float(st.history["wall_time"][-1])  # the level's own run time
    return level_of(st, factor, sc, wall)


def level_of(st, factor, sc, wall=float("nan")) -> Level:
    """The :class:`Level` of a final path state ``st`` (:class:`pyworkflow.io.pathfile.PathState`)
    of the level scene ``sc``: H = images/energy; A the first image, B the last, the
    transition state the saddle image of the state (the barrier is the driver's)."""
    H = np.asarray(st.energy, float)
    ks = int(st.saddle_index) if int(st.saddle_index) > 0 else int(np.argmax(H[1:-1])) + 1
    HA, HB, HS = float(H[0]), float(H[-1]), float(H[ks])
    return Level(float(factor), sc.particles.spacing, sc.particles.sigma, int(st.mass.shape[1]),
                 float(st.barrier), HB - HA, HS - HB, HA, HB, HS,
                 bool(st.converged), int(st.iteration), float(st.residual), wall)


def default_factors(scene) -> tuple:
    """(1, r) with r the smallest of 1.25, 4/3, 1.5, 5/3, 2 that fits the box."""
    fit = factors_that_fit(scene)
    if not fit:
        raise UserError(f"no refinement factor in 1.25 .. 2 fits the box {list(scene.box)} at "
                        f"'particles.spacing' = {scene.particles.spacing!r}: give --factors")
    return (1.0, min(fit))


FAST_RELAX_TOL = 1e-3


def check_order(order, option="--order"):
    """An assumed order: None, or a finite number in [MIN_ORDER, MAX_ORDER] (UserError
    naming ``option`` otherwise; Richardson divides by r^p - 1 and assumes the error
    shrinks as h^p)."""
    if order is None:
        return None
    ok = (isinstance(order, (int, float)) and not isinstance(order, bool) and math.isfinite(order)
          and MIN_ORDER <= order <= MAX_ORDER)
    if not ok:
        raise UserError(f"{option} must be a finite number between {MIN_ORDER:g} and "
                        f"{MAX_ORDER:g} (the order p of the error h^p; the kernel's smoothing "
                        f"is second order), got {order}")
    return float(order)


MIN_ORDER, MAX_ORDER = 0.5, 10.0


def levels_folder(output=None, scene=None) -> str:
    """Where ``refine`` keeps its levels: OUT.levels beside the JSON output OUT.json,
    else ./refine-NAME.levels."""
    from pyworkflow.io.atomic import safe_name

    if output:
        base = os.fspath(output)
        return (base[:-5] if base.endswith(".json") else base) + ".levels"
    return f"refine-{safe_name(scene.name)}.levels"


def refine(scene, factors=None, order=None, continuum=True, quiet=True, workdir=None,
           max_iter=None, progress=None, relax_tol="auto", resume=False) -> dict:
    """Barrier, droplet depth and reverse barrier at the refinement ``factors`` (default
    :func:`default_factors`; sorted, coarsest first), their Richardson extrapolation
    (each on its own, :func:`richardson`) and, with ``continuum``, the continuum values.
    Returns a JSON-ready dict; levels that do not converge are kept and flagged (the
    extrapolation then says so in ``warnings``).

    JSON: ``levels`` (per level: ``barrier``, ``droplet_depth``, ``reverse_barrier``,
    ``H_A``, ``H_B``, ``H_saddle``, the run's numbers and, with the continuum, the
    relative errors ``error`` (barrier), ``error_droplet_depth``,
    ``error_reverse_barrier``); one dict per quantity, ``barrier``, ``droplet_depth``,
    ``reverse_barrier``, with ``extrapolated``, ``order``, ``order_observed``,
    ``error_estimate``, ``correction`` and, with the continuum, ``continuum`` and
    ``error_extrapolated``; the barrier's also flat at the top level (``extrapolated``,
    ``order``, ..., ``error_extrapolated``, as before); ``continuum`` (``barrier``,
    ``droplet_depth``, ``reverse_barrier``, ``F_uniform``, ``F_droplet``,
    ``F_saddle``, the grid, the wall time); ``relax_tol`` (per level, the value used).

    ``relax_tol``: "auto" (default) loosens path.relax_tol to 1e-3 for levels whose
    endpoints are minimized and keeps the scene's where the flow relaxes them
    (:func:`level_relax_tol`); None keeps the scene's for every level; a number sets it
    for every level (when larger than the scene's).  Measured (droplet-2d-small at
    spacing 0.5 and 0.25, droplet-2d-ratio10 at 0.5 and 1/3): with the minimization
    (the default for unforced scenes) H_A and H_B, hence the depth, are the same bit
    for bit at relax_tol 1e-2 ... 1e-7: L-BFGS runs to its own stopping test and ends
    at relative residual 5e-8 ... 3e-7, the tolerance only decides whether that counts
    as converged; a tolerance below that (1e-8) makes the driver take the minimization
    for a run-away one and raise the penalty (eps 0.158 -> 1.26 on the small scene:
    depth -3.523 instead of -3.6535, a different model), which the loosening rules
    out.  With the flow relaxation (``path.relax_stepper = "explicit"``, the small scene
    at 0.5) the depth's error against the minimum is 0.0188 (0.51 %) at 1e-2, 0.0058
    (0.16 %) at 1e-3, 0.0037 (0.10 %) at 1e-4 and 0.0016 (0.04 %) at 1.9e-5, the flow's
    floor in 20,000 steps, against a discretization error of the depth of 0.025
    (0.69 %) at that spacing: 1e-3 is not negligible there, so flow-relaxed levels keep
    the scene's tolerance (default 1e-6).  The barrier H_TS - H_A does not depend on
    B's relaxation.

    ``workdir``: the folder that keeps the level path files (:func:`level_file`; the
    command line's :func:`levels_folder`), made if missing; None: a temporary folder,
    removed at the end.  ``resume``: continue the level files found there
    (:func:`run_level`).  An interrupt (SIGINT/SIGTERM) during a level raises
    :class:`pyworkflow.errors.Interrupted` saying which levels are kept and, with a
    ``workdir``, to continue with --resume.  ``order``: :func:`check_order`."""
    factors = sorted(float(f) for f in (default_factors(scene) if factors is None else factors))
    if len(factors) < 2 or len(set(factors)) != len(factors):
        raise UserError(f"refine needs two or three different refinement factors, got {factors}")
    check_order(order)
    for f in factors:
        level_scene(scene, f)  # every level fits the box: fail before computing
    t0 = time.perf_counter()
    levels = []
    own = workdir is None
    tmp = tempfile.TemporaryDirectory(prefix="pyworkflow-refine-") if own else None
    wd = tmp.name if own else os.fspath(workdir)
    if not own:
        os.makedirs(wd, exist_ok=True)
    try:
        for i, f in enumerate(factors):
            try:
                lv = run_level(scene, f, wd, quiet=quiet, max_iter=max_iter, relax_tol=relax_tol,
                               resume=resume)
            except Interrupted as e:
                raise Interrupted(e.signum, _stopped(e, i, factors, scene, None if own else wd)) from None
            levels.append(lv)
            if progress is not None:
                progress(lv)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return summarize(scene, levels, order=order, continuum=continuum, t0=t0,
                     relax_tol=[level_relax_tol(level_scene(scene, f), relax_tol) for f in factors])


def _stopped(e, i, factors, scene, wd) -> str:
    """The message of a refinement interrupted during level ``i``: where the levels are
    kept (``wd``; None: a temporary folder, nothing kept) and how to continue."""
    where = f"during level {i + 1} of {len(factors)} (factor {factors[i]:g})"
    if wd is None:
        return f"interrupted by {e.signame} {where}; the levels were in a temporary folder: none is kept"
    cur = level_file(scene, factors[i], wd)
    this = (f"level {i + 1} keeps its checkpoint" if os.path.exists(cur)
            else f"level {i + 1} starts again (interrupted before its first checkpoint)")
    done = f"level{'s' if i != 1 else ''} 1{f'-{i}' if i > 1 else ''} done, " if i else ""
    return f"interrupted by {e.signame} {where}; levels kept in {wd} ({done}{this}): continue with --resume"


def summarize(scene, levels, order=None, continuum=True, t0=None, relax_tol=None, reference=None) -> dict:
    """The JSON-ready result of :func:`refine` from its :class:`Level` list (coarsest
    first): the extrapolation of each of :data:`QUANTITIES`, the warnings and, with
    ``continuum``, the continuum values (``reference``: a dict of
    :func:`pyworkflow.continuum.reference`, computed when None) and the errors."""
    h = [lv.spacing for lv in levels]
    rich = {q: richardson(h, [getattr(lv, q) for lv in levels], order=order) for q in QUANTITIES}
    out = dict(scene=scene.name, levels=[lv.as_dict() for lv in levels], **rich["barrier"],
               **{q: dict(rich[q]) for q in QUANTITIES},
               wall_time=(time.perf_counter() - t0) if t0 is not None else float("nan"),
               units="lj (energy)", warnings=[], relax_tol=relax_tol)
    if isinstance(relax_tol, (list, tuple)) and len(relax_tol) == len(levels):
        for d, t in zip(out["levels"], relax_tol):
            d["relax_tol"] = t
    if not all(lv.converged for lv in levels):
        out["warnings"].append("a level did not converge: the extrapolation is not reliable")
    if len(levels) >= 3:
        for q in QUANTITIES:
            what = "barrier" if q == "barrier" else q.replace("_", " ")
            po = rich[q]["order_observed"]
            if po is None:
                out["warnings"].append(f"the {what} differences change sign: the levels are not in the "
                                       f"asymptotic range, order {rich[q]['order']:g} assumed")
            elif order is None and not 0.5 * DEFAULT_ORDER <= po <= 2 * DEFAULT_ORDER:
                # measured: 0.26 for the 3D reverse barrier over 0.625, 0.5, 0.4 (barrier and
                # depth converging from opposite sides), 5.4 for the small scene's depth (two
                # second-order parts that nearly cancel)
                out["warnings"].append(f"the {what}'s observed order {po:.3g} is far from "
                                       f"{DEFAULT_ORDER:g}: the levels are probably not in the asymptotic "
                                       f"range and its extrapolation is unreliable (see its error estimate)")
    if continuum:
        from pyworkflow.continuum import solver as C

        if scene.shear is not None:
            out["warnings"].append("a [shear] scene: the continuum reference is the unforced "
                                   "barrier, not comparable with H_TS - H_III")
        ref = C.scene_reference(scene, check_points_per_width=0) if reference is None else reference
        cont = dict(barrier=ref["F_saddle"] - ref["F_uniform"],
                    droplet_depth=ref["F_droplet"] - ref["F_uniform"],
                    reverse_barrier=ref["F_saddle"] - ref["F_droplet"])
        out["continuum"] = dict(**cont, F_uniform=ref["F_uniform"], F_droplet=ref["F_droplet"],
                                F_saddle=ref["F_saddle"], grid=ref["grid"],
                                wall_time=ref.get("wall_time_total", ref.get("wall_time")))
        for k in ("wall", "homogeneous_barrier", "ratio", "cnt_factor", "vapor"):  # wall scenes
            if k in ref:
                out["continuum"][k] = ref[k]
        for q in QUANTITIES:
            c = cont[q]
            out[q]["continuum"] = c
            out[q]["error_extrapolated"] = (rich[q]["extrapolated"] - c) / c
            for lv, d in zip(levels, out["levels"]):
                d["error" if q == "barrier" else f"error_{q}"] = (getattr(lv, q) - c) / c
        out["error_extrapolated"] = out["barrier"]["error_extrapolated"]
    return out
