"""The projected string method on the main-job scene (droplet-2d-small), end to end
with real LAMMPS: conservation, stationary ends, the shape of the path predicted by
theory, the path-file contract, checkpoint/resume, blow-up handling, the CLI."""

from __future__ import annotations

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from pyworkflow.path import driver
from pyworkflow.io import pathfile
from pyworkflow.config import scene as S

from conftest import SMALL_SCENE


def test_mass_of_every_image_is_conserved(small_path):
    """Updates are remapped increments with column sums exactly 1 (B) and 0 (Q), and
    reparametrization takes combinations with weights summing to 1: total mass is
    conserved to round-off (1e-12 relative: ~1e3 iterations x 1e-16 per update)."""
    st = small_path["state"]
    assert st.converged
    total = st.mass.sum(axis=1)
    sc = S.load(SMALL_SCENE)
    expected = sc.fluid.rho_mean * np.prod(sc.box)
    assert np.abs(total - expected).max() <= 1e-12 * expected
    assert np.all(st.mass > 0)


def test_endpoints_are_stationary(small_path):
    """A (uniform vapor on the lattice) is stationary to round-off.  B (relaxed droplet)
    stops at the floor of the flow at fixed positions (spurious currents and slow
    grid-scale drift, DESIGN.md §3 (vi)): its residual relative to the initial rate of
    the tanh droplet is reported and must be below 3e-3."""
    st = small_path["state"]
    assert st.converged
    assert st.residual_A < 1e-10
    assert st.residual_B < 3e-3


def test_shape_of_the_path(small_path):
    """H rises to a single maximum at the transition state and falls; max|v_I| is below
    5 % of its largest value at both ends and at the transition state, and clearly
    non-zero in between, once on each side (the two bumps of seed Fig. 4).  The flow
    goes toward the growing droplet on both sides: at every interior image but the
    saddle, more than 90 % of sum_j |P_j . r^_j| (radial from the droplet centre) is
    inward (measured 97-100 %)."""
    st = small_path["state"]
    H, v, k = st.energy, st.vmax, st.saddle_index
    assert 0 < k < len(H) - 1
    assert st.converged and st.residual < S.load(SMALL_SCENE).path.tol
    assert st.barrier == pytest.approx(H[k] - H[0])
    assert st.barrier > 0
    # monotone on each side, up to 1e-6 of the barrier
    tol = 1e-6 * st.barrier
    assert np.all(np.diff(H[: k + 1]) > -tol) and np.all(np.diff(H[k:]) < tol)
    vmax = v.max()
    for i in (0, k, len(v) - 1):
        assert v[i] < 0.05 * vmax, (i, v[i], vmax)
    assert v[1:k].max() > 0.3 * vmax and v[k + 1 : -1].max() > 0.3 * vmax
    dx = st.positions - 0.5 * np.asarray(S.load(SMALL_SCENE).box)
    er = dx / np.maximum(np.linalg.norm(dx, axis=1), 1e-12)[:, None]
    for i in range(1, len(H) - 1):
        if i != k:
            pr = np.sum(st.momentum[i] * er, axis=1)
            assert np.sum(-pr[pr < 0]) > 0.9 * np.sum(np.abs(pr)), i


def test_path_file_contract(small_path):
    """Every name and shape of DESIGN.md §6 is in the file, and the values that can be
    recomputed from the file alone agree: barrier = H_TS - H_A from images/energy with
    the transition state the highest interior image = saddle_index (1e-14), kinetic =
    sum |P|^2/2m (1e-13), positions = the 40 x 40 lattice of spacing 0.5 (exact), and
    the file holds the run's arrays (exact).  (tests/test_pathfile.py checks every
    attribute and dataset by value on the tiny scene.)"""
    st = small_path["state"]
    assert st.converged
    K, N = st.mass.shape
    with h5py.File(small_path["file"], "r") as f:
        E = f["images/energy"][...]
        k = int(np.argmax(E[1:-1])) + 1
        assert int(f.attrs["saddle_index"]) == k == st.saddle_index
        assert float(f.attrs["barrier"]) == pytest.approx(E[k] - E[0], rel=1e-14)
        M, P = f["images/mass"][...], f["images/momentum"][...]
        np.testing.assert_allclose(f["images/kinetic"][...], 0.5 * np.sum(np.sum(P * P, axis=2) / M, axis=1),
                                   rtol=1e-13, atol=1e-300)
        assert np.array_equal(M, st.mass) and np.array_equal(E, st.energy)
        a = (np.arange(40) + 0.5) * 0.5
        gx, gy = np.meshgrid(a, a, indexing="ij")
        assert np.array_equal(f["particles/positions"][...], np.stack([gx.ravel(), gy.ravel()], axis=1))
        for a in ("barrier", "converged", "scene"):
            assert a in f.attrs
        assert f.attrs["scene"] == open(SMALL_SCENE).read()
        for d in ("energy", "free_energy", "kinetic", "vmax"):
            assert f[f"images/{d}"].shape == (K,)
        assert f["images/mass"].shape == (K, N)
        assert f["images/momentum"].shape == (K, N, 2)
        assert f["particles/positions"].shape == (N, 2)
        n = len(f["history/residual"])
        assert n == st.iteration and n > 0
        for d in ("barrier", "wall_time"):
            assert f[f"history/{d}"].shape == (n,)
        np.testing.assert_allclose(f["images/energy"][...],
                                   f["images/free_energy"][...] + f["images/kinetic"][...], rtol=1e-13)
        assert np.all(np.diff(f["history/wall_time"][...]) >= 0)


