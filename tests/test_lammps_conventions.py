"""sph/korteweg and shear/forcing behave as stock LAMMPS styles do: hybrid exclusions
(`pair_coeff I J none`), the stress tensor a user reads (NEMD with fix deform), rRESPA,
the units of the noise temperature, the cutoff warning, and reset_timestep."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pyworkflow  # noqa: F401  (puts the plugin on LAMMPS_PLUGIN_PATH)
import lammps

from pyworkflow.physics.kernel import Kernel

STYLE = "sph/korteweg sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0"


OMP = ["-sf", "omp", "-pk", "omp", "2"]  # sph/korteweg/omp on 2 threads


def new(log=None, omp=False):
    args = ["-log", log or "none", "-screen", "none", "-nocite"]
    return lammps.lammps(cmdargs=args + (OMP if omp else []))


# -- pair_coeff I J none -------------------------------------------------------------------

TWO_LATTICES = """
    units lj
    dimension 2
    atom_modify map array
    region b block 0 6 0 6 -0.5 0.5
    create_box 2 b
    lattice sq 1.0 origin 0.0 0.0 0.0
    create_atoms 1 box
    lattice sq 1.0 origin 0.5 0.5 0.0
    create_atoms 2 box
    mass * 0.5
    comm_modify vel yes
    displace_atoms all random 0.07 0.07 0 4 units box
    thermo_modify norm no
