"""LAMMPS at fixed particle positions: forces of one image after another.

:class:`FixedEngine` holds one LAMMPS instance (``sph/korteweg`` with ``split yes``)
whose particles never move.  For an image (masses m, momenta P) it writes m and
v = P/m straight into LAMMPS's per-atom arrays, runs one force evaluation
(``run 1 pre no post no``: no neighbor rebuild, ghost positions and velocities
forwarded, ghost masses forwarded by the pair style) and reads back

* ``fc``: conservative force F^C = -dF_h/dr, (N, d), energy/length;
* ``ff``: friction force -R v (no noise), (N, d), energy/length;
* ``free_energy``: F_h (energy), and optionally ``mu`` = dF_h/dm (energy/mass).

:meth:`FixedEngine.evaluate_images` maps this over a stack of images; an
implementation that splits images over MPI ranks (one LAMMPS instance per group)
only needs to provide the same method.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .lmpsession import PairSettings, ParticleSystem


@dataclass
class ImageForces:
    """Forces of K images: fc, ff (K, N, d); free_energy (K,); mu (K, N) or None."""

    fc: np.ndarray
    ff: np.ndarray
    free_energy: np.ndarray
    mu: np.ndarray


def pair_settings(scene, friction=True, noise=False, split=True, extra=""):
    """PairSettings of a scene (the [fluid] and [particles] tables)."""
    fl, pa = scene.fluid, scene.particles
    return PairSettings(
        sigma=pa.sigma,
        kappa=fl.kappa,
        fe=("doublewell", fl.A, fl.rho_v, fl.rho_l),
        cutoff=pa.rc,
        eta=tuple(fl.eta) if friction else None,
        kT=fl.kT if noise else 0.0,
        seed=scene.dynamics.seed,
        split=split,
        kernel=pa.kernel,
        extra=extra,
    )


class FixedEngine:
    """One LAMMPS instance with particles at fixed ``positions`` in ``box``.

    ``pair`` is a :class:`PairSettings` with ``split=True``.  Runs on one MPI rank
    (the communicator ``comm``, default COMM_SELF when mpi4py is imported).
    """

    def __init__(self, box, positions, pair: PairSettings, masses=None, comm=None):
        if not pair.split:
            raise ValueError("FixedEngine needs PairSettings(split=True)")
        n, d = np.shape(positions)
        m0 = np.ones(n) if masses is None else masses
        if comm is None:
            try:
                from mpi4py import MPI

                comm = MPI.COMM_SELF
            except ImportError:  # pragma: no cover
                comm = None
        self.sys = ParticleSystem(box, positions, m0, pair, comm=comm, sort=False)
        self.n, self.dim = n, d
        self.sys.lmp.commands_string(
            """
            thermo_style custom step pe
            thermo_modify norm no
            thermo 1000000000
            """
        )
        self.sys.evaluate()  # builds neighbor lists and ghosts once
        lmp = self.sys.lmp
        if lmp.extract_setting("world_size") != 1:
            raise RuntimeError("FixedEngine runs on one MPI rank per instance")
        ids = np.asarray(lmp.numpy.extract_atom("id"))[:n]
        if not np.array_equal(ids, np.arange(1, n + 1)):
            raise RuntimeError("LAMMPS reordered the atoms: expected creation order")
        self.calls = 0
        self.lammps_time = 0.0  # wall seconds spent inside LAMMPS force evaluations
        self._cached = None

    def _views(self):
        """numpy views of LAMMPS's per-atom arrays (no copies).  The particles never
        move and no neighbor list is rebuilt, so the arrays are never reallocated
        after the first evaluation and the views stay valid."""
        if self._cached is None:
            np_ = self.sys.lmp.numpy
            n = self.n
            self._cached = (np_.extract_atom("rmass")[:n], np_.extract_atom("v")[:n],
                            np_.extract_atom("d2_sphk_fc")[:n], np_.extract_atom("d2_sphk_ff")[:n],
                            np_.extract_atom("d_sphk_mu")[:n])
        return self._cached

    def _run(self, m, P):
        rmass, v, fc, ff, mu = self._views()
        rmass[:] = m
        np.divide(P, m[:, None], out=v[:, : self.dim])
        t = time.perf_counter()
        self.sys.lmp.command("run 1 pre no post no")
        self.lammps_time += time.perf_counter() - t
        self.calls += 1
        return fc, ff, mu, float(self.sys.lmp.get_thermo("pe"))

    def evaluate(self, m, P):
        """Forces of one image; m (N,), P (N, d).  Returns copies (fc, ff, F_h, mu)."""
        fc, ff, mu, fe = self._run(m, P)
        return fc[:, : self.dim].copy(), ff[:, : self.dim].copy(), fe, mu.copy()

    def evaluate_images(self, M, P, want_mu=False) -> ImageForces:
        """Forces of K images; M (K, N), P (K, N, d).  ``mu`` only if ``want_mu``."""
        K, d = len(M), self.dim
        out = ImageForces(np.empty((K, self.n, d)), np.empty((K, self.n, d)), np.empty(K),
                          np.empty((K, self.n)) if want_mu else None)
        for k in range(K):
            fc, ff, mu, out.free_energy[k] = self._run(M[k], P[k])
            out.fc[k] = fc[:, :d]
            out.ff[k] = ff[:, :d]
            if want_mu:
                out.mu[k] = mu
        return out

    def close(self):
        self.sys.close()
