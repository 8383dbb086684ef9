"""Particle dynamics of a scene through the LAMMPS library interface.

The particles start on the scene's lattice (``[particles]``) at rest, with the masses
of a continuous field remapped to their Voronoi cells (the same construction as the
path endpoints, :func:`pyworkflow.endpoints.initial_masses`): a uniform field at
``fluid.rho_mean`` (``dynamics.initial = "uniform"``) or a tanh droplet of the same
total mass (``"droplet"``).  They then move under

* ``pair_style sph/korteweg`` with friction, plus the pair noise when ``fluid.kT > 0``
  (:func:`pyworkflow.engine.pair_settings` with ``friction=True, noise=kT > 0``: a
  deterministic scene gets no ``temp`` keyword and draws no random numbers);
* ``fix nve`` (velocity Verlet), ``fix enforce2d`` in 2D;
* ``fix shear/forcing`` when the scene has a ``[shear]`` table (and only then);

with the timestep ``dynamics.dt``, for ``dynamics.steps`` steps, in chunks of
``dynamics.thermo_every`` steps (a progress bar on stderr counts them).

With a ``[shear]`` table the droplet is centred at (X/2, Y/2[, Z/2]) with 2Y the y
length of the box: midway between the forced layers at y = 0 and y = Y, where the mean
shear flow vanishes (steady state IV of the seed's Fig. 6); without one it is centred
in the box, like endpoint B of the path.

Output (:func:`run_dynamics`), in a folder:

* ``trajectory.lammpstrj``: LAMMPS text dump every ``dynamics.dump_every`` steps
  (``dump custom ... id type mass x y z vx vy vz``, sorted by ID, 9 significant digits;
  z = vz = 0 in 2D, box -0.5 < z < 0.5).  ``MDAnalysis.Universe(path,
  format="LAMMPSDUMP")`` reads it, masses included (``u.atoms.masses``); MDAnalysis
  shifts coordinates to the box origin, which changes only z (x, y start at 0);
* ``summary.h5``: attributes ``scene`` (the TOML text), ``name``, ``seed``, ``noise``,
  ``kT``, ``dt``, ``steps``, ``initial``, ``shear``, ``trajectory`` (file name),
  ``commands`` (every LAMMPS command of the run, in order), ``units`` ("lj");
  datasets ``thermo/step``, ``thermo/time``, ``thermo/pe`` (pair energy F_h),
  ``thermo/ke``, ``thermo/etotal`` (pe + ke), ``thermo/momentum`` (n x d), and with
  shear ``thermo/shear_energy`` (sum m phi) and ``thermo/shear_power`` (sum F.v), one
  row per thermo interval (step 0 included); ``final/masses`` (N,),
  ``final/positions`` (N x d, LAMMPS coordinates, within a skin of the box),
  ``final/velocities`` (N x d), ``initial/positions``, ``initial/masses``.
  Rows are in atom-ID order (ID = row + 1).

Units: LAMMPS ``lj`` (reduced), those of the scene.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import endpoints
from .engine import pair_settings
from .lmpsession import ParticleSystem
from .remap import Geometry

TRAJECTORY = "trajectory.lammpstrj"
SUMMARY = "summary.h5"


def geometry(scene) -> Geometry:
    """Voronoi geometry of the scene's fixed lattice (the endpoint particles)."""
    return Geometry.from_scene(scene)


def droplet_centre(scene) -> np.ndarray:
    """Centre of the initial droplet: the box centre, or (X/2, Y/2, ...) with shear."""
    c = np.asarray(scene.box, dtype=float) / 2
    if scene.shear is not None:
        c[1] = scene.box[1] / 4
    return c


def initial_masses(scene, geom: Geometry | None = None) -> np.ndarray:
    """Cell masses of the initial field of ``dynamics.initial``; total rho_mean * V."""
    g = geometry(scene) if geom is None else geom
    fl = scene.fluid
    if scene.dynamics.initial == "uniform":
        return endpoints.initial_masses(scene, g, "vapor")
    m = g.sample(endpoints.droplet_field(scene, centre=droplet_centre(scene)))
    return m * (fl.rho_mean * g.volume.sum() / m.sum())


