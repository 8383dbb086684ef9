"""sph/korteweg walls: ``pair_coeff J J solid`` and ``pair_coeff I J wall eps_w``.

The model (doc "Walls and wetting"): the masses of the solid atoms s count in the
density and gradient of the fluid atoms, rho_i = sum_{j fluid or solid} m_j W_ij,
solid atoms carry no free energy of their own, and every fluid-solid pair adds
eps_w m_i m_s W_is:

    F_h = sum_{i fluid} m_i [ f(rho_i)/rho_i + kappa |g_i|^2/(2 rho_i) + eps_w psi_i ],
    psi_i = sum_{s solid} m_s W(r_i - r_s).

Checked here against independent facts: central finite differences of the pair
energy (forces on fluid and wall atoms, dF_h/dm), a numpy evaluation of the formula
above written from the documentation (not from the plugin), the friction of fluid-wall
pairs written out in numpy, the pair noise's covariance against 2 kT R/dt with R
measured from the friction itself (fluctuation-dissipation), total momentum, and the
bad pair_coeff values.

Tolerances.  Finite differences (h = 1e-5): truncation h^2 |E'''|/6 and round-off
eps |E|/h are both ~1e-9 of the largest force (see test_pair_fd.py), so 1e-6 relative
is three orders above the noise while a wrong or missing term is an O(1) error.  The
numpy energy and friction are the same sums in another order: 1e-12 relative.  The
noise covariance from N = 3000 draws has a relative standard error sqrt(2/N) = 2.6 %
on the diagonal: 12 % is 4.7 standard errors.
"""

from __future__ import annotations

import numpy as np
import pytest

import lammps
from conftest import documented_kernel
from pyworkflow.lammps.session import PairSettings, ParticleSystem

SIGMA = 0.6
KAPPA = 1.0
FE = ("doublewell", 0.5, 1.0, 3.0)
H = 1e-5
TOL_FD = 1e-6


def wall_config(dim, seed=0, jitter=0.1, spacing=0.5, solid_below=1.5, rho_s=2.0):
    """A periodic box with a solid slab (y < solid_below, a square/cubic lattice of
    type-2 atoms of density rho_s) and jittered fluid atoms of random masses above it."""
    L = [5.0, 6.0] if dim == 2 else [4.0, 4.0, 4.0]
    axes = [np.arange(spacing / 2, Lk, spacing) for Lk in L]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    solid = g[:, 1] < solid_below
    rng = np.random.default_rng(seed)
    x = g + np.where(solid[:, None], 0.0, rng.uniform(-jitter, jitter, g.shape))
    m = np.where(solid, rho_s * spacing**dim, rng.uniform(0.6, 1.4, len(g)) * 1.5 * spacing**dim)
    types = np.where(solid, 2, 1)
    return tuple(L), x, m, types, solid


def wall_system(dim, eps, seed=0, newton=True, kernel="tapered", **kw):
    box, x, m, types, solid = wall_config(dim, seed=seed)
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, kernel=kernel, **kw)
    coeffs = ("pair_coeff 2 2 solid", f"pair_coeff 1 2 wall {eps!r}")
    s = ParticleSystem(box, x, m, pair, types=types, coeffs=coeffs, newton=newton)
    return s, x, m, solid


def fd_force(s, x, k, a):
    e = []
    for sg in (+1, -1):
        xp = x.copy()
        xp[k, a] += sg * H
        s.set_positions(xp)
        s.evaluate()
        e.append(s.energy())
    s.set_positions(x)
    return -(e[0] - e[1]) / (2 * H)


