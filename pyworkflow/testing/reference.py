"""Helpers of the validation tests, shared with the studies in ``analysis/`` (which
import them from here, never from ``tests/``).

1. Structure factor of the noisy uniform vapor against the discrete Gaussian (RPA)
   theory and the continuum (``tests/test_validation_fluid.py`` derives it;
   ``analysis/study_structure_factor.py`` prints the tables).
2. Laplace law: the kappa_eff continuum functional, relaxed particle slabs and
   droplets (``tests/test_validation_fluid.py``, ``analysis/study_laplace.py``).
3. Continuum consistency of the pair style: eq. (11) on a smooth field, the friction
   of shear waves against the exact lattice sum (the same helpers as
   ``tests/test_pair_continuum.py``; ``analysis/study_continuum.py``).
4. :func:`random_config`: a jittered lattice with unequal masses (the pair-style tests'
   fixture, ``analysis/pair_checks.py``).

Free energies come from the registry (:mod:`pyworkflow.physics.models`).  Units: LAMMPS ``lj``.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import cKDTree

from pyworkflow.physics import models
from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice

SIGMA = 0.6
SPACING = 0.5
KAPPA = 1.0
DOUBLEWELL = ("doublewell", 0.5, 1.0, 3.0)  # A, rho_v, rho_l
VDW = ("vdw", 1.0, 0.75, 0.2)  # kT_eos, a, b: T/Tc = 0.9, rho_c = 5/3
KAPPA_VDW = 0.079
VDW_GUESS = (0.71, 2.76)


# --------------------------------------------------------------------------------------
# free-energy models and kernel (numpy, same formulas as the pair style)
# --------------------------------------------------------------------------------------


class FreeEnergy:
    """f, f', f'', thermal pressure p = rho f' - f of a ``PairSettings.fe`` tuple: an
    adaptor over the registry (:func:`pyworkflow.physics.models.from_fe`)."""

    def __init__(self, fe):
        self.fe = tuple(fe)
        self.model = models.from_fe(fe)
        self.f, self.df, self.d2f = self.model.f, self.model.df, self.model.d2f

    def p(self, r):
        return self.model.p(r)

    def coexistence(self, guess=None):
        """(rho_v, rho_l, mu, p) of the flat-interface coexistence (equal mu and p);
        ``guess`` is accepted for compatibility and not needed (the registry brackets
        the roots)."""
        c = self.model.coexistence()
        return float(c["rho_v"]), float(c["rho_l"]), float(c["mu"]), float(c["p"])


def _gauss_legendre(a, b, n=400):
    t, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (b - a) * t + 0.5 * (b + a), 0.5 * (b - a) * w


def kernel_norm2d(sigma, rc):
    return 1.0 / (math.pi * sigma**2 * (1.0 - math.exp(-((rc / sigma) ** 2))))


def kernel_hat(k, sigma=SIGMA, rc=None):
    """2D Fourier transform of the truncated, normalized Gaussian (W_hat(0) = 1)."""
    from scipy.special import j0

    rc = 3 * sigma if rc is None else rc
    r, w = _gauss_legendre(0.0, rc)
    c = kernel_norm2d(sigma, rc)
    k = np.atleast_1d(np.asarray(k, dtype=float))
    vals = (c * np.exp(-(r**2) / sigma**2) * 2 * np.pi * r * w)[None, :] * j0(k[:, None] * r[None, :])
    return vals.sum(axis=1)


def kernel_m2(sigma=SIGMA, rc=None):
    """M2 = int W x_1^2 d^2x of the truncated kernel (sigma^2/2 untruncated)."""
    rc = 3 * sigma if rc is None else rc
    r, w = _gauss_legendre(0.0, rc)
    return float((kernel_norm2d(sigma, rc) * math.pi * r**3 * np.exp(-(r**2) / sigma**2) * w).sum())


# --------------------------------------------------------------------------------------
# 1. structure factor
# --------------------------------------------------------------------------------------


def structure_factor_rpa(k, rho, m, kT, fe=DOUBLEWELL, kappa=KAPPA, sigma=SIGMA, rc=None):
    """S_RPA(k) = 1/(1 + rho m Phi(k)/kT) of the discrete model (module docstring)."""
    F = FreeEnergy(fe)
    W = kernel_hat(k, sigma, rc)
    k = np.asarray(k, dtype=float)
    phi = (F.d2f(rho) + kappa * k**2) * W**2 + 2 * F.p(rho) / rho**2 * W * (1 - W)
    return 1.0 / (1.0 + rho * m * phi / kT)


def structure_factor_continuum(k, rho, m, kT, fe=DOUBLEWELL, kappa=KAPPA):
    """kT/(rho m (f'' + kappa k^2)): continuum Gaussian field, no kernel, no ideal gas."""
    F = FreeEnergy(fe)
    return kT / (rho * m * (F.d2f(rho) + kappa * np.asarray(k, dtype=float) ** 2))


def add_nve(system):
    system.lmp.command("fix sphk_nve all nve")
    system.lmp.command("fix sphk_2d all enforce2d")


def sample_structure_factor(L=10.0, rho=1.2, kT=0.01, dt=0.02, t_eq=20.0, t_run=300.0,
                            every=0.5, eta=1.0, seed=3, kmax=6.5, nblocks=10, fe=DOUBLEWELL,
                            kappa=KAPPA, sigma=SIGMA):
    """Noisy NVE run of a uniform 2D vapor; S(k) averaged over shells |n|^2 = const.

    Returns a dict: k, n2, nvec (independent vectors per shell, half plane), S (mean over
    samples and vectors), se (standard error from ``nblocks`` time blocks), m, N, and the
    run averages T (kinetic temperature), P (virial + kinetic pressure), rho_mean (mean SPH
    density <rho_i>), rho_min, rho_max (extremes seen), wall (s).
    """
    x = square_lattice((L, L), SPACING)
    n_atoms = len(x)
    m = rho * SPACING**2
    pair = PairSettings(sigma=sigma, kappa=kappa, fe=fe, eta=(eta, eta), kT=kT, seed=seed,
                        kernel="tapered")  # S_RPA uses the cut Gaussian: they differ by ~e^-9
    nmax = int(math.floor(kmax * L / (2 * np.pi)))
    nx = np.arange(0, nmax + 1)
    ny = np.arange(-nmax, nmax + 1)
    NX, NY = np.meshgrid(nx, ny, indexing="ij")
    n2 = NX**2 + NY**2
    keep = ((NX > 0) | (NY > 0)) & (n2 <= nmax * nmax)
    shells, inv = np.unique(n2[keep], return_inverse=True)
    nvec = np.bincount(inv)
    nsamp = int(round(t_run / every))
    per_block = nsamp // nblocks
    blocks = np.zeros((nblocks, len(shells)))
    every_steps = int(round(every / dt))
    temps, press, rstats = [], [], []
    t0 = time.time()
    with ParticleSystem(box=(L, L), positions=x, masses=np.full(n_atoms, m), pair=pair,
                        timestep=dt) as s:
        add_nve(s)
        s.lmp.command(f"velocity all create {kT!r} {seed} mom yes rot no dist gaussian")
        s.lmp.command("run 0 post no")
        s.lmp.command(f"run {int(round(t_eq / dt))} pre no post no")
        # time averages of T and P over each sampling interval (instantaneous P is noisy)
        s.lmp.command(f"fix sphk_tpav all ave/time 1 {every_steps} {every_steps} c_thermo_temp c_thermo_press")
        s.lmp.command("run 0 post no")
        for i in range(per_block * nblocks):
            s.lmp.command(f"run {every_steps} pre no post no")
            xx = s.positions_now()
            ex = np.exp(-2j * np.pi / L * np.outer(xx[:, 0], nx))
            ey = np.exp(-2j * np.pi / L * np.outer(xx[:, 1], ny))
            nk2 = np.abs(ex.T @ ey) ** 2 / n_atoms
            blocks[i // per_block] += np.bincount(inv, weights=nk2[keep]) / nvec
            temps.append(s.lmp.extract_fix("sphk_tpav", 0, 1, 0))
            press.append(s.lmp.extract_fix("sphk_tpav", 0, 1, 1))
            if i % 10 == 0:
                r = s.density()
                rstats.append((r.mean(), r.min(), r.max()))
    blocks /= per_block
    rstats = np.array(rstats)
    return dict(
        k=2 * np.pi * np.sqrt(shells) / L, n2=shells, nvec=nvec, S=blocks.mean(axis=0),
        se=blocks.std(axis=0, ddof=1) / math.sqrt(nblocks), m=m, N=n_atoms, rho=rho, kT=kT,
        T=float(np.mean(temps)), P=float(np.mean(press)), rho_mean=float(rstats[:, 0].mean()),
        rho_min=float(rstats[:, 1].min()), rho_max=float(rstats[:, 2].max()),
        wall=time.time() - t0,
    )



_add_nve = add_nve  # the earlier private name


# --------------------------------------------------------------------------------------
# 2. Laplace law
# --------------------------------------------------------------------------------------


def kappa_eff(fe, kappa, sigma=SIGMA, rc=None):
    """kappa_eff(rho) = kappa + M2 p(rho)/rho^2, the gradient coefficient of F_h (module doc)."""
    F, m2 = FreeEnergy(fe), kernel_m2(sigma, rc)
    return lambda r: kappa + m2 * F.p(r) / r**2


def gamma_continuum(fe, kappa, guess=VDW_GUESS, effective=False):
    """Flat-interface tension int sqrt(2 kappa omega) drho (bare or effective kappa)."""
    F = FreeEnergy(fe)
    rv, rl, mu, pc = F.coexistence(guess)
    kap = kappa_eff(fe, kappa) if effective else (lambda r: kappa + 0 * r)
    r, w = _gauss_legendre(rv, rl, 400)
    om = np.maximum(F.f(r) - mu * r + pc, 0.0)
    return float((np.sqrt(2 * kap(r) * om) * w).sum())


def ch_equilibrium(box, n, rho0, fe, kappa, dt=4.0, tol=1e-9, maxit=40000):
    """Equilibrium density on a periodic grid (n points per axis, 1D or 2D) of the
    continuum functional int f + kappa(rho)|grad rho|^2/2, at the mass of rho0.

    Conserved gradient flow rho_t = lap mu, mu = f' - kappa lap rho - kappa'|grad rho|^2/2,
    semi-implicit (stabilized) in Fourier space.  ``kappa`` is a number or a function of
    rho.  Returns (rho, mu, iterations).
    """
    F = FreeEnergy(fe)
    kfun = kappa if callable(kappa) else (lambda r: kappa + 0 * r)
    dim = len(box)
    ks = [2 * np.pi * np.fft.fftfreq(n, d=L / n) for L in box]
    K = np.meshgrid(*ks, indexing="ij")
    k2 = sum(kk**2 for kk in K)
    rho = rho0.copy()
    kap0 = float(np.max(kfun(rho)))
    S = 1.0
    den = 1.0 + dt * k2 * (S + kap0 * k2)

    def grad(a):
        ah = np.fft.fftn(a)
        return [np.real(np.fft.ifftn(1j * kk * ah)) for kk in K]

    def mu_of(r):
        rh = np.fft.fftn(r)
        lap = np.real(np.fft.ifftn(-k2 * rh))
        g2 = sum(g**2 for g in grad(r))
        h = 1e-6
        dk = (kfun(r + h) - kfun(r - h)) / (2 * h)
        return F.df(r) - kfun(r) * lap - 0.5 * dk * g2, lap

    for it in range(maxit):
        mu, lap = mu_of(rho)
        nl = mu + kap0 * lap - S * rho
        new = np.real(np.fft.ifftn((np.fft.fftn(rho) - dt * k2 * np.fft.fftn(nl)) / den))
        d = np.abs(new - rho).max()
        rho = new
        if d < tol * dt:
            break
    if dim not in (1, 2):
        raise ValueError("ch_equilibrium works in 1D and 2D")
    return rho, mu_of(rho)[0], it


def continuum_droplet(L, R, fe=VDW, kappa=KAPPA_VDW, guess=VDW_GUESS, effective=True, width=1.0):
    """Equilibrium continuum droplet (grid h = SPACING/2, so the lattice points
    (i + 1/2) SPACING are grid points) from a tanh start of radius R at coexistence."""
    F = FreeEnergy(fe)
    rv, rl, _, _ = F.coexistence(guess)
    n = int(round(2 * L / SPACING))
    xg = np.arange(n) * (L / n)
    X, Y = np.meshgrid(xg, xg, indexing="ij")
    r = np.hypot(X - L / 2, Y - L / 2)
    rho0 = 0.5 * (rv + rl) - 0.5 * (rl - rv) * np.tanh((r - R) / width)
    kap = kappa_eff(fe, kappa) if effective else kappa
    rho, mu, it = ch_equilibrium((L, L), n, rho0, fe, kap)
    core, far = rho[r < 1.0].mean(), rho[r > L / 2 - 1].mean()
    M = rho.sum() * (L / n) ** 2
    Re = math.sqrt((M - far * L * L) / (math.pi * (core - far)))
    return dict(rho=rho, mu=float(mu.mean()), core=core, far=far, M=M, Re=Re,
                dp=float(F.p(core) - F.p(far)))


def continuum_slab(Lx, Ly, fe=VDW, kappa=KAPPA_VDW, guess=VDW_GUESS, effective=True, width=1.0):
    """1D equilibrium profile (grid h = SPACING/2 along y) of a liquid slab |y - Ly/2| < Ly/4."""
    F = FreeEnergy(fe)
    rv, rl, _, _ = F.coexistence(guess)
    n = int(round(2 * Ly / SPACING))
    y = np.arange(n) * (Ly / n)
    H = Ly / 4
    rho0 = rv + 0.5 * (rl - rv) * (np.tanh((y - Ly / 2 + H) / width) - np.tanh((y - Ly / 2 - H) / width))
    kap = kappa_eff(fe, kappa) if effective else kappa
    rho, mu, it = ch_equilibrium((Ly,), n, rho0, fe, kap)
    return dict(rho=rho, y=y, mu=float(mu.mean()))


def lattice_masses_from_grid(box, rho_grid):
    """m_i = rho(x_i) SPACING^d at the lattice points, read off a grid of step SPACING/2
    (lattice point (i + 1/2) SPACING is grid index 2i + 1); rescaled to the grid's mass."""
    x = square_lattice(box, SPACING)
    idx = np.rint(x / (SPACING / 2)).astype(int)
    m = rho_grid[tuple(idx[:, a] for a in range(len(box)))] * SPACING ** len(box)
    h = SPACING / 2
    return x, m * (rho_grid.sum() * h ** len(box) / m.sum())


