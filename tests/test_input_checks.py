"""The CHECK lines of the LAMMPS input scripts (inputs/in.*) by value, on short runs
(the scripts' variables overridden on the command line, as in test_dynamics.py, which
checks the commands issued and the trajectories).  Each script states what its CHECK
lines must show; here the claims that hold for any run length are asserted: total
momentum at round-off where every force is pairwise, H not increasing without noise,
the kinetic temperature near kT with noise, the densities in their phase, the symmetry
of the sheared vapor and the positive power of the forcing.  Real LAMMPS (the wheel's
lmp with the plugin).
"""

from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LMP = ROOT / ".venv" / "bin" / "lmp"
NUM = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")

SHORT = {
    "in.vapor2d": dict(steps=60, every=20),
    "in.droplet2d": dict(steps=60, every=20),
    "in.droplet2d-noise": dict(steps=60, every=20),
    "in.shear-vapor2d": dict(spin=40, avg=20, every=20),
    "in.shear-droplet2d": dict(steps=200, every=100),
    "in.droplet-on-wall2d": dict(steps=300, every=100),
    "in.droplet-on-wall2d-noise": dict(steps=300, every=100, kT=0.005),
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """run(name) -> {label: [numbers]} of the CHECK lines of a short run of ``name``
    (each script runs once per module)."""
    done = {}

    def get(name):
        if name not in done:
            done[name] = checks(name, tmp_path_factory.mktemp(name.replace(".", "_")))
        return done[name]

    return get


def checks(name, tmp_path):
    """{label: [numbers]} of the CHECK lines of a short run of ``name``; the label is the
    text before the first number (numbers inside a trailing parenthesis are dropped)."""
    script = name.replace("-noise", "") if name == "in.droplet-on-wall2d-noise" else name
    args = [str(LMP), "-in", str(ROOT / "inputs" / script), "-log", "log.lammps", "-screen", "none", "-nocite"]
    for k, v in SHORT[name].items():
        args += ["-var", k, str(v)]
    p = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    text = (tmp_path / "log.lammps").read_text()
    assert p.returncode == 0, text[-2000:] + p.stderr
    out = {}
    for line in text.splitlines():
        if not line.startswith("CHECK "):
            continue
        body = re.sub(r"\([^)]*\)\s*$", "", line[6:]).strip()
        m = re.search(r"\s{2,}", body)
        label, values = (body[: m.start()], body[m.end():]) if m else (body, "")
        out[label.strip()] = [float(v) for v in NUM.findall(values)]
    return out


def test_vapor_with_noise(run):
    """in.vapor2d (kT = 0.002, 1,600 particles): total momentum below 1e-12 (pairwise
    friction and noise; printed 4e-16); <T> of the second half within 20 % of kT (30
    steps of 1,600 particles: instantaneous fluctuation ~2.5 %, plus the approach to
    equilibrium in so short a run; measured -6.6 %); the density stays a vapor, above
    0.9 and below the spinodal 1.4226 (measured 1.197 .. 1.270)."""
    c = run("in.vapor2d")
    assert max(map(abs, c["momentum (x, y)"])) < 1e-12
    assert abs(c["<T> 2nd half"][0] / 0.002 - 1) < 0.2
    lo, hi = c["density range"]
    assert 0.9 < lo < hi < 1.4226


def test_droplet_without_noise(run):
    """in.droplet2d (friction, no noise): H = F_h + kinetic does not increase (printed
    33.585 -> 33.525) and the total momentum is below 1e-12."""
    c = run("in.droplet2d")
    H0, H1 = c["H(start) -> H(end)"]
    assert H1 <= H0
    assert max(map(abs, c["momentum (x, y)"])) < 1e-12


def test_droplet_with_noise(run):
    """in.droplet2d-noise: total momentum below 1e-12; <T> within 20 % of kT (measured
    -3.8 %); the densities span the two phases: the largest within 5 % of rho_l = 3,
    the smallest within 10 % of rho_v = 1 (measured 3.023 and 0.971)."""
    c = run("in.droplet2d-noise")
    assert max(map(abs, c["momentum (x, y)"])) < 1e-12
    assert abs(c["<T> 2nd half"][0] / 0.002 - 1) < 0.2
    lo, hi = c["density range"]
    assert abs(hi / 3.0 - 1) < 0.05 and abs(lo - 1.0) < 0.1


def test_sheared_vapor(run):
    """in.shear-vapor2d: the forcing pushes +x near y = Y and -x near y = 0 with the
    same profile on a uniform vapor, so u(Y) = -u(0) (1e-3 relative; printed equal) and
    the total momentum stays below 1e-12; the fix injects energy (power > 0); the
    density stays within 1 % of rho = 1.35 (measured 1.3416 .. 1.3516)."""
    c = run("in.shear-vapor2d")
    uY, mu0 = c["u(Y), -u(0)"][:2]
    assert uY > 0 and abs(uY - mu0) < 1e-3 * uY
    assert max(map(abs, c["momentum (x, y)"])) < 1e-12
    assert c["power of the fix"][0] > 0
    lo, hi = c["density range"]
    assert 0.99 * 1.35 < lo < hi < 1.01 * 1.35


def test_sheared_droplet(run):
    """in.shear-droplet2d: the droplet stays where it started, between the layers
    (liquid centre within 0.1 of (X/2, Y/2) = (5, 5) after 200 steps), with a
    liquid core (largest density within 5 % of rho_l = 3, measured 3.025) in its vapor
    (smallest within 5 % of rho_v = 1, measured 1.040), and the fix's power over the
    second half is positive (measured 1.2e-3; after only 60 steps the start-up
    transient of the droplet's own relaxation can still give -3e-4)."""
    c = run("in.shear-droplet2d")
    xl, yl = c["liquid centre"][:2]
    assert abs(xl - 5.0) < 0.1 and abs(yl - 5.0) < 0.1
    rmax, rmin = c["droplet: rho max"][0], c["droplet: rho max"][-1]
    assert abs(rmax / 3.0 - 1) < 0.05 and abs(rmin - 1.0) < 0.05
    assert c["power of the fix"][0] > 0


@pytest.mark.parametrize("name", list(SHORT))
def test_every_check_line_has_numbers(name, run):
    """Every CHECK line of every script carries at least one finite number (no 'nan',
    no empty value)."""
    c = run(name)
    assert len(c) >= 3
    for label, vals in c.items():
        assert vals and all(v == v and abs(v) < 1e300 for v in vals), (label, vals)


@pytest.mark.parametrize("name", ["in.droplet-on-wall2d", "in.droplet-on-wall2d-noise"])
def test_droplet_on_wall(run, name):
    """in.droplet-on-wall2d (the pair style's wall model: pair_coeff 2 2 solid, 1 2 wall
    eps_w), 300 steps, without and with noise: every CHECK value finite (no NaN), the
    frozen wall atoms did not move (displacement exactly 0), the droplet stays liquid (densest fluid > 2.7; measured 2.99 at step 300),
    the fluid stays out of the wall rows (y >= 2) but for a fraction of the spacing
    (lowest fluid y > 1.85: measured 2.009 without noise), and without noise H does not
    increase."""
    c = run(name)
    for label, values in c.items():
        assert values and all(math.isfinite(v) for v in values), (label, values)
    assert c["wall displacement"] == [0.0]
    assert c["densest fluid"][0] > 2.7
    assert c["lowest fluid y"][0] > 1.85
    if "noise" not in name:
        h0, h1 = c["H(start) -> H(end)"][:2]
        assert h1 <= h0


def test_droplet_on_wall_omp_follows_serial(run, tmp_path):
    """in.droplet-on-wall2d under -sf omp -pk omp 2 (the wall terms in the shared range
    kernels, the wall energy summed per thread): the CHECK values of the serial run to
    1e-9 relative after 300 steps (the trajectories agree to round-off)."""
    serial = run("in.droplet-on-wall2d")
    args = [str(LMP), "-in", str(ROOT / "inputs" / "in.droplet-on-wall2d"), "-log", "log.lammps",
            "-screen", "none", "-nocite", "-sf", "omp", "-pk", "omp", "2"]
    for k, v in SHORT["in.droplet-on-wall2d"].items():
        args += ["-var", k, str(v)]
    p = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    text = (tmp_path / "log.lammps").read_text()
    assert p.returncode == 0, text[-2000:] + p.stderr
    assert "sph/korteweg/omp" in text
    line = re.search(r"^CHECK H\(start\) -> H\(end\)\s+(.+)$", text, re.M).group(1)
    h = [float(v) for v in NUM.findall(line)[:2]]
    assert h == pytest.approx(serial["H(start) -> H(end)"][:2], rel=1e-9)