@dataclass
class DynamicsRun:
    """A LAMMPS instance set up for the dynamics of a scene.

    ``commands`` lists every LAMMPS command of the run in the order issued (the
    pair style line that :class:`ParticleSystem` issues included), for inspection:
    a scene without ``[shear]`` has no ``shear/forcing`` fix, a deterministic one no
    ``temp`` keyword.  ``records`` holds one thermo row per call of :meth:`sample`.
    """

    scene: object
    trajectory: Path | None = None
    dump_every: int | None = None
    comm: object = None
    system: ParticleSystem = field(init=False, repr=False)
    commands: list = field(default_factory=list)
    records: list = field(default_factory=list)
    step: int = 0

    def __post_init__(self):
        sc = self.scene
        self.noise = sc.fluid.kT > 0
        self.dim = sc.dimension
        g = geometry(sc)
        self.positions0 = g.positions.copy()
        self.masses = initial_masses(sc, g)
        pair = pair_settings(sc, friction=True, noise=self.noise, split=False)
        self.pair_command = pair.command()
        self.system = ParticleSystem(sc.box, self.positions0, self.masses, pair,
                                     timestep=sc.dynamics.dt, skin=sc.particles.skin,
                                     comm=self.comm)
        self.commands += [
            "# ParticleSystem: units lj, periodic box, atoms, fix property/atom rmass, "
            "comm_modify vel yes, neighbor, timestep, then:",
            self.pair_command, "pair_coeff * *",
        ]
        lmp = self.system.lmp
        self.rank = lmp.extract_setting("world_rank")
        if sc.shear is not None:
            sh = sc.shear
            self.command(f"fix shear all shear/forcing c {float(sh.c)!r} nx {int(sh.nx)} "
                         f"eps1 {float(sh.eps1)!r} eps2 {float(sh.eps2)!r}")
        self.command("fix nve all nve")
        if self.dim == 2:
            self.command("fix e2d all enforce2d")
        axes = "xyz"[: self.dim]
        for a in axes:
            self.command(f"variable p{a} equal mass(all)*vcm(all,{a})")
        cols = "step time pe ke etotal " + " ".join(f"v_p{a}" for a in axes)
        if sc.shear is not None:
            cols += " f_shear f_shear[4]"
        self.command(f"thermo_style custom {cols}")
        self.command("thermo_modify norm no")
        self.command(f"thermo {int(sc.dynamics.thermo_every)}")
        if self.trajectory is not None:
            every = int(self.dump_every or sc.dynamics.dump_every)
            self.command(f"dump traj all custom {every} {self.trajectory} "
                         "id type mass x y z vx vy vz")
            self.command("dump_modify traj sort id format float %.9g")
        self.command("run 0 post no")
        self.sample()

    def command(self, line: str):
        """Issue one LAMMPS command and record it."""
        self.commands.append(line)
        self.system.lmp.command(line)

    def sample(self) -> dict:
        """Append the thermo row of the current step (after a run that ended on it)."""
        lmp = self.system.lmp
        row = dict(step=self.step, time=float(lmp.get_thermo("time")),
                   pe=float(lmp.get_thermo("pe")), ke=float(lmp.get_thermo("ke")),
                   etotal=float(lmp.get_thermo("etotal")),
                   momentum=[float(lmp.extract_variable(f"p{a}")) for a in "xyz"[: self.dim]])
        if self.scene.shear is not None:
            row["shear_energy"] = float(lmp.extract_fix("shear", 0, 0))
            row["shear_power"] = float(lmp.extract_fix("shear", 0, 1, 3))
        self.records.append(row)
        return row

    def run(self, steps: int, chunk: int | None = None, progress=None):
        """Advance ``steps`` steps in chunks (default ``dynamics.thermo_every``),
        recording a thermo row after each; ``progress(n, row)`` after each chunk."""
        chunk = int(chunk or self.scene.dynamics.thermo_every)
        done = 0
        while done < steps:
            n = min(chunk, steps - done)
            self.command(f"run {n} pre no post no")
            self.step += n
            done += n
            row = self.sample()
            if progress is not None:
                progress(n, row)

    def state(self):
        """(masses, positions, velocities) now, in atom-ID order."""
        s = self.system
        return s.masses.copy(), s.positions_now(), s.velocities_now()

    def thermo(self) -> dict:
        """The thermo rows as arrays."""
        keys = self.records[0].keys()
        return {k: np.array([r[k] for r in self.records]) for k in keys}

    def close(self):
        self.system.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class DynamicsResult:
    outdir: Path
    trajectory: Path
    summary: Path
    thermo: dict
    wall_time: float
    rank: int = 0  # MPI rank of this process (only rank 0 writes the summary)


