"""The discretization of a scene: whole lattice periods per box side, the particle
count, and the kernel sum of a uniform lattice (1 in the continuum) as the test that
the kernel resolves the lattice."""

from __future__ import annotations

import math

import numpy as np

from pyworkflow.errors import SceneError

LATTICE_SUM_TOL = 0.05  # largest |kernel sum of a uniform lattice - 1| accepted


def lattice_periods(dimension, spacing, lattice):
    """Per axis: (period, what) of the lattice, and the particles per period cell."""
    if lattice == "square":
        return [(spacing, "spacing")] * dimension, 1
    if dimension == 2:
        return [(spacing, "spacing"), (spacing * math.sqrt(3), "double row height sqrt(3)*spacing")], 2
    a = spacing * math.sqrt(2)
    return [(a, "fcc cell sqrt(2)*spacing")] * 3, 4


def lattice_counts(s) -> list:
    """Lattice periods per axis (integers); raises SceneError naming ``box[i]``."""
    per, _ = lattice_periods(s.dimension, s.particles.spacing, s.particles.lattice)
    counts = []
    for i, (L, (a, what)) in enumerate(zip(s.box, per)):
        k = L / a
        if not math.isfinite(k) or k > 1e9:
            raise SceneError(f"'box[{i}]' = {L!r} holds {k:.3g} lattice periods of "
                             f"'particles.spacing' = {s.particles.spacing!r}: far beyond any machine")
        n = round(k)
        if n < 1 or abs(k - n) > 1e-6 * max(1.0, k):
            raise SceneError(f"'box[{i}]' = {L!r} is not a multiple of the {what} {a:.6g} "
                             f"('particles.spacing' = {s.particles.spacing!r}; nearest fitting "
                             f"length: {max(1, n) * a:.6g})")
        counts.append(int(n))
    return counts


def particle_count(s) -> int:
    """The fluid's particles: the lattice's sites, less a patterned wall's solid."""
    _, per_cell = lattice_periods(s.dimension, s.particles.spacing, s.particles.lattice)
    n = per_cell * math.prod(lattice_counts(s))
    w = getattr(s, "wall", None)
    if w is not None and w.pattern is not None:
        from pyworkflow.physics.pattern import fluid_volume

        n = int(round(n * fluid_volume(s) / math.prod(s.box)))
    return n


def kernel_lattice_error(dimension, lattice, spacing, sigma, rc, taper=False) -> float:
    """Kernel sum of a uniform lattice minus 1: sum_j W(r_j) v_p - 1 over the lattice
    points r_j around a particle (v_p: volume per particle).  It is 0 in the continuum;
    a large value means the particles hardly see each other (sigma << spacing)."""
    from pyworkflow.physics.kernel import Kernel

    R = min(rc, 8.0 * sigma)  # exp(-64): nothing beyond
    if R / spacing > 25:  # sigma > 3 spacing: aliasing error ~ exp(-pi^2 sigma^2/h^2)
        return 0.0
    k = Kernel(dimension, sigma, rc, taper)
    m = int(math.ceil(2 * R / spacing)) + 1
    rng = np.arange(-m, m + 1)
    if lattice == "square":
        n = np.stack(np.meshgrid(*[rng] * dimension, indexing="ij"), -1).reshape(-1, dimension)
        pts, v = n * spacing, spacing**dimension
    elif dimension == 2:
        i, j = np.meshgrid(rng, rng, indexing="ij")
        pts = np.stack([(i + 0.5 * j).ravel(), (j * math.sqrt(3) / 2).ravel()], 1) * spacing
        v = math.sqrt(3) / 2 * spacing**2
    else:
        b = np.array([[1, 1, 0], [1, 0, 1], [0, 1, 1]]) * (spacing / math.sqrt(2))
        n = np.stack(np.meshgrid(rng, rng, rng, indexing="ij"), -1).reshape(-1, 3)
        pts, v = n @ b, spacing**3 / math.sqrt(2)
    r2 = np.einsum("ij,ij->i", pts, pts)
    with np.errstate(over="ignore", invalid="ignore"):
        return float(k.w(r2).sum() * v - 1.0)


def check_discretization(s) -> None:
    """Whole lattice periods, a cutoff of at least 2 sigma, a kernel sum of a uniform
    lattice within LATTICE_SUM_TOL of 1 (SceneError naming the key)."""
    p = s.particles
    lattice_counts(s)
    if p.rc < 2 * p.sigma:
        jump = math.exp(-((p.rc / p.sigma) ** 2))
        raise SceneError(f"'particles.cutoff' = {p.cutoff!r} is below 2 sigma = {2 * p.sigma:.6g}: "
                         f"the truncated Gaussian jumps by {100 * jump:.3g} % of its peak at the "
                         f"cutoff (use 2 sigma, the seed's value, or the default 3 sigma)")
    err = kernel_lattice_error(s.dimension, p.lattice, p.spacing, p.sigma, p.rc, p.kernel == "tapered")
    if not abs(err) <= LATTICE_SUM_TOL:
        raise SceneError(
            f"'particles.sigma' = {p.sigma!r} is too small for 'particles.spacing' = {p.spacing!r} "
            f"(sigma/spacing = {p.sigma / p.spacing:.3g}): the kernel sum of a uniform lattice, 1 in "
            f"the continuum, is off by {100 * abs(err):.3g} % (more than {100 * LATTICE_SUM_TOL:g} %), "
            f"so the particles hardly overlap and the discrete free energy means nothing; use "
            f"sigma >= 0.75 spacing (the scenes use 1.2)")