@pytest.mark.parametrize(
    "dim,eps,newton,kernel,stab",
    [
        (2, -0.4, True, "tapered", 0.0),
        (2, 0.3, False, "tapered", 0.0),
        (2, -0.4, True, "gaussian", 0.0),
        (3, -0.25, True, "tapered", 0.0),
        (3, 0.5, False, "gaussian", 0.0),
        (2, -0.4, True, "tapered", 0.7),
        (2, 0.3, False, "gaussian", 0.7),
        (3, -0.25, True, "tapered", 0.5),
    ],
)
def test_wall_forces_are_minus_gradient_of_energy(dim, eps, newton, kernel, stab):
    """F = -dF_h/dr for fluid atoms near the wall and for the wall atoms themselves
    (also with the 'stabilize' penalty, whose sums run over fluid pairs)."""
    s, x, m, solid = wall_system(dim, eps, seed=dim, newton=newton, kernel=kernel, stabilize=stab)
    try:
        s.evaluate()
        f = s.forces()
        y = x[:, 1]
        near = np.where(~solid & (y < 1.5 + 3 * SIGMA))[0]
        surface = np.where(solid & (y > 1.5 - 3 * SIGMA))[0]
        rng = np.random.default_rng(11)
        atoms = np.concatenate([rng.choice(near, 6, replace=False),
                                rng.choice(surface, 4, replace=False)])
        fd = np.array([[fd_force(s, x, k, a) for a in range(dim)] for k in atoms])
        scale = np.abs(f).max()
        err = np.abs(fd - f[atoms]).max() / scale
        assert err < TOL_FD, f"max |F - F_fd| / max|F| = {err:.3g}"
        # the wall atoms feel the reaction: not zero, and the total force vanishes
        assert np.abs(f[surface]).max() > 1e-3 * scale
        assert np.abs(f.sum(axis=0)).max() < 1e-11 * scale * len(f)
    finally:
        s.close()


@pytest.mark.parametrize("stab,newton", [(0.0, True), (0.7, True), (0.7, False)])
def test_wall_chemical_potential_is_mass_derivative(stab, newton):
    """split yes: mu_k = dF_h/dm_k for fluid and wall atoms (the wall term eps_w m_i m_s W
    in both; with 'stabilize', its fluid-only sums)."""
    s, x, m, solid = wall_system(2, -0.4, seed=5, split=True, stabilize=stab, newton=newton)
    try:
        s.evaluate()
        _, _, mu = s.split_forces()
        y = x[:, 1]
        atoms = list(np.where(~solid & (y < 2.6))[0][:5]) + list(np.where(solid & (y > 0.9))[0][:4])
        hm = 1e-6 * m.mean()
        for k in atoms:
            e = []
            for sg in (+1, -1):
                mm = m.copy()
                mm[k] += sg * hm
                s.set_masses(mm)
                s.evaluate()
                e.append(s.energy())
            fd = (e[0] - e[1]) / (2 * hm)
            assert mu[k] == pytest.approx(fd, rel=1e-6, abs=1e-6 * np.abs(mu).max())
        s.set_masses(m)
    finally:
        s.close()


def numpy_fh(box, x, m, solid, eps, rc, dim, stab=0.0):
    """F_h of the documentation with the cut Gaussian kernel, written out in numpy
    (minimum image; the box is larger than 2 rc); with stab, + (stab/2) sum_i D_i^2/n_i
    over the fluid atoms, D_i = m_i n_i - rho^f_i with n_i and rho^f_i sums over fluid
    atoms only."""
    d = x[:, None, :] - x[None, :, :]
    d -= np.asarray(box) * np.round(d / np.asarray(box))
    r2 = (d**2).sum(-1)
    W = documented_kernel(r2, SIGMA, rc, dim, tapered=False)
    gradW = -(2.0 / SIGMA**2) * W[:, :, None] * d  # grad W(r_i - r_j)
    A, rv, rl = FE[1:]
    fl = ~solid
    rho = W[fl] @ m  # fluid atoms: every mass, solid ones included
    g = np.einsum("ijk,j->ik", gradW[fl], m)
    psi = W[fl][:, solid] @ m[solid]
    f = A * (rho - rv) ** 2 * (rho - rl) ** 2
    E = float(np.sum(m[fl] * (f / rho + KAPPA * (g**2).sum(1) / (2 * rho) + eps * psi)))
    if stab:
        n = W[fl][:, fl].sum(1)
        D = m[fl] * n - W[fl][:, fl] @ m[fl]
        E += 0.5 * stab * float(np.sum(D * D / n))
    return E, psi


