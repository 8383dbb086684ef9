"""Continuum consistency of ``pair_style sph/korteweg`` (real LAMMPS, no mocks).

1. Eq. (11) of the seed: the exact particle force -grad_{r_i} F_h is a consistent
   discretization of the Korteweg stress, (m_i/rho_i) (div T)(r_i), with
   div T = -rho grad(f'(rho) - kappa lap rho).  Checked on a smooth periodic density
   field under refinement of dx (sigma = 1.2 dx): observed rate 1.76 at the default
   cutoff 3 sigma (a truncation floor of ~1.1e-3 shows at the finest level), 1.92 at 4 sigma.
2. Viscosity: the friction force of shear and compression waves against the exact
   lattice sum (static, to 1e-9), and the decay rate of a sinusoidal shear wave under
   fix nve against that lattice sum (measured 3e-5, asserted 1e-3) and against the
   continuum rate eta k^2 / rho (5 %, at sigma = 1.5 dx; 1.2 dx gives 0.945 in 2D).

Units: LAMMPS ``lj`` (length, time, mass reduced).  The helpers are reused by
``analysis/study_continuum.py``, which prints the refinement tables.

Known limitation worked around here (see the report of this test's author): the
style's per-atom array ``sphk_rho`` (``atom->add_custom`` in ``settings()``) is never
grown by LAMMPS, so a run whose local+ghost atom count exceeds ``atom->nmax`` at the time
of the ``pair_style`` command (a multiple of 16384 set by the atom count) writes past
its end (heap corruption / segfault).  :func:`check_headroom` refuses such geometries.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pyworkflow.lammps.session import PairSettings, ParticleSystem  # noqa: F401
from pyworkflow.testing.reference import (  # the shared helpers (analysis/study_continuum.py)
    check_headroom, dfe, div_korteweg, eq11_case, fitted_rate, kernel_norm, korteweg_tensor,
    lattice, lattice_shear_rate, shear_wave, smooth_field,
)

A, KAPPA, RHO_V, RHO_L = 0.5, 1.0, 1.0, 3.0
FE = ("doublewell", A, RHO_V, RHO_L)
SKIN = 0.3  # ParticleSystem default


# --------------------------------------------------------------------------------------
# tests (the helpers are pyworkflow.testing.reference's; every LAMMPS call there names
# its kernel: kernel="gaussian", the kernel of the lattice sums they are compared with)


def test_korteweg_identity():
    """The reference of Eq. (11) uses div T = -rho grad(f' - kappa lap rho); check it
    against central differences of the explicit Korteweg tensor on the smooth field.

    Tolerance 1e-6 relative: central differences with h = 1e-3 err by ~h^2 |T'''|/6
    (measured 1.1e-7 relative); round-off is ~1e-16/h = 1e-13.
    """
    L, h = 10.0, 1e-3
    rng = np.random.default_rng(1)
    x = rng.uniform(0, L, (50, 2))
    div = np.zeros((len(x), 2))
    for b in range(2):  # (div T)_a = sum_b d_b T_ab
        e = np.zeros(2)
        e[b] = h
        dT = (korteweg_tensor(x + e, L) - korteweg_tensor(x - e, L)) / (2 * h)
        div += dT[:, :, b]
    ref = div_korteweg(x, L)
    assert np.abs(div - ref).max() < 1e-6 * np.abs(ref).max()


EQ11_L = 10.0
EQ11_DX = (0.5, 0.25, 0.125)


def test_eq11_convergence_default_cutoff():
    """Eq. (11): style force vs (m_i/rho_i)(div T)(r_i), default cutoff 3 sigma.

    Field rho = 1.8 + 0.3 sin(2 pi x/L) + 0.2 cos(2 pi y/L), L = 10, masses
    m_i = rho(r_i) dx^2, sigma = 1.2 dx, dx = 0.5, 0.25, 0.125 (N = 400 ... 6400).
    rho_i in the prefactor is the analytic rho(r_i): then the reference is exactly
    -m_i grad mu(r_i), the continuum limit of -dF_h/dr_i, and contains nothing computed
    by the style (the SPH rho_i differs from rho(r_i) by O(sigma^2), the same order
    as the error measured, so it would not change the rate; both are in the study).
    Measured: err = 8.4e-2, 2.4e-2, 7.3e-3 (rate 1.83, 1.69; fit 1.76).
    Asserted: err decreases monotonically, fitted rate > 1.5, finest err < 1e-2.
    Why 1.5 and not 2: the leading error is the O(sigma^2) smoothing (rate 2), but the
    truncated kernel adds a dx-independent floor of about q^2 e^{-q^2}/(1 - e^{-q^2})
    = 1.1e-3 at q = r_c/sigma = 3 (grad W of the style omits the jump of W at r_c, so
    the discrete gradient's second moment is short by that fraction), which lowers the
    slope of the last interval to ~1.7.  1.5 still rules out a first-order scheme
    (rate 1) with margin; the 4 sigma test below shows the clean rate 2.
    """
    errs = [eq11_case(EQ11_L, dx)["err"] for dx in EQ11_DX]
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:])), errs
    rate = fitted_rate(EQ11_DX, errs)
    assert rate > 1.5, (rate, errs)
    assert errs[-1] < 1e-2, errs


def test_eq11_convergence_wide_cutoff():
    """Eq. (11) with cutoff 4 sigma, where the truncation floor is 16 e^{-16} = 1.8e-6:
    the error is the pure O(sigma^2) smoothing term.

    Same field and levels as the default-cutoff test.  Measured: 8.5e-2, 2.3e-2,
    5.9e-3, fitted rate 1.92 (1.90 and 1.95 per interval; the (k sigma)^4 term still
    matters at the coarsest level, k sigma = 0.38).  Asserted: monotone, rate > 1.8
    (second order), finest err < 8e-3.
    """
    errs = [eq11_case(EQ11_L, dx, cutoff_ratio=4.0)["err"] for dx in EQ11_DX]
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:])), errs
    rate = fitted_rate(EQ11_DX, errs)
    assert rate > 1.8, (rate, errs)
    assert errs[-1] < 8e-3, errs


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("longitudinal", [False, True], ids=["transverse", "longitudinal"])
def test_friction_force_static(dim, longitudinal):
    """Friction force of a sinusoidal velocity field on the perfect lattice, one
    evaluation (no time stepping): F_i = -m Gamma v_i with Gamma the lattice sum.

    Modes v_x = U sin(k y) (shear) and v_y = U sin(k y) (compression), dx = 0.5,
    sigma = 0.6, eta = 1, U = 1e-3.  The two modes weigh the alpha and beta terms
    differently (shear: alpha + beta/(d+2); compression: alpha + 3 beta/(d+2), for
    isotropic moments), so together they pin alpha = 1, beta = d + 2; the traceless
    alpha = beta = 5/3 of sdpd/taitwater has the same shear rate but a 33 % lower
    compression rate in 3D.
    Tolerances: force against -m Gamma v within 1e-9 of max |F|, the other components
    below 1e-9 of it (round-off of sums of ~100 pair terms; measured 3e-12 and
    <= 1.1e-11); compression rate vs the continuum 2 eta k^2/rho within 5 % (measured
    ratio 1.014 in 2D, 1.016 in 3D: the longitudinal lattice sum is ~2 % high, see the
    shear-wave docstring; the shear ratio at this sigma = 1.2 dx is 0.945 / 0.963).
    """
    box = SHEAR_BOXES[dim]
    dx, sigma, U, eta = 0.5, 0.6, 1e-3, 1.0
    k = 2 * np.pi / box[1]
    x = lattice(box, dx)
    m = np.full(len(x), RHO_V * dx**dim)
    comp = 1 if longitudinal else 0
    v = np.zeros_like(x)
    v[:, comp] = U * np.sin(k * x[:, 1])
    pair = PairSettings(sigma=sigma, kappa=KAPPA, fe=FE, eta=(eta, eta), kernel="gaussian")
    with ParticleSystem(box, x, m, pair, velocities=v) as s:
        s.evaluate()
        F = s.forces()
        rho = float(s.density().mean())
    gam = lattice_shear_rate(dim, dx, sigma, 3 * sigma, k, eta, m[0], rho, longitudinal)[0]
    pred = -m[0] * gam * v[:, comp]
    scale = np.abs(pred).max()
    assert np.abs(F[:, comp] - pred).max() < 1e-9 * scale
    others = np.delete(F, comp, axis=1)
    assert np.abs(others).max() < 1e-9 * scale
    if longitudinal:
        assert abs(gam / (2 * eta * k * k / rho) - 1) < 0.05


# 2D: the 16 x 16 box of the brief; 3D: 3 x 16 x 3 (the mode is uniform in x and z, and
# the periodic lattice sum is the same as in a wide box; 16 x 16 x 4 at dx = 0.5 has
# ~26800 local+ghost atoms > nmax = 16384 and crashes, see check_headroom)
SHEAR_BOXES = {2: (16.0, 16.0), 3: (3.0, 16.0, 3.0)}


@pytest.mark.parametrize("dim", [2, 3])
def test_shear_wave_matches_lattice_sum(dim):
    """Decay of v_x = U sin(2 pi y/16) against the exact discrete rate of the friction.

    dx = 0.5, sigma = 1.2 dx = 0.6 (the project's ratio), eta = 1, kT = 0, U = 1e-3,
    rho0 = rho_v = 1, dt = 0.5 / (Gershgorin bound on the friction rates), run until
    exp(-0.5) of the continuum decay, 20 samples.
    Checks:
    * at rest the conservative force vanishes by lattice symmetry: max |F| < 1e-12
      (measured ~3e-16);
    * ln a(t) is a straight line (max residual < 1e-4; measured ~1e-6): the mode is an
      exact eigenvector of the lattice friction, nothing else is excited;
    * fitted rate vs -ln(1 - Gamma_disc dt)/dt, Gamma_disc the lattice sum of
      :func:`lattice_shear_rate`, within 1e-3 (measured 2.8e-5 in 2D, 4.1e-5 in 3D, the
      same at U = 1e-4: a linear-response remainder of the conservative lattice forces
      of the displaced particles, rho_SPH = 0.99988 rho_v so p is not exactly 0; at
      U = 1e-2 it grows to 1e-3 in 2D).  This checks c_ij, the alpha = 1,
      beta = d + 2 tensor, eta_ij and the time integration of the friction: a wrong
      beta (e.g. the traceless 5/3) or a factor 2 in c_ij would be off by > 10 %.
    * the SPH density is uniform and equals m sum_j W (to 1e-12).
    """
    r = shear_wave(SHEAR_BOXES[dim], 0.5, 0.6)
    assert r["f_rest"] < 1e-12, r
    assert r["rho_spread"] < 1e-12 and abs(r["rho"] - r["rho_lat"]) < 1e-12, r
    assert abs(r["a0"] - 1e-3) < 1e-12, r
    assert r["fit_resid"] < 1e-4, r
    assert abs(r["meas"] / r["disc_dt"] - 1) < 1e-3, r


@pytest.mark.parametrize("dim", [2, 3])
def test_shear_wave_continuum_viscosity(dim):
    """Decay rate of the shear wave vs the continuum eta k^2 / rho, within 5 %.

    Resolution: L_y = 16, dx = 0.5, sigma = 1.5 dx = 0.75 (k sigma = 0.29, asserted
    < 0.3), rho = the style's uniform SPH density, other settings as above.
    Measured ratio: 0.973 (2D), 0.980 (3D).
    Why sigma = 1.5 dx and not the project's 1.2 dx: on a square/cubic lattice the
    lattice sum of the beta e_ij e_ij term, sum_j W x^2 y^2 / r^2, is not the isotropic
    continuum moment (x^2 y^2/r^2 is not smooth at r = 0, so its lattice sum does not
    converge at fixed sigma/dx).  At sigma = 1.2 dx the shear rate is 0.945 (2D) /
    0.964 (3D) of eta k^2/rho and stays at 0.950 / 0.968 as dx -> 0 at fixed sigma/dx
    (the longitudinal rate is ~2 % high instead); see the study tables.  The 5 %
    bound covers this lattice anisotropy (limits 0.980 in 2D, 0.988 in 3D at 1.5 dx)
    plus the O((k sigma)^2) smoothing (~1 % at k sigma = 0.29).
    """
    r = shear_wave(SHEAR_BOXES[dim], 0.5, 0.75)
    assert r["ksigma"] < 0.3
    assert abs(r["meas"] / r["cont"] - 1) < 0.05, r
    # and the lattice sum explains the remainder
    assert abs(r["meas"] / r["disc_dt"] - 1) < 1e-3, r
