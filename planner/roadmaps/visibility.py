"""The kinematically constrained visibility net, global layer (thesis III.B, V.B.2-3).

Circular vertices are the ``r_beta`` circles circumscribing the convolution diagram's arcs
at the convex corners (Build Visibility Net 2 with the kappa_dot_max change of V.B.3);
tangent edges are the common tangents between them whose contacts and segment keep
``r0`` from every wall; two tangent contacts of one orientation on a circle make a turn.
The result is a :class:`~planner.roadmaps.SpineNet` of ``TANGENT`` spines, so the smooth
net, the net file, the query planner and the validator work unchanged.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from planner.curves.spiral import beta_of_radius
from planner.geometry import FloatArray, Point, segment_segment_distance
from planner.limits import Limits
from planner.roadmaps.spinenet import DirectedSpine, Junction, Spine, SpineKind, SpineNet, Turn
from planner.world.model import World

IntArray = NDArray[np.intp]


METHOD = "visibility"


"""The method name recorded in the spine net and the net file."""


_TWO_PI = 2.0 * math.pi


_MIN_DEFLECTION = 1e-4


"""Turns below this deflection [rad] are straight passes, not turns (their d_beta circle
would have a radius of ``d_beta / alpha``, beyond 10 km)."""


_MAX_DEFLECTION = math.pi * (1.0 - 1e-9)


"""Largest deflection of a generated turn [rad] (``docs/roadmaps.md``)."""


_MIN_EDGE = 1e-6


"""Shortest tangent edge kept [m]."""


_EXTRA_MARGIN = 1e-3


"""Room left between two beta-chords on an extra circle's edge [m]."""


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


__all__ = [
    "METHOD",
    "CircularVertex",
    "TangentEdge",
    "VisibilityGeometry",
    "VisibilityNet",
    "VisibilityRemovalReason",
    "circular_vertices",
    "visibility_geometry",
    "visibility_graph",
    "visibility_spine_net",
]
