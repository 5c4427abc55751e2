"""The kinematically constrained visibility net (thesis III.B and V.B).

Global layer (III.B, Procedure Build Visibility Net 2 of V.B.2, with the kappa_dot_max
modifications of V.B.3), then the smoothing technique of V.B.4, expressed in the spine-net
types so that :meth:`planner.roadmap.SmoothNet.assemble`, the net file, the query planner
and the validator work unchanged.

Circular vertices
-----------------
The convolution diagram C grows every wall by ``r0``; its circular vertices are the arcs of
radius ``r0`` about the corners that are convex as seen from free space (obstacle corners,
reflex corners of the outer wall): a free-space ring (free space on its left) turns right
there. Build Visibility Net 2 circumscribes each of them *at its tip* (the point ``r0``
from the corner along the outward bisector ``u``) by a circle of radius
``r_min = max(3 / (2 kappa_max), r0)`` (V.B.3's first line): centre ``corner + (r0 -
r_min) u``. V.B.3 then replaces it by the concentric circle of radius
``r_beta = r_min / cos(beta / 2)`` (5.1), ``beta`` being the deflection at which the
``r_min`` circle becomes kappa_dot_max-admissible (4.17 with the ``r_min`` of V.B.3:
``sqrt(3 / (2 kappa_dot_max)) F3(beta) = r_min``). All circles of the net are these
``r_beta`` circles, so they all have one radius.

Tangent edges
-------------
Between two circles there are at most four common tangents (two outer ones, two inner ones
when the circles are apart by more than ``2 r_beta``), each driven in two directions: the
eight directed tangent edges of III.B.3. Every common tangent segment between its two
contact points is one :class:`~planner.spinenet.Spine` of kind ``TANGENT`` (forward = from
the circle ``circle_a`` to ``circle_b``). It is kept when

- both contacts lie outside the C-obstacles (at least ``r0`` from every wall and in free
  space): the contacts "inside a C-obstacle" are the invisible ones of III.B's footnote;
- the segment keeps ``r0`` from every wall. This is the visibility test of Build
  Visibility Net 2 step 2: against the *original* diagram C (walls grown by ``r0``), not
  against the ``r_beta`` circles, so a robot passes a corner straight where it can
  (figure 5.1(a)) instead of being pushed round the corner's circle.

Turns and their smoothing (V.B.4)
---------------------------------
Two directed tangent contacts on one circle with the same orientation (counter-clockwise:
circle on the left of the travel direction; clockwise: on the right) make a turn: arrive on
one tangent edge, go round the circle, leave on the other. Its deflection ``alpha`` is the
angle swept round the circle, signed (positive counter-clockwise). Turns of ``|alpha| >=
180 deg`` are not generated: the spine-net types keep turns below 180 deg (BR1 is
undefined above; V.D.2 removes them too), and going more than half-way round a corner's
circle sweeps through its C-obstacle. Each turn is a :class:`~planner.spinenet.Turn`
whose junction is the crossing ``T`` of the two tangent lines (beyond the end of the
incoming edge and before the start of the outgoing one; the roadmap uses junctions only to
name turns); ``lg_in`` / ``lg_out`` are the distances from the edges' far ends to ``T``.

- ``|alpha| >= beta``: the cubic spiral circumscribing the ``r_beta`` circle at the two
  contacts (proposition 4.2). Its BR1 (``|alpha| < 180 deg``) is tested, then BR2. When
  BR2 meets a wall, the collision points are projected onto the circle: for each wall
  within ``r0`` of BR2 the point of the circle nearest to it, i.e. the radial projection of
  the wall's point nearest to the centre. The sub-spirals run between the contacts and
  those points (proposition 4.11, unequal deflections); if one of them deflects less than
  ``beta`` the turn fails, otherwise the union of their BR2 is tested.
- ``|alpha| < beta``: the spiral of the same deflection whose chord is ``d_beta``, the
  chord of the ``beta`` spiral on the ``r_beta`` circle, ``d_beta = 2 r_beta sin(beta/2)``
  (figure 5.4(b)): another circle tangent to both edges, of radius ``d_beta / (2
  sin(|alpha|/2))``. It meets kappa_dot_max (4.12: ``sqrt(alpha) D(alpha)`` does not
  decrease below 109 deg, checked with :meth:`CubicSpiral.meets` anyway) and kappa_max (its
  circle is larger than ``r_min``). This is why V.B.3 grows ``r_min`` to ``r_beta``: the
  distance from the centre to this chord is ``r_min (1 - sin(beta/2) sin(alpha/2)) /
  (cos(beta/2) cos(alpha/2)) >= r_min`` (equality at ``alpha = beta``, figure 5.4(a)), so
  the spiral, which lies between its chord and ``T``, never enters the ``r_min`` circle.
  The spiral starts ``ext = (R - r_beta) tan(|alpha|/2)`` before the incoming contact and
  ends ``ext`` after the outgoing one, on the tangent edges; BR1 then BR2 are tested
  (a sub-spiral of a turn below beta would deflect below beta: no sub-spirals).

What cannot be smoothed is removed with a :class:`VisibilityRemovalReason`.

Two beta-chords that collide (figures 5.5 and 5.6, our reading)
---------------------------------------------------------------
On a tangent edge ``e`` from circle ``A`` to circle ``B`` a turn below beta at ``A`` ends
``ext_A`` after the start of ``e`` and a turn below beta at ``B`` starts ``ext_B`` before
its end. When ``ext_A + ext_B > |e|`` the two beta-chords overlap (figure 5.5): the robot
cannot finish one spiral before starting the next, although a path clearly exists. Figure
5.6 "creates a third r_beta circle further down the road": we translate ``B``'s circle
along ``e``'s direction by ``delta = max ext_A + d_beta / 2 - |e|`` (plus a millimetre), so
that the edge ``e' = A -> B'`` lies on the same line (a translation along a tangent line
keeps the circle tangent to it) and is long enough for any turn at ``A`` and any turn below
beta at ``B'`` (whose ``ext`` never exceeds ``d_beta / 2``). ``B'`` is an extra circle
reached only along ``e'``: the turns at ``A`` onto ``e'`` are those onto ``e``, and the
turns at ``B'`` are recomputed from ``e'`` onto ``B'``'s own tangent edges to the other
circles (visibility checked as above); at the far circles those edges join the net. The
conflicting vertices of ``B`` stay in the net (they are still reachable from the turns at
``A`` at or above beta); the walk through them that cannot exist is replaced by the one
through ``B'``. Extra circles are made for the ordinary edges only (one level).

End portions use the net's straight edges as spines (VI.A, first note), which the thesis
calls less satisfactory on this net (a merge into a circular vertex would suit it better):
there are many more, shorter edges to merge into, so each query weighs many more
candidates (``tests/planner/test_visibility.py`` measures it).

Lengths [m], angles [rad].
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from planner.config import RobotConfig, load_config
from planner.geometry import FloatArray, Point, Pose, segment_segment_distance
from planner.limits import Limits
from planner.roadmap import Removal, SmoothedTurn, SmoothNet, finish_net
from planner.smoothing import arc_segment_distances
from planner.spinenet import DirectedSpine, Junction, Spine, SpineKind, SpineNet, Turn
from planner.spiral import (
    CubicSpiral,
    D,
    H,
    beta_of_radius,
    chain_starts,
    subspiral_sequence,
)
from planner.world import World

IntArray = NDArray[np.intp]

METHOD = "visibility"
"""The method name recorded in the spine net and the net file."""

_TWO_PI = 2.0 * math.pi
_MIN_DEFLECTION = 1e-4
"""Turns below this deflection [rad] are straight passes, not turns (their d_beta circle
would have a radius of ``d_beta / alpha``, beyond 10 km)."""
_MAX_DEFLECTION = math.pi * (1.0 - 1e-9)
"""Largest deflection of a generated turn [rad] (module docstring)."""
_MIN_EDGE = 1e-6
"""Shortest tangent edge kept [m]."""
_EXTRA_MARGIN = 1e-3
"""Room left between two beta-chords on an extra circle's edge [m]."""
_MERGE_ANGLE = 1e-6
"""Projected collision points closer than this on the circle [rad] are one point."""


