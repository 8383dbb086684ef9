"""Richardson extrapolation of the barrier over particle resolutions.

``python -m pyworkflow refine SCENE.toml`` runs the path of the scene at two or three
spacings h_i = h_0 / r_i (the refinement factors r_i, default 1 and the smallest of
1.25, 4/3, 1.5, 5/3, 2 that fits the box), with the
kernel width, the cutoff and the quadrature fixed relative to the spacing (sigma/h,
rc/h, points per spacing as in the scene), so that the discrete problem tends to the
continuum one as h -> 0.  Numeric pseudo-time steps (``path.dt``, ``path.relax_dt``)
are scaled with (h/h_0)^2, the viscous stability limit of the explicit iteration, and
``path.relax_tol`` is loosened to 1e-3 (endpoint B's relaxation does not enter the
barrier; ``--relax-tol`` changes it).

With barriers B_i it reports

* the observed order p = ln((B_1 - B_2)/(B_2 - B_3)) / ln(r) (three levels in a
  constant ratio r; unequal ratios are solved for p numerically), otherwise the
  assumed order (``order``, default 2: the kernel's smoothing of the free energy is
  O(sigma^2) = O(h^2), measured 2.0-2.4 on the shipped 2D scenes);
* the extrapolated barrier B_inf = B_n + (B_n - B_{n-1}) / ((h_{n-1}/h_n)^p - 1) from
  the two finest levels;
* an error estimate: with three levels, the largest of |B_inf - B_inf'| (B_inf' from
  the coarser pair with the same p) and |B_inf(p) - B_inf(p_assumed)|; with two levels
  the spread of B_inf over p in [p - 0.5, p + 0.5] (the order is not measured, so its
  uncertainty is the error bar);
* the continuum barrier of the same box, fluid and mean density
  (:mod:`pyworkflow.continuum.solver`), for comparison, and the error of each level and of
  B_inf against it.

Units: lj (energy).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from pyworkflow.config import scene as S
from pyworkflow.errors import UserError

DEFAULT_ORDER = 2.0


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
    for table in ("fluid", "particles", "path", "shear", "dynamics"):
        obj = getattr(scene, table)
        if obj is None:
            continue
        lines.append(f"\n[{table}]")
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if v is None:
                continue
            lines.append(f"{f.name} = {_toml_value(v)}")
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
    barrier: float
    converged: bool
    iterations: int
    residual: float
    wall_time: float

    def as_dict(self):
        return dataclasses.asdict(self)


def run_level(scene, factor, workdir, quiet=True, max_iter=None, relax_tol=None) -> Level:
    """Path of the scene refined by ``factor`` (a fresh path file in ``workdir``);
    ``relax_tol`` replaces path.relax_tol when it is larger."""
    from pyworkflow.path.driver import run_path

    sc = level_scene(scene, factor)
    if relax_tol is not None and relax_tol > sc.path.relax_tol:
        sc.path.relax_tol = float(relax_tol)
        sc = S.parse(f"# {scene.name} refined by {factor:g}, relax_tol {relax_tol:g} (pyworkflow refine)\n"
                     + to_toml(sc))
    out = os.path.join(workdir, f"{scene.name}-r{factor:g}.h5")
    if os.path.exists(out):
        os.remove(out)
    t = time.perf_counter()
    st = run_path(sc, out, quiet=quiet, max_iter=max_iter)
    wall = time.perf_counter() - t
    return Level(float(factor), sc.particles.spacing, sc.particles.sigma, int(st.mass.shape[1]),
                 float(st.barrier), bool(st.converged), int(st.iteration), float(st.residual), wall)


def default_factors(scene) -> tuple:
    """(1, r) with r the smallest of 1.25, 4/3, 1.5, 5/3, 2 that fits the box."""
    fit = factors_that_fit(scene)
    if not fit:
        raise UserError(f"no refinement factor in 1.25 .. 2 fits the box {list(scene.box)} at "
                        f"'particles.spacing' = {scene.particles.spacing!r}: give --factors")
    return (1.0, min(fit))


FAST_RELAX_TOL = 1e-3


def refine(scene, factors=None, order=None, continuum=True, quiet=True, workdir=None,
           max_iter=None, progress=None, relax_tol=FAST_RELAX_TOL) -> dict:
    """Barriers at the refinement ``factors`` (default :func:`default_factors`; sorted,
    coarsest first), their
    Richardson extrapolation and, with ``continuum``, the continuum barrier.  Returns a
    JSON-ready dict; levels that do not converge are kept and flagged (the
    extrapolation then says so in ``warnings``).

    ``relax_tol`` (default 1e-3, None: the scene's) loosens path.relax_tol for the
    levels: the barrier H_TS - H_A does not depend on how far endpoint B is relaxed
    (measured on the small scene at spacing 0.5: 2.01314 at 1e-3 against 2.01350 at the
    scene's 1e-6, -1.8e-4 relative, 202 string iterations instead of 472 and 5,600 fewer
    relaxation steps)."""
    factors = sorted(float(f) for f in (default_factors(scene) if factors is None else factors))
    if len(factors) < 2 or len(set(factors)) != len(factors):
        raise UserError(f"refine needs two or three different refinement factors, got {factors}")
    for f in factors:
        level_scene(scene, f)  # every level fits the box: fail before computing
    t0 = time.perf_counter()
    levels = []
    own = workdir is None
    tmp = tempfile.TemporaryDirectory(prefix="pyworkflow-refine-") if own else None
    wd = tmp.name if own else workdir
    try:
        for f in factors:
            lv = run_level(scene, f, wd, quiet=quiet, max_iter=max_iter, relax_tol=relax_tol)
            levels.append(lv)
            if progress is not None:
                progress(lv)
    finally:
        if tmp is not None:
            tmp.cleanup()
    h = [lv.spacing for lv in levels]
    B = [lv.barrier for lv in levels]
    rich = richardson(h, B, order=order)
    out = dict(scene=scene.name, levels=[lv.as_dict() for lv in levels], **rich,
               wall_time=time.perf_counter() - t0, units="lj (energy)", warnings=[],
               relax_tol=relax_tol)
    if not all(lv.converged for lv in levels):
        out["warnings"].append("a level did not converge: the extrapolation is not reliable")
    if len(levels) >= 3 and rich["order_observed"] is None:
        out["warnings"].append("the barrier differences change sign: the levels are not in the "
                               f"asymptotic range, order {rich['order']:g} assumed")
    if continuum:
        from pyworkflow.continuum import solver as C

        if scene.shear is not None:
            out["warnings"].append("a [shear] scene: the continuum reference is the unforced "
                                   "barrier, not comparable with H_TS - H_III")
        ref = C.reference(scene, check_points_per_width=0)
        Bc = ref["barrier"]
        out["continuum"] = dict(barrier=Bc, grid=ref["grid"], wall_time=ref["wall_time_total"])
        out["error_extrapolated"] = (rich["extrapolated"] - Bc) / Bc
        for lv, d in zip(levels, out["levels"]):
            d["error"] = (lv.barrier - Bc) / Bc
    return out
