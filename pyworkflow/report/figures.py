"""Figures of a path file (``python -m pyworkflow report OUT.h5 [-o DIR]``).

``report(pathfile, outdir)`` writes three PNG files named after the path file's stem:

* ``<stem>_snapshots.png`` (seed Fig. 3): density field rho_I with the velocity field
  v_I = m_I / rho_I as arrows for endpoint A, two images before the transition state,
  the transition state, two after it and endpoint B, on one colour scale and one arrow
  scale; a last small panel shows H - H_A along the path with the shown images marked.
  3D scenes show the mid-plane z = Lz/2 (in-plane velocity components).
* ``<stem>_profile.png`` (seed Fig. 4): H - H_A and max|v_I| against image index, with
  the transition state and the barrier.
* ``<stem>_history.png``: relative normal residual (log scale) and barrier against
  iteration;
* shear scenes (a ``[shear]`` table) also get ``<stem>_shear_states.png`` (seed Fig. 5):
  the sheared vapor III (density, velocity arrows), its row-averaged u_x(y) against the
  continuum Stokes solution of the forcing and the lattice Stokes solution of the pair
  friction (:mod:`pyworkflow.physics.shear`), and the sheared droplet IV with its shape
  (aspect ratio, tilt; :mod:`pyworkflow.physics.shapes`).  The snapshot figure is then the
  Fig. 6 analogue (endpoints named III and IV), and "barrier" is H_TS - H_III with
  H = F_h + sum m phi + kinetic energy: a quasi-energy of a driven system.

Fields are interpolated from the stored masses and momenta with the scene's kernel
(2D: on the quadrature grid of :class:`pyworkflow.fixedpos.remap.Geometry`, the grid on which
``images/vmax`` is measured; 3D: on a plane of the same step).  LAMMPS is not started.
Units are LAMMPS ``lj`` (reduced) throughout.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from pyworkflow.io import pathfile as PF
from pyworkflow.config import scene as S
from pyworkflow.physics.kernel import Kernel
from pyworkflow.fixedpos.remap import Geometry

DPI = 120
N_SIDE = 2  # images shown between each endpoint and the transition state
U_LEN = "length"
U_VEL = "length/time"
U_E = "energy"
UNITS_NOTE = "LAMMPS lj reduced units"
CMAP = "Blues"
ARROW = "#e66101"
TS_COLOR = "crimson"


# -- choice of images ----------------------------------------------------------

def saddle_of(st: PF.PathState) -> int:
    """The transition-state image: ``saddle_index`` when it is a valid index, else the
    highest-energy image."""
    k = len(st.mass)
    s = int(st.saddle_index)
    if 0 <= s < k:
        return s
    e = np.asarray(st.energy, dtype=float)
    return int(np.nanargmax(e)) if e.size == k and np.isfinite(e).any() else k // 2


def snapshot_indices(k: int, saddle: int, n_side: int = N_SIDE) -> list[int]:
    """Endpoint A, ``n_side`` images evenly before the saddle, the saddle, ``n_side``
    after it, endpoint B; all images when there are few, and when the saddle is at (or
    near) an endpoint the missing ones fill the largest gaps."""
    want = 2 * n_side + 3
    if k <= want:
        return list(range(k))
    s = min(max(saddle, 0), k - 1)
    idx = {0, s, k - 1}
    for j in range(1, n_side + 1):
        idx.add(int(round(s * j / (n_side + 1))))
        idx.add(int(round(s + (k - 1 - s) * j / (n_side + 1))))
    idx = sorted(idx)
    while len(idx) < want:
        gaps = np.diff(idx)
        g = int(np.argmax(gaps))
        if gaps[g] < 2:
            break
        idx.insert(g + 1, (idx[g] + idx[g + 1]) // 2)
    return idx


# -- fields on a plane -----------------------------------------------------------

@dataclass
class Plane:
    """Evaluation points of a 2D field picture: ``shape`` (nx, ny), order 'ij'."""

    shape: tuple
    extent: tuple  # (x0, x1, y0, y1)
    label: str  # "" in 2D, "z = ..." for a 3D slice
    K: object  # sparse (npoints x N) interpolation matrix
    geometry: Geometry | None = None
    keep: np.ndarray | None = None  # (nx * ny,) bool: the points of K (None: all); the
    # others (a patterned wall's solid) are NaN in the pictures
    norm: np.ndarray | None = None  # (npoints,) K @ cell volumes: the density is K m / norm
    # (Shepard: a wall scene's kernel sums miss the wall's side), None: K m

    def fields(self, m, P):
        """rho_I (nx, ny) and in-plane v_I (nx, ny, 2) of one image (NaN density and zero
        velocity in a pattern's solid)."""
        rho = self.K @ m
        mom = self.K @ P
        with np.errstate(divide="ignore", invalid="ignore"):
            v = mom[:, :2] / rho[:, None]
        v = np.where(np.isfinite(v), v, 0.0)
        if self.norm is not None:
            rho = rho / self.norm
        if self.keep is not None:
            full = np.full(self.keep.shape, np.nan)
            full[self.keep] = rho
            vfull = np.zeros(self.keep.shape + (2,))
            vfull[self.keep] = v
            rho, v = full, vfull
        return rho.reshape(self.shape), v.reshape(self.shape + (2,))


def build_plane(sc: S.Scene, positions) -> Plane:
    """The picture plane of a scene: the Geometry's quadrature grid in 2D (built once),
    the mid-plane z = Lz/2 of the same step in 3D (the full 3D geometry is not needed)."""
    pa = sc.particles
    kern = Kernel.from_scene(sc)
    box = np.asarray(sc.box, dtype=float)
    if sc.dimension == 2:
        g = Geometry.from_scene(sc, positions)
        norm = g.K @ g.volume if sc.wall is not None else None
        return Plane(g.grid_shape, (0.0, box[0], 0.0, box[1]), "", g.K, g, g.keep, norm)
    counts = [max(1, int(round(L * pa.quadrature / pa.spacing))) for L in box[:2]]
    axes = [(np.arange(c) + 0.5) * L / c for c, L in zip(counts, box[:2])]
    gx, gy = np.meshgrid(*axes, indexing="ij")
    z = 0.5 * box[2]
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)
    search = box.copy()
    if sc.wall is not None:  # no kernel across the walls (as the remap geometry)
        from pyworkflow.physics.walls import axis

        search[axis(sc)] += pa.rc + pa.spacing
    K, _ = kern.matrices(pts, np.asarray(positions, dtype=float), search)
    K = K.tocsr()
    norm = None
    if sc.wall is not None:  # Shepard, with the lattice's cells (volume spacing^3 each)
        norm = K @ np.full(K.shape[1], pa.spacing ** 3)
    return Plane(tuple(counts), (0.0, box[0], 0.0, box[1]), f"mid-plane z = {z:.4g}", K,
                 norm=norm)


