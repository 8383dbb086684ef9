"""LAMMPS at fixed particle positions: forces of one image after another.

:class:`FixedEngine` holds one LAMMPS instance (``sph/korteweg`` with ``split yes``)
whose particles never move.  For an image (masses m, momenta P) it writes m and
v = P/m straight into LAMMPS's per-atom arrays, runs one force evaluation
(``run 1 pre no post no``: no neighbor rebuild, ghost positions and velocities
forwarded, ghost masses forwarded by the pair style) and reads back

* ``fc``: conservative force F^C = -dF_h/dr, (N, d), energy/length, plus the
  external force F^ext of ``fix shear/forcing`` when the engine carries the forcing;
* ``ff``: friction force -R v (no noise), (N, d), energy/length;
* ``free_energy``: F_h (energy), and optionally ``mu`` = dF_h/dm (energy/mass), plus
  phi(r_k) with the forcing;
* ``external``: the forcing energy sum_k m_k phi(r_k) (energy; zero without it) and
  ``fext`` its force (N, d).

The forcing (a scene's ``[shear]`` table, seed eq. 17) is carried when, and only when,
``forcing`` is given: the LAMMPS instance then has ``fix sphk_shear all shear/forcing``
and the engine reads the fix's per-atom array (phi, F) after each evaluation.  This is
the seed's recipe "add the extra potential to the Hamiltonian": H = F_h + sum m phi +
sum |P|^2/2m, F^C -> F^C + F^ext in both flows (DESIGN.md §4).  ``commands`` lists the
LAMMPS commands the engine issued after the particle system was built.

The engine role (what :class:`pyworkflow.fixedpos.flow.Flow` and the driver use), shared by the
implementations:

* ``evaluate_images(M, P, want_mu=False) -> ImageForces`` for K images;
* ``map_images(func, *arrays)``: ``func`` applied to this process's block of the images
  (leading axis K) and its results gathered for all K images (arrays, tuples, ImageForces);
* ``local``: the engine that evaluates this process's images (a :class:`FixedEngine`);
* ``ctx``: the run context (:mod:`pyworkflow.runtime.parallel`), ``n``, ``dim``, ``forcing``,
  ``calls``, ``lammps_time``, ``close()``.

:class:`FixedEngine` is the serial one (one process, one LAMMPS instance);
:class:`DistributedEngine` splits the images over the ranks of ``mpirun`` (one LAMMPS
instance per rank on MPI_COMM_SELF; images in contiguous blocks: ``map_images`` and
``evaluate_images`` gather the results on every rank, ``local`` evaluates this rank's
block alone, which is what the string's iteration uses, :meth:`pyworkflow.fixedpos.flow.Flow.
evaluate_block`).  :func:`make_engine` picks one from the run context; callers never
branch on it.

:meth:`FixedEngine.evaluate_images` maps this over a stack of images; an
implementation that splits images over MPI ranks (one LAMMPS instance per group)
only needs to provide the same method.
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass

import numpy as np

from pyworkflow.config.choices import EngineKind
from pyworkflow.lammps.session import PairSettings, ParticleSystem
from pyworkflow.runtime.native import copy3

SHEAR_FIX = "sphk_shear"


@dataclass
class ImageForces:
    """Forces of K images: fc (F^C [+ F^ext]), ff (-R v) (K, N, d); free_energy F_h (K,);
    mu (K, N) or None (with forcing it includes phi); external sum m phi (K,), fext
    (K, N, d) and phi (N,), or None without forcing.  Energies in energy units, forces
    energy/length."""

    fc: np.ndarray
    ff: np.ndarray
    free_energy: np.ndarray
    mu: np.ndarray
    external: np.ndarray | None = None
    fext: np.ndarray | None = None
    phi: np.ndarray | None = None  # forcing potential per unit mass phi(r_k) (N,), in mu

    @property
    def potential(self) -> np.ndarray:
        """F_h + sum m phi (K,): the potential part of H."""
        return self.free_energy if self.external is None else self.free_energy + self.external


@dataclass
class Solid:
    """Frozen wall atoms of an engine (a scene's ``[wall]``, :mod:`pyworkflow.physics.walls`):
    ``positions`` (Ns, d), ``masses`` (Ns,), their LAMMPS ``type`` (one, or (Ns,)), the ``coeffs``
    (``pair_coeff 2 2 solid``, ``pair_coeff 1 2 wall eps_w``) and the LAMMPS ``box`` that
    holds fluid and solid.  They follow the fluid's N atoms (IDs N+1 ...), have zero
    velocities, and are in no array the engine returns: every result is the fluid's
    (N rows), the path's state is the fluid's masses and momenta alone.

    ``partner`` (Ns,) (the mirror model, :func:`pyworkflow.physics.walls.solid_atoms`):
    wall atom s is the mirror image of fluid atom partner[s] across the plane normal to
    ``axis``, or, with ``signs`` (Ns, d), by the reflection diag(signs[s]) (a patterned
    wall's faces; with ``partner2``/``signs2`` the images on a convex edge's bisector are
    the mean of two reflections).  Each evaluation gives it that atom's mass, and the results are those of
    F_h as a function of the fluid's masses and positions with the images slaved to them:
    mu_i += mu_s and F^C_i += R F^C_s (R the reflection) over the images s of i, and the
    wall's wetting potential ``phi`` (:meth:`add_field`).  None: frozen atoms with their
    own ``masses`` (wetting by the pair term eps_w m_i m_s W)."""

    positions: np.ndarray
    masses: np.ndarray
    type: int | np.ndarray
    coeffs: tuple
    box: tuple
    partner: np.ndarray | None = None
    axis: int = 0
    phi: np.ndarray | None = None       # (N,) the mirror wall's wetting potential per unit mass
    grad_phi: np.ndarray | None = None  # (N, d) its gradient at the fluid's atoms
    signs: np.ndarray | None = None     # (Ns, d) each image's reflection (None: ``axis``)
    partner2: np.ndarray | None = None  # (Ns,) a second partner (-1: none): the image's mass
    # is then the mean of both partners' (a convex edge's bisector)
    signs2: np.ndarray | None = None    # (Ns, d) the reflection onto the second partner

    def add_field(self, M, free_energy, mu, fc):
        """The wetting potential of the mirror wall (:func:`pyworkflow.physics.walls.wall_field`):
        F_h += sum_i m_i phi_i, mu_i += phi_i, F^C_i -= m_i grad phi_i, in place for masses
        M (K, N) (``mu`` may be None)."""
        if self.phi is None:
            return
        M = np.asarray(M)
        free_energy += np.sum(M * self.phi[None], axis=1)  # row by row: the same sums for any number of images
        if mu is not None:
            mu += self.phi[None]
        fc -= M[:, :, None] * self.grad_phi[None]

    def slave(self, M):
        """The wall atoms' masses (K, Ns) for fluid masses M (K, N): the partners' (mirror),
        else the fixed ones."""
        M = np.asarray(M)
        if self.partner is None:
            return np.broadcast_to(self.masses, M.shape[:-1] + self.masses.shape)
        out = M[..., self.partner]
        if self.partner2 is not None:
            t = self._ties()
            out[..., t] = 0.5 * (out[..., t] + M[..., self.partner2[t]])
        return out

    def _ties(self) -> np.ndarray:
        """Indices of the images with a second partner."""
        return np.flatnonzero(self.partner2 >= 0)

    @property
    def types(self) -> np.ndarray:
        """(Ns,) the atoms' LAMMPS types."""
        return np.broadcast_to(np.asarray(self.type, dtype=int), (len(self.masses),))

    def fold(self, n, mu, fc, mu_s, fc_s):
        """Add the images' mu_s (K, Ns) and F^C_s (K, Ns, d) to their partners' mu (K, N)
        and fc (K, N, d) in place (the mirror model; nothing for frozen atoms).  ``mu`` may be
        None."""
        if self.partner is None:
            return
        p = self.partner
        d = fc.shape[-1]
        if self.signs is None:
            sign = np.ones(d)
            sign[self.axis] = -1.0
            signs = np.broadcast_to(sign, (len(p), d))
        else:
            signs = self.signs[:, :d]
        w = np.ones(len(p))
        t = p2 = s2 = None
        if self.partner2 is not None:  # the mean of two partners: half to each
            t = self._ties()
            w[t] = 0.5
            p2, s2 = self.partner2[t], 0.5 * self.signs2[t, :d]
        for k in range(fc.shape[0]):
            if mu is not None:
                mu[k] += np.bincount(p, weights=w * mu_s[k], minlength=n)
                if t is not None:
                    mu[k] += np.bincount(p2, weights=0.5 * mu_s[k, t], minlength=n)
            for c in range(d):
                fc[k, :, c] += np.bincount(p, weights=w * signs[:, c] * fc_s[k, :, c], minlength=n)
                if t is not None:
                    fc[k, :, c] += np.bincount(p2, weights=s2[:, c] * fc_s[k, t, c], minlength=n)

    @classmethod
    def of_scene(cls, scene, eps_w=None):
        """The wall of ``scene`` (None without a [wall] table); ``eps_w`` default: the
        continuum map of wall.contact_angle (:func:`pyworkflow.continuum.wall.wetting`)."""
        if getattr(scene, "wall", None) is None:
            return None
        from pyworkflow.continuum.wall import wetting
        from pyworkflow.physics import walls

        eps = wetting(scene)[0] if eps_w is None else float(eps_w)
        xs, types, ms, partner, signs, second = walls.solid_atoms(scene)
        box = walls.lammps_box(scene)
        if walls.is_mirror(scene):  # wetting by the potential, no pair term
            phi, grad = walls.wall_field(scene, eps)
            p2, s2 = (None, None) if second is None else second
            return cls(xs, ms, types, walls.pair_coeffs(0.0, mirror=True), box, partner=partner,
                       axis=walls.axis(scene), phi=phi, grad_phi=grad, signs=signs,
                       partner2=p2, signs2=s2)
        return cls(xs, ms, types, walls.pair_coeffs(eps), box, axis=walls.axis(scene))


def shear_fix_command(shear, fix_id: str = SHEAR_FIX) -> str:
    """The ``fix shear/forcing`` line of a scene's ``[shear]`` table."""
    return (f"fix {fix_id} all shear/forcing c {float(shear.c)!r} nx {int(shear.nx)} "
            f"eps1 {float(shear.eps1)!r} eps2 {float(shear.eps2)!r}")


def stabilize_eps(scene) -> float:
    """eps of the pair style's ``stabilize`` for a scene: ``particles.stabilize``, or for
    "auto" :func:`pyworkflow.physics.stabilize.auto_penalty` (0 for equal masses changes nothing;
    the path method's mass fields need it)."""
    from pyworkflow.config.plan import stabilize_of

    return stabilize_of(scene)[0]


def pair_settings(scene, friction=True, noise=False, split=True, extra="", stabilize=True):
    """PairSettings of a scene (the [fluid] and [particles] tables); ``fe`` and, for
    models other than the double well, ``etarho`` (the densities of eta_v, eta_l: the
    binodal) come from the free-energy registry (:mod:`pyworkflow.physics.models`); ``pb`` is
    the fluid's background pressure (:attr:`pyworkflow.config.scene.Fluid.background_pressure`);
    ``stabilize`` (the path method's fixed-position mass fields) the grid-scale mass
    penalty of :func:`stabilize_eps` (moving-particle dynamics has fixed masses and
    passes False)."""
    fl, pa = scene.fluid, scene.particles
    model = fl.free_energy
    return PairSettings(
        sigma=pa.sigma,
        kappa=fl.kappa,
        fe=model.fe_args(),
        cutoff=pa.rc,
        eta=tuple(fl.eta) if friction else None,
        etarho=model.etarho() if friction else None,
        pb=fl.background_pressure,
        kT=fl.kT if noise else 0.0,
        seed=scene.dynamics.seed,
        split=split,
        kernel=pa.kernel,
        stabilize=stabilize_eps(scene) if stabilize else 0.0,
        extra=extra,
    )


class FixedEngine:
    """One LAMMPS instance with particles at fixed ``positions`` in ``box``.

    ``pair`` is a :class:`PairSettings` with ``split=True``.  ``forcing``: a
    :class:`pyworkflow.config.scene.Shear` (the fix's c, nx, eps1, eps2) or None (no fix).
    Runs on one MPI rank (the communicator ``comm``, default COMM_SELF when mpi4py is
    imported).
    """

    def __init__(self, box, positions, pair: PairSettings, masses=None, comm=None, forcing=None,
                 solid=None):
        if not pair.split:
            raise ValueError("FixedEngine needs PairSettings(split=True)")
        n, d = np.shape(positions)
        m0 = np.ones(n) if masses is None else masses
        types, coeffs = None, ()
        self.solid = solid
        if solid is not None:  # frozen wall atoms after the fluid's (IDs n+1 ... n+Ns)
            box = solid.box
            positions = np.vstack([positions, solid.positions])
            m0 = np.concatenate([np.broadcast_to(m0, (n,)), solid.masses])
            types = np.r_[np.ones(n, int), solid.types]
            coeffs = solid.coeffs
        if comm is None:
            try:
                from mpi4py import MPI

                comm = MPI.COMM_SELF
            except ImportError:  # pragma: no cover
                comm = None
        self.sys = ParticleSystem(box, positions, m0, pair, comm=comm, sort=False, types=types,
                                  coeffs=coeffs)
        self.n, self.dim = n, d
        self.forcing = forcing
        self.commands = []
        cmds = ["thermo_style custom step pe", "thermo_modify norm no", "thermo 1000000000"]
        if forcing is not None:
            cmds.insert(0, shear_fix_command(forcing))
        for c in cmds:
            self.commands.append(c)
            self.sys.lmp.command(c)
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
        from pyworkflow.runtime.parallel import SERIAL

        self.ctx = SERIAL
        self.local = self

    def map_images(self, func, *arrays):
        """``func(*arrays)``: one process evaluates every image."""
        return func(*arrays)

    def _views(self):
        """numpy views of LAMMPS's per-atom arrays (no copies).  The particles never
        move and no neighbor list is rebuilt, so the arrays are never reallocated
        after the first evaluation and the views stay valid."""
        if self._cached is None:
            np_ = self.sys.lmp.numpy
            n = self.n
            views = [np_.extract_atom("rmass")[:n], np_.extract_atom("v")[:n],
                     np_.extract_atom("d2_sphk_fc")[:n], np_.extract_atom("d2_sphk_ff")[:n],
                     np_.extract_atom("d_sphk_mu")[:n], None]
            if self.forcing is not None:
                import lammps

                views[-1] = np_.extract_fix(SHEAR_FIX, lammps.LMP_STYLE_ATOM,
                                            lammps.LMP_TYPE_ARRAY)[:n]
            self._cached = tuple(views)
            if self.solid is not None:  # the wall atoms' rows: masses in, F^C and mu out
                sl = slice(n, n + len(self.solid.masses))
                self._solid_views = (np_.extract_atom("rmass")[sl],
                                     np_.extract_atom("d2_sphk_fc")[sl],
                                     np_.extract_atom("d_sphk_mu")[sl])
        return self._cached

    def _mirrored(self):
        """The wall atoms are mirror images (their masses follow the fluid's)."""
        return self.solid is not None and self.solid.partner is not None

    def _run(self, m, P):
        """One evaluation; returns views (fc, ff, mu, ext) and (F_h, sum m phi).
        ``ext`` is the fix's per-atom array (phi, Fx, Fy, Fz) or None."""
        rmass, v, fc, ff, mu, ext = self._views()
        rmass[:] = m
        if self._mirrored():
            self._solid_views[0][:] = self.solid.slave(m)
        np.divide(P, m[:, None], out=v[:, : self.dim])
        t = time.perf_counter()
        self.sys.lmp.command("run 1 pre no post no")
        self.lammps_time += time.perf_counter() - t
        self.calls += 1
        fe = float(self.sys.lmp.get_thermo("pe"))
        eext = float(self.sys.lmp.extract_fix(SHEAR_FIX, 0, 0)) if ext is not None else 0.0
        return fc, ff, mu, ext, fe, eext

    def evaluate(self, m, P):
        """Forces of one image; m (N,), P (N, d).  Returns copies (fc, ff, U, mu) with
        fc = F^C (+ F^ext), U = F_h (+ sum m phi), mu = dU/dm."""
        fr = self.evaluate_images(np.asarray(m)[None], np.asarray(P)[None], want_mu=True)
        return fr.fc[0], fr.ff[0], float(fr.potential[0]), fr.mu[0]

    def evaluate_images(self, M, P, want_mu=False) -> ImageForces:
        """Forces of K images; M (K, N), P (K, N, d).  ``mu`` only if ``want_mu``."""
        K, d = len(M), self.dim
        forced = self.forcing is not None
        out = ImageForces(np.empty((K, self.n, d)), np.empty((K, self.n, d)), np.empty(K),
                          np.empty((K, self.n)) if want_mu else None,
                          np.empty(K) if forced else None,
                          np.empty((K, self.n, d)) if forced else None)
        for k in range(K):
            fc, ff, mu, ext, out.free_energy[k], e = self._run(M[k], P[k])
            out.ff[k] = ff[:, :d]
            if forced:
                out.external[k] = e
                out.fext[k] = ext[:, 1 : 1 + d]
                np.add(fc[:, :d], out.fext[k], out=out.fc[k])
                out.phi = ext[:, 0].copy()
                if want_mu:
                    np.add(mu, ext[:, 0], out=out.mu[k])
            else:
                out.fc[k] = fc[:, :d]
                if want_mu:
                    out.mu[k] = mu
            if self._mirrored():
                _, fcs, mus = self._solid_views
                mk = out.mu[k : k + 1] if want_mu else None
                self.solid.fold(self.n, mk, out.fc[k : k + 1], mus[None], fcs[None, :, :d])
                self.solid.add_field(M[k : k + 1], out.free_energy[k : k + 1], mk, out.fc[k : k + 1])
        return out

    @property
    def stabilize(self) -> float:
        """eps of the pair style's grid-scale mass penalty (``stabilize``) now."""
        return float(self._stab_ptr()[0])

    def set_stabilize(self, eps: float):
        """Change the penalty eps of the running pair style (through its extract
        pointer; the next evaluation uses it)."""
        if not eps >= 0:
            raise ValueError(f"stabilize eps = {eps!r} must be >= 0")
        self._stab_ptr()[0] = float(eps)

    def _stab_ptr(self):
        lmp = self.sys.lmp
        f = lmp.lib.lammps_extract_pair
        f.restype = ctypes.POINTER(ctypes.c_double)
        f.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        p = f(lmp.lmp, b"stabilize")
        if not p:
            raise RuntimeError("pair sph/korteweg does not expose 'stabilize'")
        return p

    def close(self):
        self.sys.close()


class MultiImageEngine(FixedEngine):
    """A :class:`FixedEngine` whose pair style evaluates up to ``images`` images in one
    ``run 1`` (``pair_style sph/korteweg ... images K``): the masses and velocities of
    the images go into the per-atom columns ``d2_sphk_mimg`` (N, K) and ``d2_sphk_vimg``
    (N, 3K), the style loops over them at the fixed positions (the pairs within the
    cutoff and their kernel values found once per call) and writes ``d2_sphk_fcimg``,
    ``d2_sphk_ffimg`` (N, 3K), ``d2_sphk_muimg`` (N, K) and the energies F_h of the
    images (``extract("eimage")``); ``extract("nactive")`` says how many columns are
    in use.  Same results as the per-image engine (tested to 1e-12), fewer LAMMPS runs.

    The shear forcing (a fix, evaluated on the atoms' rmass) is linear in the masses at
    fixed positions: F^ext_i = m_i a_i and U^ext = sum_i m_i phi_i with a_i, phi_i from
    one evaluation at set-up, so it is applied here per image.
    """

    def __init__(self, box, positions, pair: PairSettings, masses=None, comm=None, forcing=None,
                 images: int = 2, solid=None):
        import ctypes
        from dataclasses import replace

        if images < 2:
            raise ValueError(f"MultiImageEngine needs images >= 2, got {images}")
        self.images = int(images)
        pair = replace(pair, extra=(pair.extra + f" images {self.images}").strip())
        super().__init__(box, positions, pair, masses=masses, comm=comm, forcing=forcing,
                         solid=solid)
        lmp, n, K = self.sys.lmp, self.n, self.images
        np_ = lmp.numpy
        if solid is not None:  # the wall's masses in every image column, at rest, once
            ns = len(solid.masses)
            np_.extract_atom("d2_sphk_mimg")[n : n + ns] = solid.masses[:, None]
            np_.extract_atom("d2_sphk_vimg")[n : n + ns] = 0.0
            if solid.partner is not None:  # mirror images: masses per call, results folded
                self._mimg_s = np_.extract_atom("d2_sphk_mimg")[n : n + ns]
                self._fcimg_s = np_.extract_atom("d2_sphk_fcimg")[n : n + ns].reshape(ns, K, 3)
                self._muimg_s = np_.extract_atom("d2_sphk_muimg")[n : n + ns]
        self._mimg = np_.extract_atom("d2_sphk_mimg")[:n]
        self._vimg = np_.extract_atom("d2_sphk_vimg")[:n].reshape(n, K, 3)
        self._fcimg = np_.extract_atom("d2_sphk_fcimg")[:n].reshape(n, K, 3)
        self._ffimg = np_.extract_atom("d2_sphk_ffimg")[:n].reshape(n, K, 3)
        self._muimg = np_.extract_atom("d2_sphk_muimg")[:n]
        for a, name in ((self._vimg, "vimg"), (self._fcimg, "fcimg"), (self._ffimg, "ffimg")):
            if not np.shares_memory(a, np_.extract_atom("d2_sphk_" + name)):
                raise RuntimeError(f"d2_sphk_{name} is not contiguous")
        f = lmp.lib.lammps_extract_pair
        f.restype = ctypes.POINTER(ctypes.c_double)
        f.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        self._nactive = f(lmp.lmp, b"nactive")
        self._eimage = f(lmp.lmp, b"eimage")
        if not self._nactive or not self._eimage:
            raise RuntimeError("pair sph/korteweg did not expose its multi-image buffers")
        if forcing is not None:  # a_i = F_i / m_i and phi_i at the set-up masses
            ext = np.array(super()._views()[-1])
            m0 = np.asarray(np_.extract_atom("rmass")[:n], dtype=float)
            self._phi = ext[:, 0].copy()
            self._acc = ext[:, 1 : 1 + self.dim] / m0[:, None]

    def evaluate_images(self, M, P, want_mu=False) -> ImageForces:
        """Forces of K images in ceil(K / images) LAMMPS runs; as FixedEngine's.  A single
        image (the endpoint relaxations) takes the ordinary call (nactive = 0: rmass, v),
        which skips the column copies (measured 10 % faster for one image)."""
        Kall, d, K = len(M), self.dim, self.images
        if Kall == 1:
            self._nactive[0] = 0.0
            return super().evaluate_images(M, P, want_mu)
        forced = self.forcing is not None
        n = self.n
        # atom-major storage (N, K, d), handed out as (K, N, d) views: one pass out of the
        # LAMMPS columns here, contiguous columns again in Flow.rate_parts
        fc_a, ff_a = np.empty((n, Kall, d)), np.empty((n, Kall, d))
        out = ImageForces(fc_a.transpose(1, 0, 2), ff_a.transpose(1, 0, 2),
                          np.empty(Kall), np.empty((n, Kall)).T if want_mu else None,
                          np.empty(Kall) if forced else None,
                          np.empty((Kall, n, d)) if forced else None)
        for lo in range(0, Kall, K):
            hi = min(lo + K, Kall)
            c = hi - lo
            Mc = np.asarray(M[lo:hi])
            self._mimg[:, :c] = Mc.T
            if self._mirrored():
                self._mimg_s[:, :c] = self.solid.slave(Mc).T
            # v = P/m into the (n, K, 3) columns, and F^C, -R v out of them: strided copies
            # in C (pyworkflow.runtime.native.copy3; numpy's are 3-4x slower on rows of 2-3 doubles)
            copy3(self._vimg[:, :c, :d], np.asarray(P[lo:hi], dtype=float).transpose(1, 0, 2), Mc.T)
            self._nactive[0] = float(c)
            t = time.perf_counter()
            self.sys.lmp.command("run 1 pre no post no")
            self.lammps_time += time.perf_counter() - t
            self.calls += c
            copy3(fc_a[:, lo:hi], self._fcimg[:, :c, :d])
            copy3(ff_a[:, lo:hi], self._ffimg[:, :c, :d])
            out.free_energy[lo:hi] = [self._eimage[k] for k in range(c)]
            if want_mu:
                out.mu[lo:hi] = self._muimg[:, :c].T
            if self._mirrored():
                mk = out.mu[lo:hi] if want_mu else None
                self.solid.fold(n, mk, out.fc[lo:hi], self._muimg_s[:, :c].T,
                                self._fcimg_s[:, :c, :d].transpose(1, 0, 2))
                self.solid.add_field(Mc, out.free_energy[lo:hi], mk, out.fc[lo:hi])
            if forced:
                out.fext[lo:hi] = Mc[:, :, None] * self._acc[None]
                out.fc[lo:hi] += out.fext[lo:hi]
                out.external[lo:hi] = Mc @ self._phi
                out.phi = self._phi
                if want_mu:
                    out.mu[lo:hi] += self._phi[None]
        return out


def _gather(ctx, obj, n):
    """Gather a result of :meth:`DistributedEngine.map_images` (an array with leading
    axis of the local block, None, a tuple of those, or an ImageForces) for n images."""
    if obj is None:
        return None
    if isinstance(obj, ImageForces):
        return ImageForces(*(_gather(ctx, getattr(obj, f), n) for f in
                             ("fc", "ff", "free_energy", "mu", "external", "fext")),
                           phi=obj.phi)  # positions only: the same on every rank
    if isinstance(obj, tuple):
        return tuple(_gather(ctx, o, n) for o in obj)
    return ctx.allgather(obj, n)


class DistributedEngine:
    """Images split over the ranks of ``ctx`` (mpirun): each rank owns a
    :class:`FixedEngine` (``local``, on MPI_COMM_SELF) for its contiguous block of
    images (:func:`pyworkflow.runtime.parallel.block`); :meth:`map_images` gathers the results
    on every rank (the string's iteration uses ``local`` on its block and gathers only
    per-image numbers, :class:`pyworkflow.path.pathstring.PathString`).  Each image is evaluated
    exactly as the serial engine does (same LAMMPS computation on one rank), so the
    results equal the serial ones bit for bit."""

    def __init__(self, ctx, box, positions, pair: PairSettings, forcing=None, images: int = 1,
                 masses=None, solid=None):
        from mpi4py import MPI

        self.ctx = ctx
        self.local = _fixed_engine(box, positions, pair, comm=MPI.COMM_SELF, forcing=forcing,
                                   masses=masses, images=images, solid=solid)
        self.n, self.dim, self.forcing = self.local.n, self.local.dim, forcing
        self.commands = self.local.commands

    @property
    def calls(self):
        return self.local.calls

    @property
    def lammps_time(self):
        return self.local.lammps_time

    def map_images(self, func, *arrays):
        from pyworkflow.runtime.parallel import block

        K = len(arrays[0])
        lo, hi = block(K, self.ctx.size, self.ctx.rank)
        res = func(*(a[lo:hi] for a in arrays))
        return _gather(self.ctx, res, K)

    def evaluate_images(self, M, P, want_mu=False) -> ImageForces:
        return self.map_images(lambda m, p: self.local.evaluate_images(m, p, want_mu), M, P)

    def evaluate(self, m, P):
        return self.local.evaluate(m, P)

    @property
    def stabilize(self) -> float:
        return self.local.stabilize

    def set_stabilize(self, eps: float):
        self.local.set_stabilize(eps)

    def close(self):
        self.local.close()


def _fixed_engine(box, positions, pair, comm=None, forcing=None, images: int = 1, masses=None,
                  solid=None):
    """A one-rank engine that evaluates up to ``images`` images per LAMMPS run:
    :class:`MultiImageEngine` for 2 or more, else :class:`FixedEngine` (``masses``: the
    set-up masses, default 1)."""
    if images >= 2:
        return MultiImageEngine(box, positions, pair, masses=masses, comm=comm, forcing=forcing,
                                images=images, solid=solid)
    return FixedEngine(box, positions, pair, masses=masses, comm=comm, forcing=forcing, solid=solid)


def make_engine(scene, positions, ctx=None):
    """The engine of a scene's path: serial, or images over the ranks of ``mpirun``
    (``ctx``: a :class:`pyworkflow.runtime.parallel.Context`, default the process's).  With
    ``path.engine = "multi-image"`` (default) each rank's LAMMPS instance evaluates its
    block of images in one run (:class:`MultiImageEngine`, capacity = the block size);
    "per-image" runs LAMMPS once per image (:class:`FixedEngine`, the reference)."""
    from pyworkflow.runtime.parallel import world

    ctx = world() if ctx is None else ctx
    pair = pair_settings(scene)
    # set-up masses of the uniform state (rho_mean per cell), not 1: an equation of state
    # with a maximum density (van der Waals, 1/b) has no value at the lattice's number
    # density times unit mass; every evaluation sets its image's masses
    m0 = np.full(len(positions), scene.fluid.rho_mean * scene.volume / len(positions))
    multi = scene.path.engine == EngineKind.MULTI_IMAGE
    images = -(-scene.path.images // ctx.size) if multi else 1
    solid = Solid.of_scene(scene)
    if ctx.parallel:
        return DistributedEngine(ctx, scene.box, positions, pair, forcing=scene.shear,
                                 images=images, masses=m0, solid=solid)
    return _fixed_engine(scene.box, positions, pair, forcing=scene.shear, images=images, masses=m0,
                         solid=solid)
