"""The pair style's grid-scale mass penalty ``stabilize eps``:
E_s = (eps/2) sum_i D_i^2 / n_i,  D_i = m_i n_i - rho_i,  n_i = sum_j W(r_ij).

* forces and mu against finite differences of the total energy (tolerances as in
  test_pair_fd.py: central differences leave ~1e-9 relative, a wrong or missing
  term of the analytic gradient an O(1) error);
* the energy added equals E_s written out here from the documented kernel (numpy,
  cKDTree distances; 1e-11 relative: summation order only);
* equal masses make D_i = 0 exactly in exact arithmetic, so energy, forces and the
  pressure do not change (1e-12 relative: round-off of m n - rho);
* newton on/off and 1/2 MPI ranks agree (1e-10, see test_pair_parallel.py): the
  number density's reverse and b_i's forward communication.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import documented_kernel, random_config
from test_pair_fd import TOL, fd_forces, fd_mu
from test_pair_parallel import rel, run_eval

EPS = 0.5  # a penalty of the size the scenes use (O(0.1-1)): E_s ~ 1-10 % of F_h here


def _system(make_system, dim, eps, kernel="tapered", **kw):
    n = 10 if dim == 2 else 6
    box, x, m = random_config(dim, n_per_side=n, seed=3 + dim)
    return box, x, m, make_system(box, x, m, sigma=0.6, kernel=kernel, stabilize=eps, **kw)


@pytest.mark.parametrize("dim,kernel", [(2, "tapered"), (3, "gaussian")])
def test_force_is_minus_gradient_with_stabilize(make_system, dim, kernel):
    box, x, m, sys = _system(make_system, dim, EPS, kernel)
    sys.evaluate()
    f = sys.forces()
    atoms = np.random.default_rng(1).choice(len(x), size=10, replace=False)
    err = np.abs(f[atoms] - fd_forces(sys, x, atoms)).max() / np.abs(f).max()
    assert err < TOL, f"relative force error {err:.2e}"


@pytest.mark.parametrize("dim", [2, 3])
def test_mu_is_mass_derivative_with_stabilize(make_system, dim):
    box, x, m, sys = _system(make_system, dim, EPS, split=True)
    sys.evaluate()
    _, _, mu = sys.split_forces()
    atoms = [0, 5, len(m) // 2, len(m) - 1]
    assert np.abs(fd_mu(sys, m, atoms) - mu[atoms]).max() / np.abs(mu).max() < TOL


def test_added_energy_is_the_documented_penalty(make_system):
    dim, sigma, rc = 2, 0.6, 1.8
    box, x, m, plain = _system(make_system, dim, 0.0)
    *_, stab = _system(make_system, dim, EPS)
    plain.evaluate()
    stab.evaluate()
    tree = cKDTree(np.mod(x, box), boxsize=box)
    pairs = tree.query_pairs(rc, output_type="ndarray")
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d -= np.asarray(box) * np.round(d / np.asarray(box))
    w = documented_kernel(np.einsum("ij,ij->i", d, d), sigma, rc, dim)
    w0 = float(documented_kernel(0.0, sigma, rc, dim))
    n = np.full(len(m), w0)
    rho = m * w0
    for a, b in ((0, 1), (1, 0)):
        np.add.at(n, pairs[:, a], w)
        np.add.at(rho, pairs[:, a], m[pairs[:, b]] * w)
    D = m * n - rho
    expected = 0.5 * EPS * np.sum(D * D / n)
    assert expected > 1e-3 * abs(plain.energy())  # the test sees the term
    assert abs(stab.energy() - plain.energy() - expected) <= 1e-11 * abs(stab.energy())


def test_equal_masses_feel_no_penalty(make_system):
    box, x, m = random_config(2, n_per_side=10, seed=9)
    m = np.full(len(m), m.mean())
    a = make_system(box, x, m, sigma=0.6)
    b = make_system(box, x, m, sigma=0.6, stabilize=3.0)
    a.evaluate()
    b.evaluate()
    assert abs(a.energy() - b.energy()) <= 1e-12 * abs(a.energy())
    assert np.abs(a.forces() - b.forces()).max() <= 1e-12 * np.abs(a.forces()).max()
    assert abs(a.pressure() - b.pressure()) <= 1e-12 * abs(a.pressure())


def test_stabilize_newton_and_ranks_agree(tmp_path):
    box, x, m = random_config(2, n_per_side=12, seed=4)
    v = np.zeros_like(x)
    base = dict(sigma=0.6, kappa=1.0, split=True, stabilize=EPS)
    ref = run_eval(tmp_path, "ref", box, x, m, v, dict(base, newton=True), 1)
    plain = run_eval(tmp_path, "plain", box, x, m, v, dict(base, stabilize=0.0, newton=True), 1)
    assert rel(ref["fc"], plain["fc"]) > 1e-3  # the term is there
    for nprocs, newton in ((1, False), (2, True), (2, False)):
        res = run_eval(tmp_path, f"{nprocs}{newton}", box, x, m, v, dict(base, newton=newton), nprocs)
        where = f"np={nprocs} newton={'on' if newton else 'off'}"
        assert abs(res["energy"] - ref["energy"]) <= 1e-10 * abs(ref["energy"]), where
        for key in ("f", "fc", "mu", "pe_atom"):
            assert rel(res[key], ref[key]) < 1e-10, f"{key} differs for {where}"
