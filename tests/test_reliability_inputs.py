"""Validate fully before computing: strict types, every key of every table, physical
sanity of the path problem, memory, and the command line itself.  Each refusal is a
SceneError / UserError whose message names the key; on the command line it is exit 1
with one line ``error: ...`` and no traceback.  Physics refusals happen before any
LAMMPS instance exists (checked in a subprocess: the ``lammps`` module is not even
imported).  No tolerances: the assertions are on exit codes and messages.
"""

from __future__ import annotations

import dataclasses
import glob
import os
import re
import subprocess
import sys

import pytest

from pyworkflow import cli
from pyworkflow.config import scene as S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = os.path.join(ROOT, "inputs", "scenes", "droplet-2d-small.toml")
TEXT = open(SMALL).read()


def edit(old, new, text=TEXT):
    assert old in text, old
    return text.replace(old, new, 1)


def refused(text, key, *more):
    with pytest.raises(S.SceneError) as e:
        S.check_path(S.parse(text))
    msg = str(e.value)
    assert f"'{key}'" in msg, msg
    for m in more:
        assert m in msg, msg
    return msg


def main(argv, capsys):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


@pytest.mark.parametrize("old,new,key,write", [
    ("images = 20", "images = 20.0", "path.images", "write 20"),
    ("dimension = 2", "dimension = 2.0", "dimension", "write 2"),
    ('lattice = "square"', 'lattice = "square"\nquadrature = 2.0', "particles.quadrature", "write 2"),
    ("images = 20", "images = 20\nmax_iter = 3000.0", "path.max_iter", "write 3000"),
    ("images = 20", "images = 20\ncheckpoint_every = 1.5", "path.checkpoint_every", "integer"),
    ("images = 20", "images = 20\n[dynamics]\nsteps = 1e3", "dynamics.steps", "write 1000"),
    ("images = 20", "images = 20\n[shear]\nc = 0.05\nnx = 2.0\neps1 = 1.5\neps2 = 1.0", "shear.nx", "write 2"),
])
def test_integer_keys_refuse_floats(old, new, key, write):
    with pytest.raises(S.SceneError, match=re.escape(f"'{key}' must be an integer")) as e:
        S.parse(edit(old, new))
    assert write in str(e.value)


@pytest.mark.parametrize("value", ['"false"', '"true"', "0", "1", '"no"'])
def test_booleans_are_booleans(value):
    """`climb = "false"` was read as true; now anything but a TOML boolean is refused."""
    with pytest.raises(S.SceneError, match=re.escape("'path.climb' must be true or false")):
        S.parse(edit("images = 20", f"images = 20\nclimb = {value}"))
    assert S.parse(edit("images = 20", "images = 20\nclimb = false")).path.climb is False


def _every_key():
    out = [("", "name"), ("", "dimension"), ("", "box")]
    for table, cls in S._TABLES.items():
        out += [(table, f.name) for f in dataclasses.fields(cls)]
    return out


SHEAR = "\n[shear]\nc = 0.05\nnx = 2\neps1 = 1.5\neps2 = 1.0\n"
WALL = "\n[wall]\nnormal = \"y\"\ncontact_angle = 90.0\n"  # (walls refuse [shear])


@pytest.mark.parametrize("table,key", _every_key(), ids=lambda v: v)
def test_every_key_of_every_table_is_type_checked(table, key):
    """A table as the value of any key, and a string for any key but the name, is
    refused with a message naming that key, never passed on to numpy."""
    import copy
    import tomllib

    base = tomllib.loads(TEXT + (WALL if table == "wall" else SHEAR) + "\n[dynamics]\n")
    full = f"{table}.{key}" if table else key
    for bad in ({"a": 1}, "x1"):
        if bad == "x1" and key == "name":
            continue  # a string is a valid name
        if isinstance(bad, dict) and full == "wall.pattern":
            continue  # a table is the pattern's value (its keys: tests/test_wall_pattern.py)
        d = copy.deepcopy(base)
        (d[table] if table else d)[key] = bad
        with pytest.raises(S.SceneError, match=re.escape(f"'{full}") + r"[\['\s]"):
            S.from_dict(d)


def test_physics_of_the_path_is_checked():
    """Spinodal, no stable droplet, a droplet thinner than its interface, an initial
    radius below the critical one, a droplet that does not fit: refused, naming the key."""
    refused(edit("rho_mean = 1.23", "rho_mean = 1.6"), "fluid.rho_mean", "inside the spinodal",
            "no barrier")
    refused(edit("rho_mean = 1.23", "rho_mean = 2.7"), "fluid.rho_mean", "above the spinodal")
    refused(edit("rho_mean = 1.23", "rho_mean = 1.12"), "fluid.rho_mean", "no droplet is stable")
    refused(edit("box = [20.0, 20.0]", "box = [12.0, 12.0]"), "fluid.rho_mean", "interface")
    refused(edit("images = 20", "images = 20\ndroplet_radius = 0.8"), "path.droplet_radius",
            "critical radius")
    refused(edit("images = 20", "images = 20\ndroplet_radius = 9.0"), "path.droplet_radius", "does not fit")


