#!/usr/bin/env python
"""Equality and determinism of the array engine on a GPU (part of analysis/device_engines.sh).

For a 2D (N = 2,500) and a 3D (N = 4,096) lattice with random masses and momenta around a
droplet, K = 8 images: the array engine on ``--device`` against the LAMMPS multi-image
engine (1e-12 relative to the largest entry, as tests/test_array_engine.py on the CPU),
and the array engine twice on the same input (bit for bit, or the largest difference:
the engine's pair sums run over the slots of its table in a fixed order, without
scatter-adds, so bit for bit is expected; the run with
XLA_FLAGS=--xla_gpu_deterministic_ops=true is kept as a second check).  Prints one line per case; exit 1 if an equality fails.

Usage: .venv/bin/python analysis/device_check_array.py [--device gpu]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from pyworkflow.arrays.engine import ArrayEngine  # noqa: E402
from pyworkflow.lammps.engine import MultiImageEngine  # noqa: E402
from pyworkflow.lammps.session import PairSettings  # noqa: E402
from pyworkflow.physics.lattice import square_lattice  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="gpu")
    a = ap.parse_args(argv)
    pair = PairSettings(sigma=0.6, kappa=1.0, fe=("doublewell", 0.5, 1.0, 3.0), cutoff=1.8,
                        eta=(2.0, 6.0), split=True, kernel="tapered", stabilize=0.2)
    ok = True
    for box in ((25.0, 25.0), (8.0, 8.0, 8.0)):
        x = square_lattice(box, 0.5)
        n, d = x.shape
        K = 8
        rng = np.random.default_rng(3)
        r = np.linalg.norm(x - 0.5 * np.asarray(box), axis=1)
        rho = 1.0 + 0.8 * (1.0 - np.tanh(r - 0.3 * min(box)))
        M = (rho * np.prod(box) / n)[None] * rng.uniform(0.85, 1.15, (K, n))
        P = 0.3 * M[:, :, None] * rng.standard_normal((K, n, d))
        ref = MultiImageEngine(box, x, pair, images=K, masses=M[0])
        arr = ArrayEngine(box, x, pair, masses=M[0], device=a.device,
                          notice=lambda s: print("notice:", s))
        fa = ref.evaluate_images(M, P, want_mu=True)
        fb = arr.evaluate_images(M, P, want_mu=True)
        fb2 = arr.evaluate_images(M, P, want_mu=True)
        errs = {}
        for k in ("free_energy", "fc", "ff", "mu"):
            u, v, w = getattr(fa, k), getattr(fb, k), getattr(fb2, k)
            errs[k] = float(np.abs(u - v).max() / np.abs(u).max())
            errs[k + " run-to-run"] = float(np.abs(v - w).max() / np.abs(u).max())
        good = all(v <= 1e-12 for k, v in errs.items() if "run" not in k)
        ok &= good
        print(f"{d}D N = {n} K = {K} on {arr.device.platform}: "
              + ", ".join(f"{k} {v:.1e}" for k, v in errs.items())
              + ("" if good else "  FAILED (> 1e-12)"), flush=True)
        ref.close()
        arr.close()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
