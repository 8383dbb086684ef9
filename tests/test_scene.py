"""Scene files: loading, validation (errors name the key), and the physics each
shipped scene promises (metastable uniform vapor, a droplet of lower free energy)."""

from __future__ import annotations

import glob
import os
import re

import numpy as np
import pytest

from pyworkflow.config import scene as S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = sorted(glob.glob(os.path.join(ROOT, "inputs", "scenes", "*.toml")))

MINIMAL = """
name = "minimal"
dimension = 2
box = [10.0, 10.0]
[fluid]
model = "doublewell"
A = 0.5
rho_v = 1.0
rho_l = 3.0
kappa = 1.0
rho_mean = 1.2
eta = [1.0, 1.0]
kT = 0.0
[particles]
spacing = 0.5
sigma = 0.6
lattice = "square"
[path]
images = 8
"""


def test_minimal_scene_has_defaults():
    s = S.parse(MINIMAL)
    assert s.particles.rc == pytest.approx(1.8)
    assert s.path.method == "string" and s.path.update == "simplified" and s.shear is None
    assert s.source == MINIMAL


def test_the_update_spelled_as_before_0_8_is_read_as_path_update():
    """path.method = "projected" (the string's update, before 0.8) is path.update, and
    the method is the string; "gmam" is the minimum action method."""
    s = S.parse(MINIMAL.replace("images = 8", "images = 8\nmethod = \"projected\""))
    assert s.path.method == "string" and s.path.update == "projected"
    s = S.parse(MINIMAL.replace("images = 8", "images = 8\nmethod = \"gmam\"\nupdate = \"projected\""))
    assert s.path.method == "gmam" and s.path.update == "projected"


@pytest.mark.parametrize(
    "edit,key",
    [
        (("rho_mean = 1.2", "rho_mean = 3.5"), "fluid.rho_mean"),
        (("rho_v = 1.0", "rho_v = 4.0"), "fluid.rho_v"),
        (("A = 0.5", "A = -0.5"), "fluid.A"),
        (("kappa = 1.0", "kappa = 0.0"), "fluid.kappa"),
        (("eta = [1.0, 1.0]", "eta = [1.0]"), "fluid.eta"),
        (("eta = [1.0, 1.0]", "eta = [1.0, -2.0]"), "fluid.eta[1]"),
        (("kT = 0.0", "kT = -1.0"), "fluid.kT"),
        (("spacing = 0.5", "spacing = 0"), "particles.spacing"),
        (("sigma = 0.6", "sigma = 0.6\ncutoff = 0.5"), "particles.cutoff"),
        (("lattice = \"square\"", "lattice = \"bcc\""), "particles.lattice"),
        (("images = 8", "images = 2"), "path.images"),
        (("images = 8", "images = 8\nmethod = \"neb\""), "path.method"),
        (("images = 8", "images = 8\nupdate = \"neb\""), "path.update"),
        (("images = 8", "images = 8\nmethod = \"projected\"\nupdate = \"simplified\""), "path.method"),
        (("images = 8", "images = 8\ndt = -0.1"), "path.dt"),
        (("dimension = 2", "dimension = 4"), "dimension"),
        (("box = [10.0, 10.0]", "box = [10.0, 10.0, 10.0]"), "box"),
        (("box = [10.0, 10.0]", "box = [10.0, 2.0]"), "box[1]"),
        (("images = 8", "images = 8\ncolour = 1"), "path.colour"),
        (("kT = 0.0", "kT = 0.0\nmu = 1"), "fluid.mu"),
        (("model = \"doublewell\"", "model = \"vdw\""), "fluid.model"),
        (("sigma = 0.6", "sigma = \"wide\""), "particles.sigma"),
    ],
)
def test_bad_values_name_the_key(edit, key):
    text = MINIMAL.replace(*edit)
    assert text != MINIMAL
    with pytest.raises(S.SceneError, match=re.escape(f"'{key}'")):
        S.parse(text)


