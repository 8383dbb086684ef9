"""The array engine (pyworkflow.arrays, issue 24) against the LAMMPS engines.

Reference: :class:`pyworkflow.lammps.engine.MultiImageEngine` (the ``sph/korteweg`` pair
style, tested against finite differences and the per-image engine elsewhere).  Both
engines see the same pairs (the array engine takes them from the LAMMPS neighbor list
at set-up; checked here against an independent cKDTree search).  Every image's F_h,
F^C, -R v and mu agree to 1e-12 relative to the largest entry of the LAMMPS array: the
two sum the same ~40-200 pair terms per atom in different orders (segment sums against
the style's i-then-j accumulation, XLA's pairwise reductions against a running sum),
and autodiff forms the force from the same kernel derivatives in another grouping, so
they differ by round-off, measured ~1e-15; a missing term, a wrong sign or a
transposed factor misses by O(1e-3 .. 1).  Images differ (random masses around a
droplet and random momenta), so that a mix-up of images would show.

A whole path: with the explicit steppers (string and endpoints) the path of the array
engine equals the LAMMPS one in iterations and barrier to 1e-10 (measured 1.6e-13).  With
the default steppers (Anderson, L-BFGS endpoint) the iteration counts agree too, but the
minimizer amplifies the round-off (endpoint B's masses are fixed only to ~sqrt(eps) by
its energy: measured 4e-9 in the barrier), so that comparison is not an equality test.
"""

from __future__ import annotations

import numpy as np
import pytest

from pyworkflow.arrays.engine import ArrayEngine, make_engine, resolve_device
from pyworkflow.arrays.pairs import from_kdtree
from pyworkflow.config.scene import Shear
from pyworkflow.errors import SceneError
from pyworkflow.lammps.engine import MultiImageEngine
from pyworkflow.lammps.session import PairSettings
from pyworkflow.physics.lattice import square_lattice

from conftest import tiny_scene

TOL = 1e-12
BOX2, BOX3 = (10.0, 10.0), (4.0, 4.0, 4.0)


def _states(box, x, K, seed, lo=1.0, hi=2.6):
    """K images: masses of a droplet profile (density lo .. hi) times random factors,
    random momenta (|v| ~ 0.3)."""
    rng = np.random.default_rng(seed)
    n, d = x.shape
    vol = np.prod(box) / n
    r = np.linalg.norm(x - 0.5 * np.asarray(box), axis=1)
    rho = lo + 0.5 * (hi - lo) * (1.0 - np.tanh(r - 0.3 * min(box)))
    M = (rho * vol)[None] * rng.uniform(0.85, 1.15, (K, n))
    P = 0.3 * M[:, :, None] * rng.standard_normal((K, n, d))
    return M, P


def _pair(**kw):
    base = dict(sigma=0.6, kappa=1.0, fe=("doublewell", 0.5, 1.0, 3.0), cutoff=1.8,
                eta=(3.0, 3.0), split=True, kernel="tapered", stabilize=0.16)
    base.update(kw)
    return PairSettings(**base)


def _close(a, b, name):
    x, y = getattr(a, name), getattr(b, name)
    if x is None:
        assert y is None, name
        return 0.0
    scale = np.abs(x).max()
    if scale == 0:  # (friction without eta)
        assert not np.any(y), name
        return 0.0
    err = np.abs(np.asarray(x) - np.asarray(y)).max() / scale
    assert err <= TOL, (name, err)
    return err