@pytest.mark.parametrize("old,new,key,what", [
    ("sigma = 0.6 ", "sigma = 0.01 ", "particles.sigma", "kernel sum"),  # 0.02 x spacing
    ("sigma = 0.6 ", "sigma = 0.3 ", "particles.sigma", "kernel sum"),  # 0.6 x spacing: 12 %
    ("sigma = 0.6 ", "sigma = 0.6\ncutoff = 1.0 ", "particles.cutoff", "below 2 sigma"),
    ("box = [20.0, 20.0]", "box = [20.3, 20.0]", "box[0]", "not a multiple"),
    ("images = 20", "images = 20\n[dynamics]\nseed = 1099511627776", "dynamics.seed", "<="),
    ("images = 20", "images = 20\ntol = 1.5", "path.tol", "< 1"),
])
def test_discretization_is_checked(old, new, key, what):
    with pytest.raises(S.SceneError, match=re.escape(f"'{key}'")) as e:
        S.parse(edit(old, new))
    assert what in str(e.value)


def test_shipped_scenes_pass_every_check():
    """All scenes of inputs/scenes (the sheared one included) load, pass the path
    checks and fit in memory."""
    from pyworkflow.config import resources

    files = sorted(glob.glob(os.path.join(ROOT, "inputs", "scenes", "*.toml")))
    assert len(files) >= 4
    for f in files:
        s = S.load(f)
        S.check_path(s)
        assert resources.estimate(s).total_bytes < 8e9, f


@pytest.mark.parametrize("old,new,key", [
    ("rho_mean = 1.23", "rho_mean = 1.6", "fluid.rho_mean"),
    ("sigma = 0.6 ", "sigma = 0.01 ", "particles.sigma"),
])
def test_refused_before_any_lammps_call(tmp_path, old, new, key):
    """The spinodal and the tiny-sigma scenes are refused by `path` with exit 1 before
    the lammps module is imported (so before any LAMMPS call) and before any file."""
    sc = tmp_path / "s.toml"
    sc.write_text(edit(old, new))
    out = tmp_path / "o.h5"
    code = ("import sys, os; from pyworkflow.cli import main; "
            f"rc = main(['path', {str(sc)!r}, '-o', {str(out)!r}]); "
            f"print(rc, 'lammps' in sys.modules, os.path.exists({str(out)!r}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.stdout.split() == ["1", "False", "False"], (r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("error:") and f"'{key}'" in r.stderr


@pytest.mark.parametrize("old,new,key", [
    ("images = 20", "images = 100000", "path.images"),
    ("box = [20.0, 20.0]", "box = [2000.0, 2000.0]", "box"),
])
def test_memory_estimate_refuses_before_allocating(tmp_path, capsys, old, new, key):
    """`images = 100000` (61 GB) and a 2000 x 2000 box (16 million particles, ~460 GB)
    are refused from the estimate, by `check` and by `path`, naming the key."""
    sc = tmp_path / "s.toml"
    sc.write_text(edit(old, new))
    for argv in (["check", str(sc)], ["path", str(sc), "-o", str(tmp_path / "o.h5")]):
        rc, out, err = main(argv, capsys)
        assert rc == 1 and err.startswith("error:") and f"'{key}" in err and "memory" in err, err
        assert err.count("\n") == 1
    assert not (tmp_path / "o.h5").exists()


def test_check_prints_the_estimates(capsys):
    rc, out, err = main(["check", SMALL], capsys)
    assert rc == 0
    assert "1600 particles" in out and "critical radius" in out
    assert "memory about" in out and "s per string iteration" in out and "available" in out


@pytest.mark.parametrize("argv,what", [
    (["path", SMALL], "-o/--output"),
    (["path", SMALL, "-o", "x.h5", "--max-iter", "abc"], "--max-iter"),
    (["path", SMALL, "-o", "x.h5", "--max-iter", "0"], "--max-iter"),
    (["dynamics", SMALL, "--steps", "-5"], "--steps"),
    (["frobnicate"], "invalid choice"),
    ([], "required"),
])
def test_command_line_errors_are_one_line_exit_1(capsys, argv, what):
    rc, out, err = main(argv, capsys)
    assert rc == 1 and err.startswith("error:") and what in err and err.count("\n") == 1, err


def test_debug_shows_the_traceback(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text(edit("images = 20", "images = 20.0"))
    rc = cli.main(["--debug", "check", str(sc)])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" in err and "SceneError" in err
