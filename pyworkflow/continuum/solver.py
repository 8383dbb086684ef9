"""Continuum reference: the mass-constrained critical points of the continuum free energy

    F[rho] = int_Omega f(rho) + (kappa/2) |grad rho|^2 dx,   int_Omega rho dx = rho_mean |Omega|,

on the scene's periodic box, discretized pseudo-spectrally (FFT) on a uniform grid.
It is what the particle barrier converges to as the spacing goes to zero with
sigma/spacing fixed (DESIGN.md §3, "Cross-check").

Discretization.  A grid of n_a points per axis (spacing h_a, cell volume dV), rho the
grid values; the Laplacian is spectral (-|k|^2 in Fourier space), and

    F_N(rho) = dV sum_x [ f(rho_x) + (kappa/2) rho_x (-Lap rho)_x ],
    dF_N/drho_x = dV mu_x,   mu = f'(rho) - kappa Lap rho,

exactly (the gradient of the discrete energy, not a separate discretization).  Both are
spectrally accurate for smooth periodic fields: the error falls like exp(-c w/h) with
the interface width w.  The mass constraint mean(rho) = rho_mean is kept by projection:
the constrained gradient is mu - mean(mu) (the chemical potential lambda = mean(mu) is
the Lagrange multiplier), the constrained Hessian is P (f''(rho) - kappa Lap) P on the
zero-mean subspace.

Critical points (all at fixed mass):

* uniform state rho = rho_mean: F = |Omega| f(rho_mean), Hessian f'' + kappa k^2;
* droplet minimum: a tanh droplet of the mass-balance radius relaxed by the
  semi-implicit gradient flow (:meth:`Solver.flow`: the stiff kappa Lap term implicit
  in Fourier space, stabilized by S(rho^{n+1} - rho^n) with S = max f''/2 over the
  densities involved, unconditionally stable, mass-conserving), then Newton-Krylov;
* critical nucleus: a climbing string (:meth:`Solver.string`, simplified string method
  with the same semi-implicit step, equal-arc-length reparametrization in the L2 metric,
  then a climbing image) between the uniform state and the droplet, polished by
  Newton-Krylov (:meth:`Solver.newton`: GMRES on the exact Jacobian-vector product
  P (f'' v - kappa Lap v), preconditioned by (S + kappa k^2)^-1, the translation modes
  grad rho deflated so that the singular directions do not move the nucleus).

Hessian index (:meth:`Solver.hessian_index`): Lanczos (ARPACK ``eigsh``) on a
``LinearOperator`` for the constrained Hessian with the constant mode and the d
translation modes d rho/dx_a projected out.  The count of negative eigenvalues uses the
congruent operator T^-1 H T^-1 with T = (c + kappa k^2)^(1/2) (same inertia by
Sylvester's law, bounded spectrum, fast Lanczos); the eigenvalues themselves are those
of H (L2 metric, energy/mass^2 * length^d), refined by Lanczos from the congruent
eigenvectors.

The barrier comparable with the particle path's is F_saddle - F_uniform for the same
box, fluid and mean density; the droplet's depth F_droplet - F_uniform (``droplet_depth``)
and the reverse barrier F_saddle - F_droplet (``reverse_barrier``, the droplet's
evaporation) are the limits of the path's H_B - H_A and H_TS - H_B.  :func:`reference`
does everything for a scene and returns a JSON-ready dict; ``python -m pyworkflow
continuum SCENE.toml -o OUT.json`` writes it.  Closed-form checks: :func:`slab` (flat
interface, F = 2 gamma |cross-section|), :func:`cnt_barrier` (sharp-interface classical
nucleation theory in the closed box, the large-radius limit).

Units: lj (reduced), as the scenes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as sla

from pyworkflow.errors import ContinuumError, NoDroplet, UserError  # noqa: F401 (re-exported)
from pyworkflow.physics.shapes import ball_radius, mass_balance_radius


def fft_size(n: int) -> int:
    """Smallest even integer >= n whose prime factors are 2, 3, 5 (fast FFTs)."""
    n = max(2, int(math.ceil(n)))
    while True:
        if n % 2 == 0:
            m = n
            for p in (2, 3, 5):
                while m % p == 0:
                    m //= p
            if m == 1:
                return n
        n += 1


@dataclass
class Grid:
    """Uniform periodic grid: ``box`` lengths (d,), ``shape`` points per axis."""

    box: tuple
    shape: tuple

    def __post_init__(self):
        self.box = tuple(float(L) for L in self.box)
        self.shape = tuple(int(n) for n in self.shape)
        if len(self.box) != len(self.shape):
            raise ValueError("box and shape need the same length")
        self.dim = len(self.box)
        self.h = np.array(self.box) / np.array(self.shape)
        self.dV = float(np.prod(self.h))
        self.volume = float(np.prod(self.box))
        self.size = int(np.prod(self.shape))
        ks = []
        for a, (L, n) in enumerate(zip(self.box, self.shape)):
            k = 2 * np.pi * (np.fft.rfftfreq(n, L / n) if a == self.dim - 1 else np.fft.fftfreq(n, L / n))
            sh = [1] * self.dim
            sh[a] = len(k)
            ks.append(k.reshape(sh))
        self.k = ks  # wave vectors per axis, broadcastable on the rfftn grid
        self.k2 = sum(k * k for k in ks)
        # first derivatives: the Nyquist mode of an even axis has no odd part
        self.kd = []
        for a, n in enumerate(self.shape):
            k = ks[a].copy()
            if n % 2 == 0 and a != self.dim - 1:
                k.reshape(-1)[n // 2] = 0.0
            elif n % 2 == 0:
                k.reshape(-1)[-1] = 0.0
            self.kd.append(k)

    def points(self):
        """Grid point coordinates, list of d arrays of ``shape``."""
        axes = [np.arange(n) * h for n, h in zip(self.shape, self.h)]
        return np.meshgrid(*axes, indexing="ij")

    def fft(self, u):
        return np.fft.rfftn(u, axes=tuple(range(-self.dim, 0)))

    def ifft(self, U):
        return np.fft.irfftn(U, s=self.shape, axes=tuple(range(-self.dim, 0)))

    def laplacian(self, u):
        return self.ifft(-self.k2 * self.fft(u))

    def gradient(self, u):
        U = self.fft(u)
        return [self.ifft(1j * k * U) for k in self.kd]

    def mean(self, u):
        """Mean over the grid axes (the last d axes)."""
        return u.mean(axis=tuple(range(-self.dim, 0)), keepdims=True)

    def integrate(self, u):
        return u.sum(axis=tuple(range(-self.dim, 0))) * self.dV

    def resample(self, u, shape, offset=None):
        """Trigonometric interpolation of grid values ``u`` onto the uniform grid of
        ``shape`` with points offset + i L/n (default offset 0), the modes both grids
        hold (the Nyquist modes dropped).  Exact for band-limited fields."""
        shape = tuple(int(n) for n in shape)
        U = np.fft.fftn(u)
        out = np.zeros(shape, dtype=complex)
        sl_in, sl_out = [], []
        for n_in, n_out in zip(self.shape, shape):
            m = (min(n_in, n_out) - 1) // 2  # modes -m .. m
            sl_in.append(np.r_[0:m + 1, n_in - m:n_in])
            sl_out.append(np.r_[0:m + 1, n_out - m:n_out])
        out[np.ix_(*sl_out)] = U[np.ix_(*sl_in)] * (np.prod(shape) / self.size)
        if offset is not None:
            for a, (L, n) in enumerate(zip(self.box, shape)):
                k = 2 * np.pi * np.fft.fftfreq(n, L / n)
                sh = [1] * self.dim
                sh[a] = n
                out *= np.exp(1j * k * float(offset[a])).reshape(sh)
        return np.real(np.fft.ifftn(out))


class Functional:
    """F_N(rho) of the pseudo-spectral grid for a free-energy ``model``
    (:mod:`pyworkflow.physics.models`) and gradient coefficient ``kappa``; ``potential``
    (grid shape, energy/mass, optional): an external field V adding int rho V (the mirror
    wall's wetting potential, :func:`pyworkflow.continuum.wall.wall_reference`)."""

    def __init__(self, model, kappa: float, grid: Grid, potential=None):
        self.model, self.kappa, self.grid = model, float(kappa), grid
        self.V = None if potential is None else np.asarray(potential, dtype=float)

    def energy(self, rho):
        """F_N (energy); rho of shape ``grid.shape`` or (K, *shape) -> float or (K,)."""
        g = self.grid
        e = self.model.f(rho) - 0.5 * self.kappa * rho * g.laplacian(rho)
        if self.V is not None:
            e = e + rho * self.V
        return g.integrate(e)

    def mu(self, rho):
        """Functional derivative f'(rho) - kappa Lap rho (+ V) (energy/mass)."""
        m = self.model.df(rho) - self.kappa * self.grid.laplacian(rho)
        return m if self.V is None else m + self.V

    def gradient(self, rho):
        """dF_N/drho_x = dV mu_x (energy/density)."""
        return self.grid.dV * self.mu(rho)

    def residual(self, rho):
        """Constrained gradient mu - mean(mu) (energy/mass)."""
        m = self.mu(rho)
        return m - self.grid.mean(m)

    def hess_vec(self, rho, v):
        """(f''(rho) - kappa Lap) v: the Hessian of F_N / dV in the L2 metric."""
        return self.model.d2f(rho) * v - self.kappa * self.grid.laplacian(v)


@dataclass
class NewtonResult:
    rho: np.ndarray
    residual: float  # max |mu - mean(mu)| at the end (energy/mass)
    residual0: float
    iterations: int
    krylov: int  # Jacobian-vector products
    converged: bool
    history: list = field(default_factory=list)


@dataclass
class StringResult:
    images: np.ndarray  # (K, *shape)
    energy: np.ndarray  # (K,)
    iterations: int
    change: float  # last max |d rho / dt| over the images (density/time)
    climbing: int  # index of the climbing image (-1: none)
    converged: bool


class Solver:
    """Critical points of F_N at mean density ``rho_mean``.  ``potential``: an external
    field (:class:`Functional`); ``mirror_axis``: the fields are even in that axis
    (rho(-y) = rho(y) on the periodic grid, so also about y = L/2: two mirror planes, the
    walls of :func:`pyworkflow.continuum.wall.wall_reference`); every state is kept in
    the even subspace, that axis has no translation mode, and the Hessian index counts
    the even modes only."""

    def __init__(self, model, kappa, grid: Grid, rho_mean: float, potential=None, mirror_axis=None):
        self.F = Functional(model, kappa, grid, potential)
        self.mirror_axis = mirror_axis
        self.model, self.kappa, self.grid = model, float(kappa), grid
        self.rho_mean = float(rho_mean)
        rv, rl = model.binodal()
        r = np.linspace(min(rv, rho_mean) - 0.1 * (rl - rv), rl + 0.1 * (rl - rv), 400)
        lo, hi = model.domain
        r = r[(r > lo) & (r < hi)]
        self.S = max(0.5 * float(np.max(model.d2f(r))), 1e-12)  # stabilization
        self.fdd_max = float(np.max(np.abs(model.d2f(r))))

    # -- states ---------------------------------------------------------------
    def uniform(self):
        return np.full(self.grid.shape, self.rho_mean)

    def project_mass(self, rho):
        return self.even(rho - self.grid.mean(rho) + self.rho_mean)

    def even(self, u):
        """The even part of grid values in ``mirror_axis`` (u itself without one):
        (u(y) + u(-y)) / 2, index j -> -j mod n on the grid's last axes."""
        if self.mirror_axis is None:
            return u
        ax = u.ndim - self.grid.dim + self.mirror_axis
        return 0.5 * (u + np.roll(np.flip(u, axis=ax), 1, axis=ax))

    def tanh_droplet(self, radius, centre=None):
        """A tanh droplet of ``radius`` (liquid rho_l in vapor rho_v, interface
        half-width of the model), shifted to the mean density."""
        g = self.grid
        rv, rl = self.model.binodal()
        w = self.model.width(self.kappa)
        c = np.array(g.box) / 2 if centre is None else np.asarray(centre, float)
        X = g.points()
        r2 = 0.0
        for a in range(g.dim):
            dx = X[a] - c[a]
            dx -= g.box[a] * np.round(dx / g.box[a])
            r2 = r2 + dx * dx
        rho = 0.5 * (rl + rv) - 0.5 * (rl - rv) * np.tanh((np.sqrt(r2) - radius) / w)
        return self.project_mass(rho)

    def mass_balance_radius(self):
        rv, rl = self.model.binodal()
        return mass_balance_radius(self.rho_mean, rv, rl, self.grid.volume, self.grid.dim)

    # -- semi-implicit gradient flow ----------------------------------------------
    def si_step(self, rho, dt, extra=None):
        """One step of the mass-conserving L2 gradient flow rho_t = -(mu - mean mu):
        (1 + dt (S + kappa k^2)) rho^+ = rho + dt (S rho - f'(rho) + extra), the k = 0
        mode of f' dropped.  ``extra``: an explicit additional force (climbing)."""
        g = self.grid
        force = self.model.df(rho)
        if self.F.V is not None:
            force = force + self.F.V
        if extra is not None:
            force = force - extra
        force = force - g.mean(force)  # mass conservation: no k = 0 part
        R = g.fft(rho + dt * (self.S * rho - force))
        return self.even(g.ifft(R / (1.0 + dt * (self.S + self.kappa * g.k2))))

    def flow(self, rho, dt=None, tol=1e-6, max_iter=20000):
        """Relax by the semi-implicit flow until max|mu - mean mu| <= tol * scale
        (scale: max|f'| on the binodal interval).  Returns (rho, info)."""
        dt = 4.0 / self.S if dt is None else dt
        scale = self._mu_scale()
        for it in range(max_iter):
            r = float(np.max(np.abs(self.F.residual(rho))))
            if r <= tol * scale:
                break
            rho = self.si_step(rho, dt)
        return rho, dict(iterations=it, residual=r)

    def _mu_scale(self):
        rv, rl = self.model.binodal()
        r = np.linspace(rv, rl, 101)
        return max(float(np.max(np.abs(self.model.df(r) - self.model.df(rv)))), 1e-300)

    # -- Newton-Krylov --------------------------------------------------------
    def translation_modes(self, rho):
        """Orthonormal (Euclidean on the grid) basis of d rho / dx_a, a = 1..d,
        (d, size); the constant mode is not included (they have zero mean)."""
        out = []
        for a, t in enumerate(self.grid.gradient(rho)):
            if a == self.mirror_axis:  # the walls fix the position along their normal
                continue
            t = t.ravel().copy()
            for q in out:
                t -= q * (q @ t)
            n = np.linalg.norm(t)
            if n > 1e-8 * math.sqrt(t.size) * max(1.0, float(np.abs(rho).max())):
                out.append(t / n)
        return np.array(out) if out else np.zeros((0, self.grid.size))

    def newton(self, rho, tol=1e-10, max_iter=30, deflate=True, krylov_tol=1e-3):
        """Newton-Krylov for mu(rho) - mean(mu) = 0 at fixed mass, from ``rho``.
        Converges to the nearby critical point whatever its index.  ``tol``: max|R|
        relative to the model's mu scale.  Returns a :class:`NewtonResult`."""
        g, F = self.grid, self.F
        rho = self.project_mass(np.array(rho, dtype=float))
        shape, n = g.shape, g.size
        scale = self._mu_scale()
        R = F.residual(rho)
        r0 = r = float(np.max(np.abs(R)))
        hist = [r]
        kry = [0]
        pre = 1.0 / (self.S + self.kappa * g.k2)
        pre[(0,) * g.dim] = 0.0
        it = 0
        converged = r <= tol * scale
        while not converged and it < max_iter:
            it += 1
            T = self.translation_modes(rho) if deflate else np.zeros((0, n))
            d2 = self.model.d2f(rho)
            alpha = self.S + self.fdd_max

            def jv(v):
                kry[0] += 1
                v = v.reshape(shape)
                v = v - g.mean(v)
                y = d2 * v - self.kappa * g.laplacian(v)
                y = (y - g.mean(y)).ravel()
                if len(T):
                    y += alpha * (T.T @ (T @ v.ravel()))
                return y

            def mv(v):
                v = v.reshape(shape)
                return g.ifft(pre * g.fft(v)).ravel()

            A = sla.LinearOperator((n, n), matvec=jv, dtype=float)
            M = sla.LinearOperator((n, n), matvec=mv, dtype=float)
            b = -R.ravel()
            if len(T):
                b -= T.T @ (T @ b)
            dx, _ = sla.gmres(A, b, rtol=krylov_tol, atol=0.0, restart=60, maxiter=20, M=M)
            dx = self.even(dx.reshape(shape))
            dx -= g.mean(dx)
            lam = 1.0
            for _ in range(30):
                trial = rho + lam * dx
                lo, hi = self.model.domain
                if np.all(trial > lo) and np.all(trial < hi):
                    Rt = F.residual(trial)
                    rt = float(np.max(np.abs(Rt)))
                    if np.isfinite(rt) and rt < (1 - 1e-4 * lam) * r or rt <= tol * scale:
                        break
                lam *= 0.5
            else:
                break  # no decrease along the Newton direction
            rho, R, r = trial, Rt, rt
            hist.append(r)
            converged = r <= tol * scale
        return NewtonResult(rho, r, r0, it, kry[0], converged, hist)

    # -- string ---------------------------------------------------------------
    def _reparam(self, imgs):
        """Equal arc length (L2 on the grid), linear interpolation; endpoints kept."""
        K = len(imgs)
        flat = imgs.reshape(K, -1)
        ds = np.sqrt(np.sum(np.diff(flat, axis=0) ** 2, axis=1))
        s = np.r_[0.0, np.cumsum(ds)]
        if s[-1] <= 0:
            return imgs
        t = np.linspace(0.0, s[-1], K)
        j = np.clip(np.searchsorted(s, t, side="right") - 1, 0, K - 2)
        a = ((t - s[j]) / np.where(ds[j] > 0, ds[j], 1.0))[:, None]
        out = (1 - a) * flat[j] + a * flat[j + 1]
        out[0], out[-1] = flat[0], flat[-1]
        return out.reshape(imgs.shape)

    def string(self, rho_a, rho_b, images=16, dt=None, tol=1e-5, max_iter=5000, climb=True,
               climb_below=1e-2):
        """Climbing string between two minima ``rho_a``, ``rho_b`` (kept fixed).
        Stops when the largest image change per unit time, relative to the first one,
        is below ``tol``.  Returns a :class:`StringResult`."""
        dt = 2.0 / self.S if dt is None else dt
        K = int(images)
        a = np.linspace(0, 1, K).reshape((K,) + (1,) * self.grid.dim)
        imgs = (1 - a) * rho_a[None] + a * rho_b[None]
        c = -1
        ch0 = None
        ch = np.inf
        conv = False
        for it in range(1, max_iter + 1):
            new = imgs.copy()
            for i in range(1, K - 1):
                if i == c:
                    tau = imgs[c + 1] - imgs[c - 1]
                    tau /= np.linalg.norm(tau)
                    gr = self.F.residual(imgs[c])
                    new[c] = self.si_step(imgs[c], dt, extra=2.0 * np.sum(gr * tau) * tau)
                else:
                    new[i] = self.si_step(imgs[i], dt)
            if c > 0:
                new[: c + 1] = self._reparam(new[: c + 1])
                new[c:] = self._reparam(new[c:])
            else:
                new = self._reparam(new)
            ch = float(np.max(np.abs(new - imgs))) / dt
            imgs = new
            if ch0 is None:
                ch0 = ch
            if climb and c < 0 and ch < climb_below * ch0:
                E = self.F.energy(imgs)
                c = int(np.argmax(E[1:-1])) + 1
            if ch < tol * ch0 and (c > 0 or not climb):
                conv = True
                break
        return StringResult(imgs, self.F.energy(imgs), it, ch, c, conv)

    # -- Hessian ---------------------------------------------------------------
    def hessian_index(self, rho, k=4, remove_translations=True):
        """Negative eigenvalues of the constrained Hessian at ``rho`` with the constant
        and translation modes removed.  Returns dict(count, eigenvalues (the k lowest of
        H, L2 metric), congruent (the k lowest of T^-1 H T^-1), translations (their
        number), translation_rayleigh (H in the translation directions, ~0))."""
        g = self.grid
        n = g.size
        shape = g.shape
        d2 = self.model.d2f(rho)
        T = self.translation_modes(rho) if remove_translations else np.zeros((0, n))
        c = self.fdd_max + 1e-12
        tmul = np.sqrt(c + self.kappa * g.k2)

        def H(v):
            v = v.reshape(shape)
            return d2 * v - self.kappa * g.laplacian(v)

        def Tinv(v):
            return g.ifft(g.fft(v.reshape(shape)) / tmul)

        # congruent operator on y, with y orthogonal to 1 and T^-1 t_a removed
        Q = [np.full(n, 1.0 / math.sqrt(n))]
        for t in T:
            q = Tinv(t).ravel()
            for p in Q:
                q = q - p * (p @ q)
            Q.append(q / np.linalg.norm(q))
        Q = np.array(Q)
        big = 10.0

        def ev(v):
            return self.even(np.reshape(v, shape)).ravel()

        def proj(v, Q):
            return v - Q.T @ (Q @ v)

        def bvec(y):
            y = np.ravel(y)
            ye = ev(y)
            z = Tinv(H(Tinv(proj(ye, Q)))).ravel()
            return ev(proj(z, Q)) + big * (Q.T @ (Q @ y)) + big * (y - ye)

        kk = min(k, n - len(Q) - 2)
        Bop = sla.LinearOperator((n, n), matvec=bvec, dtype=float)
        rng = np.random.default_rng(0)
        vals, vecs = sla.eigsh(Bop, k=kk, which="SA", v0=ev(rng.standard_normal(n)), tol=1e-10,
                               maxiter=20 * n)
        order = np.argsort(vals)
        vals, vecs = vals[order], vecs[:, order]
        count = int(np.sum(vals < -1e-9))
        # eigenvalues of H itself on the same subspace (1 and t_a removed)
        Qh = np.vstack([np.full(n, 1.0 / math.sqrt(n))] + ([T] if len(T) else []))

        shift = self.kappa * float(g.k2.max()) + 2 * c  # removed modes: above the spectrum

        def hvec(v):
            v = np.ravel(v)
            ve = ev(v)
            return ev(proj(H(proj(ve, Qh)).ravel(), Qh)) + shift * (Qh.T @ (Qh @ v)) + shift * (v - ve)

        Hop = sla.LinearOperator((n, n), matvec=hvec, dtype=float)
        v0 = ev(proj(Tinv(vecs[:, 0]).ravel(), Qh))
        try:
            hv = sla.eigsh(Hop, k=kk, which="SA", v0=v0, tol=1e-9, maxiter=50 * n,
                           return_eigenvectors=False)
            hv = np.sort(hv)
        except sla.ArpackNoConvergence as e:  # pragma: no cover - large grids
            hv = np.sort(e.eigenvalues) if len(e.eigenvalues) else np.full(kk, np.nan)
        tr = [float(t @ H(t).ravel()) for t in T]
        return dict(count=count, eigenvalues=[float(x) for x in hv], congruent=[float(x) for x in vals],
                    translations=len(T), translation_rayleigh=tr)

    # -- helpers ------------------------------------------------------------------
    def equivalent_radius(self, rho):
        """Radius of a sharp droplet at rho_l in vapor at rho_v with the excess mass of
        ``rho`` above the minimum density (length)."""
        rv, rl = self.model.binodal()
        ex = float(self.grid.integrate(rho - rho.min())) / (rl - rv)
        return ball_radius(ex, self.grid.dim)


# -- closed-form references -------------------------------------------------------

def cnt_barrier(model, kappa, box, rho_mean, dim=None, n=4000):
    """Sharp-interface classical nucleation theory in the closed box (flat tension
    gamma of the model): a droplet of volume V_R at the liquid-branch density rho_i in
    vapor at rho_o, both at the same chemical potential f'(rho_i) = f'(rho_o), the mass
    fixed; G = gamma |dV_R| + (V - V_R) f(rho_o) + V_R f(rho_i) - V f(rho_mean).  Its
    first maximum along rho_o (from rho_mean down) is the critical nucleus.  Returns
    dict(barrier, R, rho_out, rho_in) or None when G has no maximum (no barrier)."""
    from scipy.optimize import brentq, minimize_scalar

    box = np.asarray(box, float)
    d = len(box) if dim is None else dim
    V = float(np.prod(box))
    gam = model.tension(kappa)
    rv, rl = model.binodal()
    s1, s2 = model.spinodal()
    hi = model.domain[1]

    def liquid(mu):
        top = min(hi * (1 - 1e-12), rl + 10 * (rl - rv)) if math.isfinite(hi) else rl + 10 * (rl - rv)
        return brentq(lambda r: model.df(r) - mu, s2, top, xtol=1e-14, maxiter=200)

    def G(ro):
        mu = float(model.df(ro))
        ri = liquid(mu)
        VR = (rho_mean - ro) * V / (ri - ro)
        if d == 2:
            R = math.sqrt(VR / math.pi)
            S = 2 * math.pi * R
        elif d == 3:
            R = (3 * VR / (4 * math.pi)) ** (1 / 3)
            S = 4 * math.pi * R * R
        else:
            R, S = VR / 2, 2.0
        return gam * S + (V - VR) * model.f(ro) + VR * model.f(ri) - V * model.f(rho_mean), R, ri

    ro = np.linspace(rho_mean, max(rv, rho_mean - 0.999 * (rho_mean - rv)), n)[1:]
    vals = []
    for r in ro:
        try:
            vals.append(G(r)[0])
        except ValueError:
            vals.append(np.nan)
    vals = np.array(vals)
    i = None
    for j in range(1, len(vals) - 1):
        if vals[j] >= vals[j - 1] and vals[j] >= vals[j + 1]:
            i = j
            break
    if i is None:
        return None
    res = minimize_scalar(lambda r: -G(r)[0], bounds=(ro[i + 1], ro[i - 1]), method="bounded",
                          options=dict(xatol=1e-14))
    b, R, ri = G(res.x)
    return dict(barrier=float(b), R=float(R), rho_out=float(res.x), rho_in=float(ri), tension=gam)


def slab(model, kappa, length, n, rho_mean=None, cross_section=1.0):
    """Flat slab in a 1D periodic box of ``length``: two interfaces, so
    F_slab - F_bulk = 2 gamma (per unit cross-section).  Returns dict(tension (from the
    solver: (F - F_bulk)/2), F, F_bulk, newton)."""
    rv, rl = model.binodal()
    rm = 0.5 * (rv + rl) if rho_mean is None else rho_mean
    g = Grid((length,), (n,))
    sol = Solver(model, kappa, g, rm)
    x = g.points()[0]
    w = model.width(kappa)
    frac = (rm - rv) / (rl - rv)
    a, b = 0.5 * length * (1 - frac), 0.5 * length * (1 + frac)
    rho = rv + 0.5 * (rl - rv) * (np.tanh((x - a) / w) - np.tanh((x - b) / w))
    res = sol.newton(rho, tol=1e-13)
    c = model.coexistence()
    # bulk at coexistence with the same mass: the grand potential -p V + mu M
    Fb = (-c["p"] * length + c["mu"] * rm * length)
    Fs = float(sol.F.energy(res.rho))
    return dict(tension=(Fs - Fb) / 2 * cross_section, F=Fs, F_bulk=Fb, newton=res)


# -- the reference of a scene ---------------------------------------------------------

def grid_for(box, width, points_per_width=4.0):
    """Grid shape with at least ``points_per_width`` points per interface half-width."""
    return tuple(fft_size(L / width * points_per_width) for L in box)


@dataclass
class Reference:
    """Continuum critical points of a scene on one grid."""

    grid: Grid
    F_uniform: float
    F_droplet: float
    F_saddle: float
    barrier: float
    rho_droplet: np.ndarray
    rho_saddle: np.ndarray
    string: StringResult
    newton_droplet: NewtonResult
    newton_saddle: NewtonResult
    index_saddle: dict
    index_droplet: dict
    chemical_potential: float  # mean mu at the saddle
    radius_saddle: float
    radius_droplet: float
    wall_time: float
    rho_uniform: np.ndarray | None = None  # endpoint A (the relaxed vapor with a potential)

    def summary(self) -> dict:
        g = self.grid
        return dict(
            grid=dict(shape=list(g.shape), spacing=[float(h) for h in g.h], box=list(g.box)),
            F_uniform=self.F_uniform, F_droplet=self.F_droplet, F_saddle=self.F_saddle,
            barrier=self.barrier, droplet_depth=self.F_droplet - self.F_uniform,
            reverse_barrier=self.F_saddle - self.F_droplet,
            saddle_index=self.index_saddle["count"], droplet_index=self.index_droplet["count"],
            saddle_eigenvalues=self.index_saddle["eigenvalues"],
            droplet_eigenvalues=self.index_droplet["eigenvalues"],
            saddle_residual=self.newton_saddle.residual, droplet_residual=self.newton_droplet.residual,
            saddle_newton_iterations=self.newton_saddle.iterations,
            string_iterations=self.string.iterations, string_images=len(self.string.images),
            string_max_energy=float(self.string.energy.max()),
            chemical_potential_saddle=self.chemical_potential,
            radius_saddle=self.radius_saddle, radius_droplet=self.radius_droplet,
            wall_time=self.wall_time,
        )


MIN_IMAGES = 3  # the two minima and one interior image that climbs to the saddle
MIN_POINTS_PER_WIDTH = 1.0  # coarser grids cannot hold the interface (the droplet dissolves)


def require_memory(scene, points_per_width=4.0, images=16):
    """UserError when the grid of ``points_per_width`` points per interface half-width
    with ``images`` string images needs more memory than is available now (estimated
    before the grid is sized: 8 bytes x points x (3 images + 50 work arrays))."""
    from pyworkflow.config import resources

    w = scene.fluid.free_energy.width(scene.fluid.kappa)
    points = math.prod(float(L) / w * float(points_per_width) for L in scene.box)
    need = 8.0 * points * (3 * images + 50)
    avail = resources.available_bytes()
    if avail is not None and need > avail:
        size = f"about {resources.gb(need)}" if math.isfinite(need) else "more than any machine has"
        raise UserError(f"--points-per-width {points_per_width:g} with --images {images}: a grid "
                        f"of about {points:.3g} points needs {size} ({resources.gb(avail)} "
                        f"available now): lower --points-per-width or --images")


def solve(model, kappa, box, rho_mean, shape, images=16, droplet_radius=None, string_tol=1e-4,
          newton_tol=1e-10, hessian=True, potential=None, mirror_axis=None,
          droplet=None) -> Reference:
    """Uniform state, droplet minimum and critical nucleus on the grid ``shape``.  A
    result that cannot be the nucleation saddle (a barrier <= 0, or a Hessian index
    other than 1 when ``hessian``) raises ContinuumError.  ``potential``,
    ``mirror_axis``: :class:`Solver`'s (``potential`` a function of the grid's point
    arrays); ``droplet``: the initial droplet as a function of the solver (default a
    tanh droplet of ``droplet_radius`` or the mass-balance radius at the box centre).
    With a potential the uniform state is relaxed too (endpoint A)."""
    if int(images) < MIN_IMAGES:
        raise UserError(f"the continuum string needs images >= {MIN_IMAGES}, got {images}")
    t0 = time.perf_counter()
    g = Grid(box, shape)
    V = None if potential is None else potential(g.points())
    sol = Solver(model, kappa, g, rho_mean, potential=V, mirror_axis=mirror_axis)
    rho_a = sol.uniform()
    if V is not None:
        na = sol.newton(sol.flow(rho_a, tol=1e-4, max_iter=5000)[0], tol=newton_tol)
        if not na.converged:
            raise ContinuumError(f"the vapor endpoint did not converge (residual {na.residual:.2e}); "
                                 f"raise --points-per-width")
        rho_a = na.rho
    R0 = sol.mass_balance_radius() if droplet_radius is None else droplet_radius
    start = sol.tanh_droplet(R0) if droplet is None else sol.project_mass(droplet(sol))
    rho_b, _ = sol.flow(start, tol=1e-4, max_iter=5000)
    nb = sol.newton(rho_b, tol=newton_tol)
    if not nb.converged:
        raise ContinuumError(f"the droplet minimum did not converge (residual {nb.residual:.2e}); "
                             f"raise --points-per-width")
    rho_b = nb.rho
    rv, rl = model.binodal()
    if float(rho_b.max() - rho_a.max()) < 0.5 * (rl - rv):
        raise NoDroplet(f"'fluid.rho_mean' = {rho_mean!r}: the droplet dissolves in the continuum "
                        f"(no droplet minimum in this box at this mean density): raise "
                        f"fluid.rho_mean or enlarge the box")
    st = sol.string(rho_a, rho_b, images=images, tol=string_tol)
    top = st.images[st.climbing if st.climbing > 0 else int(np.argmax(st.energy))]
    ns = sol.newton(top, tol=newton_tol)
    if not ns.converged:
        raise ContinuumError(f"Newton-Krylov on the string's top image did not converge "
                             f"(residual {ns.residual:.2e} from {ns.residual0:.2e}); raise --images")
    Fa = float(sol.F.energy(rho_a))
    Fb = float(sol.F.energy(rho_b))
    Fs = float(sol.F.energy(ns.rho))
    idx_s = sol.hessian_index(ns.rho) if hessian else dict(count=-1, eigenvalues=[])
    idx_b = sol.hessian_index(rho_b) if hessian else dict(count=-1, eigenvalues=[])
    if not Fs - Fa > 0 or (hessian and idx_s["count"] != 1):
        raise ContinuumError(f"the string's top image is not the nucleation saddle (F_saddle - "
                             f"F_uniform = {Fs - Fa:.3g}, Hessian index {idx_s['count']}, not 1) "
                             f"with {images} images on the grid {'x'.join(map(str, shape))}: "
                             f"raise --images or --points-per-width")
    lam = float(np.mean(sol.F.mu(ns.rho)))
    return Reference(g, Fa, Fb, Fs, Fs - Fa, rho_b, ns.rho, st, nb, ns, idx_s, idx_b, lam,
                     sol.equivalent_radius(ns.rho), sol.equivalent_radius(rho_b),
                     time.perf_counter() - t0, rho_a)


def reference(scene, points_per_width=4.0, check_points_per_width=None, images=16) -> dict:
    """Continuum reference of a scene's physics (box, fluid, mean density): a JSON-ready
    dict with ``barrier``, ``F_uniform``, ``F_droplet``, ``F_saddle``, the grid, the
    wall time, the saddle and droplet Hessian indices, the CNT estimate and, with
    ``check_points_per_width`` (default 3/4 of ``points_per_width``), the barrier on a
    coarser grid and the difference (the grid error estimate)."""
    t0 = time.perf_counter()
    fl = scene.fluid
    model = fl.free_energy
    w = model.width(fl.kappa)
    shape = grid_for(scene.box, w, points_per_width)
    ref = solve(model, fl.kappa, scene.box, fl.rho_mean, shape, images=images)
    out = dict(scene=scene.name, model=model.name, parameters=model.params, kappa=fl.kappa,
               rho_mean=fl.rho_mean, box=list(scene.box), dimension=scene.dimension,
               width=w, tension=model.tension(fl.kappa))
    out.update(ref.summary())
    cpw = 0.75 * points_per_width if check_points_per_width is None else check_points_per_width
    if cpw:
        shape2 = grid_for(scene.box, w, cpw)
        if shape2 != shape:
            r2 = solve(model, fl.kappa, scene.box, fl.rho_mean, shape2, images=images, hessian=False)
            out["check_grid"] = list(shape2)
            out["barrier_check"] = r2.barrier
            out["grid_error"] = abs(r2.barrier - ref.barrier)
    c = cnt_barrier(model, fl.kappa, scene.box, fl.rho_mean)
    out["cnt"] = c
    out["wall_time_total"] = time.perf_counter() - t0
    out["units"] = "lj (energy, length)"
    return out


def scene_reference(scene, points_per_width=4.0, check_points_per_width=None, images=16) -> dict:
    """:func:`reference` of a periodic scene, :func:`pyworkflow.continuum.wall.wall_reference`
    of a scene with (mirror) walls."""
    if getattr(scene, "wall", None) is not None:
        from pyworkflow.continuum.wall import wall_reference

        return wall_reference(scene, points_per_width=points_per_width, images=images,
                              check_points_per_width=check_points_per_width)
    return reference(scene, points_per_width=points_per_width,
                     check_points_per_width=check_points_per_width, images=images)
