"""The path file (HDF5, DESIGN.md §6) and checkpoints.

Layout (K images, N particles, d dimensions, I iterations):

* attributes: ``barrier`` (H at the transition state minus H at endpoint A, energy),
  ``converged`` (bool), ``scene`` (the TOML text), and also ``iteration``,
  ``saddle_index``, ``residual`` (relative normal residual), ``residual_ref``,
  ``residual_A``, ``residual_B`` (endpoint residuals), ``method``, ``climbing``
  (whether the climbing image is on), ``version``, ``phase`` ("relaxed", "string" or
  "final"), ``plan`` (JSON: every automatic choice of the method as the run decided it,
  :class:`pyworkflow.config.plan.Plan`), and the provenance attributes of :mod:`pyworkflow.io.provenance`
  (``pyworkflow_version``, ``git_revision``, ``git_dirty``, ``lammps_version``,
  ``numpy_version``, ``scipy_version``, ``h5py_version``, ``mpi4py_version``,
  ``python_version``, ``platform``, ``command_line``, ``scene_sha256``, ``seeds``,
  ``created``);
* ``images/energy`` H, ``images/free_energy`` F_h, ``images/external`` the forcing
  energy sum m phi of ``fix shear/forcing`` (shear scenes; zeros otherwise),
  ``images/kinetic`` sum P^2/2m (energy), H = F_h + external + kinetic;
  ``images/vmax`` max |v_I| on the quadrature grid (length/time): (K,);
* ``images/mass`` (K, N) mass; ``images/momentum`` (K, N, d) mass*length/time;
* ``particles/positions`` (N, d) length;
* ``history/residual``, ``history/barrier``, ``history/wall_time`` (s): (I,);
* method "gmam" (:mod:`pyworkflow.path.gmam_run`): attribute ``action`` (the path's
  Freidlin-Wentzell action, energy), ``images/time`` (K,) time units, group ``mam``
  (the minimizer's state and the comparison with the string; history/residual holds
  the relative change of the action per round, history/barrier the action).

A checkpoint is the same file with ``converged = False``; ``--resume`` reads it back
(:func:`read_checked`: one-line errors for a missing, truncated or foreign file).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

import h5py
import numpy as np

from pyworkflow import __version__
from pyworkflow.io import atomic, provenance
from pyworkflow.errors import PathFileError


@dataclass
class PathState:
    mass: np.ndarray  # (K, N)
    momentum: np.ndarray  # (K, N, d)
    positions: np.ndarray  # (N, d)
    energy: np.ndarray = None
    free_energy: np.ndarray = None
    external: np.ndarray = None  # (K,) forcing energy sum m phi (zeros without [shear])
    kinetic: np.ndarray = None
    vmax: np.ndarray = None
    iteration: int = 0
    converged: bool = False
    barrier: float = float("nan")
    residual: float = float("nan")
    residual_ref: float = float("nan")
    saddle_index: int = -1
    residual_A: float = float("nan")
    residual_B: float = float("nan")
    method: str = ""  # attribute "method": "string" (the seed's recipe) or "gmam"
    update: str = ""  # attribute "update": the string's update, "simplified" or "projected"
    climbing: bool = False
    scene: str = ""
    history: dict = field(default_factory=lambda: {"residual": [], "barrier": [], "wall_time": []})
    stepper: dict | None = None  # group "stepper": the history of an accelerated stepper
    # (pyworkflow.path.stepper.Anderson.state), so that --resume continues bit for bit
    step_scale: float = 1.0  # attribute "step_scale": the factor the driver applied to
    # path.dt and path.relax_dt (1, or 1/4^k after k unstable endpoint relaxations)
    dt: float = float("nan")  # attribute "dt": the step the string iterated with (path.dt,
    # or the step "auto" found, times step_scale)
    climb_image: int = -1  # attribute "climb_image": k*, the transition-state image of
    # the last iteration's update (-1: none yet); it keeps its place against a rival
    # within 1e-3 of the barrier (pyworkflow.path.pathstring), so --resume needs it
    stabilize: float = float("nan")  # attribute "stabilize": eps of the pair style's
    # grid-scale mass penalty the run used (raised from "auto" if B's minimization ran away)
    plan: str = ""  # attribute "plan": JSON of the run's pyworkflow.config.plan.Plan
    action: float = float("nan")  # attribute "action": the Freidlin-Wentzell action of
    # the path (energy; method "gmam": its own discrete action, pyworkflow.path.mam)
    time: np.ndarray | None = None  # images/time (K,): the time of each image from A
    # along a minimum action path (time units; method "gmam")
    mam: dict | None = None  # group "mam": the minimizer's state to resume (dataset
    # "lam", attributes "mu", "gap", "rounds") and results ("action_string": the
    # string's action, "crossing": the image where the action is complete)
    phase: str = ""  # attribute "phase": "relaxed" (endpoints relaxed, string not iterated
    # yet), "string" (a checkpoint of the iteration), "final" (the result); see read_checked


def write(path, st: PathState):
    """Write atomically (:func:`pyworkflow.io.atomic.write_atomic`: the space reserved
    first, a temporary file flushed to disk, then renamed over ``path``): a crash never
    leaves half a file, and a failed write (full disk, read-only folder) leaves ``path``
    as it was and raises :class:`pyworkflow.errors.WriteFailed`, one line naming what
    was being written and what ``path`` keeps (and ``--resume`` where it holds a
    checkpoint to continue from)."""
    atomic.write_atomic(path, lambda tmp: _write_file(tmp, st), size=_nbytes(st),
                        what=_describe(st), kept=lambda: _kept(path))


def _nbytes(st: PathState) -> int:
    """The data bytes of a state's file (arrays, scene text)."""
    n = sum(np.asarray(a).nbytes for a in (st.mass, st.momentum, st.positions) if a is not None)
    n += 5 * 8 * len(st.mass) + 3 * 8 * len(st.history.get("residual", []))
    if st.stepper:
        n += sum(v.nbytes for v in st.stepper.values() if isinstance(v, np.ndarray))
    return n + 4 * len(st.scene)