def relax_particles(box, x, m, fe, kappa, t_relax, dt=0.02, eta=1.0, etarho=None):
    """Deterministic relaxation (friction, no noise; fix nve + enforce2d) for t_relax.

    Returns positions, SPH densities, per-atom virial stress (N, 6; pressure*area units,
    ``compute stress/atom NULL virial``), the global pxx, pyy (virial + kinetic, the kinetic
    part is < 1e-5 here), pe = F_h, ke, the smallest pair distance.
    """
    pair = PairSettings(sigma=SIGMA, kappa=kappa, fe=fe, eta=(eta, eta), etarho=etarho,
                        kernel="tapered")
    with ParticleSystem(box=box, positions=x, masses=m, pair=pair, timestep=dt) as s:
        add_nve(s)
        s.lmp.command("compute sphk_sa all stress/atom NULL virial")
        s.lmp.command("compute sphk_sas all reduce sum c_sphk_sa[1] c_sphk_sa[2]")
        # a thermo_style command resets thermo_modify norm: re-issue it
        s.lmp.command("thermo_style custom step pe ke pxx pyy c_sphk_sas[1] c_sphk_sas[2]")
        s.lmp.command("thermo_modify norm no")
        s.lmp.command("run 0 post no")
        s.lmp.command(f"run {int(round(t_relax / dt))} pre no post no")
        s.lmp.command("run 0 post no")
        xx = s.positions_now()
        sa = np.ctypeslib.as_array(s.lmp.gather("c_sphk_sa", 1, 6)).reshape(-1, 6).copy()
        out = dict(x=xx, rho=s.density(), stress=sa, pxx=s.lmp.get_thermo("pxx"),
                   pyy=s.lmp.get_thermo("pyy"), pe=s.energy(), ke=s.lmp.get_thermo("ke"))
    xw = np.mod(xx, np.asarray(box))
    d, _ = cKDTree(xw, boxsize=np.asarray(box)).query(xw, k=2)
    out["nn_min"] = float(d[:, 1].min())
    return out


