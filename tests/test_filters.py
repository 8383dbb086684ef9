"""The grid-scale mass-rate filter (pyworkflow.fixedpos.filters) and the density-ratio-10 droplet
endpoint (issue 9, part 3).

Without the filter the relaxed ratio-10 droplet is a saddle of the discrete F_h along
grid-scale mass patterns in its interface (negative SPH pressure p - kappa|grad rho|^2/2
there) and the downhill flow drifts along them: measured, |b|/|b_0| reaches 3.7e-3 at
step 1,120, then grows (1.3e-2 at 2,000) while the grid-scale mass amplitude grows from
1.3e-4 to 5e-2 and a mass turns negative at step 2,259 (relax_dt 0.05).  With the filter
the same flow relaxes monotonically: 8.2e-4 at 2,000 steps, 2.4e-4 at 3,000, 5.1e-5 at
6,000, 1.4e-6 at 20,000, with the grid-scale amplitude unchanged.  (Numbers for the cut
Gaussian of 0.1; with the tapered default kernel the unfiltered residual bottoms out at
3.3e-3 and is back at 5.2e-3 by step 2,000.)  Stated tolerance of
the test: |b|/|b_0| <= 1e-3 after 2,000 filtered steps and still decreasing, the
grid-scale part of the masses unchanged to 1 %; the unfiltered flow's grid-scale part
grows by more than 10x over the same steps.  ~30 s with LAMMPS."""

from __future__ import annotations

import os

import numpy as np
import pytest

from pyworkflow.fixedpos.filters import GridScaleFilter, filtered_flow
from pyworkflow.physics.lattice import square_lattice

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_filter_removes_grid_scale_modes_and_keeps_smooth_fields_and_mass():
    box, h = (10.0, 8.0), 0.5
    x = square_lattice(box, h)
    f = GridScaleFilter(x, box, h)
    i = np.rint(x / h - 0.5).astype(int)
    checker = (-1.0) ** (i[:, 0] + i[:, 1])
    stripes = (-1.0) ** i[:, 0]
    smooth = 1.0 + np.cos(2 * np.pi * x[:, 0] / 10.0) * np.sin(4 * np.pi * x[:, 1] / 8.0)
    assert np.abs(f(checker)).max() < 1e-12 and np.abs(f(stripes)).max() < 1e-12
    assert np.allclose(f(smooth), smooth, atol=1e-12)
    rng = np.random.default_rng(0)
    r = rng.standard_normal((3, len(x)))
    fr = f(r)
    assert np.allclose(fr.sum(axis=1), r.sum(axis=1))  # total mass rate kept
    assert np.allclose(f(fr), fr)  # a projection
    assert np.allclose(f.grid_part(r) + fr, r)
    # 3D lattice, and refusals
    x3 = square_lattice((3.0, 2.0, 2.5), 0.5)
    f3 = GridScaleFilter(x3, (3.0, 2.0, 2.5), 0.5)
    i3 = np.rint(x3 / 0.5 - 0.5).astype(int)
    assert np.abs(f3((-1.0) ** i3.sum(axis=1))).max() < 1e-12
    with pytest.raises(ValueError, match="square / simple cubic"):
        GridScaleFilter(x[:-1], box, h)
    with pytest.raises(ValueError, match="cut"):
        GridScaleFilter(x, box, h, cut=0.0)


def _relax(flow, m, dt, steps, filt, scale=None):
    M, P = m[None].copy(), np.zeros((1, len(m), flow.g.dim))
    b = []
    for _ in range(steps + 1):
        fr = flow.forces(M, P)
        bm, bP = flow.rates(M, P, fr, [1.0])
        b.append(float(flow.norm(bm, bP)[0]))
        M2 = M + dt * bm
        if np.any(M2 <= 0):
            break
        M, P = M2, P + dt * bP
    g = filt.grid_part(M[0])
    return np.array(b) / (scale or b[0]), float(np.sqrt(np.mean(g * g)))


