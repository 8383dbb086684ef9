"""The planar tensions and Young angle of the wall model's continuum
(pyworkflow.continuum.wall), against facts not computed with the same code:

* chi(x), the kernel's share behind a plane: 1/2 at the plane, 0 beyond rc, chi' by
  finite differences, and erfc(x/sigma)/2 for the Gaussian with a far cutoff (its 1D
  marginal is the 1D Gaussian);
* gamma_lv against the double well's analytic tension sqrt(2 kappa A)(rho_l - rho_v)^3/6,
  second order under grid refinement (midpoint rule);
* gamma_sv = gamma_sl = 0 at eps_w = 0 when rho_s <= 2 rho_v: the fluid's own density
  rho = (rho_b - rho_s chi)/(1 - chi) >= 0 makes the density n a fluid atom sees
  constant, so the (non-negative) integrand vanishes: theta = 90 degrees exactly;
* Hellmann-Feynman: d gamma_sw/d eps_w = int rho psi dx at the minimizer;
* cos theta decreasing in eps_w; the inverse map returns the angle asked.

Tolerances: the midpoint rule's error is O(h^2) (measured ratio 4.0 per halving); at
the default h = w/40 gamma_lv is within 5e-5 relative of the closed form, so 2e-4 is
the bound; Newton stops at |dE/ds|/h < 1e-9, so energies are good to ~1e-12 and the
finite-difference derivatives (step 1e-4) to ~1e-8 relative (bound 1e-6).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erfc

from pyworkflow.continuum.wall import PlanarWall, solid_fraction
from pyworkflow.physics.kernel import Kernel
from pyworkflow.physics.models import DoubleWell

MODEL = DoubleWell(A=0.5, rho_v=1.0, rho_l=3.0)
KAPPA = 1.0
KERNEL = Kernel(2, 0.6, 1.8, True)


@pytest.mark.parametrize("dim,taper", [(2, True), (3, True), (2, False), (3, False)])
def test_solid_fraction(dim, taper):
    k = Kernel(dim, 0.6, 1.8, taper)
    x = np.array([0.0, 0.2, 0.7, 1.3, 1.8, 2.5])
    chi, dchi = solid_fraction(k, x)
    # (the cut Gaussian's jump at rc slows the quadrature: 1e-9)
    assert chi[0] == pytest.approx(0.5, abs=1e-12 if taper else 1e-9)
    assert chi[-2] == 0.0 and chi[-1] == 0.0
    assert np.all(np.diff(chi) <= 0)
    h = 1e-5
    xs = x[1:4]
    fd = (solid_fraction(k, xs + h)[0] - solid_fraction(k, xs - h)[0]) / (2 * h)
    np.testing.assert_allclose(dchi[1:4], fd, rtol=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_solid_fraction_of_a_far_cut_gaussian_is_erfc(dim):
    sigma = 0.6
    k = Kernel(dim, sigma, 6 * sigma, False)  # e^-36: the cut is invisible
    x = np.linspace(0, 2.5, 11)
    np.testing.assert_allclose(solid_fraction(k, x)[0], 0.5 * erfc(x / sigma), atol=1e-12)


def test_liquid_vapor_tension_is_analytic_and_second_order():
    exact = MODEL.tension(KAPPA)
    assert exact == pytest.approx(math.sqrt(2 * KAPPA * 0.5) * 2.0**3 / 6)
    w = MODEL.width(KAPPA)
    errs = []
    for h in (w / 20, w / 40, w / 80):
        errs.append(PlanarWall(MODEL, KAPPA, KERNEL, 2.0, h=h).liquid_vapor().tension - exact)
    assert abs(errs[1]) / exact < 2e-4
    for a, b in zip(errs, errs[1:]):
        assert 3.6 < a / b < 4.4, errs


def test_neutral_wall_at_zero_eps_when_the_fluid_can_compensate():
    for rho_s in (1.0, 2.0):
        pw = PlanarWall(MODEL, KAPPA, KERNEL, rho_s)
        sv, sl = pw.wall(0.0, "vapor"), pw.wall(0.0, "liquid")
        # O(h^4) here: 1.7e-7 for rho_s = 1 at h = w/40 (gamma_lv = 1.33)
        assert abs(sv.tension) < 1e-6 and abs(sl.tension) < 1e-6
        assert pw.contact_angle(0.0) == pytest.approx(90.0, abs=1e-4)
        # the compensating profile: n = (1 - chi) rho + rho_s chi = rho_b
        chi = solid_fraction(KERNEL, sl.x)[0]
        n = (1 - chi) * sl.rho + rho_s * chi
        assert np.max(np.abs(n - 3.0)) < 1e-2
    # a solid denser than 2 rho_v: the vapor cannot compensate (rho >= 0), it pays a
    # tension the liquid does not, so the wall is wetting (a small effect: gamma_sv = 6.8e-5 for rho_s = 3, 400 x the discretization floor)
    pw = PlanarWall(MODEL, KAPPA, KERNEL, 3.0)
    assert pw.wall(0.0, "vapor").tension > 4e-5
    assert pw.wall(0.0, "liquid").tension < 1e-6
    assert pw.contact_angle(0.0) < 89.999


@pytest.mark.parametrize("phase", ["vapor", "liquid"])
def test_tension_derivative_is_hellmann_feynman(phase):
    pw = PlanarWall(MODEL, KAPPA, KERNEL, 2.0)
    eps, d = -0.4, 1e-4
    prof = pw.wall(eps, phase)
    x = prof.x
    xm = 0.5 * (x[1:] + x[:-1])
    rm = 0.5 * (prof.rho[1:] + prof.rho[:-1])
    hf = float(np.sum(rm * pw.wall_field(xm)) * (x[1] - x[0]))
    fd = (pw.wall(eps + d, phase).tension - pw.wall(eps - d, phase).tension) / (2 * d)
    assert fd == pytest.approx(hf, rel=1e-6)
    assert hf > 0


def test_young_angle_is_monotone_and_inverted():
    pw = PlanarWall(MODEL, KAPPA, KERNEL, 2.0)
    eps = np.linspace(-0.9, 0.9, 7)
    c = np.array([pw.cos_theta(e) for e in eps])
    assert np.all(np.diff(c) < 0), c
    for theta in (45.0, 90.0, 135.0):
        e = pw.eps_for_angle(theta)
        assert pw.contact_angle(e) == pytest.approx(theta, abs=1e-6)
    e90 = pw.eps_for_angle(90.0)
    assert pw.wall(e90, "vapor").tension == pytest.approx(pw.wall(e90, "liquid").tension, abs=1e-9)
    assert pw.eps_for_angle(45.0) < e90 < pw.eps_for_angle(135.0)
    # beyond complete wetting / drying the angle saturates
    assert pw.contact_angle(-3.0) == 0.0 and pw.contact_angle(3.0) == 180.0


def test_young_angle_converges_under_refinement():
    w = MODEL.width(KAPPA)
    c = [PlanarWall(MODEL, KAPPA, KERNEL, 2.0, h=w / n).cos_theta(-0.5) for n in (20, 40, 80)]
    assert abs(c[2] - c[1]) < abs(c[1] - c[0]) / 3
    assert abs(c[2] - c[1]) < 1e-4


@pytest.mark.parametrize("theta", [0.0, 180.0, -5.0, float("nan")])
def test_contact_angle_out_of_range(theta):
    pw = PlanarWall(MODEL, KAPPA, KERNEL, 2.0)
    with pytest.raises(ValueError, match=r"contact_angle = .* strictly between 0 and 180"):
        pw.eps_for_angle(theta)


def test_background_pressure_leaves_gamma_lv_and_wets_the_wall():
    """pb: f -> f - P0 and p_c -> p_c + P0 cancel in the bulk and through a free
    interface (rho/n = 1), not at the wall, where P0 int (1 - rho/n) dx favours the
    denser phase: the eps_w = 0 wall wets with pb = 10 (the dynamics' value)."""
    a = PlanarWall(MODEL, KAPPA, KERNEL, 2.0)
    b = PlanarWall(MODEL, KAPPA, KERNEL, 2.0, pb=10.0)
    assert b.gamma_lv() == pytest.approx(a.gamma_lv(), rel=1e-10)
    assert b.contact_angle(0.0) < 45.0
    assert b.eps_for_angle(90.0) > 1.0


# -- the mirror wall's continuum (MirrorWall: Neumann boundary, wetting potential) ---------

def _mirror(kernel=KERNEL, range_=2.0):
    from pyworkflow.continuum.wall import MirrorWall

    return MirrorWall(MODEL, KAPPA, kernel, range_=range_)


def test_mirror_wall_is_neutral_at_zero_eps_for_every_kernel():
    """A mirror plane: the bulk phases are the profiles, both wall tensions vanish."""
    for kern in (KERNEL, Kernel(3, 0.3, 0.9, True)):
        sv, sl, glv = _mirror(kern).tensions(0.0)
        assert abs(sv) < 1e-12 and abs(sl) < 1e-12 and glv == pytest.approx(4.0 / 3.0, rel=2e-4)


@pytest.mark.parametrize("phase", ["vapor", "liquid"])
@pytest.mark.parametrize("eps", [-0.5, 0.5])
def test_mirror_wall_profile_is_stationary_and_hellmann_feynman(phase, eps):
    """The returned profile is a critical point of the discrete energy, by central
    differences of the energy alone along random directions (relative 1e-7 of the
    directional scale |e| h sum|d|: the energies' round-off ~1e-13 over a step 1e-5);
    and d gamma/d eps_w = int v rho dx by central differences of the tension (1e-6)."""
    mw = _mirror()
    prof = mw.wall(eps, phase)
    x, xm, h, v, _ = mw._grid(True)
    rng = np.random.default_rng(0)
    for _ in range(3):
        dirn = rng.normal(size=len(x)) * np.exp(-x / 2.0)  # near the wall, where the field acts
        dirn[-1] = 0.0  # the far end is held
        step = 1e-5
        ep = mw._terms(prof.rho + step * dirn, h, v, None, eps)[0]
        em = mw._terms(prof.rho - step * dirn, h, v, None, eps)[0]
        scale = h * float(np.sum(np.abs(dirn))) * max(1.0, abs(eps))
        assert abs(ep - em) / (2 * step) < 1e-7 * scale
    rm = 0.5 * (prof.rho[1:] + prof.rho[:-1])
    hf = h * float(np.sum(rm * v))
    d = 1e-4
    fd = (mw.wall(eps + d, phase).tension - mw.wall(eps - d, phase).tension) / (2 * d)
    assert fd == pytest.approx(hf, rel=1e-6) and hf > 0


def test_mirror_wall_young_map_is_monotone_and_inverted():
    mw = _mirror()
    angles = [mw.contact_angle(e) for e in (-0.8, -0.3, 0.0, 0.3, 0.8)]
    assert all(a < b for a, b in zip(angles, angles[1:]))  # eps_w > 0 dries
    assert angles[2] == pytest.approx(90.0, abs=1e-9)
    for th in (45.0, 135.0):
        assert mw.contact_angle(mw.eps_for_angle(th)) == pytest.approx(th, abs=1e-6)


def test_wall_reference_vapor_tension_equals_the_planar_one():
    """Two solvers of the mirror wall's functional: the 2D pseudo-spectral reference of
    wall-2d at 60 degrees (even fields of the doubled box, pyworkflow.continuum.wall.wall_reference)
    and the 1D planar profile (MirrorWall, midpoint rule, Newton).  The relaxed vapor's excess
    grand potential per unit wall length at its own mu equals the 1D gamma_sv at that mu and
    bulk density, to 1e-4 relative (the 1D grid h = w/40, second order: ~1e-5; the 2D grid
    4 points per width, its potential C^2 at the range: measured 2.1e-5)."""
    from pathlib import Path

    from pyworkflow.config import scene as S
    from pyworkflow.continuum.wall import MirrorWall, wall_reference

    text = (Path(__file__).resolve().parents[1] / "inputs" / "scenes" / "wall-2d.toml").read_text()
    sc = S.parse(text.replace("contact_angle = 90.0", "contact_angle = 60.0"))
    out = wall_reference(sc, check_points_per_width=0)
    v = out["vapor"]
    mw = MirrorWall(MODEL, KAPPA, KERNEL, range_=2.0)
    mw.coex = {"mu": v["mu"], "p": v["p_bulk"]}
    mw.bulk = lambda phase: v["rho_bulk"]
    g1 = mw.wall(out["wall"]["eps_w"], "vapor").tension
    assert v["gamma_sv"] == pytest.approx(g1, rel=1e-4)
    assert abs(g1) > 1e-2  # a wetting wall adsorbs: not a zero
    assert 0.1 < out["ratio"] < 0.5  # wetting lowers the barrier below the mirror's half
