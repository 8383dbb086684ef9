"""pyworkflow: minimum action paths of the liquid-vapor transition in fluctuating SPH.

Importing this package makes ``lammps.lammps()`` usable: it loads the ``mpich``
wheel's libmpi into the process with global symbols (liblammps is linked against
it).  It does not initialize MPI: LAMMPS (or mpi4py, if the caller imports it)
does that.  The ``sph/korteweg`` plugin is found by LAMMPS through the
``lammps.plugins`` entry point (see :mod:`pyworkflow._plugin_path`).
"""

from __future__ import annotations

import ctypes
import os
from importlib import metadata

# Under mpirun every rank is one busy process: keep the numerical libraries to one
# thread per rank (their idle threads would spin on the cores the other ranks need),
# unless the user says otherwise.
if any(os.environ.get(k, "1").isdigit() and int(os.environ.get(k, "1")) > 1
       for k in ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_SIZE")):
    for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_k, "1")

try:  # the installed distribution's version (pyproject.toml), not a copy of it
    __version__ = metadata.version("pyworkflow")
except metadata.PackageNotFoundError:  # imported from a checkout that was never installed
    __version__ = "0.10.0"


def _load_libmpi() -> None:
    try:
        files = metadata.files("mpich") or []
    except metadata.PackageNotFoundError:  # a system MPI may be used instead
        return
    for f in files:
        if f.name.startswith("libmpi.so.") and f.name[len("libmpi.so."):].isdigit():
            ctypes.CDLL(str(f.locate()), mode=ctypes.RTLD_GLOBAL)
            return


_load_libmpi()
