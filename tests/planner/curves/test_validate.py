"""Mutation and property tests of the path validator.

Good paths (an end piece, a smooth middle line-spiral-line-spiral-line, an end piece, with
cusps) validate with zero violations in an open world and in a world whose walls pass
close to them; then each rule is broken in turn and the validator must report exactly
that kind, at the right s (within the sampling resolution).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon, box

from planner.curves import (
    DEFAULT_TOLERANCES,
    SAMPLE_STEP,
    ArcSegment,
    ArcSpec,
    CubicSpiral,
    D,
    HalfSpiralSegment,
    Line,
    LineSpec,
    Path,
    Piece,
    PieceSpec,
    Segment,
    SegmentSpec,
    SpiralSegment,
    SpiralSpec,
    Violation,
    ViolationKind,
    check,
    d_min,
    place,
    sample_positions,
    validate,
)
from planner.errors import InvariantError
from planner.geometry import Pose
from planner.limits import Limits
from planner.world import World
from tests.budget import examples

K = ViolationKind
LIMITS = Limits(r0=0.25, kappa_max=2.0, kappa_dot_max=5.0)
#: Sampling resolution the validator promises for the position of a reported violation [m].
RES = SAMPLE_STEP
START = Pose(0.0, 0.0, 0.0)
TURN = CubicSpiral.from_radius(1.0, math.pi / 2)  # kappa 1.43 <= 2, kappa_dot 3.45 <= 5


def middle(turn1: CubicSpiral = TURN, turn2: CubicSpiral | None = None) -> tuple[SegmentSpec, ...]:
    """line - spiral - line - spiral - line, turning left then right."""
    t2 = turn2 if turn2 is not None else CubicSpiral(turn1.d, -turn1.alpha)
    return (LineSpec(1.0), SpiralSpec(turn1), LineSpec(2.0), SpiralSpec(t2), LineSpec(1.0))


def good_design(last_direction: int = -1) -> list[PieceSpec]:
    return [
        PieceSpec(-1, (ArcSpec(0.8, 1.0),)),
        PieceSpec(1, middle(), smooth=True),
        PieceSpec(last_direction, (LineSpec(0.5),)),
    ]


Tweak = Callable[[int, int, Pose], Pose]


def assemble(start: Pose, design: Sequence[PieceSpec], tweak: Tweak | None = None) -> Path:
    """Chain the design; ``tweak(piece, segment, pose)`` may move a segment's start.

    Everything after a tweaked start is chained from it, so one tweak breaks exactly one
    joint.
    """
    pieces = []
    pose = start
    for i, spec in enumerate(design):
        segs: list[Segment] = []
        for j, shape in enumerate(spec.specs):
            if tweak is not None:
                pose = tweak(i, j, pose)
            seg = place(shape, pose)
            segs.append(seg)
            pose = seg.end(spec.direction)
        pieces.append(Piece(spec.direction, tuple(segs), spec.smooth))
    return Path(tuple(pieces))


def seg_start_s(path: Path, piece: int, segment: int) -> float:
    for loc in path.locations():
        if (loc.piece, loc.segment) == (piece, segment):
            return loc.s_start
    raise AssertionError("no such segment")


def kinds(vs: Sequence[Violation]) -> set[ViolationKind]:
    return {v.kind for v in vs}


def dense(seg: Segment, direction: int, step: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    n = max(2, math.ceil(seg.length / step) + 1)
    s = np.linspace(0.0, seg.length, n)
    return s, seg.poses(s, direction)[:, :2]


def translated(path: Path, dx: float, dy: float) -> Path:
    def mv(p: Pose) -> Pose:
        return Pose(p.x + dx, p.y + dy, p.theta)

    pieces = []
    for pc in path.pieces:
        segs = tuple(replace(seg, start=mv(seg.start)) for seg in pc.segments)
        pieces.append(Piece(pc.direction, segs, pc.smooth))
    return Path(tuple(pieces))


@dataclass(frozen=True)
class Scene:
    """A world, the same free space as a shapely polygon (the independent reference)."""

    world: World
    free: Polygon


def make_scene(boundary: Polygon, obstacles: Sequence[Polygon] = ()) -> Scene:
    def ring(p: Polygon) -> np.ndarray:
        return np.asarray(p.exterior.coords)[:-1]

    world = World.from_polygons(ring(boundary), [ring(o) for o in obstacles])
    free = boundary
    for o in obstacles:
        free = free.difference(o)
    return Scene(world, free)


GOOD = assemble(START, good_design())
OPEN = make_scene(box(-30.0, -30.0, 30.0, 30.0))


def _near_scene() -> Scene:
    """Walls 0.32 m (r0 + 7 cm) beyond the path's extent, and a box 0.3-0.4 m from it."""
    pts = GOOD.sample(0.005).points()
    line = LineString(pts)
    lo = pts.min(axis=0) - 0.32
    hi = pts.max(axis=0) + 0.32
    for cx in np.arange(lo[0] + 0.5, hi[0] - 0.5, 0.05):
        for cy in np.arange(lo[1] + 0.5, hi[1] - 0.5, 0.05):
            b = box(cx - 0.2, cy - 0.2, cx + 0.2, cy + 0.2)
            if 0.3 <= b.distance(line) <= 0.4 and b.buffer(0.4).within(box(*lo, *hi)):
                return make_scene(box(*lo, *hi), [b])
    raise AssertionError("no spot for the obstacle")


