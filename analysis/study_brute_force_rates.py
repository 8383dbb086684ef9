#!/usr/bin/env python
"""Brute-force nucleation rates in the fluctuating dynamics against the path's barrier
(issue 22 item 4; not in CI: minutes to hours, see below).

The scene: the tests' tiny scene (tests/conftest.py: 10 x 10 box, 400 particles at
spacing 0.5, double well, rho_mean 1.38, barrier 0.41918 by the string at 7 images) with
``fluid.kT`` set, and optionally its ``[shear]`` table (``--shear C``).  From the uniform
vapor at rest, trajectories of the moving-particle dynamics (``pair_style sph/korteweg``
with friction and pair noise, ``fix nve``; pyworkflow.dynamics.run.DynamicsRun, the same
set-up as ``python -m pyworkflow dynamics``) run until a droplet has formed: more than
``--liquid`` particles with SPH density above (rho_v + rho_l)/2, checked every
``--every`` steps (past the critical nucleus the droplet grows to B in a few time units,
so the first passage is the nucleation time up to that growth).  Trajectories that reach
``--t-max`` are censored.  Per kT: the rate by maximum likelihood for exponential waiting
times with censoring, k = events / (total time observed), and its relative standard
error 1/sqrt(events); then the slope of ln k against 1/kT (weighted least squares), whose
negative is the barrier the dynamics sees, against the path's.

    .venv/bin/python analysis/study_brute_force_rates.py [--kT 0.1 0.12 0.14] [--runs 8]
        [--t-max 2000] [--shear 0.05] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from conftest import TINY_SCENE  # noqa: E402

from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.dynamics.run import DynamicsRun  # noqa: E402

BARRIER_TINY = 0.41918  # the string's barrier of the tiny scene (README, issue 22 note)


def scene_text(kT: float, seed: int, shear: float | None, dt: float) -> str:
    text = TINY_SCENE.replace("eta = [3.0, 3.0]", f"eta = [3.0, 3.0]\nkT = {kT!r}")
    text += f"\n[dynamics]\ninitial = \"uniform\"\nseed = {seed}\ndt = {dt!r}\nthermo_every = 100\n"
    if shear is not None:
        text += f"\n[shear]\nc = {shear!r}\nnx = 2\neps1 = 1.5\neps2 = 1.0\n"  # as shear-2d
    return text


def first_passage(kT, seed, shear, dt, every, liquid, t_max):
    """(time of the first droplet or None if censored at t_max, wall seconds, the largest
    liquid count seen)."""
    sc = S.parse(scene_text(kT, seed, shear, dt))
    fl = sc.fluid
    cut = 0.5 * (fl.rho_v + fl.rho_l)
    run = DynamicsRun(sc)
    t0 = time.perf_counter()
    lmp = run.system.lmp
    n = len(run.masses)
    best = 0
    steps_max = int(round(t_max / dt))
    try:
        while run.step < steps_max:
            run.run(every, chunk=every)
            rho = np.asarray(lmp.numpy.extract_atom("d_sphk_rho"))[:n]
            count = int(np.sum(rho > cut))
            best = max(best, count)
            if count > liquid:
                return run.step * dt, time.perf_counter() - t0, best
        return None, time.perf_counter() - t0, best
    finally:
        run.system.close()


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--kT", type=float, nargs="+", default=[0.10, 0.12, 0.14])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--t-max", type=float, default=2000.0)
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--every", type=int, default=200)
    ap.add_argument("--liquid", type=int, default=40,
                    help="particles above (rho_v + rho_l)/2 that make a droplet (the critical "
                         "nucleus of the tiny scene holds about 25)")
    ap.add_argument("--shear", type=float, default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = []
    for kT in a.kT:
        times, censored, wall, best = [], 0, 0.0, []
        for r in range(a.runs):
            t, w, b = first_passage(kT, 1000 + r, a.shear, a.dt, a.every, a.liquid, a.t_max)
            wall += w
            best.append(b)
            if t is None:
                censored += 1
            else:
                times.append(t)
            print(f"kT {kT:g} run {r}: {'t = %.1f' % t if t is not None else 'censored at %g' % a.t_max}"
                  f" (largest liquid count {b}, {w:.0f} s)", flush=True)
        observed = sum(times) + censored * a.t_max
        k = len(times) / observed if times else float("nan")
        rows.append(dict(kT=kT, events=len(times), censored=censored, times=times, rate=k,
                         rel_error=1 / math.sqrt(len(times)) if times else float("inf"),
                         observed_time=observed, wall=wall, largest=best))
        print(f"kT {kT:g}: {len(times)} events, {censored} censored, rate {k:.4g} per time unit "
              f"(+- {100 * rows[-1]['rel_error']:.0f} %), {wall:.0f} s", flush=True)
    good = [r for r in rows if r["events"] >= 2]
    if len(good) >= 2:
        x = np.array([1 / r["kT"] for r in good])
        y = np.log([r["rate"] for r in good])
        w = np.array([r["events"] for r in good], dtype=float)  # 1 / var(ln k) = events
        A = np.vstack([x, np.ones_like(x)]).T
        coef, *_ = np.linalg.lstsq(A * np.sqrt(w)[:, None], y * np.sqrt(w), rcond=None)
        cov = np.linalg.inv((A * w[:, None]).T @ A)
        slope, err = -coef[0], math.sqrt(cov[0, 0])
        print(f"barrier from the rates: -d ln k / d(1/kT) = {slope:.4g} +- {err:.2g} "
              f"(the path's barrier of the tiny scene at c = 0: {BARRIER_TINY})")
        summary = dict(slope_barrier=slope, slope_error=err, path_barrier=BARRIER_TINY)
    else:
        summary = dict(slope_barrier=None)
        print("fewer than two temperatures with two or more events: no slope")
    if a.json:
        Path(a.json).write_text(json.dumps(dict(rows=rows, **summary, args=vars(a)), indent=1))


if __name__ == "__main__":
    main()
