#!/usr/bin/env python
"""Benchmark of the path search (a script that prints tables, not a test).

Tables (wall-clock seconds of this machine; every ratio is against a reference
measured in the same run):

1. one string iteration on the main-job scene: LAMMPS (the K-2 force evaluations)
   against the Python side (remapped rates, tangents, reparametrization, stepper);
2. time per iteration against the number of particles N (about 2,500, 10,000, 40,000:
   2D boxes of 25, 50, 100 at spacing 0.5) and against the number of images (16, 32,
   64), on a linear string between the unrelaxed endpoints (no convergence needed);
   peak memory per particle-image (resident set of a fresh process for each size);
3. 1 against 2 MPI ranks (``mpirun -np 2``, images split over the ranks);
4. time to a converged path, explicit and Anderson steppers, for the main-job scene
   (``--scenes``: also every other scene in inputs/scenes/ with its default stepper,
   about 15 minutes in all, most of it droplet-2d), counted also in "image sweeps" =
   wall time / the LAMMPS time of one sweep of K-2 images;
5. walls: one iteration of wall-2d against the same fluid in the periodic 20 x 10 box
   (and of grooves-2d against the periodic 8 x 14 box),
   per fluid particle-image.

Usage:  PYTHONPATH=. .venv/bin/python analysis/bench_path.py [--quick] [--scenes]
(``make bench`` runs it after bench_pair.py).  Run it on an idle machine: another
process on the same cores changes every number.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from pyworkflow.path import driver  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.path.pathstring import PathString, linear_string  # noqa: E402

MAIN = ROOT / "inputs" / "scenes" / "droplet-2d-small.toml"


def scene_text(box=None, images=None, **path):
    text = MAIN.read_text()
    if box is not None:
        text = re.sub(r"(?m)^box = .*$", f"box = [{box}, {box}]", text)
    if images is not None:
        text = re.sub(r"(?m)^images = .*$", f"images = {images}", text)
    for k, v in path.items():
        text = text.replace("[path]\n", f"[path]\n{k} = {v}\n")
    return text


def iteration_time(sc, iters=10, stepper=False):
    """(wall per iteration, LAMMPS per iteration) of the string iteration on a linear
    string between the unrelaxed endpoints of ``sc`` (s): the step G(x) alone, or with
    ``stepper`` the whole iteration of a run (:func:`pyworkflow.path.driver.advance`, the
    scene's stepper, timed once its history is full)."""
    from pyworkflow.path import endpoints

    su = driver.setup(sc)
    try:
        sc = driver.resolve_dt(su, sc)  # path.dt = "auto": the step a run would take
        A, B = endpoints.for_scene(sc)
        (mA, PA), (mB, PB) = A.initial(sc, su.geometry), B.initial(sc, su.geometry)
        M, P = linear_string(mA, PA, mB, PB, sc.path.images)
        fend = su.flow.forces(M[[0, -1]], P[[0, -1]])
        ext = (None, None) if fend.external is None else tuple(fend.external)  # [shear]
        st = PathString(su.flow, M, P, sc.path, *fend.free_energy, *ext)
        if stepper:
            sp = driver.make_path_stepper(su, sc, st)
            for _ in range(sc.path.anderson_memory + 2):  # a full history
                driver.advance(st, sp)
            it = lambda: driver.advance(st, sp)  # noqa: E731
        else:
            it = st.step
        it()
        best_w, best_l = np.inf, np.inf
        for _ in range(3):
            l0, t0 = su.engine.lammps_time, time.perf_counter()
            for _ in range(iters):
                it()
            best_w = min(best_w, (time.perf_counter() - t0) / iters)
            best_l = min(best_l, (su.engine.lammps_time - l0) / iters)
        return best_w, best_l
    finally:
        su.close()


def child_peak(text, iters):
    """Peak resident memory (bytes, VmHWM: reset by exec, unlike ru_maxrss) of a fresh
    process doing ``iters`` iterations."""
    code = ("import sys; sys.path.insert(0, %r); from analysis.bench_path import "
            "iteration_time; from pyworkflow.config import scene as S; "
            "iteration_time(S.parse(sys.stdin.read()), %d); "
            "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])"
            ) % (str(ROOT), iters)
    r = subprocess.run([sys.executable, "-c", code], input=text, capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return int(r.stdout.strip().splitlines()[-1]) * 1024


def table_split(quick):
    print("Table 1. One string iteration, main-job scene (1,600 particles, 20 images)")
    res = {}
    for engine in ("per-image", "multi-image"):
        sc = S.parse(scene_text(engine=f'"{engine}"'))
        w, lam = iteration_time(sc, 20 if not quick else 5)
        k = sc.path.images - 2
        res[engine] = dict(wall=w, lammps=lam)
        print(f"  {engine:<11}: wall {w * 1e3:.2f} ms; LAMMPS {lam * 1e3:.2f} ms ({k} images, "
              f"{lam / k * 1e3:.3f} ms each); Python {(w - lam) * 1e3:.2f} ms = "
              f"{(w - lam) / w * 100:.0f} % of the iteration", flush=True)
    ref = res["per-image"]["lammps"]
    w = res["multi-image"]["wall"]
    print(f"  iteration (multi-image) / per-image LAMMPS time of its images = {w / ref:.2f} "
          f"(goal <= 1.25); LAMMPS part {ref / res['multi-image']['lammps']:.2f}x faster")
    return dict(wall=w, lammps=res["multi-image"]["lammps"], per_image=res["per-image"])


def table_scaling(quick):
    print("Table 2. Time per iteration and peak memory against N and K")
    print("| N | images | wall per iteration [ms] | LAMMPS [ms] | wall per particle-image | peak RSS [MB] | RSS per particle-image [kB] |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    base = child_peak(scene_text(box=10.0, images=3), 1)
    sizes = [(25.0, 20), (50.0, 20)] + ([] if quick else [(100.0, 20)])
    sizes += [(20.0, 16), (20.0, 32)] + ([] if quick else [(20.0, 64)])
    for box, K in sizes:
        sc = S.parse(scene_text(box=box, images=K))
        n = int(round(box / sc.particles.spacing)) ** 2
        w, lam = iteration_time(sc, 3 if box >= 100 else 5)
        peak = child_peak(scene_text(box=box, images=K), 2)
        per = w / (n * (K - 2)) * 1e3
        mem = (peak - base) / (n * K) / 1024
        rows.append(dict(N=n, K=K, wall=w, lammps=lam, peak=peak, mem_per=mem))
        print(f"| {n} | {K} | {w * 1e3:.1f} | {lam * 1e3:.1f} | {per * 1e3:.3f} µs | {peak / 2**20:.0f} | {mem:.2f} |",
              flush=True)
    return rows


def table_ranks(repeat=3):
    print("Table 3. 1 against 2 MPI ranks, main-job scene, one string iteration")
    mpirun = Path(sys.executable).parent / "mpirun"
    code = ("import sys; sys.path.insert(0, %r); from analysis.bench_path import iteration_time, scene_text; "
            "from pyworkflow.config import scene as S; from pyworkflow.runtime import parallel; sc = S.parse(scene_text()); "
            "w, l = iteration_time(sc, 20); ws, ls = iteration_time(sc, 20, stepper=True); "
            "c = parallel.world(); print('RES', c.size, w, l, ws, ls) if c.root else None") % str(ROOT)
    out = {}
    for rep in range(repeat):  # 1 and 2 ranks alternately; the minimum of each (noise)
        for np_ in (1, 2):
            cmd = [sys.executable, "-c", code] if np_ == 1 else [str(mpirun), "-np", "2", sys.executable, "-c", code]
            r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
            line = [x for x in r.stdout.splitlines() if x.startswith("RES")]
            if not line:
                print(f"  {np_} rank(s): failed: {r.stderr[-500:]}")
                return out
            _, size, w, lam, ws, ls = line[0].split()
            old = out.get(np_, (np.inf, np.inf))
            out[np_] = (min(old[0], float(w)), min(old[1], float(ws)))
            print(f"  {np_} rank(s): step {float(w) * 1e3:.2f} ms (LAMMPS on rank 0 {float(lam) * 1e3:.2f} ms); "
                  f"whole iteration with the Anderson stepper {float(ws) * 1e3:.2f} ms", flush=True)
    if 1 in out and 2 in out:
        print(f"  minimum of {repeat}: 1 rank step {out[1][0] * 1e3:.2f}, iteration {out[1][1] * 1e3:.2f} ms; "
              f"2 ranks step {out[2][0] * 1e3:.2f}, iteration {out[2][1] * 1e3:.2f} ms")
        print(f"  speed-up on 2 ranks: step {out[1][0] / out[2][0]:.2f}x, whole iteration "
              f"{out[1][1] / out[2][1]:.2f}x (goal >= 1.8x)")
    return out


def table_converged(paths):
    print("Table 4. Time to a converged path (whole run: set-up, relaxations, string)")
    print("| scene | stepper | iterations | barrier | wall [s] | LAMMPS [s] | image sweeps |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for p in paths:  # the main scene with both steppers, the others with their default
        for stepper in (("explicit", "anderson") if Path(p) == MAIN else ("auto",)):
            text = Path(p).read_text()
            if stepper == "auto":
                pass
            elif "stepper =" in text:
                text = re.sub(r"(?m)^stepper = .*$", f'stepper = "{stepper}"', text)
            else:
                text = text.replace("[path]\n", f'[path]\nstepper = "{stepper}"\n')
            sc = S.parse(text)
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                su = driver.setup(sc)
                l0 = su.engine.lammps_time
                st = driver.run_path(sc, os.path.join(tmp, "p.h5"), quiet=True, su=su)
                wall = time.perf_counter() - t0
                lam = su.engine.lammps_time - l0
                su.close()
            _, l_sweep = iteration_time(sc, 3)
            if stepper == "auto":
                from pyworkflow.config.plan import stepper_of

                stepper = f"{stepper_of(sc)[0]} (default)"
            rows.append(dict(scene=sc.name, stepper=stepper, iterations=st.iteration, barrier=st.barrier,
                             wall=wall, lammps=lam, sweeps=wall / l_sweep, converged=st.converged))
            print(f"| {sc.name} | {stepper} | {st.iteration}{'' if st.converged else ' (not converged)'} | "
                  f"{st.barrier:.5g} | {wall:.1f} | {lam:.1f} | {wall / l_sweep:.0f} |", flush=True)
    return rows


def _periodic(text, name):
    """The scene text without its [wall] (and [wall.pattern]) tables, renamed."""
    out = re.sub(r"(?ms)^\[wall(\.pattern)?\].*?(?=^\[)", "", text)
    return re.sub(r'(?m)^name = ".*"', f'name = "{name}"', out, count=1)


def table_walls(iters=10):
    """Table 5: one string iteration of wall-2d (800 fluid atoms between mirror walls, 320
    mirror images) against the same fluid in the periodic 20 x 10 box without walls, and of
    grooves-2d (400 fluid atoms, 128 + 48 images) against the periodic 8 x 14 box (448
    atoms), per fluid particle-image, measured alternately in this run."""
    from pyworkflow.physics.walls import fluid_positions

    print("\n5. walls: one string iteration against the same fluid in the periodic box without walls")
    print("| scene | fluid atoms | images | wall s/iteration | LAMMPS s/iteration | us per fluid particle-image |")
    print("|---|---|---|---|---|---|")
    out = {}
    for wall_name, periodic_name in (("wall-2d", "periodic 20x10"), ("grooves-2d", "periodic 8x14")):
        text = (ROOT / "inputs" / "scenes" / f"{wall_name}.toml").read_text()
        rows = {}
        for _ in range(2):  # alternate, keep the best of each
            for name, t in ((wall_name, text), (periodic_name, _periodic(text, periodic_name.replace(" ", "-")))):
                sc = S.parse(t)
                n = len(fluid_positions(sc)) if sc.wall is not None else int(np.prod([L / sc.particles.spacing for L in sc.box]))
                w, l = iteration_time(sc, iters)
                per = w / (n * (sc.path.images - 2)) * 1e6
                if name not in rows or w < rows[name][0]:
                    rows[name] = (w, l, per, n, sc.path.images)
        for name, (w, l, per, n, K) in rows.items():
            print(f"| {name} | {n} | {K} | {w:.4f} | {l:.4f} | {per:.3f} |")
        ratio = rows[wall_name][2] / rows[periodic_name][2]
        print(f"{wall_name} / {periodic_name}: {ratio:.2f} per fluid particle-image")
        out[wall_name] = dict(rows=rows, ratio=ratio)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller sizes, fewer repetitions")
    ap.add_argument("--scenes", action="store_true", help="table 4 for every scene in inputs/scenes/")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    res = dict(split=table_split(a.quick), scaling=table_scaling(a.quick), ranks=table_ranks())
    paths = sorted((ROOT / "inputs" / "scenes").glob("*.toml")) if a.scenes else [MAIN]
    res["converged"] = table_converged(paths)
    res["walls"] = table_walls()
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
