"""Direct joins: one smooth piece of lines and cubic spirals from a pose at rest into G."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.config import load_config
from planner.curves import Path, validate
from planner.curves.dubins import dubins_lengths
from planner.curves.path import ArcSegment, HalfSpiralSegment, Line, Piece, SpiralSegment, place
from planner.curves.spiral import ALPHA_MAX, CubicSpiral, D, d_min
from planner.endportions import Maneuvers
from planner.geometry import Pose, wrap_angle
from planner.query import QueryPlanner
from planner.query.cost import CostModel
from planner.query.direct import (
    _A2,
    _CUSP,
    _K1,
    _K2,
    _LINE_TOL,
    _NO_GRID,
    _NO_TURN,
    _ROOT_STEPS,
    _ROOT_TOL,
    _TLT_SCALES,
    GRID_STEP,
    SIZE_SCALES,
    Rest,
    _cusp_turn,
    _specs,
    _tables,
    direct_join,
    join_candidates,
    join_shapes,
    least_turn,
)
from planner.query.near import backing_rests
from planner.roadmaps import build_smooth_net
from planner.world import World
from tests.budget import examples

CFG = load_config(None)
LIMITS = CFG.limits()

# An empty 40 x 40 m room: the shapes' geometry alone decides, far from every wall.
OPEN = World.from_polygons([[-20, -20], [20, -20], [20, 20], [-20, 20]], name="open")

poses = st.builds(Pose, st.floats(-4.0, 4.0), st.floats(-4.0, 4.0),
                  st.floats(-math.pi, math.pi))


def _close(a: Pose, b: Pose, tol: float = 1e-6) -> bool:
    return a.distance_to(b) <= tol and abs(wrap_angle(a.theta - b.theta)) <= tol


@settings(max_examples=examples(60))
@given(poses, poses)
def test_every_shape_ends_at_the_goal_and_keeps_the_limits(p: Pose, g: Pose) -> None:
    """Every line-spiral-line and spiral-line-spiral join the solver gives, built, starts
    at ``p``, ends at ``g`` with its heading, has about the length the solver gave, and is
    one smooth piece the validator accepts (continuity, curvature, curvature rate)."""
    assume(p.distance_to(g) > 0.1)
    rows = join_shapes(p, g, LIMITS.kappa_max, LIMITS.kappa_dot_max)
    assume(rows.shape[0] > 0)
    for row in rows[:6]:
        specs = _specs(row, LIMITS.kappa_max, LIMITS.kappa_dot_max)
        if specs is None:  # a tabled size below the least one: never built
            continue
        piece = Piece.chain(p, 1, specs, smooth=True)
        assert _close(piece.end, g), (piece.end, g)
        # The solver's length comes from a table of D (4.3), interpolated: it orders the
        # candidates; the cost of a join is its built length.
        assert piece.length == pytest.approx(float(row[-1]), rel=1e-4)
        # The validator's own rules, away from the walls (the room is 40 m wide).
        assume(max(abs(p.x), abs(p.y)) + piece.length < 19.0)
        assert [str(v) for v in validate(Path((piece,)), OPEN, LIMITS,
                                         single_smooth=True)] == []


far_poses = st.builds(Pose, st.floats(-12.0, 12.0), st.floats(-12.0, 12.0),
                      st.floats(-math.pi, math.pi))


@settings(max_examples=examples(200))
@given(poses, st.one_of(poses, far_poses),
       st.sampled_from([(False, False), (True, False), (False, True), (True, True)]),
       st.sampled_from([(2.0, 8.0), (2.0, 4.0), (1.0, 1.0), (4.0, 30.0)]))
def test_the_line_window_loses_no_join(p: Pose, g: Pose, cusps: tuple[bool, bool],
                                       bounds: tuple[float, float]) -> None:
    """Searching the roots of the spiral-line-spiral joins only where their line can
    point (``_line_window``) gives exactly the rows of the search over every first
    deflection, near and far, at rest and at cusps, for several robots."""
    kappa_max, kappa_dot_max = bounds
    t = _tables(kappa_max, kappa_dot_max)
    turn = _cusp_turn(kappa_max, kappa_dot_max)
    args = (p.x, p.y, p.theta, g.x, g.y, g.theta, t.size, t.ratio, np.array(SIZE_SCALES),
            _TLT_SCALES, GRID_STEP, ALPHA_MAX, _LINE_TOL, _ROOT_STEPS, _ROOT_TOL,
            _NO_TURN if turn is None else turn.params, turn is not None and cusps[0],
            turn is not None and cusps[1], *_NO_GRID)
    full = join_candidates(*args, False)
    windowed = join_candidates(*args, True)
    order = np.lexsort(full.T[::-1])
    assert windowed.shape == full.shape
    np.testing.assert_array_equal(windowed[np.lexsort(windowed.T[::-1])], full[order])


@settings(max_examples=examples(30))
@given(poses, poses)
def test_shapes_come_shortest_first_and_never_below_the_bounds(p: Pose, g: Pose) -> None:
    """The shapes come shortest first, none shorter than Dubins' shortest forward path
    of curvature ``kappa_max`` (so neither than the distance) or than :func:`least_turn`
    (the lower bounds that order the pairs of rests), from rest or at cusps."""
    a, b = np.array([[p.x, p.y, p.theta]]), np.array([[g.x, g.y, g.theta]])
    dubins = dubins_lengths(a, b, LIMITS.r_turn_min)[0]
    assert dubins >= p.distance_to(g) - 1e-9
    for cusps in ((False, False), (True, False), (False, True), (True, True)):
        rows = join_shapes(p, g, LIMITS.kappa_max, LIMITS.kappa_dot_max, cusps=cusps)
        lengths = rows[:, -1]
        assert np.all(np.diff(lengths) >= 0.0)
        assert np.all(lengths >= dubins - 1e-9)
        bound = least_turn(a, b, LIMITS, np.array([any(cusps)]))[0]
        assert np.all(lengths >= bound - 1e-9)


@settings(max_examples=examples(60))
@given(poses, poses, st.sampled_from([(True, False), (False, True), (True, True)]))
def test_joins_at_cusps_end_at_the_goal_keep_the_limits_and_the_bound(
        p: Pose, g: Pose, cusps: tuple[bool, bool]) -> None:
    """With a cusp at either end, every shape the solver gives, built, ends at ``g``, has
    the solver's length, is one smooth piece the validator accepts, and is no shorter
    than :func:`least_turn` at a cusp; a turn next to a cusp is a cusp turn: an arc of
    curvature ``kappa_max`` and a half-spiral, or a half-spiral alone."""
    assume(p.distance_to(g) > 0.1)
    rows = join_shapes(p, g, LIMITS.kappa_max, LIMITS.kappa_dot_max, cusps=cusps)
    bound = least_turn(np.array([[p.x, p.y, p.theta]]), np.array([[g.x, g.y, g.theta]]),
                       LIMITS, np.array([True]))[0]
    assert np.all(rows[:, -1] >= bound - 1e-9)
    for row in rows[:6]:
        specs = _specs(row, LIMITS.kappa_max, LIMITS.kappa_dot_max)
        if specs is None:
            continue
        piece = Piece.chain(p, 1, specs, smooth=True)
        assert _close(piece.end, g), (piece.end, g)
        assert piece.length == pytest.approx(float(row[-1]), rel=1e-4)
        if row[_A2] == 0.0:
            continue  # LTL: one spiral, from and to curvature 0
        # TLT: the turns at the cusps are cusp turns, which leave (reach) the cusp at a
        # curvature other than 0; the line between the turns may be empty.
        assert (row[_K1] == _CUSP, row[_K2] == _CUSP) == cusps
        turns = [seg for seg in piece.segments if not isinstance(seg, Line)]
        for at_cusp, seg, s in ((cusps[0], turns[0], 0.0), (cusps[1], turns[-1], None)):
            if at_cusp:
                assert isinstance(seg, ArcSegment | HalfSpiralSegment)
                k = float(seg.kappa(seg.length if s is None else s)[0])
                assert 0.0 < abs(k) <= LIMITS.kappa_max * (1.0 + 1e-9)
        assume(max(abs(p.x), abs(p.y)) + piece.length < 19.0)
        assert [str(v) for v in validate(Path((piece,)), OPEN, LIMITS,
                                         single_smooth=True)] == []


@settings(max_examples=examples(60))
@given(st.floats(1e-3, ALPHA_MAX))
def test_a_cusp_turn_is_no_longer_than_the_least_spiral_of_its_deflection(a: float) -> None:
    """Why a turn next to a cusp is a cusp turn: it turns as far on no more length than
    the tightest cubic spiral, which starts and ends at curvature 0."""
    turn = _cusp_turn(LIMITS.kappa_max, LIMITS.kappa_dot_max)
    assert turn is not None
    length = sum(place(spec, Pose(0.0, 0.0, 0.0)).length for spec in turn.specs(a, True))
    assert length <= d_min(a, LIMITS.kappa_max, LIMITS.kappa_dot_max) / D(a) + 1e-12


def test_a_u_turn_beside_the_start_is_one_half_turn_spiral() -> None:
    """A goal 1.2 m to the left, facing back: one cubic spiral of 180 degrees whose size
    is that offset (it is larger than the least size), no line and no stop."""
    assert d_min(math.pi, LIMITS.kappa_max, LIMITS.kappa_dot_max) < 1.2
    start, goal = Pose(0.0, 0.0, 0.0), Pose(0.0, 1.2, math.pi)
    join = direct_join(OPEN, LIMITS, [Rest(start)], [Rest(goal)], 1.0, lambda d: 0.0)
    assert join is not None
    (piece,) = join.pieces
    (seg,) = piece.segments
    assert isinstance(seg, SpiralSegment) and piece.smooth
    assert seg.spiral.alpha == pytest.approx(math.pi)
    assert seg.length == pytest.approx(CubicSpiral.from_size(1.2, math.pi).length, rel=1e-9)
    assert join.cost == pytest.approx(seg.length)


def test_a_goal_on_a_parallel_line_is_a_lane_change() -> None:
    """A goal 3 m ahead and 0.8 m to the side, same heading: two spirals turning opposite
    ways (an S-curve), possibly with a line between, shorter than any path with a turn
    around."""
    start, goal = Pose(0.0, 0.0, 0.0), Pose(3.0, 0.8, 0.0)
    join = direct_join(OPEN, LIMITS, [Rest(start)], [Rest(goal)], 1.0, lambda d: 0.0)
    assert join is not None
    (piece,) = join.pieces
    spirals = [s for s in piece.segments if isinstance(s, SpiralSegment)]
    assert len(spirals) == 2 and spirals[0].spiral.alpha * spirals[1].spiral.alpha < 0.0
    assert all(isinstance(s, SpiralSegment | Line) for s in piece.segments)
    assert piece.length < 3.5


def test_nothing_cheaper_than_the_cutoff_nor_through_a_wall() -> None:
    """The cutoff bounds the cost; a wall across every short join leaves none."""
    start, goal = Pose(0.0, 0.0, 0.0), Pose(0.0, 1.2, math.pi)
    assert direct_join(OPEN, LIMITS, [Rest(start)], [Rest(goal)], 1.0, lambda d: 0.0,
                       cutoff=2.0) is None
    walled = World.from_polygons([[-20, -20], [20, -20], [20, 20], [-20, 20]],
                                 [[[0.5, -3.0], [0.7, -3.0], [0.7, 3.0], [0.5, 3.0]]],
                                 name="walled")
    near = direct_join(walled, LIMITS, [Rest(start)], [Rest(goal)], 1.0, lambda d: 0.0)
    assert near is None or [str(v) for v in validate(Path(near.pieces), walled, LIMITS)] == []


@settings(max_examples=examples(20))
@given(poses, st.booleans())
def test_backing_rests_are_one_clear_backward_arc_from_s_or_into_g(p: Pose, goal: bool) -> None:
    """A start rest is reached from ``S`` by one backward arc, a goal rest backs into
    ``G`` by one; both arcs keep clearance (they lie within their circle's extent)."""
    man = Maneuvers(p.flipped() if goal else p, OPEN, LIMITS)
    rests = backing_rests(man, goal=goal)
    assert rests
    for rest in rests:
        (piece,) = rest.pieces
        assert piece.direction == -1
        ends = (piece.start, piece.end) if not goal else (piece.end, piece.start)
        assert _close(ends[0], p) and _close(ends[1], rest.pose)
        assert [str(v) for v in validate(Path((piece,)), OPEN, LIMITS,
                                         require_smooth_middle=False)] == []


def test_a_u_turn_goal_in_a_hall_is_reached_without_the_net() -> None:
    """The planner takes the direct join where it is the cheapest path: a goal 1.2 m
    beside the start facing back, in a hall with room for it, with the sonar cost (whose
    reversal penalty outweighs the metre a back-up would save; with the length cost two
    short back-ups and a shorter join are cheaper)."""
    hall = World.from_polygons([[0, 0], [20, 0], [20, 12], [0, 12]], name="hall")
    planner = QueryPlanner(hall, build_smooth_net(hall, CFG), CFG)
    start, goal = Pose(10.0, 5.0, 0.0), Pose(10.0, 6.2, math.pi)
    res = planner.query(start, goal, cost="sonar")
    assert res.search is None and len(res.path.pieces) == 1
    assert res.path.length == pytest.approx(CubicSpiral.from_size(1.2, math.pi).length,
                                            rel=1e-9)


@settings(max_examples=examples(20))
@given(st.builds(Pose, st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
                 st.floats(-math.pi, math.pi)), st.floats(-math.pi, math.pi))
def test_joins_through_cusps_never_cost_more_and_stop_only_at_cusps(g: Pose, heading: float
                                                                    ) -> None:
    """From ``S`` at the origin into a goal within 1.4 m, in an open room: with the rests
    one backward arc from ``S`` and before ``G`` the cheapest join costs no more than
    with ``S`` and ``G`` alone; it is valid, starts at ``S``, ends at ``G``, and every
    stop is a cusp."""
    start = Pose(0.0, 0.0, heading)
    assume(start.distance_to(g) > 0.3)
    cost = CFG.cost
    stops = CostModel.sonar(cost.c1, cost.c2, reversal_penalty=cost.reversal_penalty,
                            stop_penalty=cost.stop_penalty).stops_cost
    plain = direct_join(OPEN, LIMITS, [Rest(start)], [Rest(g)], cost.c2, stops)
    starts = [Rest(start), *backing_rests(Maneuvers(start, OPEN, LIMITS), goal=False)]
    goals = [Rest(g), *backing_rests(Maneuvers(g.flipped(), OPEN, LIMITS), goal=True)]
    both = direct_join(OPEN, LIMITS, starts, goals, cost.c2, stops)
    assert both is not None
    if plain is not None:
        assert both.cost <= plain.cost + 1e-9
    path = Path(both.pieces)
    assert [str(v) for v in validate(path, OPEN, LIMITS, single_smooth=True)] == []
    assert _close(path.start, start) and _close(path.end, g)
    assert path.non_cusp_stops == 0
    assert both.cost == pytest.approx(cost.c2 * path.length + stops(
        [p.direction for p in path.pieces]))


# A room with a wall across most of it (the gap below it is too narrow for the robot): a
# goal behind the wall is near in a straight line but far along any path.
WALL = World.from_polygons([[-6, -6], [6, -6], [6, 6], [-6, 6]],
                           [[[-0.1, -5.95], [0.1, -5.95], [0.1, 4.0], [-0.1, 4.0]]],
                           name="wall across")


@settings(max_examples=examples(15))
@given(st.builds(Pose, st.floats(-3.5, -1.0), st.floats(-4.0, 2.0),
                 st.floats(-math.pi, math.pi)),
       st.builds(Pose, st.floats(1.0, 3.5), st.floats(-4.0, 2.0),
                 st.floats(-math.pi, math.pi)), st.floats(1.0, 2.0))
def test_a_geodesic_lower_bound_prunes_pairs_but_never_the_answer(s: Pose, g: Pose,
                                                                   stretch: float) -> None:
    """On either side of a wall: the free grid's geodesic bound from ``S`` to ``G``
    (every path's length is at least it) given as ``lower`` leaves the cheapest join
    below a cutoff (``stretch`` times the bound) as it is, and bounds its length."""
    planner = QueryPlanner(WALL, build_smooth_net(WALL, CFG), CFG)
    grid = planner.free_grid
    lower = grid.point_bound(grid.steps_from(s.x, s.y), g.x, g.y)
    assume(math.isfinite(lower))
    assert lower >= s.distance_to(g) - 0.5
    starts = [Rest(s), *backing_rests(Maneuvers(s, WALL, LIMITS), goal=False)]
    goals = [Rest(g), *backing_rests(Maneuvers(g.flipped(), WALL, LIMITS), goal=True)]
    cutoff = stretch * lower
    plain = direct_join(WALL, LIMITS, starts, goals, 1.0, lambda d: 0.0, cutoff, grid)
    bounded = direct_join(WALL, LIMITS, starts, goals, 1.0, lambda d: 0.0, cutoff, grid,
                          lower=lower)
    assert (plain is None) == (bounded is None)
    if plain is not None and bounded is not None:
        assert bounded.cost == plain.cost
        assert Path(bounded.pieces).length >= lower - 1e-9
