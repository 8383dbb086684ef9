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
``dynamics.thermo_every`` steps (a progress bar on stderr counts them on a terminal;
in a log, a status line every ``PYWORKFLOW_STATUS_EVERY`` seconds).

Blow-ups are detected after every chunk and raise :class:`DynamicsBlewUp` (exit 3 on
the command line) with a message naming ``dynamics.dt``: LAMMPS losing atoms (or
another error of a run that went unstable), non-finite energies or momenta, and
H = F_h + kinetic energy rising above its lowest value so far by more than
``dynamics.blowup_tol`` times its initial value (friction only lowers H; with noise
the allowance adds 2 N d kT, with shear the work the forcing can have done,
twice the integral of |sum F.v| over the thermo samples).  SIGINT and SIGTERM stop
the run at the end of the current chunk; the trajectory and the summary of the steps
done are written (``status`` = "interrupted") and
:class:`pyworkflow.errors.Interrupted` is raised (exit 2; dynamics runs are not
resumed).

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
  ``kT``, ``dt``, ``steps`` (steps done), ``initial``, ``shear``, ``trajectory`` (file
  name), ``commands`` (every LAMMPS command of the run, in order), ``units`` ("lj"),
  ``status`` ("finished", "interrupted" or "blew up"; then ``message`` says why and
  there is no ``final`` group), and the provenance attributes of
  :mod:`pyworkflow.provenance` (versions, git revision, command line, scene hash, seeds);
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

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import endpoints, progress, provenance
from .engine import pair_settings, shear_fix_command
from .errors import BlewUp, Interrupted, UserError
from .interrupt import SignalGuard
from .lmpsession import ParticleSystem
from .remap import Geometry

TRAJECTORY = "trajectory.lammpstrj"
SUMMARY = "summary.h5"

# LAMMPS errors of a run that went unstable (the time step is too large)
_UNSTABLE = ("Lost atoms", "Out of range atoms", "Non-numeric", "neighbor bins")


class DynamicsBlewUp(BlewUp):
    """The dynamics went unstable; the message names dynamics.dt."""


def geometry(scene) -> Geometry:
    """Voronoi geometry of the scene's fixed lattice (the endpoint particles)."""
    return Geometry.from_scene(scene)


def droplet_centre(scene) -> np.ndarray:
    """Centre of the initial droplet: the box centre, or (X/2, Y/2, ...) with shear
    (the same place as the path's droplet endpoint, :func:`endpoints.droplet_centre`)."""
    return endpoints.droplet_centre(scene)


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
    failed: bool = False  # a blow-up was detected (LAMMPS's state is not usable)
    _H: dict | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        sc = self.scene
        self.noise = sc.fluid.kT > 0
        self.dim = sc.dimension
        g = geometry(sc)
        self.positions0 = g.positions.copy()
        self.masses = initial_masses(sc, g)
        pair = pair_settings(sc, friction=True, noise=self.noise, split=False,
                             stabilize=False)  # masses of moving particles are fixed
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
            self.command(shear_fix_command(sc.shear, "shear"))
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

    def run(self, steps: int, chunk: int | None = None, progress=None, stop=None):
        """Advance ``steps`` steps in chunks (default ``dynamics.thermo_every``),
        recording a thermo row after each; ``progress(n, row)`` after each chunk;
        ``stop()`` true ends the run after a chunk.  Raises :class:`DynamicsBlewUp`."""
        chunk = int(chunk or self.scene.dynamics.thermo_every)
        done = 0
        while done < steps:
            n = min(chunk, steps - done)
            try:
                self.command(f"run {n} pre no post no")
            except Exception as e:  # LAMMPS raises plain Exceptions
                msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                if not any(k in msg for k in _UNSTABLE):
                    raise
                self.failed = True
                raise DynamicsBlewUp(
                    f"dynamics blew up between steps {self.step} and {self.step + n} (LAMMPS: "
                    f"{msg.removeprefix('ERROR: ')}): the time step is too large for this "
                    f"scene; lower dynamics.dt = {self.scene.dynamics.dt}") from None
            self.step += n
            done += n
            row = self.sample()
            self.check(row, n)
            if progress is not None:
                progress(n, row)
            if stop is not None and stop():
                break

    def check(self, row, n):
        """Blow-up tests of a thermo row (see the module docstring)."""
        sc = self.scene
        dy = sc.dynamics
        vals = [row["pe"], row["ke"], row["etotal"], *row["momentum"]]
        if not all(math.isfinite(v) for v in vals):
            self.failed = True
            raise DynamicsBlewUp(f"dynamics blew up by step {self.step} (non-finite energy or "
                                 f"momentum): lower dynamics.dt = {dy.dt}")
        H = row["etotal"]
        if self._H is None:
            H0 = self.records[0]["etotal"]
            self._H = dict(H0=H0, low=H0, work=0.0, power=self.records[0].get("shear_power", 0.0))
        h = self._H
        if sc.shear is not None:
            p = row.get("shear_power", 0.0)
            # twice the trapezoid rule of |sum F.v| over the chunk
            h["work"] += (abs(p) + abs(h["power"])) * n * dy.dt if math.isfinite(p) else math.inf
            h["power"] = p
            work = h["work"]
        else:
            work = 0.0
        allow = dy.blowup_tol * abs(h["H0"]) + work
        if self.noise:
            allow += 2.0 * len(self.masses) * self.dim * sc.fluid.kT
        if H - h["low"] > allow:
            self.failed = True
            raise DynamicsBlewUp(
                f"dynamics heats up: H = F_h + kinetic energy rose from {h['low']:.6g} to {H:.6g} "
                f"by step {self.step}, more than dynamics.blowup_tol = {dy.blowup_tol} of its "
                f"initial value {h['H0']:.6g}{' plus the allowances for noise and forcing' if self.noise or sc.shear is not None else ''}, "
                f"although friction only lowers it: the time step is too large for this scene; "
                f"lower dynamics.dt = {dy.dt}")
        h["low"] = min(h["low"], H)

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


