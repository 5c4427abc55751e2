"""Local smoothing of spine-net turns with cubic spirals (thesis V.D.2).

Every directed turn (``0 < |alpha| < pi``) becomes one cubic spiral, a sequence of
sub-spirals on one circle (proposition 4.11), or is removed with a
:class:`RemovalReason`. Steps: ``r_min`` (5.3, with ``kappa_dot_max`` in its second term)
and ``r_max`` (5.4); the collision-free critical intervals of the radius (exact, from
:mod:`.turnshapes`); BR1 at the smallest admissible radius, then BR2 per interval, then
sub-spiral sequences. Most turns are decided in arrays; the rest take the per-turn
search. ``docs/roadmaps.md`` has the reading of each step.
"""

from __future__ import annotations

import enum
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from planner.curves.spiral import CubicSpiral, r_min_turn, subspiral_sequence_equal
from planner.errors import InvariantError
from planner.geometry import (
    Pose,
    point_segment_distance,
    wrap_angles,
)
from planner.limits import Limits
from planner.roadmaps.spinenet import SpineNet, Turn, directed_heading
from planner.roadmaps.turnshapes import (
    FloatArray,
    IntArray,
    ScaledShape,
    TurnFrame,
    arc_segment_distances,
    br1_shape,
    br2_shape,
    subspiral_shape,
    turn_frame,
)
from planner.world.model import World

_NUDGE = 1e-9


"""Relative step [-] from a contact radius into its clear interval (rounding guard)."""


"""Relative slack [-] when deciding whether a root is a real contact: spurious roots only
split an interval (each part is still classified exactly), a missed one would be wrong."""


class RemovalReason(enum.Enum):
    """Why a turn could not be smoothed (V.D.4: its vertex is removed from the net)."""

    DEFLECTION_TOO_LARGE = "deflection_too_large"
    """``|alpha| >= 180 deg``: BR1 is undefined and V.D.2 only treats turns below 180 deg."""
    R_MAX_BELOW_R_MIN = "r_max_below_r_min"
    """The spines are too short for the smallest admissible spiral (5.3 vs 5.4)."""
    NO_FREE_INTERVAL = "no_free_interval"
    """The inscribing arc is within r0 of a wall for every r in [r_min, r_max] (step 3)."""
    BOUNDING_REGIONS_COLLIDE = "bounding_regions_collide"
    """Free arcs exist, but every BR1, BR2 and sub-spiral union meets a wall (steps 4-6)."""


class SmoothingMethod(enum.Enum):
    """Which step of V.D.2 produced the spiral(s)."""

    BR1 = "br1"
    BR2 = "br2"
    SUBSPIRALS = "subspirals"


@dataclass(frozen=True)
class SmoothTurn:
    """A turn replaced by a spiral or a sub-spiral sequence.

    Parameters
    ----------
    turn
        Index of the directed turn in the net.
    spirals
        The spiral(s), driven one after the other from ``start``; signed deflections sum to
        the turn's ``alpha``.
    radius
        Radius of the inscribing circle [m].
    exit_t
        Position of ``start`` on the incoming directed spine [m] (from its own start).
    entry_t
        Position of ``end`` on the outgoing directed spine [m] (from its own start).
    start, end
        First and last configuration; the headings are those of the two directed spines.
    method
        ``"br1"``, ``"br2"`` or ``"subspirals"`` (:class:`SmoothingMethod` values).
    """

    turn: int
    spirals: tuple[CubicSpiral, ...]
    radius: float
    exit_t: float
    entry_t: float
    start: Pose
    end: Pose
    method: str


@dataclass(frozen=True)
class RemovedTurn:
    """A turn that cannot be smoothed, with the reason and the numbers behind it."""

    turn: int
    reason: RemovalReason
    detail: str


@dataclass(frozen=True)
class SmoothingResult:
    """Outcome of :func:`smooth_net`: smoothed and removed turns, each sorted by turn index."""

    smoothed: tuple[SmoothTurn, ...]
    removed: tuple[RemovedTurn, ...]

    def by_turn(self) -> dict[int, SmoothTurn | RemovedTurn]:
        """Every turn's outcome keyed by turn index."""
        out: dict[int, SmoothTurn | RemovedTurn] = {s.turn: s for s in self.smoothed}
        out.update({r.turn: r for r in self.removed})
        return out

    def reason_counts(self) -> dict[str, int]:
        """Number of removed turns per reason value (only reasons that occur)."""
        counts: dict[str, int] = {}
        for r in self.removed:
            counts[r.reason.value] = counts.get(r.reason.value, 0) + 1
        return counts