# -- helpers ----------------------------------------------------------------------

def _nice(x: float) -> float:
    """A round number (1, 2 or 5 times a power of 10) not larger than x."""
    if not (x > 0 and math.isfinite(x)):
        return 0.0
    e = math.floor(math.log10(x))
    for f in (5.0, 2.0, 1.0):
        if f * 10**e <= x * (1 + 1e-12):
            return f * 10**e
    return 10**e


def _fmt(x: float) -> str:
    return f"{x:.3g}" if math.isfinite(x) else "n/a"


def _status(st: PF.PathState, tol) -> str:
    res = _fmt(st.residual)
    if st.converged:
        return f"converged, residual {res}"
    t = f" > tol {tol:.3g}" if tol is not None and math.isfinite(st.residual) else ""
    return f"NOT converged, residual {res}{t}"


def _title(sc: S.Scene, st: PF.PathState, what: str, tol) -> str:
    return (f"{sc.name}: {what}\n{sc.dimension}D, {len(st.mass)} images, {st.iteration} iterations, "
            f"{_status(st, tol)}  ({UNITS_NOTE})")


def _end_names(sc: S.Scene):
    """Labels of the endpoints: A (vapor), B (droplet), or III / IV in a shear scene."""
    if sc.shear is not None:
        return "A = III (sheared vapor)", "B = IV (sheared droplet)"
    if sc.wall is not None and sc.wall.pattern is not None:
        return "A (Cassie)", "B (Wenzel)"
    if sc.wall is not None:
        return "A (vapor)", "B (sessile droplet)"
    return "A (vapor)", "B (droplet)"


