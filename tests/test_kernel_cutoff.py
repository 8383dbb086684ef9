"""The kernel near its cutoff: W, -W'/r and the second derivative keep their sign and
their relative accuracy up to r = rc, so that the friction coefficient is never
negative and the pair noise (its square root) never NaN.

Reference: the kernel's defining formulas (DESIGN / sph_models.h) evaluated with mpmath
at 120 digits, at the exact double-precision r^2 the code sees, with the cutoff as the
code represents it (rc^2 rounded to a double: a pair is in when r^2 < fl(rc^2)).  The
tapered kernel W = c [e^-u - e^-Q (1 - (u-Q) + (u-Q)^2/2)] is written there as the
plain difference (at 120 digits the ~50 digits it cancels at r = rc(1 - 1e-16) are
still far from the working precision), and the normalization c by quadrature, so the
reference shares no formula with the code.

Tolerance 1e-13 relative: x = (rc^2 - r^2)/sigma^2 is formed with one rounding (Sterbenz
for r near rc) and one product, R3 ~ x^3 then carries ~3x that, the expm1 branch (x >= 1)
loses at most a factor 8, and the closed-form normalization loses at most a factor ~20
(rc = 1.2 sigma): all of it is below ~100 ulps = 2e-14.  The cancelling form this
replaces had relative errors of order 1 (and the wrong sign) for r > rc (1 - 1e-8).
"""

from __future__ import annotations

import functools
import math

import mpmath as mp
import numpy as np
import pytest

from pyworkflow.runtime import native
from pyworkflow.lammps.session import PairSettings, ParticleSystem

mp.mp.dps = 120
REL = 1e-13
KS = list(range(1, 17))


def _shape(u, Q, taper):
    """W/c as a function of u = r^2/sigma^2 (mpmath)."""
    if taper:
        d = u - Q
        return mp.exp(-u) - mp.exp(-Q) * (1 - d + d * d / 2)
    return mp.exp(-u)


@functools.lru_cache(maxsize=None)
def _norm(dim, sigma, rc, taper):
    """c = 1 / (integral of the shape over the ball of radius rc), by quadrature."""
    s2 = mp.mpf(sigma) ** 2
    cutsq = mp.mpf(float(rc) * float(rc))
    Q, R = cutsq / s2, mp.sqrt(cutsq)
    area = (lambda r: 2 * mp.pi * r) if dim == 2 else (lambda r: 4 * mp.pi * r * r)
    return 1 / mp.quad(lambda r: _shape(r * r / s2, Q, taper) * area(r), [0, R / 2, R])


def reference(dim, sigma, rc, taper, rsq):
    """(W, g1, g2) at the double r^2 = rsq from the defining formulas, in mpmath."""
    s2 = mp.mpf(sigma) ** 2
    cutsq = mp.mpf(float(rc) * float(rc))  # the code's cutoff: fl(rc^2)
    Q = cutsq / s2
    c = _norm(dim, float(sigma), float(rc), bool(taper))
    u = mp.mpf(rsq) / s2
    if not mp.mpf(rsq) < cutsq:
        return 0.0, 0.0, 0.0
    W = c * _shape(u, Q, taper)
    # dW/du and d2W/du2 by the formulas' own derivatives
    if taper:
        d = u - Q
        dW = c * (-mp.exp(-u) + mp.exp(-Q) * (1 - d))
        d2W = c * (mp.exp(-u) - mp.exp(-Q))
    else:
        dW, d2W = -W, W
    g1 = -2 / s2 * dW  # -W'/r = -(dW/du)(2/sigma^2)
    g2 = 4 / (s2 * s2) * d2W  # (W'' - W'/r)/r^2 = (d2W/du2)(2/sigma^2)^2
    return float(W), float(g1), float(g2)


def radii(rc):
    """r = rc (1 - 10^-k), k = 1..16, and just beyond the cutoff."""
    inside = [rc * (1.0 - 10.0 ** -k) for k in KS]
    beyond = [rc * (1.0 + 10.0 ** -k) for k in (15, 12, 9, 6)] + [math.nextafter(rc, 2 * rc)]
    return np.array(inside + beyond)


CASES = [(dim, taper, rc_over_sigma) for dim in (2, 3) for taper in (True, False)
         for rc_over_sigma in (3.0, 2.0, 1.2)]