NEAR = _near_scene()


def shapely_distance(scene: Scene, pts: np.ndarray) -> np.ndarray:
    return np.asarray(shapely.distance(scene.free.boundary, shapely.points(pts)))


def shapely_inside(scene: Scene, pts: np.ndarray) -> np.ndarray:
    return np.asarray(shapely.covers(scene.free, shapely.points(pts)))


# --- good paths --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("scene", "last"), [(OPEN, 1), (OPEN, -1), (NEAR, -1)], ids=["open", "open-cusp", "near"]
)
def test_good_paths_have_no_violation(scene: Scene, last: int) -> None:
    path = assemble(START, good_design(last))
    assert validate(path, scene.world, LIMITS) == []
    check(path, scene.world, LIMITS)


def test_the_near_scene_is_really_near() -> None:
    d = shapely_distance(NEAR, GOOD.sample(0.002).points())
    assert LIMITS.r0 < d.min() < LIMITS.r0 + 0.1


@settings(max_examples=examples(15))
@given(
    st.floats(0.3, 2.0), st.floats(0.3, 2.0), st.floats(0.3, 2.0),
    st.floats(0.3, 2.5), st.floats(-2.5, -0.3), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
    st.floats(0.05, 1.0), st.floats(0.5, 2.0),
)
def test_random_good_paths_validate(
    l1: float, l2: float, l3: float, a1: float, a2: float, u1: float, u2: float,
    arc_len: float, arc_k: float,
) -> None:
    # Spirals of at least the minimum size d_min (4.13) meet both limits.
    t1 = CubicSpiral.from_size(d_min(a1, LIMITS.kappa_max, LIMITS.kappa_dot_max) * (1 + u1), a1)
    t2 = CubicSpiral.from_size(d_min(-a2, LIMITS.kappa_max, LIMITS.kappa_dot_max) * (1 + u2), a2)
    design = [
        PieceSpec(-1, (ArcSpec(arc_len, arc_k),)),
        PieceSpec(
            1, (LineSpec(l1), SpiralSpec(t1), LineSpec(l2), SpiralSpec(t2), LineSpec(l3)), True
        ),
        PieceSpec(-1, (LineSpec(0.5), )),
    ]
    assert validate(assemble(START, design), OPEN.world, LIMITS) == []


# --- continuity -------------------------------------------------------------------------------

JOINTS = [(1, 0), (1, 1), (1, 2), (1, 4), (2, 0)]


@settings(max_examples=examples(25))
@given(st.sampled_from(JOINTS), st.floats(2e-6, 0.1), st.floats(-math.pi, math.pi))
def test_shifted_start_is_a_position_gap_at_that_joint(
    joint: tuple[int, int], size: float, angle: float
) -> None:
    def tweak(i: int, j: int, p: Pose) -> Pose:
        if (i, j) == joint:
            return Pose(p.x + size * math.cos(angle), p.y + size * math.sin(angle), p.theta)
        return p

    path = assemble(START, good_design(), tweak)
    vs = validate(path, OPEN.world, LIMITS)
    assert [v.kind for v in vs] == [K.POSITION_GAP]
    assert (vs[0].piece, vs[0].segment) == joint
    assert vs[0].s == pytest.approx(seg_start_s(path, *joint), abs=1e-12)


