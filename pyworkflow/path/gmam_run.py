"""``path.method = "gmam"``: the minimum action path of the Freidlin-Wentzell action on
the fixed-position fields (DESIGN.md §8, issue 22), from the string's path.

1. The string (the seed's recipe) is computed first, into ``OUT-string.h5`` beside the
   output (:func:`string_file`; resumed like any string run): it is the starting path
   and the comparison.
2. Its images become an admissible path of :mod:`pyworkflow.path.mam` (the momenta
   kept, the segment durations from the mass equation as :func:`pyworkflow.path.action.
   path_action` finds them, the masses integrated from the momenta), and the discrete
   action is minimized over the momenta and durations on the array engine's drift
   (:class:`pyworkflow.path.mam_fluid.FluidSystem`, the momenta preconditioned per
   eigenmode of the friction, :class:`pyworkflow.path.mam_fluid.ModalPreconditioner`),
   one round of ``path.gmam_inner`` L-BFGS iterations after another, up to
   ``path.gmam_rounds``.  The end masses q_B are held exactly (the last interior
   image's momentum corrected by the dense C^+, :meth:`pyworkflow.path.mam.Problem.
   unpack_exact`) up to N d = ``EXACT_MAX`` momenta, by the augmented Lagrangian above:
   measured on the tiny scene at c = 0, 7 images, rounds of 100, the Lagrangian's end
   gap stalled at 7e-3 while its penalty rose to 1e9 and S wandered (1.082, 1.086, 1.072,
   1.082, 1.079, 1.121, 1.123, 1.257 x the barrier after 1 .. 8 rounds).
3. After every round the file ``OUT`` is written (a checkpoint: the path, the
   multiplier and penalty of the end condition, the segment durations, the history); ``--resume`` continues
   from it with the same numbers as an uninterrupted run.  Converged when the end
   condition holds to ``GAP_TOL``, the action changed by less than ``path.gmam_tol``
   (relative) over a round and no segment is longer than ``SPREAD_MAX`` times the mean
   (:func:`segment_spread`: a stretched segment is under-resolved; the former midpoint
   rule let one cross the barrier for free, the Gauss-Legendre rule charges it).

The file (:mod:`pyworkflow.io.pathfile`) has method "gmam", ``action`` = S (energy; the
rate is S / kT), ``images/time``, and in group ``mam``: ``action_string`` (the
string's path's action by :func:`pyworkflow.path.action.path_action`), ``crossing``
(the image from which the rest of the path adds less than 1e-3 of S: where the path has
crossed into the basin of B; the quasi-potential barrier is the action up to it,
attribute ``quasi_potential``), ``lam``, ``tau`` (the durations, (K-1,)), ``mu``,
``gap``, ``rounds``, ``exact`` (the end condition built in, else the Lagrangian;
a file without it: the Lagrangian), ``quad`` (the segments' quadrature, :func:`pyworkflow.path.mam.
quadrature`: 3 Gauss-Legendre nodes; a file without it was made with the midpoint rule,
0, and resumes with it).  ``barrier`` is
H at the highest image minus H at A along the minimum action path, as for the string.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from pyworkflow.config.scene import Scene, check_path
from pyworkflow.errors import Interrupted, UserError
from pyworkflow.io import pathfile
from pyworkflow.runtime.interrupt import SignalGuard
from pyworkflow.runtime.progress import root_bar, say, warn

GAP_TOL = 1e-6  # |q_{K-1} - q_B| / |q_B - q_A| at convergence
SPREAD_MAX = 3.0  # the longest segment (in (m, P)) against the mean at convergence: a
# longer one is under-resolved (with the former midpoint rule, measured on the tiny scene
# at c = 0: a segment 4.3x the mean, tau = 116, carried the path from vapor to droplet
# and the action fell to 0.14x the barrier; pyworkflow.path.mam.quadrature)
CROSSING_REST = 1e-3  # the part of S the path after the crossing image may still add


def string_file(out) -> str:
    """``OUT-string.h5`` beside ``OUT``: the string's path of a gMAM run."""
    root, ext = os.path.splitext(os.fspath(out))
    return f"{root}-string{ext or '.h5'}"


