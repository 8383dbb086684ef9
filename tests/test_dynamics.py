"""Dynamics: the LAMMPS input scripts of inputs/, pyworkflow.dynamics.run (the library-
interface runs of a scene and their output), determinism, and pyworkflow.dynamics.fields (the
averaged SPH fields of a trajectory and their remap to the lattice of a scene).

Real LAMMPS, no mocks; small systems and short runs (the scripts with their variables
overridden on the command line).  Units: LAMMPS lj.
"""

from __future__ import annotations

import subprocess
import warnings
from pathlib import Path

import MDAnalysis as mda
import numpy as np
import pytest

from pyworkflow import cli
from pyworkflow.config import scene as S
from pyworkflow.dynamics.run import DynamicsRun, geometry, initial_masses, read_summary
from pyworkflow.dynamics.fields import average_fields, endpoint_state, load_run

ROOT = Path(__file__).resolve().parents[1]
LMP = ROOT / ".venv" / "bin" / "lmp"


def universe(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no dt information"
        return mda.Universe(str(path), format="LAMMPSDUMP", **kw)


def frames(u):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [(int(ts.data["step"]), ts.positions.copy(), ts.velocities.copy())
                for ts in u.trajectory]


# --------------------------------------------------------------------------------------
# 1. the input scripts
# --------------------------------------------------------------------------------------

# script: (command-line variables of a short run, atoms, frames, trajectory, noise, shear)
SCRIPTS = {
    "in.vapor2d": (dict(steps=60, every=20), 1600, 4, "vapor2d.lammpstrj", True, False),
    "in.droplet2d": (dict(steps=60, every=20), 1600, 4, "droplet2d.lammpstrj", False, False),
    "in.droplet2d-noise": (dict(steps=60, every=20), 1600, 4, "droplet2d-noise.lammpstrj",
                           True, False),
    "in.shear-vapor2d": (dict(spin=40, avg=20, every=20), 800, 4, "shear-vapor2d.lammpstrj",
                         False, True),
    "in.shear-droplet2d": (dict(steps=60, every=20), 800, 4, "shear-droplet2d.lammpstrj",
                           False, True),
}


def issued(log):
    """Commands of a LAMMPS log after variable substitution (the echo of the last
    substitution of each line, i.e. the lines with no '$' left)."""
    return [ln.strip() for ln in log.read_text().splitlines()
            if ln.split()[:1] and ln.split()[0] in ("pair_style", "fix", "dump", "run")
            and "$" not in ln]


@pytest.mark.parametrize("name", list(SCRIPTS))
def test_input_script_runs_and_trajectory_reads(name, tmp_path):
    """Each script runs (shortened by -var), prints its CHECK lines, issues only the
    commands its scene needs (a shear/forcing fix only in the shear scripts, the
    pair style's temp keyword only with noise), and writes a trajectory that
    MDAnalysis reads with the right atoms, frames, masses and velocities."""
    var, natoms, nframes, traj, noise, shear = SCRIPTS[name]
    args = [str(LMP), "-in", str(ROOT / "inputs" / name), "-log", "log.lammps",
            "-screen", "none", "-nocite"]
    for k, v in var.items():
        args += ["-var", k, str(v)]
    p = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    log = tmp_path / "log.lammps"
    text = log.read_text()
    assert p.returncode == 0, text[-3000:] + p.stderr
    assert "ERROR" not in text
    checks = [ln for ln in text.splitlines() if ln.startswith("CHECK")]
    assert len(checks) >= 3, checks
    assert not any("nan" in c.lower() for c in checks), checks
    cmds = issued(log)
    pair = [c for c in cmds if c.startswith("pair_style")]
    assert len(pair) == 1 and pair[0].split()[1] == "sph/korteweg"
    assert ("temp" in pair[0].split()) == noise, pair
    assert "eta" in pair[0].split()
    fixes = [c.split() for c in cmds if c.startswith("fix")]
    assert any(f[3] == "shear/forcing" for f in fixes) == shear, fixes
    assert any(f[3] == "nve" for f in fixes) and any(f[3] == "enforce2d" for f in fixes)
    u = universe(tmp_path / traj)
    assert len(u.atoms) == natoms
    assert len(u.trajectory) == nframes
    assert np.array_equal(u.atoms.ids, np.arange(1, natoms + 1))
    m = u.atoms.masses
    assert np.all(m > 0)
    fr = frames(u)
    assert [f[0] for f in fr] == [var["every"] * i for i in range(nframes)]
    assert fr[-1][2] is not None and np.any(fr[-1][2] != 0)  # velocities, in motion
    assert np.all(fr[-1][1][:, 2] == 0.5)  # 2D: z = 0, box -0.5..0.5; MDAnalysis shifts
    #                                        coordinates to the box origin (x, y start at 0)
    rho_mean = {800: 1.35}.get(natoms, None)
    if rho_mean is not None:  # shear scripts: total mass rho X 2Y
        assert abs(m.sum() - rho_mean * 200.0) < 1e-6 * m.sum()


# --------------------------------------------------------------------------------------
# 2. pyworkflow.dynamics.run
# --------------------------------------------------------------------------------------

BASE = """
name = "{name}"
dimension = 2
box = [{X}, {Y}]

[fluid]
A = 0.5
rho_v = 1.0
rho_l = 3.0
kappa = 1.0
rho_mean = {rho}
eta = [1.0, 1.0]
kT = {kT}

[particles]
spacing = 0.5
sigma = 0.6

[path]
images = 5

[dynamics]
steps = {steps}
dt = {dt}
seed = {seed}
thermo_every = 10
dump_every = {dump}
initial = "{initial}"
"""

SHEAR = """
[shear]
c = 0.05
nx = 2
eps1 = 1.5
eps2 = 1.0
"""


def make_scene(name="t", X=10.0, Y=10.0, rho=1.3, kT=0.0, steps=40, dt=0.005, seed=12345,
               dump=20, initial="droplet", shear=False):
    text = BASE.format(name=name, X=X, Y=Y, rho=rho, kT=kT, steps=steps, dt=dt, seed=seed,
                       dump=dump, initial=initial)
    return S.parse(text + (SHEAR if shear else ""))


def run_once(sc, steps=None):
    """Thermo rows and final state of a run of ``sc`` (no trajectory)."""
    with DynamicsRun(sc) as r:
        r.run(steps or sc.dynamics.steps)
        m, x, v = r.state()
        return dict(thermo=r.thermo(), x=x, v=v, m=m, commands=list(r.commands),
                    fixes=list(r.system.lmp.available_ids("fix")))


def test_deterministic_run_has_no_noise_no_shear_and_reproduces_bitwise():
    """kT = 0, no [shear]: the pair style has no temp keyword (so it draws no random
    numbers), no shear/forcing fix exists, and two runs give the same numbers bit for
    bit; mass is conserved exactly and momentum to round-off."""
    sc = make_scene(kT=0.0)
    a, b = run_once(sc), run_once(sc)
    pair = [c for c in a["commands"] if c.startswith("pair_style")]
    assert len(pair) == 1 and "temp" not in pair[0].split() and "eta" in pair[0].split()
    assert not any("shear/forcing" in c for c in a["commands"])
    assert "shear" not in a["fixes"] and {"nve", "e2d"} <= set(a["fixes"])
    for k in ("pe", "ke", "etotal", "momentum"):
        assert np.array_equal(a["thermo"][k], b["thermo"][k]), k
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["v"], b["v"])
    assert np.any(a["v"] != 0)  # the droplet relaxes: something moved
    th = a["thermo"]
    assert list(th["step"]) == list(range(0, 41, 10))
    assert np.all(np.diff(th["etotal"]) <= 1e-12 * abs(th["etotal"][0]))  # friction only
    assert np.abs(th["momentum"]).max() < 1e-12 * (a["m"] @ np.abs(a["v"]).sum(1))
    assert a["m"].sum() == pytest.approx(1.3 * 100.0, rel=1e-12)


