#!/usr/bin/env python
"""The accuracy floor of the default kernel cutoff, from the continuum alone.

The pair style differentiates the truncated Gaussian inside rc only, so the SPH gradient
g_i = sum_j m_j grad W(r_i - r_j) of a smooth field is grad rho (1 - eps), with
eps = W(rc) |B_rc| (the delta function at the cutoff that the interior derivative
misses: int x_a d_b W over the ball = -delta_ab (1 - eps)).  As the spacing goes to zero
with sigma/spacing and rc/sigma fixed, F_h therefore tends to the continuum functional
with kappa (1 - eps)^2, not kappa.  This script evaluates eps for each scene's kernel
(2D/3D, rc/sigma) and the continuum barrier with that kappa: the limit of the particle
barrier, and its offset from the continuum reference.

Usage::

    .venv/bin/python analysis/study_cutoff_floor.py [--points-per-width 3] [--ratios 2 3 4]

Writes analysis/out/cutoff_floor.json.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.continuum import solver as C  # noqa: E402
from pyworkflow.physics import kernel  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402


def eps(dim, sigma, rc):
    """W(rc) |B_rc| of the normalized truncated Gaussian."""
    c = kernel.norm(dim, sigma, rc)
    ball = math.pi * rc * rc if dim == 2 else 4.0 / 3.0 * math.pi * rc**3
    return c * math.exp(-((rc / sigma) ** 2)) * ball


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points-per-width", type=float, default=3.0)
    ap.add_argument("--ratios", type=float, nargs="*", default=[2.0, 3.0, 4.0])
    ap.add_argument("--out", default=str(ROOT / "analysis" / "out" / "cutoff_floor.json"))
    a = ap.parse_args()
    rows = []
    for f in sorted((ROOT / "inputs" / "scenes").glob("*.toml")):
        sc = S.load(f)
        fl = sc.fluid
        model = fl.free_energy
        shape = C.grid_for(sc.box, model.width(fl.kappa), a.points_per_width)
        B0 = C.solve(model, fl.kappa, sc.box, fl.rho_mean, shape, hessian=False).barrier
        for q in a.ratios:
            e = eps(sc.dimension, sc.particles.sigma, q * sc.particles.sigma)
            B = C.solve(model, fl.kappa * (1 - e) ** 2, sc.box, fl.rho_mean, shape, hessian=False).barrier
            rows.append(dict(scene=sc.name, dimension=sc.dimension, cutoff_ratio=q, eps=e, continuum=B0,
                             limit=B, offset=(B - B0) / B0))
            print(f"{sc.name:20s} rc = {q:g} sigma: eps = {e:.3e}, continuum {B0:.6f}, "
                  f"limit with kappa (1 - eps)^2: {B:.6f} ({100 * (B - B0) / B0:+.3f} %)", flush=True)
    Path(a.out).write_text(json.dumps(dict(rows=rows), indent=1))


if __name__ == "__main__":
    main()
