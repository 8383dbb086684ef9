"""The pair noise of ``pair_style sph/korteweg`` against its covariance, written out.

With the particles at rest the friction vanishes and F - F^C (``split yes``) is the
noise alone.  Its covariance per atom follows from the documented pair term
F_i += sqrt(2 kT gamma_ij / dt) B xi, B B^T = alpha I + beta e e^T (alpha = 1,
beta = d + 2), gamma_ij = m_i m_j g1(r_ij) eta / (rho_i rho_j), g1 = -W'(r)/r, with
independent numbers xi of mean 0 and variance 1 for each pair and step:

    C_i = (2 kT / dt) sum_j gamma_ij (alpha I + beta e_ij e_ij^T)

(written here in numpy from ``pyworkflow.physics.kernel``, an implementation of W independent of
the plugin's).  Whitened with the Cholesky factor of C_i, the noise of every atom and
step must have mean 0, identity covariance and no correlation from one step to the
next, for both distributions of xi (``noise uniform``, the default, and ``noise
gaussian``).  Real LAMMPS, one rank.

Tolerances: n = 2 * 400 * 150 (2D) or 3 * 343 * 100 (3D) whitened samples; the sample
variance of a unit-variance number has standard error sqrt(2/n) (Gaussian; less for the
uniform's lighter tails) = 0.4 % (2D), 0.4 % (3D).  Neighbouring atoms share pairs, which
correlates samples (negatively for a pair's two atoms; measured deviations <= 1.4 %); allow 4 %,
while a wrong variance of xi (uniform on (-1, 1): 1/3; the two components from the same
bits: off-diagonal 1/2 of the diagonal; the step missing from the key: lag-1 correlation 1)
misses by far more.  Off-diagonal entries and the lag-1 correlation: |.| < 0.04.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pyworkflow.physics.kernel import Kernel
from pyworkflow.lammps.session import PairSettings, ParticleSystem, square_lattice

SIGMA, SPACING, KAPPA, ETA, KT, DT = 0.6, 0.5, 1.0, 1.3, 0.02, 0.005
FE = ("doublewell", 0.5, 1.0, 3.0)


def predicted_covariance(x, m, rho, box, dim):
    """C_i (N, d, d) of the documented pair noise, minimum image, tapered kernel."""
    rc = 3.0 * SIGMA
    k = Kernel(dim, SIGMA, rc, True)
    tree = cKDTree(x, boxsize=box)
    pairs = tree.query_pairs(rc, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    dx = x[i] - x[j]
    dx -= np.asarray(box) * np.round(dx / np.asarray(box))
    r2 = np.sum(dx * dx, axis=1)
    _, dwdu = k._w_and_dwdu(r2)
    g1 = -2.0 * dwdu / SIGMA**2  # -W'(r)/r
    gam = m[i] * m[j] * g1 * ETA / (rho[i] * rho[j])
    e = dx / np.sqrt(r2)[:, None]
    term = (2.0 * KT / DT) * gam[:, None, None] * (
        np.eye(dim)[None] + (dim + 2.0) * e[:, :, None] * e[:, None, :])
    C = np.zeros((len(x), dim, dim))
    np.add.at(C, i, term)
    np.add.at(C, j, term)
    return C


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("noise", ["uniform", "gaussian"])
def test_noise_covariance_matches_the_pair_sum(dim, noise):
    rng = np.random.default_rng(7 + dim)
    box = (10.0, 10.0) if dim == 2 else (3.5, 3.5, 3.5)
    nsteps = 150 if dim == 2 else 100
    x = square_lattice(box, SPACING, jitter=0.15, rng=rng)
    m = 1.2 * SPACING**dim * rng.uniform(0.8, 1.2, len(x))
    pair = PairSettings(sigma=SIGMA, kappa=KAPPA, fe=FE, eta=(ETA, ETA), kT=KT, seed=99,
                        split=True, kernel="tapered", extra=f"noise {noise}")
    samples = []
    with ParticleSystem(box=box, positions=x, masses=m, pair=pair, timestep=DT) as s:
        s.lmp.command("run 0")
        rho = s.density()
        for _ in range(nsteps):  # no integrator: fixed positions, v = 0, no friction
            s.lmp.command("run 1 pre no post no")
            fc, ff, _mu = s.split_forces()
            assert np.abs(ff).max() == 0.0
            samples.append(s.forces() - fc)
        xs = s.positions_now()
    assert np.abs(xs - x).max() < 1e-12  # the atoms did not move
    F = np.array(samples)  # (steps, N, d)
    L = np.linalg.cholesky(predicted_covariance(x, m, rho, box, dim))
    z = np.linalg.solve(L[None], F[..., None])[..., 0]  # whitened, (steps, N, d)
    flat = z.reshape(-1, dim)
    cov = flat.T @ flat / len(flat)
    lag = np.mean(np.sum(z[1:] * z[:-1], axis=-1)) / dim
    print(f"\n{dim}D noise {noise}: whitened covariance diag {np.diag(cov).round(4)}, "
          f"max off-diag {np.abs(cov - np.diag(np.diag(cov))).max():.3g}, mean "
          f"{flat.mean(axis=0).round(4)}, lag-1 correlation {lag:.3g}, n {flat.size}")
    assert np.abs(np.diag(cov) - 1.0).max() < 0.04, cov
    assert np.abs(cov - np.diag(np.diag(cov))).max() < 0.04, cov
    assert np.abs(flat.mean(axis=0)).max() < 4.0 / np.sqrt(len(flat) / 10)
    assert abs(lag) < 0.04
