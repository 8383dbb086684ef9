"""A patterned lower wall (``[wall.pattern]``, DESIGN.md §6, §7): solid blocks of the
wall's own material standing on the lower mirror wall, the mirror images that make each
of their faces a mirror wall, their wetting potential and the two states of the wetting
transition on them (Cassie: vapor in the grooves, liquid above; Wenzel: the grooves
filled).

Geometry.  The wall's normal axis a (walls at 0 and L_a), the lateral axes u (the first
other axis) and, in 3D, v.  In each ``period`` P along u the centre window
[(P - w)/2, (P + w)/2) of ``width`` w is the groove ("grooves": the solid fills the
rest of the period up to the ``depth`` h) or the pillar ("pillars": the solid fills the
window, in 3D the square window on u and v); the solid occupies 0 <= x_a < h.  The
lengths are whole numbers of spacings (the window's edges lie between lattice rows), so
a lattice site is either fluid or solid.

The solid as mirrors.  Each lattice site of the solid within the cutoff of its surface
holds a mirror image (type 2, ``pair_coeff 2 2 solid mirror``) of the fluid site it
reflects to across the nearest face (a side, or the top; :func:`reflect`), and the
slab's images below the lower wall of solid sites are those images reflected once more:
every flat face is then a mirror plane of the fluid, as the flat wall is, and the engine
folds each image's results back with its own reflection
(:class:`pyworkflow.lammps.engine.Solid`, ``signs``).  Near a convex edge the nearer
face decides; a site on the edge's bisector (two faces equally near) takes the mean of
its two reflections' masses (a single one made a grid-scale mode of the two fluid sites
across the edge run away in the minimization: measured).  Wetting is the
flat wall's potential of each convex piece of the solid combined,
phi = eps_w [1 - prod_k (1 - v(d_k / l))] (d_k the distance to the bottom half-space and
to each block, :func:`lower_pieces`; :func:`pyworkflow.physics.walls.wall_field`): away
from the corners one piece is in range and phi is the flat wall's eps_w v(d / l), so the
pattern's faces have the wall's contact angle by the same Young map; it is smooth (C^1)
everywhere in the fluid, at most eps_w, rounded at the convex corners (the distance to a
block) and combined at the concave ones.  The fluid's sites are the
lattice minus the solid's (:func:`pyworkflow.physics.walls.fluid_positions`), and the
finite-volume remap leaves the solid out (:func:`solid_mask` on its quadrature points).

Units: lj (lengths; densities mass/length^d).
"""

from __future__ import annotations

import itertools

import numpy as np

from pyworkflow.physics.walls import axis


def of(scene):
    """The scene's :class:`pyworkflow.config.scene.Pattern` or None."""
    w = getattr(scene, "wall", None)
    return None if w is None else getattr(w, "pattern", None)


def lateral_axes(scene) -> tuple:
    """The lateral axes (u[, v]) of the wall (all axes but the normal, in order)."""
    a = axis(scene)
    return tuple(i for i in range(scene.dimension) if i != a)


def _window(t, period, width):
    """Whether coordinate(s) ``t`` lie in the centre window of width ``width`` of their period."""
    s = np.mod(np.asarray(t, dtype=float), period)
    lo = 0.5 * (period - width)
    return (s >= lo) & (s < lo + width)


def solid_mask(scene, x) -> np.ndarray:
    """(n,) bool: the points ``x`` (n, d) inside the pattern's solid (all False without a
    pattern).  Points below the lower wall (x_a < 0) are mirrored (the images' solid)."""
    p = of(scene)
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if p is None:
        return np.zeros(len(x), dtype=bool)
    a = axis(scene)
    lat = lateral_axes(scene)
    y = np.abs(x[:, a])
    low = y < float(p.depth)
    if p.kind == "grooves":
        inside = ~_window(x[:, lat[0]], p.period, p.width)
    else:
        inside = np.ones(len(x), dtype=bool)
        for b in lat:
            inside &= _window(x[:, b], p.period, p.width)
    return low & inside