def _letters(n):
    return [chr(ord("a") + i) if i < 26 else str(i) for i in range(n)]


def _rel_energy(st):
    e = np.asarray(st.energy, dtype=float)
    return e - e[0]


def _savefig(fig, path):
    fig.savefig(path, dpi=DPI)
    return str(path)


# -- figure 1: snapshots --------------------------------------------------------------

def _draw_walls(ax, sc, extent):
    """The walls of a [wall] scene as thick grey lines on the panel's edges (normal x or
    y; a z wall does not cross the mid-plane of a 3D picture)."""
    from pyworkflow.physics.walls import axis

    a = axis(sc)
    x0, x1, y0, y1 = extent
    kw = dict(color="0.35", linewidth=4.0, solid_capstyle="butt", zorder=5, clip_on=False)
    if a == 0:
        for x in (x0, x1):
            ax.plot([x, x], [y0, y1], **kw)
    elif a == 1:
        for y in (y0, y1):
            ax.plot([x0, x1], [y, y], **kw)
    if sc.wall.pattern is not None and sc.dimension == 2:
        from matplotlib.patches import Rectangle

        from pyworkflow.physics.pattern import blocks_2d

        for bx0, bx1, by0, by1 in blocks_2d(sc):
            ax.add_patch(Rectangle((bx0, by0), bx1 - bx0, by1 - by0, facecolor="0.55",
                                   edgecolor="0.35", linewidth=1.0, zorder=4))


def _label_snapshot(ax, st, sc, i, s, label, extent, bottom, left):
    """Title (image ``i``, its energy and speed; the transition state ``s`` in colour),
    limits and axis labels (on the ``bottom`` row and ``left`` column) of one panel of
    :func:`fig_snapshots`."""
    k = len(st.mass)
    x0, x1, y0, y1 = extent
    name = _end_names(sc)[0] if i == 0 else _end_names(sc)[1] if i == k - 1 else ""
    ts = i == s
    head = f"({label}) image {i}"
    if ts:
        head += "  transition state"
    elif name:
        head += f"  {name}"
    ax.set_title(f"{head}\nH−H_A = {_fmt(_rel_energy(st)[i])}, max|v_I| = {_fmt(float(st.vmax[i]))}",
                 fontsize=9, color=TS_COLOR if ts else "k", fontweight="bold" if ts else "normal")
    if ts:
        for sp_ in ax.spines.values():
            sp_.set_color(TS_COLOR)
            sp_.set_linewidth(2.0)
    if sc.wall is not None:
        _draw_walls(ax, sc, extent)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=8)
    if bottom:
        ax.set_xlabel(f"x [{U_LEN}]", fontsize=9)
    if left:
        ax.set_ylabel(f"y [{U_LEN}]", fontsize=9)


