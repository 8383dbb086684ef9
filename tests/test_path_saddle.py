"""Independent checks of the string's transition state (DESIGN.md §3 (ix), "Cross-check",
"A solid check..."), on the small 2D droplet scene with real LAMMPS.

The path is computed once per test session (fixture ``small_path`` in conftest.py, ~15 s); the checks then take
a few seconds: a Newton-Krylov solve of mu = dF_h/dm = const at P = 0 from the highest
image, its Hessian modes, and the downhill flow from the images on either side.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pyworkflow import saddle

SCENE = Path(__file__).resolve().parents[1] / "inputs" / "scenes" / "droplet-2d-small.toml"


@pytest.fixture(scope="module")
def path(small_path):
    return small_path["setup"], small_path["state"]


@pytest.fixture(scope="module")
def nk(path):
    su, st = path
    return saddle.newton_krylov_saddle(su, st.mass[st.saddle_index], rtol=1e-6)


def test_newton_krylov_saddle_matches_string(path, nk):
    """The mass-constrained critical point of F_h (P = 0) found by Newton-Krylov from the
    highest image has F_h = H[saddle] of the string within 0.5 % of the barrier.

    Tolerances: the two are different discretizations of stationarity (mu = const vs
    the flow's B F^C = 0 with the string's 1e-3 residual), so they agree only to the
    discretization level; measured 2e-4 of the barrier, 0.5 % leaves a margin.  The
    Newton residual max|mu - mean(mu)| must fall below 1e-5 of its value at the start
    (asked 1e-6, measured 9e-7 in 26 Newton steps; 1e-5 allows for round-off in
    LAMMPS's mu), and the total mass is kept to 1e-8 (it is a linear equation).
    """
    su, st = path
    k = st.saddle_index
    assert 0 < k < len(st.energy) - 1
    assert nk.converged, f"Newton-Krylov stopped at residual {nk.residual:.2e}"
    assert nk.residual < 1e-5
    assert nk.mass_error < 1e-8 * st.mass[k].sum()
    assert np.all(nk.mass > 0)
    rel = abs(nk.free_energy - st.energy[k]) / st.barrier
    assert rel < 5e-3, (nk.free_energy, st.energy[k], st.barrier)
    # it is the top of the path, not an endpoint: well above both ends
    assert nk.free_energy - st.energy[0] > 0.9 * st.barrier


def test_newton_krylov_saddle_modes(path, nk):
    """The critical point has exactly one *smooth* unstable mode, the nucleus growth
    (eigenvalue about -2.9, smoothness |Bv|/|v| about 0.94); the other negative modes are
    grid-scale (smoothness < 0.3; measured 0.09 and below), the checkerboard modes of
    DESIGN.md §3 (v) where the pressure is negative.  The second eigenvalue is also
    checked to be well separated (measured -0.2 vs -2.9)."""
    su, _ = path
    w, smooth, _ = saddle.hessian_modes(su, nk.mass, k=3)
    assert w[0] < 0 and smooth[0] > 0.8
    assert w[1] > 0.25 * w[0]
    assert np.all(smooth[1:][w[1:] < 0] < 0.3)


def test_downhill_from_either_side(path):
    """Downhill flow (sign +1, explicit Euler at the path's dt = 0.1, 800 steps) from the
    images next to the transition state, with their momenta.

    After the saddle (k + 1): the droplet grows to endpoint B: the mass in cells denser
    than (rho_v + rho_l)/2 reaches 90 % of B's (measured 99.8 %, from 22 % at the start)
    and H ends within 2 % of the barrier from H_B (measured 0.07 %; B itself drifts
    slowly along grid-scale modes, DESIGN.md §3 (vi), so not tighter).
    Before the saddle (k - 1): the nucleus dissolves: no cell stays above
    (rho_v + rho_l)/2, the largest density is within 0.05 of the mean density, and H
    ends within 0.1 % of the barrier from H_A (measured 2e-5).
    Along both trajectories H does not increase (the flow decreases H; 1e-9 slack).
    """
    su, st = path
    k = st.saddle_index
    fl = su.scene.fluid
    H_A, H_B = st.energy[0], st.energy[-1]
    _, drop_B = saddle.droplet_measure(su, st.mass[-1])
    assert drop_B > 0

    up = saddle.downhill_from(su, st.mass[k + 1], st.momentum[k + 1], steps=800, every=20)
    assert up.droplet_mass[0] < 0.5 * drop_B
    assert up.droplet_mass[-1] > 0.9 * drop_B, (up.droplet_mass[-1], drop_B)
    assert abs(up.H[-1] - H_B) < 0.02 * st.barrier, (up.H[-1], H_B)
    assert np.all(np.diff(up.H) < 1e-9)

    down = saddle.downhill_from(su, st.mass[k - 1], st.momentum[k - 1], steps=800, every=20)
    assert down.rho_max[0] > 0.5 * (fl.rho_v + fl.rho_l)
    assert down.droplet_mass[-1] == 0.0
    assert down.rho_max[-1] < fl.rho_mean + 0.05
    assert abs(down.H[-1] - H_A) < 1e-3 * st.barrier, (down.H[-1], H_A)
    assert np.all(np.diff(down.H) < 1e-9)
