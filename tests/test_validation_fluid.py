"""Validation of the fluctuating SPH fluid (``pair_style sph/korteweg``, moving particles).

Two checks of the discrete model against its own theory (real LAMMPS, no mocks):

1. **Static structure factor of the uniform vapor** (double well A = 0.5, rho_v = 1,
   rho_l = 3, kappa = 1, sigma = 0.6, cutoff 3 sigma, square-lattice start at spacing
   0.5, equal masses m = rho spacing^2, rho = 1.2, pair friction + noise at kT).
   S(k) = <|n_k|^2>/N of the particle positions, n_k = sum_j exp(-i k.r_j).

   Derivation (Gaussian / random-phase approximation of exp(-F_h/kT); the positions
   fluctuate, the masses are fixed and equal).  Write F_h = sum_i m phi(rho_I(r_i),
   grad rho_I(r_i)) = int rho_d(x) phi(rho_I, grad rho_I) dx with the point mass density
   rho_d = m sum_j delta(x - r_j), rho_I = W * rho_d and phi(rho, g) = f/rho + kappa
   g^2/(2 rho).  To second order in delta rho_d around rho (psi = f/rho, psi' = p/rho^2,
   rho psi'' = f'' - 2p/rho^2; W_hat(k) the Fourier transform of the truncated kernel):

       F_2 = (1/2V) sum_k m^2 |delta n_k|^2 Phi(k),
       Phi(k) = (f''(rho) + kappa k^2) W_hat^2 + (2 p(rho)/rho^2) W_hat (1 - W_hat).

   The second term is the pair part of F_h (sum_i m psi'(rho) rho_i = a Gaussian pair
   repulsion of the particles when p > 0): the particles see it, the field rho_I does not.
   With the ideal-gas entropy of the N particles (the "1"), the RPA gives

       S_RPA(k) = 1 / (1 + rho m Phi(k) / kT),

   and the SPH field rho_I,k = m W_hat n_k has <|delta rho_I,k|^2>/V = rho m W_hat^2 S(k).
   For k sigma << 1: Phi = f'' + k^2 [kappa + M2 p/rho^2 - f'' M2] + ..., with M2 = int W x^2
   (= sigma^2/2 untruncated); i.e. the SPH field has the Ornstein-Zernike form
   kT/(f'' + kappa_eff k^2) with kappa_eff = kappa + M2 p/rho^2 (plus kT/(rho m) from the
   ideal gas, 1.5 % of f'' here).  The "continuum" prediction
   S_c = kT/(rho m (f'' + kappa k^2)) (no kernel, no ideal gas) is the k -> 0 limit only.

2. **Laplace law in 2D** with the deterministic particle dynamics (friction, no noise).
   The double well of item 1 cannot be used for an equilibrium interface with moving
   particles: its thermal pressure is p < 0 on the liquid side of the interface (p(2.5) =
   -2.2) and p = 0 in both coexisting phases, and SPH particles under tension are unstable
   (in the Gaussian theory above Phi(k) -> 2 p W_hat/rho^2 < 0 at large k).  Relaxing a
   flat slab (kappa = 1, sigma = 0.6, spacing 0.5, 8 x 32), two liquid-side particle rows
   merge (nearest-pair distance 0.14 at t = 5, 0 at t = 20) and F_h falls from 21.37
   (continuum 2 L gamma = 21.33) to 13.80 at t = 100 and 7.85 at t = 400; with kappa = 2, 4
   (wider interfaces) the rows hold for t ~ 100-200 with Ly(P_yy - P_xx)/2 = 1.872, 2.654
   (gamma_eff 1.883, 2.665), then collapse the same way; a kappa = 1 droplet (R = 3) goes
   from F_h = 25.13 to 10.66 (``analysis/study_laplace.py
   --doublewell`` prints the record).  So the Laplace check uses the van der Waals model at
   T/Tc = 0.9 (kT 1, a 0.75, b 0.2: rho_v = 0.7096, rho_l = 2.7621, p_coex = 0.449, and
   p(rho) >= 0.29 everywhere), kappa = 0.079 (interface width ~ 1, like the double well).

   Same long-wavelength theory as in item 1: to leading order in sigma the discrete F_h is
   the continuum Korteweg functional with kappa_eff(rho) = kappa + M2 p(rho)/rho^2 (M2 =
   0.1798 here), so the flat-interface tension is gamma_eff = int sqrt(2 kappa_eff omega)
   drho (omega = f - mu rho + p_coex) = 0.13350, against 0.11214 for the bare kappa (the
   double-well formula sqrt(2 kappa A)(rho_l - rho_v)^3/6 is this integral for that model).
   gamma is measured from a relaxed flat slab through the pressure anisotropy
   gamma = L_y (P_yy - P_xx)/2 (two interfaces; global virial tensor), the droplet's jump
   from the per-atom virial (``compute stress/atom``) in the centre (r < 1) and in the far
   vapor, and also from the bulk p(rho) of the SPH densities there; R is the equimolar
   radius from the mass balance.  Particle masses come from the equilibrium of the
   kappa_eff continuum functional (a tanh start relaxes too, but leaves heavier particles in
   the vapor tail that the T = 0 particle packing cannot spread out).  Without noise the
   relaxed particles form a packing, not a fluid: after t ~ 200-400 slow plastic
   rearrangements set in (nearest-pair distance 0.47 -> 0.29, Delta p drifts by ~2-4 %), so
   the measurements are taken on the plateau at t = 100.

Units: LAMMPS ``lj`` (length, mass, time; energy = free energy).  2D pressure is force
per length, gamma energy per length.  ``analysis/study_structure_factor.py`` and
``analysis/study_laplace.py`` print the full tables from these helpers.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from pyworkflow.testing.reference import (  # noqa: F401  (helpers shared with analysis/)
    DOUBLEWELL, KAPPA, KAPPA_VDW, SIGMA, SPACING, VDW, VDW_GUESS, FreeEnergy, add_nve,
    ch_equilibrium, continuum_droplet, continuum_slab, droplet_jump, gamma_continuum,
    kappa_eff, kernel_hat, kernel_m2, lattice_masses_from_grid, relax_particles,
    sample_structure_factor, slab_tension, structure_factor_continuum, structure_factor_rpa)


# 1. structure factor (helpers: pyworkflow.testing.reference)


def test_structure_factor_of_vapor_matches_discrete_gaussian_theory():
    """S(k) of the noisy uniform vapor against S_RPA (discrete) and S_c (continuum).

    10 x 10 box, 400 atoms, rho = 1.2, kT = 0.01, eta = 1, dt = 0.02, 20 time units of
    equilibration, 300 sampled every 0.5 (10 blocks of 30 for the standard errors).  At
    kT = 0.01 the SPH densities stay within about [1.0, 1.46] (std 0.05) and the particles
    form a fluid (mean-square displacement 2.6 after 200 time units, the initial lattice's
    Bragg peak gone by t ~ 20).

    Measured by ``analysis/study_structure_factor.py`` (20 x 20 box, 1000 time units,
    weighted band means of S/S_RPA; kT = 0.01 | kT = 0.005):
      k in (0, 1]: 1.056 +- 0.009 | 1.030 +- 0.009;   (1, 2]: 1.071 +- 0.004 | 1.056 +- 0.004
      (2, 3]: 1.092 | 1.075;   (3, 4.5]: 1.143 | 1.125;   (4.5, 6]: 1.206 | 1.174;
      (6, 8]: 1.242 | 1.228 (errors <= 0.005).
    Exact k -> 0 limit from the measured equation of state, S(0) = kT/(m dP/drho):
    1.088 +- 0.010 | 1.051 +- 0.006 times the RPA value: the small-k excess is an O(kT)
    fluctuation correction to the pressure (P = 0.6285 against p + rho kT/m = 0.6664).
    The large-k excess barely depends on kT: the mean-field treatment of the particles'
    short-range correlations (correlation hole) misses it.  dt = 0.01 and 0.02 agree within
    the errors.  The continuum S_c is half of S at k = 2.3 (k sigma = 1.4) and 1/20 at k = 4.

    Asserted (this run, printed):
    * band k <= 2 (shells n^2 <= 10, 18 vectors): the error-weighted mean of S/S_RPA lies
      in [0.97, 1.15] (this run 1.07 +- 0.01; dropping W_hat or the pair term moves it by
      far more: S/S_c is 1.3-2 in this band);
    * k -> 0 (n^2 = 1, 2): S/S_c within [0.85, 1.3] (both theories meet there);
    * band 3 <= k <= 6: weighted mean of S/S_RPA in [1.05, 1.35] (RPA below the data, as
      measured), and S/S_c > 3 at every shell (the continuum formula fails by far);
    * kinetic temperature within 2 % of kT, density below 1.5 (vapor near-uniform; the
      spinodal is 1.42, a nucleating droplet would pass 2).
    """
    kT, rho = 0.01, 1.2
    res = sample_structure_factor(L=10.0, rho=rho, kT=kT, dt=0.02, t_eq=20.0, t_run=300.0)
    k, S, se = res["k"], res["S"], res["se"]
    srpa = structure_factor_rpa(k, rho, res["m"], kT)
    sc = structure_factor_continuum(k, rho, res["m"], kT)
    print(f"\nS(k) vapor rho={rho} kT={kT}: T={res['T']:.5f} P={res['P']:.4f} "
          f"<rho_i>={res['rho_mean']:.4f} range [{res['rho_min']:.3f}, {res['rho_max']:.3f}] "
          f"wall {res['wall']:.1f} s")
    print("   k      nvec   S          se        S_RPA     S/S_RPA   S_c       S/S_c")
    for i in range(len(k)):
        if k[i] > 6.2:
            break
        print(f"  {k[i]:6.3f} {res['nvec'][i]:4d} {S[i]:.5f} {se[i]:.5f}  {srpa[i]:.5f}  "
              f"{S[i] / srpa[i]:6.3f}   {sc[i]:.5f}  {S[i] / sc[i]:6.2f}")
    assert abs(res["T"] - kT) < 0.02 * kT, res["T"]
    assert res["rho_max"] < 1.5, "vapor left the near-uniform state"
    band = k <= 2.0 + 1e-9
    ratio = S[band] / srpa[band]
    wts = 1.0 / (se[band] / srpa[band]) ** 2
    mean = float((ratio * wts).sum() / wts.sum())
    err = float(1.0 / math.sqrt(wts.sum()))
    print(f"band k<=2: weighted <S/S_RPA> = {mean:.4f} +- {err:.4f} over {res['nvec'][band].sum()} vectors")
    assert 0.97 < mean < 1.15, (mean, err)
    low = res["n2"] <= 2
    assert np.all((S[low] / sc[low] > 0.85) & (S[low] / sc[low] < 1.3)), S[low] / sc[low]
    mid = (k >= 3.0) & (k <= 6.0)
    rmid = S[mid] / srpa[mid]
    wmid = 1.0 / (se[mid] / srpa[mid]) ** 2
    mean_mid = float((rmid * wmid).sum() / wmid.sum())
    print(f"band 3<=k<=6: weighted <S/S_RPA> = {mean_mid:.4f} +- {1 / math.sqrt(wmid.sum()):.4f}")
    assert 1.05 < mean_mid < 1.35, mean_mid
    assert np.all(S[mid] / sc[mid] > 3.0)




# 2. Laplace law (helpers: pyworkflow.testing.reference)


@pytest.fixture(scope="module")
def vdw_slab():
    """The relaxed vdW slab (8 x 32, 1024 atoms, 100 time units) shared by the tests below."""
    return slab_tension()


def test_slab_tension_matches_kappa_eff_theory(vdw_slab):
    """gamma of the relaxed flat slab = gamma_eff = int sqrt(2 kappa_eff omega) drho.

    Slab 8 x 32 (liquid for |y - 16| < 8), masses from the kappa_eff continuum profile,
    relaxed 100 time units (dt 0.02, eta 1: kinetic energy 2e-6; t = 200 gives gamma to
    4e-5).  Measured: gamma = 0.13289 against gamma_eff = 0.13350 (-0.46 %) and the bare-
    kappa continuum 0.11214 (the discrete model is 18.5 % stiffer, as kappa_eff predicts);
    a tanh start (other particle masses) relaxes to 0.13334: the relaxed state depends on
    the mass labels at the 0.3 % level.  P_yy = 0.44869 against p(rho_l) = 0.44962 and
    p(rho_v) = 0.44975 in the bulk phases (offset ~1e-3 from the 3-sigma kernel truncation).

    Asserted: |gamma/gamma_eff - 1| < 1.5 %; gamma/gamma_bare > 1.1; |p(rho) - P_yy| < 2e-3
    in both bulk phases; no particle pair closer than 0.4 (no collapse).
    """
    slab = vdw_slab
    g_eff = gamma_continuum(VDW, KAPPA_VDW, effective=True)
    g_bare = gamma_continuum(VDW, KAPPA_VDW)
    print(f"\nslab: gamma = {slab['gamma']:.5f} (gamma_eff {g_eff:.5f}, bare {g_bare:.5f}); "
          f"P_yy = {slab['pyy']:.5f}, p(rho_l) = {slab['p_liq']:.5f}, p(rho_v) = {slab['p_vap']:.5f}, "
          f"ke {slab['ke']:.1e}, nn_min {slab['nn_min']:.3f}")
    assert abs(slab["gamma"] / g_eff - 1) < 0.015
    assert slab["gamma"] / g_bare > 1.1
    assert abs(slab["p_liq"] - slab["pyy"]) < 2e-3 and abs(slab["p_vap"] - slab["pyy"]) < 2e-3
    assert slab["nn_min"] > 0.4


@pytest.mark.parametrize("R, L, t_relax", [(6.0, 24.0, 60.0), (8.0, 28.0, 100.0)], ids=["R6", "R8"])
def test_laplace_law_droplet_against_slab_tension(vdw_slab, R, L, t_relax):
    """R_e Delta p = gamma_slab for a relaxed droplet of the same discrete model.

    Droplet started at radius R in a box L = 2R + 12 (2304 / 3136 atoms), masses from the
    kappa_eff continuum droplet, relaxed t_relax time units (dt 0.02, eta 1).

    Measured (``analysis/study_laplace.py``), R_e dp_vir/gamma_slab and R_e dp_rho/gamma_slab
    at t = 100 | t = 200:
      R = 6 (R_e = 5.837): 1.0084, 0.9974 | 1.0078, 0.9971   (t = 50: 1.0082, 0.9972)
      R = 8 (R_e = 7.876): 1.0073, 1.0063 | 1.0063, 1.0068   (t = 50: 0.968, not yet relaxed)
      R = 10 (R_e = 9.89): 1.0210, 1.0194 | 1.0043, 1.0048 (slower to relax; then slow
      plastic rearrangements move it to 1.045 at t = 400).
    The kappa_eff continuum droplets of the same start give R_e dp/gamma_eff = 0.992, 1.001,
    0.998; the bare-kappa gamma_bare/R_e is 16 % below the measured jumps.  R = 4 (R_e =
    3.72) has no bulk centre: dp_rho R_e/gamma = 0.49 (continuum kappa_eff: 0.49), dp_vir 0.94.
    CI relaxes R = 6 for 60 and R = 8 for 100 time units.

    Asserted: |R_e dp/gamma_slab - 1| < 4 % for both the virial and the p(rho) jump
    (measured <= 0.8 %; the bound covers the ~2 % drift of the plateau seen at R = 10);
    the jump exceeds gamma_bare/R_e by > 10 %; no collapse (nearest pair > 0.3),
    kinetic energy < 1e-4.
    """
    t0 = time.time()
    slab = vdw_slab
    g_bare = gamma_continuum(VDW, KAPPA_VDW)
    drop = droplet_jump(L=L, R=R, t_relax=t_relax)
    lap_vir = drop["Re"] * drop["dp_vir"] / slab["gamma"]
    lap_rho = drop["Re"] * drop["dp_rho"] / slab["gamma"]
    print(
        f"\nR0 = {R}: Re = {drop['Re']:.4f}, dp_vir = {drop['dp_vir']:.5f}, dp_rho = {drop['dp_rho']:.5f}, "
        f"gamma_slab/Re = {slab['gamma'] / drop['Re']:.5f}, gamma_bare/Re = {g_bare / drop['Re']:.5f}; "
        f"Re dp/gamma_slab: vir {lap_vir:.4f}, rho {lap_rho:.4f}; ke {drop['ke']:.1e}, "
        f"nn_min {drop['nn_min']:.3f}; wall {time.time() - t0:.1f} s"
    )
    assert abs(lap_vir - 1) < 0.04, lap_vir
    assert abs(lap_rho - 1) < 0.04, lap_rho
    assert drop["Re"] * drop["dp_vir"] / g_bare > 1.1
    assert drop["nn_min"] > 0.3 and drop["ke"] < 1e-4
