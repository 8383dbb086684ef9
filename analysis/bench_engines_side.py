#!/usr/bin/env python
"""The LAMMPS multi-image engine and the array engine side by side in one process: their
``evaluate_images(M, P, want_mu=True)`` calls alternate (so that both see the same load
of a shared machine), R = 10 rounds after one warm-up call each; prints the best and the
median µs per particle-image and the ratio array / LAMMPS.  Same states as
analysis/bench_engines.py (the main job's physics on a square lattice, K images of random
masses and momenta around a droplet).  Run with one thread for both:

    OMP_NUM_THREADS=1 XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
        .venv/bin/python analysis/bench_engines_side.py 2500,10000 16
"""
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import numpy as np  # noqa: E402

from pyworkflow.arrays.engine import ArrayEngine  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402
from pyworkflow.lammps.engine import MultiImageEngine, pair_settings  # noqa: E402
from pyworkflow.physics.lattice import square_lattice  # noqa: E402

ROUNDS = 10


def side_by_side(n, K):
    """One line: best and median µs per particle-image of both engines, their ratio."""
    side = 0.5 * round(n ** 0.5)
    box = (side, side)
    x = square_lattice(box, 0.5)
    n = len(x)
    pair = pair_settings(S.load(os.path.join(ROOT, "inputs", "scenes", "droplet-2d-small.toml")))
    rng = np.random.default_rng(1)
    r = np.linalg.norm(x - 0.5 * np.asarray(box), axis=1)
    rho = 1.2 + 0.8 * (1 - np.tanh(r - 0.25 * side))
    M = (rho * 0.25)[None] * rng.uniform(0.9, 1.1, (K, n))
    P = 0.2 * M[:, :, None] * rng.standard_normal((K, n, 2))
    lmp = MultiImageEngine(box, x, pair, images=K)
    arr = ArrayEngine(box, x, pair, device="cpu", notice=lambda s: None)
    calls = dict(lammps=lambda: lmp.evaluate_images(M, P, want_mu=True),
                 array=lambda: arr.evaluate_images(M, P, want_mu=True))
    for f in calls.values():
        f()  # warm-up (the array engine compiles)
    us = {k: [] for k in calls}
    for _ in range(ROUNDS):
        for k, f in calls.items():
            t = time.perf_counter()
            f()
            us[k].append((time.perf_counter() - t) / (n * K) * 1e6)
    lmp.close()
    arr.close()
    bl, ba = min(us["lammps"]), min(us["array"])
    ml, ma = np.median(us["lammps"]), np.median(us["array"])
    print(f"N={n} K={K}: LAMMPS best {bl:.3f} median {ml:.3f} us; array best {ba:.3f} "
          f"median {ma:.3f} us; ratio array/LAMMPS best {ba / bl:.2f} median {ma / ml:.2f}",
          flush=True)


if __name__ == "__main__":
    for N in map(int, (sys.argv[1] if len(sys.argv) > 1 else "2500,10000").split(",")):
        side_by_side(N, int(sys.argv[2]) if len(sys.argv) > 2 else 16)
