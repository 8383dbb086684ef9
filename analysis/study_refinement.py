"""Study: the barrier of the small 2D scene under particle refinement.

Spacing and sigma are refined together (sigma = 1.2 spacing, cutoff 3 sigma,
quadrature 2 points per spacing); the fluid and box are those of
inputs/scenes/droplet-2d-small.toml.  The pseudo-time step is scaled with the
spacing squared (the viscous stability limit of the explicit iteration).  Prints the
barrier (energy, lj units) per resolution and its differences, and the observed
order of convergence from the last three levels (the continuum reference is a later
issue).

Run:  PYTHONPATH=. .venv/bin/python analysis/study_refinement.py [--spacings 0.5 0.4 0.3333333333333333 0.25]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from pyworkflow.path import driver  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402

SCENE = os.path.join(os.path.dirname(HERE), "inputs", "scenes", "droplet-2d-small.toml")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacings", type=float, nargs="*", default=[0.5, 0.4, 1 / 3, 0.25])
    ap.add_argument("--max-iter", type=int, default=4000)
    a = ap.parse_args()
    base = S.load(SCENE)
    rows = []
    print(f"{'spacing':>8s} {'sigma':>6s} {'N':>6s} {'dt':>7s} {'iter':>5s} {'conv':>5s} {'barrier':>10s} {'wall s':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for h in a.spacings:
            sc = S.load(SCENE)
            sc.particles.spacing = h
            sc.particles.sigma = 1.2 * h
            sc.path.dt = base.path.dt * (h / base.particles.spacing) ** 2
            S.validate(sc)
            t = time.perf_counter()
            st = driver.run_path(sc, os.path.join(tmp, f"h{h}.h5"), quiet=True, max_iter=a.max_iter)
            n = st.mass.shape[1]
            rows.append((h, st.barrier))
            print(f"{h:8.4f} {1.2 * h:6.3f} {n:6d} {sc.path.dt:7.4f} {st.iteration:5d} {str(st.converged):>5s} "
                  f"{st.barrier:10.5f} {time.perf_counter() - t:7.1f}", flush=True)
    if len(rows) >= 3:
        import numpy as np
        from scipy.optimize import curve_fit

        h = np.array([r[0] for r in rows])
        b = np.array([r[1] for r in rows])
        (b0, c, p), _ = curve_fit(lambda h, b0, c, p: b0 + c * h**p, h, b, p0=(b[-1], 0.3, 2.0))
        print(f"fit barrier = b0 + c h^p: b0 = {b0:.4f} (h -> 0), c = {c:.3f}, p = {p:.2f}")
        A = np.vstack([np.ones_like(h), h**2]).T
        b0_2, c2 = np.linalg.lstsq(A, b, rcond=None)[0]
        print(f"fit with p = 2: b0 = {b0_2:.4f}, c = {c2:.3f}; max misfit {np.abs(A @ [b0_2, c2] - b).max():.1e}")


if __name__ == "__main__":
    main()