def _compare(box, pair, forcing=None, K=4, seed=3, spacing=0.5, eps=None, jitter=0.0, **states):
    x = square_lattice(box, spacing)
    if jitter:  # off the lattice: atoms with different numbers of pairs
        x = np.mod(x + jitter * np.random.default_rng(seed).standard_normal(x.shape), box)
    M, P = _states(box, x, K, seed, **states)
    ref = MultiImageEngine(box, x, pair, forcing=forcing, images=K)
    arr = ArrayEngine(box, x, pair, forcing=forcing, device="cpu")
    try:
        if eps is not None:
            ref.set_stabilize(eps)
            arr.set_stabilize(eps)
        assert arr.stabilize == ref.stabilize
        a = ref.evaluate_images(M, P, want_mu=True)
        b = arr.evaluate_images(M, P, want_mu=True)
    finally:
        ref.close()
        arr.close()
    errs = {k: _close(a, b, k) for k in ("free_energy", "fc", "ff", "mu", "external", "fext")}
    assert np.abs(a.fc[1] - a.fc[0]).max() > 1e-3 * np.abs(a.fc).max()  # images differ
    assert arr.calls == K
    return a, b, errs


CASES_2D = {
    "tapered-penalty-friction": _pair(),
    "tapered-no-penalty": _pair(stabilize=0.0),
    "gaussian-unequal-eta-pb": _pair(kernel="gaussian", eta=(1.0, 5.0), pb=0.3, stabilize=0.05),
    "no-friction": _pair(eta=None),
    "vdw-etarho": _pair(fe=("vdw", 1.0, 1.0, 0.25), eta=(2.0, 4.0), etarho=(0.5, 2.5)),
}


@pytest.mark.parametrize("case", sorted(CASES_2D))
def test_array_engine_equals_lammps_2d(case):
    a, b, _ = _compare(BOX2, CASES_2D[case])
    if CASES_2D[case].eta is None:
        assert not np.any(b.ff)
    else:
        assert np.abs(a.ff).max() > 0.1 * np.abs(a.fc).max()  # friction is not negligible


def test_array_engine_equals_lammps_3d():
    """512 particles in a 4^3 box (~100 pairs per atom), penalty and unequal viscosities."""
    _compare(BOX3, _pair(eta=(2.0, 6.0), stabilize=0.3), K=3, seed=5)


def test_array_engine_equals_lammps_off_the_lattice():
    """Positions off the lattice (2D and 3D): the atoms' numbers of pairs differ, so that
    the engine's slot table has empty slots (zero kernel values), and the numbers still
    equal LAMMPS's."""
    for box in (BOX2, BOX3):
        _compare(box, _pair(eta=(2.0, 6.0)), K=2, seed=4, jitter=0.08)
        x = square_lattice(box, 0.5)  # the positions of _compare, their pairs counted
        x = np.mod(x + 0.08 * np.random.default_rng(4).standard_normal(x.shape), box)
        kd = from_kdtree(box, x, 1.8)
        count = np.bincount(np.concatenate([kd.i, kd.j]), minlength=len(x))
        assert count.min() < count.max()


def test_array_engine_penalty_changed_after_setup():
    """set_stabilize reaches the next evaluation, as the pair style's extract pointer."""
    _, _, e0 = _compare(BOX2, _pair(), eps=0.0)
    _, _, e1 = _compare(BOX2, _pair(stabilize=0.0), eps=0.4)
    assert max(e0.values()) <= TOL and max(e1.values()) <= TOL


def test_array_engine_equals_lammps_with_shear_forcing():
    a, b, _ = _compare(BOX2, _pair(), forcing=Shear(c=0.05, nx=2, eps1=1.5, eps2=1.0))
    assert np.abs(a.fext).max() > 0 and np.array_equal(a.phi, b.phi)


def test_pairs_from_lammps_equal_kdtree_pairs():
    """The set of pairs (i, j, x_i - x_j) read from the LAMMPS neighbor list equals an
    independent minimum-image search with the same cutoff (2D hex-free square lattice
    and 3D)."""
    for box in (BOX2, BOX3):
        x = square_lattice(box, 0.5)
        x = x + 0.05 * np.random.default_rng(1).standard_normal(x.shape)  # off the lattice
        x = np.mod(x, box)
        eng = ArrayEngine(box, x, _pair(), device="cpu")
        kd = from_kdtree(box, x, 1.8)
        A, B = eng.pairs.canonical(), kd.canonical()
        assert len(A[0]) == len(B[0]) > 15 * len(x)
        assert np.array_equal(A[0], B[0]) and np.array_equal(A[1], B[1])
        assert np.abs(A[2] - B[2]).max() < 1e-13


