"""Benchmark of the path search (a script, not a test).

1. One string iteration: wall time of `PathString.step()` against the time LAMMPS
   spends in that iteration's force evaluations (`run 1 pre no post no` per image),
   averaged over many iterations of a converged string; prints the Python share.
2. Time to a converged path of the scene from scratch (`driver.run_path`: geometry,
   LAMMPS set-up, endpoint relaxation, string), with the split.

Run:  PYTHONPATH=. .venv/bin/python analysis/bench_path.py [SCENE.toml] [--iters N]
(machine: whatever runs it; the numbers are wall-clock seconds on one core for LAMMPS)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from pyworkflow import driver  # noqa: E402
from pyworkflow import scene as S  # noqa: E402
from pyworkflow.string import PathString  # noqa: E402

DEFAULT = os.path.join(os.path.dirname(HERE), "inputs", "scenes", "droplet-2d-small.toml")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default=DEFAULT)
    ap.add_argument("--iters", type=int, default=100)
    a = ap.parse_args()
    sc = S.load(a.scene)
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "p.h5")
        t0 = time.perf_counter()
        su = driver.setup(sc)
        t_setup = time.perf_counter() - t0
        eng = su.engine
        l0 = eng.lammps_time
        t1 = time.perf_counter()
        st = driver.run_path(sc, out, quiet=True, su=su)
        t_path = time.perf_counter() - t1
        l_path = eng.lammps_time - l0
        print(f"scene {sc.name}: {su.geometry.n} particles, {sc.path.images} images")
        print(f"time to converged path: {t_setup + t_path:.1f} s  (set-up {t_setup:.1f} s, "
              f"endpoints + string {t_path:.1f} s of which LAMMPS {l_path:.1f} s); "
              f"{st.iteration} iterations, converged {st.converged}, barrier {st.barrier:.5f}")
        # per-iteration split on the converged string
        fe = su.flow.forces(st.mass[[0, -1]], st.momentum[[0, -1]]).free_energy
        ps = PathString(su.flow, st.mass, st.momentum, sc.path, *fe)
        ps.iteration = st.iteration
        ps.step()
        l0, t0 = eng.lammps_time, time.perf_counter()
        for _ in range(a.iters):
            ps.step()
        wall = (time.perf_counter() - t0) / a.iters
        lam = (eng.lammps_time - l0) / a.iters
        print(f"one iteration: {wall * 1e3:.2f} ms wall, {lam * 1e3:.2f} ms in LAMMPS "
              f"({(sc.path.images - 2)} force evaluations, {lam / (sc.path.images - 2) * 1e3:.3f} ms each); "
              f"Python adds {(wall - lam) / lam * 100:.0f} % (goal: at most 20 %)")
        su.close()


if __name__ == "__main__":
    main()
