"""Shared fixtures: small random SPH configurations for the pair-style tests."""

from __future__ import annotations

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
