#!/usr/bin/env python
"""The cost of one iteration of the minimum action method on the fluid (issue 22: at most
3x one string iteration on the same images) on the tiny scene at c = 0 (tests/conftest.py,
400 particles), both on the array engine in this process:

* the string (path.engine = "array", the defaults): its wall time per iteration, the
  median of the differences of history/wall_time (K - 2 interior images evaluated once
  per iteration, one batched call);
* the minimum action method from the string's path (per-mode preconditioner, the
  fluid's default; the Gauss rule's 3 nodes per segment, so 3 (K - 1) states per
  evaluation of S and its gradient): ``--iters`` L-BFGS iterations after ``--warm``
  iterations (the JAX compilations), their wall time per iteration, and per iteration:
  evaluations of S and its gradient (line-search trials included), drift evaluations
  (one state each), vector-Jacobian products of the drift (one state each), applications
  of the friction matrix R (one state each: the conjugate gradients of the metric solve
  and their start) and the metric's mass derivatives.

    .venv/bin/python analysis/bench_mam_iteration.py --images 7 13 25
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))

from conftest import tiny_scene  # noqa: E402

from pyworkflow.path import driver  # noqa: E402
from pyworkflow.path import mam as M  # noqa: E402
from pyworkflow.path.action import path_action  # noqa: E402
from pyworkflow.path.mam_fluid import FluidSystem  # noqa: E402
from pyworkflow.path.setup import setup  # noqa: E402


class Counted(FluidSystem):
    """FluidSystem counting the states it evaluates (per kind)."""

    def __init__(self, flow):
        super().__init__(flow)
        self.count = dict(objective=0, drift=0, vjp=0, friction=0, mass_derivative=0)

    def f(self, Q, P):
        self.count["objective"] += 1  # objective() calls f once per evaluation of S
        self.count["drift"] += len(Q)
        return super().f(Q, P)

    def f_vjp(self, Q, P, W):
        self.count["vjp"] += len(Q)
        return super().f_vjp(Q, P, W)

    def _apply_R(self, Q, X):
        self.count["friction"] += len(Q)
        return super()._apply_R(Q, X)

    def quad_grad(self, Q, Y):
        self.count["mass_derivative"] += len(Q)
        return super().quad_grad(Q, Y)


def bench(K, iters, warm):
    sc = tiny_scene(images=K, engine='"array"')
    with tempfile.TemporaryDirectory() as tmp:
        st = driver.run_path(sc, os.path.join(tmp, "string.h5"), quiet=True)
    wt = np.asarray(st.history["wall_time"])
    t_string = float(np.median(np.diff(wt)))
    su = setup(sc)
    try:
        fs = Counted(su.flow)
        fs.reference(st.mass[0])
        pa = path_action(su.flow, st.mass, st.momentum)
        tau = np.where(np.isfinite(pa.dt) & (pa.dt > 0), pa.dt, 1.0)
        P0 = st.momentum.reshape(K, -1).copy()
        path = M.Path(M.integrate_q(st.mass[0], P0, tau, fs), P0, tau)
        kw = dict(qB=st.mass[-1], rounds=1, mu=100.0)
        r = M.minimize_action(path, fs, inner=warm, **kw)  # compilations, eigenmodes
        for k in fs.count:
            fs.count[k] = 0
        t0 = time.perf_counter()
        r = M.minimize_action(r.path, fs, inner=iters, lam=r.lam, **kw)
        t_mam = (time.perf_counter() - t0) / max(r.iterations, 1)
        per = {k: v / max(r.iterations, 1) for k, v in fs.count.items()}
    finally:
        su.close()
    return dict(K=K, string_it=st.iteration, t_string=t_string, t_mam=t_mam, its=r.iterations, per=per)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, nargs="+", default=[7, 13, 25])
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--warm", type=int, default=3)
    args = ap.parse_args()
    rows = []
    for K in args.images:
        w = bench(K, args.iters, args.warm)
        rows.append(w)
        print(w, flush=True)
    print(f"\n{'images':>6} {'string s/it':>11} {'mam s/it':>9} {'ratio':>6} {'S evals/it':>10} "
          f"{'drift/it':>8} {'vjp/it':>7} {'R appl/it':>9} {'dR/dm/it':>8} {'(string: images/it)':>19}")
    for w in rows:
        p = w["per"]
        print(f"{w['K']:>6} {w['t_string']:>11.4f} {w['t_mam']:>9.3f} {w['t_mam'] / w['t_string']:>6.1f} "
              f"{p['objective']:>10.2f} {p['drift']:>8.1f} {p['vjp']:>7.1f} {p['friction']:>9.1f} "
              f"{p['mass_derivative']:>8.1f} {w['K'] - 2:>19}")


if __name__ == "__main__":
    main()