ArrayLikeFloat = float | FloatArray


class VisibilityRemovalReason(enum.Enum):
    """Why a turn of the visibility net could not be smoothed (V.B.4)."""

    BETA_CHORD_TOO_LONG = "beta_chord_too_long"
    """The d_beta spiral of a turn below beta needs more of a tangent edge than it has."""
    LIMITS = "limits"
    """The spiral breaks kappa_max or kappa_dot_max (beta above 109 deg, see 4.12)."""
    SUBSPIRAL_BELOW_BETA = "subspiral_below_beta"
    """A sub-spiral between the projected collision points deflects less than beta."""
    BOUNDING_REGIONS_COLLIDE = "bounding_regions_collide"
    """BR1, BR2 and the sub-spirals' union all come within r0 of a wall."""


@dataclass(frozen=True)
class VisibilityGeometry:
    """The radii and angles of V.B.2 and V.B.3.

    Attributes
    ----------
    r0
        Planning radius of the robot [m].
    r_min
        ``max(3 / (2 kappa_max), r0)`` [m]: the circle circumscribing a circular vertex.
    beta
        Deflection at which the ``r_min`` circle is kappa_dot_max-admissible (4.17) [rad].
    r_beta
        ``r_min / cos(beta / 2)`` (5.1) [m]: the radius of every circle of the net.
    d_beta
        ``2 r_beta sin(beta / 2)`` [m]: chord of the beta spiral on the ``r_beta`` circle.
    """

    r0: float
    r_min: float
    beta: float
    r_beta: float
    d_beta: float

    @property
    def delta_r(self) -> float:
        """``r_beta - r_min`` (5.2, read with the sign that makes it a bumper) [m]."""
        return self.r_beta - self.r_min

    def extension(self, alpha: ArrayLikeFloat) -> FloatArray:
        """How far a turn's spiral reaches beyond its contacts along each edge [m].

        ``(R - r_beta) tan(|alpha|/2)`` with ``R = d_beta / (2 sin(|alpha|/2))`` below beta,
        0 at and above beta. Never more than ``d_beta / 2``.
        """
        a = np.abs(np.asarray(alpha, dtype=float))
        half = 0.5 * np.where(a > 0.0, a, 1.0)
        ext = 0.5 * self.d_beta / np.cos(half) - self.r_beta * np.tan(half)
        return np.asarray(np.where(a < self.beta, np.maximum(ext, 0.0), 0.0))


def visibility_geometry(limits: Limits) -> VisibilityGeometry:
    """``r_min``, ``beta``, ``r_beta`` and ``d_beta`` of a robot (V.B.3).

    Raises
    ------
    ValueError
        If ``beta >= 180 deg``: the ``r_beta`` circle of 5.1 does not exist.
    """
    r_min = max(1.5 / limits.kappa_max, limits.r0)
    beta = beta_of_radius(r_min, limits.kappa_dot_max)
    if beta >= math.pi * (1.0 - 1e-9):
        raise ValueError(
            f"beta = {math.degrees(beta):.4g} deg >= 180 deg: no r_beta circle (5.1) for "
            f"kappa_max = {limits.kappa_max:g} 1/m, kappa_dot_max = {limits.kappa_dot_max:g}"
            " 1/m^2"
        )
    r_beta = r_min / math.cos(0.5 * beta)
    return VisibilityGeometry(limits.r0, r_min, beta, r_beta, 2.0 * r_beta * math.sin(0.5 * beta))


@dataclass(frozen=True)
class CircularVertex:
    """A circle of the net: an ``r_beta`` circle about a corner, or an extra circle.

    Attributes
    ----------
    index
        Position in :attr:`VisibilityNet.circles`.
    centre
        Centre [m].
    radius
        Radius [m] (``r_beta``).
    corner
        The obstacle corner the circle stands for [m].
    outward
        Heading of the corner's outward bisector [rad].
    replaces
        For an extra circle (figure 5.6), the circle it stands in for; -1 otherwise.
    road
        For an extra circle, the spine it is reached along; -1 otherwise.
    """

    index: int
    centre: Point
    radius: float
    corner: Point
    outward: float
    replaces: int = -1
    road: int = -1


@dataclass(frozen=True)
class TangentEdge:
    """A common tangent segment between two circles: one spine of the net.

    Attributes
    ----------
    spine
        Index of the spine (from the contact on ``circle_a`` to the one on ``circle_b``).
    circle_a, circle_b
        The two circles.
    side_a, side_b
        Orientation of the forward direction about each circle: +1 counter-clockwise
        (circle on the left), -1 clockwise. The backward direction has the opposite ones.
    extra
        The extra circle this edge was made for, -1 for an ordinary edge.
    """

    spine: int
    circle_a: int
    circle_b: int
    side_a: int
    side_b: int
    extra: int = -1


@dataclass(frozen=True)
class VisibilityNet:
    """The global layer's visibility net: circles, tangent edges and turns.

    Attributes
    ----------
    spine_net
        The net in spine-net types (``method == "visibility"``).
    circles
        The circles, ordinary ones first, then the extra circles.
    edges
        One per spine, in spine order.
    turn_circle
        Per turn, the circle it goes round.
    geometry
        Radii and angles.
    """

    spine_net: SpineNet
    circles: tuple[CircularVertex, ...]
    edges: tuple[TangentEdge, ...]
    turn_circle: IntArray
    geometry: VisibilityGeometry


# ---------------------------------------------------------------------------- circles


def circular_vertices(world: World, geometry: VisibilityGeometry) -> list[CircularVertex]:
    """The ``r_beta`` circle of every corner convex as seen from free space (V.B.2-3)."""
    out: list[CircularVertex] = []
    shift = geometry.r0 - geometry.r_min
    for ring in world.map_data.free_rings():
        pts = np.asarray(ring, dtype=float)
        prev = np.roll(pts, 1, axis=0)
        nxt = np.roll(pts, -1, axis=0)
        d_in = pts - prev
        d_out = nxt - pts
        d_in /= np.hypot(d_in[:, 0], d_in[:, 1])[:, None]
        d_out /= np.hypot(d_out[:, 0], d_out[:, 1])[:, None]
        cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
        # Free space on the left: a right turn of the ring is a convex obstacle corner.
        for i in np.flatnonzero(cross < -1e-12).tolist():
            u = d_in[i] - d_out[i]
            u /= math.hypot(float(u[0]), float(u[1]))
            cx = float(pts[i, 0] + shift * u[0])
            cy = float(pts[i, 1] + shift * u[1])
            out.append(
                CircularVertex(
                    len(out), Point(cx, cy), geometry.r_beta,
                    Point(float(pts[i, 0]), float(pts[i, 1])),
                    math.atan2(float(u[1]), float(u[0])),
                )
            )
    return out


