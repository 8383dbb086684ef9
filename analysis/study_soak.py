"""Soak study of the pair style (not in CI): long fluctuating runs with the defaults
(tapered kernel, uniform pair noise) in 2D and 3D, counting the pair evaluations and
checking every force, velocity and position for non-finite values.

Before the near-cutoff kernel was rewritten (sph_models.h, `Kernel::remainder3`), a pair
within ~1e-9 of the cutoff got a slightly negative friction coefficient and the noise
its square root: NaN, observed after 77 to 21,172 steps of such runs.

    .venv/bin/python analysis/study_soak.py                 # 1e9 pair evaluations each, 2D and 3D
    .venv/bin/python analysis/study_soak.py --pairs 1e8     # shorter

A pair evaluation = one pair within the cutoff in one force call (pass 1 and pass 2 of
that call count once).  The pair count per step is measured with `compute coord/atom`
(pairs = sum of coordination numbers / 2, within 1 - 1e-12 of rc) at every check and integrated over the steps.
Writes analysis/out/soak.json.  Units: lj.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import pyworkflow  # noqa: F401
import lammps

OUT = Path(__file__).resolve().parent / "out"
# pairs are counted within (1 - 1e-12) of the default cutoff 3 sigma (coord/atom must not
# reach beyond the pair cutoff): an undercount of ~1e-12 of the pairs
RC_COUNT = 3 * 0.6 * (1 - 1e-12)

CASES = {
    # the reported crash: 2D vapor, rho = 1, kT up to 0.05, dt 0.0025
    "2d": dict(dim=2, n=64, kT=0.05, dt=0.0025, seed=7),
    "3d": dict(dim=3, n=16, kT=0.05, dt=0.0025, seed=8),
}


def run_case(name, dim, n, kT, dt, seed, target, check_every=500, quiet=False):
    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    zhi = n if dim == 3 else 0.5
    zlo = 0 if dim == 3 else -0.5
    L.commands_string(f"""
        units lj
        dimension {dim}
        atom_modify map array
        region b block 0 {n} 0 {n} {zlo} {zhi}
        create_box 1 b
        lattice {'sq' if dim == 2 else 'sc'} 1.0 origin 0.5 0.5 {0.5 if dim == 3 else 0.0}
        create_atoms 1 box
        mass 1 1.0
        velocity all create {kT} {seed} dist gaussian
        comm_modify vel yes
        pair_style sph/korteweg sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0 eta 1 1 temp {kT} seed {seed}
        pair_coeff * *
        neighbor 0.3 bin
        timestep {dt}
        fix n all nve
        {'fix e all enforce2d' if dim == 2 else ''}
        compute cn all coord/atom cutoff {RC_COUNT!r}
        compute cs all reduce sum c_cn
        thermo_style custom step temp pe c_cs
        thermo {check_every}
        run 0 post no
    """)
    natoms = L.get_natoms()
    pairs = 0.0
    steps = 0
    nonfinite = 0
    t0 = time.time()
    per_step = L.extract_compute("cs", 0, 0) / 2
    while pairs < target:
        L.command(f"run {check_every} pre no post no")
        steps += check_every
        now = L.extract_compute("cs", 0, 0) / 2
        pairs += 0.5 * (per_step + now) * check_every
        per_step = now
        for q in ("x", "v", "f"):
            a = np.ctypeslib.as_array(L.gather_atoms(q, 1, 3))
            nonfinite += int(np.count_nonzero(~np.isfinite(a)))
        if nonfinite:
            break
        if not quiet and steps % (20 * check_every) == 0:
            el = time.time() - t0
            print(f"  {name}: step {steps}, {pairs:.3e} pair evaluations, T = "
                  f"{L.get_thermo('temp'):.4f}, {el:.0f} s", flush=True)
    T = L.get_thermo("temp")
    L.close()
    wall = time.time() - t0
    return dict(case=name, dim=dim, atoms=natoms, kT=kT, dt=dt, seed=seed, steps=steps,
                pair_evaluations=pairs, pairs_per_step=per_step, nonfinite=nonfinite,
                final_temperature=T, wall_s=wall)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=float, default=1e9, help="pair evaluations per case")
    ap.add_argument("--cases", default="2d,3d")
    a = ap.parse_args(argv)
    if not (a.pairs > 0 and math.isfinite(a.pairs)):
        raise SystemExit(f"error: --pairs = {a.pairs} must be a positive number")
    rows = []
    for name in a.cases.split(","):
        if name not in CASES:
            raise SystemExit(f"error: unknown case {name!r} (choose from {', '.join(CASES)})")
        print(f"{name}: {CASES[name]}", flush=True)
        r = run_case(name, target=a.pairs, **CASES[name])
        rows.append(r)
        print(f"{name}: {r['atoms']} atoms, {r['steps']} steps, {r['pair_evaluations']:.3e} pair "
              f"evaluations, non-finite values: {r['nonfinite']}, T = {r['final_temperature']:.4f} "
              f"(kT {r['kT']}), {r['wall_s']:.0f} s", flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / "soak.json").write_text(json.dumps(rows, indent=1))
    total = sum(r["pair_evaluations"] for r in rows)
    bad = sum(r["nonfinite"] for r in rows)
    print(f"total {total:.3e} pair evaluations, {bad} non-finite values -> {OUT / 'soak.json'}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
