"""Dynamics of ``pair_style sph/korteweg`` under ``fix nve`` (real LAMMPS, no mocks).

* momentum: the pair forces (conservative, friction, noise) are equal and opposite
  pair by pair, so sum_i f_i = 0 to round-off and velocity Verlet keeps the total
  momentum, in 2D (newton on and off) and 3D;
* energy: without friction or noise, F_h + kinetic energy is conserved by velocity
  Verlet up to O(dt^2) fluctuations -- except for the jumps of F_h when a pair crosses
  the cutoff of the truncated Gaussian, which do not shrink with dt;
* equipartition: with friction and noise the kinetic temperature is kT.

Units: LAMMPS ``lj`` of the scene (length, mass, time, energy = free energy).
The numbers quoted in docstrings were measured with this file on the build of
2025-07 (lammps 2025.7.22.4.0); ``analysis/study_nve_drift.py`` prints the drift table.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice

SIGMA = 0.6
SPACING = 0.5
KAPPA = 1.0
FE = ("doublewell", 0.5, 1.0, 3.0)  # A, rho_v, rho_l


def _add_nve(system):
    system.lmp.command("fix sphk_nve all nve")
    if system.dim == 2:
        system.lmp.command("fix sphk_2d all enforce2d")


# --------------------------------------------------------------------------------------
# 1. momentum
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "dim, newton", [(2, True), (2, False), (3, True)], ids=["2d-newton", "2d-nonewton", "3d"]
)
def test_momentum_conserved_with_friction_and_noise(dim, newton):
    """Sum of forces is zero and total momentum constant, step by step, with noise.

    Vapor box (10x10 in 2D, 5x5x5 in 3D), spacing 0.5 with a 10 % jitter (so that the
    conservative forces do not vanish by lattice symmetry), rho = 1.2, sigma = 0.6,
    eta = 1, kT = 0.02, random velocities of size 0.1 with a non-zero net momentum;
    50 steps of dt = 0.005, one ``run 1`` at a time.

    Tolerances.  Each pair term is added to i and subtracted from j as the same double
    (newton on; with newton off the ghost image is recomputed from coordinates that
    differ by one rounding), so sum_i f_i is a sum of rounding errors: at most about
    eps * n_neighbours * sum|f_pair| ~ 2e-16 * 200 * (a few) * sum|f| ~ 1e-13 sum|f|.
    We allow 1e-12 * sum_i |f_i| per component (measured: <= 3e-17 in 2D and 3D).
    The same holds separately for the conservative part, the friction part and the
    noise (checked through ``split yes``).  Velocity Verlet changes P by
    dt/2 * sum f per half step plus one rounding of each m_i v_i, so we allow
    |P_n - P_0| <= 1e-12 * (sum_i m_i |v_i| + dt * sum_k sum_i |f_i|_k)
    (measured: <= 2e-14 absolute, ~1e-15 of sum m|v|).
    """
    rng = np.random.default_rng(11 + dim)
    box = (10.0, 10.0) if dim == 2 else (5.0, 5.0, 5.0)
    rho = 1.2
    x = square_lattice(box, SPACING, jitter=0.1, rng=rng)
    m = np.full(len(x), rho * SPACING**dim) * rng.uniform(0.9, 1.1, len(x))
    v = 0.1 * rng.standard_normal(x.shape) + 0.05  # net drift: P0 != 0
    dt = 0.005
    pair = PairSettings(
        sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(1.0, 1.0), kT=0.02, seed=4242, split=True
    )
    with ParticleSystem(
        box=box, positions=x, masses=m, pair=pair, velocities=v, newton=newton, timestep=dt
    ) as s:
        _add_nve(s)
        s.lmp.command("run 0")
        p0 = m @ s.velocities_now()
        v0 = s.velocities_now()
        impulse = 0.0
        worst_f = worst_p = 0.0
        parts_seen = np.zeros(3)
        for step in range(50):
            s.lmp.command("run 1 pre no post no")
            f = s.forces()
            fc, ff, _mu = s.split_forces()
            fn = f - fc - ff  # the noise
            scale = np.abs(f).sum()
            assert scale > 0
            for name, part in (("total", f), ("conservative", fc), ("friction", ff), ("noise", fn)):
                res = np.abs(part.sum(axis=0)).max() / scale
                assert res < 1e-12, f"step {step}: {name} force sum {res:.3g} * sum|f|"
            worst_f = max(worst_f, np.abs(f.sum(axis=0)).max() / scale)
            parts_seen += [np.abs(fc).sum(), np.abs(ff).sum(), np.abs(fn).sum()]
            impulse += dt * scale
            vel = s.velocities_now()
            p = m @ vel
            tol = 1e-12 * (np.abs(m[:, None] * vel).sum() + impulse)
            assert np.abs(p - p0).max() < tol, f"step {step}: dP = {p - p0}, tol {tol:.3g}"
            worst_p = max(worst_p, np.abs(p - p0).max())
        # not vacuous: every part acted, and the velocities really changed
        assert np.all(parts_seen > 1e-3 * parts_seen.sum()), parts_seen
        assert np.abs(s.velocities_now() - v0).max() > 0.05
        assert np.abs(p0).max() > 1.0
    print(f"\n{dim}D newton={newton}: max |sum f|/sum|f| = {worst_f:.2e}, max |dP| = {worst_p:.2e}")


# --------------------------------------------------------------------------------------
# 2. NVE energy
# --------------------------------------------------------------------------------------


def droplet_nve(dt, T, cutoff=None, dim=2, L=16.0, R=3.0, w=1.0, delta=1.5, kernel="gaussian"):
    """Run a tanh droplet under NVE (no friction, no noise) for time T at step dt.

    Masses m_i = rho(r_i) * spacing^d with rho(r) = 2 - tanh((r - R)/w)
    (rho_v = 1, rho_l = 3), zero initial velocities.  Returns a dict with
    E (etotal = F_h + kinetic, per step, index 0 = t 0), K (kinetic) and
    ncross[k]: how many pairs crossed the cutoff during step k (k >= 1), counted in
    numpy from the positions with the minimum image (LAMMPS includes r^2 < rc^2).
    """
    box = (L,) * dim
    x0 = square_lattice(box, SPACING)
    r = np.linalg.norm(x0 - np.array(box) / 2, axis=1)
    m = (2.0 - np.tanh((r - R) / w)) * SPACING**dim
    rc = 3.0 * SIGMA if cutoff is None else cutoff
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, cutoff=cutoff, kernel=kernel)
    # candidate pairs: all within rc + delta at t = 0; valid while 2 max|dx| < delta
    cand = cKDTree(x0, boxsize=L).query_pairs(rc + delta, output_type="ndarray")

    def inside(x):
        d = x[cand[:, 0]] - x[cand[:, 1]]
        d -= L * np.round(d / L)
        return np.einsum("ij,ij->i", d, d) < rc * rc

    n = int(round(T / dt))
    E = np.empty(n + 1)
    K = np.empty(n + 1)
    ncross = np.zeros(n + 1, dtype=int)
    maxdisp = 0.0
    with ParticleSystem(box=box, positions=x0, masses=m, pair=pair, timestep=dt) as s:
        _add_nve(s)
        s.lmp.command("run 0")
        E[0], K[0] = s.lmp.get_thermo("etotal"), s.lmp.get_thermo("ke")
        prev = inside(x0)
        for k in range(1, n + 1):
            s.lmp.command("run 1 pre no post no")
            E[k], K[k] = s.lmp.get_thermo("etotal"), s.lmp.get_thermo("ke")
            x = s.positions_now()
            ins = inside(x)
            ncross[k] = np.count_nonzero(ins != prev)
            prev = ins
            d = x - x0
            d -= L * np.round(d / L)
            maxdisp = max(maxdisp, np.sqrt(np.einsum("ij,ij->i", d, d).max()))
    assert 2.0 * maxdisp < delta, f"particles moved {maxdisp}: enlarge delta"
    return dict(E=E, K=K, ncross=ncross, natoms=len(x0), maxdisp=maxdisp)


def drift_measures(run, dt):
    """max|E-E0|, the same over steps without crossings only ('smooth' part), first crossing."""
    E, nc = run["E"], run["ncross"]
    dE = np.diff(E)
    smooth = np.concatenate([[0.0], np.cumsum(np.where(nc[1:] == 0, dE, 0.0))])
    first = np.argmax(nc > 0) * dt if nc.any() else np.inf
    return dict(
        drift=np.abs(E - E[0]).max(),
        smooth=np.abs(smooth).max(),
        first=first,
        Kmax=run["K"].max(),
        E0=E[0],
        ncross=int(nc.sum()),
    )


@pytest.mark.parametrize(
    "factor, max_rel_drift",
    [(3.0, 0.03), (2.0, 0.5)],
    ids=["cutoff-3sigma", "cutoff-2sigma"],
)
def test_nve_energy_conservation(factor, max_rel_drift):
    """Velocity Verlet energy error is O(dt^2) -- until a pair crosses the cutoff.

    2D droplet (box 16x16, spacing 0.5, sigma 0.6, tanh profile rho_v=1, rho_l=3,
    R=3, w=1, A=0.5, kappa=1; 1024 atoms), NVE for T = 2 with dt = 0.01, 0.005, 0.0025.
    E = etotal = F_h + kinetic (``thermo_modify norm no``).  Scale: the drift is
    compared with the largest kinetic energy K_max of the run, i.e. the energy the
    dynamics moves between F_h and motion; E(0) (~25, mostly static interface energy)
    would make any error look small.

    Measured (energies in lj energy units; E0 = 25.13 / 24.47, K_max = 1.748 / 4.951):

    * 3 sigma: first crossing at t = 0.12; window t <= 0.10: max|E-E0| = 9.73e-6,
      2.43e-6, 6.08e-7 (ratios 4.000, 4.000); full T = 2: 2.261e-2, 2.264e-2,
      2.265e-2 (ratios 0.999, 1.000), i.e. 1.3 % of K_max, 9.0e-4 of E0.
    * 2 sigma: first crossing at t = 0.60; window t <= 0.58: 7.03e-5, 1.76e-5,
      4.40e-6 (ratios 4.000, 4.000); full T = 2: 1.392, 1.390, 1.392 (ratios 1.001,
      0.999), i.e. 28 % of K_max, 5.7 % of E0.

    What is asserted, and why these tolerances:

    * In the window before the first cutoff crossing (detected from the positions),
      F_h is smooth along the trajectory and velocity Verlet's energy error is
      O(dt^2) (it conserves a shadow Hamiltonian E + dt^2 H_2 + ...): max|E-E0|
      must drop by a factor in [3, 5.5] per halving of dt (measured 4.000).
    * Over the full T the drift does not depend on dt (ratio in [0.9, 1.1],
      measured 0.999-1.001): it is the sum of the jumps of F_h when pairs cross r_c.
      W jumps by e^-9 (3 sigma) or e^-4 (2 sigma) of its peak, and the gradient
      term jumps with grad W(r_c) = (2 r_c/sigma^2) W(r_c), larger still.  With this
      lattice 3 sigma = 1.8 lies 0.003 inside the shell at sqrt(13)*0.5 = 1.803, so
      crossings start as soon as the droplet moves (3128 crossings in T = 2).
    * The steps without a crossing carry less than 1 % of the drift (measured
      5.6e-4 and 2.8e-4 of it), and their sum converges, by more than a factor 4
      from dt to dt/4 (measured 7.7 and 7.4; not 16, because the number of
      crossing-free stretches, each worth O(dt^2), grows as dt shrinks).
    * The full drift relative to K_max stays below 3 % (3 sigma) / 50 % (2 sigma):
      regression bounds, about twice what is measured.
    """
    dts = (0.01, 0.005, 0.0025)
    cutoff = factor * SIGMA
    runs = [droplet_nve(dt, 2.0, cutoff=cutoff) for dt in dts]
    ms = [drift_measures(r, dt) for r, dt in zip(runs, dts)]

    # window before the first crossing, on the coarse grid
    first = min(mm["first"] for mm in ms)
    window = np.floor(first / dts[0] - 1e-9) * dts[0] - dts[0]
    assert window >= 10 * dts[0], f"first cutoff crossing at t = {first}: window too short"
    win = [np.abs(r["E"][: int(round(window / dt)) + 1] - r["E"][0]).max() for r, dt in zip(runs, dts)]
    rwin = [win[i] / win[i + 1] for i in range(2)]
    rfull = [ms[i]["drift"] / ms[i + 1]["drift"] for i in range(2)]
    print(
        f"\ncutoff {factor} sigma: first crossing t={first:.4g}, window {window:.3g}: "
        f"max|dE| {['%.3g' % v for v in win]} ratios {['%.3f' % v for v in rwin]}; "
        f"full T: drift {['%.4g' % mm['drift'] for mm in ms]} ratios "
        f"{['%.4f' % v for v in rfull]}, K_max {ms[0]['Kmax']:.4g}, E0 {ms[0]['E0']:.4g}, "
        f"smooth part {['%.3g' % mm['smooth'] for mm in ms]}, crossings {ms[-1]['ncross']}"
    )
    for v in rwin:
        assert 3.0 < v < 5.5, f"energy error in the smooth window is not O(dt^2): ratios {rwin}"
    for v in rfull:
        assert 0.9 < v < 1.1, f"full-T drift should be the dt-independent cutoff jumps: {rfull}"
    for mm in ms:
        assert mm["ncross"] > 0
        assert mm["smooth"] < 1e-2 * mm["drift"], mm
        assert mm["drift"] < max_rel_drift * mm["Kmax"], mm
    assert ms[0]["smooth"] > 4.0 * ms[2]["smooth"], [mm["smooth"] for mm in ms]


# --------------------------------------------------------------------------------------
# 3. equipartition
# --------------------------------------------------------------------------------------


def vapor_temperature(dt, t_run, kT=0.01, eta=1.0, L=10.0, rho=1.2, seed=5, t_eq=2.0, block=0.1):
    """Time series of block-mean kinetic temperatures (block length ``block``)."""
    x = square_lattice((L, L), SPACING)
    m = np.full(len(x), rho * SPACING**2)
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(eta, eta), kT=kT, seed=seed)
    with ParticleSystem(box=(L, L), positions=x, masses=m, pair=pair, timestep=dt) as s:
        _add_nve(s)
        s.lmp.command(f"velocity all create {kT!r} {seed} mom yes rot no dist gaussian")
        s.lmp.command("run 0")
        s.lmp.command(f"run {int(round(t_eq / dt))} pre no post no")
        nb = int(round(block / dt))
        s.lmp.command(f"fix sphk_tav all ave/time 1 {nb} {nb} c_thermo_temp")
        s.lmp.command("run 0 post no")
        temps = []
        for _ in range(int(round(t_run / block))):
            s.lmp.command(f"run {nb} pre no post no")
            temps.append(s.lmp.extract_fix("sphk_tav", 0, 0))
        rho_i = s.density()
    return np.array(temps), rho_i


def block_se(series, nblocks):
    k = len(series) // nblocks
    means = series[: k * nblocks].reshape(nblocks, k).mean(axis=1)
    return means.std(ddof=1) / np.sqrt(nblocks)


def test_equipartition_kinetic_temperature():
    """<T_kin> = kT with friction and noise, within 4 standard errors + bias allowance.

    Uniform vapor, 10x10 box, spacing 0.5, rho = 1.2 (400 atoms), sigma 0.6, eta = 1,
    kT = 0.01, dt = 0.01; velocities drawn at kT, 2 time units of equilibration, then
    60 time units sampled.  At kT = 0.01 the SPH density stays within about
    [1.04, 1.37] (std ~0.05), below the spinodal 2 - 1/sqrt(3) = 1.42: near-uniform.
    (kT = 0.02 reaches rho ~1.48 locally.)

    LAMMPS ``temp`` divides sum m v^2 by d(N-1): exact here, since the pair noise and
    friction conserve total momentum (test above), which removes d degrees of freedom.

    Standard error: 30 blocks of 2 time units (the velocity correlation time is
    ~0.1; blocks of 0.5 and 2 give the same error), measured ~0.25 % of kT.

    Integrator bias: with the noise force held over the step and friction evaluated
    at fix nve's half-step velocities, an Ornstein-Uhlenbeck mode with rate a = gamma dt/m
    gives half-step velocities with variance kT/m / (1 - a/2) but on-step velocities
    (what ``temp`` sees after the step) with variance exactly kT/m: the O(dt) bias
    cancels, only couplings to the conservative forces remain.  Measured |<T>-kT|/kT:
    -0.35, -0.69, -0.22, -0.11, -0.21, +0.31 % at dt = 0.04, 0.02, 0.01, 0.005, 0.0025,
    0.08 (40 time units each, +-0.28 %), and in 300-time-unit runs -0.11 +- 0.12 %
    (dt = 0.04) and +0.05 +- 0.10 % (dt = 0.01): no resolved bias up to the stability
    limit (dt = 0.16 loses atoms).  Allowance: 0.5 % of kT (above the 2-sigma bound
    of 0.35 % on the bias at dt = 0.04).  This test: dt = 0.01: -0.14 +- 0.22 %; dt = 0.04:
    -0.50 +- 0.23 %.  The coarse run at dt = 0.04 is checked with the same rule, so a
    bias that grows with dt would be caught.
    """
    kT = 0.01
    allowance = 0.005 * kT
    results = {}
    for dt, t_run in ((0.01, 60.0), (0.04, 60.0)):
        temps, rho_i = vapor_temperature(dt, t_run, kT=kT)
        mean = temps.mean()
        se = block_se(temps, 30)
        results[dt] = (mean, se)
        print(
            f"\ndt={dt}: <T> = {mean:.6g} (kT {kT}), se = {se:.3g} "
            f"({(mean - kT) / kT:+.2%} +- {se / kT:.2%}); rho in [{rho_i.min():.3f}, {rho_i.max():.3f}]"
        )
        assert rho_i.max() < 1.42 and rho_i.min() > 0.8, "vapor no longer near-uniform"
        assert 0.0 < se < 0.01 * kT
        assert abs(mean - kT) < 4.0 * se + allowance, (dt, mean, se)


@pytest.mark.parametrize("factor", [3.0, 2.0], ids=["cutoff-3sigma", "cutoff-2sigma"])
def test_nve_energy_is_second_order_with_the_tapered_kernel(factor):
    """With ``kernel tapered`` (W, W', W'' vanish at the cutoff) crossings no longer
    jump F_h, and the energy error over the whole run is O(dt^2): the ratio of the
    full-T drift between dt and dt/2 must lie in [3, 5.5] (measured 4.000), and it is
    far below the cut Gaussian's (measured 3.5e-5 / 3.6e-5 of K_max at 3 / 2 sigma,
    against 1.3 % / 28 %): assert below 1e-3 of K_max."""
    T = 2.0
    runs = [droplet_nve(dt, T, cutoff=factor * SIGMA, kernel="tapered") for dt in (0.01, 0.005)]
    full = [np.abs(r["E"] - r["E"][0]).max() for r in runs]
    assert runs[0]["ncross"].sum() > 50  # pairs do cross the cutoff
    assert 3.0 < full[0] / full[1] < 5.5, full
    assert full[0] < 1e-3 * runs[0]["K"].max()
