"""The ``sph/korteweg`` pair style as JAX functions of the masses at fixed pair geometry.

Same physics as lammps_plugin/pair_sph_korteweg.cpp (doc: lammps_plugin/doc/
pair_sph_korteweg.md), written as the energy and differentiated:

* kernel (lammps_plugin/sph_models.h, :mod:`pyworkflow.physics.kernel`): W(r^2),
  g1 = -W'/r, g2 = (W'' - W'/r)/r^2, with grad W(r) = -g1 r, grad grad W = g2 r r^T - g1 I;
  the tapered kernel through the Taylor remainders R3, R2, R1 of exp as in the style,
  with d/d(r^2) of W, g1, g2 given exactly (custom JVPs: -g1/2, -g2/2, -g3/2), so
  autodiff forms the style's own expressions;
* rho_i = m_i W(0) + sum_j m_j W_ij, g_i = sum_j m_j grad W(r_i - r_j) (half list, both
  sides: ``segment_sum`` over i and over j);
* F_h = sum_i m_i [(f(rho_i) - pb)/rho_i + kappa |g_i|^2/(2 rho_i)]
  + (eps/2) sum_i D_i^2/n_i, D_i = m_i n_i - rho_i, n_i = sum_j W_ij (``stabilize``);
* mu = dF_h/dm (energy/mass) and F^C = -dF_h/dr (energy/length) by reverse-mode
  autodiff of F_h in the masses and the pair displacements dx_p = x_i - x_j
  (F^C_k = -sum_p dF/d(dx_p) (delta_{k i_p} - delta_{k j_p}));
* friction (not a gradient, written out): -R v = sum_j -gamma_ij [alpha v_ij + beta
  e_ij (e_ij . v_ij)], gamma_ij = m_i m_j g1 / (rho_i rho_j) (eta_i + eta_j)/2,
  alpha = 1, beta = d + 2, eta(rho) linear between (r1, eta_v) and (r2, eta_l), never
  below min(eta_v, eta_l).

:func:`make_batch` returns one jitted function of K images (masses (K, N), momenta
(K, N, d)) -> F_h (K,), F^C (K, N, d), -R v (K, N, d), mu (K, N), min rho (K,).
Everything is float64 (``jax_enable_x64`` is switched on when this module is imported).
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
    """(w, g1, w0): W(r^2) and g1(r^2) = -W'/r as JAX functions of r^2 < rc^2 (1/length^d,
    1/length^(d+2)), and W(0)."""
    c = norm(dim, sigma, rc, tapered)
    s2 = 1.0 / (sigma * sigma)
    two = 2.0 * s2
    if not tapered:
        def w(rsq):
            return c * jnp.exp(-rsq * s2)

        def g1(rsq):  # d/dr^2 of 2 W / s^2 is -(2/s^2) W / s^2: plain autodiff is exact
            return two * w(rsq)

        return w, g1, c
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
    return w, g1, float(ceQ * r3(jnp.asarray(rc * rc * s2)))


def bulk_f(fe):
    """f(rho) (energy/length^d) of the style's ``fe`` tuple as a JAX function."""
    name = fe[0]
    if name == "doublewell":
        A, rv, rl = map(float, fe[1:])

        def f(r):
            u, v = r - rv, r - rl
            return A * u * u * v * v

        return f
    if name == "vdw":
        kT, a, b = map(float, fe[1:])

        def f(r):
            return kT * r * jnp.log(r / (1.0 - b * r)) - a * r * r

        return f
    raise ValueError(f"unknown free-energy model {name!r} (known: doublewell, vdw)")


@functools.lru_cache(maxsize=16)
def make_batch(ph: Physics, n: int):
    """The jitted evaluation of K images for N = ``n`` atoms:
    ``batch(M, P, I, J, DX, eps)`` with M (K, N), P (K, N, d), the pair list I, J (Pn,),
    DX (Pn, d) and the penalty eps -> (F_h (K,), F^C (K, N, d), -R v (K, N, d),
    mu (K, N), min_i rho_i (K,)).  Cached by (physics, N): engines of the same system
    share one compiled function per number of images."""
    w_of, g1_of, w0 = kernel_functions(ph.dim, ph.sigma, ph.cutoff, ph.tapered)
    f_of = bulk_f(ph.fe)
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

    grad = jax.value_and_grad(energy, argnums=(0, 1), has_aux=True)

    def one(m, p, I, J, dx, eps):
        (F, rho), (mu, G) = grad(m, dx, I, J, eps)
        fc = -(seg(G, I, n, indices_are_sorted=True) - seg(G, J, n))
        if ph.eta is None:
            ff = jnp.zeros_like(fc)
        else:
            (ev, el), (r1, r2) = ph.eta, ph.etarho
            eta = jnp.maximum(ev + (el - ev) * (rho - r1) / (r2 - r1), min(ev, el))
            v = p / m[:, None]
            rsq = jnp.sum(dx * dx, axis=1)
            gam = m[I] * m[J] * g1_of(rsq) / (rho[I] * rho[J]) * 0.5 * (eta[I] + eta[J])
            vij = v[I] - v[J]
            evr = jnp.sum(dx * vij, axis=1) / rsq
            fd = -gam[:, None] * (vij + (ph.dim + 2.0) * evr[:, None] * dx)
            ff = seg(fd, I, n, indices_are_sorted=True) - seg(fd, J, n)
        return F, fc, ff, mu, jnp.min(rho)

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None, None, None, None)))
