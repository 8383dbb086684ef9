"""The continuum reference (pyworkflow.continuum.solver) on small grids: the discrete
gradient and Hessian against finite differences, exponential convergence in the grid,
the index of the critical points (one negative constrained-Hessian eigenvalue at the
saddle, none at the droplet, translation modes removed), the flat-interface tension
against gamma = sqrt(2 kappa A)(rho_l - rho_v)^3/6, the large-radius limit against
classical nucleation theory, and the ``continuum`` command.  No LAMMPS; ~15 s."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from pyworkflow.continuum import solver as C
from pyworkflow.physics import models as M

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DW = M.make("doublewell", A=0.5, rho_v=1.0, rho_l=3.0)
VDW = M.make("vdw", kT_eos=1.0, a=0.75, b=0.2)
TINY = dict(model=DW, kappa=1.0, box=(10.0, 10.0), rho_mean=1.38)  # tests/conftest.py TINY_SCENE


def smooth_field(grid, mean, amp, seed=0):
    """A smooth random periodic field (a few Fourier modes) with the given mean."""
    rng = np.random.default_rng(seed)
    X = grid.points()
    u = np.zeros(grid.shape)
    for _ in range(6):
        k = [2 * np.pi * rng.integers(-2, 3) / L for L in grid.box]
        ph = rng.uniform(0, 2 * np.pi)
        u += np.cos(sum(ki * xi for ki, xi in zip(k, X)) + ph)
    return mean + amp * u / np.abs(u).max()


@pytest.mark.parametrize("model,kappa,mean,amp", [(DW, 1.0, 1.6, 0.8), (VDW, 0.079, 1.2, 0.5)])
@pytest.mark.parametrize("box,shape", [((10.0, 7.0), (16, 12)), ((6.0, 5.0, 4.0), (10, 8, 6))])
def test_gradient_and_hessian_against_finite_differences(model, kappa, mean, amp, box, shape):
    g = C.Grid(box, shape)
    F = C.Functional(model, kappa, g)
    rho = smooth_field(g, mean, amp, seed=1)
    v = np.random.default_rng(2).standard_normal(g.shape)  # not smooth: every mode
    eps = 1e-5
    fd = (F.energy(rho + eps * v) - F.energy(rho - eps * v)) / (2 * eps)
    an = float(np.sum(F.gradient(rho) * v))
    assert fd == pytest.approx(an, rel=1e-7)
    # Hessian-vector product (L2 metric, F_N/dV) against the difference of gradients
    fdh = (F.mu(rho + eps * v) - F.mu(rho - eps * v)) / (2 * eps)
    assert np.allclose(F.hess_vec(rho, v), fdh, rtol=1e-6, atol=1e-6 * np.abs(fdh).max())
    # the discrete energy of a uniform state is V f(rho), its gradient dV f'(rho)
    u = np.full(g.shape, mean)
    assert F.energy(u) == pytest.approx(g.volume * model.f(mean), rel=1e-13)
    assert np.allclose(F.gradient(u), g.dV * model.df(mean), rtol=1e-13)


def test_gradient_energy_is_the_spectral_integral_of_grad_rho_squared():
    g = C.Grid((8.0, 6.0), (16, 12))
    x, y = g.points()
    rho = 1.0 + 0.3 * np.sin(2 * np.pi * x / 8.0) * np.cos(4 * np.pi * y / 6.0)
    Fk = C.Functional(DW, 2.0, g)
    exact = 0.5 * 2.0 * 0.09 * ((2 * np.pi / 8) ** 2 + (4 * np.pi / 6) ** 2) * 0.25 * 48.0
    assert Fk.energy(rho) - g.integrate(DW.f(rho)) == pytest.approx(exact, rel=1e-12)


def test_semi_implicit_step_conserves_mass_and_lowers_F():
    g = C.Grid((10.0, 10.0), (24, 24))
    sol = C.Solver(DW, 1.0, g, 1.6)
    rho = smooth_field(g, 1.6, 0.9, seed=3)
    rho = sol.project_mass(rho)
    E = [sol.F.energy(rho)]
    for _ in range(20):
        rho = sol.si_step(rho, dt=4.0 / sol.S)
        E.append(sol.F.energy(rho))
        assert rho.mean() == pytest.approx(1.6, abs=1e-13)
    assert np.all(np.diff(E) < 0)


@pytest.fixture(scope="module")
def tiny_levels():
    """Critical points of the tiny scene on grids 16 .. 48 (each < 0.3 s)."""
    return {n: C.solve(TINY["model"], TINY["kappa"], TINY["box"], TINY["rho_mean"], (n, n),
                       images=12, hessian=(n == 20)) for n in (16, 20, 24, 32, 48)}


def test_exponential_convergence_in_the_grid(tiny_levels):
    """Errors against the 48^2 grid: faster than any low algebraic order (a second-
    order method would gain (24/16)^2 = 2.25 from 16 to 24 points; spectral accuracy
    gains > 100 per step of 8 points).  Measured: F_droplet errors 1.1e-4, 2.6e-7,
    5.8e-8, 2e-11 at 16, 20, 24, 32 points; the diffuse critical nucleus converges
    faster (barrier error 8e-9 at 16 points)."""
    ref = tiny_levels[48]
    eF = {n: abs(r.F_droplet - ref.F_droplet) for n, r in tiny_levels.items() if n < 48}
    eB = {n: abs(r.barrier - ref.barrier) for n, r in tiny_levels.items() if n < 48}
    assert eF[16] > 1e-5  # the coarse grid does see the interface
    assert eF[24] < 1e-2 * eF[16] and eF[32] < 1e-2 * eF[24]
    assert eF[32] < 1e-9 and eB[32] < 1e-10 and eB[16] < 1e-6
    # the critical points themselves agree with the finest grid (spectral interpolation)
    for r in tiny_levels.values():
        assert r.newton_saddle.converged and r.newton_droplet.converged
        assert r.rho_saddle.mean() == pytest.approx(TINY["rho_mean"], abs=1e-12)
        assert r.rho_droplet.mean() == pytest.approx(TINY["rho_mean"], abs=1e-12)
    assert ref.barrier == pytest.approx(0.3733499523545, abs=1e-10)


def test_saddle_has_one_negative_direction_and_the_droplet_none(tiny_levels):
    r = tiny_levels[20]
    s, b = r.index_saddle, r.index_droplet
    assert s["translations"] == 2 and b["translations"] == 2
    assert s["count"] == 1 and b["count"] == 0
    assert s["eigenvalues"][0] < -0.1 < 0.1 < s["eigenvalues"][1]
    assert b["eigenvalues"][0] > 0.1
    # translations are (nearly) null directions at both critical points: removed
    assert max(abs(x) for x in s["translation_rayleigh"]) < 1e-6
    assert max(abs(x) for x in b["translation_rayleigh"]) < 1e-4
    # Lanczos agrees with the dense constrained Hessian of this 20^2 grid
    g = r.grid
    sol = C.Solver(DW, 1.0, g, TINY["rho_mean"])
    n = g.size
    I = np.eye(n)
    H = np.array([sol.F.hess_vec(r.rho_saddle, I[j].reshape(g.shape)).ravel() for j in range(n)]).T
    T = sol.translation_modes(r.rho_saddle)
    Q = np.vstack([np.full(n, 1 / math.sqrt(n)), T])
    P = I - Q.T @ Q
    ev = np.sort(np.linalg.eigvalsh(P @ H @ P))
    ev = np.delete(ev, np.argsort(np.abs(ev))[:3])  # the three removed directions
    assert ev[0] == pytest.approx(s["eigenvalues"][0], rel=1e-8)
    assert ev[1] == pytest.approx(s["eigenvalues"][1], rel=1e-6)
    assert int(np.sum(ev < 0)) == 1
    # the uniform state is a minimum: f'' > 0 and kappa k^2 > 0
    assert DW.d2f(TINY["rho_mean"]) > 0
    # ordering of the three critical points
    assert r.F_droplet < r.F_uniform < r.F_saddle
    assert r.radius_saddle < r.radius_droplet


def test_string_top_is_next_to_the_saddle(tiny_levels):
    r = tiny_levels[32]
    st = r.string
    assert st.converged and st.climbing > 0
    assert abs(st.energy[st.climbing] - r.F_saddle) < 1e-4 * r.barrier
    assert st.energy[0] == pytest.approx(r.F_uniform) and st.energy[-1] == pytest.approx(r.F_droplet)


@pytest.mark.parametrize("model,kappa", [(DW, 1.0), (M.make("doublewell", A=0.02, rho_v=1.0, rho_l=10.0), 0.81),
                                         (VDW, 0.079)])
def test_flat_interface_tension(model, kappa):
    """A slab in a 1D periodic box: F - F_bulk = 2 gamma; for the double well gamma =
    sqrt(2 kappa A)(rho_l - rho_v)^3/6 (to 1e-10), for van der Waals the registry's
    integral of sqrt(2 kappa omega) (to 1e-8)."""
    w = model.width(kappa)
    res = C.slab(model, kappa, 32.0 * w, 128)
    assert res["newton"].converged
    gam = model.tension(kappa)
    if model.name == "doublewell":
        assert gam == math.sqrt(2 * kappa * model.A) * (model.rho_l - model.rho_v) ** 3 / 6
    assert res["tension"] == pytest.approx(gam, rel=1e-8 if model.name == "vdw" else 1e-10)


def test_large_radius_limit_is_classical_nucleation_theory():
    """The critical nucleus of a supersaturated vapor against sharp-interface CNT in the
    same closed box (flat tension, bulk phases at equal chemical potential, mass fixed).
    The relative excess epsilon = F*/F*_CNT - 1 falls like 1/R*^2: measured -0.287,
    -0.111, -0.084 at R* = 1.55, 2.46, 2.78 (epsilon R*^2 = -0.69, -0.67, -0.65): the
    continuum tends to CNT as R*/w grows (the first two are tested, ~2 s).  Grids of
    2 points per width (spectral error ~1e-5 here)."""
    eps, Rs = [], []
    for rm, L in ((1.15, 30.0), (1.10, 40.0)):
        c = C.cnt_barrier(DW, 1.0, (L, L), rm)
        n = C.fft_size(2 * L)
        r = C.solve(DW, 1.0, (L, L), rm, (n, n), images=8, hessian=False)
        eps.append(r.barrier / c["barrier"] - 1)
        Rs.append(c["R"])
        assert r.radius_saddle == pytest.approx(c["R"], rel=0.25)
    assert eps[0] < eps[1] < 0
    a = [e * R * R for e, R in zip(eps, Rs)]
    assert a[1] == pytest.approx(a[0], rel=0.1)  # epsilon ~ 1/R*^2
    assert abs(eps[1]) < 0.12 and abs(eps[1]) < 0.5 * abs(eps[0])


def test_reference_of_a_scene_and_the_command(tmp_path):
    from pyworkflow import cli
    from tests.conftest import TINY_SCENE

    p = tmp_path / "tiny.toml"
    p.write_text(TINY_SCENE)
    out = tmp_path / "c.json"
    assert cli.main(["continuum", str(p), "-o", str(out), "--points-per-width", "2.5"]) == 0
    d = json.loads(out.read_text())
    for k in ("barrier", "F_uniform", "F_droplet", "F_saddle", "grid", "wall_time", "saddle_index",
              "grid_error", "cnt"):
        assert k in d, k
    assert d["barrier"] == pytest.approx(d["F_saddle"] - d["F_uniform"])
    assert d["barrier"] == pytest.approx(0.37334995, abs=1e-6) and d["saddle_index"] == 1
    assert d["grid"]["shape"] == [C.fft_size(10 * 2.5)] * 2 and d["grid_error"] < 1e-6
    # bad input: one line, exit 1, naming the key
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY_SCENE.replace("rho_mean = 1.38", "rho_mean = 1.6"))
    assert cli.main(["continuum", str(bad), "-o", str(out)]) == 1
    assert cli.main(["continuum", str(p), "-o", str(tmp_path)]) == 1