@pytest.mark.parametrize("eps", [0.0, -0.35, 0.2])
def test_wall_energy_matches_numpy(eps):
    """The pair energy with a wall equals the documented F_h evaluated in numpy, for
    eps_w = 0 (the solid only in the density) and eps_w != 0; and the wall term is
    linear in eps_w: E(eps) - E(0) = eps sum_i m_i psi_i exactly."""
    dim = 2
    box, x, m, types, solid = wall_config(dim, seed=9)
    rc = 3 * SIGMA
    energies = {}
    for e in (0.0, eps):
        pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, kernel="gaussian")
        with ParticleSystem(box, x, m, pair, types=types,
                            coeffs=("pair_coeff 2 2 solid", f"pair_coeff 1 2 wall {e!r}")) as s:
            s.evaluate()
            energies[e] = s.energy()
            ref, psi = numpy_fh(box, x, m, solid, e, rc, dim)
            assert energies[e] == pytest.approx(ref, rel=1e-12)
            # the solid atoms report their own density (solid masses only)
            d = x[solid][:, None, :] - x[solid][None, :, :]
            d -= np.asarray(box) * np.round(d / np.asarray(box))
            Wss = documented_kernel((d**2).sum(-1), SIGMA, rc, dim, tapered=False)
            np.testing.assert_allclose(s.density()[solid], Wss @ m[solid], rtol=1e-12)
    wall_term = float(np.sum(m[~solid] * psi))
    assert wall_term > 1.0  # the fluid near the wall sees the solid
    assert energies[eps] - energies[0.0] == pytest.approx(eps * wall_term, rel=1e-9, abs=1e-12)
    # a solid slab of density 2 next to the fluid: with eps_w = 0 the energy differs from
    # that of the same atoms all fluid (the solid atoms carry no energy of their own)
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, kernel="gaussian")
    with ParticleSystem(box, x, m, pair) as s:
        s.evaluate()
        assert abs(s.energy() - energies[0.0]) > 1.0


def fluid_wall_friction_numpy(box, x, m, v, solid, eta, dim):
    """Friction on every atom from the fluid-solid pairs alone (tapered kernel written out):
    -gamma [v_ij + (d+2) e (e.v_ij)], gamma = m_i m_s (-W'/r)/(rho_i rho_s) eta(rho_i),
    rho_s the solid atom's own density (solid masses only)."""
    rc = 3 * SIGMA
    Q = (rc / SIGMA) ** 2
    d = x[:, None, :] - x[None, :, :]
    d -= np.asarray(box) * np.round(d / np.asarray(box))
    r2 = (d**2).sum(-1)
    W = documented_kernel(r2, SIGMA, rc, dim, tapered=True)
    c = documented_kernel(0.0, SIGMA, rc, dim, tapered=True) / (1 - np.exp(-Q) * (1 + Q + Q * Q / 2))
    u = r2 / SIGMA**2
    # -W'/r = (2/sigma^2) c [e^-u - e^-Q (1 - (u - Q))]  (d/du of the tapered shape)
    g1 = np.where(r2 < rc * rc, (2 / SIGMA**2) * c * (np.exp(-u) - np.exp(-Q) * (1 - (u - Q))), 0.0)
    fl = ~solid
    rho = np.where(fl, W @ m, W[:, solid] @ m[solid])
    ev, el = eta
    rv, rl = FE[2], FE[3]
    etai = np.maximum(ev + (el - ev) * (rho - rv) / (rl - rv), min(ev, el))
    out = np.zeros_like(x)
    for i in np.where(fl)[0]:
        for s_ in np.where(solid & (r2[i] < rc * rc))[0]:
            gam = m[i] * m[s_] * g1[i, s_] / (rho[i] * rho[s_]) * etai[i]
            vij = v[i] - v[s_]
            e = d[i, s_]
            fr = -gam * (vij + (dim + 2) * e * (e @ vij) / r2[i, s_])
            out[i] += fr
            out[s_] -= fr
    return out


