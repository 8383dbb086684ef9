"""Continuum consistency of ``pair_style sph/korteweg`` (real LAMMPS, no mocks).

1. Eq. (11) of the seed: the exact particle force -grad_{r_i} F_h is a consistent
   discretization of the Korteweg stress, (m_i/rho_i) (div T)(r_i), with
   div T = -rho grad(f'(rho) - kappa lap rho).  Checked on a smooth periodic density
   field under refinement of dx (sigma = 1.2 dx): observed rate 1.76 at the default
   cutoff 3 sigma (a truncation floor of ~1.1e-3 shows at the finest level), 1.92 at 4 sigma.
2. Viscosity: the friction force of shear and compression waves against the exact
   lattice sum (static, to 1e-9), and the decay rate of a sinusoidal shear wave under
   fix nve against that lattice sum (measured 3e-5, asserted 1e-3) and against the
   continuum rate eta k^2 / rho (5 %, at sigma = 1.5 dx; 1.2 dx gives 0.945 in 2D).

Units: LAMMPS ``lj`` (length, time, mass reduced).  The helpers are reused by
``analysis/study_continuum.py``, which prints the refinement tables.

Known limitation worked around here (see the report of this test's author): the
style's per-atom array ``sphk_rho`` (``atom->add_custom`` in ``settings()``) is never
grown by LAMMPS, so a run whose local+ghost atom count exceeds ``atom->nmax`` at the time
of the ``pair_style`` command (a multiple of 16384 set by the atom count) writes past
its end (heap corruption / segfault).  :func:`check_headroom` refuses such geometries.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pyworkflow.lmpsession import PairSettings, ParticleSystem

A, KAPPA, RHO_V, RHO_L = 0.5, 1.0, 1.0, 3.0
FE = ("doublewell", A, RHO_V, RHO_L)
SKIN = 0.3  # ParticleSystem default


# --------------------------------------------------------------------------------------
# helpers (pure numpy, shared with the study script)


def lattice(box, dx):
    """Square / simple-cubic lattice points (i + 1/2) dx filling the periodic box."""
    counts = [int(round(L / dx)) for L in box]
    for L, n in zip(box, counts):
        assert abs(n * dx - L) < 1e-9 * L, f"box length {L} not a multiple of {dx}"
    axes = [(np.arange(n) + 0.5) * dx for n in counts]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def check_headroom(box, dx, cutoff, skin=SKIN):
    """Refuse lattices whose local + ghost atom count exceeds LAMMPS's atom->nmax.

    nmax after create_atoms is N rounded up to a multiple of 16384 (AtomVec DELTA); the
    style's custom per-atom arrays keep that size (bug: they are never grown), so a
    larger nlocal + nghost corrupts the heap.  Ghosts: lattice planes within
    cutoff + skin of each face (one rank; equals LAMMPS's nlocal + nghost on the
    lattices tried).
    """
    n = [int(round(L / dx)) for L in box]
    nat = math.prod(n)
    nmax = 16384 * math.ceil(nat / 16384)
    # planes i >= 0 with (i + 1/2) dx <= cutoff + skin, one more when that is a tie
    u = (cutoff + skin) / dx - 0.5
    planes = 0 if u < 0 else math.floor(u + 1e-6) + 1 + (abs(u - round(u)) < 1e-6)
    nall = math.prod(c + 2 * planes for c in n)
    if nall > nmax:
        raise RuntimeError(
            f"lattice {n} with ghost cut {cutoff + skin:.3g}: about {nall} local+ghost atoms "
            f"> atom->nmax = {nmax}; pair sph/korteweg would overflow its sphk_rho array"
        )
    return nat, nall, nmax


def kernel_norm(dim, sigma, rc):
    """c of W = c exp(-r^2/sigma^2), integral 1 over the ball of radius rc (as the style)."""
    q = rc / sigma
    e = math.exp(-q * q)
    if dim == 2:
        return 1.0 / (math.pi * sigma * sigma * (1.0 - e))
    return 1.0 / (math.pi**1.5 * sigma**3 * (math.erf(q) - 2.0 * q / math.sqrt(math.pi) * e))


def fitted_rate(dxs, errs):
    """Least-squares slope of log(err) against log(dx)."""
    return float(np.polyfit(np.log(dxs), np.log(errs), 1)[0])


# ---- Eq. (11) -------------------------------------------------------------------------


def dfe(rho):
    """f'(rho) and f''(rho) of the double well f = A (rho-rv)^2 (rho-rl)^2."""
    u, w = rho - RHO_V, rho - RHO_L
    return 2 * A * u * w * (u + w), 2 * A * (u * u + 4 * u * w + w * w)


