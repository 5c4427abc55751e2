"""Bounding regions of cubic spirals (thesis IV.E, propositions 4.9 to 4.11).

A cubic spiral has no closed form, so the planner tests a region that contains it
instead: a region bounded by straight segments and (at most) one circular arc, which can
be tested exactly against wall segments with :mod:`planner.geometry`'s distance functions.

Geometry of a spiral of size ``d`` and deflection ``alpha`` from ``p1`` to ``p2``, in its
chord frame (chord from ``p1`` to ``p2``, "outward" being the side the spiral bulges to,
the right of the chord for a left turn):

- the inscribing circle (4.8) touches both headings at ``p1`` and ``p2``; its arc of
  sweep ``alpha`` from ``p1`` to ``p2`` lies on the outward side of the chord, and the
  spiral lies between this arc and the two tangent lines;
- the spiral's distance from the chord grows until its heading is parallel to the chord,
  which happens only at the middle (the heading is monotonic), so the line parallel to
  the chord at height ``h`` (4.18) on the outward side, tangent to the spiral at its
  middle, caps it;
- ``p1``'s heading makes the angle ``|alpha|/2`` with the chord, so going forward from
  ``p1`` along it one meets the cap after ``h / sin(|alpha|/2)``; likewise going backward
  from ``p2`` along ``p2``'s heading.

BR1 (``|alpha| < 180 deg``) is ``p1 -> T -> p2`` plus the arc, ``T`` the intersection of
the two tangent lines. BR2 is ``p1 -> Q1 -> Q2 -> p2`` plus the arc, ``Q1``/``Q2`` the
points where the tangents meet the cap; for ``|alpha| < 180 deg`` this is BR1 cut by the
cap, and for ``|alpha| >= 180 deg`` (tangents that do not meet in front) the same
construction still closes the region because both tangents still reach the cap.

For ``|alpha| < 1e-4 rad`` the arc is replaced by the chord (see ``_ARC_MIN_DEFLECTION``):
a slightly larger region, free of the rounding of a circle of radius ``~ d / |alpha|``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.curves.kernels import ARC_MIN_DEFLECTION, region_clear
from planner.curves.spiral import CubicSpiral, chain_starts
from planner.geometry import (
    Arc,
    Pose,
    arc_segment_distance,
    point_arc_distance,
    point_segment_distance,
    segment_segment_distance,
)

FloatArray = NDArray[np.float64]

_ARC_MIN_DEFLECTION = ARC_MIN_DEFLECTION
"""Below this |alpha| [rad] the inscribing circle (radius ~ d / |alpha|) is replaced by the
chord: its centre and end points would carry rounding errors of order ``eps d / |alpha|``,
while dropping the arc only adds the circular segment, at most ``d |alpha| / 8`` thick
(about 1e-5 d), and keeps the region a superset of the true bound."""


def _as_points(points: ArrayLike) -> FloatArray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"expected points of shape (N, 2), got {p.shape}")
    return p


def _crossing_parity(points: FloatArray, a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
    """Parity of crossings of the rays ``points + t (1, 0)``, t > 0, with segments ``a``-``b``.

    Half-open rule in y so that a ray through a shared vertex counts it once.
    """
    px = points[:, 0][:, None]
    py = points[:, 1][:, None]
    ax, ay = a[None, :, 0], a[None, :, 1]
    bx, by = b[None, :, 0], b[None, :, 1]
    straddle = (ay > py) != (by > py)
    dy = np.where(by != ay, by - ay, 1.0)
    # Only the straddling pairs count (for them |py - ay| <= |dy|); the others may
    # overflow to inf harmlessly.
    with np.errstate(over="ignore", invalid="ignore"):
        x_cross = ax + (py - ay) * (bx - ax) / dy
    hits = straddle & (x_cross > px)
    return np.asarray(np.count_nonzero(hits, axis=1) % 2 == 1)


@dataclass(frozen=True, eq=False)
class BoundingRegion:
    """A closed planar region bounded by a polygonal chain and one circular arc.

    The boundary is the chain ``vertices[0] -> ... -> vertices[-1]`` followed by ``arc``,
    whose two end points are ``vertices[-1]`` and ``vertices[0]`` (in either order). With
    ``arc`` ``None`` the region is the closed polygon of ``vertices``; two vertices give a
    degenerate region, the segment itself (the bound of a straight line, alpha = 0).
    Regions compare by identity (their vertices are an array).

    Parameters
    ----------
    vertices
        ``(K, 2)`` chain [m], K >= 2.
    arc
        The closing arc, or ``None``.
    """

    vertices: FloatArray
    arc: Arc | None
    _edges: tuple[FloatArray, FloatArray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 2:
            raise ValueError(f"BoundingRegion needs a (K>=2, 2) vertex chain, got {v.shape}")
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        if self.arc is None:
            a = v
            b = np.roll(v, -1, axis=0)
        else:
            arc = self.arc
            # Scalar arithmetic: a handful of numbers, checked against a tolerance.
            e0 = (arc.cx + arc.radius * math.cos(arc.start),
                  arc.cy + arc.radius * math.sin(arc.start))
            e1 = (arc.cx + arc.radius * math.cos(arc.start + arc.sweep),
                  arc.cy + arc.radius * math.sin(arc.start + arc.sweep))
            (fx, fy), (lx, ly) = v[0].tolist(), v[-1].tolist()
            scale = max(1.0, float(np.max(np.abs(v))))
            gap = min(
                math.hypot(e0[0] - lx, e0[1] - ly) + math.hypot(e1[0] - fx, e1[1] - fy),
                math.hypot(e1[0] - lx, e1[1] - ly) + math.hypot(e0[0] - fx, e0[1] - fy),
            )
            if gap > 1e-9 * scale:
                raise ValueError(
                    f"arc end points {list(e0)}, {list(e1)} do not close the chain "
                    f"[{fx}, {fy}] .. [{lx}, {ly}]"
                )
            a = v[:-1]
            b = v[1:]
        a.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "_edges", (a, b))

    @property
    def edges(self) -> tuple[FloatArray, FloatArray]:
        """Straight boundary edges as ``(a, b)`` arrays of shape ``(E, 2)`` [m]."""
        return self._edges

    def boundary_distance(self, points: ArrayLike) -> FloatArray:
        """Distance from ``points`` ``(N, 2)`` to the region's boundary [m], shape ``(N,)``."""
        p = _as_points(points)
        a, b = self._edges
        dist = np.min(point_segment_distance(p[:, None, :], a[None], b[None]), axis=1)
        if self.arc is not None:
            dist = np.minimum(dist, point_arc_distance(p, self.arc))
        return np.asarray(dist)

    def contains(self, points: ArrayLike, tol: float = 0.0) -> NDArray[np.bool_]:
        """Whether ``points`` ``(N, 2)`` lie in the closed region.

        Interior points by ray crossing; the boundary counts when within ``tol`` [m].
        The crossing parity of the whole boundary is the parity of the polygon
        "chain + chord" XOR membership of the circular segment between chord and arc
        (disc intersected with the arc's side of the chord), both of which are exact.
        """
        p = _as_points(points)
        v = self.vertices
        on_boundary = self.boundary_distance(p) <= tol
        if self.arc is None:
            if v.shape[0] < 3:
                return np.asarray(on_boundary)
            a, b = self._edges
            return np.asarray(_crossing_parity(p, a, b) | on_boundary)
        # Polygon closed by the chord vertices[-1] -> vertices[0].
        closed = np.vstack([v, v[:1]])
        in_poly = _crossing_parity(p, closed[:-1], closed[1:])
        arc = self.arc
        centre = np.array([arc.cx, arc.cy])
        c0, c1 = v[-1], v[0]
        chord = c1 - c0
        mid = arc.point_at(arc.start + 0.5 * arc.sweep)
        side_mid = chord[0] * (mid[1] - c0[1]) - chord[1] * (mid[0] - c0[0])
        side = chord[0] * (p[:, 1] - c0[1]) - chord[1] * (p[:, 0] - c0[0])
        in_disc = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) <= arc.radius
        in_seg = in_disc & (side * math.copysign(1.0, side_mid) >= 0.0)
        # A point exactly on the chord is outside the region (the chord lies in the
        # closed circular segment); decide it directly so the two parities cannot disagree.
        on_chord = (side == 0.0) & (point_segment_distance(p, c0, c1) == 0.0)
        inside = (in_poly ^ in_seg) & ~on_chord
        return np.asarray(inside | on_boundary)

    def distance_to_segments(self, a: ArrayLike, b: ArrayLike) -> FloatArray:
        """Exact distance from the region to segments ``a``-``b`` ``(N, 2)`` [m], shape ``(N,)``.

        Zero where a segment meets the boundary or lies inside the region; otherwise the
        minimum distance between the segment and the boundary (a segment that does not
        cross the boundary is entirely inside or entirely outside).
        """
        a_ = _as_points(a)
        b_ = _as_points(b)
        if a_.shape != b_.shape:
            raise ValueError(f"segment end arrays differ in shape: {a_.shape} vs {b_.shape}")
        ea, eb = self._edges
        dist = np.min(
            segment_segment_distance(a_[:, None, :], b_[:, None, :], ea[None], eb[None]), axis=1
        )
        if self.arc is not None:
            dist = np.minimum(dist, arc_segment_distance(self.arc, a_, b_))
        inside = self.contains(a_)
        return np.asarray(np.where(inside, 0.0, dist))

    def is_clear(self, a: ArrayLike, b: ArrayLike, clearance: float) -> bool:
        """Whether every point of the region is at least ``clearance`` [m] from every segment.

        The answer of ``all(distance_to_segments(a, b) >= clearance)``, decided segment by
        segment with early exits (:func:`planner.curves.kernels.region_clear`): the region's
        vertices against the segment, its end points against the straight edges, the arc,
        proper crossings of the edges, and last whether it lies inside (its first end
        point, by crossing parity). A point on the boundary needs no containment test: its
        distance to the boundary, zero, already fails any positive ``clearance``.
        """
        a_ = _as_points(a)
        b_ = _as_points(b)
        if a_.shape != b_.shape:
            raise ValueError(f"segment end arrays differ in shape: {a_.shape} vs {b_.shape}")
        arc = self.arc
        if arc is None:
            return bool(region_clear(self.vertices, False, 0.0, 0.0, 0.0, 0.0, 0.0, a_, b_,
                                     float(clearance)))
        return bool(region_clear(self.vertices, True, arc.cx, arc.cy, arc.radius, arc.start,
                                 arc.sweep, a_, b_, float(clearance)))

    def _interior(self, p: FloatArray) -> NDArray[np.bool_]:
        """:meth:`contains` with ``tol = 0`` except for points on the boundary (callers rule
        those out first)."""
        v = self.vertices
        if self.arc is None:
            if v.shape[0] < 3:
                return np.zeros(p.shape[0], dtype=bool)
            a, b = self._edges
            return _crossing_parity(p, a, b)
        closed = np.vstack([v, v[:1]])
        in_poly = _crossing_parity(p, closed[:-1], closed[1:])
        arc = self.arc
        c0, c1 = v[-1], v[0]
        chord = c1 - c0
        mid = arc.point_at(arc.start + 0.5 * arc.sweep)
        side_mid = chord[0] * (mid[1] - c0[1]) - chord[1] * (mid[0] - c0[0])
        side = chord[0] * (p[:, 1] - c0[1]) - chord[1] * (p[:, 0] - c0[0])
        in_disc = np.hypot(p[:, 0] - arc.cx, p[:, 1] - arc.cy) <= arc.radius
        in_seg = in_disc & (side * math.copysign(1.0, side_mid) >= 0.0)
        on_chord = (side == 0.0) & (point_segment_distance(p, c0, c1) == 0.0)
        return np.asarray((in_poly ^ in_seg) & ~on_chord)


