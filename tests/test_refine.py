"""Richardson extrapolation over particle resolutions (pyworkflow.path.refine): the
extrapolation formulas on synthetic data, the refined scenes (sigma/h, rc/h fixed,
numeric steps scaled by h^2, boxes that must fit), the scene writer, the extrapolation
of the droplet's depth H_B - H_A and of the reverse barrier H_TS - H_B (the same
Richardson formula, checked against analytic sequences written out here), the
continuum depth against the continuum's own endpoints, and the ``refine`` command on
the tiny scene (two levels, ~10 s with LAMMPS)."""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import re

import numpy as np
import pytest

from pyworkflow.path import refine as R
from pyworkflow.config import scene as S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = sorted(glob.glob(os.path.join(ROOT, "inputs", "scenes", "*.toml")))


def test_richardson_on_synthetic_sequences():
    h = [0.5, 0.4, 0.32]
    B = [1.0 + 0.3 * x**2 for x in h]
    r = R.richardson(h, B)
    assert r["order_observed"] == pytest.approx(2.0, abs=1e-8)
    assert r["extrapolated"] == pytest.approx(1.0, abs=1e-12)
    assert r["error_estimate"] < 1e-10
    # two levels: the assumed order (2) is exact here; the error bar is the spread over
    # p in [1.5, 2.5]
    r2 = R.richardson(h[:2], B[:2])
    assert r2["order_observed"] is None and r2["order"] == 2.0
    assert r2["extrapolated"] == pytest.approx(1.0, abs=1e-12)
    lo = R.extrapolate(0.5, 0.4, B[0], B[1], 1.5)
    hi = R.extrapolate(0.5, 0.4, B[0], B[1], 2.5)
    assert r2["error_estimate"] == pytest.approx(max(abs(lo - 1), abs(hi - 1)))
    # a third-order sequence: observed order 3 with unequal ratios, exact extrapolation
    h3 = [0.6, 0.45, 0.3]
    B3 = [2.0 - 0.1 * x**3 for x in h3]
    r3 = R.richardson(h3, B3)
    assert r3["order_observed"] == pytest.approx(3.0, abs=1e-8)
    assert r3["extrapolated"] == pytest.approx(2.0, abs=1e-12)
    # differences of opposite signs: no observed order, the assumed one is used
    assert R.observed_order([0.5, 0.4, 0.3], [1.0, 1.1, 1.05]) is None


@pytest.mark.parametrize("path", SCENES, ids=os.path.basename)
def test_scene_writer_round_trips(path):
    s = S.load(path)
    back = S.parse(R.to_toml(s))
    for t in ("fluid", "particles", "path", "shear", "dynamics"):
        assert getattr(back, t) == getattr(s, t), t
    assert (back.name, back.dimension, back.box) == (s.name, s.dimension, s.box)


def test_level_scene_keeps_ratios_and_scales_steps():
    s = S.load(os.path.join(ROOT, "inputs", "scenes", "droplet-2d-ratio10.toml"))
    text = re.sub(r"(?m)^relax_dt = .*$", "relax_dt = 0.05", re.sub(r"(?m)^dt = .*$", "dt = 0.025", R.to_toml(s)))
    s = S.parse(text)  # numeric steps, to see them scaled
    lv = R.level_scene(s, 1.25)
    p, q = s.particles, lv.particles
    assert q.spacing == pytest.approx(p.spacing / 1.25) and q.sigma / q.spacing == pytest.approx(p.sigma / p.spacing)
    assert q.rc / q.sigma == pytest.approx(p.rc / p.sigma) and q.quadrature == p.quadrature
    assert lv.path.dt == pytest.approx(s.path.dt / 1.5625)
    assert lv.path.relax_dt == pytest.approx(s.path.relax_dt / 1.5625)
    assert lv.fluid == s.fluid and lv.box == s.box
    assert "refined by 1.25" in lv.source
    # 75 / (0.5 / 1.25) is not a whole number of spacings: the error names the factor
    big = S.load(os.path.join(ROOT, "inputs", "scenes", "droplet-2d.toml"))
    with pytest.raises(S.SceneError, match=r"refinement factor 1.25 .*box\[0\]"):
        R.level_scene(big, 1.25)
    assert R.default_factors(big) == (1.0, 4 / 3)
    assert R.default_factors(s) == (1.0, 1.25)
    # the original scene is untouched
    assert s.particles.spacing == 0.5


