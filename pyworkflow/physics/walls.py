"""Flat walls of a scene's ``[wall]`` table (DESIGN.md §6, §7): the solid particles, the
LAMMPS box that holds them, the wetting parameter eps_w of the pair style's wall model
(``pair_coeff 2 2 solid``, ``pair_coeff 1 2 wall eps_w``; doc "Walls and wetting") and the
initial sessile droplet.

Geometry.  ``box`` is the fluid's domain; along the wall's normal axis a (``normal`` =
"x", "y", "z") the walls are the planes at 0 and at L_a and the fluid's lattice is the
scene's (rows at (j + 1/2) dx).  The solid is one slab of ``rows`` lattice rows (the
same square lattice continued, rows at L_a + (j + 1/2) dx, j < rows) of thickness
t = rows dx >= the kernel cutoff, in a LAMMPS box that is periodic on every axis with
length L_a + t on the normal axis: the slab is the upper wall's solid and, across the
periodic boundary, the lower wall's (its rows at -(j + 1/2) dx).  Since t >= rc no
fluid pair crosses the slab, so each fluid atom sees its own wall and never the fluid
beyond it; one slab serves both walls (half the solid atoms of two layers), and the pair
style runs in a periodic box as in every other scene (no shrink-wrapped boundary, the
same ghost exchange, the multi-image mode unchanged).

Solid masses: rho_s dx^d per atom (``solid_density``, default 2 rho_v: the particle wall
nearest to neutral among the rho_s at which the continuum's eps_w = 0 is neutral).  eps_w comes from the
continuum's Young map of this fluid, kernel, rho_s and background pressure
(:func:`pyworkflow.continuum.wall.wetting`); with pb = 0 and rho_s <= 2 rho_v the
neutral wall (90 degrees) is eps_w = 0.

Units: lj (lengths, densities mass/length^d, eps_w energy/mass^2 x length^d).
"""

from __future__ import annotations

import math

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}
SOLID_TYPE = 2  # the LAMMPS type of the solid atoms (the fluid is type 1)
_CACHE: dict = {}


def axis(scene) -> int:
    """Index of the wall's normal axis (0, 1, 2)."""
    return AXES[scene.wall.normal]


def rows(scene) -> int:
    """Solid rows of the slab: ``wall.thickness`` / spacing, or for "auto"
    ceil(cutoff / spacing) (the fewest rows whose thickness reaches the cutoff)."""
    w, pa = scene.wall, scene.particles
    if w.thickness == "auto":
        return int(math.ceil(pa.rc / pa.spacing - 1e-9))
    return int(round(w.thickness / pa.spacing))


def thickness(scene) -> float:
    """Thickness of the solid slab (length): rows x spacing."""
    return rows(scene) * scene.particles.spacing


def solid_density(scene) -> float:
    """rho_s of the solid (mass/length^d): ``wall.solid_density``, or 2 rho_v for "auto" (the
    largest rho_s at which eps_w = 0 is neutral in the continuum with pb = 0; measured on the
    particles' planar tensions at dx = 0.5: 92.8 degrees at eps_w = 0, 112.3 with rho_s = rho_v)."""
    v = scene.wall.solid_density
    return 2.0 * float(scene.fluid.rho_v) if v == "auto" else float(v)


def lammps_box(scene) -> tuple:
    """Lengths of the periodic LAMMPS box: the fluid's box with the slab on the normal axis."""
    b = list(scene.box)
    b[axis(scene)] += thickness(scene)
    return tuple(b)


def solid_positions(scene) -> np.ndarray:
    """(Ns, d) positions of the solid atoms: the square lattice of the fluid continued
    over rows L_a + (j + 1/2) dx, j < :func:`rows`, across the whole lateral box."""
    from pyworkflow.physics.lattice import square_lattice

    a, dx = axis(scene), scene.particles.spacing
    slab = list(scene.box)
    slab[a] = thickness(scene)
    x = square_lattice(slab, dx)
    x[:, a] += scene.box[a]
    return x


def solid_masses(scene) -> np.ndarray:
    """(Ns,) masses of the solid atoms: rho_s dx^d."""
    n = len(solid_positions(scene))
    return np.full(n, solid_density(scene) * scene.particles.spacing ** scene.dimension)


def pair_coeffs(eps_w: float) -> tuple:
    """The pair_coeff lines of the wall model after ``pair_coeff * *``."""
    return (f"pair_coeff {SOLID_TYPE} {SOLID_TYPE} solid", f"pair_coeff 1 {SOLID_TYPE} wall {float(eps_w)!r}")


def cap_radius(scene, R_mirror: float) -> float:
    """Radius of a cap of contact angle theta on the lower wall that holds the liquid of a
    half droplet of radius ``R_mirror`` (the mirror picture's droplet): 2D cap area
    R^2 (theta - sin theta cos theta), 3D volume pi R^3 (2 + cos)(1 - cos)^2 / 3."""
    th = math.radians(_angle(scene))
    c = math.cos(th)
    if scene.dimension == 2:
        return R_mirror * math.sqrt(0.5 * math.pi / (th - math.sin(th) * c))
    return R_mirror * (2.0 / ((2.0 + c) * (1.0 - c) ** 2)) ** (1.0 / 3.0)


def _angle(scene) -> float:
    """The contact angle of the initial cap (degrees): ``wall.contact_angle``, or 90 with
    ``wall.eps_w`` set (the relaxation finds the droplet's shape)."""
    if scene.wall.contact_angle is not None:
        return float(scene.wall.contact_angle)
    return 90.0


def cap_centre(scene, R: float) -> np.ndarray:
    """Centre (d,) of the cap's circle: the lateral box centre, -R cos(theta) on the
    normal axis (the circle meets the lower wall at the contact angle)."""
    c = np.asarray(scene.box, dtype=float) / 2
    c[axis(scene)] = -R * math.cos(math.radians(_angle(scene)))
    return c


def mirrored(scene):
    """The scene of the mirror picture: the box doubled along the normal, no wall (the
    neutral wall's nucleus is half of this scene's, DESIGN.md §7)."""
    from dataclasses import replace

    b = list(scene.box)
    b[axis(scene)] *= 2
    return replace(scene, box=tuple(b), wall=None)
