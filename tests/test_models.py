"""The free-energy registry (pyworkflow.physics.models): formulas against finite differences,
the closed forms of the double well against the generic integrals, the van der Waals
phase diagram, and the registry's use by scenes and pair settings.  No LAMMPS."""

from __future__ import annotations

import math
import os
import re

import numpy as np
import pytest

from pyworkflow.physics import models as M
from pyworkflow.config import scene as S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = os.path.join(ROOT, "inputs", "scenes", "droplet-2d-small.toml")
DW = M.make("doublewell", A=0.5, rho_v=1.0, rho_l=3.0)
VDW = M.make("vdw", kT_eos=1.0, a=0.75, b=0.2)  # T/Tc = 0.9, rho_c = 5/3


@pytest.mark.parametrize("model,rho", [(DW, np.linspace(0.3, 3.7, 9)), (VDW, np.linspace(0.2, 4.6, 9))])
def test_derivatives_against_finite_differences(model, rho):
    h = 1e-5
    df = (model.f(rho + h) - model.f(rho - h)) / (2 * h)
    d2f = (model.df(rho + h) - model.df(rho - h)) / (2 * h)
    assert np.allclose(model.df(rho), df, rtol=1e-8, atol=1e-8)
    assert np.allclose(model.d2f(rho), d2f, rtol=1e-7, atol=1e-7)
    assert np.allclose(model.p(rho), rho * model.df(rho) - model.f(rho), rtol=1e-12, atol=1e-12)


def test_double_well_closed_forms_match_the_generic_definitions():
    for A, rv, rl, kappa in [(0.5, 1.0, 3.0, 1.0), (0.02, 1.0, 10.0, 0.81), (2.0, 0.3, 1.1, 0.05)]:
        m = M.make("doublewell", A=A, rho_v=rv, rho_l=rl)
        assert m.tension(kappa) == pytest.approx(math.sqrt(2 * kappa * A) * (rl - rv) ** 3 / 6, rel=1e-14)
        assert m.width(kappa) == pytest.approx(math.sqrt(2 * kappa / A) / (rl - rv), rel=1e-14)
        assert M.Model.tension(m, kappa) == pytest.approx(m.tension(kappa), rel=1e-10)
        assert M.Model.width(m, kappa) == pytest.approx(m.width(kappa), rel=1e-8)
        lo, hi = m.spinodal()
        assert abs(m.d2f(lo)) < 1e-12 * A * (rl - rv) ** 2 and abs(m.d2f(hi)) < 1e-12 * A * (rl - rv) ** 2
        c = m.coexistence()
        assert (c["rho_v"], c["rho_l"], c["mu"], c["p"]) == (rv, rl, 0.0, 0.0)
        assert abs(m.df(rv)) + abs(m.df(rl)) + abs(m.p(rv)) + abs(m.p(rl)) == 0


def test_vdw_phase_diagram():
    rc, Tc = VDW.critical
    assert rc == pytest.approx(1 / (3 * 0.2)) and Tc == pytest.approx(8 * 0.75 / (27 * 0.2))
    assert VDW.d2f(rc) < 0  # below Tc the critical density is inside the spinodal
    s1, s2 = VDW.spinodal()
    assert abs(VDW.d2f(s1)) < 1e-9 and abs(VDW.d2f(s2)) < 1e-9 and s1 < rc < s2
    c = VDW.coexistence()
    rv, rl = c["rho_v"], c["rho_l"]
    assert rv < s1 and rl > s2
    assert VDW.df(rv) == pytest.approx(VDW.df(rl), abs=1e-12)
    assert VDW.p(rv) == pytest.approx(VDW.p(rl), abs=1e-12)
    # the numbers the Laplace-law validation uses (fsolve from a guess): 0.7096, 2.7621
    assert (rv, rl) == pytest.approx((0.70957, 2.76212), abs=1e-4)
    # omega >= 0 between the binodal densities, zero at both
    r = np.linspace(rv, rl, 201)
    om = VDW.omega(r)
    assert om.min() > -1e-12 and abs(om[0]) < 1e-12 and abs(om[-1]) < 1e-12
    # tension: the integral, by Simpson on a fine grid as an independent quadrature
    from scipy.integrate import simpson

    rr = np.linspace(rv, rl, 20001)
    g = simpson(np.sqrt(2 * 0.079 * np.maximum(VDW.omega(rr), 0)), x=rr)
    assert VDW.tension(0.079) == pytest.approx(g, rel=1e-6)


def test_vdw_without_coexistence_says_so():
    hot = M.make("vdw", kT_eos=1.2, a=0.75, b=0.2)  # T > Tc = 1.111
    with pytest.raises(M.ModelError, match="critical temperature"):
        hot.coexistence()


def test_registry_round_trips_pair_style_arguments():
    assert set(M.MODELS) == {"doublewell", "vdw"}
    assert DW.fe_args() == ("doublewell", 0.5, 1.0, 3.0)
    assert VDW.fe_args() == ("vdw", 1.0, 0.75, 0.2)
    for m in (DW, VDW):
        back = M.from_fe(m.fe_args())
        assert type(back) is type(m) and back.params == m.params
    with pytest.raises(ValueError, match="unknown free-energy model"):
        M.from_fe(("lj", 1.0))
    with pytest.raises(ValueError, match="needs 3 values"):
        M.from_fe(("vdw", 1.0, 0.75))


VDW_SCENE = """
name = "vdw"
dimension = 2
box = [12.0, 12.0]
[fluid]
model = "vdw"
kT_eos = 1.0
a = 0.75
b = 0.2
kappa = 0.079
rho_mean = 1.0
eta = [1.0, 2.0]
[particles]
spacing = 0.5
sigma = 0.6
[path]
images = 8
"""


