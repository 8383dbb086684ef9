"""The downhill and adjoint flows of images (pyworkflow.fixedpos.flow) against exact identities
and the energy law of DESIGN.md §3: both flows decrease H = F_h + sum |P|^2/(2m).

The energy law is checked with the chain rule, independent of the flow's own energy
bookkeeping: for the image state (m, P) at fixed positions,
dH/dt = sum_j (mu_j - |v_j|^2/2) dm_j/dt + v_j . dP_j/dt, v = P/m, with mu = dF_h/dm
from LAMMPS (checked against finite differences in test_engine_fd.py).  Tiny scene of
conftest.py (10 x 10 box, 400 particles, eta = 3).  Real LAMMPS.
"""

from __future__ import annotations

import numpy as np
import pytest

from pyworkflow.path import driver, endpoints
from pyworkflow.fixedpos.flow import Flow

from conftest import documented_kernel, tiny_scene


@pytest.fixture(scope="module")
def su():
    s = driver.setup(tiny_scene())
    yield s
    s.close()


def droplet_with_inflow(su, radius, amp):
    """Masses of a tanh droplet of the given radius (not relaxed) and momenta of a radial
    inflow -amp m exp(-(r - R)^2) r^ toward it: a state far from stationary, with
    |v| up to amp."""
    g = su.geometry
    m = g.sample(endpoints.droplet_field(su.scene, radius=radius))
    dx = g.positions - 0.5 * np.asarray(su.scene.box)
    r = np.linalg.norm(dx, axis=1)
    P = -(amp * m * np.exp(-((r - radius) ** 2)))[:, None] * dx / np.maximum(r, 1e-12)[:, None]
    return m, P


def test_kinetic_energy_is_sum_P2_over_2m():
    """Flow.kinetic of 3 images against the sum over particles written as a loop
    (1e-14 relative)."""
    rng = np.random.default_rng(0)
    M = rng.uniform(0.2, 1.0, (3, 50))
    P = rng.normal(0, 0.5, (3, 50, 2))
    K = Flow.kinetic(M, P)
    for k in range(3):
        ref = sum(0.5 * (P[k, i, 0] ** 2 + P[k, i, 1] ** 2) / M[k, i] for i in range(50))
        assert K[k] == pytest.approx(ref, rel=1e-14)


@pytest.fixture(scope="module")
def su_particle():
    """The tiny scene with the particle force F^C of DESIGN.md §3 (path.force)."""
    s = driver.setup(tiny_scene(force='"particle"'))
    yield s
    s.close()


def test_rate_parts_are_eq15_of_the_particle_rates(su_particle):
    """The flow's rates are eq. (15) applied to the particle dynamics, with the particle
    forces taken from a fresh LAMMPS system (not the engine) and v = P/m computed here:
    odd part = field_rate of (r_dot, P_dot) = (v, F^C), even part = field_rate of
    (0, -R v) (the remap B of the friction; field_rate itself is checked against
    analytic fields in test_remap_analytic.py).  1e-12 of each part.  Using P for v, or
    adding the friction without remapping it, is off by > 1 %."""
    from pyworkflow.lammps.session import ParticleSystem

    from pyworkflow.lammps.engine import pair_settings

    su = su_particle
    fl, g = su.flow, su.geometry
    assert not fl.chemical
    m, P = droplet_with_inflow(su, 2.2, 0.1)
    v = P / m[:, None]
    with ParticleSystem(su.scene.box, g.positions, m, pair_settings(su.scene), velocities=v) as s:
        s.evaluate()
        fc, ff, _ = s.split_forces()
    dm_odd, dP_odd, dP_even = fl.rate_parts(m[None], P[None], fl.forces(m[None], P[None]))
    ref_m, ref_P = g.field_rate(m, P, v, fc)
    zero = np.zeros_like(v)
    _, ref_E = g.field_rate(m, P, zero, ff)
    for got, ref in ((dm_odd[0], ref_m), (dP_odd[0], ref_P), (dP_even[0], ref_E)):
        assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
    assert np.abs(g.field_rate(m, P, P, fc)[0] - ref_m).max() > 1e-2 * np.abs(ref_m).max()
    assert np.abs(ff - ref_E).max() > 1e-2 * np.abs(ref_E).max()


def test_chemical_force_is_the_adjoint_of_the_mass_rate(su, su_particle):
    """path.force = "chemical" (the default): F^mu_k = m_k sum_j Q_jk mu_j with mu =
    dF_h/dm of a fresh LAMMPS system, and the exact identity that defines it: its power
    sum_k F^mu_k . v_k equals -sum_j mu_j dm_j/dt of the flow's own mass rate (1e-12 of
    either side); Q instead of Q^T (or a sign error) breaks it by O(1).  The momentum
    rate is eq. (15) with F^mu in place of F^C, the mass rate is unchanged."""
    from pyworkflow.lammps.engine import pair_settings
    from pyworkflow.lammps.session import ParticleSystem

    fl, g = su.flow, su.geometry
    assert fl.chemical
    m, P = droplet_with_inflow(su, 2.2, 0.1)
    v = P / m[:, None]
    with ParticleSystem(su.scene.box, g.positions, m, pair_settings(su.scene, split=True)) as s:
        s.evaluate()
        _, _, mu = s.split_forces()
    Fmu = np.stack([m * (Qa.T @ mu) for Qa in g.Q], axis=1)
    fr = fl.forces(m[None], P[None])
    dm_odd, dP_odd, _ = fl.rate_parts(m[None], P[None], fr)
    power = np.sum(Fmu * v)
    dF = np.sum(mu * dm_odd[0])
    assert abs(power + dF) <= 1e-12 * abs(dF) and abs(dF) > 0
    wrong = np.stack([m * (Qa @ mu) for Qa in g.Q], axis=1)
    assert abs(np.sum(wrong * v) + dF) > 0.1 * abs(dF)
    ref_m, ref_P = g.field_rate(m, P, v, Fmu)
    assert np.abs(dm_odd[0] - ref_m).max() <= 1e-12 * np.abs(ref_m).max()
    assert np.abs(dP_odd[0] - ref_P).max() <= 1e-12 * np.abs(ref_P).max()
    # the particle flow has the same mass rate and another momentum rate
    dmp, dPp, _ = su_particle.flow.rate_parts(m[None], P[None], su_particle.flow.forces(m[None], P[None]))
    assert np.abs(dmp - dm_odd).max() <= 1e-13 * np.abs(dm_odd).max()
    assert np.abs(dPp - dP_odd).max() > 1e-3 * np.abs(dP_odd).max()