def write_summary(path, run: DynamicsRun, wall_time: float = 0.0):
    """The HDF5 summary of a finished run (see the module docstring)."""
    import h5py

    sc = run.scene
    m, x, v = run.state()
    if run.rank != 0:
        return
    th = run.thermo()
    with h5py.File(path, "w") as f:
        f.attrs.update(scene=sc.source, name=sc.name, seed=int(sc.dynamics.seed),
                       noise=bool(run.noise), kT=float(sc.fluid.kT), dt=float(sc.dynamics.dt),
                       steps=int(run.step), initial=sc.dynamics.initial,
                       shear=sc.shear is not None, units="lj", wall_time=float(wall_time),
                       trajectory=str(Path(run.trajectory).name) if run.trajectory else "")
        f.attrs.create("commands", data=run.commands, dtype=h5py.string_dtype())
        g = f.create_group("thermo")
        for k, a in th.items():
            g.create_dataset(k, data=a)
        g = f.create_group("final")
        g.create_dataset("masses", data=m)
        g.create_dataset("positions", data=x)
        g.create_dataset("velocities", data=v)
        g = f.create_group("initial")
        g.create_dataset("masses", data=run.masses)
        g.create_dataset("positions", data=run.positions0)


def read_summary(path) -> dict:
    """Contents of a summary file: attrs, thermo/*, final/*, initial/* as a dict."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        for k, v in f.attrs.items():
            if isinstance(v, bytes):
                v = v.decode()
            elif isinstance(v, np.ndarray) and v.dtype == object:
                v = [e.decode() if isinstance(e, bytes) else e for e in v]
            out.setdefault("attrs", {})[k] = v
        for grp in ("thermo", "final", "initial"):
            out[grp] = {k: f[grp][k][()] for k in f[grp]}
    return out


def run_dynamics(scene, outdir, steps: int | None = None, quiet: bool = False,
                 comm=None) -> DynamicsResult:
    """Run the dynamics of ``scene`` and write ``outdir/trajectory.lammpstrj`` and
    ``outdir/summary.h5``.  ``steps`` overrides ``dynamics.steps``."""
    from tqdm import tqdm

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    steps = int(scene.dynamics.steps if steps is None else steps)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    traj, summ = outdir / TRAJECTORY, outdir / SUMMARY
    t0 = time.time()
    with DynamicsRun(scene, trajectory=traj, comm=comm) as run:
        bar = tqdm(total=steps, unit="step", file=sys.stderr, desc=scene.name,
                   disable=quiet or run.rank != 0, dynamic_ncols=True)

        def progress(n, row):
            bar.update(n)
            bar.set_postfix(pe=f"{row['pe']:.6g}", ke=f"{row['ke']:.3g}", refresh=False)

        try:
            run.run(steps, progress=progress)
        finally:
            bar.close()
        wall = time.time() - t0
        write_summary(summ, run, wall)
        th = run.thermo()
        rank = run.rank
    return DynamicsResult(outdir, traj, summ, th, wall, rank)
