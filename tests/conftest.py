"""Shared fixtures: small random SPH configurations for the pair-style tests."""

from __future__ import annotations

import os

import numpy as np
import pytest

from pyworkflow.lmpsession import PairSettings, ParticleSystem, square_lattice


def random_config(dim, n_per_side=10, spacing=0.5, jitter=0.25, seed=0):
    """Jittered lattice in a periodic box with unequal masses (ratio up to 3)."""
    box = tuple([n_per_side * spacing] * dim)
    x = square_lattice(box, spacing, jitter=jitter, rng=seed)
    rng = np.random.default_rng(seed + 100)
    m = spacing**dim * rng.uniform(1.0, 3.0, len(x))
    return box, x, m


@pytest.fixture
def make_system():
    made = []

    def _make(box, x, m, **kw):
        pair_kw = {k: kw.pop(k) for k in list(kw) if k in PairSettings.__dataclass_fields__}
        pair_kw.setdefault("sigma", 0.6)
        pair_kw.setdefault("kappa", 1.0)
        s = ParticleSystem(box, x, m, PairSettings(**pair_kw), **kw)
        made.append(s)
        return s

    yield _make
    for s in made:
        s.close()


SMALL_SCENE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           "inputs", "scenes", "droplet-2d-small.toml")


@pytest.fixture(scope="session")
def small_path(tmp_path_factory):
    """The converged path of the main-job scene (droplet-2d-small), computed once per
    session: dict(setup, state, file, wall)."""
    import time

    from pyworkflow import driver
    from pyworkflow import scene as S

    sc = S.load(SMALL_SCENE)
    su = driver.setup(sc)
    out = tmp_path_factory.mktemp("small_path") / "path.h5"
    t = time.perf_counter()
    st = driver.run_path(sc, str(out), quiet=True, su=su)
    wall = time.perf_counter() - t
    assert st.converged, f"string not converged: residual {st.residual:.2e}"
    yield {"setup": su, "state": st, "file": str(out), "wall": wall}
    su.close()
