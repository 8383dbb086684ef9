"""Planar tensions and the Young angle of the wall model (``pair_coeff J J solid``,
``pair_coeff I J wall eps_w`` of ``pair_style sph/korteweg``; doc "Walls and wetting").

The particle model: the masses of the solid atoms count in the fluid's density, the
solid carries no free energy of its own, and each fluid atom adds m_i eps_w psi_i with
psi_i = sum_s m_s W(r_i - r_s).  Its continuum near a flat wall (solid of density
rho_s filling x < 0, fluid in x > 0), with the fluid's field taken locally as in the
project's continuum functional (pyworkflow.continuum.solver) and the wall's kernel
geometry kept exactly:

    chi(x)  = int_{x' < 0} W(x - x') dx'        (the solid's share of the kernel:
                                                 1/2 at the wall, 0 beyond rc)
    psi(x)  = rho_s chi(x)                      (the wall field of the particles)
    n(x)    = (1 - chi) rho + psi               (the density a fluid atom sees: its own
                                                 fluid cut by the wall, plus the solid)
    F[rho]  = int_{x>0} (rho/n) [ f(n) + (kappa/2) n'^2 ] + eps_w rho psi dx

(the particles' sum_i m_i [f(rho_i)/rho_i + kappa |g_i|^2/(2 rho_i) + eps_w psi_i] with
m_i -> rho dx).  Away from the wall chi = 0, n = rho and F is the project's functional
int f(rho) + (kappa/2) rho'^2.  The wall tensions are the excess grand potentials at
bulk coexistence (mu_c, p_c):

    gamma_sw = min over rho with rho(L) = rho_b of
               int_0^L (rho/n)[f(n) + kappa n'^2/2] + eps_w rho psi - mu_c rho + p_c dx,

rho_b = rho_v (gamma_sv) or rho_l (gamma_sl); the liquid-vapor tension gamma_lv is the
same minimization without a wall, rho from rho_v to rho_l (analytic for the double well:
sqrt(2 kappa A) (rho_l - rho_v)^3 / 6).  Young: cos theta = (gamma_sv - gamma_sl)/gamma_lv.
By Hellmann-Feynman d(gamma_sv - gamma_sl)/d eps_w = int (rho_sv - rho_sl) psi dx < 0
(the liquid-side profile is denser), so cos theta falls monotonically with eps_w:
eps_w < 0 wets, eps_w > 0 dries; :func:`eps_for_angle` inverts it by bracketing and
Brent's method.  The map depends on rho_s and on the kernel (sigma, rc, shape, d): the
wall field has the kernel's range, so it is computed for the scene's particle settings.

Discretization: nodes x_k = k h on [0, L] (the wall at x = 0, rho(L) fixed), the energy
density at the midpoints (rho_m the mean of the two nodes, rho'_m their difference / h,
chi and chi' exact at x_m): second order in h.  Minimized by Newton's method on the
exact gradient, the tridiagonal Hessian from three coloured differences of the gradient,
with a backtracking line search.  chi is a Gauss-Legendre quadrature of the kernel
(:func:`solid_fraction`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_banded
from scipy.optimize import brentq

from pyworkflow.physics.kernel import Kernel

_GL_T, _GL_W = np.polynomial.legendre.leggauss(96)


def _marginal(kernel: Kernel, u):
    """K1(u) = int_{R^(d-1)} W(sqrt(u^2 + |y|^2)) dy, the 1D marginal of the kernel."""
    u = np.abs(np.atleast_1d(np.asarray(u, dtype=float)))
    rc = kernel.rc
    out = np.zeros_like(u)
    inside = u < rc
    ui = u[inside]
    if kernel.dim == 2:
        ymax = np.sqrt(np.maximum(rc * rc - ui * ui, 0.0))
        y = 0.5 * ymax[:, None] * (_GL_T[None, :] + 1.0)
        vals = kernel.w(ui[:, None] ** 2 + y * y)
        out[inside] = 2.0 * 0.5 * ymax * (vals @ _GL_W)
    elif kernel.dim == 3:
        # 2 pi int_u^rc W(r) r dr
        r = ui[:, None] + 0.5 * (rc - ui)[:, None] * (_GL_T[None, :] + 1.0)
        vals = kernel.w(r * r) * r
        out[inside] = 2.0 * math.pi * 0.5 * (rc - ui) * (vals @ _GL_W)
    else:
        raise ValueError(f"dimension {kernel.dim}: 2 or 3")
    return out


def solid_fraction(kernel: Kernel, x):
    """chi(x) = int_x^rc K1(u) du (the kernel's share beyond a plane at distance x) and
    chi'(x) = -K1(x), for x >= 0 (arrays)."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    rc = kernel.rc
    chi = np.zeros_like(x)
    inside = x < rc
    xi = x[inside]
    u = xi[:, None] + 0.5 * (rc - xi)[:, None] * (_GL_T[None, :] + 1.0)
    k1 = _marginal(kernel, u.ravel()).reshape(u.shape)
    chi[inside] = 0.5 * (rc - xi) * (k1 @ _GL_W)
    return chi, -_marginal(kernel, x)


@dataclass
class Profile:
    """A minimized planar profile: nodes x, densities rho, the tension, Newton's record."""

    x: np.ndarray
    rho: np.ndarray
    tension: float
    iterations: int
    gradient: float  # max |dE/drho_k| / h at the end


class PlanarWall:
    """The 1D continuum of the wall model for one fluid and kernel.

    ``model``: a pyworkflow.physics.models.Model; ``kappa``; ``kernel``: the pair
    style's kernel (Kernel(dim, sigma, rc, taper)); ``rho_s``: the solid's density (the
    wall atoms' mass per volume of their lattice cell).  ``pb``: the pair style's
    background pressure P0 (f -> f - P0, p_c -> p_c + P0): it leaves the bulk and the
    liquid-vapor tension unchanged but not the wall tensions (P0 int (1 - rho/n) dx: the
    fluid's volume sum_i m_i/rho_i is smaller where the solid counts in rho_i).
    ``length``: the domain beyond the wall (default 12 interface widths + rc); ``h``:
    the grid step (default w/40)."""

    def __init__(self, model, kappa, kernel: Kernel, rho_s, pb=0.0, length=None, h=None):
        if not rho_s > 0:
            raise ValueError(f"rho_s = {rho_s!r} must be > 0")
        self.model, self.kappa, self.kernel, self.rho_s = model, float(kappa), kernel, float(rho_s)
        w = model.width(kappa)
        self.length = float(length) if length is not None else 12.0 * w + kernel.rc
        self.h = float(h) if h is not None else w / 40.0
        self.pb = float(pb)
        self.coex = dict(model.coexistence())
        self.coex["p"] += self.pb

    # -- the discrete functional -----------------------------------------------------
    def _grid(self, wall):
        n = max(int(round(self.length / self.h)), 8)
        h = self.length / n
        x = np.arange(n + 1) * h
        xm = x[:-1] + 0.5 * h
        if wall:
            chi, dchi = solid_fraction(self.kernel, xm)
        else:
            chi, dchi = np.zeros_like(xm), np.zeros_like(xm)
        return x, xm, h, chi, dchi

    def _terms(self, rho, h, chi, dchi, eps):
        """Energy and gradient of the discrete functional (all nodes free)."""
        f = self.model
        rm = 0.5 * (rho[1:] + rho[:-1])
        dr = (rho[1:] - rho[:-1]) / h
        psi = self.rho_s * chi
        n = (1.0 - chi) * rm + psi
        dn = (1.0 - chi) * dr + (self.rho_s - rm) * dchi
        q = rm / n
        G = f.f(n) - self.pb + 0.5 * self.kappa * dn * dn
        mu, p = self.coex["mu"], self.coex["p"]
        e = q * G + eps * rm * psi - mu * rm + p
        E = h * float(np.sum(e))
        de_dr = (1.0 / n - rm * (1.0 - chi) / (n * n)) * G \
            + q * (f.df(n) * (1.0 - chi) - self.kappa * dn * dchi) + eps * psi - mu
        de_ddr = q * self.kappa * dn * (1.0 - chi)
        g = np.zeros_like(rho)
        g[:-1] += h * (0.5 * de_dr - de_ddr / h)
        g[1:] += h * (0.5 * de_dr + de_ddr / h)
        return E, g

    def _minimize(self, rho, free, h, chi, dchi, eps, tol=1e-9, maxit=100):
        """Newton on the free nodes (a boolean mask, one contiguous block) in the variables
        s = sqrt(rho) (rho = s^2 keeps the densities >= 0: a drying wall may empty the
        first nodes), backtracking on the energy; stops at max|dE/ds_k|/h < tol (energy
        scale) or when a full step moves no node by more than 1e-14 of the densities
        (the round-off floor of the gradient)."""
        idx = np.where(free)[0]
        lo, hi = idx[0], idx[-1] + 1
        assert hi - lo == len(idx), "free nodes must be one block"
        base = rho.copy()

        def terms(sv):
            r = base.copy()
            r[lo:hi] = sv * sv
            E, g = self._terms(r, h, chi, dchi, eps)
            return E, 2.0 * sv * g[lo:hi]

        sv = np.sqrt(np.maximum(rho[lo:hi], 0.0))
        E, g = terms(sv)
        scale = max(abs(self.coex["p"]), float(np.max(np.abs(self.model.f(rho)))), 1.0)
        n = len(sv)
        it = 0
        for it in range(1, maxit + 1):
            if np.max(np.abs(g)) / h < tol * scale:
                break
            # tridiagonal Hessian by coloured central differences of the gradient
            # (nodes c, c+3, ... at once); solve_banded's layout ab[1 + i - j, j] = H[i, j]
            d = 1e-6 * max(float(np.max(np.abs(sv))), 1.0)
            ab2 = np.zeros((3, n))
            for c in range(3):
                pert = np.zeros(n)
                pert[c::3] = d
                col = (terms(sv + pert)[1] - terms(sv - pert)[1]) / (2 * d)  # H[:, k], k = c mod 3
                k = np.arange(c, n, 3)
                ab2[1, k] = col[k]
                km = k[k >= 1]
                ab2[0, km] = col[km - 1]
                kp = k[k + 1 < n]
                ab2[2, kp] = col[kp + 1]
            # make it symmetric (the Hessian is; the differences are not exactly)
            off = 0.5 * (ab2[0, 1:] + ab2[2, :-1])
            ab2[0, 1:] = off
            ab2[2, :-1] = off
            # Newton's step, shifted (Levenberg) where the Hessian is not positive
            # enough for a descent with the backtracking below
            lam = 0.0
            dmax = float(np.max(np.abs(ab2[1])))
            while True:
                sh = ab2.copy()
                sh[1] += lam
                step = solve_banded((1, 1), sh, -g)
                t = 1.0
                ok = float(g @ step) < 0
                while ok:
                    trial = sv + t * step
                    Et, gt = terms(trial)
                    if np.all(np.isfinite(gt)) and np.isfinite(Et) and Et <= E + 1e-14 * abs(E) + 1e-300:
                        break
                    t *= 0.5
                    ok = t >= 1e-6
                if ok:
                    break
                lam = max(10.0 * lam, 1e-6 * dmax)
                if lam > 1e12 * dmax:
                    raise RuntimeError("planar profile: no descent along Newton's step")
            sv, E, g = trial, Et, gt
            if t == 1.0 and np.max(np.abs(step)) < 1e-14 * float(np.max(np.abs(sv))):
                break
        else:
            raise RuntimeError(f"planar profile: Newton did not converge in {maxit} iterations "
                               f"(gradient {np.max(np.abs(g)) / h:.3g})")
        out = base.copy()
        out[lo:hi] = sv * sv
        return out, E, it, float(np.max(np.abs(g)) / h)

    # -- the three tensions ------------------------------------------------------------
    def liquid_vapor(self) -> Profile:
        """gamma_lv: rho_v at x = 0, rho_l at x = L, no wall; the interface is held at
        the middle node by fixing it at the mean of the binodal densities."""
        x, xm, h, chi, dchi = self._grid(wall=False)
        rv, rl = self.model.binodal()
        w = self.model.width(self.kappa)
        mid = len(x) // 2
        rho = rv + 0.5 * (rl - rv) * (1 + np.tanh((x - x[mid]) / w))
        rho[mid] = 0.5 * (rv + rl)
        free = np.ones(len(x), bool)
        free[[0, mid, -1]] = False
        # two blocks of free nodes: minimize each half (the pinned node splits them)
        for block in (slice(1, mid), slice(mid + 1, len(x) - 1)):
            m = np.zeros(len(x), bool)
            m[block] = True
            rho, E, it, gmax = self._minimize(rho, m, h, chi, dchi, 0.0)
        return Profile(x, rho, E, it, gmax)

    def bulk(self, phase) -> float:
        """The bulk density of ``phase`` ("vapor" or "liquid") the wall profile starts
        from and decays to: the binodal's."""
        rv, rl = self.model.binodal()
        return {"vapor": rv, "liquid": rl}[phase]

    def wall(self, eps_w, phase) -> Profile:
        """gamma_sv (phase "vapor") or gamma_sl ("liquid") at wetting strength eps_w."""
        rb = self.bulk(phase)
        x, xm, h, chi, dchi = self._grid(wall=True)
        rho = np.full(len(x), rb)
        free = np.ones(len(x), bool)
        free[-1] = False
        rho, E, it, gmax = self._minimize(rho, free, h, chi, dchi, float(eps_w))
        return Profile(x, rho, E, it, gmax)

    def wall_field(self, x):
        """psi(x) = rho_s chi(x) of the solid half-space x < 0."""
        return self.rho_s * solid_fraction(self.kernel, x)[0]

    # -- Young ---------------------------------------------------------------------------
    def gamma_lv(self) -> float:
        if not hasattr(self, "_glv"):
            self._glv = self.liquid_vapor().tension
        return self._glv

    def tensions(self, eps_w) -> tuple:
        """(gamma_sv, gamma_sl, gamma_lv) at eps_w.  A wall that the other phase wets
        completely has no minimizer next to the bulk phase: a film of the other phase
        grows until the domain's end stops it, and Newton does not converge.  Then the
        tension is the film's, gamma_sv = gamma_sl + gamma_lv (complete wetting) or
        gamma_sl = gamma_sv + gamma_lv (complete drying): the bound that a thick film
        always realizes (Antonoff), so min(Newton's value, the bound) is used."""
        glv = self.gamma_lv()
        vals = []
        for phase in ("vapor", "liquid"):
            try:
                vals.append(self.wall(eps_w, phase).tension)
            except RuntimeError:
                vals.append(math.inf)
        sv, sl = vals
        if math.isinf(sv) and math.isinf(sl):
            raise RuntimeError(f"planar wall tensions at eps_w = {eps_w!r}: no profile converged")
        sv = min(sv, sl + glv)
        sl = min(sl, sv + glv)
        return sv, sl, glv

    def cos_theta(self, eps_w) -> float:
        """(gamma_sv - gamma_sl)/gamma_lv, in [-1, 1] (1: complete wetting, -1: drying)."""
        sv, sl, glv = self.tensions(eps_w)
        return (sv - sl) / glv

    def contact_angle(self, eps_w) -> float:
        """Young's angle in degrees (0 or 180 beyond complete wetting / drying)."""
        c = self.cos_theta(eps_w)
        return math.degrees(math.acos(min(1.0, max(-1.0, c))))

    def eps_for_angle(self, theta_deg, bracket=(-1.0, 1.0), xtol=1e-10) -> float:
        """eps_w whose Young angle is theta_deg (0 < theta < 180): the root of
        cos theta(eps) - cos(theta_deg), bracketed by widening ``bracket`` (cos theta is
        decreasing in eps_w), then Brent's method."""
        theta = float(theta_deg)
        if not (0.0 < theta < 180.0):  # also NaN
            raise ValueError(f"contact_angle = {theta_deg!r} must be strictly between 0 and 180 degrees")
        target = math.cos(math.radians(theta))
        fun = lambda e: self.cos_theta(e) - target  # noqa: E731
        a, b = bracket
        fa, fb = fun(a), fun(b)
        for _ in range(12):
            if fa > 0 > fb:
                break
            if fa <= 0:
                a, fa = 2 * a - b, fun(2 * a - b)
            if fb >= 0:
                b, fb = 2 * b - a, fun(2 * b - a)
        else:
            raise ValueError(f"contact_angle = {theta_deg!r}: no eps_w in [{a:.3g}, {b:.3g}] gives it")
        return float(brentq(fun, a, b, xtol=xtol, rtol=1e-13))


class MirrorWall(PlanarWall):
    """The 1D continuum of the mirror wall (``wall.model = "mirror"``,
    :mod:`pyworkflow.physics.walls`): the wall atoms are the fluid's mirror images with
    their partners' masses, so a fluid atom's density and gradient sums are those of the
    fluid continued evenly across the wall, and the wall adds the wetting potential
    sum_i m_i phi(x_i), phi = eps_w v(x / l) (:func:`pyworkflow.physics.walls.profile`,
    range l).  Continuum (the project's functional, pyworkflow.continuum.solver):

        F[rho] = int_{x>0} f(rho) + (kappa/2) rho'^2 + eps_w v(x / l) rho dx

    with the natural boundary condition rho'(0) = 0: the mirror's.  At eps_w = 0 the bulk
    phases are exact profiles, gamma_sv = gamma_sl = 0 and the angle is 90 degrees for
    every fluid and kernel; eps_w > 0 repels the fluid (drying), eps_w < 0 wets, and
    d(gamma_sv - gamma_sl)/d eps_w = int v (rho_sv - rho_sl) dx < 0 (Hellmann-Feynman).
    The kernel does not enter (l is resolved by the lattice, so the particles converge to
    this under refinement); the background pressure cancels (the fluid fills the box up
    to the wall).  Same grid, minimizer and Young map as :class:`PlanarWall`."""

    def __init__(self, model, kappa, kernel: Kernel, pb=0.0, length=None, h=None, range_=1.0):
        self.range = float(range_)
        if not self.range > 0:
            raise ValueError(f"wall range = {range_!r} must be > 0")
        super().__init__(model, kappa, kernel, 1.0, pb=pb, length=length, h=h)
        self.length = max(self.length, 12.0 * model.width(kappa) + self.range)
        self.rho_s = None

    def _grid(self, wall):
        x, xm, h, _, _ = super()._grid(False)
        v = self.wall_field(xm) if wall else np.zeros_like(xm)
        return x, xm, h, v, None

    def _terms(self, rho, h, v, _unused, eps):
        f = self.model
        rm = 0.5 * (rho[1:] + rho[:-1])
        dr = (rho[1:] - rho[:-1]) / h
        mu, p = self.coex["mu"], self.coex["p"] - self.pb  # f - P0 and p + P0 cancel
        e = f.f(rm) + 0.5 * self.kappa * dr * dr + eps * v * rm - mu * rm + p
        E = h * float(np.sum(e))
        de_dr = f.df(rm) + eps * v - mu
        de_ddr = self.kappa * dr
        g = np.zeros_like(rho)
        g[:-1] += h * (0.5 * de_dr - de_ddr / h)
        g[1:] += h * (0.5 * de_dr + de_ddr / h)
        return E, g

    def wall_field(self, x):
        """v(x / l): the wetting potential per unit eps_w at distance x from the wall."""
        from pyworkflow.physics.walls import profile

        return profile(np.asarray(x, dtype=float) / self.range)[0]


# -- a scene's wall ([wall] table, pyworkflow.physics.walls) -------------------------------
_CACHE: dict = {}


def planar_wall(scene):
    """The continuum wall of this scene (:class:`pyworkflow.continuum.wall.PlanarWall`)."""
    from pyworkflow.config.plan import p_background_of
    from pyworkflow.physics import walls

    fl = scene.fluid
    if walls.is_mirror(scene):
        return MirrorWall(fl.free_energy, fl.kappa, Kernel.from_scene(scene),
                          pb=p_background_of(fl)[0], range_=walls.field_range(scene))
    return PlanarWall(fl.free_energy, fl.kappa, Kernel.from_scene(scene), walls.solid_density(scene),
                      pb=p_background_of(fl)[0])


def _key(scene) -> tuple:
    """What the wall's Young map depends on: fluid, kernel, model (and rho_s), pb."""
    from pyworkflow.config.plan import p_background_of
    from pyworkflow.physics import walls

    fl, pa = scene.fluid, scene.particles
    if walls.is_mirror(scene):  # the kernel does not enter the mirror wall's map
        return (fl.model, tuple(sorted(fl.free_energy.params.items())), fl.kappa, "mirror",
                walls.field_range(scene))
    return (fl.model, tuple(sorted(fl.free_energy.params.items())), fl.kappa, scene.dimension,
            pa.sigma, pa.rc, pa.kernel, "solid", walls.solid_density(scene), p_background_of(fl)[0])


def wetting(scene) -> tuple:
    """(eps_w, theta) of the scene's wall: eps_w = PlanarWall.eps_for_angle(contact_angle)
    and theta (degrees) the Young angle the continuum realizes at that eps_w (the map's
    round-trip; the particles realize a few degrees more, README "Walls").  Cached per
    fluid, kernel, rho_s, pb and angle (about 2 s per new entry)."""
    if scene.wall.eps_w is not None:  # set in the scene: the continuum's angle at it
        key = ("eps",) + _key(scene) + (float(scene.wall.eps_w),)
        if key not in _CACHE:
            _CACHE[key] = (float(scene.wall.eps_w),
                           float(planar_wall(scene).contact_angle(scene.wall.eps_w)))
        return _CACHE[key]
    key = _key(scene) + (float(scene.wall.contact_angle),)
    if key not in _CACHE:
        pw = planar_wall(scene)
        try:
            eps = pw.eps_for_angle(scene.wall.contact_angle)
        except (ValueError, RuntimeError) as e:
            from pyworkflow.errors import SceneError

            raise SceneError(f"'wall.contact_angle' = {scene.wall.contact_angle!r}: {e}") from None
        _CACHE[key] = (float(eps), float(pw.contact_angle(eps)))
    return _CACHE[key]


def supersaturated_wall(scene):
    """The scene's continuum wall with the bulk phases of the nucleation instead of
    coexistence: the vapor at rho_mean (chemical potential mu = f'(rho_mean), pressure
    p = rho_mean mu - f) and the liquid at the same mu (the root of f' = mu above the
    upper spinodal).  Its :meth:`cos_theta` is (gamma_sv - gamma_sl)/gamma_lv with the
    wall tensions as excess grand potentials at that mu over each phase's own bulk
    (gamma_lv at coexistence): the
    wall a nucleus in this vapor sees, which differs from the coexistence map by the
    pressure on the volume the solid takes from the fluid (README "Walls", mirror test).
    A study tool (analysis/study_wall_mirror.py), not used by the path."""
    base = planar_wall(scene)
    fl = scene.fluid
    model = fl.free_energy
    rv = float(fl.rho_mean)
    mu = float(model.df(rv))
    p = rv * mu - float(model.f(rv))
    s_hi = float(model.spinodal()[1])
    rl = float(brentq(lambda r: float(model.df(r)) - mu, s_hi, 3.0 * float(fl.rho_l)))

    class AtMu(type(base)):
        def bulk(self, phase):
            rb = {"vapor": rv, "liquid": rl}[phase]
            # the excess over the phase's own bulk grand potential -p_b (the two bulk
            # phases at this mu have different pressures)
            self.coex = {"mu": mu, "p": rb * mu - float(model.f(rb)) + base.pb}
            return rb

    w = (AtMu(base.model, base.kappa, base.kernel, pb=base.pb, range_=base.range)
         if isinstance(base, MirrorWall)
         else AtMu(base.model, base.kappa, base.kernel, base.rho_s, pb=base.pb))
    w._glv = base.gamma_lv()
    w.coex = {"mu": mu, "p": p + base.pb}
    return w


# -- the continuum reference with mirror walls (python -m pyworkflow continuum) ------------

def cnt_factor(theta_deg: float, dim: int) -> float:
    """Classical nucleation on a flat wall, large-nucleus limit: the heterogeneous barrier
    over the homogeneous one, f = (theta - sin theta cos theta)/pi in 2D and
    (2 + cos theta)(1 - cos theta)^2/4 in 3D."""
    th = math.radians(float(theta_deg))
    c = math.cos(th)
    return (th - math.sin(th) * c) / math.pi if dim == 2 else (2 + c) * (1 - c) ** 2 / 4


def wall_reference(scene, points_per_width=4.0, images=16, check_points_per_width=None) -> dict:
    """The continuum reference of a mirror-wall scene (``wall.model = "mirror"``): the
    project's functional on the fluid's box between the walls, with the natural (mirror)
    boundary condition and the wetting potential int rho phi of the particles
    (:func:`pyworkflow.physics.walls.wall_field`), solved as the even fields of the
    periodic box doubled along the normal (pseudo-spectral, :func:`pyworkflow.continuum.solver.solve`
    with ``mirror_axis``): the walls at 0 and L are its two mirror planes, and every energy
    of the wall box is half of the doubled box's.  Endpoint A is the relaxed vapor between
    the walls, B the relaxed sessile droplet (a cap of the scene's contact angle on the lower
    wall, continued as a lens across it), the saddle by the climbing string and Newton-Krylov
    in the even subspace.  Also: the homogeneous barrier of the doubled periodic box without
    walls (the mirror picture, :func:`pyworkflow.physics.walls.mirrored`), their ratio, which
    is 1/2 for a neutral wall, and classical nucleation's f(theta) (:func:`cnt_factor`) at
    the continuum's angle.  JSON-ready dict; energies in lj units."""
    from dataclasses import replace as _replace

    from pyworkflow.continuum import solver as CS
    from pyworkflow.physics import walls
    from pyworkflow.physics.shapes import mass_balance_radius

    if not walls.is_mirror(scene):
        from pyworkflow.errors import SceneError

        raise SceneError("'wall.model' = \"solid\": the continuum reference handles the mirror wall "
                         "only (its functional is the project's with a boundary potential)")
    t0 = time.perf_counter()
    fl = scene.fluid
    model, kappa = fl.free_energy, fl.kappa
    w = model.width(kappa)
    a = walls.axis(scene)
    L = scene.box[a]
    box2 = list(scene.box)
    box2[a] = 2 * L
    eps, theta = wetting(scene)
    l = walls.field_range(scene)

    def potential(X):
        y = np.mod(X[a], 2 * L)
        d0 = np.minimum(y, 2 * L - y)  # distance to the wall at 0 (= 2L)
        d1 = np.abs(y - L)             # to the wall at L
        return eps * (walls.profile(d0 / l)[0] + walls.profile(d1 / l)[0])

    Rm = mass_balance_radius(fl.rho_mean, fl.rho_v, fl.rho_l, 2 * scene.volume, scene.dimension)
    R = walls.cap_radius(_replace(scene, wall=_replace(scene.wall, contact_angle=theta, eps_w=None)), Rm)
    c = -R * math.cos(math.radians(theta))

    def lens(sol):
        rv, rl = model.binodal()
        X = sol.grid.points()
        r2 = 0.0
        for ax in range(sol.grid.dim):
            if ax == a:
                dy = np.mod(X[ax] + L, 2 * L) - L  # signed distance from the wall at 0
                dd = np.abs(dy) - c                # the cap's circle and its mirror image
            else:
                dd = X[ax] - 0.5 * scene.box[ax]
            r2 = r2 + dd * dd
        return 0.5 * (rl + rv) - 0.5 * (rl - rv) * np.tanh((np.sqrt(r2) - R) / w)

    def run(ppw, hessian=True):
        shape = CS.grid_for(box2, w, ppw)
        if shape[a] % 2:
            raise ValueError("the doubled box's grid must be even along the normal")
        wall = CS.solve(model, kappa, box2, fl.rho_mean, shape, images=images, hessian=hessian,
                        potential=potential, mirror_axis=a, droplet=lens)
        homo = CS.solve(model, kappa, box2, fl.rho_mean, shape, images=images, hessian=hessian)
        return shape, wall, homo

    shape, ref, homo = run(points_per_width)
    half = ref.summary()
    for k in ("F_uniform", "F_droplet", "F_saddle", "barrier", "droplet_depth", "reverse_barrier"):
        half[k] = 0.5 * half[k]
    half["grid"]["box"] = list(box2)
    out = dict(scene=scene.name, model=model.name, parameters=model.params, kappa=kappa,
               rho_mean=fl.rho_mean, box=list(scene.box), dimension=scene.dimension, width=w,
               tension=model.tension(kappa),
               wall=dict(normal=scene.wall.normal, eps_w=eps, contact_angle=theta, range=l,
                         model="mirror", doubled_box=list(box2)))
    out.update(half)
    # the vapor's wall tension at its own chemical potential: the excess grand potential of
    # A per unit wall area, (F_A - mu_A M + p_b V) / (2 X^(d-1)) over the two walls, with
    # mu_A = mean(mu) and the bulk density at the mid-plane between the walls
    rho_a = ref.rho_uniform
    from pyworkflow.continuum.solver import Functional

    Fn = Functional(model, kappa, ref.grid, potential(ref.grid.points()))
    mu_a = float(np.mean(Fn.mu(rho_a)))
    mid = [slice(None)] * scene.dimension
    mid[a] = ref.grid.shape[a] // 4  # y = L/2
    rho_b = float(np.mean(rho_a[tuple(mid)]))
    p_b = rho_b * mu_a - float(model.f(rho_b))
    area = scene.volume / L
    mass = 0.5 * float(ref.grid.integrate(rho_a))
    out["vapor"] = dict(mu=mu_a, rho_bulk=rho_b, p_bulk=p_b,
                        gamma_sv=(0.5 * ref.F_uniform - mu_a * mass + p_b * scene.volume) / (2 * area))
    out["homogeneous_barrier"] = homo.barrier
    out["ratio"] = out["barrier"] / homo.barrier
    out["cnt_factor"] = cnt_factor(theta, scene.dimension)
    cpw = 0.75 * points_per_width if check_points_per_width is None else check_points_per_width
    if cpw:
        shape2 = CS.grid_for(box2, w, cpw)
        if shape2 != shape:
            _, r2, h2 = run(cpw, hessian=False)
            out["check_grid"] = list(shape2)
            out["barrier_check"] = 0.5 * r2.barrier
            out["grid_error"] = abs(0.5 * r2.barrier - out["barrier"])
            out["ratio_check"] = 0.5 * r2.barrier / h2.barrier
    out["wall_time_total"] = time.perf_counter() - t0
    out["units"] = "lj (energy, length)"
    return out
