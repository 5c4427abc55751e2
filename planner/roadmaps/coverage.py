"""Sonar coverage along spines: where a sideways sonar sees a wall in range (thesis VIII.D).

A point of a spine is covered where the nearest wall face parallel to the spine and facing
it, on either side, lies within ``[w_min, w_max]`` (beam width and perpendicular walls
ignored; spines at 45 deg have no parallel walls). The cost 8.6 charges ``c1`` per metre
there and ``c2`` elsewhere.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from planner.geometry import FloatArray
from planner.roadmaps.spinenet import Spine
from planner.world.model import World

IntArray = NDArray[np.intp]


def _covered(intervals: FloatArray, a: float, b: float) -> float:
    """Length of ``[a, b]`` inside the union of disjoint ``intervals`` ``(K, 2)``."""
    if b <= a or intervals.shape[0] == 0:
        return 0.0
    # A loop over the few intervals of a spine: numpy's calls cost more than the sums
    # (the query planner asks this once per end it attaches to the net).
    total = 0.0
    for lo, hi in intervals.tolist():
        if lo >= b:
            break
        over = min(hi, b) - max(lo, a)
        if over > 0.0:
            total += over
    return total


def sonar_coverage(
    world: World, spines: Sequence[Spine], w_min: float, w_max: float
) -> tuple[FloatArray, ...]:
    """Per spine, the intervals of its length covered by the sonar (``docs/roadmaps.md``).

    Vectorised per orientation: spines and the walls parallel to them are put in the
    spines' frame (``x`` along, ``y`` across); the walls within ``w_max`` across each
    spine come from one ``searchsorted`` on the walls' ``y``; on each side of each spine
    the nearest facing wall over every elementary interval (between consecutive wall ends)
    is a ``minimum.at``.

    Parameters
    ----------
    world
        The world.
    spines
        The spines.
    w_min, w_max
        Sonar range [m].

    Returns
    -------
    tuple of FloatArray
        Per spine, ``(K, 2)`` sorted disjoint intervals [m from the spine's ``a`` end].
    """
    walls = world.walls
    out: list[FloatArray] = [np.zeros((0, 2)) for _ in spines]
    if not spines or len(walls) == 0:
        return tuple(out)
    wdir = (walls.b - walls.a) / walls.length[:, None]
    ab = np.array([[s.a.x, s.a.y, s.b.x, s.b.y] for s in spines], dtype=float)
    phi = np.mod(np.arctan2(ab[:, 3] - ab[:, 1], ab[:, 2] - ab[:, 0]), math.pi)
    # Orientations equal to 1e-9 rad share a frame (pi and 0 are one orientation).
    key = np.round(phi, 9)
    key[key >= round(math.pi, 9)] = 0.0
    for k in np.unique(key):
        members = np.flatnonzero(key == k)
        u = np.array([math.cos(k), math.sin(k)])
        n = np.array([-u[1], u[0]])
        parallel = np.flatnonzero(np.abs(wdir[:, 0] * u[1] - wdir[:, 1] * u[0]) <= 1e-9)
        if parallel.size == 0:
            continue
        wy = 0.5 * ((walls.a[parallel] + walls.b[parallel]) @ n)
        wx0, wx1 = walls.a[parallel] @ u, walls.b[parallel] @ u
        order = np.argsort(wy, kind="stable")
        wy = wy[order]
        wlo = np.minimum(wx0, wx1)[order]
        whi = np.maximum(wx0, wx1)[order]
        wside = (walls.normal[parallel] @ n)[order]  # > 0: free side towards +n
        pa, pb = ab[members, :2], ab[members, 2:]
        ys = pa @ n
        xa, xb = pa @ u, pb @ u
        x0, x1 = np.minimum(xa, xb), np.maximum(xa, xb)
        pieces = []
        for above in (True, False):
            if above:
                i0 = np.searchsorted(wy, ys, side="right")
                i1 = np.searchsorted(wy, ys + w_max, side="right")
            else:
                i0 = np.searchsorted(wy, ys - w_max, side="left")
                i1 = np.searchsorted(wy, ys, side="left")
            sp, wl = _expand_ranges(i0, i1)
            facing = (wside[wl] < 0.0) if above else (wside[wl] > 0.0)
            keep = facing & (whi[wl] > x0[sp]) & (wlo[wl] < x1[sp])
            sp, wl = sp[keep], wl[keep]
            if sp.size == 0:
                continue
            lo = np.maximum(wlo[wl], x0[sp])
            hi = np.minimum(whi[wl], x1[sp])
            pieces.append(
                _nearest_faces(sp, lo, hi, np.abs(wy[wl] - ys[sp]), x0, x1, w_min, w_max)
            )
        if not pieces:
            continue
        sp = np.concatenate([p[0] for p in pieces])
        if sp.size == 0:
            # Every facing wall of this orientation is nearer than w_min or beyond w_max.
            continue
        lo = np.concatenate([p[1] for p in pieces])
        hi = np.concatenate([p[2] for p in pieces])
        # From coordinates along u to distances from each spine's a end.
        forward = xb[sp] >= xa[sp]
        t0 = np.where(forward, lo - xa[sp], xa[sp] - hi)
        t1 = np.where(forward, hi - xa[sp], xa[sp] - lo)
        for local, (a_, b_) in _union_by_owner(sp, t0, t1).items():
            idx = int(members[local])
            out[idx] = np.clip(np.column_stack([a_, b_]), 0.0, spines[idx].length)
    return tuple(out)


def _expand_ranges(i0: IntArray, i1: IntArray) -> tuple[IntArray, IntArray]:
    """Pairs ``(owner, j)`` for every ``j`` in ``[i0[owner], i1[owner])``."""
    count = np.maximum(i1 - i0, 0)
    owner = np.repeat(np.arange(i0.shape[0]), count)
    start = np.repeat(i0 - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
    return owner.astype(np.intp), (start + np.arange(owner.shape[0])).astype(np.intp)


def _nearest_faces(
    owner: IntArray, lo: FloatArray, hi: FloatArray, dist: FloatArray,
    x0: FloatArray, x1: FloatArray, w_min: float, w_max: float,
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Where the nearest face over each owner's ``[x0, x1]`` lies within ``[w_min, w_max]``.

    Faces are ``[lo, hi]`` (clipped to their owner's range) at distance ``dist``. The ends
    of all faces cut each owner's range into elementary intervals; each face covers a
    contiguous run of them. Returns ``(owner, lo, hi)`` of the covered elementary intervals.
    """
    # All owners on one axis, each range shifted by its own offset; the map is monotone,
    # so sorting and searching there agrees with sorting per owner.
    span = x1 - x0
    offset = np.concatenate([[0.0], np.cumsum(span + 1.0)[:-1]])
    cut_owner = np.concatenate([owner, owner])
    cut_val = np.concatenate([lo, hi])
    cut_x = offset[cut_owner] + (cut_val - x0[cut_owner])
    order = np.argsort(cut_x, kind="stable")
    cut_x, cut_val, cut_owner = cut_x[order], cut_val[order], cut_owner[order]
    uniq = np.concatenate([[True], (cut_x[1:] != cut_x[:-1]) | (cut_owner[1:] != cut_owner[:-1])])
    cut_x, cut_val, cut_owner = cut_x[uniq], cut_val[uniq], cut_owner[uniq]
    first = np.searchsorted(cut_x, offset[owner] + (lo - x0[owner]), side="left")
    last = np.searchsorted(cut_x, offset[owner] + (hi - x0[owner]), side="left")
    face, elem = _expand_ranges(first, last)
    near = np.full(cut_x.shape[0], np.inf)
    np.minimum.at(near, elem, dist[face])
    good = np.flatnonzero((near >= w_min - 1e-9) & (near <= w_max + 1e-9))
    good = good[good + 1 < cut_x.shape[0]]
    good = good[cut_owner[good] == cut_owner[good + 1]]
    return cut_owner[good], cut_val[good], cut_val[good + 1]


def _union_by_owner(
    owner: IntArray, lo: FloatArray, hi: FloatArray
) -> dict[int, tuple[FloatArray, FloatArray]]:
    """Per owner, the union of its intervals as sorted disjoint ``(starts, ends)``."""
    order = np.lexsort((lo, owner))
    owner, lo, hi = owner[order], lo[order], hi[order]
    out: dict[int, tuple[FloatArray, FloatArray]] = {}
    bounds = np.flatnonzero(np.diff(owner)) + 1
    for grp in np.split(np.arange(owner.shape[0]), bounds):
        a, b = lo[grp], hi[grp]
        reach = np.maximum.accumulate(b)
        # A new interval starts where it begins beyond everything before it (touching
        # intervals merge).
        new = np.concatenate([[True], a[1:] > reach[:-1] + 1e-12])
        start_idx = np.flatnonzero(new)
        end_idx = np.concatenate([start_idx[1:], [a.shape[0]]]) - 1
        out[int(owner[grp[0]])] = (a[start_idx], reach[end_idx])
    return out


__all__ = [
    "sonar_coverage",
]
