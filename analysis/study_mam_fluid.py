#!/usr/bin/env python
"""The constrained minimum action method on the fluid (issue 22): the tiny scene of
tests/conftest.py at c = 0 (400 particles, 7 images by default, a gradient system, so the minimum
action equals the barrier in the continuum limit), from the string's path, with two
preconditioners of the momenta:

* "images": pyworkflow.path.mam.Preconditioner, tridiagonal in the images (the package's
  default before the per-mode one; still the fallback above mam_fluid.MODAL_MAX);
* "modal": pyworkflow.path.mam_fluid.ModalPreconditioner (what `path --method gmam` uses
  on the fluid): per eigenmode lambda of the friction matrix R at A, the tridiagonal in
  the images of the kinetic term (1/lambda) sum |dx|^2 / tau plus the friction term
  (lambda tau / m^2) |xbar|^2 (x = B^-1 P, the particle-noise coordinates).

Printed per round (``--inner`` L-BFGS iterations, 100): S and S / barrier (the string's
barrier at that number of images), the longest segment in (m, P) over the mean; at the
end the segment durations, the segment actions, the segment lengths over their mean and
H - H_A along the path.  ``--quad``: the segments' quadrature (pyworkflow.path.mam.
quadrature; 3 Gauss-Legendre nodes on each segment's admissible path, the default; 0 the
former midpoint rule).

Measured before the quadrature (midpoint rule): "images" creeps, 1.262, 1.251, ... 1.242
x barrier after 600 iterations; "modal" falls below the barrier (0.302, 0.139, 0.116 x
after 100, 200, 300, remeasured with --quad 0), with one segment 4.3x the mean length
and tau = 146 carrying the path from vapor (H - H_A = 0.009) to droplet (-0.30): the
midpoint rule evaluates the drift at the segment's mean state only.

Measured with 3 Gauss-Legendre nodes ("modal", this machine under a load of 5 on 2
cores; S over 0.419181, the 7-image string's barrier, the brief's reference; the 13-image
string stopped unconverged at 3000 iterations with barrier 0.409, the 25-image one
converged with 0.419266):

    images  iterations  S          S / 0.419181  longest / mean  wall
    7       1600        0.454856   1.0851        1.68            1169 s (--inner 200 --stol 1e-4)
    13      600         0.431096   1.0284        1.31            807 s
    25      600         0.426108   1.0165        1.57            2221 s
    7 (midpoint rule)   300   0.048756   0.1163   4.27           102 s
    7 ("images")        300   0.469571   1.1202   1.26           245 s

every value above the barrier and falling with the images; at 7 images S settled (the
last 200 iterations changed it by 9.7e-5 relative), at 13 and 25 it still falls by 1e-3
relative per 100 iterations.  With the images' tridiagonal preconditioner ("images",
what gmam_run used before the per-mode one moved into the package) the Gauss rule also
stays above: 1.1297, 1.1220, 1.1202 after 100, 200,
300 iterations (the midpoint rule: 1.262 ... 1.242 after 600).  The images sample the saddle (13: H - H_A = 0.4164,
0.4148 at images 4, 5; 25: 0.4191 at image 9) and the action up to there matches it
(13: 0.4229 up to image 4; 25: 0.4198 up to image 9); at 25 images most of the rest,
0.0058, is in the last two segments (the end at the droplet B, which the exact path
reaches in infinite time).  The same rule on the double well across its saddle
(tests/test_mam.py) converges from above: 1.0392, 1.0105, 1.0026, 1.0012, 1.0003 x at 5,
7, 13, 25, 49 images.

The move into the package (mam_fluid.ModalPreconditioner) changed no number: S 0.583920
after 10 iterations at 7 images with the study's former class and with the package's.
The command line's runs (the end masses exact, rounds of 100): analysis/
study_mam_fluid_cli.py, README "On the fluid at c = 0".

    .venv/bin/python analysis/study_mam_fluid.py modal 20 --images 7 --inner 200 --stol 1e-4
    .venv/bin/python analysis/study_mam_fluid.py modal 6 --images 13     # ~2.5 min per round
    .venv/bin/python analysis/study_mam_fluid.py modal 6 --images 25     # ~5 min per round
    .venv/bin/python analysis/study_mam_fluid.py modal 3 --images 7 --quad 0
    .venv/bin/python analysis/study_mam_fluid.py images 3 --images 7
"""