# ---------------------------------------------------------------------------- tangents


@dataclass(frozen=True)
class _Tangents:
    """Candidate common tangent segments, one row each."""

    ca: IntArray
    cb: IntArray
    a: FloatArray  # (N, 2) contact on circle ca
    b: FloatArray  # (N, 2) contact on circle cb
    side_a: IntArray
    side_b: IntArray

    def take(self, keep: NDArray[np.bool_] | IntArray) -> _Tangents:
        return _Tangents(self.ca[keep], self.cb[keep], self.a[keep], self.b[keep],
                         self.side_a[keep], self.side_b[keep])


def _common_tangents(centres: FloatArray, ia: IntArray, ib: IntArray, rho: float) -> _Tangents:
    """The four common tangents of equal circles ``ia[k]``, ``ib[k]`` (radius ``rho``)."""
    pa, pb = centres[ia], centres[ib]
    dv = pb - pa
    dist = np.hypot(dv[:, 0], dv[:, 1])
    ok = dist > _MIN_EDGE
    ia, ib, pa, pb, dv, dist = ia[ok], ib[ok], pa[ok], pb[ok], dv[ok], dist[ok]
    w = dv / dist[:, None]
    n = np.stack([-w[:, 1], w[:, 0]], axis=1)
    parts: list[_Tangents] = []
    for s in (1.0, -1.0):
        # Outer tangent on the side s n: the centres lie on the other side of the travel
        # direction w, i.e. clockwise for s = +1.
        off = s * rho * n
        side = np.full(ia.shape, -int(s), dtype=np.intp)
        parts.append(_Tangents(ia, ib, pa + off, pb + off, side, side))
    inner = dist > 2.0 * rho * (1.0 + 1e-12)
    if bool(np.any(inner)):
        ja, jb, qa, qb = ia[inner], ib[inner], pa[inner], pb[inner]
        wi, ni, di = w[inner], n[inner], dist[inner]
        c = 2.0 * rho / di
        s_perp = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        for sigma in (1.0, -1.0):
            m = c[:, None] * wi + (sigma * s_perp)[:, None] * ni
            a = qa + rho * m
            b = qb - rho * m
            t = b - a
            left = np.stack([-t[:, 1], t[:, 0]], axis=1)
            # Circle a lies on the -m side of the line, circle b on the +m side.
            on_left_a = np.einsum("ij,ij->i", left, -m) > 0.0
            side_a = np.where(on_left_a, 1, -1).astype(np.intp)
            parts.append(_Tangents(ja, jb, a, b, side_a, -side_a))
    return _Tangents(
        np.concatenate([p.ca for p in parts]), np.concatenate([p.cb for p in parts]),
        np.concatenate([p.a for p in parts]), np.concatenate([p.b for p in parts]),
        np.concatenate([p.side_a for p in parts]), np.concatenate([p.side_b for p in parts]),
    )


