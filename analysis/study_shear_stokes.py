#!/usr/bin/env python
"""Sheared vapor (fix shear/forcing + sph/korteweg with friction, no noise) against
the Stokes solution for the x-averaged body force, and the power balance.

Not a test: it prints a table (the CI version is
tests/test_fix_shear_forcing.py::test_sheared_vapor_reaches_stokes_profile, which runs
the first case below).

Set-up: 2D box X x 2Y = 10 x 20, square lattice of spacing a, uniform vapor
rho = 1.1 (double well A = 0.5, rho_v = 1, rho_l = 3, kappa = 1), eta_v = eta_l = 1,
forcing nx = 2, eps1 = 1.5, eps2 = 1.0 and amplitude c; velocity Verlet (fix nve).
The run starts at rest, spins up for T_spin (the slowest mode decays in
rho/(eta k^2) = 11, k = pi/Y), then averages over T_avg (samples equally spaced).

Stokes solution (lammps_plugin/doc/fix_shear_forcing.md): mean force
f(y) = rho c nx (1 - delta)/X [GU(y) - GL(y)], delta = exp(-X^2/(4 eps1^2)), layer
weight F0 = sqrt(pi) eps2 rho c nx (1 - delta)/X, shear rate s = F0/(2 eta),
u(y) = s [Lam(d0) - Lam(d1) - (d0^2 - d1^2)/(2Y)], Lam(d) = d erf(d/eps2) +
eps2/sqrt(pi) exp(-d^2/eps2^2), d0, d1 = minimum-image offsets from y = 0 and y = Y.
Injected power of the Stokes flow: P_S = X int f u dy.

Columns: max|<v_x>_bin - u_bin| / max|u| and the rms of the same (bins of width a in
y; u averaged over the same particles), the difference of the two halves of the
averaging window (steadiness), the time-averaged power of the fix P = sum F.v, the
friction dissipation D = -sum F_fric.v (pair split output), P/D - 1, P/P_S - 1, the
density range, Mach and Reynolds numbers of the Stokes peak velocity, wall time.

Usage:  python analysis/study_shear_stokes.py [--cases all|base|res|amp] [--t-avg 120]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pyworkflow.physics import shear
from pyworkflow.lammps.session import PairSettings, ParticleSystem

X, LY, RHO, ETA = 10.0, 20.0, 1.1, 1.0
NX, EPS1, EPS2 = 2, 1.5, 1.0
CS = np.sqrt(RHO * 0.5 * (2 * (RHO - 3) ** 2 + 8 * (RHO - 1) * (RHO - 3) + 2 * (RHO - 1) ** 2))


def stokes(y, c):
    return shear.stokes_profile(y, X, LY, RHO, ETA, c, NX, EPS1, EPS2)[0]


def mean_force(y, c):
    return shear.mean_force(y, X, LY, RHO, c, NX, EPS1, EPS2)


def run_case(a, sigma, dt, c, t_spin, t_avg, samples=40):
    gx, gy = np.meshgrid((np.arange(int(round(X / a))) + 0.5) * a,
                         (np.arange(int(round(LY / a))) + 0.5) * a, indexing="ij")
    x = np.c_[gx.ravel(), gy.ravel()]
    m = np.full(len(x), RHO * a * a)
    pair = PairSettings(sigma=sigma, kappa=1.0, fe=("doublewell", 0.5, 1.0, 3.0),
                        eta=(ETA, ETA), split=True)
    t0 = time.time()
    ps = ParticleSystem((X, LY), x, m, pair, timestep=dt)
    lmp = ps.lmp
    lmp.command(f"fix sf all shear/forcing c {c} nx {NX} eps1 {EPS1} eps2 {EPS2}")
    lmp.command("fix integ all nve")
    lmp.command("fix e2d all enforce2d")
    lmp.command(f"run {int(round(t_spin / dt))}")
    nb = int(round(LY / a))
    nper = max(1, int(round(t_avg / dt / samples)))
    vs, us, cnt = np.zeros((2, nb)), np.zeros((2, nb)), np.zeros((2, nb))
    P, D, rmin, rmax = [], [], np.inf, -np.inf
    for k in range(samples):
        lmp.command(f"run {nper}")
        ps.evaluate()
        xx, vv = ps.positions_now(), ps.velocities_now()
        _, ff, _ = ps.split_forces()
        P.append(lmp.extract_fix("sf", 0, 1, 3))
        D.append(-np.sum(ff * vv))
        y = np.mod(xx[:, 1], LY)
        b = np.minimum((y / LY * nb).astype(int), nb - 1)
        h = 2 * k // samples
        vs[h] += np.bincount(b, vv[:, 0] - vv[:, 0].mean(), nb)
        us[h] += np.bincount(b, stokes(y, c), nb)
        cnt[h] += np.bincount(b, None, nb)
        r = ps.density()
        rmin, rmax = min(rmin, r.min()), max(rmax, r.max())
    ps.close()
    vb, ub = vs.sum(0) / cnt.sum(0), us.sum(0) / cnt.sum(0)
    umax = np.abs(ub).max()
    yy = np.linspace(0, LY, 20001)[:-1]
    PS = X * np.sum(mean_force(yy, c) * stokes(yy, c)) * (yy[1] - yy[0])
    Pm, Dm = np.mean(P), np.mean(D)
    return dict(
        N=len(x), err=np.abs(vb - ub).max() / umax, rms=np.sqrt(np.mean((vb - ub) ** 2)) / umax,
        drift=np.abs(vs[0] / cnt[0] - vs[1] / cnt[1]).max() / umax, P=Pm, D=Dm,
        bal=Pm / Dm - 1, vsS=Pm / PS - 1, rho=(rmin, rmax), mach=umax / CS,
        re=RHO * umax * LY / 2 / ETA, wall=time.time() - t0,
    )


CASES = {
    # name: (a, sigma, dt, c)
    "base": [(0.5, 0.8, 0.04, 0.05)],
    "res": [(0.5, 0.6, 0.03, 0.05), (0.5, 1.0, 0.05, 0.05), (0.25, 0.4, 0.01, 0.05)],
    "amp": [(0.5, 0.8, 0.04, 0.025), (0.5, 0.8, 0.04, 0.1)],
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="all", choices=["all", *CASES])
    ap.add_argument("--t-spin", type=float, default=60.0)
    ap.add_argument("--t-avg", type=float, default=120.0)
    args = ap.parse_args()
    cases = sum(CASES.values(), []) if args.cases == "all" else CASES[args.cases]
    print(f"box {X} x {LY}, rho {RHO}, eta {ETA}, nx {NX}, eps1 {EPS1}, eps2 {EPS2}, "
          f"c_s {CS:.3f}; spin-up {args.t_spin}, average {args.t_avg}")
    print(f"{'a':>5} {'sigma':>5} {'dt':>6} {'c':>6} {'N':>5} {'max%':>6} {'rms%':>6} "
          f"{'drift%':>6} {'P':>9} {'D':>9} {'P/D-1%':>7} {'P/PS-1%':>8} "
          f"{'rho_min':>7} {'rho_max':>7} {'Mach':>6} {'Re':>5} {'wall_s':>6}")
    for a, sigma, dt, c in cases:
        r = run_case(a, sigma, dt, c, args.t_spin, args.t_avg)
        print(f"{a:5.2f} {sigma:5.2f} {dt:6.3f} {c:6.3f} {r['N']:5d} {100 * r['err']:6.2f} "
              f"{100 * r['rms']:6.2f} {100 * r['drift']:6.2f} {r['P']:9.3e} {r['D']:9.3e} "
              f"{100 * r['bal']:7.2f} {100 * r['vsS']:8.2f} {r['rho'][0]:7.4f} {r['rho'][1]:7.4f} "
              f"{r['mach']:6.3f} {r['re']:5.2f} {r['wall']:6.1f}", flush=True)


if __name__ == "__main__":
    main()
