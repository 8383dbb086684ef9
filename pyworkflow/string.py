"""The projected string method at fixed particle positions (seed, "The Algorithm").

Images X_k = (M_k, P_k), k = 0..K-1, with fixed endpoints A (k = 0) and B (k = K-1).
Each iteration:

1. LAMMPS forces of every interior image (F^C, -R v, F_h) at fixed positions;
2. the highest-H image k*; images before it follow the adjoint flow (sign -1), the
   others the downhill flow (sign +1) (seed step 3; :mod:`pyworkflow.flow`); k* keeps
   its place unless another image rises more than 1e-3 of the barrier above it (two
   images straddling the saddle otherwise trade k*, and with it the sign of their
   flow, every iteration: measured, a residual stuck at 0.1-0.4);
3. the unit tangent tau_k (``tangent = "upwind"``: towards the neighbour of higher H,
   Henkelman-Jonsson weighting at extrema; or ``"centered"``) and the update: the full
   b (``method = "simplified"``, the default: the reparametrization removes the
   tangential part) or its normal component b - <b, tau> tau (``"projected"``);
4. the climbing image (after ``climb_after`` iterations, once the relative residual
   is below ``climb_below``; it stays on then): k* moves with
   b - 2 <b, tau> tau, i.e. up along the string and down across it;
5. reparametrization to equal arc length (linear or cubic in the arc length), on
   each side of k* separately when it climbs;
6. the residual: max over interior images of |b - <b, tau> tau| (|b - 2<b,tau>tau|
   at the climbing image), relative to its value at the first iteration.

The state stays equivalent to the fields: masses and momenta are updated by remapped
field increments only (linear), never re-interpolated, and reparametrization takes
convex (linear) or partition-of-unity (cubic) combinations of images, so the total
mass of every image is conserved to round-off.
"""

from __future__ import annotations

from dataclasses import dataclass


import numpy as np
from scipy.interpolate import CubicSpline

from .flow import Flow

SADDLE_HYSTERESIS = 1e-3  # relative to the barrier: see steps 2 and 4 above


@dataclass
class StringStep:
    residual: float  # absolute max normal residual
    H: np.ndarray  # (K,) energies H = F_h + Phi + kinetic
    F: np.ndarray  # (K,) free energies F_h
    saddle: int  # index of the highest image
    climbing: bool
    Phi: np.ndarray | None = None  # (K,) forcing energies sum m phi (shear scenes), else None


