"""Finite-volume (Voronoi) geometry of fixed particles, built once as sparse operators.

Quadrature: a uniform grid of ``q`` points per particle spacing and axis; each grid
point belongs to the Voronoi cell of its nearest particle (periodic), so the cell
V_j is the set of its grid points, of volume |V_j| = (count) h^d.

Operators (N particles, Nq grid points, d dimensions):

* ``C``   (N x Nq): cell integration, (C u)_j = sum_{q in V_j} h^d u(x_q);
* ``K``   (Nq x N): interpolation, K_qk = W(x_q - r_k);
* ``B = C K`` (N x N): B_jk = int_{V_j} W(x - r_k), columns normalized to sum 1 exactly
  (mass conservation of the remap);
* ``Q[a] = C dK/dx_a`` (N x N): Q_jk = int_{V_j} grad_a W(x - r_k), columns shifted
  on the diagonal to sum to 0 exactly (int of grad W over the periodic box is 0).

An image is the pair (m, P): masses (N,) and momenta (N, d) of the particles, equal to
the cell integrals of the density and momentum fields.  Field rates from particle rates
(r_dot, P_dot) at fixed masses (DESIGN.md eq. 15), remapped to the cells:

  dm_j = -sum_k m_k Q_jk . r_dot_k,
  dP_j = sum_k B_jk P_dot_k - sum_k P_k (Q_jk . r_dot_k),

both linear in the rates, so updating (m, P) by remapped increments is the same as
updating the fields and remapping them.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from pyworkflow.physics.kernel import Kernel


class Geometry:
    """Voronoi quadrature and remap operators of fixed particles.

    Parameters
    ----------
    positions : (N, d) particle positions (length).
    box : d box lengths (periodic, origin 0).
    kernel : :class:`pyworkflow.physics.kernel.Kernel` of the pair style.
    spacing : particle spacing (length), sets the quadrature step spacing/q.
    q : quadrature points per spacing and axis.
    normalize : make the columns of B sum to 1 and those of Q to 0 exactly (default);
        without it B and Q are the plain quadrature sums (used by the tests).
    open_axis : None (periodic box), or the normal axis of a scene's walls: the domain
        is then [0, L_a] on it, not periodic (the cells and the fields end at the walls:
        the neighbour search runs in a box padded by the cutoff plus a spacing on that
        axis, so no cell or kernel reaches across; the normalization of B and Q keeps
        the mass and gives no flux through the walls).
    exclude : None, or a function of (n, d) points returning (n,) bool: the points not in
        the fluid's domain (a patterned wall's solid,
        :func:`pyworkflow.physics.pattern.solid_mask`), left out of the quadrature, so no
        cell reaches into them and no mass flows through their surfaces.
    """

    def __init__(self, positions, box, kernel: Kernel, spacing: float, q: int = 2,
                 normalize: bool = True, open_axis: int | None = None, exclude=None):
        self.positions = np.asarray(positions, dtype=float)
        self.box = np.asarray(box, dtype=float)
        self.open_axis = open_axis
        search = self.box.copy()
        if open_axis is not None:
            search[open_axis] += kernel.rc + spacing
        self.kernel = kernel
        self.n, self.dim = self.positions.shape
        counts = [max(1, int(round(L * q / spacing))) for L in self.box]
        self.grid_shape = tuple(counts)
        self.h = self.box / np.array(counts)
        axes = [(np.arange(c) + 0.5) * h for c, h in zip(counts, self.h)]
        g = np.meshgrid(*axes, indexing="ij")
        self.points = np.stack([a.ravel() for a in g], axis=1)
        self.keep = None  # (prod(grid_shape),) bool: the grid points in the quadrature
        if exclude is not None:
            self.keep = ~np.asarray(exclude(self.points), dtype=bool)
            self.points = self.points[self.keep]
        self.dv = float(np.prod(self.h))
        tree = cKDTree(np.mod(self.positions, search), boxsize=search)
        _, owner = tree.query(self.points)
        self.owner = owner
        nq = len(self.points)
        self.C = sp.csr_matrix((np.full(nq, self.dv), (owner, np.arange(nq))), shape=(self.n, nq))
        self.volume = np.asarray(self.C.sum(axis=1)).ravel()
        if np.any(self.volume <= 0):
            bad = int(np.argmin(self.volume))
            raise ValueError(f"particle {bad} owns no quadrature point: raise the quadrature")
        self.K, G = kernel.matrices(self.points, self.positions, search)
        B = (self.C @ self.K).tocsc()
        colsum = np.asarray(B.sum(axis=0)).ravel()
        self.B = (B @ sp.diags(1.0 / colsum)).tocsr() if normalize else B.tocsr()
        self.Q = []
        for Ga in G:
            Qa = (self.C @ Ga).tocsr()
            cs = np.asarray(Qa.sum(axis=0)).ravel()
            self.Q.append((Qa - sp.diags(cs)).tocsr() if normalize else Qa)
        self.G = G
        # quadrature sum of the kernel over the box for each particle (1 up to
        # the truncation and quadrature error): reported, then normalized away
        self.kernel_mass_error = float(np.abs(colsum - 1.0).max())

    @classmethod
    def from_scene(cls, scene, positions=None):
        """Geometry of a scene's fixed lattice ([particles] table); ``positions``
        default to the scene's lattice."""
        from pyworkflow.physics.lattice import positions as lattice_positions

        pa = scene.particles
        open_axis = exclude = None
        if getattr(scene, "wall", None) is not None:
            from pyworkflow.physics import pattern
            from pyworkflow.physics.walls import axis, fluid_positions

            open_axis = axis(scene)
            if positions is None:
                positions = fluid_positions(scene)
            if pattern.of(scene) is not None:
                exclude = lambda pts: pattern.solid_mask(scene, pts)  # noqa: E731
        x = lattice_positions(scene.box, pa.spacing, pa.lattice) if positions is None else positions
        return cls(x, scene.box, Kernel.from_scene(scene), pa.spacing, pa.quadrature,
                   open_axis=open_axis, exclude=exclude)

    # -- fields --------------------------------------------------------------
    def cell_integral(self, values):
        """int_{V_j} u for u given on the quadrature points, shape (Nq, ...) -> (N, ...)."""
        return self.C @ values

    def sample(self, func):
        """Cell integrals of a function u(x) of the (Nq, d) quadrature points."""
        return self.cell_integral(func(self.points))

    def interpolate(self, values):
        """Interpolated field sum_k values_k W(x_q - r_k) on the quadrature points."""
        return self.K @ values

    def velocity_field(self, m, P):
        """v_I = m_I / rho_I on the quadrature points, shape (Nq, d)."""
        rho = self.interpolate(m)
        return self.interpolate(P) / rho[:, None]

    # -- rates ---------------------------------------------------------------
    def field_rate(self, m, P, rdot, pdot):
        """Remapped field rates (dm, dP) from particle rates, eq. (15).

        Shapes: m (N,) or (N, K) for K images side by side; P, rdot, pdot (N, d) or
        (N, d, K).  Returns dm like m and dP like P.
        """
        d = self.dim
        # stacked operators: Qcat = [Q_0 ... Q_{d-1}] (N x dN), so that
        # sum_b Q_b u_b is one product with the u_b stacked
        if not hasattr(self, "_Qcat"):
            self._Qcat = sp.hstack(self.Q).tocsr()
        Qcat = self._Qcat
        u = np.concatenate([m * rdot[:, a] for a in range(d)], axis=0)  # sum_k m_k Q_jk . rdot_k
        dm = -(Qcat @ u)
        dP = np.empty_like(pdot)
        for a in range(d):
            w = np.concatenate([P[:, a] * rdot[:, b] for b in range(d)], axis=0)
            dP[:, a] = self.B @ pdot[:, a] - Qcat @ w
        return dm, dP