def test_array_engine_is_deterministic():
    """The same input gives the same bits, call after call and engine after engine (CPU)."""
    x = square_lattice(BOX2, 0.5)
    M, P = _states(BOX2, x, 3, 7)
    e1 = ArrayEngine(BOX2, x, _pair(), device="cpu")
    e2 = ArrayEngine(BOX2, x, _pair(), device="cpu")
    r = [e1.evaluate_images(M, P, True), e1.evaluate_images(M, P, True),
         e2.evaluate_images(M, P, True)]
    for k in ("free_energy", "fc", "ff", "mu"):
        assert np.array_equal(getattr(r[0], k), getattr(r[1], k)), k
        assert np.array_equal(getattr(r[0], k), getattr(r[2], k)), k


@pytest.mark.parametrize("large", [False, True])
def test_an_image_does_not_depend_on_the_images_beside_it(large, monkeypatch):
    """On the CPU an image's bits do not depend on how many images its call holds nor on
    its place among them (the images go through one compiled loop, a chunk of them per
    step): what makes the path under mpirun, whose ranks evaluate blocks of other sizes,
    the serial one bit for bit.  ``large``: the chunks of the systems above
    CHUNK_ATOMS (several images per step, the last chunk padded), here on a small one;
    they equal LAMMPS too."""
    from pyworkflow.arrays import engine as E

    if large:
        monkeypatch.setattr(E, "CHUNK_ATOMS", 0)
    x = square_lattice(BOX2, 0.5)
    M, P = _states(BOX2, x, 6, 9)
    eng = ArrayEngine(BOX2, x, _pair(), device="cpu")
    assert eng._chunk == (E.CHUNK_LARGE if large else E.CHUNK_SMALL)
    ref = eng.evaluate_images(M, P, True)
    for lo, hi in ((0, 1), (5, 6), (1, 4), (2, 6)):
        r = eng.evaluate_images(M[lo:hi], P[lo:hi], True)
        for k in ("free_energy", "fc", "ff", "mu"):
            assert np.array_equal(getattr(r, k), getattr(ref, k)[lo:hi]), (k, lo, hi)
    if large:
        lmp = MultiImageEngine(BOX2, x, _pair(), images=6)
        try:
            a = lmp.evaluate_images(M, P, True)
        finally:
            lmp.close()
        for k in ("free_energy", "fc", "ff", "mu"):
            _close(a, ref, k)


@pytest.mark.parametrize("case", sorted(CASES_2D))
def test_half_list_image_function_equals_the_engine(case):
    """pyworkflow.arrays.model.image_function (one image on the half list with segment
    sums: the minimum action method's drift) equals the engine's batch (the slot table
    of the full list), which equals LAMMPS: every image's F_h, F^C, -R v and mu to 1e-12,
    in 2D (every pair case) and 3D."""
    import jax
    import jax.numpy as jnp

    from pyworkflow.arrays import model

    for box in (BOX2, BOX3) if case == "tapered-penalty-friction" else (BOX2,):
        x = square_lattice(box, 0.5)
        M, P = _states(box, x, 2, 13)
        eng = ArrayEngine(box, x, CASES_2D[case], masses=M[0], device="cpu")
        fr = eng.evaluate_images(M, P, want_mu=True)
        one = jax.jit(model.image_function(eng.physics, eng.n))
        for k in range(2):
            F, fc, ff, mu, _ = (np.asarray(a) for a in one(jnp.asarray(M[k]), jnp.asarray(P[k]),
                                                           *eng._geom, eng.stabilize))
            assert abs(F - fr.free_energy[k]) <= TOL * abs(F)
            for a, b in ((fc, fr.fc[k]), (ff, fr.ff[k]), (mu, fr.mu[k])):
                assert np.abs(a - b).max() <= TOL * max(np.abs(b).max(), 1e-300)


