"""``yamabico daemon`` always stops: on SIGINT, on SIGTERM, at ``--duration``, and refuses
a configuration that would make it unstoppable.

The daemon runs as a subprocess on a small room (net prebuilt), the simulated robot in real
time, at ``rate_hz = 1000``: faster than this host serves with the simulation in the same
process, so the loop overruns, and must still let the signal handlers and the duration
timer run. Waits only guard against hangs.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from planner.roadmaps import build_smooth_net, save_net
from planner.world import World, map_from_polygons, save_map
from tools.cli.main import main
from yamabico.config import load_daemon_config

pytestmark = pytest.mark.wallclock

ROOT = Path(__file__).resolve().parents[3]
WAIT = 60.0  # longest a start-up or a stop may take before the test fails as hung [s]


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    tmp = tmp_path_factory.mktemp("stops")
    cfg = tmp / "fast.toml"
    cfg.write_text("[control]\nrate_hz = 1000.0\n")
    data = map_from_polygons([(0, 0), (6, 0), (6, 4), (0, 4)], [], name="room")
    map_file, net_file = tmp / "room.json", tmp / "room.net"
    save_map(data, map_file)
    save_net(build_smooth_net(World(data), load_daemon_config(cfg).robot_config), net_file)
    return cfg, map_file, net_file


def _start(room: tuple[Path, Path, Path], *extra: str) -> subprocess.Popen[str]:
    cfg, map_file, net_file = room
    return subprocess.Popen(
        [sys.executable, "-m", "tools.cli.main", "daemon", "--config", str(cfg), "--map",
         str(map_file), "--net", str(net_file), "--hal", "sim", "--start", "1,1.5,0",
         "--goal", "4,1.5,0", "--json", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env=dict(os.environ))


def _wait_running(proc: subprocess.Popen[str]) -> list[str]:
    """Read stderr until the loop took the goal (its first cycle ran)."""
    assert proc.stderr is not None
    lines: list[str] = []
    t_end = time.monotonic() + WAIT
    while time.monotonic() < t_end:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if "IDLE -> PLANNING" in line:
            return lines
    proc.kill()
    raise AssertionError(f"the daemon did not start: {''.join(lines)}")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_stops_a_loop_that_cannot_keep_up(room: tuple[Path, Path, Path],
                                                    sig: signal.Signals) -> None:
    proc = _start(room)
    _wait_running(proc)
    time.sleep(1.0)  # let it overrun for a while
    t0 = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=WAIT)
    stopped_in = time.monotonic() - t0
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["cycles"] > 0
    # Stopping is a cycle, the zero setpoint, closing the devices: well under a second.
    assert stopped_in < 5.0, stopped_in


def test_duration_is_honoured_by_a_loop_that_cannot_keep_up(
        room: tuple[Path, Path, Path]) -> None:
    proc = _start(room, "--duration", "1.5")
    _wait_running(proc)
    t0 = time.monotonic()
    out, err = proc.communicate(timeout=WAIT)
    ran = time.monotonic() - t0
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["cycles"] > 0
    assert ran < 1.5 + 5.0, ran


@pytest.mark.parametrize(("text", "words"), [
    ("[control]\nrate_hz = 1e9\n", "[control] rate_hz = 1000000000.0 must be within"),
    ("[control]\nrate_hz = 1e-9\n", "[control] rate_hz = 1e-09 must be within"),
    ("[control]\nrate_hz = " + "9" * 400 + "\n", "[control] rate_hz = 9999999999"),
])
def test_a_rate_the_loop_cannot_serve_is_refused_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, words: str) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(text)
    code = main(["daemon", "--config", str(cfg), "--map", "office", "--hal", "sim",
                 "--start", "17.6,6.3,0", "--duration", "1"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and words in err, err