def _richardson_by_hand(h, B, p):
    """B(h) = B0 + c h^p through the two finest levels, solved for B0 (written out here,
    independent of pyworkflow.path.refine)."""
    (h1, h2), (b1, b2) = h[-2:], B[-2:]
    c = (b1 - b2) / (h1**p - h2**p)
    return b2 - c * h2**p


def _levels(h, seqs):
    """Synthetic refine.Level rows with the given barrier / depth / reverse sequences."""
    out = []
    for i, x in enumerate(h):
        b, d, r = (seqs[q][i] for q in R.QUANTITIES)
        out.append(R.Level(factor=h[0] / x, spacing=x, sigma=1.2 * x, particles=100 * (i + 1), barrier=b,
                           droplet_depth=d, reverse_barrier=r, H_A=10.0, H_B=10.0 + d, H_saddle=10.0 + b,
                           converged=True, iterations=1, residual=0.0, wall_time=0.0))
    return out


@pytest.mark.parametrize("nlev", [2, 3])
def test_depth_and_reverse_barrier_are_extrapolated_by_the_richardson_formula(nlev):
    """B(h) = B0 + c h^p with different B0, c, p for the three quantities: each one's
    extrapolation is exactly B0 (three levels: its own observed order; two levels: the
    assumed order 2, exact for the p = 2 sequence and by the formula for the others),
    and its error estimate is the one richardson() gives for that sequence, not the
    barrier's."""
    from tests.conftest import tiny_scene

    h = [0.5, 0.4, 1 / 3][:nlev]
    law = dict(barrier=(2.0, 0.3, 2.0), droplet_depth=(-3.6, 0.1, 2.0), reverse_barrier=(5.6, 0.8, 3.0))
    seqs = {q: [B0 + c * x**p for x in h] for q, (B0, c, p) in law.items()}
    res = R.summarize(tiny_scene(), _levels(h, seqs), continuum=False)
    for q, (B0, c, p) in law.items():
        r = res[q]
        if nlev == 3:
            assert r["order_observed"] == pytest.approx(p, abs=1e-7), q
            assert r["extrapolated"] == pytest.approx(B0, abs=1e-10), q
        else:
            assert r["order_observed"] is None and r["order"] == 2.0
            assert r["extrapolated"] == pytest.approx(_richardson_by_hand(h, seqs[q], 2.0), abs=1e-12), q
            if p == 2.0:
                assert r["extrapolated"] == pytest.approx(B0, abs=1e-12), q
        assert r["correction"] == pytest.approx(r["extrapolated"] - seqs[q][-1], abs=1e-14)
        assert r["error_estimate"] == pytest.approx(R.richardson(h, seqs[q])["error_estimate"], abs=1e-14)
    for lv, d in zip(h, res["levels"]):
        assert d["droplet_depth"] == pytest.approx(d["H_B"] - d["H_A"])
    # the barrier's flat keys are the barrier's, not another quantity's
    assert res["extrapolated"] == res["barrier"]["extrapolated"]


def test_continuum_values_and_errors_of_depth_and_reverse_barrier():
    """With a continuum reference: each quantity's continuum value is the right
    difference of F_uniform, F_droplet, F_saddle, and each level's error is its own."""
    from tests.conftest import tiny_scene

    h = [0.5, 0.4]
    seqs = dict(barrier=[2.1, 2.0], droplet_depth=[-3.7, -3.65], reverse_barrier=[5.8, 5.65])
    ref = dict(F_uniform=33.0, F_droplet=29.4, F_saddle=34.95, grid={}, wall_time_total=0.0)
    res = R.summarize(tiny_scene(), _levels(h, seqs), reference=ref)
    c = res["continuum"]
    assert c["barrier"] == pytest.approx(1.95) and c["droplet_depth"] == pytest.approx(-3.6)
    assert c["reverse_barrier"] == pytest.approx(5.55)
    for q, key in (("barrier", "error"), ("droplet_depth", "error_droplet_depth"),
                   ("reverse_barrier", "error_reverse_barrier")):
        cq = c[q]
        assert res[q]["continuum"] == cq
        for d, b in zip(res["levels"], seqs[q]):
            assert d[key] == pytest.approx((b - cq) / cq)
        assert res[q]["error_extrapolated"] == pytest.approx((res[q]["extrapolated"] - cq) / cq)
    assert res["error_extrapolated"] == res["barrier"]["error_extrapolated"]


