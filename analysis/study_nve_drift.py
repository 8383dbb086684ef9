"""NVE energy drift of pair sph/korteweg: a tanh droplet, two cutoffs, several time steps.

Not run in CI.  Usage::

    .venv/bin/python analysis/study_nve_drift.py [--T 2.0] [--no3d] [--dts 0.02 0.01 0.005 0.0025]
                                                 [--kernel gaussian|tapered]

Scene: double well A = 0.5, rho_v = 1, rho_l = 3, kappa = 1, sigma = 0.6, square
(2D) / simple cubic (3D) lattice of spacing 0.5, masses m_i = rho(r_i) spacing^d with
rho(r) = 2 - tanh((r - R)/w), w = 1, zero initial velocities, fix nve, no friction or
noise.  2D: box 16^2, R = 3 (1024 atoms).  3D: box 8^3, R = 2 (4096 atoms).

Energies are in the scene's LAMMPS lj energy units (``thermo_modify norm no``:
extensive totals).  Columns:

  E0        etotal = F_h + kinetic at t = 0
  Kmax      largest kinetic energy over the run (the energy the dynamics exchanges)
  t_x       time of the first step in which a pair crosses the cutoff r_c
  win       max |E(t) - E0| for t before t_x (of all time steps of that row's group)
  full      max |E(t) - E0| over [0, T]
  full/K    full / Kmax;  full/E0
  r_win, r_full   ratio to the row of the next larger dt (4 = second order, 1 = dt-independent)
  smooth    max_n |sum of E_{k+1}-E_k over steps k <= n in which no pair crossed r_c|
  ncross    number of pair crossings of r_c over [0, T]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice

SIGMA, SPACING, KAPPA = 0.6, 0.5, 1.0
FE = ("doublewell", 0.5, 1.0, 3.0)


def droplet_nve(dt, T, cutoff, dim, L, R, w=1.0, delta=0.8, kernel="gaussian"):
    box = (L,) * dim
    x0 = square_lattice(box, SPACING)
    r = np.linalg.norm(x0 - np.array(box) / 2, axis=1)
    m = (2.0 - np.tanh((r - R) / w)) * SPACING**dim
    rc = cutoff
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, cutoff=cutoff, kernel=kernel)

    def minimg(d):
        return d - L * np.round(d / L)

    def wrap(x):
        y = x - L * np.floor(x / L)
        y[y >= L] = 0.0
        return y

    def build(xref):
        return cKDTree(wrap(xref), boxsize=L).query_pairs(rc + delta, output_type="ndarray")

    def inside(cand, x):
        d = minimg(x[cand[:, 0]] - x[cand[:, 1]])
        return np.einsum("ij,ij->i", d, d) < rc * rc

    n = int(round(T / dt))
    E = np.empty(n + 1)
    K = np.empty(n + 1)
    nc = np.zeros(n + 1, dtype=int)
    t0 = time.perf_counter()
    with ParticleSystem(box=box, positions=x0, masses=m, pair=pair, timestep=dt) as s:
        s.lmp.command("fix 1 all nve")
        if dim == 2:
            s.lmp.command("fix 2 all enforce2d")
        s.lmp.command("run 0")
        E[0], K[0] = s.lmp.get_thermo("etotal"), s.lmp.get_thermo("ke")
        xref = xprev = x0
        cand = build(xref)
        prev = inside(cand, x0)
        for k in range(1, n + 1):
            s.lmp.command("run 1 pre no post no")
            E[k], K[k] = s.lmp.get_thermo("etotal"), s.lmp.get_thermo("ke")
            x = s.positions_now()
            d = minimg(x - xref)
            if 2.0 * np.sqrt(np.einsum("ij,ij->i", d, d).max()) >= delta:
                # rebuild the candidate list at the previous positions (one step back)
                xref = xprev
                cand = build(xref)
                prev = inside(cand, xprev)
                d = minimg(x - xref)
                assert 2.0 * np.sqrt(np.einsum("ij,ij->i", d, d).max()) < delta
            ins = inside(cand, x)
            nc[k] = np.count_nonzero(ins != prev)
            prev = ins
            xprev = x
    wall = time.perf_counter() - t0
    dE = np.diff(E)
    smooth = np.concatenate([[0.0], np.cumsum(np.where(nc[1:] == 0, dE, 0.0))])
    return dict(E=E, K=K, nc=nc, smooth=np.abs(smooth).max(), natoms=len(x0), wall=wall)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--T", type=float, default=2.0, help="physical time (lj time units)")
    ap.add_argument("--dts", type=float, nargs="+", default=[0.02, 0.01, 0.005, 0.0025])
    ap.add_argument("--no3d", action="store_true")
    ap.add_argument("--kernel", default="gaussian", choices=["gaussian", "tapered"],
                    help="tapered: W, W', W'' vanish at the cutoff (pair_style ... kernel tapered)")
    args = ap.parse_args()

    scenes = [(2, 16.0, 3.0)] + ([] if args.no3d else [(3, 8.0, 2.0)])
    dts = sorted(args.dts, reverse=True)
    head = (
        f"{'d':>1} {'rc':>6} {'N':>5} {'dt':>7} {'E0':>9} {'Kmax':>9} {'t_x':>6} {'win':>9} "
        f"{'r_win':>6} {'full':>9} {'r_full':>6} {'full/K':>8} {'full/E0':>8} {'smooth':>9} "
        f"{'ncross':>6} {'wall_s':>6}"
    )
    print(f"NVE drift, {args.kernel} kernel, T = {args.T} (lj time), energies in lj energy units (totals)")
    print(head)
    print("-" * len(head))
    for dim, L, R in scenes:
        for factor in (3.0, 2.0):
            rc = factor * SIGMA
            runs = [droplet_nve(dt, args.T, rc, dim, L, R, kernel=args.kernel) for dt in dts]
            firsts = [np.argmax(r["nc"] > 0) * dt if r["nc"].any() else np.inf for r, dt in zip(runs, dts)]
            tx = min(firsts)
            # window: the coarsest-grid time strictly before the first crossing, minus one step
            window = np.floor(tx / dts[0] - 1e-9) * dts[0] - dts[0] if np.isfinite(tx) else args.T
            pw = pf = None
            for r, dt, first in zip(runs, dts, firsts):
                E, K = r["E"], r["K"]
                win = np.abs(E[: int(round(window / dt)) + 1] - E[0]).max() if window > 0 else np.nan
                full = np.abs(E - E[0]).max()
                rw = f"{pw / win:6.3f}" if pw else f"{'':>6}"
                rf = f"{pf / full:6.3f}" if pf else f"{'':>6}"
                print(
                    f"{dim:>1} {f'{factor:g}s':>6} {r['natoms']:>5} {dt:7.4g} {E[0]:9.5g} {K.max():9.4g} "
                    f"{first:6.3g} {win:9.3e} {rw} {full:9.3e} {rf} {full / K.max():8.2e} "
                    f"{full / abs(E[0]):8.2e} {r['smooth']:9.2e} {int(r['nc'].sum()):>6} {r['wall']:6.1f}",
                    flush=True,
                )
                pw, pf = win, full
            print(f"  (window for 'win': t <= {window:.3g})")
    print(
        "\nReading: 'win' scales as dt^2 (r_win ~ 4: velocity Verlet conserves a shadow energy\n"
        "E + O(dt^2)); 'full' does not depend on dt (r_full ~ 1): it is the sum of the jumps of\n"
        "F_h when pairs cross the cutoff of the truncated Gaussian; 'smooth' (crossing-free steps)\n"
        "converges with dt."
    )


if __name__ == "__main__":
    main()
