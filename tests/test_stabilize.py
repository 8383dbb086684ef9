"""pyworkflow.physics.stabilize: the lattice symbol of the mass Hessian of F_h (+ the pair
style's penalty) against LAMMPS, and the "auto" penalty it gives.

The symbol S_h(k) = f'' w^2 + 2 (p/rho^2) w (1 - w) + kappa |g|^2 + eps (1 - w)^2 (per
|dm_k|^2 and volume per particle v; uniform state, p~ = p there) is derived by hand in
the module; here it is checked against the second variation of the real F_h: for a
lattice cosine mode dm, dm . (mu(m + h dm) - mu(m - h dm)) / (2 h) from LAMMPS's mu =
dF_h/dm divided by |dm|^2 must equal S_h(k) / v.  The formula takes the lattice kernel
sum as exactly 1 and the state as exactly uniform (measured agreement 2e-4 relative
or better); central differences (h = 1e-4 of the mass) add ~1e-8.
Bound: 1e-3 of |S_h| per mode (+1e-6 of the largest): a wrong factor in any term is
caught (the p-term alone is ~0.1 of S_h at grid scale).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import tiny_scene
from pyworkflow.physics import stabilize
from pyworkflow.physics.kernel import Kernel
from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice

L, H_SP, SIGMA, RHO = 10.0, 0.5, 0.6, 2.0  # rho = 2: inside the spinodal, p < 0
A, RV, RL, KAPPA = 0.5, 1.0, 3.0, 1.0


def _symbol(k, eps):
    """S_h(k) of the module's lattice transforms (the formula under test)."""
    kern = Kernel(2, SIGMA, 3 * SIGMA, True)
    # the module's transforms at exactly these k: one lattice sum per k
    A_ = stabilize.primitive_vectors(2, "square", H_SP)
    v = abs(np.linalg.det(A_))
    m = int(math.ceil(kern.rc / H_SP)) + 1
    n = np.stack(np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing="ij"), -1).reshape(-1, 2)
    r = n @ A_
    r2 = np.einsum("ij,ij->i", r, r)
    keep = r2 < kern.rc**2
    r, r2 = r[keep], r2[keep]
    _, dwdu = kern._w_and_dwdu(r2)
    w = v * np.cos(k @ r.T) @ kern.w(r2)
    g = v * np.sin(k @ r.T) @ ((2.0 / SIGMA**2) * dwdu[:, None] * r)
    f2 = 2 * A * ((RHO - RV) ** 2 + 4 * (RHO - RV) * (RHO - RL) + (RHO - RL) ** 2)
    f = A * (RHO - RV) ** 2 * (RHO - RL) ** 2
    df = 2 * A * (RHO - RV) * (RHO - RL) * (2 * RHO - RV - RL)
    p = RHO * df - f
    S = f2 * w**2 + 2 * p / RHO**2 * w * (1 - w) + KAPPA * np.einsum("ij,ij->i", g, g) + eps * (1 - w) ** 2
    return S, w, v


@pytest.mark.parametrize("eps", [0.0, 0.5])
def test_symbol_is_the_mass_hessian_of_the_pair_style(eps):
    x = square_lattice((L, L), H_SP)
    n = len(x)
    v = H_SP**2
    m0 = np.full(n, RHO * v)
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=("doublewell", A, RV, RL), split=True, stabilize=eps)
    N = int(L / H_SP)
    modes = [(N // 2, N // 2), (N // 2, 0), (N // 2 - 1, N // 2 - 2), (N // 4, N // 4), (2, 1), (1, 0)]
    ks = np.array([[2 * math.pi * a / L, 2 * math.pi * b / L] for a, b in modes])
    S, w, vp = _symbol(ks, eps)
    assert vp == pytest.approx(v)
    got = []
    with ParticleSystem((L, L), x, m0, pair) as s:
        for k in ks:
            dm = np.cos((x - x[0]) @ k)  # phase: the lattice sits half a spacing in
            h = 1e-4 * m0[0]
            mus = []
            for sgn in (1, -1):
                s.set_masses(m0 + sgn * h * dm)
                s.evaluate()
                mus.append(s.split_forces()[2])
            got.append(dm @ (mus[0] - mus[1]) / (2 * h) / (dm @ dm))
    got = np.array(got) * v
    assert np.all(np.abs(got - S) <= 1e-3 * np.abs(S) + 1e-6 * np.abs(S).max()), (got, S)
    # the modes at and next to the Nyquist points are unstable without the penalty
    # (p < 0 here), stable with it; the smooth ones are the physical spinodal modes
    nyq = np.array([0, 1, 2])
    assert np.all(w[nyq] < 0.1)
    assert np.all(got[nyq] < 0) if eps == 0.0 else np.all(got[nyq] > 0)


def test_auto_penalty_is_three_times_the_criterion():
    """auto = 3 x required_penalty, which is positive for the double well (p < 0 in
    its interfaces) and does not depend on the k grid of the Brillouin zone (48^2 vs
    64^2 points: within 5 %)."""
    sc = tiny_scene()
    e = stabilize.required_penalty(sc)
    assert e > 0
    assert stabilize.auto_penalty(sc) == pytest.approx(3 * e, rel=1e-12)
    assert stabilize.required_penalty(sc, nk=64) == pytest.approx(e, rel=0.05)
