"""Import of ROS map_server occupancy grids (YAML + PGM) as rectilinear polygon maps."""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner.errors import MapError
from planner.geometry import Pose
from planner.world import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridVectorization,
    MapData,
    PgmImage,
    RosImport,
    cell_factor,
    classify_cells,
    close_pinches,
    close_slits,
    closing_width,
    coarsen_grid,
    import_ros_map,
    import_ros_map_report,
    label_components,
    load_map,
    read_map_yaml,
    read_pgm,
    save_map,
    trace_rings,
    vectorize_grid,
)
from tests.budget import examples

ROS_MAPS = Path(__file__).parents[3] / ".." / "shared" / "data" / "ros-maps"
WILLOW = ROS_MAPS / "willow" / "willow-full-0.05.yaml"
OFFICE = ROS_MAPS / "turtlebot3_office" / "map_office_raw.yaml"

# grey levels of a typical map_server image: 254 free, 0 occupied, 205 unknown
WHITE, BLACK, GREY = 254, 0, 205


# --------------------------------------------------------------------------- helpers


def write_p5(path: Path, pixels: np.ndarray, maxval: int = 255, comment: bool = True) -> Path:
    h, w = pixels.shape
    header = b"P5\n" + (b"# CREATOR: a test\n" if comment else b"")
    header += f"{w} {h}\n{maxval}\n".encode()
    dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
    path.write_bytes(header + np.asarray(pixels).astype(dtype).tobytes())
    return path


def write_p2(path: Path, pixels: np.ndarray, maxval: int = 255) -> Path:
    h, w = pixels.shape
    lines = ["P2", "# an ASCII map", f"{w} # width", f"{h}", f"{maxval}"]
    lines += [" ".join(str(int(v)) for v in row) + "  # a row" for row in pixels]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_yaml(
    folder: Path,
    pixels: np.ndarray,
    *,
    resolution: float = 1.0,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    negate: int = 0,
    occupied: float = 0.65,
    free: float = 0.196,
    fmt: str = "p5",
    extra: str = "",
    stem: str = "grid",
) -> Path:
    image = folder / f"{stem}.pgm"
    (write_p5 if fmt == "p5" else write_p2)(image, pixels)
    yaml_path = folder / f"{stem}.yaml"
    yaml_path.write_text(
        f"image: {image.name}\nresolution: {resolution}\n"
        f"origin: [{origin[0]}, {origin[1]}, {origin[2]}]\nnegate: {negate}\n"
        f"occupied_thresh: {occupied}\nfree_thresh: {free}\n{extra}"
    )
    return yaml_path


def canonical(ring: np.ndarray) -> list[tuple[float, float]]:
    """A ring as a vertex list starting at its smallest vertex, keeping its orientation."""
    pts = [(float(x), float(y)) for x, y in ring]
    k = pts.index(min(pts))
    return pts[k:] + pts[:k]


def ccw(points: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    return canonical(np.array(points))


def free_grid(h: int, w: int) -> np.ndarray:
    return np.full((h, w), WHITE, dtype=np.uint8)


def components_bfs(mask: np.ndarray) -> list[set[tuple[int, int]]]:
    """Reference 4-connected components, in raster order of their first cell."""
    seen = np.zeros_like(mask, dtype=bool)
    out: list[set[tuple[int, int]]] = []
    h, w = mask.shape
    for r in range(h):
        for c in range(w):
            if mask[r, c] and not seen[r, c]:
                comp: set[tuple[int, int]] = set()
                queue = deque([(r, c)])
                seen[r, c] = True
                while queue:
                    y, x = queue.popleft()
                    comp.add((y, x))
                    for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        yy, xx = y + dy, x + dx
                        if 0 <= yy < h and 0 <= xx < w and mask[yy, xx] and not seen[yy, xx]:
                            seen[yy, xx] = True
                            queue.append((yy, xx))
                out.append(comp)
    return out


def has_checkerboard(grid: np.ndarray) -> bool:
    a, b, c, d = grid[:-1, :-1], grid[:-1, 1:], grid[1:, :-1], grid[1:, 1:]
    return bool(((a & d & ~b & ~c) | (b & c & ~a & ~d)).any())


def free_polygon(data: MapData) -> shapely.Polygon:
    return shapely.Polygon(data.boundary, [o.exterior for o in data.obstacles])


# --------------------------------------------------------------------------- PGM


def test_p5_with_header_comment_reads_exactly(tmp_path: Path) -> None:
    pixels = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
    image = read_pgm(write_p5(tmp_path / "a.pgm", pixels))
    assert image.maxval == 255
    assert image.pixels.shape == (3, 4)
    np.testing.assert_array_equal(image.pixels, pixels)


def test_p5_sixteen_bit_is_big_endian(tmp_path: Path) -> None:
    pixels = np.array([[0, 256, 65535], [1000, 40000, 7]], dtype=np.int64)
    image = read_pgm(write_p5(tmp_path / "b.pgm", pixels, maxval=65535))
    assert image.maxval == 65535
    np.testing.assert_array_equal(image.pixels, pixels)


def test_p2_with_comments_reads_exactly(tmp_path: Path) -> None:
    pixels = np.array([[0, 5, 15], [15, 15, 3]])
    image = read_pgm(write_p2(tmp_path / "c.pgm", pixels, maxval=15))
    assert image.maxval == 15
    np.testing.assert_array_equal(image.pixels, pixels)


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"\x89PNG\r\n\x1a\n", "PNG"),
        (b"P6\n2 2\n255\n" + bytes(12), "only PGM"),
        (b"P5\n2 2\n255\n\x00\x00\x00", "truncated"),
        (b"P5\n2 x\n255\n" + bytes(4), "height is not a number"),
        (b"P5\n2 2\n", "ends before its maxval"),
        (b"P5\n2 2\n0\n" + bytes(4), "maxval 0"),
        (b"P5\n0 2\n255\n", "empty"),
        (b"P2\n2 2\n15\n1 2 3\n", "3 pixel values"),
        (b"P2\n2 2\n15\n1 2 3 16\n", "above maxval 15"),
        (b"P2\n2 2\n15\n1 2 a 4\n", "not a number"),
    ],
)
def test_bad_pgm_names_file_and_reason(tmp_path: Path, content: bytes, reason: str) -> None:
    path = tmp_path / "bad.pgm"
    path.write_bytes(content)
    with pytest.raises(MapError) as info:
        read_pgm(path)
    assert str(path) in str(info.value)
    assert reason in info.value.reason


