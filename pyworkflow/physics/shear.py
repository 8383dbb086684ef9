"""The steady Stokes flow of the shear forcing (fix shear/forcing, seed eq. 17).

Box [0, X] x [0, 2Y] (L = 2Y), uniform density rho, viscosity eta.  The x-average of
the body force density -rho d(phi)/dx (Heaviside as a switch) is two Gaussian layers of
opposite sign, at y = Y (pushing +x) and y = 0 / 2Y (pushing -x):

  f(y) = rho c nx (1 - delta) / X * [G_U(y) - G_L(y)],   delta = exp(-X^2 / (4 eps1^2)),

with G_U = exp(-(y-Y)^2/eps2^2), G_L = exp(-y^2/eps2^2) + exp(-(y-2Y)^2/eps2^2); each
layer carries F0 = sqrt(pi) eps2 rho c nx (1 - delta) / X (force per area).  The steady
solution of eta u'' = -f with periodic u and zero mean momentum is a triangle wave of
shear rate s = F0 / (2 eta) smoothed over eps2:

  u(y) = s [Lambda(d0) - Lambda(d1) - (d0^2 - d1^2) / (2Y)],
  Lambda(d) = d erf(d/eps2) + eps2 exp(-d^2/eps2^2) / sqrt(pi),

d0, d1 the minimum-image offsets of y from y = 0 and y = Y.  Units: lj (velocity
length/time, force density force/length^d).
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf


def potential(points, X, L, c, nx, eps1, eps2):
    """phi (per unit mass, energy/mass) and its smooth gradient (switches held fixed)
    at ``points`` (n, >= 2), coordinates from the box origin: eq. (17) written apart
    from the C++ of fix shear/forcing (minimum image in x, y wrapped into [0, L)).
    Returns (phi (n,), grad (n, 2))."""
    p = np.asarray(points, dtype=float)
    x = np.mod(p[:, 0], X)
    y = np.mod(p[:, 1], L)
    Y = L / 2
    gu = np.exp(-((y - Y) ** 2) / eps2**2)
    g0, g2 = np.exp(-(y**2) / eps2**2), np.exp(-((y - L) ** 2) / eps2**2)
    gl = g0 + g2
    dgu = -2 * (y - Y) / eps2**2 * gu
    dgl = -2 * (y * g0 + (y - L) * g2) / eps2**2
    centres = (np.arange(nx) + 0.5) * X / nx
    dx = x[:, None] - centres[None, :]
    dx = dx - X * np.floor(dx / X + 0.5)  # minimum image in [-X/2, X/2)
    g1 = np.exp(-(dx**2) / eps1**2)
    up = np.where(dx > 0, 1.0, np.where(dx < 0, 0.0, 0.5))
    gy = up * gu[:, None] + (1 - up) * gl[:, None]
    dgy = up * dgu[:, None] + (1 - up) * dgl[:, None]
    phi = c * np.sum(g1 * gy, axis=1)
    grad = np.stack([c * np.sum(-2 * dx / eps1**2 * g1 * gy, axis=1),
                     c * np.sum(g1 * dgy, axis=1)], axis=1)
    return phi, grad


def layer_force(X, rho, c, nx, eps1, eps2):
    """F0: the force per unit area carried by one layer."""
    return np.sqrt(np.pi) * eps2 * rho * c * nx * (1 - np.exp(-(X**2) / (4 * eps1**2))) / X


def mean_force(y, X, L, rho, c, nx, eps1, eps2):
    """x-averaged body force density f(y)."""
    Y = L / 2
    amp = rho * c * nx * (1 - np.exp(-(X**2) / (4 * eps1**2))) / X
    gu = np.exp(-((y - Y) ** 2) / eps2**2)
    gl = np.exp(-(y**2) / eps2**2) + np.exp(-((y - L) ** 2) / eps2**2)
    return amp * (gu - gl)


def stokes_profile(y, X, L, rho, eta, c, nx, eps1, eps2):
    """x-averaged steady Stokes velocity u(y) (zero mean); returns (u, s, F0)."""
    Y = L / 2
    F0 = layer_force(X, rho, c, nx, eps1, eps2)
    s = F0 / (2 * eta)

    def lam(d):
        return d * erf(d / eps2) + eps2 / np.sqrt(np.pi) * np.exp(-(d**2) / eps2**2)

    d0 = np.mod(y + Y, L) - Y
    d1 = np.mod(y, L) - Y
    return s * (lam(d0) - lam(d1) - (d0**2 - d1**2) / (2 * Y)), s, F0


def row_average(values, positions, spacing):
    """Average of ``values`` (N,) over the lattice rows y = (i + 1/2) spacing of a square
    lattice; returns (y (ny,), mean (ny,))."""
    y = np.asarray(positions)[:, 1]
    row = np.round(y / spacing - 0.5).astype(int)
    ny = row.max() + 1
    cnt = np.bincount(row, minlength=ny)
    return (np.arange(ny) + 0.5) * spacing, np.bincount(row, weights=values, minlength=ny) / cnt


def lattice_stokes_profile(scene, positions):
    """Steady x-averaged velocity u(y_i) (length/time) of the lattice rows of a square
    lattice of uniform density rho_mean under the scene's forcing, with the pair
    friction of ``sph/korteweg`` summed exactly on the lattice (numpy, written apart
    from the C++): the discrete Stokes problem

        sum_j c_ij eta [alpha + beta e_x^2] (u_i - u_j) = <F^ext_x>_row(i),
        c_ij = m_i m_j (-W'(r_ij)/r_ij) / (rho_i rho_j),  alpha = 1, beta = d + 2,

    solved by FFT over the rows (zero mean).  It differs from the continuum
    :func:`stokes_profile` by the lattice viscosity (eta_eff/eta = 0.947 at
    sigma = 1.2 spacing and k = 2 pi/L_y) and the sampling of the layers; the fixed-position
    steady state III differs from it only by the x-dependence of the flow near the
    bumps and the small density variation the forcing causes.  Returns (y, u), (ny,).
    2D scenes with a square lattice and uniform eta(rho_mean).
    """
    from pyworkflow.physics.models import eta_of
    from pyworkflow.physics.kernel import Kernel, pairs

    if scene.dimension != 2 or scene.particles.lattice != "square":
        raise ValueError("lattice_stokes_profile: 2D square lattices only")
    x = np.asarray(positions, dtype=float)
    h, fl, sh = scene.particles.spacing, scene.fluid, scene.shear
    X, L = scene.box
    kern = Kernel.from_scene(scene)
    m = np.full(len(x), fl.rho_mean * h * h)
    i, j, dx = pairs(x, x, scene.box, kern.rc)
    r2 = np.einsum("ij,ij->i", dx, dx)
    w = kern.w(r2)
    rho = np.bincount(i, weights=m[j] * w, minlength=len(x))  # j = i included (r = 0)
    off = i != j
    i, j, dx, r2 = i[off], j[off], dx[off], r2[off]
    dwdu = kern._w_and_dwdu(r2)[1]
    mwr = -2.0 / kern.sigma**2 * dwdu  # -W'(r)/r
    eta = float(eta_of(fl, fl.rho_mean))
    coef = m[i] * m[j] * mwr / (rho[i] * rho[j]) * eta * (1.0 + 4.0 * dx[:, 0] ** 2 / r2)
    row = np.round(x[:, 1] / h - 0.5).astype(int)
    ny = row.max() + 1
    nrow = len(x) // ny
    R = np.zeros(ny)
    np.add.at(R, (row[j] - row[i]) % ny, coef)
    R /= len(x)  # per particle (every particle has the same neighbourhood)
    _, grad = potential(x, X, L, sh.c, sh.nx, sh.eps1, sh.eps2)
    f = np.bincount(row, weights=-m * grad[:, 0], minlength=ny) / nrow
    q = np.arange(ny)
    lam = np.array([np.sum(R * (1 - np.exp(2j * np.pi * k * q / ny))) for k in q])
    F = np.fft.fft(f)
    U = np.zeros_like(F)
    U[1:] = F[1:] / lam[1:]
    return (q + 0.5) * h, np.fft.ifft(U).real


def profiles_of_iii(scene, positions, mass, momentum, npoints: int = 400) -> dict:
    """The x-averaged flow of a sheared state (III) against the Stokes flow of the
    forcing: ``y`` (npoints heights over the box), ``u_stokes`` (the continuum Stokes
    profile there, velocity), ``shear_rate`` (F0/(2 eta), 1/time), ``eta``; on a square
    lattice ``rows`` = (row heights, sum P_x / sum m per row) and in 2D ``lattice`` =
    (heights, the lattice Stokes profile of the pair friction) with ``lattice_error`` =
    max |u - u_lattice| / max |u_lattice| (else None)."""
    from pyworkflow.physics.models import eta_of

    fl, sh, pa = scene.fluid, scene.shear, scene.particles
    x = np.asarray(positions, dtype=float)
    y = np.linspace(0.0, scene.box[1], npoints)
    eta = float(eta_of(fl, fl.rho_mean))
    uc, srate, _ = stokes_profile(y, scene.box[0], scene.box[1], fl.rho_mean, eta, sh.c, sh.nx,
                                  sh.eps1, sh.eps2)
    out = dict(y=y, u_stokes=uc, shear_rate=srate, eta=eta, rows=None, lattice=None,
               lattice_error=None)
    if pa.lattice != "square":
        return out
    yr, px = row_average(np.asarray(momentum)[:, 0], x, pa.spacing)
    _, mm = row_average(np.asarray(mass), x, pa.spacing)
    u = px / mm
    out["rows"] = (yr, u)
    if scene.dimension == 2:
        yl, ul = lattice_stokes_profile(scene, x)
        out["lattice"] = (yl, ul)
        out["lattice_error"] = float(np.abs(u - ul).max() / np.abs(ul).max())
    return out