def _describe(st: PathState) -> str:
    it = int(st.iteration)
    if st.phase == "final":
        return f"the {'converged ' if st.converged else ''}result of iteration {it}"
    if st.phase == "relaxed":
        return "the checkpoint of the relaxed endpoints"
    return f"the checkpoint of iteration {it}"


def _kept(path):
    """(what ``path`` keeps after a failed write, what to do next)."""
    p = os.fspath(path)
    if not is_path_file(p):
        return ("nothing is kept" if not os.path.exists(p) else f"{p} keeps its previous content",
                "run again")
    try:
        with h5py.File(p, "r") as f:
            it, conv = int(f.attrs.get("iteration", 0)), bool(f.attrs["converged"])
            phase = str(f.attrs.get("phase", ""))
    except (OSError, KeyError, ValueError):
        return f"{p} keeps its previous content", "run again"
    if conv:
        return f"{p} keeps the converged path it held", "run again"
    what = "the relaxed endpoints" if phase == "relaxed" else f"the checkpoint of iteration {it}"
    return f"{p} keeps {what}", "continue with --resume"


@functools.lru_cache(maxsize=8)
def pair_style_of(scene_text: str, stabilize: float = float("nan")) -> str:
    """The ``pair_style`` line the path's engine ran with (attribute ``pair_style``:
    F_h of any image is that style's energy at the file's masses and positions);
    ``stabilize``: the penalty eps actually used, if known."""
    import dataclasses
    import math

    from pyworkflow.lammps.engine import pair_settings
    from pyworkflow.config.scene import parse

    pair = pair_settings(parse(scene_text))
    if math.isfinite(stabilize):
        pair = dataclasses.replace(pair, stabilize=stabilize)
    return pair.command()


def _write_file(tmp, st: PathState):
    with h5py.File(tmp, "w") as f:
        f.attrs["barrier"] = st.barrier
        f.attrs["converged"] = bool(st.converged)
        f.attrs["scene"] = st.scene
        for k in ("iteration", "saddle_index"):
            f.attrs[k] = int(getattr(st, k))
        for k in ("residual", "residual_ref", "residual_A", "residual_B"):
            f.attrs[k] = float(getattr(st, k))
        f.attrs["method"] = st.method
        if st.update:
            f.attrs["update"] = st.update
        f.attrs["climbing"] = bool(st.climbing)
        f.attrs["step_scale"] = float(st.step_scale)
        f.attrs["dt"] = float(st.dt)
        f.attrs["climb_image"] = int(st.climb_image)
        f.attrs["version"] = __version__
        if st.phase:
            f.attrs["phase"] = st.phase
        if np.isfinite(st.action):
            f.attrs["action"] = float(st.action)
        if st.plan:
            f.attrs["plan"] = st.plan
        provenance.stamp(f.attrs, st.scene)
        f.attrs["stabilize"] = float(st.stabilize)
        if st.scene:
            f.attrs["pair_style"] = pair_style_of(st.scene, float(st.stabilize))
        g = f.create_group("images")
        if st.external is None:
            st.external = np.zeros(len(st.mass))
        for k in ("energy", "free_energy", "external", "kinetic", "vmax"):
            g[k] = np.asarray(getattr(st, k), dtype=float)
        g["mass"] = st.mass
        g["momentum"] = st.momentum
        if st.time is not None:
            g["time"] = np.asarray(st.time, dtype=float)
        if st.mam is not None:
            _write_group(f, "mam", st.mam)
        f.create_group("particles")["positions"] = st.positions
        h = f.create_group("history")
        for k in ("residual", "barrier", "wall_time"):
            h[k] = np.asarray(st.history[k], dtype=float)
        if st.stepper is not None:
            _write_group(f, "stepper", st.stepper)


def _write_group(f, name, d: dict):
    """A dict as group ``name``: arrays as datasets, everything else as attributes."""
    g = f.create_group(name)
    for k, v in d.items():
        if isinstance(v, np.ndarray):
            g[k] = v
        else:
            g.attrs[k] = v


def _read_group(f, name):
    """The dict of :func:`_write_group` (None without the group)."""
    if name not in f:
        return None
    return {**{k: f[name][k][...] for k in f[name]}, **dict(f[name].attrs)}