class _Clearance:
    """Exact ``r0`` tests of points and segments against the walls (one R-tree)."""

    def __init__(self, world: World, r0: float) -> None:
        self.world = world
        self.r0 = r0
        walls = world.walls
        self.tree: shapely.STRtree | None = None
        if len(walls):
            self.tree = shapely.STRtree(shapely.linestrings(np.stack([walls.a, walls.b], axis=1)))

    def pairs(self, points: FloatArray, reach: FloatArray) -> tuple[IntArray, IntArray]:
        """``(point, wall)`` index pairs with the wall within ``reach[point]`` [m]."""
        if self.tree is None or points.shape[0] == 0:
            z = np.zeros(0, dtype=np.intp)
            return z, z
        hits = self.tree.query(shapely.points(points), predicate="dwithin", distance=reach)
        return np.asarray(hits[0], dtype=np.intp), np.asarray(hits[1], dtype=np.intp)

    def points(self, p: FloatArray) -> NDArray[np.bool_]:
        """Whether each point is in free space and at least ``r0`` from every wall."""
        if p.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        return np.asarray(self.world.is_clear(p, self.r0))

    def segments(self, a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
        """Whether each segment keeps ``r0`` from every wall (end points are not tested)."""
        n = a.shape[0]
        if n == 0 or self.tree is None:
            return np.ones(n, dtype=bool)
        ok = self._rays(a, b)
        idx = np.flatnonzero(ok)
        ok[idx] = self._exact(a[idx], b[idx])
        return ok

    def _rays(self, a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
        """Quick rejection: a wall crosses the segment or one of its two offsets by ``r0``.

        A wall crossing the segment is at distance 0; one crossing the parallel segment
        offset by ``r0`` is at distance at most ``r0``. The offsets start in free space:
        their origins are ``r0`` from the contact, which keeps ``r0`` from every wall.
        """
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        u = d / length[:, None]
        n = np.stack([-u[:, 1], u[:, 0]], axis=1)
        ang = np.arctan2(u[:, 1], u[:, 0])
        ok = np.ones(a.shape[0], dtype=bool)
        for off in (0.0, self.r0 * (1.0 - 1e-9), -self.r0 * (1.0 - 1e-9)):
            idx = np.flatnonzero(ok)
            if idx.size == 0:
                break
            hits = self.world.ray_cast(a[idx] + off * n[idx], ang[idx],
                                       float(np.max(length[idx])) + 1e-9)
            ok[idx[hits.hit & (hits.distance < length[idx])]] = False
        return ok

    def _exact(self, a: FloatArray, b: FloatArray) -> NDArray[np.bool_]:
        """Exact test: every wall at least ``r0`` from each segment."""
        n = a.shape[0]
        if n == 0 or self.tree is None:
            return np.ones(n, dtype=bool)
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        seg, wall = self.tree.query(lines, predicate="dwithin", distance=self.r0)
        if seg.size == 0:
            return np.ones(n, dtype=bool)
        w = self.world.walls
        d = segment_segment_distance(a[seg], b[seg], w.a[wall], w.b[wall])
        blocked = np.zeros(n, dtype=bool)
        blocked[seg[d < self.r0]] = True
        return ~blocked


def _visible_tangents(cand: _Tangents, clear: _Clearance) -> _Tangents:
    """The candidates whose contacts lie outside the C-obstacles and which keep r0."""
    length = np.hypot(*(cand.b - cand.a).T)
    cand = cand.take(length > _MIN_EDGE)
    ok = clear.points(cand.a) & clear.points(cand.b)
    cand = cand.take(ok)
    return cand.take(clear.segments(cand.a, cand.b))


# ---------------------------------------------------------------------------- turns


@dataclass
class _Builder:
    """The tangent edges (future spines) while the net is being built."""

    a: list[FloatArray]
    b: list[FloatArray]
    ca: list[IntArray]
    cb: list[IntArray]
    side_a: list[IntArray]
    side_b: list[IntArray]
    extra: list[IntArray]

    @classmethod
    def empty(cls) -> _Builder:
        return cls([], [], [], [], [], [], [])

    def add(self, t: _Tangents, extra: int = -1) -> IntArray:
        first = self.count()
        self.a.append(t.a)
        self.b.append(t.b)
        self.ca.append(t.ca)
        self.cb.append(t.cb)
        self.side_a.append(t.side_a)
        self.side_b.append(t.side_b)
        self.extra.append(np.full(t.ca.shape, extra, dtype=np.intp))
        return np.arange(first, self.count(), dtype=np.intp)

    def count(self) -> int:
        return int(sum(x.shape[0] for x in self.ca))

    def arrays(self) -> dict[str, NDArray[np.generic]]:
        def cat(xs: list[NDArray[np.generic]], shape: tuple[int, ...]) -> NDArray[np.generic]:
            return np.concatenate(xs) if xs else np.zeros(shape)

        return {
            "a": cat(list(self.a), (0, 2)), "b": cat(list(self.b), (0, 2)),
            "ca": cat(list(self.ca), (0,)).astype(np.intp),
            "cb": cat(list(self.cb), (0,)).astype(np.intp),
            "side_a": cat(list(self.side_a), (0,)).astype(np.intp),
            "side_b": cat(list(self.side_b), (0,)).astype(np.intp),
            "extra": cat(list(self.extra), (0,)).astype(np.intp),
        }


@dataclass(frozen=True)
class _TurnRows:
    """Counter-clockwise turns (their clockwise twins are implied), one row each."""

    circle: IntArray
    s_in: IntArray
    f_in: NDArray[np.bool_]
    s_out: IntArray
    f_out: NDArray[np.bool_]
    alpha: FloatArray  # > 0


@dataclass(frozen=True)
class _Ends:
    """Directed spines as rows: ``2 * spine + (0 forward | 1 backward)``."""

    spine: IntArray
    forward: NDArray[np.bool_]
    start_circle: IntArray
    start_side: IntArray
    start_point: FloatArray
    end_circle: IntArray
    end_side: IntArray
    end_point: FloatArray
    extra: IntArray

    @classmethod
    def of(cls, arr: dict[str, NDArray[np.generic]]) -> _Ends:
        n = arr["ca"].shape[0]
        spine = np.repeat(np.arange(n, dtype=np.intp), 2)
        forward = np.tile(np.array([True, False]), n)
        a, b = np.asarray(arr["a"], float), np.asarray(arr["b"], float)
        ca, cb = np.asarray(arr["ca"], np.intp), np.asarray(arr["cb"], np.intp)
        sa, sb = np.asarray(arr["side_a"], np.intp), np.asarray(arr["side_b"], np.intp)
        f = forward
        return cls(
            spine=spine,
            forward=forward,
            start_circle=np.where(f, ca[spine], cb[spine]),
            start_side=np.where(f, sa[spine], -sb[spine]),
            start_point=np.where(f[:, None], a[spine], b[spine]),
            end_circle=np.where(f, cb[spine], ca[spine]),
            end_side=np.where(f, sb[spine], -sa[spine]),
            end_point=np.where(f[:, None], b[spine], a[spine]),
            extra=np.asarray(arr["extra"], np.intp)[spine],
        )


def _ccw_turns(
    ends: _Ends, centres: FloatArray, road_of: dict[int, int], only_spines: IntArray | None
) -> _TurnRows:
    """Every counter-clockwise turn below 180 deg allowed by the extra circles' rules.

    At an ordinary circle a turn joins two edges of which at most one belongs to an extra
    circle; at an extra circle one of the two must be its road. With ``only_spines`` only
    the turns that use one of those spines are returned.
    """
    rows: list[tuple[IntArray, IntArray, IntArray, FloatArray]] = []
    inc = np.flatnonzero(ends.end_side == 1)
    out = np.flatnonzero(ends.start_side == 1)
    inc = inc[np.argsort(ends.end_circle[inc], kind="stable")]
    out = out[np.argsort(ends.start_circle[out], kind="stable")]
    in_c, out_c = ends.end_circle[inc], ends.start_circle[out]
    circles = np.intersect1d(in_c, out_c)
    want: NDArray[np.bool_] | None = None
    if only_spines is not None:
        want = np.zeros(int(ends.spine.max(initial=-1)) + 1, dtype=bool)
        want[only_spines] = True
    for c in circles.tolist():
        i = inc[np.searchsorted(in_c, c, "left") : np.searchsorted(in_c, c, "right")]
        o = out[np.searchsorted(out_c, c, "left") : np.searchsorted(out_c, c, "right")]
        ctr = centres[c]
        ph_i = np.arctan2(*(ends.end_point[i] - ctr)[:, ::-1].T)
        ph_o = np.arctan2(*(ends.start_point[o] - ctr)[:, ::-1].T)
        alpha = np.mod(ph_o[None, :] - ph_i[:, None], _TWO_PI)
        ok = (alpha > _MIN_DEFLECTION) & (alpha < _MAX_DEFLECTION)
        ok &= ends.spine[i][:, None] != ends.spine[o][None, :]
        ex_i, ex_o = ends.extra[i][:, None], ends.extra[o][None, :]
        road = road_of.get(c)
        if road is None:
            ok &= (ex_i < 0) | (ex_o < 0)
        else:
            ok &= (ends.spine[i][:, None] == road) | (ends.spine[o][None, :] == road)
        if want is not None:
            ok &= want[ends.spine[i]][:, None] | want[ends.spine[o]][None, :]
        ki, ko = np.nonzero(ok)
        if ki.size:
            rows.append((np.full(ki.shape, c, dtype=np.intp), i[ki], o[ko], alpha[ki, ko]))
    if not rows:
        z = np.zeros(0, dtype=np.intp)
        return _TurnRows(z, z, np.zeros(0, bool), z, np.zeros(0, bool), np.zeros(0))
    circ = np.concatenate([r[0] for r in rows])
    di = np.concatenate([r[1] for r in rows])
    do = np.concatenate([r[2] for r in rows])
    al = np.concatenate([r[3] for r in rows])
    return _TurnRows(circ, ends.spine[di], ends.forward[di], ends.spine[do], ends.forward[do], al)


def _concat_rows(parts: Sequence[_TurnRows]) -> _TurnRows:
    return _TurnRows(
        np.concatenate([p.circle for p in parts]).astype(np.intp),
        np.concatenate([p.s_in for p in parts]).astype(np.intp),
        np.concatenate([p.f_in for p in parts]).astype(bool),
        np.concatenate([p.s_out for p in parts]).astype(np.intp),
        np.concatenate([p.f_out for p in parts]).astype(bool),
        np.concatenate([p.alpha for p in parts]).astype(float),
    )


def _spine_lengths(arr: dict[str, NDArray[np.generic]]) -> FloatArray:
    a, b = np.asarray(arr["a"], float), np.asarray(arr["b"], float)
    return np.asarray(np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]))


