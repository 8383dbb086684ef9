"""The mirror wall (``wall.model = "mirror"``, the default; issue 23, DESIGN.md §7).

Facts the code does not compute itself:

* a neutral wall is a mirror plane: with its atoms the mirror images of the fluid's, F_h
  of the wall box is half of F_h of the periodic box doubled along the normal, in the
  mirror-symmetric state, and mu and F^C of the fluid are those of the periodic box's
  lower half.  Exact identities (to round-off: 1e-12 of the largest entry), with the
  grid-scale penalty on (``pair_coeff 2 2 solid mirror`` counts the images in it);
* the wetting potential: its energy equals an independent numpy sum of m_i phi(y_i),
  and mu and F^C (with the images' masses and positions slaved to the fluid's) are the
  derivatives of F_h by central differences (2e-6 relative: the differences' truncation
  at step 1e-5 of energy ~10 with a round-off floor ~1e-12);
* the path: the mass-constrained critical point of F_h on the wall box (Newton-Krylov from
  the string's highest image) has half the barrier of the periodic 20 x 20 box's (the
  main job's) to 1e-8 (both critical points solved to 1e-8 of their residual); the
  string's own barriers give 0.5 to 1e-3 (each string is converged to relative residual
  1e-3 and their flows differ: no-slip friction at the wall, the remap cut at it);
* the particles' Young angle converges to the continuum map (``MirrorWall``) under
  refinement: measured 44.62, 44.92, 44.97 degrees for 45 asked and 135.38, 135.08,
  135.03 for 135 at dx = 0.5, 0.25, 0.125 (about second order); CI checks dx = 0.5
  within 1 degree (2.5 x its measured error).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pyworkflow.config import scene as S

ROOT = Path(__file__).resolve().parents[1]
WALL2D = ROOT / "inputs" / "scenes" / "wall-2d.toml"


@pytest.fixture(scope="module")
def scenes():
    from pyworkflow.config.plan import resolve
    from pyworkflow.fixedpos.remap import Geometry
    from pyworkflow.physics import walls

    sc0 = S.load(WALL2D)
    sc = resolve(sc0).apply(sc0)
    scp = walls.mirrored(sc)
    g, gp = Geometry.from_scene(sc), Geometry.from_scene(scp)
    # each atom of the doubled box and the wall box's atom it mirrors (y > 10: 20 - y)
    xp = gp.positions.copy()
    up = xp[:, 1] > sc.box[1]
    xp[up, 1] = 2 * sc.box[1] - xp[up, 1]
    key = {tuple(np.round(p / 0.25).astype(int)): i for i, p in enumerate(g.positions)}
    idx = np.array([key[tuple(np.round(p / 0.25).astype(int))] for p in xp])
    return sc, scp, g, gp, idx, up


def _engine(box, x, pair, images, solid=None):
    from pyworkflow.lammps.engine import _fixed_engine

    return _fixed_engine(box, x, pair, images=images, masses=np.full(len(x), 0.3075), solid=solid)


@pytest.mark.parametrize("images", [1, 3])
def test_neutral_mirror_wall_is_half_the_doubled_periodic_box(scenes, images):
    from pyworkflow.lammps.engine import Solid, pair_settings

    sc, scp, g, gp, idx, up = scenes
    pair = pair_settings(sc)
    assert pair.stabilize > 0  # the penalty is part of the identity
    rng = np.random.default_rng(1)
    K, n = 3, g.n
    M = 0.3075 * rng.uniform(0.7, 1.4, (K, n))
    P = rng.normal(0.0, 0.05, (K, n, 2)) * M[:, :, None]
    Pp = P[:, idx].copy()
    Pp[:, up, 1] *= -1
    ew = _engine(sc.box, g.positions, pair, images, Solid.of_scene(sc, eps_w=0.0))
    ep = _engine(scp.box, gp.positions, pair_settings(scp), images)
    try:
        fw = ew.evaluate_images(M, P, want_mu=True)
        fp = ep.evaluate_images(M[:, idx], Pp, want_mu=True)
    finally:
        ew.close()
        ep.close()
    lo = ~up
    np.testing.assert_allclose(fp.free_energy, 2.0 * fw.free_energy, rtol=1e-12)
    assert np.abs(fp.mu[:, lo] - fw.mu[:, idx[lo]]).max() <= 1e-12 * np.abs(fw.mu).max()
    assert np.abs(fp.fc[:, lo] - fw.fc[:, idx[lo]]).max() <= 1e-12 * np.abs(fw.fc).max()


def test_wetting_potential_energy_and_its_derivatives(scenes):
    """eps_w = -0.4 (wetting): F_h(eps) - F_h(0) = sum m_i phi_i with phi from the
    profile written out here; mu and F^C against central differences of F_h in the
    fluid's masses and in the positions of atoms next to the walls (each move takes
    its mirror image along, reflected)."""
    from pyworkflow.lammps.engine import FixedEngine, Solid, pair_settings

    sc, _, g, _, _, _ = scenes
    pair = pair_settings(sc)
    eps = -0.4
    rng = np.random.default_rng(2)
    n = g.n
    m = 0.3075 * rng.uniform(0.8, 1.25, n)
    zero = np.zeros((n, 2))
    y = g.positions[:, 1]
    s0, s1 = np.clip(1 - (y / 2.0) ** 2, 0, None), np.clip(1 - ((10.0 - y) / 2.0) ** 2, 0, None)
    phi = eps * (s0 ** 3 + s1 ** 3)  # v(s) = (1 - s^2)^3, range 2 widths = 2
    e0 = FixedEngine(sc.box, g.positions, pair, masses=m, solid=Solid.of_scene(sc, eps_w=0.0))
    e1 = FixedEngine(sc.box, g.positions, pair, masses=m, solid=Solid.of_scene(sc, eps_w=eps))
    try:
        U0 = e0.evaluate(m, zero)[2]
        fc, _, U1, mu = e1.evaluate(m, zero)
        assert U1 - U0 == pytest.approx(float(m @ phi), rel=1e-10)
        h = 1e-5
        for j in (3, 20, 40, 399, 779):  # rows at the walls and in the bulk
            d = np.zeros(n)
            d[j] = h
            fd = (e1.evaluate(m + d, zero)[2] - e1.evaluate(m - d, zero)[2]) / (2 * h)
            assert fd == pytest.approx(mu[j], rel=2e-6, abs=1e-9)
    finally:
        e0.close()
        e1.close()
    # positions: atom j moved by +-h along y (its image follows, mirrored)
    for j in (0, 19):  # y = 0.25 (lower wall), y = 9.75 (upper wall)
        vals = []
        for sgn in (1, -1):
            x = g.positions.copy()
            x[j, 1] += sgn * h
            sol = Solid.of_scene(sc, eps_w=eps)
            xs = sol.positions.copy()
            img = np.where(sol.partner == j)[0]
            assert len(img) == 1
            xs[img, 1] -= sgn * h  # the mirror image moves the other way
            from pyworkflow.physics.walls import wall_field

            ph, gr = wall_field(sc, eps, x)
            sol = replace(sol, positions=xs, phi=ph, grad_phi=gr)
            e = FixedEngine(sc.box, x, pair, masses=m, solid=sol)
            try:
                vals.append(e.evaluate(m, zero)[2])
            finally:
                e.close()
        fd = -(vals[0] - vals[1]) / (2 * h)
        assert fd == pytest.approx(fc[j, 1], rel=2e-6, abs=1e-8), (j, fd, fc[j, 1])
        assert abs(fc[j, 1]) > 1e-3  # the wall pushes: the check is not on a zero


@pytest.fixture(scope="module")
def wall_saddle():
    from pyworkflow.path import driver, saddle

    sc = S.load(WALL2D)
    su = driver.setup(sc)
    try:
        import tempfile

        with tempfile.TemporaryDirectory() as td:
            st = driver.run_path(sc, str(Path(td) / "w.h5"), quiet=True, su=su)
        nk = saddle.newton_krylov_saddle(su, st.mass[st.saddle_index], rtol=1e-8)
        yield st, nk
    finally:
        su.close()


def test_mirror_test_the_nucleus_on_a_neutral_wall_is_half(wall_saddle, small_path):
    """DESIGN §7 (a), issue 23 item 3 (a): wall-2d (20 x 10 between neutral walls) against
    the main job's periodic 20 x 20 box at the same mean density."""
    from pyworkflow.path import saddle

    st, nk = wall_saddle
    assert st.converged and nk.converged
    su_p, st_p = small_path["setup"], small_path["state"]
    nk_p = saddle.newton_krylov_saddle(su_p, st_p.mass[st_p.saddle_index], rtol=1e-8)
    assert nk_p.converged
    Fw_A, Fp_A = float(st.free_energy[0]), float(st_p.free_energy[0])
    ratio = (nk.free_energy - Fw_A) / (nk_p.free_energy - Fp_A)
    assert ratio == pytest.approx(0.5, abs=1e-8)
    assert st.barrier / st_p.barrier == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize("theta", [45.0, 135.0])
