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
