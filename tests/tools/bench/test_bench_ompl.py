"""Tests of the benchmark's query set and of the OMPL baseline.

The query set and the C2 check need no OMPL; the planning tests skip when OMPL's bindings
(the ``bench`` extra) cannot be imported. No timing asserts: the planning budgets only
bound how long the tests run.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.curves import CubicSpiral, d_min
from planner.geometry import Pose
from planner.limits import Limits
from planner.world import OfficeLayout, World, synthetic_office_layout
from tests.budget import examples
from tools.bench.clearance import ClearanceGrid
from tools.bench.ompl import (
    CHECK_STEP,
    OmplUnavailableError,
    PlannerName,
    bench_ompl,
    c2_bounded,
    curvature_profile,
    curvature_stops,
    ompl_available,
    ompl_plan,
    solved_ok,
)
from tools.bench.queries import Query, bench_world, near_queries, random_queries, room_of

KAPPA_MAX = 2.0
KAPPA_DOT_MAX = 4.0
R0 = 0.25
STEP = 0.005  # sample spacing of the synthetic curves [m]

needs_ompl = pytest.mark.skipif(not ompl_available(), reason="OMPL (the bench extra) missing")


def _open_world() -> World:
    return World.from_polygons([(0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0)], name="open")


@pytest.fixture(scope="module")
def office() -> tuple[World, OfficeLayout]:
    layout = synthetic_office_layout(8, seed=3)
    return World(layout.to_map()), layout


# --------------------------------------------------------------------------- curves


def _line(start: Pose, length: float, direction: int = 1) -> np.ndarray:
    s = np.linspace(0.0, length, max(2, math.ceil(length / STEP) + 1))
    return np.column_stack(
        [
            start.x + direction * s * math.cos(start.theta),
            start.y + direction * s * math.sin(start.theta),
            np.full_like(s, start.theta),
        ]
    )


def _arc(start: Pose, kappa: float, length: float) -> np.ndarray:
    s = np.linspace(0.0, length, max(2, math.ceil(length / STEP) + 1))
    th = start.theta + kappa * s
    x = start.x + (np.sin(th) - math.sin(start.theta)) / kappa
    y = start.y - (np.cos(th) - math.cos(start.theta)) / kappa
    return np.column_stack([x, y, th])


def _spiral(spiral: CubicSpiral, start: Pose) -> np.ndarray:
    s = np.linspace(0.0, spiral.length, max(2, math.ceil(spiral.length / STEP) + 1))
    return spiral.poses(start, s)


def _end(samples: np.ndarray) -> Pose:
    x, y, th = samples[-1]
    return Pose(float(x), float(y), float(th))


def test_c2_straight_line() -> None:
    line = _line(Pose(1.0, 2.0, 0.7), 3.0)
    assert c2_bounded(line, KAPPA_MAX, KAPPA_DOT_MAX)
    prof = curvature_profile(line)
    assert np.max(np.abs(prof.kappa)) < 1e-9 and prof.cusps == 0


def test_c2_arc_at_the_bound_alone() -> None:
    # A lone circle of radius R_min is C2 (constant curvature) at the curvature bound.
    assert c2_bounded(_arc(Pose(0.0, 0.0, 0.3), -KAPPA_MAX, 2.0), KAPPA_MAX, KAPPA_DOT_MAX)
    assert not c2_bounded(_arc(Pose(0.0, 0.0, 0.3), 1.05 * KAPPA_MAX, 2.0), KAPPA_MAX, 1.0)


@settings(max_examples=examples(25))
@given(
    alpha=st.floats(0.1, 3.0).flatmap(lambda a: st.sampled_from([a, -a])),
    theta=st.floats(-math.pi, math.pi),
)
def test_c2_cubic_spiral_at_the_bounds(alpha: float, theta: float) -> None:
    """The tightest spiral that meets the limits passes, within lines; a tighter one fails."""
    d = d_min(abs(alpha), KAPPA_MAX, KAPPA_DOT_MAX)
    spiral = CubicSpiral(d, alpha)
    assert spiral.meets(KAPPA_MAX, KAPPA_DOT_MAX)
    lead = _line(Pose(0.0, 0.0, theta), 0.5)
    curve = _spiral(spiral, _end(lead))
    tail = _line(_end(curve), 0.5)
    path = np.concatenate([lead, curve[1:], tail[1:]])
    assert c2_bounded(curve, KAPPA_MAX, KAPPA_DOT_MAX)
    assert c2_bounded(path, KAPPA_MAX, KAPPA_DOT_MAX)

    tight = CubicSpiral(0.9 * d, alpha)  # 11 % over kappa, 23 % over the rate bound
    assert not tight.meets(KAPPA_MAX, KAPPA_DOT_MAX)
    assert not c2_bounded(_spiral(tight, Pose(0.0, 0.0, theta)), KAPPA_MAX, KAPPA_DOT_MAX)


@pytest.mark.parametrize("kappa", [KAPPA_MAX, -KAPPA_MAX, 0.5])
def test_c2_line_arc_join_fails(kappa: float) -> None:
    # Each piece passes on its own; the curvature jump at the join does not.
    line = _line(Pose(0.0, 0.0, 0.0), 1.0)
    arc = _arc(_end(line), kappa, 1.0)
    assert c2_bounded(line, KAPPA_MAX, KAPPA_DOT_MAX)
    assert c2_bounded(arc, KAPPA_MAX, KAPPA_DOT_MAX)
    assert not c2_bounded(np.concatenate([line, arc[1:]]), KAPPA_MAX, KAPPA_DOT_MAX)


def test_c2_cusp_fails() -> None:
    fwd = _line(Pose(0.0, 0.0, 0.0), 1.0)
    back = _line(_end(fwd), 1.0, direction=-1)
    path = np.concatenate([fwd, back[1:]])
    assert curvature_profile(path).cusps == 1
    assert not c2_bounded(path, KAPPA_MAX, KAPPA_DOT_MAX)


def test_the_profile_measures_the_length_driven_backward() -> None:
    fwd = _line(Pose(0.0, 0.0, 0.0), 1.0)
    back = _line(_end(fwd), 0.6, direction=-1)
    # the arc of curvature KAPPA_MAX through the end of `back`, driven backward 0.5 m
    p = _end(back)
    arc_s = np.linspace(0.0, -0.5, 51)
    th = p.theta + KAPPA_MAX * arc_s
    arc_back = np.column_stack([p.x + (np.sin(th) - math.sin(p.theta)) / KAPPA_MAX,
                                p.y - (np.cos(th) - math.cos(p.theta)) / KAPPA_MAX, th])
    assert curvature_profile(fwd).backward_m == 0.0
    assert curvature_profile(back).backward_m == pytest.approx(0.6, abs=1e-9)
    # chords of the arc: shorter than it by a relative (kappa ds)^2 / 24
    prof = curvature_profile(_join(fwd, back, arc_back))
    assert prof.cusps == 1 and prof.backward_m == pytest.approx(1.1, rel=1e-4)


def test_c2_rejects_sparse_samples() -> None:
    with pytest.raises(ValueError, match="apart"):
        c2_bounded(_line(Pose(0.0, 0.0, 0.0), 1.0)[::10], KAPPA_MAX, KAPPA_DOT_MAX)
    with pytest.raises(ValueError, match="shape"):
        c2_bounded(np.zeros((4, 2)), KAPPA_MAX, KAPPA_DOT_MAX)


def _join(*parts: np.ndarray) -> np.ndarray:
    return np.concatenate([parts[0], *(p[1:] for p in parts[1:])])


def test_curvature_stops_are_the_jumps_away_from_cusps() -> None:
    line = _line(Pose(0.0, 0.0, 0.0), 1.0)
    arc = _arc(_end(line), KAPPA_MAX, 0.5)
    out = _line(_end(arc), 1.0)
    swap = _arc(_end(arc), -KAPPA_MAX, 0.5)
    back = _line(_end(arc), 1.0, direction=-1)

    def stops(samples: np.ndarray) -> int:
        return curvature_stops(curvature_profile(samples), KAPPA_MAX)

    assert stops(line) == 0 and stops(arc) == 0
    assert stops(_join(line, arc)) == 1
    assert stops(_join(line, arc, out)) == 2
    assert stops(_join(arc, swap)) == 1  # 2 /m to -2 /m: one jump
    # the jump where the robot reverses belongs to the cusp
    cusped = _join(line, arc, back)
    assert curvature_profile(cusped).cusps == 1 and stops(cusped) == 1
    # a spiral between lines is C2: no stop
    spiral = CubicSpiral(d_min(1.0, KAPPA_MAX, KAPPA_DOT_MAX), 1.0)
    curve = _spiral(spiral, _end(line))
    assert stops(_join(line, curve, _line(_end(curve), 1.0))) == 0


# --------------------------------------------------------------------------- queries


@settings(max_examples=examples(10))
@given(seed=st.integers(0, 2**31 - 1))
def test_random_queries_rooms_and_clearance(office: tuple[World, OfficeLayout], seed: int) -> None:
    world, layout = office
    clearance = 3.0 / (2.0 * KAPPA_MAX)
    qs = random_queries(world, 5, seed, clearance=clearance, layout=layout)
    assert len(qs) == 5
    assert qs == random_queries(world, 5, seed, clearance=clearance, layout=layout)
    pts = np.array([[p.x, p.y] for q in qs for p in (q.start, q.goal)])
    assert np.all(world.distance(pts) >= clearance)
    assert np.all(world.contains(pts))
    for q in qs:
        rs, rg = room_of(layout, q.start), room_of(layout, q.goal)
        assert rs is not None and rg is not None and rs != rg
        assert -math.pi <= q.start.theta < math.pi and -math.pi <= q.goal.theta < math.pi


def test_random_queries_seeds_differ_and_no_layout() -> None:
    world = _open_world()
    a = random_queries(world, 4, 1, clearance=1.0)
    assert a == random_queries(world, 4, 1, clearance=1.0)
    assert a != random_queries(world, 4, 2, clearance=1.0)
    pts = np.array([[p.x, p.y] for q in a for p in (q.start, q.goal)])
    assert np.all(world.distance(pts) >= 1.0) and np.all(world.contains(pts))
    assert random_queries(world, 0, 1, clearance=1.0) == []


def test_random_queries_bad_input(office: tuple[World, OfficeLayout]) -> None:
    world, layout = office
    with pytest.raises(ValueError, match="clear"):
        # No room of the office is 5 m clear of its walls.
        random_queries(world, 1, 0, clearance=5.0, layout=layout)
    with pytest.raises(ValueError, match="clearance"):
        random_queries(world, 1, 0, clearance=0.0)
    with pytest.raises(ValueError, match="n must"):
        random_queries(world, -1, 0, clearance=1.0)


@settings(max_examples=examples(10))
@given(seed=st.integers(0, 2**31 - 1))
def test_near_queries_put_the_goal_in_the_ring(office: tuple[World, OfficeLayout],
                                               seed: int) -> None:
    world, _layout = office
    qs = near_queries(world, 5, seed, clearance=0.8, near=(1.0, 3.0))
    assert qs == near_queries(world, 5, seed, clearance=0.8, near=(1.0, 3.0))
    assert len(qs) == 5
    gap = np.array([math.hypot(q.goal.x - q.start.x, q.goal.y - q.start.y) for q in qs])
    assert np.all((gap >= 1.0) & (gap <= 3.0))
    pts = np.array([[p.x, p.y] for q in qs for p in (q.start, q.goal)])
    assert np.all(world.is_clear(pts, 0.8))


def test_near_queries_bad_input() -> None:
    world = _open_world()
    with pytest.raises(ValueError, match="near"):
        near_queries(world, 1, 0, clearance=0.5, near=(2.0, 1.0))
    with pytest.raises(ValueError, match="clearance"):
        near_queries(world, 1, 0, clearance=-1.0)
    with pytest.raises(ValueError, match="n must"):
        near_queries(world, -1, 0, clearance=0.5)
    with pytest.raises(ValueError, match="clear"):
        near_queries(world, 1, 0, clearance=4.0)  # the room is 6 m wide


def test_bench_world_small() -> None:
    map_data, world, layout = bench_world(n_rooms=6, seed=2)
    assert len(layout.rooms) == 6
    assert world.name == map_data.name == layout.name


# --------------------------------------------------------------------------- OMPL


def test_missing_ompl_names_the_bench_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    # A None entry in sys.modules makes the import fail as if ompl were not installed.
    monkeypatch.setitem(sys.modules, "ompl.base", None)
    assert not ompl_available()
    q = Query(Pose(2.0, 2.0, 0.0), Pose(8.0, 4.0, 0.0))
    with pytest.raises(OmplUnavailableError, match="bench"):
        ompl_plan(_open_world(), q, turning_radius=0.5, r0=R0, kappa_dot_max=KAPPA_DOT_MAX)


@needs_ompl
@pytest.mark.parametrize("planner", ["rrtconnect", "rrtstar", "bitstar"])
def test_ompl_solves_open_world(planner: PlannerName) -> None:
    world = _open_world()
    q = Query(Pose(1.5, 1.5, 0.0), Pose(8.5, 4.5, math.pi))
    res = ompl_plan(
        world,
        q,
        turning_radius=1.0 / KAPPA_MAX,
        r0=R0,
        kappa_dot_max=KAPPA_DOT_MAX,
        budget_s=1.0,
        planner=planner,
        seed=7,
    )
    assert res.solved and res.exact, res.status
    assert res.time_to_first_solution_s is not None
    assert 0.0 <= res.time_to_first_solution_s <= res.planning_time_s
    pts = res.samples
    assert pts.ndim == 2 and pts.shape[1] == 3 and len(pts) > 100
    assert np.all(world.is_clear(pts[:, :2], R0))
    assert res.min_clearance_m is not None and res.min_clearance_m >= R0
    assert res.valid and solved_ok(res)
    np.testing.assert_allclose(pts[0], q.start.as_array(), atol=1e-9)
    np.testing.assert_allclose(pts[-1, :2], [q.goal.x, q.goal.y], atol=1e-9)
    assert abs(math.remainder(pts[-1, 2] - q.goal.theta, 2.0 * math.pi)) < 1e-9
    steps = np.hypot(*np.diff(pts[:, :2], axis=0).T)
    assert steps.max() <= CHECK_STEP * (1.0 + 1e-9)
    # Chords are a hair shorter than the Reeds-Shepp arcs they sample, and a cusp falling
    # between two samples shortens the sampled path by up to one step.
    assert res.length_m is not None
    shortest = res.length_m * (1.0 - 1e-4) - res.cusps * CHECK_STEP
    assert shortest <= steps.sum() <= res.length_m * (1.0 + 1e-9)
    # Reeds-Shepp pieces are arcs of radius R_min and lines (away from the cusps, where a
    # step cuts the corner) ...
    prof = curvature_profile(pts)
    assert prof.cusps == res.cusps
    gear = prof.forward.astype(int)
    away = np.convolve(np.abs(np.diff(gear)), [1, 1])[: len(gear)] == 0
    assert np.max(np.abs(prof.kappa[away])) <= KAPPA_MAX * (1.0 + 1e-3)
    assert np.max(np.abs(prof.kappa[away])) >= KAPPA_MAX * (1.0 - 1e-3)
    # ... and turning the robot round needs arcs, so the curvature jumps somewhere.
    assert not res.c2_bounded
    assert not c2_bounded(pts, KAPPA_MAX, KAPPA_DOT_MAX)
    assert res.cusps + res.other_stops >= 1
    assert res.other_stops == curvature_stops(prof, KAPPA_MAX)


def _block_world() -> World:
    return World.from_polygons(
        [(0.0, 0.0), (10.0, 0.0), (10.0, 8.0), (0.0, 8.0)],
        [[(4.5, 2.0), (5.5, 2.0), (5.5, 6.0), (4.5, 6.0)]],
        name="block",
    )


@needs_ompl
@pytest.mark.parametrize("planner", ["rrtconnect", "rrtstar", "bitstar"])
def test_ompl_goes_round_an_obstacle(planner: PlannerName) -> None:
    """A block between S and G: every sample keeps r0 from it (the grid is used)."""
    world = _block_world()
    q = Query(Pose(2.0, 4.0, 0.0), Pose(8.0, 4.0, 0.0))
    res = ompl_plan(
        world,
        q,
        turning_radius=1.0 / KAPPA_MAX,
        r0=R0,
        kappa_dot_max=KAPPA_DOT_MAX,
        budget_s=5.0,
        planner=planner,
        stop_at_first=True,
    )
    assert res.exact, res.status
    assert res.time_to_first_solution_s is not None
    assert np.all(world.is_clear(res.samples[:, :2], R0))
    # The straight line is blocked: where the path passes the block, it passes beside it.
    xs, ys = res.samples[:, 0], res.samples[:, 1]
    beside = (xs >= 4.5) & (xs <= 5.5)
    assert np.any(beside)
    assert np.all((ys[beside] <= 2.0 - R0) | (ys[beside] >= 6.0 + R0))
    assert res.length_m is not None and res.length_m > 6.0
    assert res.valid


@needs_ompl
def test_the_independent_check_finds_a_path_through_a_wall() -> None:
    """Given the grid of a room without the block, OMPL plans through the block: the
    check against the world's exact distances says so."""
    world = _block_world()
    blind = ClearanceGrid.build(
        World.from_polygons([(0.0, 0.0), (10.0, 0.0), (10.0, 8.0), (0.0, 8.0)], name="bare"),
        R0)
    q = Query(Pose(2.0, 4.0, 0.0), Pose(8.0, 4.0, 0.0))
    res = ompl_plan(world, q, turning_radius=1.0 / KAPPA_MAX, r0=R0,
                    kappa_dot_max=KAPPA_DOT_MAX, budget_s=2.0, planner="rrtconnect",
                    grid=blind)
    assert res.exact
    assert res.valid is False and not solved_ok(res)
    assert res.min_clearance_m is not None and res.min_clearance_m < 0.0
    with pytest.raises(ValueError, match="r0"):
        ompl_plan(world, q, turning_radius=0.5, r0=0.3, kappa_dot_max=KAPPA_DOT_MAX,
                  grid=blind)