from __future__ import annotations

import os
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))

from conftest import tiny_scene  # noqa: E402

from pyworkflow.path import driver  # noqa: E402
from pyworkflow.path import mam as M  # noqa: E402
from pyworkflow.path.action import path_action  # noqa: E402
from pyworkflow.path.mam_fluid import FluidSystem, ModalPreconditioner  # noqa: E402
from pyworkflow.path.setup import setup  # noqa: E402


def main():
    import argparse
    import time

    ap = argparse.ArgumentParser()
    ap.add_argument("which", nargs="?", default="images", choices=["images", "modal"])
    ap.add_argument("rounds", nargs="?", type=int, default=2)
    ap.add_argument("--images", type=int, default=7)
    ap.add_argument("--quad", type=int, default=M.QUAD, help="Gauss points per segment (0: midpoint rule)")
    ap.add_argument("--inner", type=int, default=100)
    ap.add_argument("--stol", type=float, default=0.0, help="stop when S changes by less (relative) over a round")
    args = ap.parse_args()
    which, rounds, K = args.which, args.rounds, args.images
    sc = tiny_scene(images=K, engine='"array"')
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        st = driver.run_path(sc, os.path.join(tmp, "string.h5"), quiet=True)
    su = setup(sc)
    fs = FluidSystem(su.flow)
    fs.reference(st.mass[0])
    P0 = st.momentum.reshape(K, -1).copy()
    pa = path_action(su.flow, st.mass, st.momentum)
    tau = np.where(np.isfinite(pa.dt) & (pa.dt > 0), pa.dt, 1.0)
    path = M.Path(M.integrate_q(st.mass[0], P0, tau, fs), P0, tau)
    S_str = M.action(path, fs, args.quad)
    print(f"string: {st.iteration} iterations, barrier {st.barrier:.6f} (energy), {K} images; "
          f"its path's action (quad {args.quad}) {S_str / st.barrier:.4f} x barrier "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    # "modal": the package's default for the fluid (FluidSystem.preconditioner ->
    # ModalPreconditioner, the eigenmodes of R at A); "images": the tridiagonal in the images
    if which == "modal":
        pre = lambda p: ModalPreconditioner(fs, p.tau, p.P[1:-1], *fs.modes())  # noqa: E731
    else:
        pre = lambda p: M.Preconditioner(p.tau)  # noqa: E731
    t0, its, prev = time.perf_counter(), 0, None
    for r in range(rounds):
        res = M.minimize_action(path, fs, qB=st.mass[-1], rounds=1, inner=args.inner, mu=100.0,
                                exact=True, quad=args.quad, preconditioner=pre)
        path, its = res.path, its + res.iterations
        X = np.hstack([path.Q, path.P])
        dl = np.linalg.norm(np.diff(X, axis=0), axis=1)
        print(f"{which} quad {args.quad} K {K}: {its} iterations, S {res.S:.6f} = "
              f"{res.S / st.barrier:.4f} x barrier, longest segment {dl.max() / dl.mean():.2f} x mean, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        if prev is not None and abs(res.S - prev) <= args.stol * abs(res.S):
            break
        prev = res.S
    dS = M.segment_actions(path, fs, args.quad)[0]
    fr = su.flow.forces(path.Q, path.P.reshape(K, -1, fs.d))
    H = fr.free_energy + su.flow.kinetic(path.Q, path.P.reshape(K, -1, fs.d))
    print("tau (time):", np.round(path.tau, 2))
    print("segment actions (energy):", np.round(dS, 4))
    print("segment length / mean:", np.round(dl / dl.mean(), 2))
    print("H - H_A (energy):", np.round(H - H[0], 4))
    su.close()


if __name__ == "__main__":
    main()
