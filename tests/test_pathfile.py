"""The path-file contract (DESIGN.md §6, pyworkflow.io.pathfile) by value: the file written
by a converged run of the tiny scene (conftest.py), read back with h5py, against what
the run returned and against values recomputed here from the file's own datasets:
the barrier H_TS - H_A from images/energy, the kinetic energy sum |P|^2/2m, F_h of
every image from a fresh LAMMPS system, max |v_I| by a brute-force kernel sum, the
lattice positions.  Real LAMMPS.
"""

from __future__ import annotations


import h5py
import numpy as np
import pytest

import pyworkflow
from pyworkflow.io import pathfile
from pyworkflow.lammps.session import PairSettings, ParticleSystem

from conftest import TINY_SCENE, documented_kernel

# the tiny scene's [fluid] and [particles] tables, written out
SIGMA, KAPPA, FE, RC, SPACING, BOX = 0.6, 1.0, ("doublewell", 0.5, 1.0, 3.0), 1.8, 0.5, (10.0, 10.0)
DATASETS = ("images/energy", "images/free_energy", "images/kinetic", "images/vmax", "images/mass",
            "images/momentum", "particles/positions", "history/residual", "history/barrier",
            "history/wall_time")


@pytest.fixture(scope="module")
def written(tiny_path):
    with h5py.File(tiny_path["file"], "r") as f:
        attrs = {k: f.attrs[k] for k in f.attrs}
        data = {k: f[k][...] for k in DATASETS}
    return attrs, data, tiny_path["state"]


def test_attributes_equal_what_the_run_computed(written):
    """Every attribute the run's PathState holds is in the file with its value (exact;
    floats are stored as float64): barrier, converged, scene (the TOML text), iteration,
    saddle_index, residual, residual_ref, residual_A, residual_B, method, climbing; and
    version = the package version."""
    attrs, _, st = written
    for k in ("barrier", "residual", "residual_ref", "residual_A", "residual_B"):
        assert float(attrs[k]) == getattr(st, k), k
    for k in ("iteration", "saddle_index"):
        assert int(attrs[k]) == getattr(st, k), k
    assert bool(attrs["converged"]) is True is st.converged
    assert bool(attrs["climbing"]) is True is st.climbing
    assert attrs["scene"] == TINY_SCENE == st.scene
    assert attrs["method"] == "string" == st.method
    assert attrs["update"] == "simplified" == st.update
    assert attrs["version"] == pyworkflow.__version__


def test_datasets_equal_what_the_run_computed(written):
    """Every dataset of the contract holds the run's arrays bitwise, with the shapes of
    DESIGN.md §6 (K images, N particles, I iterations)."""
    _, d, st = written
    K, N = st.mass.shape
    ref = {"images/energy": st.energy, "images/free_energy": st.free_energy,
           "images/kinetic": st.kinetic, "images/vmax": st.vmax, "images/mass": st.mass,
           "images/momentum": st.momentum, "particles/positions": st.positions,
           "history/residual": st.history["residual"], "history/barrier": st.history["barrier"],
           "history/wall_time": st.history["wall_time"]}
    shapes = {"images/mass": (K, N), "images/momentum": (K, N, 2), "particles/positions": (N, 2)}
    I = st.iteration
    for k, v in ref.items():
        want = shapes.get(k, (I,) if k.startswith("history") else (K,))
        assert d[k].shape == want, k
        assert np.array_equal(d[k], np.asarray(v, dtype=float)), k


def test_barrier_and_saddle_are_those_of_the_energies_in_the_file(written):
    """barrier = H_TS - H_A recomputed from images/energy, with the transition state the
    highest interior image = saddle_index (1e-14 relative); residual is the last entry
    of history/residual, converged means residual < tol = 1e-3, iteration = the
    length of the histories; the last iteration's barrier in history/barrier is within
    1e-4 of the final one (the file holds the state after that iteration's update,
    which moves the images by dt * b at a relative residual below 1e-3; measured
    1.1e-5)."""
    a, d, _ = written
    E = d["images/energy"]
    k = int(np.argmax(E[1:-1])) + 1
    assert int(a["saddle_index"]) == k
    assert float(a["barrier"]) == pytest.approx(E[k] - E[0], rel=1e-14)
    assert float(a["barrier"]) > 0
    assert float(a["residual"]) == d["history/residual"][-1] < 1e-3
    assert int(a["iteration"]) == len(d["history/residual"]) == len(d["history/barrier"])
    assert abs(d["history/barrier"][-1] - float(a["barrier"])) < 1e-4 * float(a["barrier"])
    assert np.all(np.diff(d["history/wall_time"]) >= 0) and d["history/wall_time"][0] > 0