def _string_scene(scene: Scene) -> Scene:
    return dataclasses.replace(scene, path=dataclasses.replace(scene.path, method="string"))


def _array_scene(scene: Scene) -> Scene:
    return dataclasses.replace(scene, path=dataclasses.replace(scene.path, engine="array"))


def segment_spread(path) -> float:
    """The longest segment of the path in (m, P) (Euclidean) over the mean segment."""
    X = np.hstack([path.Q, path.P])
    dl = np.linalg.norm(np.diff(X, axis=0), axis=1)
    return float(dl.max() / max(dl.mean(), 1e-300))


def crossing(dS) -> int:
    """The first image k with sum_{j >= k} dS_j <= CROSSING_REST * S (dS per segment)."""
    S = float(np.sum(dS))
    rest = np.concatenate([np.cumsum(dS[::-1])[::-1], [0.0]])
    return int(np.argmax(rest <= CROSSING_REST * max(S, 1e-300)))


def run_gmam(scene: Scene, out, resume=False, quiet=False, max_iter=None):
    """Compute the minimum action path of ``scene`` into ``out``; returns the final
    :class:`pyworkflow.io.pathfile.PathState`.  ``max_iter`` overrides
    ``path.gmam_rounds``."""
    from pyworkflow.path import mam as M
    from pyworkflow.path.action import path_action
    from pyworkflow.path.driver import check_output, run_path
    from pyworkflow.path.mam_fluid import EXACT_MAX, FluidSystem
    from pyworkflow.path.setup import setup
    from pyworkflow.runtime import parallel

    check_path(scene)
    if parallel.world().size > 1:
        raise UserError("path.method = \"gmam\" runs on one process for now: run it without mpirun")
    if scene.fluid.eta is None:
        raise UserError("path.method = \"gmam\" needs fluid.eta: the noise is the friction's")
    try:
        import jax  # noqa: F401
    except ImportError:
        raise UserError("path.method = \"gmam\" needs JAX (the array engine's drift): "
                        "pip install '.[array]'") from None
    check_output(out, resume, scene)
    rounds = scene.path.gmam_rounds if max_iter is None else int(max_iter)
    sfile = string_file(out)
    st = run_path(_string_scene(scene), sfile, resume=resume and os.path.exists(sfile), quiet=quiet)
    if not st.converged:
        warn(f"the string did not converge ({sfile}): the minimum action method starts from it")
    old = pathfile.read_checked(out) if resume and os.path.exists(out) else None
    if old is not None and old.method == "gmam" and old.converged:
        return old
    su = setup(_array_scene(scene))
    try:
        fs = FluidSystem(su.flow)
        fs.reference(st.mass[0])  # the metric's preconditioner at A, whatever round starts
        if old is not None and old.method == "gmam" and old.mam is not None and old.time is not None:
            K = len(old.mass)
            path = M.Path(old.mass.copy(), old.momentum.reshape(K, -1).copy(), np.array(old.mam["tau"]))
            lam, mu = np.array(old.mam["lam"]), float(old.mam["mu"])
            done, hist = int(old.mam["rounds"]), {k: list(v) for k, v in old.history.items()}
            S_string = float(old.mam["action_string"])
            quad = int(old.mam.get("quad", 0))  # files before the quadrature: the midpoint rule
            exact = bool(old.mam.get("exact", False))  # files before it: the Lagrangian
        else:
            pa = path_action(su.flow, st.mass, st.momentum)
            S_string = pa.S_uphill + pa.S_downhill
            K = len(st.mass)
            tau = np.where(np.isfinite(pa.dt) & (pa.dt > 0), pa.dt, np.nanmedian(pa.dt[pa.dt > 0]))
            P0 = st.momentum.reshape(K, -1).copy()
            path = M.Path(M.integrate_q(st.mass[0], P0, tau, fs), P0, tau)
            lam, mu, done = None, 100.0, 0
            quad = M.QUAD
            exact = fs.n * fs.d <= EXACT_MAX
            hist = {"residual": [], "barrier": [], "wall_time": []}
        qB = st.mass[-1]
        t0 = time.perf_counter() - (hist["wall_time"][-1] if hist["wall_time"] else 0.0)
        bar = root_bar(rounds, "gmam", quiet)
        if bar is not None:
            bar.update(min(done, rounds))
        converged, state = False, None
        with SignalGuard(defer=True) as guard:
            while done < rounds:
                r = M.minimize_action(path, fs, qB=qB, rounds=1, inner=scene.path.gmam_inner,
                                      mu=mu, lam=lam, quad=quad, exact=exact)
                prev = hist["barrier"][-1] if hist["barrier"] else np.inf
                path, lam, mu, done = r.path, r.lam, r.mu, done + 1
                change = abs(r.S - prev) / max(abs(r.S), 1e-300)
                hist["residual"].append(change)
                hist["barrier"].append(r.S)
                hist["wall_time"].append(time.perf_counter() - t0)
                spread = segment_spread(path)
                converged = (r.gap < GAP_TOL and change < scene.path.gmam_tol
                             and spread <= SPREAD_MAX)
                state = _state(su, fs, st, scene, path, r, lam, mu, done, hist, S_string, converged,
                               quad, exact)
                pathfile.write(out, state)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(S=f"{r.S:.5g}", gap=f"{r.gap:.1e}")
                if guard.received is not None:
                    raise Interrupted(guard.received, f"interrupted after gMAM round {done}; the "
                                                      f"checkpoint in {out} is kept: continue with --resume")
                if converged:
                    break
        if bar is not None:
            bar.close()
        if converged is False and segment_spread(path) > SPREAD_MAX:
            warn(f"a segment of the path is {segment_spread(path):.2g}x the mean length (more "
                 f"than {SPREAD_MAX:g}x): under-resolved, its action is not to be trusted")
        final = state if state is not None else pathfile.read(out)  # (resumed at its end)
        say(f"gmam: action S = {final.action:.6g} (energy; the string's path {S_string:.6g}), "
            f"{done} rounds, end gap {final.mam['gap']:.1e}, converged {converged}")
        return final
    finally:
        su.close()