def test_wall_friction_is_no_slip_and_conserves_momentum():
    """Fluid moving along a wall at rest: the fluid-fluid friction vanishes (uniform
    flow), so the friction is that of the fluid-wall pairs, equal to its numpy form
    (the fluid's eta, the solid's own density), decelerating the fluid, with the opposite
    force on the wall (total friction zero to round-off)."""
    dim = 2
    box, x, m, types, solid = wall_config(dim, seed=4)
    v = np.zeros_like(x)
    v[~solid, 0] = 1.0
    eta = (1.0, 3.0)
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=eta, split=True)
    with ParticleSystem(box, x, m, pair, types=types, velocities=v,
                        coeffs=("pair_coeff 2 2 solid", "pair_coeff 1 2 wall -0.2")) as s:
        s.evaluate()
        _, ff, _ = s.split_forces()
    ref = fluid_wall_friction_numpy(box, x, m, v, solid, eta, dim)
    scale = np.abs(ref).max()
    assert scale > 0.1
    np.testing.assert_allclose(ff, ref, rtol=0, atol=1e-12 * scale * 10)
    assert ff[~solid, 0].sum() < -0.1 * scale  # decelerated along the flow
    assert ff[solid, 0].sum() > 0.1 * scale  # the wall is dragged along
    assert np.abs(ff.sum(axis=0)).max() < 1e-12 * np.abs(ff).sum()


def test_wall_decelerates_the_fluid_and_stays_put():
    """Dynamics with the fluid integrated and the wall not: the fluid's momentum along
    the wall decays, the wall atoms do not move, fluid + wall momentum (the wall's from
    the impulse of its forces) is conserved."""
    dim = 2
    box, x, m, types, solid = wall_config(dim, seed=4, jitter=0.0)
    v = np.zeros_like(x)
    v[~solid, 0] = 0.1
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(1.0, 1.0))
    with ParticleSystem(box, x, m, pair, types=types, velocities=v, timestep=0.005,
                        coeffs=("pair_coeff 2 2 solid", "pair_coeff 1 2 wall 0.0")) as s:
        s.lmp.command("group fluid type 1")
        s.lmp.command("fix nve fluid nve")
        p0 = float(np.sum(m[~solid] * v[~solid, 0]))
        impulse = 0.0
        for _ in range(20):
            s.lmp.command("run 10 post no")
            impulse += 10 * 0.005 * float(s.forces()[solid, 0].sum())  # rough: end-point rule
        vn = s.velocities_now()
        xn = s.positions_now()
    p1 = float(np.sum(m[~solid] * vn[~solid, 0]))
    assert p1 < 0.8 * p0
    np.testing.assert_array_equal(xn[solid], x[solid])
    # the wall's impulse balances the fluid's loss (to the quadrature of the impulse)
    assert impulse == pytest.approx(p0 - p1, rel=0.1)


