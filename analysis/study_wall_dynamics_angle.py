"""The contact angle of a sessile droplet in LAMMPS dynamics on the pair style's solid
wall, against the Young map of its continuum (issue 23 item 3 (b), dynamics; not in CI).

For each angle asked, eps_w = PlanarWall.eps_for_angle(theta) for exactly the settings of
inputs/in.droplet-on-wall2d (double well A = 0.5, rho_v = 1, rho_l = 3, kappa = 1,
sigma = 0.6, rc = 3 sigma tapered, 2D, rho_s = 2, pb = 10).  The input is run through
the ``lammps`` Python module (``import lammps`` loads the plugin from the wheel's
entry point, as pyworkflow.lammps.session does) with -var epsw, -var L, -var H, -var R
and -var steps 0 (the start only); the script then advances it in chunks:

1. deterministic relaxation (kT = 0) from the input's half disc of radius R: every
   ``--monitor`` time units the instantaneous angle (below); stopped when theta stayed
   within ``--tol`` degrees over the last ``--window`` time units (or at ``--t-max``);
   the deterministic angle is the fit to the density field averaged over that last
   window;
2. optionally (``--kT``) the same state continued with noise (pair_style re-issued with
   ``temp kT seed S``): ``--t-eq`` time units of equilibration, then ``--blocks`` blocks of
   ``--t-block`` time units, the field averaged over the snapshots of each block
   (every ``--monitor`` time units), each snapshot re-centred on the droplet's lateral
   centre (the droplet diffuses along the wall); theta of the whole average and the
   block averages' mean with its standard error.

The angle of a field: the smoothed SPH density of all atoms on a grid of step ``--h``,
rho(g) = sum_j m_j W(g - r_j) (the pair style's own density sum, evaluated at grid
points; the solid's atoms count but are farther than rc from the points used); the
(rho_v + rho_l)/2 = 2 contour, interpolated linearly along grid rows and columns
(as pyworkflow.physics.walls.contact_angle_of does on the lattice); the points more than
``--exclude`` (default 2 interface widths, w = 1) above the wall surface and below the
upper wall face fitted by a circle (algebraic least squares); theta = arccos(-y_c/R),
y_c the centre's height above the wall surface.

The wall surface: the continuum (PlanarWall, and study_wall_tensions's lattice, solid
sites at (j + 1/2) dx below y = rows dx) puts the solid's edge half a spacing above its
top row: in the input the rows are at y = 0, 0.5, 1.0, 1.5, so y_w = 1.75 (the first
fluid row starts at 2.0).  d theta / d y_w = 1/(R sin theta) (radians per length): the
JSON also gives theta for y_w = 1.5 and 2.0.

    .venv/bin/python analysis/study_wall_dynamics_angle.py --theta 45 90 135 \
        [--kT 0.005] [--json out/wall_dynamics_angle.json]

Run it with OMP_NUM_THREADS=1 under nice; one LAMMPS process (about 2-6 time units per
second for 1,500-2,000 atoms on the loaded 2 cores).

Measured (kT = 0.005 for the noise columns: --t-eq then blocks of 100; the wall surface
y_w = 1.75; the continuum's angle is the one asked, by construction):

    asked  rho_s  eps_w   start (box, R0)               deterministic (t)     noise (t_eq + t_avg)
    90     2      2.7268  half disc (28 x 15, 7.8)      93.92 (360, stopped)  94.45 +- 0.31 (200 + 500)
    90     2      2.7268  half disc (26 x 14, 6.5)      94.49 (410, stopped)  92.72 +- 0.34 (50 + 500)
    135    2      4.4865  half disc (26 x 18, 10.5)     122.97 (790, pinned)  123.87 +- 0.37 (200 + 500)
    135    2      4.4865  143-deg cap (26 x 18.5, 7.2)  128.99 (400, moving)  124.17 +- 0.39 (100 + 300)
    45     2      1.2735  -- the fluid enters the solid (88 atoms by t = 20): not run
    45     3      1.4059  half disc (36 x 14, 8)        63.44 (750, pinned)   61.40 +- 0.51 (200 + 500)
    45     3      1.4059  35-deg cap (36 x 14, 22)      54.76 (300, moving)   57.89 +- 0.86 (100 + 300, rising)

    --theta 90 135 --t-max 1500 --kT 0.005                                 (rows 1, 3)
    --theta 45 --rho-s 3 --t-max 1500 --kT 0.005                           (row 6)
    --theta 90 --box 26 14 6.5 --t-max 1500 --kT 0.005 --t-eq 50
    --theta 135 --box 26 18.5 7.2 --yc0 5.76 --t-max 400 --kT 0.005 --t-eq 100 --blocks 3
    --theta 45 --rho-s 3 --box 36 14 22 --yc0 -18 --t-max 300 --t-min 200 --kT 0.005 --t-eq 100 --blocks 3

The deterministic contact line stops where it is (stick on the wall's lattice): at 135 deg
123 from below and 129 from above; the noise brings both to 124.  The particle wall at
eps_w = 2.73 gives 94 (the fixed-position planar tensions at pb = 0 give the continuum
+2.4..4.6 deg); at 135 and 45 the dynamics' angle is 11 deg below and ~16 deg above the
continuum's.  With rho_s = 2 and pb = 10 the wall leaks for eps_w below about 2 (fluid
atoms inside the slab within 20-100 time units: eps_w 1.27, 1.5, 1.7; none at 2.0, 2.3 in
100), so 45 deg runs on a rho_s = 3 wall with that wall's own map.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

import numpy as np

import lammps

from pyworkflow.continuum.wall import PlanarWall
from pyworkflow.physics.kernel import Kernel
from pyworkflow.physics.models import DoubleWell

ROOT = Path(__file__).resolve().parents[1]
INPUT = ROOT / "inputs" / "in.droplet-on-wall2d"
A, RV, RL, KAPPA, SIGMA, RC, RHO_S, PB, DX, DT = 0.5, 1.0, 3.0, 1.0, 0.6, 1.8, 2.0, 10.0, 0.5, 0.01
WALL_ROWS = 4
Y_WALL = WALL_ROWS * DX - 0.5 * DX  # the solid's edge: half a spacing above the top row (1.5)
KERNEL = Kernel(2, SIGMA, RC, True)
CUT = 0.5 * (RV + RL)

# default boxes and initial half-disc radii per angle: the relaxed cap's radius >= 6 (cap
# radius of the half disc's area, R sqrt(pi/2 / (theta - sin theta cos theta)), times
# about 0.8: the tanh start's interface particles leave the droplet as a heavier vapour)
DEFAULTS = {45.0: (36.0, 14.0, 8.0), 90.0: (28.0, 15.0, 7.8), 135.0: (26.0, 18.0, 10.5)}


def planar_wall(rho_s=RHO_S):
    return PlanarWall(DoubleWell(A=A, rho_v=RV, rho_l=RL), KAPPA, KERNEL, rho_s, pb=PB)


class Run:
    """The input in a LAMMPS instance, advanced in chunks; the fields of its atoms."""

    def __init__(self, eps, L, H, R, workdir, rho_s=RHO_S, yc0=0.0):
        self.L, self.H = float(L), float(H)
        args = ["-log", "none", "-screen", "none", "-nocite"]
        for k, v in dict(epsw=repr(float(eps)), L=L, H=H, R=R, steps=0, every=10 ** 9,
                         rhos=repr(float(rho_s))).items():
            args += ["-var", k, str(v)]
        cwd = os.getcwd()
        os.chdir(workdir)  # the input's dump file goes there
        try:
            self.lmp = lammps.lammps(cmdargs=args)
            self.lmp.file(str(INPUT))
            self.lmp.command("undump traj")
            if yc0:  # a cap instead of the half disc: the circle's centre yc0 above y = ywall
                self.lmp.command(f"variable r atom sqrt((x-0.5*v_L)^2+(y-v_ywall-({float(yc0)!r}))^2)")
                self.lmp.command("set group fluid mass v_m")
        finally:
            os.chdir(cwd)
        self.eps = float(eps)
        self.step = 0
        self.first = True
        # the upper wall face: the bottom row y = 0 continued across the periodic box
        self.y_top = self.H - 0.5 * DX

    def noise(self, kT, seed):
        self.lmp.command(f"pair_style sph/korteweg sigma {SIGMA} kappa {KAPPA} fe doublewell {A} {RV} {RL} "
                         f"eta 1.0 1.0 pb {PB} kernel tapered temp {kT} seed {seed}")
        for c in ("pair_coeff * *", "pair_coeff 2 2 solid", f"pair_coeff 1 2 wall {self.eps!r}"):
            self.lmp.command(c)
        self.first = True

    def run(self, steps):
        self.lmp.command(f"run {int(steps)} {'pre yes' if self.first else 'pre no'} post no")
        self.first = False
        self.step += int(steps)

    def atoms(self):
        n = self.lmp.extract_global("nlocal")
        x = np.array(self.lmp.numpy.extract_atom("x")[:n, :2], dtype=float)
        typ = np.array(self.lmp.numpy.extract_atom("type")[:n])
        m = np.array(self.lmp.numpy.extract_atom("rmass")[:n], dtype=float)
        return x, typ, m

    def inside(self):
        """(fluid atoms, of them heavy ones) inside the solid: -dx/2 <= y < Y_WALL mod H."""
        x, typ, m = self.atoms()
        f = typ == 1
        y = np.mod(x[f, 1] + 0.5 * DX, self.H) - 0.5 * DX
        ins = y < Y_WALL
        return int(ins.sum()), int((ins & (m[f] > CUT * DX * DX)).sum())

    def centre(self, x, typ, m):
        """Lateral centre of the liquid: circular mean of the heavy fluid atoms' x."""
        liq = (typ == 1) & (m > CUT * DX * DX)
        a = 2 * math.pi * x[liq, 0] / self.L
        return (math.atan2(np.sin(a).mean(), np.cos(a).mean()) % (2 * math.pi)) * self.L / (2 * math.pi)

    def field(self, h, recentre=True):
        """The density sum on the grid (cell centres of step h), the droplet's centre moved
        to L/2 when ``recentre``; returns (xg, yg, rho[ny, nx])."""
        x, typ, m = self.atoms()
        if recentre:
            x[:, 0] += 0.5 * self.L - self.centre(x, typ, m)
        box = np.array([self.L, self.H])
        x = np.mod(x, box)
        x[x >= box] = 0.0  # np.mod(-1e-17, L) = L
        nx, ny = int(round(self.L / h)), int(round(self.H / h))
        xg = (np.arange(nx) + 0.5) * self.L / nx
        yg = (np.arange(ny) + 0.5) * self.H / ny
        G = np.stack(np.meshgrid(xg, yg), axis=-1).reshape(-1, 2)
        W, _ = KERNEL.matrices(G, x, (self.L, self.H))
        return xg, yg, (W @ m).reshape(ny, nx)

    def close(self):
        self.lmp.close()


