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
(:class:`pyworkflow.continuum.wall.PlanarWall`, :func:`wetting`); with pb = 0 and
rho_s <= 2 rho_v the neutral wall (90 degrees) is eps_w = 0.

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


def planar_wall(scene):
    """The continuum wall of this scene (:class:`pyworkflow.continuum.wall.PlanarWall`)."""
    from pyworkflow.config.plan import p_background_of
    from pyworkflow.continuum.wall import PlanarWall
    from pyworkflow.physics.kernel import Kernel

    fl = scene.fluid
    return PlanarWall(fl.free_energy, fl.kappa, Kernel.from_scene(scene), solid_density(scene),
                      pb=p_background_of(fl)[0])


def wetting(scene) -> tuple:
    """(eps_w, theta) of the scene's wall: eps_w = PlanarWall.eps_for_angle(contact_angle)
    and theta (degrees) the Young angle the continuum realizes at that eps_w (the map's
    round-trip; the particles realize a few degrees more, README "Walls").  Cached per
    fluid, kernel, rho_s, pb and angle (about 2 s per new entry)."""
    from pyworkflow.config.plan import p_background_of

    fl, pa = scene.fluid, scene.particles
    if scene.wall.eps_w is not None:  # set in the scene: the continuum's angle at it
        key = ("eps", fl.model, tuple(sorted(fl.free_energy.params.items())), fl.kappa,
               scene.dimension, pa.sigma, pa.rc, pa.kernel, solid_density(scene),
               p_background_of(fl)[0], float(scene.wall.eps_w))
        if key not in _CACHE:
            _CACHE[key] = (float(scene.wall.eps_w),
                           float(planar_wall(scene).contact_angle(scene.wall.eps_w)))
        return _CACHE[key]
    key = (fl.model, tuple(sorted(fl.free_energy.params.items())), fl.kappa, scene.dimension,
           pa.sigma, pa.rc, pa.kernel, solid_density(scene), p_background_of(fl)[0],
           float(scene.wall.contact_angle))
    if key not in _CACHE:
        pw = planar_wall(scene)
        try:
            eps = pw.eps_for_angle(scene.wall.contact_angle)
        except (ValueError, RuntimeError) as e:
            from pyworkflow.errors import SceneError

            raise SceneError(f"'wall.contact_angle' = {scene.wall.contact_angle!r}: {e}") from None
        _CACHE[key] = (float(eps), float(pw.contact_angle(eps)))
    return _CACHE[key]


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
    """The contact angle of the initial cap (degrees): ``wall.contact_angle``, or with
    ``wall.eps_w`` set, the continuum's Young angle at it (clipped to [10, 170])."""
    if scene.wall.contact_angle is not None:
        return float(scene.wall.contact_angle)
    return min(170.0, max(10.0, wetting(scene)[1]))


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
    from scipy.optimize import brentq

    from pyworkflow.continuum.wall import PlanarWall, Profile

    base = planar_wall(scene)
    fl = scene.fluid
    model = fl.free_energy
    rv = float(fl.rho_mean)
    mu = float(model.df(rv))
    p = rv * mu - float(model.f(rv))
    s_lo, s_hi = (float(r) for r in model.spinodal())
    rl = float(brentq(lambda r: float(model.df(r)) - mu, s_hi, 3.0 * float(fl.rho_l)))

    class AtMu(PlanarWall):
        def wall(self, eps_w, phase):
            rb = {"vapor": rv, "liquid": rl}[phase]
            # the excess over the phase's own bulk grand potential -p_b (the two bulk
            # phases at this mu have different pressures)
            self.coex = {"mu": mu, "p": rb * mu - float(model.f(rb)) + base.pb}
            x, xm, h, chi, dchi = self._grid(wall=True)
            rho = np.full(len(x), rb)
            free = np.ones(len(x), bool)
            free[-1] = False
            rho, E, it, gmax = self._minimize(rho, free, h, chi, dchi, float(eps_w))
            return Profile(x, rho, E, it, gmax)

    w = AtMu(base.model, base.kappa, base.kernel, base.rho_s, pb=base.pb)
    w._glv = base.gamma_lv()
    w.coex = {"mu": mu, "p": p + base.pb}
    return w