def test_fixed_shift_of_1mm_and_tolerance_edge() -> None:
    for size, expect in ((1e-3, [K.POSITION_GAP]), (0.5e-6, [])):
        def tweak(i: int, j: int, p: Pose, size: float = size) -> Pose:
            return Pose(p.x, p.y + size, p.theta) if (i, j) == (1, 2) else p

        path = assemble(START, good_design(), tweak)
        assert [v.kind for v in validate(path, OPEN.world, LIMITS)] == expect


@settings(max_examples=examples(25))
@given(st.sampled_from(JOINTS), st.floats(2e-6, 0.05), st.sampled_from([1.0, -1.0]))
def test_rotated_heading_is_a_heading_gap_at_that_joint(
    joint: tuple[int, int], size: float, sign: float
) -> None:
    def tweak(i: int, j: int, p: Pose) -> Pose:
        return Pose(p.x, p.y, p.theta + sign * size) if (i, j) == joint else p

    path = assemble(START, good_design(), tweak)
    vs = validate(path, OPEN.world, LIMITS)
    assert [v.kind for v in vs] == [K.HEADING_GAP]
    assert (vs[0].piece, vs[0].segment) == joint
    assert vs[0].s == pytest.approx(seg_start_s(path, *joint), abs=1e-12)


def test_heading_wraps_around_pi() -> None:
    # The same heading written as pi and -pi is continuous.
    line = Line(Pose(0.0, 0.0, math.pi), 1.0)
    nxt = Line(Pose(-1.0, 0.0, -math.pi), 1.0)
    path = Path((Piece(1, (line, nxt), smooth=True),))
    assert validate(path, OPEN.world, LIMITS) == []


@settings(max_examples=examples(20))
@given(st.floats(0.05, 1.0), st.floats(0.1, 2.0).flatmap(lambda k: st.sampled_from([k, -k])))
def test_arc_spliced_into_the_smooth_piece_is_a_curvature_jump(length: float, k: float) -> None:
    design = good_design()
    mid = list(design[1].specs)
    mid.insert(1, ArcSpec(length, k))  # line -> arc -> spiral
    design[1] = PieceSpec(1, tuple(mid), smooth=True)
    path = assemble(START, design)
    vs = validate(path, OPEN.world, LIMITS)
    assert [v.kind for v in vs] == [K.CURVATURE_JUMP, K.CURVATURE_JUMP]
    a = seg_start_s(path, 1, 1)
    assert [v.s for v in vs] == pytest.approx([a, a + length], abs=1e-12)
    assert [v.segment for v in vs] == [1, 2]


def test_curvature_may_jump_between_pieces_and_in_a_stop() -> None:
    # piece 0 ends on an arc (kappa 1), piece 1 starts on a line: the robot stops there.
    assert GOOD.pieces[0].segments[0].kappa(0.8)[0] == 1.0
    design = good_design()
    design.insert(1, PieceSpec(-1, (ArcSpec(0.3, -1.5),)))  # stop without a cusp
    assert validate(assemble(START, design), OPEN.world, LIMITS) == []


def test_curvature_jump_in_an_end_piece() -> None:
    design = good_design()
    design[0] = PieceSpec(-1, (ArcSpec(0.8, 1.0), LineSpec(0.3)))
    path = assemble(START, design)
    vs = validate(path, OPEN.world, LIMITS)
    assert [(v.kind, v.piece, v.segment) for v in vs] == [(K.CURVATURE_JUMP, 0, 1)]
    assert vs[0].s == pytest.approx(0.8)


# --- curvature limits -------------------------------------------------------------------------


@settings(max_examples=examples(20))
@given(st.floats(1e-6, 1.0), st.sampled_from([1.0, -1.0]))
def test_arc_over_kappa_max(excess: float, sign: float) -> None:
    design = good_design()
    k = sign * LIMITS.kappa_max * (1.0 + excess)
    design[0] = PieceSpec(-1, (ArcSpec(0.4, k),))
    vs = validate(assemble(START, design), OPEN.world, LIMITS)
    assert [(v.kind, v.s, v.piece, v.segment) for v in vs] == [(K.KAPPA_MAX, 0.0, 0, 0)]


def test_arc_at_exactly_kappa_max_is_fine() -> None:
    design = good_design()
    design[0] = PieceSpec(-1, (ArcSpec(0.4, -LIMITS.kappa_max),))
    assert validate(assemble(START, design), OPEN.world, LIMITS) == []