def smooth_field(x, L):
    """rho = 1.8 + 0.3 sin(k x) + 0.2 cos(k y), k = 2 pi / L, its gradient and Laplacian."""
    k = 2 * np.pi / L
    rho = 1.8 + 0.3 * np.sin(k * x[:, 0]) + 0.2 * np.cos(k * x[:, 1])
    grad = np.stack([0.3 * k * np.cos(k * x[:, 0]), -0.2 * k * np.sin(k * x[:, 1])], axis=1)
    lap = -k * k * (rho - 1.8)
    return rho, grad, lap


def div_korteweg(x, L):
    """(div T)(x) = -rho grad(mu), mu = f'(rho) - kappa lap rho, analytic for smooth_field.

    lap rho = -k^2 (rho - 1.8), so grad mu = (f''(rho) + kappa k^2) grad rho.
    """
    k = 2 * np.pi / L
    rho, grad, _ = smooth_field(x, L)
    _, f2 = dfe(rho)
    return -rho[:, None] * (f2 + KAPPA * k * k)[:, None] * grad


def korteweg_tensor(x, L):
    """Explicit Korteweg tensor T = -[p - kappa rho lap rho - kappa/2 |grad rho|^2] I
    - kappa grad rho grad rho (p = rho f' - f), shape (N, 2, 2)."""
    rho, grad, lap = smooth_field(x, L)
    f1, _ = dfe(rho)
    f = A * (rho - RHO_V) ** 2 * (rho - RHO_L) ** 2
    p = rho * f1 - f
    iso = p - KAPPA * rho * lap - 0.5 * KAPPA * (grad**2).sum(1)
    return -iso[:, None, None] * np.eye(2) - KAPPA * grad[:, :, None] * grad[:, None, :]


def eq11_case(L, dx, sigma_ratio=1.2, cutoff_ratio=None):
    """Style force against (m_i/rho(r_i)) (div T)(r_i) on smooth_field.

    Returns dict: err = max_i |F_i - F_ref,i| / max_i |F_ref,i| (reference with the analytic
    rho(r_i)), err_sph (the same with the style's SPH rho_i in the prefactor), N, Fmax.
    """
    sigma = sigma_ratio * dx
    cutoff = None if cutoff_ratio is None else cutoff_ratio * sigma
    check_headroom((L, L), dx, 3 * sigma if cutoff is None else cutoff)
    x = lattice((L, L), dx)
    rho, _, _ = smooth_field(x, L)
    m = rho * dx * dx
    pair = PairSettings(sigma=sigma, kappa=KAPPA, fe=FE, cutoff=cutoff, kernel="gaussian")
    with ParticleSystem((L, L), x, m, pair) as s:
        s.evaluate()
        F = s.forces()
        rho_sph = s.density()
    divT = div_korteweg(x, L)
    ref = (m / rho)[:, None] * divT
    ref_sph = (m / rho_sph)[:, None] * divT
    scale = np.abs(ref).max()
    return dict(
        N=len(x),
        sigma=sigma,
        Fmax=scale,
        err=float(np.abs(F - ref).max() / scale),
        err_sph=float(np.abs(F - ref_sph).max() / np.abs(ref_sph).max()),
    )


# ---- shear wave -----------------------------------------------------------------------


