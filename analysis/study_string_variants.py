"""Study: variants of the projected string method on the main-job scene.

Checks the map of DESIGN.md §3 (what a private prototype measured) on this code:
string variant (projected/simplified), tangent (upwind/centered), momentum weight
lambda, reparametrization (linear/cubic), pseudo-time step, kernel cutoff, number of
images.  Each row is one full path computation (`driver.run_path`) from the same
relaxed endpoints; it prints iterations to the tolerance, the barrier (energy, lj
units), max|v_I| at the transition state relative to its largest value, and the wall
time (s).

Run:  PYTHONPATH=. .venv/bin/python analysis/study_string_variants.py [--max-iter N] [--only NAME...]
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

VARIANTS = {
    "default": {},
    "projected": {"path.update": "projected"},
    "centered-tangent": {"path.tangent": "centered", "path.update": "projected"},
    "lambda=0.1": {"path.momentum_weight": 0.1},
    "lambda=1": {"path.momentum_weight": 1.0},
    "lambda=10": {"path.momentum_weight": 10.0},
    "cubic": {"path.reparam": "cubic", "path.update": "projected"},
    "dt=0.05": {"path.dt": 0.05},
    "dt=0.15": {"path.dt": 0.15, "path.relax_dt": 0.1},
    "dt=0.2": {"path.dt": 0.2, "path.relax_dt": 0.1},
    "tol=1e-4": {"path.tol": 1e-4},
    "images=10": {"path.images": 10},
    "images=40": {"path.images": 40},
    "cutoff=2sigma": {"particles.cutoff": 1.2},
    "no-climb": {"path.climb": False},
}


def scene_with(overrides):
    sc = S.load(SCENE)
    for key, val in overrides.items():
        table, name = key.split(".")
        setattr(getattr(sc, table), name, val)
    return S.validate(sc)


def run(name, overrides, max_iter, tmp):
    sc = scene_with(overrides)
    t = time.perf_counter()
    try:
        st = driver.run_path(sc, os.path.join(tmp, f"{name}.h5"), quiet=True, max_iter=max_iter)
    except Exception as e:  # a diverged variant is a result too
        return dict(name=name, error=str(e).split(";")[0][:60], wall=time.perf_counter() - t)
    v = st.vmax
    return dict(name=name, it=st.iteration, conv=st.converged, res=st.residual, barrier=st.barrier,
                vts=v[st.saddle_index] / v.max(), k=st.saddle_index, wall=time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-iter", type=int, default=2000)
    ap.add_argument("--only", nargs="*", default=None)
    a = ap.parse_args()
    names = a.only or list(VARIANTS)
    print(f"scene {SCENE}; tolerance {S.load(SCENE).path.tol} on the relative normal residual")
    print(f"{'variant':18s} {'iter':>5s} {'conv':>5s} {'residual':>9s} {'barrier':>9s} "
          f"{'|v|TS/max':>9s} {'k*':>3s} {'wall s':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in names:
            r = run(n, VARIANTS[n], a.max_iter, tmp)
            if "error" in r:
                print(f"{n:18s} failed: {r['error']} ({r['wall']:.0f} s)", flush=True)
                continue
            print(f"{n:18s} {r['it']:5d} {str(r['conv']):>5s} {r['res']:9.2e} {r['barrier']:9.5f} "
                  f"{r['vts']:9.2e} {r['k']:3d} {r['wall']:7.1f}", flush=True)


if __name__ == "__main__":
    main()
