"""Figures of a path file (pyworkflow.report.figures) on small synthetic path files.

The path files are made with pathfile.write from a scene text (the small 2D droplet
scene with a smaller box): a tanh droplet that grows along the images, small radial
momenta, a bump in H.  No LAMMPS.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg  # noqa: E402
import numpy as np  # noqa: E402

from pyworkflow.io import pathfile
from pyworkflow.config import scene  # noqa: E402
from pyworkflow.physics.lattice import positions as lattice_positions  # noqa: E402
from pyworkflow.report.figures import build_plane, report, saddle_of, snapshot_indices  # noqa: E402

SCENE = Path(__file__).resolve().parents[1] / "inputs" / "scenes" / "droplet-2d-small.toml"


def scene_text(dim, L, images):
    text = SCENE.read_text()
    text = re.sub(r"(?m)^name = .*$", f'name = "report-test-{dim}d"', text)
    text = re.sub(r"(?m)^dimension = .*$", f"dimension = {dim}", text)
    text = re.sub(r"(?m)^box = .*$", "box = [" + ", ".join([f"{L}"] * dim) + "]", text)
    text = re.sub(r"(?m)^images = .*$", f"images = {images}", text)
    return text


def synthetic(path, dim=2, L=8.0, images=8, saddle=None, converged=True, iterations=30,
              momentum=0.02):
    text = scene_text(dim, L, images)
    sc = scene.parse(text)
    fl, pa = sc.fluid, sc.particles
    x = lattice_positions(sc.box, pa.spacing, pa.lattice)
    c = 0.5 * np.asarray(sc.box)
    dx = x - c
    r = np.sqrt(np.sum(dx * dx, axis=1))
    er = dx / np.maximum(r, 1e-12)[:, None]
    vol = pa.spacing**dim
    s = np.linspace(0.0, 1.0, images)
    M = np.empty((images, len(x)))
    P = np.empty((images, len(x), dim))
    for k, t in enumerate(s):
        R = 2.5 * t
        rho = fl.rho_v + 0.5 * (fl.rho_mean - fl.rho_v) + 0.5 * (fl.rho_l - fl.rho_v) * t * (
            1.0 - np.tanh((r - R) / fl.width))
        M[k] = rho * vol
        # inward flow toward the growing droplet, zero at both ends
        amp = momentum * np.sin(np.pi * t)
        P[k] = -(amp * M[k] * np.exp(-((r - R - 1.0) ** 2)))[:, None] * er
    H = 10.0 + 2.0 * np.sin(np.pi * s * 0.8) - 3.0 * s
    sad = int(np.argmax(H)) if saddle is None else saddle
    vmax = np.abs(momentum * np.sin(np.pi * s)) / fl.rho_v
    hist = {"residual": list(np.geomspace(1.0, 1e-3 if converged else 0.1, iterations)),
            "barrier": list(2.0 + np.exp(-np.arange(iterations) / 5.0)),
            "wall_time": list(0.1 * np.arange(1, iterations + 1))}
    st = pathfile.PathState(
        mass=M, momentum=P, positions=x, energy=H, free_energy=H - 0.01, kinetic=np.full(images, 0.01),
        vmax=vmax, iteration=iterations, converged=converged,
        barrier=float(H[sad] - H[0]), residual=hist["residual"][-1] if iterations else float("nan"),
        residual_ref=1.0, saddle_index=sad, residual_A=1e-6, residual_B=1e-6, method="string", update="projected",
        scene=text, history=hist)
    pathfile.write(path, st)
    return path


def check_pngs(files, outdir, stem):
    names = [Path(f).name for f in files]
    assert names == [f"{stem}_snapshots.png", f"{stem}_profile.png", f"{stem}_history.png"]
    for f in files:
        p = Path(f)
        assert p.parent == Path(outdir)
        assert p.exists() and p.stat().st_size > 10_000, f
        img = mpimg.imread(p)
        h, w = img.shape[:2]
        assert 400 <= h <= 3000 and 500 <= w <= 3000, (f, img.shape)
        assert img.std() > 0.01  # not a blank canvas


def test_snapshot_indices():
    assert snapshot_indices(20, 5) == [0, 2, 3, 5, 10, 14, 19]
    assert snapshot_indices(5, 2) == [0, 1, 2, 3, 4]
    for k in (8, 9, 20, 41):
        for s in (0, 1, k // 2, k - 2, k - 1):
            idx = snapshot_indices(k, s)
            assert idx == sorted(set(idx)) and idx[0] == 0 and idx[-1] == k - 1 and s in idx
            assert len(idx) == 7


def test_saddle_of(tmp_path):
    st = pathfile.read(synthetic(tmp_path / "s.h5", images=6, saddle=-1, iterations=3))
    assert saddle_of(st) == int(np.argmax(st.energy))
    st.saddle_index = 5
    assert saddle_of(st) == 5


def test_report_2d(tmp_path):
    f = synthetic(tmp_path / "run.h5", dim=2)
    out = tmp_path / "figs"
    files = report(f, out)
    check_pngs(files, out, "run")


def test_report_default_outdir_beside_file(tmp_path):
    f = synthetic(tmp_path / "ckpt.h5", dim=2, images=5, saddle=4, converged=False, iterations=0,
                  momentum=0.0)
    files = report(str(f))
    check_pngs(files, tmp_path, "ckpt")


def test_report_unconverged_saddle_at_endpoint(tmp_path):
    f = synthetic(tmp_path / "p.h5", dim=2, images=9, saddle=0, converged=False, iterations=12)
    files = report(f, tmp_path)
    check_pngs(files, tmp_path, "p")


def test_report_3d(tmp_path):
    f = synthetic(tmp_path / "p3.h5", dim=3, L=6.0, images=5)
    files = report(f, tmp_path / "o")
    check_pngs(files, tmp_path / "o", "p3")


def test_plane_fields():
    """Uniform masses give rho_I = m / spacing^d on the picture plane (2D and 3D), and
    in 2D the plane is the Geometry's quadrature grid, on which images/vmax is measured."""
    for dim, L in ((2, 8.0), (3, 6.0)):
        sc = scene.parse(scene_text(dim, L, 3))
        pa = sc.particles
        x = lattice_positions(sc.box, pa.spacing, pa.lattice)
        pl = build_plane(sc, x)
        n = int(round(L * pa.quadrature / pa.spacing))
        assert pl.shape == (n, n)
        m = np.full(len(x), 1.5 * pa.spacing**dim)
        P = np.zeros((len(x), dim))
        P[:, 0] = 0.1 * m
        rho, v = pl.fields(m, P)
        assert rho.shape == (n, n) and v.shape == (n, n, 2)
        assert np.allclose(rho, 1.5, rtol=0.02)
        assert np.allclose(v[..., 0], 0.1) and np.allclose(v[..., 1], 0.0)
        if dim == 2:
            g = pl.geometry
            assert g.grid_shape == pl.shape
            assert np.allclose(v.reshape(-1, 2), g.velocity_field(m, P))
