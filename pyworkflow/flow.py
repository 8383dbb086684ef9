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

from .engine import ImageForces
from .remap import Geometry


class Flow:
    def __init__(self, geometry: Geometry, engine, momentum_weight: float):
        self.g = geometry
        self.engine = engine
        self.lam = float(momentum_weight)
        self.w = 1.0 / geometry.volume  # (N,)

    # -- energies ------------------------------------------------------------
    @staticmethod
    def kinetic(M, P):
        return 0.5 * np.sum(np.sum(P * P, axis=-1) / M, axis=-1)

    def forces(self, M, P) -> ImageForces:
        return self.engine.evaluate_images(M, P)

    def rate_parts(self, M, P, fr: ImageForces):
        """The parts of the remapped rates that are odd and even in the sign s of the
        flow: b(s) = (s dm_odd, s dP_odd + dP_even), with dm_odd, dP_odd the rates of
        (r_dot, P_dot) = (v, F^C) and dP_even = B (-R v).  Shapes (K, N), (K, N, d)."""
        Mt, Pt = M.T, P.transpose(1, 2, 0)  # geometry works on images as columns
        dm_odd, dP_odd = self.g.field_rate(Mt, Pt, Pt / Mt[:, None, :], fr.fc.transpose(1, 2, 0))
        dP_even = np.stack([self.g.B @ fr.ff[:, :, a].T for a in range(self.g.dim)], axis=1)
        return (np.ascontiguousarray(dm_odd.T), np.ascontiguousarray(dP_odd.transpose(2, 0, 1)),
                np.ascontiguousarray(dP_even.transpose(2, 0, 1)))

    def evaluate(self, M, P):
        """Forces of K images and their rate parts: (ImageForces, dm_odd, dP_odd, dP_even)."""
        fr = self.engine.evaluate_images(M, P)
        return (fr,) + self.rate_parts(M, P, fr)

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
        """Inner product per image: arrays (K, N), (K, N, d) -> (K,)."""
        K = am.shape[0]
        wm = am * self.w
        wP = (aP * self.w[:, None]).reshape(K, -1)
        return (np.einsum("kn,kn->k", wm, bm)
                + self.lam * np.einsum("kn,kn->k", wP, bP.reshape(K, -1)))

    def norm(self, am, aP):
        return np.sqrt(np.maximum(self.inner(am, aP, am, aP), 0.0))

    def vmax(self, M, P):
        """max |v_I| of each image on the quadrature grid (length/time), (K,)."""
        out = np.empty(len(M))
        for k in range(len(M)):
            v = self.g.velocity_field(M[k], P[k])
            out[k] = np.sqrt(np.max(np.sum(v * v, axis=1)))
        return out
