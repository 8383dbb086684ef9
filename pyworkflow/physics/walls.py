"""Flat walls of a scene's ``[wall]`` table (DESIGN.md §6, §7): the wall atoms, the
LAMMPS box that holds them, the wetting parameter eps_w of the pair style's wall model
(``pair_coeff 2 2 solid``, ``pair_coeff 1 2 wall eps_w``; doc "Walls and wetting") and the
initial sessile droplet.

Geometry.  ``box`` is the fluid's domain; along the wall's normal axis a (``normal`` =
"x", "y", "z") the walls are the planes at 0 and at L_a and the fluid's lattice is the
scene's (rows at (j + 1/2) dx).  The wall atoms are one slab of ``rows`` lattice rows
(the same square lattice continued, rows at L_a + (j + 1/2) dx, j < rows) in a LAMMPS
box that is periodic on every axis with length L_a + t on the normal axis (t = rows dx):
the slab's first rows are the upper wall's and, across the periodic boundary, its last
rows the lower wall's (at -(j + 1/2) dx).  No fluid pair crosses the slab, so each fluid
atom sees its own wall and never the fluid beyond it; the pair style runs in a periodic
box as in every other scene (the same ghost exchange, the multi-image mode unchanged).

Two models (``wall.model``):

* "mirror" (default): the wall atoms are the fluid's mirror images.  Slab row j < g
  (g = ceil(cutoff / spacing)) is the reflection of fluid row N_a - 1 - j across the
  upper wall, row g + i the reflection of fluid row g - 1 - i across the lower one
  (t = 2 g dx), and each wall atom carries its partner's mass in every evaluation
  (:func:`mirror_partners`; :class:`pyworkflow.lammps.engine.Solid`).  The fluid's F_h
  with these atoms is half of F_h of the periodic box doubled along the normal in the
  mirror-symmetric state, so at eps_w = 0 the wall is exactly a mirror plane
  (gamma_sv = gamma_sl = 0, 90 degrees).  Wetting is a potential per unit mass
  eps_w v(distance / l) of range l (default two interface widths, :func:`wall_field`;
  continuum: int rho phi, :class:`pyworkflow.continuum.wall.MirrorWall`).  The atoms are
  at rest: the fluid-wall pair friction is no slip.
* "solid": frozen atoms of a fixed density rho_s (``solid_density``, default 2 rho_v),
  ``rows`` = ``thickness`` / dx (default ceil(cutoff / spacing)): a real solid, whose
  neutral wall is not a mirror (README "Walls", measured).

Units: lj (lengths, densities mass/length^d; eps_w energy/mass for the mirror model's
potential, energy/mass^2 x length^d for the solid model's pair term).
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


def is_mirror(scene) -> bool:
    """The wall atoms are the fluid's mirror images (``wall.model = "mirror"``)."""
    return scene.wall.model == "mirror"


def _reach(scene) -> int:
    """ceil(cutoff / spacing): the rows a fluid atom's kernel reaches beyond a wall."""
    pa = scene.particles
    return int(math.ceil(pa.rc / pa.spacing - 1e-9))


def rows(scene) -> int:
    """Rows of the wall slab: mirror, 2 ceil(cutoff / spacing) (each wall's images of the
    rows within the cutoff); solid, ``wall.thickness`` / spacing or for "auto"
    ceil(cutoff / spacing) (the fewest rows whose thickness reaches the cutoff)."""
    w, pa = scene.wall, scene.particles
    if is_mirror(scene):
        return 2 * _reach(scene)
    if w.thickness == "auto":
        return _reach(scene)
    return int(round(w.thickness / pa.spacing))


def thickness(scene) -> float:
    """Thickness of the solid slab (length): rows x spacing."""
    return rows(scene) * scene.particles.spacing


def solid_density(scene) -> float:
    """rho_s of the "solid" model (mass/length^d): ``wall.solid_density``, or 2 rho_v for
    "auto" (the largest rho_s at which eps_w = 0 is neutral in the continuum with pb = 0;
    measured on the particles' planar tensions at dx = 0.5: 92.8 degrees at eps_w = 0,
    112.3 with rho_s = rho_v).  The mirror model: rho_mean (its atoms' set-up masses; each
    evaluation gives them their partners')."""
    if is_mirror(scene):
        return float(scene.fluid.rho_mean)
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