def contour(xg, yg, rho, cut=CUT):
    """Points of the rho = cut contour, linear along grid rows and columns."""
    pts = []
    for ax in (0, 1):
        g = rho if ax == 1 else rho.T  # differencing along y (ax 1) or along x (ax 0)
        lo, hi = g[:-1], g[1:]
        i, j = np.nonzero((lo - cut) * (hi - cut) < 0)
        t = (cut - lo[i, j]) / (hi[i, j] - lo[i, j])
        if ax == 1:
            pts.append(np.stack([xg[j], yg[i] + t * (yg[i + 1] - yg[i])], axis=1))
        else:
            pts.append(np.stack([xg[i] + t * (xg[i + 1] - xg[i]), yg[j]], axis=1))
    return np.vstack(pts)


def circle_angle(P, y_w):
    """Algebraic circle fit; (theta deg, R, y_c above y_w, xc, rms residual)."""
    M = np.column_stack([2 * P[:, 0], 2 * P[:, 1], np.ones(len(P))])
    (xc, yc, c), *_ = np.linalg.lstsq(M, (P ** 2).sum(axis=1), rcond=None)
    R = math.sqrt(c + xc * xc + yc * yc)
    res = float(np.sqrt(np.mean((np.hypot(P[:, 0] - xc, P[:, 1] - yc) - R) ** 2)))
    h = yc - y_w
    return math.degrees(math.acos(max(-1.0, min(1.0, -h / R)))), R, h, xc, res


