"""Droplet shape measures (pyworkflow.physics.shapes) against analytic ellipses, and the
Freidlin-Wentzell action of a path (pyworkflow.path.action) against the exact identity of a
gradient system: along the uphill branch of a minimum energy path the action equals the
energy barrier H_TS - H_A."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pyworkflow.physics.shapes import droplet_shape


def ellipse_field(a, b, tilt_deg, centre, box=(20.0, 16.0), h=0.125, width=0.5):
    """tanh density of an ellipse (semi-axes a, b, major axis at tilt_deg from +x),
    rho_v = 1, rho_l = 3, on a periodic grid of step h."""
    box = np.asarray(box)
    nx, ny = (box / h).astype(int)
    g = np.meshgrid((np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h, indexing="ij")
    pts = np.stack([g[0].ravel(), g[1].ravel()], axis=1)
    d = pts - np.asarray(centre)
    d -= box * np.round(d / box)
    t = math.radians(tilt_deg)
    u = d[:, 0] * math.cos(t) + d[:, 1] * math.sin(t)
    v = -d[:, 0] * math.sin(t) + d[:, 1] * math.cos(t)
    r = np.sqrt((u / a) ** 2 + (v / b) ** 2)  # 1 on the ellipse
    rho = 2.0 - np.tanh((r - 1.0) * min(a, b) / width)
    return rho, pts, box, h * h


@pytest.mark.parametrize("a,b,tilt,centre", [
    (4.0, 4.0, 0.0, (10.0, 8.0)),
    (5.0, 3.0, 30.0, (10.0, 8.0)),
    (4.4, 4.0, -50.0, (1.0, 15.5)),  # across the periodic corner
    (4.12, 4.0, 45.0, (7.3, 4.1)),  # a 3 % deformation, sub-grid: still resolved
])
def test_shape_of_analytic_ellipses(a, b, tilt, centre):
    """Centre to 1e-3 (the centroid of a field sampled on a grid of step 0.125; exact
    for a centre on the grid's symmetry points, 1.8e-4 measured off them), tilt to 1 degree, aspect ratio to
    1 % of a/b - 1 + 0.2 % (the smooth indicator weighs the diffuse interface, which
    scales both axes alike), equivalent radius to 2 % of sqrt(ab)."""
    rho, pts, box, dv = ellipse_field(a, b, tilt, centre)
    s = droplet_shape(rho, pts, box, dv, 2.0)
    assert s.found
    c = np.asarray(s.centre)
    dc = c - np.asarray(centre)
    dc -= np.asarray(box) * np.round(dc / np.asarray(box))
    assert np.abs(dc).max() < 1e-3
    assert abs(s.aspect - a / b) < 0.01 * (a / b - 1) + 2e-3
    if a / b > 1.01:
        dt = (s.tilt - tilt + 90) % 180 - 90
        assert abs(dt) < 1.0, (s.tilt, tilt)
    assert abs(s.radius - math.sqrt(a * b)) < 0.02 * math.sqrt(a * b)


def test_no_droplet_is_reported_not_invented():
    rho, pts, box, dv = ellipse_field(4.0, 4.0, 0.0, (10.0, 8.0))
    s = droplet_shape(np.full_like(rho, 1.2), pts, box, dv, 2.0)
    assert not s.found and s.liquid_mass == 0.0


def test_action_of_the_gradient_path_is_its_barrier(small_path):
    """For a gradient system the minimum action path's uphill branch is the reversed
    adjoint flow and its action is exactly H_TS - H_A (the dissipation v^T R v along it
    integrates to the energy gained); the downhill branch costs nothing.  On the
    20-image converged path of the main-job scene (5 uphill segments): the general
    action (noise from the path's own rates, R^+ by CG through LAMMPS) measured 1.077
    H_TS - H_A, the identity sum v^T R v dt 0.937, the downhill action 0.7 %; both
    converge under refinement of the string (40 images: 1.052 and 0.986).  Asserted:
    within 12 % for both, downhill below 2 %.  A dropped 1/4, a sign error in the
    friction or a wrong time parametrization moves them by factors."""
    from pyworkflow.path.action import path_action

    st, su = small_path["state"], small_path["setup"]
    a = path_action(su.flow, st.mass, st.momentum, st.saddle_index)
    assert a.S_uphill == pytest.approx(st.barrier, rel=0.12)
    assert a.S_identity_uphill == pytest.approx(st.barrier, rel=0.12)
    assert 0 <= a.S_downhill < 0.02 * st.barrier
    assert np.all(a.dS >= -1e-12 * st.barrier)  # an action is never negative
    assert np.all(a.momentum_removed < 1e-10)  # the path's noise conserves momentum
