"""Provenance in every output file, and logs fit for batch jobs.

Provenance: the path file (checkpoints included) and summary.h5 carry the package
version from its metadata, the git revision of the checkout, the LAMMPS, numpy,
scipy and h5py versions, the scene text and its SHA-256, the seeds and the command
line.  Logs: with stderr not a terminal (a batch log) a path run writes a few status
lines, not one per iteration; ``--quiet`` hides progress but never warnings.
The runs are real (LAMMPS, subprocess CLI) on a tiny scene; assertions are exact.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from importlib import metadata

import h5py
import numpy as np
import pytest
import scipy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCENE = """
name = "reliability-provenance"
dimension = 2
box = [12.0, 12.0]
[fluid]
A = 0.5
rho_v = 1.0
rho_l = 3.0
kappa = 1.0
rho_mean = 1.3
eta = [3.0, 3.0]
[particles]
spacing = 0.5
sigma = 0.6
[path]
images = 8
dt = 0.1
relax_max_iter = 2000
relax_patience = 100
max_iter = 300
[dynamics]
steps = 20
thermo_every = 10
seed = 4321
"""


def cli(*args, env=None):
    e = dict(os.environ, PYTHONPATH=ROOT)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "pyworkflow", *map(str, args)], capture_output=True,
                          text=True, env=e, timeout=120)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    f = tmp_path_factory.mktemp("prov") / "scene.toml"
    f.write_text(SCENE)
    return f


def check_provenance(attrs, scene_text, argv_part):
    import lammps

    assert attrs["pyworkflow_version"] == metadata.version("pyworkflow")
    assert str(lammps.__version__) in attrs["lammps_version"]
    assert attrs["numpy_version"] == np.__version__
    assert attrs["scipy_version"] == scipy.__version__
    assert attrs["h5py_version"] == h5py.__version__
    assert attrs["scene"] == scene_text
    assert attrs["scene_sha256"] == hashlib.sha256(scene_text.encode()).hexdigest()
    assert json.loads(attrs["seeds"]) == {"dynamics.seed": 4321}
    assert attrs["command_line"].startswith("python -m pyworkflow ") and argv_part in attrs["command_line"]
    assert attrs["created"]
    if os.path.isdir(os.path.join(ROOT, ".git")):
        head = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        assert attrs["git_revision"] == head


def test_path_file_and_summary_carry_provenance(scene_file, tmp_path):
    out = tmp_path / "p.h5"
    r = cli("path", scene_file, "-o", out, "--max-iter", "5", "--quiet")
    assert r.returncode == 2, r.stderr
    with h5py.File(out, "r") as f:
        check_provenance(dict(f.attrs), SCENE, f"path {scene_file} -o {out}")
        assert f.attrs["phase"] == "final"
    d = tmp_path / "dyn"
    r = cli("dynamics", scene_file, "-o", d, "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(d / "summary.h5", "r") as f:
        check_provenance(dict(f.attrs), SCENE, f"dynamics {scene_file}")
        assert f.attrs["status"] == "finished"


def test_batch_log_has_status_lines_not_one_per_iteration(scene_file, tmp_path):
    """About 700 iterations (relaxations and string) in a non-terminal: each progress
    display writes its closing line only (status every 60 s by default), so stderr has
    a handful of lines; the warnings are there."""
    out = tmp_path / "p.h5"
    r = cli("path", scene_file, "-o", out)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) <= 6, lines
    assert any(x.startswith("relax B") for x in lines) and any(x.startswith("path reliability") for x in lines)
    assert "\r" not in r.stderr  # no carriage-return bar redraws


def test_quiet_hides_progress_not_warnings(scene_file, tmp_path):
    out = tmp_path / "p.h5"
    r = cli("path", scene_file, "-o", out, "--max-iter", "3", "--quiet")
    assert r.returncode == 2
    assert "warning: not converged after 3 iterations" in r.stderr
    assert not any(x.startswith(("relax ", "path ")) for x in r.stderr.splitlines())


def test_status_line_period():
    """StatusLine writes at most one line per period, and one when it closes."""
    import io

    from pyworkflow.runtime.progress import StatusLine

    buf = io.StringIO()
    s = StatusLine(100, "job", file=buf, every=3600)
    for _ in range(100):
        s.update(1)
    s.set_postfix_str("res 1e-3")
    s.close()
    s.close()
    assert buf.getvalue().splitlines() == [buf.getvalue().splitlines()[0]]
    assert buf.getvalue().startswith("job: 100/100 it,") and "res 1e-3" in buf.getvalue()
    buf = io.StringIO()
    s = StatusLine(5, "job", file=buf, every=0)
    for _ in range(5):
        s.update(1)
    assert len(buf.getvalue().splitlines()) == 5
