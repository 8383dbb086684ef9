#!/usr/bin/env python
"""Stability map of the path method on stiff and extreme cases (issue 9, part 3).

Each case is a scene derived from a base scene by a few edits, run with the default
method settings (no dt, relax_*, tol or patience keys: what a user gets) through
``pyworkflow.path.driver.run_path``.  Recorded per case: outcome ("converged", "not
converged", "refused: <message>" for a UserError before any computation, "blew up:
<message>"), barrier, iterations, wall time, endpoint B's stop reason and residual,
whether H rises monotonically to the transition state and falls after it, the dip of
the path below H_B, and the continuum barrier of the same physics with the error.

Cases (``--cases`` picks some by name; ``--list`` shows them):

* ``base``: the tiny scene of the tests with default method settings: 10 x 10 box,
  double well A = 0.5, rho 1 / 3, kappa = 1 (w = 1), rho_mean 1.38, spacing 0.5, sigma
  1.2 spacing, 7 images (measured: box 12, rho_mean 1.35 with 10 images stalls at a
  relative residual of 6e-2, with 7 images it converges: a diffuse nucleus, R* < w);
* ``ratio10``, ``ratio10-pb``, ``ratio100``, ``ratio100-pb``: density ratio 10 (the
  shipped scene without its hand-tuned keys) and 100 (rho_l = 100, A = 2e-4, kappa =
  0.98, w = 1, rho_mean 10, box 30 x 30), without and with the background pressure ``fluid.p_background = "auto"``;
* ``w1``, ``w2``, ``w4``, ``w8``: interface half-width of 1, 2, 4, 8 spacings (spacing
  w/n, sigma 1.2 spacing);
* ``s0.7`` ... ``s2``: sigma/spacing 0.7, 0.8, 1.0, 1.5, 2.0;
* ``rc2``: cutoff 2 sigma (the seed's); ``tapered``: the tapered kernel;
* ``eta30``, ``eta100``: large viscosity (both phases); ``eta30-dt``, ``w4-dt``: the
  same with the key the error names set to the explicit limit's scaling dt ~ h^2/eta;
* ``s0.9``: sigma = 0.9 spacing, the smallest the path accepts;
* ``shear0.2``, ``shear0.4``: the shear scene with c = 0.2, 0.4;
* ``3d``: the 3D scene without its relax_tol key.

Usage::

    .venv/bin/python analysis/study_stability.py [--cases base,ratio10,...] [--max-iter 3000]
        [--force]

Results: analysis/out/stability/CASE.json (one per case, kept unless --force); the
report (analysis/make_report.py) tabulates them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.errors import BlewUp, UserError  # noqa: E402

OUT = ROOT / "analysis" / "out" / "stability"
SCENES = ROOT / "inputs" / "scenes"

BASE = """
name = "{name}"
dimension = 2
box = [10.0, 10.0]

[fluid]
A = 0.5
rho_v = 1.0
rho_l = 3.0
kappa = 1.0
rho_mean = 1.38
eta = [3.0, 3.0]

[particles]
spacing = 0.5
sigma = 0.6

[path]
images = 7
"""


def edit(text, **repl):
    """Replace or add ``key = value`` lines (value as TOML text) in the right table:
    keys given as 'table.key'."""
    for k, v in repl.items():
        table, key = k.split("__")
        pat = rf"(?m)^{key} = .*$"
        block = re.search(rf"(?ms)^\[{table}\]\n(.*?)(?=^\[|\Z)", text)
        if block is None:
            text = text.rstrip("\n") + f"\n\n[{table}]\n{key} = {v}\n"
            continue
        body = block.group(1)
        if v is None:
            nb = re.sub(rf"(?m)^{key} = .*\n?", "", body)
        elif re.search(pat, body):
            nb = re.sub(pat, f"{key} = {v}", body)
        else:
            nb = body.rstrip("\n") + f"\n{key} = {v}\n"
        text = text[: block.start(1)] + nb + text[block.end(1):]
    return text


def shipped(name, drop=()):
    """A shipped scene's text without the [path] keys in ``drop``."""
    text = (SCENES / f"{name}.toml").read_text()
    keep = [ln for ln in text.split("\n") if ln.split("=")[0].strip() not in drop]
    return "\n".join(keep)