def patterned_axes(scene) -> tuple:
    """The lateral axes the pattern varies along: u for grooves, u (and v) for pillars."""
    lat = lateral_axes(scene)
    return lat if of(scene).kind == "pillars" else lat[:1]


def _edge_offset(t, period, width):
    """(distance to the nearest window edge, that edge's coordinate) of coordinates ``t``."""
    lo = 0.5 * (period - width)
    k = np.floor(np.asarray(t, dtype=float) / period)
    edges = np.stack([(k - 1) * period + lo + width, k * period + lo, k * period + lo + width,
                      (k + 1) * period + lo], axis=-1)
    dist = np.abs(edges - np.asarray(t, dtype=float)[..., None])
    j = np.argmin(dist, axis=-1)
    return np.take_along_axis(dist, j[..., None], -1)[..., 0], \
        np.take_along_axis(edges, j[..., None], -1)[..., 0]


def reflect(scene, x) -> tuple:
    """The reflection of solid points ``x`` (n, d), 0 <= x_a < h, across the nearest face
    of the solid (a side or the top): (reflected points (n, d) wrapped into the box,
    signs (n, d) of the reflection (-1 on the flipped axis), distance to that face (n,),
    the reflection across the second face (n, d) and its signs (n, d) where two faces are
    equally near (on a convex edge's bisector), NaN rows elsewhere)."""
    p = of(scene)
    a = axis(scene)
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = len(x)
    dist = [float(p.depth) - x[:, a]]
    axes = [np.full(n, a)]
    planes = [np.full(n, float(p.depth))]
    for b in patterned_axes(scene):
        d, e = _edge_offset(x[:, b], float(p.period), float(p.width))
        dist.append(d)
        axes.append(np.full(n, b))
        planes.append(e)
    dist, axes, planes = np.array(dist), np.array(axes), np.array(planes)  # (faces, n)
    order = np.argsort(dist, axis=0, kind="stable")
    rows = np.arange(n)

    def across(k):
        f = order[k]
        ax, pl = axes[f, rows], planes[f, rows]
        y = x.copy()
        y[rows, ax] = 2.0 * pl - x[rows, ax]
        sg = np.ones_like(x)
        sg[rows, ax] = -1.0
        for b in lateral_axes(scene):
            y[:, b] = np.mod(y[:, b], scene.box[b])
        return y, sg

    y, sg = across(0)
    best = dist[order[0], rows]
    y2, sg2 = np.full_like(x, np.nan), np.full_like(x, np.nan)
    if len(dist) > 1:
        tie = dist[order[1], rows] - best < 1e-9
        if np.any(tie):
            t2, s2 = across(1)
            y2[tie], sg2[tie] = t2[tie], s2[tie]
    return y, sg, best, y2, sg2


def block_sites(scene) -> np.ndarray:
    """(Nb, d) the lattice sites in the solid within the cutoff of its surface (those a
    fluid atom's kernel reaches)."""
    from pyworkflow.physics.lattice import positions as lattice_positions

    lat = lattice_positions(scene.box, scene.particles.spacing, "square")
    x = lat[solid_mask(scene, lat)]
    d = reflect(scene, x)[2]
    return x[d < scene.particles.rc + 1e-9]


