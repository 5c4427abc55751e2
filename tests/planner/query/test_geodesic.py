"""The free grid's geodesic bounds: never above the length of a clear path, and they see
the walls that straight lines cross."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.query.geodesic import FreeGrid
from planner.world import World, synthetic_office_layout
from tests.budget import examples

R0 = 0.25

#: A 10 x 4 m room split by a wall 0.2 m thick from the floor up to y = 3, open above.
SPLIT = World.from_polygons([[0, 0], [4.9, 0], [4.9, 3], [5.1, 3], [5.1, 0], [10, 0], [10, 4],
                             [0, 4]], name="split room")


def _grid(world: World, a: np.ndarray, b: np.ndarray) -> FreeGrid:
    return FreeGrid.build(world.walls.a, world.walls.b, R0, a, b)


def _clear_walk(world: World, rng: np.random.Generator, steps: int) -> np.ndarray:
    """A random walk of points at clearance >= R0 joined by clear segments."""
    free = None
    lo = np.minimum(world.walls.a.min(axis=0), world.walls.b.min(axis=0))
    hi = np.maximum(world.walls.a.max(axis=0), world.walls.b.max(axis=0))
    while free is None:
        p = rng.uniform(lo, hi)
        if bool(world.is_clear(p[None, :], R0)[0]):
            free = p
    pts = [free]
    tries = 0
    while len(pts) <= steps and tries < 50 * steps:
        tries += 1
        ang = rng.uniform(-math.pi, math.pi)
        q = pts[-1] + rng.uniform(0.05, 1.5) * np.array([math.cos(ang), math.sin(ang)])
        if bool(world.is_clear(q[None, :], R0)[0]) and world.segment_is_clear(pts[-1], q, R0):
            pts.append(q)
    return np.array(pts)


@settings(max_examples=examples(20))
@given(st.integers(0, 10_000), st.integers(2, 5))
def test_the_bounds_never_exceed_a_clear_path(seed: int, n_rooms: int) -> None:
    """Along a random clear walk through a generated office, the bound from its first
    point to every later point, and to every later segment (as a spine), is at most the
    walk's length up to there."""
    world = World(synthetic_office_layout(n_rooms, seed=seed).to_map())
    walk = _clear_walk(world, np.random.default_rng(seed), 40)
    grid = _grid(world, walk[:-1], walk[1:])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(walk, axis=0).T))])
    steps = grid.steps_from(*walk[0])
    assert steps is not None
    for p, at in zip(walk, s, strict=True):
        assert grid.point_bound(steps, float(p[0]), float(p[1])) <= at + 1e-9
    spines = grid.spine_bounds(steps, walk.shape[0] - 1)
    assert np.all(spines <= s[:-1] + 1e-9)


def test_the_bound_goes_round_a_wall() -> None:
    """Across the wall of the split room the straight line is 2 m; a clear way round its
    top is 6.53 m long, and the bound lies between the two, well above the line."""
    p, q = (4.0, 0.5), (6.0, 0.5)
    via = np.array([p, (4.6, 3.3), (5.4, 3.3), q])
    assert all(SPLIT.segment_is_clear(via[k], via[k + 1], R0) for k in range(3))
    round_top = float(np.hypot(*np.diff(via, axis=0).T).sum())
    grid = _grid(SPLIT, np.array([[6.0, 0.3]]), np.array([[9.0, 0.3]]))
    steps = grid.steps_from(*p)
    bound = grid.point_bound(steps, *q)
    assert 4.0 < bound <= round_top
    (to_spine,) = grid.spine_bounds(steps, 1)
    assert 4.0 < to_spine <= round_top


def test_no_clear_way_is_an_infinite_bound() -> None:
    """A spine beyond the room's wall cannot be reached from inside it."""
    room = World.from_polygons([[0, 0], [4.9, 0], [4.9, 4], [0, 4]], name="room")
    grid = _grid(room, np.array([[6.0, 1.0]]), np.array([[9.0, 1.0]]))
    steps = grid.steps_from(2.0, 2.0)
    assert grid.spine_bounds(steps, 1)[0] == math.inf
    assert grid.point_bound(steps, 4.0, 3.0) <= math.hypot(2.0, 1.0)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="r0"):
        FreeGrid.build(SPLIT.walls.a, SPLIT.walls.b, 0.0, np.zeros((0, 2)), np.zeros((0, 2)))


def test_a_corridor_just_wide_enough_stays_open() -> None:
    """A corridor 1 mm wider than the robot: no cell centre of it need be r0 clear, yet
    the path along its middle is, and the bound stays at most that path's length."""
    w = R0 + 0.0005
    world = World.from_polygons([[0, 0], [3, 0], [3, 1.5 - w], [6, 1.5 - w], [6, 0], [9, 0],
                                 [9, 3], [6, 3], [6, 1.5 + w], [3, 1.5 + w], [3, 3], [0, 3]],
                                name="dumbbell")
    p, q = np.array([1.5, 1.5]), np.array([7.5, 1.5])
    assert world.segment_is_clear(p, q, R0)
    grid = _grid(world, q[None, :], np.array([[8.5, 1.5]]))
    steps = grid.steps_from(*p)
    assert 0.0 < grid.point_bound(steps, *q) <= 6.0
    assert grid.spine_bounds(steps, 1)[0] <= 6.0


@settings(max_examples=examples(20))
@given(st.integers(0, 10_000), st.integers(2, 5), st.floats(0.0, 30.0))
def test_a_walk_cut_short_bounds_up_to_its_reach(seed: int, n_rooms: int, up_to: float
                                                 ) -> None:
    """A walk that stops at ``up_to`` gives every spine and point the full walk's bound
    where that is below ``up_to``, and otherwise a bound between ``up_to`` and it: still
    a lower bound, at least ``up_to`` wherever the full one is."""
    world = World(synthetic_office_layout(n_rooms, seed=seed).to_map())
    walk = _clear_walk(world, np.random.default_rng(seed), 40)
    grid = _grid(world, walk[:-1], walk[1:])
    full = grid.steps_from(*walk[0])
    cut = grid.steps_from(*walk[0], up_to)
    assert full is not None and cut is not None
    m = walk.shape[0] - 1
    b_full, b_cut = grid.spine_bounds(full, m), grid.spine_bounds(cut, m)
    below = b_full < up_to
    assert np.array_equal(b_cut[below], b_full[below])
    assert np.all(b_cut[~below] >= up_to) and np.all(b_cut[~below] <= b_full[~below])
    rng = np.random.default_rng(seed + 1)
    lo = np.minimum(world.walls.a.min(axis=0), world.walls.b.min(axis=0))
    hi = np.maximum(world.walls.a.max(axis=0), world.walls.b.max(axis=0))
    for x, y in rng.uniform(lo, hi, (50, 2)):
        f, c = grid.point_bound(full, x, y), grid.point_bound(cut, x, y)
        assert c == f if f < up_to else up_to <= c <= f
