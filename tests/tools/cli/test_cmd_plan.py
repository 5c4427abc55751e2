"""``yamabico plan``: a room-to-room query on the bundled office, bad input, the picture."""

from __future__ import annotations

import argparse
import io
import json
import math
import re
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import RobotConfig
from planner.curves import validate
from planner.query import check_plan_json
from planner.query.plan_json import Plan
from planner.roadmaps import build_smooth_net, save_net
from planner.world import World, load_map, save_map, synthetic_office
from tests.budget import examples
from tools.cli.cmd_plan import parse_pose, register

# Meeting room (south side, x 14.12..21.12) to office N5 (north side, x 21.48..27.48): both
# poses well inside the rooms' interiors, through two doors and the corridor.
START = "17.6,6.3,0"
GOAL = "24.5,14.5,-90"
# Inside the wall between the meeting room and office S3 (x 21.12..21.24).
IN_WALL = "21.18,4.0,0"

SUMMARY = re.compile(
    r"^status (ok|no_path), length (\d+\.\d{3}) m, cost (-|\d+\.\d{3}), "
    r"reversals (\d+), non-cusp stops (\d+), seconds (\d+\.\d{3})$"
)


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="yamabico")
    sub = parser.add_subparsers()
    register(sub)
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


@pytest.fixture(scope="module")
def office_net(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("net") / "office.net"
    save_net(build_smooth_net(World(load_map("office")), RobotConfig()), path)
    return path


def _summary(text: str) -> re.Match[str]:
    lines = text.splitlines()
    assert len(lines) == 1, lines
    m = SUMMARY.match(lines[0])
    assert m is not None, lines[0]
    return m


@dataclass(frozen=True)
class Run:
    """One ``yamabico plan`` run: exit code, stdout, stderr and the files it wrote."""

    code: int
    out: str
    err: str
    json_file: Path
    png_file: Path


def _run_files(argv: list[str], folder: Path) -> Run:
    """Run ``argv`` with ``--out`` and ``--plot`` into ``folder``, capturing the streams."""
    json_file, png_file = folder / "plan.json", folder / "plan.png"
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = run([*argv, "--out", str(json_file), "--plot", str(png_file)])
    return Run(code, out.getvalue(), err.getvalue(), json_file, png_file)


# A planner query on the office takes seconds: each one is run once per module.
@pytest.fixture(scope="module")
def length_run(office_net: Path, tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run_files(["plan", "--map", "office", "--net", str(office_net), "--start", START,
                       "--goal", GOAL, "--cost", "length"], tmp_path_factory.mktemp("length"))


@pytest.fixture(scope="module")
def nopath_run(office_net: Path, tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run_files(["plan", "--map", "office", "--net", str(office_net), "--start", IN_WALL,
                       "--goal", GOAL], tmp_path_factory.mktemp("nopath"))


def test_room_to_room_query(length_run: Run) -> None:
    assert length_run.code == 0, length_run.err
    assert length_run.err == ""
    m = _summary(length_run.out)
    doc = json.loads(length_run.json_file.read_text())
    assert check_plan_json(doc) == []
    assert doc["status"] == "ok" and m.group(1) == "ok"
    # the CLI's degrees become the document's radians
    assert doc["start"] == pytest.approx([17.6, 6.3, 0.0], abs=1e-9)
    assert doc["goal"][:2] == pytest.approx([24.5, 14.5], abs=1e-9)
    assert math.cos(doc["goal"][2]) == pytest.approx(0.0, abs=1e-9)
    assert math.sin(doc["goal"][2]) == pytest.approx(-1.0, abs=1e-9)
    # the summary line agrees with the document; the length cost is the length
    assert float(m.group(2)) == pytest.approx(doc["length"], abs=5e-4)
    assert float(m.group(3)) == pytest.approx(doc["cost"], abs=5e-4)
    assert doc["cost"] == pytest.approx(doc["length"], abs=1e-6)
    assert int(m.group(4)) == doc["reversals"]
    assert int(m.group(5)) == doc["non_cusp_stops"]
    plan = Plan.from_json(doc)
    assert plan.path is not None
    assert validate(plan.path, World(load_map("office")), plan.limits) == []


def test_builds_the_net_without_net_and_plans_with_the_sonar_cost(tmp_path: Path) -> None:
    # Without --cost: the config's [cost] model, sonar by default.
    res = _run_files(["plan", "--map", "office", "--start", START, "--goal", GOAL], tmp_path)
    assert res.code == 0, res.err
    assert res.err == ""  # no bar: stderr is not a terminal
    m = _summary(res.out)
    assert m.group(1) == "ok"
    doc = json.loads(res.json_file.read_text())
    assert check_plan_json(doc) == []
    # the sonar cost (c1 = 1, c2 = 2 per metre, 5 per reversal) is not the length: the end
    # portions and lead-ins are always charged c2
    cost = RobotConfig().cost
    assert cost.c1 * doc["length"] < doc["cost"]
    assert doc["cost"] <= (cost.c2 * doc["length"] + cost.reversal_penalty * doc["reversals"]
                           + cost.stop_penalty * doc["non_cusp_stops"] + 1e-9)


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--start", "1,2", "--start must be X,Y,THETA_DEG"),
        ("--start", "a,2,3", "--start must be X,Y,THETA_DEG"),
        ("--goal", "1,2,3,4", "--goal must be X,Y,THETA_DEG"),
        ("--goal", "1,inf,0", "--goal must be finite"),
    ],
)
def test_bad_pose_string(
    office_net: Path, option: str, value: str, message: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    poses = {"--start": START, "--goal": GOAL, option: value}
    argv = ["plan", "--map", "office", "--net", str(office_net)]
    for k, v in poses.items():
        argv += [k, v]
    assert run(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("error: ") and message in captured.err
    assert captured.err.count("\n") == 1


def test_negative_numbers_need_equals(
    office_net: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # '--start -1,2,90' reads as an option; the help says to write '--start=-1,2,90'
    with pytest.raises(SystemExit) as exc:
        run(["plan", "--map", "office", "--start", "-1,2,90", "--goal", GOAL])
    assert exc.value.code == 2
    capsys.readouterr()
    # accepted with '=': the pose lies outside the map, so there is no path
    code = run(["plan", "--map", "office", "--net", str(office_net), "--start=-1,2,90",
                "--goal", GOAL])
    captured = capsys.readouterr()
    assert code == 2
    assert _summary(captured.out).group(1) == "no_path"
    assert captured.err.startswith("no path: ")


def test_start_in_a_wall(nopath_run: Run) -> None:
    assert nopath_run.code == 2
    m = _summary(nopath_run.out)
    assert m.group(1) == "no_path" and m.group(3) == "-" and m.group(4) == "0"
    assert nopath_run.err.startswith("no path: ") and nopath_run.err.count("\n") == 1
    assert "start not in free space" in nopath_run.err
    doc = json.loads(nopath_run.json_file.read_text())
    assert check_plan_json(doc) == []
    assert doc["status"] == "no_path" and "start not in free space" in doc["reason"]
    assert nopath_run.png_file.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_stale_net(office_net: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[limits]\nkappa_max = 1.5\n")
    code = run(["plan", "--map", "office", "--net", str(office_net), "--config", str(cfg),
                "--start", START, "--goal", GOAL])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""
    assert "built with other parameters" in captured.err
    assert "kappa_max 2.0 -> 1.5" in captured.err
    assert "rebuild it with: yamabico build-net" in captured.err
    # a net of another map
    other = tmp_path / "office3.json"
    save_map(synthetic_office(3, seed=1), other)
    code = run(["plan", "--map", str(other), "--net", str(office_net), "--start", START,
                "--goal", GOAL])
    captured = capsys.readouterr()
    assert code == 2
    assert "built for another map" in captured.err
    # no such net file, no such map
    assert run(["plan", "--map", "office", "--net", str(tmp_path / "none.net"),
                "--start", START, "--goal", GOAL]) == 2
    assert "no such net file" in capsys.readouterr().err
    assert run(["plan", "--map", str(tmp_path / "none.json"), "--start", START,
                "--goal", GOAL]) == 2
    assert "not a bundled map" in capsys.readouterr().err


def test_the_daemons_control_section_is_accepted(
    office_net: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # One robot.toml configures planner and daemon: plan reads it whole.
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[control]\nk_x = 5.0\nsettle_timeout = 2.0\n")
    argv = ["plan", "--map", "office", "--net", str(office_net), "--config", str(cfg),
            "--start", START, "--goal", GOAL]
    assert run(argv) == 0, capsys.readouterr().err
    assert _summary(capsys.readouterr().out).group(1) == "ok"
    cfg.write_text("[control]\nrate_hz = 0.0\n")
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert "robot.toml: [control] rate_hz = 0.0 must be > 0" in err


def test_plot_writes_a_png(
    length_run: Run, nopath_run: Run, office_net: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    data = length_run.png_file.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    # two panels (map over curvature profile): taller than the one-panel no-path picture
    height = int.from_bytes(data[20:24], "big")
    height1 = int.from_bytes(nopath_run.png_file.read_bytes()[20:24], "big")
    assert height > height1
    bad = tmp_path / "a-file"
    bad.write_text("")
    assert run(["plan", "--map", "office", "--net", str(office_net), "--start", IN_WALL,
                "--goal", GOAL, "--plot", str(bad / "x.png")]) == 2
    assert "is not a folder" in capsys.readouterr().err  # refused before any planning
    assert run(["plan", "--map", "office", "--net", str(office_net), "--start", IN_WALL,
                "--goal", GOAL, "--out", str(bad / "x.json")]) == 2
    assert "cannot write the plan" in capsys.readouterr().err


@settings(max_examples=examples(50))
@given(
    st.floats(-1e6, 1e6, allow_nan=False),
    st.floats(-1e6, 1e6, allow_nan=False),
    st.floats(-720.0, 720.0, allow_nan=False),
)
def test_parse_pose_degrees_to_radians(x: float, y: float, deg: float) -> None:
    pose = parse_pose(f"{x!r},{y!r},{deg!r}", "--start")
    assert (pose.x, pose.y) == (x, y)
    assert pose.theta == pytest.approx(math.radians(deg), abs=1e-12)


def test_visibility_method_plans_a_valid_path(tmp_path: Path) -> None:
    """``--method visibility`` without ``--net`` builds the visibility net and plans on it.

    Two rooms joined by a door: on the bundled office a visibility-net query takes about
    a minute (its thousands of tangent edges all enter the end-portion search; see
    ``python -m tools.bench methods``), too long for the test suite.
    """
    doc = {"name": "two rooms", "units": "m",
           "boundary": [[0, 0], [12, 0], [12, 6], [0, 6]],
           "obstacles": [[[5.9, 0], [6.1, 0], [6.1, 2.4], [5.9, 2.4]],
                         [[5.9, 3.6], [6.1, 3.6], [6.1, 6], [5.9, 6]],
                         [[2, 2.5], [3, 2.5], [3, 3.5], [2, 3.5]]]}
    map_file = tmp_path / "two_rooms.json"
    map_file.write_text(json.dumps(doc))
    res = _run_files(["plan", "--map", str(map_file), "--method", "visibility", "--start",
                      "1.5,1.2,0", "--goal", "10,4.5,90"], tmp_path)
    assert res.code == 0, res.err
    assert _summary(res.out).group(1) == "ok"
    plan_doc = json.loads(res.json_file.read_text())
    assert check_plan_json(plan_doc) == []
    plan = Plan.from_json(plan_doc)
    assert plan.path is not None
    world = World(load_map(str(map_file)))
    assert validate(plan.path, world, RobotConfig().limits()) == []


def test_a_net_of_another_method_is_refused(
    office_net: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = run(["plan", "--map", "office", "--net", str(office_net), "--method", "visibility",
                "--start", START, "--goal", GOAL])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    assert "built with the 'sensor' method, not 'visibility'" in captured.err
    assert "--method visibility" in captured.err and captured.err.count("\n") == 1
    # the method it was built with is accepted
    code = run(["plan", "--map", "office", "--net", str(office_net), "--method", "sensor",
                "--start", START, "--goal", GOAL])
    assert code == 0
    capsys.readouterr()


def test_method_choices(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        run(["plan", "--map", "office", "--method", "voronoi", "--start", START, "--goal", GOAL])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "'sensor', 'freeway', 'visibility', 'nominal'" in err