def test_energies_recomputed_from_masses_and_momenta(written):
    """From the file's masses and momenta alone: images/kinetic = sum |P|^2/(2m) (1e-13),
    images/free_energy = F_h of a fresh LAMMPS system per image with the scene's pair
    parameters written out and the penalty eps of the file's pair_style attribute
    (1e-12), images/energy = F_h + kinetic (1e-13 of the
    energy), every image has the total mass rho_mean * |box| (1e-12) and positive
    masses; endpoint A (the uniform vapor, stationary on the lattice) is exactly at
    rest."""
    attrs, d, _ = written
    M, P, x = d["images/mass"], d["images/momentum"], d["particles/positions"]
    # the grid-scale mass penalty eps the run used, from the file's pair_style line
    words = str(attrs["pair_style"]).split()
    eps = float(words[words.index("stabilize") + 1])
    assert eps > 0
    for k in range(len(M)):
        K = 0.5 * np.sum(np.sum(P[k] ** 2, axis=1) / M[k])
        assert d["images/kinetic"][k] == pytest.approx(K, rel=1e-13, abs=1e-300)
        pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, cutoff=RC, stabilize=eps)
        with ParticleSystem(BOX, x, M[k], pair) as s:
            s.evaluate()
            F = s.energy()
        assert d["images/free_energy"][k] == pytest.approx(F, rel=1e-12)
        assert d["images/energy"][k] == pytest.approx(F + K, rel=1e-13)
    total = 1.38 * BOX[0] * BOX[1]
    assert np.abs(M.sum(axis=1) - total).max() < 1e-12 * total and np.all(M > 0)
    assert np.all(P[0] == 0) and d["images/kinetic"][0] == 0


def test_positions_and_vmax_recomputed(written):
    """particles/positions is the square lattice of spacing 0.5 offset by half a spacing
    (exact); images/vmax is max over the quadrature points (2 per spacing and axis, at
    cell-centred offsets) of |sum_k P_k W| / sum_k m_k W with the documented
    (tapered) kernel, by brute force over all particles (1e-12 relative; 0 for the endpoint A at
    rest)."""
    _, d, _ = written
    x = d["particles/positions"]
    a = (np.arange(20) + 0.5) * SPACING
    gx, gy = np.meshgrid(a, a, indexing="ij")
    assert np.array_equal(x, np.stack([gx.ravel(), gy.ravel()], axis=1))
    q = (np.arange(40) + 0.5) * SPACING / 2
    qx, qy = np.meshgrid(q, q, indexing="ij")
    pts = np.stack([qx.ravel(), qy.ravel()], axis=1)
    box = np.asarray(BOX)
    Ws = []
    for chunk in np.array_split(pts, 8):
        dx = chunk[:, None, :] - x[None, :, :]
        dx -= box * np.round(dx / box)
        r2 = np.sum(dx * dx, axis=-1)
        Ws.append(documented_kernel(r2, SIGMA, RC, 2))
    for k in range(len(d["images/mass"])):
        m, P = d["images/mass"][k], d["images/momentum"][k]
        vmax = max(float(np.sqrt(np.max(np.sum(((W @ P) / (W @ m)[:, None]) ** 2, axis=1)))) for W in Ws)
        assert d["images/vmax"][k] == pytest.approx(vmax, rel=1e-12, abs=1e-300), k


FIELDS = ("mass", "momentum", "positions", "energy", "free_energy", "kinetic", "vmax", "iteration",
          "converged", "barrier", "residual", "residual_ref", "saddle_index", "residual_A",
          "residual_B", "method", "climbing", "scene", "history")


def test_read_returns_the_file(written, tiny_path):
    """pathfile.read gives back every field of the contract and of --resume (exact)."""
    _, _, st = written
    back = pathfile.read(tiny_path["file"])
    for k in FIELDS:
        v, got = getattr(st, k), getattr(back, k)
        if isinstance(v, np.ndarray):
            assert np.array_equal(got, v), k
        elif k == "history":
            for h in v:
                assert np.array_equal(np.asarray(got[h]), np.asarray(v[h])), h
        else:
            assert got == v, k