def test_missing_pgm_is_a_map_error(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="not found"):
        read_pgm(tmp_path / "none.pgm")


# --------------------------------------------------------------------------- classification


def test_trinary_thresholds_cut_like_map_server() -> None:
    # p = (255 - v) / 255: occupied above 0.65 (v <= 89), free below 0.196 (v >= 206)
    v = np.array([[0, 89, 90, 205, 206, 255]], dtype=np.uint16)
    cells = classify_cells(PgmImage(v, 255), occupied_thresh=0.65, free_thresh=0.196)
    assert cells.tolist() == [[OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN, FREE, FREE]]


def test_a_probability_equal_to_a_threshold_is_unknown() -> None:
    # 153 / 255 == 0.6 and 51 / 255 == 0.2 exactly: map_server's comparisons are strict
    v = np.array([[101, 102, 204, 205]], dtype=np.uint16)
    cells = classify_cells(PgmImage(v, 255), occupied_thresh=0.6, free_thresh=0.2)
    assert cells.tolist() == [[OCCUPIED, UNKNOWN, UNKNOWN, FREE]]


def test_negate_swaps_black_and_white() -> None:
    # negated, p = v / 255: occupied for v >= 166, free for v <= 49
    v = np.array([[255, 166, 165, 50, 49, 0]], dtype=np.uint16)
    cells = classify_cells(PgmImage(v, 255), negate=True)
    assert cells.tolist() == [[OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN, FREE, FREE]]


def test_sixteen_bit_levels_are_scaled_by_maxval() -> None:
    v = np.array([[0, 65535, 32768]], dtype=np.uint16)
    cells = classify_cells(PgmImage(v, 65535))
    assert cells.tolist() == [[OCCUPIED, FREE, UNKNOWN]]


def test_raw_mode_reads_occupancy_values() -> None:
    v = np.array([[0, 19, 20, 65, 66, 100, 101, 255]], dtype=np.uint16)
    cells = classify_cells(PgmImage(v, 255), mode="raw")
    expected = [FREE, FREE, UNKNOWN, UNKNOWN, OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN]
    assert cells.tolist() == [expected]


# --------------------------------------------------------------------------- YAML


def test_yaml_fields_are_read(tmp_path: Path) -> None:
    path = write_yaml(tmp_path, free_grid(2, 2), resolution=0.05, origin=(-10.0, 2.5, 0.0))
    meta = read_map_yaml(path)
    assert meta.resolution == 0.05
    assert meta.origin == Pose(-10.0, 2.5, 0.0)
    assert meta.image == tmp_path / "grid.pgm"
    assert meta.mode == "trinary"
    assert meta.notes == ()