def lower_pieces(scene, x) -> list:
    """The lower wall's solid as convex pieces, the half-space x_a < 0 and each of the
    pattern's blocks near the points: [(distance (n,), its gradient (n, d)), ...] of fluid
    points ``x`` (n, d) to each piece (the gradient: the unit vector away from the piece's
    nearest point; the distance to a convex set is C^1 outside it)."""
    a = axis(scene)
    x = np.atleast_2d(np.asarray(x, dtype=float))
    g0 = np.zeros_like(x)
    g0[:, a] = 1.0
    out = [(x[:, a].copy(), g0)]
    p = of(scene)
    if p is None:
        return out
    P, w, h = float(p.period), float(p.width), float(p.depth)
    lo = 0.5 * (P - w)
    axes = patterned_axes(scene)
    # blocks 0 <= x_a < h times, per patterned axis, the solid's intervals in the periods
    # around the point's: grooves [kP + lo + w, (k + 1)P + lo), pillars [kP + lo, kP + lo + w)
    if p.kind == "grooves":
        spans = [[(k * P + lo + w, (k + 1) * P + lo) for k in (-1, 0)]]
    else:
        spans = [[(k * P + lo, k * P + lo + w) for k in (-1, 0, 1)] for _ in axes]
    base = [np.floor(x[:, b] / P) * P for b in axes]
    for combo in itertools.product(*spans):
        near = x.copy()  # the nearest point of this block
        near[:, a] = np.clip(x[:, a], 0.0, h)
        for b, (s0, s1), off in zip(axes, combo, base):
            near[:, b] = np.clip(x[:, b], off + s0, off + s1)
        diff = x - near
        d = np.sqrt((diff * diff).sum(axis=1))
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where(d[:, None] > 0, diff / d[:, None], 0.0)
        out.append((d, g))
    return out


def groove_volume(scene) -> float:
    """Volume (length^d) of the fluid below the pattern's top (the grooves, or the space
    between the pillars) in the box."""
    lateral = float(np.prod([scene.box[b] for b in lateral_axes(scene)]))
    return lateral * float(of(scene).depth) * (1.0 - solid_fraction(scene))


def solid_fraction(scene) -> float:
    """The fraction of the lower wall's area under the pattern's solid."""
    p = of(scene)
    f = float(p.width) / float(p.period)
    if p.kind == "grooves":
        return 1.0 - f
    return f ** (scene.dimension - 1)


def sharp_areas(scene) -> tuple:
    """(area of the solid's sides per unit depth, area of the Cassie state's meniscus) in
    the box (lengths^(d-1) per length, length^(d-1)): in the sharp-interface limit the
    Cassie -> Wenzel barrier grows with the depth as -A_side gamma_lv cos(theta), and
    H_Wenzel - H_Cassie = -(h A_side cos(theta) + A_meniscus) gamma_lv."""
    p = of(scene)
    lat = lateral_axes(scene)
    P, w = float(p.period), float(p.width)
    counts = [int(round(scene.box[b] / P)) for b in lat]
    if p.kind == "grooves":  # two sides per period, along the other lateral axis (3D)
        extent = float(np.prod([scene.box[b] for b in lat[1:]])) if len(lat) > 1 else 1.0
        return 2.0 * counts[0] * extent, counts[0] * w * extent
    if len(lat) == 1:  # 2D pillars: the gaps between them
        return 2.0 * counts[0], counts[0] * (P - w)
    n = counts[0] * counts[1]  # 3D square posts: their perimeters, the area around them
    return 4.0 * w * n, scene.box[lat[0]] * scene.box[lat[1]] - n * w * w


def fluid_volume(scene) -> float:
    """The fluid's volume (length^d): the box minus the pattern's solid."""
    p = of(scene)
    V = float(np.prod(scene.box))
    if p is None:
        return V
    lateral = V / scene.box[axis(scene)]
    return V - lateral * float(p.depth) * solid_fraction(scene)


def film_levels(scene) -> tuple:
    """(top of the liquid film in the Cassie state, in the Wenzel state) (lengths above the
    lower wall): the film holds the mass above rho_v of the whole fluid at rho_l
    (rho_mean V_f = rho_v V_f + (rho_l - rho_v) V_liquid); Cassie fills the box above
    the pattern's top from h, Wenzel fills the grooves first."""
    fl, p = scene.fluid, of(scene)
    a = axis(scene)
    lateral = float(np.prod(scene.box)) / scene.box[a]
    V_l = (fl.rho_mean - fl.rho_v) * fluid_volume(scene) / (fl.rho_l - fl.rho_v)
    h = float(p.depth)
    cassie = h + V_l / lateral
    wenzel = h + (V_l - groove_volume(scene)) / lateral
    return cassie, wenzel


