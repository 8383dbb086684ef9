"""The ``sph/korteweg`` pair style as JAX functions of the masses at fixed pair geometry.

Same physics as lammps_plugin/pair_sph_korteweg.cpp (doc: lammps_plugin/doc/
pair_sph_korteweg.md):

* kernel (lammps_plugin/sph_models.h, :mod:`pyworkflow.physics.kernel`): W(r^2),
  g1 = -W'/r, g2 = (W'' - W'/r)/r^2, with grad W(r) = -g1 r, grad grad W = g2 r r^T - g1 I;
  the tapered kernel through the Taylor remainders R3, R2, R1 of exp as in the style,
  with d/d(r^2) of W, g1, g2 given exactly (custom JVPs: -g1/2, -g2/2, -g3/2), so
  autodiff forms the style's own expressions;
* rho_i = m_i W(0) + sum_j m_j W_ij, g_i = sum_j m_j grad W(r_i - r_j) (half list, both
  sides: ``segment_sum`` over i and over j);
* F_h = sum_i m_i [(f(rho_i) - pb)/rho_i + kappa |g_i|^2/(2 rho_i)]
  + (eps/2) sum_i D_i^2/n_i, D_i = m_i n_i - rho_i, n_i = sum_j W_ij (``stabilize``);
* mu = dF_h/dm (energy/mass) and F^C = -dF_h/dr (energy/length);
* friction (not a gradient): -R v = sum_j -gamma_ij [alpha v_ij + beta e_ij (e_ij . v_ij)],
  gamma_ij = m_i m_j g1 / (rho_i rho_j) (eta_i + eta_j)/2, alpha = 1, beta = d + 2,
  eta(rho) linear between (r1, eta_v) and (r2, eta_l), never below min(eta_v, eta_l).

Three forms.  :func:`make_batch` (the engine's): the style's two passes with the kernel
values of the fixed pairs computed once (:func:`pair_values`), for K images at once on
the full pair list's slot table (:func:`slot_values`; images the minor axis, sums over
slots, no scatter): masses (K, N), momenta (K, N, d) -> F_h (K,), F^C (K, N, d), -R v
(K, N, d), mu (K, N), min and max rho (K, 2).  :func:`image_function`: the same
arithmetic (the shared per-atom and per-pair functions) for one image on the half list
with segment sums, differentiable (the minimum action method's drift).
:func:`energy_function`: F_h itself as a function of the
masses and the pair displacements dx_p = x_i - x_j, whose reverse-mode derivatives
(:func:`autodiff_forces`) are the independent check of the explicit forces, and whose
JVPs/VJPs are there for methods that need exact derivatives (gMAM).  Everything is
float64 (``jax_enable_x64`` is switched on when this module is imported).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from pyworkflow.physics.kernel import norm

jax.config.update("jax_enable_x64", True)


@dataclass(frozen=True)
class Physics:
    """The scalars of the pair style (``PairSettings`` of a scene) for a d-dimensional
    system: kernel, Korteweg kappa, bulk model ``fe``, background pressure ``pb``,
    viscosity ``eta`` = (eta_v, eta_l) or None and its densities ``etarho``."""

    dim: int
    sigma: float
    cutoff: float
    tapered: bool
    kappa: float
    fe: tuple
    pb: float = 0.0
    eta: tuple | None = None
    etarho: tuple | None = None

    @classmethod
    def from_pair(cls, pair, dim: int) -> "Physics":
        """From a :class:`pyworkflow.lammps.session.PairSettings` (cutoff default 3 sigma,
        etarho default (rho_v, rho_l) of the double well, as the style's)."""
        if pair.kernel not in ("tapered", "gaussian"):
            raise ValueError(f"kernel {pair.kernel!r} is not 'tapered' or 'gaussian'")
        rc = 3.0 * pair.sigma if pair.cutoff is None else float(pair.cutoff)
        etarho = pair.etarho
        if pair.eta is not None and etarho is None:
            if pair.fe[0] == "doublewell":
                etarho = (float(pair.fe[2]), float(pair.fe[3]))
            elif pair.eta[0] == pair.eta[1]:
                etarho = (0.0, 1.0)
            else:
                raise ValueError(f"fe {pair.fe[0]} with eta {pair.eta!r} needs etarho")
        return cls(dim, float(pair.sigma), rc, pair.kernel == "tapered", float(pair.kappa),
                   tuple(pair.fe), float(pair.pb),
                   None if pair.eta is None else tuple(map(float, pair.eta)),
                   None if etarho is None else tuple(map(float, etarho)))


def kernel_functions(dim, sigma, rc, tapered):
    """(w, g1, g2, w0): W(r^2), g1(r^2) = -W'/r and g2(r^2) = (W'' - W'/r)/r^2 as JAX
    functions of r^2 < rc^2 (1/length^d, 1/length^(d+2), 1/length^(d+4)), and W(0)."""
    c = norm(dim, sigma, rc, tapered)
    s2 = 1.0 / (sigma * sigma)
    two = 2.0 * s2
    if not tapered:
        def w(rsq):
            return c * jnp.exp(-rsq * s2)

        def g1(rsq):  # d/dr^2 of 2 W / s^2 is -(2/s^2) W / s^2: plain autodiff is exact
            return two * w(rsq)

        def g2(rsq):
            return two * two * w(rsq)

        return w, g1, g2, c
    cutsq = rc * rc
    ceQ = c * math.exp(-rc * rc * s2)

    def depth(rsq):
        return (cutsq - rsq) * s2

    def r3(x):  # e^x - 1 - x - x^2/2, as Kernel::remainder3
        s = jnp.ones_like(x)
        for n in range(20, 3, -1):
            s = 1.0 + s * x / n
        return jnp.where(x >= 1.0, jnp.expm1(x) - x - 0.5 * x * x, x * x * x * (1.0 / 6.0) * s)

    @jax.custom_jvp
    def w(rsq):
        return ceQ * r3(depth(rsq))

    @jax.custom_jvp
    def g1(rsq):
        x = depth(rsq)
        return two * (ceQ * r3(x) + ceQ * (0.5 * x * x))

    @jax.custom_jvp
    def g2(rsq):
        x = depth(rsq)
        return two * two * (ceQ * r3(x) + ceQ * (0.5 * x * x) + ceQ * x)

    def g3(rsq):
        return two * two * two * ceQ * jnp.expm1(depth(rsq))

    for fn, der in ((w, g1), (g1, g2), (g2, g3)):
        def jvp(primals, tangents, fn=fn, der=der):
            (r,), (t,) = primals, tangents
            return fn(r), -0.5 * der(r) * t

        fn.defjvp(jvp)
    x0 = rc * rc * s2  # W(0) in Python floats (usable inside a trace; no eager compilations)
    s0 = 1.0
    for k in range(20, 3, -1):
        s0 = 1.0 + s0 * x0 / k
    r30 = math.expm1(x0) - x0 - 0.5 * x0 * x0 if x0 >= 1.0 else x0 * x0 * x0 * (1.0 / 6.0) * s0
    return w, g1, g2, float(ceQ * r30)


def bulk_f(fe):
    """(f, df): f(rho) (energy/length^d) of the style's ``fe`` tuple and f'(rho), as JAX
    functions (the expressions of lammps_plugin/sph_models.h, FreeEnergy::eval)."""
    name = fe[0]
    if name == "doublewell":
        A, rv, rl = map(float, fe[1:])

        def f(r):
            u, v = r - rv, r - rl
            return A * u * u * v * v

        def df(r):
            u, v = r - rv, r - rl
            return 2.0 * A * u * v * (u + v)

        return f, df
    if name == "vdw":
        kT, a, b = map(float, fe[1:])

        def f(r):
            return kT * r * jnp.log(r / (1.0 - b * r)) - a * r * r

        def df(r):
            br = 1.0 - b * r
            return kT * (jnp.log(r / br) + 1.0 + b * r / br) - 2.0 * a * r

        return f, df
    raise ValueError(f"unknown free-energy model {name!r} (known: doublewell, vdw)")


def pair_values(ph: Physics, n: int, I, J, dx):
    """The positions-only pair data of the run, computed once: W, g1, g2 per pair (P,)
    and the number density n_i = W(0) + sum_j W_ij (N,)."""
    w_of, g1_of, g2_of, w0 = kernel_functions(ph.dim, ph.sigma, ph.cutoff, ph.tapered)
    rsq = jnp.sum(dx * dx, axis=1)
    w = w_of(rsq)
    seg = jax.ops.segment_sum
    nd = w0 + seg(w, I, n, indices_are_sorted=True) + seg(w, J, n)
    return w, g1_of(rsq), g2_of(rsq), nd


def energy_function(ph: Physics, n: int):
    """F_h(m, dx, I, J, eps) of one image (energy) as a differentiable JAX function of the
    masses (N,) and the pair displacements dx (P, d): the definition, from which autodiff
    gives mu = dF_h/dm and F^C_k = -sum_p dF_h/d(dx_p) (delta_{k i_p} - delta_{k j_p})
    (:func:`autodiff_forces`; the independent check of the explicit forces of
    :func:`make_batch`, and the derivatives that gMAM needs).  Returns (F_h, rho)."""
    w_of, g1_of, _, w0 = kernel_functions(ph.dim, ph.sigma, ph.cutoff, ph.tapered)
    f_of = bulk_f(ph.fe)[0]
    kappa, pb = ph.kappa, ph.pb
    seg = jax.ops.segment_sum

    def energy(m, dx, I, J, eps):
        rsq = jnp.sum(dx * dx, axis=1)
        w = w_of(rsq)
        gw = -g1_of(rsq)[:, None] * dx  # grad W(r_i - r_j)
        mi, mj = m[I], m[J]
        rho = m * w0 + seg(mj * w, I, n, indices_are_sorted=True) + seg(mi * w, J, n)
        g = seg(mj[:, None] * gw, I, n, indices_are_sorted=True) - seg(mi[:, None] * gw, J, n)
        g2 = jnp.sum(g * g, axis=1)
        e = m * ((f_of(rho) - pb) / rho + 0.5 * kappa * g2 / rho)
        nd = w0 + seg(w, I, n, indices_are_sorted=True) + seg(w, J, n)
        D = m * nd - rho
        return jnp.sum(e) + 0.5 * eps * jnp.sum(D * D / nd), rho

    return energy


@functools.lru_cache(maxsize=16)
def autodiff_forces(ph: Physics, n: int):
    """Jitted (m, dx, I, J, eps) -> (F_h, F^C (N, d), mu (N,)) of one image by reverse-mode
    autodiff of :func:`energy_function`."""
    grad = jax.value_and_grad(energy_function(ph, n), argnums=(0, 1), has_aux=True)
    seg = jax.ops.segment_sum

    def forces(m, dx, I, J, eps):
        (F, _), (mu, G) = grad(m, dx, I, J, eps)
        return F, -(seg(G, I, n, indices_are_sorted=True) - seg(G, J, n)), mu

    return jax.jit(forces)


def eta_function(ph: Physics):
    """eta(rho): linear between (r1, eta_v) and (r2, eta_l), never below min(eta_v, eta_l)."""
    (ev, el), (r1, r2) = ph.eta, ph.etarho

    def eta(rho):
        return jnp.maximum(ev + (el - ev) * (rho - r1) / (r2 - r1), min(ev, el))

    return eta


def pair_gamma(mi, mj, ri, rj, ei, ej, g1):
    """The friction coefficient of a pair: m_i m_j g1 / (rho_i rho_j) (eta_i + eta_j)/2."""
    return mi * mj * g1 / (ri * rj) * 0.5 * (ei + ej)


def pair_friction(ph: Physics, gam, vij, dx, rsq):
    """-gamma [alpha v_ij + beta e_ij (e_ij . v_ij)] of a pair on its atom i (alpha = 1,
    beta = d + 2; on j the opposite), as a list of d components; ``vij``, ``dx``: lists
    of d components (v_i - v_j, x_i - x_j), ``rsq`` = |x_i - x_j|^2."""
    evr = sum(x * v for x, v in zip(dx, vij)) / rsq
    return [-gam * (v + (ph.dim + 2.0) * evr * x) for x, v in zip(dx, vij)]


def friction_functions(ph: Physics, n: int):
    """The pair friction of the style (doc "Friction") on the half list, for N = ``n``
    atoms: ``gamma(m, rho, I, J, g1)`` the pair coefficients (:func:`pair_gamma`) (Pn,);
    ``force(gam, v, I, J, dx)`` = -R v (N, d) for velocities v (N, d) (:func:`pair_friction`;
    I sorted).  Used by :func:`image_function` and the minimum action method's noise
    metric (pyworkflow.path.mam_fluid); the engine's batch (:func:`make_batch`) applies
    the same :func:`pair_gamma` and :func:`pair_friction` on its slot table."""
    eta_of = eta_function(ph)
    seg = jax.ops.segment_sum

    def gamma(m, rho, I, J, g1):
        eta = eta_of(rho)
        return pair_gamma(m[I], m[J], rho[I], rho[J], eta[I], eta[J], g1)

    def force(gam, v, I, J, dx):
        vij = v[I] - v[J]
        fd = jnp.stack(pair_friction(ph, gam, [vij[:, a] for a in range(ph.dim)],
                                     [dx[:, a] for a in range(ph.dim)],
                                     jnp.sum(dx * dx, axis=1)), axis=1)
        ff = seg(fd, I, n, indices_are_sorted=True) - seg(fd, J, n)
        return ff

    return gamma, force


def atom_function(ph: Physics):
    """The per-atom step between the two passes: ``atoms(m, rho, g, nd, eps)`` with g a
    list of d components (each of m's shape; nd broadcast to it) -> (a, h (list of d),
    b, mu_dir, e): a_i = m_i (p_i - kappa |g_i|^2/2)/rho_i^2 - eps D_i/n_i,
    h_i = kappa m_i g_i/rho_i, b_i = eps (D_i/n_i)(m_i - D_i/(2 n_i)), the direct part of
    mu, (f_i + kappa |g_i|^2/2)/rho_i + eps D_i, and the energy per atom
    e_i = m_i (f_i + kappa |g_i|^2/2)/rho_i + (eps/2) D_i^2/n_i (F_h = sum_i e_i)."""
    f_of, df_of = bulk_f(ph.fe)
    kappa, pb = ph.kappa, ph.pb

    def atoms(m, rho, g, nd, eps):
        gg = sum(c * c for c in g)
        f = f_of(rho) - pb
        pr = rho * df_of(rho) - f
        ir = 1.0 / rho
        a = m * (pr - 0.5 * kappa * gg) * ir * ir
        km = kappa * m * ir
        h = [km * c for c in g]
        mudir = (f + 0.5 * kappa * gg) * ir
        D = m * nd - rho
        Dn = D / nd
        a = a - eps * Dn
        b = eps * Dn * (m - 0.5 * Dn)
        e = m * mudir + 0.5 * eps * D * Dn
        return a, h, b, mudir + eps * D, e

    return atoms


def pair_force(g1, g2, dx, mi, mj, ai, aj, bi, bj, hi, hj):
    """F^C of a pair on its atom i (on j the opposite), d components: with
    u = m_j h_i - m_i h_j, [g1 (a_i m_j + a_j m_i + b_i + b_j) - g2 r.u] r + g1 u
    (``dx``, ``hi``, ``hj``: lists of d components)."""
    u = [mj * x - mi * y for x, y in zip(hi, hj)]
    cr = g1 * (ai * mj + aj * mi + bi + bj) - g2 * sum(x * y for x, y in zip(dx, u))
    return [cr * x + g1 * y for x, y in zip(dx, u)]


def pair_mu(w, g1, aj, hj, dx):
    """A pair's term in mu_i: a_j W_ij + g1 h_j.r_ij (mu_j's: the same with i, j
    swapped and -r_ij)."""
    return aj * w + g1 * sum(x * y for x, y in zip(hj, dx))


def image_function(ph: Physics, n: int):
    """One image's evaluation on the half list (not compiled; differentiable: the minimum
    action method takes its vector-Jacobian products): ``one(m, p, I, J, DX, W, G1, G2,
    ND, eps)`` with m (N,), p (N, d) -> (F_h, F^C (N, d), -R v (N, d), mu (N,), (min rho,
    max rho)).  Arguments: masses, momenta, the pair list I, J (Pn,), DX (Pn, d), the
    fixed kernel values W, G1, G2 (Pn,) and number densities ND (N,) of
    :func:`pair_values`, and the penalty eps.  The engine's batch (:func:`make_batch`) is
    the same arithmetic (:func:`atom_function`, :func:`pair_force`, :func:`pair_mu`, the
    friction's :func:`pair_gamma`, :func:`pair_friction`) on the slot table; the two agree
    to round-off (tested).

    Pass 1: rho_i, g_i; the coefficients a_i, h_i, b_i (:func:`atom_function`); pass 2,
    per pair: F^C (:func:`pair_force`), mu_i = (f_i + kappa |g_i|^2/2)/rho_i + eps D_i
    + a_i W(0) + sum_j [a_j W_ij + g1 h_j.r_ij] (+ the j side, a_i W - g1 h_i.r); the
    exact derivatives of F_h (checked against :func:`autodiff_forces` in the tests)."""
    w0 = kernel_functions(ph.dim, ph.sigma, ph.cutoff, ph.tapered)[3]
    atoms = atom_function(ph)
    d = ph.dim
    seg = jax.ops.segment_sum

    def segI(x, I):
        return seg(x, I, n, indices_are_sorted=True)

    if ph.eta is not None:
        fgamma, fforce = friction_functions(ph, n)

    def one(m, p, I, J, dx, w, g1, g2, nd, eps):
        mi, mj = m[I], m[J]
        rho = m * w0 + segI(mj * w, I) + seg(mi * w, J, n)
        gw = -g1[:, None] * dx  # grad W(r_i - r_j)
        g = segI(mj[:, None] * gw, I) - seg(mi[:, None] * gw, J, n)
        a, h, b, mudir, e = atoms(m, rho, [g[:, c] for c in range(d)], nd, eps)
        F = jnp.sum(e)
        X = [dx[:, c] for c in range(d)]
        ai, aj = a[I], a[J]
        hi, hj = [c[I] for c in h], [c[J] for c in h]
        fp = jnp.stack(pair_force(g1, g2, X, mi, mj, ai, aj, b[I], b[J], hi, hj), axis=1)
        fc = segI(fp, I) - seg(fp, J, n)
        mu = (mudir + a * w0 + segI(pair_mu(w, g1, aj, hj, X), I)
              + seg(pair_mu(w, g1, ai, hi, [-x for x in X]), J, n))
        if ph.eta is None:
            ff = jnp.zeros_like(fc)
        else:
            ff = fforce(fgamma(m, rho, I, J, g1), p / m[:, None], I, J, dx)
        return F, fc, ff, mu, jnp.stack([jnp.min(rho), jnp.max(rho)])

    return one


def slot_values(I, J, DX, W, G1, G2, n: int):
    """The engine's slot table (:func:`pyworkflow.arrays.pairs.slot_table`) of the half
    list's pairs and fixed kernel values (numpy, from :func:`pair_values`): ``NB`` (S, N)
    int32, ``DXS`` (S, d, N) = x_a - x_b, ``WS``, ``G1S``, ``G2S`` (S, N); an empty slot
    has W = g1 = g2 = 0 and r = (1, 0, ..) (every pair term of it zero, none divided by
    zero)."""
    import numpy as np

    from pyworkflow.arrays.pairs import slot_table

    pair, side, nb = slot_table(I, J, n)
    full = pair >= 0
    at = np.where(full, pair, 0)
    DX = np.asarray(DX)
    dxs = np.where(full[..., None], side[..., None] * DX[at], 0.0)
    dxs[..., 0][~full] = 1.0
    vals = [np.where(full, np.asarray(v)[at], 0.0) for v in (W, G1, G2)]
    return (nb, np.ascontiguousarray(dxs.transpose(0, 2, 1))) + tuple(vals)


@functools.lru_cache(maxsize=16)
def make_batch(ph: Physics, n: int):
    """The jitted evaluation of K images for N = ``n`` atoms on the slot table
    (:func:`slot_values`): ``batch(M, P, NB, DXS, WS, G1S, G2S, ND, eps)`` with M (K, N),
    P (K, N, d) -> (F_h (K,), F^C (K, N, d), -R v (K, N, d), mu (K, N), (min, max rho)
    (K, 2)).  Cached by (physics, N): engines of the same system share one compiled
    function per K.

    The images are the minor axis of every per-atom array ((N, K): one gather of atom
    b's row serves all images) and the pair sums run over the S slots of the full list
    (``lax.scan``: slot s adds atom a's s-th pair term to a's sum, for all atoms and
    images at once), the style's two passes with the arithmetic of :func:`image_function`;
    no scatter, so the sums run in a fixed order on any device, and the temporaries are
    a few (N, K) arrays (memory flat per particle-image)."""
    w0 = kernel_functions(ph.dim, ph.sigma, ph.cutoff, ph.tapered)[3]
    atoms = atom_function(ph)
    d = ph.dim
    friction = ph.eta is not None
    if friction:
        eta_of = eta_function(ph)

    def batch(M, P, NB, DXS, WS, G1S, G2S, ND, eps):
        m = M.T  # (N, K)
        zero = jnp.zeros_like(m)

        def pass1(carry, slot):
            rho, g = carry
            nb, dx, w, g1 = slot  # (N,), (d, N), (N,), (N,)
            mj = m[nb]
            rho = rho + w[:, None] * mj
            g = tuple(c - (g1 * x)[:, None] * mj for c, x in zip(g, dx))  # grad W = -g1 r
            return (rho, g), None

        (rho, g), _ = jax.lax.scan(pass1, (m * w0, (zero,) * d), (NB, DXS, WS, G1S))
        a, h, b, mudir, e = atoms(m, rho, list(g), ND[:, None], eps)
        if friction:
            eta = eta_of(rho)
            v = [P[:, :, c].T / m for c in range(d)]

        def pass2(carry, slot):
            fc, mu, ff = carry
            nb, dx, w, g1, g2 = slot
            X = [x[:, None] for x in dx]
            w, g1, g2 = w[:, None], g1[:, None], g2[:, None]
            mj, aj, bj = m[nb], a[nb], b[nb]
            hj = [c[nb] for c in h]
            fp = pair_force(g1, g2, X, m, mj, a, aj, b, bj, h, hj)
            fc = tuple(c + f for c, f in zip(fc, fp))
            mu = mu + pair_mu(w, g1, aj, hj, X)
            if friction:
                gam = pair_gamma(m, mj, rho, rho[nb], eta, eta[nb], g1)
                vij = [c - c[nb] for c in v]
                fd = pair_friction(ph, gam, vij, X, sum(x * x for x in X))
                ff = tuple(c + f for c, f in zip(ff, fd))
            return (fc, mu, ff), None

        init = ((zero,) * d, mudir + a * w0, (zero,) * d)
        (fc, mu, ff), _ = jax.lax.scan(pass2, init, (NB, DXS, WS, G1S, G2S))
        return (jnp.sum(e, axis=0), jnp.stack([c.T for c in fc], axis=2),
                jnp.stack([c.T for c in ff], axis=2), mu.T,
                jnp.stack([jnp.min(rho, axis=0), jnp.max(rho, axis=0)], axis=1))

    return jax.jit(batch)


@functools.lru_cache(maxsize=16)
def make_chunked(ph: Physics, n: int, chunk: int):
    """The CPU's evaluation: :func:`make_batch`'s batch applied to ``chunk`` images at a
    time in a loop whose trip count is an argument: ``run(M, P, count, NB, DXS, WS, G1S,
    G2S, ND, eps)`` with M (C, N), P (C, N, d) of a capacity C (a multiple of ``chunk``)
    evaluates the first ``count`` chunks -> the batch's outputs with C rows (the rows
    past count x chunk are zero).  One compilation per capacity serves any number of
    images, and every chunk runs the same compiled loop body, so that an image's bits
    do not depend on how many images its call holds nor on its place among them (the
    same numbers on any number of MPI ranks)."""
    batch = make_batch(ph, n)

    def run(M, P, count, *geom):
        C = M.shape[0]

        def body(c, outs):
            k = c * chunk
            o = batch(jax.lax.dynamic_slice_in_dim(M, k, chunk),
                      jax.lax.dynamic_slice_in_dim(P, k, chunk), *geom)
            return tuple(jax.lax.dynamic_update_slice_in_dim(a, b, k, 0) for a, b in zip(outs, o))

        zero = (jnp.zeros(C), jnp.zeros(P.shape), jnp.zeros(P.shape), jnp.zeros(M.shape),
                jnp.zeros((C, 2)))
        return jax.lax.fori_loop(0, count, body, zero)

    return jax.jit(run)