def test_noise_run_reproduces_with_its_seed_and_differs_with_another():
    """kT > 0: the pair style has 'temp kT seed N'; the same seed reproduces the run
    bit for bit, another seed gives different numbers; momentum stays at round-off."""
    sc = make_scene(kT=0.002, seed=777, initial="uniform", steps=30)
    a, b = run_once(sc), run_once(sc)
    pair = [c for c in a["commands"] if c.startswith("pair_style")][0].split()
    i = pair.index("temp")
    assert pair[i + 1:i + 4] == ["0.002", "seed", "777"]
    for k in ("pe", "ke", "momentum"):
        assert np.array_equal(a["thermo"][k], b["thermo"][k]), k
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["v"], b["v"])
    c = run_once(make_scene(kT=0.002, seed=778, initial="uniform", steps=30))
    assert not np.array_equal(a["v"], c["v"])
    assert np.abs(a["v"] - c["v"]).max() > 1e-3 * np.abs(a["v"]).max()
    assert a["thermo"]["ke"][-1] != c["thermo"]["ke"][-1]
    assert np.abs(a["thermo"]["momentum"]).max() < 1e-12 * (a["m"] @ np.abs(a["v"]).sum(1))


def test_shear_scene_adds_the_fix_and_stays_deterministic():
    """[shear] adds exactly one fix shear/forcing with the scene's parameters; without
    noise two runs agree bitwise; the fix does positive work on the flow it drives."""
    sc = make_scene(X=10.0, Y=20.0, rho=1.35, kT=0.0, dt=0.02, steps=40, shear=True,
                    initial="uniform")
    a, b = run_once(sc), run_once(sc)
    sf = [c for c in a["commands"] if "shear/forcing" in c]
    assert sf == ["fix shear all shear/forcing c 0.05 nx 2 eps1 1.5 eps2 1.0"]
    assert "shear" in a["fixes"]
    assert "temp" not in [c for c in a["commands"] if c.startswith("pair_style")][0].split()
    for k in ("pe", "ke", "shear_power", "shear_energy"):
        assert np.array_equal(a["thermo"][k], b["thermo"][k]), k
    assert np.array_equal(a["v"], b["v"])
    assert a["thermo"]["shear_power"][-1] > 0 and a["thermo"]["ke"][-1] > 0


