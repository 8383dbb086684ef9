#!/usr/bin/env python
"""The wetting transition on a grooved wall against the groove's depth (issue 23, item
4 (ii)); not in CI (about 10 s per depth at spacing 0.5, 2 minutes at 0.25, on 2 cores).

For each depth h the scene inputs/scenes/grooves-2d.toml (one groove of width W = 4 per
period 8 in a solid of contact angle 120 degrees) in a box 8 x 18 with ``wall.pattern.depth``
= h and ``fluid.rho_mean`` set so that the Wenzel state's film above the solid stays 4
thick (a thinner film feels the solid's top through its interface: with the Cassie
film held at 4 instead, the Wenzel film thinned to 1.75 at h = 4.5 and the slope fell
to 1.24, measured), run by the command line ``python -m pyworkflow path``.  Printed per depth: the
Cassie -> Wenzel barrier H_TS - H_A, the Wenzel -> Cassie barrier H_TS - H_B, and
H_B - H_A.

The fact they are compared with (not computed by the path code): in the sharp-interface
limit a flat meniscus descending by dz into the groove replaces vapor by liquid on both
sides, costing 2 dz (gamma_sl - gamma_sv) = -2 dz gamma_lv cos(theta), until it meets the
bottom (and the meniscus, length W, disappears): the barrier grows with the depth at the
slope 2 gamma_lv |cos theta|, the Wenzel -> Cassie barrier stays W gamma_lv, and H_B -
H_A = gamma_lv (2 h |cos theta| - W).  gamma_lv = (rho_l - rho_v)^3 sqrt(2 A kappa) / 6
= 4/3 (the double well's planar tension), theta the continuum's Young angle of the wall
(:func:`pyworkflow.continuum.wall.wetting`; the particles realize it to 0.4 degrees at
spacing 0.5, README "Walls").  The diffuse interfaces (width 1, against h = 1.5 ... 5)
shift the intercepts, not the slopes.

Writes OUT.json and OUT.png (the barriers against the depth, with the sharp-interface
slopes).

    .venv/bin/python analysis/study_wall_grooves.py [--depths 1.5 2 ... 5] [--fine 2 3 4]
        [-o analysis/out/wall_grooves]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.io import pathfile  # noqa: E402
from pyworkflow.path.refine import level_scene, to_toml  # noqa: E402
from pyworkflow.testing.reference import pattern_with_depth  # noqa: E402

GROOVES = ROOT / "inputs" / "scenes" / "grooves-2d.toml"
FILM = 4.0  # thickness of the Wenzel state's film above the solid (length)
HEIGHT = 18.0  # the box's height: the Cassie film's top stays 5 or more below the upper
# wall up to depth 6 (in the scene's 14, depths 4.5 and 5 gave slopes 1.28 and 1.11: the
# film's top then feels the hydrophobic upper wall, measured)


def scene_at(depth: float, factor: float = 1.0, height: float = HEIGHT):
    """The grooves scene at depth ``depth`` in a box ``height`` high (the Wenzel state's
    film above the solid FILM thick, :func:`pyworkflow.testing.reference.pattern_with_depth`), at
    spacing 0.5 / factor."""
    sc = pattern_with_depth(S.load(GROOVES), depth, FILM, height)
    sc = replace(sc, name=f"grooves-h{depth:g}")
    return level_scene(S.parse(to_toml(sc)), factor) if factor != 1.0 else sc


def one(depth: float, factor: float, tmp: Path) -> dict | None:
    sc = scene_at(depth, factor)
    f = tmp / f"grooves-h{depth:g}-r{factor:g}.toml"
    f.write_text(to_toml(sc))
    out = tmp / f"grooves-h{depth:g}-r{factor:g}.h5"
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "path", str(f), "-o", str(out), "--quiet"],
                       capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        print(f"depth {depth:g} (spacing {sc.particles.spacing:g}): path failed (exit "
              f"{r.returncode}): {r.stderr.strip()[-400:]}", flush=True)
        return None
    st = pathfile.read(out)
    H = [float(e) for e in st.energy]
    top = max(H)
    return dict(depth=float(depth), spacing=sc.particles.spacing, rho_mean=sc.fluid.rho_mean,
                barrier=top - H[0], back=top - H[-1], delta=H[-1] - H[0],
                iterations=int(st.iteration), converged=bool(st.converged),
                residual=float(st.residual), seconds=time.perf_counter() - t)


def slope(rows, key):
    """Least-squares slope and intercept of ``key`` against the depth."""
    import numpy as np

    h = np.array([r["depth"] for r in rows])
    v = np.array([r[key] for r in rows])
    a, b = np.polyfit(h, v, 1)
    return float(a), float(b)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--depths", type=float, nargs="+", default=[1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0])
    ap.add_argument("--fine", type=float, nargs="*", default=[2.0, 3.0, 4.0],
                    help="depths also run at spacing 0.25")
    ap.add_argument("-o", "--out", default=str(ROOT / "analysis" / "out" / "wall_grooves"))
    a = ap.parse_args(argv)
    from pyworkflow.continuum.wall import wetting

    sc = S.load(GROOVES)
    fl = sc.fluid
    gamma = (fl.rho_l - fl.rho_v) ** 3 * math.sqrt(2 * fl.A * fl.kappa) / 6.0
    theta = wetting(sc)[1]
    W = sc.wall.pattern.width
    sharp = 2.0 * gamma * abs(math.cos(math.radians(theta)))
    print(f"gamma_lv = {gamma:.6g}, theta = {theta:.4f} degrees (the continuum's Young map), "
          f"groove width W = {W:g}")
    print(f"sharp interface: d(barrier)/dh = d(H_B - H_A)/dh = 2 gamma |cos theta| = {sharp:.5g}; "
          f"Wenzel -> Cassie barrier W gamma = {W * gamma:.5g}")
    rows = {1.0: [], 2.0: []}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        for factor, depths in ((1.0, a.depths), (2.0, a.fine)):
            for h in depths:
                r = one(h, factor, tmp)
                if r is None:
                    continue
                rows[factor].append(r)
                print(f"spacing {r['spacing']:<5g} depth {h:4.1f}: C->W {r['barrier']:.5f}  W->C "
                      f"{r['back']:.5f}  H_B - H_A {r['delta']:+.5f}  ({r['iterations']} it, "
                      f"converged {r['converged']}, {r['seconds']:.0f} s)", flush=True)
    fits = {}
    for factor, rs in rows.items():
        if len(rs) >= 2:
            fits[str(factor)] = {k: slope(rs, k) for k in ("barrier", "back", "delta")}
            s = fits[str(factor)]
            print(f"spacing {rs[0]['spacing']:g}: slopes C->W {s['barrier'][0]:.4f}, W->C "
                  f"{s['back'][0]:.4f}, H_B - H_A {s['delta'][0]:.4f} (sharp: {sharp:.4f}, 0, "
                  f"{sharp:.4f}); C->W / sharp = {s['barrier'][0] / sharp:.4f}")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res = dict(gamma_lv=gamma, theta=theta, width=W, sharp_slope=sharp,
               rows={str(k): v for k, v in rows.items()}, fits=fits)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    plot(res, out.with_suffix(".png"))
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.png')}")


def plot(res, path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.6), layout="constrained")
    ax = fig.subplots()
    marks = {"1.0": ("o", "-"), "2.0": ("s", "--")}
    for k, rs in res["rows"].items():
        if not rs:
            continue
        h = [r["depth"] for r in rs]
        mk, ls = marks[k]
        sp = rs[0]["spacing"]
        ax.plot(h, [r["barrier"] for r in rs], mk + ls, color="C0", label=f"Cassie → Wenzel, spacing {sp:g}")
        ax.plot(h, [r["back"] for r in rs], mk + ls, color="C1", label=f"Wenzel → Cassie, spacing {sp:g}")
        ax.plot(h, [r["delta"] for r in rs], mk + ls, color="C2", ms=4, label=f"H_B − H_A, spacing {sp:g}")
    f = res["fits"].get("1.0")
    if f:
        import numpy as np

        hh = np.linspace(min(r["depth"] for r in res["rows"]["1.0"]),
                         max(r["depth"] for r in res["rows"]["1.0"]), 2)
        b0 = f["barrier"][1] + f["barrier"][0] * hh[0] - res["sharp_slope"] * hh[0]
        ax.plot(hh, b0 + res["sharp_slope"] * hh, ":", color="k",
                label=f"slope 2γ|cos θ| = {res['sharp_slope']:.4g} (sharp interface)")
    ax.set_xlabel("groove depth h [length]")
    ax.set_ylabel("energy [energy]")
    ax.set_title(f"wetting transition on a grooved wall: θ = {res['theta']:.1f}°, groove width "
                 f"{res['width']:g} (LAMMPS lj reduced units)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
