"""The clearance grid of the OMPL baseline against the world's exact distances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.world import World, synthetic_office_layout
from tests.budget import examples
from tools.bench.clearance import ClearanceGrid

R0 = 0.25


@pytest.fixture(scope="module")
def office() -> tuple[World, ClearanceGrid]:
    world = World(synthetic_office_layout(4, seed=2).to_map())
    return world, ClearanceGrid.build(world, R0)


def _signed(world: World, pts: np.ndarray) -> np.ndarray:
    d = world.distance(pts)
    return np.where(world.contains(pts), d, -d)


def test_the_centres_hold_the_clamped_signed_clearance(office: tuple[World, ClearanceGrid]
                                                       ) -> None:
    world, grid = office
    cap = R0 + grid.cell
    c = grid.centres().reshape(-1, 2)
    want = np.clip(_signed(world, c), -cap, cap)
    np.testing.assert_allclose(grid.values.reshape(-1), want, rtol=0.0, atol=1e-12)


@settings(max_examples=examples(20))
@given(st.integers(0, 2**32 - 1))
def test_the_grid_never_accepts_a_disc_that_reaches_a_wall(
    office: tuple[World, ClearanceGrid], seed: int
) -> None:
    world, grid = office
    rng = np.random.default_rng(seed)
    b = world.bounds
    pts = np.column_stack([rng.uniform(b.xmin, b.xmax, 4000), rng.uniform(b.ymin, b.ymax, 4000)])
    # half of them near a wall, where the test decides
    wall = world.walls.a[rng.integers(0, len(world.walls), 2000)]
    pts[:2000] = wall + rng.uniform(-0.4, 0.4, (2000, 2))
    exact = _signed(world, pts)
    cap = R0 + grid.cell
    assert np.all(grid.lower_bound(pts) <= np.clip(exact, -cap, cap) + 1e-12)
    clear = grid.is_clear(pts)
    assert not np.any(clear & ~world.is_clear(pts, R0))
    # and it refuses only discs within a cell's diagonal of touching
    assert np.all(clear | (exact < R0 + grid.cell * np.sqrt(2.0) + 1e-12))
    test = grid.point_test()
    assert [test(x, y) for x, y in pts[:500].tolist()] == clear[:500].tolist()


def test_points_outside_the_grid_are_not_clear(office: tuple[World, ClearanceGrid]) -> None:
    world, grid = office
    b = world.bounds
    outside = np.array([[b.xmin - 1.0, b.ymin + 1.0], [b.xmax + 0.5, b.ymax + 0.5]])
    assert not grid.is_clear(outside).any()
    assert not grid.point_test()(b.xmax + 1.0, b.ymin)


def test_an_obstacle_inside_a_room_is_not_free() -> None:
    world = World.from_polygons([(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)],
                                [[(2.0, 1.0), (4.0, 1.0), (4.0, 3.0), (2.0, 3.0)]], name="room")
    grid = ClearanceGrid.build(world, R0)
    pts = np.array([[3.0, 2.0], [1.0, 2.0], [0.1, 2.0], [5.0, 3.5]])
    assert grid.is_clear(pts).tolist() == [False, True, False, True]
    assert grid.lower_bound(pts)[0] < 0.0  # inside the block


def test_bad_sizes_are_value_errors(office: tuple[World, ClearanceGrid]) -> None:
    world, _grid = office
    with pytest.raises(ValueError, match="r0"):
        ClearanceGrid.build(world, 0.0)
    with pytest.raises(ValueError, match="cell"):
        ClearanceGrid.build(world, R0, cell=-0.02)
