#!/usr/bin/env python
"""The constrained minimum action method on the fluid (issue 22): the tiny scene of
tests/conftest.py at c = 0 (400 particles, 7 images, a gradient system, so the minimum
action equals the barrier in the continuum limit), from the string's path, with two
preconditioners of the momenta:

* "images": the package's (pyworkflow.path.mam.Preconditioner, tridiagonal in the images);
* "modal": per eigenmode lambda of the friction matrix R at A, the tridiagonal in the
  images of the kinetic term (1/lambda) sum |dx|^2 / tau plus the friction term
  (lambda tau / m^2) |xbar|^2 (x = B^-1 P, the particle-noise coordinates).

Printed per 100 L-BFGS iterations: S and S / barrier; at the end the segment durations,
the segment actions, the segment lengths over their mean and H - H_A along the path.
Measured (this machine, loaded): "images" creeps, 1.262, 1.251, ... 1.242 x barrier after
600 iterations; "modal" falls below the barrier (0.30, 0.14 x after 100, 200), with one
segment 4.3x the mean length and tau = 116 carrying the path from vapor to droplet: the
free durations let the midpoint rule cross the barrier unseen.  The discretization
needs an arc-length constraint before the fluid's numbers mean anything.

    .venv/bin/python analysis/study_mam_fluid.py [images|modal] [rounds]     # ~1 min per round
"""

from __future__ import annotations

import os
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))

from conftest import tiny_scene  # noqa: E402

from pyworkflow.path import driver  # noqa: E402
from pyworkflow.path import mam as M  # noqa: E402
from pyworkflow.path.action import path_action  # noqa: E402
from pyworkflow.path.mam_fluid import FluidSystem  # noqa: E402
from pyworkflow.path.setup import setup  # noqa: E402


class Modal:
    """p - offset = B V U_lambda^-1 u: V the eigenvectors of R at A (dense), per mode an
    upper bidiagonal U with U^T U = T_kin / lambda + (lambda / m^2) T_avg over the
    interior images; the two null modes (uniform velocity) are kept at zero."""

    def __init__(self, tau, fs, P, V, lam, null, mbar):
        self.fs, self.V, self.null = fs, V, null
        n, d = fs.n, fs.d
        tot = P.reshape(len(P), n, d).sum(axis=1)
        self.offset = np.stack([fs.B @ np.broadcast_to(t / n, (n, d)) for t in tot]).reshape(len(P), -1)
        w = 1.0 / tau
        L = lam[None, :]
        D = (w[:-1] + w[1:])[:, None] / L + (L / mbar**2) * (0.25 * (tau[:-1] + tau[1:]))[:, None]
        O = (-w[1:-1])[:, None] / L + (L / mbar**2) * (0.25 * tau[1:-1])[:, None]
        self.l, self.s = np.zeros_like(D), np.zeros_like(O)
        self.l[0] = np.sqrt(D[0])
        for k in range(1, len(D)):
            self.s[k - 1] = O[k - 1] / self.l[k - 1]
            self.l[k] = np.sqrt(D[k] - self.s[k - 1] ** 2)

    def _cells(self, X):
        n, d = self.fs.n, self.fs.d
        return np.stack([self.fs.B @ x.reshape(n, d) for x in X]).reshape(len(X), -1)

    def to_p(self, U):
        Y = np.zeros_like(U)
        Y[-1] = U[-1] / self.l[-1]
        for k in range(len(U) - 2, -1, -1):
            Y[k] = (U[k] - self.s[k] * Y[k + 1]) / self.l[k]
        return self.offset + self._cells(Y @ self.V.T)

    def to_u(self, P):
        n, d = self.fs.n, self.fs.d
        X = np.stack([self.fs._Blu.solve((p - o).reshape(n, d)) for p, o in zip(P, self.offset)])
        Y = X.reshape(len(P), -1) @ self.V
        out = self.l * Y
        out[:-1] += self.s * Y[1:]
        return out

    def grad_u(self, G):
        n, d = self.fs.n, self.fs.d
        H = np.stack([self.fs.B.T @ g.reshape(n, d) for g in G]).reshape(len(G), -1) @ self.V
        H[:, self.null] = 0.0
        Y = np.zeros_like(H)
        Y[0] = H[0] / self.l[0]
        for k in range(1, len(H)):
            Y[k] = (H[k] - self.s[k - 1] * Y[k - 1]) / self.l[k]
        return Y


def main():
    which = sys.argv[1] if len(sys.argv) > 1 else "images"
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    K = 7
    sc = tiny_scene(images=K, engine='"array"')
    with tempfile.TemporaryDirectory() as tmp:
        st = driver.run_path(sc, os.path.join(tmp, "string.h5"), quiet=True)
    print(f"string: {st.iteration} iterations, barrier {st.barrier:.6f} (energy)")
    su = setup(sc)
    fs = FluidSystem(su.flow)
    fs.reference(st.mass[0])
    P0 = st.momentum.reshape(K, -1).copy()
    pa = path_action(su.flow, st.mass, st.momentum)
    tau = np.where(np.isfinite(pa.dt) & (pa.dt > 0), pa.dt, 1.0)
    path = M.Path(M.integrate_q(st.mass[0], P0, tau, fs), P0, tau)
    if which == "modal":
        lam, V = np.linalg.eigh(fs.friction_matrix(st.mass[0]).toarray())
        null = lam < 1e-9 * lam.max()
        lam = np.where(null, 1.0, lam)
        mbar = float(st.mass[0].mean())
        holder = [path]
        M.Preconditioner = lambda t, *a, **k: Modal(t, fs, holder[0].P[1:-1], V, lam, null, mbar)
    for r in range(rounds):
        if which == "modal":
            holder[0] = path
        res = M.minimize_action(path, fs, qB=st.mass[-1], rounds=1, inner=100, mu=100.0, exact=True)
        path = res.path
        print(f"{which}: {100 * (r + 1)} iterations, S {res.S:.6f} = {res.S / st.barrier:.4f} x barrier",
              flush=True)
    dS = M.segment_actions(path, fs)[0]
    X = np.hstack([path.Q, path.P])
    dl = np.linalg.norm(np.diff(X, axis=0), axis=1)
    fr = su.flow.forces(path.Q, path.P.reshape(K, -1, fs.d))
    H = fr.free_energy + su.flow.kinetic(path.Q, path.P.reshape(K, -1, fs.d))
    print("tau (time):", np.round(path.tau, 2))
    print("segment actions (energy):", np.round(dS, 4))
    print("segment length / mean:", np.round(dl / dl.mean(), 2))
    print("H - H_A (energy):", np.round(H - H[0], 4))
    su.close()


if __name__ == "__main__":
    main()