def _frame(spiral: CubicSpiral, start: Pose) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """``p1``, ``p2``, the unit heading at ``p1`` and the turn sign of a placed spiral."""
    end = spiral.end(start)
    p1 = np.array([start.x, start.y])
    p2 = np.array([end.x, end.y])
    return p1, p2, start.heading(), math.copysign(1.0, spiral.alpha)


def _inscribing_arc(spiral: CubicSpiral, start: Pose) -> Arc:
    sign = math.copysign(1.0, spiral.alpha)
    r = spiral.radius
    cx = start.x - sign * r * math.sin(start.theta)
    cy = start.y + sign * r * math.cos(start.theta)
    return Arc(cx, cy, r, start.theta - sign * 0.5 * math.pi, spiral.alpha)


def _closed(chain: FloatArray, spiral: CubicSpiral, start: Pose) -> BoundingRegion:
    """The chain closed by the inscribing arc, or by the chord for a nearly straight spiral."""
    if abs(spiral.alpha) < _ARC_MIN_DEFLECTION:
        return BoundingRegion(chain, None)
    return BoundingRegion(chain, _inscribing_arc(spiral, start))


def _straight(spiral: CubicSpiral, start: Pose) -> BoundingRegion:
    p1, p2, _, _ = _frame(spiral, start)
    return BoundingRegion(np.vstack([p1, p2]), None)


