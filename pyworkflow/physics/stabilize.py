"""The grid-scale mass penalty of the path method (pair style keyword ``stabilize``).

Why
---
At fixed positions the path method's state is the particle masses m_i.  The discrete
free energy F_h of the pair style sees them only through the kernel sums
rho_i = sum_j m_j W_ij and g_i = sum_j m_j grad W_ij.  For a mass mode of lattice wave
vector k on a uniform state of density rho the second variation of F_h per unit
|dm_k|^2 (times the volume per particle) is the lattice symbol

    S_h(k) = f''(rho) w^2 + 2 (p~/rho^2) w (1 - w) + kappa |g^|^2,

with w = w(k) the lattice transform of the kernel (w(0) = 1), g^ that of grad W and
p~ = p - kappa |grad rho|^2 / 2 the SPH pressure (the 2 p~/rho^2 w term comes from the
particle volumes m_i/rho_i).  At grid scale w is small (~0.03 for sigma = 1.2 spacings)
and g^ vanishes at the lattice Nyquist points, so S_h is dominated by the linear
2 (p~/rho^2) w: *negative* wherever p~ < 0, i.e. inside every interface (DESIGN.md §3
(v), (vi); README "The ratio-10 droplet drift, diagnosed").  The droplet endpoint is
then a saddle of F_h with many grid-scale unstable directions: its masses drift.

The remedy is the penalty of the pair style (hourglass control, in the language of
finite elements)

    E_s = (eps/2) sum_i D_i^2 / n_i,   D_i = m_i n_i - rho_i,   n_i = sum_j W_ij,

which adds eps (1 - w)^2 to S_h: ~eps at grid scale, O(eps sigma^4 k^4) for smooth
fields (the bias of the barrier is fourth order in sigma, measured in the README), and
exactly zero for equal masses (dynamics of an ordinary fluid is unchanged).

:func:`required_penalty` computes the smallest eps that makes S_h + eps (1 - w)^2 >= 0
on every grid-scale mode (w(k) <= 1/2) that the continuum itself keeps stable
(f'' + kappa |k|^2 > 0), over the densities between the two binodal ones, with p~
of the planar equilibrium interface (kappa |grad rho|^2 / 2 = omega(rho), the excess
grand-potential density).  :func:`auto_penalty` is the scene default: twice that.
"""

from __future__ import annotations

import math

import numpy as np

SAFETY = 3.0  # "auto" = SAFETY x the smallest stabilizing eps (margin for curved interfaces)
GRID_SCALE = 0.5  # modes the kernel smooths to w(k) <= this are "grid-scale"


def primitive_vectors(dimension: int, lattice: str, spacing: float) -> np.ndarray:
    """Rows: primitive vectors of the particle lattice (as pyworkflow.physics.lattice builds it)."""
    if lattice == "square":
        return spacing * np.eye(dimension)
    if dimension == 2:
        return spacing * np.array([[1.0, 0.0], [0.5, math.sqrt(3) / 2]])
    return spacing / math.sqrt(2) * np.array([[1.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])


def lattice_symbols(kernel, dimension, lattice, spacing, nk=None):
    """Lattice transforms of the kernel on a grid of wave vectors of the Brillouin zone.

    Returns (k (M, d) reduced to the first zone, w (M,), g (M, d)) with
    w(k) = v sum_j W(r_j) cos(k.r_j), g(k) = v sum_j grad W(r_j) sin(k.r_j) over the
    lattice points r_j within the cutoff (v: volume per particle).
    """
    A = primitive_vectors(dimension, lattice, spacing)
    v = abs(np.linalg.det(A))
    m = int(math.ceil(kernel.rc / (spacing * (0.5 if lattice != "square" else 1.0)))) + 1
    rng = np.arange(-m, m + 1)
    n = np.stack(np.meshgrid(*[rng] * dimension, indexing="ij"), -1).reshape(-1, dimension)
    r = n @ A
    r2 = np.einsum("ij,ij->i", r, r)
    keep = r2 < kernel.rc**2
    r, r2 = r[keep], r2[keep]
    W = kernel.w(r2)
    _, dwdu = kernel._w_and_dwdu(r2)
    gW = (2.0 / kernel.sigma**2) * dwdu[:, None] * r  # grad W(r)
    B = 2 * math.pi * np.linalg.inv(A).T  # reciprocal basis (rows)
    nk = nk or (48 if dimension == 2 else 16)
    th = (np.arange(nk) + 0.5) / nk - 0.5
    frac = np.stack(np.meshgrid(*[th] * dimension, indexing="ij"), -1).reshape(-1, dimension)
    k = frac @ B
    # reduce to the first zone (shortest k - G), for the continuum criterion only
    shifts = np.stack(np.meshgrid(*[np.arange(-1, 2)] * dimension, indexing="ij"), -1).reshape(-1, dimension) @ B
    cand = k[:, None, :] - shifts[None, :, :]
    best = np.argmin(np.einsum("mgd,mgd->mg", cand, cand), axis=1)
    kz = cand[np.arange(len(k)), best]
    phase = k @ r.T
    w = v * (np.cos(phase) @ W)
    g = v * (np.sin(phase) @ gW)
    return kz, w, g


def required_penalty(scene, nk=None, nrho=200, background=True) -> float:
    """Smallest eps >= 0 with S_h + eps (1 - w)^2 >= 0 on the grid-scale modes that the
    continuum keeps stable, for densities between the binodal ones (energy x volume /
    mass^2: the unit of f''; reduced units of the scene).  ``background=False`` leaves
    the scene's background pressure out (it adds to p~)."""
    from pyworkflow.physics.kernel import Kernel

    fl, pa = scene.fluid, scene.particles
    model = fl.free_energy
    kern = Kernel(scene.dimension, pa.sigma, pa.rc, pa.kernel == "tapered")
    kz, w, g = lattice_symbols(kern, scene.dimension, pa.lattice, pa.spacing, nk)
    k2 = np.einsum("ij,ij->i", kz, kz)
    g2 = np.einsum("ij,ij->i", g, g)
    grid = w <= GRID_SCALE
    kz, w, g2, k2 = kz[grid], w[grid], g2[grid], k2[grid]
    lo, hi = model.binodal()
    rho = np.linspace(lo, hi, nrho)
    pb = fl.background_pressure if background else 0.0
    ptil = model.p(rho) + pb - np.maximum(model.omega(rho), 0.0)
    f2 = model.d2f(rho)
    S = (f2[:, None] * w**2 + 2 * (ptil / rho**2)[:, None] * w * (1 - w)
         + fl.kappa * g2[None, :])
    stable = (f2[:, None] + fl.kappa * k2[None, :]) > 0
    need = np.where(stable, -S / (1 - w) ** 2, 0.0)
    return float(max(need.max(), 0.0))


def auto_penalty(scene) -> float:
    """The scene default of ``particles.stabilize = "auto"``: SAFETY x
    :func:`required_penalty` (0 if the discretization needs none)."""
    return SAFETY * required_penalty(scene)


def raised_penalty(scene, eps: float) -> float:
    """The next penalty to try when the minimization of F_h ran away at ``eps``: 2 eps,
    or, from 0 (a background pressure makes the uniform-state criterion vanish, yet
    interfaces can still run away), the "auto" value of the scene without it."""
    if eps > 0:
        return 2.0 * eps
    return SAFETY * required_penalty(scene, background=False)