def test_ratio10_droplet_is_stationary_with_the_filter():
    from pyworkflow.path import driver, endpoints
    from pyworkflow.config import scene as S

    # the flow of 0.2 where the drift was measured: the particle force F^C and the plain
    # F_h (no grid-scale mass penalty); the defaults of 0.3 do not drift (test below)
    text = open(os.path.join(ROOT, "inputs", "scenes", "droplet-2d-ratio10.toml")).read()
    text = text.replace("[particles]\n", "[particles]\nstabilize = 0\n")
    sc = S.parse(text.replace("[path]\n", '[path]\nforce = "particle"\n'))
    su = driver.setup(sc)
    try:
        g = su.geometry
        filt = GridScaleFilter(g.positions, sc.box, sc.particles.spacing)
        m0, _ = endpoints.KINDS["droplet"].initial(sc, g)
        a0 = float(np.sqrt(np.mean(filt.grid_part(m0) ** 2)))
        b_f, a_f = _relax(filtered_flow(su.flow, filt), m0, 0.05, 2000, filt)
        b_u, a_u = _relax(su.flow, m0, 0.05, 2000, filt)
    finally:
        su.close()
    assert len(b_f) == 2001 and b_f[-1] <= 1e-3
    assert b_f[-1] < b_f[-500] < b_f[-1000]  # still decreasing, no drift
    assert abs(a_f / a0 - 1) < 0.01
    assert a_u > 10 * a0  # without the filter the grid-scale masses grow
    assert b_u[-1] > 1.3 * b_u.min()  # and its residual has turned up (tapered: 1.57x)


def test_ratio10_droplet_is_stationary_with_the_defaults():
    """Issue 9: the ratio-10 droplet with the default method (chemical-potential force,
    grid-scale mass penalty "auto") and no hand-tuned key is a true stationary point:
    its endpoint B, the minimum of F_h over the masses (found by L-BFGS in <= 500
    evaluations with the "auto" penalty), has a flow residual <= 1e-6 of
    the initial rate (the default path.relax_tol), and 2,000 explicit flow steps from it
    (t = 100) keep the residual below 1e-5 of the initial rate and the grid-scale
    masses within 1 % (without the penalty and with the particle force of 0.2 they
    grow 10x in the same time: the test above).  Tolerances: the minimization stops at
    1e-6; an unstable mode would grow by e^(0.04 t) ~ 50x over t = 100."""
    from pyworkflow.path import driver, endpoints
    from pyworkflow.config import scene as S

    sc = S.load(os.path.join(ROOT, "inputs", "scenes", "droplet-2d-ratio10.toml"))
    assert sc.path.dt == "auto" and sc.path.relax_dt == "auto" and sc.path.tol == 1e-3  # defaults
    su = driver.setup(sc)
    try:
        g = su.geometry
        filt = GridScaleFilter(g.positions, sc.box, sc.particles.spacing)
        out = driver.relax_endpoints_at(su, quiet=True)
        B = out["B"]
        assert B["info"]["stop"] == "tolerance" and B["info"]["residual"] <= 1e-6
        # ... as the minimum of F_h with the "auto" penalty (not raised, not the flow):
        # measured 64 evaluations
        from pyworkflow.physics.stabilize import auto_penalty

        assert B["info"]["stabilize"] == pytest.approx(auto_penalty(sc), rel=1e-12)
        assert B["info"]["iterations"] <= 500
        m0, _ = endpoints.KINDS["droplet"].initial(sc, g)
        r0 = endpoints.initial_rate(su.flow, m0, np.zeros((len(m0), 2)))
        a0 = float(np.sqrt(np.mean(filt.grid_part(B["m"]) ** 2)))
        b, a = _relax(su.flow, B["m"], 0.05, 2000, filt, scale=r0)
    finally:
        su.close()
    assert b.max() <= 1e-5, b.max()
    assert abs(a / a0 - 1) < 0.01, (a, a0)
