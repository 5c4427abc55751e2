"""The bundled office map: clean to load, the floor it claims, navigable for the robot."""

from __future__ import annotations

import json
import warnings
from importlib import resources

import numpy as np
import pytest
import shapely
from shapely.geometry import MultiPolygon, Point, Polygon

from planner.world import FURNITURE_GAP, MapData, OfficeLayout, World, load_map
from planner.world.office import office_layout, office_map

R0 = 0.25
#: Narrowest free aisle between furniture the maps promise [m].
MIN_AISLE = 1.2


def pieces(geom: object) -> list[Polygon]:
    """Polygons of a shapely result (empty list for an empty geometry)."""
    if isinstance(geom, Polygon):
        return [] if geom.is_empty else [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and g.area > 0]


@pytest.fixture(scope="module")
def office() -> MapData:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return load_map("office")


@pytest.fixture(scope="module")
def layout() -> OfficeLayout:
    return office_layout()


def test_loads_without_warnings(office: MapData) -> None:
    assert office.warnings == ()
    assert office.name == "office"
    assert office.source is not None


def test_file_is_what_the_description_makes(office: MapData, layout: OfficeLayout) -> None:
    # Same free space and the same polygons; vertex order is the loader's business.
    made = office_map()
    assert office.free_space().symmetric_difference(layout.free_space()).area == 0.0
    assert made.free_space().symmetric_difference(office.free_space()).area == 0.0
    assert len(made.obstacles) == len(office.obstacles)
    assert len(made.boundary) == len(office.boundary)
    text = resources.files("planner").joinpath("data/office.json").read_text(encoding="utf-8")
    assert len(json.loads(text)["obstacles"]) == len(office.obstacles)


def test_size_and_origin(office: MapData) -> None:
    b = office.bounds
    assert (b.xmin, b.ymin) == (0.0, 0.0)
    assert 38.0 <= b.width <= 42.0
    assert 18.0 <= b.height <= 22.0


def test_rectilinear_rings(office: MapData) -> None:
    for ring in office.free_rings():
        d = ring - ring[[*range(1, len(ring)), 0]]
        assert ((d[:, 0] == 0.0) != (d[:, 1] == 0.0)).all()


def test_free_standing_obstacles_only(office: MapData) -> None:
    outer = Polygon(office.boundary)
    boxes = [o.to_shapely() for o in office.obstacles]
    for k, box in enumerate(boxes):
        assert box.distance(outer.exterior) > 0.0, k
        for j in range(k):
            assert box.distance(boxes[j]) > 0.0, (j, k)


def test_rooms_counted_through_the_geometry(office: MapData, layout: OfficeLayout) -> None:
    assert len(layout.rooms) >= 8
    free = office.free_space()
    doors = shapely.union_all([d.opening.polygon() for d in layout.doors])
    assert free.covers(doors)
    # Closing the doors leaves the rooms and the corridor, each a piece of its own.
    closed = pieces(free.difference(doors))
    assert len(closed) == len(layout.rooms) + 1
    found = set()
    for room in layout.rooms:
        p = Point(room.free_point.x, room.free_point.y)
        here = [k for k, piece in enumerate(closed) if piece.covers(p)]
        assert len(here) == 1, room.name
        found.add(here[0])
    assert len(found) == len(layout.rooms)


def test_walls_alone_split_into_rooms_at_door_width(office: MapData) -> None:
    # Independent of the description: keep the walls (the boundary and the thin obstacles,
    # free-standing wall pieces) and drop the furniture. A body 1.22 m wide then fits
    # through no door (all <= 1.2 m) but into every room and the corridor, so the floor
    # falls into at least 8 rooms plus the corridor.
    def thin(poly: Polygon) -> bool:
        x0, y0, x1, y1 = poly.bounds
        return min(x1 - x0, y1 - y0) <= 0.15

    walls = [p for p in (o.to_shapely() for o in office.obstacles) if thin(p)]
    walls_only = Polygon(office.boundary).difference(shapely.union_all(walls))
    assert len(pieces(walls_only.buffer(-0.61))) >= 9
    # ... while a body 0.88 m wide still gets through every door to everywhere.
    assert len(pieces(walls_only.buffer(-0.44))) == 1


def test_doors(office: MapData, layout: OfficeLayout) -> None:
    free = office.free_space()
    for room in layout.rooms:
        assert room.doors, room.name
        for door in room.doors:
            assert 0.9 - 1e-9 <= door.width <= 1.2 + 1e-9, room.name
            assert 0.1 - 1e-9 <= door.thickness <= 0.15 + 1e-9, room.name
            o = door.opening
            assert free.covers(o.polygon())
            # Wall continues just past both jambs: the opening is exactly the door.
            for x in (o.x0 - 0.01, o.x1 + 0.01):
                assert not free.contains(Point(x, o.centre.y)), room.name


def test_room_sizes(layout: OfficeLayout) -> None:
    areas = sorted(r.interior.width * r.interior.height for r in layout.rooms)
    assert areas[0] >= 4.0 * 5.0
    assert areas[-1] >= 80.0  # the open-plan area


def test_every_room_reachable_by_the_robot(office: MapData, layout: OfficeLayout) -> None:
    eroded = pieces(office.free_space().buffer(-R0))
    assert len(eroded) == 1
    for room in layout.rooms:
        assert eroded[0].contains(Point(room.free_point.x, room.free_point.y)), room.name
    spots = np.array([[r.free_point.x, r.free_point.y] for r in layout.rooms])
    world = World(office)
    assert world.is_clear(spots, R0).all()
    assert len(world.walls) == sum(len(r) for r in office.free_rings())


def test_furniture_leaves_aisles(office: MapData, layout: OfficeLayout) -> None:
    free = office.free_space()
    assert len(layout.furniture) >= 20
    for room in layout.rooms:
        inner = room.interior.polygon()
        assert room.clear is not None
        for box in room.furniture:
            assert box.polygon().distance(inner.exterior) >= FURNITURE_GAP - 1e-9, room.name
            assert box.polygon().intersection(room.clear.polygon()).area == 0.0, room.name
        # Every part of the room a 1.2 m wide body can reach is one piece.
        body = pieces(free.intersection(inner).buffer(-(MIN_AISLE / 2 - 0.01)))
        assert len(body) == 1, room.name