def slab_tension(Lx=8.0, Ly=32.0, t_relax=100.0, fe=VDW, kappa=KAPPA_VDW, guess=VDW_GUESS):
    """gamma = Ly (P_yy - P_xx)/2 of a relaxed liquid slab (masses from the kappa_eff
    continuum profile); also the bulk p(rho_i) of both phases and P_yy."""
    F = FreeEnergy(fe)
    rv, rl, _, _ = F.coexistence(guess)
    prof = continuum_slab(Lx, Ly, fe, kappa, guess)
    nxg = int(round(2 * Lx / SPACING))
    grid = np.tile(prof["rho"], (nxg, 1))
    x, m = lattice_masses_from_grid((Lx, Ly), grid)
    out = relax_particles((Lx, Ly), x, m, fe, kappa, t_relax, etarho=(rv, rl))
    y = np.mod(out["x"][:, 1], Ly)
    liq = np.abs(y - Ly / 2) < Ly / 8
    vap = np.abs(y - Ly / 2) > 3 * Ly / 8
    out.update(gamma=Ly * (out["pyy"] - out["pxx"]) / 2,
               p_liq=float(F.p(out["rho"][liq].mean())), p_vap=float(F.p(out["rho"][vap].mean())),
               rho_liq=float(out["rho"][liq].mean()), rho_vap=float(out["rho"][vap].mean()))
    return out


