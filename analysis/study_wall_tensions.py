"""Planar wall tensions of the particle model against its continuum (not in CI).

The particles sit on a fixed square lattice (spacing dx, sigma = 1.2 dx as the scenes):
a wall slab of type 2 (density rho_s, 4 rows: thicker than rc) and a fluid column above
it; the box is periodic, so the fluid has the slab's two faces as walls.  At bulk
coexistence of the double well (mu_c = 0, p_c = 0, P0 = 0) the excess grand potential
is F_h itself, so the two walls' tension is

    gamma_sw = min over the fluid masses of F_h / (2 L_x)

with the column started uniform at rho_b = rho_v or rho_l and its two middle rows held
at rho_b (at mu_c = 0 a whole column may change phase at no bulk cost; the held rows
keep the bulk phase, as the fixed end of the continuum's profile does); L-BFGS-B on the
other fluid masses, m > 0, with the gradient mu = dF_h/dm of the pair style's split
output.  gamma_lv likewise from a liquid slab in vapor without a wall (two interfaces;
the middle rows of the liquid and of the vapor held).  The Young angle cos theta = (gamma_sv - gamma_sl)/gamma_lv is
compared with pyworkflow.continuum.wall.PlanarWall for the same kernel and rho_s.

    .venv/bin/python analysis/study_wall_tensions.py [--dx 0.5] [--eps -0.69 0 0.68]

Measured (rho_s = 2, P0 = 0, stabilize 0.16, 2D, tapered rc = 3 sigma, sigma = 1.2 dx;
the continuum's eps_w = -0.69, 0, 0.68 are its 60, 90, 120 degrees at dx = 0.5):

    dx     gamma_lv part (analytic 1.3333)   theta part / continuum (degrees)
    0.5    1.3231                            63.5/60.0   92.8/90.0   122.6/120.2
    0.25   1.3313                            78.2/75.4   93.4/90.0   108.5/104.5
    0.125  1.3327                            86.0/82.7   94.0/90.0   101.7/97.1

The particles follow the continuum's Young map to +2.4..4.6 degrees at every resolution: at
eps_w = 0 the particle wall is not quite neutral (gamma_sl - gamma_sv = 0.06..0.09,
where the local continuum gives 0), an offset that does not shrink with dx.  The wall
field has the kernel's range, so at fixed eps_w the angle moves towards that offset as
sigma shrinks: the eps_w of an angle must be computed for the run's sigma (as the map
does).  Without stabilize the fixed-position minimum is not a tension (grid-scale
mass oscillations: gamma_lv 0.44 at dx = 0.5).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pyworkflow.continuum.wall import PlanarWall  # noqa: E402
from pyworkflow.lammps.session import PairSettings, ParticleSystem  # noqa: E402
from pyworkflow.physics.kernel import Kernel  # noqa: E402
from pyworkflow.physics.models import DoubleWell  # noqa: E402
from pyworkflow.testing.reference import minimize_masses  # noqa: E402

A, RV, RL, KAPPA = 0.5, 1.0, 3.0, 1.0


def column(dx, Lx, Ly, wall_rows, rho_s):
    nx, ny = int(round(Lx / dx)), int(round(Ly / dx))
    g = np.array([((i + 0.5) * dx, (j + 0.5) * dx) for i in range(nx) for j in range(ny + wall_rows)])
    solid = g[:, 1] < wall_rows * dx
    return (nx * dx, (ny + wall_rows) * dx), g, solid


def relax(s, m0, free):
    """min F_h over the masses of the free atoms (m > 0); returns (F_min, masses, result)."""
    res, m = minimize_masses(s, m0, free, 1e-9 * float(np.max(m0[free])), maxiter=20000,
                             maxfun=40000, ftol=1e-15, gtol=1e-11, maxcor=30)
    return res.fun, m, res


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dx", type=float, default=0.5)
    ap.add_argument("--rho-s", type=float, default=2.0)
    ap.add_argument("--eps", type=float, nargs="+", default=[-0.69, 0.0, 0.68])
    ap.add_argument("--Ly", type=float, default=16.0)
    ap.add_argument("--stabilize", type=float, default=0.16,
                    help="the grid-scale mass penalty eps (default: the automatic value of the "
                         "main scene droplet-2d-small, 0.158; without it the fixed-position "
                         "minimum has grid-scale oscillations, see physics/stabilize.py)")
    a = ap.parse_args(argv)
    dx = a.dx
    sigma = 1.2 * dx
    rc = 3 * sigma
    Lx = 10 * dx
    rows = int(math.ceil(rc / dx)) + 1
    model = DoubleWell(A=A, rho_v=RV, rho_l=RL)
    pw = PlanarWall(model, KAPPA, Kernel(2, sigma, rc, True), a.rho_s)
    t0 = time.time()

    # gamma_lv: a liquid slab in vapor, no wall (two interfaces)
    box, x, _ = column(dx, Lx, a.Ly, 0, a.rho_s)
    y = x[:, 1]
    rho0 = RV + 0.5 * (RL - RV) * (np.tanh((y - 0.25 * box[1])) - np.tanh((y - 0.75 * box[1])))
    m0 = rho0 * dx * dx
    rho0 = np.where(np.abs(y - 0.5 * box[1]) < dx, RL, np.where(np.minimum(y, box[1] - y) < dx, RV, rho0))
    m0 = rho0 * dx * dx
    held = (np.abs(y - 0.5 * box[1]) < dx) | (np.minimum(y, box[1] - y) < dx)
    with ParticleSystem(box, x, m0, PairSettings(sigma=sigma, kappa=KAPPA, split=True, stabilize=a.stabilize)) as s:
        F, m, res = relax(s, m0, ~held)
    glv = F / (2 * box[0])
    print(f"dx {dx}  sigma {sigma}  rc {rc}  rho_s {a.rho_s}  stabilize {a.stabilize}")
    print(f"gamma_lv particles {glv:.6f}  continuum {pw.gamma_lv():.6f}  analytic {model.tension(KAPPA):.6f}"
          f"  ({res.nit} iterations, {time.time() - t0:.0f} s)")

    box, x, solid = column(dx, Lx, a.Ly, rows, a.rho_s)
    types = np.where(solid, 2, 1)
    ymid = 0.5 * (rows * dx + box[1])
    free = ~solid & (np.abs(x[:, 1] - ymid) > dx)
    print(f"{'eps_w':>8} {'g_sv part':>11} {'g_sl part':>11} {'theta part':>10} "
          f"{'g_sv cont':>11} {'g_sl cont':>11} {'theta cont':>10}")
    for eps in a.eps:
        out = []
        for rb in (RV, RL):
            m0 = np.where(solid, a.rho_s, rb) * dx * dx
            coeffs = ("pair_coeff 2 2 solid", f"pair_coeff 1 2 wall {eps!r}")
            with ParticleSystem(box, x, m0, PairSettings(sigma=sigma, kappa=KAPPA, split=True, stabilize=a.stabilize),
                                types=types, coeffs=coeffs) as s:
                F, m, res = relax(s, m0, free)
            out.append(F / (2 * box[0]))
        sv, sl = out
        c = (sv - sl) / glv
        th = math.degrees(math.acos(max(-1, min(1, c))))
        csv, csl, _ = pw.tensions(eps)
        print(f"{eps:8.3f} {sv:11.6f} {sl:11.6f} {th:10.2f} {csv:11.6f} {csl:11.6f} {pw.contact_angle(eps):10.2f}",
              flush=True)
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
