"""Static structure factor of the fluctuating SPH vapor against the discrete Gaussian theory.

Not run in CI (the CI version is ``tests/test_validation_fluid.py``).  Usage::

    .venv/bin/python analysis/study_structure_factor.py [--L 20] [--trun 1000]
        [--kTs 0.01 0.005] [--dt 0.02] [--no-eos] [--no-dtcheck]

Scene: 2D uniform vapor, double well A = 0.5, rho_v = 1, rho_l = 3, kappa = 1, sigma =
0.6, cutoff 3 sigma, square-lattice start at spacing 0.5, equal masses m = 0.3 (rho =
1.2), pair friction eta = 1 and noise at kT, fix nve + enforce2d, 50 time units of
equilibration.  S(k) = <|n_k|^2>/N over shells |n|^2 = const (k = 2 pi n / L), standard
errors from 20 time blocks.

Columns (units: k in 1/length; S dimensionless):

  k, k sigma, nvec   wavenumber, in kernel units, independent vectors in the shell
  S +- se            measured
  S_RPA, S/S_RPA     discrete Gaussian theory 1/(1 + rho m Phi(k)/kT), Phi = (f'' + kappa
                     k^2) W_hat^2 + (2p/rho^2) W_hat (1 - W_hat)
  S_c, S/S_c         continuum kT/(rho m (f'' + kappa k^2)) (no kernel, no ideal gas)
  S_rhoI / S_OZ      SPH field <|delta rho_I,k|^2>/V = rho m W_hat^2 S, divided by the
                     Ornstein-Zernike kT/(f'' + kappa_eff k^2 + kT/(rho m)),
                     kappa_eff = kappa + M2 p/rho^2 (small-k form of the RPA)

The equation-of-state part measures the total pressure P (virial + kinetic) at three
number densities at fixed particle mass (lattice spacing scaled), and gives the exact
k -> 0 limit S(0) = kT / (m dP/drho) (compressibility sum rule), next to the RPA value
1/(1 + rho m f''/kT).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
import pyworkflow.testing.reference as tv  # noqa: E402

from pyworkflow.lammps.session import PairSettings, ParticleSystem  # noqa: E402


def table(res, kmax_print=8.0):
    k, S, se = res["k"], res["S"], res["se"]
    rho, m, kT = res["rho"], res["m"], res["kT"]
    F = tv.FreeEnergy(tv.DOUBLEWELL)
    srpa = tv.structure_factor_rpa(k, rho, m, kT)
    sc = tv.structure_factor_continuum(k, rho, m, kT)
    W = tv.kernel_hat(k)
    keff = tv.kappa_eff(tv.DOUBLEWELL, tv.KAPPA)(rho)
    s_oz = kT / (F.d2f(rho) + keff * k**2 + kT / (rho * m))
    s_field = rho * m * W**2 * S
    print(f"\nkT = {kT}, L = {res['L']}, N = {res['N']}, m = {m}: T_kin = {res['T']:.5f}, "
          f"P = {res['P']:.5f}, <rho_i> = {res['rho_mean']:.5f}, rho_i in "
          f"[{res['rho_min']:.3f}, {res['rho_max']:.3f}], wall {res['wall']:.0f} s")
    print("     k   k*sig nvec     S        se      S_RPA   S/S_RPA     S_c     S/S_c  S_rhoI/S_OZ")
    for i in range(len(k)):
        if k[i] > kmax_print:
            break
        r = S[i] / srpa[i]
        print(f"  {k[i]:6.3f} {k[i] * tv.SIGMA:5.2f} {res['nvec'][i]:3d}  {S[i]:.5f}  {se[i]:.5f}  "
              f"{srpa[i]:.5f}  {r:5.3f}+-{se[i] / srpa[i]:.3f}  {sc[i]:.5f}  {S[i] / sc[i]:6.2f}  "
              f"{s_field[i] / s_oz[i]:6.3f}")
    for lo, hi in ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 4.5), (4.5, 6.0), (6.0, 8.0)):
        sel = (k > lo) & (k <= hi)
        if not sel.any():
            continue
        ratio = S[sel] / srpa[sel]
        w = (srpa[sel] / se[sel]) ** 2
        print(f"  band {lo:.1f} < k <= {hi:.1f}: <S/S_RPA> = {(ratio * w).sum() / w.sum():.4f} "
              f"+- {1 / math.sqrt(w.sum()):.4f} ({res['nvec'][sel].sum()} vectors)")


def eos_point(rho, m=0.3, n_side=20, kT=0.01, dt=0.02, t_eq=50.0, t_run=600.0, seed=9, nblocks=20):
    """Mean total pressure (virial + kinetic) of N = n_side^2 particles of mass m at mass
    density rho (lattice spacing sqrt(m/rho)), with its block standard error."""
    a = math.sqrt(m / rho)
    L = n_side * a
    ax = (np.arange(n_side) + 0.5) * a
    X, Y = np.meshgrid(ax, ax, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel()], axis=1)
    pair = PairSettings(sigma=tv.SIGMA, kappa=tv.KAPPA, fe=tv.DOUBLEWELL, eta=(1.0, 1.0), kT=kT, seed=seed)
    vals = []
    with ParticleSystem(box=(L, L), positions=x, masses=np.full(len(x), m), pair=pair, timestep=dt) as s:
        tv.add_nve(s)
        s.lmp.command(f"velocity all create {kT!r} {seed} mom yes rot no dist gaussian")
        s.lmp.command("run 0 post no")
        s.lmp.command(f"run {int(round(t_eq / dt))} pre no post no")
        nb = int(round(0.5 / dt))
        s.lmp.command(f"fix sphk_pav all ave/time 1 {nb} {nb} c_thermo_press")
        s.lmp.command("run 0 post no")
        for _ in range(int(round(t_run / 0.5))):
            s.lmp.command(f"run {nb} pre no post no")
            vals.append(s.lmp.extract_fix("sphk_pav", 0, 0))
    vals = np.array(vals)
    k = len(vals) // nblocks
    means = vals[: k * nblocks].reshape(nblocks, k).mean(axis=1)
    return vals.mean(), means.std(ddof=1) / math.sqrt(nblocks)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--L", type=float, default=20.0)
    ap.add_argument("--trun", type=float, default=1000.0)
    ap.add_argument("--kTs", type=float, nargs="+", default=[0.01, 0.005])
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--no-eos", action="store_true")
    ap.add_argument("--no-dtcheck", action="store_true")
    args = ap.parse_args()
    t0 = time.time()
    rho, m = 1.2, 0.3
    F = tv.FreeEnergy(tv.DOUBLEWELL)
    print(f"rho = {rho}: f'' = {F.d2f(rho):.4f}, p = {F.p(rho):.4f}, p/rho^2 = {F.p(rho) / rho**2:.4f}, "
          f"M2 = {tv.kernel_m2():.5f}, kappa_eff = {tv.kappa_eff(tv.DOUBLEWELL, tv.KAPPA)(rho):.4f}")
    for kT in args.kTs:
        res = tv.sample_structure_factor(L=args.L, rho=rho, kT=kT, dt=args.dt, t_eq=50.0,
                                         t_run=args.trun, kmax=8.0, nblocks=20)
        res["L"] = args.L
        table(res)
    if not args.no_dtcheck:
        print("\n-- time-step check (L = 10, kT = 0.01, 600 time units)")
        for dt in (0.01, 0.02):
            res = tv.sample_structure_factor(L=10.0, rho=rho, kT=0.01, dt=dt, t_eq=20.0,
                                             t_run=600.0, kmax=6.5, nblocks=20)
            res["L"] = 10.0
            print(f"dt = {dt}:", end="")
            table(res, kmax_print=0.0)
    if not args.no_eos:
        print("\n-- compressibility route (N = 400, m = 0.3, 600 time units each)")
        for kT in args.kTs:
            rows = [(r,) + eos_point(r, kT=kT) for r in (1.17, 1.20, 1.23)]
            for r, P, se in rows:
                print(f"kT = {kT}: rho = {r:.2f}: P = {P:.5f} +- {se:.5f}  (mean field p(rho) + rho kT/m = "
                      f"{F.p(r) + r * kT / m:.5f})")
            dPdr = (rows[2][1] - rows[0][1]) / (rows[2][0] - rows[0][0])
            err = math.hypot(rows[2][2], rows[0][2]) / (rows[2][0] - rows[0][0])
            s0 = kT / (m * dPdr)
            print(f"kT = {kT}: dP/drho = {dPdr:.4f} +- {err:.4f} (mean field rho f'' + kT/m = "
                  f"{rho * F.d2f(rho) + kT / m:.4f}); S(0) = kT/(m dP/drho) = {s0:.5f} +- "
                  f"{s0 * err / dPdr:.5f}; RPA S(0) = {1 / (1 + rho * m * F.d2f(rho) / kT):.5f}")
    print(f"\ntotal wall {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