@dataclass(frozen=True)
class _Walls:
    """The walls a turn can meet, with their distances from the junction."""

    a: FloatArray
    b: FloatArray
    index: IntArray
    from_j: FloatArray

    def within(self, reach: float) -> tuple[FloatArray, FloatArray, IntArray]:
        """End points and world indices of the walls within ``reach`` [m] of the junction."""
        keep = self.from_j <= reach
        return self.a[keep], self.b[keep], self.index[keep]


@dataclass(frozen=True)
class _Solution:
    radius: float
    n: int
    method: SmoothingMethod


@dataclass(frozen=True)
class _Failure:
    reason: RemovalReason
    detail: str


class _Search:
    """Steps 3-6 for one turn."""

    def __init__(
        self,
        frame: TurnFrame,
        walls: _Walls,
        limits: Limits,
        r_min: float,
        r_max: float,
    ) -> None:
        self.frame = frame
        self.walls = walls
        self.r0 = limits.r0
        self.limits = limits
        self.r_min = r_min
        self.r_max = r_max
        self.j = frame.junction

    def _segments(self, shape: ScaledShape, r_hi: float) -> tuple[FloatArray, FloatArray, IntArray]:
        # The shape of radius r lies within r * extent of J: farther walls cannot be within r0.
        reach = r_hi * shape.extent * (1.0 + 1e-9) + self.r0 + 1e-9
        return self.walls.within(reach)

    def is_clear(self, shape: ScaledShape, r: float) -> bool:
        """Exact test of ``shape`` at radius ``r``."""
        a, b, _ = self._segments(shape, r)
        return shape.distance(self.j, r, a, b) >= self.r0

    def _breakpoints(self, shape: ScaledShape, lo: float, hi: float) -> FloatArray:
        a, b, _ = self._segments(shape, hi)
        roots = shape.contact_radii(self.j, a, b, self.r0)
        inner = roots[(roots > lo) & (roots < hi)]
        return np.concatenate([[lo], np.unique(inner), [hi]])

    def free_intervals(self, shape: ScaledShape, lo: float, hi: float) -> list[tuple[float, float]]:
        """Maximal sub-intervals of ``[lo, hi]`` where ``shape`` is clear."""
        if hi <= lo:
            return [(lo, lo)] if self.is_clear(shape, lo) else []
        pts = self._breakpoints(shape, lo, hi)
        if shape.curve:
            # One exact test per interval, all in one pass.
            a, b, _ = self._segments(shape, hi)
            clear = shape.curve_distances(self.j, 0.5 * (pts[:-1] + pts[1:]), a, b) >= self.r0
        else:
            clear = np.array(
                [self.is_clear(shape, 0.5 * (x0 + x1)) for x0, x1 in itertools.pairwise(pts)]
            )
        out: list[tuple[float, float]] = []
        for x0, x1, ok in zip(pts[:-1], pts[1:], clear, strict=True):
            if x1 <= x0:
                continue
            if ok:
                if out and out[-1][1] == x0:
                    out[-1] = (out[-1][0], float(x1))
                else:
                    out.append((float(x0), float(x1)))
        return out

    def _pick(self, shape: ScaledShape, x0: float, x1: float) -> float:
        """A radius at the lower end of the clear interval ``[x0, x1]``."""
        if x1 <= x0:
            return x0
        r = x0 if x0 == self.r_min else x0 + min(_NUDGE * x0, 0.25 * (x1 - x0))
        if self.is_clear(shape, r):
            return r
        return 0.5 * (x0 + x1)

    def smallest_clear(
        self, shape: ScaledShape, lo: float, hi: float, *, first_only: bool = False
    ) -> tuple[float, float] | None:
        """The first clear interval of ``shape`` in ``[lo, hi]``: ``(lower end, radius)``.

        ``radius`` is the one picked in it (:meth:`_pick`); ``None`` if there is none.
        With ``first_only`` only the first interval between contact radii is tried.
        """
        if hi <= lo:
            return (lo, lo) if self.is_clear(shape, lo) else None
        pts = self._breakpoints(shape, lo, hi)
        for x0, x1 in itertools.pairwise(pts):
            if x1 > x0 and self.is_clear(shape, 0.5 * (x0 + x1)):
                return float(x0), self._pick(shape, float(x0), float(x1))
            if first_only:
                return None
        return None

    def nearest(self, shape: ScaledShape, r: float) -> str:
        """Closest wall to ``shape`` at ``r``, for detail strings."""
        a, b, index = self._segments(shape, r)
        if a.shape[0] == 0:
            return "no wall within reach"
        if shape.curve:
            per = shape.curve_wall_distances(self.j, np.array([r]), a, b)[0]
        else:
            per = np.min(
                np.stack([reg.distance_to_segments(a, b) for reg in shape.regions_at(self.j, r)]),
                axis=0,
            )
        i = int(np.argmin(per))
        dist = float(per[i])
        return f"wall {int(index[i])} at {dist:.4g} m"

    def run(self, max_subspirals: int) -> _Solution | _Failure:
        """Steps 3-6 of V.D.2 on ``[r_min, r_max]`` (see ``docs/roadmaps.md``)."""
        frame = self.frame
        r0 = self.r0
        arc = ScaledShape.inscribing_arc(frame)
        intervals = self.free_intervals(arc, self.r_min, self.r_max)
        if not intervals:
            return _Failure(
                RemovalReason.NO_FREE_INTERVAL,
                f"the inscribing arc is within r0 = {r0:.4g} m of a wall for every radius in "
                f"[r_min, r_max] = [{self.r_min:.4g}, {self.r_max:.4g}] m (at r_min: "
                f"{self.nearest(arc, self.r_min)})",
            )
        # Step 4: BR1 at r1, the smallest admissible radius.
        r1 = intervals[0][0]
        shape1 = br1_shape(frame)
        found = self.smallest_clear(shape1, r1, intervals[0][1], first_only=True)
        if found is not None:
            return _Solution(found[1], 1, SmoothingMethod.BR1)
        # Step 5: the smallest r of each interval with a clear BR2, intervals ascending.
        shape2 = br2_shape(frame)
        for lo, hi in intervals:
            found = self.smallest_clear(shape2, lo, hi)
            if found is not None:
                return _Solution(found[1], 1, SmoothingMethod.BR2)
        # Step 6: sub-spiral sequences.
        # The smallest clear radius over all n wins; a larger n must beat it by more than
        # rounding (the same contact radius reached through another shape), so ties go to
        # fewer sub-spirals.
        best: _Solution | None = None
        best_lower = math.inf
        a = abs(frame.alpha)
        lim = self.limits
        for n in range(2, max_subspirals + 1):
            r_sub = r_min_turn(a / n, lim.kappa_max, lim.kappa_dot_max)
            shape_n: ScaledShape | None = None
            for lo, hi in intervals:
                lo = max(lo, r_sub)
                hi = min(hi, best_lower * (1.0 - 1e-9))
                if hi < lo:
                    continue
                if shape_n is None:
                    shape_n = subspiral_shape(frame, n)
                found = self.smallest_clear(shape_n, lo, hi)
                if found is not None:
                    best_lower = found[0]
                    best = _Solution(found[1], n, SmoothingMethod.SUBSPIRALS)
                    break
        if best is not None:
            return best
        spans = ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in intervals)
        return _Failure(
            RemovalReason.BOUNDING_REGIONS_COLLIDE,
            f"the inscribing arc is clear for r in {spans} m, but BR1 at r1 = {r1:.4g} m "
            f"({self.nearest(shape1, r1)}), BR2 in every interval and sequences of 2.."
            f"{max_subspirals} sub-spirals all come within r0 = {r0:.4g} m of a wall",
        )