def write_summary(path, run: DynamicsRun, wall_time: float = 0.0, status: str = "finished",
                  message: str = ""):
    """The HDF5 summary of a run (see the module docstring), written atomically.
    After a blow-up (``run.failed``) there is no ``final`` group."""
    import h5py

    sc = run.scene
    final = None if run.failed else run.state()
    if run.rank != 0:
        return
    th = run.thermo()
    tmp = f"{path}.tmp"
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs.update(scene=sc.source, name=sc.name, seed=int(sc.dynamics.seed),
                           noise=bool(run.noise), kT=float(sc.fluid.kT), dt=float(sc.dynamics.dt),
                           steps=int(run.step), initial=sc.dynamics.initial,
                           shear=sc.shear is not None, units="lj", wall_time=float(wall_time),
                           trajectory=str(Path(run.trajectory).name) if run.trajectory else "",
                           status=status, message=message)
            provenance.stamp(f.attrs, sc.source, {"dynamics.seed": int(sc.dynamics.seed)})
            f.attrs.create("commands", data=run.commands, dtype=h5py.string_dtype())
            g = f.create_group("thermo")
            for k, a in th.items():
                g.create_dataset(k, data=a)
            if final is not None:
                m, x, v = final
                g = f.create_group("final")
                g.create_dataset("masses", data=m)
                g.create_dataset("positions", data=x)
                g.create_dataset("velocities", data=v)
            g = f.create_group("initial")
            g.create_dataset("masses", data=run.masses)
            g.create_dataset("positions", data=run.positions0)
        Path(tmp).replace(path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_summary(path) -> dict:
    """Contents of a summary file: attrs, thermo/*, final/*, initial/* as a dict
    (``final`` is empty after a blow-up)."""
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
            out[grp] = {k: f[grp][k][()] for k in f[grp]} if grp in f else {}
    return out


def run_dynamics(scene, outdir, steps: int | None = None, quiet: bool = False,
                 comm=None) -> DynamicsResult:
    """Run the dynamics of ``scene`` and write ``outdir/trajectory.lammpstrj`` and
    ``outdir/summary.h5``.  ``steps`` overrides ``dynamics.steps``.

    Raises UserError (an output folder that is a file or cannot be made, steps < 1),
    :class:`DynamicsBlewUp` (after writing the summary of the steps before) or
    :class:`pyworkflow.errors.Interrupted` (SIGINT/SIGTERM, after writing the summary
    of the steps done)."""
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise UserError(f"dynamics output folder {outdir} exists and is not a folder")
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot make the dynamics output folder {outdir}: {e.strerror or e}") from None
    if steps is not None and (isinstance(steps, bool) or int(steps) != steps):
        raise UserError(f"steps must be an integer, got {steps!r}")
    steps = int(scene.dynamics.steps if steps is None else steps)
    if steps < 1:
        raise UserError(f"steps (--steps) must be >= 1, got {steps}")
    traj, summ = outdir / TRAJECTORY, outdir / SUMMARY
    t0 = time.time()
    with SignalGuard(defer=True) as guard, DynamicsRun(scene, trajectory=traj, comm=comm) as run:
        bar = progress.bar(steps, scene.name, quiet or run.rank != 0, unit="step")

        def prog(n, row):
            if bar is not None:
                bar.update(n)
                bar.set_postfix(pe=f"{row['pe']:.6g}", ke=f"{row['ke']:.3g}", refresh=False)

        status, err = "finished", None
        try:
            run.run(steps, progress=prog, stop=lambda: guard.received is not None)
        except DynamicsBlewUp as e:
            status, err = "blew up", e
        finally:
            if bar is not None:
                bar.close()
        if err is None and run.step < steps:
            status = "interrupted"
        wall = time.time() - t0
        write_summary(summ, run, wall, status, str(err) if err else "")
        th = run.thermo()
        rank = run.rank
    if err is not None:
        raise DynamicsBlewUp(f"{err}; the summary of the {run.step} steps before is in {summ}") from None
    if status == "interrupted":
        raise Interrupted(guard.received, f"interrupted by {Interrupted(guard.received).signame} "
                                          f"at step {run.step} of {steps}: trajectory and summary "
                                          f"of the steps done written to {outdir} (a dynamics "
                                          f"run is not resumed; start it again for more steps)")
    return DynamicsResult(outdir, traj, summ, th, wall, rank)