def test_wall_noise_satisfies_fluctuation_dissipation():
    """One fluid atom inside a wall region (only wall neighbours; wall and atom fixed):
    its pair noise has the covariance 2 kT R / dt, with R the friction matrix of its
    fluid-wall pairs measured from the friction force at unit velocities."""
    dim = 2
    spacing = 0.5
    L = (4.0, 4.0)
    axes = [np.arange(spacing / 2, Lk, spacing) for Lk in L]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    k0 = int(np.argmin(((x - [2.25, 2.25]) ** 2).sum(1)))
    x[k0] += [0.11, -0.07]  # off the lattice site: anisotropic R
    types = np.full(len(x), 2)
    types[k0] = 1
    m = np.full(len(x), 2.0 * spacing**2)
    m[k0] = 0.3
    kT, dt = 0.02, 0.01
    coeffs = ("pair_coeff 2 2 solid", "pair_coeff 1 2 wall -0.3")
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(1.0, 2.0), split=True)
    R = np.zeros((dim, dim))
    with ParticleSystem(L, x, m, pair, types=types, coeffs=coeffs, timestep=dt) as s:
        for a in range(dim):
            v = np.zeros_like(x)
            v[k0, a] = 1.0
            s.set_velocities(v)
            s.evaluate()
            R[:, a] = -s.split_forces()[1][k0]
    assert np.all(np.linalg.eigvalsh(R) > 0) and abs(R[0, 1]) > 1e-3 * R[0, 0]
    np.testing.assert_allclose(R, R.T, rtol=1e-10, atol=1e-14)
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(1.0, 2.0), kT=kT, seed=77, split=True)
    N = 3000
    draws = np.zeros((N, dim))
    with ParticleSystem(L, x, m, pair, types=types, coeffs=coeffs, timestep=dt) as s:
        s.evaluate()
        ptr = s.lmp.numpy.extract_atom("f")
        ids = s.lmp.numpy.extract_atom("id")
        loc = int(np.where(ids == k0 + 1)[0][0])
        fc = s.split_forces()[0][k0]
        for n in range(N):
            s.lmp.command("run 1 pre no post no")
            ptr = s.lmp.numpy.extract_atom("f")
            draws[n] = ptr[loc, :dim] - fc  # v = 0: no friction, fixed positions
        total = s.forces().sum(axis=0)
    cov = draws.T @ draws / N
    want = 2 * kT * R / dt
    assert np.abs(draws.mean(0)).max() < 5 * np.sqrt(np.diag(want) / N).max()
    np.testing.assert_allclose(np.diag(cov), np.diag(want), rtol=0.12)
    assert abs(cov[0, 1] - want[0, 1]) < 0.12 * np.sqrt(want[0, 0] * want[1, 1])
    assert np.abs(total).max() < 1e-10 * np.abs(draws).max()


# -- pair_coeff input -----------------------------------------------------------------------

def two_type_box():
    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    L.commands_string(
        """
        units lj
        dimension 2
        atom_style atomic
        region b block 0 5 0 5 -0.5 0.5
        create_box 3 b
        lattice sq 4.0
        create_atoms 1 box
        set type 1 type/fraction 2 0.3 5
        mass * 0.25
        comm_modify vel yes
        pair_style sph/korteweg sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0
        pair_coeff * *
        """
    )
    return L


@pytest.mark.parametrize(
    "cmds,message",
    [
        (["pair_coeff 1 2 wall abc"], r"abc"),
        (["pair_coeff 1 2 wall"], r"'pair_coeff 1 2 wall eps_w' takes one value, got 0"),
        (["pair_coeff 1 2 wall 0.1 0.2"], r"takes one value, got 2"),
        (["pair_coeff 1 2 wall inf"], r"instead of 'inf'"),
        (["pair_coeff 2 2 solid 1.0"], r"'pair_coeff 2 2 solid' takes no value or 'mirror', got '1.0'"),
        (["pair_coeff 1 2 solid"], r"give the same types twice, 'pair_coeff I I solid' \(got 1 2\)"),
        (["pair_coeff 1 2 glue 3"], r"unknown pair_coeff keyword 'glue'"),
        (["pair_coeff 1 2 wall -0.1", "run 0"], r"'pair_coeff 1 2 wall -0.1' needs one fluid and one solid "
                                                r"type, but types 1 and 2 are both fluid"),
        (["pair_coeff 1*2 1*2 solid", "pair_coeff 1 2 wall 0.5", "run 0"], r"types 1 and 2 are both solid"),
    ],
)
def test_bad_wall_coefficients(cmds, message):
    L = two_type_box()
    with pytest.raises(Exception, match=message):
        for c in cmds:
            L.command(c)
    L.close()