def test_vdw_scene_uses_the_registry():
    from pyworkflow.lammps.engine import pair_settings

    s = S.parse(VDW_SCENE)
    assert s.fluid.model == "vdw" and s.fluid.A is None
    assert (s.fluid.rho_v, s.fluid.rho_l) == pytest.approx(VDW.binodal(), rel=1e-12)
    assert s.fluid.width == pytest.approx(VDW.width(0.079)) and s.fluid.tension == pytest.approx(VDW.tension(0.079))
    assert s.fluid.mu_coex == pytest.approx(VDW.coexistence()["mu"])
    ps = pair_settings(s)
    assert ps.fe == ("vdw", 1.0, 0.75, 0.2)
    assert ps.etarho == pytest.approx(VDW.binodal())  # eta_v, eta_l at the binodal densities
    cmd = ps.command()
    assert "fe vdw 1.0 0.75 0.2" in cmd and "etarho" in cmd
    # the double well keeps its command line (the style's default etarho)
    dw = pair_settings(S.load(SMALL))
    assert dw.fe == ("doublewell", 0.5, 1.0, 3.0) and dw.etarho is None
    # re-validation keeps the filled-in binodal; path physics with the vdw closed-box CNT
    S.validate(s)
    S.check_path(s)
    win = S.droplet_window(s)
    assert 0 < win["R_star"] < win["R_B"]


@pytest.mark.parametrize("edit,key,what", [
    (("kT_eos = 1.0", "kT_eos = 1.0\nA = 0.5"), "fluid.A", "key of model \"doublewell\""),
    (("b = 0.2\n", ""), "fluid.b", "missing key"),
    (("kT_eos = 1.0", "kT_eos = 1.2"), "fluid.kT_eos", "critical temperature"),
    (("kT_eos = 1.0", "kT_eos = 1"), None, None),  # an integer is a number
    (("kT_eos = 1.0", "kT_eos = \"hot\""), "fluid.kT_eos", "must be a number"),
    (("a = 0.75", "a = -0.75"), "fluid.a", "must be > 0"),
    (("b = 0.2", "b = 0.2\nrho_v = 0.8"), "fluid.rho_v", "binodal density"),
    (("model = \"vdw\"", "model = \"lj\""), "fluid.model", "must be"),
    (("rho_mean = 1.0", "rho_mean = 1.5"), "fluid.rho_mean", "spinodal"),
])
def test_vdw_scene_errors_name_the_key(edit, key, what):
    text = VDW_SCENE.replace(*edit)
    assert text != VDW_SCENE
    if key is None:
        S.check_path(S.parse(text))
        return
    with pytest.raises(S.SceneError, match=re.escape(f"'{key}'")) as e:
        S.check_path(S.parse(text))
    assert what in str(e.value)


def test_double_well_scene_refuses_vdw_keys():
    text = open(SMALL).read().replace("A = 0.5", "A = 0.5\nb = 0.2")
    with pytest.raises(S.SceneError, match=re.escape("'fluid.b' is a key of model \"vdw\"")):
        S.parse(text)


def test_pressure_floor_and_background_pressure_in_pair_settings():
    """The pressure floor -min (p - omega) on [rho_v, rho_l] (the smallest background
    pressure that makes p - kappa |grad rho|^2/2 >= 0 through a flat interface): 2.4456
    for the main double well (at rho = 2.532), 30.42 for the ratio-10 one (at 7.80); 0 for
    this van der Waals fluid (p - omega >= 0.2 there).  The scene key fluid.p_background
    reaches the pair style as ``pb``; "auto" is 1.1 x the floor."""
    from pyworkflow.lammps.engine import pair_settings

    assert DW.pressure_floor() == pytest.approx(2.4456, abs=1e-3)
    r10 = M.make("doublewell", A=0.02, rho_v=1.0, rho_l=10.0)
    assert r10.pressure_floor() == pytest.approx(30.4227, abs=1e-3)
    r = np.linspace(0.71, 2.76, 1001)
    assert VDW.pressure_floor() == 0.0 and np.min(VDW.p(r) - VDW.omega(r)) > 0.1
    text = open(SMALL).read()
    assert pair_settings(S.parse(text)).pb == 0.0 and " pb " not in pair_settings(S.parse(text)).command()
    s = S.parse(text.replace("kT = 0.0", "kT = 0.0\np_background = 5.0"))
    assert pair_settings(s).pb == 5.0 and "pb 5.0" in pair_settings(s).command()
    s = S.parse(text.replace("kT = 0.0", "kT = 0.0\np_background = \"auto\""))
    assert pair_settings(s).pb == pytest.approx(1.1 * DW.pressure_floor())
    with pytest.raises(S.SceneError, match="'fluid.p_background'"):
        S.parse(text.replace("kT = 0.0", "kT = 0.0\np_background = -1.0"))


def test_closed_box_cnt_of_the_scene_check_matches_the_continuum_module():
    """scene.droplet_window (linearized Laplace condition, used by `check`) and
    continuum.cnt_barrier (equal chemical potentials) give the same critical radius
    within 3 % for the double well and van der Waals (mu_coex != 0) scenes."""
    from pyworkflow.continuum import solver as C

    for s in (S.load(SMALL), S.parse(VDW_SCENE)):
        w = S.droplet_window(s)
        c = C.cnt_barrier(s.fluid.free_energy, s.fluid.kappa, s.box, s.fluid.rho_mean)
        assert w["R_star"] == pytest.approx(c["R"], rel=0.03), s.name
