"""The seeded synthetic office generator: validity, determinism, rooms, reachability."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPolygon, Point, Polygon

from planner.world import (
    FURNITURE_GAP,
    MapData,
    OfficeLayout,
    Rect,
    World,
    parse_map,
    synthetic_office,
    synthetic_office_layout,
)
from tests.budget import examples

R0 = 0.25
#: Narrowest free aisle between furniture the maps promise [m].
MIN_AISLE = 1.2

rooms_st = st.integers(min_value=1, max_value=40)
seeds_st = st.integers(min_value=0, max_value=2**32 - 1)


def pieces(geom: object) -> list[Polygon]:
    """Polygons of a shapely result (empty list for an empty geometry)."""
    if isinstance(geom, Polygon):
        return [] if geom.is_empty else [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and g.area > 0]


def wall_count(data: MapData) -> int:
    """Number of wall segments the planner's world model sees."""
    return len(World(data).walls)


def build(n: int, seed: int, **kw: object) -> tuple[OfficeLayout, MapData]:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        layout = synthetic_office_layout(n, seed, **kw)  # type: ignore[arg-type]
        data = synthetic_office(n, seed, **kw)  # type: ignore[arg-type]
    return layout, data


@settings(max_examples=examples(25))
@given(n=rooms_st, seed=seeds_st)
def test_valid_normalised_map_with_the_rooms_asked_for(n: int, seed: int) -> None:
    layout, data = build(n, seed)
    assert isinstance(data, MapData)
    assert data.warnings == ()
    assert len(layout.rooms) == n
    # Reloading the written form gives the same map, again without warnings.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = parse_map(data.to_json(), "synthetic")
    assert again.warnings == ()
    assert np.array_equal(again.boundary, data.boundary)
    # Closing every door cuts the free space into the rooms plus one connected corridor
    # system: counted through the geometry, not the layout's list.
    free = data.free_space()
    doors = shapely.union_all([d.opening.polygon() for d in layout.doors])
    assert free.covers(doors)
    closed = pieces(free.difference(doors))
    assert len(closed) == n + 1
    for room in layout.rooms:
        spot = Point(room.free_point.x, room.free_point.y)
        here = [k for k, p in enumerate(closed) if p.covers(spot)]
        assert len(here) == 1


@settings(max_examples=examples(25))
@given(n=rooms_st, seed=seeds_st)
def test_every_room_reachable_by_a_disc(n: int, seed: int) -> None:
    layout, data = build(n, seed)
    eroded = pieces(data.free_space().buffer(-R0))
    assert len(eroded) == 1
    reach = eroded[0]
    for room in layout.rooms:
        assert reach.contains(Point(room.free_point.x, room.free_point.y)), room.name
    for corridor in layout.corridors:
        assert reach.contains(Point(corridor.centre.x, corridor.centre.y))
    # The same through the planner's world model.
    spots = np.array([[r.free_point.x, r.free_point.y] for r in layout.rooms])
    assert World(data).is_clear(spots, R0).all()


@settings(max_examples=examples(15))
@given(
    n=st.integers(min_value=1, max_value=20),
    seed=seeds_st,
    width=st.floats(min_value=3.0, max_value=7.0),
    depth=st.floats(min_value=3.0, max_value=9.0),
    corridor=st.floats(min_value=1.5, max_value=3.0),
    door=st.floats(min_value=0.8, max_value=1.2),
    wall=st.floats(min_value=0.05, max_value=0.3),
)
def test_other_sizes_stay_valid_and_connected(
    n: int, seed: int, width: float, depth: float, corridor: float, door: float, wall: float
) -> None:
    layout, data = build(
        n, seed, room_size=(width, depth), corridor_width=corridor, door_width=door,
        wall_thickness=wall,
    )
    assert data.warnings == ()
    free = data.free_space()
    doors = shapely.union_all([d.opening.polygon() for d in layout.doors])
    assert len(pieces(free.difference(doors))) == n + 1
    eroded = pieces(free.buffer(-R0))
    assert len(eroded) == 1
    for room in layout.rooms:
        assert eroded[0].contains(Point(room.free_point.x, room.free_point.y)), room.name


@settings(max_examples=examples(15))
@given(n=rooms_st, seed=seeds_st)
def test_deterministic_for_a_seed(n: int, seed: int) -> None:
    a = synthetic_office(n, seed)
    b = synthetic_office(n, seed)
    assert np.array_equal(a.boundary, b.boundary)
    assert len(a.obstacles) == len(b.obstacles)
    for p, q in zip(a.obstacles, b.obstacles, strict=True):
        assert np.array_equal(p.exterior, q.exterior)
        assert len(p.holes) == len(q.holes)