def _extra_circles(
    rows: _TurnRows, arr: dict[str, NDArray[np.generic]], geometry: VisibilityGeometry
) -> list[tuple[int, int, float]]:
    """``(directed spine id, far circle, delta)`` for every edge whose beta-chords collide.

    A counter-clockwise turn and its clockwise twin enter and leave the same edges
    reversed, so both orientations are looked at through the rows.
    """
    length = _spine_lengths(arr)
    ext = geometry.extension(rows.alpha)
    small = rows.alpha < geometry.beta
    # Per directed spine id: the largest extension of a turn below beta that enters it,
    # and the largest of one that leaves it (a turn leaves its incoming spine at its end).
    n_ds = 2 * length.shape[0]
    enter = np.zeros(n_ds)
    leave = np.zeros(n_ds)
    ds_out = 2 * rows.s_out + np.where(rows.f_out, 0, 1)
    ds_in = 2 * rows.s_in + np.where(rows.f_in, 0, 1)
    # The twin enters reversed(incoming) and leaves reversed(outgoing).
    for ids_enter, ids_leave in ((ds_out, ds_in), (ds_in ^ 1, ds_out ^ 1)):
        np.maximum.at(enter, ids_enter[small], ext[small])
        np.maximum.at(leave, ids_leave[small], ext[small])
    lengths_ds = np.repeat(length, 2)
    extra_ds = np.repeat(np.asarray(arr["extra"], np.intp), 2)
    clash = np.flatnonzero((enter > 0.0) & (leave > 0.0) & (enter + leave > lengths_ds)
                           & (extra_ds < 0))
    out = []
    ca, cb = np.asarray(arr["ca"], np.intp), np.asarray(arr["cb"], np.intp)
    for ds in clash.tolist():
        spine, forward = ds // 2, ds % 2 == 0
        far = int(cb[spine] if forward else ca[spine])
        delta = float(enter[ds] + 0.5 * geometry.d_beta - lengths_ds[ds] + _EXTRA_MARGIN)
        out.append((ds, far, delta))
    return out


def visibility_graph(world: World, limits: Limits, *, extra_circles: bool = True) -> VisibilityNet:
    """Build the visibility net of a world (Procedure Build Visibility Net 2, V.B.2-3).

    Parameters
    ----------
    world
        The world.
    limits
        ``r0`` [m], ``kappa_max`` [1/m], ``kappa_dot_max`` [1/m^2].
    extra_circles
        Resolve colliding beta-chords with extra circles (figures 5.5, 5.6).
    """
    geometry = visibility_geometry(limits)
    rho = geometry.r_beta
    circles = circular_vertices(world, geometry)
    centres = np.array([[c.centre.x, c.centre.y] for c in circles], dtype=float).reshape(-1, 2)
    clear = _Clearance(world, limits.r0)
    builder = _Builder.empty()
    n = len(circles)
    if n >= 2:
        ia, ib = np.triu_indices(n, k=1)
        builder.add(_visible_tangents(_common_tangents(centres, ia.astype(np.intp),
                                                       ib.astype(np.intp), rho), clear))
    arr = builder.arrays()
    road_of: dict[int, int] = {}
    rows = _ccw_turns(_Ends.of(arr), centres, road_of, None)
    parts = [rows]
    if extra_circles and rows.alpha.size:
        extras = _extra_circles(rows, arr, geometry)
        new_spines: list[IntArray] = []
        a_all, b_all = np.asarray(arr["a"], float), np.asarray(arr["b"], float)
        for ds, far, delta in extras:
            spine, forward = ds // 2, ds % 2 == 0
            p0 = a_all[spine] if forward else b_all[spine]
            p1 = b_all[spine] if forward else a_all[spine]
            u = (p1 - p0) / math.hypot(*(p1 - p0))
            new_end = p1 + delta * u
            if not (bool(clear.points(new_end[None])[0])
                    and bool(clear.segments(p1[None], new_end[None])[0])):
                continue
            ctr = centres[far] + delta * u
            k = len(circles)
            orig = circles[far]
            road_spine = builder.count()
            circles.append(CircularVertex(k, Point(float(ctr[0]), float(ctr[1])), rho,
                                          orig.corner, orig.outward, far, road_spine))
            centres = np.vstack([centres, ctr[None]])
            # The road: the same line from the start contact, ending on the new circle.
            start_circle = int(arr["ca"][spine] if forward else arr["cb"][spine])
            side_start = int(arr["side_a"][spine] if forward else -arr["side_b"][spine])
            side_end = int(arr["side_b"][spine] if forward else -arr["side_a"][spine])
            road = _Tangents(
                np.array([start_circle], np.intp), np.array([k], np.intp), p0[None].copy(),
                new_end[None], np.array([side_start], np.intp), np.array([side_end], np.intp),
            )
            new_spines.append(builder.add(road, extra=k))
            # Not the circle it stands in for: their common tangent is the road's own line.
            others = np.array(
                [c for c in range(len(circles) - 1) if circles[c].replaces < 0 and c != far],
                dtype=np.intp,
            )
            if others.size:
                cand = _common_tangents(centres, np.full(others.shape, k, np.intp), others, rho)
                new_spines.append(builder.add(_visible_tangents(cand, clear), extra=k))
            road_of[k] = road_spine
        if new_spines:
            arr = builder.arrays()
            parts.append(_ccw_turns(_Ends.of(arr), centres, road_of,
                                    np.concatenate(new_spines)))
    rows = _concat_rows(parts)
    return _assemble_net(arr, rows, circles, geometry)


def _assemble_net(
    arr: dict[str, NDArray[np.generic]],
    rows: _TurnRows,
    circles: list[CircularVertex],
    geometry: VisibilityGeometry,
) -> VisibilityNet:
    """Spines, junctions and turns (each counter-clockwise turn followed by its twin)."""
    a, b = np.asarray(arr["a"], float), np.asarray(arr["b"], float)
    ca, cb = np.asarray(arr["ca"], np.intp), np.asarray(arr["cb"], np.intp)
    sa, sb = np.asarray(arr["side_a"], np.intp), np.asarray(arr["side_b"], np.intp)
    extra = np.asarray(arr["extra"], np.intp)
    spines = tuple(
        Spine(i, Point(float(a[i, 0]), float(a[i, 1])), Point(float(b[i, 0]), float(b[i, 1])),
              SpineKind.TANGENT)
        for i in range(a.shape[0])
    )
    edges = tuple(
        TangentEdge(i, int(ca[i]), int(cb[i]), int(sa[i]), int(sb[i]), int(extra[i]))
        for i in range(a.shape[0])
    )
    length = _spine_lengths(arr)
    heading = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])
    tan_half = np.tan(0.5 * rows.alpha) * geometry.r_beta
    th_in = np.where(rows.f_in, heading[rows.s_in], heading[rows.s_in] + math.pi)
    end_in = np.where(rows.f_in[:, None], b[rows.s_in], a[rows.s_in])
    jx = end_in[:, 0] + tan_half * np.cos(th_in)
    jy = end_in[:, 1] + tan_half * np.sin(th_in)
    lg_in = length[rows.s_in] + tan_half
    lg_out = length[rows.s_out] + tan_half
    t_in = np.where(rows.f_in, lg_in, length[rows.s_in] - lg_in)
    t_out = np.where(rows.f_out, -tan_half, length[rows.s_out] + tan_half)
    junctions: list[Junction] = []
    turns: list[Turn] = []
    cols = zip(rows.s_in.tolist(), rows.f_in.tolist(), rows.s_out.tolist(),
               rows.f_out.tolist(), rows.alpha.tolist(), jx.tolist(), jy.tolist(),
               t_in.tolist(), t_out.tolist(), lg_in.tolist(), lg_out.tolist(), strict=True)
    for k, (si, fi, so, fo, al, x, y, ti, to, li, lo) in enumerate(cols):
        junctions.append(Junction(k, si, so, Point(x, y), ti, to))
        inc, out = DirectedSpine(si, fi), DirectedSpine(so, fo)
        turns.append(Turn(2 * k, k, inc, out, al, li, lo, 2 * k + 1))
        turns.append(Turn(2 * k + 1, k, out.reversed(), inc.reversed(), -al, lo, li, 2 * k))
    net = SpineNet(spines, tuple(junctions), tuple(turns), METHOD)
    return VisibilityNet(net, tuple(circles), edges, np.repeat(rows.circle, 2), geometry)