def test_shear_droplet_sits_between_the_layers():
    """With [shear] the initial droplet is centred at (X/2, Y/2) (2Y = box y length);
    masses total rho_mean * V exactly."""
    sc = make_scene(X=10.0, Y=20.0, rho=1.35, shear=True)
    g = geometry(sc)
    m = initial_masses(sc, g)
    assert m.sum() == pytest.approx(1.35 * 200.0, rel=1e-13)
    heavy = g.positions[m > 0.6 * m.max()]
    assert np.allclose(heavy.mean(0), [5.0, 5.0], atol=0.05)


def test_cli_writes_trajectory_and_summary(tmp_path):
    """``python -m pyworkflow dynamics SCENE -o DIR --steps N --quiet``: MDAnalysis reads
    the trajectory (N/dump_every + 1 frames, masses of the summary to 9 digits) and the
    summary has the thermo rows, the scene text, the seed and the final state."""
    sc_text = BASE.format(name="cli", X=10.0, Y=10.0, rho=1.3, kT=0.002, steps=1000,
                          dt=0.005, seed=99, dump=10, initial="droplet")
    f = tmp_path / "s.toml"
    f.write_text(sc_text)
    out = tmp_path / "out"
    assert cli.main(["dynamics", str(f), "-o", str(out), "--steps", "30", "--quiet"]) == 0
    d = read_summary(out / "summary.h5")
    assert d["attrs"]["scene"] == sc_text and d["attrs"]["seed"] == 99
    assert d["attrs"]["noise"] and d["attrs"]["steps"] == 30
    assert any("temp 0.002 seed 99" in c for c in d["attrs"]["commands"])
    th = d["thermo"]
    assert list(th["step"]) == [0, 10, 20, 30]
    assert np.allclose(th["time"], 0.005 * th["step"], rtol=0, atol=1e-12)
    assert np.allclose(th["etotal"], th["pe"] + th["ke"], rtol=1e-12)
    assert th["momentum"].shape == (4, 2)
    assert d["final"]["positions"].shape == (400, 2) and d["final"]["velocities"].shape == (400, 2)
    assert np.array_equal(d["final"]["masses"], d["initial"]["masses"])
    u, m, sc = load_run(out)
    assert sc.name == "cli" and len(u.atoms) == 400 and len(u.trajectory) == 4
    assert np.allclose(u.atoms.masses, m, rtol=1e-8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ts = u.trajectory[-1]
        assert ts.time == pytest.approx(30 * 0.005)
        assert np.allclose(ts.velocities[:, :2], d["final"]["velocities"], rtol=1e-6, atol=1e-8)


# --------------------------------------------------------------------------------------
# 3. pyworkflow.dynamics.fields
# --------------------------------------------------------------------------------------


def _run_to(tmp_path, sc, steps):
    from pyworkflow.dynamics.run import run_dynamics

    run_dynamics(sc, tmp_path, steps=steps, quiet=True)
    return load_run(tmp_path)


def test_uniform_vapor_fields_equal_rho_mean_and_remap_conserves_mass(tmp_path):
    """Deterministic uniform vapor: the particles stay on the lattice (all forces
    vanish by symmetry), so the averaged field is rho_mean up to the lattice-sum
    error of the truncated Gaussian, 1.53e-5 relative for spacing 0.5, sigma 0.6,
    cutoff 3 sigma (we allow 2e-5), and the velocity field vanishes.  The endpoint
    masses are rho_mean |V_j| to the same accuracy and their total is the particles'
    total mass to 1e-12 relative (per-particle kernel normalization)."""
    sc = make_scene(rho=1.23, kT=0.0, initial="uniform", dump=10)
    u, m, sc = _run_to(tmp_path, sc, 30)
    f = average_fields(u, m, scene=sc)
    assert len(f.frames) == 4
    assert np.abs(f.rho / 1.23 - 1).max() < 2e-5
    assert np.abs(f.momentum).max() < 1e-10
    mj, Pj, fe = endpoint_state(u, m, sc)
    g = geometry(sc)
    assert abs(mj.sum() / m.sum() - 1) < 1e-12
    assert np.abs(mj / (1.23 * g.volume) - 1).max() < 2e-5
    assert np.abs(Pj).max() < 1e-10


def test_noisy_vapor_endpoint_conserves_mass_and_momentum(tmp_path):
    """Vapor with noise: the particles leave the lattice.  The cell integrals of the
    window-averaged fields still hold the particles' total mass to 1e-12 relative and
    their window-averaged total momentum to round-off; the averaged density stays near
    rho_mean (thermal and interpolation fluctuations: measured max deviation 1.4 % for
    this 4-frame window, 2.5 % in a single frame; we allow 5 %)."""
    sc = make_scene(rho=1.23, kT=0.002, initial="uniform", dump=10, seed=5)
    u, m, sc = _run_to(tmp_path, sc, 40)
    mj, Pj, f = endpoint_state(u, m, sc, start=1)
    assert list(f.frames) == [1, 2, 3, 4]
    assert abs(mj.sum() / m.sum() - 1) < 1e-12
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = np.mean([(m[:, None] * ts.velocities[:, :2].astype(float)).sum(0)
                     for ts in u.trajectory[1:]], axis=0)
        scale = np.mean([m @ np.abs(ts.velocities[:, :2].astype(float)).sum(1)
                         for ts in u.trajectory[1:]])
    assert np.abs(Pj.sum(0) - p).max() < 1e-12 * scale
    assert np.abs(Pj).max() > 0  # the fluctuating momentum field is there
    assert np.abs(f.rho / 1.23 - 1).max() < 0.05