def test_seeds_change_the_floor() -> None:
    maps = [synthetic_office(12, seed) for seed in range(4)]
    outlines = {m.boundary.tobytes() for m in maps}
    assert len(outlines) == 4


@settings(max_examples=examples(20))
@given(n=rooms_st, seed=seeds_st, width=st.sampled_from([0.9, 1.0, 1.2]))
def test_doors_and_furniture(n: int, seed: int, width: float) -> None:
    layout, data = build(n, seed, door_width=width)
    free = data.free_space()
    for room in layout.rooms:
        assert len(room.doors) == 1
        door = room.doors[0]
        assert door.width == pytest.approx(width, abs=1e-9)
        # The opening is free, and the wall goes on just past both jambs.
        o = door.opening
        assert free.covers(o.polygon())
        for x in (o.x0 - 0.01, o.x1 + 0.01):
            assert not free.contains(Point(x, o.centre.y))
        # The door opens on the room's clear area, which no furniture enters.
        assert room.clear is not None
        assert room.clear.polygon().intersection(o.polygon()).length >= width - 1e-9
        assert free.covers(room.clear.polygon())
        inner = room.interior.polygon()
        for box in room.furniture:
            assert box.polygon().distance(inner.exterior) >= FURNITURE_GAP - 1e-9
        # Aisles: what a 1.2 m wide body can cover of the room is one piece.
        body = pieces(free.intersection(inner).buffer(-(MIN_AISLE / 2 - 0.01)))
        assert len(body) == 1, room.name


def test_door_positions_vary_along_the_wall() -> None:
    layout = synthetic_office_layout(30, seed=5)
    offsets = {round(r.doors[0].opening.x0 - r.interior.x0, 2) for r in layout.rooms}
    assert len(offsets) > 10


def test_without_furniture_only_walls_remain() -> None:
    layout, data = build(30, 2, furniture=False)
    assert layout.furniture == ()
    _, furnished = build(30, 2)
    assert len(furnished.obstacles) > len(data.obstacles)
    assert data.free_area > furnished.free_area


def test_wall_count_grows_roughly_linearly() -> None:
    ns = (5, 10, 20, 40, 80)
    walls = [wall_count(synthetic_office(n, seed=n)) for n in ns]
    per_room = [w / n for w, n in zip(walls, ns, strict=True)]
    assert all(8.0 <= p <= 40.0 for p in per_room), per_room
    assert max(per_room) / min(per_room) < 2.0, per_room
    assert walls == sorted(walls)


@settings(max_examples=examples(20))
@given(n=st.integers(min_value=6, max_value=40), seed=seeds_st)
def test_floor_stays_roughly_square(n: int, seed: int) -> None:
    b = synthetic_office(n, seed, furniture=False).bounds
    ratio = b.width / b.height
    assert 0.5 <= ratio <= 2.0, (b.width, b.height)


def test_four_hundred_rooms_make_a_big_floor() -> None:
    # One build of the largest floor the benchmarks use.
    layout, data = build(400, 0)
    assert len(layout.rooms) == 400
    assert wall_count(data) >= 3000
    b = data.bounds
    assert 0.7 <= b.width / b.height <= 1.4
    assert math.sqrt(b.width * b.height) > 80.0
    # Several corridors, joined: closing the doors leaves one corridor system.
    free = data.free_space()
    doors = shapely.union_all([d.opening.polygon() for d in layout.doors])
    assert len(pieces(free.difference(doors))) == 401
    assert len(layout.corridors) >= 4


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_rooms": 0}, "n_rooms"),
        ({"n_rooms": 3, "door_width": 3.9}, "door"),
        ({"n_rooms": 3, "corridor_width": 0.0}, "corridor_width"),
        ({"n_rooms": 3, "jitter": 0.7}, "jitter"),
        ({"n_rooms": 3, "wall_thickness": 0.004}, "wall_thickness"),
        ({"n_rooms": 3, "room_size": (4.0, -1.0)}, "room depth"),
    ],
)
def test_bad_arguments(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        synthetic_office(**kwargs)  # type: ignore[arg-type]


def test_layout_rules_are_checked() -> None:
    layout = synthetic_office_layout(2, seed=1)
    room = layout.rooms[0]
    # A box that pokes into the room's wall is refused with the room named.
    bad_box = Rect(room.interior.x0 - 0.05, room.interior.y0 + 1.0, room.interior.x0 + 0.5,
                   room.interior.y0 + 1.5)
    broken = OfficeLayout(
        layout.name,
        (type(room)(room.name, room.interior, room.doors, (bad_box,), room.clear),
         *layout.rooms[1:]),
        layout.corridors,
    )
    with pytest.raises(ValueError, match=room.name):
        broken.to_map()
