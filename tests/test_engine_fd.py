"""The LAMMPS engine at fixed positions (pyworkflow.lammps.engine.FixedEngine) against
independent references: finite differences of F_h in mass and in position space, a
fresh LAMMPS system built for every state, LAMMPS's own kinetic energy (compute ke),
and the pair friction written out in numpy from the pair-style documentation, with
eta(rho) interpolated between (rho_v, eta_v), (rho_l, eta_l) and clamped below.

Small system: 12 x 12 particles at spacing 0.5 in a 6 x 6 periodic box (sigma = 0.6,
rc = 3 sigma), smooth densities 2 +- 1.2 (2 +- 1.8 in the friction test: below rho_v,
between, above rho_l) with 5 % noise, random momenta.  Real LAMMPS, one rank.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pyworkflow.lammps.engine import FixedEngine
from pyworkflow.lammps.session import PairSettings, ParticleSystem

L, H, SIGMA, KAPPA = 6.0, 0.5, 0.6, 1.0
RC = 3 * SIGMA
FE = ("doublewell", 0.5, 1.0, 3.0)
BOX = (L, L)


def lattice():
    a = (np.arange(int(round(L / H))) + 0.5) * H
    gx, gy = np.meshgrid(a, a, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


X = lattice()
N = len(X)


def state(seed, swing=1.2):
    """Masses of a smooth density 2 +- swing plus 5 % noise, random momenta (|v| ~ 0.3)."""
    r = np.random.default_rng(seed)
    rho = 2.0 + swing * np.sin(2 * np.pi * X[:, 0] / L + r.uniform(0, 6)) * np.cos(2 * np.pi * X[:, 1] / L)
    m = H * H * rho * r.uniform(0.95, 1.05, N)
    P = m[:, None] * r.normal(0, 0.3, (N, 2))
    return m, P


def pair(eta=(1.0, 4.0)):
    return PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=eta, split=True, kernel="gaussian")


@pytest.fixture(scope="module")
def engine():
    eng = FixedEngine(BOX, X, pair())
    # LAMMPS's kinetic energy 1/2 sum m v^2 of what the engine wrote; a full `run 0`
    # initializes the compute (the engine's `run 1 pre no` does not)
    eng.sys.lmp.command("compute pyw_ke all ke")
    eng.sys.evaluate()
    yield eng
    eng.close()


def fresh(m, P, eta=(1.0, 4.0), x=X):
    """(F_h, F^C, friction, mu, rho) of a new LAMMPS system at (m, v = P/m)."""
    with ParticleSystem(BOX, x, m, pair(eta), velocities=P / m[:, None]) as s:
        s.evaluate()
        fc, ff, mu = s.split_forces()
        return s.energy(), fc, ff, mu, s.density()


def test_engine_equals_a_fresh_system_after_other_states(engine):
    """Each of 4 states, evaluated after the engine has held other masses and momenta,
    gives F_h, F^C, -R v and mu equal to those of a LAMMPS system built for that state
    alone (1e-12 relative: round-off of a different summation order of the ghosts).
    Stale ghost masses (not forwarded between calls) or velocities other than P/m are
    off by O(1)."""
    for seed in range(4):
        m, P = state(seed)
        fc, ff, F, mu = engine.evaluate(m, P)
        F2, fc2, ff2, mu2, _ = fresh(m, P)
        assert abs(F - F2) <= 1e-12 * abs(F2)
        for a, b in ((fc, fc2), (ff, ff2), (mu, mu2)):
            assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
        # evaluate_images gives the same as evaluate, image by image
        fr = engine.evaluate_images(m[None], P[None], want_mu=True)
        assert np.array_equal(fr.fc[0], fc) and np.array_equal(fr.ff[0], ff)
        assert np.array_equal(fr.mu[0], mu) and fr.free_energy[0] == F


def test_kinetic_energy_lammps_sees_is_sum_P2_over_2m(engine):
    """LAMMPS's compute ke (1/2 sum m v^2 from its own rmass and v arrays) equals
    sum |P|^2/(2m) of the image (1e-13): the engine writes the masses and v = P/m.
    Writing v = P instead would give 1/2 sum m |P|^2 (masses ~0.5 here: off by ~4x)."""
    for seed in range(3):
        m, P = state(seed)
        engine.evaluate(m, P)
        ke = engine.sys.lmp.extract_compute("pyw_ke", 0, 0)
        K = 0.5 * sum(float(P[i] @ P[i]) / m[i] for i in range(N))
        assert ke == pytest.approx(K, rel=1e-13)


def test_mu_is_the_mass_derivative_of_F_h(engine):
    """mu = dF_h/dm against central differences of the engine's F_h along 3 random mass
    directions (|dm_k| ~ 5 % of m_k): the error falls as eps^2 (ratio 3.5 .. 4.5 per
    halving of eps = 4e-3, 2e-3, 1e-3; measured 3.98 .. 4.01) and is below 1e-7 of mu.dm
    at eps = 1e-3 (measured 8e-9 .. 1.6e-8; the round-off of F_h, 1e-14 of F_h, is ~1e-10 of
    the differences there, so it does not spoil the ratios)."""
    rng = np.random.default_rng(11)
    for seed in range(3):
        m, P = state(seed)
        _, _, _, mu = engine.evaluate(m, P)
        d = rng.normal(0, 1, N) * 0.05 * m
        exact = float(mu @ d)
        errs = []
        for eps in (4e-3, 2e-3, 1e-3):
            Fp = engine.evaluate(m + eps * d, P)[2]
            Fm = engine.evaluate(m - eps * d, P)[2]
            errs.append(abs((Fp - Fm) / (2 * eps) - exact) / abs(exact))
        assert errs[-1] < 1e-7, errs
        assert 3.5 < errs[0] / errs[1] < 4.5 and 3.5 < errs[1] / errs[2] < 4.5, errs


def test_conservative_force_is_minus_the_position_derivative_of_F_h(engine):
    """F^C of the engine against central differences of F_h of fresh LAMMPS systems with
    the particles moved along a random direction (|dr| ~ 0.01): -F^C.dr within 1e-5
    relative at eps = 5e-3 (measured 8e-8 .. 1e-7), error falling as eps^2 (ratio 3 .. 5
    per halving; measured 4.00)."""
    rng = np.random.default_rng(5)
    for seed in range(2):
        m, P = state(seed)
        fc = engine.evaluate(m, P)[0]
        dr = rng.normal(0, 0.01, (N, 2))
        exact = -float(np.sum(fc * dr))
        errs = []
        for eps in (1e-2, 5e-3):
            Fp = fresh(m, P, x=X + eps * dr)[0]
            Fm = fresh(m, P, x=X - eps * dr)[0]
            errs.append(abs((Fp - Fm) / (2 * eps) - exact) / abs(exact))
        assert errs[-1] < 1e-5, errs
        assert 3.0 < errs[0] / errs[1] < 5.0, errs


# -- the friction, written out ----------------------------------------------------------
def numpy_friction(m, v, eta, rho_v=1.0, rho_l=3.0, clamp=True):
    """-R v of the documentation: F_i = -sum_j c_ij eta_ij [v_ij + (d+2) e_ij (e_ij.v_ij)],
    c_ij = m_i m_j (2 W(r_ij)/sigma^2)/(rho_i rho_j), eta_ij = (eta(rho_i) + eta(rho_j))/2,
    eta(rho) linear through (rho_v, eta_v), (rho_l, eta_l), never below min(eta_v, eta_l).
    Brute force over all pairs, minimum image.  Returns (force (N, 2), rho, eta(rho))."""
    c = 1.0 / (math.pi * SIGMA**2 * (1.0 - math.exp(-(RC / SIGMA) ** 2)))
    box = np.array(BOX)
    dx = X[:, None, :] - X[None, :, :]
    dx -= box * np.round(dx / box)
    r2 = np.sum(dx * dx, axis=-1)
    W = np.where(r2 < RC * RC, c * np.exp(-r2 / SIGMA**2), 0.0)
    rho = W @ m
    e = eta[0] + (eta[1] - eta[0]) * (rho - rho_v) / (rho_l - rho_v)
    if clamp:
        e = np.maximum(e, min(eta))
    cij = m[:, None] * m[None, :] * (2 * W / SIGMA**2) / (rho[:, None] * rho[None, :])
    np.fill_diagonal(cij, 0.0)
    eij = 0.5 * (e[:, None] + e[None, :])
    vij = v[:, None, :] - v[None, :, :]
    ev = np.divide(np.sum(dx * vij, axis=-1), r2, out=np.zeros_like(r2), where=r2 > 0)
    f = -(cij * eij)[..., None] * (vij + 4.0 * ev[..., None] * dx)
    return f.sum(axis=1), rho, e


@pytest.mark.parametrize("eta", [(1.0, 4.0), (4.0, 1.0)], ids=["eta-rising", "eta-falling"])
def test_friction_is_the_documented_pair_friction_with_clamped_eta(eta):
    """-R v from the engine at v = P/m equals the numpy pair sum to 1e-12 relative, with
    SPH densities 0.58 .. 3.47 so that eta(rho) interpolates inside [rho_v, rho_l] and
    extrapolates outside: below min(eta_v, eta_l) it is clamped (11-12 % of the
    particles here).  The reference without the clamp differs by 2.5-10 %, with a
    constant eta by > 60 %, with v = P by > 34 % (each asserted > 1 %, so the comparison
    can tell them apart).  The dissipation v.(-R v) is negative."""
    eng = FixedEngine(BOX, X, pair(eta))
    try:
        for seed in range(2):
            m, P = state(seed, swing=1.8)
            v = P / m[:, None]
            ff = eng.evaluate(m, P)[1]
            ref, rho, e = numpy_friction(m, v, eta)
            assert rho.min() < 1.0 and rho.max() > 3.0
            clamped = np.mean(e == min(eta))
            assert 0.05 < clamped < 0.5, clamped
            scale = np.abs(ref).max()
            assert np.abs(ff - ref).max() <= 1e-12 * scale
            unclamped = numpy_friction(m, v, eta, clamp=False)[0]
            assert np.abs(unclamped - ref).max() > 1e-2 * scale
            flat = numpy_friction(m, v, (eta[0], eta[0]))[0]
            assert np.abs(flat - ref).max() > 1e-2 * scale
            assert np.abs(numpy_friction(m, P, eta)[0] - ref).max() > 1e-2 * scale
            assert float(np.sum(v * ff)) < 0
    finally:
        eng.close()
