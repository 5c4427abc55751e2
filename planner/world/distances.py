"""Batched exact distances behind the world's small queries (numpy).

Split x/y arrays and the operations of :mod:`planner.geometry` in the same order, so a
query on a few points, one segment or one arc costs a few dozen numpy calls on short
arrays and returns the same floating-point values as the general path.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.geometry import Arc

FloatArray = NDArray[np.float64]


IntArray = NDArray[np.intp]


BoolArray = NDArray[np.bool_]


# Rows of the wall table: start, direction ``b - a``, ``ab.ab``, normal, length and an end
# point. Column ``i < N`` is wall ``i`` with its first end, column ``N + i`` the same wall
# with its second end, so that one gather serves both ends.
_AX, _AY, _ABX, _ABY, _DEN, _NX, _NY, _LEN, _EX, _EY = range(10)


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.asarray(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])


def _expand(starts: IntArray, counts: IntArray) -> tuple[IntArray, IntArray]:
    """Concatenated ranges ``starts[i] .. starts[i] + counts[i]`` and their owner ``i``."""
    owner = np.repeat(np.arange(len(counts), dtype=np.intp), counts)
    first = np.cumsum(counts) - counts
    flat = np.repeat(starts, counts) + (np.arange(owner.size, dtype=np.intp) - first[owner])
    return flat.astype(np.intp), owner


def _group_first(mask: BoolArray, owner: IntArray) -> IntArray:
    """Per group of consecutive ``owner``, the first position where ``mask`` holds."""
    idx = np.flatnonzero(mask)
    grp = owner[idx]
    keep = np.ones(idx.size, dtype=bool)
    keep[1:] = grp[1:] != grp[:-1]
    return np.asarray(idx[keep])


def _frozen(value: float) -> FloatArray:
    arr = np.array(value, dtype=np.float64)
    arr.setflags(write=False)
    return arr


_ZERO = _frozen(0.0)


_ONE = _frozen(1.0)


_INF = _frozen(math.inf)


def _psd(
    px: FloatArray,
    py: FloatArray,
    ax: FloatArray,
    ay: FloatArray,
    abx: FloatArray,
    aby: FloatArray,
    den: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`point_segment_distance` from ``p`` to ``a``-``a+ab``; ``den = ab.ab > 0``.

    Returns ``p - a`` (both coordinates) and the distance.
    """
    apx = px - ax
    apy = py - ay
    t = np.minimum(np.maximum((apx * abx + apy * aby) / den, _ZERO), _ONE)
    dx = px - (ax + t * abx)
    dy = py - (ay + t * aby)
    return apx, apy, np.sqrt(dx * dx + dy * dy)


def _ssd_min(
    g2: FloatArray, ends: FloatArray, stop_at_meet: bool, may_meet: bool = True
) -> float:
    """Smallest :func:`segment_segment_distance` from a segment to the walls of ``g2``.

    ``g2`` gathers each wall twice, ``[walls, walls + N]`` (first end, then second end in
    the ``_EX`` rows); ``ends`` is ``(2, 2)``: ``[[x0, x1], [y0, y1]]``. 0.0 when the
    segment meets a wall (:func:`segments_intersect` with ``eps = 0``); with
    ``stop_at_meet`` only whether it does (1.0 otherwise). ``may_meet = False`` (the
    caller knows that the segment meets no wall) skips the meeting tests.
    """
    k = g2.shape[1] // 2
    x0, x1, y0, y1 = ends[0, 0, ...], ends[0, 1, ...], ends[1, 0, ...], ends[1, 1, ...]
    ux, uy = x1 - x0, y1 - y0
    uden = ux * ux + uy * uy
    ex, ey = g2[_EX], g2[_EY]
    # Wall ends to the segment.
    if float(uden) > 0.0:
        erx, ery, d_q = _psd(ex, ey, x0, y0, ux, uy, uden)
    else:
        # A degenerate segment is its first point (t = 0 in point_segment_distance).
        erx, ery = ex - x0, ey - y0
        d_q = np.sqrt(erx * erx + ery * ery)
    # Segment ends to the walls: the first end against the first copy, the second against
    # the second.
    px, py = np.repeat(ends[0], k), np.repeat(ends[1], k)
    abx, aby = g2[_ABX], g2[_ABY]
    pax, pay, d_p = _psd(px, py, g2[_AX], g2[_AY], abx, aby, g2[_DEN])
    if may_meet:
        # Within 1e-12 at an end point counts as meeting; NaN distances never do.
        if np.count_nonzero(d_q <= 1e-12) or np.count_nonzero(d_p <= 1e-12):
            return 0.0
        # Signs of d1, d2 = cross(p1 - p0, wall ends - p0), d3, d4 = cross(wall, ends - a).
        s12 = np.sign(ux * ery - uy * erx)
        s34 = np.sign(abx * pay - aby * pax)
        if np.count_nonzero((s12[:k] * s12[k:] < _ZERO) & (s34[:k] * s34[k:] < _ZERO)):
            return 0.0
    if stop_at_meet:
        return 1.0
    return min(float(d_q[d_q.argmin()]), float(d_p[d_p.argmin()]))


