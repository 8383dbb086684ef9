"""sph/korteweg gives the same numbers with newton on and off and on 1 or 2 MPI
ranks (mpirun of the mpich wheel).

Tolerance 1e-10 relative: the decompositions only reorder floating-point sums
(~300 pair terms of similar size per atom), which changes results at the 1e-14
level; 1e-10 leaves room for that and still catches any missing ghost
contribution (a missing pair is a ~1e-3 relative change).  The pair noise is a
counter-based function of (seed, step, atom tags), so it too must agree.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import random_config

HERE = os.path.dirname(os.path.abspath(__file__))
VENV_BIN = os.path.dirname(sys.executable)
TOL = 1e-10


def run_eval(tmp_path, tag, box, x, m, v, settings, nprocs):
    inp = tmp_path / f"in_{tag}.npz"
    out = tmp_path / f"out_{tag}.npz"
    np.savez(inp, box=np.array(box), x=x, m=m, v=v, settings=json.dumps(settings))
    cmd = [sys.executable, os.path.join(HERE, "helpers", "mpi_eval.py"), str(inp), str(out)]
    if nprocs > 1:
        cmd = [os.path.join(VENV_BIN, "mpirun"), "-np", str(nprocs)] + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    res = dict(np.load(out))
    assert int(res["nprocs"]) == nprocs
    return res


def rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize("dim", [2, 3])
def test_newton_and_ranks_agree(tmp_path, dim):
    box, x, m = random_config(dim, n_per_side=12 if dim == 2 else 7, seed=4)
    v = np.random.default_rng(8).normal(0, 0.1, x.shape)
    base = dict(sigma=0.6, kappa=1.0, eta=[1.0, 3.0], kT=0.05, seed=777, split=True)
    ref = None
    for nprocs in (1, 2):
        for newton in (True, False):
            res = run_eval(tmp_path, f"{nprocs}{newton}", box, x, m, v, dict(base, newton=newton), nprocs)
            if ref is None:
                ref = res
                continue
            where = f"np={nprocs} newton={'on' if newton else 'off'}"
            assert abs(res["energy"] - ref["energy"]) <= TOL * abs(ref["energy"]), where
            assert abs(res["pressure"] - ref["pressure"]) <= TOL * abs(ref["pressure"]), where
            for key in ("f", "fc", "ff", "mu", "pe_atom", "rho"):
                assert rel(res[key], ref[key]) < TOL, f"{key} differs for {where}"
    # the parts add up: F = F^C + friction + noise, and noise is present
    noise = ref["f"] - ref["fc"] - ref["ff"]
    assert np.abs(noise).max() > 1e-3 * np.abs(ref["fc"]).max()
    # split reports the same conservative force as a run without friction
    res = run_eval(tmp_path, "cons", box, x, m, v, dict(sigma=0.6, kappa=1.0, newton=True), 1)
    assert rel(ref["fc"], res["f"]) < TOL
