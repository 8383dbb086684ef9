"""The multi-image mode of the pair style (``images K``, issue 8 part 2) against the
per-image reference: several images at the same fixed positions in one LAMMPS run give
the forces, friction forces, chemical potentials and energies of one run per image.

Reference: :class:`pyworkflow.lammps.engine.FixedEngine` (one ``run 1`` per image, the mode
tested against finite differences in test_engine_fd.py).  The multi-image loop reuses
the pairs and kernel values of its first image and otherwise runs the same arithmetic,
so the agreement is at round-off: 1e-12 relative to the largest entry (measured 0,
bit for bit).  Images differ (random masses around a droplet, random momenta), the
capacity K is smaller than the number of images so that a call is split into full
and partial chunks, and the shear forcing is applied per image from its mass-linear
form.  A planted bug that reused image 0's masses for the ghosts, or its densities,
would miss by O(1)."""

from __future__ import annotations

import numpy as np
import pytest

from pyworkflow.path import driver
from pyworkflow.lammps.engine import FixedEngine, MultiImageEngine, pair_settings

from conftest import tiny_scene


def _states(scene, g, K, seed):
    rng = np.random.default_rng(seed)
    n, d = g.positions.shape
    r = np.linalg.norm(g.positions - 0.5 * np.asarray(scene.box), axis=1)
    base = (2.0 - np.tanh(r - 2.5)) * g.volume
    M = base[None] * rng.uniform(0.85, 1.15, (K, n))
    P = 0.3 * M[:, :, None] * rng.standard_normal((K, n, d))
    return M, P


def _compare(scene, capacity, K=5, seed=3):
    su = driver.setup(scene)
    g = su.geometry
    su.close()
    pair = pair_settings(scene)
    M, P = _states(scene, g, K, seed)
    ref = FixedEngine(scene.box, g.positions, pair, forcing=scene.shear)
    multi = MultiImageEngine(scene.box, g.positions, pair, forcing=scene.shear, images=capacity)
    try:
        a = ref.evaluate_images(M, P, want_mu=True)
        b = multi.evaluate_images(M, P, want_mu=True)
        runs = multi.calls
    finally:
        ref.close()
        multi.close()
    for name in ("fc", "ff", "mu", "free_energy", "external", "fext"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None:
            assert y is None, name
            continue
        scale = np.abs(x).max()
        assert scale > 0, name
        assert np.abs(x - y).max() <= 1e-12 * scale, (name, np.abs(x - y).max() / scale)
    # the images really differ, so that a mix-up of columns would show
    assert np.abs(a.fc[1] - a.fc[0]).max() > 1e-3 * np.abs(a.fc).max()
    return runs


def test_multi_image_equals_per_image_without_forcing():
    sc = tiny_scene()
    assert sc.shear is None
    assert _compare(sc, capacity=3) == 5  # 5 images counted, in 2 runs (3 + 2)


def test_multi_image_equals_per_image_with_shear_forcing():
    text_scene = tiny_scene()
    from pyworkflow.config.scene import Shear

    sc = text_scene
    sc.shear = Shear(c=0.05, nx=2, eps1=1.5, eps2=1.0)
    _compare(sc, capacity=4)


def test_images_keyword_is_checked():
    from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice

    x = square_lattice((4.0, 4.0), 0.5)
    m = np.full(len(x), 0.3)
    for extra, msg in (("images 0", "must be a positive integer"),
                       ("images 3", "needs 'split yes'")):
        pair = PairSettings(sigma=0.6, kappa=1.0, extra=extra)
        with pytest.raises(Exception, match=msg):
            with ParticleSystem((4.0, 4.0), x, m, pair) as s:
                s.evaluate()
    pair = PairSettings(sigma=0.6, kappa=1.0, eta=(1.0, 1.0), kT=0.01, split=True, extra="images 3")
    with pytest.raises(Exception, match="has no noise"):
        with ParticleSystem((4.0, 4.0), x, m, pair, timestep=0.01) as s:
            s.evaluate()


def test_path_with_multi_image_engine_equals_per_image_path(tiny_path, tmp_path):
    """The converged tiny path (default engine: multi-image) equals the path computed with
    one LAMMPS run per image, bit for bit: same iterations, barrier, masses, momenta."""
    from pyworkflow.lammps.engine import MultiImageEngine as MIE

    assert isinstance(tiny_path["setup"].engine, MIE)
    sc = tiny_scene(engine='"per-image"')
    su = driver.setup(sc)
    try:
        assert type(su.engine) is FixedEngine
        st = driver.run_path(sc, str(tmp_path / "per_image.h5"), quiet=True, su=su)
    finally:
        su.close()
    ref = tiny_path["state"]
    assert st.iteration == ref.iteration
    assert st.barrier == ref.barrier
    assert np.array_equal(st.mass, ref.mass) and np.array_equal(st.momentum, ref.momentum)