class _WallIndex:
    """Walls near a junction: the world's own index, or an R-tree built once for a net.

    :meth:`World.walls_near` serves single turns; :func:`smooth_net` asks for the walls of
    thousands of junctions, which one vectorised R-tree query answers at once.
    """

    def __init__(self, world: World, *, tree: bool) -> None:
        self.world = world
        self.tree: shapely.STRtree | None = None
        if tree and len(world.walls):
            lines = shapely.linestrings(np.stack([world.walls.a, world.walls.b], axis=1))
            self.tree = shapely.STRtree(lines)

    def near(self, junction: FloatArray, reach: float) -> _Walls:
        """Walls within ``reach`` [m] of ``junction``."""
        if self.tree is None:
            idx = self.world.walls_near(junction, reach)
        else:
            hits = self.tree.query(shapely.points(junction), predicate="dwithin", distance=reach)
            idx = np.sort(np.asarray(hits, dtype=np.intp))
        a = self.world.walls.a[idx]
        b = self.world.walls.b[idx]
        return _Walls(a, b, idx, np.asarray(point_segment_distance(junction, a, b)))

    def pairs(self, points: FloatArray, reach: FloatArray) -> tuple[IntArray, IntArray]:
        """``(point, wall)`` index pairs with the wall within ``reach[point]`` [m]."""
        if self.tree is None:
            owners, walls = [], []
            for i, (p, r) in enumerate(zip(points, reach, strict=True)):
                w = self.world.walls_near(p, float(r))
                owners.append(np.full(w.shape, i, dtype=np.intp))
                walls.append(w)
            if not owners:
                return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
            return np.concatenate(owners), np.concatenate(walls)
        hits = self.tree.query(shapely.points(points), predicate="dwithin", distance=reach)
        return np.asarray(hits[0], dtype=np.intp), np.asarray(hits[1], dtype=np.intp)