def angle_of(xg, yg, rho, y_top, exclude, y_w=Y_WALL):
    """theta of the field's droplet; dict with the fit and the wall-convention shifts."""
    P = contour(xg, yg, rho)
    P = P[(P[:, 1] > y_w + exclude) & (P[:, 1] < y_top - exclude)]
    if len(P) < 8:
        raise ValueError("too few contour points away from the wall")
    th, R, h, xc, res = circle_angle(P, y_w)
    out = dict(theta=th, R=R, yc=h, xc=xc, rms=res, points=len(P))
    for yw in (y_w - 0.5 * DX, y_w + 0.5 * DX):  # the top row's centre, the first fluid row
        out[f"theta_yw{yw:g}"] = math.degrees(math.acos(max(-1.0, min(1.0, -(h + y_w - yw) / R))))
    for ex in (exclude - 0.5, exclude + 0.5):  # the fit's dependence on the excluded band
        Q = contour(xg, yg, rho)
        Q = Q[(Q[:, 1] > y_w + ex) & (Q[:, 1] < y_top - ex)]
        out[f"theta_ex{ex:g}"] = circle_angle(Q, y_w)[0] if len(Q) >= 8 else float("nan")
    # bulk densities: the vapour 3 widths from the droplet and the walls, the liquid's core
    X, Y = np.meshgrid(xg, yg)
    d = np.hypot(X - xc, Y - (h + y_w))
    band = (Y > y_w + 3) & (Y < y_top - 3)
    vap, liq = band & (d > R + 3), (Y > y_w + 3) & (d < R - 3)
    out["rho_vapour"] = float(np.median(rho[vap])) if vap.any() else float("nan")
    out["rho_liquid"] = float(np.median(rho[liq])) if liq.any() else float("nan")
    return out