def lattice_shear_rate(dim, dx, sigma, rc, k, eta, m, rho, longitudinal=False):
    """Exact decay rate of the mode v_x = U sin(k y) on the lattice, and a bound on the
    largest friction rate (for the time step).  ``longitudinal``: the mode
    v_y = U sin(k y) instead (x_ij^2 -> y_ij^2 below; continuum limit 2 eta k^2/rho,
    since div[eta (grad v + grad v^T)] = 2 eta v_y'' for it).

    On a perfect lattice with uniform m, rho, eta, the friction force on i,
    -sum_j c_ij eta [v_ij + (d+2) e_ij (e_ij.v_ij)], c_ij = m^2 (2 W(r)/sigma^2) / rho^2,
    has for v_x,i = U sin(k y_i) the x component
        -eta U sin(k y_i) sum_j c_ij (1 - cos(k y_ij)) (1 + (d+2) x_ij^2 / r_ij^2)
    (the sin(k y_ij) part cancels between j and its mirror image, the y component by
    x -> -x symmetry), so m dv/dt = -m Gamma v with
        Gamma = (eta/m) sum_{j != i} c_ij (1 - cos k y_ij) (1 + (d+2) x_ij^2/r_ij^2).
    Small k: 1 - cos ky ~ k^2 y^2/2 and isotropic moments give Gamma -> eta k^2 / rho.
    Gershgorin: every friction rate <= (eta/m) 2 (d+3) sum_j c_ij.
    Also returns the lattice SPH density m sum_j W(r_ij) (self term included).
    """
    n = int(math.ceil(rc / dx)) + 1
    ax = np.arange(-n, n + 1) * dx
    grid = np.meshgrid(*[ax] * dim, indexing="ij")
    R = np.stack([g.ravel() for g in grid], axis=1)
    r2 = (R**2).sum(1)
    keep = (r2 > 0) & (r2 < rc * rc)
    R, r2 = R[keep], r2[keep]
    c = kernel_norm(dim, sigma, rc)
    W = c * np.exp(-r2 / sigma**2)
    cij = m * m * (2.0 * W / sigma**2) / rho**2
    e2 = (R[:, 1] if longitudinal else R[:, 0]) ** 2 / r2
    gamma = eta / m * np.sum(cij * (1 - np.cos(k * R[:, 1])) * (1 + (dim + 2) * e2))
    gmax = eta / m * 2 * (dim + 3) * np.sum(cij)
    return float(gamma), float(gmax), float(m * (c + W.sum()))


def shear_wave(box, dx, sigma, eta=1.0, rho0=RHO_V, U=1e-3, decay=0.5, nsamp=20, skin=SKIN,
               courant=0.5):
    """Integrate the shear wave v_x = U sin(2 pi y / L_y) with fix nve and fit its decay.

    Uniform masses m = rho0 dx^d on a perfect lattice; rho0 = rho_v (a minimum of f:
    thermal pressure ~0, f'' > 0) because a nonzero pressure gives the sheared lattice a
    first-order conservative restoring force that is not viscosity (measured: rho0 = 3.3,
    p = 5.7 changes the rate by 44 %; rho0 = 2, spinodal, by 3 %).
    Time step dt = courant / (bound on the largest friction rate); run until the
    continuum prediction has decayed by exp(-decay).

    Velocity Verlet with a force linear in the half-step velocity multiplies the mode by
    exactly (1 - Gamma dt) per step after the first, so the expected fitted rate is
    -ln(1 - Gamma dt)/dt (reported as ``disc_dt``).
    """
    dim = len(box)
    Ly = box[1]
    k = 2 * np.pi / Ly
    rc = 3 * sigma
    nat, nall, nmax = check_headroom(box, dx, rc, skin)
    x = lattice(box, dx)
    m = np.full(len(x), rho0 * dx**dim)
    rho_lat = lattice_shear_rate(dim, dx, sigma, rc, k, eta, m[0], 1.0)[2]
    gam_disc, gmax, _ = lattice_shear_rate(dim, dx, sigma, rc, k, eta, m[0], rho_lat)
    dt = courant / gmax
    gam_cont = eta * k * k / rho_lat
    every = max(1, int(round(decay / (gam_cont * dt) / nsamp)))
    nsteps = every * nsamp

    pair = PairSettings(sigma=sigma, kappa=KAPPA, fe=FE, eta=(eta, eta), kernel="gaussian")
    with ParticleSystem(box, x, m, pair, timestep=dt, skin=skin) as s:
        s.evaluate()
        f_rest = float(np.abs(s.forces()).max())  # v = 0: conservative force only
        rho_sph = s.density()
        v = np.zeros_like(x)
        v[:, 0] = U * np.sin(k * x[:, 1])
        s.set_velocities(v)
        lmp = s.lmp
        lmp.command("fix sw_nve all nve")
        if dim == 2:
            lmp.command("fix sw_2d all enforce2d")
        lmp.command(f"variable sw_num atom mass*vx*sin({k!r}*y)")
        lmp.command(f"variable sw_den atom mass*sin({k!r}*y)^2")
        lmp.command("compute sw_sum all reduce sum v_sw_num v_sw_den")
        lmp.command("variable sw_a equal c_sw_sum[1]/c_sw_sum[2]")
        lmp.command(f"fix sw_vec all vector {every} v_sw_a")
        lmp.command(f"run {nsteps}")
        a = np.array([lmp.extract_fix("sw_vec", 0, 1, i) for i in range(nsamp + 1)])
        vmax_y = float(np.abs(s.velocities_now()[:, 1]).max())

    t = np.arange(nsamp + 1) * every * dt
    # skip t = 0: the first step multiplies by (1 - Gamma dt/2)^2, the others by (1 - Gamma dt)
    p = np.polyfit(t[1:], np.log(a[1:]), 1)
    resid = float(np.abs(np.log(a[1:]) - np.polyval(p, t[1:])).max())
    meas = -float(p[0])
    rho = float(rho_sph.mean())
    return dict(
        N=nat, nall=nall, dim=dim, dx=dx, sigma=sigma, ksigma=k * sigma, dt=dt, nsteps=nsteps,
        f_rest=f_rest, rho=rho, rho_lat=rho_lat, rho_spread=float(np.ptp(rho_sph)),
        a0=float(a[0]), meas=meas, disc=gam_disc, disc_dt=-math.log(1 - gam_disc * dt) / dt,
        cont=eta * k * k / rho, fit_resid=resid, vmax_y=vmax_y,
    )