@pytest.mark.parametrize("newton", [True, False])
def test_stabilize_with_a_wall_matches_numpy(newton):
    """'stabilize eps' with a wall: the penalty's n_i and rho_i are sums over fluid pairs
    (the wall neither adds to nor removes from it): F_h equals its numpy form, and the
    penalty vanishes for equal fluid masses whatever the solid's masses."""
    dim = 2
    box, x, m, types, solid = wall_config(dim, seed=9)
    rc = 3 * SIGMA
    for masses in (m, np.where(solid, m, 0.4)):
        energies = []
        for stab in (0.0, 0.8):
            pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, kernel="gaussian", stabilize=stab)
            with ParticleSystem(box, x, masses, pair, types=types, newton=newton,
                                coeffs=("pair_coeff 2 2 solid", "pair_coeff 1 2 wall -0.3")) as s:
                s.evaluate()
                energies.append(s.energy())
                assert energies[-1] == pytest.approx(numpy_fh(box, x, masses, solid, -0.3, rc, dim, stab)[0],
                                                     rel=1e-12)
        if masses is m:
            assert energies[1] - energies[0] > 1e-3
        else:
            assert energies[1] - energies[0] == pytest.approx(0.0, abs=1e-12 * abs(energies[0]))


@pytest.mark.parametrize("kind", ["solid", "solid mirror"])
def test_wall_settings_survive_restart_and_data_file(tmp_path, kind):
    """write_restart / read_restart and write_data keep the solid types (and the mirror
    flag) and eps_w: the energy after reading equals the energy before, and the data
    file written after reading names the same kind."""
    L = two_type_box()
    L.commands_string(
        f"""
        pair_coeff 3 3 {kind}
        pair_coeff 1 3 wall -0.4
        pair_coeff 2 3 wall 0.25
        set type 1 type/fraction 3 0.2 7
        run 0
        """
    )
    e0 = L.get_thermo("pe")
    L.command(f"write_restart {tmp_path / 'w.restart'}")
    L.command(f"write_data {tmp_path / 'w.data'} pair ij")
    L.close()
    text = (tmp_path / "w.data").read_text()
    assert f"3 3 {kind}\n" in text and "1 3 wall -0.4" in text and "2 3 wall 0.25" in text
    for how in ("restart", "data"):
        L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        if how == "restart":
            L.command(f"read_restart {tmp_path / 'w.restart'}")
        else:
            L.commands_string(
                f"""
                units lj
                dimension 2
                atom_style atomic
                pair_style sph/korteweg sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0
                read_data {tmp_path / 'w.data'}
                """
            )
        L.command("comm_modify vel yes")
        L.command("run 0")
        assert L.get_thermo("pe") == pytest.approx(e0, rel=1e-12), how
        L.command(f"write_data {tmp_path / 'again.data'} pair ij")
        assert f"3 3 {kind}\n" in (tmp_path / "again.data").read_text(), how
        L.close()