def _method_attrs(a) -> dict:
    """method and update of a file's attributes; a file before 0.8 has the update in
    "method" ("simplified" or "projected") and no "update"."""
    m, u = str(a.get("method", "")), str(a.get("update", ""))
    if m in ("simplified", "projected") and not u:
        m, u = "string", m
    return dict(method=m, update=u)


def read(path) -> PathState:
    with h5py.File(path, "r") as f:
        a = f.attrs
        g = f["images"]
        st = PathState(
            mass=g["mass"][...],
            momentum=g["momentum"][...],
            positions=f["particles/positions"][...],
            energy=g["energy"][...],
            free_energy=g["free_energy"][...],
            external=g["external"][...] if "external" in g else np.zeros(len(g["mass"])),
            kinetic=g["kinetic"][...],
            vmax=g["vmax"][...],
            iteration=int(a.get("iteration", 0)),
            converged=bool(a["converged"]),
            barrier=float(a["barrier"]),
            residual=float(a.get("residual", np.nan)),
            residual_ref=float(a.get("residual_ref", np.nan)),
            saddle_index=int(a.get("saddle_index", -1)),
            residual_A=float(a.get("residual_A", np.nan)),
            residual_B=float(a.get("residual_B", np.nan)),
            **_method_attrs(a),
            climbing=bool(a.get("climbing", False)),
            step_scale=float(a.get("step_scale", 1.0)),
            dt=float(a.get("dt", np.nan)),
            climb_image=int(a.get("climb_image", -1)),
            stabilize=float(a.get("stabilize", np.nan)),
            plan=str(a.get("plan", "")),
            scene=str(a["scene"]),
            history={k: list(f["history"][k][...]) for k in ("residual", "barrier", "wall_time")},
            stepper=_read_group(f, "stepper"),
            action=float(a.get("action", np.nan)),
            time=g["time"][...] if "time" in g else None,
            mam=_read_group(f, "mam"),
        )
    return st


def is_path_file(path) -> bool:
    """True when ``path`` is an HDF5 file with the path-file layout (or a checkpoint)."""
    try:
        if not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as f:
            return "scene" in f.attrs and "images" in f
    except (OSError, ValueError):
        return False


def read_checked(path) -> PathState:
    """:func:`read` with one-line errors: a missing, unreadable, truncated or foreign
    file raises :class:`pyworkflow.errors.PathFileError` (a UserError).  The returned
    state also carries the ``phase`` attribute ("" for files older than it)."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise PathFileError(f"path file not found: {p}")
    if os.path.isdir(p):
        raise PathFileError(f"{p} is a directory, not a path file")
    try:
        ok = h5py.is_hdf5(p)
    except OSError as e:
        raise PathFileError(f"cannot read {p}: {e.strerror or e}") from None
    if not ok:
        raise PathFileError(f"{p} is not an HDF5 path file (truncated, or not written by "
                            f"pyworkflow)")
    try:
        st = read(p)
        with h5py.File(p, "r") as f:
            st.phase = str(f.attrs.get("phase", ""))
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise PathFileError(f"{p} is not a readable path file (truncated, or not written by "
                            f"pyworkflow): {type(e).__name__}: {e}") from None
    K = len(st.mass)
    if st.mass.ndim != 2 or st.momentum.shape[:2] != st.mass.shape or K < 2:
        raise PathFileError(f"{p}: images/mass {st.mass.shape} and images/momentum "
                            f"{st.momentum.shape} do not form a path")
    bad = check_content(st)
    if bad:
        raise PathFileError(f"{p} is corrupt: {bad} (a path file holds finite positive masses; "
                            f"run the path again without --resume)")
    return st


def check_content(st: PathState) -> str:
    """What is wrong with the numbers of a path state ("" when nothing): finite
    positive masses, finite momenta, iteration >= 0, climb image -1 or an interior
    image, a positive finite step and step scale where recorded."""
    K = len(st.mass)
    if not np.all(np.isfinite(st.mass)):
        k = int(np.argwhere(~np.isfinite(st.mass))[0][0])
        return f"image {k} has a non-finite mass"
    if not np.all(st.mass > 0):
        k, i = (int(v) for v in np.argwhere(st.mass <= 0)[0])
        return f"image {k} has a non-positive mass {st.mass[k, i]:.3g} (particle {i})"
    if not np.all(np.isfinite(st.momentum)):
        k = int(np.argwhere(~np.isfinite(st.momentum))[0][0])
        return f"image {k} has a non-finite momentum"
    if st.iteration < 0:
        return f"iteration {st.iteration} < 0"
    if not (st.climb_image == -1 or 0 < st.climb_image < K - 1):
        return f"climb_image {st.climb_image} is not -1 or an interior image 1 .. {K - 2}"
    if not (np.isnan(st.dt) or 0 < st.dt < np.inf):
        return f"dt = {st.dt!r} is not a positive finite step"
    if not 0 < st.step_scale <= 1:
        return f"step_scale = {st.step_scale!r} is not in (0, 1]"
    return ""