def br1(spiral: CubicSpiral, start: Pose) -> BoundingRegion:
    """BR1 of the spiral placed at ``start`` (proposition 4.9), ``|alpha| < 180 deg``.

    Chain ``p1 -> T -> p2`` (``T`` where the two tangent lines meet, at distance
    ``(d/2) / cos(|alpha|/2)`` from either end) closed by the inscribing arc. A straight
    spiral (alpha = 0) gives the segment ``p1 p2``.
    """
    a = abs(spiral.alpha)
    if a >= math.pi:
        raise ValueError(
            f"BR1 needs |alpha| < 180 deg, got {math.degrees(spiral.alpha):.6g} deg; use br2"
        )
    if a == 0.0:
        return _straight(spiral, start)
    p1, p2, u1, _ = _frame(spiral, start)
    t = 0.5 * spiral.d / math.cos(0.5 * a)
    corner = p1 + t * u1
    return _closed(np.vstack([p1, corner, p2]), spiral, start)


def br2(spiral: CubicSpiral, start: Pose) -> BoundingRegion:
    """BR2 of the spiral placed at ``start`` (proposition 4.10), ``|alpha| <= 280 deg``.

    Chain ``p1 -> Q1 -> Q2 -> p2`` closed by the inscribing arc: ``Q1 = p1 + t u1`` and
    ``Q2 = p2 - t u2`` with ``t = h / sin(|alpha|/2)``, the points where the tangents at
    ``p1`` (forward) and ``p2`` (backward) meet the cap line at height ``h`` (4.18). For
    ``|alpha| < 180 deg`` this is BR1 cut by the cap (``t`` never exceeds the distance to
    ``T``; if rounding made it, the region falls back to BR1). A straight spiral gives the
    segment ``p1 p2``.
    """
    a = abs(spiral.alpha)
    if math.sin(0.5 * a) == 0.0:
        # alpha = 0, or so small (subnormal) that its half-sine rounds to 0: a straight bound.
        return _straight(spiral, start)
    t = spiral.height / math.sin(0.5 * a)
    if a < math.pi:
        t_corner = 0.5 * spiral.d / math.cos(0.5 * a)
        if t >= t_corner:
            return br1(spiral, start)
    # Plain float arithmetic (the same operations as on arrays, fewer calls).
    end = spiral.end(start)
    c1, s1 = math.cos(start.theta), math.sin(start.theta)
    c2, s2 = math.cos(end.theta), math.sin(end.theta)
    chain = np.array([[start.x, start.y], [start.x + t * c1, start.y + t * s1],
                      [end.x - t * c2, end.y - t * s2], [end.x, end.y]])
    return _closed(chain, spiral, start)