def spiral_of_length(length: float, alpha: float) -> CubicSpiral:
    return CubicSpiral.from_size(length * D(abs(alpha)), alpha)


@settings(max_examples=examples(20))
@given(st.floats(1e-5, 0.25), st.floats(math.radians(200), math.radians(270)))
def test_spiral_over_kappa_max_only(excess: float, alpha: float) -> None:
    # kappa_peak = 3 alpha / (2 l): pick l for the wanted peak; with a large deflection the
    # spiral is long enough that kappa_dot = 4 kappa_peak / l stays within its bound.
    kp = LIMITS.kappa_max * (1.0 + excess)
    length = 1.5 * alpha / kp
    assert 4.0 * kp / length <= LIMITS.kappa_dot_max
    sp = spiral_of_length(length, alpha)
    design = good_design()
    design[1] = PieceSpec(1, middle(sp), smooth=True)
    path = assemble(START, design)
    vs = validate(path, OPEN.world, LIMITS)
    assert [(v.kind, v.piece, v.segment) for v in vs] == [(K.KAPPA_MAX, 1, 1), (K.KAPPA_MAX, 1, 3)]
    # reported at the peak, the middle of each spiral
    assert vs[0].s == pytest.approx(seg_start_s(path, 1, 1) + length / 2, abs=RES)
    assert vs[1].s == pytest.approx(seg_start_s(path, 1, 3) + length / 2, abs=RES)


@settings(max_examples=examples(20))
@given(st.floats(0.0, 1.0))
def test_too_short_spiral_breaks_kappa_dot_max_only(u: float) -> None:
    alpha = math.pi / 2
    # kappa_peak <= kappa_max needs l >= 3 alpha / (2 kappa_max); kappa_dot_peak <=
    # kappa_dot_max needs l >= sqrt(6 alpha / kappa_dot_max). Stay between the two.
    lo = 1.5 * alpha / LIMITS.kappa_max
    hi = math.sqrt(6.0 * alpha / LIMITS.kappa_dot_max)
    length = lo + u * (hi - lo) * 0.999
    sp = spiral_of_length(length, alpha)
    assert abs(sp.kappa_peak) <= LIMITS.kappa_max * (1 + 1e-12)
    assert sp.kappa_dot_peak > LIMITS.kappa_dot_max
    design = good_design()
    design[1] = PieceSpec(1, middle(turn1=sp, turn2=TURN.__class__(TURN.d, -TURN.alpha)), True)
    path = assemble(START, design)
    vs = validate(path, OPEN.world, LIMITS)
    assert [(v.kind, v.piece, v.segment) for v in vs] == [(K.KAPPA_DOT_MAX, 1, 1)]
    assert vs[0].s == pytest.approx(seg_start_s(path, 1, 1), abs=RES)


def test_kappa_dot_is_not_limited_outside_the_smooth_piece() -> None:
    alpha = math.pi / 2
    sp = spiral_of_length(1.2, alpha)
    assert sp.kappa_dot_peak > LIMITS.kappa_dot_max
    design = good_design()
    design[2] = PieceSpec(-1, (SpiralSpec(sp),))
    assert validate(assemble(START, design), OPEN.world, LIMITS) == []


# --- the smooth piece -------------------------------------------------------------------------


def test_backward_middle_piece() -> None:
    design = good_design()
    design[1] = PieceSpec(-1, middle(), smooth=True)
    path = assemble(START, design)
    vs = validate(path, OPEN.world, LIMITS)
    assert [(v.kind, v.piece) for v in vs] == [(K.BACKWARD_SMOOTH_PIECE, 1)]
    assert vs[0].s == pytest.approx(0.8)


def test_two_smooth_pieces() -> None:
    # Two smooth pieces with a stop between them (a path bridged over a junction whose
    # turns were all removed) are a path; exactly one is asked for where the net connects.
    design = good_design(last_direction=1)
    design[2] = replace(design[2], smooth=True)
    path = assemble(START, design)
    assert validate(path, OPEN.world, LIMITS) == []
    vs = validate(path, OPEN.world, LIMITS, single_smooth=True)
    assert [(v.kind, v.piece) for v in vs] == [(K.SMOOTH_PIECE_COUNT, 2)]
    assert vs[0].s == pytest.approx(path.pieces[0].length + path.pieces[1].length)
    assert validate(path, OPEN.world, LIMITS, require_smooth_middle=False) == []