# --------------------------------------------------------------------------------------
# tests


def test_korteweg_identity():
    """The reference of Eq. (11) uses div T = -rho grad(f' - kappa lap rho); check it
    against central differences of the explicit Korteweg tensor on the smooth field.

    Tolerance 1e-6 relative: central differences with h = 1e-3 err by ~h^2 |T'''|/6
    (measured 1.1e-7 relative); round-off is ~1e-16/h = 1e-13.
    """
    L, h = 10.0, 1e-3
    rng = np.random.default_rng(1)
    x = rng.uniform(0, L, (50, 2))
    div = np.zeros((len(x), 2))
    for b in range(2):  # (div T)_a = sum_b d_b T_ab
        e = np.zeros(2)
        e[b] = h
        dT = (korteweg_tensor(x + e, L) - korteweg_tensor(x - e, L)) / (2 * h)
        div += dT[:, :, b]
    ref = div_korteweg(x, L)
    assert np.abs(div - ref).max() < 1e-6 * np.abs(ref).max()


EQ11_L = 10.0
EQ11_DX = (0.5, 0.25, 0.125)


def test_eq11_convergence_default_cutoff():
    """Eq. (11): style force vs (m_i/rho_i)(div T)(r_i), default cutoff 3 sigma.

    Field rho = 1.8 + 0.3 sin(2 pi x/L) + 0.2 cos(2 pi y/L), L = 10, masses
    m_i = rho(r_i) dx^2, sigma = 1.2 dx, dx = 0.5, 0.25, 0.125 (N = 400 ... 6400).
    rho_i in the prefactor is the analytic rho(r_i): then the reference is exactly
    -m_i grad mu(r_i), the continuum limit of -dF_h/dr_i, and contains nothing computed
    by the style (the SPH rho_i differs from rho(r_i) by O(sigma^2), the same order
    as the error measured, so it would not change the rate; both are in the study).
    Measured: err = 8.4e-2, 2.4e-2, 7.3e-3 (rate 1.83, 1.69; fit 1.76).
    Asserted: err decreases monotonically, fitted rate > 1.5, finest err < 1e-2.
    Why 1.5 and not 2: the leading error is the O(sigma^2) smoothing (rate 2), but the
    truncated kernel adds a dx-independent floor of about q^2 e^{-q^2}/(1 - e^{-q^2})
    = 1.1e-3 at q = r_c/sigma = 3 (grad W of the style omits the jump of W at r_c, so
    the discrete gradient's second moment is short by that fraction), which lowers the
    slope of the last interval to ~1.7.  1.5 still rules out a first-order scheme
    (rate 1) with margin; the 4 sigma test below shows the clean rate 2.
    """
    errs = [eq11_case(EQ11_L, dx)["err"] for dx in EQ11_DX]
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:])), errs
    rate = fitted_rate(EQ11_DX, errs)
    assert rate > 1.5, (rate, errs)
    assert errs[-1] < 1e-2, errs


