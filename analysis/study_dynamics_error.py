#!/usr/bin/env python
"""Error of the fluctuating dynamics against time step and run time (issue 9, part 2):
the kinetic temperature <T> against kT (fluctuation-dissipation: exact in the dt -> 0
limit) and the structure factor S(k) at small k against the discrete Gaussian theory
S_RPA (``pyworkflow.testing.reference.structure_factor_rpa``), for the noisy uniform vapor of
``tests/test_validation_fluid.py`` (10 x 10 box, 400 particles, double well, rho 1.2,
kT 0.01, eta 1).

S_small = the error-weighted mean of S/S_RPA over the shells k <= 1.3 (|n|^2 <= 4:
12 wave vectors), with its standard error from 10 time blocks; the reference for its
numerical error is the run with the smallest dt and the longest run time (the RPA
itself misses an O(kT) correction, measured 1.06-1.09 at small k: the report lists
S_small itself and its change with dt and run time).

Usage::

    .venv/bin/python analysis/study_dynamics_error.py [--dts 0.005 0.01 0.02 0.04 0.06]
        [--runs 75 150 300 600] [--out analysis/out/dynamics_error.json]

About 5 min (the dt = 0.005 run is the longest).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.testing import reference as V  # noqa: E402

KT, RHO = 0.01, 1.2


def one(dt, t_run, seed=3):
    res = V.sample_structure_factor(L=10.0, rho=RHO, kT=KT, dt=dt, t_eq=20.0, t_run=t_run, every=0.5,
                                    seed=seed)
    k, S, se = res["k"], res["S"], res["se"]
    srpa = V.structure_factor_rpa(k, RHO, res["m"], KT)
    band = res["n2"] <= 4
    r = S[band] / srpa[band]
    w = 1.0 / (se[band] / srpa[band]) ** 2
    mean = float((r * w).sum() / w.sum())
    err = float(1.0 / math.sqrt(w.sum()))
    return dict(dt=dt, t_run=t_run, T=res["T"], T_error=res["T"] / KT - 1, S_small=mean, S_small_se=err,
                wall=res["wall"], load=os.getloadavg()[0], rho_max=res["rho_max"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dts", type=float, nargs="*", default=[0.005, 0.01, 0.02, 0.04, 0.06])
    ap.add_argument("--runs", type=float, nargs="*", default=[75.0, 150.0, 300.0, 600.0])
    ap.add_argument("--out", default=str(ROOT / "analysis" / "out" / "dynamics_error.json"))
    a = ap.parse_args()
    out = Path(a.out)
    data = json.loads(out.read_text()) if out.exists() else dict(rows=[])
    done = {(r["dt"], r["t_run"]) for r in data["rows"]}
    plan = [(dt, 300.0) for dt in a.dts] + [(0.02, t) for t in a.runs]
    for dt, t in plan:
        if (dt, t) in done:
            continue
        try:
            r = one(dt, t)
        except Exception as e:  # noqa: BLE001 - a blown-up step is a result
            r = dict(dt=dt, t_run=t, error=f"{type(e).__name__}: {e}")
        data["rows"].append(r)
        done.add((dt, t))
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(data, indent=1))
        print({k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items()}, flush=True)
    ok = [r for r in data["rows"] if "S_small" in r]
    if ok:
        ref = min(ok, key=lambda r: (r["dt"], -r["t_run"]))
        refS = ref["S_small"]
        for r in data["rows"]:
            if "S_small" in r:
                r["S_small_error"] = r["S_small"] / refS - 1
        data["summary"] = (f"Reference for S_small: dt = {ref['dt']}, run time {ref['t_run']} "
                           f"(S_small = {refS:.4f} ± {ref['S_small_se']:.4f} times S_RPA).")
        out.write_text(json.dumps(data, indent=1))


if __name__ == "__main__":
    main()