def fluid_positions(scene) -> np.ndarray:
    """(N, d) the fluid's lattice sites: the scene's square lattice, less the sites of a
    patterned wall's solid (:func:`pyworkflow.physics.pattern.solid_mask`)."""
    from pyworkflow.physics import pattern
    from pyworkflow.physics.lattice import positions as lattice_positions

    x = lattice_positions(scene.box, scene.particles.spacing, "square")
    if pattern.of(scene) is None:
        return x
    return x[~pattern.solid_mask(scene, x)]


def _mirror_sites(scene, xs) -> np.ndarray:
    """The sites inside the box that the slab atoms ``xs`` are the mirror images of (slab
    row j < g: across the upper wall; row j >= g: across the lower one)."""
    a, dx, g = axis(scene), scene.particles.spacing, _reach(scene)
    L, t = scene.box[a], thickness(scene)
    y = xs[:, a]
    img = xs.copy()
    upper = y < L + g * dx
    img[upper, a] = 2.0 * L - y[upper]           # reflected across y = L
    img[~upper, a] = (L + t) - y[~upper]         # y - (L + t) reflected across y = 0
    return img


def _lookup(sites, want, dx) -> np.ndarray:
    """Index into ``sites`` (lattice points of spacing dx) of each point of ``want``, -1
    where there is none."""
    cells = np.floor(sites / dx).astype(np.int64)
    wc = np.floor(want / dx).astype(np.int64)
    lo = np.minimum(cells.min(axis=0), wc.min(axis=0))
    shape = np.maximum(cells.max(axis=0), wc.max(axis=0)) - lo + 1
    key = np.ravel_multi_index((cells - lo).T, shape)
    order = np.argsort(key)
    wk = np.ravel_multi_index((wc - lo).T, shape)
    pos = np.minimum(np.searchsorted(key[order], wk), len(key) - 1)
    idx = order[pos]
    ok = (key[idx] == wk) & np.all(np.abs(sites[idx] - want) < 1e-6 * dx, axis=1)
    return np.where(ok, idx, -1)


def mirror_partners(scene) -> np.ndarray:
    """(Ns,) index into the fluid's sites (:func:`fluid_positions` order) of each slab
    atom's partner, the fluid atom it is the mirror image of (slab row j < g: fluid row
    N_a - 1 - j; row j >= g: fluid row 2 g - 1 - j); -1 where the mirrored site is a
    pattern's solid site (that slab atom then images the fluid site the solid site
    reflects to, :func:`solid_atoms`)."""
    from pyworkflow.physics import pattern

    dx = scene.particles.spacing
    img = _mirror_sites(scene, solid_positions(scene))
    idx = _lookup(fluid_positions(scene), img, dx)
    lost = (idx < 0) & ~pattern.solid_mask(scene, img)
    if np.any(lost):
        raise RuntimeError("mirror wall: a wall atom has no fluid partner on the lattice")
    return idx


