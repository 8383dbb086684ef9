"""Images over MPI ranks (``mpirun -np 2 python -m pyworkflow path``), with the mpich
wheel's mpirun and real LAMMPS: the same path file as the serial run, written once."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pyworkflow.io import pathfile
from pyworkflow.runtime.parallel import Context, block

from conftest import TINY_SCENE

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MPIRUN = os.path.join(os.path.dirname(sys.executable), "mpirun")


def test_block_split_covers_every_image_once():
    for n in range(0, 23):
        for size in range(1, 6):
            parts = [block(n, size, r) for r in range(size)]
            assert parts[0][0] == 0 and parts[-1][1] == n
            assert all(parts[r][1] == parts[r + 1][0] for r in range(size - 1))
            sizes = [hi - lo for lo, hi in parts]
            assert max(sizes) - min(sizes) <= 1


def test_serial_context_is_the_identity():
    c = Context()
    a = np.arange(12.0).reshape(3, 4)
    assert c.allgather(a, 3) is not None and np.array_equal(c.allgather(a, 3), a)
    assert c.any(False) is False and c.any(True) is True
    assert c.agree(None, False) == (None, False) and c.agree(15, True) == (15, True)


@pytest.mark.skipif(not os.path.exists(MPIRUN), reason="the mpich wheel's mpirun is missing")
def test_two_ranks_give_the_serial_path(tmp_path):
    """The interior images are split over 2 ranks (one LAMMPS instance each) and the
    endpoints relaxed side by side; every image is evaluated as in the serial run and
    the results gathered, so the path file equals the serial one bit for bit (the
    contract asks 1e-10).  Only rank 0 prints and writes."""
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_SCENE)
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("PMI_SIZE", None)
    ser, par = tmp_path / "serial.h5", tmp_path / "mpi.h5"
    r1 = subprocess.run([sys.executable, "-m", "pyworkflow", "path", str(scene), "-o", str(ser), "--quiet"],
                        capture_output=True, text=True, env=env, timeout=300)
    assert r1.returncode == 0, r1.stderr
    r2 = subprocess.run([MPIRUN, "-np", "2", sys.executable, "-m", "pyworkflow", "path", str(scene),
                         "-o", str(par), "--quiet"], capture_output=True, text=True, env=env, timeout=300)
    assert r2.returncode == 0, r2.stderr
    assert r2.stdout.count("barrier") == 1  # rank 0 alone prints
    a, b = pathfile.read(ser), pathfile.read(par)
    for k in ("mass", "momentum", "energy", "free_energy", "kinetic", "vmax"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert a.barrier == b.barrier and a.iteration == b.iteration and b.converged
    assert a.history["residual"] == b.history["residual"]
    assert a.residual_A == b.residual_A and a.residual_B == b.residual_B
    assert sorted(os.listdir(tmp_path)) == ["mpi.h5", "serial.h5", "tiny.toml"]  # no stray files


@pytest.mark.skipif(not os.path.exists(MPIRUN), reason="the mpich wheel's mpirun is missing")
def test_three_ranks_resume_a_serial_checkpoint(tmp_path):
    """A checkpoint written by a serial run continues under mpirun -np 3 (more ranks
    than some blocks have images) to the serial result."""
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_SCENE)
    env = dict(os.environ, PYTHONPATH=ROOT)
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    base = [sys.executable, "-m", "pyworkflow", "path", str(scene), "--quiet"]
    assert subprocess.run(base + ["-o", str(full)], env=env, capture_output=True, timeout=300).returncode == 0
    r = subprocess.run(base + ["-o", str(part), "--max-iter", "60"], env=env, capture_output=True, timeout=300)
    assert r.returncode == 2  # not converged yet
    r = subprocess.run([MPIRUN, "-np", "3"] + base + ["-o", str(part), "--resume"], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    a, b = pathfile.read(full), pathfile.read(part)
    np.testing.assert_array_equal(a.mass, b.mass)
    assert a.barrier == b.barrier and a.iteration == b.iteration
    shutil.rmtree(tmp_path, ignore_errors=True)


HELPER = os.path.join(ROOT, "tests", "helpers", "mpi_string.py")


def _string_run(tmp_path, np_, iters, **keys):
    out = tmp_path / f"np{np_}-{'-'.join(f'{k}{v}' for k, v in keys.items()) or 'default'}.npz"
    cmd = [sys.executable, HELPER, str(out), str(iters)] + [f"{k}={v}" for k, v in keys.items()]
    if np_ > 1:
        cmd = [MPIRUN, "-np", str(np_)] + cmd
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return np.load(out)


@pytest.mark.skipif(not os.path.exists(MPIRUN), reason="the mpich wheel's mpirun is missing")
@pytest.mark.parametrize("np_, keys", [
    (2, {}),  # Anderson, linear reparametrization, the climbing image on
    (3, {}),  # blocks of 2, 2, 1 images
    (6, {}),  # more ranks than the 5 interior images: empty blocks
    (2, {"stepper": '"explicit"', "reparam": '"cubic"', "update": '"projected"'}),
])
def test_blocks_of_images_give_the_serial_string(tmp_path, np_, keys):
    """Under mpirun each rank updates its block of images (forces, rates, tangents,
    projections, its part of the reparametrization and of Anderson's history); the
    images next to a block come from the neighbours, and the string is gathered only
    where an image is interpolated from beyond them.  On an unevenly spaced string
    (the first reparametrizations reach beyond the neighbours), with the climbing
    image on and the stepper's state written and read back halfway, 40 iterations on
    2, 3 and 6 ranks give the serial string bit for bit: every sum over entries is
    taken per image in one order (pyworkflow.runtime.native), so no rank's split changes a
    bit.  (Planted: Flow.inner by BLAS products again: the 2-rank string differs.)"""
    ser = _string_run(tmp_path, 1, 40, **keys)
    par = _string_run(tmp_path, np_, 40, **keys)
    assert int(par["size"]) == np_ and int(ser["size"]) == 1
    np.testing.assert_array_equal(ser["saddle"], par["saddle"])
    np.testing.assert_array_equal(ser["residual"], par["residual"])
    np.testing.assert_array_equal(ser["M"], par["M"])
    np.testing.assert_array_equal(ser["P"], par["P"])
    assert ser["residual"][-1] < 0.5 * ser["residual"][0]  # the string moved towards the path


@pytest.mark.skipif(not os.path.exists(MPIRUN), reason="the mpich wheel's mpirun is missing")
def test_ranks_agree_on_a_checkpoint_due_by_the_clock(tmp_path):
    """A checkpoint falls due by the clock (path.checkpoint_seconds), which each rank
    reads at its own moment; writing one gathers the string and the stepper's history
    from every rank, so the ranks must decide together (Context.agree).  With rank 1's
    clock 100,000x fast it asks for a checkpoint every 6 ms of the others' time (about
    every iteration): the run still ends at the serial path bit for bit.
    (Planted: the clock read alone on each rank: the ranks' collectives cross and the
    run hangs or dies.)"""
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_SCENE)
    env = dict(os.environ, PYTHONPATH=ROOT)
    ser, par = tmp_path / "serial.h5", tmp_path / "mpi.h5"
    r1 = subprocess.run([sys.executable, "-m", "pyworkflow", "path", str(scene), "-o", str(ser), "--quiet"],
                        capture_output=True, text=True, env=env, timeout=300)
    assert r1.returncode == 0, r1.stderr
    r2 = subprocess.run([MPIRUN, "-np", "2", sys.executable, os.path.join(ROOT, "tests", "helpers", "mpi_clock.py"),
                         "path", str(scene), "-o", str(par), "--quiet"],
                        capture_output=True, text=True, env=env, timeout=200)
    assert r2.returncode == 0, r2.stderr[-3000:]
    a, b = pathfile.read(ser), pathfile.read(par)
    np.testing.assert_array_equal(a.mass, b.mass)
    assert a.iteration == b.iteration and a.barrier == b.barrier and b.converged
