"""The array engine: all images of the fixed-position path in one batched JAX call.

:class:`ArrayEngine` has the engine role of :mod:`pyworkflow.lammps.engine`
(``evaluate_images(M, P, want_mu=False) -> ImageForces``, ``evaluate``, ``map_images``,
``local``, ``ctx``, ``n``, ``dim``, ``forcing``, ``calls``, ``lammps_time`` (here: the
seconds spent in the array evaluations), ``stabilize``/``set_stabilize``, ``close``)
and gives the numbers of the ``sph/korteweg`` pair style to round-off (tested against
the LAMMPS engines to 1e-12 relative, tests/test_array_engine.py).

Set-up: one LAMMPS session of the same particle system (:class:`FixedEngine`, one
evaluation) gives the pair list and the displacements (:func:`pyworkflow.arrays.pairs.
from_lammps`, so both engines see the same pairs), the penalty eps and, with a
``[shear]`` table, the forcing per unit mass phi_i and the acceleration a_i of ``fix
shear/forcing`` (linear in the masses at fixed positions: F^ext_i = m_i a_i,
U^ext = sum m_i phi_i, as :class:`MultiImageEngine` applies it); the session is then
closed.  Each call then evaluates the images with :func:`pyworkflow.arrays.model.
make_batch` (the pair sums over the slot table of the full pair list, no scatter) on the
chosen device: on the CPU one image per compiled call (one compilation per engine for
any number of images, and an image's bits do not depend on the others in its call: the
same on any number of ranks), on a GPU all images in one call.

``path.device`` (:func:`resolve_device`): "cpu", "gpu", or "auto" (a GPU when JAX sees
one, else the CPU); "gpu" or "auto" without a visible GPU run on the CPU with a one-line
notice.  The sums over slots run in a fixed order on either (same bits run to run).

:func:`make_engine` is the one factory of every engine kind (``path.engine``): the
LAMMPS ones from :func:`pyworkflow.lammps.engine.make_engine`, "array" here (under
mpirun each rank evaluates its block of images with its own array engine).
"""

from __future__ import annotations

import time

import numpy as np

from pyworkflow.config.choices import Device, EngineKind
from pyworkflow.lammps.engine import (DistributedEngine, FixedEngine, ImageForces,
                                      make_engine as lammps_engine, pair_settings)


def resolve_device(choice: str = "auto"):
    """(jax device, note) for ``path.device`` = ``choice``; note is "" or the one-line
    notice of a fallback to the CPU."""
    import jax

    choice = Device(choice)
    cpu = jax.devices("cpu")[0]
    if choice == Device.CPU:
        return cpu, ""
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:
        gpus = []
    if gpus:
        return gpus[0], ""
    return cpu, (f"path.device = \"{choice.value}\": JAX sees no GPU (jax {jax.__version__}, "
                 f"backends: {jax.default_backend()}); the array engine runs on the CPU")


def describe_device(choice: str = "auto") -> str:
    """One line for ``check``: the device the array engine would use."""
    dev, note = resolve_device(choice)
    return f"array engine on {dev.platform} ({dev.device_kind})" + (f"; {note}" if note else "")


CHUNK_ATOMS = 4000  # the CPU's images per loop step: CHUNK_SMALL up to this many atoms,
CHUNK_SMALL, CHUNK_LARGE = 1, 4  # CHUNK_LARGE above (measured, see ArrayEngine)


