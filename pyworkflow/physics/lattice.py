"""Fixed particle positions: square / simple cubic and hexagonal / fcc lattices.

All functions return an (N, d) array of positions (length units) inside the
periodic box [0, L_0) x ... with lattice points offset from the box origin.
"""

from __future__ import annotations

import math

import numpy as np


def _count(L, a, what):
    k = L / a
    if abs(k - round(k)) > 1e-6 * max(1.0, k) or round(k) < 1:
        raise ValueError(
            f"box length {L} is not a multiple of the {what} {a:.6g} "
            f"(nearest fitting length: {max(1, round(k)) * a:.6g})"
        )
    return int(round(k))


def square_lattice(box, spacing, jitter=0.0, rng=None):
    """Square (2D) or simple cubic (3D) lattice of the given spacing filling ``box``.

    ``jitter`` displaces points uniformly by up to +-jitter*spacing per axis.
    """
    counts = [_count(L, spacing, "spacing") for L in box]
    axes = [(np.arange(c) + 0.5) * spacing for c in counts]
    grid = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([g.ravel() for g in grid], axis=1)
    if jitter:
        rng = np.random.default_rng(rng)
        pts = pts + rng.uniform(-jitter, jitter, pts.shape) * spacing
    return pts


def hex_lattice(box, spacing):
    """Hexagonal (2D, nearest-neighbour distance ``spacing``) or fcc (3D, nearest-
    neighbour distance ``spacing``, cubic cell spacing*sqrt(2)) lattice."""
    if len(box) == 2:
        nx = _count(box[0], spacing, "spacing")
        row = spacing * math.sqrt(3) / 2
        ny = _count(box[1], 2 * row, "double row height sqrt(3)*spacing")
        j, i = np.meshgrid(np.arange(2 * ny), np.arange(nx), indexing="ij")
        x = (i + 0.25 + 0.5 * (j % 2)) * spacing
        y = (j + 0.5) * row
        return np.stack([x.ravel(), y.ravel()], axis=1)
    a = spacing * math.sqrt(2)
    counts = [_count(L, a, "fcc cell sqrt(2)*spacing") for L in box]
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) + 0.25
    cells = np.stack(np.meshgrid(*[np.arange(c) for c in counts], indexing="ij"), -1).reshape(-1, 3)
    return ((cells[:, None, :] + basis[None, :, :]) * a).reshape(-1, 3)


def positions(box, spacing, lattice="square"):
    """Lattice points for a scene's ``[particles]`` table."""
    if lattice == "square":
        return square_lattice(box, spacing)
    if lattice == "hex":
        return hex_lattice(box, spacing)
    raise ValueError(f"unknown lattice {lattice!r} (use 'square' or 'hex')")