def test_no_smooth_piece() -> None:
    design = good_design()
    design[1] = replace(design[1], smooth=False)
    path = assemble(START, design)
    vs = validate(path, OPEN.world, LIMITS)
    assert [(v.kind, v.s, v.piece) for v in vs] == [(K.SMOOTH_PIECE_COUNT, 0.0, None)]
    assert "at least one" in vs[0].detail
    assert validate(path, OPEN.world, LIMITS, require_smooth_middle=False) == []


# --- clearance and free space -----------------------------------------------------------------


def _check_worst_points(path: Path, scene: Scene, vs: Sequence[Violation]) -> None:
    """Reported CLEARANCE segments are exactly the ones too close, at their worst point."""
    reported = {(v.piece, v.segment): v for v in vs if v.kind is K.CLEARANCE}
    for loc in path.locations():
        _, pts = dense(loc.item, loc.direction)
        d = shapely_distance(scene, pts)
        key = (loc.piece, loc.segment)
        if d.min() < LIMITS.r0 - 1e-3:
            assert key in reported, f"segment {key} at {d.min():.4f} m not reported"
        if d.min() > LIMITS.r0 + 1e-3:
            assert key not in reported, f"segment {key} at {d.min():.4f} m reported"
        if key in reported:
            v = reported[key]
            p = loc.item.poses(v.s - loc.s_start, loc.direction)[:, :2]
            # The reported point is (one of) the worst, to the sampling resolution.
            assert shapely_distance(scene, p)[0] <= d.min() + 1e-3


@settings(max_examples=examples(12))
@given(st.floats(1e-3, 0.2), st.sampled_from(["down", "up", "left", "right"]))
def test_path_moved_within_r0_of_a_wall(deficit: float, side: str) -> None:
    # Near scene: the walls are 0.32 m beyond the extremes of the path.
    shift = 0.32 - LIMITS.r0 + deficit
    dx, dy = {"down": (0, -shift), "up": (0, shift), "left": (-shift, 0), "right": (shift, 0)}[side]
    path = translated(GOOD, dx, dy)
    vs = validate(path, NEAR.world, LIMITS)
    assert kinds(vs) == {K.CLEARANCE}
    _check_worst_points(path, NEAR, vs)


@settings(max_examples=examples(12))
@given(st.floats(0.02, 0.6), st.sampled_from(["down", "up", "left", "right"]))
def test_path_run_outside_the_boundary(extra: float, side: str) -> None:
    shift = 0.32 + extra
    dx, dy = {"down": (0, -shift), "up": (0, shift), "left": (-shift, 0), "right": (shift, 0)}[side]
    path = translated(GOOD, dx, dy)
    vs = validate(path, NEAR.world, LIMITS)
    assert kinds(vs) == {K.CLEARANCE, K.OUTSIDE_FREE_SPACE}
    _check_worst_points(path, NEAR, vs)
    outside = {(v.piece, v.segment): v for v in vs if v.kind is K.OUTSIDE_FREE_SPACE}
    for loc in path.locations():
        s, pts = dense(loc.item, loc.direction)
        out = ~shapely_inside(NEAR, pts)
        key = (loc.piece, loc.segment)
        # a segment more than a sample step outside must be reported
        deep = shapely_distance(NEAR, pts) > RES
        if np.any(out & deep):
            assert key in outside
        if key in outside:
            at = outside[key].s - loc.s_start
            p = loc.item.poses(at, loc.direction)[:, :2]
            # the reported point is outside (or on a wall, to rounding) ...
            assert ~shapely_inside(NEAR, p)[0] or shapely_distance(NEAR, p)[0] <= 1e-9
            # ... and the first sample out: the dense grid leaves no more than a sample step
            # before it
            first = s[np.argmax(out)]
            assert first - RES - 1e-9 <= at <= first + RES


