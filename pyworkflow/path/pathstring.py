"""The projected string method at fixed particle positions (seed, "The Algorithm").

Images X_k = (M_k, P_k), k = 0..K-1, with fixed endpoints A (k = 0) and B (k = K-1).
Each iteration:

1. LAMMPS forces of every interior image (F^C, -R v, F_h) at fixed positions;
2. the highest-H image k*; images before it follow the adjoint flow (sign -1), the
   others the downhill flow (sign +1) (seed step 3; :mod:`pyworkflow.fixedpos.flow`); k* keeps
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

Under ``mpirun`` each process owns a contiguous block of the interior images
(:attr:`PathString.own`) and does steps 1, 3 and its part of 5 on it: the images next
to the block come from the neighbouring processes, the per-image energies, residuals
and arc-length segments are gathered (small), and the whole string only where an image
is interpolated from beyond its block's neighbours (:meth:`PathString.
_reparametrize_blocks`), for a checkpoint or the result (:meth:`PathString.whole`).
Each image's sums are taken in one fixed order (:mod:`pyworkflow.runtime.native`), so every
process computes every number of a serial run bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass


import numpy as np
from scipy.interpolate import CubicSpline

from pyworkflow.fixedpos.flow import Flow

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
        # under mpirun each process updates its block [lo, hi) of the interior images
        # (forces, rates, tangents, projections, its images of the reparametrization);
        # the run context is the flow's engine's (serial: one block of all of them)
        from pyworkflow.runtime.parallel import SERIAL, block

        self.ctx = getattr(flow.engine, "ctx", SERIAL)
        lo, hi = block(self.K - 2, self.ctx.size, self.ctx.rank)
        self.own = (1 + lo, 1 + hi)
        # per interior image, the first and last image its block holds with the halo
        bounds = [block(self.K - 2, self.ctx.size, r) for r in range(self.ctx.size)]
        self._reach = (np.concatenate([np.full(b - a, a) for a, b in bounds]),  # lo - 1
                       np.concatenate([np.full(b - a, b) for a, b in bounds]))  # hi
        self.stale = False  # True: only the own block (and the endpoints) are current
        self._failure = None  # this process's error of the last evaluation (mpirun)

    # -- geometry of the string ------------------------------------------------
    def arclength(self):
        dm = np.diff(self.M, axis=0)
        dP = np.diff(self.P, axis=0)
        seg = self.flow.norm(dm, dP)
        return np.concatenate([[0.0], np.cumsum(seg)])

    def tangents(self, H, lo=None, hi=None):
        """Unit tangents of the interior images lo .. hi-1 (default all K-2).  ``upwind``:
        the difference towards the neighbour of higher H; at a local extremum of H the
        two differences weighted by the energy changes (Henkelman and Jonsson).
        ``centered``: X_{k+1} - X_{k-1}."""
        lo = 1 if lo is None else lo
        hi = self.K - 1 if hi is None else hi
        dM = np.diff(self.M[lo - 1:hi + 1], axis=0)  # X_{k+1} - X_k, k = lo-1 .. hi-1
        dP = np.diff(self.P[lo - 1:hi + 1], axis=0)
        pm, pP, qm, qP = dM[1:], dP[1:], dM[:-1], dP[:-1]  # forward / backward of interior k
        hp, h0, hm = H[lo + 1:hi + 1], H[lo:hi], H[lo - 1:hi - 1]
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

    def reparametrize(self, fixed=None, rows=None, s=None):
        """Equal arc length; ``fixed`` = index kept in place (climbing image).  Each
        segment between cuts is interpolated from its own images only, so segments are
        updated in place one after the other (no copy of the whole string).  ``rows`` =
        (lo, hi): only the images lo .. hi-1 are set (a process's block; the others
        keep their old values), from the images they are interpolated from; ``s``: the
        arc lengths (K,) when the caller has them (default :meth:`arclength`)."""
        lo, hi = (0, self.K) if rows is None else rows
        s = self.arclength() if s is None else s
        kind = self.s.reparam
        cuts = [0, self.K - 1] if fixed is None else [0, fixed, self.K - 1]
        for a, b in zip(cuts[:-1], cuts[1:]):
            if b - a < 2:
                continue
            target = np.linspace(s[a], s[b], b - a + 1)[1:-1]  # images a+1 .. b-1
            r0, r1 = max(a + 1, lo), min(b, hi)  # the ones to set
            if r0 >= r1:
                continue
            target = target[r0 - a - 1:r1 - a - 1]
            if kind == "cubic" and b - a + 1 >= 4:
                idx = np.arange(a, b + 1)
                newM = CubicSpline(s[idx], self.M[idx], axis=0)(target)
                newP = CubicSpline(s[idx], self.P[idx], axis=0)(target)
            else:
                j = a + np.clip(np.searchsorted(s[a : b + 1], target) - 1, 0, b - a - 1)
                t = (target - s[j]) / (s[j + 1] - s[j])
                newM = (1 - t)[:, None] * self.M[j] + t[:, None] * self.M[j + 1]
                newP = (1 - t)[:, None, None] * self.P[j] + t[:, None, None] * self.P[j + 1]
            self.M[r0:r1] = newM
            self.P[r0:r1] = newP

    def sources(self, s, fixed=None):
        """The image j of each image k after a linear reparametrization: it becomes a
        combination of images j and j+1 (:meth:`reparametrize`); (K,), -1 for the
        images that keep their place (the endpoints, the fixed one)."""
        src = np.full(self.K, -1)
        cuts = [0, self.K - 1] if fixed is None else [0, fixed, self.K - 1]
        for a, b in zip(cuts[:-1], cuts[1:]):
            if b - a < 2:
                continue
            target = np.linspace(s[a], s[b], b - a + 1)[1:-1]
            src[a + 1:b] = a + np.clip(np.searchsorted(s[a : b + 1], target) - 1, 0, b - a - 1)
        return src

    # -- the string over processes (mpirun) ---------------------------------------
    def whole(self):
        """Make every image current on every process (after :meth:`step` with
        ``share=False``, the driver's stepper leaves each process only its block)."""
        if self.stale:
            self.share()
            self.stale = False

    def _halo(self):
        """Exchange the images next to the blocks with the neighbouring processes: this
        process receives image lo-1 (the last of the block before) and image hi (the
        first of the block after); every block must hold an image."""
        self._halo_start()()

    def _halo_start(self):
        """:meth:`_halo` started: returns the callable that waits for it (the caller may
        work on its own block in between, not on images lo-1 and hi)."""
        from mpi4py import MPI

        c, r, size = self.ctx.comm, self.ctx.rank, self.ctx.size
        lo, hi = self.own
        n, q = self.M.shape[1], self.P[0].size
        buf = np.empty((4, n + q))  # sends: first, last image; receives: lo-1, hi
        reqs = []
        for i, (img, peer, tag_out) in enumerate(((lo, r - 1, 0), (hi - 1, r + 1, 1))):
            if 0 <= peer < size:
                buf[i, :n] = self.M[img]
                buf[i, n:] = self.P[img].ravel()
                reqs.append(c.Isend([buf[i], MPI.DOUBLE], dest=peer, tag=tag_out))
                # the neighbour's image next to this block comes with the other tag
                reqs.append(c.Irecv([buf[2 + i], MPI.DOUBLE], source=peer, tag=1 - tag_out))

        def finish():
            MPI.Request.Waitall(reqs)
            for i, (img, peer) in enumerate(((lo - 1, r - 1), (hi, r + 1))):
                if 0 <= peer < size:
                    self.M[img] = buf[2 + i, :n]
                    self.P[img] = buf[2 + i, n:].reshape(self.P[img].shape)

        return finish

    def _reparametrize_blocks(self, fixed, res):
        """The reparametrization of this process's block after the update, without
        gathering the string: the images next to the block from the neighbours
        (:meth:`_halo`), the arc lengths from every block's segments (one small gather,
        with the residuals ``res``), and the whole string gathered only when an image
        of some block is interpolated from an image beyond its neighbours (or the
        reparametrization is cubic, or a block is empty).  Returns the residuals of
        all interior images (K-2,)."""
        ctx, lo, hi, K = self.ctx, self.own[0], self.own[1], self.K
        if self.s.reparam == "cubic" or K - 2 < ctx.size:
            res = self.share(res[:, None])[:, 0]
            self.reparametrize(fixed=fixed, rows=self.own)
            return res
        self._halo()
        last = hi == K - 1
        top = hi + 1 if last else hi  # the last block also measures the segment to B
        seg = self.flow.norm(np.diff(self.M[lo - 1:top], axis=0), np.diff(self.P[lo - 1:top], axis=0))
        loc = np.zeros((hi - lo, 3))  # residual, segment ending at the image, segment to B
        loc[:, 0] = res
        loc[:, 1] = seg[:hi - lo]
        if last:
            loc[-1, 2] = seg[-1]
        allv = ctx.allgather(loc, K - 2)
        s = np.concatenate([[0.0], np.cumsum(np.concatenate([allv[:, 1], allv[-1:, 2]]))])
        src = self.sources(s, fixed)[1:-1]  # of the interior images
        first, last = self._reach
        if np.any((src >= 0) & ((src < first) | (src > last))):
            self.share()  # an image comes from beyond its neighbours: the whole string
        self.reparametrize(fixed=fixed, rows=self.own, s=s)
        return allv[:, 0]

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

    def _energies_start(self, fr, lo, hi):
        """Start the gather of this block's per-image energies (free, kinetic, forcing)
        from its forces ``fr``, and a fourth column, 1 where the block's evaluation
        failed (``fr`` None: the values are NaN); :meth:`_energies_block` finishes it."""
        loc = np.zeros((hi - lo, 4))
        if fr is None:
            loc[:, :3], loc[:, 3] = np.nan, 1.0
        else:
            loc[:, 0] = fr.free_energy
            loc[:, 1] = self.flow.kinetic(self.M[lo:hi], self.P[lo:hi])
            loc[:, 2] = fr.external if fr.external is not None else 0.0
        return self.ctx.iallgather(loc, self.K - 2)

    def _energies_block(self, fr, lo, hi, pending=None):
        """(H, F_h, Phi) of all K images from the forces ``fr`` of this process's block
        [lo, hi): free energies, kinetic energies and forcing energies of the blocks
        gathered (one small collective, ``pending`` if :meth:`_energies_start` began
        it); the same values as :meth:`energies`.  When a block's evaluation failed
        (flagged in the gather), that rank's error is raised on every rank."""
        allv = (pending or self._energies_start(fr, lo, hi))()
        if np.any(allv[:, 3]):  # a block's evaluation failed (a LAMMPS error of its rank)
            self.ctx.settle(self._failure, signals=False)  # raises it on every rank
        forced = fr.external is not None
        F = np.concatenate([[self.F_end[0]], allv[:, 0], [self.F_end[1]]])
        ends = self.flow.kinetic(self.M[[0, -1]], self.P[[0, -1]])
        H = F + np.concatenate([[ends[0]], allv[:, 1], [ends[1]]])
        Phi = None
        if forced:
            if self.Phi_end is None:
                raise ValueError("forced images but no forcing energy of the endpoints")
            Phi = np.concatenate([[self.Phi_end[0]], allv[:, 2], [self.Phi_end[1]]])
            H = H + Phi
        return H, F, Phi

    def share(self, extra=None):
        """Gather every process's block of interior images into all processes, in place
        (and the per-image values ``extra`` (block, c) into (K-2, c)); serial: nothing to
        do."""
        if not self.ctx.parallel:
            return extra
        ctx = self.ctx
        ctx.allgather_into(self.M[1:-1])  # the interior rows of the C arrays: contiguous
        ctx.allgather_into(self.P[1:-1])
        return None if extra is None else ctx.allgather(extra, self.K - 2)

    def step(self, share: bool = True) -> StringStep:
        """One plain iteration X -> G(X) of the whole string.  Under mpirun each process
        computes and reparametrizes its block (:attr:`own`,
        :meth:`_reparametrize_blocks`), and the blocks are gathered at the end;
        ``share=False``: not gathered, the other blocks' images are left stale
        (:attr:`stale`) until :meth:`whole` (the driver's stepper works on the block,
        and the next step needs only the images next to it)."""
        fl = self.flow
        lo, hi = self.own  # this process's interior images (all of them when serial)
        halo = None
        if self.stale:  # the tangents need the images next to the block
            if self.K - 2 < self.ctx.size:
                self.whole()
            else:  # exchanged while this block's forces and rates are computed
                halo = self._halo_start()
        # the energies' gather starts between the forces and the rates: the rates'
        # time absorbs the ranks' differences in LAMMPS time
        started = []

        def start(f):
            started.append(self._energies_start(f, lo, hi))
            return started[-1]

        self._failure = None
        try:
            fr, *parts, pending = fl.evaluate_block(self.M[lo:hi], self.P[lo:hi], start)
        except Exception as e:  # noqa: BLE001 - under mpirun: raised on every rank
            if not self.ctx.parallel or started:
                raise
            # the other ranks wait in the energies' gather: join it with the block
            # flagged, and the error is raised on every rank (Context.settle)
            self._failure, fr, pending = e, None, self._energies_start(None, lo, hi)
        try:
            H, F, Phi = self._energies_block(fr, lo, hi, pending)
        finally:  # (completed on every rank, also when an error is raised)
            if halo is not None:
                halo()
        inner = slice(1, self.K - 1)
        ks = int(np.argmax(H[inner])) + 1
        climbing = bool(self.s.climb and self.climbing)
        kp = self.climb_prev
        if kp is not None and kp != ks and \
                H[ks] - H[kp] <= SADDLE_HYSTERESIS * (H[ks] - min(H[0], H[-1])):
            ks = kp  # a rival within 1e-3 of the barrier does not take over
        self.climb_prev = ks
        sign = np.where(np.arange(lo, hi) < ks, -1.0, 1.0)
        bm, bP = fl.combine(*parts, sign)
        tm, tP = self.tangents(H, lo, hi)
        proj = fl.inner(bm, bP, tm, tP)
        nm = bm - proj[:, None] * tm
        nP = bP - proj[:, None, None] * tP
        if self.s.update == "projected":
            um, uP = nm, nP
        else:
            um, uP = bm, bP
        res = fl.norm(nm, nP)
        if climbing and lo <= ks < hi:
            c = ks - lo
            um, uP = um.copy(), uP.copy()
            um[c] = bm[c] - 2 * proj[c] * tm[c]
            uP[c] = bP[c] - 2 * proj[c] * tP[c]
            res[c] = float(fl.norm(um[c][None], uP[c][None])[0])
        dt = self.s.dt
        self.M[lo:hi] += dt * um
        self.P[lo:hi] += dt * uP
        fixed = ks if climbing else None
        if self.ctx.parallel:
            res = self._reparametrize_blocks(fixed, res)
            self.stale = True
            if share:
                self.whole()
        else:
            self.reparametrize(fixed=fixed)
        self.iteration += 1
        self.last = StringStep(float(res.max()), H, F, ks, climbing, Phi)
        return self.last


def linear_string(MA, PA, MB, PB, K):
    """K images by linear interpolation between the endpoints (seed step 2)."""
    t = np.linspace(0.0, 1.0, K)
    M = (1 - t)[:, None] * MA[None] + t[:, None] * MB[None]
    P = (1 - t)[:, None, None] * PA[None] + t[:, None, None] * PB[None]
    return M, P