def visibility_spine_net(world: World, limits: Limits, *, extra_circles: bool = True) -> SpineNet:
    """The visibility net of a world in spine-net types (see :func:`visibility_graph`)."""
    return visibility_graph(world, limits, extra_circles=extra_circles).spine_net


# ---------------------------------------------------------------------------- smoothing


@dataclass(frozen=True)
class _TurnGeom:
    """The geometry of the counter-clockwise turns, one row each (arrays)."""

    turn: IntArray  # spine-net index of the counter-clockwise turn
    alpha: FloatArray
    theta_in: FloatArray
    theta_out: FloatArray
    junction: FloatArray  # (N, 2)
    radius: FloatArray  # inscribing radius of the spiral
    ext: FloatArray  # reach beyond the contacts along each edge
    len_in: FloatArray
    len_out: FloatArray


def _turn_geometry(vnet: VisibilityNet) -> _TurnGeom:
    sn = vnet.spine_net
    g = vnet.geometry
    ccw = np.arange(0, len(sn.turns), 2, dtype=np.intp)
    turns = [sn.turns[int(i)] for i in ccw]
    alpha = np.array([t.alpha for t in turns], dtype=float)
    length = np.array([s.length for s in sn.spines], dtype=float)
    heading = np.array([s.heading for s in sn.spines], dtype=float)
    s_in = np.array([t.incoming.spine for t in turns], dtype=np.intp)
    f_in = np.array([t.incoming.forward for t in turns], dtype=bool)
    s_out = np.array([t.outgoing.spine for t in turns], dtype=np.intp)
    f_out = np.array([t.outgoing.forward for t in turns], dtype=bool)
    junction = np.array([[sn.junctions[t.junction].point.x, sn.junctions[t.junction].point.y]
                         for t in turns], dtype=float).reshape(-1, 2)
    small = alpha < g.beta
    half = 0.5 * alpha
    radius = np.where(small, 0.5 * g.d_beta / np.sin(np.where(alpha > 0, half, 1.0)), g.r_beta)
    return _TurnGeom(
        turn=ccw,
        alpha=alpha,
        theta_in=np.where(f_in, heading[s_in], heading[s_in] + math.pi),
        theta_out=np.where(f_out, heading[s_out], heading[s_out] + math.pi),
        junction=junction,
        radius=radius,
        ext=g.extension(alpha),
        len_in=length[s_in],
        len_out=length[s_out],
    )


@dataclass(frozen=True)
class _RegionPairs:
    """(region, wall) pairs of a batch of bounding regions, and which pairs collide."""

    owner: IntArray
    wall: IntArray
    bad: NDArray[np.bool_]

    def clear(self, n: int) -> NDArray[np.bool_]:
        """Per region, whether no wall comes within r0 of it."""
        return np.asarray(np.bincount(self.owner[self.bad], minlength=n) == 0)


def _region_pairs(
    p1: FloatArray, theta: FloatArray, alpha: FloatArray, r: FloatArray, clear: _Clearance,
    *, cap: bool,
) -> _RegionPairs:
    """Exact r0 test of BR1 (``cap=False``) or BR2 of many spirals at once (IV.E).

    Spiral ``i`` circumscribes the circle of radius ``r[i]`` from ``p1[i]`` with heading
    ``theta[i]`` and signed deflection ``alpha[i]`` (``0 < |alpha| < 180 deg``). The region
    is the convex polygon ``p1, Q1, Q2, p2`` (``Q1 = Q2 = T`` for BR1, the cap of 4.18 for
    BR2) minus the open inscribing disc, whose intersection with the polygon is exactly the
    circular segment between the chord and the arc facing ``T``. A wall is within r0 of the
    region iff it is within r0 of one of the three straight edges or of the arc, or lies
    inside (one end point tells: a wall that crosses no boundary piece is wholly inside or
    wholly outside).
    """
    n = p1.shape[0]
    if n == 0:
        z = np.zeros(0, dtype=np.intp)
        return _RegionPairs(z, z, np.zeros(0, dtype=bool))
    mag = np.abs(alpha)
    sign = np.where(alpha < 0.0, -1.0, 1.0)
    half = 0.5 * mag
    d = 2.0 * r * np.sin(half)
    u1 = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    u2 = np.stack([np.cos(theta + alpha), np.sin(theta + alpha)], axis=1)
    chord = theta + 0.5 * alpha
    p2 = p1 + d[:, None] * np.stack([np.cos(chord), np.sin(chord)], axis=1)
    t = 0.5 * d / np.cos(half)
    if cap:
        h = d * np.asarray(H(mag), dtype=float) / np.asarray(D(mag), dtype=float)
        t = np.minimum(t, h / np.sin(half))
    q1 = p1 + t[:, None] * u1
    q2 = p2 - t[:, None] * u2
    centre = p1 + (sign * r)[:, None] * np.stack([-u1[:, 1], u1[:, 0]], axis=1)
    mid = 0.5 * (p1 + p2)
    cover = np.maximum(np.hypot(*(q1 - mid).T), np.hypot(*(p1 - mid).T))
    owner, wall = clear.pairs(mid, cover * (1.0 + 1e-9) + clear.r0 + 1e-9)
    if owner.size == 0:
        return _RegionPairs(owner, wall, np.zeros(0, dtype=bool))
    a = clear.world.walls.a[wall]
    b = clear.world.walls.b[wall]
    v = [p1[owner], q1[owner], q2[owner], p2[owner]]
    dist = np.minimum(
        np.minimum(segment_segment_distance(v[0], v[1], a, b),
                   segment_segment_distance(v[1], v[2], a, b)),
        segment_segment_distance(v[2], v[3], a, b),
    )
    c = centre[owner]
    dist = np.minimum(dist, arc_segment_distances(
        c, r[owner], theta[owner] - sign[owner] * 0.5 * math.pi, alpha[owner], a, b))
    sides = []
    for k in range(4):
        e0, e1 = v[k], v[(k + 1) % 4]
        sides.append((e1[:, 0] - e0[:, 0]) * (a[:, 1] - e0[:, 1])
                     - (e1[:, 1] - e0[:, 1]) * (a[:, 0] - e0[:, 0]))
    st = np.stack(sides, axis=1)
    inside = np.all(st >= 0.0, axis=1) | np.all(st <= 0.0, axis=1)
    out_of_disc = np.hypot(a[:, 0] - c[:, 0], a[:, 1] - c[:, 1]) >= r[owner]
    bad = (dist < clear.r0) | (inside & out_of_disc)
    return _RegionPairs(owner, wall, np.asarray(bad))