def _as_turn(net: SpineNet, turn: Turn | int) -> Turn:
    return net.turns[turn] if isinstance(turn, int) else turn


def _reach(frame: TurnFrame, r: float, limits: Limits) -> float:
    """Distance from J beyond which no wall is within r0 of any shape of radius <= r [m].

    Every shape (arc, BR1, BR2, sub-spiral regions) of radius r lies in the triangle
    J, p1, p2 (for a sub-spiral region: inside its own BR1, inside that triangle), whose
    points are within r tan(|alpha|/2) of J.
    """
    return r * frame.tan_half * (1.0 + 1e-9) + limits.r0 + 1e-9


@dataclass(frozen=True)
class _Candidate:
    """A turn that passed the cheap tests, with its frame and radius bounds."""

    turn: Turn
    frame: TurnFrame
    r_min: float
    r_max: float


class _RMinCache:
    """r_min of 5.3 per deflection magnitude: a net has few distinct deflections."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.values: dict[float, float] = {}

    def __call__(self, a: float) -> float:
        value = self.values.get(a)
        if value is None:
            value = r_min_turn(a, self.limits.kappa_max, self.limits.kappa_dot_max)
            self.values[a] = value
        return value


def _screen(
    net: SpineNet, turn: Turn, limits: Limits, r_min_of: _RMinCache
) -> _Candidate | _Failure:
    """Steps 1-2 and the r_max < r_min test (5.3 vs 5.4)."""
    a = abs(turn.alpha)
    if not math.isfinite(turn.alpha) or a == 0.0:
        raise ValueError(
            f"turn {turn.index}: deflection must be finite and non-zero, got {turn.alpha!r}"
        )
    if a >= math.pi:
        return _Failure(
            RemovalReason.DEFLECTION_TOO_LARGE,
            f"|alpha| = {math.degrees(a):.6g} deg >= 180 deg (BR1 undefined, V.D.2)",
        )
    r_min = r_min_of(a)
    r_max = min(turn.lg_in, turn.lg_out) / math.tan(0.5 * a)
    if r_max < r_min:
        return _Failure(
            RemovalReason.R_MAX_BELOW_R_MIN,
            _short_detail(turn, r_min, r_max, limits),
        )
    return _Candidate(turn, turn_frame(net, turn), r_min, r_max)


def _point_segment(px: FloatArray, py: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from points to segments, component-wise (``(N,)`` and ``(N, 2)``)."""
    ex = b[:, 0] - a[:, 0]
    ey = b[:, 1] - a[:, 1]
    qx = px - a[:, 0]
    qy = py - a[:, 1]
    ee = ex * ex + ey * ey
    t = np.clip((qx * ex + qy * ey) / np.where(ee > 0.0, ee, 1.0), 0.0, 1.0)
    return np.asarray(np.hypot(qx - t * ex, qy - t * ey))


