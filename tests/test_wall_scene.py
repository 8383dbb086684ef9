"""Walls in scenes and in the fixed-position path (issue 23; the mirror wall's own
identities are in tests/test_wall_mirror.py).

* the ``[wall]`` table: every bad value is a one-line SceneError naming the key, the
  solid model's keys belong to it;
* ``check`` prints the wall (the mirror images, eps_w of the continuum map, its angle);
* the mirror images sit at their partners' reflections;
* the remap geometry of a wall scene ends at the walls (no cell, no kernel across them);
* the engines with the solid model: forces, mu and F_h of the fluid atoms equal those of
  a plain LAMMPS system of fluid and solid atoms built here by hand (no
  pyworkflow.physics.walls), per-image and multi-image; the results hold the fluid's N
  atoms only;
* the path on the wall-2d scene converges, and its images carry only the fluid's masses;
* ``continuum`` of wall-2d; ``dynamics`` refuses walls, ``continuum`` and ``refine`` the
  solid model.
"""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyworkflow.config import scene as S
from pyworkflow.errors import SceneError

ROOT = Path(__file__).resolve().parents[1]
WALL2D = ROOT / "inputs" / "scenes" / "wall-2d.toml"


def _scene_dict(**wall):
    import tomllib

    d = tomllib.loads(WALL2D.read_text())
    d["wall"].update(wall)
    for k, v in list(d["wall"].items()):
        if v is None:
            del d["wall"][k]
    return d


@pytest.mark.parametrize("key,value,needle", [
    ("normal", "w", "'wall.normal'"),
    ("normal", "z", "'wall.normal'"),  # 2D scene: x or y only
    ("contact_angle", 0.0, "'wall.contact_angle'"),
    ("contact_angle", 180.0, "'wall.contact_angle'"),
    ("contact_angle", "90", "'wall.contact_angle'"),
    ("contact_angle", float("nan"), "'wall.contact_angle'"),
    ("thickness", 1.0, "'wall.thickness'"),      # below the cutoff 1.8
    ("thickness", 2.25, "'wall.thickness'"),     # not a whole number of spacings
    ("thickness", -2.0, "'wall.thickness'"),
    ("solid_density", 0.0, "'wall.solid_density'"),
    ("pattern", "grooves", "'wall.pattern'"),    # unknown key (not yet)
    ("model", "glass", "'wall.model'"),
    ("range", -1.0, "'wall.range'"),
    ("range", "2", "'wall.range'"),
])
def test_bad_wall_values_are_one_line_errors_naming_the_key(key, value, needle):
    with pytest.raises(SceneError) as e:
        S.from_dict(_scene_dict(**{key: value}))
    msg = str(e.value)
    assert needle in msg and "\n" not in msg


def test_wall_table_needs_its_keys_and_refuses_what_is_not_built():
    d = _scene_dict(normal=None)
    with pytest.raises(SceneError, match="missing key 'wall.normal'"):
        S.from_dict(d)
    for table, key, value in (("path", "engine", "array"), ("path", "method", "gmam"),
                              ("particles", "lattice", "hex")):
        d = _scene_dict()
        d[table][key] = value
        with pytest.raises(SceneError, match=f"'{table}.{key}'"):
            S.from_dict(d)


def test_wall_takes_eps_w_or_contact_angle_not_both():
    with pytest.raises(SceneError, match="exactly one"):
        S.from_dict(_scene_dict(eps_w=0.1))
    with pytest.raises(SceneError, match="exactly one"):
        S.from_dict(_scene_dict(contact_angle=None))
    with pytest.raises(SceneError, match="'wall.eps_w'") as e:
        S.from_dict(_scene_dict(contact_angle=None, eps_w="0.1"))
    assert "\n" not in str(e.value)
    from pyworkflow.config.plan import resolve
    from pyworkflow.path.setup import wall_plan

    sc = S.from_dict(_scene_dict(contact_angle=None, eps_w=0.6757, model="solid"))
    plan = wall_plan(resolve(sc), sc)
    assert plan.wall_eps == 0.6757
    # the doc's map (rho_s = 2, pb = 0): eps_w = 0.676 -> 120 degrees
    assert plan.wall_angle == pytest.approx(120.0, abs=0.1)
    # the mirror wall's map (range 2): eps_w = 0.51718 -> 135 degrees (MirrorWall)
    sc = S.from_dict(_scene_dict(contact_angle=None, eps_w=0.51718))
    assert wall_plan(resolve(sc), sc).wall_angle == pytest.approx(135.0, abs=0.01)


