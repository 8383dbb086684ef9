"""The fixed-position fields as a constrained stochastic system for
:mod:`pyworkflow.path.mam` (issue 22): q = the cell masses m (N,), p = the cell momenta P
(N, d) flattened to (N d,).

* mass equation (noise-free, linear): dm/dt = C P = -sum_b Q_b P_b (the remap's
  divergence, :mod:`pyworkflow.fixedpos.remap`);
* drift of the momenta: b_P(m, P) = B (F^C(m) [+ F^ext] - R(m) P/m) - sum_b Q_b (P v_b)
  (F^C replaced by F^mu = m Q^T dF_h/dm with path.force = "chemical"),
  the downhill flow of :class:`pyworkflow.fixedpos.flow.Flow` with s = +1 (the physical
  deterministic dynamics), written in JAX on the array engine's pair geometry
  (:func:`pyworkflow.arrays.model.image_function`, the engine's own explicit forces and
  friction), so that its vector-Jacobian products (JAX) are exact;
* noise: the pair noise on the particle momenta, covariance 2 kT R(m) dt, remapped by B:
  a(m) = B R(m) B^T (the normalization of :mod:`pyworkflow.path.action`: S in energy
  units, the rate S / kT).  a^- xi = B^-T R^+ B^-1 xi, R^+ by conjugate gradients
  preconditioned with one sparse factorization of R at a reference image (R assembled
  from the pairs, R x = -ff(v = x); one particle grounded, then the mean removed: R's
  null space is the uniform velocity).  The noise
  conserves the total momentum, so the momenta's gradient is projected on zero total per
  image (L-BFGS then keeps every image's total momentum).

The momenta are preconditioned per eigenmode of the friction matrix
(:class:`ModalPreconditioner`, :meth:`FluidSystem.preconditioner`): the images' tridiagonal
of :class:`pyworkflow.path.mam.Preconditioner` treats every direction of the momenta
alike, while the noise metric B R B^T spans the friction's spectrum (the kinetic term
weighs a mode by 1 / lambda, the friction's by lambda); measured on the tiny scene at
c = 0, 7 images (analysis/study_mam_fluid.py): 1.1202 x the barrier after 300 L-BFGS
iterations with the images' one, 1.0851 x (settled) with the per-mode one.

Needs the array engine (``path.engine = "array"``): F^C, mu and the friction as JAX
functions of the masses.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from pyworkflow.path.mam import Infeasible, Preconditioner, System

EXACT_MAX = 8000  # N d at most for the exact end condition (the dense C^+ of
# pyworkflow.path.mam.Problem.unpack_exact, (N d) x N doubles); above it the Lagrangian
MODAL_MAX = 6400  # N d at most for the per-mode preconditioner: its dense eigenvectors of
# R take (N d)^2 doubles (328 MB at the limit); above it the images' tridiagonal one


class ModalPreconditioner:
    """The change of variables u <-> p of the interior momenta for one round of
    :func:`pyworkflow.path.mam.minimize_action`, per eigenmode of the friction matrix.

    Coordinates: the particle-noise coordinates x_k = B^-1 (p_k - o_k) of image k
    (B the remap, per component; o_k = B of the uniform velocity carrying image k's total
    momentum), and y_k = V^T x_k with R(m_ref) = V diag(lambda) V^T (dense, N d modes;
    the d null modes, uniform velocity, are frozen: they carry the total momentum, which
    the noise conserves).  Per mode j the quadratic model of the action's Hessian over
    the interior images k = 1 .. K-2 (end variations zero),

        y^T H_j y = sum_k (y_{k+1} - y_k)^2 / (lambda_j tau_k)
                    + (lambda_j / mbar^2) tau_k ((y_k + y_{k+1}) / 2)^2,

    i.e. in the momenta the kinetic term |dp|^2_a / tau (a = B R B^T) plus the friction
    term tau |B R v|^2_a with v = x / mbar (the cross term telescopes), is tridiagonal;
    u = U_j y with U_j upper bidiagonal, U_j^T U_j = H_j (Cholesky).  So
    |delta u|^2 = sum_k [|delta x_{k+1} - delta x_k|^2_{R^+} / tau_k
    + (tau_k / mbar^2) |(delta x_k + delta x_{k+1}) / 2|^2_R] (tests/test_mam_fluid.py).

    Shapes: ``tau`` (K-1,) durations (time); ``P`` (K-2, N d) the round's interior
    momenta (momentum; only their totals are used, the offsets o_k); ``lam`` (N d,)
    eigenvalues of R (friction, mass / time; null modes replaced by 1) and ``V`` (N d,
    N d) eigenvectors (columns); ``null`` (N d,) bool; ``mbar`` the mean cell mass at the
    reference (mass).  u (K-2, N d) has units sqrt(energy)."""

    def __init__(self, fs, tau, P, lam, V, null, mbar):
        self.fs, self.V, self.null = fs, V, null
        n, d = fs.n, fs.d
        tau = np.asarray(tau, dtype=float)
        tot = P.reshape(len(P), n, d).sum(axis=1)
        self.offset = np.stack([fs.B @ np.broadcast_to(t / n, (n, d)) for t in tot]).reshape(len(P), -1)
        w = 1.0 / tau
        L = lam[None, :]
        # H_j: diagonal D (K-2, N d) and super-diagonal O (K-3, N d)
        D = (w[:-1] + w[1:])[:, None] / L + (L / mbar**2) * (0.25 * (tau[:-1] + tau[1:]))[:, None]
        O = (-w[1:-1])[:, None] / L + (L / mbar**2) * (0.25 * tau[1:-1])[:, None]
        self.l, self.s = np.zeros_like(D), np.zeros_like(O)  # U: diagonal l, super-diagonal s
        self.l[0] = np.sqrt(D[0])
        for k in range(1, len(D)):
            self.s[k - 1] = O[k - 1] / self.l[k - 1]
            self.l[k] = np.sqrt(D[k] - self.s[k - 1] ** 2)

    def _cells(self, X):
        """B x per row (K-2, N d) -> (K-2, N d)."""
        n, d = self.fs.n, self.fs.d
        return np.stack([self.fs.B @ x.reshape(n, d) for x in X]).reshape(len(X), -1)

    def to_p(self, U):
        """p = o + B V U^-1 u, (K-2, N d) -> (K-2, N d)."""
        Y = np.zeros_like(U)
        Y[-1] = U[-1] / self.l[-1]
        for k in range(len(U) - 2, -1, -1):
            Y[k] = (U[k] - self.s[k] * Y[k + 1]) / self.l[k]
        return self.offset + self._cells(Y @ self.V.T)

    def to_u(self, P):
        """u = U V^T B^-1 (p - o), (K-2, N d) -> (K-2, N d)."""
        n, d = self.fs.n, self.fs.d
        X = np.stack([self.fs._Blu.solve(np.ascontiguousarray((p - o).reshape(n, d)))
                      for p, o in zip(P, self.offset)])
        Y = X.reshape(len(P), -1) @ self.V
        out = self.l * Y
        out[:-1] += self.s * Y[1:]
        return out

    def grad_u(self, G):
        """d/du of a function whose gradient in p is G (K-2, N d): U^-T V^T B^T G, the
        null modes' entries zero (the totals stay)."""
        n, d = self.fs.n, self.fs.d
        H = np.stack([self.fs.B.T @ g.reshape(n, d) for g in G]).reshape(len(G), -1) @ self.V
        H[:, self.null] = 0.0
        Y = np.zeros_like(H)
        Y[0] = H[0] / self.l[0]
        for k in range(1, len(H)):
            Y[k] = (H[k] - self.s[k - 1] * Y[k - 1]) / self.l[k]
        return Y