def test_device_choice_falls_back_to_cpu_with_one_notice():
    """path.device = "gpu" (or "auto") without a visible GPU: the CPU and one notice line
    naming the key; "cpu": no notice.  With a GPU visible: no notice."""
    import jax

    try:
        has_gpu = bool(jax.devices("gpu"))
    except RuntimeError:
        has_gpu = False
    x = square_lattice(BOX2, 0.5)
    for choice in ("gpu", "auto", "cpu"):
        notes = []
        eng = ArrayEngine(BOX2, x, _pair(), device=choice, notice=notes.append)
        if has_gpu and choice != "cpu":
            assert notes == [] and eng.device.platform == "gpu"
        else:
            assert eng.device.platform == "cpu"
            if choice == "cpu":
                assert notes == []
            else:
                assert len(notes) == 1 and "\n" not in notes[0]
                assert f'path.device = "{choice}"' in notes[0] and "CPU" in notes[0]
    with pytest.raises(ValueError, match="tpu"):
        resolve_device("tpu")


def test_scene_keys_engine_and_device(capsys):
    """path.engine = "array" makes the array engine (no branching by the caller); a bad
    path.device is a scene error naming the key; check prints the device."""
    from pyworkflow import cli

    sc = tiny_scene(engine='"array"', device='"cpu"')
    x = square_lattice(sc.box, sc.particles.spacing)
    eng = make_engine(sc, x)
    assert isinstance(eng, ArrayEngine) and eng.local is eng and eng.n == len(x)
    assert type(make_engine(tiny_scene(), x)) is MultiImageEngine  # the default is unchanged
    with pytest.raises(SceneError, match="path.device"):
        tiny_scene(engine='"array"', device='"tpu"')


def test_check_prints_the_array_device(tmp_path, capsys):
    from conftest import TINY_SCENE
    from pyworkflow import cli

    p = tmp_path / "s.toml"
    p.write_text(TINY_SCENE.rstrip("\n") + '\nengine = "array"\ndevice = "auto"\n')
    assert cli.main(["check", str(p)]) == 0
    out = capsys.readouterr().out
    line = [s for s in out.splitlines() if s.startswith("engine: array engine on ")]
    assert len(line) == 1, out


def test_array_engine_refuses_noise():
    with pytest.raises(ValueError, match="no noise"):
        ArrayEngine(BOX2, square_lattice(BOX2, 0.5), _pair(kT=0.1), device="cpu")


def test_path_with_array_engine_equals_lammps_path(tmp_path):
    """The tiny scene's path with the explicit steppers: the array engine's equals the
    LAMMPS multi-image engine's in iterations and barrier (1e-10), images (1e-10)."""
    from pyworkflow.path import driver

    keys = dict(stepper='"explicit"', relax_stepper='"explicit"')
    res = {}
    for engine in ("multi-image", "array"):
        sc = tiny_scene(engine=f'"{engine}"', device='"cpu"', **keys)
        su = driver.setup(sc)
        try:
            res[engine] = (type(su.engine).__name__,
                           driver.run_path(sc, str(tmp_path / f"{engine}.h5"), quiet=True, su=su))
        finally:
            su.close()
    (ta, a), (tb, b) = res["multi-image"], res["array"]
    assert (ta, tb) == ("MultiImageEngine", "ArrayEngine")
    assert a.converged and b.converged
    assert a.iteration == b.iteration
    assert abs(a.barrier - b.barrier) <= 1e-10 * abs(a.barrier)
    assert np.abs(a.mass - b.mass).max() <= 1e-10 * np.abs(a.mass).max()
    assert np.abs(a.momentum - b.momentum).max() <= 1e-10 * np.abs(a.momentum).max()


@pytest.mark.parametrize("case", ["tapered-penalty-friction", "gaussian-unequal-eta-pb",
                                  "vdw-etarho"])
