"""Numbers behind the pair-style tests (a script, not a test): force and mu against
central finite differences of F_h, pressure against -dF/dV, and the agreement of
newton on/off and 1 vs 2 MPI ranks.

Run:  PYTHONPATH=. .venv/bin/python analysis/pair_checks.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from pyworkflow.testing.reference import random_config  # noqa: E402
from pyworkflow.lammps.session import PairSettings, ParticleSystem  # noqa: E402

H = 1e-5


def fd_force_error(dim, cut, fe):
    box, x, m = random_config(dim, n_per_side=10 if dim == 2 else 6, seed=dim)
    if fe[0] == "vdw":
        m = m * 0.7
    s = ParticleSystem(box, x, m, PairSettings(sigma=0.6, kappa=1.0, cutoff=cut * 0.6, fe=fe))
    s.evaluate()
    f = s.forces()
    atoms = np.random.default_rng(7).choice(len(x), 12, replace=False)
    err = 0.0
    for k in atoms:
        for a in range(dim):
            e = []
            for sg in (1, -1):
                xp = x.copy()
                xp[k, a] += sg * H
                s.set_positions(xp)
                s.evaluate()
                e.append(s.energy())
            err = max(err, abs(-(e[0] - e[1]) / (2 * H) - f[k, a]))
    s.close()
    return err / np.abs(f).max()


def pressure_error(dim):
    box, x, m = random_config(dim, n_per_side=10 if dim == 2 else 6, seed=3)
    p = PairSettings(sigma=0.6, kappa=1.0)
    s = ParticleSystem(box, x, m, p)
    s.evaluate()
    P = s.pressure()
    s.close()
    e = []
    for sc in (1 + 1e-6, 1 - 1e-6):
        t = ParticleSystem(tuple(b * sc for b in box), x * sc, m, p)
        t.evaluate()
        e.append(t.energy())
        t.close()
    V = np.prod(box)
    Pfd = -(e[0] - e[1]) / (V * ((1 + 1e-6) ** dim - (1 - 1e-6) ** dim))
    return abs(P - Pfd) / abs(Pfd)


def parallel_diff(dim):
    box, x, m = random_config(dim, n_per_side=12 if dim == 2 else 7, seed=4)
    v = np.random.default_rng(8).normal(0, 0.1, x.shape)
    base = dict(sigma=0.6, kappa=1.0, eta=[1.0, 3.0], kT=0.05, seed=777, split=True)
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for nprocs in (1, 2):
            for newton in (True, False):
                inp, out = os.path.join(tmp, "in.npz"), os.path.join(tmp, f"o{nprocs}{newton}.npz")
                np.savez(inp, box=np.array(box), x=x, m=m, v=v, settings=json.dumps(dict(base, newton=newton)))
                cmd = [sys.executable, os.path.join(ROOT, "tests", "helpers", "mpi_eval.py"), inp, out]
                if nprocs > 1:
                    cmd = [os.path.join(os.path.dirname(sys.executable), "mpirun"), "-np", "2"] + cmd
                subprocess.run(cmd, check=True, capture_output=True)
                res[(nprocs, newton)] = dict(np.load(out))
    ref = res[(1, True)]
    worst = 0.0
    for r in res.values():
        for k in ("f", "fc", "ff", "mu", "pe_atom"):
            worst = max(worst, np.abs(r[k] - ref[k]).max() / np.abs(ref[k]).max())
        worst = max(worst, abs(r["energy"] - ref["energy"]) / abs(ref["energy"]))
    return worst


def main():
    print("max |F - F_fd| / max |F|  (central differences, h = 1e-5, 12 atoms x d components)")
    for dim, cut, fe in [(2, 3.0, ("doublewell", 0.5, 1.0, 3.0)), (2, 2.0, ("doublewell", 0.5, 1.0, 3.0)),
                         (3, 3.0, ("doublewell", 0.5, 1.0, 3.0)), (3, 2.0, ("doublewell", 0.5, 1.0, 3.0)),
                         (2, 3.0, ("vdw", 1.0, 3.0, 0.2))]:
        print(f"  {dim}D cutoff {cut:.0f} sigma {fe[0]:10s}: {fd_force_error(dim, cut, fe):.2e}")
    for dim in (2, 3):
        print(f"  {dim}D pressure vs -dF/dV: relative difference {pressure_error(dim):.2e}")
    for dim in (2, 3):
        print(f"  {dim}D newton on/off x 1/2 ranks, friction + noise: worst relative difference "
              f"{parallel_diff(dim):.2e}")


if __name__ == "__main__":
    main()
