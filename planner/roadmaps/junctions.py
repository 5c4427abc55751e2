"""Step 2 of the spine-net methods: junctions of crossing spines and their directed turns.

Shared by the sensor-oriented and freeway methods: every pair of crossing spines makes a
junction, and at a junction every turn from one directed spine onto another with a
deflection below 180 deg is a vertex of the net (III.D.4).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray

from planner.errors import InvariantError
from planner.geometry import FloatArray, Point
from planner.roadmaps.spinenet import DirectedSpine, Junction, Spine, SpineNet, Turn
from planner.world.model import World

IntArray = NDArray[np.intp]


#: Methods :func:`build_spine_net` accepts (recorded in :attr:`SpineNet.method`).
METHODS = ("sensor", "freeway")


# Relative tolerance of coordinates (times the map's scale): equal lines, touching pieces.
_REL_TOL = 1e-9


def _scale_tol(world: World) -> float:
    w = world.walls
    scale = max(1.0, float(np.abs(w.a).max()), float(np.abs(w.b).max()))
    return _REL_TOL * scale


def build_spine_net(world: World, spines: Sequence[Spine], *, method: str, r0: float) -> SpineNet:
    """Junctions and directed turns of a set of spines (step 2 of III.D.2 and III.D.3).

    Every pair of spines that cross or touch (including a spine ending on another, a T,
    and two spines sharing an end, an L) makes one junction; pairs are found with an
    R-tree query, never by testing all pairs, and parallel spines make none. At a junction
    each (incoming directed spine, outgoing directed spine) pair of the two spines whose
    incoming part before the junction and outgoing part after it are longer than the
    map's tolerance is a directed turn: 8 at an X crossing, 4 at a T, 2 at an L. The
    twin of a turn drives the same curve the other way (reversed outgoing -> reversed
    incoming): same junction, deflection ``-alpha``.

    Parameters
    ----------
    world
        The world the spines were made for.
    spines
        The spines, of any orientation; re-indexed by position when their ``index``
        disagrees.
    method
        ``"sensor"`` or ``"freeway"``, recorded in the net.
    r0
        Robot radius [m]: every spine's end points must be at least ``r0`` from every wall
        (the cheap part of the spines' invariant, checked here in one query).

    Raises
    ------
    ValueError
        For an unknown method, a non-positive ``r0``, a degenerate spine or a spine end
        closer than ``r0`` to a wall.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not math.isfinite(r0) or r0 <= 0.0:
        raise ValueError(f"r0 must be a positive finite number, got {r0!r}")
    tol = _scale_tol(world)
    fixed = tuple(
        s if s.index == k else dataclasses.replace(s, index=k) for k, s in enumerate(spines)
    )
    m = len(fixed)
    if m == 0:
        return SpineNet((), (), (), method)
    a = np.array([[s.a.x, s.a.y] for s in fixed], dtype=float)
    b = np.array([[s.b.x, s.b.y] for s in fixed], dtype=float)
    length = np.hypot(*(b - a).T)
    short = np.flatnonzero(~(length > tol))
    if short.size:
        raise ValueError(f"spine {int(short[0])} has (near) zero length {length[short[0]]!r}")
    ends_clear = world.distance(np.concatenate([a, b]))
    bad = np.flatnonzero(ends_clear < r0 - 1e3 * tol)
    if bad.size:
        k = int(bad[0]) % m
        raise ValueError(
            f"spine {k} ends {float(ends_clear[bad[0]]):.6g} m from a wall, closer than r0 = {r0}"
        )
    unit = (b - a) / length[:, None]
    heading = np.arctan2(unit[:, 1], unit[:, 0])

    junctions, ji, jj, ti, tj = _junctions(a, b, unit, length, tol)
    turns = _turns(fixed, ji, jj, ti, tj, heading, length, tol)
    return SpineNet(fixed, junctions, turns, method)


def _junctions(
    a: FloatArray, b: FloatArray, unit: FloatArray, length: FloatArray, tol: float
) -> tuple[tuple[Junction, ...], IntArray, IntArray, FloatArray, FloatArray]:
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    tree = shapely.STRtree(lines)
    qi, qj = tree.query(lines, predicate="dwithin", distance=tol)
    keep = qi < qj
    i, j = qi[keep], qj[keep]
    ui, uj = unit[i], unit[j]
    cross = ui[:, 0] * uj[:, 1] - ui[:, 1] * uj[:, 0]
    # Parallel (or collinear) spines have no junction.
    ok = np.abs(cross) > 1e-9
    i, j, ui, uj, cross = i[ok], j[ok], ui[ok], uj[ok], cross[ok]
    d = a[j] - a[i]
    t = (d[:, 0] * uj[:, 1] - d[:, 1] * uj[:, 0]) / cross
    s = (d[:, 0] * ui[:, 1] - d[:, 1] * ui[:, 0]) / cross
    # Slack in parameter: a spine ending on another within tol still meets it.
    slack_t = tol / np.abs(cross)
    inside = (
        (t >= -slack_t) & (t <= length[i] + slack_t) & (s >= -slack_t) & (s <= length[j] + slack_t)
    )
    i, j, t, s = i[inside], j[inside], t[inside], s[inside]
    t = np.clip(t, 0.0, length[i])
    s = np.clip(s, 0.0, length[j])
    order = np.lexsort((j, i))
    i, j, t, s = i[order], j[order], t[order], s[order]
    # The crossing of the lines; at a clamped end, the end itself (on both within tol).
    ends_i = (t == 0.0) | (t == length[i])
    ends_j = (s == 0.0) | (s == length[j])
    pt = a[i] + t[:, None] * unit[i]
    pt = np.where((ends_j & ~ends_i)[:, None], a[j] + s[:, None] * unit[j], pt)
    junctions = tuple(
        Junction(k, ii, jj, Point(x, y), tt, ss)
        for k, (ii, jj, x, y, tt, ss) in enumerate(
            zip(
                i.tolist(),
                j.tolist(),
                pt[:, 0].tolist(),
                pt[:, 1].tolist(),
                t.tolist(),
                s.tolist(),
                strict=True,
            )
        )
    )
    return junctions, i, j, t, s


# The 8 candidate turns of a junction of spines i and j, as (incoming on i?, incoming
# forward?, outgoing forward?). Slot k's twin is _TWIN[k]: (in, out) -> (-out, -in).
_SLOTS = (
    (True, True, True),
    (True, True, False),
    (True, False, True),
    (True, False, False),
    (False, True, True),
    (False, True, False),
    (False, False, True),
    (False, False, False),
)


_TWIN = tuple(_SLOTS.index((not on_i, not out_fwd, not in_fwd)) for on_i, in_fwd, out_fwd in _SLOTS)


def _turns(
    spines: tuple[Spine, ...],
    ji: IntArray,
    jj: IntArray,
    ti: FloatArray,
    tj: FloatArray,
    heading: FloatArray,
    length: FloatArray,
    tol: float,
) -> tuple[Turn, ...]:
    nj = ji.size
    if nj == 0:
        return ()
    li, lj = length[ji], length[jj]
    hi, hj = heading[ji], heading[jj]
    valid = np.zeros((nj, 8), dtype=bool)
    alpha = np.zeros((nj, 8))
    lg_in = np.zeros((nj, 8))
    lg_out = np.zeros((nj, 8))
    for k, (on_i, in_fwd, out_fwd) in enumerate(_SLOTS):
        t_in, l_in, h_in = (ti, li, hi) if on_i else (tj, lj, hj)
        t_out, l_out, h_out = (tj, lj, hj) if on_i else (ti, li, hi)
        before = t_in if in_fwd else l_in - t_in
        after = l_out - t_out if out_fwd else t_out
        head_in = h_in if in_fwd else h_in + math.pi
        head_out = h_out if out_fwd else h_out + math.pi
        a = np.mod(head_out - head_in + math.pi, 2.0 * math.pi) - math.pi
        a = np.where(a <= -math.pi, a + 2.0 * math.pi, a)
        alpha[:, k] = a
        lg_in[:, k] = before
        lg_out[:, k] = after
        valid[:, k] = (
            (before > tol) & (after > tol) & (np.abs(a) > 1e-9) & (np.abs(a) < math.pi - 1e-9)
        )
    # A turn is valid exactly when its twin is; check rather than trust it.
    if not np.array_equal(valid, valid[:, list(_TWIN)]):
        raise InvariantError("a directed turn without its twin")
    index = np.full((nj, 8), -1, dtype=np.intp)
    index[valid] = np.arange(int(valid.sum()), dtype=np.intp)
    twin = index[:, list(_TWIN)]
    directed = [(DirectedSpine(s.index, True), DirectedSpine(s.index, False)) for s in spines]
    jrow, slot = np.nonzero(valid)
    slot_on_i = np.array([sl[0] for sl in _SLOTS])[slot]
    slot_in_fwd = np.array([sl[1] for sl in _SLOTS])[slot]
    slot_out_fwd = np.array([sl[2] for sl in _SLOTS])[slot]
    in_sp = np.where(slot_on_i, ji[jrow], jj[jrow])
    out_sp = np.where(slot_on_i, jj[jrow], ji[jrow])
    return tuple(
        Turn(
            k,
            jr,
            directed[isp][0 if ifw else 1],
            directed[osp][0 if ofw else 1],
            al,
            lin,
            lout,
            tw,
        )
        for k, (jr, isp, ifw, osp, ofw, al, lin, lout, tw) in enumerate(
            zip(
                jrow.tolist(),
                in_sp.tolist(),
                slot_in_fwd.tolist(),
                out_sp.tolist(),
                slot_out_fwd.tolist(),
                alpha[valid].tolist(),
                lg_in[valid].tolist(),
                lg_out[valid].tolist(),
                twin[valid].tolist(),
                strict=True,
            )
        )
    )


__all__ = [
    "METHODS",
    "build_spine_net",
]