def test_particle_angle_follows_the_continuum_map(theta):
    """The Young angle of the particles' planar tensions (mirror walls, dx = 0.5) at the
    continuum's eps_w for theta: within 1 degree (measured 44.62 and 135.38; the error
    falls to 0.08 and 0.03 degrees at dx = 0.25, 0.125, module docstring)."""
    from pyworkflow.continuum.wall import MirrorWall
    from pyworkflow.physics.kernel import Kernel
    from pyworkflow.physics.models import DoubleWell
    from pyworkflow.testing.reference import mirror_wall_tensions

    dx = 0.5
    mw = MirrorWall(DoubleWell(A=0.5, rho_v=1.0, rho_l=3.0), 1.0, Kernel(2, 1.2 * dx, 3.6 * dx, True),
                    range_=2.0)
    eps = mw.eps_for_angle(theta)
    r = mirror_wall_tensions(dx, [eps, 0.0])
    (_, _, _, th), (_, sv0, sl0, th0) = r["rows"]
    assert th == pytest.approx(theta, abs=1.0)
    assert abs(th - theta) > 0.1  # the discretization error is there (measured 0.38)
    assert th0 == pytest.approx(90.0, abs=1e-6) and abs(sv0) < 1e-9 and abs(sl0) < 1e-9


def test_body_force_poiseuille_flow_between_mirror_walls_is_no_slip(scenes):
    """Issue 23 item 3 (d): the steady flow of the fixed-position momentum equation under a
    uniform body force g (per unit mass) along the walls, R v = m g (the pair friction with
    the images at rest), solved by conjugate gradients on the engine's friction force.  The
    analytic profile u = (rho g / 2 eta_eff) y (L - y) needs the lattice's own shear
    viscosity eta_eff (the SPH friction's, 0.949 eta at sigma = 1.2 spacings), measured
    here independently in the periodic doubled box without walls (a sin(k y) body force,
    k = 2 pi / 20).  Measured at spacing 0.5: the fitted parabola's curvature 0.9929 of the
    analytic one (0.9981 at spacing 0.25: second order), its zeros at y = -0.147 and L + 0.147
    (a slip length of 0.29 spacings, 0.28 at 0.25: the no-slip plane converges to the
    wall), the largest deviation from the analytic profile 6.2 % (3.0 % at 0.25).
    Tolerances: curvature 1.5 %, zeros within half a spacing of the walls, 10 %."""
    from scipy.sparse.linalg import LinearOperator, cg

    from pyworkflow.lammps.engine import FixedEngine, Solid, pair_settings

    sc, scp, g, gp, _, _ = scenes
    dx, rho, eta, acc = 0.5, sc.fluid.rho_mean, sc.fluid.eta[0], 1e-3

    def steady(box, x, solid, force):
        m = np.full(len(x), rho * dx * dx)
        eng = FixedEngine(box, x, pair_settings(sc), masses=m, solid=solid)

        def friction(u):
            P = np.zeros((len(x), 2))
            P[:, 0] = u * m
            return -eng.evaluate(m, P)[1][:, 0]

        try:
            u, info = cg(LinearOperator((len(x), len(x)), matvec=friction), m * force, rtol=1e-12,
                         maxiter=5000)
        finally:
            eng.close()
        assert info == 0
        return u

    yp = gp.positions[:, 1]
    k = 2 * np.pi / scp.box[1]
    up = steady(scp.box, gp.positions, None, acc * np.sin(k * yp))
    eta_eff = rho * acc / (k * k * float(up @ np.sin(k * yp)) / float(np.sin(k * yp) @ np.sin(k * yp)))
    assert 0.9 * eta < eta_eff < eta
    u = steady(sc.box, g.positions, Solid.of_scene(sc), np.full(g.n, acc))
    y, L = g.positions[:, 1], sc.box[1]
    ys = np.unique(y)
    us = np.array([u[y == v].mean() for v in ys])
    assert np.abs(u - us[np.searchsorted(ys, y)]).max() < 1e-9 * us.max()  # uniform along x
    c = np.polyfit(ys, us, 2)
    assert c[0] / (-rho * acc / (2 * eta_eff)) == pytest.approx(1.0, abs=0.015)
    lo, hi = np.sort(np.roots(c))
    assert abs(lo) < 0.5 * dx and abs(hi - L) < 0.5 * dx
    ua = rho * acc / (2 * eta_eff) * y * (L - y)
    assert np.abs(u - ua).max() < 0.10 * ua.max()


@pytest.mark.parametrize("theta", [60.0, 90.0, 120.0])
def test_contact_angle_of_a_drawn_cap(theta):
    """pyworkflow.physics.walls.contact_angle_of on a tanh cap drawn on wall-2d's lattice
    (circle of radius 5.5 whose centre sits at -R cos theta): the circle fit returns theta
    within 0.5 degree and R within 2 % (the contour of a tanh profile is the circle at
    the mid density; the linear interpolation along rows and columns errs by O(dx^2 / w))."""
    import math

    from pyworkflow.physics import walls
    from pyworkflow.physics.lattice import positions

    sc = S.load(WALL2D)
    x = positions(sc.box, 0.5)
    R = 5.5
    yc = -R * math.cos(math.radians(theta))
    r = np.hypot(x[:, 0] - 10.0, x[:, 1] - yc)
    rho = 2.0 - np.tanh(r - R)  # rho_v = 1 outside, rho_l = 3 inside, width 1
    th, Rfit, yfit, npts = walls.contact_angle_of(sc, x, rho)
    assert th == pytest.approx(theta, abs=0.5) and Rfit == pytest.approx(R, rel=0.02)
    assert npts >= 10