def test_solid_model_keys_belong_to_the_solid_model():
    for key, value in (("thickness", 2.0), ("solid_density", 2.2)):
        with pytest.raises(SceneError, match=f"'wall.{key}'.*wall.model") as e:
            S.from_dict(_scene_dict(**{key: value}))
        assert "\n" not in str(e.value)
        S.from_dict(_scene_dict(**{key: value}, model="solid"))  # accepted there
    with pytest.raises(SceneError, match="'wall.range'"):
        S.from_dict(_scene_dict(range=3.0, model="solid"))


def test_wall_scene_loads_with_its_defaults():
    from pyworkflow.physics import walls

    sc = S.load(WALL2D)
    assert sc.wall.normal == "y" and sc.wall.contact_angle == 90.0 and sc.wall.model == "mirror"
    assert walls.rows(sc) == 8  # the images of 2 x ceil(1.8 / 0.5) rows
    assert walls.thickness(sc) == 4.0 and walls.lammps_box(sc) == (20.0, 14.0)
    xs = walls.solid_positions(sc)
    assert xs.shape == (320, 2) and xs[:, 1].min() == pytest.approx(10.25)
    assert xs[:, 1].max() == pytest.approx(13.75)
    # each image is its partner reflected across y = 10 (rows 10.25..11.75) or y = 0
    # (rows 12.25..13.75 = -1.75..-0.25 across the periodic boundary)
    from pyworkflow.physics.lattice import positions

    x = positions(sc.box, 0.5)
    p = walls.mirror_partners(sc)
    img = np.where(xs[:, 1] < 12.0, 20.0 - xs[:, 1], 14.0 - xs[:, 1])
    np.testing.assert_allclose(x[p, 1], img, atol=1e-12)
    np.testing.assert_allclose(x[p, 0], xs[:, 0], atol=1e-12)
    solid = S.from_dict(_scene_dict(model="solid"))
    assert walls.rows(solid) == 4  # ceil(1.8 / 0.5)
    assert walls.thickness(solid) == 2.0 and walls.lammps_box(solid) == (20.0, 12.0)
    assert walls.solid_density(solid) == 2.0  # 2 rho_v
    # scenes without [wall] are unchanged
    assert S.load(ROOT / "inputs" / "scenes" / "droplet-2d-small.toml").wall is None


def test_check_prints_the_wall():
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "check", str(WALL2D)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("wall:")]
    assert len(lines) == 2
    assert "8 rows of mirror images" in lines[0] and "320 atoms of type 2" in lines[0]
    assert "eps_w = " in lines[1] and "90.0000 degrees" in lines[1]
    # eps_w of the neutral wall: 0 (the mirror wall: exactly; README "Walls")
    eps = float(lines[1].split("eps_w = ")[1].split()[0])
    assert abs(eps) < 1e-5


def test_geometry_of_a_wall_scene_ends_at_the_walls():
    """No quadrature point belongs to a cell across a wall and no kernel entry reaches
    across (distance measured without the periodic image on y); columns of B sum to 1."""
    from pyworkflow.fixedpos.remap import Geometry

    sc = S.load(WALL2D)
    g = Geometry.from_scene(sc)
    y_pt = g.points[:, 1]
    y_own = g.positions[g.owner, 1]
    assert np.abs(y_pt - y_own).max() <= 0.25 + 1e-12  # the nearest row, never the far wall
    K = g.K.tocoo()
    dy = np.abs(g.points[K.row, 1] - g.positions[K.col, 1])
    assert dy.max() < sc.particles.rc  # straight distance: nothing across y = 0 / y = 10
    np.testing.assert_allclose(np.asarray(g.B.sum(axis=0)).ravel(), 1.0, atol=1e-12)
    # the periodic geometry of the same box does reach across
    g2 = Geometry(g.positions, sc.box, g.kernel, sc.particles.spacing, sc.particles.quadrature)
    K2 = g2.K.tocoo()
    assert np.abs(g2.points[K2.row, 1] - g2.positions[K2.col, 1]).max() > 5.0


