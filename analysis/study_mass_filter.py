#!/usr/bin/env python
"""The grid-scale mass-rate filter (pyworkflow.fixedpos.filters) as the remedy for the drift of
the density-ratio-10 droplet (issue 9, part 3): before and after.

1. Relaxation of endpoint B (explicit downhill flow at the scene's relax_dt, as
   ``endpoints.relax``, for ``--steps`` steps): |b|/|b_0| and the grid-scale amplitude,
   unfiltered and filtered (cut 2/3 of the lattice Nyquist wave number).
2. The path without the scene's hand-tuned keys (dt, relax_dt, relax_patience, tol,
   max_iter removed), unfiltered and filtered: converged, iterations, barrier against the
   continuum, monotone before/after the transition state, dip below H_B, B's residual.
3. The same path on the small scene (filter on/off): the barrier must not change (the
   filter leaves every stationary point unchanged).

Usage::

    .venv/bin/python analysis/study_mass_filter.py [--steps 6000] [--cut 0.6667] [--skip-path]

Writes analysis/out/mass_filter.json.  About 10-20 min on 2 shared cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "analysis"))

from pyworkflow.path import driver, endpoints  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.fixedpos.filters import GridScaleFilter, filtered_flow  # noqa: E402

OUT = ROOT / "analysis" / "out"
SCENES = ROOT / "inputs" / "scenes"
TUNED = ("dt", "relax_dt", "relax_patience", "tol", "max_iter")


def untuned(name):
    text = (SCENES / f"{name}.toml").read_text()
    keep = [ln for ln in text.split("\n") if ln.split("=")[0].strip() not in TUNED]
    return S.parse("\n".join(keep))


def setup(scene, cut):
    su = driver.setup(scene)
    if cut:
        f = GridScaleFilter(su.geometry.positions, scene.box, scene.particles.spacing, cut)
        su.flow = filtered_flow(su.flow, f)
    return su


def relaxation(scene, cut, steps, every):
    from study_ratio10_drift import grid_scale, lattice_index  # noqa: E402

    su = setup(scene, cut)
    try:
        g, fl = su.geometry, su.flow
        pa = scene.path
        dt = pa.dt if pa.relax_dt == "auto" else pa.relax_dt
        m0, _ = endpoints.KINDS["droplet"].initial(scene, g)
        M, P = m0[None].copy(), np.zeros((1, g.n, g.dim))
        idx, shape = lattice_index(g, scene.particles.spacing)
        rec = dict(step=[], b=[], grid=[], F=[])
        stop = "steps"
        t = time.perf_counter()
        for it in range(steps + 1):
            fr = fl.forces(M, P)
            bm, bP = fl.rates(M, P, fr, [1.0])
            b = float(fl.norm(bm, bP)[0])
            if it % every == 0:
                hp = grid_scale(M[0], idx, shape)
                rec["step"].append(it)
                rec["b"].append(b)
                rec["grid"].append(float(np.sqrt(np.mean(hp * hp))))
                rec["F"].append(float(fr.free_energy[0]))
            if b <= 1e-6 * rec["b"][0]:
                stop = f"tolerance 1e-6 at step {it}"
                break
            M2 = M + dt * bm
            if np.any(M2 <= 0) or not np.isfinite(b):
                stop = f"non-positive mass at step {it + 1}"
                break
            M, P = M2, P + dt * bP
        b = np.array(rec["b"]) / rec["b"][0]
        return dict(scene=scene.name, cut=cut, dt=dt, stop=stop, record=rec, best=float(b.min()),
                    best_step=int(rec["step"][int(np.argmin(b))]), final=float(b[-1]),
                    wall_time=time.perf_counter() - t)
    finally:
        su.close()


def path(scene, cut, max_iter=None):
    from pyworkflow.continuum import solver as C

    su = setup(scene, cut)
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mf-") as tmp:
        try:
            st = driver.run_path(scene, os.path.join(tmp, "p.h5"), quiet=True, su=su, max_iter=max_iter)
        except Exception as e:  # noqa: BLE001 - recorded
            return dict(scene=scene.name, cut=cut, error=f"{type(e).__name__}: {e}")
        finally:
            su.close()
    H = np.asarray(st.energy)
    ts = int(st.saddle_index)
    ref = json.loads((OUT / "continuum" / f"{scene.name}.json").read_text())["barrier"] \
        if (OUT / "continuum" / f"{scene.name}.json").exists() else \
        C.reference(scene, check_points_per_width=0)["barrier"]
    return dict(scene=scene.name, cut=cut, converged=bool(st.converged), iterations=int(st.iteration),
                residual=float(st.residual), barrier=float(st.barrier), continuum=ref,
                error=(float(st.barrier) - ref) / ref, residual_B=float(st.residual_B), saddle_index=ts,
                monotone_up=bool(np.all(np.diff(H[: ts + 1]) > 0)), monotone_down=bool(np.all(np.diff(H[ts:]) < 0)),
                dip_below_B=float(H[-1] - H[ts:].min()), energy=[float(x) for x in H],
                wall_time=time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--every", type=int, default=40)
    ap.add_argument("--cut", type=float, default=2.0 / 3.0)
    ap.add_argument("--skip-relax", action="store_true")
    ap.add_argument("--skip-path", action="store_true")
    ap.add_argument("--max-iter", type=int, default=None)
    ap.add_argument("--no-baseline", action="store_true", help="skip the unfiltered runs")
    ap.add_argument("--out", default=str(OUT / "mass_filter.json"))
    a = ap.parse_args()
    out = Path(a.out)
    res = json.loads(out.read_text()) if out.exists() else dict(relax=[], paths=[])
    r10 = untuned("droplet-2d-ratio10")
    if not a.skip_relax:
        for cut in ((a.cut,) if a.no_baseline else (0.0, a.cut)):
            r = relaxation(r10, cut, a.steps, a.every)
            res["relax"] = [x for x in res["relax"] if x["cut"] != cut] + [r]
            out.write_text(json.dumps(res, indent=1))
            print(f"relax {r10.name} cut {cut:.3g}: {r['stop']}, best {r['best']:.2e} at {r['best_step']}, "
                  f"final {r['final']:.2e}, {r['wall_time']:.0f} s", flush=True)
    if not a.skip_path:
        small = S.load(SCENES / "droplet-2d-small.toml")
        runs = [(r10, a.cut), (small, a.cut)] + ([] if a.no_baseline else [(small, 0.0), (r10, 0.0)])
        for sc, cut in runs:
            p = path(sc, cut, a.max_iter)
            res["paths"] = [x for x in res["paths"] if not (x["scene"] == sc.name and x["cut"] == cut)] + [p]
            out.write_text(json.dumps(res, indent=1))
            print(f"path {sc.name} cut {cut:.3g}: " + str({k: v for k, v in p.items() if k != 'energy'}), flush=True)


if __name__ == "__main__":
    main()