@settings(max_examples=examples(12))
@given(st.floats(0.15, 0.85), st.floats(0.02, 0.3), st.floats(-0.9, 0.9))
def test_path_through_an_obstacle(where: float, half: float, frac: float) -> None:
    seg = GOOD.pieces[1].segments[2]  # the 2 m line in the middle
    assert isinstance(seg, Line)
    c = seg.poses(where * seg.length, 1)[0]
    offset = frac * half  # the box still straddles the line
    obstacle = box(c[0] - half + offset, c[1] - half, c[0] + half + offset, c[1] + half)
    scene = make_scene(box(-30, -30, 30, 30), [obstacle])
    vs = validate(GOOD, scene.world, LIMITS)
    assert kinds(vs) == {K.CLEARANCE, K.OUTSIDE_FREE_SPACE}
    on_line = [v for v in vs if (v.piece, v.segment) == (1, 2)]
    assert {v.kind for v in on_line} == {K.CLEARANCE, K.OUTSIDE_FREE_SPACE}
    clearance = next(v for v in on_line if v.kind is K.CLEARANCE)
    assert "clearance 0 m (exact)" in clearance.detail
    # the first point inside the obstacle, analytically from shapely
    a, b = seg.endpoints(1)
    hit = LineString([a, b]).intersection(obstacle)
    entry = min(Point(a).distance(Point(q)) for q in np.asarray(hit.coords))
    s0 = seg_start_s(GOOD, 1, 2)
    outside = next(v for v in on_line if v.kind is K.OUTSIDE_FREE_SPACE)
    assert s0 + entry - 1e-9 <= outside.s <= s0 + entry + RES
    _check_worst_points(GOOD, scene, vs)


@settings(max_examples=examples(12))
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_path_wholly_inside_an_obstacle_far_from_its_walls(fx: float, fy: float) -> None:
    # Every segment keeps more than r0 from every wall, so no clearance rule fires and the
    # one-point free-space decision for proven-clear segments is what must catch it.
    pts = GOOD.sample(0.01).points()
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    margin = 1.5
    obstacle = box(lo[0] - margin, lo[1] - margin, hi[0] + margin, hi[1] + margin)
    dx, dy = fx * (margin - 1.0), fy * (margin - 1.0)
    scene = make_scene(box(-30, -30, 30, 30), [obstacle])
    path = translated(GOOD, dx, dy)
    vs = validate(path, scene.world, LIMITS)
    assert kinds(vs) == {K.OUTSIDE_FREE_SPACE}
    reported = {(v.piece, v.segment) for v in vs}
    assert reported == {(loc.piece, loc.segment) for loc in path.locations()}
    for v in vs:
        loc = next(x for x in path.locations() if (x.piece, x.segment) == (v.piece, v.segment))
        assert v.s == pytest.approx(loc.s_start)
        assert not shapely_inside(scene, loc.item.poses(0.0, loc.direction)[:, :2])[0]


def test_thin_wall_between_samples_is_caught_exactly_on_lines() -> None:
    seg = GOOD.pieces[1].segments[2]
    c = seg.poses(1.0, 1)[0]
    # 2 mm thick: line samples 1 cm apart can all miss it, the exact clearance does not.
    wall = box(c[0] - 0.5, c[1] - 0.001 + 0.0043, c[0] + 0.5, c[1] + 0.001 + 0.0043)
    scene = make_scene(box(-30, -30, 30, 30), [wall])
    vs = validate(GOOD, scene.world, LIMITS)
    assert K.CLEARANCE in kinds(vs)
    assert any(
        v.kind is K.CLEARANCE and (v.piece, v.segment) == (1, 2) and "clearance 0 m" in v.detail
        for v in vs
    )


# --- malformed input, check() -----------------------------------------------------------------


def test_bad_segments_are_reported_and_skipped() -> None:
    pieces = list(GOOD.pieces)
    pieces[2] = Piece(-1, (Line(pieces[2].start, -0.5),))
    vs = validate(Path(tuple(pieces)), OPEN.world, LIMITS)
    assert [(v.kind, v.piece, v.segment) for v in vs] == [(K.BAD_SEGMENT, 2, 0)]
    pieces[2] = Piece(0, GOOD.pieces[2].segments)
    vs = validate(Path(tuple(pieces)), OPEN.world, LIMITS)
    assert [(v.kind, v.piece) for v in vs] == [(K.BAD_SEGMENT, 2)]
    pieces[2] = Piece(-1, ())
    vs = validate(Path(tuple(pieces)), OPEN.world, LIMITS)
    assert [(v.kind, v.piece) for v in vs] == [(K.BAD_SEGMENT, 2)]
    arc = ArcSegment(GOOD.start, 0.8, 0.0)
    pieces[0] = Piece(-1, (arc,))
    assert K.BAD_SEGMENT in kinds(validate(Path(tuple(pieces)), OPEN.world, LIMITS))
    assert kinds(validate(Path(()), OPEN.world, LIMITS)) == {K.BAD_SEGMENT}


