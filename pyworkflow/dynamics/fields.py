"""SPH fields of a dynamics trajectory, and their remap to the fixed lattice of a scene.

From the frames of a trajectory (an ``MDAnalysis.Universe`` of the LAMMPS dump that
:mod:`pyworkflow.dynamics.run` writes) and the per-particle masses m_k (constant in time:
``final/masses`` of the run's HDF5 summary, or the dump's ``mass`` column), the
interpolated fields on the points x of a regular grid are

    rho(x) = sum_k m_k W(x - r_k),    m(x) = sum_k m_k v_k W(x - r_k),

with W the pair style's kernel (:class:`pyworkflow.physics.kernel.Kernel`), averaged over a
window of frames.  :func:`endpoint_state` turns them into an image of the path method on
the scene's fixed lattice: masses_j = int_{V_j} rho, P_j = int_{V_j} m over the Voronoi
cells V_j (:class:`pyworkflow.fixedpos.remap.Geometry`, quadrature grid of ``particles.quadrature``
points per spacing).  This is how a steady state of the dynamics becomes a path endpoint.

Accuracy.  On the undisturbed lattice with equal masses rho_mean |V_j| the plain field
is rho_mean (1 + 1.5e-5) (spacing 0.5, sigma 0.6, cutoff 3 sigma: the lattice sum of the
Gaussian truncated at 3 sigma, normalized on the continuous ball, exceeds 1 by that much;
the same number as ``Geometry.kernel_mass_error``).  Off the lattice the SPH
interpolation of a disordered particle set is much rougher (particles displaced by
+-0.05 spacing at random: +-7 % in rho): fluctuations of moving particles show up in
single frames and average out over a window.

Mass conservation.  The quadrature sum h^d sum_q W(x_q - r_k) of one kernel is 1 only up
to the truncation and quadrature error, and it depends on where r_k lies on the grid.
With ``normalize=True`` (what :func:`endpoint_state` uses) each particle's kernel is
divided by its own quadrature sum in every frame, so sum_j masses_j = sum_k m_k and
sum_j P_j = sum_k m_k v_k to round-off (1e-15 relative); this changes the fields by at
most that quadrature error (about 1e-5 relative for the scenes in inputs/scenes).

Units: LAMMPS ``lj``: rho is mass/length^d, m momentum/length^d; masses_j mass, P_j
momentum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pyworkflow.physics.kernel import Kernel


@dataclass
class Fields:
    """Fields on ``points`` (Nq x d), averaged over ``frames`` (indices into the
    trajectory) at times ``steps`` (LAMMPS timesteps): ``rho`` (Nq,), ``momentum``
    (Nq, d)."""

    points: np.ndarray
    rho: np.ndarray
    momentum: np.ndarray
    frames: np.ndarray
    steps: np.ndarray
    normalized: bool

    @property
    def velocity(self) -> np.ndarray:
        """v = m / rho on the points (length/time)."""
        return self.momentum / self.rho[:, None]


def grid(box, h) -> tuple[np.ndarray, tuple]:
    """Cell centres of a regular grid of step about ``h`` filling ``box``:
    (points (Nq, d) in 'ij' order, shape)."""
    box = np.asarray(box, dtype=float)
    counts = [max(1, int(round(L / h))) for L in box]
    axes = [(np.arange(c) + 0.5) * (L / c) for c, L in zip(counts, box)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1), tuple(counts)


def frame_fields(positions, velocities, masses, points, box, kern: Kernel, dv=None):
    """rho and m of one frame on ``points``: positions, velocities (N, d), masses (N,).

    With ``dv`` (the volume per point of a uniform grid covering the box) each
    particle's kernel is normalized to quadrature sum 1: dv * sum_q W(x_q - r_k) = 1.
    Returns (rho (Nq,), momentum (Nq, d)).
    """
    x = np.asarray(positions, dtype=float)
    v = np.asarray(velocities, dtype=float)
    m = np.asarray(masses, dtype=float)
    W, _ = kern.matrices(np.asarray(points, dtype=float), x, box)
    if dv is not None:
        s = dv * np.asarray(W.sum(axis=0)).ravel()
        m = m / s
    return W @ m, W @ (m[:, None] * v)


def _frame_indices(n_frames, start, stop, step):
    return np.arange(n_frames)[slice(start, stop, step)]


def average_fields(universe, masses=None, points=None, box=None, kern: Kernel | None = None,
                   scene=None, start=None, stop=None, step=None, dv=None) -> Fields:
    """Fields averaged over the frames ``[start:stop:step]`` of ``universe``.

    ``masses``: (N,) in atom-ID order (default: the dump's mass column,
    ``universe.atoms.masses``).  ``points``: (Nq, d) (default: a regular grid of step
    ``spacing / quadrature`` of ``scene``).  ``box`` and ``kern`` default to those of
    ``scene``.  ``dv``: see :func:`frame_fields`.  Positions and velocities are taken in
    the first d components (d = len(box)).
    """
    if box is None:
        box = scene.box
    box = np.asarray(box, dtype=float)
    d = len(box)
    if kern is None:
        kern = Kernel.from_scene(scene)
    if points is None:
        pa = scene.particles
        points, _ = grid(box, pa.spacing / pa.quadrature)
    if masses is None:
        masses = universe.atoms.masses
    masses = np.asarray(masses, dtype=float)
    if len(masses) != len(universe.atoms):
        raise ValueError(f"{len(masses)} masses for {len(universe.atoms)} atoms")
    idx = _frame_indices(len(universe.trajectory), start, stop, step)
    if len(idx) == 0:
        raise ValueError("empty frame window")
    rho = np.zeros(len(points))
    mom = np.zeros((len(points), d))
    steps = []
    for i in idx:
        ts = universe.trajectory[int(i)]
        if not ts.has_velocities:
            raise ValueError("the trajectory has no velocities (dump vx vy vz)")
        r, p = frame_fields(ts.positions[:, :d], ts.velocities[:, :d], masses, points, box,
                            kern, dv)
        rho += r
        mom += p
        steps.append(int(ts.data.get("step", i)))
    return Fields(np.asarray(points), rho / len(idx), mom / len(idx), idx, np.array(steps),
                  dv is not None)


def endpoint_state(universe, masses, scene, geometry=None, start=None, stop=None, step=None):
    """An image of the path method from the averaged fields of a trajectory.

    The fields are averaged over frames ``[start:stop:step]`` on the quadrature points
    of ``geometry`` (default: the Voronoi geometry of the scene's lattice), with each
    particle's kernel normalized to quadrature sum 1, and integrated over the Voronoi
    cells of the fixed lattice: masses_j = int_{V_j} rho, P_j = int_{V_j} m.

    Returns (masses (N_lattice,), momenta (N_lattice, d), fields :class:`Fields`).
    Total mass and momentum equal those of the particles (averaged over the window)
    to round-off.
    """
    if geometry is None:
        from pyworkflow.dynamics.run import geometry as _geometry

        geometry = _geometry(scene)
    f = average_fields(universe, masses, points=geometry.points, box=geometry.box,
                       kern=geometry.kernel, start=start, stop=stop, step=step,
                       dv=geometry.dv)
    return geometry.cell_integral(f.rho), geometry.cell_integral(f.momentum), f


def load_run(outdir_or_summary):
    """(universe, masses, scene) of a run of :mod:`pyworkflow.dynamics.run`: the folder (or
    its ``summary.h5``); masses are the exact ones of the summary."""
    import warnings
    from pathlib import Path

    import h5py
    import MDAnalysis as mda

    from pyworkflow.config import scene as S
    from pyworkflow.dynamics.run import SUMMARY

    p = Path(outdir_or_summary)
    summ = p / SUMMARY if p.is_dir() else p
    with h5py.File(summ, "r") as f:
        masses = f["final/masses"][()]
        text = f.attrs["scene"]
        traj = f.attrs["trajectory"]
    text = text.decode() if isinstance(text, bytes) else text
    traj = traj.decode() if isinstance(traj, bytes) else traj
    sc = S.parse(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # masses are taken from the summary
        # dt = the LAMMPS timestep, so that ts.time = step * dt is the lj time
        u = mda.Universe(str(summ.parent / traj), format="LAMMPSDUMP", dt=sc.dynamics.dt)
    return u, masses, sc