class FluidSystem(System):
    """The fields of ``flow`` (a :class:`pyworkflow.fixedpos.flow.Flow` whose engine is a
    :class:`pyworkflow.arrays.engine.ArrayEngine`) as a :class:`System`."""

    def __init__(self, flow, modal: bool = True):
        import jax
        import jax.numpy as jnp
        from jax.experimental import sparse as jsp

        from pyworkflow.arrays.model import friction_functions, image_function, kernel_functions

        eng = flow.engine
        if not hasattr(eng, "_geom"):
            raise ValueError("the minimum action method on the fluid needs path.engine = \"array\"")
        g = flow.g
        self.n, self.d = g.n, g.dim
        n, d = self.n, self.d
        ph = eng.physics
        if ph.eta is None:
            raise ValueError("the minimum action method needs friction (fluid.eta): the noise is the friction's")
        I, J, DX, W, G1 = eng._geom[:5]
        self._I, self._J = np.asarray(I), np.asarray(J)
        self._dx = np.asarray(DX)
        eps = float(eng._eps)
        self.B = g.B.tocsc()
        self.Q = [Qa.tocsr() for Qa in g.Q]
        self._Blu = spla.splu(self.B)
        self._BTlu = spla.splu(self.B.T.tocsc())
        Bj = jsp.BCOO.from_scipy_sparse(g.B.tocoo())
        Qj = [jsp.BCOO.from_scipy_sparse(Qa.tocoo()) for Qa in g.Q]
        QTj = [jsp.BCOO.from_scipy_sparse(Qa.T.tocoo()) for Qa in g.Q]
        chemical = flow.chemical
        acc = None if eng.forcing is None else jnp.asarray(eng._acc)
        one = image_function(ph, n)  # the engine's explicit forces of one image
        geom = tuple(jnp.asarray(a) for a in eng._geom)
        seg = jax.ops.segment_sum
        w0 = kernel_functions(ph.dim, ph.sigma, ph.cutoff, ph.tapered)[3]
        Ij, Jj, DXj, Wj, G1j = (jnp.asarray(a) for a in (I, J, DX, W, G1))
        pair_gamma, pair_force = friction_functions(ph, n)  # the engine's own friction

        def gamma(m):
            rho = m * w0 + seg(m[Jj] * Wj, Ij, n, indices_are_sorted=True) + seg(m[Ij] * Wj, Jj, n)
            return pair_gamma(m, rho, Ij, Jj, G1j)

        def friction(m, v):  # -R(m) v, (n, d)
            return pair_force(gamma(m), v, Ij, Jj, DXj)

        def drift(m, p):  # b_P (n d,)
            P = p.reshape(n, d)
            _, fc, ff, mu, _ = one(m, P, *geom, eps)
            if chemical:  # F^mu = m Q^T mu (pyworkflow.fixedpos.flow.Flow.chemical_force)
                fc = m[:, None] * jnp.stack([QTj[a] @ mu for a in range(d)], axis=1)
            if acc is not None:
                fc = fc + m[:, None] * acc
            v = P / m[:, None]
            f = fc + ff
            out = jnp.stack([Bj @ f[:, a] for a in range(d)], axis=1)
            for b in range(d):
                out = out - jnp.stack([Qj[b] @ (P[:, a] * v[:, b]) for a in range(d)], axis=1)
            return out.reshape(-1)

        def power(m, u):  # u^T R(m) u
            return -jnp.sum(u * friction(m, u))

        self._drift = jax.jit(jax.vmap(drift))
        self._vjp = jax.jit(jax.vmap(lambda m, p, w: jax.vjp(drift, m, p)[1](w)))
        self._qgrad = jax.jit(jax.vmap(jax.grad(power, argnums=0)))
        self._gamma = jax.jit(gamma)
        self._friction = jax.jit(jax.vmap(friction))
        self._ref = None
        self.modal = bool(modal)  # the per-mode preconditioner (:meth:`preconditioner`)
        self.evaluations = 0

    # -- the mass equation -------------------------------------------------------
    def C(self, P):
        K = len(P)
        Pr = P.reshape(K, self.n, self.d)
        return -sum((self.Q[b] @ Pr[:, :, b].T).T for b in range(self.d))

    def CT(self, Y):
        return -np.stack([(self.Q[b].T @ Y.T).T for b in range(self.d)], axis=2).reshape(len(Y), -1)

    # -- drift -------------------------------------------------------------------
    def f(self, Q, P):
        if not np.all(Q > 0):
            raise Infeasible("a cell mass of the path is not positive")
        self.evaluations += len(Q)
        out = np.asarray(self._drift(Q, P))
        if not np.all(np.isfinite(out)):
            raise Infeasible("the drift is not finite (a density not positive)")
        return out

    def f_vjp(self, Q, P, W):
        gm, gp = self._vjp(Q, P, W)
        return np.asarray(gm), np.asarray(gp)

    def _C_pinv(self, npp):
        """The pseudo-inverse of C on momenta of zero total (dense: small scenes; the
        exact end condition of :meth:`pyworkflow.path.mam.Problem.unpack_exact`)."""
        if getattr(self, "_Cp", None) is None:
            if npp > EXACT_MAX:
                raise ValueError(f"the exact end condition needs a dense C^+ of {npp} momenta: "
                                 f"use the augmented Lagrangian (exact=False)")
            Cz = self.C(self.project_p(np.eye(npp))).T  # C on zero-total momenta, (N, N d)
            self._Cp = np.linalg.pinv(Cz)
        return self._Cp

    def project_p(self, G):
        """G (K, N d) with each image's total momentum component removed."""
        Gr = G.reshape(len(G), self.n, self.d)
        return (Gr - Gr.mean(axis=1, keepdims=True)).reshape(len(G), -1)

    # -- metric ------------------------------------------------------------------
    def friction_matrix(self, m):
        """R(m) (N d x N d, sparse) with R v = -ff(v): per pair gamma (I + beta e e^T)
        on the (i, i), (j, j) blocks and minus it on (i, j), (j, i)."""
        n, d = self.n, self.d
        gam = np.asarray(self._gamma(m))
        e = self._dx / np.linalg.norm(self._dx, axis=1)[:, None]
        T = gam[:, None, None] * (np.eye(d)[None] + (d + 2.0) * e[:, :, None] * e[:, None, :])
        a, b = np.meshgrid(np.arange(d), np.arange(d), indexing="ij")
        rows, cols, vals = [], [], []
        for (r, c, s) in ((self._I, self._I, 1.0), (self._J, self._J, 1.0),
                          (self._I, self._J, -1.0), (self._J, self._I, -1.0)):
            rows.append((r[:, None, None] * d + a[None]).ravel())
            cols.append((c[:, None, None] * d + b[None]).ravel())
            vals.append(s * T.ravel())
        return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(n * d, n * d))

    def reference(self, m):
        """Factorize R(m) (one particle grounded): the preconditioner of every later
        solve (R depends on the masses only through gamma ~ m_i m_j / (rho_i rho_j) and
        eta(rho): measured 7 % between a vapor and a droplet image of shear-2d).  The
        masses m (N,) are also the reference of :meth:`modes`."""
        d = self.d
        self._ref_mass = np.array(m, dtype=float)
        self._modes = None
        self._ref = spla.splu(self.friction_matrix(m)[d:, d:].tocsc(), permc_spec="MMD_AT_PLUS_A",
                              options=dict(SymmetricMode=True))

    def modes(self):
        """The eigen-decomposition of R at the reference masses (:meth:`reference`):
        (lam (N d,) with the null modes set to 1, V (N d, N d), null (N d,) bool, mbar the
        mean reference cell mass), computed once (dense, N d <= MODAL_MAX)."""
        if getattr(self, "_modes", None) is None:
            m = self._ref_mass
            lam, V = np.linalg.eigh(self.friction_matrix(m).toarray())
            null = lam < 1e-9 * lam.max()
            self._modes = (np.where(null, 1.0, lam), V, null, float(m.mean()))
        return self._modes

    def preconditioner(self, path):
        """The change of variables of the momenta for a round starting at ``path``:
        :class:`ModalPreconditioner` (N d <= MODAL_MAX, the reference made by
        :meth:`reference` or at the path's first image), else the images' tridiagonal
        :class:`pyworkflow.path.mam.Preconditioner` (``modal = False`` forces it)."""
        if not self.modal or self.n * self.d > MODAL_MAX:
            return Preconditioner(path.tau)
        if getattr(self, "_ref", None) is None:
            self.reference(path.Q[0])
        lam, V, null, mbar = self.modes()
        return ModalPreconditioner(self, path.tau, path.P[1:-1], lam, V, null, mbar)

    def _precondition(self, X):
        """The reference R^+ applied to each row of X (K, N d), rows of zero total."""
        n, d = self.n, self.d
        Y = np.zeros_like(X)
        for k in range(len(X)):
            Y[k, d:] = self._ref.solve(X[k, d:])
        return self.project_p(Y)

    def _apply_R(self, Q, X):
        """R(q_k) x_k for each row (velocities (K, N d) -> forces), batched in JAX."""
        K = len(Q)
        return -np.asarray(self._friction(Q, X.reshape(K, self.n, self.d))).reshape(K, -1)

    def solve(self, Q, Xi, rtol: float = 1e-10, maxiter: int = 200):
        """a(q)^- xi = B^-T R^+ B^-1 xi per row, R^+ by conjugate gradients preconditioned
        with the reference factorization (:meth:`reference`, made at the first call),
        all rows together; relative residual ``rtol``."""
        n, d = self.n, self.d
        if getattr(self, "_ref", None) is None:
            self.reference(Q[0])
        K = len(Q)
        Xp = np.stack([self._Blu.solve(Xi[k].reshape(n, d)) for k in range(K)]).reshape(K, -1)
        Xp = self.project_p(Xp)  # the particle noise B^-1 xi, on zero total
        bn = np.maximum(np.linalg.norm(Xp, axis=1), 1e-300)
        Y = self._precondition(Xp)
        Rr = Xp - self._apply_R(Q, Y)
        Z = self._precondition(Rr)
        D = Z.copy()
        rz = np.einsum("ki,ki->k", Rr, Z)
        for it in range(maxiter):
            act = np.linalg.norm(Rr, axis=1) > rtol * bn  # rows still iterating
            if not np.any(act):
                break
            AD = np.zeros_like(D)
            AD[act] = self._apply_R(Q[act], D[act])
            dad = np.einsum("ki,ki->k", D, AD)
            alpha = np.where(act, rz / np.where(act, dad, 1.0), 0.0)
            Y += alpha[:, None] * D
            Rr -= alpha[:, None] * AD
            Z = self._precondition(Rr)
            rz_new = np.einsum("ki,ki->k", Rr, Z)
            D = np.where(act[:, None], Z + (rz_new / np.where(act, rz, 1.0))[:, None] * D, D)
            rz = np.where(act, rz_new, rz)
        else:
            worst = float(np.max(np.linalg.norm(Rr, axis=1) / bn))
            raise Infeasible(f"CG for the noise metric did not reach {rtol} in {maxiter} "
                             f"iterations (relative residual {worst:.1e})")
        self.cg_iterations = it
        Y = self.project_p(Y).reshape(K, n, d)  # R^+ B^-1 xi
        return np.stack([self._BTlu.solve(Y[k]).ravel() for k in range(K)])

    def quad_grad(self, Q, Y):
        """d/dm (Y^T a(m) Y) = d/dm (u^T R(m) u), u = B^T Y, by autodiff of the friction's
        power (the multiplicative noise: R depends on the masses), (K, N)."""
        U = np.stack([self.B.T @ Y[k].reshape(self.n, self.d) for k in range(len(Y))])
        return np.asarray(self._qgrad(Q, U))