@dataclass(frozen=True)
class _Outcome:
    spirals: tuple[CubicSpiral, ...] | None
    method: str
    reason: VisibilityRemovalReason | None
    detail: str


def _cuts(rel: FloatArray, sweep: float, beta: float) -> FloatArray:
    """Sub-spiral joints on the arc ``[0, sweep]`` from the projected collision points [rad].

    Points closer than ``beta`` to each other are one constraint (their mean): a joint for
    each of them would make a sub-spiral below beta at once.
    """
    pts = np.sort(rel[(rel > _MERGE_ANGLE) & (rel < sweep - _MERGE_ANGLE)])
    groups: list[list[float]] = []
    for x in pts.tolist():
        if groups and x - groups[-1][0] < beta:
            groups[-1].append(x)
        else:
            groups.append([x])
    return np.array([0.0, *(sum(g) / len(g) for g in groups), sweep])


def _subspirals(
    geo: _TurnGeom, rows: IntArray, pairs: _RegionPairs, world: World, clear: _Clearance,
    beta: float,
) -> dict[int, _Outcome]:
    """V.B.4 item 1 for the turns ``rows`` whose BR2 meets a wall (``pairs`` of BR2).

    The collision points are projected onto the circle: for each wall within r0 of BR2
    the point of the circle nearest to it, the radial projection of the wall's point
    nearest to the centre. The sub-spirals run between the contacts and those points.
    """
    out: dict[int, _Outcome] = {}
    pos = {int(k): i for i, k in enumerate(rows.tolist())}
    hit_owner = pairs.owner[pairs.bad]
    hit_wall = pairs.wall[pairs.bad]
    seqs: list[tuple[int, tuple[CubicSpiral, ...], Pose]] = []
    for k in rows.tolist():
        alpha = float(geo.alpha[k])
        if alpha < 2.0 * beta:
            # Two or more sub-spirals share the deflection: one of them is at most half.
            out[k] = _Outcome(
                None, "", VisibilityRemovalReason.SUBSPIRAL_BELOW_BETA,
                f"BR1 and BR2 meet a wall and alpha = {math.degrees(alpha):.4g} deg < 2 beta "
                f"= {math.degrees(2.0 * beta):.4g} deg: every sub-spiral sequence has a "
                "sub-spiral below beta",
            )
            continue
        r = float(geo.radius[k])
        start = _start_pose(geo, k)
        th = start.theta
        centre = np.array([start.x - r * math.sin(th), start.y + r * math.cos(th)])
        w = hit_wall[hit_owner == pos[k]]
        wa, wb = world.walls.a[w], world.walls.b[w]
        ab = wb - wa
        lam = np.clip(np.einsum("ij,ij->i", centre - wa, ab) / np.einsum("ij,ij->i", ab, ab),
                      0.0, 1.0)
        near = wa + lam[:, None] * ab
        phi = np.arctan2(near[:, 1] - centre[1], near[:, 0] - centre[0])
        rel = np.mod(phi - (th - 0.5 * math.pi), _TWO_PI)
        cuts = _cuts(rel, alpha, beta)
        steps = np.diff(cuts)
        if cuts.size == 2:
            out[k] = _Outcome(None, "", VisibilityRemovalReason.BOUNDING_REGIONS_COLLIDE,
                              "BR1 and BR2 meet walls whose projections onto the circle lie "
                              "outside the turn's arc")
        elif float(np.min(steps)) < beta:
            out[k] = _Outcome(
                None, "", VisibilityRemovalReason.SUBSPIRAL_BELOW_BETA,
                f"{steps.size} sub-spirals at the projected collision points, the smallest "
                f"of {math.degrees(float(np.min(steps))):.4g} deg < beta = "
                f"{math.degrees(beta):.4g} deg",
            )
        else:
            seqs.append((k, subspiral_sequence(r, steps.tolist()), start))
    if not seqs:
        return out
    owner = np.repeat(np.arange(len(seqs)), [len(sq) for _, sq, _ in seqs])
    starts = [p for _, sq, st in seqs for p in chain_starts(sq, st)]
    sp = [x for _, sq, _ in seqs for x in sq]
    pairs2 = _region_pairs(
        np.array([[p.x, p.y] for p in starts]), np.array([p.theta for p in starts]),
        np.array([x.alpha for x in sp]), np.array([x.radius for x in sp]), clear, cap=True,
    )
    ok_sub = pairs2.clear(len(sp))
    ok_seq = np.bincount(owner[~ok_sub], minlength=len(seqs)) == 0
    for (k, sq, _), ok in zip(seqs, ok_seq.tolist(), strict=True):
        if ok:
            out[k] = _Outcome(sq, "subspirals", None, "")
        else:
            out[k] = _Outcome(None, "", VisibilityRemovalReason.BOUNDING_REGIONS_COLLIDE,
                              f"BR1, BR2 and the union of the BR2 of {len(sq)} sub-spirals "
                              f"come within r0 = {clear.r0:.4g} m of a wall")
    return out


def _start_pose(geo: _TurnGeom, k: int) -> Pose:
    """Where the spiral of row ``k`` starts: ``R tan(|alpha|/2)`` before the junction."""
    r = float(geo.radius[k])
    th = float(geo.theta_in[k])
    jx, jy = (float(v) for v in geo.junction[k])
    tangent = r * math.tan(0.5 * float(geo.alpha[k]))
    return Pose(jx - tangent * math.cos(th), jy - tangent * math.sin(th), th)


