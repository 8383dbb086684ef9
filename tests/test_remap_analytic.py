"""The remap operators (pyworkflow.fixedpos.remap) against analytic fields.

References written apart from the code: smooth periodic fields are finite sums of
Fourier modes e^{i q.x}, so everything the remap computes from them is known in closed
form.  On a square lattice of spacing h the interpolated field of particle values
h^d g(r_k) is, by Poisson summation over the lattice,

    sum_k h^d g(r_k) W(x - r_k) = sum_q g_q sum_n (-1)^{n_1+n_2} W^(q - G_n) e^{i (q - G_n).x},

G_n = 2 pi n / h (the sign is the phase of the lattice offset h/2), with W^ the Fourier
transform of the radial kernel (a Hankel transform, computed here by scipy quad from
the kernel formula of the pair-style documentation, with its own normalization).
The gradient enters through the transform of the pointwise gradient of W,
D^(k) = -i k^ 2 pi int_0^rc W'(r) J_1(k r) r dr (for the cut Gaussian this is not
i k W^: the pointwise gradient misses the jump at rc, and so does the code).  The cell
integral of a mode over a square cell of side h is h^2 prod_a sinc(k_a h / 2); the
q x q midpoint rule of the code's quadrature gives h^2 prod_a sin(k_a h/2)/(q sin(k_a h/(2q))).

So the code must (i) equal the midpoint rule of the analytic fields up to the
truncation of the alias series (|n| <= 1 here), and (ii) approach the exact cell
integrals at the quadrature's order, 2 (error / 4 per halving of the quadrature step).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
from scipy import integrate, special

from pyworkflow.physics.kernel import Kernel
from pyworkflow.fixedpos.remap import Geometry

L, H, SIGMA, RC = 6.0, 0.5, 0.6, 1.8  # 12 x 12 particles, the project's sigma/h = 1.2
NALIAS = 1

# measured floors of (i) with |n| <= 1 (max over the quadratures 2, 4, 8 and the four
# quantities): 4.6e-5 (cut Gaussian: its jump e^-9 c at rc gives an algebraic tail of
# W^ at the omitted aliases |n| = 2), 2.2e-6 (tapered, C^2 at rc); bounds 3x that.
# Velocity field (pointwise, no cell averaging of the aliases): 1.1e-4 and 3.9e-6.
FLOOR = {"gaussian": 1.5e-4, "tapered": 1e-5}
VFLOOR = {"gaussian": 3e-4, "tapered": 2e-5}


# -- the kernel, from the formulas of lammps_plugin/doc/pair_sph_korteweg.md ------------
def kernel_reference(kind):
    Q = (RC / SIGMA) ** 2
    eQ = math.exp(-Q)

    def raw(r):
        u = r * r / SIGMA**2
        if kind == "gaussian":
            return math.exp(-u)
        d = u - Q
        return math.exp(-u) - eQ * (1 - d + d * d / 2)

    def draw(r):  # d raw / dr
        u, du = r * r / SIGMA**2, 2 * r / SIGMA**2
        if kind == "gaussian":
            return -math.exp(-u) * du
        d = u - Q
        return (-math.exp(-u) + eQ * (1 - d)) * du

    quad = dict(epsabs=1e-13, epsrel=1e-12, limit=200)
    c = 1.0 / integrate.quad(lambda r: raw(r) * 2 * math.pi * r, 0, RC, **quad)[0]

    @lru_cache(maxsize=None)
    def W_hat(k):
        return c * integrate.quad(lambda r: raw(r) * special.j0(k * r) * 2 * math.pi * r, 0, RC, **quad)[0]

    @lru_cache(maxsize=None)
    def D_mag(k):  # D^(k) = -i k^ D_mag(k)
        return c * integrate.quad(lambda r: draw(r) * special.j1(k * r) * 2 * math.pi * r, 0, RC, **quad)[0]

    return W_hat, D_mag


# -- fields as dicts {(n1, n2): complex amplitude of e^{i 2 pi n.x / L}} -------------------
def const(a):
    return {(0, 0): complex(a)}


def cos_mode(n, a):
    return {tuple(n): a / 2, tuple(-v for v in n): a / 2}


def sin_mode(n, a):
    return {tuple(n): a / 2j, tuple(-v for v in n): -a / 2j}


def add(*fields):
    out = {}
    for f in fields:
        for k, v in f.items():
            out[k] = out.get(k, 0) + v
    return out


def mul(f, g):
    out = {}
    for k1, a in f.items():
        for k2, b in g.items():
            k = (k1[0] + k2[0], k1[1] + k2[1])
            out[k] = out.get(k, 0) + a * b
    return out


def wavevector(n):
    return 2 * np.pi * np.asarray(n, dtype=float) / L


def evaluate(f, x):
    return sum(a * np.exp(1j * (x @ wavevector(k))) for k, a in f.items()).real


def interpolated(f, W_hat, D_mag=None, component=None):
    """Modes (wavevector, amplitude) of sum_k h^2 f(r_k) W(x - r_k), or with ``component``
    b of sum_k h^2 f(r_k) d_b W(x - r_k), aliases |n| <= NALIAS included."""
    G = 2 * np.pi / H
    out = []
    for k, a in f.items():
        q = wavevector(k)
        for n1 in range(-NALIAS, NALIAS + 1):
            for n2 in range(-NALIAS, NALIAS + 1):
                kk = q - G * np.array([n1, n2])
                kn = round(float(np.hypot(*kk)), 12)
                s = (-1) ** (n1 + n2)
                if component is None:
                    out.append((kk, a * s * W_hat(kn)))
                elif kn > 0:
                    out.append((kk, a * s * (-1j * kk[component] / kn) * D_mag(kn)))
    return out


def point_values(modes, x):
    return sum(a * np.exp(1j * (x @ kk)) for kk, a in modes).real


def cell_integrals(modes, x, q=None):
    """Integrals over the square cells (side H) centred at x: exact, or by the q x q
    midpoint rule."""
    out = 0
    for kk, a in modes:
        if q is None:
            fac = np.prod([np.sinc(k * H / (2 * np.pi)) for k in kk])
        else:
            fac = np.prod([1.0 if abs(k) < 1e-14 else math.sin(k * H / 2) / (q * math.sin(k * H / (2 * q)))
                           for k in kk])
        out = out + a * H * H * fac * np.exp(1j * (x @ kk))
    return out.real


def neg(modes):
    return [(k, -a) for k, a in modes]


# density, velocity (the particle rates r_dot), momentum density and force density: a few
# modes each, so that the products (mass flux, momentum flux) have ~40 modes up to |n| = 4
RHO = add(const(1.3), cos_mode((1, 0), 0.2), sin_mode((1, 2), 0.15))
VX, VY = add(sin_mode((0, 1), 0.3), cos_mode((1, 1), 0.1)), add(cos_mode((1, 0), 0.25), const(0.05))
PX, PY = mul(RHO, add(cos_mode((2, 1), 0.2), const(0.1))), mul(RHO, sin_mode((1, 1), 0.3))
FX, FY = sin_mode((1, 0), 0.4), add(cos_mode((1, 1), 0.3), const(-0.1))


def lattice():
    a = (np.arange(int(round(L / H))) + 0.5) * H
    gx, gy = np.meshgrid(a, a, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


@pytest.fixture(scope="module", params=["gaussian", "tapered"])
def case(request):
    """Code results and analytic references for quadratures q = 2, 4, 8."""
    kind = request.param
    W_hat, D_mag = kernel_reference(kind)
    x = lattice()
    ref = {
        "Bm": interpolated(RHO, W_hat),
        "dm": neg(interpolated(mul(RHO, VX), W_hat, D_mag, 0) + interpolated(mul(RHO, VY), W_hat, D_mag, 1)),
    }
    for a, (f, p) in enumerate(((FX, PX), (FY, PY))):
        flux = interpolated(mul(p, VX), W_hat, D_mag, 0) + interpolated(mul(p, VY), W_hat, D_mag, 1)
        ref[f"dP{a}"] = interpolated(f, W_hat) + neg(flux)
    m = H * H * evaluate(RHO, x)
    P = H * H * np.stack([evaluate(PX, x), evaluate(PY, x)], axis=1)
    rdot = np.stack([evaluate(VX, x), evaluate(VY, x)], axis=1)
    pdot = H * H * np.stack([evaluate(FX, x), evaluate(FY, x)], axis=1)
    runs = {}
    for q in (2, 4, 8):
        g = Geometry(x, (L, L), Kernel(2, SIGMA, RC, kind == "tapered"), H, q)
        dm, dP = g.field_rate(m, P, rdot, pdot)
        code = {"Bm": g.B @ m, "dm": dm, "dP0": dP[:, 0], "dP1": dP[:, 1]}
        vref = np.stack([point_values(interpolated(PX, W_hat), g.points),
                         point_values(interpolated(PY, W_hat), g.points)], axis=1)
        vref /= point_values(interpolated(RHO, W_hat), g.points)[:, None]
        runs[q] = dict(code=code, v=g.velocity_field(m, P), vref=vref, volume=g.volume)
    return dict(kind=kind, x=x, ref=ref, runs=runs, m=m, P=P)


QUANTITIES = {"Bm": "B m (cell masses of rho_I)", "dm": "mass rate -int div(rho v)_I",
              "dP0": "momentum rate, x", "dP1": "momentum rate, y"}


@pytest.mark.parametrize("name", list(QUANTITIES))
def test_remap_equals_midpoint_rule_of_the_analytic_field(case, name):
    """B m, and field_rate's (dm, dP) for r_dot = v(r_k), P_dot = h^2 f(r_k),
    P = h^2 rho u (r_k), equal the q x q midpoint rule of the analytic interpolated
    fields, rho_I, -div (rho v)_I, f_I - div (rho u v)_I, over every cell, for q = 2, 4, 8.

    Tolerance: relative to the largest cell value, FLOOR = 3x the measured truncation
    floor of the alias series (4.6e-5 cut Gaussian, 2.2e-6 tapered).  It also covers
    the normalization of B (a uniform factor 1 + 1.5e-5 here).  A flipped gradient sign,
    a transposed momentum flux or a wrong number of quadrature points per cell is off by
    1e-3 (q) to O(1)."""
    x, ref = case["x"], case["ref"][name]
    for q, run in case["runs"].items():
        assert np.allclose(run["volume"], H * H, rtol=1e-12)  # q^2 points per cell
        mid = cell_integrals(ref, x, q)
        err = np.abs(run["code"][name] - mid).max() / np.abs(mid).max()
        assert err < FLOOR[case["kind"]], (name, q, err)


@pytest.mark.parametrize("name", list(QUANTITIES))
def test_remap_converges_to_exact_cell_integrals_at_second_order(case, name):
    """Against the exact cell integrals the error is the midpoint rule's, O((h/q)^2):
    it falls by 4 per doubling of q (bounds 3.5 .. 4.6; measured 3.92 .. 4.30 over the
    four quantities and both kernels, the spread being the next order of the expansion),
    and at q = 8 it is below 1e-3 of the largest cell value (measured 6.8e-5 .. 6.0e-4)."""
    x = case["x"]
    exact = cell_integrals(case["ref"][name], x)
    scale = np.abs(exact).max()
    errs = [np.abs(case["runs"][q]["code"][name] - exact).max() / scale for q in (2, 4, 8)]
    assert errs[2] < 1e-3, errs
    for a, b in zip(errs[:-1], errs[1:]):
        assert 3.5 < a / b < 4.6, (name, errs)


def test_velocity_field_equals_ratio_of_interpolated_fields(case):
    """velocity_field(m, P) = (rho u)_I / rho_I on the quadrature points, against the
    analytic interpolated fields (aliases |n| <= 1): relative to max|v|, below VFLOOR =
    3x the measured 1.1e-4 (cut Gaussian) / 3.9e-6 (tapered).  Interpolating P/m
    instead, or dividing by anything but rho_I, is off by O(1)."""
    for q, run in case["runs"].items():
        err = np.abs(run["v"] - run["vref"]).max() / np.abs(run["vref"]).max()
        assert err < VFLOOR[case["kind"]], (q, err)


def test_uniform_flow_has_exactly_its_velocity(case):
    """P_k = m_k U (one velocity U everywhere, any masses): v_I = U exactly (1e-13),
    because (sum m_k U W)/(sum m_k W) = U."""
    x = case["x"]
    U = np.array([0.3, -0.7])
    g = Geometry(x, (L, L), Kernel(2, SIGMA, RC, case["kind"] == "tapered"), H, 2)
    v = g.velocity_field(case["m"], case["m"][:, None] * U)
    assert np.abs(v - U).max() < 1e-13


@pytest.mark.parametrize("lattice_kind", ["jittered", "hex"])
def test_normalization_conserves_mass_and_momentum_on_irregular_cells(lattice_kind):
    """On a jittered square lattice (+-0.2 h) and on the hexagonal lattice the plain
    quadrature sums of the columns of B differ from 1 and those of Q from 0 (asserted
    > 1e-6, so the normalization has work to do); after normalization they are 1 and 0
    to round-off (1e-13), so field_rate conserves the total mass exactly and changes the
    total momentum by the total particle force only (1e-12 of the sums of magnitudes)."""
    from pyworkflow.physics.lattice import hex_lattice, square_lattice

    if lattice_kind == "hex":
        box = (6.0, 6.0 * math.sqrt(3))
        x = hex_lattice(box, H)
    else:
        box = (L, L)
        x = square_lattice(box, H, jitter=0.2, rng=7)
    k = Kernel(2, SIGMA, RC, False)
    raw = Geometry(x, box, k, H, 4, normalize=False)
    g = Geometry(x, box, k, H, 4)
    assert np.abs(np.asarray(raw.B.sum(axis=0)).ravel() - 1).max() > 1e-6
    assert max(np.abs(np.asarray(Qa.sum(axis=0)).ravel()).max() for Qa in raw.Q) > 1e-6
    assert np.abs(np.asarray(g.B.sum(axis=0)).ravel() - 1).max() < 1e-13
    for Qa in g.Q:
        assert np.abs(np.asarray(Qa.sum(axis=0)).ravel()).max() < 1e-13
    rng = np.random.default_rng(2)
    n = len(x)
    m = g.volume * rng.uniform(1.0, 2.0, n)
    P = rng.normal(0, 0.1, (n, 2)) * m[:, None]
    rdot, pdot = rng.normal(0, 1, (n, 2)), rng.normal(0, 1, (n, 2))
    dm, dP = g.field_rate(m, P, rdot, pdot)
    assert abs(dm.sum()) < 1e-12 * np.abs(dm).sum()
    assert np.abs(dP.sum(axis=0) - pdot.sum(axis=0)).max() < 1e-12 * np.abs(pdot).sum()