def study(theta, eps, L, H, R, a, workdir, log, rho_s=RHO_S, yc0=0.0):
    run = Run(eps, L, H, R, workdir, rho_s, yc0)
    t0 = time.perf_counter()
    chunk = int(round(a.monitor / DT))
    series, window = [], int(round(a.window / a.monitor))
    last = deque(maxlen=max(window, 1))
    converged = False
    try:
        # 1. deterministic relaxation
        while run.step * DT < a.t_max - 1e-9:
            run.run(chunk)
            xg, yg, rho = run.field(a.h)
            r = angle_of(xg, yg, rho, run.y_top, a.exclude)
            ins = run.inside()
            series.append((run.step * DT, r["theta"], r["R"], ins[0]))
            last.append(rho)
            log(f"  t {run.step * DT:8.0f}  theta {r['theta']:7.2f}  R {r['R']:6.3f}  y_c {r['yc']:+7.3f}"
                f"  rms {r['rms']:.3f}  in solid {ins[0]:3d} ({ins[1]} heavy)  ({time.perf_counter() - t0:5.0f} s)")
            if len(series) > window and run.step * DT >= a.t_min:
                th_w = [q[1] for q in series[-1 - window:]]
                if max(th_w) - min(th_w) < a.tol:
                    converged = True
                    break
        det = angle_of(xg, yg, sum(last) / len(last), run.y_top, a.exclude)
        th_win = [s[1] for s in series[-window:]]
        det.update(t=run.step * DT, converged=converged,
                   drift=series[-1][1] - series[max(0, len(series) - 1 - window)][1],
                   window_min=min(th_win), window_max=max(th_win), wall_s=time.perf_counter() - t0)
        out = dict(theta_asked=theta, eps_w=eps, rho_s=rho_s, L=L, H=H, R0=R, yc0=yc0, deterministic=det,
                   series=series, _fields=dict(x=xg, y=yg, deterministic=sum(last) / len(last)))
        # 2. with noise
        if a.kT > 0:
            t1 = time.perf_counter()
            run.noise(a.kT, a.seed)
            run.run(int(round(a.t_eq / DT)))
            blocks, fields = [], []
            per = int(round(a.t_block / a.monitor))
            for b in range(a.blocks):
                fb = None
                for _ in range(per):
                    run.run(chunk)
                    xg, yg, rho = run.field(a.h)
                    fb = rho if fb is None else fb + rho
                fb /= per
                fields.append(fb)
                rb = angle_of(xg, yg, fb, run.y_top, a.exclude)
                blocks.append(rb["theta"])
                ins = run.inside()
                log(f"  noise block {b}: theta {rb['theta']:7.2f}  R {rb['R']:6.3f}  in solid {ins[0]}"
                    f"  ({time.perf_counter() - t1:5.0f} s)")
            whole = angle_of(xg, yg, sum(fields) / len(fields), run.y_top, a.exclude)
            out["_fields"]["noise"] = sum(fields) / len(fields)
            bt = np.array(blocks)
            whole.update(kT=a.kT, inside_end=run.inside()[0], blocks=blocks, block_mean=float(bt.mean()),
                         block_err=float(bt.std(ddof=1) / math.sqrt(len(bt))) if len(bt) > 1 else float("nan"),
                         t_eq=a.t_eq, t_avg=a.blocks * a.t_block, wall_s=time.perf_counter() - t1)
            out["noise"] = whole
        return out
    finally:
        run.close()


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--theta", type=float, nargs="+", default=[45.0, 90.0, 135.0])
    ap.add_argument("--eps", type=float, nargs="+", default=None,
                    help="eps_w per angle (default: PlanarWall.eps_for_angle for the input's settings)")
    ap.add_argument("--rho-s", type=float, nargs="+", default=None,
                    help="solid density per angle (-var rhos; default 2, the input's)")
    ap.add_argument("--box", type=float, nargs=3, action="append", default=None, metavar=("L", "H", "R"),
                    help="box and initial half-disc radius, once per angle (default: DEFAULTS)")
    ap.add_argument("--yc0", type=float, nargs="+", default=None,
                    help="per angle: start from the cap of the circle of radius R centred yc0 above the "
                         "input's ywall (masses re-set after the input; default 0: its half disc)")
    ap.add_argument("--monitor", type=float, default=10.0, help="time units between fields")
    ap.add_argument("--window", type=float, default=200.0)
    ap.add_argument("--tol", type=float, default=0.2, help="range of theta over the window (degrees)")
    ap.add_argument("--t-min", type=float, default=300.0)
    ap.add_argument("--t-max", type=float, default=3000.0)
    ap.add_argument("--h", type=float, default=0.25, help="grid step of the density field")
    ap.add_argument("--exclude", type=float, default=2.0, help="contour points kept above y_w + exclude")
    ap.add_argument("--kT", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=4781)
    ap.add_argument("--t-eq", type=float, default=200.0)
    ap.add_argument("--t-block", type=float, default=100.0)
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    def log(s):
        print(s, flush=True)

    rows = []
    with tempfile.TemporaryDirectory() as wd:
        for k, th in enumerate(a.theta):
            rho_s = a.rho_s[k] if a.rho_s else RHO_S
            pw = planar_wall(rho_s)
            eps = a.eps[k] if a.eps else pw.eps_for_angle(th)
            L, H, R = a.box[k] if a.box else DEFAULTS[float(th)]
            cont = pw.contact_angle(eps)
            yc0 = a.yc0[k] if a.yc0 else 0.0
            log(f"theta {th:g}: eps_w {eps:.4f} (continuum {cont:.2f} deg), rho_s {rho_s:g}, box {L:g} x {H:g},"
                f" R0 {R:g}" + (f", start centre {yc0:+g} above ywall" if a.yc0 else ""))
            r = study(th, eps, L, H, R, a, wd, log, rho_s, yc0)
            r["continuum"] = cont
            rows.append(r)
            fields = r.pop("_fields")
            if a.json:
                Path(a.json).parent.mkdir(parents=True, exist_ok=True)
                Path(a.json).write_text(json.dumps(rows, indent=1))
                np.savez_compressed(Path(a.json).with_suffix(f".{th:g}{'' if not yc0 else f'-yc{yc0:g}'}.npz"),
                                    **fields)
    print(f"\n{'asked':>6} {'rho_s':>5} {'eps_w':>7} {'cont':>6} {'det':>7} {'t':>6} {'conv':>5} {'drift':>6}"
          f" {'noise':>7} {'+-':>5} {'wall s':>7}")
    for r in rows:
        d, n = r["deterministic"], r.get("noise")
        s = f"{r['theta_asked']:6.0f} {r['rho_s']:5g} {r['eps_w']:7.4f} {r['continuum']:6.2f} {d['theta']:7.2f} {d['t']:6.0f}" \
            f" {str(d['converged']):>5} {d['drift']:+6.2f}"
        if n:
            s += f" {n['theta']:7.2f} {n['block_err']:5.2f} {d['wall_s'] + n['wall_s']:7.0f}"
        else:
            s += f" {'':7} {'':5} {d['wall_s']:7.0f}"
        print(s)


if __name__ == "__main__":
    main()