def state_field(scene, state: str):
    """rho(x) of the Cassie or Wenzel state as a function of (n, d) points: liquid rho_l
    (tanh interfaces of the fluid's width) in the film 0 < x_a < top (Wenzel) or
    h < x_a < top above the pattern with vapor in the grooves (Cassie), vapor rho_v
    elsewhere; the top from :func:`film_levels`.  Points in the solid get rho_v (the
    quadrature leaves them out)."""
    fl, p = scene.fluid, of(scene)
    a = axis(scene)
    cassie, wenzel = film_levels(scene)
    w = fl.width
    h = float(p.depth)
    dl = 0.5 * (fl.rho_l - fl.rho_v)

    def step(s):  # 0 below, 1 above, tanh of width w
        return 0.5 * (1.0 + np.tanh(s / w))

    def rho(x):
        y = np.asarray(x, dtype=float)[:, a]
        if state == "cassie":
            lo = step(y - h)
            # vapor in the grooves: below h the liquid only above the solid's top
            liquid = lo * step(cassie - y)
        elif state == "wenzel":
            liquid = step(wenzel - y)
        else:
            raise ValueError(f"unknown pattern state {state!r} (known: cassie, wenzel)")
        return fl.rho_v + 2.0 * dl * liquid

    return rho


def blocks_2d(scene) -> list:
    """The pattern's solid in a 2D scene as rectangles (x0, x1, y0, y1) in the box (for
    the pictures)."""
    p = of(scene)
    a = axis(scene)
    u = lateral_axes(scene)[0]
    P, w, h = float(p.period), float(p.width), float(p.depth)
    lo, hi = 0.5 * (P - w), 0.5 * (P + w)
    out = []
    for k in range(int(round(scene.box[u] / P))):
        spans = [(k * P + lo, k * P + hi)] if p.kind == "pillars" else \
            [(k * P, k * P + lo), (k * P + hi, (k + 1) * P)]
        for s0, s1 in spans:
            out.append((s0, s1, 0.0, h) if a == 1 else (0.0, h, s0, s1))
    return out


def groove_filling(scene, positions, rho) -> float:
    """The fraction of the fluid's sites below the pattern's top (x_a < depth) whose
    density ``rho`` (N,) is above (rho_v + rho_l)/2: about 0 in the Cassie state, 1 in the
    Wenzel state."""
    fl, p = scene.fluid, of(scene)
    low = np.asarray(positions)[:, axis(scene)] < float(p.depth)
    mid = 0.5 * (fl.rho_v + fl.rho_l)
    return float(np.mean(np.asarray(rho)[low] > mid))


def check_states(scene, positions, rho_a, rho_b) -> None:
    """The relaxed endpoints are still the two states (UserError naming what to change):
    the Cassie state A keeps vapor in the grooves (filling < 1/2), the Wenzel state B
    keeps them filled (filling > 1/2)."""
    from pyworkflow.errors import UserError

    fa = groove_filling(scene, positions, rho_a)
    fb = groove_filling(scene, positions, rho_b)
    if not fa < 0.5:
        raise UserError(f"'wall.pattern.depth' = {of(scene).depth!r}: endpoint A (Cassie) filled "
                        f"its grooves during its relaxation (liquid on {100 * fa:.0f} % of the "
                        f"groove sites): the Cassie state is not metastable on this pattern; "
                        f"raise wall.contact_angle or the depth, or narrow the grooves")
    if not fb > 0.5:
        raise UserError(f"'wall.pattern.depth' = {of(scene).depth!r}: endpoint B (Wenzel) emptied "
                        f"its grooves during its relaxation (liquid on {100 * fb:.0f} % of the "
                        f"groove sites): the Wenzel state is not metastable on this pattern; "
                        f"lower wall.contact_angle or widen the grooves")