def _reference_system(sc, eps):
    """Fluid and solid atoms of the scene built here from the lattice alone: a square
    lattice of the LAMMPS box 20 x 12, atoms above y = 10 are type 2 (solid)."""
    from pyworkflow.lammps.engine import pair_settings
    from pyworkflow.lammps.session import ParticleSystem

    dx = sc.particles.spacing
    ax = [(np.arange(int(round(L / dx))) + 0.5) * dx for L in (20.0, 12.0)]
    gx, gy = np.meshgrid(*ax, indexing="ij")
    x = np.stack([gx.ravel(), gy.ravel()], axis=1)
    solid = x[:, 1] > 10.0
    order = np.r_[np.where(~solid)[0], np.where(solid)[0]]
    x, solid = x[order], solid[order]
    m = np.where(solid, 2.0 * dx * dx, 1.23 * dx * dx)
    coeffs = ("pair_coeff 2 2 solid", f"pair_coeff 1 2 wall {eps!r}")
    return ParticleSystem((20.0, 12.0), x, m, pair_settings(sc), types=np.where(solid, 2, 1),
                          coeffs=coeffs, sort=False), x, solid


@pytest.mark.parametrize("engine", ["per-image", "multi-image"])
def test_wall_engine_gives_the_fluid_forces_of_fluid_and_solid(engine):
    from pyworkflow.config.plan import resolve
    from pyworkflow.lammps.engine import Solid
    from pyworkflow.fixedpos.remap import Geometry

    eps = -0.3  # a wetting wall, so the wall term is tested (not the scene's eps_w ~ 0)
    sc0 = S.from_dict(_scene_dict(model="solid"))
    sc0.path.engine = engine
    sc = resolve(sc0).apply(sc0)
    g = Geometry.from_scene(sc)
    n = g.n
    rng = np.random.default_rng(3)
    K = 3
    M = 1.23 * 0.25 * rng.uniform(0.7, 1.4, (K, n))
    P = rng.normal(0.0, 0.05, (K, n, 2)) * M[:, :, None]
    from pyworkflow.lammps.engine import _fixed_engine, pair_settings

    eng = _fixed_engine(sc.box, g.positions, pair_settings(sc), images=K if engine == "multi-image" else 1,
                        masses=np.full(n, 1.23 * 0.25), solid=Solid.of_scene(sc, eps_w=eps))
    try:
        fr = eng.evaluate_images(M, P, want_mu=True)
    finally:
        eng.close()
    assert fr.fc.shape == (K, n, 2) and fr.mu.shape == (K, n)
    ref, x, solid = _reference_system(sc, eps)
    try:
        np.testing.assert_allclose(x[~solid], g.positions, atol=1e-12)
        for k in range(K):
            mm = np.where(solid, 2.0 * 0.25, 0.0)
            mm[:n] = M[k]
            v = np.zeros((len(x), 2))
            v[:n] = P[k] / M[k][:, None]
            ref.set_masses(mm)
            ref.set_velocities(v)
            ref.evaluate()
            fc, ff, mu = ref.split_forces()
            e = ref.energy()
            assert fr.free_energy[k] == pytest.approx(e, rel=1e-12)
            for a, b in ((fr.fc[k], fc[:n]), (fr.ff[k], ff[:n]), (fr.mu[k], mu[:n])):
                assert np.abs(a - b).max() <= 1e-11 * np.abs(b).max()
            assert np.abs(ff[:n]).max() > 0 and np.abs(fc[n:]).max() > 0  # the wall is felt
    finally:
        ref.close()


@pytest.fixture(scope="module")
def wall_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("wall") / "w.h5"
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "path", str(WALL2D), "-o", str(out),
                        "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    return r, out


