"""A patterned wall (``[wall.pattern]``: grooves; issue 23 item 4 (ii), DESIGN.md §7).

Facts the code does not compute itself:

* geometry: the fluid's sites are the lattice less the solid's (a site count written
  out here), the quadrature's volume is the box's less the solid's area exactly, no
  remap cell reaches into the solid;
* every face is a mirror plane: in a uniform state each fluid atom's density is the
  periodic lattice's value (1e-12: each atom then sees a whole lattice of equal masses,
  whatever face or corner is near), which fails if an image is missing; away from the
  convex edges mu is uniform and F^C zero (flat faces and concave corners are exact
  mirrors; in 3D, where the pillars' vertical edges reach everywhere below their top,
  above them); grooves and pillars in 2D, square pillars in 3D;
* mu and F^C are the derivatives of F_h with the images slaved to the fluid (central
  differences, 2e-6 relative as for the flat mirror wall: truncation at step 1e-5 of
  an energy ~10, round-off ~1e-12), at atoms next to each kind of face and corner;
* the wetting potential is the flat wall's eps_w v(d / l) of each convex piece of the
  solid (the bottom, each block) combined as 1 - prod (1 - v): against brute-force
  distances to the blocks' outlines sampled every 1e-3 (so 2e-3 of the potential's
  scale), its gradient against central differences;
* the Cassie -> Wenzel path: its barrier grows with the groove depth at the
  sharp-interface slope 2 gamma_lv |cos theta| = 4/3 (gamma_lv = 4/3 the double well's
  planar tension, theta = 120 degrees); between depths 3 and 5 at spacing 0.5 (box
  8 x 18, the Wenzel film 4 thick: analysis/study_wall_grooves.py) measured 0.35 % above
  it; the slopes between neighbouring depths (0.5 apart) scatter by 3 %, the barriers'
  convergence error at path.tol = 1e-3 being about 0.01, so 2 % over the step of 2
  here; the endpoints keep their states and every image the same mass.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pyworkflow.config import scene as S
from pyworkflow.errors import SceneError

ROOT = Path(__file__).resolve().parents[1]
GROOVES = ROOT / "inputs" / "scenes" / "grooves-2d.toml"


@pytest.fixture(scope="module")
def scene():
    from pyworkflow.config.plan import resolve

    sc0 = S.load(GROOVES)
    return resolve(sc0).apply(sc0)


def test_pattern_sites_and_quadrature(scene):
    from pyworkflow.fixedpos.remap import Geometry
    from pyworkflow.physics import walls

    x = walls.fluid_positions(scene)
    # 16 x 28 lattice sites, less the solid: x in [0, 2) or [6, 8), y < 3: 8 x 6 sites
    assert len(x) == 16 * 28 - 8 * 6
    solid = (x[:, 1] < 3.0) & ((x[:, 0] < 2.0) | (x[:, 0] >= 6.0))
    assert not solid.any()
    g = Geometry.from_scene(scene)
    assert g.volume.sum() == pytest.approx(8.0 * 14.0 - 4.0 * 3.0, rel=1e-12)
    q = g.points
    assert not ((q[:, 1] < 3.0) & ((q[:, 0] < 2.0) | (q[:, 0] >= 6.0))).any()


PILLARS_3D = """
name = "pillars-3d"
dimension = 3
box = [8.0, 8.0, 10.0]
[fluid]
model = "doublewell"
A = 0.5
rho_v = 1.0
rho_l = 3.0
kappa = 1.0
rho_mean = 1.9
eta = [3.0, 3.0]
[particles]
spacing = 0.5
sigma = 0.6
lattice = "square"
[wall]
normal = "z"
contact_angle = 120.0
[wall.pattern]
kind = "pillars"
period = 8.0
width = 4.0
depth = 2.0
[path]
images = 8
"""


def _walled_uniform(sc):
    """(positions, rho, mu, F^C) of the uniform state rho_mean at eps_w = 0 on the scene's
    patterned wall."""
    from pyworkflow.config.plan import resolve
    from pyworkflow.lammps.engine import FixedEngine, Solid, pair_settings
    from pyworkflow.physics import walls

    sc = resolve(sc).apply(sc)
    x = walls.fluid_positions(sc)
    dv = sc.particles.spacing ** sc.dimension
    m = np.full(len(x), sc.fluid.rho_mean * dv)
    e = FixedEngine(sc.box, x, pair_settings(sc), masses=m, solid=Solid.of_scene(sc, eps_w=0.0))
    try:
        fc, _, _, mu = e.evaluate(m, np.zeros_like(x))
        rho = np.asarray(e.sys.lmp.numpy.extract_atom("d_sphk_rho")[: len(x)]).copy()
    finally:
        e.close()
    return sc, x, rho, mu, fc


@pytest.mark.parametrize("kind", ["grooves", "pillars", "pillars-3d"])
def test_uniform_fluid_sees_a_whole_lattice_at_every_face_and_corner(kind):
    """Each fluid atom's density is the periodic lattice's (1e-12); away from the solid's
    convex edges every face is a flat mirror and mu is uniform, F^C zero (1e-12)."""
    from pyworkflow.lammps.engine import pair_settings

    if kind == "pillars-3d":
        sc = S.parse(PILLARS_3D)
    else:
        sc = S.load(GROOVES)
        sc = S.parse(GROOVES.read_text().replace('kind = "grooves"', f'kind = "{kind}"'))
    sc, x, rho, mu, fc = _walled_uniform(sc)
    d = sc.dimension
    box = (8.0,) * d
    from pyworkflow.lammps.engine import FixedEngine
    from pyworkflow.physics.lattice import square_lattice

    xp = square_lattice(box, 0.5)
    mp = np.full(len(xp), sc.fluid.rho_mean * 0.5 ** d)
    e = FixedEngine(box, xp, pair_settings(sc), masses=mp)
    try:
        e.evaluate(mp, np.zeros_like(xp))
        ref = float(np.asarray(e.sys.lmp.numpy.extract_atom("d_sphk_rho")[: len(xp)]).mean())
    finally:
        e.close()
    assert np.abs(rho - ref).max() <= 1e-12 * ref
    # the convex edges: the solid's top edges (at x = 2 or 6, y = 2 or 6 in 3D, at the
    # depth) and in 3D the pillars' vertical edges (x and y both at 2 or 6)
    a, h = d - 1, sc.wall.pattern.depth
    near = [np.min(np.abs(x[:, b, None] - np.array([2.0, 6.0])[None]), axis=1) < 2.0
            for b in range(d - 1)]
    far = ~((np.abs(x[:, a] - h) < 2.0) & np.any(near, axis=0))
    if d == 3:  # near the pillars' vertical edges, everywhere below their top: above them
        far = x[:, a] > h + 2 * sc.particles.rc
    assert far.sum() > 0.3 * len(x)
    assert np.ptp(mu[far]) <= 1e-12 * np.abs(mu).max()
    assert np.abs(fc[far]).max() <= 1e-12 * np.abs(mu).max()


def test_mu_and_fc_are_the_derivatives_with_the_images_slaved(scene):
    from pyworkflow.lammps.engine import FixedEngine, Solid, pair_settings
    from pyworkflow.physics import walls

    pair = pair_settings(scene)
    eps = -0.4
    x = walls.fluid_positions(scene)
    n = len(x)
    rng = np.random.default_rng(3)
    m = 0.41 * rng.uniform(0.8, 1.25, n)
    zero = np.zeros((n, 2))

    def at(p):
        return int(np.argmin(np.linalg.norm(x - np.asarray(p), axis=1)))

    # next to a side face, the concave corner, the convex corner (beside it in the groove,
    # diagonal to it, above it), the bottom, the solid's top
    sites = [at(p) for p in ((2.25, 1.75), (2.25, 0.25), (2.25, 2.75), (2.25, 3.25),
                             (1.75, 3.25), (4.25, 0.25), (0.75, 3.25))]
    sol = Solid.of_scene(scene, eps_w=eps)
    e = FixedEngine(scene.box, x, pair, masses=m, solid=sol)
    h = 1e-5
    try:
        fc, _, _, mu = e.evaluate(m, zero)
        for j in sites:
            d = np.zeros(n)
            d[j] = h
            fd = (e.evaluate(m + d, zero)[2] - e.evaluate(m - d, zero)[2]) / (2 * h)
            assert fd == pytest.approx(mu[j], rel=2e-6, abs=1e-9), (x[j], fd, mu[j])
    finally:
        e.close()
    for j, c in ((sites[0], 0), (sites[2], 0), (sites[2], 1), (sites[4], 1), (sites[5], 1)):
        vals = []
        for sgn in (1, -1):
            xx = x.copy()
            xx[j, c] += sgn * h
            xs = sol.positions.copy()
            # each image of j follows it, reflected: across a plane normal to c (its
            # coordinate c differs from j's, periodic in x) it moves the other way; an image
            # on a convex edge's bisector (two partners, the mean of both) by half as much
            tie = sol.partner2 >= 0
            img = np.flatnonzero((sol.partner == j) | (sol.partner2 == j))
            assert len(img) >= 1
            dc = np.abs(xs[img, c] - x[j, c])
            if c == 0:
                dc = np.minimum(dc, 8.0 - dc)
            xs[img, c] += sgn * h * np.where(dc > 1e-9, -1.0, 1.0) * np.where(tie[img], 0.5, 1.0)
            ph, gr = walls.wall_field(scene, eps, xx)
            ee = FixedEngine(scene.box, xx, pair, masses=m,
                             solid=replace(sol, positions=xs, phi=ph, grad_phi=gr))
            try:
                vals.append(ee.evaluate(m, zero)[2])
            finally:
                ee.close()
        fd = -(vals[0] - vals[1]) / (2 * h)
        assert fd == pytest.approx(fc[j, c], rel=2e-6, abs=1e-8), (x[j], c, fd, fc[j, c])


def _block_distance(p, x0):
    """Distance of points p (n, 2) to the block [x0, x0 + 4) x [0, 3), brute force over its
    sides and top sampled every 1e-3."""
    s = np.arange(0.0, 3.0 + 1e-9, 1e-3)
    t = np.arange(x0, x0 + 4.0 + 1e-9, 1e-3)
    pts = np.vstack([np.c_[np.full_like(s, x0), s], np.c_[np.full_like(s, x0 + 4.0), s],
                     np.c_[t, np.full_like(t, 3.0)]])
    return np.array([np.sqrt(((pts - q) ** 2).sum(axis=1)).min() for q in p])


def test_wetting_potential_is_the_flat_walls_combined_over_the_solid(scene):
    """phi = eps [1 - (1 - v(y/l)) (1 - v(d_left/l)) (1 - v(d_right/l))] + eps v((14 - y)/l)
    (l = 2, v(s) = (1 - s^2)^3): the bottom and the two blocks beside the fluid's box
    period, [-2, 2) and [6, 10), at brute-force distances; its gradient against central
    differences."""
    from pyworkflow.physics import walls

    x = walls.fluid_positions(scene)
    near = x[:, 1] < 6.0
    eps = 0.3

    def v(d):
        return np.clip(1 - (np.asarray(d) / 2.0) ** 2, 0, None) ** 3

    phi, grad = walls.wall_field(scene, eps, x[near])
    xn = x[near]
    low = 1 - (1 - v(xn[:, 1])) * (1 - v(_block_distance(xn, -2.0))) * (1 - v(_block_distance(xn, 6.0)))
    np.testing.assert_allclose(phi, eps * (low + v(14.0 - xn[:, 1])), atol=2e-3 * eps)
    assert np.abs(phi - eps * v(xn[:, 1])).max() > 0.05 * eps  # the blocks do count
    h = 1e-6
    for c in (0, 1):
        dxv = np.zeros(2)
        dxv[c] = h
        fd = (walls.wall_field(scene, eps, xn + dxv)[0] - walls.wall_field(scene, eps, xn - dxv)[0]) / (2 * h)
        np.testing.assert_allclose(grad[:, c], fd, atol=1e-6)


def test_pattern_keys_are_checked():
    text = GROOVES.read_text()
    cases = [
        ('width = 4.0', 'width = 4.3', "wall.pattern.width"),
        ('period = 8.0', 'period = 3.0', "wall.pattern.width"),
        ('depth = 3.0', 'depth = 3.2', "wall.pattern.depth"),
        ('kind = "grooves"', 'kind = "holes"', "wall.pattern.kind"),
        ('width = 4.0', 'width = 1.0', "wall.pattern.width"),  # narrower than the cutoff
        ('depth = 3.0', 'depth = 6.0', "wall.pattern.depth"),
        ('contact_angle = 120.0', 'contact_angle = 120.0\nmodel = "solid"', "wall.pattern"),
        ('depth = 3.0', 'depth = 3.0\ncolour = 1', "wall.pattern.colour"),
        ('period = 8.0', 'period = "8"', "wall.pattern.period"),
    ]
    for old, new, key in cases:
        assert old in text
        with pytest.raises(SceneError, match=key.replace(".", r"\.")):
            S.parse(text.replace(old, new, 1))
    flat = text[: text.index("[wall.pattern]")] + text[text.index("[path]"):]
    with pytest.raises(SceneError, match=r"'wall\.pattern' must be a table"):
        S.parse(flat.replace('normal = "y"', 'normal = "y"\npattern = "grooves"', 1))


@pytest.fixture(scope="module")
def grooves_paths(tmp_path_factory):
    """The Cassie -> Wenzel paths at depths 3 and 5 (spacing 0.5, 16 images, box 8 x 18)."""
    from pyworkflow.path.driver import run_path
    from pyworkflow.testing.reference import pattern_with_depth

    tmp = tmp_path_factory.mktemp("grooves")
    out = {}
    for h in (3.0, 5.0):
        sc = pattern_with_depth(S.load(GROOVES), h, film=4.0, height=18.0)
        f = tmp / f"grooves-{h:g}.h5"
        out[h] = (sc, run_path(sc, str(f), quiet=True), f)
    return out


@pytest.mark.xdist_group("grooves")
def test_cassie_to_wenzel_barrier_grows_at_the_sharp_interface_slope(grooves_paths):
    from pyworkflow.continuum.wall import wetting
    from pyworkflow.physics.pattern import groove_filling
    from pyworkflow.physics.walls import fluid_positions

    bars = {}
    for h, (sc, st, _) in grooves_paths.items():
        assert st.converged
        H = np.asarray(st.energy)
        M = np.asarray(st.mass)
        bars[h] = H.max() - H[0]
        assert np.ptp(M.sum(axis=1)) <= 1e-10 * M[0].sum()  # every image the same mass
        x = fluid_positions(sc)
        vol = sc.particles.spacing ** 2
        assert groove_filling(sc, x, M[0] / vol) < 0.1      # Cassie: vapor in the groove
        assert groove_filling(sc, x, M[-1] / vol) > 0.9     # Wenzel: the groove filled
        assert 0 < int(np.argmax(H)) < len(H) - 1
    sc = grooves_paths[3.0][0]
    theta = wetting(sc)[1]
    gamma = 4.0 / 3.0
    sharp = 2 * gamma * abs(math.cos(math.radians(theta)))
    slope = (bars[5.0] - bars[3.0]) / 2.0
    assert slope == pytest.approx(sharp, rel=0.02), (bars, sharp)


@pytest.mark.xdist_group("grooves")
def test_grooves_report_draws_the_solid(grooves_paths, tmp_path):
    from pyworkflow.report.figures import report

    _, _, f = grooves_paths[3.0]
    files = report(str(f), str(tmp_path))
    assert len(files) >= 3 and all(Path(p).stat().st_size > 10_000 for p in files)


def test_sharp_interface_areas_of_the_patterns():
    """The solid's side area per unit depth and the meniscus area, counted by hand: one
    groove of width 4 per period 8 in 2D (2 sides, a meniscus of 4), the pillars of width
    4 (the same gap), a 3D square post of 4 x 4 in an 8 x 8 cell (perimeter 16, 64 - 16)."""
    from pyworkflow.physics.pattern import sharp_areas

    grooves = S.load(GROOVES)
    pillars = S.parse(GROOVES.read_text().replace('kind = "grooves"', 'kind = "pillars"'))
    assert sharp_areas(grooves) == (2.0, 4.0)
    assert sharp_areas(pillars) == (2.0, 4.0)
    assert sharp_areas(S.parse(PILLARS_3D)) == (16.0, 48.0)