def test_walls_under_pair_hybrid_overlay():
    """The wall settings pass through pair hybrid/overlay (pair_coeff I J sph/korteweg
    solid | wall eps_w): energy and forces equal those of the plain style."""
    box, x, m, types, solid = wall_config(2, seed=3)
    coeffs = ("pair_coeff 2 2 solid", "pair_coeff 1 2 wall -0.3")
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(1.0, 2.0))
    out = []
    for hybrid in (False, True):
        with ParticleSystem(box, x, m, pair, types=types, coeffs=coeffs) as s:
            if hybrid:
                s.lmp.commands_string(
                    pair.command().replace("pair_style sph/korteweg", "pair_style hybrid/overlay sph/korteweg")
                    + " lj/cut 1.0\n"
                    "pair_coeff * * sph/korteweg\n"
                    "pair_coeff 2 2 sph/korteweg solid\n"
                    "pair_coeff 1 2 sph/korteweg wall -0.3\n"
                    "pair_coeff * * lj/cut 0.0 0.5\n"
                )
            s.evaluate()
            out.append((s.energy(), s.forces()))
    assert out[1][0] == pytest.approx(out[0][0], rel=1e-14)
    assert np.abs(out[1][1] - out[0][1]).max() <= 1e-13 * np.abs(out[0][1]).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_walls_agree_over_newton_and_ranks(tmp_path, dim):
    """Walls with friction, noise, stabilize and split: newton on/off and 1 or 2 MPI
    ranks give the same energy, forces, split parts, per-atom energies and densities
    to 1e-10 relative (the ghost communication of the solid's density share, psi and the
    penalty's c_i; the decompositions only reorder sums, ~1e-14)."""
    import json
    import os
    import subprocess
    import sys

    box, x, m, types, solid = wall_config(dim, seed=6)
    v = np.random.default_rng(2).normal(0, 0.1, x.shape)
    v[solid] = 0.0
    here = os.path.dirname(os.path.abspath(__file__))
    base = dict(sigma=SIGMA, kappa=KAPPA, eta=[1.0, 3.0], kT=0.05, seed=91, split=True, stabilize=0.4,
                coeffs=["pair_coeff 2 2 solid", "pair_coeff 1 2 wall -0.3"])
    res = {}
    for tag, newton, nprocs in (("on1", True, 1), ("off1", False, 1), ("on2", True, 2), ("off2", False, 2)):
        inp, out = tmp_path / f"in_{tag}.npz", tmp_path / f"out_{tag}.npz"
        np.savez(inp, box=np.array(box), x=x, m=m, v=v, types=types,
                 settings=json.dumps(dict(base, newton=newton)))
        cmd = [sys.executable, os.path.join(here, "helpers", "mpi_eval.py"), str(inp), str(out)]
        if nprocs > 1:
            cmd = [os.path.join(os.path.dirname(sys.executable), "mpirun"), "-np", str(nprocs)] + cmd
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        res[tag] = dict(np.load(out))
        assert int(res[tag]["nprocs"]) == nprocs
    ref = res["on1"]
    for tag in ("off1", "on2", "off2"):
        for key in ("energy", "pressure", "f", "fc", "ff", "mu", "pe_atom", "rho"):
            a, b = np.asarray(res[tag][key]), np.asarray(ref[key])
            err = np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
            assert err < 1e-10, (tag, key, err)


def test_walls_in_the_multi_image_mode():
    """'images K' (the path method's evaluation of K mass/velocity sets at fixed positions)
    with walls and stabilize: each image's F^C, friction, mu and F_h equal those of an
    ordinary call with that image's masses and velocities (1e-12; the pairs and kernel
    values of the first image are reused, psi_i is recomputed per image)."""
    import ctypes

    dim, K = 2, 2
    box, x, m, types, solid = wall_config(dim, seed=8)
    rng = np.random.default_rng(5)
    M = np.array([m, np.where(solid, m, m * rng.uniform(0.8, 1.2, len(m)))])
    V = rng.normal(0, 0.2, (K, len(m), dim))
    V[:, solid] = 0.0
    coeffs = ("pair_coeff 2 2 solid", "pair_coeff 1 2 wall -0.3")
    kw = dict(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(1.0, 2.0), split=True, stabilize=0.4)
    ref = []
    with ParticleSystem(box, x, m, PairSettings(**kw), types=types, coeffs=coeffs) as s:
        for k in range(K):
            s.set_masses(M[k])
            s.set_velocities(V[k])
            s.evaluate()
            ref.append((s.energy(),) + s.split_forces())
    with ParticleSystem(box, x, m, PairSettings(**kw, extra=f"images {K}"), types=types, coeffs=coeffs,
                        sort=False) as s:
        np_ = s.lmp.numpy
        n = len(m)
        np_.extract_atom("d2_sphk_mimg")[:n] = M.T
        vimg = np_.extract_atom("d2_sphk_vimg")[:n].reshape(n, K, 3)
        vimg[:, :, :dim] = V.transpose(1, 0, 2)
        f = s.lmp.lib.lammps_extract_pair
        f.restype = ctypes.POINTER(ctypes.c_double)
        f.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        nactive, eimage = f(s.lmp.lmp, b"nactive"), f(s.lmp.lmp, b"eimage")
        nactive[0] = float(K)
        s.lmp.command("run 0 post no")
        fcimg = np_.extract_atom("d2_sphk_fcimg")[:n].reshape(n, K, 3)
        ffimg = np_.extract_atom("d2_sphk_ffimg")[:n].reshape(n, K, 3)
        muimg = np_.extract_atom("d2_sphk_muimg")[:n]
        for k in range(K):
            e, fc, ff, mu = ref[k]
            assert eimage[k] == pytest.approx(e, rel=1e-12)
            for a, b in ((fcimg[:, k, :dim], fc), (ffimg[:, k, :dim], ff), (muimg[:, k], mu)):
                assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert abs(ref[1][0] - ref[0][0]) > 1e-3  # the images differ