def droplet_jump(L=24.0, R=6.0, t_relax=100.0, fe=VDW, kappa=KAPPA_VDW, guess=VDW_GUESS,
                 r_core=1.0):
    """Relaxed particle droplet (masses from the kappa_eff continuum droplet).

    Returns Re (equimolar radius from the mass balance with the centre and far-vapor SPH
    densities), dp_vir (per-atom virial pressure, centre r < r_core minus far r > L/2 - 1,
    region area = sum m_i/rho_i), dp_rho (p(rho) of the mean SPH densities there), the
    continuum droplet of the same start (dict ``cont``) and the relaxation diagnostics.
    """
    F = FreeEnergy(fe)
    rv, rl, _, _ = F.coexistence(guess)
    cont = continuum_droplet(L, R, fe, kappa, guess)
    x, m = lattice_masses_from_grid((L, L), cont["rho"])
    out = relax_particles((L, L), x, m, fe, kappa, t_relax, etarho=(rv, rl))
    d = out["x"] - L / 2
    d -= L * np.round(d / L)
    r = np.linalg.norm(d, axis=1)
    vol = m / out["rho"]
    sa = out["stress"]
    core, far = r < r_core, r > L / 2 - 1

    def pvir(sel):
        return -(sa[sel, 0] + sa[sel, 1]).sum() / (2 * vol[sel].sum())

    rc_, rf = out["rho"][core].mean(), out["rho"][far].mean()
    Re = math.sqrt((m.sum() - rf * L * L) / (math.pi * (rc_ - rf)))
    out.update(Re=Re, rho_core=float(rc_), rho_far=float(rf), dp_vir=pvir(core) - pvir(far),
               dp_rho=float(F.p(rc_) - F.p(rf)), cont=cont, M=float(m.sum()))
    return out