def cases():
    base = BASE.format(name="base")
    c = {"base": base}
    r10 = shipped("droplet-2d-ratio10", drop=("dt", "relax_dt", "relax_patience", "max_iter", "tol"))
    c["ratio10"] = r10
    c["ratio10-pb"] = edit(r10, fluid__p_background='"auto"')
    # density ratio 100: rho_l = 100, w = sqrt(2 kappa / A)/99 = 1
    r100 = edit(BASE.format(name="ratio100"), fluid__A="2e-4", fluid__rho_l="100.0", fluid__kappa="0.98",
                fluid__rho_mean="10.0", fluid__eta="[3.0, 30.0]")
    r100 = r100.replace("box = [10.0, 10.0]", "box = [30.0, 30.0]")
    c["ratio100"] = r100
    c["ratio100-pb"] = edit(r100, fluid__p_background='"auto"')
    for n in (1, 2, 4, 8):
        h = 1.0 / n
        c[f"w{n}"] = edit(BASE.format(name=f"w{n}"), particles__spacing=repr(h), particles__sigma=repr(1.2 * h))
    for s in (0.7, 0.8, 1.0, 1.5, 2.0):
        c[f"s{s:g}"] = edit(BASE.format(name=f"s{s:g}"), particles__sigma=repr(s * 0.5))
    c["s0.9"] = edit(BASE.format(name="s0.9"), particles__sigma=repr(0.9 * 0.5))
    c["rc2"] = edit(BASE.format(name="rc2"), particles__cutoff="1.2")
    c["tapered"] = edit(BASE.format(name="tapered"), particles__kernel='"tapered"')
    c["eta30"] = edit(BASE.format(name="eta30"), fluid__eta="[30.0, 30.0]")
    c["eta100"] = edit(BASE.format(name="eta100"), fluid__eta="[100.0, 100.0]")
    # the key the error names, set as the explicit limit scales (dt ~ spacing^2 / eta)
    c["eta30-dt"] = edit(c["eta30"].replace('name = "eta30"', 'name = "eta30-dt"'), path__dt="0.005")
    c["w4-dt"] = edit(c["w4"].replace('name = "w4"', 'name = "w4-dt"'), path__dt="0.0125")
    sh = shipped("shear-2d", drop=("dt", "relax_tol"))
    c["shear0.2"] = re.sub(r"(?m)^c = .*$", "c = 0.2", sh)
    c["shear0.4"] = re.sub(r"(?m)^c = .*$", "c = 0.4", sh)
    c["3d"] = shipped("droplet-3d-small", drop=("dt", "relax_tol"))
    return c


def monotone(H, ts):
    H = np.asarray(H)
    return bool(np.all(np.diff(H[: ts + 1]) > 0)), bool(np.all(np.diff(H[ts:]) < 0))


def run_case(name, text, max_iter):
    from pyworkflow.continuum import solver as C
    from pyworkflow.path import driver

    row = dict(case=name, scene=text)
    t = time.perf_counter()
    try:
        sc = S.parse(text)
        S.check_path(sc)
    except UserError as e:
        row.update(outcome="refused", message=str(e), wall_time=time.perf_counter() - t)
        return row
    row["particles"] = S.particle_count(sc)
    row["p_background"] = sc.fluid.background_pressure
    with tempfile.TemporaryDirectory(prefix="stab-") as tmp:
        out = os.path.join(tmp, "p.h5")
        try:
            st = driver.run_path(sc, out, quiet=True, max_iter=max_iter)
            ts = int(st.saddle_index)
            up, down = monotone(st.energy, ts)
            row.update(outcome="converged" if st.converged else "not converged", barrier=float(st.barrier),
                       iterations=int(st.iteration), residual=float(st.residual),
                       residual_B=float(st.residual_B), saddle_index=ts, monotone_up=up, monotone_down=down,
                       dip_below_B=float(st.energy[-1] - np.min(st.energy[ts:])),
                       energy=[float(x) for x in st.energy])
        except (BlewUp, FloatingPointError) as e:  # exit 3 on the command line
            row.update(outcome="blew up", message=str(e))
        except UserError as e:
            row.update(outcome="refused", message=str(e))
        except Exception as e:  # noqa: BLE001 - recorded
            row.update(outcome="error", message=f"{type(e).__name__}: {e}", trace=traceback.format_exc()[-2000:])
    row["wall_time"] = time.perf_counter() - t
    row["load"] = os.getloadavg()[0]
    if sc.shear is None:
        try:
            ref = C.reference(sc, points_per_width=3.0, check_points_per_width=0)
            row["continuum"] = ref["barrier"]
            if "barrier" in row:
                row["error"] = (row["barrier"] - ref["barrier"]) / ref["barrier"]
        except Exception as e:  # noqa: BLE001
            row["continuum_error"] = f"{type(e).__name__}: {e}"
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=None)
    ap.add_argument("--max-iter", type=int, default=None)
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args()
    cs = cases()
    if a.list:
        for k in cs:
            print(k)
        return
    want = a.cases.split(",") if a.cases else list(cs)
    OUT.mkdir(parents=True, exist_ok=True)
    for name in want:
        p = OUT / f"{name}.json"
        if p.exists() and not a.force:
            continue
        row = run_case(name, cs[name], a.max_iter)
        p.write_text(json.dumps(row, indent=1))
        msg = row.get("message", "")
        print(f"{name:12s} {row['outcome']:14s} barrier {row.get('barrier')} err {row.get('error')} "
              f"it {row.get('iterations')} {row['wall_time']:.0f} s B:{row.get('residual_B')} "
              f"mono {row.get('monotone_up')}/{row.get('monotone_down')} dip {row.get('dip_below_B')} "
              f"{msg[:160]}", flush=True)


if __name__ == "__main__":
    main()
