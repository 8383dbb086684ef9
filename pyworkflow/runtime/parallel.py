"""The run context: one process, or K processes under ``mpirun`` (mpi4py, the ``mpich``
wheel's ``mpirun``).

Under ``mpirun -np K`` every rank runs the same driver; the interior images of the
string are split over the ranks in contiguous blocks (:func:`block`).  Each rank
evaluates its block with its own LAMMPS instance and does the string's per-image work
on it (rates, tangents, projections, its part of the reparametrization and of the
Anderson stepper's history, :class:`pyworkflow.path.pathstring.PathString`); what the ranks
exchange is small: the images next to each block, per-image scalars (energies,
residuals, segment lengths, the stepper's per-image sums) and, for checkpoints and the
result, the whole string.  Every sum over entries is taken per image in one fixed
order (:mod:`pyworkflow.runtime.native`) and the sums over images over the gathered per-image
values, so every rank takes the same decisions and the path equals the serial one bit
for bit.  Only rank 0 writes files, progress bars and messages (:attr:`Context.root`).

A process is "under MPI" when the launcher says so (``PMI_SIZE``, ``OMPI_COMM_WORLD_SIZE``
or ``PMIX_SIZE`` > 1); otherwise mpi4py is not needed for the run context.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

_SIZE_VARS = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_SIZE")


def launched_size() -> int:
    """Number of processes the launcher started (1 without a launcher)."""
    for k in _SIZE_VARS:
        v = os.environ.get(k)
        if v and v.isdigit():
            return int(v)
    return 1


def block(n: int, size: int, rank: int) -> tuple[int, int]:
    """[lo, hi) of rank ``rank``'s share of ``n`` items split into ``size`` contiguous,
    balanced blocks (the first n % size ranks get one more)."""
    q, r = divmod(n, size)
    lo = rank * q + min(rank, r)
    return lo, lo + q + (1 if rank < r else 0)


@dataclass
class Context:
    """A communicator (mpi4py) or None (serial), with this process's rank and size."""

    comm: object = None
    rank: int = 0
    size: int = 1
    comm_time: float = 0.0  # wall seconds in allgather (waiting for the slowest rank included)

    @property
    def root(self) -> bool:
        return self.rank == 0

    @property
    def parallel(self) -> bool:
        return self.size > 1

    def _layout(self, n: int, row: int):
        """(counts, displacements) of the :func:`block` split of n rows of ``row``
        entries (cached: the collectives of one iteration reuse a few)."""
        cache = self.__dict__.setdefault("_layouts", {})
        key = (n, row)
        if key not in cache:
            counts = [(block(n, self.size, r)[1] - block(n, self.size, r)[0]) * row for r in range(self.size)]
            displ = [0]
            for c in counts[:-1]:
                displ.append(displ[-1] + c)
            cache[key] = (counts, displ)
        return cache[key]

    def any(self, flag: bool) -> bool:
        """True on every rank when ``flag`` is true on any (a collective in parallel)."""
        if not self.parallel:
            return bool(flag)
        from mpi4py import MPI

        v = np.array([1 if flag else 0], dtype=np.int64)
        self.comm.Allreduce(MPI.IN_PLACE, v, op=MPI.MAX)
        return bool(v[0])

    def agree(self, signum, flag: bool):
        """(the signal received by any rank (the largest number) or None, :meth:`any` of
        ``flag``) in one collective: the driver's "stop" and "write a checkpoint now"
        (due by the clock, which the ranks read at different moments), which every rank
        must take together (a checkpoint gathers the string and the stepper's history)."""
        if not self.parallel:
            return signum, bool(flag)
        from mpi4py import MPI

        v = np.array([int(signum) if signum is not None else 0, 1 if flag else 0], dtype=np.int64)
        self.comm.Allreduce(MPI.IN_PLACE, v, op=MPI.MAX)
        return (int(v[0]) or None), bool(v[1])

    def bcast(self, obj, root: int = 0):
        return obj if not self.parallel else self.comm.bcast(obj, root=root)

    def allgather(self, local: np.ndarray, n: int) -> np.ndarray:
        """The (n, ...) array whose rows [lo, hi) of each rank are that rank's ``local``
        block (:func:`block` split of n); float64 arrays, gathered on every rank."""
        local = np.ascontiguousarray(local, dtype=float)
        if not self.parallel:
            return local
        from mpi4py import MPI

        row = int(np.prod(local.shape[1:], dtype=int))
        counts, displ = self._layout(n, row)
        out = np.empty((n,) + local.shape[1:], dtype=float)
        t = time.perf_counter()
        self.comm.Allgatherv([local, MPI.DOUBLE], [out, counts, displ, MPI.DOUBLE])
        self.comm_time += time.perf_counter() - t
        return out


    def iallgather(self, local: np.ndarray, n: int):
        """:meth:`allgather` started without waiting: returns a callable that waits and
        returns the gathered array (the caller does other work in between, which
        absorbs the ranks' differences in arriving here)."""
        local = np.ascontiguousarray(local, dtype=float)
        if not self.parallel:
            return lambda: local
        from mpi4py import MPI

        counts, displ = self._layout(n, int(np.prod(local.shape[1:], dtype=int)))
        out = np.empty((n,) + local.shape[1:], dtype=float)
        req = self.comm.Iallgatherv([local, MPI.DOUBLE], [out, counts, displ, MPI.DOUBLE])

        def wait(req=req, local=local, out=out):  # (local and out live until the wait)
            t = time.perf_counter()
            req.Wait()
            self.comm_time += time.perf_counter() - t
            return out

        return wait

    def allgather_into(self, full: np.ndarray):
        """Fill a C-contiguous float64 array (n, ...) in place on every rank: each rank's
        rows [lo, hi) (its :func:`block` of n) are already set and sent to all the
        others (MPI_IN_PLACE: no copies).  Serial: nothing to do."""
        if not self.parallel:
            return full
        from mpi4py import MPI

        if not (full.flags.c_contiguous and full.dtype == np.float64):
            raise ValueError("allgather_into needs a C-contiguous float64 array")
        n = len(full)
        counts, displ = self._layout(n, int(np.prod(full.shape[1:], dtype=int)))
        t = time.perf_counter()
        self.comm.Allgatherv(MPI.IN_PLACE, [full, counts, displ, MPI.DOUBLE])
        self.comm_time += time.perf_counter() - t
        return full

    def gather(self, local: np.ndarray, n: int):
        """:meth:`allgather` onto rank 0 only (None on the other ranks): for checkpoints,
        whose whole arrays only the writing rank needs."""
        local = np.ascontiguousarray(local, dtype=float)
        if not self.parallel:
            return local
        from mpi4py import MPI

        counts, displ = self._layout(n, int(np.prod(local.shape[1:], dtype=int)))
        out = np.empty((n,) + local.shape[1:], dtype=float) if self.root else None
        t = time.perf_counter()
        self.comm.Gatherv([local, MPI.DOUBLE], [out, counts, displ, MPI.DOUBLE] if self.root else None,
                          root=0)
        self.comm_time += time.perf_counter() - t
        return out


_WORLD: Context | None = None


def _one_thread_per_rank():
    """Keep BLAS/OpenMP pools to one thread per rank (idle pool threads spin on the cores
    the other ranks need): the environment variables set by ``import pyworkflow`` work
    only if numpy was not imported before, so the pools are also limited at run time."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn/MDAnalysis
        return
    if os.environ.get("OMP_NUM_THREADS", "1") == "1":
        threadpool_limits(1)


def world() -> Context:
    """The run context of this process (cached): COMM_WORLD under a launcher with more
    than one process, else serial."""
    global _WORLD
    if _WORLD is None:
        if launched_size() > 1:
            from mpi4py import MPI

            c = MPI.COMM_WORLD
            _WORLD = Context(c, c.Get_rank(), c.Get_size())
            _one_thread_per_rank()
        else:
            _WORLD = Context()
    return _WORLD


SERIAL = Context()
