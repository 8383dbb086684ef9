#!/usr/bin/env python
"""Cross-check of the sheared droplet IV: fixed-position steady state (path endpoint B)
against the particle dynamics with moving particles (issue 11, item 7).

1. The path endpoint IV of inputs/scenes/shear-2d.toml (or --scene): relaxed with the
   forced downhill flow at fixed positions (pyworkflow.path.driver.relax_endpoints).
2. The deterministic dynamics of the same scene (pyworkflow.dynamics.run: sph/korteweg with
   friction, fix shear/forcing, fix nve; the droplet starts as a tanh profile at
   (X/2, Y/2)), [dynamics] steps of dt; the SPH fields of the second half of the run,
   time-averaged and remapped to the fixed lattice (pyworkflow.dynamics.fields.endpoint_state).
3. Both measured the same way (pyworkflow.physics.shapes on the interpolated density):
   centre, liquid mass inside rho = (rho_v + rho_l)/2, equivalent radius, aspect ratio
   and tilt; and the row-averaged x velocity of the vapor far from the droplet.

Prints a table and writes analysis/out/shear_dynamics.json.

Usage: .venv/bin/python analysis/study_shear_dynamics.py [--scene ...] [--steps N]
       [--start-frac 0.5]   (about 10-20 s on one core)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.path import driver
from pyworkflow.dynamics import fields  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.physics import shear as SH  # noqa: E402
from pyworkflow.dynamics.run import run_dynamics  # noqa: E402
from pyworkflow.physics.shapes import image_shape  # noqa: E402


def measures(geometry, m, P, sc):
    rmid = 0.5 * (sc.fluid.rho_v + sc.fluid.rho_l)
    s = image_shape(geometry, m, rmid)
    y, px = SH.row_average(P[:, 0], geometry.positions, sc.particles.spacing)
    _, mm = SH.row_average(m, geometry.positions, sc.particles.spacing)
    u = px / mm
    far = np.abs(y - 0.75 * sc.box[1]) < 0.25 * sc.box[1]  # the half away from the droplet
    return dict(centre=list(s.centre), liquid_mass=s.liquid_mass, radius=s.radius,
                aspect=s.aspect, tilt=s.tilt, u_far_max=float(np.abs(u[far]).max()),
                total_mass=float(m.sum()), momentum=[float(v) for v in P.sum(axis=0)])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default=str(ROOT / "inputs" / "scenes" / "shear-2d.toml"))
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--start-frac", type=float, default=0.5, help="average over frames after this fraction")
    p.add_argument("--out", default=str(ROOT / "analysis" / "out"))
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = S.load(a.scene)
    t0 = time.perf_counter()
    su = driver.setup(sc)
    e = driver.relax_endpoints(su, quiet=True)
    fixed = measures(su.geometry, e["B"]["m"], e["B"]["P"], sc)
    fixed["residual"] = e["B"]["info"]["residual"]
    t1 = time.perf_counter()
    res = run_dynamics(sc, out / f"dynamics-{sc.name}", steps=a.steps, quiet=True)
    u, masses, _ = fields.load_run(res.outdir)
    n = len(u.trajectory)
    m, P, _ = fields.endpoint_state(u, masses, sc, geometry=su.geometry, start=int(a.start_frac * n))
    dyn = measures(su.geometry, m, P, sc)
    dyn["frames"] = n - int(a.start_frac * n)
    th = res.thermo
    dyn["pe_drift_2nd_half"] = float((th["pe"][-1] - th["pe"][len(th["pe"]) // 2]) / abs(th["pe"][-1]))
    t2 = time.perf_counter()
    su.close()
    rows = [("centre x", "centre", 0), ("centre y", "centre", 1), ("liquid mass", "liquid_mass", None),
            ("equivalent radius", "radius", None), ("aspect a/b", "aspect", None),
            ("tilt [deg]", "tilt", None), ("max |u_x| far from the drop", "u_far_max", None)]
    print(f"{sc.name}: IV at fixed positions (relaxed, residual {fixed['residual']:.1e}, "
          f"{t1 - t0:.0f} s) vs dynamics ({res.thermo['step'][-1]:.0f} steps of dt {sc.dynamics.dt}, "
          f"fields averaged over the last {dyn['frames']} frames, {t2 - t1:.0f} s)")
    print(f"| quantity | fixed positions (IV) | moving particles | difference |")
    print("|---|---|---|---|")
    for name, key, i in rows:
        f_, d_ = fixed[key], dyn[key]
        if i is not None:
            f_, d_ = f_[i], d_[i]
        print(f"| {name} | {f_:.4g} | {d_:.4g} | {d_ - f_:+.3g} |")
    print(f"(dynamics: relative change of the pair energy over the second half "
          f"{dyn['pe_drift_2nd_half']:+.2e})")
    (out / "shear_dynamics.json").write_text(json.dumps(dict(fixed=fixed, dynamics=dyn), indent=1))


if __name__ == "__main__":
    main()
