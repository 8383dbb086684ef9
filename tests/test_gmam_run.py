"""``python -m pyworkflow path SCENE --method gmam`` (pyworkflow.path.gmam_run) on the tiny
scene: the string first (its own file beside the output), then rounds of the
constrained minimum action method on the array engine's drift, a checkpoint per round.

Checked: the file's method, action and time; the path ends on B's masses (the exact
end condition); the saved path satisfies the mass equation exactly (it is built from
it: to round-off) and keeps each image's total momentum; an unconverged run exits 2 and says so; --resume after one round gives the
two-round file bit for bit; bad values of the method's keys are one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

pytest.importorskip("jax")

from conftest import TINY_SCENE, cli_error  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _scene(tmp_path, extra="gmam_inner = 20"):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY_SCENE.replace("relax_tol = 3e-4", f"relax_tol = 3e-4\n{extra}"))
    return str(p)


def _run(*args):
    return subprocess.run([sys.executable, "-m", "pyworkflow", "path", *args, "--quiet"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def two_rounds(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gmam")
    sc = _scene(tmp)
    out = str(tmp / "t.h5")
    r = _run(sc, "-o", out, "--method", "gmam", "--max-iter", "2")
    return sc, out, r


def test_gmam_file_has_the_method_action_and_an_admissible_path(two_rounds):
    sc, out, r = two_rounds
    assert r.returncode == 2, r.stderr  # two rounds do not converge: exit 2
    assert "action S" in r.stdout and "converged False" in r.stdout
    assert os.path.exists(out.replace(".h5", "-string.h5"))
    with h5py.File(out.replace(".h5", "-string.h5"), "r") as f:
        assert f.attrs["method"] == "string"
        P_string = f["images/momentum"][...]
        M_B = f["images/mass"][-1]
    from pyworkflow.config import scene as S
    from pyworkflow.fixedpos.remap import Geometry

    with h5py.File(out, "r") as f:
        assert f.attrs["method"] == "gmam" and not f.attrs["converged"]
        S_ = float(f.attrs["action"])
        M_, P_, t = f["images/mass"][...], f["images/momentum"][...], f["images/time"][...]
        tau = f["mam/tau"][...]
        assert f.attrs["iteration"] == 2 and len(f["history/barrier"]) == 2
        assert f["mam"].attrs["quad"] == 3  # the segments' rule: 3 Gauss-Legendre nodes
        assert f["mam"].attrs["exact"]  # the end masses built in (400 particles: dense C^+)
        assert f["history/barrier"][-1] == S_
    assert np.isfinite(S_) and S_ > 0
    np.testing.assert_allclose(np.diff(t), tau, rtol=1e-12)
    g = Geometry.from_scene(S.load(sc))
    Pm = 0.5 * (P_[1:] + P_[:-1])
    rate = -sum((g.Q[b] @ Pm[:, :, b].T).T for b in range(2))
    mass = np.diff(M_, axis=0) - tau[:, None] * rate
    assert np.max(np.abs(mass)) < 1e-12 * np.max(np.abs(np.diff(M_, axis=0)))
    # the path ends on B's masses (the exact end condition; the augmented Lagrangian left
    # a relative gap of 9e-3 after 3 rounds of 100 on the 7-image scene, 7e-3 after 7)
    np.testing.assert_allclose(M_[-1], M_B, rtol=0, atol=1e-12 * np.max(np.abs(M_B - M_[0])) * len(M_B))
    # every image keeps the total momentum of the string's image it started from
    np.testing.assert_allclose(P_.sum(axis=1), P_string.sum(axis=1), atol=1e-10)


def test_gmam_resume_after_one_round_is_bit_for_bit(two_rounds, tmp_path):
    sc, out, _ = two_rounds
    other = str(tmp_path / "u.h5")
    assert _run(sc, "-o", other, "--method", "gmam", "--max-iter", "1").returncode == 2
    r = _run(sc, "-o", other, "--method", "gmam", "--max-iter", "2", "--resume")
    assert r.returncode == 2, r.stderr
    with h5py.File(out, "r") as a, h5py.File(other, "r") as b:
        for k in ("images/mass", "images/momentum", "images/time", "images/energy", "mam/lam"):
            assert np.array_equal(a[k][...], b[k][...]), k
        assert a.attrs["action"] == b.attrs["action"]


@pytest.mark.parametrize("extra, key", [("gmam_rounds = 0", "path.gmam_rounds"),
                                        ("gmam_tol = 2.0", "path.gmam_tol"),
                                        ("method = \"mam\"", "path.method")])
def test_gmam_keys_are_checked(tmp_path, capsys, extra, key):
    cli_error(["path", _scene(tmp_path, extra), "-o", str(tmp_path / "x.h5")], capsys, key)


def test_gmam_sigint_keeps_the_last_round_and_resumes(tmp_path):
    """SIGINT during the minimization: the run ends after the round it is in (exit 2),
    the file holds that round's checkpoint (method gmam, not converged), the message
    gives the resume command with --method gmam, and --resume continues from it."""
    import signal
    import time

    sc = _scene(tmp_path, "gmam_inner = 5")
    out = tmp_path / "s.h5"
    p = subprocess.Popen([sys.executable, "-m", "pyworkflow", "path", sc, "-o", str(out), "--method",
                          "gmam", "--max-iter", "200", "--quiet"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t = time.monotonic()
    while time.monotonic() - t < 300:
        try:
            with h5py.File(out, "r") as f:
                if f.attrs.get("method") == "gmam" and f.attrs["iteration"] >= 1:
                    break
        except (OSError, KeyError):
            pass
        assert p.poll() is None, "the run ended before its first gMAM round"
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2, err
    assert "--method gmam --resume" in err and "Traceback" not in err
    with h5py.File(out, "r") as f:
        assert f.attrs["method"] == "gmam" and not f.attrs["converged"]
        done = int(f.attrs["iteration"])
    assert 1 <= done < 200
    r = _run(sc, "-o", str(out), "--method", "gmam", "--max-iter", str(done + 1), "--resume")
    assert r.returncode == 2, r.stderr
    with h5py.File(out, "r") as f:
        assert int(f.attrs["iteration"]) == done + 1
