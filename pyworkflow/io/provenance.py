"""Provenance attributes written into every output file (path files, ``summary.h5``).

:func:`stamp` adds, as HDF5 attributes:

* ``pyworkflow_version``: the installed distribution's version (package metadata;
  ``pyworkflow.__version__`` when it is not installed);
* ``git_revision``, ``git_dirty``: the commit of the source checkout the package was
  imported from, and whether tracked files differ from it ("" / False when it does
  not run from a git checkout);
* ``lammps_version`` (LAMMPS's own date-style number, e.g. 20250722, and the wheel
  version), ``numpy_version``, ``scipy_version``, ``h5py_version``,
  ``mpi4py_version``, ``python_version``, ``platform``;
* ``command_line``: the command that produced the file (``python -m pyworkflow ...``
  when run through the command line, else ``sys.argv``);
* ``scene_sha256``: SHA-256 of the scene text (the text itself is the ``scene``
  attribute); ``seeds``: JSON object of the random seeds of the scene
  (``{"dynamics.seed": N}``: the path method draws no random numbers, dynamics with
  noise use this seed);
* ``created``: UTC time of writing (ISO 8601).

The static part is computed once per process.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
from importlib import metadata

_COMMAND: str | None = None


def set_command(argv) -> None:
    """Record the command line (called by :func:`pyworkflow.cli.main`)."""
    global _COMMAND
    _COMMAND = shlex.join(["python", "-m", "pyworkflow", *map(str, argv)])


def command_line() -> str:
    return _COMMAND if _COMMAND is not None else shlex.join(map(str, sys.argv))


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return ""


def _git(root: str):
    if not os.path.exists(os.path.join(root, ".git")):
        return "", False
    try:
        rev = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10)
        if rev.returncode != 0:
            return "", False
        st = subprocess.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=10)
        return rev.stdout.strip(), bool(st.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return "", False


@functools.lru_cache(maxsize=1)
def static() -> dict:
    """Versions and revision (computed once)."""
    from pyworkflow import __version__

    # the folder that holds pyworkflow/ (the checkout, or site-packages)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    rev, dirty = _git(root)
    try:
        import lammps

        lmp_native = str(getattr(lammps, "__version__", ""))
    except Exception:  # pragma: no cover - lammps is a hard dependency
        lmp_native = ""
    wheel = _version("lammps")
    return {
        "pyworkflow_version": _version("pyworkflow") or __version__,
        "git_revision": rev,
        "git_dirty": dirty,
        "lammps_version": f"{lmp_native} (wheel {wheel})" if wheel else lmp_native,
        "numpy_version": _version("numpy"),
        "scipy_version": _version("scipy"),
        "h5py_version": _version("h5py"),
        "mpi4py_version": _version("mpi4py"),
        "python_version": platform.python_version(),
        "platform": platform.platform(),
    }


def collect(scene_text: str = "", seeds: dict | None = None) -> dict:
    """All provenance attributes for a file made from ``scene_text``."""
    d = dict(static())
    d["command_line"] = command_line()
    d["scene_sha256"] = hashlib.sha256(scene_text.encode()).hexdigest()
    if seeds is None:
        seeds = _seeds_of(scene_text)
    d["seeds"] = json.dumps(seeds, sort_keys=True)
    d["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return d


def _seeds_of(scene_text: str) -> dict:
    try:
        from pyworkflow.config.scene import parse

        return {"dynamics.seed": int(parse(scene_text).dynamics.seed)}
    except Exception:
        return {}


def stamp(attrs, scene_text: str = "", seeds: dict | None = None) -> None:
    """Write the provenance attributes into an h5py ``attrs`` mapping."""
    for k, v in collect(scene_text, seeds).items():
        attrs[k] = v
