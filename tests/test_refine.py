"""Richardson extrapolation over particle resolutions (pyworkflow.path.refine): the
extrapolation formulas on synthetic data, the refined scenes (sigma/h, rc/h fixed,
numeric steps scaled by h^2, boxes that must fit), the scene writer, and the
``refine`` command on the tiny scene (two levels, ~10 s with LAMMPS)."""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import re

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


@pytest.fixture(scope="module")
def tiny_refine(tmp_path_factory):
    from pyworkflow import cli
    from tests.conftest import TINY_SCENE

    d = tmp_path_factory.mktemp("refine")
    p = d / "tiny.toml"
    p.write_text(TINY_SCENE)
    out = d / "r.json"
    rc = cli.main(["refine", str(p), "--factors", "1", "1.25", "-o", str(out), "--quiet"])
    return rc, json.loads(out.read_text())


def test_refine_command_on_the_tiny_scene(tiny_refine):
    """Two levels (h = 0.5, 0.4; path.relax_tol loosened to 1e-3); measured: barriers
    0.4174, 0.4005 against the continuum 0.3733 (+11.8 %, +7.3 %: the tiny scene's
    critical nucleus is barely two spacings across); the extrapolation (order 2
    assumed) 0.3704, -0.8 %."""
    rc, d = tiny_refine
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