def test_explicit_forces_equal_autodiff_of_the_energy(case):
    """The engine's explicit two-pass forces equal reverse-mode autodiff of F_h itself
    (pyworkflow.arrays.model.energy_function, a definition independent of the pair
    formula): F^C = -dF_h/dr and mu = dF_h/dm to 1e-12, in 2D and 3D; and the autodiff
    force itself is checked by a central difference of F_h along a random displacement."""
    import jax.numpy as jnp

    from pyworkflow.arrays import model

    pair = CASES_2D[case]
    for box in (BOX2, BOX3):
        x = square_lattice(box, 0.5)
        M, P = _states(box, x, 2, 11)
        eng = ArrayEngine(box, x, pair, masses=M[0], device="cpu")
        fr = eng.evaluate_images(M, P, want_mu=True)
        I, J, DX = eng._geom[:3]
        forces = model.autodiff_forces(eng.physics, eng.n)
        for k in range(2):
            F, fc, mu = (np.asarray(a) for a in forces(jnp.asarray(M[k]), DX, I, J, eng.stabilize))
            assert abs(F - fr.free_energy[k]) <= TOL * abs(F)
            assert np.abs(fc - fr.fc[k]).max() <= TOL * np.abs(fc).max()
            assert np.abs(mu - fr.mu[k]).max() <= TOL * np.abs(mu).max()
        # central difference of F_h(m, dx(r)) along a random displacement of the atoms
        energy = model.energy_function(eng.physics, eng.n)
        rng = np.random.default_rng(2)
        dr = rng.standard_normal(x.shape)
        Ii, Jj = np.asarray(I), np.asarray(J)
        h = 1e-5
        Fp = float(energy(jnp.asarray(M[0]), DX + h * (dr[Ii] - dr[Jj]), I, J, eng.stabilize)[0])
        Fm = float(energy(jnp.asarray(M[0]), DX - h * (dr[Ii] - dr[Jj]), I, J, eng.stabilize)[0])
        fd = -(Fp - Fm) / (2 * h)
        assert abs(fd - np.sum(fr.fc[0] * dr)) <= 1e-7 * np.abs(fr.fc[0]).sum()


def test_array_engine_refuses_densities_as_the_pair_style():
    x = square_lattice(BOX2, 0.5)
    eng = ArrayEngine(BOX2, x, CASES_2D["vdw-etarho"], masses=np.full(len(x), 0.3), device="cpu")
    M = np.full((2, len(x)), 0.3)
    M[1, 5] = 5.0  # rho ~ 5.6 > 1/b = 4 at atom 5 in image 1
    with pytest.raises(RuntimeError, match="van der Waals limit"):
        eng.evaluate_images(M, np.zeros((2, len(x), 2)))
    M[1, 5] = -30.0
    with pytest.raises(RuntimeError, match="not positive"):
        eng.evaluate_images(M, np.zeros((2, len(x), 2)))


def test_two_ranks_with_the_array_engine_give_its_serial_path(tmp_path):
    """``mpirun -np 2``: each rank evaluates its block of images with its own array engine
    (one image after the other inside the compiled call, so an image's numbers do not
    depend on the block it is in): the path file equals the serial one bit for bit."""
    import os
    import subprocess
    import sys

    from conftest import TINY_SCENE
    from pyworkflow.io import pathfile

    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_SCENE.rstrip("\n") + '\nengine = "array"\ndevice = "cpu"\n')
    env = dict(os.environ, PYTHONPATH=root)
    env.pop("PMI_SIZE", None)
    files = {}
    for np_ in (1, 2):
        out = tmp_path / f"np{np_}.h5"
        cmd = [sys.executable, "-m", "pyworkflow", "path", str(scene), "-o", str(out), "--quiet"]
        r = subprocess.run(([mpirun, "-np", "2"] if np_ == 2 else []) + cmd,
                           capture_output=True, text=True, env=env, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        files[np_] = pathfile.read(str(out))
    a, b = files[1], files[2]
    assert a.iteration == b.iteration and a.barrier == b.barrier
    for k in ("mass", "momentum", "energy"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