def test_every_violation_is_reported_at_once() -> None:
    def tweak(i: int, j: int, p: Pose) -> Pose:
        if (i, j) == (1, 2):
            return Pose(p.x + 0.01, p.y, p.theta + 0.01)
        return p

    design = good_design()
    design[0] = PieceSpec(-1, (ArcSpec(0.4, 3.0),))
    design[2] = replace(design[2], smooth=True)
    path = assemble(START, design, tweak)
    vs = validate(path, OPEN.world, LIMITS, single_smooth=True)
    assert kinds(vs) == {
        K.KAPPA_MAX, K.POSITION_GAP, K.HEADING_GAP, K.SMOOTH_PIECE_COUNT,
        K.BACKWARD_SMOOTH_PIECE,
    }
    assert [v.s for v in vs] == sorted(v.s for v in vs)
    with pytest.raises(InvariantError) as info:
        check(path, OPEN.world, LIMITS, single_smooth=True)
    text = str(info.value)
    for v in vs:
        assert v.kind.name in text
    assert f"{len(vs)} rule(s)" in text


def test_tolerances_are_the_documented_ones() -> None:
    t = DEFAULT_TOLERANCES
    assert (t.position, t.heading, t.curvature, t.sample_step) == (1e-6, 1e-6, 1e-6, 0.01)


@settings(max_examples=examples(10))
@given(st.floats(1e-6, 4e-5), st.floats(0.2, 0.8))
def test_spiral_dip_between_the_samples_is_found(delta: float, frac: float) -> None:
    # A spike whose tip reaches within r0 - delta of the spiral between two 1 cm samples:
    # both samples are clear, the spiral is not.
    sp = CubicSpiral.from_radius(1.2, math.pi)
    coarse = sample_positions(sp.length, SAMPLE_STEP)
    k = int(frac * len(coarse))
    s_star = 0.5 * (coarse[k] + coarse[k + 1])
    # start heading chosen so that the tangent at s_star is the x axis (the spike is axis
    # aligned, as every wall of a rectilinear world)
    seg = SpiralSegment(Pose(0.0, 0.0, -float(sp.theta(s_star)[0])), sp)
    p = seg.poses(s_star, 1)[0]
    r0 = LIMITS.r0
    spike = box(p[0] - 5e-4, p[1] - r0 + delta - 1.0, p[0] + 5e-4, p[1] - r0 + delta)
    scene = make_scene(box(-10, -10, 10, 10), [spike])
    assert shapely_distance(scene, seg.poses(coarse, 1)[:, :2]).min() > r0  # the premise
    path = Path((Piece(1, (seg,), smooth=True),))
    vs = validate(path, scene.world, Limits(r0, 10.0, 100.0))
    assert [(v.kind, v.segment) for v in vs] == [(K.CLEARANCE, 0)]
    assert vs[0].s == pytest.approx(s_star, abs=1e-3)


BLOCK = make_scene(box(-10, -10, 10, 10), [box(-0.5, -0.5, 0.5, 0.5)])


@settings(max_examples=examples(60))
@given(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(-math.pi, math.pi),
       st.floats(0.3, 3.0), st.floats(0.2, 4.8), st.sampled_from([1.0, -1.0]),
       st.sampled_from([1, -1]))
def test_spiral_clearance_verdict_is_the_dense_one(x: float, y: float, theta: float,
                                                   d: float, a: float, sign: float,
                                                   direction: int) -> None:
    """A spiral, driven either way near an obstacle, breaks the clearance rule exactly when
    its dense samples (0.5 mm apart) come closer than r0: the BR2 proof never hides a
    violation, and never invents one."""
    sp = CubicSpiral(d, sign * a)
    seg = SpiralSegment(Pose(x, y, theta), sp)
    # Samples 0.5 mm apart miss the true least distance by at most 0.25 mm (the distance
    # is 1-Lipschitz along the arc length), well inside the 1 mm margin assumed below, so
    # they decide the truth exactly.
    pts = seg.poses(np.linspace(0.0, sp.length, int(sp.length / 5e-4) + 2), direction)[:, :2]
    inside = shapely_inside(BLOCK, pts)
    dist = shapely_distance(BLOCK, pts)
    # Away from the borderline, where those samples decide the truth.
    assume(bool(inside.all()) or not bool(inside.any()))
    assume(abs(float(dist.min()) - LIMITS.r0) > 1e-3)
    path = Path((Piece(direction, (seg,), smooth=direction > 0),))
    kinds = {v.kind for v in validate(path, BLOCK.world, Limits(LIMITS.r0, 100.0, 1e4),
                                      require_smooth_middle=False)}
    assert (K.CLEARANCE in kinds) == (float(dist.min()) < LIMITS.r0)
    assert (K.OUTSIDE_FREE_SPACE in kinds) == (not bool(inside.all()))