@pytest.mark.parametrize("dim,taper,q", CASES)
def test_kernel_near_the_cutoff_against_high_precision(dim, taper, q):
    """The style's own kernel code (SPHK::Kernel through libpwrates) at r = rc(1 - 10^-k)
    for k = 1..16 and beyond rc: W, g1 = -W'/r, g2 >= 0 where the reference is, and
    within 1e-13 relative of it; exactly 0 at and beyond rc."""
    sigma = 0.6
    rc = q * sigma
    r = radii(rc)
    rsq = r * r
    W, g1, g2 = native.sph_kernel(dim, sigma, rc, taper, rsq)
    for i, s in enumerate(rsq):
        Wr, g1r, g2r = reference(dim, sigma, rc, taper, float(s))
        for name, got, ref in (("W", W[i], Wr), ("g1", g1[i], g1r), ("g2", g2[i], g2r)):
            assert math.isfinite(got), f"{name}({r[i]!r}) = {got}"
            if ref == 0.0:
                assert got == 0.0, f"{name} = {got} at r = {r[i]!r} >= rc"
                continue
            assert got > 0.0, f"{name} = {got} <= 0 at r = rc (1 - {1 - r[i] / rc:.1e})"
            assert abs(got - ref) <= REL * abs(ref), (
                f"{name} at r = rc (1 - {1 - r[i] / rc:.1e}): {got!r} against {ref!r}, "
                f"relative error {abs(got - ref) / abs(ref):.2e}")


@pytest.mark.parametrize("dim", [2, 3])
def test_friction_coefficient_near_the_cutoff_in_lammps(dim):
    """Two atoms at r = rc(1 - 10^-k) (k = 1..16) and beyond, approaching each other, with
    friction and noise: the forces are finite, the friction coefficient gamma read from
    the split friction force is >= 0 and equals m^2 (-W'/r) eta/(rho_1 rho_2) with the
    high-precision -W'/r to 1e-12 (a few more roundings than the kernel alone); beyond
    rc the atoms do not interact at all (forces exactly 0)."""
    sigma, rc, m, eta = 0.6, 1.8, 0.75, 1.0
    beta = dim + 2.0
    for r in radii(rc):
        box = (10.0,) * dim
        x = np.full((2, dim), 2.0)
        x[1, 0] = 2.0 + r
        v = np.zeros((2, dim))
        v[0, 0], v[1, 0] = 0.5, -0.5  # v_12 = v_1 - v_2 = +1 along x, e_12 = -x
        pair = PairSettings(sigma=sigma, kappa=1.0, fe=("doublewell", 0.5, 1.0, 3.0), cutoff=rc,
                            eta=(eta, eta), kT=0.05, seed=1, split=True)
        with ParticleSystem(box, x, np.full(2, m), pair, velocities=v, timestep=0.0025) as s:
            s.evaluate()
            f = s.forces()
            fc, ff, _ = s.split_forces()
            rho = s.density()
        assert np.all(np.isfinite(f)) and np.all(np.isfinite(ff)), f"r = {r!r}: f = {f}"
        dx = x[0, 0] - x[1, 0]  # as LAMMPS forms it
        rsq = dx * dx
        _, g1, _ = reference(dim, sigma, rc, True, rsq)
        # F_1 = -gamma (alpha v_12 + beta e (e . v_12)) = -gamma (1 + beta) along x
        gamma = -ff[0, 0] / (1.0 + beta)
        assert gamma >= 0.0, f"friction coefficient {gamma} < 0 at r = {r!r}"
        expect = m * m * g1 * eta / (rho[0] * rho[1])
        if g1 == 0.0:
            assert gamma == 0.0 and np.all(f == 0.0), f"r = {r!r} >= rc interacts: f = {f}"
        else:
            assert abs(gamma - expect) <= 1e-12 * expect, (
                f"r = rc (1 - {1 - r / rc:.1e}): gamma {gamma!r} against {expect!r}")


def test_issue_input_gives_a_finite_force():
    """The input of the report (two atoms 1.7999999999 apart, rc = 1.8, noise on) gave
    fx = -nan; it is finite now."""
    import lammps

    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        L.commands_string("""
            units lj
            dimension 2
            atom_modify map array
            region b block 0 10 0 10 -0.5 0.5
            create_box 1 b
            create_atoms 1 single 5.0 5.0 0.0
            create_atoms 1 single 6.7999999999 5.0 0.0
            mass 1 0.75
            comm_modify vel yes
            pair_style sph/korteweg sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0 eta 1 1 temp 0.05 seed 1
            pair_coeff * *
            run 0 post no
            variable fx equal fx[1]
        """)
        fx = L.extract_variable("fx")
        assert math.isfinite(fx), fx
    finally:
        L.close()
