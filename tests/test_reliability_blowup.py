"""Blow-ups are detected everywhere and end with exit 3 and a message naming the time
step to lower, never with exit 0 and valid-looking files: the dynamics (heating with
friction only, LAMMPS losing atoms), the endpoint relaxation, the string iteration;
an endpoint B that dissolves is exit 1 naming the key.  In the dynamics the message
names the step only when it is measured to be the cause (dynamics.dt at or above 0.75
x the explicit stability limit at the start of the failing chunk), and always what
went wrong first (quantity, atom, step) in a step-by-step replay of that chunk; the
trajectory then ends at its last complete frame.

Dynamics scene: 20 x 20 box, 1,600 particles, eta = 1, the small scene's fluid.
Measured (study in the issue-7 notes): sampled every 0.5 time units, H = F_h + kinetic
decreases monotonically for dt <= 0.1; at dt = 0.105-0.11 it rises from 30 to
thousands without LAMMPS noticing (exit 0 before); from dt = 0.115 LAMMPS loses
atoms.  The heating criterion (a rise of 1 % of H0 above the running minimum,
``dynamics.blowup_tol``) is far above the integration error of a stable run and far
below what an unstable one does within a few samples.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from pyworkflow import cli
from pyworkflow.path import driver
from pyworkflow.dynamics import run as dynamics
from pyworkflow.io import pathfile
from pyworkflow.config import scene as S

from conftest import TINY_SCENE
from test_models import VDW_SCENE as VDW  # a shallow van der Waals droplet

DYN = """
name = "blowup"
dimension = 2
box = [20.0, 20.0]
[fluid]
A = 0.5
rho_v = 1.0
rho_l = 3.0
kappa = 1.0
rho_mean = 1.23
eta = [1.0, 1.0]
[particles]
spacing = 0.5
sigma = 0.6
[path]
images = 5
[dynamics]
steps = {steps}
dt = {dt}
thermo_every = {every}
dump_every = 1000
"""

TINY = """
name = "blowup-path"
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
sigma = {sigma}
[path]
images = 8
dt = {dt}
relax_dt = 0.1
relax_max_iter = {relax}
relax_patience = 1000
max_iter = 200
checkpoint_every = 1
{extra}
"""


def run_cli(argv, capsys):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, err.strip().splitlines()[-1] if err.strip() else ""


@pytest.mark.parametrize("dt,every,what", [(0.11, 5, "heats up"), (0.4, 100, "Lost atoms")])
def test_dynamics_blowup_is_exit_3_naming_dynamics_dt(tmp_path, capsys, dt, every, what):
    """A time step a bit too large heats the droplet up (before: exit 0 and valid
    files), a much larger one loses atoms (before: a LAMMPS traceback).  Both: exit 3,
    the message names dynamics.dt, summary.h5 says status "blew up" with the thermo
    rows before and no final state."""
    sc = tmp_path / "s.toml"
    sc.write_text(DYN.format(steps=400, dt=dt, every=every))
    out = tmp_path / "out"
    rc, last = run_cli(["dynamics", sc, "-o", out], capsys)
    assert rc == 3, last
    assert what in last and f"dynamics.dt = {dt}" in last, last
    summ = dynamics.read_summary(out / "summary.h5")
    assert summ["attrs"]["status"] == "blew up" and summ["final"] == {}
    assert what in summ["attrs"]["message"]


def test_stable_dynamics_is_not_flagged(tmp_path, capsys):
    """dt = 0.05 on the same scene: exit 0, status "finished" (H only decreases)."""
    sc = tmp_path / "s.toml"
    sc.write_text(DYN.format(steps=200, dt=0.05, every=5))
    rc, last = run_cli(["dynamics", sc, "-o", tmp_path / "out", "--quiet"], capsys)
    assert rc == 0, last
    summ = dynamics.read_summary(tmp_path / "out" / "summary.h5")
    assert summ["attrs"]["status"] == "finished" and summ["final"]["masses"].shape == (1600,)


def test_heating_check_in_the_library():
    """DynamicsRun.run raises DynamicsBlewUp itself (not only the command line)."""
    sc = S.parse(DYN.format(steps=400, dt=0.11, every=5))
    with dynamics.DynamicsRun(sc) as run:
        with pytest.raises(dynamics.DynamicsBlewUp, match="dynamics.dt"):
            run.run(400)
        assert run.failed


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def dyn_scene(tmp_path, dt, every, dump=1000, kT=None, steps=400):
    text = DYN.format(steps=steps, dt=dt, every=every).replace("dump_every = 1000",
                                                               f"dump_every = {dump}")
    if kT is not None:
        text = text.replace("eta = [1.0, 1.0]\n", f"eta = [1.0, 1.0]\nkT = {kT}\n")
    sc = tmp_path / "s.toml"
    sc.write_text(text)
    return sc


def run_module(*args):
    """``python -m pyworkflow ...`` in a subprocess on the working tree: (rc, last line
    of stderr, stderr)."""
    p = subprocess.run([sys.executable, "-m", "pyworkflow", *map(str, args)],
                       capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    err = p.stderr.strip()
    return p.returncode, err.splitlines()[-1] if err else "", err


def test_dynamics_far_above_the_stability_limit_names_dynamics_dt(tmp_path):
    """dt = 0.4, four times the measured explicit limit (0.095 at the initial droplet):
    LAMMPS loses atoms.  ``python -m pyworkflow dynamics`` exits 3 with one line that
    names the first value gone wrong (a position: atom, step), the limit and the ratio,
    and tells to lower dynamics.dt; summary.h5 says "blew up" with the same message and
    the diagnosis attributes."""
    sc = dyn_scene(tmp_path, dt=0.4, every=20)
    out = tmp_path / "out"
    rc, last, err = run_module("dynamics", sc, "-o", out, "--quiet")
    assert rc == 3, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert last.startswith("error: dynamics blew up between steps 0 and 20 (LAMMPS: Lost atoms")
    assert "lower dynamics.dt = 0.4" in last, last
    m = re.search(r"dynamics\.dt = 0\.4 is ([\d.]+) x the explicit stability limit ([\d.]+)",
                  last)
    assert m and float(m.group(1)) > 2 and 0.05 < float(m.group(2)) < 0.2, last
    m = re.search(r"the first value to go wrong is the position of atom (\d+) at step (\d+)",
                  last)
    assert m, last
    summ = dynamics.read_summary(out / "summary.h5")
    a = summ["attrs"]
    assert a["status"] == "blew up" and summ["final"] == {}
    assert a["cause"] == "dynamics.dt" and "lower dynamics.dt" in a["message"]
    assert a["dt_limit"] == pytest.approx(float(re.search(
        r"explicit stability limit ([\d.]+)", last).group(1)), rel=1e-2)
    assert (a["first_quantity"], a["first_atom"], a["first_step"]) == (
        "position", int(m.group(1)), int(m.group(2)))
    assert 0 < a["first_step"] <= 20


def test_noise_blowup_within_the_limit_is_not_blamed_on_the_step(tmp_path):
    """fluid.kT = 1e300 at dt = 0.05 (half the limit): the noise throws every atom out
    of the box in the first step.  Exit 3, the summary written; the message names the
    position of atom 1 at step 1, says that the step is within the limit (with the
    number) and, because the same steps replayed without the noise stay finite, names
    fluid.kT; it does not tell to lower dynamics.dt."""
    sc = dyn_scene(tmp_path, dt=0.05, every=5, kT="1e300")
    out = tmp_path / "out"
    rc, last, err = run_module("dynamics", sc, "-o", out, "--quiet")
    assert rc == 3, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert "lower dynamics.dt" not in last, last
    assert "the step is not the cause" in last and "lower fluid.kT" in last, last
    m = re.search(r"dynamics\.dt = 0\.05 is ([\d.]+) x the explicit stability limit "
                  r"([\d.]+)", last)
    assert m and float(m.group(1)) < dynamics.NEAR_LIMIT, last
    assert "the first value to go wrong is the position of atom 1 at step 1" in last, last
    summ = dynamics.read_summary(out / "summary.h5")
    a = summ["attrs"]
    assert a["status"] == "blew up" and summ["final"] == {}
    assert a["cause"] == "fluid.kT" and "lower dynamics.dt" not in a["message"]
    assert (a["first_quantity"], a["first_atom"], a["first_step"]) == ("position", 1, 1)
    assert 0.05 / a["dt_limit"] < dynamics.NEAR_LIMIT


def test_nonfinite_value_is_named_with_its_atom_and_step():
    """A NaN in one atom's velocity (what a NaN pair force leaves behind) at a stable
    step: DynamicsBlewUp names the velocity of that atom at the step it appeared and
    does not blame dynamics.dt."""
    sc = S.parse(DYN.format(steps=20, dt=0.05, every=5))
    with dynamics.DynamicsRun(sc) as run:
        run.run(5)
        v = run.system.velocities_now()
        v[16, 1] = float("nan")
        run.system.set_velocities(v)
        with pytest.raises(dynamics.DynamicsBlewUp) as e:
            run.run(10)
    msg = str(e.value)
    assert "the first value to go wrong is the velocity of atom 17 at step 5 (nan" in msg, msg
    assert "lower dynamics.dt" not in msg and "the step is not the cause" in msg, msg
    assert e.value.first.quantity == "velocity" and e.value.cause == ""


def test_pair_style_error_is_a_blowup_naming_the_bad_mass():
    """A LAMMPS error outside the old list of 'unstable' messages ("density nan of atom
    ... is not positive", from a NaN mass here) is a blow-up, not an internal error:
    DynamicsBlewUp, whose replay names the mass of the atom that carries the NaN (not
    the neighbour LAMMPS names) and does not blame dynamics.dt."""
    sc = S.parse(DYN.format(steps=20, dt=0.05, every=5))
    with dynamics.DynamicsRun(sc) as run:
        run.run(5)
        m = run.masses.copy()
        m[16] = float("nan")
        run.system._scatter("rmass", m, 1)
        with pytest.raises(dynamics.DynamicsBlewUp) as e:
            run.run(10)
        assert run.failed
    msg = str(e.value)
    assert "LAMMPS: Pair sph/korteweg: density nan of atom" in msg, msg
    assert "the first value to go wrong is the mass of atom 17 at step 5 (nan)" in msg, msg
    assert "lower dynamics.dt" not in msg, msg


def test_trajectory_after_a_blowup_reads_with_mdanalysis(tmp_path, capsys):
    """dt = 0.4 with a frame every 2 steps: LAMMPS writes frames with fewer atoms once it
    loses some, which MDAnalysis cannot read ("Number of atoms in trajectory changed").
    After the blow-up the trajectory ends at its last complete frame, MDAnalysis reads
    every frame left (all atoms, finite), and the summary gives their number and last
    step."""
    mda = pytest.importorskip("MDAnalysis")
    import numpy as np

    sc = dyn_scene(tmp_path, dt=0.4, every=20, dump=2)
    out = tmp_path / "out"
    rc, last = run_cli(["dynamics", sc, "-o", out, "--quiet"], capsys)
    assert rc == 3, last
    a = dynamics.read_summary(out / "summary.h5")["attrs"]
    traj = out / "trajectory.lammpstrj"
    n, step = int(a["trajectory_frames"]), int(a["trajectory_last_step"])
    assert n >= 2 and step == 2 * (n - 1), (n, step)
    assert f"keeps its {n} complete frames up to step {step}" in last, last
    assert traj.read_text().count("ITEM: TIMESTEP") == n
    u = mda.Universe(str(traj), format="LAMMPSDUMP", dt=0.4)
    assert len(u.trajectory) == n
    steps = []
    for ts in u.trajectory:
        assert len(u.atoms) == 1600 and np.isfinite(u.atoms.positions).all()
        steps.append(int(ts.data["step"]))
    assert steps == list(range(0, step + 1, 2))


def test_stability_limit_separates_growing_from_stable_steps():
    """The explicit limit of the dynamics (dynamics.stability_limit) is where a small
    perturbation of the initial droplet starts to grow: over 40 steps at 1.1 x the
    limit it grows, at 0.9 x it decays (measured: x 4.7 and x 0.08; the limit, 0.0955,
    is that of the initial state, and the droplet's relaxation raises it later)."""
    import numpy as np

    sc = S.parse(DYN.format(steps=40, dt=0.05, every=40))
    g = dynamics.geometry(sc)
    lim = dynamics.stability_limit(sc, g.positions, dynamics.initial_masses(sc, g))
    assert lim.lower <= lim.dt and 0.05 < lim.dt < 0.2, lim

    def growth(dt):
        s2 = S.parse(DYN.format(steps=40, dt=dt, every=40))
        with dynamics.DynamicsRun(s2) as a, dynamics.DynamicsRun(s2) as b:
            dv = 1e-9 * np.random.default_rng(0).standard_normal(a.positions0.shape)
            b.system.set_velocities(dv)
            a.run(40)
            b.run(40)
            d = b.system.velocities_now() - a.system.velocities_now()
        return float(np.abs(d).max() / np.abs(dv).max())

    up, down = growth(1.1 * lim.dt), growth(0.9 * lim.dt)
    assert up > 2 and down < 0.5, (up, down)


def test_endpoint_relaxation_blowup_is_exit_3(tmp_path, capsys):
    """relax_dt = 300: unstable also after the three automatic reductions (x 1/4, 1/16,
    1/64: 4.7 is still 47 x the stable 0.1) -> three warnings, then exit 3 naming
    path.relax_dt, and no path file pretends to be a result."""
    sc = tmp_path / "s.toml"
    sc.write_text(TINY.format(sigma=0.6, dt=0.1, relax=400, extra='relax_stepper = "explicit"')
                  .replace("relax_dt = 0.1", "relax_dt = 300.0"))
    out = tmp_path / "p.h5"
    rc = cli.main(["path", str(sc), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err)
    assert rc == 3 and "path.relax_dt" in err[-1], err[-1]
    assert sum("retrying the endpoint relaxation" in ln for ln in err) == 3
    assert not out.exists()


def test_unstable_relaxation_step_is_reduced_automatically(tmp_path, capsys):
    """dt = 0.3 with relax_dt = "auto" (3 x the stable 0.1; a non-positive mass at
    iteration 6): the driver warns and relaxes again with path.dt x 1/4 (and the
    iteration limits x 4), the string runs at that step too, and the path converges;
    the file records step_scale = 0.25,
    and a run interrupted after the relaxation resumes with the reduced step, bit for
    bit the uninterrupted run.  (The plain relaxation step, relax_stepper = "explicit":
    the accelerated default does not break down at dt = 0.3 in the relaxation; its
    string then does not converge, exit 2.)"""
    from pyworkflow.io import pathfile
    import numpy as np

    sc = tmp_path / "s.toml"
    sc.write_text(TINY.format(sigma=0.6, dt=0.3, relax=400, extra='relax_stepper = "explicit"')
                  .replace("relax_dt = 0.1\n", "").replace("max_iter = 200", "max_iter = 400"))
    full = tmp_path / "full.h5"
    rc = cli.main(["path", str(sc), "-o", str(full), "--quiet"])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("retrying the endpoint relaxation with a step of 0.075") == 1, err
    assert rc == 0, err
    a = pathfile.read_checked(full)
    assert a.converged and a.step_scale == 0.25 and a.barrier > 0
    part = tmp_path / "part.h5"
    assert cli.main(["path", str(sc), "-o", str(part), "--quiet", "--max-iter", "20"]) == 2
    capsys.readouterr()
    assert pathfile.read_checked(part).step_scale == 0.25
    assert cli.main(["path", str(sc), "-o", str(part), "--quiet", "--resume"]) == 0
    capsys.readouterr()
    b = pathfile.read_checked(part)
    assert b.step_scale == 0.25
    assert b.iteration == a.iteration and b.barrier == a.barrier
    assert np.array_equal(b.mass, a.mass) and np.array_equal(b.momentum, a.momentum)


def test_string_blowup_is_exit_3_and_keeps_the_relaxed_checkpoint(tmp_path, capsys):
    """path.dt = 0.6 (6 x the scene's): the string blows up within a few iterations;
    exit 3 naming path.dt; the file holds the last good state (finite, positive
    masses, not converged)."""
    from pyworkflow.io import pathfile
    import numpy as np

    sc = tmp_path / "s.toml"
    sc.write_text(TINY.format(sigma=0.6, dt=0.6, relax=400, extra=""))
    out = tmp_path / "p.h5"
    rc, last = run_cli(["path", sc, "-o", out, "--quiet"], capsys)
    assert rc == 3 and "path.dt = 0.6" in last, last
    kept = pathfile.read_checked(out)
    assert not kept.converged and np.all(np.isfinite(kept.mass)) and np.all(kept.mass > 0)
    assert kept.phase in ("relaxed", "string")


@pytest.mark.parametrize("relax_stepper", ["explicit", "anderson"])
def test_dissolved_droplet_is_exit_1(tmp_path, capsys, relax_stepper):
    """droplet_radius = 0.8 in the 12 x 12 box passes the classical-nucleation check
    (critical radius ~1.0 there, refused below 0.8 of it) but the droplet dissolves
    during the relaxation (densest cell 1.30, measured): exit 1 naming the key, instead
    of a barrier of 1e-7 and the advice to resume.  Also with the accelerated
    relaxation: its descent safeguard keeps Anderson mixing from holding the droplet
    near the critical nucleus (without it the droplet is held, measured)."""
    sc = tmp_path / "s.toml"
    sc.write_text(TINY.format(sigma=0.6, dt=0.1, relax=1500,
                              extra=f'droplet_radius = 0.8\nrelax_stepper = "{relax_stepper}"'))
    out = tmp_path / "p.h5"
    rc, last = run_cli(["path", sc, "-o", out, "--quiet"], capsys)
    assert rc == 1 and "'path.droplet_radius'" in last and "dissolved" in last, last
    assert not os.path.exists(out)


RATIO100 = """
name = "ratio100"
dimension = 2
box = [30.0, 30.0]
[fluid]
A = 2e-4
rho_v = 1.0
rho_l = 100.0
kappa = 0.98
rho_mean = 10.0
eta = [3.0, 30.0]
[particles]
spacing = 0.5
sigma = 0.6
[path]
images = 7
"""


def test_instability_of_the_discretization_is_not_blamed_on_the_step(tmp_path, capsys):
    """Density ratio 100 at spacing w/2 with the particle force: the droplet's relaxation breaks down at the same
    pseudo-time t = 1.2 at every step (iterations 97, 379, 1512 at dt/4, /16, /64;
    measured), so after the retries the error says that it is the discretization, not
    the step, and names the particle keys (exit 3, no file).  With the plain relaxation
    step (the accelerated default gets past the relaxation at dt/4, and the string then
    blows up at iteration 545 with exit 3 naming path.dt)."""
    sc = tmp_path / "r100.toml"
    # the flow of 0.2 (particle force F^C, explicit relaxation of B) at 0.3's default
    # step 0.05: the defaults minimize B instead (next test), and "auto" would take
    # 0.00115, the sound-wave limit of this liquid (pyworkflow.fixedpos.timestep)
    sc.write_text(RATIO100 + 'force = "particle"\nrelax_stepper = "explicit"\ndt = 0.05\n')
    out = tmp_path / "p.h5"
    rc = cli.main(["path", str(sc), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3, err[-1]
    assert "not of the time step" in err[-1] and "particles.spacing" in err[-1], err[-1]
    assert not out.exists()


def test_ratio100_droplet_is_a_minimum_once_the_penalty_is_raised(capsys):
    """Density ratio 100 with the defaults: with the "auto" penalty (3x the uniform-state
    criterion, 0.369) the minimization of F_h runs away along grid-scale mass modes;
    the driver warns, doubles eps (0.738) and then finds the droplet minimum: flow
    residual <= 1e-6 of the initial rate (path.relax_tol), cell densities between the
    binodal values (1 and 100) within 5 %, and the engine keeps the raised eps for the
    string (info["stabilize"]).  (The whole path: 3,000 iterations to residual 1.2e-3,
    barrier 7,301 against the continuum 7,338, -0.5 %; README.)"""
    from pyworkflow.path import driver
    from pyworkflow.physics import stabilize

    sc = S.parse(RATIO100)
    su = driver.setup(sc)
    try:
        auto = stabilize.auto_penalty(sc)
        assert su.engine.stabilize == pytest.approx(auto, rel=1e-12)
        out = driver.relax_endpoints_at(su, quiet=True)
        B = out["B"]
        assert B["info"]["stop"] == "tolerance" and B["info"]["residual"] <= 1e-6
        assert B["info"]["stabilize"] == pytest.approx(2 * auto, rel=1e-12) == su.engine.stabilize
        rho = B["m"] / su.geometry.volume
        assert 0.95 < rho.min() and rho.max() < 1.05 * 100.0 and rho.max() > 50.0
    finally:
        su.close()
    err = capsys.readouterr().err
    assert "ran away" in err and "retrying with" in err


# the tiny scene with eta = 100 and the default steps (no dt: "auto", no relax_tol)
ETA100 = re.sub(r"(?m)^(dt|relax_tol) = .*\n", "", TINY_SCENE).replace("[3.0, 3.0]", "[100.0, 100.0]")


def test_string_blowup_restarts_at_a_smaller_step(tmp_path, capsys):
    """eta = 100 at 0.3's default dt = 0.05: the endpoints are minima of F_h (no step),
    the string's explicit limit (~ spacing^2/eta) is below dt, and it blows up at
    iteration 38 (measured); the driver warns, starts the string again from the same
    endpoints at dt/4 and converges (231 iterations, barrier within 2 % of the eta = 3
    scene's: the barrier does not depend on eta, the string tolerance leaves ~1 %); the
    file records step_scale = 0.25.  Without the restart: exit 3 naming path.dt.
    With path.dt = "auto" (the default now) the same scene takes the stable step at once
    (0.0028: 0.75 x 2/|lambda|_max of its friction modes; 270 iterations, measured): no
    restart (step_scale 1), the same barrier."""
    sc = tmp_path / "eta100.toml"
    sc.write_text(ETA100 + "dt = 0.05\n")
    out = tmp_path / "p.h5"
    rc, last = run_cli(["path", sc, "-o", out], capsys)
    assert rc == 0, last
    st = pathfile.read(str(out))
    assert st.converged and st.step_scale == 0.25
    base = driver.run_path(S.parse(ETA100.replace("[100.0, 100.0]", "[3.0, 3.0]")),
                           str(tmp_path / "b.h5"), quiet=True)
    assert base.step_scale == 1.0 and abs(st.barrier / base.barrier - 1) < 0.02
    auto = driver.run_path(S.parse(ETA100), str(tmp_path / "a.h5"), quiet=True)
    assert auto.converged and auto.step_scale == 1.0 and auto.dt < 0.05 / 4
    assert abs(auto.barrier / base.barrier - 1) < 0.02


def test_minimization_that_leaves_the_droplet_falls_back_to_the_flow(capsys):
    """A shallow van der Waals droplet (continuum: 0.042 below the uniform state, barrier
    0.058): L-BFGS from the initial droplet steps over the barrier to the uniform
    minimum (measured: the densest cell 1.0 < the mid density 1.74); the driver says so
    and relaxes B with the flow instead, which keeps the droplet (densest cell above
    the mid density).  Without the check the run stops with "endpoint B dissolved"."""
    from pyworkflow.path import driver

    sc = S.parse(VDW)
    su = driver.setup(sc)
    try:
        out = driver.relax_endpoints_at(su, quiet=False)
        mid = 0.5 * (sc.fluid.rho_v + sc.fluid.rho_l)
        assert (out["B"]["m"] / su.geometry.volume).max() > mid
        assert out["B"]["info"]["stop"] != "tolerance" or out["B"]["info"]["iterations"] > 500
    finally:
        su.close()
    assert "left the droplet's basin" in capsys.readouterr().err
