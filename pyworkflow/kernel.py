"""The truncated Gaussian SPH kernel of the pair style, in numpy.

W(r) = c exp(-r^2/sigma^2) for r < rc, with c normalizing its integral over the
d-dimensional ball of radius rc to 1 (same as lammps_plugin/sph_models.h).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


def norm(dim: int, sigma: float, rc: float) -> float:
    """Kernel constant c (1/length^d)."""
    q = rc / sigma
    eq = math.exp(-q * q)
    if dim == 2:
        return 1.0 / (math.pi * sigma**2 * (1.0 - eq))
    return 1.0 / (math.pi**1.5 * sigma**3 * (math.erf(q) - 2 * q / math.sqrt(math.pi) * eq))


def pairs(points, centres, box, rc):
    """All (point p, centre k) with periodic distance < rc.

    Returns (p, k, dx) with dx = minimum-image points[p] - centres[k], shape (n, d).
    """
    box = np.asarray(box, dtype=float)
    tp = cKDTree(np.mod(points, box), boxsize=box)
    tc = cKDTree(np.mod(centres, box), boxsize=box)
    rec = tp.sparse_distance_matrix(tc, rc, output_type="ndarray")
    p, k = rec["i"].astype(np.int64), rec["j"].astype(np.int64)
    dx = points[p] - centres[k]
    dx -= box * np.round(dx / box)
    return p, k, dx


class Kernel:
    """Kernel of width ``sigma`` and cutoff ``rc`` in ``dim`` dimensions."""

    def __init__(self, dim: int, sigma: float, rc: float):
        self.dim, self.sigma, self.rc = dim, sigma, rc
        self.c = norm(dim, sigma, rc)

    def w(self, r2):
        return np.where(r2 < self.rc**2, self.c * np.exp(-r2 / self.sigma**2), 0.0)

    def matrices(self, points, centres, box):
        """Sparse W(x_p - r_k) (npoints x ncentres) and its gradient (list of d)."""
        p, k, dx = pairs(points, centres, box, self.rc)
        r2 = np.einsum("ij,ij->i", dx, dx)
        w = self.c * np.exp(-r2 / self.sigma**2)
        shape = (len(points), len(centres))
        W = sp.csr_matrix((w, (p, k)), shape=shape)
        G = [sp.csr_matrix((-2.0 / self.sigma**2 * w * dx[:, a], (p, k)), shape=shape)
             for a in range(self.dim)]
        return W, G
