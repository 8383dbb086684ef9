"""Voronoi quadrature and the sparse remap operators (pyworkflow.fixedpos.remap).

The remapped update of an image by the sparse B, Q operators must equal the
computation on the quadrature grid (interpolate the field rate of eq. (15) on the grid
points, then integrate it over the cells) to round-off (DESIGN.md §3 (viii): 1e-14),
and the normalized operators must conserve mass and momentum exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from pyworkflow.physics.kernel import Kernel, norm
from pyworkflow.physics.lattice import hex_lattice, positions, square_lattice
from pyworkflow.fixedpos.remap import Geometry


def geometry(dim=2, n=12, h=0.5, q=2, normalize=True):
    box = (n * h,) * dim
    x = square_lattice(box, h)
    return Geometry(x, box, Kernel(dim, 1.2 * h, 3.6 * h), h, q, normalize=normalize)


def random_image(g, seed=0):
    rng = np.random.default_rng(seed)
    n, d = g.n, g.dim
    m = g.volume * rng.uniform(1.0, 2.0, n)
    P = rng.normal(0, 0.1, (n, d)) * m[:, None]
    rdot = rng.normal(0, 1.0, (n, d))
    pdot = rng.normal(0, 1.0, (n, d))
    return m, P, rdot, pdot


@pytest.mark.parametrize("dim", [2, 3])
def test_sparse_update_equals_grid_computation(dim):
    """field_rate (sparse products) = cell integrals of the grid field rates, for the
    plain (unnormalized) quadrature operators: 1e-13 relative (round-off of sums of
    ~1e3 terms)."""
    g = geometry(dim=dim, n=12 if dim == 2 else 7, normalize=False)
    m, P, rdot, pdot = random_image(g)
    dm, dP = g.field_rate(m, P, rdot, pdot)
    # on the grid: d rho_I(x) = -sum_k m_k gradW(x - r_k) . rdot_k
    #              d m_I(x)   = sum_k [pdot_k W(x - r_k) - P_k (gradW(x - r_k) . rdot_k)]
    G = g.G
    drho = -sum(G[a] @ (m * rdot[:, a]) for a in range(dim))
    dmom = np.stack([g.K @ pdot[:, a] - sum(G[b] @ (P[:, a] * rdot[:, b]) for b in range(dim))
                     for a in range(dim)], axis=1)
    dm_grid = g.cell_integral(drho)
    dP_grid = g.cell_integral(dmom)
    assert np.abs(dm - dm_grid).max() <= 1e-13 * np.abs(dm_grid).max()
    assert np.abs(dP - dP_grid).max() <= 1e-13 * np.abs(dP_grid).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_normalized_operators_conserve_mass_and_momentum(dim):
    g = geometry(dim=dim, n=12 if dim == 2 else 7)
    assert np.allclose(np.asarray(g.B.sum(axis=0)).ravel(), 1.0, rtol=0, atol=1e-14)
    for Qa in g.Q:
        assert np.abs(np.asarray(Qa.sum(axis=0)).ravel()).max() < 1e-14
    m, P, rdot, pdot = random_image(g, seed=3)
    dm, dP = g.field_rate(m, P, rdot, pdot)
    assert abs(dm.sum()) <= 1e-13 * np.abs(dm).sum()
    # total momentum changes by the total particle force only
    np.testing.assert_allclose(dP.sum(axis=0), pdot.sum(axis=0), rtol=0, atol=1e-12 * np.abs(pdot).sum())
    # the normalization is a small correction: the truncated kernel integrates to 1
    # over the box up to the quadrature error
    assert g.kernel_mass_error < 1e-3


def test_cells_tile_the_box_and_uniform_fields_remap_exactly():
    for lattice in ("square", "hex"):
        box = (6.0, 6.0 * np.sqrt(3) / 2 * 2) if lattice == "hex" else (6.0, 6.0)
        x = positions(box, 0.5, lattice)
        g = Geometry(x, box, Kernel(2, 0.6, 1.8), 0.5, 4)
        assert g.volume.sum() == pytest.approx(np.prod(box), rel=1e-12)
        # equal Voronoi cells on a perfect lattice (hex: up to the grid resolution)
        spread = (g.volume.max() - g.volume.min()) / g.volume.mean()
        assert spread < (1e-12 if lattice == "square" else 0.15), (lattice, spread)
        m = g.sample(lambda p: np.full(len(p), 1.3))
        assert m.sum() == pytest.approx(1.3 * np.prod(box), rel=1e-12)


def test_lattices_and_kernel_normalization():
    x = square_lattice((4.0, 3.0), 0.5)
    assert x.shape == (48, 2) and x.min() == 0.25
    with pytest.raises(ValueError, match="not a multiple of the spacing"):
        square_lattice((4.1, 3.0), 0.5)
    xh = hex_lattice((3.0, 3 * np.sqrt(3)), 0.5)
    d = np.linalg.norm(xh[:, None] - xh[None], axis=-1)
    d[d == 0] = np.inf
    assert d.min() == pytest.approx(0.5)
    xf = hex_lattice((np.sqrt(2) * 2, np.sqrt(2) * 2, np.sqrt(2) * 2), 1.0)
    assert len(xf) == 32
    # c normalizes the integral over the ball of radius rc (radial quadrature)
    r = np.linspace(0, 1.8, 200001)
    for dim, shell in ((2, 2 * np.pi * r), (3, 4 * np.pi * r**2)):
        c = norm(dim, 0.6, 1.8, taper=False)
        assert np.trapezoid(c * np.exp(-r**2 / 0.36) * shell, r) == pytest.approx(1.0, rel=1e-9)