def solid_atoms(scene) -> tuple:
    """The frozen atoms of a wall scene: (positions (Ns, d), types (Ns,), masses (Ns,),
    partner (Ns,) or None, signs (Ns, d) or None, second (partner2 (Ns,), signs2 (Ns, d))
    or None).  Solid model: the slab (type 2, rho_s dx^d; no partners).  Mirror model:
    the slab's mirror images (partner :func:`mirror_partners`, masses rho_mean dx^d until
    the engine gives them their partners'), and with a pattern the images in its solid
    (:func:`pyworkflow.physics.pattern.block_sites`); ``signs`` the reflection of each
    image (-1 on the axes it flips; :meth:`pyworkflow.lammps.engine.Solid.fold`);
    ``second``: the other reflection of the images on a convex edge's bisector (partner2
    -1 elsewhere), which take the mean of both partners' masses."""
    from pyworkflow.physics import pattern

    xs = solid_positions(scene)
    ms = solid_masses(scene)
    types = np.full(len(xs), SOLID_TYPE)
    if not is_mirror(scene):
        return xs, types, ms, None, None, None
    a, dx, d = axis(scene), scene.particles.spacing, scene.dimension
    partner = mirror_partners(scene)
    signs = np.ones((len(xs), d))
    signs[:, a] = -1.0
    if pattern.of(scene) is None:
        return xs, types, ms, partner, signs, None
    fluid = fluid_positions(scene)

    def second(img2, base, sg2):
        """Partner (-1: none) and signs of the other reflection, where there is one."""
        tie = ~np.isnan(img2[:, 0])
        p2 = np.full(len(img2), -1)
        s2 = np.ones_like(base)
        if np.any(tie):
            p2[tie] = _lookup(fluid, img2[tie], dx)
            s2[tie] = base[tie] * sg2[tie]
            if np.any(p2[tie] < 0):
                raise RuntimeError("patterned wall: an edge site's second image has no fluid partner")
        return p2, s2

    partner2 = np.full(len(xs), -1)
    signs2 = np.ones((len(xs), d))
    # the slab's images of solid sites: reflected across the lower wall, then across the face
    # (those beyond a cutoff of every face reach no fluid atom: left out)
    lost = partner < 0
    if np.any(lost):
        site = _mirror_sites(scene, xs[lost])
        img, sg, dist, img2, sg2 = pattern.reflect(scene, site)
        base = signs[lost].copy()  # the lower wall's reflection
        partner[lost] = _lookup(fluid, img, dx)
        signs[lost] = base * sg
        partner2[lost], signs2[lost] = second(img2, base, sg2)
        keep = ~lost
        keep[lost] = dist < scene.particles.rc + 1e-9
        xs, ms, partner, signs = xs[keep], ms[keep], partner[keep], signs[keep]
        partner2, signs2 = partner2[keep], signs2[keep]
    xb = pattern.block_sites(scene)
    img, sb, _, img2, sb2 = pattern.reflect(scene, xb)
    pb2, sbb2 = second(img2, np.ones_like(sb), sb2)
    partner = np.r_[partner, _lookup(fluid, img, dx)]
    if np.any(partner < 0):
        raise RuntimeError("patterned wall: a solid site's mirror image has no fluid partner")
    m0 = float(scene.fluid.rho_mean) * dx ** d
    return (np.vstack([xs, xb]), np.full(len(xs) + len(xb), SOLID_TYPE),
            np.r_[ms, np.full(len(xb), m0)], partner, np.vstack([signs, sb]),
            (np.r_[partner2, pb2], np.vstack([signs2, sbb2])))


def field_range(scene) -> float:
    """Range l of the mirror wall's wetting potential (length): ``wall.range``, or for
    "auto" 2 interface widths (resolved by the lattice, so the particle sums converge to
    the continuum's integral under refinement; a range of the kernel's would not: measured,
    README "Walls")."""
    v = getattr(scene.wall, "range", "auto")
    return 2.0 * float(scene.fluid.width) if v == "auto" else float(v)


def profile(s):
    """The wetting potential's shape v(s) = (1 - s^2)^3 for |s| < 1, else 0 (v(0) = 1;
    even in s, so the potential continued across the mirror is smooth there, and C^2 at
    the range), and dv/ds; s = distance / range (arrays)."""
    s = np.asarray(s, dtype=float)
    u = np.clip(1.0 - s * s, 0.0, None)
    return u ** 3, -6.0 * s * u ** 2


def wall_field(scene, eps_w, positions=None):
    """The mirror wall's wetting potential per unit mass at the fluid's atoms,
    phi(x) = eps_w [v(x_a / l) + v((L_a - x_a) / l)] (both walls; with a pattern the lower
    wall's term is 1 - prod_k (1 - v(d_k / l)) over its convex pieces,
    :func:`pyworkflow.physics.pattern.lower_pieces`; :func:`profile`,
    l = :func:`field_range`), and its gradient: (phi (N,), grad (N, d)).  It adds
    sum_i m_i phi_i to F_h (continuum: int rho phi, :class:`pyworkflow.continuum.wall.MirrorWall`);
    eps_w > 0 repels the fluid (drying), eps_w < 0 attracts it (wetting).  Units: eps_w and phi
    energy/mass."""
    from pyworkflow.physics.pattern import lower_pieces

    a, L, l = axis(scene), scene.box[axis(scene)], field_range(scene)
    x = np.asarray(fluid_positions(scene) if positions is None else positions, dtype=float)
    y = x[:, a]
    v1, d1 = profile((L - y) / l)
    pieces = lower_pieces(scene, x)
    if len(pieces) == 1:  # flat walls
        v0, d0 = profile(y / l)
        phi = float(eps_w) * (v0 + v1)
        grad = np.zeros_like(x)
        grad[:, a] = float(eps_w) * (d0 - d1) / l
        return phi, grad
    # a pattern: 1 - prod_k (1 - v(d_k / l)) over the lower wall's convex pieces, and its
    # gradient by the product rule
    vals = [profile(d / l) + (g,) for d, g in pieces]
    rest = [1.0 - v for v, _, _ in vals]
    low = 1.0 - np.prod(rest, axis=0)
    glow = np.zeros_like(x)
    for k, (_, dv, g) in enumerate(vals):
        others = np.prod([r for j, r in enumerate(rest) if j != k], axis=0)
        glow += (dv / l * others)[:, None] * g
    phi = float(eps_w) * (low + v1)
    grad = float(eps_w) * glow
    grad[:, a] -= float(eps_w) * d1 / l
    return phi, grad