@needs_ompl
def test_ompl_invalid_goal_is_a_result() -> None:
    world = _open_world()
    q = Query(Pose(1.5, 1.5, 0.0), Pose(9.9, 3.0, 0.0))  # 0.1 m from the wall, r0 0.25
    res = ompl_plan(world, q, turning_radius=0.5, r0=R0, kappa_dot_max=KAPPA_DOT_MAX, budget_s=0.2)
    assert not res.exact and res.time_to_first_solution_s is None
    assert not res.c2_bounded


@needs_ompl
def test_bench_ompl_summary_is_consistent() -> None:
    world = _open_world()
    qs = random_queries(world, 3, 5, clearance=0.75)
    limits = Limits(R0, KAPPA_MAX, KAPPA_DOT_MAX)
    summary = bench_ompl(qs, world, limits, 0.3, planner="rrtstar", seed=1)
    assert summary.n_queries == 3 and len(summary.results) == 3
    solved = [r for r in summary.results if solved_ok(r)]
    assert summary.success_rate == pytest.approx(len(solved) / 3)
    assert summary.invalid == sum(1 for r in summary.results if r.exact and not r.valid)
    if solved:
        ttfs = [r.time_to_first_solution_s for r in solved]
        assert all(t is not None for t in ttfs)
        assert summary.median_time_to_first_s == pytest.approx(float(np.median(np.array(ttfs))))
        assert summary.p95_time_to_first_s is not None
        assert summary.median_time_to_first_s is not None
        top = max(t for t in ttfs if t is not None)
        assert summary.median_time_to_first_s <= summary.p95_time_to_first_s <= top
        assert summary.c2_share == pytest.approx(sum(r.c2_bounded for r in solved) / len(solved))
    else:
        assert summary.median_time_to_first_s is None and summary.c2_share is None
