"""sph/korteweg: forces, chemical potential and pressure against finite differences
of the pair energy F_h, which LAMMPS reports as the potential energy.

Tolerance: central differences with step h have truncation error ~ h^2 |E'''|/6 and
round-off ~ eps |E| / h.  Here |E| ~ 10-100, eps = 1.1e-16, h = 1e-5 (length) and
E''' ~ |F| / sigma^2, so both are ~1e-9 relative to the largest force.  A bound of
1e-6 on max|F - F_fd| / max|F| is three orders above that noise, while any wrong or
missing term of the analytic gradient gives an O(1) relative error.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import random_config
from pyworkflow.physics.lattice import square_lattice

H = 1e-5
TOL = 1e-6


def fd_forces(sys, x, atoms):
    """-dE/dx by central differences for the listed atoms, shape (len(atoms), d)."""
    out = np.zeros((len(atoms), sys.dim))
    for r, k in enumerate(atoms):
        for a in range(sys.dim):
            e = []
            for s in (+1, -1):
                xp = x.copy()
                xp[k, a] += s * H
                sys.set_positions(xp)
                sys.evaluate()
                e.append(sys.energy())
            out[r, a] = -(e[0] - e[1]) / (2 * H)
    sys.set_positions(x)
    return out


def fd_mu(sys, m, atoms):
    """dE/dm_k by central differences (step 1e-6 of the mean mass) for the listed
    atoms; the masses are set back to m."""
    hm = 1e-6 * m.mean()
    out = []
    for k in atoms:
        e = []
        for s in (+1, -1):
            mm = m.copy()
            mm[k] += s * hm
            sys.set_masses(mm)
            sys.evaluate()
            e.append(sys.energy())
        out.append((e[0] - e[1]) / (2 * hm))
    sys.set_masses(m)
    return np.array(out)


@pytest.mark.parametrize(
    "dim,cut,fe,kernel",
    [
        (2, 3.0, ("doublewell", 0.5, 1.0, 3.0), "gaussian"),
        (2, 2.0, ("doublewell", 0.5, 1.0, 3.0), "gaussian"),
        (3, 3.0, ("doublewell", 0.5, 1.0, 3.0), "gaussian"),
        (3, 2.0, ("doublewell", 0.5, 1.0, 3.0), "gaussian"),
        (2, 3.0, ("vdw", 1.0, 3.0, 0.2), "gaussian"),
        (2, 2.0, ("doublewell", 0.5, 1.0, 3.0), "tapered"),
        (3, 2.0, ("doublewell", 0.5, 1.0, 3.0), "tapered"),
    ],
)
def test_force_is_minus_gradient_of_energy(make_system, dim, cut, fe, kernel):
    n = 10 if dim == 2 else 6
    box, x, m = random_config(dim, n_per_side=n, seed=dim)
    if fe[0] == "vdw":
        m = m * 0.7  # keep b*rho < 1
    sigma = 0.6
    sys = make_system(box, x, m, sigma=sigma, cutoff=cut * sigma, fe=fe, kernel=kernel)
    sys.evaluate()
    f = sys.forces()
    rng = np.random.default_rng(7)
    atoms = rng.choice(len(x), size=12, replace=False)
    f_fd = fd_forces(sys, x, atoms)
    err = np.abs(f[atoms] - f_fd).max() / np.abs(f).max()
    assert err < TOL, f"relative force error {err:.2e} (dim {dim}, cutoff {cut} sigma, {fe[0]}, {kernel})"


@pytest.mark.parametrize("dim", [2, 3])
def test_mu_is_mass_derivative_of_energy(make_system, dim):
    """mu_k = dF_h/dm_k (split yes), needed by the path method's saddle check."""
    n = 10 if dim == 2 else 6
    box, x, m = random_config(dim, n_per_side=n, seed=11)
    sys = make_system(box, x, m, split=True)
    sys.evaluate()
    _, _, mu = sys.split_forces()
    atoms = [0, 3, len(m) // 2, len(m) - 1]
    assert np.abs(fd_mu(sys, m, atoms) - mu[atoms]).max() / np.abs(mu).max() < TOL


@pytest.mark.parametrize("dim", [2, 3])
def test_peratom_energy_sums_to_pair_energy(make_system, dim):
    """Sum of pe/atom equals F_h up to summation round-off (1e-12 relative)."""
    n = 10 if dim == 2 else 6
    box, x, m = random_config(dim, n_per_side=n, seed=5)
    sys = make_system(box, x, m)
    sys.evaluate()
    e = sys.energy()
    ea = sys.peratom_energy()
    assert abs(ea.sum() - e) <= 1e-12 * abs(e)
    # and the energy is F_h = sum_i m_i [f(rho_i)/rho_i + kappa |g_i|^2 / (2 rho_i)] >= bulk part
    rho = sys.density()
    A, rv, rl = 0.5, 1.0, 3.0
    bulk = np.sum(m * A * (rho - rv) ** 2 * (rho - rl) ** 2 / rho)
    assert e >= bulk


@pytest.mark.parametrize("dim,newton", [(2, True), (3, True), (2, False)])
def test_pressure_is_volume_derivative_of_energy(make_system, dim, newton):
    """P (v = 0, so virial only) against -dF/dV under homogeneous scaling of box and
    positions; the FD step 1e-6 in the scale factor gives ~1e-10 relative noise."""
    n = 10 if dim == 2 else 6
    box, x, m = random_config(dim, n_per_side=n, seed=3)
    sys = make_system(box, x, m, newton=newton)
    sys.evaluate()
    p = sys.pressure()
    vol = np.prod(box)
    hs = 1e-6
    e = []
    for s in (1 + hs, 1 - hs):
        sc = make_system(tuple(b * s for b in box), x * s, m, newton=newton)
        sc.evaluate()
        e.append(sc.energy())
        sc.close()
    dv = vol * ((1 + hs) ** dim - (1 - hs) ** dim)
    p_fd = -(e[0] - e[1]) / dv
    assert abs(p - p_fd) < 1e-6 * abs(p_fd), (p, p_fd)


def test_peratom_virial_sums_to_global(make_system):
    """compute stress/atom (virial part) summed over atoms = -P V d for v = 0
    (per-atom tallies of the non-central pair forces; 1e-10 relative = summation
    round-off over ~1e4 pair terms)."""
    from lammps import LMP_STYLE_ATOM, LMP_TYPE_ARRAY

    for dim in (2, 3):
        box, x, m = random_config(dim, n_per_side=10 if dim == 2 else 6, seed=9)
        sys = make_system(box, x, m)
        sys.lmp.command("compute sa all stress/atom NULL virial")
        sys.evaluate()
        p = sys.pressure()
        sa = sys.lmp.numpy.extract_compute("sa", LMP_STYLE_ATOM, LMP_TYPE_ARRAY)
        trace = sa[: len(x), :dim].sum()
        assert abs(-trace / (dim * np.prod(box)) - p) < 1e-10 * abs(p)


def test_ghost_masses_follow_changes_at_fixed_positions(make_system):
    """Masses changed from Python between two evaluations at fixed positions reach the
    ghost atoms: the energy after the change equals that of a fresh instance, also
    when only forces are recomputed ('run 1 pre no post no', no ghost rebuild)."""
    box, x, m = random_config(2, n_per_side=10, seed=21)
    sys = make_system(box, x, m)
    sys.evaluate()
    m2 = m * np.random.default_rng(1).uniform(0.8, 1.2, len(m))
    sys.set_masses(m2)
    sys.lmp.command("run 1 pre no post no")
    f_fast = sys.forces()
    sys.evaluate()
    e_after = sys.energy()
    fresh = make_system(box, x, m2)
    fresh.evaluate()
    assert abs(e_after - fresh.energy()) <= 1e-12 * abs(fresh.energy())
    np.testing.assert_allclose(f_fast, fresh.forces(), rtol=0, atol=1e-12 * np.abs(fresh.forces()).max())


def test_custom_arrays_grow_with_the_atom_arrays(make_system):
    """Regression: the per-atom custom arrays of the style (density, split parts) must
    follow atom->nmax when local + ghost atoms outgrow it (16384 atoms here; this
    wrote past the end of the density array before the fix)."""
    x = square_lattice((8.0, 8.0), 0.0625)
    m = np.full(len(x), 2 * 0.0625**2)
    sys = make_system((8.0, 8.0), x, m, sigma=0.075, split=True)
    sys.evaluate()
    rho = sys.density()
    # uniform lattice: rho = 2 up to the truncation of the kernel at 3 sigma (~1e-4)
    assert np.allclose(rho, 2.0, rtol=1e-3)
    fc, ff, mu = sys.split_forces()
    assert np.abs(fc).max() < 1e-8 and np.all(np.isfinite(mu))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["gaussian", "tapered"])
def test_kernel_normalization_matches_numpy(make_system, dim, kernel):
    """A uniform lattice of masses m = rho0 * spacing^d has SPH density rho0 up to the
    lattice-sum error of a kernel 2 spacings wide (1e-5 here), for both kernels: the
    C++ normalization constant equals the numpy one (pyworkflow.physics.kernel.norm)."""
    from pyworkflow.physics.kernel import Kernel

    h = 0.25
    box = (4.0,) * dim if dim == 2 else (3.0,) * dim
    x = square_lattice(box, h)
    sys = make_system(box, x, np.full(len(x), 1.7 * h**dim), sigma=2 * h, cutoff=4 * h * 1.5, kernel=kernel)
    sys.evaluate()
    assert np.allclose(sys.density(), 1.7, rtol=2e-4)
    # and the numpy kernel summed over the same lattice gives the same density
    k = Kernel(dim, 2 * h, 6 * h, kernel == "tapered")
    W, _ = k.matrices(x[:1], x, box)
    assert W.sum() * 1.7 * h**dim == pytest.approx(sys.density()[0], rel=1e-12)
