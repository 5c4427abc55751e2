"""``yamabico sim`` and ``yamabico daemon``: one mission through the command, bad input, a
clean shutdown on SIGINT, and the wiring pieces of :mod:`tools.cli.mission`.

A query takes the planner seconds even on a small map, so only one test runs a mission
through the command; the missions themselves are tested in ``tests/hil``.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import math
import signal
import subprocess
import sys
import time
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import WheelSetpoint
from planner.config import RobotConfig, load_config
from planner.geometry import Pose
from planner.roadmaps import build_smooth_net, save_net
from planner.world import World, save_map
from planner.world.maps import map_from_polygons
from tests.budget import examples
from tools.cli import cmd_daemon, cmd_sim
from tools.cli.cmd_daemon import OptionError, hal_options, parse_option
from tools.cli.mission import (
    PlanCache,
    load_inputs,
    open_sim_backends,
    pose_error,
    sim_config_for,
)
from yamabico.config import load_daemon_config
from yamabico.telemetry import read_jsonl, validate_record

KEYS = ("arrived", "final_error_m", "final_heading_error_deg", "collisions",
        "max_cross_track_m", "rms_cross_track_m", "max_wheel_accel", "sonar_corrections",
        "reversals", "non_cusp_stops", "virtual_s", "wall_s")
START = "1.5,2.0,0"
GOAL = "8.0,2.0,0"


def run(argv: list[str]) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser(prog="yamabico")
    sub = parser.add_subparsers()
    cmd_sim.register(sub)
    cmd_daemon.register(sub)
    args = parser.parse_args(argv)
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code: int = args.func(args)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def hall(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 10 m x 4 m hall with a pier on its north wall, and its net."""
    folder = tmp_path_factory.mktemp("hall")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the pier merges into the outer wall
        data = map_from_polygons(
            [(0, 0), (10, 0), (10, 4), (0, 4)], [[(4, 3), (6, 3), (6, 4), (4, 4)]], name="hall"
        )
    map_file, net_file = folder / "hall.json", folder / "hall.net"
    save_map(data, map_file)
    save_net(build_smooth_net(World(data), RobotConfig()), net_file)
    return map_file, net_file


def test_a_mission_prints_one_json_line_and_writes_telemetry_and_plot(
    hall: tuple[Path, Path], tmp_path: Path
) -> None:
    map_file, net_file = hall
    tel, png = tmp_path / "t.jsonl", tmp_path / "m.png"
    code, out, err = run(["sim", "--map", str(map_file), "--net", str(net_file),
                          "--start", START, "--goal", GOAL, "--telemetry", str(tel),
                          "--plot", str(png), "--seed", "3", "--json"])
    lines = out.splitlines()
    assert len(lines) == 1, out
    s = json.loads(lines[0])
    assert set(KEYS) <= set(s)
    assert code == 0, (s, err)
    assert s["arrived"] and s["collisions"] == 0 and s["clock"] == "virtual"
    goal = Pose(8.0, 2.0, 0.0)
    records = read_jsonl(tel)
    assert all(validate_record(r) == [] for r in records)
    # The summary's error is the ground truth's, at the end of the run.
    last = records[-1]["true"]
    d, h = pose_error(Pose(*last), goal)
    assert s["final_error_m"] == pytest.approx(d, abs=0.005)
    assert s["final_heading_error_deg"] == pytest.approx(h, abs=0.5)
    # (The mission tolerances are tested in tests/hil.)
    assert s["final_error_m"] < 0.1
    assert records[-1]["t"] - records[0]["t"] == pytest.approx(s["virtual_s"], abs=0.02)
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--start", "1,2"], "--start must be X,Y,THETA_DEG"),
        (["--faults", "frame_loss=2"], "frame_loss"),
        (["--faults", "lightning"], "unknown fault"),
        (["--timeout", "-1"], "--timeout"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    hall: tuple[Path, Path], extra: list[str], needle: str
) -> None:
    map_file, net_file = hall
    argv = ["sim", "--map", str(map_file), "--net", str(net_file), "--start", START,
            "--goal", GOAL, *extra]
    code, out, err = run(argv)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and needle in err, err


def test_a_stale_net_is_refused_with_the_rebuild_hint(
    hall: tuple[Path, Path], tmp_path: Path
) -> None:
    map_file, net_file = hall
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[robot]\nr0 = 0.3\n")
    for cmd in ("sim", "daemon"):
        argv = [cmd, "--map", str(map_file), "--net", str(net_file), "--config", str(cfg),
                "--start", START]
        argv += ["--goal", GOAL] if cmd == "sim" else ["--hal", "sim"]
        code, out, err = run(argv)
        assert code == 2 and out == ""
        assert len(err.splitlines()) == 1 and "net" in err.lower(), err


def test_daemon_shuts_down_cleanly_on_sigint(hall: tuple[Path, Path], tmp_path: Path) -> None:
    map_file, net_file = hall
    tel = tmp_path / "d.jsonl"
    code = (
        "import argparse, sys\n"
        "from tools.cli import cmd_daemon\n"
        "p = argparse.ArgumentParser(); cmd_daemon.register(p.add_subparsers())\n"
        "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "daemon", "--map", str(map_file), "--net", str(net_file),
         "--hal", "sim", "--start", START, "--telemetry", str(tel), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=Path(__file__).resolve().parents[3],
    )
    try:
        # Wait until the loop runs (telemetry appears), then interrupt it.
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and (not tel.exists() or tel.stat().st_size == 0):
            if proc.poll() is not None:
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    summary = json.loads(out.splitlines()[-1])
    assert summary["mode"] == "idle" and summary["cycles"] > 0
    records = read_jsonl(tel)
    assert records and all(r["v_cmd"] == [0.0, 0.0] for r in records)