def _shown_on_profile(axp, st, idx, lab, s):
    """The last panel of :func:`fig_snapshots`: where the shown images ``idx`` (labels
    ``lab``) lie on the energy profile; ``s`` the transition state."""
    k = len(st.mass)
    dh = _rel_energy(st)
    axp.plot(np.arange(k), dh, "-", color="0.5", lw=1)
    axp.plot(idx, dh[idx], "o", color="C0", ms=5)
    for j, i in enumerate(idx):
        axp.annotate(lab[j], (i, dh[i]), textcoords="offset points", xytext=(0, 6), ha="center",
                     fontsize=9, color=TS_COLOR if i == s else "C0")
    axp.plot([s], [dh[s]], "*", color=TS_COLOR, ms=12)
    axp.set_xlabel("image index", fontsize=9)
    axp.set_ylabel(f"H − H_A [{U_E}]", fontsize=9)
    axp.set_title("shown images on the path", fontsize=9)
    axp.tick_params(labelsize=8)
    axp.grid(alpha=0.3)
    axp.margins(y=0.2)


def fig_snapshots(st: PF.PathState, sc: S.Scene, plane: Plane, out, tol=None) -> str:
    k = len(st.mass)
    s = saddle_of(st)
    idx = snapshot_indices(k, s)
    lab = _letters(len(idx))
    fields = [plane.fields(st.mass[i], st.momentum[i]) for i in idx]
    rmin = min(float(np.nanmin(r)) for r, _ in fields)
    rmax = max(float(np.nanmax(r)) for r, _ in fields)
    if not rmax > rmin:
        rmin, rmax = rmin - 0.5, rmax + 0.5
    speeds = [np.sqrt(np.sum(v * v, axis=-1)) for _, v in fields]
    vtop = max(float(np.max(sp_)) for sp_ in speeds)

    nx, ny = plane.shape
    stride = max(1, int(round(max(nx, ny) / 18)))
    x0, x1, y0, y1 = plane.extent
    hx, hy = (x1 - x0) / nx, (y1 - y0) / ny
    xs = x0 + (np.arange(nx) + 0.5) * hx
    ys = y0 + (np.arange(ny) + 0.5) * hy
    off = stride // 2
    qx, qy = np.meshgrid(xs[off::stride], ys[off::stride], indexing="ij")
    arrow_spacing = stride * min(hx, hy)
    # one arrow scale for all panels: the fastest arrow is 1.3 arrow spacings long
    scale = vtop / (1.3 * arrow_spacing) if vtop > 0 else 1.0
    vkey = _nice(vtop)

    npan = len(idx) + 1
    ncols = npan if npan <= 4 else math.ceil(npan / 2)
    nrows = math.ceil(npan / ncols)
    aspect = min(max((y1 - y0) / (x1 - x0), 0.3), 3.0)
    pw = 3.0
    fig = Figure(figsize=(pw * ncols + 1.2, (pw * aspect + 0.5) * nrows + 0.9), layout="constrained")
    axs = fig.subplots(nrows, ncols, squeeze=False)
    flat = list(axs.ravel())
    im = quiv = None
    contoured = False
    rmid = 0.5 * (sc.fluid.rho_v + sc.fluid.rho_l)
    for j, (i, (rho, v)) in enumerate(zip(idx, fields)):
        ax = flat[j]
        im = ax.imshow(rho.T, origin="lower", extent=plane.extent, vmin=rmin, vmax=rmax,
                       cmap=CMAP, interpolation="bilinear")
        if np.nanmin(rho) < rmid < np.nanmax(rho):
            ax.contour(xs, ys, rho.T, levels=[rmid], colors="k", linewidths=0.8, linestyles="--")
            contoured = True
        if vtop > 0:
            vs = v[off::stride, off::stride]
            quiv = ax.quiver(qx, qy, vs[..., 0], vs[..., 1], angles="xy", scale_units="xy",
                             scale=scale, color=ARROW, width=0.007, headwidth=3.5, headlength=4,
                             headaxislength=3.5, minlength=0.0, pivot="middle")
        _label_snapshot(ax, st, sc, i, s, lab[j], plane.extent,
                        bottom=j + ncols > len(idx), left=j % ncols == 0)
    _shown_on_profile(flat[len(idx)], st, idx, lab, s)
    for ax in flat[len(idx) + 1:]:
        ax.set_visible(False)
    d = sc.dimension
    cb = fig.colorbar(im, ax=flat[:len(idx)], shrink=0.9, pad=0.02)
    cb.set_label(f"density ρ_I [mass/{U_LEN}{'²' if d == 2 else '³'}]")
    where = f", {plane.label}" if plane.label else ""
    if quiv is not None:
        flat[0].quiverkey(quiv, 0.93, 0.955, vkey, f"key: {vkey:g} {U_VEL}", coordinates="figure",
                          labelpos="N", color=ARROW, fontproperties={"size": 9})
        vnote = (f"arrows: velocity v_I = m_I/ρ_I{' (in-plane part)' if d == 3 else ''}, "
                 "one scale for all panels (key at top right)"
                 + ("; max|v_I| in titles: whole box" if d == 3 else ""))
    else:
        vnote = "velocity field zero in all shown images"
    if contoured:
        vnote += f";  dashed: ρ_I = (ρ_v+ρ_l)/2 = {rmid:g}"
    fig.suptitle(_title(sc, st, f"density and velocity along the path{where}", tol) + f"\n{vnote}",
                 fontsize=10)
    return _savefig(fig, out)