def test_eq11_convergence_wide_cutoff():
    """Eq. (11) with cutoff 4 sigma, where the truncation floor is 16 e^{-16} = 1.8e-6:
    the error is the pure O(sigma^2) smoothing term.

    Same field and levels as the default-cutoff test.  Measured: 8.5e-2, 2.3e-2,
    5.9e-3, fitted rate 1.92 (1.90 and 1.95 per interval; the (k sigma)^4 term still
    matters at the coarsest level, k sigma = 0.38).  Asserted: monotone, rate > 1.8
    (second order), finest err < 8e-3.
    """
    errs = [eq11_case(EQ11_L, dx, cutoff_ratio=4.0)["err"] for dx in EQ11_DX]
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:])), errs
    rate = fitted_rate(EQ11_DX, errs)
    assert rate > 1.8, (rate, errs)
    assert errs[-1] < 8e-3, errs


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("longitudinal", [False, True], ids=["transverse", "longitudinal"])
def test_friction_force_static(dim, longitudinal):
    """Friction force of a sinusoidal velocity field on the perfect lattice, one
    evaluation (no time stepping): F_i = -m Gamma v_i with Gamma the lattice sum.

    Modes v_x = U sin(k y) (shear) and v_y = U sin(k y) (compression), dx = 0.5,
    sigma = 0.6, eta = 1, U = 1e-3.  The two modes weigh the alpha and beta terms
    differently (shear: alpha + beta/(d+2); compression: alpha + 3 beta/(d+2), for
    isotropic moments), so together they pin alpha = 1, beta = d + 2; the traceless
    alpha = beta = 5/3 of sdpd/taitwater has the same shear rate but a 33 % lower
    compression rate in 3D.
    Tolerances: force against -m Gamma v within 1e-9 of max |F|, the other components
    below 1e-9 of it (round-off of sums of ~100 pair terms; measured 3e-12 and
    <= 1.1e-11); compression rate vs the continuum 2 eta k^2/rho within 5 % (measured
    ratio 1.014 in 2D, 1.016 in 3D: the longitudinal lattice sum is ~2 % high, see the
    shear-wave docstring; the shear ratio at this sigma = 1.2 dx is 0.945 / 0.963).
    """
    box = SHEAR_BOXES[dim]
    dx, sigma, U, eta = 0.5, 0.6, 1e-3, 1.0
    k = 2 * np.pi / box[1]
    x = lattice(box, dx)
    m = np.full(len(x), RHO_V * dx**dim)
    comp = 1 if longitudinal else 0
    v = np.zeros_like(x)
    v[:, comp] = U * np.sin(k * x[:, 1])
    pair = PairSettings(sigma=sigma, kappa=KAPPA, fe=FE, eta=(eta, eta), kernel="gaussian")
    with ParticleSystem(box, x, m, pair, velocities=v) as s:
        s.evaluate()
        F = s.forces()
        rho = float(s.density().mean())
    gam = lattice_shear_rate(dim, dx, sigma, 3 * sigma, k, eta, m[0], rho, longitudinal)[0]
    pred = -m[0] * gam * v[:, comp]
    scale = np.abs(pred).max()
    assert np.abs(F[:, comp] - pred).max() < 1e-9 * scale
    others = np.delete(F, comp, axis=1)
    assert np.abs(others).max() < 1e-9 * scale
    if longitudinal:
        assert abs(gam / (2 * eta * k * k / rho) - 1) < 0.05


