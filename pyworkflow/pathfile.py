"""The path file (HDF5, DESIGN.md §6) and checkpoints.

Layout (K images, N particles, d dimensions, I iterations):

* attributes: ``barrier`` (H at the transition state minus H at endpoint A, energy),
  ``converged`` (bool), ``scene`` (the TOML text), and also ``iteration``,
  ``saddle_index``, ``residual`` (relative normal residual), ``residual_ref``,
  ``residual_A``, ``residual_B`` (endpoint residuals), ``method``, ``climbing``
  (whether the climbing image is on), ``version``;
* ``images/energy`` H, ``images/free_energy`` F_h, ``images/kinetic`` sum P^2/2m
  (energy), ``images/vmax`` max |v_I| on the quadrature grid (length/time): (K,);
* ``images/mass`` (K, N) mass; ``images/momentum`` (K, N, d) mass*length/time;
* ``particles/positions`` (N, d) length;
* ``history/residual``, ``history/barrier``, ``history/wall_time`` (s): (I,).

A checkpoint is the same file with ``converged = False``; ``--resume`` reads it back.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import h5py
import numpy as np

from . import __version__


@dataclass
class PathState:
    mass: np.ndarray  # (K, N)
    momentum: np.ndarray  # (K, N, d)
    positions: np.ndarray  # (N, d)
    energy: np.ndarray = None
    free_energy: np.ndarray = None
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
    method: str = ""
    climbing: bool = False
    scene: str = ""
    history: dict = field(default_factory=lambda: {"residual": [], "barrier": [], "wall_time": []})


def write(path, st: PathState):
    """Write atomically (temporary file, then rename): a crash never leaves half a file."""
    tmp = f"{path}.tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs["barrier"] = st.barrier
        f.attrs["converged"] = bool(st.converged)
        f.attrs["scene"] = st.scene
        for k in ("iteration", "saddle_index"):
            f.attrs[k] = int(getattr(st, k))
        for k in ("residual", "residual_ref", "residual_A", "residual_B"):
            f.attrs[k] = float(getattr(st, k))
        f.attrs["method"] = st.method
        f.attrs["climbing"] = bool(st.climbing)
        f.attrs["version"] = __version__
        g = f.create_group("images")
        for k in ("energy", "free_energy", "kinetic", "vmax"):
            g[k] = np.asarray(getattr(st, k), dtype=float)
        g["mass"] = st.mass
        g["momentum"] = st.momentum
        f.create_group("particles")["positions"] = st.positions
        h = f.create_group("history")
        for k in ("residual", "barrier", "wall_time"):
            h[k] = np.asarray(st.history[k], dtype=float)
    os.replace(tmp, path)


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
            method=str(a.get("method", "")),
            climbing=bool(a.get("climbing", False)),
            scene=str(a["scene"]),
            history={k: list(f["history"][k][...]) for k in ("residual", "barrier", "wall_time")},
        )
    return st