def _in_sweep(phi: FloatArray, start: float, sweep: float) -> BoolArray:
    """:func:`planner.geometry.angle_in_sweep`."""
    if abs(sweep) >= 2.0 * math.pi:
        return np.ones(np.shape(phi), dtype=bool)
    rel = np.mod((phi - start) * math.copysign(1.0, sweep), 2.0 * math.pi)
    return np.asarray(rel <= abs(sweep) + 1e-12)


def _asd_min(arc: Arc, g2: FloatArray, may_meet: bool = True) -> float:
    """Smallest :func:`planner.geometry.arc_segment_distance` from ``arc`` to the walls.

    ``g2`` gathers each wall twice, as for :func:`_ssd_min`; ``may_meet = False`` (the
    caller knows that the arc meets no wall) skips the crossing test.
    """
    k = g2.shape[1] // 2
    ax, ay = g2[_AX], g2[_AY]
    abx, aby, den = g2[_ABX], g2[_ABY], g2[_DEN]
    # Arc.point_at of both ends, without its stack.
    phi_e = np.array([arc.start, arc.start + arc.sweep])
    e_x = arc.cx + arc.radius * np.cos(phi_e)
    e_y = arc.cy + arc.radius * np.sin(phi_e)
    e0x, e0y, e1x, e1y = e_x[0, ...], e_y[0, ...], e_x[1, ...], e_y[1, ...]
    cx, cy = np.array(arc.cx), np.array(arc.cy)
    # The arc's ends to the walls: first end against the first copy, second the second.
    d_e = _psd(np.repeat(e_x, k), np.repeat(e_y, k), ax, ay, abx, aby, den)[2]
    best = np.minimum(d_e[:k], d_e[k:])
    ax1, ay1, abx1, aby1 = ax[:k], ay[:k], abx[:k], aby[:k]
    t_foot = np.minimum(
        np.maximum(((cx - ax1) * abx1 + (cy - ay1) * aby1) / den[:k], _ZERO), _ONE
    )
    # point_arc_distance of both wall ends and of the foot of the centre, in one pass.
    px = np.concatenate([g2[_EX], ax1 + t_foot * abx1])
    py = np.concatenate([g2[_EY], ay1 + t_foot * aby1])
    dx = px - cx
    dy = py - cy
    rho = np.hypot(dx, dy)
    on_span = _in_sweep(np.arctan2(dy, dx), arc.start, arc.sweep) & (rho > _ZERO)
    dx0, dy0 = px - e0x, py - e0y
    dx1, dy1 = px - e1x, py - e1y
    to_ends = np.minimum(np.sqrt(dx0 * dx0 + dy0 * dy0), np.sqrt(dx1 * dx1 + dy1 * dy1))
    d_pts = np.where(on_span, np.abs(rho - arc.radius), to_ends)
    best = np.minimum(best, np.minimum(d_pts[:k], d_pts[k : 2 * k]))
    best = np.minimum(best, d_pts[2 * k :])
    if not may_meet:
        return float(best[best.argmin()])
    # Crossings of each wall's line with the circle, kept where they lie on both curves;
    # the first copy takes the root with sign -1, the second the one with +1.
    fax, fay = ax - cx, ay - cy
    qb = 2.0 * (fax * abx + fay * aby)
    qc = (fax * fax + fay * fay) - arc.radius**2
    disc = qb * qb - 4.0 * den * qc
    ok = disc >= _ZERO
    if np.count_nonzero(ok):
        sign = np.repeat(np.array([-1.0, 1.0]), k)
        t = (-qb + sign * np.sqrt(np.where(ok, disc, _ZERO))) / (2.0 * den)
        phi = np.arctan2((ay + t * aby) - cy, (ax + t * abx) - cx)
        hit = ok & (t >= _ZERO) & (t <= _ONE) & _in_sweep(phi, arc.start, arc.sweep)
        if np.count_nonzero(hit):
            return 0.0
    return float(best[best.argmin()])

