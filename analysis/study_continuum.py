"""Refinement study of the continuum consistency of pair sph/korteweg (not run in CI).

Prints two tables (LAMMPS lj units: lengths in sigma_LJ = 1, times in tau = 1):

1. Eq. (11): relative max error of the style's force against (m_i/rho_i)(div T)(r_i)
   on rho = 1.8 + 0.3 sin(2 pi x/L) + 0.2 cos(2 pi y/L), L = 10, sigma = 1.2 dx,
   for cutoffs 2, 3 (default), 4 sigma, and the observed rate between levels.
2. Shear viscosity: decay rate of v_x = U sin(2 pi y/16) on a square / simple-cubic
   lattice (fix nve, no noise) against the exact lattice sum of the friction and the
   continuum eta k^2/rho, for sigma/dx = 1.2 and 1.5, 2D and 3D.

Run:  .venv/bin/python analysis/study_continuum.py [--quick]
(about 1-2 minutes on one core; --quick drops the finest levels).  The helpers live in
tests/test_pair_continuum.py.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
import pyworkflow.testing.reference as tc  # noqa: E402


def floor_q(q):
    """Truncation floor of the 2D discrete gradient, q^2 e^{-q^2} / (1 - e^{-q^2})."""
    e = math.exp(-q * q)
    return q * q * e / (1 - e)


def table_eq11(dxs, L=10.0):
    print("Table 1. Eq. (11): err = max_i |F_i - (m_i/rho_i)(div T)(r_i)| / max_i |ref|")
    print(f"  2D, L = {L} (length), sigma = 1.2 dx, A = {tc.A}, kappa = {tc.KAPPA}, "
          f"rho_v = {tc.RHO_V}, rho_l = {tc.RHO_L}; rho_i = analytic rho(r_i)")
    print("  ('err sph': rho_i = the style's SPH density instead; rate = log2 of the error "
          "ratio to the previous level)")
    for q in (2.0, 3.0, 4.0):
        label = f"cutoff {q:g} sigma" + (" (default)" if q == 3.0 else "")
        print(f"\n  {label}; truncation floor q^2 e^-q^2/(1-e^-q^2) = {floor_q(q):.2e}")
        print(f"  {'dx':>8} {'sigma':>8} {'N':>6} {'|F_ref|max':>11} {'err':>10} {'rate':>6} "
              f"{'err sph':>10} {'rate':>6}")
        prev = None
        errs = []
        for dx in dxs:
            try:
                r = tc.eq11_case(L, dx, cutoff_ratio=q)
            except RuntimeError as exc:
                print(f"  {dx:8.4f}  skipped: {exc}")
                continue
            errs.append(r["err"])
            rate = f"{math.log2(prev[0] / r['err']):6.2f}" if prev else " " * 6
            rate_s = f"{math.log2(prev[1] / r['err_sph']):6.2f}" if prev else " " * 6
            print(f"  {dx:8.4f} {r['sigma']:8.4f} {r['N']:6d} {r['Fmax']:11.3e} {r['err']:10.3e} "
                  f"{rate} {r['err_sph']:10.3e} {rate_s}")
            prev = (r["err"], r["err_sph"])
        if len(errs) >= 3:
            print(f"  fitted rate over the first 3 levels: {tc.fitted_rate(dxs[:3], errs[:3]):.2f}")


def shear_box(dim, dx, sigma):
    """A box that fits under the nmax limit (see tc.check_headroom): L_y = 16, thin in x
    (and z); the mode is uniform there, so the periodic lattice sum is unchanged."""
    for skin in (0.3, 0.05):
        for lt in (16.0, 4.0, 3.0, 2.0, 1.5, 1.0) if dim == 2 else (4.0, 3.0, 2.0, 1.5, 1.0):
            if abs(lt / dx - round(lt / dx)) > 1e-9 or round(lt / dx) < 1:
                continue
            box = (lt, 16.0) if dim == 2 else (lt, 16.0, lt)
            try:
                tc.check_headroom(box, dx, 3 * sigma, skin)
            except RuntimeError:
                continue
            return box, skin
    return None, None


def table_shear(levels):
    print("\nTable 2. Shear-wave decay rate (1/time), eta = 1, rho_v = 1 (uniform), "
          "U = 1e-3, kT = 0, L_y = 16 (length), k = 2 pi/16")
    print("  meas: fit of ln a(t); disc: exact lattice sum, -ln(1 - Gamma dt)/dt; "
          "cont: eta k^2/rho_SPH")
    print("  ('lattice only': the lattice sum, no run: geometry above the nmax limit or "
          "--quick; 'long d/c': lattice sum / continuum 2 eta k^2/rho of the compression "
          "mode v_y = U sin(k y))")
    hdr = (f"  {'d':>1} {'s/dx':>4} {'dx':>7} {'sigma':>7} {'k*sig':>6} {'box':>14} {'N':>5} "
           f"{'dt':>8} {'steps':>6} {'meas':>9} {'disc':>9} {'cont':>9} {'meas/cont':>9} "
           f"{'disc/cont':>9} {'meas/disc-1':>11} {'long d/c':>8} {'wall s':>6}")
    print(hdr)
    for dim, ratio, dx, run in levels:
        sigma = ratio * dx
        k = 2 * np.pi / 16.0
        m = tc.RHO_V * dx**dim
        rl = tc.lattice_shear_rate(dim, dx, sigma, 3 * sigma, k, 1.0, m, 1.0)[2]
        glong = tc.lattice_shear_rate(dim, dx, sigma, 3 * sigma, k, 1.0, m, rl, True)[0]
        long_ratio = glong / (2 * k * k / rl)
        box, skin = shear_box(dim, dx, sigma) if run else (None, None)
        if box is None:
            g = tc.lattice_shear_rate(dim, dx, sigma, 3 * sigma, k, 1.0, m, rl)[0]
            cont = k * k / rl
            print(f"  {dim:1d} {ratio:4.1f} {dx:7.4f} {sigma:7.4f} {k * sigma:6.3f} "
                  f"{'lattice only':>14} {'':>5} {'':>8} {'':>6} {'':>9} {g:9.6f} {cont:9.6f} "
                  f"{'':>9} {g / cont:9.5f} {'':>11} {long_ratio:8.5f}")
            continue
        t0 = time.time()
        r = tc.shear_wave(box, dx, sigma, skin=skin)
        wall = time.time() - t0
        bs = "x".join(f"{b:g}" for b in box)
        print(f"  {dim:1d} {ratio:4.1f} {dx:7.4f} {sigma:7.4f} {r['ksigma']:6.3f} {bs:>14} "
              f"{r['N']:5d} {r['dt']:8.5f} {r['nsteps']:6d} {r['meas']:9.6f} {r['disc_dt']:9.6f} "
              f"{r['cont']:9.6f} {r['meas'] / r['cont']:9.5f} {r['disc'] / r['cont']:9.5f} "
              f"{r['meas'] / r['disc_dt'] - 1:11.2e} {long_ratio:8.5f} {wall:6.1f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the finest levels")
    a = ap.parse_args()
    t0 = time.time()
    dxs = (0.5, 0.25, 0.125) if a.quick else (0.5, 0.25, 0.125, 0.0625)
    table_eq11(dxs)
    levels = []
    for dim in (2, 3):
        for ratio in (1.2, 1.5):
            for dx in (1.0, 0.5, 0.25, 0.125, 0.0625):
                run = dx >= (0.25 if (a.quick or dim == 3) else 0.125)
                levels.append((dim, ratio, dx, run))
    table_shear(levels)
    print(f"\ntotal wall time {time.time() - t0:.1f} s")


if __name__ == "__main__":
    main()
