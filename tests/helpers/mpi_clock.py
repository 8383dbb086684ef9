"""``python -m pyworkflow ARGS`` under mpirun with the clock of rank 1 running 100,000x
fast (time.monotonic only): that rank finds a time-based checkpoint due long before
the others do, which the ranks must agree on (a checkpoint is a collective).

Usage: mpirun -np 2 python mpi_clock.py path SCENE -o OUT.h5 ...
"""

import faulthandler
import sys
import time

faulthandler.dump_traceback_later(100, exit=True)  # a deadlock shows its stacks

from pyworkflow.runtime import parallel  # noqa: E402
from pyworkflow.cli import main  # noqa: E402

if parallel.world().rank == 1:
    _real = time.monotonic
    time.monotonic = lambda: 1.0e5 * _real()

sys.exit(main(sys.argv[1:]))
