"""Every bad argument of sph/korteweg stops with a LAMMPS error that names it."""

from __future__ import annotations

import pytest

import pyworkflow  # noqa: F401
import lammps

GOOD = "sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0"


def box(rmass=True, vel=True):
    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    L.commands_string(
        """
        units lj
        dimension 2
        atom_style atomic
        region b block 0 5 0 5 -0.5 0.5
        create_box 1 b
        lattice sq 4.0
        create_atoms 1 box
        mass 1 0.25
        """
    )
    if rmass:
        L.command("fix m all property/atom rmass ghost yes")
        L.command("set group all mass 0.3")
    if vel:
        L.command("comm_modify vel yes")
    return L


@pytest.mark.parametrize(
    "args,message",
    [
        ("kappa 1.0 fe doublewell 0.5 1.0 3.0", "missing 'sigma'"),
        ("sigma -0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0", r"sigma = -0.6 must be > 0"),
        ("sigma 0 kappa 1.0 fe doublewell 0.5 1.0 3.0", r"sigma = 0 must be > 0"),
        ("sigma 0.6 fe doublewell 0.5 1.0 3.0", "missing 'kappa'"),
        ("sigma 0.6 kappa -1 fe doublewell 0.5 1.0 3.0", r"kappa = -1 must be >= 0"),
        ("sigma 0.6 kappa 1.0", "missing 'fe doublewell"),
        ("sigma 0.6 kappa 1.0 fe doublewell 0.5 3.0 3.0", r"rho_v = 3.0 must be smaller than liquid density rho_l = 3.0"),
        ("sigma 0.6 kappa 1.0 fe doublewell 0.5 4.0 3.0", r"rho_v = 4.0 must be smaller"),
        ("sigma 0.6 kappa 1.0 fe doublewell -0.5 1.0 3.0", r"A = -0.5 must be > 0"),
        ("sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0", "'fe doublewell' needs 4 value"),
        ("sigma 0.6 kappa 1.0 fe landau 1 2 3", "unknown free-energy model 'landau'"),
        ("sigma 0.6 kappa 1.0 fe vdw 1.0 3.0 -0.1", r"b = -0.1 must be > 0"),
        (GOOD + " cutoff 0.6", r"cutoff = 0.6 must be larger than sigma = 0.6"),
        (GOOD + " cutoff 0.3", r"cutoff = 0.3 must be larger than sigma"),
        (GOOD + " eta -1 2", r"eta values -1 2 must be >= 0"),
        (GOOD + " eta 1 2 temp -0.1 seed 5", r"noise temperature T = -0.1 must be finite and >= 0"),
        (GOOD + " eta 1 2 temp 0.1 seed 0", r"seed = 0 must be a positive integer"),
        (GOOD + " eta 1 2 temp 0.1 sed 5", r"expected 'temp T seed N', got 'sed'"),
        (GOOD + " temp 0.1 seed 5", r"noise \(k_B T = 0.1\) needs friction"),
        (GOOD + " colour blue", r"unknown keyword 'colour'"),
        (GOOD + " sigma abc", r"abc"),
        # an explicit cutoff is always checked (-1 used to fall back to 3 sigma)
        (GOOD + " cutoff -1", r"cutoff = -1 must be larger than sigma = 0.6"),
        (GOOD + " cutoff 0", r"cutoff = 0 must be larger than sigma"),
        # each keyword once (a repeated one used to take the last value silently)
        (GOOD + " cutoff 1.8 cutoff 1.2", r"keyword 'cutoff' given twice"),
        (GOOD + " eta 1 1 eta 2 2", r"keyword 'eta' given twice"),
        ("sigma 0.6 sigma 0.7 kappa 1.0 fe doublewell 0.5 1.0 3.0", r"keyword 'sigma' given twice"),
        (GOOD + " fe vdw 1.0 3.0 0.2", r"keyword 'fe' given twice"),
        (GOOD + " kernel tapered kernel gaussian", r"keyword 'kernel' given twice"),
        (GOOD + " pb 1 pb 2", r"keyword 'pb' given twice"),
        (GOOD + " pb", r"'pb' needs 1 value"),
    ],
)
def test_bad_pair_style_arguments(args, message):
    L = box()
    with pytest.raises(Exception, match=message):
        L.command(f"pair_style sph/korteweg {args}")
    L.close()


def run_setup(L, args=GOOD):
    L.command(f"pair_style sph/korteweg {args}")
    L.command("pair_coeff * *")
    L.command("run 0")


def test_per_type_masses_without_rmass():
    """Without rmass (e.g. atom_style atomic or sph) the per-type mass is used: the
    energy equals that of rmass set to the same value."""
    energies = []
    for rmass in (True, False):
        L = box(rmass=rmass)
        if rmass:
            L.command("set group all mass 0.25")
        run_setup(L)
        energies.append(L.get_thermo("pe"))
        L.close()
    assert energies[1] == pytest.approx(energies[0], rel=1e-14)


def test_friction_needs_ghost_velocities():
    L = box(vel=False)
    with pytest.raises(Exception, match="comm_modify vel yes"):
        run_setup(L, GOOD + " eta 1 1")
    L.close()


def test_pair_coeff_takes_types_and_no_values():
    """pair_coeff I J (types, ranges or *) with no values; a type left out stops at
    init with LAMMPS's own message (outside pair hybrid)."""
    L = box()
    L.command(f"pair_style sph/korteweg {GOOD}")
    with pytest.raises(Exception, match="no other values"):
        L.command("pair_coeff * * 0.5")
    with pytest.raises(Exception, match="missing argument"):
        L.command("pair_coeff 1")
    with pytest.raises(Exception, match=r"out of range|Numeric index"):
        L.command("pair_coeff 1 3")
    L.command("pair_coeff 1 1")
    L.command("run 0")
    L.close()


def test_minimize_with_noise_and_friction_runs():
    """minimize with temp/eta set: friction and noise are off while minimizing (a
    warning says so) and the minimizer lowers F_h instead of stopping at once."""
    L = box()
    L.command("displace_atoms all random 0.05 0.05 0 123 units box")
    L.command(f"pair_style sph/korteweg {GOOD} eta 1 1 temp 0.05 seed 3")
    L.command("pair_coeff * *")
    L.command("run 0")
    e0 = L.get_thermo("pe")
    L.command("minimize 0 1e-8 200 2000")
    iters = L.extract_global("ntimestep")
    assert iters > 10
    assert L.get_thermo("pe") < e0 - 1e-3 * abs(e0)
    L.close()


def test_vdw_density_limit_is_reported():
    L = box()
    L.command("set group all mass 2.0")
    with pytest.raises(Exception, match=r"reaches the van der Waals limit 1/b = 5"):
        run_setup(L, "sigma 0.6 kappa 1.0 fe vdw 1.0 3.0 0.2")
    L.close()


def test_good_arguments_run():
    L = box()
    run_setup(L, GOOD + " cutoff 1.2 eta 1 3 temp 0.01 seed 4 split yes")
    assert L.get_thermo("pe") > 0
    L.close()