def _state(su, fs, st, scene, path, r, lam, mu, rounds, hist, S_string, converged, quad, exact):
    """The path file's state of a gMAM path (energies by the scene's flow)."""
    from pyworkflow.path import mam as M

    K = len(path.Q)
    Mi, Pi = path.Q, path.P.reshape(K, fs.n, fs.d)
    fr = su.flow.forces(Mi, Pi)
    kin = su.flow.kinetic(Mi, Pi)
    ext = np.zeros(K) if fr.external is None else fr.external
    H = fr.free_energy + ext + kin
    k = int(np.argmax(H[1:-1])) + 1
    dS = M.segment_actions(path, fs, quad)[0]
    kc = crossing(dS)
    return pathfile.PathState(
        mass=Mi.copy(), momentum=Pi.copy(), positions=su.positions, energy=H,
        free_energy=fr.free_energy, external=ext, kinetic=kin, vmax=su.flow.vmax(Mi, Pi),
        iteration=rounds, converged=bool(converged), barrier=float(H[k] - H[0]),
        residual=float(hist["residual"][-1]), residual_ref=1.0, saddle_index=k,
        residual_A=st.residual_A, residual_B=st.residual_B, method="gmam", update="",
        scene=scene.source, history={kk: list(v) for kk, v in hist.items()}, dt=float("nan"),
        stabilize=su.engine.stabilize, action=float(np.sum(dS)), time=path.time,
        mam={"lam": np.asarray(lam, dtype=float), "tau": np.asarray(path.tau, dtype=float), "mu": float(mu), "gap": float(r.gap),
             "rounds": int(rounds), "action_string": float(S_string), "crossing": kc,
             "quasi_potential": float(np.sum(dS[:kc])), "quad": int(quad),
             "exact": bool(exact)},
        phase="final" if converged else "gmam")
