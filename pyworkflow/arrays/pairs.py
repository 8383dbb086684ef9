"""The pair geometry of a fixed particle system, taken from LAMMPS once.

A :class:`PairGeometry` is the half pair list that the ``sph/korteweg`` style loops
over (newton on, one MPI rank): pair p joins atom ``i[p]`` and the owner ``j[p]`` of a
neighbor (a ghost is mapped to its owner by its tag) with ``dx[p] = x_i - x_j`` the
displacement LAMMPS itself forms from the ghost's coordinates (length units), for the
pairs strictly within the cutoff (``r^2 < rc^2``, the style's test), in the order of
the neighbor list.  Shapes: i, j (P,) int32; dx (P, d) float64.

:func:`from_lammps` reads it from a LAMMPS instance whose pair style has run once
(its neighbor list built); :func:`from_kdtree` builds the same set of pairs with
scipy's cKDTree and the minimum image (the independent check of the tests; its
order and last bits of dx may differ).

:func:`slot_table` lays the half list out as the full list (every pair from both of its
atoms) in a slot-major neighbor table, the layout of the engine's batched evaluation
(:func:`pyworkflow.arrays.model.make_batch`): per-atom sums become sums over slots of
gathered rows, with no scatter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NEIGHMASK = 0x1FFFFFFF  # LAMMPS's mask of the special-bond bits of a neighbor index


@dataclass(frozen=True)
class PairGeometry:
    """Half pair list of N atoms in d dimensions (see the module docstring)."""

    i: np.ndarray
    j: np.ndarray
    dx: np.ndarray
    n: int

    @property
    def dim(self) -> int:
        return self.dx.shape[1]

    def __len__(self):
        return len(self.i)

    def canonical(self):
        """(i, j, dx) with each pair oriented i < j (dx flipped with it) and sorted by
        (i, j): the same set from any source compares equal (pairs of an atom with its
        own periodic image, i == j, keep the sign of the larger first component)."""
        i, j, dx = self.i.copy(), self.j.copy(), self.dx.copy()
        flip = (i > j) | ((i == j) & (dx[:, 0] < 0))
        i[flip], j[flip] = self.j[flip], self.i[flip]
        dx[flip] *= -1.0
        o = np.lexsort((dx[:, 0], j, i))
        return i[o], j[o], dx[o]


def from_lammps(lmp, n: int, dim: int, cutoff: float) -> PairGeometry:
    """The pairs of the first neighbor list of ``pair_style sph/korteweg`` in ``lmp``
    (one rank, atoms 1..n in creation order, the list built by a first run)."""
    if lmp.extract_setting("newton_pair") != 1:
        raise RuntimeError("the array engine needs the half list of newton on")
    idx = lmp.find_pair_neighlist("sph/korteweg")
    if idx < 0:
        raise RuntimeError("no neighbor list of pair sph/korteweg (run the style once first)")
    nl = lmp.numpy.get_neighlist(idx)
    nall = lmp.extract_setting("nlocal") + lmp.extract_setting("nghost")
    x = np.array(lmp.numpy.extract_atom("x", nelem=nall, dim=3), dtype=float)
    tag = np.array(lmp.numpy.extract_atom("id", nelem=nall), dtype=np.int64)
    cutsq = float(cutoff) * float(cutoff)
    ii, jj = [], []
    for e in range(nl.size):
        a, nb = nl.get(e)
        ii.append(np.full(len(nb), a, dtype=np.int64))
        jj.append(np.asarray(nb, dtype=np.int64) & NEIGHMASK)
    ii = np.concatenate(ii) if ii else np.zeros(0, np.int64)
    jj = np.concatenate(jj) if jj else np.zeros(0, np.int64)
    d3 = x[ii] - x[jj]  # x_i - x_j as the style forms it (ghost coordinates)
    rsq = d3[:, 0] * d3[:, 0] + d3[:, 1] * d3[:, 1] + d3[:, 2] * d3[:, 2]
    keep = rsq < cutsq
    ii, jj, d3 = ii[keep], jj[keep], d3[keep]
    owner_i, owner_j = tag[ii] - 1, tag[jj] - 1
    if owner_i.size and (owner_i.min() < 0 or max(owner_i.max(), owner_j.max()) >= n):
        raise RuntimeError("LAMMPS atom tags are not 1..N")
    return PairGeometry(owner_i.astype(np.int32), owner_j.astype(np.int32),
                        np.ascontiguousarray(d3[:, :dim]), int(n))


def from_kdtree(box, positions, cutoff: float) -> PairGeometry:
    """The same pairs by cKDTree and the minimum image (half list, i < j; needs a box
    of at least twice the cutoff on every axis so that each pair has one image)."""
    from scipy.spatial import cKDTree

    box = np.asarray(box, dtype=float)
    x = np.asarray(positions, dtype=float)
    if np.any(box < 2 * cutoff):
        raise ValueError(f"from_kdtree needs a box of at least 2 x cutoff = {2 * cutoff:g}")
    t = cKDTree(np.mod(x, box), boxsize=box)
    pr = t.query_pairs(cutoff, output_type="ndarray")
    i, j = pr[:, 0], pr[:, 1]
    dx = x[i] - x[j]
    dx -= box * np.round(dx / box)
    keep = np.einsum("ij,ij->i", dx, dx) < cutoff * cutoff
    return PairGeometry(i[keep].astype(np.int32), j[keep].astype(np.int32), dx[keep], len(x))


def slot_table(i, j, n: int):
    """The full pair list of a half list (i, j) (P,) of ``n`` atoms as a slot-major
    neighbor table of S = the largest number of pairs of an atom slots: ``pair`` (S, n)
    the index into the half list of atom a's s-th pair (-1: an empty slot), ``side``
    (S, n) +1 where atom a is the pair's i, -1 where it is its j (x_a - x_b = side dx),
    ``nb`` (S, n) int32 the other atom b (a itself in an empty slot).  Atom a's pairs
    fill its first slots in a fixed order (those where it is i, then where it is j, each
    in half-list order), so that the sums over slots run in the same order every call.
    A pair of an atom with its own periodic image (i == j) takes two slots of that atom,
    as it enters both sides of a half-list sum."""
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    npair = len(i)
    row = np.concatenate([i, j])  # the full list: each pair from its i, then from its j
    o = np.argsort(row, kind="stable")
    row = row[o]
    count = np.bincount(row, minlength=n)
    S = int(count.max()) if npair else 0
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    slot = np.arange(2 * npair) - start[row]
    pair = np.full((S, n), -1, dtype=np.int64)
    side = np.ones((S, n))
    nb = np.broadcast_to(np.arange(n, dtype=np.int32), (S, n)).copy()
    pair[slot, row] = o % npair
    side[slot, row] = np.where(o < npair, 1.0, -1.0)
    nb[slot, row] = np.concatenate([j, i])[o]
    return pair, side, nb