def smooth_visibility(
    vnet: VisibilityNet,
    world: World,
    limits: Limits,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[SmoothedTurn], list[Removal]]:
    """Smooth every turn of a visibility net (V.B.4); each twin shares its turn's result.

    All turns go through each step at once: the room on the edges for the d_beta spirals,
    the limits, BR1, BR2 (exact tests of the regions against the walls), then the
    sub-spirals at the projected collision points.

    Returns
    -------
    tuple
        The smoothed turns and the removed ones (with a :class:`VisibilityRemovalReason`
        value), both in turn order.
    """
    g = vnet.geometry
    geo = _turn_geometry(vnet)
    n = geo.alpha.shape[0]
    total = 2 * n
    outcomes: dict[int, _Outcome] = {}
    room = (geo.ext <= geo.len_in * (1.0 + 1e-12)) & (geo.ext <= geo.len_out * (1.0 + 1e-12))
    for k in np.flatnonzero(~room).tolist():
        outcomes[k] = _Outcome(
            None, "", VisibilityRemovalReason.BETA_CHORD_TOO_LONG,
            f"alpha = {math.degrees(float(geo.alpha[k])):.4g} deg < beta = "
            f"{math.degrees(g.beta):.4g} deg: the d_beta spiral needs {float(geo.ext[k]):.4g} m "
            f"of each edge, the edges are {float(geo.len_in[k]):.4g} and "
            f"{float(geo.len_out[k]):.4g} m long",
        )
    # Peak curvature 3 alpha D / (2 d) (4.5) and rate 6 alpha D^2 / d^2 (4.7).
    d = 2.0 * geo.radius * np.sin(0.5 * geo.alpha)
    dd = np.asarray(D(geo.alpha), dtype=float)
    kappa = 1.5 * geo.alpha * dd / d
    kdot = 6.0 * geo.alpha * dd * dd / (d * d)
    slack = 1.0 + 1e-12
    bad_limits = room & ((kappa > limits.kappa_max * slack)
                         | (kdot > limits.kappa_dot_max * slack))
    for k in np.flatnonzero(bad_limits).tolist():
        outcomes[k] = _Outcome(None, "", VisibilityRemovalReason.LIMITS,
                               f"kappa {float(kappa[k]):.4g} 1/m, kappa_dot {float(kdot[k]):.4g}"
                               " 1/m^2 exceed the limits")
    clear = _Clearance(world, limits.r0)
    live = np.flatnonzero(room & ~bad_limits)
    tangent = geo.radius * np.tan(0.5 * geo.alpha)
    p1 = geo.junction - tangent[:, None] * np.stack([np.cos(geo.theta_in),
                                                     np.sin(geo.theta_in)], axis=1)
    ok1 = _region_pairs(p1[live], geo.theta_in[live], geo.alpha[live], geo.radius[live],
                        clear, cap=False).clear(live.size)
    method = np.full(n, "", dtype=object)
    method[live[ok1]] = "br1"
    rest = live[~ok1]
    if progress is not None:
        progress(2 * (n - rest.size), total)
    pairs2 = _region_pairs(p1[rest], geo.theta_in[rest], geo.alpha[rest], geo.radius[rest],
                           clear, cap=True)
    ok2 = pairs2.clear(rest.size)
    method[rest[ok2]] = "br2"
    for k in rest[~ok2 & (geo.alpha[rest] < g.beta)].tolist():
        outcomes[k] = _Outcome(None, "", VisibilityRemovalReason.BOUNDING_REGIONS_COLLIDE,
                               f"BR1 and BR2 of the d_beta spiral (r = {float(geo.radius[k]):.4g}"
                               f" m, alpha = {math.degrees(float(geo.alpha[k])):.4g} deg < beta)"
                               " come within r0 of a wall")
    sub = np.flatnonzero(~ok2 & (geo.alpha[rest] >= g.beta))
    keep = np.isin(pairs2.owner, sub)
    local = _RegionPairs(np.searchsorted(sub, pairs2.owner[keep]), pairs2.wall[keep],
                         pairs2.bad[keep])
    outcomes.update(_subspirals(geo, rest[sub], local, world, clear, g.beta))
    smoothed: list[SmoothedTurn] = []
    removed: list[Removal] = []
    ends = _Placed.of(geo)
    for k in range(n):
        t = int(geo.turn[k])
        if method[k]:
            sp = (CubicSpiral(float(d[k]), float(geo.alpha[k])),)
            smoothed.extend(ends.records(k, t, sp, str(method[k])))
            continue
        oc = outcomes[k]
        if oc.spirals is None:
            reason = oc.reason.value if oc.reason is not None else "unknown"
            removed.append(Removal(t, reason, oc.detail))
            removed.append(Removal(t + 1, reason, oc.detail))
        else:
            smoothed.extend(ends.records(k, t, oc.spirals, oc.method))
    if progress is not None:
        progress(total, total)
    return smoothed, removed


@dataclass(frozen=True)
class _Placed:
    """End poses and positions on the edges of every row's spiral, as Python lists."""

    radius: list[float]
    start: list[tuple[float, float, float]]
    end: list[tuple[float, float, float]]
    exit_t: list[float]
    entry_t: list[float]
    len_in: list[float]
    len_out: list[float]

    @classmethod
    def of(cls, geo: _TurnGeom) -> _Placed:
        tangent = geo.radius * np.tan(0.5 * geo.alpha)
        jx, jy = geo.junction[:, 0], geo.junction[:, 1]
        sx = jx - tangent * np.cos(geo.theta_in)
        sy = jy - tangent * np.sin(geo.theta_in)
        ex = jx + tangent * np.cos(geo.theta_out)
        ey = jy + tangent * np.sin(geo.theta_out)
        exit_t = np.clip(geo.len_in - geo.ext, 0.0, geo.len_in)
        entry_t = np.clip(geo.ext, 0.0, geo.len_out)
        return cls(
            geo.radius.tolist(),
            list(zip(sx.tolist(), sy.tolist(), geo.theta_in.tolist(), strict=True)),
            list(zip(ex.tolist(), ey.tolist(), geo.theta_out.tolist(), strict=True)),
            exit_t.tolist(), entry_t.tolist(), geo.len_in.tolist(), geo.len_out.tolist(),
        )

    def records(
        self, k: int, turn: int, spirals: tuple[CubicSpiral, ...], method: str
    ) -> tuple[SmoothedTurn, SmoothedTurn]:
        """The smoothed turn of row ``k`` and its twin (the same spirals driven back)."""
        sx, sy, th_in = self.start[k]
        ex, ey, th_out = self.end[k]
        r = self.radius[k]
        exit_t, entry_t = self.exit_t[k], self.entry_t[k]
        rec = SmoothedTurn(turn, spirals, r, exit_t, entry_t, Pose(sx, sy, th_in),
                           Pose(ex, ey, th_out), method)
        back = tuple(CubicSpiral(sp.d, -sp.alpha) for sp in reversed(spirals))
        twin = SmoothedTurn(
            turn + 1, back, r, self.len_out[k] - entry_t, self.len_in[k] - exit_t,
            Pose(ex, ey, th_out + math.pi), Pose(sx, sy, th_in + math.pi), method,
        )
        return rec, twin


def visibility_net(
    world: World,
    config: RobotConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SmoothNet:
    """The smooth visibility net of a world (III.B, V.B): build, smooth, assemble.

    Parameters
    ----------
    world
        The world.
    config
        Robot configuration (default: :func:`planner.config.load_config` defaults).
    progress
        Called as ``progress(done, total)`` while turns are smoothed.
    """
    cfg = config if config is not None else load_config(None)
    limits = cfg.limits()
    t0 = time.perf_counter()
    vnet = visibility_graph(world, limits)
    smoothed, removed = smooth_visibility(vnet, world, limits, progress)
    return finish_net(vnet.spine_net, smoothed, removed, world, cfg, t0)


__all__ = [
    "METHOD",
    "CircularVertex",
    "TangentEdge",
    "VisibilityGeometry",
    "VisibilityNet",
    "VisibilityRemovalReason",
    "circular_vertices",
    "smooth_visibility",
    "visibility_geometry",
    "visibility_graph",
    "visibility_net",
    "visibility_spine_net",
]