@pytest.mark.parametrize("drop,key", [("rho_mean = 1.2\n", "fluid.rho_mean"), ("images = 8\n", "path.images"),
                                      ("name = \"minimal\"\n", "name")])
def test_missing_keys_are_named(drop, key):
    with pytest.raises(S.SceneError, match=f"missing key '{key}'"):
        S.parse(MINIMAL.replace(drop, ""))


def test_unknown_table_and_shear_validation():
    with pytest.raises(S.SceneError, match="unknown key 'forcing'"):
        S.parse(MINIMAL + "\n[forcing]\nc = 1\n")
    with pytest.raises(S.SceneError, match="'shear.eps2'"):
        S.parse(MINIMAL + "\n[shear]\nc = 1.0\nnx = 2\neps1 = 1.0\neps2 = 0.0\n")
    s = S.parse(MINIMAL + "\n[shear]\nc = 1.0\nnx = 2\neps1 = 1.0\neps2 = 0.5\n")
    assert s.shear.nx == 2


def test_file_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(MINIMAL.replace("A = 0.5", "A = 0"))
    with pytest.raises(S.SceneError, match=r"bad.toml: 'fluid.A' must be > 0"):
        S.load(p)
    with pytest.raises(FileNotFoundError, match="scene file not found"):
        S.load(tmp_path / "nope.toml")


def test_shipped_scenes_load_and_vapor_is_below_spinodal():
    names = set()
    for f in SCENES:
        s = S.load(f)
        names.add(s.name)
        if s.wall is not None and s.wall.pattern is not None:  # Cassie -> Wenzel: a film
            assert s.fluid.rho_v < s.fluid.rho_mean < s.fluid.rho_l, s.name
            continue
        assert s.fluid.rho_v < s.fluid.rho_mean < s.fluid.spinodal[0], s.name
        assert s.fluid.d2f(s.fluid.rho_mean) > 0  # uniform vapor linearly stable
        assert abs(s.fluid.width - 1.0) < 1e-12, s.name  # w = 1 in every scene
    assert {"droplet-2d-small", "droplet-2d", "droplet-2d-ratio10", "droplet-3d-small"} <= names


FAST = {"droplet-2d-small.toml", "droplet-2d-ratio10.toml"}


def _scene_params():
    out = []
    for f in SCENES:
        b = os.path.basename(f)
        marks = [] if b in FAST else [pytest.mark.slow]
        out.append(pytest.param(f, id=b, marks=marks))
    return out


@pytest.mark.parametrize("path", _scene_params())
def test_droplet_has_lower_free_energy_than_uniform_vapor(path):
    """The relaxed droplet (endpoint B: downhill flow from a tanh droplet of the same
    mass, which only lowers H) has a lower F_h than the uniform vapor (endpoint A,
    stationary on the lattice), and it is still a droplet (its densest cell is near
    rho_l).  Large scenes (20k particles, 3D) are marked slow: run them with
    `pytest -m slow tests/test_scene.py` (minutes)."""
    from pyworkflow.path.driver import relax_endpoints, setup

    s = S.load(path)
    s.path.relax_max_iter = min(s.path.relax_max_iter, 1500)
    su = setup(s)
    try:
        e = relax_endpoints(su, quiet=True)
        mA, mB = e["A"]["m"], e["B"]["m"]
        assert abs(mA.sum() - mB.sum()) <= 1e-12 * mA.sum()
        HA, HB = e["A"]["info"]["H"], e["B"]["info"]["H"]
        assert HB < HA, (s.name, HA, HB)
        rho_max = np.max(mB / su.geometry.volume)
        assert rho_max > 0.8 * s.fluid.rho_l, rho_max
        # A is stationary to round-off on the lattice
        assert e["A"]["info"]["abs_residual"] <= 1e-10 * e["B"]["info"]["history"][0]
    finally:
        su.close()
