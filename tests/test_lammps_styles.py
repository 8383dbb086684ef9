"""pair_style sph/korteweg used as a LAMMPS user would (real LAMMPS, the wheel's library
and the installed plugin): restart files, pair hybrid with inert (wall) types, the
OpenMP variant under ``-sf omp``, atom_style sph, energy conservation of the tapered
kernel in NVE, the warning of the cut Gaussian in dynamics, the background pressure.

Units: LAMMPS ``lj`` of the scenes (double well A = 0.5, rho_v = 1, rho_l = 3, kappa = 1,
sigma = 0.6, lattice spacing 0.5).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import pyworkflow  # noqa: F401  (loads libmpi before liblammps)
import lammps

from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice

ROOT = Path(__file__).resolve().parents[1]
LMP = ROOT / ".venv" / "bin" / "lmp"
PAIR = "sph/korteweg sigma 0.6 kappa 1.0 fe doublewell 0.5 1.0 3.0"


def instance(*extra, log=None):
    args = ["-log", str(log) if log else "none", "-screen", "none", "-nocite", *extra]
    return lammps.lammps(cmdargs=args)


def fluid_box(L, n_fluid_rows=None, wall_rows=0, jitter_seed=123, atom_style="atomic"):
    """Commands of a 2D box of fluid (type 1) on a square lattice of spacing 0.5, with
    masses of a tanh droplet, and optionally `wall_rows` rows of type 2 created after
    the fluid (so the fluid keeps atom IDs 1..N_fluid)."""
    H = L if n_fluid_rows is None else 0.5 * (n_fluid_rows + wall_rows)
    ywall = 0.5 * wall_rows
    lines = f"""
        units lj
        dimension 2
        atom_style {atom_style}
        atom_modify map array
        boundary p p p
        lattice sq 4.0
        region box block 0 {L} 0 {H} -0.5 0.5 units box
        create_box 2 box
        region fl block INF INF {ywall + 0.01} INF INF INF units box
        create_atoms 1 region fl
        mass * 1.0
        """
    if wall_rows:
        lines += f"""
        region wl block INF INF INF {ywall - 0.01} INF INF units box
        create_atoms 2 region wl
        """
    lines += f"""
        group fluid type 1
        displace_atoms fluid random 0.04 0.04 0 {jitter_seed} units box
        fix mass all property/atom rmass ghost yes
        variable r atom sqrt((x-{L / 2})^2+(y-{ywall + (H - ywall) / 2})^2)
        variable m atom (2.0-(1-2/(exp(2*(v_r-{L / 5}))+1)))*0.25
        set group fluid mass v_m
        set type 2 mass 0.75
        comm_modify vel yes
        velocity fluid create 0.02 4781 dist gaussian
        """
    return lines


def cval(L, cid):
    """Global scalar of compute `cid` (get_thermo does not evaluate computes)."""
    return L.extract_compute(cid, lammps.LMP_STYLE_GLOBAL, lammps.LMP_TYPE_SCALAR)


def gather(L, name, count=3):
    a = np.ctypeslib.as_array(L.gather(name, 1, count)).copy()
    return a.reshape(-1, count) if count > 1 else a


# --------------------------------------------------------------------------------------
# restart
# --------------------------------------------------------------------------------------


def _series(L, steps, every=10):
    """Run `steps` steps and return the thermo (pe, ke, etotal, press) every `every`."""
    L.command("variable tpe equal pe")
    L.command("variable tke equal ke")
    L.command("variable tet equal etotal")
    L.command("variable tpr equal press")
    L.command(f"fix tser all vector {every} v_tpe v_tke v_tet v_tpr")
    L.command(f"run {steps}")
    n = steps // every + 1
    out = np.array([[L.extract_fix("tser", 0, 2, i, j) for j in range(4)] for i in range(n)])
    L.command("unfix tser")
    return out


def test_restart_round_trip_with_noise(tmp_path):
    """write_restart, then read_restart with no pair_style line: the same thermo for
    100 steps, noise and friction on (the noise is a function of seed, step and atom
    IDs, all restored).  Only the per-atom masses need their fix property/atom again
    (LAMMPS's rule for fix-held per-atom values).  Measured: identical to the last digit."""
    restart = tmp_path / "state.restart"
    A = instance()
    A.commands_string(fluid_box(8.0))
    A.command(f"pair_style {PAIR} eta 1 2 temp 0.01 seed 77 pb 0.5 kernel tapered cutoff 1.6")
    A.command("pair_coeff * *")
    A.command("fix nve all nve")
    A.command("fix e2d all enforce2d")
    A.command("timestep 0.01")
    A.command("run 50")
    A.command(f"write_restart {restart}")
    ref = _series(A, 100)
    A.close()

    B = instance()
    B.command(f"read_restart {restart}")
    assert B.extract_setting("ntypes") == 2
    B.command("fix mass all property/atom rmass ghost yes")    # same ID: masses restored
    B.command("compute rho all property/atom d_sphk_rho")      # the outputs exist at once
    B.command("fix nve all nve")
    B.command("fix e2d all enforce2d")
    got = _series(B, 100)
    assert B.extract_pair("pb") == 0.5 and B.extract_pair("cutoff") == 1.6
    B.close()
    assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max(), (got - ref)


def test_write_coeff_and_data_name_the_type_pairs(tmp_path):
    """write_coeff and write_data ... pair ij write the type pairs the style covers (no
    values: every parameter is in pair_style), and read back through pair_coeff."""
    L = instance()
    L.commands_string(fluid_box(5.0))
    L.command(f"pair_style {PAIR}")
    L.command("pair_coeff * *")
    L.command("run 0")
    L.command(f"write_coeff {tmp_path / 'coeffs'}")
    L.command(f"write_data {tmp_path / 'data'} pair ij")
    L.command(f"pair_style {PAIR}")
    L.command(f"include {tmp_path / 'coeffs'}")
    L.command("run 0")
    L.close()
    coeffs = (tmp_path / "coeffs").read_text()
    assert re.search(r"(?m)^pair_coeff 1 1\s*$", coeffs) and re.search(r"(?m)^pair_coeff 1 2\s*$", coeffs)
    data = (tmp_path / "data").read_text()
    assert "PairIJ Coeffs # sph/korteweg" in data
    assert re.search(r"(?m)^1 2\s*$", data.split("PairIJ Coeffs")[1])


# --------------------------------------------------------------------------------------
# hybrid: inert (wall) types
# --------------------------------------------------------------------------------------


def test_hybrid_fluid_energy_equals_fluid_alone():
    """A type left out of sph/korteweg under pair_style hybrid is invisible to it (it
    used to stop with "density 0 of atom ... is not positive"): the same fluid atoms
    (same IDs, positions, masses, velocities) in the same box, once alone and once with
    inert type-2 atoms placed among them (a patch of 81 on lattice sites, in the
    fluid's neighbour lists through hybrid's other substyle), give the same
    sph/korteweg energy (1e-12 relative), the same forces on the fluid (1e-12 of the
    largest; friction and noise on: the noise depends only on seed, step and IDs) and
    the same densities; the inert atoms' density is never written (0)."""
    L = 8.0
    base = fluid_box(L)
    res = []
    for with_wall in (False, True):
        S = instance()
        S.commands_string(base)
        if with_wall:
            # inert atoms on top of fluid sites (the SPH sums must ignore them entirely)
            S.command("region wl block 2 6 2 6 -0.5 0.5 units box")
            S.command("create_atoms 2 region wl")
            S.command("set type 2 mass 0.75")
            S.command(f"pair_style hybrid {PAIR} eta 1 3 temp 0.02 seed 5 zero 1.0")
            S.command("pair_coeff 1 1 sph/korteweg")
            S.command("pair_coeff 1 2 zero")
            S.command("pair_coeff 2 2 zero")
        else:
            S.command(f"pair_style {PAIR} eta 1 3 temp 0.02 seed 5")
            S.command("pair_coeff 1 1")
            S.command("pair_coeff 2 2")
        S.command("compute esph all pair sph/korteweg")
        S.command("thermo_style custom step pe c_esph")
        S.command("timestep 0.005")
        S.command("run 0")
        nf = 240    # 16 x 15 fluid atoms, IDs 1..240 (created first)
        res.append((cval(S, "esph"), gather(S, "f")[:nf], gather(S, "d_sphk_rho", 1)))
        S.close()
    (e0, f0, r0), (e1, f1, r1) = res
    assert abs(e0) > 1.0
    assert abs(e1 - e0) <= 1e-12 * abs(e0)
    assert np.abs(f1 - f0).max() <= 1e-12 * np.abs(f0).max()
    assert len(r0) == 240 and len(r1) > 240
    assert np.abs(r1[:240] - r0).max() <= 1e-12 * r0.max()
    assert np.all(r1[240:] == 0.0)


def test_wall_example_runs(tmp_path):
    """inputs/in.wall2d (droplet on a wall of inert particles, pair hybrid), shortened:
    the droplet stays liquid, the fluid stays above the wall, H does not increase."""
    r = subprocess.run([str(LMP), "-in", str(ROOT / "inputs" / "in.wall2d"), "-log", "none",
                        "-var", "steps", "300", "-var", "every", "100"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    checks = dict(re.findall(r"CHECK (.+?)\s{2,}(.+)", r.stdout))
    assert float(checks["densest fluid"].split()[0]) > 2.8
    assert float(checks["lowest fluid y"].split()[0]) > 1.3
    h0, h1 = map(float, re.findall(r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?", checks["H(start) -> H(end)"])[:2])
    assert h1 <= h0
    assert (tmp_path / "wall2d.lammpstrj").exists()


# --------------------------------------------------------------------------------------
# OpenMP variant
# --------------------------------------------------------------------------------------


def _trajectory(cmdargs, pair_lines, steps=100, L=8.0, wall=False):
    S = instance(*cmdargs)
    S.commands_string(fluid_box(L, n_fluid_rows=14 if wall else None, wall_rows=2 if wall else 0))
    for line in pair_lines:
        S.command(line)
    S.command("fix nve fluid nve")
    S.command("fix e2d all enforce2d")
    S.command("timestep 0.01")
    S.command(f"run {steps}")
    out = gather(S, "x"), gather(S, "v"), S.get_thermo("pe"), S.get_thermo("press")
    style = S.extract_setting("nthreads") if hasattr(S, "extract_setting") else None
    S.close()
    return out, style


OMP = ["-sf", "omp", "-pk", "omp", "2"]


@pytest.mark.parametrize("noise", [False, True], ids=["friction", "noise"])
def test_omp_same_trajectory_as_serial(noise):
    """-sf omp -pk omp 2 runs sph/korteweg/omp: the trajectory of 100 steps agrees with
    the serial style to 1e-10 (positions relative to the box, velocities relative to
    their largest value); the threads only reorder sums."""
    extra = " temp 0.02 seed 9" if noise else ""
    lines = [f"pair_style {PAIR} eta 1 3{extra} split yes", "pair_coeff * *"]
    (x0, v0, pe0, p0), _ = _trajectory([], lines)
    (x1, v1, pe1, p1), nthr = _trajectory(OMP, lines)
    assert nthr in (None, 2)
    assert np.abs(x1 - x0).max() <= 1e-10 * 8.0
    assert np.abs(v1 - v0).max() <= 1e-10 * np.abs(v0).max()
    assert abs(pe1 - pe0) <= 1e-10 * abs(pe0)
    assert abs(p1 - p0) <= 1e-10 * abs(p0)


def test_omp_style_is_used_and_needs_package():
    """Under -sf omp the pair style is sph/korteweg/omp (not a silent fallback), and the
    /omp style named without the OPENMP package settings stops with a message."""
    S = instance(*OMP)
    S.commands_string(fluid_box(5.0))
    S.command(f"pair_style {PAIR}")
    S.command("pair_coeff * *")
    S.command("run 0")
    assert S.extract_setting("nthreads") == 2
    info = S.get_thermo("pe")
    assert np.isfinite(info)
    S.close()
    S = instance()
    S.commands_string(fluid_box(5.0))
    S.command(f"pair_style {PAIR.replace('sph/korteweg', 'sph/korteweg/omp', 1)}")
    S.command("pair_coeff * *")
    with pytest.raises(Exception, match="package omp"):
        S.command("run 0")
    S.close()


@pytest.mark.parametrize("order", ["sph-first", "lj-first"])
def test_omp_hybrid_with_another_omp_style(order):
    """pair hybrid of sph/korteweg/omp and lj/cut/omp (fluid on a wall, -sf omp): the same
    trajectory as the serial styles, whichever substyle comes last (the forces the other
    /omp style left in the per-thread slices of atom->f are kept)."""
    sph = f"{PAIR} eta 1 1"
    styles = f"hybrid {sph} lj/cut 1.0" if order == "sph-first" else f"hybrid lj/cut 1.0 {sph}"
    lines = [f"pair_style {styles}", "pair_coeff 1 1 sph/korteweg", "pair_coeff 1 2 lj/cut 0.1 0.5 1.0",
             "pair_coeff 2 2 none"]
    (x0, v0, pe0, _), _ = _trajectory([], lines, steps=60, wall=True)
    (x1, v1, pe1, _), _ = _trajectory(OMP, lines, steps=60, wall=True)
    assert np.abs(x1 - x0).max() <= 1e-10 * 8.0
    assert np.abs(v1 - v0).max() <= 1e-10 * np.abs(v0).max()
    assert abs(pe1 - pe0) <= 1e-10 * abs(pe0)


# --------------------------------------------------------------------------------------
# atom_style sph
# --------------------------------------------------------------------------------------


def test_atom_style_sph_uses_type_masses_and_fills_rho():
    """atom_style sph (per-type masses, no rmass): no fix property/atom needed, the
    energy equals that of rmass = the same mass, and atom->rho holds the density, so
    compute sph/rho/atom and the custom d_sphk_rho agree."""
    energies = []
    for style in ("sph", "atomic"):
        S = instance()
        S.commands_string(f"""
            units lj
            dimension 2
            atom_style {style}
            atom_modify map array
            lattice sq 4.0
            region box block 0 6 0 6 -0.5 0.5 units box
            create_box 1 box
            create_atoms 1 box
            displace_atoms all random 0.05 0.05 0 7 units box
            mass 1 0.3
            """)
        if style == "atomic":
            S.command("fix mass all property/atom rmass ghost yes")
            S.command("set group all mass 0.3")
        S.command(f"pair_style {PAIR}")
        S.command("pair_coeff * *")
        if style == "sph":
            S.command("compute r1 all sph/rho/atom")
            S.command("compute r2 all property/atom d_sphk_rho")
            S.command("variable d atom abs(c_r1-c_r2)")
            S.command("compute dmax all reduce max v_d")
            S.command("compute rmin all reduce min c_r1")
            S.command("thermo_style custom step pe c_dmax c_rmin")
        S.command("run 0")
        energies.append(S.get_thermo("pe"))
        if style == "sph":
            assert cval(S, "dmax") == 0.0
            assert cval(S, "rmin") > 0.5
        S.close()
    assert energies[0] == pytest.approx(energies[1], rel=1e-14)


# --------------------------------------------------------------------------------------
# energy conservation in NVE
# --------------------------------------------------------------------------------------


class _StyleDefaultKernel(PairSettings):
    """PairSettings whose pair_style line carries no kernel keyword (the style's default)."""

    def command(self):
        return super().command().replace(f" kernel {self.kernel}", "")


def _nve_drift(kernel, steps=2000, dt=0.005, L=16.0, R=3.0):
    """max |E(t) - E(0)| / max K over an NVE run of a 2D tanh droplet (1,024 atoms, zero
    initial velocities, no friction or noise), E = F_h + kinetic energy.  ``kernel`` None:
    no kernel keyword (the style's default)."""
    x0 = square_lattice((L, L), 0.5)
    r = np.linalg.norm(x0 - L / 2, axis=1)
    m = (2.0 - np.tanh(r - R)) * 0.25
    fe = ("doublewell", 0.5, 1.0, 3.0)
    if kernel is None:
        pair = _StyleDefaultKernel(sigma=0.6, kappa=1.0, fe=fe)
        assert "kernel" not in pair.command()
    else:
        pair = PairSettings(sigma=0.6, kappa=1.0, fe=fe, kernel=kernel)
    with ParticleSystem(box=(L, L), positions=x0, masses=m, pair=pair, timestep=dt) as s:
        s.lmp.command("fix nve all nve")
        s.lmp.command("fix e2d all enforce2d")
        s.lmp.command("variable e equal etotal")
        s.lmp.command("variable k equal ke")
        s.lmp.command("fix ser all vector 10 v_e v_k")
        s.lmp.command(f"run {steps}")
        a = np.array([[s.lmp.extract_fix("ser", 0, 2, i, j) for j in range(2)]
                      for i in range(steps // 10 + 1)])
    return np.abs(a[:, 0] - a[0, 0]).max() / a[:, 1].max()


def test_nve_energy_conserved_with_tapered_kernel():
    """kernel tapered (the energy-conserving kernel, C^2 at the cutoff) in NVE: the energy
    stays within 1e-3 of the largest kinetic energy over 2000 steps of dt = 0.005
    (measured 7.0e-5; O(dt^2): 6.7e-6 at dt = 0.0025), while the cut Gaussian (the
    default of 0.1) drifts by 3.9e-3 (5.2e-3 at dt = 0.0025: it does not shrink with dt).
    The style's default (no kernel keyword) is the tapered kernel: the same run."""
    tapered = _nve_drift("tapered")
    gaussian = _nve_drift("gaussian")
    assert _nve_drift(None) == tapered
    assert tapered < 1e-3
    assert gaussian > 1e-3    # the measurement sees the jumps of the cut Gaussian
    assert tapered < 0.1 * gaussian


def test_cut_gaussian_warns_in_dynamics(tmp_path):
    """The cut Gaussian with an integrator warns once at init (it cannot conserve F_h +
    kinetic energy); no warning at fixed positions (no integrator) or with the tapered
    kernel."""
    def log_of(kernel, integrate):
        log = tmp_path / f"log.{kernel}.{integrate}"
        S = instance(log=log)
        S.commands_string(fluid_box(5.0))
        S.command(f"pair_style {PAIR}" + (f" kernel {kernel}" if kernel else ""))
        S.command("pair_coeff * *")
        if integrate:
            S.command("fix nve all nve")
        S.command("run 2")
        S.command("run 2")
        S.close()
        return log.read_text()
    text = log_of("gaussian", True)
    assert text.count("cut Gaussian kernel jumps by 0.000123") == 1
    assert "kernel tapered" in text
    assert "cut Gaussian" not in log_of("gaussian", False)
    assert "cut Gaussian" not in log_of("tapered", True)
    assert "cut Gaussian" not in log_of(None, True)  # the default kernel conserves energy


# --------------------------------------------------------------------------------------
# background pressure pb
# --------------------------------------------------------------------------------------


def test_pair_settings_background_pressure():
    """PairSettings.pb writes the keyword only when set (default off: no change)."""
    assert " pb " not in PairSettings(sigma=0.6, kappa=1.0).command() + " "
    assert PairSettings(sigma=0.6, kappa=1.0, pb=10.0).command().endswith(" pb 10.0")


def test_background_pressure_energy_and_force():
    """pb P0 adds -P0 to f: F_h gains -P0 sum_i m_i/rho_i, the forces stay the exact
    gradient of F_h (central differences), and on a uniform lattice the extra force
    vanishes by symmetry and the virial pressure rises by P0 (to the lattice-sum
    accuracy of the kernel moment: measured 0.998 P0)."""
    box, P0 = (5.0, 5.0), 2.5
    x = square_lattice(box, 0.5, jitter=0.2, rng=4)
    m = np.random.default_rng(5).uniform(0.2, 0.6, len(x))
    out = {}
    for pb in (0.0, P0):
        pair = PairSettings(sigma=0.6, kappa=1.0, kernel="tapered", pb=pb)
        with ParticleSystem(box, x, m, pair) as s:
            s.evaluate()
            e, f, rho = s.energy(), s.forces(), s.density()
            h, k = 1e-5, 7
            num = []
            for a in range(2):
                xp = x.copy()
                xp[k, a] += h
                s.set_positions(xp)
                s.evaluate()
                ep = s.energy()
                xp[k, a] -= 2 * h
                s.set_positions(xp)
                s.evaluate()
                num.append(-(ep - s.energy()) / (2 * h))
            out[pb] = (e, f, rho, np.array(num))
    e0, f0, rho0, _ = out[0.0]
    e1, f1, rho1, num1 = out[P0]
    assert e1 == pytest.approx(e0 - P0 * np.sum(m / rho0), rel=1e-12)
    assert np.allclose(num1, f1[7], rtol=1e-6, atol=1e-8 * np.abs(f1).max())
    assert np.abs(f1 - f0).max() > 1e-3    # a disordered lattice feels it
    xs = square_lattice(box, 0.5)
    ps = []
    for pb in (0.0, P0):
        pair = PairSettings(sigma=0.6, kappa=1.0, pb=pb)
        with ParticleSystem(box, xs, np.full(len(xs), 0.3), pair) as s:
            s.evaluate()
            ps.append((s.pressure(), np.abs(s.forces()).max()))
    assert ps[1][0] - ps[0][0] == pytest.approx(P0, rel=1e-2)    # lattice sum: 0.998 P0
    assert ps[1][1] < 1e-10


def _slab_close_fraction(pb, T=400.0, dt=0.04, Lx=4.0, Ly=16.0, every=50.0):
    """Fraction of particles with a neighbour closer than half the lattice spacing, every
    `every` time units, in a relaxing double-well slab (liquid for |y - Ly/2| < Ly/4,
    tanh profile of width 1, lattice jittered by 5 %, eta = 1), and the mean density
    of the liquid core and of the vapor at the end."""
    box = (Lx, Ly)
    x0 = square_lattice(box, 0.5, jitter=0.05, rng=3)
    rho = 2.0 + np.tanh(Ly / 4 - np.abs(x0[:, 1] - Ly / 2))
    pair = PairSettings(sigma=0.6, kappa=1.0, eta=(1.0, 1.0), pb=pb)
    fr = []
    with ParticleSystem(box, x0, rho * 0.25, pair, timestep=dt) as s:
        s.lmp.command("fix nve all nve")
        s.lmp.command("fix e2d all enforce2d")
        for _ in range(int(round(T / every))):
            s.lmp.command(f"run {int(round(every / dt))} pre no post no")
            x = np.mod(s.positions_now(), np.array(box))
            d, _ = cKDTree(x, boxsize=box).query(x, k=2)
            fr.append(float((d[:, 1] < 0.25).mean()))
        r = s.density()
        y = np.mod(s.positions_now()[:, 1], Ly)
        core = r[np.abs(y - Ly / 2) < 1.5].mean()
        vapor = r[np.abs(y - Ly / 2) > Ly / 2 - 1.5].mean()
    return np.array(fr), core, vapor


def test_background_pressure_keeps_slab_rows():
    """A relaxing double-well slab with moving particles: without pb the particles under
    the liquid's tension pair up (26 % closer than half a spacing by t = 50); with pb 20
    (positive pressure everywhere: min p(rho) of this double well is -2.2) none do up to
    t = 400, and the phases keep the densities of the unchanged continuum (liquid 2.985,
    vapor 1.053; measured with the default tapered kernel; pb 10 lets 1.6 % pair up by
    t = 400 with it, none with the cut Gaussian)."""
    fr0, _, _ = _slab_close_fraction(0.0, T=50.0)
    assert fr0[-1] > 0.1
    fr, core, vapor = _slab_close_fraction(20.0)
    assert fr.max() == 0.0, fr
    assert core == pytest.approx(3.0, abs=0.05)
    assert vapor == pytest.approx(1.0, abs=0.08)


def test_fix_pair_reads_the_style_arrays():
    """The style's own per-atom arrays are exposed through extract_peratom to fix pair:
    its rho equals the custom d_sphk_rho, and grad_rho is there (3 columns)."""
    S = instance()
    S.commands_string(fluid_box(5.0))
    S.command(f"pair_style {PAIR}")
    S.command("pair_coeff * *")
    S.command("fix g all pair 1 sph/korteweg rho 0 grad_rho 0")
    S.command("compute r all property/atom d_sphk_rho")
    S.command("variable d atom abs(f_g[1]-c_r)")
    S.command("compute dmax all reduce max v_d")
    S.command("compute gsum all reduce sum f_g[2]")
    S.command("thermo_style custom step pe c_dmax c_gsum")
    S.command("run 0")
    assert cval(S, "dmax") == 0.0
    assert np.isfinite(cval(S, "gsum")) and cval(S, "gsum") != 0.0
    S.close()