# --------------------------------------------------------------------------------------
# 3. continuum consistency of the pair style (eq. 11, shear waves)
# --------------------------------------------------------------------------------------

A, RHO_V, RHO_L = 0.5, 1.0, 3.0
FE = ("doublewell", A, RHO_V, RHO_L)
DW_MODEL = models.from_fe(FE)
SKIN = 0.3  # ParticleSystem default


def lattice(box, dx):
    """Square / simple-cubic lattice points (i + 1/2) dx filling the periodic box."""
    counts = [int(round(L / dx)) for L in box]
    for L, n in zip(box, counts):
        if abs(n * dx - L) > 1e-9 * L:
            raise ValueError(f"box length {L} not a multiple of {dx}")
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
    """f'(rho) and f''(rho) of the double well f = A (rho-rv)^2 (rho-rl)^2 (registry)."""
    return DW_MODEL.df(rho), DW_MODEL.d2f(rho)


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
    f = DW_MODEL.f(rho)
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
# 4. random configurations
# --------------------------------------------------------------------------------------


def random_config(dim, n_per_side=10, spacing=0.5, jitter=0.25, seed=0):
    """Jittered lattice in a periodic box with unequal masses (ratio up to 3)."""
    box = tuple([n_per_side * spacing] * dim)
    x = square_lattice(box, spacing, jitter=jitter, rng=seed)
    rng = np.random.default_rng(seed + 100)
    m = spacing**dim * rng.uniform(1.0, 3.0, len(x))
    return box, x, m