# --- half-spirals: an arc joined to a line -----------------------------------------------------


def _joined(k: float, half_length: float, arc_length: float = 0.8, start: Pose = START
            ) -> Path:
    """A smooth piece: an arc of curvature ``k``, the second half of the cubic spiral of
    peak ``k`` and half length ``half_length`` (curvature down to 0), a line."""
    alpha = 4.0 * k * half_length / 3.0  # deflection of the whole spiral (4.5)
    sp = CubicSpiral.from_size(2.0 * half_length * D(abs(alpha)), alpha)
    arc = ArcSegment(start, arc_length, k)
    half = HalfSpiralSegment(arc.end(1), sp, False)
    line = Line(half.end(1), 1.0)
    return Path((Piece(1, (arc, half, line), smooth=True),))


@settings(max_examples=examples(20))
@given(st.floats(0.3, 1.9).flatmap(lambda k: st.sampled_from([k, -k])), st.floats(1.0, 1.5))
def test_an_arc_joined_by_a_half_spiral_is_c2(k: float, stretch: float) -> None:
    """The half of least length for kappa_dot_max (``2 |k| / kappa_dot_max``) or longer
    joins the arc and the line without a curvature jump; shorter, it breaks
    kappa_dot_max at that segment only."""
    least = 2.0 * abs(k) / LIMITS.kappa_dot_max
    assert validate(_joined(k, least * stretch * (1.0 + 1e-12)), OPEN.world, LIMITS) == []
    vs = validate(_joined(k, least / stretch * 0.999), OPEN.world, LIMITS)
    assert [(v.kind, v.piece, v.segment) for v in vs] == [(K.KAPPA_DOT_MAX, 0, 1)]


def test_a_half_spiral_of_another_peak_is_a_curvature_jump() -> None:
    path = _joined(1.0, 1.0)
    arc, half, line = path.pieces[0].segments
    other = ArcSegment(arc.start, arc.length, 1.2)
    bad = Path((Piece(1, (other, replace(half, start=other.end(1)),
                          replace(line, start=replace(half, start=other.end(1)).end(1))),
                      smooth=True),))
    assert kinds(validate(bad, OPEN.world, LIMITS)) == {K.CURVATURE_JUMP}


@settings(max_examples=examples(30))
@given(st.floats(0.0, 1.0), st.floats(-0.15, 0.4), st.floats(0.05, 0.3),
       st.sampled_from([1.0, -1.0]))
def test_half_spiral_clearance_matches_the_distance_to_a_box(u: float, off: float,
                                                             size: float, side: float
                                                             ) -> None:
    """A box beside the half-spiral breaks r0 exactly where the curve comes closer than
    r0 to it (its bound, a triangle, may be blocked while the curve is clear)."""
    path = _joined(1.2, 0.6, arc_length=0.3)
    half = path.pieces[0].segments[1]
    p = half.poses([u * half.length], 1)[0]
    n = np.array([-math.sin(p[2]), math.cos(p[2])])
    c = p[:2] + side * n * (LIMITS.r0 + off + size)
    scene = make_scene(box(-30.0, -30.0, 30.0, 30.0),
                       [box(c[0] - size, c[1] - size, c[0] + size, c[1] + size)])
    _, pts = dense(half, 1, 1e-4)
    d_half = float(shapely_distance(scene, pts).min())
    others = [seg for j, seg in enumerate(path.pieces[0].segments) if j != 1]
    assume(all(float(shapely_distance(scene, dense(seg, 1, 1e-3)[1]).min()) > LIMITS.r0 + 1e-2
               for seg in others))
    assume(abs(d_half - LIMITS.r0) > 2e-3)
    assume(bool(np.all(shapely_inside(scene, pts))))
    vs = validate(path, scene.world, LIMITS)
    got = [(v.kind, v.segment) for v in vs]
    assert got == ([(K.CLEARANCE, 1)] if d_half < LIMITS.r0 else [])
