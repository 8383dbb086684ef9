"""End-to-end path search for a scene: geometry, LAMMPS engine, endpoints, string,
path file, checkpoints and progress bar.

``run_path(scene, out)`` is what ``python -m pyworkflow path SCENE.toml -o OUT.h5`` does.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from . import endpoints, pathfile
from .engine import FixedEngine, pair_settings
from .flow import Flow
from .remap import Geometry
from .scene import Scene
from .string import PathString, StringStep, linear_string


class PathDiverged(RuntimeError):
    """The string iteration blew up; the last good state is in the checkpoint."""


@dataclass
class Setup:
    scene: Scene
    geometry: Geometry
    engine: FixedEngine
    flow: Flow
    positions: np.ndarray

    def close(self):
        self.engine.close()


def momentum_weight(scene) -> float:
    """lambda of the string metric: 1/(rho_mean f''(rho_mean)) when positive
    (DESIGN.md §3 (ii): the prototype's best value is near it), else 0.1."""
    w = scene.path.momentum_weight
    if w != "auto":
        return float(w)
    fl = scene.fluid
    d2 = fl.d2f(fl.rho_mean)
    return 1.0 / (fl.rho_mean * d2) if d2 > 0 else 0.1


def setup(scene: Scene) -> Setup:
    """Build positions, the Voronoi operators and the LAMMPS engine (once per scene)."""
    g = Geometry.from_scene(scene)
    x = g.positions
    eng = FixedEngine(scene.box, x, pair_settings(scene))
    return Setup(scene, g, eng, Flow(g, eng, momentum_weight(scene)), x)


def _say(msg, quiet):
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def relax_endpoints(su: Setup, quiet=False, scene: Scene | None = None):
    """Relaxed endpoints A (vapor) and B (droplet): dict name -> dict(m, P, info).

    B is relaxed first; its initial rate |b_0| is the scale of both residuals.
    ``scene`` (default: the setup's) gives the [path] settings.
    """
    sc = su.scene if scene is None else scene
    pa = sc.path
    dt = pa.dt if pa.relax_dt == "auto" else pa.relax_dt
    out = {}
    ref = None
    for name, kind in (("B", "droplet"), ("A", "vapor")):
        m0 = endpoints.initial_masses(sc, su.geometry, kind)
        bar = _bar(pa.relax_max_iter, f"relax {name} ({kind})", quiet)
        last = [0]

        def prog(it, r, bar=bar, last=last):
            if bar is not None:
                bar.update(it - last[0])
                last[0] = it
                bar.set_postfix_str(f"|b|/|b0| {r:.2e}")

        m, P, info = endpoints.relax(su.flow, m0, dt=dt, tol=pa.relax_tol, max_iter=pa.relax_max_iter,
                                     patience=endpoints.patience(sc, dt), ref=ref, progress=prog)
        if bar is not None:
            bar.close()
        if ref is None:
            ref = info["history"][0]
        if info["stop"] != "tolerance":
            _say(f"endpoint {name}: stopped at the {info['stop']} after {info['iterations']} iterations, "
                 f"relative residual {info['residual']:.2e} (path.relax_tol = {pa.relax_tol})", quiet)
        out[name] = dict(m=m, P=P, info=info)
    return out


def _bar(total, desc, quiet):
    if quiet:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="it", file=sys.stderr, dynamic_ncols=True, leave=True)


def _state(su: Setup, sc: Scene, st: PathString, step, hist, ends, converged, ref):
    fl = su.flow
    H, F = step.H, step.F
    kin = fl.kinetic(st.M, st.P)
    return pathfile.PathState(
        mass=st.M.copy(), momentum=st.P.copy(), positions=su.positions,
        energy=H, free_energy=F, kinetic=kin, vmax=fl.vmax(st.M, st.P),
        iteration=st.iteration, converged=converged,
        barrier=float(H[step.saddle] - H[0]), residual=step.residual / ref, residual_ref=ref,
        saddle_index=step.saddle, residual_A=ends["A"], residual_B=ends["B"],
        method=sc.path.method, climbing=st.climbing, scene=sc.source,
        history={k: list(v) for k, v in hist.items()},
    )