"""


def two_lattices(pair_lines, keep=None, newton="on", omp=False):
    """Energy and per-ID forces of two interpenetrating lattices of types 1 and 2 (36
    atoms each, randomly displaced), optionally with the other type deleted."""
    L = new(omp=omp)
    try:
        L.command(f"newton {newton}")
        L.commands_string(TWO_LATTICES)
        L.commands_string(pair_lines)
        if keep is not None:
            L.command(f"group other type {3 - keep}")
            L.command("delete_atoms group other compress no")
        L.command("run 0 post no")
        e = L.get_thermo("pe")
        n = L.get_natoms()
        ids = np.ctypeslib.as_array(L.gather_atoms_concat("id", 0, 1)).copy()
        f = np.ctypeslib.as_array(L.gather_atoms_concat("f", 1, 3)).reshape(n, 3).copy()
        return e, dict(zip(ids.tolist(), f))
    finally:
        L.close()


@pytest.mark.parametrize("newton,omp", [("on", False), ("off", False), ("on", True)])
def test_pair_coeff_none_separates_the_types(newton, omp):
    """Under pair hybrid with `pair_coeff 1 2 none` the 1-2 pairs are out of the density
    and force sums: energy and forces equal those of the two types simulated alone (to
    1e-10 relative: the same pairs summed, only in another order); without the `none`
    line the types mix (LAMMPS's mixing rule) and the energy is that of `pair_coeff * *`."""
    hyb = f"pair_style hybrid {STYLE}\npair_coeff 1 1 sph/korteweg\npair_coeff 2 2 sph/korteweg\n"
    e_none, f_none = two_lattices(hyb + "pair_coeff 1 2 none", newton=newton, omp=omp)
    alone = f"pair_style {STYLE}\npair_coeff * *"
    e1, f1 = two_lattices(alone, keep=1, newton=newton, omp=omp)
    e2, f2 = two_lattices(alone, keep=2, newton=newton, omp=omp)
    assert abs(e_none - (e1 + e2)) <= 1e-10 * abs(e1 + e2), (e_none, e1, e2)
    ref = {**f1, **f2}
    assert sorted(ref) == sorted(f_none)
    scale = max(np.abs(v).max() for v in ref.values())
    for i, v in f_none.items():
        assert np.abs(v - ref[i]).max() <= 1e-10 * scale, (i, v, ref[i])
    e_mix, _ = two_lattices(hyb, newton=newton, omp=omp)
    e_all, _ = two_lattices(alone, newton=newton, omp=omp)
    assert abs(e_mix - e_all) <= 1e-10 * abs(e_all)
    assert abs(e_mix - e_none) > 0.1 * abs(e_none)  # the 1-2 pairs matter here


# -- the stress tensor: NEMD viscosity against the shear wave -------------------------------

LX, LY, DX, SIGMA, ETA, RHO0 = 8.0, 16.0, 0.5, 0.6, 1.0, 1.0


def sheared_lattice(lmp, triclinic):
    nx, ny = int(LX / DX), int(LY / DX)
    tilt = " 0 0 0" if triclinic else ""
    kind = "prism" if triclinic else "block"
    lmp.commands_string(f"""
        units lj
        dimension 2
        atom_modify map array
        region b {kind} 0 {LX} 0 {LY} -0.5 0.5{tilt}
        create_box 1 b
        lattice sq {1 / DX**2} origin 0.5 0.5 0.0
        create_atoms 1 box
        mass 1 {RHO0 * DX * DX}
        comm_modify vel yes
        pair_style {STYLE} eta {ETA} {ETA}
        pair_coeff * *
        thermo_modify norm no
        timestep 1e-9
    """)
    n = lmp.get_natoms()
    assert n == nx * ny
    x = np.ctypeslib.as_array(lmp.gather_atoms("x", 1, 3)).reshape(n, 3).copy()
    return n, x


def set_vx(lmp, n, vx):
    v = np.zeros((n, 3))
    v[:, 0] = vx
    lmp.scatter_atoms("v", 1, 3, np.ctypeslib.as_ctypes(v.ravel()))


def lattice_flux(x, rate, rho):
    """-(1/V) sum over pairs of y_ij f_x,ij for v_x = rate * y on the perfect lattice
    (numpy): f_x = -gamma_ij (alpha + beta e_x^2) rate y_ij, gamma_ij = m^2 (-W'/r) eta /
    rho^2, alpha = 1, beta = d + 2 = 4; the momentum flux of x-momentum through planes
    normal to y, i.e. the pxy of LAMMPS's convention for a flow u_x(y)."""
    kern = Kernel(2, SIGMA, 3 * SIGMA, True)
    m = RHO0 * DX * DX
    nr = int(math.ceil(3 * SIGMA / DX)) + 1
    ax = np.arange(-nr, nr + 1) * DX
    X, Y = np.meshgrid(ax, ax, indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    r2 = X * X + Y * Y
    keep = (r2 > 0) & (r2 < (3 * SIGMA) ** 2)
    X, Y, r2 = X[keep], Y[keep], r2[keep]
    _, dwdu = kern._w_and_dwdu(r2)
    g1 = -2.0 / SIGMA**2 * dwdu
    gam = m * m * g1 * ETA / rho**2
    # per atom, half of its pairs (each pair once): sum over all neighbours / 2
    per_atom = 0.5 * np.sum(Y * (-gam * (1 + 4 * X * X / r2) * rate * Y))
    return per_atom * len(x) / (LX * LY)


def test_nemd_viscosity_matches_the_shear_wave():
    """pxy under `fix deform xy erate R remap v` with the linear profile u_x = R y gives the
    style's viscosity: eta_NEMD = -pxy/R equals the exact lattice momentum flux (numpy,
    1e-9) and agrees with the viscosity of a shear wave v_x = U sin(k y) measured from the
    friction force (eta_wave = Gamma rho/k^2, Gamma = -sum F_x v_x / sum m v_x^2) within
    10 % (measured 0.9522 and 0.9466: ratio 1.006; both carry the square lattice's ~5 % anisotropy at
    sigma = 1.2 dx, so each is ~0.95 eta).  The old tally sum x_ij f_y gave 0.45 eta.
    Also: compute stress/atom sums to the global virial (same convention)."""
    rate = 1e-3
    L = new()
    try:
        n, x = sheared_lattice(L, triclinic=True)
        L.command(f"fix d all deform 1 xy erate {rate} remap v")
        L.command("fix i all nve")
        L.command("compute sa all stress/atom NULL virial")
        L.command("compute ssum all reduce sum c_sa[4]")
        L.command("thermo_style custom step pxy")
        set_vx(L, n, rate * x[:, 1])
        L.command("run 0 post no")  # h_rate is 0 without a run length:
        L.command("run 1 post no")  # its setup forces carry the ghost velocity offsets
        rho = float(np.ctypeslib.as_array(L.gather("d_sphk_rho", 1, 1)).mean())
        pxy = L.get_thermo("pxy")
        sxy = L.extract_compute("ssum", 0, 0) / (LX * LY)
    finally:
        L.close()
    eta_nemd = -pxy / rate
    exact = lattice_flux(x, rate, rho)
    assert abs(pxy - exact) <= 1e-6 * abs(exact), (pxy, exact)
    assert abs(-sxy - pxy) <= 1e-6 * abs(pxy), (sxy, pxy)

    k, U = 2 * math.pi / LY, 1e-3
    L = new()
    try:
        L.command("newton on")
        n, x = sheared_lattice(L, triclinic=False)
        vx = U * np.sin(k * x[:, 1])
        set_vx(L, n, vx)
        L.command("run 0 post no")
        f = np.ctypeslib.as_array(L.gather_atoms("f", 1, 3)).reshape(n, 3).copy()
        rho_w = float(np.ctypeslib.as_array(L.gather("d_sphk_rho", 1, 1)).mean())
    finally:
        L.close()
    m = RHO0 * DX * DX
    gamma = -np.sum(f[:, 0] * vx) / np.sum(m * vx * vx)
    eta_wave = gamma * rho_w / k**2
    print(f"eta_NEMD = {eta_nemd:.5f}, eta_wave = {eta_wave:.5f}, eta = {ETA}")
    assert abs(eta_nemd / eta_wave - 1) < 0.10, (eta_nemd, eta_wave)
    assert 0.85 < eta_wave / ETA < 1.0, eta_wave


# -- rRESPA ---------------------------------------------------------------------------------

def test_shear_forcing_refuses_respa():
    """fix shear/forcing implements no post_force_respa, so under run_style respa it would
    add no force (silently, before): it stops with a message instead; under verlet the
    same input forces the atoms."""
    base = f"""
        units lj
        dimension 2
        region b block 0 10 0 20 -0.5 0.5
        create_box 1 b
        lattice sq 1.0 origin 0.5 0.5 0.0
        create_atoms 1 box
        mass 1 1.0
        comm_modify vel yes
        pair_style {STYLE} eta 1 1
        pair_coeff * *
        fix s all shear/forcing c 0.05 nx 2 eps1 1.0 eps2 1.0
        fix n all nve
        fix e all enforce2d
    """
    L = new()
    try:
        L.commands_string(base)
        L.command("run_style respa 2 2 pair 2")
        with pytest.raises(Exception, match=r"shear/forcing s does not support run_style respa"):
            L.command("run 5")
    finally:
        L.close()
    L = new()
    try:
        L.commands_string(base)
        L.command("run 20")
        v = np.ctypeslib.as_array(L.gather_atoms("v", 1, 3))
        assert np.abs(v[0::3]).sum() > 1e-3  # measured 0.029
    finally:
        L.close()


# -- units of the noise temperature -----------------------------------------------------------

def noisy_forces(units, noise):
    L = new()
    try:
        L.commands_string(f"""
            units {units}
            dimension 2
            atom_modify map array
            region b block 0 12 0 12 -0.5 0.5
            create_box 1 b
            lattice sq 1.0 origin 0.5 0.5 0.0
            create_atoms 1 box
            mass 1 1.0
            velocity all create 0.0 1
            comm_modify vel yes
            pair_style {STYLE} cutoff 1.8 eta 1 1 {noise}
            pair_coeff * *
            timestep 0.001
            run 0 post no
        """)
        n = L.get_natoms()
        return np.ctypeslib.as_array(L.gather_atoms("f", 1, 3)).reshape(n, 3).copy()
    finally:
        L.close()


def test_temp_is_a_temperature_times_boltzmann():
    """`temp T` means k_B T = force->boltz * T, as for pair dpd and sdpd: in units real,
    `temp 300` draws the same noise as `kt 0.596...` (k_B = 0.0019872067 kcal/mol/K),
    bit for bit; in units lj (k_B = 1) `temp 0.05` equals `kt 0.05`.  (The style's
    noise force is sqrt(2 k_B T gamma/dt) times the numbers: the same k_B T and seed give
    the same forces.)  Before, `temp 300` in units real meant k_B T = 300 kcal/mol."""
    kb_real = 0.0019872067
    a = noisy_forces("real", "temp 300 seed 5")
    b = noisy_forces("real", f"kt {kb_real * 300!r} seed 5")
    c = noisy_forces("real", "kt 300 seed 5")
    assert np.abs(a).max() > 0
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.array_equal(noisy_forces("lj", "temp 0.05 seed 5"), noisy_forces("lj", "kt 0.05 seed 5"))


def test_temp_and_kt_together_are_refused():
    L = new()
    try:
        L.commands_string("units lj\nregion b block 0 4 0 4 0 4\ncreate_box 1 b")
        with pytest.raises(Exception, match=r"'temp T' \(a temperature\) or 'kt E' \(an energy\), not both"):
            L.command(f"pair_style {STYLE} eta 1 1 temp 1 seed 2 kt 1 seed 2")
    finally:
        L.close()


# -- warnings and reset_timestep ------------------------------------------------------------

def test_cutoff_below_two_sigma_warns(tmp_path):
    log = tmp_path / "log.lammps"
    L = new(str(log))
    try:
        L.commands_string(f"""
            units lj
            dimension 2
            region b block 0 8 0 8 -0.5 0.5
            create_box 1 b
            lattice sq 1.0 origin 0.5 0.5 0.0
            create_atoms 1 box
            mass 1 1.0
            pair_style {STYLE} cutoff 1.0
            pair_coeff * *
            run 0 post no
        """)
    finally:
        L.close()
    text = log.read_text()
    assert "cutoff 1 is below 2 sigma = 1.2" in text, text[-2000:]


@pytest.mark.parametrize("omp", [False, True])
def test_reset_timestep_draws_fresh_noise(tmp_path, omp):
    """The noise numbers are keyed by (seed, step, IDs); after `reset_timestep` back to a
    step already run, the style continues with a new epoch of numbers (and warns once)
    instead of repeating the old ones: the same state at step 0 gets a different noise
    force than at the first step 0; a second `run 0` at the same step keeps its numbers."""
    log = tmp_path / "log.lammps"
    L = new(str(log), omp=omp)
    try:
        L.commands_string(f"""
            units lj
            dimension 2
            atom_modify map array
            region b block 0 8 0 8 -0.5 0.5
            create_box 1 b
            lattice sq 1.0 origin 0.5 0.5 0.0
            create_atoms 1 box
            mass 1 1.0
            comm_modify vel yes
            pair_style {STYLE} eta 1 1 temp 0.05 seed 11
            pair_coeff * *
            timestep 0.001
            run 0 post no
        """)
        n = L.get_natoms()

        def grab(name):
            return np.ctypeslib.as_array(L.gather_atoms(name, 1, 3)).reshape(n, 3).copy()

        f0, x0, v0 = grab("f"), grab("x"), grab("v")
        L.command("run 0 post no")
        assert np.array_equal(grab("f"), f0)  # same step, same numbers
        L.command("fix n all nve")
        L.command("run 10 post no")
        L.command("unfix n")
        L.scatter_atoms("x", 1, 3, np.ctypeslib.as_ctypes(x0.ravel()))
        L.scatter_atoms("v", 1, 3, np.ctypeslib.as_ctypes(v0.ravel()))
        L.command("reset_timestep 0")
        L.command("run 0 post no")
        f1 = grab("f")
    finally:
        L.close()
    assert not np.allclose(f1, f0)
    assert np.isclose(np.abs(f1).mean(), np.abs(f0).mean(), rtol=0.3)  # same amplitude
    assert "the pair noise continues with fresh numbers (epoch 1)" in log.read_text()
