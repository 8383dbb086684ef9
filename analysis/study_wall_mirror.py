"""Mirror test of the walls (DESIGN.md §7, issue 23 (a)); not in CI (about 2 minutes).

Measured (README "Walls"): the mirror wall (the default) gives 1.00983 against the
periodic box's 2.02020, ratio 0.49987 (the strings' flows differ at the wall, no-slip and
the remap; their Newton-Krylov critical points give 0.5 to 3e-13, tests/test_wall_mirror.py);
the solid model's variants below stay far from 0.5.

A neutral wall is a mirror plane: the nucleus of inputs/scenes/wall-2d.toml (20 x 10
between walls at y = 0 and 10) should be half of the homogeneous nucleus of the main
job's periodic 20 x 20 box at the same mean density (droplet-2d-small), barrier ratio
0.5.  The script runs the periodic box and wall-2d variants through the command line
(``python -m pyworkflow path``) and prints, per variant: the barrier, the ratio, the
run's convergence, B - A against the mirror's (B - A)/2, and the relaxed vapor's excess
free energy per unit wall length F_h(A_wall) - F_h(A_periodic)/2 over both walls (the
particles' gamma_sv at rho_mean) against the continuum's at the vapor's mu
(:func:`pyworkflow.continuum.wall.supersaturated_wall`).

Variants: the scene as shipped (the mirror wall, contact_angle 90 -> eps_w = 0); the
solid model (``wall.model = "solid"``) with rho_s = 2 rho_v, contact_angle 90 -> eps_w = 0
by its coexistence map; eps_w from that map at the vapor's mu (90 degrees there: the wall
a nucleus in this vapor sees as neutral); rho_s = 2.2 (the solid wall nearest neutral at
coexistence, 90.66 degrees in the planar tensions at eps_w = 0); ``--stabilize E`` adds
both boxes at particles.stabilize = E.

    .venv/bin/python analysis/study_wall_mirror.py [--stabilize 1.0] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
from scipy.optimize import brentq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.continuum import wall as CW  # noqa: E402

MAIN = ROOT / "inputs" / "scenes" / "droplet-2d-small.toml"
WALL = ROOT / "inputs" / "scenes" / "wall-2d.toml"


def variant(text: str, wall: dict | None = None, stabilize=None) -> str:
    lines = text.splitlines()
    out = []
    for ln in lines:
        key = ln.split("=")[0].strip()
        if wall and key in wall:
            continue  # replaced below
        out.append(ln)
        if stabilize is not None and ln.strip() == "[particles]":
            out.append(f"stabilize = {stabilize!r}")
        if wall is not None and ln.strip() == "[wall]":
            out += [f"{k} = {v!r}" for k, v in wall.items() if v is not None]
    if wall:
        out = [ln for ln in out if not (ln.split("=")[0].strip() == "contact_angle"
                                        and "eps_w" in wall and wall["eps_w"] is not None)]
    return "\n".join(out) + "\n"


def run(text: str, tmp: Path, tag: str) -> dict:
    sc = tmp / f"{tag}.toml"
    sc.write_text(text)
    out = tmp / f"{tag}.h5"
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "path", str(sc), "-o", str(out), "--quiet"],
                       capture_output=True, text=True, cwd=ROOT)
    dt = time.perf_counter() - t
    with h5py.File(out) as h:
        fe = h["images/free_energy"][:]
        return dict(tag=tag, barrier=float(h.attrs["barrier"]), converged=bool(h.attrs["converged"]),
                    iterations=len(h["history/residual"]), FA=float(fe[0]), FB=float(fe[-1]),
                    seconds=dt, exit=r.returncode)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--stabilize", type=float, default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    wall_text, main_text = WALL.read_text(), MAIN.read_text()
    solid = {"model": "solid"}
    sc = S.parse(variant(wall_text, solid))
    sat = CW.supersaturated_wall(sc)
    eps_sat = brentq(sat.cos_theta, 0.0, 1.0, xtol=1e-8)
    g_sv_cont = {0.0: sat.tensions(0.0)[0], eps_sat: sat.tensions(eps_sat)[0]}
    print(f"continuum at the vapor's mu (rho_mean {sc.fluid.rho_mean}): 90 degrees at eps_w = "
          f"{eps_sat:.6g} (the coexistence map: {CW.planar_wall(sc).contact_angle(eps_sat):.2f} "
          f"degrees there); at eps_w = 0: {sat.contact_angle(0.0):.2f} degrees")
    cases = [("periodic 20x20", main_text, None, None),
             ("mirror wall, eps_w 0", wall_text, {}, None),
             ("solid wall, rho_s 2, eps_w 0 (map at coexistence)", wall_text, solid, 0.0),
             (f"solid wall, rho_s 2, eps_w {eps_sat:.4g} (map at the vapor's mu)", wall_text,
              {**solid, "eps_w": eps_sat}, eps_sat),
             ("solid wall, rho_s 2.2, eps_w 0", wall_text, {**solid, "solid_density": 2.2}, None)]
    if a.stabilize is not None:
        cases += [(f"periodic 20x20, stabilize {a.stabilize:g}", main_text, None, None),
                  (f"mirror wall, eps_w 0, stabilize {a.stabilize:g}", wall_text, {}, None)]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        ref = {}
        for i, (name, text, wall, eps) in enumerate(cases):
            stab = a.stabilize if "stabilize" in name else None
            r = run(variant(text, wall, stab), tmp, f"case{i}")
            r["name"] = name
            key = "stab" if stab is not None else "plain"
            if wall is None:
                ref[key] = r
            else:
                p = ref[key]
                r["ratio"] = r["barrier"] / p["barrier"]
                r["dBA"], r["dBA_mirror"] = r["FB"] - r["FA"], 0.5 * (p["FB"] - p["FA"])
                r["gamma_sv_particles"] = (r["FA"] - 0.5 * p["FA"]) / (2 * sc.box[0])
                r["gamma_sv_continuum"] = g_sv_cont.get(eps)
            rows.append(r)
            print(f"{name:48s} barrier {r['barrier']:.5g}  ratio {r.get('ratio', 1.0):.4f}  "
                  f"{'converged' if r['converged'] else 'NOT converged'} ({r['iterations']} it, "
                  f"{r['seconds']:.0f} s)"
                  + (f"  B-A {r['dBA']:.4g} (mirror {r['dBA_mirror']:.4g})  gamma_sv particles "
                     f"{r['gamma_sv_particles']:.4g}" + (f" continuum {r['gamma_sv_continuum']:.4g}"
                                                         if r["gamma_sv_continuum"] is not None else "")
                     if "ratio" in r else ""), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(dict(eps_sat=eps_sat, rows=rows), indent=1))


if __name__ == "__main__":
    main()