def solid_masses(scene) -> np.ndarray:
    """(Ns,) masses of the solid atoms: rho_s dx^d."""
    n = len(solid_positions(scene))
    return np.full(n, solid_density(scene) * scene.particles.spacing ** scene.dimension)


def pair_coeffs(eps_w: float, mirror: bool = False) -> tuple:
    """The pair_coeff lines of the wall model after ``pair_coeff * *`` (``mirror``: the
    wall atoms are mirror images, ``solid mirror``: the penalty counts them as fluid)."""
    return (f"pair_coeff {SOLID_TYPE} {SOLID_TYPE} solid{' mirror' if mirror else ''}",
            f"pair_coeff 1 {SOLID_TYPE} wall {float(eps_w)!r}")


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


def contact_angle_of(scene, positions, density, exclude=None):
    """The contact angle (degrees) of a sessile droplet on the lower wall from a density
    field on the scene's square lattice (2D): the points of the (rho_v + rho_l)/2
    contour, interpolated linearly along the lattice's rows and columns, farther than
    ``exclude`` from the wall (default the wetting potential's range), fitted by a circle
    (algebraic least squares); theta = arccos(-y_c / R) with y_c the circle's centre height
    above the wall (the circle continued to the wall: the apparent Young angle of the cap,
    not the interface's local slope inside the potential's range).  Returns (theta, R, y_c,
    number of contour points)."""
    if scene.dimension != 2:
        raise ValueError("contact_angle_of: 2D scenes")
    fl = scene.fluid
    a, dx = axis(scene), scene.particles.spacing
    b = 1 - a
    cut = 0.5 * (fl.rho_v + fl.rho_l)
    x = np.asarray(positions, dtype=float)
    rho = np.asarray(density, dtype=float)
    ia = np.rint(x[:, a] / dx - 0.5).astype(int)
    ib = np.rint(x[:, b] / dx - 0.5).astype(int)
    grid = np.full((ib.max() + 1, ia.max() + 1), np.nan)
    grid[ib, ia] = rho
    pts = []
    for axis_k in (0, 1):  # crossings along the lateral rows (axis 0) and the normal columns
        g = grid if axis_k == 0 else grid.T
        lo, hi = g[:-1], g[1:]
        i, j = np.nonzero((lo - cut) * (hi - cut) < 0)
        t = (cut - lo[i, j]) / (hi[i, j] - lo[i, j])
        u = (i + 0.5 + t) * dx  # along the differenced axis
        v = (j + 0.5) * dx
        if axis_k == 0:  # differenced the lateral index: (lateral, normal) = (u, v)
            pts.append(np.stack([u, v], axis=1))
        else:
            pts.append(np.stack([v, u], axis=1))
    P = np.vstack(pts)
    ex = field_range(scene) if exclude is None else float(exclude)
    P = P[P[:, 1] > ex]
    if len(P) < 5:
        raise ValueError("contact_angle_of: too few contour points away from the wall")
    # circle (X - xc)^2 + (Y - yc)^2 = R^2 as a linear least-squares problem
    A = np.column_stack([2 * P[:, 0], 2 * P[:, 1], np.ones(len(P))])
    rhs = (P ** 2).sum(axis=1)
    (xc, yc, c), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    R = math.sqrt(c + xc * xc + yc * yc)
    theta = math.degrees(math.acos(max(-1.0, min(1.0, -yc / R))))
    return theta, R, float(yc), len(P)