def test_resume_continues_the_same_iteration(small_setup, tmp_path):
    """Stopping after 40 iterations and resuming gives bitwise the same path as an
    uninterrupted run of the same length (the iteration is deterministic and the
    checkpoint holds the whole state)."""
    sc = S.load(SMALL_SCENE)
    su = small_setup
    a = tmp_path / "a.h5"
    b = tmp_path / "b.h5"
    driver.run_path(sc, str(a), quiet=True, max_iter=40, su=su)
    mid = pathfile.read(a)
    assert not mid.converged and mid.iteration == 40
    ra = driver.run_path(sc, str(a), resume=True, quiet=True, max_iter=70, su=su)
    rb = driver.run_path(sc, str(b), quiet=True, max_iter=70, su=su)
    assert ra.iteration == rb.iteration == 70
    np.testing.assert_array_equal(ra.mass, rb.mass)
    assert ra.barrier == rb.barrier
    assert len(ra.history["residual"]) == 70


def test_resume_refuses_another_scene(small_setup, tmp_path):
    sc = S.load(SMALL_SCENE)
    a = tmp_path / "a.h5"
    driver.run_path(sc, str(a), quiet=True, max_iter=2, su=small_setup)
    other = S.parse(sc.source.replace("images = 20", "images = 21"))
    with pytest.raises(ValueError, match="different scene"):
        driver.run_path(other, str(a), resume=True, quiet=True, su=small_setup)


def test_blowup_stops_and_keeps_last_good_state(small_setup, tmp_path):
    """A pseudo-time step far above the stability limit makes the iteration blow up;
    the driver stops with a message naming path.dt and keeps the last checkpoint."""
    sc = S.load(SMALL_SCENE)
    sc.path.dt = 3.0
    sc.path.relax_dt = 0.1
    sc.path.checkpoint_every = 1
    out = tmp_path / "boom.h5"
    with pytest.raises(driver.PathDiverged, match="path.dt"):
        driver.run_path(sc, str(out), quiet=True, max_iter=200, su=small_setup)
    kept = pathfile.read(out)
    assert np.all(np.isfinite(kept.mass)) and np.all(kept.mass > 0)
    assert not kept.converged


def test_cli_path_and_errors(tmp_path):
    """`python -m pyworkflow path` exits 0 with a file, 1 with a message naming the bad
    key of a broken scene."""
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    bad = tmp_path / "bad.toml"
    bad.write_text(open(SMALL_SCENE).read().replace("rho_mean = 1.23", "rho_mean = 5.0"))
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "path", str(bad), "-o", str(tmp_path / "x.h5")],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 1 and "fluid.rho_mean" in r.stderr
    out = tmp_path / "short.h5"
    r = subprocess.run([sys.executable, "-m", "pyworkflow", "path", SMALL_SCENE, "-o", str(out),
                        "--max-iter", "3", "--quiet"], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2, r.stderr  # ran, not converged after 3 iterations
    assert "barrier" in r.stdout and pathfile.read(out).iteration == 3


def test_doubling_the_images_keeps_the_barrier(small_path, small_setup, tmp_path):
    """10 and 20 images give the same barrier within 0.5 %: the climbing image sits on
    the saddle whatever the resolution of the string (measured: 0.02 %; 40 images in
    analysis/study_string_variants.py differ by 0.01 %)."""
    sc = S.parse(open(SMALL_SCENE).read().replace("images = 20", "images = 10"))
    st10 = driver.run_path(sc, str(tmp_path / "k10.h5"), quiet=True, su=small_setup)
    st20 = small_path["state"]
    assert st10.converged and st20.converged
    assert abs(st10.barrier - st20.barrier) < 5e-3 * st20.barrier