class ArrayEngine:
    """All images at once at fixed ``positions`` (N, d) in the periodic ``box``.

    ``pair``: the scene's :class:`pyworkflow.lammps.session.PairSettings` (``split``
    yes; no noise); ``masses``: the set-up masses of the LAMMPS session (default 1);
    ``forcing``: a :class:`pyworkflow.config.scene.Shear` or None; ``device``: a
    ``path.device`` value; ``notice``: called with the fallback notice (default: said
    on stderr); ``images``: the most images a call is expected to hold (the CPU loop's
    first capacity, so that one compilation serves the run).  Results: as :meth:`FixedEngine.evaluate_images` (numpy arrays)."""

    def __init__(self, box, positions, pair, masses=None, forcing=None, device="auto",
                 comm=None, notice=None, images=1):
        import jax

        from pyworkflow.arrays.model import (Physics, make_batch, make_chunked, pair_values,
                                            slot_values)
        from pyworkflow.arrays.pairs import from_lammps
        from pyworkflow.runtime.parallel import SERIAL

        if pair.kT > 0:
            raise ValueError(f"the array engine has no noise (pair kT = {pair.kT!r})")
        n, d = np.shape(positions)
        self.n, self.dim, self.forcing = n, d, forcing
        self.physics = Physics.from_pair(pair, d)
        ref = FixedEngine(box, positions, pair, masses=masses, comm=comm, forcing=forcing)
        try:
            self.pairs = from_lammps(ref.sys.lmp, n, d, self.physics.cutoff)
            self._eps = ref.stabilize
            self.commands = list(ref.commands)
            if forcing is not None:
                ext = np.array(ref._views()[-1])
                m0 = np.asarray(ref.sys.lmp.numpy.extract_atom("rmass")[:n], dtype=float)
                self._phi = ext[:, 0].copy()
                self._acc = ext[:, 1: 1 + d] / m0[:, None]
        finally:
            ref.close()
        self.device, note = resolve_device(device)
        if note:
            if notice is None:
                from pyworkflow.runtime.progress import say as notice
            notice(note)
        pg = self.pairs
        o = np.argsort(pg.i, kind="stable")  # segment sums over i with sorted indices
        put = lambda a: jax.device_put(a, self.device)  # noqa: E731
        geom = (put(pg.i[o]), put(pg.j[o]), put(pg.dx[o]))
        # the half list (image_function's, the minimum action method's) and, for the
        # batch, its slot table (the full list, images the minor axis: no scatter)
        # one compiled call (op by op it compiled each of its ~30 operations: 1.5 s)
        values = jax.jit(pair_values, static_argnums=(0, 1))(self.physics, n, *geom)
        self._geom = geom + tuple(values)  # W, g1, g2, n_i
        slots = slot_values(*(np.asarray(a) for a in self._geom[:6]), n)
        self._slots = tuple(put(a) for a in slots) + (self._geom[6],)
        self._batch = make_batch(self.physics, n)
        # CPU: the images `chunk` at a time in one compiled loop (make_chunked: one
        # compilation for any number of images, an image's bits independent of its
        # call); 1 image per step up to 4,000 atoms, 4 above (measured fastest, K = 16:
        # 2,500 atoms 0.8x against 1.1x the pair style's time, 10,000 1.6x against 0.9x);
        # GPU: all images in one call of the batch
        if self.device.platform == "cpu":
            self._chunk = CHUNK_SMALL if n <= CHUNK_ATOMS else CHUNK_LARGE
            self._run = make_chunked(self.physics, n, self._chunk)
        else:
            self._chunk = None
        self._capacity = int(images)  # the CPU loop's image capacity (grows if a call needs)
        self.calls = 0
        self.lammps_time = 0.0  # wall seconds in the array evaluations (the engine role's name)
        self.ctx = SERIAL
        self.local = self

    def map_images(self, func, *arrays):
        """``func(*arrays)``: one process evaluates every image."""
        return func(*arrays)

    def evaluate_images(self, M, P, want_mu=False) -> ImageForces:
        """Forces of K images; M (K, N) masses, P (K, N, d) momenta.  ``mu`` only if
        ``want_mu`` (it is computed anyway)."""
        import jax

        M = np.ascontiguousarray(M, dtype=float)
        P = np.ascontiguousarray(P, dtype=float)
        K = len(M)
        t = time.perf_counter()
        args = (*self._slots, float(self._eps))
        if self._chunk is None:  # GPU: all images at once
            out = self._batch(jax.device_put(M, self.device), jax.device_put(P, self.device), *args)
        else:  # CPU: chunks of images in one compiled loop, inputs padded to its capacity
            c = self._chunk
            count = -(-K // c)
            if count * c > self._capacity:  # a larger capacity (compiles once more)
                self._capacity = max(count * c, 2 * self._capacity)
            self._capacity = -(-self._capacity // c) * c
            Mp = np.ones((self._capacity,) + M.shape[1:])
            Pp = np.zeros((self._capacity,) + P.shape[1:])
            Mp[:K], Pp[:K] = M, P
            out = self._run(Mp, Pp, count, *args)
        F, fc, ff, mu, rng = (np.array(np.asarray(a)[:K]) for a in out)
        self.lammps_time += time.perf_counter() - t
        self.calls += K
        self._check_densities(rng)
        res = ImageForces(fc, ff, F, mu if want_mu else None)
        if self.forcing is not None:
            res.fext = M[:, :, None] * self._acc[None]
            res.fc += res.fext
            res.external = M @ self._phi
            res.phi = self._phi
            if want_mu:
                res.mu += self._phi[None]
        return res

    def _check_densities(self, rng):
        """The pair style's checks of the densities (rng: (K, 2) min, max per image)."""
        if not np.all(rng[:, 0] > 0):
            k = int(np.argmin(rng[:, 0]))
            raise RuntimeError(f"Pair sph/korteweg (array engine): density {rng[k, 0]!r} of "
                               f"image {k} is not positive")
        fe = self.physics.fe
        if fe[0] == "vdw" and not np.all(fe[3] * rng[:, 1] < 1.0):
            k = int(np.argmax(rng[:, 1]))
            raise RuntimeError(f"Pair sph/korteweg (array engine): density {rng[k, 1]!r} of "
                               f"image {k} reaches the van der Waals limit 1/b = {1 / fe[3]!r}")

    def evaluate(self, m, P):
        """Forces of one image; m (N,), P (N, d): copies (fc, ff, U, mu), as FixedEngine's."""
        fr = self.evaluate_images(np.asarray(m)[None], np.asarray(P)[None], want_mu=True)
        return fr.fc[0], fr.ff[0], float(fr.potential[0]), fr.mu[0]

    @property
    def stabilize(self) -> float:
        """eps of the grid-scale mass penalty now (as the pair style's ``stabilize``)."""
        return self._eps

    def set_stabilize(self, eps: float):
        if not eps >= 0:
            raise ValueError(f"stabilize eps = {eps!r} must be >= 0")
        self._eps = float(eps)

    def close(self):
        self._geom = self._slots = None


class DistributedArrayEngine(DistributedEngine):
    """Images over the ranks of ``ctx`` as :class:`DistributedEngine`, each rank's block
    evaluated by its own :class:`ArrayEngine` (``local``)."""

    def __init__(self, ctx, local: ArrayEngine):
        self.ctx, self.local = ctx, local
        self.n, self.dim, self.forcing = local.n, local.dim, local.forcing
        self.commands = local.commands


def make_engine(scene, positions, ctx=None):
    """The engine of a scene's path for ``path.engine``: "array" an :class:`ArrayEngine`
    on ``path.device`` (one per rank under mpirun); the LAMMPS kinds from
    :func:`pyworkflow.lammps.engine.make_engine`."""
    from pyworkflow.runtime.parallel import world

    ctx = world() if ctx is None else ctx
    if scene.path.engine != EngineKind.ARRAY:
        return lammps_engine(scene, positions, ctx)
    comm = None
    if ctx.parallel:
        from mpi4py import MPI

        comm = MPI.COMM_SELF
    m0 = np.full(len(positions), scene.fluid.rho_mean * scene.volume / len(positions))
    eng = ArrayEngine(scene.box, positions, pair_settings(scene), masses=m0,
                      forcing=scene.shear, device=scene.path.device, comm=comm,
                      images=scene.path.images)
    return DistributedArrayEngine(ctx, eng) if ctx.parallel else eng
