"""Map files, ROS maps and robots that do not fit: refused with the element and the reason."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from planner.config import ConfigError, parse_config
from planner.errors import MapError
from planner.world import (
    MAX_COORDINATE,
    check_robot_fits,
    import_ros_map_report,
    load_map,
    map_from_polygons,
)
from planner.world.rosfiles import MAX_PGM_SIDE, read_map_yaml, read_pgm

ROOM = {"name": "room", "units": "m", "boundary": [[0, 0], [6, 0], [6, 4], [0, 4]],
        "obstacles": []}


def write(tmp_path: Path, text: str, name: str = "map.json") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(("text", "words"), [
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (json.dumps(ROOM).replace("[6, 0]", "[1" + "0" * 400 + ", 0]"),
     "boundary, vertex 1: coordinates must be finite, got an integer too large"),
    (json.dumps(ROOM).replace("[6, 0]", "[" + "9" * 5000 + ", 0]"), "4300 digits"),
    (json.dumps(ROOM).replace("[6, 0]", "[1e300, 0]"), "must lie within +-1e+06 m"),
    (json.dumps(ROOM).replace("[6, 0]", "[NaN, 0]"), "must be finite"),
])
def test_hostile_map_files_are_refused(tmp_path: Path, text: str, words: str) -> None:
    with pytest.raises(MapError) as info:
        load_map(write(tmp_path, text))
    assert str(info.value).startswith(str(tmp_path / "map.json")) and words in str(info.value)
    assert "\n" not in str(info.value)


def test_coordinates_up_to_the_bound_are_accepted() -> None:
    b = MAX_COORDINATE
    data = map_from_polygons([(b - 10, b - 10), (b, b - 10), (b, b), (b - 10, b)])
    assert data.free_area == pytest.approx(100.0)


def test_a_staircase_of_twenty_thousand_walls_loads(tmp_path: Path) -> None:
    pts = [(0, 0)]
    for i in range(10_000):
        pts += [(i + 1, i), (i + 1, i + 1)]
    pts.append((0, 10_000))
    data = load_map(write(tmp_path, json.dumps({**ROOM, "boundary": pts})))
    assert sum(len(r) for r in data.free_rings()) == 20_002


def test_a_robot_that_fits_nowhere_is_refused_naming_r0() -> None:
    data = map_from_polygons([(0, 0), (3, 0), (3, 3), (0, 3)], name="closet")
    check_robot_fits(data, parse_config({"robot": {"r0": 1.49}, "sonar": {"w_min": 1.5,
                                                                           "w_max": 3.0}}))
    big = parse_config({"robot": {"r0": 1.5}, "sonar": {"w_min": 1.6, "w_max": 3.0}},
                       "robot.toml")
    with pytest.raises(ConfigError) as info:
        check_robot_fits(data, big)
    assert info.value.key == "r0" and info.value.section == "robot"
    assert "[robot] r0 = 1.5 m does not fit in map 'closet'" in str(info.value)
    assert "more than 1.5 m from a wall" in str(info.value)
    bumped = parse_config({"robot": {"r0": 1.2}, "safety": {"delta_r": 0.4},
                           "sonar": {"w_min": 1.7, "w_max": 3.0}})
    with pytest.raises(ConfigError, match=r"planning radius .* = 1.6 m does not fit"):
        check_robot_fits(data, bumped)


def _ros(tmp_path: Path, pgm: bytes, yaml: str = "") -> Path:
    (tmp_path / "m.pgm").write_bytes(pgm)
    text = yaml or "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
    return write(tmp_path, text, "m.yaml")


FREE_40x30 = b"P5\n40 30\n255\n" + bytes([254]) * 1200


@pytest.mark.parametrize(("pgm", "words"), [
    (b"P5\n" + b"9" * 5000 + b" 10\n255\n" + bytes(100), "PGM width has 5000 digits"),
    (f"P5\n{MAX_PGM_SIDE + 1} 1\n255\n".encode() + bytes(10), "larger than 100000 pixels"),
    (b"P2\n2 1\n255\n1 " + b"7" * 400 + b"\n", r"pixel \(row 0, column 1\) has 400 digits"),
])
def test_hostile_pgm_images_are_refused(tmp_path: Path, pgm: bytes, words: str) -> None:
    with pytest.raises(MapError, match=words):
        read_pgm(_ros(tmp_path, pgm).with_name("m.pgm"))


@pytest.mark.parametrize(("yaml", "words"), [
    ("image: m.pgm\nresolution: " + "9" * 400 + "\norigin: [0, 0, 0]\n",
     "field 'resolution' must be finite, got 99999"),
    ("image: m.pgm\nresolution: 1.0e+6\norigin: [0, 0, 0]\n", "must be positive and at most 10 m"),
    ("image: m.pgm\nresolution: 0.05\norigin: [1.0e+300, 0, 0]\n",
     "must lie within +-1e+06 m"),
    ("image: m.pgm\nresolution: 0.05\norigin: " + "[" * 700 + "]" * 700 + "\n",
     "not valid YAML"),
])
def test_hostile_ros_yaml_is_refused(tmp_path: Path, yaml: str, words: str) -> None:
    with pytest.raises(MapError) as info:
        read_map_yaml(_ros(tmp_path, FREE_40x30, yaml))
    assert words in str(info.value) and len(str(info.value)) < 300


@pytest.mark.parametrize(("kw", "words"), [
    ({"close_gaps": 1e12}, "close_gaps 1e+12 m is larger than the map itself"),
    ({"cell_size": 1e9}, "cell_size 1e+09 m is larger than the map itself"),
])
def test_cells_and_gaps_beyond_the_map_are_refused(tmp_path: Path, kw: dict[str, float],
                                                   words: str) -> None:
    with pytest.raises(MapError) as info:
        import_ros_map_report(_ros(tmp_path, FREE_40x30), **kw)  # type: ignore[arg-type]
    assert words in str(info.value) and "40 x 30 cells of 0.05 m: 2 m across" in str(info.value)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0])
def test_a_speck_area_that_is_not_a_number_is_refused(tmp_path: Path, value: float) -> None:
    with pytest.raises(ValueError, match="min_speck_area"):
        import_ros_map_report(_ros(tmp_path, FREE_40x30), min_speck_area=value)