def test_particle_young_angle_follows_the_continuum():
    """The particles' planar tensions (a fixed square lattice, dx = 0.5, sigma = 1.2 dx, a
    wall slab of density 2 and a fluid column whose masses minimize F_h at coexistence,
    stabilize 0.16, the column's middle rows held at the bulk density) give the Young angle
    of pyworkflow.continuum.wall's map within 5 degrees at eps_w for 60 and 120 degrees
    (measured 63.5 and 122.6: analysis/study_wall_tensions.py), and gamma_lv within 1.5 %
    of the analytic 4/3 (measured -0.8 %).  An independent check of the map: the particles
    never call the continuum code."""
    import math

    from pyworkflow.continuum.wall import PlanarWall
    from pyworkflow.physics.kernel import Kernel
    from pyworkflow.physics.models import DoubleWell

    dx, sigma, stab = 0.5, 0.6, 0.16
    rows, nx, ny = 5, 10, 32
    g = np.array([((i + 0.5) * dx, (j + 0.5) * dx) for i in range(nx) for j in range(ny + rows)])
    box = (nx * dx, (ny + rows) * dx)

    from pyworkflow.testing.reference import minimize_masses

    def relax(s, m0, free):
        return minimize_masses(s, m0, free, 1e-9, maxiter=5000, ftol=1e-15, gtol=1e-11)[0].fun

    pair = PairSettings(sigma=sigma, kappa=KAPPA, fe=FE, split=True, stabilize=stab)
    # gamma_lv: a liquid slab in vapor, two interfaces, no wall
    lv = g[:, 1] < ny * dx
    x = g[lv]
    y = x[:, 1]
    L = ny * dx
    held = (np.abs(y - 0.5 * L) < dx) | (np.minimum(y, L - y) < dx)
    rho0 = 1.0 + (np.tanh(y - 0.25 * L) - np.tanh(y - 0.75 * L))
    rho0 = np.where(np.abs(y - 0.5 * L) < dx, 3.0, np.where(np.minimum(y, L - y) < dx, 1.0, rho0))
    with ParticleSystem((box[0], L), x, rho0 * dx * dx, pair) as s:
        glv = relax(s, rho0 * dx * dx, ~held) / (2 * box[0])
    assert glv == pytest.approx(4.0 / 3.0, rel=0.015)
    # the wall: rows of type 2 at the bottom, the fluid column above (two faces, periodic)
    solid = g[:, 1] < rows * dx
    types = np.where(solid, 2, 1)
    ymid = 0.5 * (rows * dx + box[1])
    free = ~solid & (np.abs(g[:, 1] - ymid) > dx)
    pw = PlanarWall(DoubleWell(A=0.5, rho_v=1.0, rho_l=3.0), KAPPA, Kernel(2, sigma, 3 * sigma, True), 2.0)
    for theta in (60.0, 120.0):
        eps = pw.eps_for_angle(theta)
        gam = []
        for rb in (1.0, 3.0):
            m0 = np.where(solid, 2.0, rb) * dx * dx
            with ParticleSystem(box, g, m0, pair, types=types,
                                coeffs=("pair_coeff 2 2 solid", f"pair_coeff 1 2 wall {eps!r}")) as s:
                gam.append(relax(s, m0, free) / (2 * box[0]))
        realized = math.degrees(math.acos((gam[0] - gam[1]) / glv))
        assert realized == pytest.approx(theta, abs=5.0), (theta, realized)