# 2D: the 16 x 16 box of the brief; 3D: 3 x 16 x 3 (the mode is uniform in x and z, and
# the periodic lattice sum is the same as in a wide box; 16 x 16 x 4 at dx = 0.5 has
# ~26800 local+ghost atoms > nmax = 16384 and crashes, see check_headroom)
SHEAR_BOXES = {2: (16.0, 16.0), 3: (3.0, 16.0, 3.0)}


@pytest.mark.parametrize("dim", [2, 3])
def test_shear_wave_matches_lattice_sum(dim):
    """Decay of v_x = U sin(2 pi y/16) against the exact discrete rate of the friction.

    dx = 0.5, sigma = 1.2 dx = 0.6 (the project's ratio), eta = 1, kT = 0, U = 1e-3,
    rho0 = rho_v = 1, dt = 0.5 / (Gershgorin bound on the friction rates), run until
    exp(-0.5) of the continuum decay, 20 samples.
    Checks:
    * at rest the conservative force vanishes by lattice symmetry: max |F| < 1e-12
      (measured ~3e-16);
    * ln a(t) is a straight line (max residual < 1e-4; measured ~1e-6): the mode is an
      exact eigenvector of the lattice friction, nothing else is excited;
    * fitted rate vs -ln(1 - Gamma_disc dt)/dt, Gamma_disc the lattice sum of
      :func:`lattice_shear_rate`, within 1e-3 (measured 2.8e-5 in 2D, 4.1e-5 in 3D, the
      same at U = 1e-4: a linear-response remainder of the conservative lattice forces
      of the displaced particles, rho_SPH = 0.99988 rho_v so p is not exactly 0; at
      U = 1e-2 it grows to 1e-3 in 2D).  This checks c_ij, the alpha = 1,
      beta = d + 2 tensor, eta_ij and the time integration of the friction: a wrong
      beta (e.g. the traceless 5/3) or a factor 2 in c_ij would be off by > 10 %.
    * the SPH density is uniform and equals m sum_j W (to 1e-12).
    """
    r = shear_wave(SHEAR_BOXES[dim], 0.5, 0.6)
    assert r["f_rest"] < 1e-12, r
    assert r["rho_spread"] < 1e-12 and abs(r["rho"] - r["rho_lat"]) < 1e-12, r
    assert abs(r["a0"] - 1e-3) < 1e-12, r
    assert r["fit_resid"] < 1e-4, r
    assert abs(r["meas"] / r["disc_dt"] - 1) < 1e-3, r


@pytest.mark.parametrize("dim", [2, 3])
def test_shear_wave_continuum_viscosity(dim):
    """Decay rate of the shear wave vs the continuum eta k^2 / rho, within 5 %.

    Resolution: L_y = 16, dx = 0.5, sigma = 1.5 dx = 0.75 (k sigma = 0.29, asserted
    < 0.3), rho = the style's uniform SPH density, other settings as above.
    Measured ratio: 0.973 (2D), 0.980 (3D).
    Why sigma = 1.5 dx and not the project's 1.2 dx: on a square/cubic lattice the
    lattice sum of the beta e_ij e_ij term, sum_j W x^2 y^2 / r^2, is not the isotropic
    continuum moment (x^2 y^2/r^2 is not smooth at r = 0, so its lattice sum does not
    converge at fixed sigma/dx).  At sigma = 1.2 dx the shear rate is 0.945 (2D) /
    0.964 (3D) of eta k^2/rho and stays at 0.950 / 0.968 as dx -> 0 at fixed sigma/dx
    (the longitudinal rate is ~2 % high instead); see the study tables.  The 5 %
    bound covers this lattice anisotropy (limits 0.980 in 2D, 0.988 in 3D at 1.5 dx)
    plus the O((k sigma)^2) smoothing (~1 % at k sigma = 0.29).
    """
    r = shear_wave(SHEAR_BOXES[dim], 0.5, 0.75)
    assert r["ksigma"] < 0.3
    assert abs(r["meas"] / r["cont"] - 1) < 0.05, r
    # and the lattice sum explains the remainder
    assert abs(r["meas"] / r["disc_dt"] - 1) < 1e-3, r
