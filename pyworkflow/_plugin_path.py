"""Entry point of the ``lammps.plugins`` group.

The lammps wheel calls :func:`plugin_dir` when ``lammps`` is imported and adds the
returned folder to ``LAMMPS_PLUGIN_PATH``; LAMMPS then auto-loads every file in it
whose name ends in ``plugin.so``.  This module must stay light: it must not import
``lammps`` (or anything that does).
"""

from __future__ import annotations

import os
from importlib import metadata

PLUGIN_FILE = "sphkortewegplugin.so"


def plugin_library(name: str = PLUGIN_FILE) -> str:
    """Absolute path of the installed plugin library (or of another library ``name``
    installed beside it, such as pyworkflow.runtime.native's ``libpwrates.so``).

    Looked up in the installed distribution's file list, so that it is found even
    when ``pyworkflow`` itself is imported from a source checkout.
    """
    try:
        files = metadata.files("pyworkflow") or []
    except metadata.PackageNotFoundError:
        files = []
    for f in files:
        if str(f).endswith(name):
            return str(f.locate().resolve())
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_plugin", name)
    if os.path.exists(here):
        return here
    raise FileNotFoundError(
        f"{name} is not installed: run `make install` (pip install --no-build-isolation .)"
    )


def plugin_dir() -> str:
    """Folder that holds the plugin library (value for LAMMPS_PLUGIN_PATH)."""
    try:
        return os.path.dirname(plugin_library())
    except FileNotFoundError:
        return ""


if __name__ == "__main__":  # python -m pyworkflow._plugin_path [--library]
    import sys

    if sys.argv[1:] == ["--library"]:
        print(plugin_library())
    else:
        print(plugin_dir())