def minimize_masses(session, m0, free, lower, **options):
    """min F_h over the masses of the ``free`` atoms of a split ``ParticleSystem`` at
    fixed positions (L-BFGS-B with dF_h/dm from the style's mu; the others held at
    ``m0``; masses >= ``lower``; ``options`` for scipy).  Returns (scipy result, masses
    (N,) at the minimum)."""
    from scipy.optimize import minimize

    m = np.array(m0, dtype=float)

    def fun(z):
        m[free] = z
        session.set_masses(m)
        session.evaluate()
        return session.energy(), session.split_forces()[2][free]

    z0 = m[free].copy()
    res = minimize(fun, z0, jac=True, method="L-BFGS-B", bounds=[(lower, None)] * len(z0),
                   options=options)
    m[free] = res.x
    return res, m


def mirror_wall_tensions(dx, eps_list, Ly=16.0, stabilize=0.16, fe=DOUBLEWELL, kappa=KAPPA,
                         wall_range="auto"):
    """Planar tensions of the mirror wall (``wall.model = "mirror"``) on the particles:
    a column 10 dx wide (periodic) between mirror walls at y = 0 and Ly, sigma = 1.2 dx,
    the tapered kernel (rc = 3 sigma), on the engine of the path
    (:class:`pyworkflow.lammps.engine.FixedEngine` with its mirror atoms and the wetting
    potential of range ``wall_range`` (:func:`pyworkflow.physics.walls.wall_field`), so F_h
    and mu are functions of the fluid's masses alone).  At coexistence (the double well: mu_c = 0,
    p_c = 0, P0 = 0) the excess grand potential is F_h itself:

        gamma_sw = min over the fluid masses of F_h / (2 L_x)

    with the column started uniform at rho_b = rho_v or rho_l and its two middle rows held
    at rho_b; gamma_lv from a liquid slab in vapor in the periodic column (no wall).
    Returns dict(gamma_lv, rows=[(eps_w, gamma_sv, gamma_sl, theta_degrees)]) and the
    column's kernel (for the continuum's :class:`pyworkflow.continuum.wall.MirrorWall`)."""
    from types import SimpleNamespace

    from scipy.optimize import minimize

    from pyworkflow.lammps.engine import FixedEngine, Solid
    from pyworkflow.physics import walls

    sigma = 1.2 * dx
    rc = 3.0 * sigma
    Lx = 10 * dx
    if fe[0] != "doublewell":
        raise ValueError("mirror_wall_tensions: the double well (coexistence at mu = p = 0)")
    rv, rl = fe[2], fe[3]
    width = math.sqrt(kappa / (2.0 * fe[1])) * 2.0 / (rl - rv)  # the double well's tanh width
    pair = PairSettings(sigma=sigma, kappa=kappa, fe=fe, split=True,
                        stabilize=stabilize, cutoff=rc)
    box = (Lx, Ly)
    x = square_lattice(box, dx)
    y = x[:, 1]
    cell = dx * dx
    held_mid = np.abs(y - 0.5 * Ly) < dx

    def relax(engine, m0, free):
        m = np.array(m0, dtype=float)
        zero = np.zeros((len(m), 2))

        def fun(z):
            m[free] = z
            _, _, U, mu = engine.evaluate(m, zero)
            return U, mu[free]

        res = minimize(fun, m[free], jac=True, method="L-BFGS-B",
                       bounds=[(1e-9 * float(np.max(m0)), None)] * int(free.sum()),
                       options=dict(maxiter=20000, maxfun=40000, ftol=1e-15, gtol=1e-11, maxcor=30))
        return float(res.fun)

    # gamma_lv: liquid in the middle half of the periodic column, two interfaces
    rho0 = rv + 0.5 * (rl - rv) * (np.tanh(y - 0.25 * Ly) - np.tanh(y - 0.75 * Ly))
    edge = np.minimum(y, Ly - y) < dx
    rho0 = np.where(held_mid, rl, np.where(edge, rv, rho0))
    eng = FixedEngine(box, x, pair, masses=rho0 * cell)
    try:
        glv = relax(eng, rho0 * cell, ~(held_mid | edge)) / (2 * Lx)
    finally:
        eng.close()
    scene = SimpleNamespace(box=box, particles=SimpleNamespace(spacing=dx, rc=rc),
                            wall=SimpleNamespace(normal="y", model="mirror", range=wall_range),
                            fluid=SimpleNamespace(rho_mean=rv, width=width))
    rows = []
    for eps in eps_list:
        phi, grad = walls.wall_field(scene, eps, x)
        solid = Solid(walls.solid_positions(scene), np.zeros(len(walls.solid_positions(scene))),
                      walls.SOLID_TYPE, walls.pair_coeffs(0.0, mirror=True), walls.lammps_box(scene),
                      partner=walls.mirror_partners(scene), axis=1, phi=phi, grad_phi=grad)
        out = []
        for rb in (rv, rl):
            m0 = np.full(len(x), rb * cell)
            solid.masses = m0[solid.partner]
            eng = FixedEngine(box, x, pair, masses=m0, solid=solid)
            try:
                out.append(relax(eng, m0, ~held_mid) / (2 * Lx))
            finally:
                eng.close()
        sv, sl = out
        th = math.degrees(math.acos(max(-1.0, min(1.0, (sv - sl) / glv))))
        rows.append((float(eps), sv, sl, th))
    return dict(gamma_lv=glv, rows=rows, sigma=sigma, rc=rc)


def pattern_with_depth(scene, depth: float, film: float = 4.0, height: float | None = None):
    """``scene`` with its pattern ``depth`` deep, the box ``height`` high on the normal
    (default as it is) and fluid.rho_mean such that the Wenzel state's film above the
    solid is ``film`` thick (the Cassie state's film then holds the grooves' liquid too),
    validated (SceneError)."""
    from dataclasses import replace

    from pyworkflow.config import scene as S
    from pyworkflow.path.refine import to_toml
    from pyworkflow.physics.pattern import fluid_volume, groove_volume, of
    from pyworkflow.physics.walls import axis

    a = axis(scene)
    box = list(scene.box)
    if height is not None:
        box[a] = float(height)
    sc = replace(scene, box=tuple(box), wall=replace(scene.wall, pattern=replace(of(scene), depth=float(depth))))
    fl = sc.fluid
    lateral = float(np.prod(sc.box)) / sc.box[a]
    liquid = film * lateral + groove_volume(sc)
    rho = fl.rho_v + (fl.rho_l - fl.rho_v) * liquid / fluid_volume(sc)
    return S.parse(to_toml(replace(sc, fluid=replace(fl, rho_mean=round(rho, 12)))))