# -- figure 2: energy and velocity profile ----------------------------------------------

def fig_profile(st: PF.PathState, sc: S.Scene, out, tol=None) -> str:
    k = len(st.mass)
    s = saddle_of(st)
    idx = snapshot_indices(k, s)
    lab = _letters(len(idx))
    x = np.arange(k)
    dh = _rel_energy(st)
    vmax = np.asarray(st.vmax, dtype=float)
    fig = Figure(figsize=(7.0, 6.4), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    ax1.plot(x, dh, "o-", color="C0", ms=4, lw=1.5, label="H − H_A")
    ax1.axhline(0.0, color="0.6", lw=0.8, ls=":")
    ax1.plot([s], [dh[s]], "*", color=TS_COLOR, ms=16, zorder=5, label="transition state")
    for j, i in enumerate(idx):
        ax1.annotate(lab[j], (i, dh[i]), textcoords="offset points", xytext=(7, 7), ha="center",
                     fontsize=9, fontweight="bold", color=TS_COLOR if i == s else "0.25")
    bar = float(st.barrier)
    what = " (quasi-energy, driven)" if sc.shear is not None else ""
    btxt = (f"barrier  H_TS − H_A = {_fmt(bar)} {U_E}{what}\n"
            f"transition state: image {s}" + (" (an endpoint!)" if s in (0, k - 1) else ""))
    btxt += f"\nH_B − H_A = {_fmt(dh[-1])} {U_E}"
    ax1.text(0.98, 0.96, btxt, transform=ax1.transAxes, ha="right", va="top", fontsize=9,
             bbox=dict(boxstyle="round", fc="w", ec="0.7"))
    if math.isfinite(bar) and s not in (0, k - 1):
        ax1.annotate("", xy=(s, dh[0] + bar), xytext=(s, dh[0]),
                     arrowprops=dict(arrowstyle="<->", color=TS_COLOR, lw=1))
    ax1.set_ylabel(f"H − H_A [{U_E}]")
    ax1.plot([], [], " ", label="a, b, ...: images of the snapshot figure")
    ax1.legend(loc="lower left", fontsize=9)
    ax1.grid(alpha=0.3)
    ax1.margins(y=0.15)
    ax2.plot(x, vmax, "s-", color="C1", ms=4, lw=1.5, label="max|v_I| on the quadrature grid")
    ax2.plot([s], [vmax[s]], "*", color=TS_COLOR, ms=16, zorder=5)
    for ax in (ax1, ax2):
        ax.axvline(s, color=TS_COLOR, lw=0.8, ls=":", alpha=0.7)
    ax2.set_ylabel(f"max|v_I| [{U_VEL}]")
    ax2.set_xlabel(("image index (A = III = 0, B = IV = %d)" if sc.shear is not None
                    else "image index (A = 0, B = %d)") % (k - 1))
    ax2.set_ylim(bottom=0)
    ax2.legend(loc="upper right", fontsize=9)
    ax2.grid(alpha=0.3)
    ax2.set_xlim(-0.5, k - 0.5)
    ax2.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(_title(sc, st, "energy and velocity along the path", tol), fontsize=10)
    return _savefig(fig, out)


# -- figure 3: convergence history ------------------------------------------------------

# what the history holds, by method: (residual's label, value's label, value axis, x label, title)
_HISTORY = {
    "gmam": ("relative change of the action per round", "action S of the iterate",
             f"action S [{U_E}]", "round", "convergence of the minimum action method"),
}
_HISTORY_STRING = ("relative normal residual", "H_TS − H_A of the iterate", f"barrier [{U_E}]",
                   "iteration", "convergence of the string")


def fig_history(st: PF.PathState, sc: S.Scene, out, tol=None) -> str:
    lab_res, lab_val, ax_val, ax_x, title = _HISTORY.get(st.method, _HISTORY_STRING)
    if st.method == "gmam":
        tol = sc.path.gmam_tol
    res = np.asarray(st.history.get("residual", []), dtype=float)
    bar = np.asarray(st.history.get("barrier", []), dtype=float)
    wall = np.asarray(st.history.get("wall_time", []), dtype=float)
    fig = Figure(figsize=(7.0, 5.6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    n = max(len(res), len(bar))
    if n == 0:
        for ax in (ax1, ax2):
            ax.text(0.5, 0.5, "no iterations recorded", transform=ax.transAxes, ha="center")
    # iteration numbers: the history holds the last len(res) iterations up to st.iteration
    it_end = max(int(st.iteration), n)
    it = np.arange(it_end - n + 1, it_end + 1)
    if len(res):
        good = np.isfinite(res) & (res > 0)
        ax1.semilogy(it[:len(res)][good], res[good], "-o" if len(res) < 30 else "-", color="C0", lw=1.3,
                     ms=3, label=lab_res)
        if tol is not None:
            ax1.axhline(tol, color=TS_COLOR, ls="--", lw=1, label=f"tolerance {tol:g}")
        ax1.legend(loc="upper right", fontsize=9)
    pa = sc.path
    if pa.climb and n and it[0] <= pa.climb_after <= it[-1]:
        for ax in (ax1, ax2):
            ax.axvline(pa.climb_after, color="0.5", ls=":", lw=1)
        ax1.text(pa.climb_after, 0.02, " climbing image on", transform=ax1.get_xaxis_transform(),
                 fontsize=8, color="0.4", va="bottom")
    ax1.set_ylabel("residual (relative, dimensionless)")
    ax1.grid(alpha=0.3, which="both")
    if len(bar):
        ax2.plot(it[:len(bar)], bar, "-o" if len(bar) < 30 else "-", color="C2", lw=1.3, ms=3,
                 label=lab_val)
        if st.mam is not None:
            ax2.axhline(st.mam["action_string"], color="0.4", ls=":", lw=1,
                        label=f"the string's path {st.mam['action_string']:.5g} (pyworkflow.path.action)")
        elif math.isfinite(st.barrier):
            ax2.axhline(st.barrier, color="0.4", ls=":", lw=1, label=f"final barrier {st.barrier:.5g}")
        ax2.legend(loc="best", fontsize=9)
    ax2.set_ylabel(ax_val)
    ax2.set_xlabel(ax_x)
    ax2.grid(alpha=0.3)
    wt = f", wall time {wall[-1]:.3g} s" if len(wall) and math.isfinite(wall[-1]) else ""
    meth = f"method {st.method}" + (f", update {st.update}" if st.update else "") if st.method else ""
    fig.suptitle(_title(sc, st, f"{title} ({meth}{wt})", tol), fontsize=10)
    return _savefig(fig, out)


# -- figure 4 (shear scenes): the steady states III and IV, seed Fig. 5 -----------------

def _iii_profile(ax, st, sc, plane, ys):
    """The middle panel of :func:`fig_shear_states`: the x-averaged velocity of III
    against the continuum and lattice Stokes profiles
    (:func:`pyworkflow.physics.shear.profiles_of_iii`); ``ys`` the plane's row centres."""
    from pyworkflow.physics import shear as SH

    x = np.asarray(st.positions)
    prof = SH.profiles_of_iii(sc, x, st.mass[0], st.momentum[0])
    ax.plot(prof["u_stokes"], prof["y"], "-", color="0.3", lw=1.3,
            label=f"continuum Stokes (η = {prof['eta']:g})")
    note = ""
    if prof["rows"] is not None:
        yr, u = prof["rows"]
        if prof["lattice"] is not None:
            yl, ul = prof["lattice"]
            ax.plot(ul, yl, "--", color="C2", lw=1.3, label="lattice Stokes (pair friction)")
            note = f"III vs lattice Stokes: {100 * prof['lattice_error']:.2g} % of max|u|"
        ax.plot(u, yr, "o", color=ARROW, ms=3.5, label="III: Σ P_x / Σ m per lattice row")
    else:
        v = plane.fields(st.mass[0], st.momentum[0])[1]
        ax.plot(v[..., 0].mean(axis=0), ys, "o", color=ARROW, ms=3, label="III: ⟨v_x⟩_x")
    ax.axvline(0.0, color="0.7", lw=0.8)
    ax.set_xlabel(f"u_x [{U_VEL}]", fontsize=9)
    ax.set_ylabel(f"y [{U_LEN}]", fontsize=9)
    ax.set_ylim(0, sc.box[1])
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    ax.set_title(f"x-averaged velocity of III\nshear rate s = F0/(2η) = {prof['shear_rate']:.3g} /time; {note}",
                 fontsize=9)
    ax.tick_params(labelsize=8)


def fig_shear_states(st: PF.PathState, sc: S.Scene, plane: Plane, out, tol=None) -> str:
    """III (density + arrows), u_x(y) of III against Stokes, IV (density + arrows)."""
    from pyworkflow.physics.shapes import image_shape

    k = len(st.mass)
    fl, sh = sc.fluid, sc.shear
    fields = [plane.fields(st.mass[i], st.momentum[i]) for i in (0, k - 1)]
    rmin = min(float(r.min()) for r, _ in fields)
    rmax = max(float(r.max()) for r, _ in fields)
    vtop = max(float(np.sqrt((v * v).sum(-1)).max()) for _, v in fields)
    nx, ny = plane.shape
    x0, x1, y0, y1 = plane.extent
    hx, hy = (x1 - x0) / nx, (y1 - y0) / ny
    xs = x0 + (np.arange(nx) + 0.5) * hx
    ys = y0 + (np.arange(ny) + 0.5) * hy
    stride = max(1, int(round(max(nx, ny) / 18)))
    off = stride // 2
    qx, qy = np.meshgrid(xs[off::stride], ys[off::stride], indexing="ij")
    scale = vtop / (1.3 * stride * min(hx, hy)) if vtop > 0 else 1.0
    aspect = min(max((y1 - y0) / (x1 - x0), 0.3), 3.0)
    fig = Figure(figsize=(12.0, 3.6 * aspect + 1.6), layout="constrained")
    axs = fig.subplots(1, 3, width_ratios=[1, 1.1, 1])
    rmid = 0.5 * (fl.rho_v + fl.rho_l)
    im = quiv = None
    geo = plane.geometry
    for ax, i, (rho, v), name in ((axs[0], 0, fields[0], "III (sheared vapor, A)"),
                                 (axs[2], k - 1, fields[1], "IV (sheared droplet, B)")):
        im = ax.imshow(rho.T, origin="lower", extent=plane.extent, vmin=rmin, vmax=rmax,
                       cmap=CMAP, interpolation="bilinear")
        if rho.min() < rmid < rho.max():
            ax.contour(xs, ys, rho.T, levels=[rmid], colors="k", linewidths=0.8, linestyles="--")
        vs = v[off::stride, off::stride]
        quiv = ax.quiver(qx, qy, vs[..., 0], vs[..., 1], angles="xy", scale_units="xy", scale=scale,
                         color=ARROW, width=0.007, headwidth=3.5, headlength=4, headaxislength=3.5,
                         minlength=0.0, pivot="middle")
        title = f"{name}\nH−H_III = {_fmt(_rel_energy(st)[i])}, max|v_I| = {_fmt(float(st.vmax[i]))}"
        if i == k - 1 and geo is not None:
            shp = image_shape(geo, st.mass[i], rmid)
            if shp.found:
                title += f"\naspect {shp.aspect:.3f}, tilt {shp.tilt:.1f}°, R_eq {shp.radius:.3g}"
        ax.set_title(title, fontsize=9)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel(f"x [{U_LEN}]", fontsize=9)
        ax.tick_params(labelsize=8)
    axs[0].set_ylabel(f"y [{U_LEN}]", fontsize=9)
    cb = fig.colorbar(im, ax=[axs[0], axs[2]], shrink=0.85, pad=0.02, location="bottom")
    cb.set_label(f"density ρ_I [mass/{U_LEN}²]")
    if quiv is not None and vtop > 0:
        vkey = _nice(vtop)
        axs[0].quiverkey(quiv, 0.55, -0.11, vkey, f"arrow key: {vkey:g} {U_VEL}", coordinates="axes",
                         labelpos="E", color=ARROW, fontproperties={"size": 8})
    _iii_profile(axs[1], st, sc, plane, ys)
    fig.suptitle(f"{sc.name}: steady states with the forcing c = {sh.c:g}, nx = {sh.nx}, "
                 f"ε1 = {sh.eps1:g}, ε2 = {sh.eps2:g} (fix shear/forcing, seed Fig. 5); "
                 f"{_status(st, tol)}  ({UNITS_NOTE})", fontsize=10)
    return _savefig(fig, out)


# -- entry point ---------------------------------------------------------------------

def report(pathfile, outdir=None) -> list[str]:
    """Write the figures of ``pathfile`` (PNG) into ``outdir`` (default: beside the file).

    Returns the written file names.  Works for converged and unconverged (checkpoint)
    files, 2D and 3D scenes; never starts LAMMPS.
    """
    p = Path(pathfile)
    if not p.exists():
        raise FileNotFoundError(f"path file not found: {p}")
    st = PF.read(p)
    sc = S.parse(st.scene)
    k = len(st.mass)
    if k < 2:
        raise ValueError(f"{p}: a path needs at least 2 images, found {k}")
    for name in ("energy", "vmax"):
        a = getattr(st, name)
        if a is None or np.asarray(a).shape != (k,):
            raise ValueError(f"{p}: images/{name} must have one value per image ({k})")
    out = Path(outdir) if outdir is not None else p.parent
    os.makedirs(out, exist_ok=True)
    tol = float(sc.path.tol)
    stem = p.stem
    plane = build_plane(sc, st.positions)
    files = [
        fig_snapshots(st, sc, plane, out / f"{stem}_snapshots.png", tol),
        fig_profile(st, sc, out / f"{stem}_profile.png", tol),
        fig_history(st, sc, out / f"{stem}_history.png", tol),
    ]
    if sc.shear is not None and sc.dimension == 2:
        files.append(fig_shear_states(st, sc, plane, out / f"{stem}_shear_states.png", tol))
    return files