def _segment_distance(a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray) -> FloatArray:
    """Row-wise distance between segments ``a``-``b`` and ``c``-``d`` ``(N, 2)`` [m].

    The same value as :func:`planner.geometry.segment_segment_distance` with fewer
    temporaries: the minimum of the four end-point distances, or zero for a proper crossing
    (touching and collinear overlaps already give a zero end-point distance).
    """
    dist = np.minimum(
        np.minimum(_point_segment(a[:, 0], a[:, 1], c, d), _point_segment(b[:, 0], b[:, 1], c, d)),
        np.minimum(_point_segment(c[:, 0], c[:, 1], a, b), _point_segment(d[:, 0], d[:, 1], a, b)),
    )

    def orient(p: FloatArray, q: FloatArray, x: FloatArray) -> FloatArray:
        return np.asarray(
            (q[:, 0] - p[:, 0]) * (x[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (x[:, 0] - p[:, 0])
        )

    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    cross = (o1 * o2 < 0.0) & (o3 * o4 < 0.0)
    return np.asarray(np.where(cross, 0.0, dist))


@dataclass(frozen=True, eq=False)
class _Batch:
    """The candidate turns of a net as arrays (one row per turn)."""

    turns: IntArray
    junction: FloatArray  # (N, 2)
    theta_in: FloatArray
    alpha: FloatArray
    r_min: FloatArray
    r_max: FloatArray


def _br1_clear_at_r_min(batch: _Batch, index: _WallIndex, r0: float) -> NDArray[np.bool_]:
    """Exact test of BR1 at ``r_min`` of every turn of ``batch``, in one vectorised pass.

    BR1 is the triangle ``p1, J, p2`` minus the open inscribing disc (the disc meets the
    triangle exactly in the circular segment between the chord and the arc facing ``J``).
    A wall is within ``r0`` of it iff its distance to one of the two tangent edges or to
    the arc is below ``r0``, or it lies inside (tested with one end point: a wall that
    does not cross the boundary is wholly inside or wholly outside).
    """
    n = batch.turns.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    j = batch.junction
    th = batch.theta_in
    alpha = batch.alpha
    sign = np.where(alpha < 0.0, -1.0, 1.0)
    r = batch.r_min
    t = r * np.tan(0.5 * np.abs(alpha))
    u_in = np.stack([np.cos(th), np.sin(th)], axis=1)
    u_out = np.stack([np.cos(th + alpha), np.sin(th + alpha)], axis=1)
    p1 = j - t[:, None] * u_in
    p2 = j + t[:, None] * u_out
    centre = p1 + (sign * r)[:, None] * np.stack([-u_in[:, 1], u_in[:, 0]], axis=1)
    # The triangle lies within t max(cos, sin)(|alpha|/2) of the middle of p1 p2 (distances
    # to p1, p2 and J), a smaller disc than the one of radius t about J.
    half = 0.5 * np.abs(alpha)
    cover = t * np.maximum(np.cos(half), np.sin(half))
    owner, wall = index.pairs(0.5 * (p1 + p2), cover * (1.0 + 1e-9) + r0 + 1e-9)
    if owner.size == 0:
        return np.ones(n, dtype=bool)
    a = index.world.walls.a[wall]
    b = index.world.walls.b[wall]
    q1, qj, q2, c = p1[owner], j[owner], p2[owner], centre[owner]
    d = np.minimum(_segment_distance(a, b, q1, qj), _segment_distance(a, b, qj, q2))
    d = np.minimum(
        d,
        arc_segment_distances(
            c, r[owner], th[owner] - sign[owner] * 0.5 * math.pi, alpha[owner], a, b
        ),
    )

    def side(u: FloatArray, v: FloatArray) -> FloatArray:
        return np.asarray(
            (v[:, 0] - u[:, 0]) * (a[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (a[:, 0] - u[:, 0])
        )

    s1, s2, s3 = side(q1, qj), side(qj, q2), side(q2, q1)
    in_triangle = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    out_of_disc = np.hypot(a[:, 0] - c[:, 0], a[:, 1] - c[:, 1]) >= r[owner]
    bad = (d < r0) | (in_triangle & out_of_disc)
    return np.asarray(np.bincount(owner[bad], minlength=n) == 0)


def _search(
    cand: _Candidate,
    index: _WallIndex,
    limits: Limits,
    max_subspirals: int,
    *,
    br1_at_r_min_collides: bool = False,
) -> _Solution | _Failure:
    """Step 4 exactly at r_min with the walls BR1 can reach, then steps 3-6 in full.

    ``br1_at_r_min_collides``: the caller has already found BR1 at r_min within r0 of a
    wall (exact test), so the quick test is skipped.
    """
    frame = cand.frame
    if not br1_at_r_min_collides:
        near = index.near(frame.junction, _reach(frame, cand.r_min, limits))
        quick = _Search(frame, near, limits, cand.r_min, cand.r_max)
        # A clear BR1 at r_min has a clear arc (the arc bounds BR1): r_min is step 4's r1.
        if quick.is_clear(br1_shape(frame), cand.r_min):
            return _Solution(cand.r_min, 1, SmoothingMethod.BR1)
    walls = index.near(frame.junction, _reach(frame, cand.r_max, limits))
    return _Search(frame, walls, limits, cand.r_min, cand.r_max).run(max_subspirals)


def _realise(net: SpineNet, turn: Turn, sol: _Solution) -> SmoothTurn:
    frame = turn_frame(net, turn)
    r = sol.radius
    if sol.n == 1:
        spirals: tuple[CubicSpiral, ...] = (CubicSpiral.from_radius(r, turn.alpha),)
    else:
        spirals = subspiral_sequence_equal(r, turn.alpha, sol.n)
    tangent = r * frame.tan_half
    jx, jy = float(frame.junction[0]), float(frame.junction[1])
    th_in = frame.theta_in
    th_out = directed_heading(net.spines[turn.outgoing.spine], turn.outgoing.forward)
    return SmoothTurn(
        turn=turn.index,
        spirals=spirals,
        radius=r,
        exit_t=frame.lg_in - tangent,
        entry_t=frame.j_out + tangent,
        start=Pose(jx - tangent * math.cos(th_in), jy - tangent * math.sin(th_in), th_in),
        end=Pose(jx + tangent * math.cos(th_out), jy + tangent * math.sin(th_out), th_out),
        method=sol.method.value,
    )


def _outcome(net: SpineNet, turn: Turn, result: _Solution | _Failure) -> SmoothTurn | RemovedTurn:
    if isinstance(result, _Failure):
        return RemovedTurn(turn.index, result.reason, result.detail)
    return _realise(net, turn, result)


def _check_max_subspirals(max_subspirals: int) -> None:
    if max_subspirals < 1:
        raise ValueError(f"max_subspirals must be >= 1, got {max_subspirals}")


def smooth_turn(
    net: SpineNet,
    turn: Turn | int,
    world: World,
    limits: Limits,
    *,
    max_subspirals: int = 8,
) -> SmoothTurn | RemovedTurn:
    """Smooth one directed turn with the six steps of V.D.2.

    Parameters
    ----------
    net
        The spine net the turn belongs to.
    turn
        The turn or its index in ``net.turns``.
    world
        The map's world (walls and index).
    limits
        ``r0`` (planning radius including bumpers) [m], ``kappa_max`` [1/m],
        ``kappa_dot_max`` [1/m^2].
    max_subspirals
        Largest number of sub-spirals tried in step 6 (1: no sub-spiral step).

    Returns
    -------
    SmoothTurn | RemovedTurn
        The spiral(s) with the updated exit and entry points, or the reason for removal.
    """
    _check_max_subspirals(max_subspirals)
    t = _as_turn(net, turn)
    screened = _screen(net, t, limits, _RMinCache(limits))
    if isinstance(screened, _Failure):
        return _outcome(net, t, screened)
    index = _WallIndex(world, tree=False)
    return _outcome(net, t, _search(screened, index, limits, max_subspirals))


def _check_twin(net: SpineNet, turn: Turn, twin: Turn) -> None:
    if (
        twin.twin != turn.index
        or twin.junction != turn.junction
        or twin.incoming != turn.outgoing.reversed()
        or twin.outgoing != turn.incoming.reversed()
        or not math.isclose(twin.alpha, -turn.alpha, rel_tol=1e-9, abs_tol=1e-12)
    ):
        raise InvariantError(
            f"turns {turn.index} and {twin.index} are recorded as twins but do not drive the "
            "same spiral in opposite directions"
        )


def _check_twins(net: SpineNet, arr: _NetArrays, which: IntArray) -> None:
    """:func:`_check_twin` for the turns ``which`` and their twins, in arrays."""
    tw = arr.twin[which]
    ok = (
        (arr.twin[tw] == which)
        & (arr.junction_index[tw] == arr.junction_index[which])
        & (arr.spine_in[tw] == arr.spine_out[which])
        & (arr.forward_in[tw] != arr.forward_out[which])
        & (arr.spine_out[tw] == arr.spine_in[which])
        & (arr.forward_out[tw] != arr.forward_in[which])
        & np.isclose(arr.alpha[tw], -arr.alpha[which], rtol=1e-9, atol=1e-12)
    )
    if not bool(np.all(ok)):
        i = int(which[np.flatnonzero(~ok)[0]])
        _check_twin(net, net.turns[i], net.turns[int(arr.twin[i])])
        raise InvariantError(f"turns {i} and {int(arr.twin[i])} are inconsistent twins")


def _short_detail(turn: Turn, r_min: float, r_max: float, limits: Limits) -> str:
    return (
        f"r_max = {r_max:.4g} m < r_min = {r_min:.4g} m: lg_1 = min(lg_in = "
        f"{turn.lg_in:.4g} m, lg_out = {turn.lg_out:.4g} m) is too short for alpha = "
        f"{math.degrees(turn.alpha):.4g} deg (kappa_max = {limits.kappa_max:.4g} 1/m, "
        f"kappa_dot_max = {limits.kappa_dot_max:.4g} 1/m^2)"
    )


@dataclass(frozen=True, eq=False)
class _NetArrays:
    """Per-turn geometry of a whole net as arrays (one row per directed turn)."""

    alpha: FloatArray
    lg_in: FloatArray
    lg_out: FloatArray
    twin: IntArray
    junction: FloatArray  # (T, 2)
    theta_in: FloatArray
    theta_out: FloatArray
    j_out: FloatArray
    junction_index: IntArray
    spine_in: IntArray
    forward_in: NDArray[np.bool_]
    spine_out: IntArray
    forward_out: NDArray[np.bool_]

    @classmethod
    def of(cls, net: SpineNet) -> _NetArrays:
        turns = net.turns
        count = len(turns)

        def col(values: Sequence[float], dtype: type) -> NDArray[np.generic]:
            return np.asarray(values, dtype=dtype).reshape(count)

        heading = np.array([sp.heading for sp in net.spines], dtype=float)
        length = np.array([sp.length for sp in net.spines], dtype=float)
        jpt = np.array([[jn.point.x, jn.point.y] for jn in net.junctions], dtype=float)
        jpt = jpt.reshape(len(net.junctions), 2)
        jsp = np.array([[jn.spine_i, jn.spine_j] for jn in net.junctions], dtype=np.intp)
        jt = np.array([[jn.t_i, jn.t_j] for jn in net.junctions], dtype=float)
        junc = col([t.junction for t in turns], np.intp).astype(np.intp)
        s_in = col([t.incoming.spine for t in turns], np.intp).astype(np.intp)
        f_in = col([t.incoming.forward for t in turns], bool).astype(bool)
        s_out = col([t.outgoing.spine for t in turns], np.intp).astype(np.intp)
        f_out = col([t.outgoing.forward for t in turns], bool).astype(bool)

        def directed(spine: IntArray, forward: NDArray[np.bool_]) -> FloatArray:
            h = heading[spine]
            return np.asarray(np.where(forward, h, wrap_angles(h + math.pi)))

        if count and bool(np.any((jsp[junc, 0] != s_out) & (jsp[junc, 1] != s_out))):
            bad = int(np.flatnonzero((jsp[junc, 0] != s_out) & (jsp[junc, 1] != s_out))[0])
            raise InvariantError(
                f"turn {bad}: outgoing spine {int(s_out[bad])} is not one of junction "
                f"{int(junc[bad])}'s spines"
            )
        t_out = np.where(jsp[junc, 0] == s_out, jt[junc, 0], jt[junc, 1]) if count else jt[:0, 0]
        return cls(
            alpha=col([t.alpha for t in turns], float).astype(float),
            lg_in=col([t.lg_in for t in turns], float).astype(float),
            lg_out=col([t.lg_out for t in turns], float).astype(float),
            twin=col([t.twin for t in turns], np.intp).astype(np.intp),
            junction=jpt[junc] if count else np.zeros((0, 2)),
            theta_in=directed(s_in, f_in),
            theta_out=directed(s_out, f_out),
            j_out=np.asarray(np.where(f_out, t_out, length[s_out] - t_out)),
            junction_index=junc,
            spine_in=s_in,
            forward_in=f_in,
            spine_out=s_out,
            forward_out=f_out,
        )


def smooth_net(
    net: SpineNet,
    world: World,
    limits: Limits,
    *,
    progress: Callable[[int, int], None] | None = None,
    max_subspirals: int = 8,
) -> SmoothingResult:
    """Smooth every turn of ``net`` (V.D.2) and apply V.D.4's two modifications.

    The outcome of every turn is that of :func:`smooth_turn` (to rounding); the work is
    organised for speed: the ``r_max < r_min`` test on all turns at once, then one
    vectorised exact test of BR1 at ``r_min`` (step 4 when ``r1 = r_min``) for all the
    others, and the full search (steps 3-6) only for the turns where that BR1 meets a
    wall. Twins share one computation; the twin's :class:`SmoothTurn` drives the same
    circle the other way.

    Parameters
    ----------
    net, world, limits
        As for :func:`smooth_turn`.
    progress
        Called as ``progress(done, total)`` with the number of directed turns decided so
        far, non-decreasing, ending with ``(total, total)``.
    max_subspirals
        Largest number of sub-spirals tried in step 6.
    """
    _check_max_subspirals(max_subspirals)
    turns = net.turns
    total = len(turns)
    for pos, turn in enumerate(turns):
        if turn.index != pos:
            raise InvariantError(f"turn at position {pos} has index {turn.index}")
    arr = _NetArrays.of(net)
    pos_all = np.arange(total)
    shared = (arr.twin >= 0) & (arr.twin < pos_all)
    _check_twins(net, arr, np.flatnonzero(shared))
    # The turn whose computation each turn uses.
    source = np.where(shared, arr.twin, pos_all)
    a = np.abs(arr.alpha)
    bad = ~np.isfinite(arr.alpha) | (a == 0.0)
    if bool(np.any(bad)):
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"turn {first}: deflection must be finite and non-zero, got {turns[first].alpha!r}"
        )
    results: dict[int, _Solution | _Failure] = {}
    own = ~shared
    too_large = own & (a >= math.pi)
    for i in np.flatnonzero(too_large).tolist():
        results[i] = _Failure(
            RemovalReason.DEFLECTION_TOO_LARGE,
            f"|alpha| = {math.degrees(a[i]):.6g} deg >= 180 deg (BR1 undefined, V.D.2)",
        )
    live = own & ~too_large
    r_min = np.full(total, math.nan)
    r_min_of = _RMinCache(limits)
    for value in np.unique(a[live]).tolist():
        r_min[live & (a == value)] = r_min_of(value)
    with np.errstate(divide="ignore", invalid="ignore"):
        r_max = np.minimum(arr.lg_in, arr.lg_out) / np.tan(0.5 * a)
    short = live & (r_max < r_min)
    for i in np.flatnonzero(short).tolist():
        results[i] = _Failure(
            RemovalReason.R_MAX_BELOW_R_MIN,
            _short_detail(turns[i], float(r_min[i]), float(r_max[i]), limits),
        )
    rest = np.flatnonzero(live & ~short)
    # Nearly straight turns keep the regions module's chord-closed BR1: full search.
    batchable = rest[a[rest] >= 1e-4]
    index = _WallIndex(world, tree=True)
    batch = _Batch(
        batchable,
        arr.junction[batchable],
        arr.theta_in[batchable],
        arr.alpha[batchable],
        r_min[batchable],
        r_max[batchable],
    )
    clear = _br1_clear_at_r_min(batch, index, limits.r0)
    for i, r in zip(batchable[clear].tolist(), r_min[batchable[clear]].tolist(), strict=True):
        results[i] = _Solution(r, 1, SmoothingMethod.BR1)
    tested = set(batchable.tolist())
    hard = sorted(set(rest.tolist()) - set(batchable[clear].tolist()))
    done_of_source = np.bincount(source, minlength=total)

    def decided() -> int:
        return int(sum(done_of_source[i] for i in results))

    if progress is not None:
        progress(decided(), total)
    for k, i in enumerate(hard, start=1):
        cand = _Candidate(turns[i], turn_frame(net, turns[i]), float(r_min[i]), float(r_max[i]))
        results[i] = _search(cand, index, limits, max_subspirals, br1_at_r_min_collides=i in tested)
        if progress is not None and (k == len(hard) or k % 16 == 0):
            progress(decided(), total)
    smoothed, removed = _assemble(net, arr, source, results)
    if progress is not None:
        progress(total, total)
    return SmoothingResult(smoothed, removed)


def _assemble(
    net: SpineNet,
    arr: _NetArrays,
    source: IntArray,
    results: dict[int, _Solution | _Failure],
) -> tuple[tuple[SmoothTurn, ...], tuple[RemovedTurn, ...]]:
    """The outcome objects of every turn, with the geometry computed in arrays."""
    total = source.shape[0]
    by_source = np.full(total, math.nan)
    for i, res in results.items():
        if isinstance(res, _Solution):
            by_source[i] = res.radius
    radius = by_source[source]
    tan_half = np.tan(0.5 * np.abs(arr.alpha))
    tangent = radius * tan_half
    d = 2.0 * radius * np.sin(0.5 * np.abs(arr.alpha))
    sx = arr.junction[:, 0] - tangent * np.cos(arr.theta_in)
    sy = arr.junction[:, 1] - tangent * np.sin(arr.theta_in)
    ex = arr.junction[:, 0] + tangent * np.cos(arr.theta_out)
    ey = arr.junction[:, 1] + tangent * np.sin(arr.theta_out)
    exit_t = arr.lg_in - tangent
    entry_t = arr.j_out + tangent
    cols = [
        c.tolist()
        for c in (radius, d, sx, sy, ex, ey, exit_t, entry_t, arr.alpha, arr.theta_in,
                  arr.theta_out)
    ]  # fmt: skip
    smoothed: list[SmoothTurn] = []
    removed: list[RemovedTurn] = []
    method_value = {m: m.value for m in SmoothingMethod}
    rows = zip(range(total), source.tolist(), *cols, strict=True)
    for i, src, r, di, sxi, syi, exi, eyi, xt, et, al, thi, tho in rows:
        res = results[src]
        if isinstance(res, _Failure):
            removed.append(RemovedTurn(i, res.reason, res.detail))
            continue
        if res.n == 1:
            spirals: tuple[CubicSpiral, ...] = (CubicSpiral(di, al),)
        else:
            spirals = subspiral_sequence_equal(r, al, res.n)
        smoothed.append(
            SmoothTurn(
                turn=i,
                spirals=spirals,
                radius=r,
                exit_t=xt,
                entry_t=et,
                start=Pose(sxi, syi, thi),
                end=Pose(exi, eyi, tho),
                method=method_value[res.method],
            )
        )
    return tuple(smoothed), tuple(removed)


__all__ = [
    "RemovalReason",
    "RemovedTurn",
    "SmoothTurn",
    "SmoothingMethod",
    "SmoothingResult",
    "smooth_net",
    "smooth_turn",
]
