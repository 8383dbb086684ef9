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

from pyworkflow.path import driver, saddle

from conftest import tiny_scene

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
    discretization level; measured 4.2e-4 of the barrier, bound 1.5e-3 (3.6x; the
    images next to the saddle are 5 % of the barrier below it).  On this scene a
    string without climbing comes as close (measured 5.3e-4: its top image differs
    from the climbing one by only 1.1e-4 of the barrier, under the discretization-level
    disagreement), so the climbing image is checked on the tiny scene below, where the
    plain string misses by 1.9e-2; here the path must say it climbed.  The
    Newton residual max|mu - mean(mu)| must fall below 1e-5 of its value at the start
    (asked 1e-6, measured 9e-7 in 26 Newton steps; 1e-5 allows for round-off in
    LAMMPS's mu), and the total mass is kept to 1e-8 (it is a linear equation).
    """
    su, st = path
    assert st.converged and st.climbing
    k = st.saddle_index
    assert 0 < k < len(st.energy) - 1
    assert nk.converged, f"Newton-Krylov stopped at residual {nk.residual:.2e}"
    assert nk.residual < 1e-5
    assert nk.mass_error < 1e-8 * st.mass[k].sum()
    assert np.all(nk.mass > 0)
    rel = abs(nk.free_energy - st.energy[k]) / st.barrier
    assert rel < 1.5e-3, (nk.free_energy, st.energy[k], st.barrier)
    # it is the top of the path, not an endpoint: well above both ends
    assert nk.free_energy - st.energy[0] > 0.9 * st.barrier


def test_newton_krylov_saddle_modes(path, nk):
    """The critical point has exactly one unstable mode, the nucleus growth (smooth:
    |Bv|/|v| > 0.8), once the translations are set aside: the next two eigenvalues
    are within 1e-3 of |w_0| of zero or positive.  (0.2, without the grid-scale mass
    penalty, had a handful of grid-scale negative modes there, the checkerboard modes
    of DESIGN.md §3 (v); see tests/test_stabilize.py.)"""
    su, _ = path
    w, smooth, _ = saddle.hessian_modes(su, nk.mass, k=3)
    print("eigenvalues", w, "smoothness", smooth)
    assert w[0] < 0 and smooth[0] > 0.8
    # with the grid-scale mass penalty (0.3 default) nothing else is unstable: the next
    # eigenvalues are the two translations (~0 either sign, lattice pinning) or positive
    assert np.all(w[1:] > -1e-3 * abs(w[0])), w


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


# -- the climbing image, on the tiny scene of conftest.py ---------------------------------
TINY_BOUND = 2e-3  # measured agreement with climbing: 5.6e-4 (NK from the top image)


def nk_miss(su, st):
    k = st.saddle_index
    nk = saddle.newton_krylov_saddle(su, st.mass[k], rtol=1e-6)
    assert nk.converged
    return abs(nk.free_energy - st.energy[k]) / st.barrier


def rate_at_top(su, st):
    """|b| of the flow at the highest image (adjoint before it, downhill from it on, as
    in the string), relative to the string's residual scale residual_ref."""
    fl = su.flow
    M, P = np.asarray(st.mass), np.asarray(st.momentum)
    fr = fl.forces(M, P)
    H = fr.free_energy + fl.kinetic(M, P)
    k = int(np.argmax(H[1:-1])) + 1
    sign = np.where(np.arange(len(M)) < k, -1.0, 1.0)
    bm, bP = fl.rates(M, P, fr, sign)
    return float(fl.norm(bm[k][None], bP[k][None])[0]) / st.residual_ref


def test_climbing_image_sits_on_the_saddle_and_a_plain_string_misses_it(tiny_path, tmp_path):
    """With the climbing image (the default) the top image of the converged tiny path is
    the saddle: Newton-Krylov from it agrees within TINY_BOUND = 2e-3 of the barrier
    (measured 5.6e-4), and the full rate |b| there (not only its normal part) is below
    2e-3 of the residual scale residual_ref (measured 9.6e-4: it is the climbing
    residual, < tol = 1e-3 at convergence, one update earlier).  The same string without
    climbing (projected method, which converges without it; 7 images) has its top image
    off the saddle by more than 5x the bound (measured 1.9e-2, 10x) and a rate there
    above 4e-3 of the scale (measured 9.6e-3): a climbing image that does not climb, or
    a path that stops at the nearest image, fails the first half."""
    su, st = tiny_path["setup"], tiny_path["state"]
    assert st.converged and st.climbing
    assert nk_miss(su, st) < TINY_BOUND
    assert rate_at_top(su, st) < 2e-3
    sc = tiny_scene(climb="false", update='"projected"')
    own = driver.setup(sc)
    try:
        plain = driver.run_path(sc, str(tmp_path / "plain.h5"), quiet=True, su=own)
        assert plain.converged and not plain.climbing
        assert nk_miss(own, plain) > 5 * TINY_BOUND
        assert rate_at_top(own, plain) > 4e-3
    finally:
        own.close()