def half_region(spiral: CubicSpiral, start: Pose, first: bool) -> BoundingRegion:
    """A region holding one half of ``spiral`` (our bound for a half-spiral segment).

    ``start`` is where the half starts: the spiral's start for the ``first`` half, its
    middle for the second. The half turns one way by ``|alpha| / 2 <= 140 deg``, so it
    is convex and lies in the triangle of its chord and its two end tangents. Those
    tangents are BR2's: the one at the middle is BR2's cap line, which the tangent at the
    spiral's end (start) meets at BR2's vertex ``Q2`` (``Q1``), ``t = h / sin(|alpha|/2)``
    from that end (proposition 4.10), so the triangle lies inside BR2.
    """
    a = abs(spiral.alpha)
    if not math.sin(0.5 * a) > 0.0:
        raise ValueError(f"a half-spiral needs a non-zero deflection, got {spiral.alpha!r}")
    t = spiral.height / math.sin(0.5 * a)
    h = math.copysign(spiral.height, spiral.alpha)
    if first:
        p1 = start
        mid = start.compose(spiral.middle_local())
        corner = (p1.x + t * math.cos(p1.theta), p1.y + t * math.sin(p1.theta))
        chain = [[p1.x, p1.y], list(corner), [mid.x, mid.y]]
    else:
        mid = start
        # The end seen from the middle: half the chord along it, h back to the inside.
        end = mid.compose(Pose(0.5 * spiral.d, h, 0.5 * spiral.alpha))
        corner = (end.x - t * math.cos(end.theta), end.y - t * math.sin(end.theta))
        chain = [[mid.x, mid.y], list(corner), [end.x, end.y]]
    return BoundingRegion(np.array(chain, dtype=float), None)


def sequence_region(spirals: Sequence[CubicSpiral], start: Pose) -> list[BoundingRegion]:
    """BR2 of each spiral of a sequence driven from ``start``; their union bounds the sequence.

    BR2 is used because it lies inside BR1 and exists for every deflection up to 280 deg.
    """
    return [br2(sp, pose) for sp, pose in zip(spirals, chain_starts(spirals, start), strict=True)]


__all__ = ["BoundingRegion", "br1", "br2", "half_region", "sequence_region"]
