"""The ``yamabico map import`` and ``yamabico map check`` commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from planner.world import bundled_maps, load_map
from tools.cli.cmd_map import register

OFFICE = (
    Path(__file__).parents[3] / ".." / "shared" / "data" / "ros-maps" / "turtlebot3_office"
) / "map_office_raw.yaml"


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="yamabico")
    sub = parser.add_subparsers()
    register(sub)
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


def write_map(folder: Path, pixels: np.ndarray, resolution: float = 0.1) -> Path:
    h, w = pixels.shape
    (folder / "room.pgm").write_bytes(
        f"P5\n# test\n{w} {h}\n255\n".encode() + pixels.astype(np.uint8).tobytes()
    )
    path = folder / "room.yaml"
    path.write_text(
        f"image: room.pgm\nresolution: {resolution}\norigin: [0.0, 0.0, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return path


def room_pixels() -> np.ndarray:
    img = np.full((20, 30), 254, dtype=np.uint8)
    img[5:10, 5:15] = 0  # a 1.0 x 0.5 m table
    img[15, 25] = 0  # one-cell speck: 0.01 m^2
    img[:, 28:] = 205  # unknown strip on the right
    return img


def test_import_writes_a_loadable_map_and_summarises(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "room.json"
    assert run(["map", "import", str(write_map(tmp_path, room_pixels())), "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip()
    assert "\n" not in line
    assert "30 x 20 cells" in line
    assert "1 specks dropped" in line
    assert "0 pinches closed" in line
    assert "8 walls" in line  # boundary rectangle and the table
    data = load_map(out)
    assert data.name == "room"
    assert len(data.obstacles) == 1
    assert data.free_area == pytest.approx(2.8 * 2.0 - 1.0 * 0.5)


def test_import_options_reach_the_importer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "room.json"
    yaml_path = str(write_map(tmp_path, room_pixels()))
    argv = ["map", "import", yaml_path, "--out", str(out), "--unknown-free"]
    assert run([*argv, "--min-speck", "0.001", "--name", "lab"]) == 0
    data = load_map(out)
    assert data.name == "lab"
    assert len(data.obstacles) == 2  # the speck stays
    assert data.free_area == pytest.approx(3.0 * 2.0 - 0.5 - 0.01)
    assert "0 specks dropped" in capsys.readouterr().out


def test_keep_all_writes_every_region(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = np.full((10, 20), 254, dtype=np.uint8)
    img[:, 8] = 0  # two rooms of 8 and 11 columns
    out = tmp_path / "rooms.json"
    argv = ["map", "import", str(write_map(tmp_path, img)), "--out", str(out), "--keep-all"]
    assert run(argv) == 0
    assert "1 more region" in capsys.readouterr().out
    assert load_map(out).free_area == pytest.approx(1.1 * 1.0)
    assert load_map(tmp_path / "rooms-2.json").free_area == pytest.approx(0.8 * 1.0)


def test_check_prints_the_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "room.json"
    assert run(["map", "import", str(write_map(tmp_path, room_pixels())), "--out", str(out)]) == 0
    capsys.readouterr()
    assert run(["map", "check", str(out)]) == 0
    text = capsys.readouterr().out
    assert "name: room" in text
    assert "walls: 8" in text
    assert "free area: 5.100 m^2" in text
    assert "bounding box: x 0 .. 2.8 m, y 0 .. 2 m" in text
    assert "obstacles: 1" in text
    assert "warnings: 0" in text


def test_check_lists_merge_warnings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "touching.json"
    square = [[1, 1], [2, 1], [2, 2], [1, 2]]
    beside = [[2, 1], [3, 1], [3, 2], [2, 2]]
    boundary = [[0, 0], [5, 0], [5, 5], [0, 5]]
    path.write_text(
        json.dumps({"name": "t", "units": "m", "boundary": boundary, "obstacles": [square, beside]})
    )
    assert run(["map", "check", str(path)]) == 0
    text = capsys.readouterr().out
    assert "obstacles: 1" in text
    assert "warnings: 1" in text
    assert "overlap or touch" in text


@pytest.mark.skipif("office" not in bundled_maps(), reason="no bundled office map")
def test_check_accepts_a_bundled_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["map", "check", "office"]) == 0
    assert "name: " in capsys.readouterr().out


def test_import_of_the_turtlebot_office(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if not OFFICE.is_file():
        pytest.skip("../shared/data/ros-maps is absent")
    out = tmp_path / "office.json"
    assert run(["map", "import", str(OFFICE), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "384 x 384 cells" in captured.out
    assert "note: image /home/logbot" in captured.err  # the author's path, replaced
    assert run(["map", "check", str(out)]) == 0
    assert "name: map_office_raw" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("files", "argv", "message"),
    [
        ({}, ["map", "import", "{d}/none.yaml", "--out", "{d}/o.json"], "file not found"),
        (
            {"bad.yaml": "image: [unclosed\n"},
            ["map", "import", "{d}/bad.yaml", "--out", "{d}/o.json"],
            "not valid YAML",
        ),
        (
            {"m.yaml": "image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\n", "m.pgm": "P5\n1 1\n"},
            ["map", "import", "{d}/m.yaml", "--out", "{d}/o.json"],
            "PGM header ends",
        ),
        (
            {"m.yaml": "image: m.pgm\nresolution: 1\norigin: [0, 0, 0.5]\n"},
            ["map", "import", "{d}/m.yaml", "--out", "{d}/o.json"],
            "not a multiple of 90 deg",
        ),
        ({}, ["map", "check", "{d}/none.json"], "no such file"),
        ({"x.json": "{ nope"}, ["map", "check", "{d}/x.json"], "malformed JSON"),
        (
            {
                "x.json": '{"name": "x", "units": "m", "boundary": [[0,0],[1,0],[1,1]], '
                '"obstacles": []}'
            },
            ["map", "check", "{d}/x.json"],
            "boundary",
        ),
    ],
)
def test_bad_input_is_one_line_on_stderr_and_exit_2(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    files: dict[str, str],
    argv: list[str],
    message: str,
) -> None:
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    code = run([a.format(d=tmp_path) for a in argv])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("error: ")
    assert message in lines[0]
    assert "Traceback" not in captured.err
    assert not (tmp_path / "o.json").exists()


def test_unwritable_output_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    yaml_path = str(write_map(tmp_path, room_pixels()))
    out = tmp_path / "no" / "such" / "dir" / "o.json"
    assert run(["map", "import", yaml_path, "--out", str(out)]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_negative_speck_area_is_rejected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    yaml_path = str(write_map(tmp_path, room_pixels()))
    argv = ["map", "import", yaml_path, "--out", str(tmp_path / "o.json"), "--min-speck", "-1"]
    assert run(argv) == 2
    assert "--min-speck" in capsys.readouterr().err


def test_cell_size_reaches_the_importer_and_the_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "room.json"
    yaml_path = str(write_map(tmp_path, room_pixels()))
    assert run(["map", "import", yaml_path, "--out", str(out), "--cell-size", "0.2"]) == 0
    line = capsys.readouterr().out.strip()
    # 0.2 m cells from the origin: the 1.0 x 0.5 m table grows to 1.2 x 0.6 m, 22 free
    # image cells more are blocked
    assert "resampled to 0.2 m cells (22 free cells blocked)" in line
    assert "8 walls" in line
    assert "gaps below" not in line
    data = load_map(out)
    assert data.free_area == pytest.approx(2.8 * 2.0 - 1.2 * 0.6)


def test_close_gaps_reaches_the_importer_and_the_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    img = np.full((20, 30), 254, dtype=np.uint8)
    img[:, 15] = 0  # a wall between rooms of 15 and 14 columns ...
    img[10, 15] = 254  # ... with a 0.1 m slit in it
    out = tmp_path / "rooms.json"
    yaml_path = str(write_map(tmp_path, img))
    assert run(["map", "import", yaml_path, "--out", str(out)]) == 0
    assert load_map(out).free_area == pytest.approx(2.9 * 2.0 + 0.01)
    capsys.readouterr()
    assert run(["map", "import", yaml_path, "--out", str(out), "--close-gaps", "0.15"]) == 0
    line = capsys.readouterr().out.strip()
    assert "gaps below 0.15 m closed (1 free cells filled)" in line
    assert "4 walls" in line
    assert "resampled" not in line
    assert load_map(out).free_area == pytest.approx(1.5 * 2.0)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--cell-size", "0.15"], "0.15 m is not a multiple of the map's resolution 0.1 m"),
        (["--cell-size", "0"], "--cell-size must be positive"),
        (["--close-gaps", "-0.1"], "--close-gaps must be >= 0"),
    ],
)
def test_bad_coarsening_flags_are_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], message: str
) -> None:
    yaml_path = str(write_map(tmp_path, room_pixels()))
    out = tmp_path / "o.json"
    assert run(["map", "import", yaml_path, "--out", str(out), *flags]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert message in lines[0]
    assert not out.exists()