def run_path(scene: Scene, out, resume=False, quiet=False, max_iter=None, su: Setup | None = None):
    """Compute the minimum action path of ``scene`` and write it to ``out`` (HDF5).

    Returns the final :class:`pathfile.PathState`.  Checkpoints go to ``out`` every
    ``path.checkpoint_every`` iterations (``converged = False``); with ``resume`` the
    iteration continues from that file.  If the iteration blows up (NaN, a
    non-positive mass, or the residual growing by ``path.blowup_factor``), the last
    checkpoint is kept and :class:`PathDiverged` is raised.
    """
    own = su is None
    su = setup(scene) if own else su
    if not own:
        same = (su.scene.box == scene.box and su.scene.particles == scene.particles
                and su.scene.fluid == scene.fluid and su.scene.dimension == scene.dimension)
        if not same:
            raise ValueError("run_path: the given setup was built for another box, fluid or particles")
    try:
        return _run(su, scene, out, resume, quiet, max_iter)
    finally:
        if own:
            su.close()


def _run(su: Setup, sc: Scene, out, resume, quiet, max_iter):
    pa = sc.path
    t0 = time.perf_counter()
    hist = {"residual": [], "barrier": [], "wall_time": []}
    if resume:
        if not os.path.exists(out):
            raise FileNotFoundError(f"--resume: no checkpoint {out}")
        old = pathfile.read(out)
        if old.scene != sc.source:
            raise ValueError(f"--resume: {out} was computed for a different scene file")
        if old.mass.shape != (pa.images, su.geometry.n):
            raise ValueError(f"--resume: {out} has images of shape {old.mass.shape}")
        M, P = old.mass, old.momentum
        hist = {k: list(v) for k, v in old.history.items()}
        ends = {"A": old.residual_A, "B": old.residual_B}
        ref = old.residual_ref
        it0 = old.iteration
        climbing = old.climbing
        t0 -= hist["wall_time"][-1] if hist["wall_time"] else 0.0
        _say(f"resuming {out} at iteration {it0}", quiet)
    else:
        e = relax_endpoints(su, quiet, sc)
        M, P = linear_string(e["A"]["m"], e["A"]["P"], e["B"]["m"], e["B"]["P"], pa.images)
        ends = {"A": e["A"]["info"]["residual"], "B": e["B"]["info"]["residual"]}
        ref = None
        it0 = 0
        climbing = False
    fend = su.flow.forces(M[[0, -1]], P[[0, -1]])
    FA, FB = fend.free_energy
    st = PathString(su.flow, M, P, pa, FA, FB)
    st.iteration = it0
    st.climbing = climbing
    total = pa.max_iter if max_iter is None else max_iter
    bar = _bar(total, f"path {sc.name}", quiet)
    if bar is not None:
        bar.update(min(it0, total))
    best = np.inf
    good = None
    converged = False
    step = None
    while st.iteration < total:
        M_prev, P_prev = st.M.copy(), st.P.copy()
        if (pa.climb and not st.climbing and st.iteration >= pa.climb_after and hist["residual"]
                and hist["residual"][-1] < pa.climb_below):
            st.climbing = True
        step = st.step()
        if ref is None:
            ref = step.residual if step.residual > 0 else 1.0
        rel = step.residual / ref
        bad = (not np.isfinite(rel)) or np.any(st.M <= 0) or rel > pa.blowup_factor * min(best, 1.0)
        if bad:
            if bar is not None:
                bar.close()
            st.M, st.P = M_prev, P_prev
            if good is not None:
                pathfile.write(out, good)
            raise PathDiverged(
                f"string iteration {st.iteration} blew up (relative residual {rel:.3e}, "
                f"smallest mass {np.min(M_prev):.3e}): lower path.dt = {pa.dt}; "
                f"last good state kept in {out}" + ("" if good is not None else " (none yet)"))
        best = min(best, rel)
        barrier = float(step.H[step.saddle] - step.H[0])
        hist["residual"].append(rel)
        hist["barrier"].append(barrier)
        hist["wall_time"].append(time.perf_counter() - t0)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"res {rel:.2e} barrier {barrier:.5g}")
        converged = step.climbing or not pa.climb
        converged = converged and rel < pa.tol
        if converged:
            break
        if st.iteration % pa.checkpoint_every == 0:
            good = _state(su, sc, st, step, hist, ends, False, ref)
            pathfile.write(out, good)
    if bar is not None:
        bar.close()
    # final energies of the state as it is now (after the last update)
    fr, H, F = st.evaluate()
    final = StringStep(step.residual if step else np.nan, H, F, int(np.argmax(H[1:-1])) + 1,
                       step.climbing if step else False)
    res = _state(su, sc, st, final, hist, ends, converged, ref if ref else 1.0)
    pathfile.write(out, res)
    if not converged:
        _say(f"warning: not converged after {st.iteration} iterations (relative residual "
             f"{res.residual:.2e} > path.tol = {pa.tol}); resume with --resume", quiet)
    return res