def test_adjoint_flow_is_the_downhill_flow_with_reversed_momenta(su):
    """Exact identity of the two flows: the adjoint rates at (m, P) are the downhill
    rates at (m, -P) with the momentum rate reversed (r_dot = -v, P_dot = -F^C - R v
    against r_dot = v', P_dot = F^C - R v' at v' = -v; F^C does not depend on v, R v is
    odd in v).  Equal to 1e-13 of the rates.  Friction that flipped with the sign of
    the flow, or a conservative part that did not, breaks it by O(1)."""
    fl = su.flow
    m, P = droplet_with_inflow(su, 2.2, 0.1)
    M, PP = m[None], P[None]
    bm_a, bP_a = fl.rates(M, PP, fl.forces(M, PP), [-1.0])
    bm_d, bP_d = fl.rates(M, -PP, fl.forces(M, -PP), [1.0])
    assert np.abs(bm_a - bm_d).max() <= 1e-13 * np.abs(bm_a).max()
    assert np.abs(bP_a + bP_d).max() <= 1e-13 * np.abs(bP_a).max()
    # and the two flows differ (the conservative part is not zero here)
    bm_dd, bP_dd = fl.rates(M, PP, fl.forces(M, PP), [1.0])
    assert np.abs(bP_dd - bP_a).max() > 0.1 * np.abs(bP_a).max()


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["downhill", "adjoint"])
@pytest.mark.parametrize("radius, amp", [(1.8, 0.05), (2.2, 0.2)])
def test_H_decreases_at_every_step_of_both_flows(su, sign, radius, amp):
    """30 explicit Euler steps (dt = 0.1, the scene's path step) of the flow with the
    given sign from a droplet with a radial inflow.  At every step the chain-rule
    dH/dt is negative and removes at least a quarter of the particle friction's power
    v.(R v) (measured: at least 54 % over the 4 runs; the rest is the smoothing of the
    friction by the remap, B(-R v), and the mismatch of the remapped transport with
    the particle force, a discretization error that the strong friction, eta = 3,
    outweighs).
    Over the run H falls by more than 5 % of its initial distance to H of the uniform
    vapor (measured 22-73 %).  A sign error in the transport or the force, or anti-friction, makes the
    exchange of F_h and kinetic energy stop cancelling: dH/dt > 0."""
    fl, eng = su.flow, su.engine
    m, P = droplet_with_inflow(su, radius, amp)
    M, PP = m[None].copy(), P[None].copy()
    mean = np.full_like(M, M.sum() / M.size)
    H_vapor = eng.evaluate_images(mean, np.zeros_like(PP)).free_energy[0]
    H = []
    for it in range(30):
        fr = eng.evaluate_images(M, PP, want_mu=True)
        bm, bP = fl.rates(M, PP, fr, [sign])
        v = PP / M[..., None]
        dHdt = float(np.sum((fr.mu - 0.5 * np.sum(v * v, axis=-1)) * bm) + np.sum(v * bP))
        power = float(np.sum(v * fr.ff))  # v.(-R v) <= 0
        assert power < 0
        assert dHdt < 0.25 * power, (it, dHdt, power)
        H.append(fr.free_energy[0] + 0.5 * np.sum(np.sum(PP * PP, axis=-1) / M))
        M, PP = M + 0.1 * bm, PP + 0.1 * bP
    assert H[0] - H[-1] > 0.05 * (H[0] - H_vapor) > 0, (H[0], H[-1], H_vapor)


def test_vmax_is_the_largest_speed_of_the_interpolated_field(su):
    """Flow.vmax = max over the quadrature points of |sum_k P_k W| / sum_k m_k W, with
    the kernel sum done here by brute force over all particles (periodic minimum image,
    the kernel of the pair-style documentation): 1e-12 relative."""
    import math

    g, sc = su.geometry, su.scene
    m, P = droplet_with_inflow(su, 2.2, 0.1)
    sig, rc = sc.particles.sigma, sc.particles.rc
    box = np.asarray(sc.box)
    best = 0.0
    for chunk in np.array_split(g.points, 8):
        dx = chunk[:, None, :] - g.positions[None, :, :]
        dx -= box * np.round(dx / box)
        r2 = np.sum(dx * dx, axis=-1)
        W = documented_kernel(r2, sig, rc, 2)
        v = (W @ P) / (W @ m)[:, None]
        best = max(best, float(np.sqrt(np.max(np.sum(v * v, axis=1)))))
    assert su.flow.vmax(m[None], P[None])[0] == pytest.approx(best, rel=1e-12)
