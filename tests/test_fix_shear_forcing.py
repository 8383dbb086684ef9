"""fix shear/forcing: the extra potential of eq. (17) and the shear flow it drives.

* forces against central finite differences of phi written here in numpy, with the
  Heaviside switches (and the periodic image of each bump) frozen at the base point;
* the fix energy (f_ID and pe with fix_modify energy yes), total force and power;
* every bad argument stops with an error that names it;
* a 2D vapor driven to a steady shear flow: the x-averaged velocity profile against
  the Stokes solution for the x-averaged body force, and the power balance.

Stokes solution (derived in lammps_plugin/doc/fix_shear_forcing.md).  Averaging the
force density -rho dphi/dx over x, each half-bump contributes rho c (1 - delta) / X
(the integral of -d/dx exp(-s^2/eps1^2) over 0 < s < X/2, delta = exp(-X^2/(4 eps1^2))),
so the mean force is f(y) = rho c nx (1 - delta)/X [GU(y) - GL(y)] with two Gaussian
layers of weight F0 = sqrt(pi) eps2 rho c nx (1 - delta)/X each.  eta u'' = -f with
periodic u and zero mean gives the triangle wave of slope +-s, s = F0/(2 eta),
amplitude s Y/2, smoothed over eps2 (exact for eps2 << Y):
    u(y) = s [Lam(d0) - Lam(d1) - (d0^2 - d1^2)/(2Y)],
    Lam(d) = d erf(d/eps2) + (eps2/sqrt(pi)) exp(-d^2/eps2^2),
d0, d1 in [-Y, Y) = minimum-image offsets of y from the layers y = 0 and y = Y
(Lam is |d| convolved with the normalized Gaussian; the d^2/(2Y) terms remove the
kinks that |d0|, |d1| have at the opposite layer).
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

import pyworkflow  # noqa: F401  (loads libmpi, puts the plugin on LAMMPS_PLUGIN_PATH)
import lammps

from pyworkflow.physics.shear import stokes_profile
from pyworkflow.lammps.session import PairSettings, ParticleSystem


# ---------------------------------------------------------------------------
# eq. (17) in numpy, independent of the C++ code
# ---------------------------------------------------------------------------
def bump_centres(X, nx):
    return (np.arange(1, nx + 1) - 0.5) * X / nx


def switches(p, X, L, nx):
    """Frozen state at points p (N, 2), coordinates from boxlo: for each bump the
    centre of its nearest periodic image (N, nx), whether the point lies on the side
    x > x_i (N, nx), and the y period shift (N,)."""
    xi = bump_centres(X, nx)
    dx = p[:, :1] - xi[None, :]
    k = np.floor(dx / X + 0.5)  # minimum image: dx - k X in [-X/2, X/2)
    centre = xi[None, :] + k * X
    upper = (p[:, :1] - centre) > 0
    yshift = L * np.floor(p[:, 1] / L)
    return centre, upper, yshift


def phi_frozen(p, state, X, L, c, nx, e1, e2):
    """Smooth part of phi (per unit mass) at p with the switches of ``state``."""
    centre, upper, yshift = state
    Y = L / 2
    y = p[:, 1] - yshift
    gu = np.exp(-((y - Y) ** 2) / e2**2)
    gl = np.exp(-(y**2) / e2**2) + np.exp(-((y - L) ** 2) / e2**2)
    g1 = np.exp(-((p[:, :1] - centre) ** 2) / e1**2)
    return c * np.sum(g1 * np.where(upper, gu[:, None], gl[:, None]), axis=1)


def phi(p, X, L, c, nx, e1, e2):
    return phi_frozen(p, switches(p, X, L, nx), X, L, c, nx, e1, e2)


def grad_phi_fd(p, X, L, c, nx, e1, e2, h=1e-5):
    """Central differences of the smooth part, switches frozen at p; shape (N, 2)."""
    state = switches(p, X, L, nx)
    g = np.zeros((len(p), 2))
    for a in range(2):
        dp = np.zeros(2)
        dp[a] = h
        g[:, a] = (phi_frozen(p + dp, state, X, L, c, nx, e1, e2)
                   - phi_frozen(p - dp, state, X, L, c, nx, e1, e2)) / (2 * h)
    return g


# ---------------------------------------------------------------------------
# a bare LAMMPS box with pair_style zero: the fix is the only force
# ---------------------------------------------------------------------------
def bare_box(dim, lo, hi, boundary="p p p", ntypes=1):
    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    zlo, zhi = (lo[2], hi[2]) if dim == 3 else (-0.5, 0.5)
    L.commands_string(
        f"""
        units lj
        dimension {dim}
        atom_style atomic
        atom_modify map array
        boundary {boundary}
        region b block {lo[0]} {hi[0]} {lo[1]} {hi[1]} {zlo} {zhi}
        create_box {ntypes} b
        thermo_modify norm no
        """
    )
    return L


def add_atoms(L, x, types, v=None):
    n, d = x.shape
    x3 = np.zeros((n, 3))
    x3[:, :d] = x
    v3 = np.zeros((n, 3))
    if v is not None:
        v3[:, :d] = v
    made = L.create_atoms(n, list(range(1, n + 1)), list(types), x3.ravel().tolist(),
                          v3.ravel().tolist())
    assert made == n
    L.commands_string("pair_style zero 1.0\npair_coeff * *")


def gather(L, name, count):
    a = np.ctypeslib.as_array(L.gather_atoms(name, 1, count)).copy()
    return a.reshape(-1, count) if count > 1 else a


# 2D: per-atom masses (rmass), box origin not at 0; 3D: per-type masses
CASES = {
    2: dict(lo=(-3.0, 2.0), hi=(7.0, 22.0), c=0.7, nx=3, e1=1.1, e2=1.3),
    3: dict(lo=(1.5, -4.0, -1.0), hi=(9.5, 8.0, 3.0), c=-0.4, nx=2, e1=0.9, e2=0.8),
}


def forced_box(dim, n=300, seed=0, energy=True, vel=True):
    """Random atoms (some close to the box faces) in the box of CASES[dim]."""
    p = CASES[dim]
    lo, hi = np.array(p["lo"]), np.array(p["hi"])
    rng = np.random.default_rng(seed + dim)
    x = lo + rng.uniform(0, 1, (n, dim)) * (hi - lo)
    x[:10, 0] = lo[0] + 1e-7 * np.arange(10)  # at the faces
    x[10:20, 1] = hi[1] - 1e-7 * np.arange(1, 11)
    v = rng.normal(size=(n, dim)) if vel else None
    if dim == 2:
        L = bare_box(2, lo, hi)
        add_atoms(L, x, [1] * n, v)
        L.command("mass 1 1.0")
        L.command("fix m all property/atom rmass")
        m = rng.uniform(0.5, 2.0, n)
        L.scatter_atoms("rmass", 1, 1, (ctypes.c_double * n)(*m))
    else:
        L = bare_box(3, lo, hi, ntypes=2)
        types = rng.integers(1, 3, n)
        add_atoms(L, x, types, v)
        L.commands_string("mass 1 0.7\nmass 2 1.9")
        m = np.where(types == 1, 0.7, 1.9)
    L.command(f"fix sf all shear/forcing c {p['c']} nx {p['nx']} eps1 {p['e1']} eps2 {p['e2']}")
    if energy:
        L.command("fix_modify sf energy yes")
    L.command("run 0")
    return L, x, m, v, p


def numpy_phi_args(p, dim):
    X = p["hi"][0] - p["lo"][0]
    Ly = p["hi"][1] - p["lo"][1]
    return X, Ly, p["c"], p["nx"], p["e1"], p["e2"]


# ---------------------------------------------------------------------------
# (1) forces = -m grad(phi_smooth)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_force_is_minus_mass_times_smooth_gradient(dim):
    """Central differences with h = 1e-5 of Gaussians of width >= 0.8: truncation
    h^2 |phi'''|/6 ~ 1e-10 |c|, round-off 1e-16 |c|/h ~ 1e-11 |c|.  A bound of 1e-7 on
    max|F - F_fd| / max|F| is far above both, and any wrong term (a factor 2, a
    missing image, a switch on the wrong side, a differentiated H) is O(1)."""
    L, x, m, v, p = forced_box(dim)
    f = gather(L, "f", 3)
    args = numpy_phi_args(p, dim)
    rel = x[:, :2] - np.array(p["lo"][:2])
    f_fd = -m[:, None] * grad_phi_fd(rel, *args)
    err = np.abs(f[:, :2] - f_fd).max() / np.abs(f_fd).max()
    assert err < 1e-7, f"relative force error {err:.2e} in {dim}D"
    if dim == 3:
        assert np.all(f[:, 2] == 0.0)
    L.close()


def test_force_does_not_depend_on_z_and_respects_group():
    p = CASES[3]
    lo, hi = np.array(p["lo"]), np.array(p["hi"])
    xy = np.array([[3.0, 1.0], [5.2, 2.0], [8.0, -3.5]])
    x = np.vstack([np.c_[xy, np.full(3, z)] for z in (-0.9, 0.4, 2.9)])
    L = bare_box(3, lo, hi)
    add_atoms(L, x, [1] * len(x))
    L.command("mass 1 1.0")
    L.command("group half id 1:6")
    L.command(f"fix sf half shear/forcing c {p['c']} nx {p['nx']} eps1 {p['e1']} eps2 {p['e2']}")
    L.command("run 0")
    f = gather(L, "f", 3)
    assert np.allclose(f[0:3], f[3:6], rtol=0, atol=1e-15)
    assert np.abs(f[0:3]).max() > 1e-3
    assert np.all(f[6:9] == 0.0)  # outside the group
    L.close()


def test_mean_force_formula():
    """x-average of -dphi/dx (switches not differentiated) = c nx (1-delta)/X (GU - GL)."""
    X, L, c, nx, e1, e2 = 10.0, 20.0, 0.3, 3, 1.2, 0.9
    xs = (np.arange(4000) + 0.5) * X / 4000
    for y in (0.0, 0.4, 3.0, 9.5, 10.0, 19.7):
        pts = np.c_[xs, np.full_like(xs, y)]
        mean = -grad_phi_fd(pts, X, L, c, nx, e1, e2)[:, 0].mean()
        gu = np.exp(-((y - L / 2) ** 2) / e2**2)
        gl = np.exp(-(y**2) / e2**2) + np.exp(-((y - L) ** 2) / e2**2)
        expect = c * nx * (1 - np.exp(-(X**2) / (4 * e1**2))) / X * (gu - gl)
        assert abs(mean - expect) < 1e-6 * c, (y, mean, expect)


def test_stokes_closed_form_solves_the_ode():
    """The erf formula against an FFT solution of eta u'' = -f, periodic, zero mean."""
    X, L, rho, eta, c, nx, e1, e2 = 10.0, 20.0, 1.1, 1.0, 0.05, 2, 1.5, 1.0
    n = 4096
    y = np.arange(n) * L / n
    gu = np.exp(-((y - L / 2) ** 2) / e2**2)
    gl = np.exp(-(y**2) / e2**2) + np.exp(-((y - L) ** 2) / e2**2)
    f = rho * c * nx * (1 - np.exp(-(X**2) / (4 * e1**2))) / X * (gu - gl)
    k = 2 * np.pi * np.fft.rfftfreq(n, L / n)
    fh = np.fft.rfft(f)
    uh = np.zeros_like(fh)
    uh[1:] = fh[1:] / (eta * k[1:] ** 2)
    u_fft = np.fft.irfft(uh, n)
    u, s, F0 = stokes_profile(y, X, L, rho, eta, c, nx, e1, e2)
    assert np.abs(u - u_fft).max() < 1e-9 * np.abs(u).max() + 1e-12
    upper = np.abs(y - L / 2) < L / 4
    assert abs(np.sum(f[upper]) * L / n - F0) < 1e-9 * F0  # weight of one layer


# ---------------------------------------------------------------------------
# (2) energy, total force, power
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_energy_force_sum_and_power(dim):
    L, x, m, v, p = forced_box(dim)
    args = numpy_phi_args(p, dim)
    rel = x[:, :2] - np.array(p["lo"][:2])
    e_np = np.sum(m * phi(rel, *args))
    e_fix = L.extract_fix("sf", 0, 0)
    pe = L.get_thermo("pe")
    assert abs(e_fix - e_np) < 1e-12 * np.sum(m) * abs(p["c"])
    assert abs(pe - e_np) < 1e-12 * np.sum(m) * abs(p["c"])
    f = gather(L, "f", 3)
    vec = [L.extract_fix("sf", 0, 1, i) for i in range(4)]
    assert np.allclose(vec[:3], f.sum(axis=0), rtol=1e-12, atol=1e-12)
    power = np.sum(f[:, :dim] * v)
    assert abs(vec[3] - power) < 1e-12 * np.abs(f[:, :dim] * v).sum()
    L.close()


def test_energy_not_in_pe_without_fix_modify():
    L, x, m, v, p = forced_box(2, energy=False)
    assert L.get_thermo("pe") == 0.0
    assert L.extract_fix("sf", 0, 0) > 0.0
    L.close()


# ---------------------------------------------------------------------------
# (3) errors
# ---------------------------------------------------------------------------
GOOD = "c 0.1 nx 2 eps1 1.0 eps2 1.0"


def small_box(boundary="p p p", triclinic=False):
    L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    region = "prism 0 10 0 20 -0.5 0.5 1.0 0 0" if triclinic else "block 0 10 0 20 -0.5 0.5"
    L.commands_string(
        f"""
        units lj
        dimension 2
        atom_style atomic
        boundary {boundary}
        region b {region}
        create_box 1 b
        mass 1 1.0
        """
    )
    return L


@pytest.mark.parametrize(
    "args,message",
    [
        ("c 0.1 nx 2 eps1 0 eps2 1.0", r"eps1 = 0 must be > 0"),
        ("c 0.1 nx 2 eps1 -1.5 eps2 1.0", r"eps1 = -1.5 must be > 0"),
        ("c 0.1 nx 2 eps1 1.0 eps2 0.0", r"eps2 = 0.0 must be > 0"),
        ("c 0.1 nx 2 eps1 1.0 eps2 -2", r"eps2 = -2 must be > 0"),
        ("c 0.1 nx 0 eps1 1.0 eps2 1.0", r"nx = 0 must be >= 1"),
        ("c 0.1 nx -3 eps1 1.0 eps2 1.0", r"nx = -3 must be >= 1"),
        ("c 0.1 nx 2.5 eps1 1.0 eps2 1.0", r"2\.5"),
        ("c abc nx 2 eps1 1.0 eps2 1.0", r"abc"),
        ("c 0.1 nx 2 eps1 1.0", r"missing 'eps2 E2'.*expected 8 arguments, got 6"),
        ("nx 2 eps1 1.0 eps2 1.0", r"missing 'c C'"),
        ("c 0.1 eps1 1.0 eps2 1.0", r"missing 'nx N'"),
        ("c 0.1 nx 2 eps2 1.0", r"missing 'eps1 E1'"),
        ("", r"missing 'c C'.*got 0"),
        ("c 0.1 nx 2 eps1 1.0 eps2", r"keyword 'eps2' has no value.*got 7"),
        ("c 0.1 nx 2 eps1 1.0 eps3 1.0", r"unknown keyword 'eps3'"),
        (GOOD + " 5", r"unknown keyword '5'.*got 9 arguments"),
        (GOOD + " every 2", r"unknown keyword 'every'.*got 10 arguments"),
        ("c 0.1 c 0.2 nx 2 eps1 1.0 eps2 1.0", r"keyword 'c' given twice"),
    ],
)
def test_bad_arguments(args, message):
    L = small_box()
    with pytest.raises(Exception, match=message):
        L.command(f"fix sf all shear/forcing {args}")
    L.close()


@pytest.mark.parametrize(
    "boundary,message",
    [("f p p", "x non-periodic and y periodic"), ("p s p", "x periodic and y non-periodic")],
)
def test_box_must_be_periodic_in_x_and_y(boundary, message):
    L = small_box(boundary)
    with pytest.raises(Exception, match=r"needs a box periodic in x and y.*" + message):
        L.command(f"fix sf all shear/forcing {GOOD}")
    L.close()


def test_box_must_be_orthogonal():
    L = small_box(triclinic=True)
    with pytest.raises(Exception, match="orthogonal box"):
        L.command(f"fix sf all shear/forcing {GOOD}")
    L.close()


def test_good_arguments_any_order():
    L = small_box()
    L.command("fix sf all shear/forcing eps2 1.0 nx 2 c -0.1 eps1 1.0")
    assert L.extract_fix("sf", 0, 0) == 0.0
    L.close()


# ---------------------------------------------------------------------------
# (4) sheared vapor: Stokes profile and power balance
# ---------------------------------------------------------------------------
# Resolution: square lattice, spacing a = 0.5 (800 particles in 10 x 20), kernel
# sigma = 0.8 = 1.6 a, cutoff 3 sigma; bins of width a in y.  Forcing c = 0.05,
# nx = 2, eps1 = 1.5, eps2 = 1.0 = 2 a: u_max = 0.045, Mach u_max/c_s = 0.025
# (c_s^2 = rho f''(rho) = 3.1), Reynolds rho u_max Y / eta = 0.5, density within 1 %.
# The slowest mode decays in rho/(eta k^2) = 11 (k = 2 pi/(2Y)): 60 time units of
# spin-up leave e^-5.4 ~ 0.5 % of the transient, then 60 time units are averaged.
SHEAR = dict(X=10.0, L=20.0, a=0.5, sigma=0.8, rho=1.1, eta=1.0, c=0.05, nx=2, e1=1.5,
             e2=1.0, dt=0.04, t_spinup=60.0, t_avg=60.0, samples=30)


def run_sheared_vapor(S=SHEAR):
    """Spin up from rest, then sample; returns the profile error, steadiness, power
    balance, peak Stokes velocity and the final densities."""
    X, Ly, a = S["X"], S["L"], S["a"]
    gx, gy = np.meshgrid((np.arange(int(X / a)) + 0.5) * a, (np.arange(int(Ly / a)) + 0.5) * a,
                         indexing="ij")
    x = np.c_[gx.ravel(), gy.ravel()]
    m = np.full(len(x), S["rho"] * a * a)
    pair = PairSettings(sigma=S["sigma"], kappa=1.0, fe=("doublewell", 0.5, 1.0, 3.0),
                        eta=(S["eta"], S["eta"]), split=True)
    ps = ParticleSystem((X, Ly), x, m, pair, timestep=S["dt"])
    try:
        lmp = ps.lmp
        lmp.command(f"fix sf all shear/forcing c {S['c']} nx {S['nx']} eps1 {S['e1']} eps2 {S['e2']}")
        lmp.command("fix_modify sf energy yes")
        lmp.command("fix integ all nve")
        lmp.command("fix e2d all enforce2d")
        lmp.command(f"run {int(round(S['t_spinup'] / S['dt']))}")
        nb = int(round(Ly / a))
        nper = int(round(S["t_avg"] / S["dt"] / S["samples"]))
        v_sum, u_sum, cnt = np.zeros((2, nb)), np.zeros((2, nb)), np.zeros((2, nb))
        P, D = [], []
        for k in range(S["samples"]):
            lmp.command(f"run {nper}")
            ps.evaluate()  # forces at the current x and v (full step)
            xx, vv = ps.positions_now(), ps.velocities_now()
            _, ff, _ = ps.split_forces()
            P.append(lmp.extract_fix("sf", 0, 1, 3))  # sum_k F_k . v_k of the fix
            D.append(-np.sum(ff * vv))  # friction power, sum over pairs
            y = np.mod(xx[:, 1], Ly)
            u, s, F0 = stokes_profile(y, X, Ly, S["rho"], S["eta"], S["c"], S["nx"], S["e1"], S["e2"])
            b = np.minimum((y / Ly * nb).astype(int), nb - 1)
            h = 2 * k // S["samples"]  # first / second half of the window
            v_sum[h] += np.bincount(b, vv[:, 0] - vv[:, 0].mean(), nb)
            u_sum[h] += np.bincount(b, u, nb)
            cnt[h] += np.bincount(b, None, nb)
        rho = ps.density()
    finally:
        ps.close()
    vbin = v_sum.sum(0) / cnt.sum(0)
    ubin = u_sum.sum(0) / cnt.sum(0)
    umax = np.abs(ubin).max()
    err = np.abs(vbin - ubin).max() / umax
    drift = np.abs(v_sum[0] / cnt[0] - v_sum[1] / cnt[1]).max() / umax
    balance = np.mean(P) / np.mean(D) - 1
    return dict(err=err, drift=drift, balance=balance, umax=umax, rho=rho)


def test_sheared_vapor_reaches_stokes_profile():
    """Measured: max_y |<v_x>(y) - u(y)| / max|u| = 1.9 % (largest at the peaks, where
    the simulated profile is slightly sharper than the Stokes one; 1.1 % at spacing
    0.25, see analysis/study_shear_stokes.py), halves of the window differ by 0.8 %,
    P/D - 1 = 0.3 %.  Bounds: 5 % (profile, power), 2 % (steadiness).  Deterministic
    (no noise): the same numbers on every run with one rank."""
    S = SHEAR
    r = run_sheared_vapor(S)
    err, drift, balance, umax, rho = r["err"], r["drift"], r["balance"], r["umax"], r["rho"]
    assert umax / np.sqrt(S["rho"] * 2.86) < 0.05  # Mach << 1
    assert np.abs(rho / S["rho"] - 1).max() < 0.02  # near-uniform density
    assert drift < 0.02, f"not steady: halves differ by {drift:.3f} of u_max"
    assert err < 0.05, f"profile error {err:.3f} of u_max"
    assert abs(balance) < 0.05, f"power in / dissipated - 1 = {balance:.4f}"
