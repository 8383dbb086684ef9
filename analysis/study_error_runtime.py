#!/usr/bin/env python
"""Error of the particle barrier against the continuum reference, and its run time
(issue 9, part 2): a work-precision study per scene.

For each scene (default: every file in inputs/scenes/) it runs the path

* over particle resolution: refinement factors r (spacing h_0/r with sigma/h, rc/h and
  the quadrature points per spacing fixed; numeric path.dt and relax_dt scaled by 1/r^2,
  :func:`pyworkflow.path.refine.level_scene`),
* over the number of images (at r = 1),
* over the string tolerance path.tol (at r = 1),
* over the endpoint tolerance path.relax_tol (at r = 1),

and records barrier, convergence, iterations and wall time per run, with the machine's
load average.  The continuum barrier (:func:`pyworkflow.continuum.solver.reference`, cached in
analysis/out/continuum/NAME.json) is the reference; the error is (B - B_c)/B_c.  For the
shear scene the reference is the unforced barrier and the particle runs use c = 0
(``--shear-c0``, default), since H_TS - H_III of the driven system is not a free-energy
barrier.

Results accumulate in analysis/out/error_runtime/NAME.SWEEP.json (one row per run,
keyed by sweep and value; existing rows are kept unless --force), so a long study can be
run piece by piece and sweeps side by side; ``analysis/make_report.py`` turns them into tables and work-precision
plots (error against wall time) with the observed order and the Richardson value.

Usage::

    .venv/bin/python analysis/study_error_runtime.py --scenes droplet-2d-small \\
        [--factors 0.8 1 1.25 1.5 2] [--images 8 12 20 40] [--tols 1e-2 3e-3 1e-3 3e-4] \\
        [--relax-tols 1e-3 1e-4 1e-5 1e-6] [--sweeps resolution,images,tol,relax_tol]
        [--max-iter N] [--force]

Cost (2 cores shared, one used by LAMMPS): droplet-2d-small 20 s at r = 1 and about
r^4 times that at finer levels; droplet-2d (75 x 75) 11 min at r = 1: run it with
--sweeps resolution --factors 1 alone.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.path import refine as R  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402

OUT = ROOT / "analysis" / "out"


def continuum_ref(scene, force=False) -> dict:
    """The continuum reference of a scene, cached in analysis/out/continuum/NAME.json."""
    from pyworkflow.continuum import solver as C

    p = OUT / "continuum" / f"{scene.name}.json"
    if p.exists() and not force:
        return json.loads(p.read_text())
    p.parent.mkdir(parents=True, exist_ok=True)
    ref = C.reference(scene)
    p.write_text(json.dumps(ref, indent=1))
    return ref


def unforced(scene):
    """The scene with the forcing amplitude c = 0 (the same physics as the continuum)."""
    sc = S.parse(scene.source)
    if sc.shear is not None:
        sc.shear.c = 0.0
        sc = S.parse(f"# {scene.name} with shear.c = 0\n" + R.to_toml(sc))
    return sc


def variant(scene, factor=1.0, images=None, tol=None, relax_tol=None, **path_keys):
    """The scene refined by ``factor`` with [path] keys replaced."""
    sc = R.level_scene(scene, factor)
    keys = dict(path_keys)
    if images is not None:
        keys["images"] = int(images)
    if tol is not None:
        keys["tol"] = float(tol)
    if relax_tol is not None:
        keys["relax_tol"] = float(relax_tol)
    if not keys:
        return sc
    for k, v in keys.items():
        setattr(sc.path, k, v)
    return S.parse(f"# variant {keys}\n" + R.to_toml(sc))


def run_one(sc, max_iter=None) -> dict:
    from pyworkflow.path import driver

    with tempfile.TemporaryDirectory(prefix="study-er-") as tmp:
        load = os.getloadavg()[0]
        t = time.perf_counter()
        st = driver.run_path(sc, os.path.join(tmp, "p.h5"), quiet=True, max_iter=max_iter)
        wall = time.perf_counter() - t
        hist = st.history
    return dict(barrier=float(st.barrier), converged=bool(st.converged), iterations=int(st.iteration),
                residual=float(st.residual), wall_time=wall, load=load, particles=int(st.mass.shape[1]),
                spacing=sc.particles.spacing, sigma=sc.particles.sigma, images=sc.path.images,
                tol=sc.path.tol, dt=sc.path.dt, residual_B=float(st.residual_B),
                history_iterations=len(hist.get("barrier", [])))


def rows_file(name, sweep) -> Path:
    return OUT / "error_runtime" / f"{name}.{sweep}.json"


def load_rows(name) -> dict:
    """All rows of a scene, {(sweep, value): row}, from analysis/out/error_runtime/NAME.*.json
    (one file per sweep, so that sweeps can run side by side)."""
    rows = {}
    for p in sorted((OUT / "error_runtime").glob(f"{name}.*json")):
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        for r in d.get("rows", []):
            rows[(r["sweep"], r["value"])] = r
    return rows


def save_row(name, sweep, row, cont):
    p = rows_file(name, sweep)
    p.parent.mkdir(parents=True, exist_ok=True)
    d = json.loads(p.read_text()) if p.exists() else dict(scene=name, sweep=sweep, rows=[])
    d["continuum"] = cont
    d["rows"] = [r for r in d["rows"] if r["value"] != row["value"]] + [row]
    d["rows"].sort(key=lambda r: r["value"])
    tmp = p.with_suffix(".tmp")
    tmp.write_text(json.dumps(d, indent=1))
    tmp.replace(p)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default=None, help="comma-separated scene names (default: all)")
    ap.add_argument("--sweeps", default="resolution,images,tol,relax_tol")
    ap.add_argument("--factors", type=float, nargs="*", default=[0.8, 1.0, 1.25, 1.5])
    ap.add_argument("--images", type=int, nargs="*", default=[8, 12, 20, 40])
    ap.add_argument("--tols", type=float, nargs="*", default=[1e-2, 3e-3, 1e-3, 3e-4])
    ap.add_argument("--relax-tols", type=float, nargs="*", default=[1e-3, 1e-4, 1e-5, 1e-6])
    ap.add_argument("--max-iter", type=int, default=None)
    ap.add_argument("--force", action="store_true", help="rerun rows that exist")
    ap.add_argument("--shear-c0", action=argparse.BooleanOptionalAction, default=True)
    a = ap.parse_args()
    files = sorted((ROOT / "inputs" / "scenes").glob("*.toml"))
    want = set(a.scenes.split(",")) if a.scenes else None
    sweeps = a.sweeps.split(",")
    for f in files:
        base = S.load(f)
        if want is not None and base.name not in want:
            continue
        scene = unforced(base) if (a.shear_c0 and base.shear is not None) else base
        ref = continuum_ref(base)
        Bc = ref["barrier"]
        print(f"{base.name}: continuum barrier {Bc:.6f} (grid {ref['grid']['shape']}, "
              f"{ref['wall_time_total']:.1f} s)", flush=True)
        plan = []
        if "resolution" in sweeps:
            plan += [("resolution", fr, dict(factor=fr)) for fr in a.factors]
        if "images" in sweeps:
            plan += [("images", k, dict(images=k)) for k in a.images]
        if "tol" in sweeps:
            plan += [("tol", t, dict(tol=t)) for t in a.tols]
        if "relax_tol" in sweeps:
            plan += [("relax_tol", t, dict(relax_tol=t)) for t in a.relax_tols]
        cont = dict(barrier=Bc, grid=ref["grid"], wall_time=ref["wall_time_total"],
                    grid_error=ref.get("grid_error"))
        for sweep, value, kw in plan:
            if (sweep, value) in load_rows(base.name) and not a.force:
                continue
            try:
                sc = variant(scene, **kw)
            except Exception as e:  # a factor that does not fit the box
                print(f"  {sweep} {value}: skipped ({e})", flush=True)
                continue
            try:
                r = run_one(sc, a.max_iter)
                r["status"] = "converged" if r["converged"] else "not converged"
            except Exception as e:  # noqa: BLE001 - recorded as the row's status
                r = dict(status=f"failed: {type(e).__name__}: {e}", barrier=None, wall_time=None)
            r.update(sweep=sweep, value=value, **{k: v for k, v in kw.items()})
            if r.get("barrier") is not None:
                r["error"] = (r["barrier"] - Bc) / Bc
            save_row(base.name, sweep, r, cont)
            print(f"  {sweep:10s} {value!s:>8s}: barrier {r.get('barrier')}, error "
                  f"{r.get('error', float('nan')):+.3%}, {r.get('iterations')} it, "
                  f"{r.get('wall_time') or float('nan'):.1f} s, load {r.get('load', float('nan')):.2f}, "
                  f"{r['status']}", flush=True)


if __name__ == "__main__":
    main()
