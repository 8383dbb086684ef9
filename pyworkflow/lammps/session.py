"""A LAMMPS instance holding one fixed set of SPH particles.

:class:`ParticleSystem` builds a periodic box (origin 0, lengths ``box``) with N
atoms of per-atom mass (``rmass``) and the ``sph/korteweg`` pair style, and
evaluates energies and forces through the library interface.  All arrays are
in atom-ID order (ID = row + 1), gathered over every MPI rank:

* positions, velocities: shape (N, d), length units; velocities length/time;
* masses: shape (N,), mass units;
* forces: shape (N, d), energy/length.

Units are LAMMPS ``lj`` (reduced): the fluid parameters of the pair style set
the scales (density = mass/length^d, free energy = energy).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np

import pyworkflow  # noqa: F401  (loads libmpi before liblammps)
import lammps

from pyworkflow.physics.lattice import square_lattice  # noqa: F401  (re-exported for callers)


@dataclass
class PairSettings:
    """Arguments of ``pair_style sph/korteweg`` (see the style documentation).

    ``fe`` is ``("doublewell", A, rho_v, rho_l)`` or ``("vdw", kT, a, b)``.
    ``eta`` is ``(eta_v, eta_l)`` or None (no friction); ``kT`` > 0 adds noise.
    ``pb`` is the background pressure P0 (keyword ``pb``: f -> f - P0, so p -> p + P0
    with the continuum dynamics unchanged; for moving-particle dynamics of the double
    well); 0 (the default) writes no keyword.  ``stabilize`` is the grid-scale mass
    penalty eps (keyword ``stabilize``: F_h + (eps/2) sum_i D_i^2/n_i, D_i = m_i n_i -
    rho_i, n_i = sum_j W_ij; zero for equal masses; the path method's fixed-position
    mass fields need it, see :mod:`pyworkflow.physics.stabilize`); 0 writes no keyword.
    """

    sigma: float
    kappa: float
    fe: tuple = ("doublewell", 0.5, 1.0, 3.0)
    cutoff: float | None = None
    eta: tuple | None = None
    etarho: tuple | None = None
    kT: float = 0.0
    seed: int = 12345
    split: bool = False
    kernel: str = "tapered"  # or "gaussian" (cut at rc; does not conserve energy in NVE)
    pb: float = 0.0
    stabilize: float = 0.0
    extra: str = ""

    def command(self) -> str:
        """The ``pair_style`` command line."""
        parts = [f"pair_style sph/korteweg sigma {float(self.sigma)!r} kappa {float(self.kappa)!r}"]
        parts.append("fe " + " ".join([str(self.fe[0])] + [repr(float(v)) for v in self.fe[1:]]))
        if self.cutoff is not None:
            parts.append(f"cutoff {float(self.cutoff)!r}")
        if self.eta is not None:
            parts.append(f"eta {float(self.eta[0])!r} {float(self.eta[1])!r}")
        if self.etarho is not None:
            parts.append(f"etarho {float(self.etarho[0])!r} {float(self.etarho[1])!r}")
        if self.kT > 0:
            # units lj (k_B = 1): the temperature T of 'temp' equals the energy kT
            parts.append(f"temp {float(self.kT)!r} seed {int(self.seed)}")
        parts.append(f"kernel {self.kernel}")  # always explicit in the log
        if self.pb:
            parts.append(f"pb {float(self.pb)!r}")
        if self.stabilize:
            parts.append(f"stabilize {float(self.stabilize)!r}")
        if self.split:
            parts.append("split yes")
        if self.extra:
            parts.append(self.extra)
        return " ".join(parts)


@dataclass
class ParticleSystem:
    """N particles in a periodic box, with the sph/korteweg style.

    Parameters
    ----------
    box : lengths of the periodic box (d values; origin at 0).
    positions : (N, d) array.
    masses : (N,) array of positive masses.
    pair : :class:`PairSettings`.
    velocities : optional (N, d) array.
    newton : newton_pair setting.
    timestep : LAMMPS timestep (time units); needed with noise.
    skin : neighbor skin (length).
    comm : optional mpi4py communicator for the instance (default: MPI_COMM_WORLD).
    types : optional (N,) array of LAMMPS atom types (default: all 1); the box gets
        max(types) types.
    coeffs : extra ``pair_coeff`` commands issued after ``pair_coeff * *`` (e.g.
        ``("pair_coeff 2 2 solid", "pair_coeff 1 2 wall -0.1")`` for a wall type).
    """

    box: tuple
    positions: np.ndarray
    masses: np.ndarray
    pair: PairSettings
    velocities: np.ndarray | None = None
    newton: bool = True
    timestep: float = 0.005
    skin: float = 0.3
    comm: object = None
    screen: bool = False
    sort: bool = True  # False keeps LAMMPS's local order = creation order (one rank)
    types: np.ndarray | None = None
    coeffs: tuple = ()
    lmp: lammps.lammps = field(init=False, repr=False)

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=float)
        self.box = tuple(float(b) for b in self.box)
        self.dim = len(self.box)
        if self.dim not in (2, 3):
            raise ValueError(f"box must have 2 or 3 lengths, got {self.box!r}")
        n, d = self.positions.shape
        if d != self.dim:
            raise ValueError(f"positions have {d} columns, box has {self.dim} lengths")
        self.natoms = n
        types = [1] * n if self.types is None else [int(t) for t in self.types]
        if len(types) != n or min(types) < 1:
            raise ValueError(f"types must be {n} positive integers")
        ntypes = max(types)
        args = ["-log", "none", "-nocite"]
        if not self.screen:
            args += ["-screen", "none"]
        if self.comm is not None:
            self.lmp = lammps.lammps(cmdargs=args, comm=self.comm)
        else:
            self.lmp = lammps.lammps(cmdargs=args)
        L = self.box
        zhi = L[2] if self.dim == 3 else 0.5
        zlo = 0.0 if self.dim == 3 else -0.5
        self.lmp.commands_string(
            f"""
            units lj
            dimension {self.dim}
            atom_style atomic
            atom_modify map array{'' if self.sort else ' sort 0 0.0'}
            boundary p p p
            newton {'on' if self.newton else 'off'}
            region box block 0 {L[0]!r} 0 {L[1]!r} {zlo!r} {zhi!r}
            create_box {ntypes} box
            mass * 1.0
            """
        )
        x3 = np.zeros((n, 3))
        x3[:, : self.dim] = self.positions
        v3 = np.zeros((n, 3))
        if self.velocities is not None:
            v3[:, : self.dim] = self.velocities
        ids = list(range(1, n + 1))
        created = self.lmp.create_atoms(n, ids, types, x3.ravel().tolist(), v3.ravel().tolist())
        if created != n:
            raise RuntimeError(f"LAMMPS created {created} of {n} atoms (outside the box?)")
        self.lmp.commands_string(
            f"""
            fix sphk_mass all property/atom rmass ghost yes
            comm_modify vel yes
            neighbor {float(self.skin)!r} bin
            neigh_modify every 1 delay 0 check yes
            timestep {float(self.timestep)!r}
            thermo_modify norm no
            compute sphk_pea all pe/atom
            """
        )
        self.set_masses(self.masses)
        self.lmp.command(self.pair.command())
        self.lmp.command("pair_coeff * *")
        for c in self.coeffs:
            self.lmp.command(c)

    # -- per-atom data -------------------------------------------------------
    def _scatter(self, name, arr, count):
        arr = np.ascontiguousarray(arr, dtype=float).ravel()
        buf = (ctypes.c_double * arr.size)(*arr)
        self.lmp.scatter(name, 1, count, buf)

    def _gather(self, name, count):
        data = self.lmp.gather(name, 1, count)
        a = np.ctypeslib.as_array(data).copy()
        return a.reshape(self.natoms, count) if count > 1 else a

    def set_masses(self, m):
        m = np.asarray(m, dtype=float)
        if m.shape != (self.natoms,):
            raise ValueError(f"masses must have shape ({self.natoms},), got {m.shape}")
        if not np.all(m > 0):
            raise ValueError(f"masses must be positive; smallest is {m.min()!r}")
        self.masses = m.copy()
        self._scatter("rmass", m, 1)

    def set_velocities(self, v):
        v3 = np.zeros((self.natoms, 3))
        v3[:, : self.dim] = v
        self._scatter("v", v3, 3)

    def set_positions(self, x):
        x3 = np.zeros((self.natoms, 3))
        x3[:, : self.dim] = x
        self._scatter("x", x3, 3)

    def positions_now(self):
        return self._gather("x", 3)[:, : self.dim]

    def velocities_now(self):
        return self._gather("v", 3)[:, : self.dim]

    # -- evaluation ----------------------------------------------------------
    def evaluate(self):
        """Forces and energies at the current state (``run 0``)."""
        self.lmp.command("run 0 post no")

    def energy(self) -> float:
        """Pair energy F_h (energy units) of the last evaluation."""
        return float(self.lmp.get_thermo("pe"))

    def pressure(self) -> float:
        return float(self.lmp.get_thermo("press"))

    def forces(self):
        """Total force, shape (N, d)."""
        return self._gather("f", 3)[:, : self.dim]

    def peratom_energy(self):
        return self._gather("c_sphk_pea", 1)

    def density(self):
        """SPH density rho_i of each particle, shape (N,)."""
        return self._gather("d_sphk_rho", 1)

    def split_forces(self):
        """(F^C, friction force -R v, mu = dF_h/dm); needs ``split=True``."""
        if not self.pair.split:
            raise RuntimeError("split_forces() needs PairSettings(split=True)")
        fc = self._gather("d2_sphk_fc", 3)[:, : self.dim]
        ff = self._gather("d2_sphk_ff", 3)[:, : self.dim]
        mu = self._gather("d_sphk_mu", 1)
        return fc, ff, mu

    def close(self):
        if getattr(self, "lmp", None) is not None:
            self.lmp.close()
            self.lmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