# ----------------------------------------------------------------------------- wiring


def test_hal_options_come_from_the_file_then_the_command_line(tmp_path: Path) -> None:
    hal_toml = tmp_path / "hal.toml"
    hal_toml.write_text('[drive]\nurl = "/dev/ttyUSB3"\nmax_failures = 5\n'
                        '[sonars]\nurl = "/dev/ttyACM1"\n')
    inputs = _inputs_stub()
    drive, sonars = hal_options("serial", str(hal_toml), ["max_failures=7", "retries=2"],
                                [], inputs)
    robot = inputs.config.robot_config
    assert drive == {"wheel_radius": robot.robot.wheel_radius,
                     "acceleration": robot.limits_section.a_wheel_max,
                     "url": "/dev/ttyUSB3", "max_failures": 7, "retries": 2}
    assert sonars == {"url": "/dev/ttyACM1"}
    hal_toml.write_text("[motors]\nx = 1\n")
    with pytest.raises(OptionError, match="unknown table"):
        hal_options("can", str(hal_toml), [], [], inputs)


def test_unknown_serial_options_are_refused_by_name() -> None:
    async def go() -> None:
        async with cmd_daemon.open_hardware("serial", {"urll": "/dev/null"}, {}):
            pass

    with pytest.raises(OptionError, match="urll"):
        asyncio.run(go())


@settings(max_examples=examples(40))
@given(st.one_of(st.integers(-1000, 1000), st.floats(-1e6, 1e6, allow_nan=False),
                 st.booleans(), st.from_regex(r"[a-z/][a-z0-9/_.]{0,12}", fullmatch=True)))
def test_option_values_are_read_as_toml_or_bare_words(value: object) -> None:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = repr(value)
    else:
        text = str(value)
    key, parsed = parse_option(f"k={text}", "--drive-option")
    assert key == "k"
    if isinstance(value, str) and value in ("true", "false", "inf", "nan"):
        return
    assert parsed == value or (isinstance(value, float) and math.isclose(parsed, value))


def test_bad_option_syntax_is_refused() -> None:
    for text in ("novalue", "=3", "two words=1"):
        with pytest.raises(OptionError):
            parse_option(text, "--drive-option")


def test_sim_robot_follows_the_config() -> None:
    cfg = load_config(None)
    sc = sim_config_for(cfg, wheel_radius_error=(0.01, -0.01))
    assert sc.half_tread == cfg.robot.half_tread and sc.r0 == cfg.robot.r0
    assert sc.a_wheel_max > cfg.limits_section.a_wheel_max  # the limiter must bind
    assert sc.wheel_radius_error == (0.01, -0.01)


class _CountingPlanner:
    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.calls = 0

    def plan(self, start: Pose, goal: Pose, *, cost: str = "length") -> object:
        self.calls += 1
        return self.inner.plan(start, goal, cost=cost)  # type: ignore[attr-defined]

    def prepare(self, cost: str = "length") -> object:
        return self.inner.prepare(cost)  # type: ignore[attr-defined]


def test_plan_cache_answers_near_starts_of_the_same_goal_only(hall: tuple[Path, Path]) -> None:
    map_file, net_file = hall
    inputs = load_inputs(str(map_file), None, str(net_file))
    counting = _CountingPlanner(inputs.planner())
    cache = PlanCache(counting)  # type: ignore[arg-type]
    start, goal = Pose(1.5, 2.0, 0.0), Pose(8.0, 2.0, 0.0)
    first = cache.plan(start, goal)
    assert first.status == "ok" and counting.calls == 1
    assert cache.plan(Pose(1.51, 2.005, 0.01), goal) is first  # millimetres off: same plan
    assert counting.calls == 1 and cache.hits == 1 and not cache.busy
    far = cache.plan(Pose(1.6, 2.0, 0.0), goal)  # 10 cm off: planned anew
    assert counting.calls == 2 and far is not first and far.start.x == 1.6


def test_sim_can_backends_run_in_virtual_time() -> None:
    world = World.from_polygons([(0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)])
    start = Pose(1.0, 1.5, 0.0)

    async def go() -> tuple[float, float, float, float]:
        async with open_sim_backends("sim-can", world, start, RobotConfig()) as be:
            assert not be.realtime
            t0 = be.clock.now()
            for _ in range(100):
                await be.drive.read()
                await be.drive.send(WheelSetpoint(0.2, 0.2))
                await be.clock.sleep(0.01)
            fb = await be.drive.read()
            # Only the daemon's clock moves time: nothing passes between its sleeps.
            before = be.clock.now()
            await asyncio.sleep(0.05)
            return be.clock.now() - t0, fb.left.stamp - t0, be.clock.now() - before, \
                be.truth().x - start.x

    elapsed, stamp, idle, moved = asyncio.run(go())
    assert elapsed == pytest.approx(1.0, abs=1e-6)
    assert 0.98 <= stamp <= 1.0 + 1e-9  # the encoder frames carry the simulation's time
    assert idle == 0.0
    # 1 s at 0.2 m/s, less the start-up at the motors' 2 m/s^2 and the first cycle.
    assert moved == pytest.approx(0.2 - 0.2**2 / (2 * 2.0) - 0.2 * 0.01, abs=0.005), moved


def _inputs_stub() -> object:
    class Stub:
        config = load_daemon_config(None)

    return Stub()