def test_continuum_depth_is_the_difference_of_its_own_endpoints():
    """The continuum's droplet_depth and reverse_barrier against the energies of its own
    endpoints recomputed independently: the uniform state V f(rho_mean) in closed form,
    the droplet and the nucleus as int f(rho) + kappa/2 |grad rho|^2 with the spectral
    gradient (the solver uses the form -rho Lap rho/2); agreement to 1e-9 relative
    (measured 5e-15 on this 40 x 40 grid)."""
    from pyworkflow.continuum import solver as C
    from tests.conftest import tiny_scene

    sc = tiny_scene()
    fl = sc.fluid
    model = fl.free_energy
    shape = C.grid_for(sc.box, model.width(fl.kappa), 4.0)
    ref = C.solve(model, fl.kappa, sc.box, fl.rho_mean, shape, hessian=False)
    s = ref.summary()
    g = ref.grid

    def energy(rho):
        grad2 = sum(gr * gr for gr in g.gradient(rho))
        return float(g.integrate(model.f(rho) + 0.5 * fl.kappa * grad2))

    FA = float(np.prod(sc.box)) * float(model.f(fl.rho_mean))
    FB, FS = energy(ref.rho_droplet), energy(ref.rho_saddle)
    assert s["F_uniform"] == pytest.approx(FA, rel=1e-12)
    assert s["droplet_depth"] == pytest.approx(FB - FA, rel=1e-9)
    assert s["reverse_barrier"] == pytest.approx(FS - FB, rel=1e-9)
    assert s["barrier"] == pytest.approx(FS - FA, rel=1e-9)
    assert s["droplet_depth"] < 0 < s["barrier"] < s["reverse_barrier"]


@pytest.fixture(scope="module")
def tiny_refine(tmp_path_factory):
    import contextlib
    import io

    from pyworkflow import cli
    from tests.conftest import TINY_SCENE

    d = tmp_path_factory.mktemp("refine")
    p = d / "tiny.toml"
    p.write_text(TINY_SCENE)
    out = d / "r.json"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["refine", str(p), "--factors", "1", "1.25", "-o", str(out), "--quiet"])
    return rc, json.loads(out.read_text()), buf.getvalue()


def test_refine_command_on_the_tiny_scene(tiny_refine):
    """Two levels (h = 0.5, 0.4; path.relax_tol loosened to 1e-3); measured: barriers
    0.4174, 0.4005 against the continuum 0.3733 (+11.8 %, +7.3 %: the tiny scene's
    critical nucleus is barely two spacings across); the extrapolation (order 2
    assumed) 0.3704, -0.8 %."""
    rc, d, _ = tiny_refine
    assert rc == 0
    lv = d["levels"]
    assert [x["spacing"] for x in lv] == [0.5, 0.4]
    assert all(x["converged"] for x in lv)
    assert lv[1]["particles"] == 625
    B = [x["barrier"] for x in lv]
    assert d["extrapolated"] == pytest.approx(R.extrapolate(0.5, 0.4, B[0], B[1], 2.0))
    assert d["order"] == 2.0 and d["order_observed"] is None and d["error_estimate"] > 0
    c = d["continuum"]["barrier"]
    assert c == pytest.approx(0.37335, abs=1e-4)
    # each refinement moves toward the continuum, the extrapolation closer still
    assert abs(lv[1]["error"]) < abs(lv[0]["error"])
    assert abs(d["error_extrapolated"]) < abs(lv[1]["error"])
    assert abs(d["extrapolated"] - c) < 3 * d["error_estimate"]


