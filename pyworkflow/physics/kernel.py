"""The truncated Gaussian SPH kernel of the pair style, in numpy.

With u = r^2/sigma^2 and Q = rc^2/sigma^2, for r < rc:
  gaussian: W = c exp(-u);
  tapered:  W = c [exp(-u) - e^-Q (1 - (u - Q) + (u - Q)^2 / 2)]  (W, W', W'' vanish at rc);
c normalizes the integral of W over the d-dimensional ball of radius rc to 1 (same
as lammps_plugin/sph_models.h).  The tapered kernel is evaluated as in the pair style,
W = c e^-Q R3(x) and dW/du = -c e^-Q R2(x) with x = (rc^2 - r^2)/sigma^2 and R_n the
Taylor remainders of exp (:func:`remainder3`), which keep their sign and relative
accuracy up to the cutoff.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


def norm(dim: int, sigma: float, rc: float, taper: bool = True) -> float:
    """Kernel constant c (1/length^d)."""
    Q = (rc / sigma) ** 2
    q = math.sqrt(Q)
    eQ = math.exp(-Q)
    if dim == 2:
        integral = math.pi * (1.0 - eQ)
        if taper:
            integral -= math.pi * eQ * (Q + Q * Q / 2 + Q**3 / 6)
    else:
        g32 = 0.5 * math.sqrt(math.pi) * math.erf(q) - q * eQ  # lower gamma(3/2, Q)
        poly = 0.0
        if taper:
            poly = (1 + Q + Q * Q / 2) * (2 / 3) * Q * q - (1 + Q) * 0.4 * Q * Q * q + Q**3 * q / 7
        integral = 2 * math.pi * (g32 - eQ * poly)
    return 1.0 / (integral * sigma**dim)


def remainder3(x):
    """R3(x) = e^x - 1 - x - x^2/2 for x >= 0, to full relative precision (array).

    Power series (18 terms) for x < 1, ``expm1`` beyond; the pair style's
    ``Kernel::remainder3`` does the same in C++."""
    x = np.asarray(x, dtype=float)
    s = np.ones_like(x)
    for n in range(20, 3, -1):
        s = 1.0 + s * x / n
    small = x * x * x / 6.0 * s
    with np.errstate(over="ignore", invalid="ignore"):
        large = np.expm1(x) - x - 0.5 * x * x
    return np.where(x < 1.0, small, large)


def pairs(points, centres, box, rc):
    """All (point p, centre k) with periodic distance < rc (strictly).

    Returns (p, k, dx) with dx = minimum-image points[p] - centres[k], shape (n, d).
    """
    box = np.asarray(box, dtype=float)
    tp = cKDTree(np.mod(points, box), boxsize=box)
    tc = cKDTree(np.mod(centres, box), boxsize=box)
    rec = tp.sparse_distance_matrix(tc, rc, output_type="ndarray")
    p, k = rec["i"].astype(np.int64), rec["j"].astype(np.int64)
    dx = points[p] - centres[k]
    dx -= box * np.round(dx / box)
    inside = np.einsum("ij,ij->i", dx, dx) < rc * rc  # strictly inside, as in the pair style
    p, k, dx = p[inside], k[inside], dx[inside]
    return p, k, dx


class Kernel:
    """Kernel of width ``sigma`` and cutoff ``rc`` in ``dim`` dimensions."""

    def __init__(self, dim: int, sigma: float, rc: float, taper: bool = True):
        self.dim, self.sigma, self.rc, self.taper = dim, sigma, rc, bool(taper)
        self.c = norm(dim, sigma, rc, taper)
        self.Q = (rc / sigma) ** 2
        self.eQ = math.exp(-self.Q)

    @classmethod
    def from_scene(cls, scene):
        """The kernel of a scene's [particles] table."""
        pa = scene.particles
        return cls(scene.dimension, pa.sigma, pa.rc, pa.kernel == "tapered")

    def _w_and_dwdu(self, r2):
        """W and dW/du (u = r^2/sigma^2) at squared distances r2 < rc^2 (arrays)."""
        r2 = np.asarray(r2, dtype=float)
        if not self.taper:
            e = self.c * np.exp(-r2 / self.sigma**2)
            return e, -e
        x = np.maximum((self.rc**2 - r2) / self.sigma**2, 0.0)
        ceQ = self.c * self.eQ
        w = ceQ * remainder3(x)
        return w, -(w + ceQ * 0.5 * x * x)

    def w(self, r2):
        return np.where(r2 < self.rc**2, self._w_and_dwdu(np.asarray(r2, dtype=float))[0], 0.0)

    def matrices(self, points, centres, box):
        """Sparse W(x_p - r_k) (npoints x ncentres) and its gradient (list of d)."""
        p, k, dx = pairs(points, centres, box, self.rc)
        r2 = np.einsum("ij,ij->i", dx, dx)
        w, dwdu = self._w_and_dwdu(r2)
        g = 2.0 / self.sigma**2 * dwdu  # grad W = (dW/du)(2/sigma^2) r
        shape = (len(points), len(centres))
        W = sp.csr_matrix((w, (p, k)), shape=shape)
        G = [sp.csr_matrix((g * dx[:, a], (p, k)), shape=shape) for a in range(self.dim)]
        return W, G