class PathString:
    """A string of images and its iteration.

    M (K, N) masses, P (K, N, d) momenta, endpoints included; ``FA``, ``FB``: endpoint
    free energies F_h (fixed), ``PhiA``, ``PhiB``: their forcing energies sum m phi
    (shear scenes; None without forcing).
    """

    def __init__(self, flow: Flow, M, P, settings, FA, FB, PhiA=None, PhiB=None):
        self.flow = flow
        self.M = np.array(M, dtype=float)
        self.P = np.array(P, dtype=float)
        self.s = settings
        self.K = len(self.M)
        self.F_end = (float(FA), float(FB))
        self.Phi_end = None if PhiA is None else (float(PhiA), float(PhiB))
        self.iteration = 0
        self.last: StringStep | None = None
        self.climbing = False  # switched on by the driver (see PathSettings.climb_*)
        self.climb_prev = None  # k* of the previous iteration (step 2)

    # -- geometry of the string ------------------------------------------------
    def arclength(self):
        dm = np.diff(self.M, axis=0)
        dP = np.diff(self.P, axis=0)
        seg = self.flow.norm(dm, dP)
        return np.concatenate([[0.0], np.cumsum(seg)])

    def tangents(self, H):
        """Unit tangents of the K-2 interior images.  ``upwind``: the difference
        towards the neighbour of higher H; at a local extremum of H the two
        differences weighted by the energy changes (Henkelman and Jonsson).
        ``centered``: X_{k+1} - X_{k-1}."""
        dM = np.diff(self.M, axis=0)  # (K-1, N): X_{k+1} - X_k
        dP = np.diff(self.P, axis=0)
        pm, pP, qm, qP = dM[1:], dP[1:], dM[:-1], dP[:-1]  # forward / backward of interior k
        hp, h0, hm = H[2:], H[1:-1], H[:-2]
        up = (hp > h0) & (h0 > hm)
        down = (hp < h0) & (h0 < hm)
        a, b = np.abs(hp - h0), np.abs(hm - h0)
        dmax, dmin = np.maximum(a, b), np.minimum(a, b)
        if self.s.tangent == "centered":
            wf = wb = np.ones_like(h0)
        else:
            wf = np.where(up, 1.0, np.where(down, 0.0, np.where(hp > hm, dmax, dmin)))
            wb = np.where(up, 0.0, np.where(down, 1.0, np.where(hp > hm, dmin, dmax)))
        tm = wf[:, None] * pm + wb[:, None] * qm
        tP = wf[:, None, None] * pP + wb[:, None, None] * qP
        nrm = self.flow.norm(tm, tP)
        return tm / nrm[:, None], tP / nrm[:, None, None]

    def reparametrize(self, fixed=None):
        """Equal arc length; ``fixed`` = index kept in place (climbing image).  Each
        segment between cuts is interpolated from its own images only, so segments are
        updated in place one after the other (no copy of the whole string)."""
        s = self.arclength()
        kind = self.s.reparam
        cuts = [0, self.K - 1] if fixed is None else [0, fixed, self.K - 1]
        for a, b in zip(cuts[:-1], cuts[1:]):
            if b - a < 2:
                continue
            target = np.linspace(s[a], s[b], b - a + 1)[1:-1]
            if kind == "cubic" and b - a + 1 >= 4:
                idx = np.arange(a, b + 1)
                newM = CubicSpline(s[idx], self.M[idx], axis=0)(target)
                newP = CubicSpline(s[idx], self.P[idx], axis=0)(target)
            else:
                j = a + np.clip(np.searchsorted(s[a : b + 1], target) - 1, 0, b - a - 1)
                t = (target - s[j]) / (s[j + 1] - s[j])
                newM = (1 - t)[:, None] * self.M[j] + t[:, None] * self.M[j + 1]
                newP = (1 - t)[:, None, None] * self.P[j] + t[:, None, None] * self.P[j + 1]
            self.M[a + 1 : b] = newM
            self.P[a + 1 : b] = newP

    # -- one iteration ---------------------------------------------------------
    def energies(self, fr):
        """(H, F_h, Phi) of all K images from the interior forces ``fr``; Phi (the
        forcing energy) is None without forcing.  H = F_h + Phi + sum |P|^2/2m."""
        F = np.concatenate([[self.F_end[0]], fr.free_energy, [self.F_end[1]]])
        H = F + self.flow.kinetic(self.M, self.P)
        Phi = None
        if fr.external is not None:
            if self.Phi_end is None:
                raise ValueError("forced images but no forcing energy of the endpoints")
            Phi = np.concatenate([[self.Phi_end[0]], fr.external, [self.Phi_end[1]]])
            H = H + Phi
        return H, F, Phi

    def evaluate(self):
        """Forces and energies of the interior images; returns (fr, H, F, Phi), (K,)."""
        fr = self.flow.forces(self.M[1:-1], self.P[1:-1])
        return (fr,) + self.energies(fr)

    def step(self) -> StringStep:
        fl = self.flow
        inner = slice(1, self.K - 1)
        fr, *parts = fl.evaluate(self.M[inner], self.P[inner])
        H, F, Phi = self.energies(fr)
        ks = int(np.argmax(H[inner])) + 1
        climbing = bool(self.s.climb and self.climbing)
        kp = self.climb_prev
        if kp is not None and kp != ks and \
                H[ks] - H[kp] <= SADDLE_HYSTERESIS * (H[ks] - min(H[0], H[-1])):
            ks = kp  # a rival within 1e-3 of the barrier does not take over
        self.climb_prev = ks
        sign = np.where(np.arange(1, self.K - 1) < ks, -1.0, 1.0)
        bm, bP = fl.combine(*parts, sign)
        tm, tP = self.tangents(H)
        proj = fl.inner(bm, bP, tm, tP)
        nm = bm - proj[:, None] * tm
        nP = bP - proj[:, None, None] * tP
        if self.s.method == "projected":
            um, uP = nm.copy(), nP.copy()
        else:
            um, uP = bm.copy(), bP.copy()
        res = fl.norm(nm, nP)
        if climbing:
            c = ks - 1
            um[c] = bm[c] - 2 * proj[c] * tm[c]
            uP[c] = bP[c] - 2 * proj[c] * tP[c]
            res[c] = float(fl.norm(um[c][None], uP[c][None])[0])
        dt = self.s.dt
        self.M[inner] += dt * um
        self.P[inner] += dt * uP
        self.reparametrize(fixed=ks if climbing else None)
        self.iteration += 1
        self.last = StringStep(float(res.max()), H, F, ks, climbing, Phi)
        return self.last


def linear_string(MA, PA, MB, PB, K):
    """K images by linear interpolation between the endpoints (seed step 2)."""
    t = np.linspace(0.0, 1.0, K)
    M = (1 - t)[:, None] * MA[None] + t[:, None] * MB[None]
    P = (1 - t)[:, None, None] * PA[None] + t[:, None, None] * PB[None]
    return M, P
