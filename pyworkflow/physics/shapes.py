"""Shape of a droplet in a density field: centre, liquid mass, aspect ratio and tilt.

The droplet is the region inside the contour rho = rho_mid (default (rho_v + rho_l)/2)
of a density field sampled on a regular periodic grid.  To resolve deformations smaller
than a grid cell, each cell counts with the smooth indicator

    phi = clip((rho - rho_mid) / (2 delta) + 1/2, 0, 1),   delta = (max rho - min rho)/4,

(1 well inside, 0 in the vapor, linear across the contour), and the second moments

    I_ab = (1/A) sum_cells phi d_a d_b dV,   A = sum phi dV,   d = minimum-image offset
                                                               from the centre,

give the principal axes: for an ellipse of semi-axes
a >= b, I = R diag(a^2, b^2)/4 R^T, so

* ``aspect`` = sqrt(lambda_1/lambda_2) = a/b (1 for a circle);
* ``taylor`` = (a - b)/(a + b), Taylor's deformation parameter;
* ``tilt`` = angle of the major axis from +x, in degrees, in (-90, 90] (in 3D: of its
  projection on the xy plane, the plane of the shear);
* ``radius`` = sqrt(A/pi) (2D) or (3V/(4 pi))^(1/3) (3D): the equivalent radius.

A diffuse nucleus (a transition state near the spinodal) may nowhere reach rho_mid;
:func:`image_shape` then measures the half-excess contour rho = (min + max)/2 of the
field instead and says so in ``level``.

The centre is the phi-weighted circular (periodic) mean on each axis, so a droplet
across the periodic boundary is measured correctly.  The liquid mass is sum rho dV over
the cells with rho > rho_mid (sharp contour).  Units: lengths as the grid, angles in degrees, mass as
rho * volume.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class DropletShape:
    centre: tuple  # (d,) length
    radius: float  # equivalent radius (length)
    aspect: float  # a/b >= 1
    taylor: float  # (a - b)/(a + b)
    tilt: float  # degrees from +x, (-90, 90]
    liquid_mass: float  # mass inside the contour
    area: float  # area (2D) or volume (3D) inside the contour
    found: bool = True  # False when no cell is inside the contour
    level: float = float("nan")  # the density of the contour (mass/length^d)

    def as_dict(self):
        return asdict(self)


def ball_radius(volume: float, dim: int) -> float:
    """Radius (length) of the d-dimensional ball of the given volume (area in 2D; in 1D
    the half-width of a slab of that length)."""
    if dim == 1:
        return volume / 2
    if dim == 2:
        return math.sqrt(volume / math.pi)
    return (3 * volume / (4 * math.pi)) ** (1 / 3)


def mass_balance_radius(rho_mean, rho_v, rho_l, volume, dim) -> float:
    """Radius of a sharp droplet at rho_l in vapor at rho_v that holds all the mass of a
    box of ``volume`` at ``rho_mean`` above rho_v (length)."""
    return ball_radius((rho_mean - rho_v) / (rho_l - rho_v) * volume, dim)


def periodic_mean(coord, weights, length):
    """Circular mean of coordinates on a periodic axis of ``length`` (in [0, length))."""
    a = 2 * np.pi * np.asarray(coord) / length
    c = np.sum(weights * np.cos(a))
    s = np.sum(weights * np.sin(a))
    return float(np.mod(np.arctan2(s, c) * length / (2 * np.pi), length))


def droplet_shape(rho, points, box, dv, rho_mid) -> DropletShape:
    """Shape of the region rho > rho_mid.

    rho (n,) density at the (n, d) grid ``points`` of cell volume ``dv`` in the periodic
    ``box`` (d lengths).
    """
    rho = np.asarray(rho, dtype=float).ravel()
    x = np.asarray(points, dtype=float)
    box = np.asarray(box, dtype=float)
    d = x.shape[1]
    inside = rho > rho_mid
    if not np.any(inside):
        nan = float("nan")
        return DropletShape(tuple([nan] * d), 0.0, nan, nan, nan, 0.0, 0.0, found=False,
                            level=float(rho_mid))
    delta = 0.25 * (rho.max() - rho.min())
    phi = np.clip((rho - rho_mid) / (2 * delta) + 0.5, 0.0, 1.0)
    sel = phi > 0
    xi, w = x[sel], phi[sel]
    c = np.array([periodic_mean(xi[:, a], w, box[a]) for a in range(d)])
    off = xi - c
    off -= box * np.round(off / box)
    shift = (w @ off) / w.sum()  # the circular mean is a start: move to the centroid
    c, off = np.mod(c + shift, box), off - shift
    I = (off * w[:, None]).T @ off / w.sum()
    lam, vec = np.linalg.eigh(I)
    lam = np.maximum(lam, 0.0)
    l1, l2 = lam[-1], lam[-2]
    major = vec[:, -1]
    tilt = math.degrees(math.atan2(major[1], major[0]))
    if tilt <= -90:
        tilt += 180
    elif tilt > 90:
        tilt -= 180
    a, b = math.sqrt(l1), math.sqrt(l2) if l2 > 0 else 0.0
    area = float(w.sum() * dv)
    radius = math.sqrt(area / math.pi) if d == 2 else (3 * area / (4 * math.pi)) ** (1 / 3)
    return DropletShape(tuple(float(v) for v in c), radius, a / b if b > 0 else float("inf"),
                        (a - b) / (a + b) if a + b > 0 else 0.0, tilt,
                        float(np.sum(rho[inside]) * dv), area, level=float(rho_mid))


def image_shape(geometry, m, rho_mid) -> DropletShape:
    """Shape of an image (masses m (N,)) from its interpolated density rho_I on the
    quadrature grid of ``geometry`` (a :class:`pyworkflow.fixedpos.remap.Geometry`): the
    contour rho_mid, or the half-excess contour (min + max)/2 where the field stays
    below rho_mid (a diffuse nucleus)."""
    rho = geometry.interpolate(m)
    level = rho_mid if rho.max() > rho_mid else 0.5 * (rho.min() + rho.max())
    return droplet_shape(rho, geometry.points, geometry.box, geometry.dv, level)