def test_refine_reports_depth_and_reverse_barrier(tiny_refine):
    """The JSON carries droplet_depth = H_B - H_A and reverse_barrier = H_TS - H_B per
    level and extrapolated (the two-level formula with the assumed order 2, written out
    here), with the continuum values F_droplet - F_uniform and F_saddle - F_droplet and
    the errors; the command prints them.  Measured on the tiny scene (h = 0.5, 0.4):
    depth -0.6896, -0.7049 against the continuum -0.7383 (-6.6 %, -4.5 %; extrapolated
    -0.7321, -0.8 %), reverse barrier 1.1088, 1.1070 against 1.1116 (-0.25 %, -0.42 %;
    extrapolated 1.1037, -0.7 %)."""
    rc, d, text = tiny_refine
    assert rc == 0
    lv = d["levels"]
    for x in lv:
        assert x["droplet_depth"] == pytest.approx(x["H_B"] - x["H_A"], abs=1e-10)
        assert x["reverse_barrier"] == pytest.approx(x["H_saddle"] - x["H_B"], abs=1e-10)
        assert x["barrier"] == pytest.approx(x["H_saddle"] - x["H_A"], abs=1e-10)
        assert x["droplet_depth"] < 0 < x["barrier"] < x["reverse_barrier"]
    c = d["continuum"]
    assert c["droplet_depth"] == pytest.approx(c["F_droplet"] - c["F_uniform"], abs=1e-12)
    assert c["reverse_barrier"] == pytest.approx(c["F_saddle"] - c["F_droplet"], abs=1e-12)
    assert c["barrier"] == pytest.approx(c["F_saddle"] - c["F_uniform"], abs=1e-12)
    for q, key in (("droplet_depth", "error_droplet_depth"), ("reverse_barrier", "error_reverse_barrier")):
        seq = [x[q] for x in lv]
        r = d[q]
        assert r["extrapolated"] == pytest.approx(_richardson_by_hand([0.5, 0.4], seq, 2.0), abs=1e-10)
        assert r["order"] == 2.0 and r["order_observed"] is None and r["error_estimate"] > 0
        assert r["continuum"] == c[q]
        for x in lv:
            assert x[key] == pytest.approx((x[q] - c[q]) / c[q])
        assert r["error_extrapolated"] == pytest.approx((r["extrapolated"] - c[q]) / c[q])
        # within 10 % (depth) and 1 % (reverse barrier) of the continuum at these spacings
        assert abs(lv[0][key]) < (0.1 if q == "droplet_depth" else 0.01) and abs(lv[1][key]) < 0.1
    assert abs(lv[1]["error_droplet_depth"]) < abs(lv[0]["error_droplet_depth"])  # refinement helps
    assert abs(d["droplet_depth"]["error_extrapolated"]) < abs(lv[1]["error_droplet_depth"])
    assert d["relax_tol"] == [1e-3, 1e-3]  # minimized endpoints: loosened (no effect on them)
    assert "extrapolated droplet depth" in text and "extrapolated reverse barrier" in text
    assert "continuum droplet depth" in text and "continuum reverse barrier" in text


def test_relax_tol_is_loosened_only_for_minimized_endpoints():
    """"auto": 1e-3 where the endpoints are minima of F_h, the scene's own tolerance where
    the flow relaxes them (there 1e-3 would move the depth by 0.16 %, see refine)."""
    from tests.conftest import tiny_scene

    assert R.level_relax_tol(tiny_scene()) == 1e-3
    assert R.level_relax_tol(tiny_scene(relax_stepper='"explicit"')) == 3e-4
    assert R.level_relax_tol(tiny_scene(), None) == 3e-4
    assert R.level_relax_tol(tiny_scene(relax_stepper='"explicit"'), 1e-2) == 1e-2
    shear = S.load(os.path.join(ROOT, "inputs", "scenes", "shear-2d.toml"))
    assert R.level_relax_tol(shear) == shear.path.relax_tol


def test_refine_refuses_bad_factors(tmp_path):
    from pyworkflow import cli
    from tests.conftest import TINY_SCENE

    p = tmp_path / "tiny.toml"
    p.write_text(TINY_SCENE)
    assert cli.main(["refine", str(p), "--factors", "1", "1.23"]) == 1  # 10/(0.5/1.23) not whole
    assert cli.main(["refine", str(p), "--factors", "1"]) == 1
    assert cli.main(["refine", str(p), "--factors", "1", "-2"]) == 1


def test_level_is_a_copy():
    from tests.conftest import tiny_scene

    s = tiny_scene()
    lv = R.level_scene(s, 2.0)
    assert dataclasses.asdict(s.particles)["spacing"] == 0.5 and lv.particles.spacing == 0.25


def test_an_observed_order_far_from_two_is_flagged():
    """Three levels whose depth converges at order 0.3 (as the 3D reverse barrier over
    0.625, 0.5, 0.4): the extrapolation uses it, with a warning naming the quantity."""
    from tests.conftest import tiny_scene

    h = [0.625, 0.5, 0.4]
    seqs = dict(barrier=[1.0 + 0.3 * x**2 for x in h], droplet_depth=[-3.0 + 0.5 * x**0.3 for x in h],
                reverse_barrier=[4.0 + 0.1 * x**2 for x in h])
    res = R.summarize(tiny_scene(), _levels(h, seqs), continuum=False)
    assert res["droplet_depth"]["order_observed"] == pytest.approx(0.3, abs=1e-7)
    assert [w for w in res["warnings"] if "droplet depth's observed order 0.3" in w]
    assert not [w for w in res["warnings"] if "barrier" in w]