def test_absolute_image_path_falls_back_beside_the_yaml(tmp_path: Path) -> None:
    write_p5(tmp_path / "m.pgm", free_grid(2, 2))
    path = tmp_path / "m.yaml"
    path.write_text(
        "image: /home/someone/catkin_ws/maps/m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    meta = read_map_yaml(path)
    assert meta.image == tmp_path / "m.pgm"
    assert any("/home/someone/catkin_ws/maps/m.pgm" in n for n in meta.notes)


def test_missing_image_names_both_places(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text("image: /nowhere/x.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match=r"/nowhere/x\.pgm not found, nor x\.pgm"):
        read_map_yaml(path)


def test_quarter_turn_yaw_is_snapped(tmp_path: Path) -> None:
    path = write_yaml(tmp_path, free_grid(2, 2), origin=(0.0, 0.0, 1.5708))
    meta = read_map_yaml(path)
    assert meta.quarter_turns == 1
    assert meta.origin.theta == math.pi / 2
    assert any("90 deg" in n for n in meta.notes)


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        ("image: g.pgm\nresolution: 0.05\norigin: [0, 0, 0.3]\n", "not a multiple of 90 deg"),
        ("image: g.pgm\norigin: [0, 0, 0]\n", "'resolution' is missing"),
        ("image: g.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "must be positive"),
        ("image: g.pgm\nresolution: fast\norigin: [0, 0, 0]\n", "must be a number"),
        ("image: g.pgm\nresolution: 1\norigin: 3\n", "[x, y, yaw]"),
        ("image: g.pgm\nresolution: 1\norigin: [0, 0, 0]\nnegate: 2\n", "0 or 1"),
        ("image: g.pgm\nresolution: 1\norigin: [0, 0, 0]\nfree_thresh: 0.9\n", "exceeds"),
        ("image: g.pgm\nresolution: 1\norigin: [0, 0, 0]\nmode: fancy\n", "'mode'"),
        ("image: g.pgm\nresolution: [1\n", "not valid YAML"),
        ("- just\n- a list\n", "not a map_server YAML"),
        ("image: other.pgm\nresolution: 1\norigin: [0, 0, 0]\n", "not found"),
    ],
)
def test_bad_yaml_is_a_clear_map_error(tmp_path: Path, body: str, reason: str) -> None:
    write_p5(tmp_path / "g.pgm", free_grid(2, 2))
    path = tmp_path / "m.yaml"
    path.write_text(body)
    with pytest.raises(MapError) as info:
        read_map_yaml(path)
    assert info.value.source == str(path)
    assert reason in info.value.reason


def test_missing_yaml_is_a_map_error(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="file not found"):
        import_ros_map(tmp_path / "none.yaml")


# --------------------------------------------------------------------------- exact polygons


def test_all_free_grid_is_its_rectangle(tmp_path: Path) -> None:
    path = write_yaml(tmp_path, free_grid(4, 5), resolution=0.5, origin=(1.0, 2.0, 0.0))
    data = import_ros_map(path)
    assert canonical(data.boundary) == ccw([(1.0, 2.0), (3.5, 2.0), (3.5, 4.0), (1.0, 4.0)])
    assert data.obstacles == ()
    assert data.name == "grid"
    # the wall around the image is never a speck, however large the speck area
    huge = import_ros_map_report(path, min_speck_area=1e6)
    assert huge.specks_dropped == 0
    assert canonical(huge.map_data.boundary) == canonical(data.boundary)


def test_obstacle_cells_map_to_exact_corners(tmp_path: Path) -> None:
    img = free_grid(6, 6)
    img[1:3, 3:5] = BLACK  # image rows 1..2 (from the top), columns 3..4
    path = write_yaml(tmp_path, img, resolution=0.05, origin=(-10.0, -10.0, 0.0))
    data = import_ros_map(path, min_speck_area=0.0)
    res, ox, oy = 0.05, -10.0, -10.0
    # row r spans y in [oy + (H - 1 - r) res, oy + (H - r) res]: rows 1..2 -> j = 3..4
    x0, x1 = ox + 3 * res, ox + 5 * res
    y0, y1 = oy + 3 * res, oy + 5 * res
    assert len(data.obstacles) == 1
    assert canonical(data.obstacles[0].exterior) == ccw([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    assert canonical(data.boundary) == ccw(
        [(ox, oy), (ox + 0.3, oy), (ox + 0.3, oy + 0.3), (ox, oy + 0.3)]
    )


def test_p2_and_negate_give_the_same_map(tmp_path: Path) -> None:
    img = free_grid(5, 7)
    img[2, 2:5] = BLACK
    plain = import_ros_map(write_yaml(tmp_path, img, stem="plain"), min_speck_area=0.0)
    negated = import_ros_map(
        write_yaml(tmp_path, 255 - img, negate=1, fmt="p2", stem="neg"), min_speck_area=0.0
    )
    assert canonical(plain.obstacles[0].exterior) == canonical(negated.obstacles[0].exterior)
    assert canonical(plain.obstacles[0].exterior) == ccw([(2, 2), (5, 2), (5, 3), (2, 3)])


@pytest.mark.parametrize(
    ("cells", "expected"),
    [
        # cells (i, j) = (2, 3) and (3, 2) meet at (3, 3); on a tie of occupied neighbours
        # the lower free cell (image row 3, column 2) is taken: an L of three cells
        ([(2, 2), (3, 3)], [(2, 2), (4, 2), (4, 3), (3, 3), (3, 4), (2, 4)]),
        # the other diagonal: again the lower cell, now image row 3, column 3
        ([(2, 3), (3, 2)], [(2, 2), (4, 2), (4, 4), (3, 4), (3, 3), (2, 3)]),
        # (row 2, column 3) has three occupied neighbours, (row 3, column 2) two: the first
        # is taken although it is the upper one, giving a T
        (
            [(2, 2), (3, 3), (2, 4)],
            [(2, 3), (3, 3), (3, 2), (4, 2), (4, 3), (5, 3), (5, 4), (2, 4)],
        ),
    ],
)
def test_diagonal_pinch_is_closed_with_one_cell(
    tmp_path: Path, cells: list[tuple[int, int]], expected: list[tuple[int, int]]
) -> None:
    img = free_grid(6, 6)
    for row, col in cells:
        img[row, col] = BLACK
    report = import_ros_map_report(write_yaml(tmp_path, img), min_speck_area=0.0)
    assert report.pinches_closed == 1
    (obstacle,) = report.map_data.obstacles
    assert canonical(obstacle.exterior) == ccw(expected)


def test_pinch_against_the_outer_wall_is_closed(tmp_path: Path) -> None:
    img = free_grid(4, 4)
    img[0, 0] = BLACK  # a corner cell, part of the outer wall
    img[1, 1] = BLACK  # meets it only at a point
    report = import_ros_map_report(write_yaml(tmp_path, img), min_speck_area=0.0)
    assert report.pinches_closed == 1
    assert report.map_data.obstacles == ()
    assert free_polygon(report.map_data).area == 16 - 3


def test_small_speck_is_dropped_and_large_one_kept(tmp_path: Path) -> None:
    img = free_grid(8, 8)
    img[2, 2] = BLACK
    img[5:7, 5:7] = BLACK
    path = write_yaml(tmp_path, img, resolution=0.5)
    report = import_ros_map_report(path, min_speck_area=0.5)  # 1 cell = 0.25 m^2
    assert report.specks_dropped == 1
    assert report.speck_cells == 1
    (obstacle,) = report.map_data.obstacles
    assert canonical(obstacle.exterior) == ccw([(2.5, 0.5), (3.5, 0.5), (3.5, 1.5), (2.5, 1.5)])
    kept = import_ros_map_report(path, min_speck_area=0.25)  # 0.25 is not below 0.25
    assert kept.specks_dropped == 0
    assert len(kept.map_data.obstacles) == 2


def test_unknown_counts_as_occupied_unless_asked(tmp_path: Path) -> None:
    img = free_grid(4, 6)
    img[:, 4:] = GREY
    path = write_yaml(tmp_path, img)
    strict = import_ros_map_report(path)
    assert strict.cells_unknown == 8
    assert canonical(strict.map_data.boundary) == ccw([(0, 0), (4, 0), (4, 4), (0, 4)])
    lenient = import_ros_map(path, unknown_is_free=True)
    assert canonical(lenient.boundary) == ccw([(0, 0), (6, 0), (6, 4), (0, 4)])


def test_largest_room_is_kept_and_others_on_request(tmp_path: Path) -> None:
    img = free_grid(5, 9)
    img[:, 3] = BLACK  # a wall: room of 3 columns on the left, 5 on the right
    path = write_yaml(tmp_path, img, resolution=0.5)
    report = import_ros_map_report(path, min_speck_area=0.0)
    assert canonical(report.map_data.boundary) == ccw([(2.0, 0), (4.5, 0), (4.5, 2.5), (2.0, 2.5)])
    assert report.pockets_filled == 1
    assert report.pocket_cells == 15
    both = import_ros_map_report(path, min_speck_area=0.0, keep="all")
    assert [m.name for m in both.regions] == ["grid", "grid-2"]
    assert canonical(both.regions[1].boundary) == ccw([(0, 0), (1.5, 0), (1.5, 2.5), (0, 2.5)])
    # a seed picks the room it lies in, whatever its size
    seeded = import_ros_map(path, min_speck_area=0.0, seed=(0.7, 1.0))
    assert canonical(seeded.boundary) == canonical(both.regions[1].boundary)
    with pytest.raises(MapError, match="occupied cell"):
        import_ros_map(path, seed=(1.7, 1.0))
    # rooms below the speck area are not kept even on request
    small = import_ros_map_report(path, min_speck_area=4.0, keep="all")
    assert len(small.regions) == 1


def test_free_pocket_inside_an_obstacle_is_filled(tmp_path: Path) -> None:
    img = free_grid(9, 9)
    img[2:7, 2:7] = BLACK
    img[4, 4] = WHITE  # a closet nobody can enter
    report = import_ros_map_report(write_yaml(tmp_path, img), min_speck_area=0.0)
    assert report.pockets_filled == 1
    (obstacle,) = report.map_data.obstacles
    assert obstacle.holes == ()
    assert canonical(obstacle.exterior) == ccw([(2, 2), (7, 2), (7, 7), (2, 7)])


def test_quarter_turn_origin_rotates_the_grid(tmp_path: Path) -> None:
    img = free_grid(2, 3)  # 3 wide, 2 high in grid units
    path = write_yaml(tmp_path, img, origin=(10.0, 0.0, math.pi / 2))
    data = import_ros_map(path)
    # (x, y) -> (10 - y, x): the rectangle [0, 3] x [0, 2] becomes [8, 10] x [0, 3]
    assert canonical(data.boundary) == ccw([(8, 0), (10, 0), (10, 3), (8, 3)])


def test_all_occupied_map_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="no free cell"):
        import_ros_map(write_yaml(tmp_path, np.zeros((3, 3), dtype=np.uint8)))


def test_scale_mode_follows_the_unknown_policy(tmp_path: Path) -> None:
    img = free_grid(3, 4)
    img[:, 3] = 150  # between the thresholds
    path = write_yaml(tmp_path, img, extra="mode: scale\n")
    report = import_ros_map_report(path)
    assert canonical(report.map_data.boundary) == ccw([(0, 0), (3, 0), (3, 3), (0, 3)])
    assert any("scale mode" in n for n in report.notes)


def test_saved_map_loads_back_identically(tmp_path: Path) -> None:
    img = free_grid(10, 12)
    img[2:4, 2:9] = BLACK
    img[6, 5:7] = BLACK
    img[7, 7] = BLACK  # pinch with (6, 6)
    data = import_ros_map(write_yaml(tmp_path, img, resolution=0.05), min_speck_area=0.0)
    save_map(data, tmp_path / "out.json")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing may need merging
        loaded = load_map(tmp_path / "out.json")
    assert canonical(loaded.boundary) == canonical(data.boundary)
    assert sorted(canonical(o.exterior) for o in loaded.obstacles) == sorted(
        canonical(o.exterior) for o in data.obstacles
    )
    assert loaded.free_area == pytest.approx(data.free_area, rel=1e-12)


# --------------------------------------------------------------------------- properties

small_grids = arrays(np.bool_, st.tuples(st.integers(1, 12), st.integers(1, 12)))


@settings(max_examples=examples(80))
@given(small_grids)
def test_labels_match_a_breadth_first_search(mask: np.ndarray) -> None:
    labels, count = label_components(mask)
    reference = components_bfs(mask)
    assert count == len(reference)
    for k, comp in enumerate(reference, start=1):
        rows, cols = np.nonzero(labels == k)
        assert set(zip(rows.tolist(), cols.tolist(), strict=True)) == comp


@settings(max_examples=examples(80))
@given(small_grids)
def test_closing_pinches_only_adds_cells_and_leaves_none(mask: np.ndarray) -> None:
    closed, filled = close_pinches(mask)
    assert not has_checkerboard(closed)
    assert np.all(closed >= mask)
    assert filled == int(closed.sum() - mask.sum())
    if not has_checkerboard(mask):
        assert filled == 0


@settings(max_examples=examples(60))
@given(small_grids)
def test_traced_rings_bound_exactly_the_region(mask: np.ndarray) -> None:
    region = ~close_pinches(~np.pad(mask, 1))[0]  # pinch-free, with an empty border
    labels, _ = label_components(region)
    rings = trace_rings(labels)
    for ring in rings:
        assert ring.region > 0
        n = len(ring.vertices)
        step = np.roll(ring.vertices, -1, axis=0) - ring.vertices
        assert np.all((step[:, 0] == 0) != (step[:, 1] == 0))  # axis-parallel, non-zero
        turns = step[:, 0] * np.roll(step[:, 1], -1) - step[:, 1] * np.roll(step[:, 0], -1)
        assert np.all(turns != 0)  # corners only
        assert shapely.LinearRing(ring.vertices).is_simple
        assert n >= 4
    # the signed areas of each region's rings add up to its cell count
    for k in range(1, int(labels.max()) + 1):
        assert sum(r.area for r in rings if r.region == k) == int((labels == k).sum())
        assert sum(1 for r in rings if r.region == k and r.area > 0) == 1


@settings(max_examples=examples(40))
@given(small_grids, st.sampled_from([0.05, 0.1, 1.0]))
def test_map_covers_the_largest_free_component(occupied: np.ndarray, res: float) -> None:
    # reference: pinches closed on the grid with its occupied surround, then the largest
    # free component by breadth-first search
    closed = close_pinches(np.pad(occupied[::-1], 1, constant_values=True))[0]
    comps = components_bfs(~closed)
    if not comps:
        with pytest.raises(MapError, match="no free cell"):
            vectorize_grid(occupied, res, Pose(-1.0, 2.0, 0.0), min_speck_area=0.0)
        return
    result = vectorize_grid(occupied, res, Pose(-1.0, 2.0, 0.0), min_speck_area=0.0)
    data = result.regions[0]
    biggest = max(len(c) for c in comps)
    polygon = free_polygon(data)
    assert polygon.is_valid
    assert polygon.area == pytest.approx(biggest * res * res, rel=1e-9)
    j, i = np.mgrid[0 : closed.shape[0], 0 : closed.shape[1]]
    cx = -1.0 + (i - 1 + 0.5) * res
    cy = 2.0 + (j - 1 + 0.5) * res
    inside = shapely.contains_xy(polygon, cx, cy)
    cells = set(zip(*np.nonzero(inside), strict=True))
    assert any(cells == c for c in comps if len(c) == biggest)


# --------------------------------------------------------------------------- coarser walls


def free_squares_reference(occupied: np.ndarray, width: int) -> np.ndarray:
    """Closing by definition: a free cell stays free only inside a free width x width square."""
    h, w = occupied.shape
    stays = np.zeros((h, w), dtype=bool)
    for r in range(h - width + 1):
        for c in range(w - width + 1):
            if not occupied[r : r + width, c : c + width].any():
                stays[r : r + width, c : c + width] = True
    return ~stays


def wall_total(regions: Sequence[MapData]) -> int:
    return sum(len(d.boundary) + sum(len(o.exterior) for o in d.obstacles) for d in regions)


def test_cell_factor_accepts_only_whole_multiples() -> None:
    assert cell_factor(0.05, 0.05) == 1
    assert cell_factor(0.1, 0.05) == 2
    assert cell_factor(0.15, 0.05) == 3  # 0.15 / 0.05 is 3.0000000000000004
    for bad in (0.12, 0.025):
        with pytest.raises(ValueError, match=rf"{bad} m is not a multiple .* 0\.05 m"):
            cell_factor(bad, 0.05)
    with pytest.raises(ValueError, match="positive"):
        cell_factor(-0.1, 0.05)


def test_closing_width_rounds_up_to_whole_cells() -> None:
    assert closing_width(0.0, 0.05) == 0
    assert closing_width(0.04, 0.05) == 1
    assert closing_width(0.1, 0.05) == 2
    assert closing_width(0.12, 0.05) == 3
    assert closing_width(0.15, 0.05) == 3  # not 4: the ratio is 3 to rounding error
    assert closing_width(0.3, 0.1) == 3  # 0.3 / 0.1 is 2.9999999999999996
    with pytest.raises(ValueError, match=">= 0"):
        closing_width(-0.1, 0.05)


def test_coarse_blocks_are_free_only_when_all_their_cells_are() -> None:
    fine = np.zeros((3, 5), dtype=bool)  # grid order: row 0 at the bottom
    fine[0, 1] = True
    # coarse row 1 covers fine rows 2 and 3, and column 2 fine columns 4 and 5: both
    # reach beyond the grid, so they are occupied
    assert coarsen_grid(fine, 2).tolist() == [[True, False, True], [True, True, True]]
    assert coarsen_grid(fine, 1).tolist() == fine.tolist()
    assert coarsen_grid(fine, 3).tolist() == [[True, True]]
    with pytest.raises(ValueError):
        coarsen_grid(fine, 0)


@pytest.mark.parametrize("slit", [1, 2, 3])
def test_closing_fills_slits_narrower_than_the_square(slit: int) -> None:
    grid = np.zeros((9, 11), dtype=bool)
    grid[:, 5] = True
    grid[3 : 3 + slit, 5] = False  # a door of `slit` cells in the wall
    closed, filled = close_slits(grid, 3)
    expected = grid.copy()
    if slit < 3:
        expected[:, 5] = True
    assert closed.tolist() == expected.tolist()
    assert filled == (slit if slit < 3 else 0)


def test_closing_against_the_grid_edge() -> None:
    grid = np.zeros((6, 6), dtype=bool)
    grid[1, :] = True  # a wall one cell from the edge: the row beyond it is a slit
    closed, filled = close_slits(grid, 2)
    expected = grid.copy()
    expected[0, :] = True
    assert closed.tolist() == expected.tolist()
    assert filled == 6


@settings(max_examples=examples(120))
@given(small_grids, st.integers(0, 5))
def test_closing_is_the_free_square_closing(mask: np.ndarray, width: int) -> None:
    closed, filled = close_slits(mask, width)
    expected = free_squares_reference(mask, width) if width > 1 else mask
    np.testing.assert_array_equal(closed, expected)
    assert np.all(closed >= mask)  # only ever occupies
    assert filled == int(closed.sum() - mask.sum())
    np.testing.assert_array_equal(close_slits(closed, width)[0], closed)  # idempotent


@settings(max_examples=examples(80))
@given(small_grids, st.integers(1, 5))
def test_coarsening_matches_a_block_by_block_reference(mask: np.ndarray, factor: int) -> None:
    coarse = coarsen_grid(mask, factor)
    h, w = mask.shape
    assert coarse.shape == (math.ceil(h / factor), math.ceil(w / factor))
    for row in range(coarse.shape[0]):
        for col in range(coarse.shape[1]):
            block = mask[row * factor : (row + 1) * factor, col * factor : (col + 1) * factor]
            whole = block.shape == (factor, factor)
            assert coarse[row, col] == (not whole or bool(block.any()))


def test_cell_size_resamples_from_the_origin(tmp_path: Path) -> None:
    img = free_grid(7, 9)  # 9 x 7 cells of 0.5 m from (1, 2)
    img[3, 3] = BLACK  # grid cell (3, 3)
    path = write_yaml(tmp_path, img, resolution=0.5, origin=(1.0, 2.0, 0.0))
    fine = import_ros_map_report(path)
    assert canonical(fine.map_data.boundary) == ccw([(1, 2), (5.5, 2), (5.5, 5.5), (1, 5.5)])
    report = import_ros_map_report(path, cell_size=1.0)
    data = report.map_data
    # coarse cells of 1 m from (1, 2); the ones cut by the top and right edges are occupied
    assert canonical(data.boundary) == ccw([(1, 2), (5, 2), (5, 5), (1, 5)])
    (obstacle,) = data.obstacles
    assert canonical(obstacle.exterior) == ccw([(2, 3), (3, 3), (3, 4), (2, 4)])
    assert report.cell_size == 1.0
    assert report.resolution == 0.5
    # blocked: the top row (9 cells), the right column (6) and the obstacle's block (3)
    assert report.resample_cells == 18
    assert report.gap_cells == 0
    assert data.free_area == pytest.approx(fine.map_data.free_area - 18 * 0.25)
    # a cell size equal to the resolution changes nothing
    same = import_ros_map_report(path, cell_size=0.5)
    assert canonical(same.map_data.boundary) == canonical(fine.map_data.boundary)
    assert same.resample_cells == 0


def test_cell_size_on_a_rotated_grid(tmp_path: Path) -> None:
    path = write_yaml(tmp_path, free_grid(2, 3), origin=(10.0, 0.0, math.pi / 2))
    data = import_ros_map(path, cell_size=2.0)
    # grid cells [0, 2] x [0, 2] stay free; (x, y) -> (10 - y, x)
    assert canonical(data.boundary) == ccw([(8, 0), (10, 0), (10, 2), (8, 2)])


def test_unknown_cells_follow_the_policy_before_resampling(tmp_path: Path) -> None:
    img = free_grid(4, 4)
    img[0, 0] = GREY  # top-left cell unknown: grid cell (0, 3)
    path = write_yaml(tmp_path, img)
    strict = import_ros_map(path, cell_size=2.0)
    # the coarse block holding it, grid cells [0, 2] x [2, 4], is occupied
    assert canonical(strict.boundary) == ccw([(0, 0), (4, 0), (4, 4), (2, 4), (2, 2), (0, 2)])
    lenient = import_ros_map(path, cell_size=2.0, unknown_is_free=True)
    assert canonical(lenient.boundary) == ccw([(0, 0), (4, 0), (4, 4), (0, 4)])


def test_a_cell_size_off_the_resolution_names_both(tmp_path: Path) -> None:
    path = write_yaml(tmp_path, free_grid(4, 4), resolution=0.05)
    with pytest.raises(MapError) as info:
        import_ros_map(path, cell_size=0.12)
    assert info.value.source == str(path)
    assert "0.12 m is not a multiple of the map's resolution 0.05 m" in info.value.reason
    with pytest.raises(ValueError, match="cell_size must be positive"):
        import_ros_map(path, cell_size=0.0)
    with pytest.raises(ValueError, match="close_gaps must be >= 0"):
        import_ros_map(path, close_gaps=-0.1)


@pytest.mark.parametrize(("slit", "closed"), [(1, True), (2, True), (3, False)])
def test_close_gaps_shuts_a_narrow_door(tmp_path: Path, slit: int, closed: bool) -> None:
    img = free_grid(12, 16)
    img[:, 8] = BLACK  # a wall: 8 columns on the left, 7 on the right
    img[3 : 3 + slit, 8] = WHITE  # a door of `slit` cells (0.05 m each)
    path = write_yaml(tmp_path, img, resolution=0.05)
    plain = import_ros_map_report(path)
    report = import_ros_map_report(path, close_gaps=0.15)
    assert report.closing_width == 3
    if closed:
        # the door is filled; the left room is the larger
        assert canonical(report.map_data.boundary) == ccw([(0, 0), (0.4, 0), (0.4, 0.6), (0, 0.6)])
        assert report.gap_cells == slit
        assert report.pockets_filled == 1
    else:
        assert canonical(report.map_data.boundary) == canonical(plain.map_data.boundary)
        assert report.gap_cells == 0
        assert len(report.map_data.boundary) == 12  # two rooms and the door


def test_close_gaps_smooths_a_notch(tmp_path: Path) -> None:
    img = free_grid(12, 14)
    img[4:8, 4:10] = BLACK
    img[4, 6] = WHITE  # a notch one cell wide in the block's top face
    path = write_yaml(tmp_path, img, resolution=0.05)
    (ragged,) = import_ros_map(path).obstacles
    assert len(ragged.exterior) == 8
    report = import_ros_map_report(path, close_gaps=0.1)
    (obstacle,) = report.map_data.obstacles
    # image rows 4..7 are grid rows 4..7 of 12; columns 4..9
    assert canonical(obstacle.exterior) == ccw([(0.2, 0.2), (0.5, 0.2), (0.5, 0.4), (0.2, 0.4)])
    assert report.gap_cells == 1


def test_seed_is_found_on_the_coarse_grid(tmp_path: Path) -> None:
    img = free_grid(6, 9)
    img[:, 3] = BLACK  # 3 columns on the left, 5 on the right
    path = write_yaml(tmp_path, img)
    left = import_ros_map(path, seed=(0.5, 0.5), cell_size=2.0)
    # left room: columns 0..2, coarse block column 0 only (block 1 holds the wall)
    assert canonical(left.boundary) == ccw([(0, 0), (2, 0), (2, 6), (0, 6)])
    with pytest.raises(MapError, match="occupied cell after resampling to 2 m cells"):
        import_ros_map(path, seed=(2.5, 0.5), cell_size=2.0)


# every cell drawn (no fill value), about one in eight occupied: a room with clutter
coarse_grids = arrays(
    np.bool_,
    st.tuples(st.integers(4, 20), st.integers(4, 20)),
    elements=st.sampled_from([False] * 7 + [True]),
    fill=st.nothing(),
)


@settings(max_examples=examples(120))
@given(
    coarse_grids,
    st.integers(1, 4),
    st.sampled_from([0.0, 0.05, 0.1, 0.15, 0.25]),
    st.sampled_from(["largest", "all"]),
    st.sampled_from([0.0, 0.01, 0.05]),
)
def test_coarser_options_never_add_free_space(
    occupied: np.ndarray,
    factor: int,
    gaps: float,
    keep: Literal["largest", "all"],
    speck: float,
) -> None:
    res = 0.05
    origin = Pose(-1.0, 2.0, 0.0)

    def run(cell_size: float | None, close_gaps: float) -> GridVectorization:
        return vectorize_grid(
            occupied,
            res,
            origin,
            min_speck_area=speck,
            keep=keep,
            cell_size=cell_size,
            close_gaps=close_gaps,
        )

    try:
        plain = run(None, 0.0)
    except MapError:
        with pytest.raises(MapError):
            run(factor * res, gaps)
        return
    try:
        coarse = run(factor * res, gaps)
    except MapError as exc:
        assert "no free cell is left after" in exc.reason
        return
    before = shapely.union_all([free_polygon(d) for d in plain.regions])
    after = shapely.union_all([free_polygon(d) for d in coarse.regions])
    assert all(free_polygon(d).is_valid for d in coarse.regions)
    assert after.difference(before).area == 0.0
    # the report accounts for every image cell that changed
    free0 = int((~occupied).sum())
    kept = (
        free0
        - coarse.pinches_closed
        + coarse.speck_cells
        - coarse.pocket_cells
        - coarse.resample_cells
        - coarse.gap_cells
    )
    assert sum(d.free_area for d in coarse.regions) == pytest.approx(kept * res * res)
    if factor == 1 and gaps <= res:
        assert wall_total(coarse.regions) == wall_total(plain.regions)


# --------------------------------------------------------------------------- real maps


@pytest.fixture(scope="module")
def willow() -> RosImport:
    if not WILLOW.is_file():
        pytest.skip("../shared/data/ros-maps is absent")
    return import_ros_map_report(WILLOW)


def test_willow_imports_as_one_building(willow: RosImport, tmp_path: Path) -> None:
    assert (willow.width, willow.height) == (962, 1088)
    assert willow.cells_occupied + willow.cells_free + willow.cells_unknown == 962 * 1088
    data = willow.map_data
    b = data.bounds
    assert 0.0 <= b.xmin < b.xmax <= 962 * 0.05 + 1e-9
    assert 0.0 <= b.ymin < b.ymax <= 1088 * 0.05 + 1e-9
    # the kept region cannot hold more than the free cells plus the dropped specks
    assert data.free_area <= (willow.cells_free + willow.speck_cells) * 0.0025 + 1e-6
    # ... and is most of the free space (a connected office, not a fragment)
    assert data.free_area > 0.9 * willow.cells_free * 0.0025
    assert len(data.obstacles) > 20
    assert free_polygon(data).is_valid
    assert data.warnings == ()  # nothing needed merging
    save_map(data, tmp_path / "willow.json")
    loaded = load_map(tmp_path / "willow.json")
    assert loaded.warnings == ()
    assert len(loaded.boundary) == len(data.boundary)
    assert len(loaded.obstacles) == len(data.obstacles)
    assert loaded.free_area == pytest.approx(data.free_area, rel=1e-9)


def test_office_image_path_falls_back_and_imports(tmp_path: Path) -> None:
    if not OFFICE.is_file():
        pytest.skip("../shared/data/ros-maps is absent")
    report = import_ros_map_report(OFFICE)
    assert any("does not exist" in n for n in report.notes)
    assert (report.width, report.height) == (384, 384)
    data = report.map_data
    b = data.bounds
    assert b.xmin >= -10.0 and b.xmax <= -10.0 + 384 * 0.05
    assert data.free_area <= (report.cells_free + report.speck_cells) * 0.0025 + 1e-6
    assert data.free_area > 0.9 * report.cells_free * 0.0025
    # the office is mapped from inside: unknown space as free opens it to the whole image
    lenient = import_ros_map(OFFICE, unknown_is_free=True)
    assert lenient.free_area > 2 * data.free_area
    save_map(data, tmp_path / "office.json")
    loaded = load_map(tmp_path / "office.json")
    assert loaded.warnings == ()
    assert loaded.free_area == pytest.approx(data.free_area, rel=1e-9)


@pytest.fixture(scope="module")
def willow_coarse() -> RosImport:
    if not WILLOW.is_file():
        pytest.skip("../shared/data/ros-maps is absent")
    return import_ros_map_report(WILLOW, cell_size=0.1, close_gaps=0.15)


def test_willow_coarse_cells_halve_the_walls_safely(
    willow: RosImport, willow_coarse: RosImport, tmp_path: Path
) -> None:
    report = willow_coarse
    assert report.cell_size == pytest.approx(0.1)
    assert report.closing_width == 2
    assert report.resample_cells > 0
    assert report.gap_cells > 0
    assert report.wall_count < willow.wall_count / 2
    data = report.map_data
    fine, coarse = free_polygon(willow.map_data), free_polygon(data)
    assert coarse.is_valid
    assert coarse.difference(fine).area == 0.0
    # still the building, not a fragment of it
    assert data.free_area > 0.85 * willow.map_data.free_area
    assert data.warnings == ()
    save_map(data, tmp_path / "willow-coarse.json")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = load_map(tmp_path / "willow-coarse.json")
    assert loaded.warnings == ()
    assert len(loaded.obstacles) == len(data.obstacles)
    assert loaded.free_area == pytest.approx(data.free_area, rel=1e-9)
