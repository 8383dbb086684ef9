"""Command line: ``python -m pyworkflow SUBCOMMAND ...``.

* ``path SCENE.toml -o OUT.h5 [--resume] [--max-iter N] [--quiet]``: minimum action path;
* ``report OUT.h5 [-o DIR]``: figures of a path file (snapshots, H and max|v| along it);
* ``check SCENE.toml``: validate a scene file and print what it sets up;
* ``dynamics SCENE.toml [-o OUTDIR] [--steps N] [--quiet]``: particle dynamics of a scene
  (trajectory.lammpstrj and summary.h5 in OUTDIR, default ./dynamics-NAME).
"""

from __future__ import annotations

import argparse
import sys


def _path(a):
    from . import scene as S
    from .driver import PathDiverged, run_path

    sc = S.load(a.scene)
    try:
        res = run_path(sc, a.output, resume=a.resume, quiet=a.quiet, max_iter=a.max_iter)
    except (PathDiverged, FloatingPointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    print(f"{sc.name}: barrier {res.barrier:.6g} (energy, lj units), relative residual "
          f"{res.residual:.3e}, {res.iteration} iterations, converged {res.converged}, "
          f"saddle image {res.saddle_index} -> {a.output}")
    return 0 if res.converged else 2


def _report(a):
    from .report import report

    files = report(a.pathfile, a.outdir)
    for f in files:
        print(f)
    return 0


def _check(a):
    from . import scene as S
    from .lattice import positions

    sc = S.load(a.scene)
    x = positions(sc.box, sc.particles.spacing, sc.particles.lattice)
    fl = sc.fluid
    print(f"{sc.name}: {sc.dimension}D box {sc.box}, {len(x)} particles "
          f"({sc.particles.lattice}, spacing {sc.particles.spacing}, sigma {sc.particles.sigma}, "
          f"cutoff {sc.particles.rc:.6g}, {sc.particles.kernel} kernel)")
    print(f"fluid: A {fl.A}, rho_v {fl.rho_v}, rho_l {fl.rho_l}, kappa {fl.kappa}, "
          f"rho_mean {fl.rho_mean} (spinodal {fl.spinodal[0]:.4g}), width {fl.width:.4g}, "
          f"tension {fl.tension:.4g}")
    return 0


def _dynamics(a):
    from . import scene as S
    from .dynamics import run_dynamics

    sc = S.load(a.scene)
    out = a.outdir or f"dynamics-{sc.name}"
    res = run_dynamics(sc, out, steps=a.steps, quiet=a.quiet)
    if res.rank != 0:
        return 0
    th = res.thermo
    print(f"{sc.name}: {int(th['step'][-1])} steps of dt {sc.dynamics.dt} "
          f"({'noise kT ' + repr(sc.fluid.kT) if sc.fluid.kT > 0 else 'deterministic'}"
          f"{', shear' if sc.shear is not None else ''}), pe {th['pe'][0]:.8g} -> "
          f"{th['pe'][-1]:.8g}, ke {th['ke'][-1]:.4g} (lj units), {res.wall_time:.1f} s "
          f"-> {res.trajectory}, {res.summary}")
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m pyworkflow", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    q = sub.add_parser("path", help="compute the minimum action path of a scene")
    q.add_argument("scene")
    q.add_argument("-o", "--output", required=True, help="path file (HDF5)")
    q.add_argument("--resume", action="store_true", help="continue from the checkpoint in OUTPUT")
    q.add_argument("--max-iter", type=int, default=None, help="override path.max_iter")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.set_defaults(func=_path)
    r = sub.add_parser("report", help="figures of a path file")
    r.add_argument("pathfile")
    r.add_argument("-o", "--outdir", default=None, help="folder for the figures (default: beside the file)")
    r.set_defaults(func=_report)
    c = sub.add_parser("check", help="validate a scene file")
    c.add_argument("scene")
    c.set_defaults(func=_check)
    y = sub.add_parser("dynamics", help="particle dynamics of a scene (trajectory + summary)")
    y.add_argument("scene")
    y.add_argument("-o", "--outdir", default=None,
                   help="output folder (default: ./dynamics-NAME)")
    y.add_argument("--steps", type=int, default=None, help="override dynamics.steps")
    y.add_argument("--quiet", action="store_true", help="no progress bar")
    y.set_defaults(func=_dynamics)
    a = p.parse_args(argv)
    from .scene import SceneError

    try:
        return a.func(a)
    except (SceneError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
