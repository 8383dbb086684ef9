"""Viscosity of the fluctuating SPH fluid by NEMD (not in CI): `fix deform xy erate R
remap v` with fix nve (the pair friction and noise thermostat the flow: they act on
relative velocities), eta_NEMD = -<pxy>/R over the steady state, against

* eta_wave: the viscosity of a shear wave v_x = U sin(k y) at the same particle
  positions, from the friction force alone (split output): Gamma = -sum F_x v_x /
  sum m v_x^2, eta_wave = Gamma rho / k^2, averaged over the sampled configurations;
* the style's eta (its continuum viscosity).

pxy is the momentum flux of the style's virial convention (lammps_plugin/doc,
"Stress"): sum y_ij f_x,ij, plus the kinetic part sum m dv_x dv_y of the velocities
relative to the streaming profile (`compute pressure` with `compute temp/deform`).

    .venv/bin/python analysis/study_nemd.py [--steps 40000] [--rate 0.05]

Writes analysis/out/nemd.json.  Units: lj.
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
STYLE = "sph/korteweg sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0"


def setup(L, lx, ly, h, rho0, eta, kT, seed, dt, xy=0.0):
    """The 2D lattice in a periodic prism of tilt xy (a triclinic box, as fix deform needs)."""
    tilt = f" {xy!r} 0 0"
    kind = "prism"
    L.commands_string(f"""
        units lj
        dimension 2
        atom_modify map array
        region b {kind} 0 {lx} 0 {ly} -0.5 0.5{tilt}
        create_box 1 b
        lattice sq {1 / h**2} origin 0.5 0.5 0.0
        create_atoms 1 box
        mass 1 {rho0 * h * h}
        comm_modify vel yes
        pair_style {STYLE} eta {eta} {eta} {f'temp {kT} seed {seed}' if kT > 0 else ''} split yes
        pair_coeff * *
        timestep {dt}
        fix e all enforce2d
        thermo_modify norm no
    """)


def wave_viscosity(x, xy, m, lx, ly, h, rho0, eta):
    """eta of the shear wave v_x = U sin(2 pi y/ly) from the friction force at positions x,
    in the sheared cell of tilt xy (the wave depends on y only, so it is periodic there)."""
    k, U = 2 * math.pi / ly, 1e-3
    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        setup(L, lx, ly, h, rho0, eta, 0.0, 1, 1e-3, xy=xy)
        n = L.get_natoms()
        x3 = np.zeros((n, 3))
        x3[:, :2] = x
        L.scatter_atoms("x", 1, 3, np.ctypeslib.as_ctypes(x3.ravel()))
        v = np.zeros((n, 3))
        v[:, 0] = U * np.sin(k * x[:, 1])
        L.scatter_atoms("v", 1, 3, np.ctypeslib.as_ctypes(v.ravel()))
        L.command("run 0 post no")
        ff = np.ctypeslib.as_array(L.gather("d2_sphk_ff", 1, 3)).reshape(n, 3)
        rho_i = np.ctypeslib.as_array(L.gather("d_sphk_rho", 1, 1))
    finally:
        L.close()
    gamma = -np.sum(ff[:, 0] * v[:, 0]) / np.sum(m * v[:, 0] ** 2)
    return gamma * float(np.mean(rho_i)) / k**2


def block_mean(path, block, per_block):
    """Mean of the block-th run of per_block values of a fix ave/time file."""
    rows = [ln.split() for ln in Path(path).read_text().splitlines() if ln and not ln.startswith("#")]
    vals = np.array([float(r[1]) for r in rows])
    return float(vals[block * per_block:(block + 1) * per_block].mean())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40000)
    ap.add_argument("--rate", type=float, default=0.05)
    ap.add_argument("--kT", type=float, default=0.01)
    ap.add_argument("--samples", type=int, default=20)
    a = ap.parse_args(argv)
    lx = ly = 16.0
    h, rho0, eta, dt = 0.5, 1.0, 1.0, 0.002
    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    t0 = time.time()
    setup(L, lx, ly, h, rho0, eta, a.kT, 3, dt)
    n = L.get_natoms()
    m = rho0 * h * h
    x = np.ctypeslib.as_array(L.gather_atoms("x", 1, 3)).reshape(n, 3).copy()
    L.command(f"velocity all create {a.kT} 5 dist gaussian")
    v = np.ctypeslib.as_array(L.gather_atoms("v", 1, 3)).reshape(n, 3).copy()
    v[:, 0] += a.rate * x[:, 1]
    L.scatter_atoms("v", 1, 3, np.ctypeslib.as_ctypes(v.ravel()))
    L.commands_string(f"""
        fix d all deform 1 xy erate {a.rate} remap v
        fix n all nve
        compute tp all temp/deform
        compute pd all pressure tp
        thermo_style custom step c_pd[4] c_tp
        thermo_modify norm no
        variable pxy equal c_pd[4]
    """)
    burn = a.steps // 4
    L.command(f"run {burn} post no")
    chunk = (a.steps - burn) // a.samples
    pxy, waves, temps = [], [], []
    import tempfile

    series = Path(tempfile.mkdtemp()) / "pxy.dat"
    L.command(f"fix acc all ave/time 10 1 10 v_pxy file {series}")
    for s in range(a.samples):
        L.command(f"run {chunk} post no")
        pxy.append(block_mean(series, s, chunk // 10))
        temps.append(float(L.extract_compute("tp", 0, 0)))
        xs = np.ctypeslib.as_array(L.gather_atoms("x", 1, 3)).reshape(n, 3)[:, :2].copy()
        # positions in the sheared cell, mapped back to the orthogonal box of the wave
        xy = L.extract_box()[2]  # the cell as it is now (fix deform, flipped)
        waves.append(wave_viscosity(xs, xy, m, lx, ly, h, rho0, eta))
        print(f"  sample {s + 1}/{a.samples}: <pxy> = {pxy[-1]:.5f}, eta_wave = {waves[-1]:.4f}, "
              f"T = {temps[-1]:.4f}", flush=True)
    L.close()
    p = np.array(pxy)
    eta_nemd = -p.mean() / a.rate
    err = p.std(ddof=1) / math.sqrt(len(p)) / a.rate
    eta_w = float(np.mean(waves))
    res = dict(rate=a.rate, kT=a.kT, steps=a.steps, atoms=n, dt=dt, eta=eta, eta_nemd=eta_nemd,
               eta_nemd_err=err, eta_wave=eta_w, eta_wave_spread=float(np.std(waves)),
               ratio_nemd_wave=eta_nemd / eta_w, temperature=float(np.mean(temps)),
               wall_s=time.time() - t0)
    OUT.mkdir(exist_ok=True)
    (OUT / "nemd.json").write_text(json.dumps(res, indent=1))
    print(f"eta_NEMD = {eta_nemd:.4f} +- {err:.4f}, eta_wave = {eta_w:.4f} (style eta = {eta}), "
          f"ratio {eta_nemd / eta_w:.3f}; T = {res['temperature']:.4f} (kT {a.kT}); "
          f"{res['wall_s']:.0f} s -> {OUT / 'nemd.json'}")


if __name__ == "__main__":
    main()
