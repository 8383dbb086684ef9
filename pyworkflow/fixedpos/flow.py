"""The downhill and adjoint flows of images at fixed particle positions.

Particle dynamics (DESIGN.md §3): downhill (14) r_dot = v, P_dot = F^C - R v; the
adjoint descent r_dot = -v, P_dot = -F^C - R v.  Both decrease
H = F_h + sum |P|^2/(2m).  With ``sign`` s = +1 (downhill) or -1 (adjoint),
r_dot = s v and P_dot = s F^C + (-R v), mapped to remapped field rates by
:meth:`Geometry.field_rate` (eq. 15).

Images are stacked: masses M (K, N), momenta P (K, N, d).  The inner product of two
increments is that of the remapped cell quantities,
<a, b> = sum_j [ a_m,j b_m,j + lambda a_P,j . b_P,j ] / |V_j|
(density and momentum-density increments weighted by the cell volume; DESIGN.md §3
(iii)), lambda = the momentum weight.
"""

from __future__ import annotations

import numpy as np

from pyworkflow.runtime import native
from pyworkflow.lammps.engine import ImageForces
from pyworkflow.fixedpos.remap import Geometry


class Flow:
    def __init__(self, geometry: Geometry, engine, momentum_weight: float, force: str = "particle",
                 native: bool = True):
        self.g = geometry
        self.engine = engine
        self.lam = float(momentum_weight)
        self.w = 1.0 / geometry.volume  # (N,)
        self._wd = np.repeat(self.w, geometry.dim)  # (N d,): the weight of each momentum entry
        self.chemical = force == "chemical"
        # the compiled rates (pyworkflow.runtime.native), or None: the scipy reference below
        self.kernels = None
        if native:
            from pyworkflow.runtime.native import kernels

            self.kernels = kernels(geometry)

    # -- energies ------------------------------------------------------------
    @staticmethod
    def kinetic(M, P):
        """sum_j |P_j|^2 / (2 m_j) per image: M (K, N), P (K, N, d) -> (K,) energy (each
        image summed in one fixed order: :func:`pyworkflow.runtime.native.kinetic`)."""
        return native.kinetic(M, P)

    def forces(self, M, P) -> ImageForces:
        return self.engine.evaluate_images(M, P, want_mu=self.chemical)

    def chemical_force(self, M, fr: ImageForces):
        """F^mu_k = m_k sum_j Q_jk mu_j (+ F^ext_k) (K, N, d): the compiled kernel where
        it is installed, else :meth:`chemical_force_reference`."""
        if self.kernels is None:
            return self.chemical_force_reference(M, fr)
        rk = self.kernels
        Kp = rk.padded(len(M))
        F = self._chemical_blocked(rk.blocked(M, Kp, 1.0), fr)  # (Kp/W, N, d, W)
        return F.transpose(0, 3, 1, 2).reshape((Kp,) + F.shape[1:3])[: len(M)]

    def _chemical_blocked(self, Mb, fr: ImageForces):
        """F^mu (+ F^ext) of the images, blocked (Kp/W, N, d, W), from blocked masses
        (Kp/W, N, W) (:meth:`pyworkflow.runtime.native.RateKernels.blocked`)."""
        rk = self.kernels
        Kp = Mb.shape[0] * Mb.shape[2]
        mu = fr.mu if fr.phi is None else fr.mu - fr.phi[None]  # (K, N)
        F = rk.chemical_force(Mb, rk.blocked(mu, Kp))
        if fr.fext is not None:
            F += rk.blocked(fr.fext, Kp)
        return F

    def chemical_force_reference(self, M, fr: ImageForces):
        """F^mu_k = m_k sum_j Q_jk mu_j (+ F^ext_k) (K, N, d), mu = dF_h/dm: the adjoint
        of the mass rate -sum_j Q_jk m_k v_k, so that its power is -dF_h/dt exactly.  The
        forcing of a [shear] scene is added as the particle force itself (it is not the
        gradient of a potential: fix shear/forcing switches between two layers)."""
        g = self.g
        mu = fr.mu if fr.phi is None else fr.mu - fr.phi[None]  # (K, N)
        if not hasattr(g, "_QcatT"):  # [Q_0^T; ...; Q_{d-1}^T] (d N x N), once per geometry
            import scipy.sparse as sp

            g._QcatT = sp.vstack([Qa.T for Qa in g.Q]).tocsr()
        N = M.shape[1]
        R = g._QcatT @ np.ascontiguousarray(mu.T)  # (d N, K): all images in one product
        out = np.empty(fr.fc.shape)
        for a in range(len(g.Q)):
            out[..., a] = M * R[a * N:(a + 1) * N].T
        if fr.fext is not None:
            out += fr.fext
        return out

    def rate_parts(self, M, P, fr: ImageForces):
        """The parts of the remapped rates that are odd and even in the sign s of the
        flow: b(s) = (s dm_odd, s dP_odd + dP_even), with dm_odd, dP_odd the rates of
        (r_dot, P_dot) = (v, F^C) and dP_even = B (-R v).  Shapes (K, N), (K, N, d).
        The compiled kernel (:mod:`pyworkflow.runtime.native`: one pass over the operators for
        all images) where it is installed, else :meth:`rate_parts_reference`."""
        if self.kernels is None:
            return self.rate_parts_reference(M, P, fr)
        rk = self.kernels
        K = len(M)
        Kp = rk.padded(K)  # blocks of W images: M (Kp/W, N, W), vectors (Kp/W, N, d, W)
        Mb = rk.blocked(M, Kp, 1.0)
        fc = self._chemical_blocked(Mb, fr) if self.chemical else rk.blocked(fr.fc, Kp)
        return rk.rate_parts(Mb, rk.blocked(P, Kp), fc, rk.blocked(fr.ff, Kp), K)

    def rate_parts_reference(self, M, P, fr: ImageForces):
        """:meth:`rate_parts` with scipy's sparse products (the reference of the kernel)."""
        # Eq. (15) as Geometry.field_rate writes it, with the sparse products batched:
        # one product of Qcat = [Q_0 ... Q_{d-1}] with the stacked fluxes m v_b and
        # P_a v_b of all images, one of B with F^C and -R v of all images (images as
        # columns; the same sums per column as one product per image).
        g = self.g
        d = g.dim
        K, N = M.shape
        V = P / M[:, :, None]  # r_dot = v = P/m
        U = np.empty((d, N, (1 + d) * K))
        for b in range(d):
            U[b, :, :K] = (M * V[..., b]).T  # mass flux m v_b
            for a in range(d):
                U[b, :, (1 + a) * K:(2 + a) * K] = (P[..., a] * V[..., b]).T  # P_a v_b
        if not hasattr(g, "_Qcat"):
            import scipy.sparse as sp

            g._Qcat = sp.hstack(g.Q).tocsr()
        QU = g._Qcat @ U.reshape(d * N, (1 + d) * K)
        RHS = np.empty((N, 2 * d * K))
        fc = self.chemical_force_reference(M, fr) if self.chemical else fr.fc
        for a in range(d):
            RHS[:, a * K:(a + 1) * K] = fc[..., a].T
            RHS[:, (d + a) * K:(d + a + 1) * K] = fr.ff[..., a].T
        BR = g.B @ RHS
        dm_odd = np.ascontiguousarray(-QU[:, :K].T)
        dP_odd = np.empty((K, N, d))
        dP_even = np.empty((K, N, d))
        for a in range(d):
            dP_odd[..., a] = (BR[:, a * K:(a + 1) * K] - QU[:, (1 + a) * K:(2 + a) * K]).T
            dP_even[..., a] = BR[:, (d + a) * K:(d + a + 1) * K].T
        return dm_odd, dP_odd, dP_even

    def evaluate(self, M, P):
        """Forces of K images and their rate parts: (ImageForces, dm_odd, dP_odd, dP_even).
        Each process evaluates its block of the images (forces and rates), the engine
        gathers them (:meth:`pyworkflow.lammps.engine.DistributedEngine.map_images`)."""
        return self.engine.map_images(lambda m, p: self.evaluate_block(m, p)[:4], M, P)

    def evaluate_block(self, M, P, after_forces=None):
        """:meth:`evaluate` of the images ``M``, ``P`` by this process alone (its block of
        a string under mpirun; nothing gathered).  ``after_forces(fr)``, if given, is
        called between the forces and the rates (the string starts a gather there) and
        its result is returned last."""
        fr = self.engine.local.evaluate_images(M, P, want_mu=self.chemical)
        token = None if after_forces is None else after_forces(fr)
        if len(M) == 0:
            z = np.zeros((0,) + M.shape[1:])
            parts = (z, np.zeros((0,) + P.shape[1:]), np.zeros((0,) + P.shape[1:]))
        else:
            parts = self.rate_parts(M, P, fr)
        return (fr,) + parts + (token,)

    @staticmethod
    def combine(dm_odd, dP_odd, dP_even, sign):
        """Rates (bm (K, N), bP (K, N, d)) for per-image signs (K,)."""
        s = np.asarray(sign, dtype=float)
        return s[:, None] * dm_odd, s[:, None, None] * dP_odd + dP_even

    def rates(self, M, P, fr: ImageForces, sign):
        """Field rates (bm (K, N), bP (K, N, d)) of the flow with per-image ``sign``."""
        return self.combine(*self.rate_parts(M, P, fr), sign)

    # -- metric --------------------------------------------------------------
    def inner(self, am, aP, bm, bP):
        """Inner product per image: arrays (K, N), (K, N, d) -> (K,).  Each image's sum
        in one fixed order (:func:`pyworkflow.runtime.native.wdot`), so that an image gets the
        same bits in a block of images (an MPI rank's) as in the whole string."""
        return native.wdot(am, bm, self.w) + self.lam * native.wdot(aP, bP, self._wd)

    def norm(self, am, aP):
        return np.sqrt(np.maximum(self.inner(am, aP, am, aP), 0.0))

    def vmax(self, M, P):
        """max |v_I| of each image on the quadrature grid (length/time), (K,)."""
        out = np.empty(len(M))
        for k in range(len(M)):
            v = self.g.velocity_field(M[k], P[k])
            out[k] = np.sqrt(np.max(np.sum(v * v, axis=1)))
        return out
