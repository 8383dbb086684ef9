#!/usr/bin/env python
"""The transition state of the discrete free energy F_h, found directly: Newton-Krylov
on mu_k = const at fixed mass (``pyworkflow.path.saddle.newton_krylov_saddle``), started from
the continuum critical nucleus remapped onto the particles' Voronoi cells, over particle
refinement (sigma/h, rc/sigma and the quadrature fixed).

It is the cheap way to the particle barrier at fine resolutions (no string, no endpoint
relaxation: a few hundred force evaluations) and an independent check of the string's
barrier (DESIGN.md §3 (ix)); the sequence against the continuum barrier shows the
observed order and where the error stops improving.

Usage::

    .venv/bin/python analysis/study_discrete_saddle.py [--scene inputs/scenes/droplet-2d-small.toml]
        [--factors 0.8 1 1.25 1.5 2 2.5 3] [--out analysis/out/discrete_saddle/NAME.json]
        [--cutoff-ratio 3] [--quadrature 2] [--sigma-ratio 1.2] [--kernel tapered] [--tag -rc4]

Writes one JSON per scene (rows: factor, spacing, particles, F_h at the saddle and at
the uniform state, barrier, error against the continuum, Newton residual, evaluations,
wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pyworkflow.continuum import solver as C  # noqa: E402
from pyworkflow.path import driver, saddle  # noqa: E402
from pyworkflow.path import refine as R  # noqa: E402
from pyworkflow.config import scene as S  # noqa: E402

OUT = ROOT / "analysis" / "out"


def continuum_state(scene, points_per_width=4.0):
    fl = scene.fluid
    model = fl.free_energy
    shape = C.grid_for(scene.box, model.width(fl.kappa), points_per_width)
    return C.solve(model, fl.kappa, scene.box, fl.rho_mean, shape, hessian=False)


def remapped(ref, geometry, rho):
    """Cell masses of the continuum field ``rho`` (on ref.grid) on the geometry's cells."""
    h = geometry.h
    vals = ref.grid.resample(rho, geometry.grid_shape, offset=0.5 * h)
    return geometry.C @ vals.ravel()


def level(scene, factor, ref, rtol=1e-7, sigma_ratio=None, cutoff_ratio=None, quadrature=None, kernel=None):
    sc = R.level_scene(scene, factor)
    changed = False
    if sigma_ratio is not None:
        sc.particles.sigma = sigma_ratio * sc.particles.spacing
        changed = True
    if cutoff_ratio is not None:
        sc.particles.cutoff = cutoff_ratio * sc.particles.sigma
        changed = True
    if quadrature is not None:
        sc.particles.quadrature = int(quadrature)
        changed = True
    if kernel is not None:
        sc.particles.kernel = kernel
        changed = True
    if changed:
        sc = S.parse(R.to_toml(sc))
    t = time.perf_counter()
    su = driver.setup(sc)
    try:
        g = su.geometry
        m_s = remapped(ref, g, ref.rho_saddle)
        m_u = sc.fluid.rho_mean * g.volume
        F_u, _ = saddle.chemical_potential(su, m_u)
        F_s0, _ = saddle.chemical_potential(su, m_s)
        res = saddle.newton_krylov_saddle(su, m_s, rtol=rtol, maxiter=80)
        return dict(factor=factor, spacing=sc.particles.spacing, sigma=sc.particles.sigma,
                    cutoff=sc.particles.rc, quadrature=sc.particles.quadrature, particles=g.n,
                    F_uniform=float(F_u), F_saddle=res.free_energy, F_saddle_remapped=float(F_s0),
                    barrier=res.free_energy - float(F_u), barrier_remapped=float(F_s0 - F_u),
                    residual=res.residual, converged=res.converged, iterations=res.iterations,
                    evaluations=res.evaluations, mass_error=res.mass_error,
                    wall_time=time.perf_counter() - t, load=os.getloadavg()[0])
    finally:
        su.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default=str(ROOT / "inputs" / "scenes" / "droplet-2d-small.toml"))
    ap.add_argument("--factors", type=float, nargs="*", default=[0.8, 1.0, 1.25, 1.5, 2.0, 2.5])
    ap.add_argument("--sigma-ratio", type=float, default=None)
    ap.add_argument("--cutoff-ratio", type=float, default=None)
    ap.add_argument("--quadrature", type=int, default=None)
    ap.add_argument("--kernel", choices=["gaussian", "tapered"], default=None)
    ap.add_argument("--tag", default="")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    scene = S.load(a.scene)
    if scene.shear is not None:
        sc = S.parse(scene.source)
        sc.shear.c = 0.0
        scene = S.parse(R.to_toml(sc))
    t = time.perf_counter()
    ref = continuum_state(scene)
    Bc = ref.barrier
    print(f"{scene.name}: continuum barrier {Bc:.8f} ({time.perf_counter() - t:.1f} s)", flush=True)
    out = Path(a.out) if a.out else OUT / "discrete_saddle" / f"{scene.name}{a.tag}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    data = dict(scene=scene.name, continuum=Bc, sigma_ratio=a.sigma_ratio, cutoff_ratio=a.cutoff_ratio,
                quadrature=a.quadrature, kernel=a.kernel, rows=[])
    for f in a.factors:
        try:
            r = level(scene, f, ref, sigma_ratio=a.sigma_ratio, cutoff_ratio=a.cutoff_ratio,
                      quadrature=a.quadrature, kernel=a.kernel)
        except Exception as e:  # noqa: BLE001 - a factor that does not fit, a failure
            print(f"  factor {f:g}: {type(e).__name__}: {e}", flush=True)
            continue
        r["error"] = (r["barrier"] - Bc) / Bc
        data["rows"].append(r)
        out.write_text(json.dumps(data, indent=1))
        print(f"  h {r['spacing']:.4f} N {r['particles']:6d}: barrier {r['barrier']:.6f} "
              f"(remapped continuum state {r['barrier_remapped']:.6f}), error {r['error']:+.4%}, "
              f"Newton {r['iterations']} steps, {r['evaluations']} evaluations, residual {r['residual']:.1e}, "
              f"converged {r['converged']}, {r['wall_time']:.1f} s", flush=True)


if __name__ == "__main__":
    main()
