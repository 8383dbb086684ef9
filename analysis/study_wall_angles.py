#!/usr/bin/env python
"""Droplet formation on a flat wall against the contact angle (issue 23, items 3 (b), 3 (c)
and 4 (i)); not in CI (about 3 minutes per angle on 2 cores).

For each angle the mirror-wall scene inputs/scenes/wall-2d.toml (the main job's fluid in
20 x 10 between walls at y = 0 and 10) with ``wall.contact_angle`` set, run by the command
line ``python -m pyworkflow refine SCENE --factors 1 2`` (particle paths at spacing 0.5
and 0.25, sigma 1.2 spacings, their Richardson extrapolation, and the continuum reference
with the same wall, :func:`pyworkflow.continuum.wall.wall_reference`).  Printed per angle:

* the particle barriers, the extrapolation and the continuum's, and the error;
* the heterogeneous over homogeneous barrier (the homogeneous one: the continuum of the
  periodic box doubled across the wall, the mirror picture; at 90 degrees exactly 1/2)
  against classical nucleation's f(theta) = (theta - sin theta cos theta)/pi (2D,
  large-nucleus limit);
* the contact angle of the relaxed sessile droplet B at both spacings, from a circle fit
  of its (rho_v + rho_l)/2 contour beyond the wetting potential's range
  (:func:`pyworkflow.physics.walls.contact_angle_of`), against the angle asked (the
  Young angle of the planar tensions, the continuum's map).

Writes OUT.json and OUT.png (barrier ratio against theta: particles, continuum, f(theta)).

    .venv/bin/python analysis/study_wall_angles.py [--angles 45 60 90 120 135] [-o analysis/out/wall_angles]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.path.refine import level_scene  # noqa: E402
from pyworkflow.physics.walls import contact_angle_of  # noqa: E402

WALL = ROOT / "inputs" / "scenes" / "wall-2d.toml"


def one(theta: float, tmp: Path) -> dict:
    text = WALL.read_text().replace("contact_angle = 90.0", f"contact_angle = {float(theta)!r}")
    scene = tmp / f"wall-{theta:g}.toml"
    scene.write_text(text)
    out = tmp / f"wall-{theta:g}.json"
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "refine", str(scene), "--factors", "1", "2",
                        "-o", str(out)], capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        print(f"theta {theta:5.1f}: refine failed (exit {r.returncode}): {r.stderr.strip()}", flush=True)
        return None
    d = json.loads(out.read_text())
    sc = S.load(scene)
    angles = []
    for lv in d["levels"]:
        lsc = level_scene(sc, lv["factor"])
        f = Path(d["levels_folder"]) / f"{sc.name}-r{lv['factor']:g}.h5"
        with h5py.File(f) as h:
            x, m = h["particles/positions"][:], h["images/mass"][-1]
        angles.append(contact_angle_of(lsc, x, m / lsc.particles.spacing ** 2)[0])
    c = d["continuum"]
    return dict(theta=float(theta), levels=[(lv["spacing"], lv["barrier"]) for lv in d["levels"]],
                extrapolated=d["extrapolated"], error_estimate=d["error_estimate"],
                continuum=c["barrier"], homogeneous=c["homogeneous_barrier"],
                ratio_continuum=c["ratio"], ratio_particles=d["extrapolated"] / c["homogeneous_barrier"],
                f_theta=c["cnt_factor"], theta_continuum=c["wall"]["contact_angle"],
                eps_w=c["wall"]["eps_w"], droplet_angles=angles, seconds=time.perf_counter() - t)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--angles", type=float, nargs="+", default=[45.0, 60.0, 90.0, 120.0, 135.0])
    ap.add_argument("-o", "--output", default=str(ROOT / "analysis" / "out" / "wall_angles"))
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as td:
        for th in a.angles:
            r = one(th, Path(td))
            if r is None:
                continue
            rows.append(r)
            (h1, b1), (h2, b2) = r["levels"]
            print(f"theta {th:5.1f}  eps_w {r['eps_w']:+.4f}  barrier dx {h1:g}: {b1:.5f}  dx {h2:g}: {b2:.5f}"
                  f"  extrapolated {r['extrapolated']:.5f} +- {r['error_estimate']:.1g}  continuum "
                  f"{r['continuum']:.5f} ({100 * (r['extrapolated'] / r['continuum'] - 1):+.2f} %)  ratio "
                  f"{r['ratio_particles']:.4f} (continuum {r['ratio_continuum']:.4f}, f(theta) "
                  f"{r['f_theta']:.4f})  droplet B angle {r['droplet_angles'][0]:.1f} / "
                  f"{r['droplet_angles'][1]:.1f}  ({r['seconds']:.0f} s)", flush=True)
    out = Path(a.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(5, 3.6))
    th = np.linspace(1, 179, 200)
    ax.plot(th, [(math.radians(t) - math.sin(math.radians(t)) * math.cos(math.radians(t))) / math.pi
                 for t in th], "k--", lw=1, label="classical nucleation f(θ)")
    ax.plot([r["theta"] for r in rows], [r["ratio_continuum"] for r in rows], "s-", label="continuum")
    ax.plot([r["theta"] for r in rows], [r["ratio_particles"] for r in rows], "o", label="particles (extrapolated)")
    ax.set_xlabel("contact angle θ (degrees)")
    ax.set_ylabel("ΔF_wall / ΔF_homogeneous")
    ax.set_title("wall-2d: heterogeneous / homogeneous barrier", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=130)
    print(out.with_suffix(".json"), out.with_suffix(".png"))


if __name__ == "__main__":
    main()
