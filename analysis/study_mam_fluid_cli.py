#!/usr/bin/env python
"""The minimum action path of the tiny fluid scene at c = 0 (tests/conftest.py: 400
particles, a gradient system) as the command line computes it,

    python -m pyworkflow path tiny-K.toml -o OUT/tiny-K.h5 --method gmam --max-iter ROUNDS

(path.gmam_inner = INNER L-BFGS iterations per round, path.gmam_tol = TOL; the per-mode
preconditioner of pyworkflow.path.mam_fluid, the augmented Lagrangian's end condition;
the string first, into OUT/tiny-K-string.h5), for each number of images K, then the
table: S (energy), S over the 7-image string's barrier 0.419181 (the reference of
analysis/study_mam_fluid.py) and over the string's own barrier at K, rounds, L-BFGS
iterations, whether the run converged (pyworkflow.path.gmam_run: the end gap < 1e-6, S
changed by less than TOL over the last round, no segment longer than 3x the mean), the
longest segment over the mean, the end gap and the wall time of the minimization.
``--resume`` continues the runs of OUT (more rounds: a larger ROUNDS); ``--table`` only
prints the table of OUT's files.

    .venv/bin/python analysis/study_mam_fluid_cli.py --images 7 13 25 --rounds 16 --inner 100 --tol 1e-4
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests"))

from conftest import TINY_SCENE  # noqa: E402

REF = 0.419181  # the 7-image string's barrier (energy)


def scene_file(out, K, inner, tol):
    text = TINY_SCENE.replace("images = 7", f"images = {K}")
    text = text.replace("relax_tol = 3e-4", f"relax_tol = 3e-4\ngmam_inner = {inner}\ngmam_tol = {tol}")
    p = os.path.join(out, f"tiny-{K}.toml")
    with open(p, "w") as f:
        f.write(text)
    return p


def row(out, K):
    h5 = os.path.join(out, f"tiny-{K}.h5")
    with h5py.File(os.path.join(out, f"tiny-{K}-string.h5"), "r") as f:
        bar = float(f.attrs["barrier"])
        it_s = int(f.attrs["iteration"])
    with h5py.File(h5, "r") as f:
        S = float(f.attrs["action"])
        rounds = int(f.attrs["iteration"])
        conv = bool(f.attrs["converged"])
        hist = f["history/barrier"][...]
        wall = f["history/wall_time"][...]
        gap = float(f["mam"].attrs["gap"]) if "gap" in f["mam"].attrs else float("nan")
        M_, P_ = f["images/mass"][...], f["images/momentum"][...]
    X = np.hstack([M_.reshape(K, -1), P_.reshape(K, -1)])
    dl = np.linalg.norm(np.diff(X, axis=0), axis=1)
    return dict(K=K, S=S, ref=S / REF, own=S / bar, bar=bar, it_s=it_s, rounds=rounds, conv=conv,
                spread=dl.max() / dl.mean(), gap=gap, wall=wall[-1], hist=hist)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, nargs="+", default=[7, 13, 25])
    ap.add_argument("--rounds", type=int, default=16)
    ap.add_argument("--inner", type=int, default=100)
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--out", default=os.path.join(HERE, "out", "mam_fluid_cli"))
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for K in args.images:
        if args.table:
            break
        sc = scene_file(args.out, K, args.inner, args.tol)
        cmd = [sys.executable, "-m", "pyworkflow", "path", sc, "-o", os.path.join(args.out, f"tiny-{K}.h5"),
               "--method", "gmam", "--max-iter", str(args.rounds), "--quiet"]
        if args.resume:
            cmd.append("--resume")
        print(" ".join(cmd), flush=True)
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        print(r.stdout.strip(), r.stderr.strip()[-400:], f"(exit {r.returncode})", flush=True)
        w = row(args.out, K)
        print(f"K {K}: S after each round / {REF}:", np.round(w["hist"] / REF, 4).tolist(), flush=True)
    print(f"\n{'images':>6} {'rounds':>6} {'L-BFGS it':>9} {'S':>9} {'S/0.419181':>10} {'S/own':>7} "
          f"{'string barrier':>14} {'conv':>5} {'longest/mean':>12} {'gap':>8} {'wall s':>7}")
    for K in args.images:
        try:
            w = row(args.out, K)
        except OSError:
            continue
        print(f"{K:>6} {w['rounds']:>6} {w['rounds'] * args.inner:>9} {w['S']:>9.6f} {w['ref']:>10.4f} "
              f"{w['own']:>7.4f} {w['bar']:>14.6f} {str(w['conv']):>5} {w['spread']:>12.2f} "
              f"{w['gap']:>8.1e} {w['wall']:>7.0f}")


if __name__ == "__main__":
    main()
