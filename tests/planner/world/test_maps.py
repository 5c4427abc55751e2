"""Map loading: every kind of bad input, merging, normalisation and the JSON round trip."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import given, settings

from planner.errors import MapError
from planner.world import (
    MapData,
    MapWarning,
    bundled_maps,
    load_map,
    map_from_polygons,
    parse_map,
    save_map,
)
from tests.budget import examples
from tests.planner.conftest import WorldSpec, rect, world_specs

SQUARE = rect(0, 0, 10, 10)


def _doc(boundary: Any = None, obstacles: Any = None, **extra: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "name": "test",
        "units": "m",
        "boundary": SQUARE if boundary is None else boundary,
        "obstacles": [] if obstacles is None else obstacles,
    }
    doc.update(extra)
    return doc


def _write(tmp_path: Path, content: object) -> Path:
    path = tmp_path / "map.json"
    text = content if isinstance(content, str) else json.dumps(content)
    path.write_text(text, encoding="utf-8")
    return path


def _quiet(boundary: Any, obstacles: Any) -> MapData:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return map_from_polygons(boundary, obstacles)


U_SHAPE = [[0, 0], [10, 0], [10, 10], [6, 10], [6, 4], [4, 4], [4, 10], [0, 10]]

# (id, document or raw text, polygon, vertex, words of the reason)
BAD_MAPS: list[tuple[str, object, str | None, int | None, str]] = [
    (
        "not rectilinear",
        _doc([[0, 0], [10, 0], [10, 10], [1, 9]]),
        "boundary",
        2,
        "not rectilinear",
    ),
    (
        "slightly skew",
        _doc(obstacles=[[[1, 1], [2, 1], [2, 2], [1, 2.001]]]),
        "obstacle 0",
        2,
        "not rectilinear",
    ),
    (
        "crossing edges",
        _doc([[0, 0], [4, 0], [4, 4], [2, 4], [2, -2], [0, -2]]),
        "boundary",
        0,
        "self-intersecting",
    ),
    (
        "doubling back",
        _doc(obstacles=[[[1, 1], [4, 1], [2, 1], [2, 3], [1, 3]]]),
        "obstacle 0",
        1,
        "self-intersecting",
    ),
    (
        "touching itself",
        _doc(obstacles=[[[1, 1], [3, 1], [3, 3], [5, 3], [5, 5], [3, 5], [3, 3], [1, 3]]]),
        "obstacle 0",
        1,
        "self-intersecting",
    ),
    (
        "three vertices",
        _doc(obstacles=[[[1, 1], [2, 1], [2, 2], [1, 1]]]),
        "obstacle 0",
        None,
        "at least 4",
    ),
    (
        "zero-length edge",
        _doc([[0, 0], [10, 0], [10, 0], [10, 10], [0, 10]]),
        "boundary",
        2,
        "zero-length edge",
    ),
    (
        "outside",
        _doc(obstacles=[rect(1, 1, 2, 2), rect(20, 20, 21, 21)]),
        "obstacle 1",
        0,
        "outside the boundary",
    ),
    (
        "partly outside",
        _doc(obstacles=[rect(9, 1, 11, 2)]),
        "obstacle 0",
        1,
        "outside the boundary",
    ),
    (
        "crossing the boundary",
        _doc(U_SHAPE, [rect(2, 6, 8, 7)]),
        "obstacle 0",
        0,
        "crosses the boundary",
    ),
    (
        "NaN",
        '{"name": "x", "units": "m", "boundary": [[0, 0], [10, 0], [10, NaN], [0, 10]],'
        ' "obstacles": []}',
        "boundary",
        2,
        "finite",
    ),
    (
        "infinite",
        '{"name": "x", "units": "m", "boundary": [[0, 0], [10, 0], [10, 10], [0, 10]],'
        ' "obstacles": [[[1, 1], [1e999, 1], [2, 2], [1, 2]]]}',
        "obstacle 0",
        1,
        "finite",
    ),
    ("wrong units", _doc(units="cm"), None, None, "'units' must be \"m\""),
    (
        "missing units",
        {k: v for k, v in _doc().items() if k != "units"},
        None,
        None,
        "missing key 'units'",
    ),
    (
        "missing obstacles",
        {k: v for k, v in _doc().items() if k != "obstacles"},
        None,
        None,
        "missing key 'obstacles'",
    ),
    ("extra key", _doc(scale=2.0), None, None, "unknown key 'scale'"),
    ("name not a string", {**_doc(), "name": 3}, None, None, "'name' must be a string"),
    ("boundary not a list", _doc("square"), "boundary", None, "list of [x, y] pairs"),
    (
        "vertex not numbers",
        _doc(obstacles=[[[1, 1], ["2", 1], [2, 2], [1, 2]]]),
        "obstacle 0",
        1,
        "pair of numbers",
    ),
    (
        "vertex of three",
        _doc(obstacles=[[[1, 1], [2, 1, 0], [2, 2], [1, 2]]]),
        "obstacle 0",
        1,
        "pair of numbers",
    ),
    (
        "boolean coordinate",
        _doc([[0, 0], [10, 0], [10, True], [0, 10]]),
        "boundary",
        2,
        "pair of numbers",
    ),
    ("obstacles not a list", _doc(obstacles={"a": 1}), None, None, "'obstacles' must be a list"),
    ("top level not an object", [1, 2, 3], None, None, "must be a JSON object"),
    ("no free space", _doc(obstacles=[SQUARE]), None, None, "no free space"),
]


@pytest.mark.parametrize(
    ("content", "polygon", "vertex", "reason"),
    [case[1:] for case in BAD_MAPS],
    ids=[case[0] for case in BAD_MAPS],
)
def test_bad_maps_name_file_polygon_vertex_and_reason(
    tmp_path: Path, content: object, polygon: str | None, vertex: int | None, reason: str
) -> None:
    path = _write(tmp_path, content)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        with pytest.raises(MapError) as info:
            load_map(path)
    err = info.value
    message = str(err)
    assert err.source == str(path)
    assert message.startswith(str(path))
    assert err.polygon == polygon
    assert err.vertex == vertex
    if polygon is not None:
        assert polygon in message
    if vertex is not None:
        assert f"vertex {vertex}" in message
    assert reason in message


def test_malformed_json_gives_line_and_column(tmp_path: Path) -> None:
    path = _write(tmp_path, '{"name": "x",\n  "units": ,\n}')
    with pytest.raises(MapError) as info:
        load_map(path)
    assert str(path) in str(info.value)
    assert "line 2, column 12" in str(info.value)


def test_missing_file_is_a_map_error(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="no such file"):
        load_map(tmp_path / "nowhere.json")


def test_map_from_polygons_validates_like_files() -> None:
    with pytest.raises(MapError) as info:
        map_from_polygons(
            SQUARE, [[[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.5, 2.5]]], source="built"
        )
    assert (info.value.source, info.value.polygon, info.value.vertex) == ("built", "obstacle 0", 2)


def test_both_vertex_orders_and_a_closing_vertex_give_the_same_map() -> None:
    boundary = [[0, 0], [8, 0], [8, 3], [5, 3], [5, 6], [0, 6]]
    obstacle = rect(1, 1, 2, 4)
    forward = map_from_polygons(boundary, [obstacle])
    backward = map_from_polygons(boundary[::-1], [obstacle[::-1]])
    closed = map_from_polygons([*boundary, boundary[0]], [[*obstacle, obstacle[0]]])
    for other in (backward, closed):
        np.testing.assert_array_equal(other.boundary, forward.boundary)
        np.testing.assert_array_equal(other.obstacles[0].exterior, forward.obstacles[0].exterior)
    assert forward.free_area == pytest.approx(8 * 3 + 5 * 3 - 3)
    # Counter-clockwise: positive shoelace area.
    x, y = forward.boundary.T
    assert np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) > 0


def test_collinear_vertices_are_simplified_away() -> None:
    data = map_from_polygons(
        [[0, 0], [5, 0], [10, 0], [10, 5], [10, 10], [0, 10], [0, 4]],
        [[[1.0, 1.0], [1.5, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]],
    )
    assert len(data.boundary) == 4
    assert len(data.obstacles[0].exterior) == 4


def test_coordinates_within_tolerance_are_snapped_together() -> None:
    # An edge 1e-10 m off vertical is vertical; an obstacle 1e-12 m off the wall touches it.
    with pytest.warns(MapWarning, match="merged into the outer wall"):
        data = map_from_polygons(
            [[0.0, 0.0], [10.0, 0.0], [10 + 1e-10, 10.0], [0.0, 10.0]], [rect(1e-12, 1, 2, 3)]
        )
    assert data.obstacles == ()
    assert set(data.boundary[:, 0].tolist()) == {0.0, 2.0, 10.0}
    assert data.free_area == pytest.approx(100.0 - 4.0)


def test_overlapping_obstacles_are_merged_with_a_warning() -> None:
    with pytest.warns(MapWarning, match="obstacles 0, 2 overlap or touch") as record:
        data = map_from_polygons(SQUARE, [rect(1, 1, 3, 2), rect(6, 6, 7, 7), rect(2, 1, 3, 4)])
    assert len(record) == 1
    assert len(data.warnings) == 1 and "obstacles 0, 2" in data.warnings[0]
    assert len(data.obstacles) == 2
    assert data.free_area == pytest.approx(100.0 - 2.0 - 1.0 - 2.0)
    merged = max(data.obstacles, key=lambda o: o.area)
    assert len(merged.exterior) == 6 and merged.holes == ()


def test_ring_of_four_walls_leaves_a_free_hole() -> None:
    walls = [rect(2, 2, 8, 3), rect(2, 7, 8, 8), rect(2, 2, 3, 8), rect(7, 2, 8, 8)]
    with pytest.warns(MapWarning):
        data = map_from_polygons(SQUARE, walls)
    (wall,) = data.obstacles
    (hole,) = wall.holes
    x, y = hole.T
    assert np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) < 0  # clockwise
    assert data.free_area == pytest.approx(100.0 - (36.0 - 16.0))
    free = data.free_space()
    assert free.covers(shapely.Point(5, 5)) and free.covers(shapely.Point(1, 1))
    assert not free.covers(shapely.Point(2.5, 5))


def test_obstacle_touching_the_boundary_joins_the_outer_wall() -> None:
    with pytest.warns(MapWarning, match="obstacle 0 touches the boundary; merged"):
        data = map_from_polygons(SQUARE, [rect(0, 4, 3, 5)])
    assert data.obstacles == ()
    assert len(data.boundary) == 8
    assert data.free_area == pytest.approx(97.0)


def test_obstacle_splitting_the_building_is_kept_with_a_warning() -> None:
    with pytest.warns(MapWarning, match="split"):
        data = map_from_polygons(SQUARE, [rect(4, 0, 5, 10)])
    assert len(data.obstacles) == 1
    assert data.free_area == pytest.approx(90.0)
    assert len(data.free_space().geoms) == 2


@settings(max_examples=examples(40))
@given(world_specs())
def test_round_trip_keeps_free_space(spec: WorldSpec) -> None:
    data = spec.map_data()
    doc = json.loads(json.dumps(data.to_json()))
    assert set(doc) == {"name", "units", "boundary", "obstacles"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        again = parse_map(doc)
    assert again.free_area == pytest.approx(data.free_area, abs=1e-9)
    assert again.free_space().symmetric_difference(data.free_space()).area <= 1e-9
    # The file format has simple polygons only: holes become several polygons.
    assert all(isinstance(v, list) and len(v) >= 4 for v in doc["obstacles"])
    # Merging already happened: the reloaded map has the same rings.
    assert len(again.obstacles) == len(data.obstacles)


def test_save_and_load(tmp_path: Path) -> None:
    walls = [rect(2, 2, 8, 3), rect(2, 7, 8, 8), rect(2, 2, 3, 8), rect(7, 2, 8, 8)]
    data = _quiet(SQUARE, walls)
    path = tmp_path / "room.json"
    save_map(data, path)
    with pytest.warns(MapWarning):
        loaded = load_map(path)
    assert loaded.source == str(path)
    assert loaded.name == data.name
    assert loaded.free_area == pytest.approx(data.free_area)
    assert len(loaded.obstacles[0].holes) == 1
    assert loaded.bounds.width == 10.0 and loaded.bounds.height == 10.0


def test_bundled_maps_load() -> None:
    names = bundled_maps()
    if not names:
        pytest.skip("no bundled maps in planner/data yet")
    for name in names:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)
            data = load_map(name)
        assert data.free_area > 0
        assert math.isfinite(data.bounds.width)


def test_an_existing_file_wins_over_a_bundled_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    Path("office").write_text(json.dumps({**_doc(), "name": "local file"}), encoding="utf-8")
    assert load_map("office").name == "local file"
