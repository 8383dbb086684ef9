"""Laplace law of the moving-particle SPH fluid (deterministic: friction, no noise).

Not run in CI (the CI version is ``tests/test_validation_fluid.py``).  Usage::

    .venv/bin/python analysis/study_laplace.py [--radii 4 6 8 10] [--t 100] [--doublewell]

Model: van der Waals f = kT rho ln(rho/(1 - b rho)) - a rho^2 with kT = 1, a = 0.75,
b = 0.2 (T/Tc = 0.9; p(rho) > 0.29 everywhere, so no SPH tensile instability), kappa =
0.079, sigma = 0.6, cutoff 3 sigma, lattice spacing 0.5, eta = 1, dt = 0.02, 2D.
Masses m_i = rho(x_i) 0.25 from the equilibrium of the continuum functional with
kappa_eff(rho) = kappa + M2 p/rho^2 (Cahn-Hilliard flow on a grid of step 0.25), then the
particles relax for --t time units.

Units (LAMMPS lj, 2D): pressure = force/length = energy/length^2, gamma = energy/length.

Slab (8 x 32, 1024 atoms): gamma = Ly (P_yy - P_xx)/2 from the global virial tensor.
Droplets (box L = 2R + 12): R_e equimolar (mass balance with the centre r < 1 and the far
vapor r > L/2 - 1 SPH densities); dp_vir from the per-atom virial in those regions;
dp_rho = p(rho_centre) - p(rho_far).  Columns R_e dp/gamma_slab; and for comparison the
continuum droplets of the same start (kappa_eff and bare kappa), R_e dp / gamma.

--doublewell prints why the double well (A = 0.5, rho_v = 1, rho_l = 3) is not used:
a relaxed slab / droplet collapses (liquid-side particle rows merge; p < 0 there).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
import pyworkflow.testing.reference as tv  # noqa: E402

from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice  # noqa: E402


def vdw_part(radii, t_relax):
    F = tv.FreeEnergy(tv.VDW)
    rv, rl, mu, pc = F.coexistence(tv.VDW_GUESS)
    r = np.linspace(rv, rl, 2001)
    g_bare = tv.gamma_continuum(tv.VDW, tv.KAPPA_VDW)
    g_eff = tv.gamma_continuum(tv.VDW, tv.KAPPA_VDW, effective=True)
    print(f"vdW kT=1 a=0.75 b=0.2: rho_v = {rv:.5f}, rho_l = {rl:.5f}, mu = {mu:.5f}, p_coex = {pc:.5f}, "
          f"min p on the loop = {F.p(r).min():.4f}; M2 = {tv.kernel_m2():.5f}")
    print(f"continuum gamma (kappa = {tv.KAPPA_VDW}) = {g_bare:.5f}; with kappa_eff = {g_eff:.5f}")
    t0 = time.time()
    slabs = {}
    for t in (t_relax, 2 * t_relax):
        sl = tv.slab_tension(t_relax=t)
        slabs[t] = sl
        print(f"slab t = {t:.0f}: gamma = {sl['gamma']:.5f} (gamma/gamma_eff = {sl['gamma'] / g_eff:.4f}, "
              f"/gamma_bare = {sl['gamma'] / g_bare:.4f}); P_yy = {sl['pyy']:.5f}, P_xx = {sl['pxx']:.5f}, "
              f"p(rho_l = {sl['rho_liq']:.5f}) = {sl['p_liq']:.5f}, p(rho_v = {sl['rho_vap']:.5f}) = "
              f"{sl['p_vap']:.5f}; F_h = {sl['pe']:.5f}, ke = {sl['ke']:.1e}, nn_min = {sl['nn_min']:.3f}")
    gam = slabs[t_relax]["gamma"]
    print(f"(slab wall {time.time() - t0:.0f} s)\n")
    print(f"droplets, t = {t_relax:.0f}; gamma_slab = {gam:.5f}")
    print("  R0    L    N     R_e     dp_vir    dp_rho   gamma_slab/R_e gamma_eff/R_e gamma_bare/R_e "
          "Re*dp_vir/g_slab Re*dp_rho/g_slab | cont(k_eff): R_e  Re*dp/g_eff | cont(bare): R_e  Re*dp/g_bare"
          " | ke      nn_min  wall")
    for R in radii:
        t1 = time.time()
        L = 2 * R + 12
        d = tv.droplet_jump(L=L, R=R, t_relax=t_relax)
        cb = tv.continuum_droplet(L, R, effective=False)
        c = d["cont"]
        Re = d["Re"]
        print(f"  {R:4.1f} {L:4.0f} {int(L / tv.SPACING) ** 2:5d}  {Re:6.3f}  {d['dp_vir']:.5f}  {d['dp_rho']:.5f}"
              f"   {gam / Re:.5f}       {g_eff / Re:.5f}       {g_bare / Re:.5f}       {Re * d['dp_vir'] / gam:.4f}"
              f"           {Re * d['dp_rho'] / gam:.4f}      |  {c['Re']:6.3f}  {c['Re'] * c['dp'] / g_eff:.4f}"
              f"      |  {cb['Re']:6.3f}  {cb['Re'] * cb['dp'] / g_bare:.4f}"
              f"      | {d['ke']:.1e} {d['nn_min']:.3f} {time.time() - t1:.0f} s", flush=True)


def relax_series(box, x, m, pair, times, dt=0.01):
    """(t, F_h, ke, Ly (P_yy - P_xx)/2, nearest-pair distance) at the given times."""
    rows = []
    with ParticleSystem(box=box, positions=x, masses=m, pair=pair, timestep=dt) as s:
        tv.add_nve(s)
        s.lmp.command("thermo_style custom step pe ke pxx pyy")
        s.lmp.command("thermo_modify norm no")
        s.lmp.command("run 0 post no")
        t = 0.0
        rows.append((0.0, s.energy(), 0.0, box[1] * (s.lmp.get_thermo("pyy") - s.lmp.get_thermo("pxx")) / 2, 0.5))
        for T in times:
            s.lmp.command(f"run {int(round((T - t) / dt))} pre no post no")
            t = T
            xw = np.mod(s.positions_now(), np.asarray(box))
            dd, _ = cKDTree(xw, boxsize=np.asarray(box)).query(xw, k=2)
            rows.append((T, s.energy(), s.lmp.get_thermo("ke"),
                         box[1] * (s.lmp.get_thermo("pyy") - s.lmp.get_thermo("pxx")) / 2, dd[:, 1].min()))
    return rows


def doublewell_part():
    A, rv, rl = 0.5, 1.0, 3.0
    F = tv.FreeEnergy(tv.DOUBLEWELL)
    print("\n-- double well A = 0.5, rho_v = 1, rho_l = 3 (sigma 0.6, spacing 0.5): thermal pressure "
          f"p(1.5) = {F.p(1.5):.3f}, p(2) = {F.p(2.0):.3f}, p(2.5) = {F.p(2.5):.3f}, p(2.9) = {F.p(2.9):.3f}")
    Lx, Ly = 8.0, 32.0
    for kappa in (1.0, 2.0, 4.0):
        w = math.sqrt(2 * kappa / A) / (rl - rv)
        x = square_lattice((Lx, Ly), tv.SPACING)
        y = x[:, 1]
        m = (rv + 0.5 * (rl - rv) * (np.tanh((y - Ly / 4) / w) - np.tanh((y - 3 * Ly / 4) / w))) * tv.SPACING**2
        pair = PairSettings(sigma=tv.SIGMA, kappa=kappa, fe=tv.DOUBLEWELL, eta=(1.0, 1.0))
        g = math.sqrt(2 * kappa * A) * (rl - rv) ** 3 / 6
        ge = tv.gamma_continuum(tv.DOUBLEWELL, kappa, guess=(1.0, 3.0), effective=True)
        print(f"slab kappa = {kappa} (w = {w:.2f}): continuum gamma = {g:.4f}, gamma_eff = {ge:.4f}, "
              f"2 Lx gamma = {2 * Lx * g:.4f}")
        for t, pe, ke, gan, nn in relax_series((Lx, Ly), x, m, pair, (5, 20, 50, 100, 200, 400)):
            print(f"   t = {t:5.0f}: F_h = {pe:9.4f}  ke = {ke:.1e}  Ly(Pyy-Pxx)/2 = {gan:.4f}  nn_min = {nn:.4f}")
    L, R = 16.0, 3.0
    x = square_lattice((L, L), tv.SPACING)
    r = np.linalg.norm(x - L / 2, axis=1)
    m = (2.0 - np.tanh(r - R)) * tv.SPACING**2
    pair = PairSettings(sigma=tv.SIGMA, kappa=1.0, fe=tv.DOUBLEWELL, eta=(1.0, 1.0))
    print(f"droplet kappa = 1, R = 3, box 16: continuum 2 pi R gamma = {2 * math.pi * R * 4 / 3:.3f}")
    for t, pe, ke, gan, nn in relax_series((L, L), x, m, pair, (5, 20, 50, 100, 200)):
        print(f"   t = {t:5.0f}: F_h = {pe:9.4f}  ke = {ke:.1e}  nn_min = {nn:.4f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--radii", type=float, nargs="+", default=[4.0, 6.0, 8.0, 10.0])
    ap.add_argument("--t", type=float, default=100.0)
    ap.add_argument("--doublewell", action="store_true")
    args = ap.parse_args()
    t0 = time.time()
    vdw_part(args.radii, args.t)
    if args.doublewell:
        doublewell_part()
    print(f"\ntotal wall {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