def test_wall_path_converges_with_fluid_only_state(wall_path):
    """wall-2d (20 x 10 between walls, 800 fluid atoms): converged; the images hold the
    800 fluid masses and momenta only, each image's mass is rho_mean x the fluid's area;
    A is at rest and uniform away from the walls, B is a cap on the lower wall (its
    liquid below y = 6, the upper half of the box vapor)."""
    import h5py

    r, out = wall_path
    assert r.returncode == 0, r.stdout + r.stderr
    with h5py.File(out) as h:
        assert bool(h.attrs["converged"])
        m = h["images/mass"][:]
        P = h["images/momentum"][:]
        x = h["particles/positions"][:]
        barrier = float(h.attrs["barrier"])
    assert m.shape == (20, 800) and P.shape == (20, 800, 2) and x.shape == (800, 2)
    assert x[:, 1].min() > 0 and x[:, 1].max() < 10
    np.testing.assert_allclose(m.sum(axis=1), 1.23 * 200.0, rtol=1e-10)
    assert np.abs(P[0]).max() == 0 and np.abs(P[-1]).max() == 0
    rho_B = m[-1] / 0.25
    mid = np.abs(x[:, 0] - 10.0) < 1.0
    # liquid at the wall under the cap (the mirror wall: no layering, measured 3.035,
    # 3.029, 2.998 for y = 0.25, 0.75, 1.25; the solid model layers them: 3.95, 2.26, 3.46)
    assert np.abs(rho_B[mid & (x[:, 1] < 1.5)] - 3.0).max() < 0.1
    band = (x[:, 1] > 6.0) & (x[:, 1] < 8.0)
    assert rho_B[band].max() < 1.1  # vapor above (measured 1.060)
    for y0 in np.unique(x[:, 1]):  # every row of A is uniform along x (the walls are flat)
        row = m[0][x[:, 1] == y0]
        assert np.ptp(row) < 1e-9 * row.mean()
    assert np.ptp(m[0]) < 1e-12 * m[0].mean()  # A uniform up to the walls: a mirror
    assert 0.0 < barrier < 2.0202  # below the homogeneous barrier of the mirrored box


def test_report_draws_the_wall_path(wall_path, tmp_path):
    """``report`` of the wall path writes its three figures (walls drawn on the panels)."""
    from pyworkflow.report.figures import report

    r, out = wall_path
    assert r.returncode == 0
    files = report(out, tmp_path)
    assert len(files) == 3 and all(Path(f).stat().st_size > 10_000 for f in files)


@pytest.mark.parametrize("argv,needle", [
    (["dynamics", str(WALL2D), "-o", "DIR"], "error: 'wall'"),
    (["continuum", "SOLID"], "error: 'wall.model'"),   # the mirror wall only
    (["refine", "SOLID"], "error: 'wall.model'"),
])
def test_commands_without_walls_refuse_a_wall_scene(argv, needle, tmp_path):
    """Commands that would ignore the wall (or its model) say so in one line, exit 1, and
    make nothing."""
    work = tmp_path / "work"
    work.mkdir()
    solid = tmp_path / "solid.toml"
    solid.write_text(WALL2D.read_text().replace("[wall]\n", "[wall]\nmodel = \"solid\"\n"))
    argv = [str(work / "d") if a == "DIR" else str(solid) if a == "SOLID" else a for a in argv]
    r = subprocess.run([sys.executable, "-m", "pyworkflow", *argv], capture_output=True, text=True,
                       cwd=work, timeout=120, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 1, r.stderr
    assert r.stderr.startswith(needle) and r.stderr.count("\n") == 1
    assert list(work.iterdir()) == []


def test_continuum_of_a_neutral_mirror_wall_is_half_the_doubled_box(tmp_path):
    """``continuum`` on wall-2d: the even fields of the doubled box with its two mirror
    planes; at 90 degrees (eps_w = 0) the wall barrier is exactly half the homogeneous
    barrier of the doubled periodic box (1e-10: Newton's tolerance), the saddle has index
    1 in the even subspace and the droplet is a minimum there."""
    import json

    out = tmp_path / "c.json"
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "continuum", str(WALL2D), "-o", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert d["ratio"] == pytest.approx(0.5, abs=1e-10) and d["cnt_factor"] == pytest.approx(0.5)
    assert d["saddle_index"] == 1 and d["droplet_index"] == 0
    assert d["barrier"] == pytest.approx(0.5 * d["homogeneous_barrier"], rel=1e-10)
    assert "ratio 0.5" in r.stdout and d["wall"]["model"] == "mirror"
