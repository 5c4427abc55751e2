"""Sinks through the commands: bad paths refused at start, a full disk and a FIFO nobody
reads never stop a run, its summary or its exit code; a live port in use stops the
recorder's worker already started."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.wallclock

ROOT = Path(__file__).resolve().parents[3]
ROOM = {"name": "room", "units": "m", "boundary": [[0, 0], [6, 0], [6, 4], [0, 4]],
        "obstacles": []}


def yamabico(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def room(tmp_path: Path) -> Path:
    p = tmp_path / "room.json"
    p.write_text(json.dumps(ROOM))
    return p


@pytest.mark.parametrize("command", ["sim", "daemon"])
@pytest.mark.parametrize(("flag", "target", "why"), [
    ("--telemetry", "/proc/nope/x.jsonl", "does not exist"),
    ("--telemetry", ".", "it is a folder"),
    ("--record", "/proc/nope/run.mcap", "does not exist"),
])
def test_bad_paths_are_refused_at_start(room: Path, command: str, flag: str, target: str,
                                        why: str) -> None:
    extra = ["--hal", "sim"] if command == "daemon" else []
    r = yamabico(command, "--map", str(room), "--start", "1.2,1.2,0", "--goal",
                 "4.5,2.8,90", *extra, flag, target, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and target in lines[0] and why in lines[0], r.stderr


@pytest.mark.hil
def test_a_full_disk_keeps_the_mission_its_summary_and_its_exit_code(room: Path,
                                                                     tmp_path: Path) -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("this system has no /dev/full")
    # The missions' bumper (tests/hil): without one a path may graze a wall.
    config = tmp_path / "robot.toml"
    config.write_text("[safety]\ndelta_r = 0.03\n")
    r = yamabico("sim", "--map", str(room), "--config", str(config), "--start", "1.2,1.2,0",
                 "--goal", "4.5,2.8,90", "--telemetry", "/dev/full", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["arrived"]
    tel = summary["sinks"]["telemetry"]
    assert tel["error"] == "No space left on device" and tel["written"] == 0
    assert tel["dropped"] == summary["cycles"]
    errors = [x for x in r.stderr.splitlines() if "/dev/full" in x]
    assert len(errors) == 1, r.stderr


def _daemon_on_fifo(room: Path, tmp_path: Path, *extra: str
                    ) -> tuple[subprocess.Popen[str], Path, Path]:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    out, err = tmp_path / "out.txt", tmp_path / "err.txt"
    # Files, not pipes: a test reading a pipe would block on a daemon that says nothing.
    with out.open("w") as fo, err.open("w") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "daemon", "--map", str(room), "--hal", "sim",
             "--start", "1.2,1.2,0", "--telemetry", str(fifo), "--json", *extra],
            cwd=ROOT, stdout=fo, stderr=fe, text=True)
    return proc, out, err


def test_a_fifo_nobody_reads_does_not_keep_the_loop_from_running(room: Path,
                                                                  tmp_path: Path) -> None:
    proc, out, err = _daemon_on_fifo(room, tmp_path, "--duration", "3")
    try:
        proc.wait(timeout=180)  # start-up (kernels, net) plus 3 s of loop
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.read_text()[-2000:]
    summary = json.loads(out.read_text().strip().splitlines()[-1])
    assert summary["cycles"] > 50, summary
    tel = summary["sinks"]["telemetry"]
    assert tel["written"] == 0 and tel["dropped"] == summary["cycles"]
    assert "gave up" in err.read_text()


def test_sigint_stops_a_daemon_whose_fifo_nobody_reads(room: Path, tmp_path: Path) -> None:
    proc, out, err = _daemon_on_fifo(room, tmp_path)
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(timeout=5)  # it runs until told to stop
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.read_text()[-2000:]
    assert json.loads(out.read_text().strip().splitlines()[-1])["mode"]


def test_a_full_disk_under_the_daemons_recorder_is_one_error_line(room: Path) -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("this system has no /dev/full")
    r = yamabico("daemon", "--map", str(room), "--hal", "sim", "--start", "1.2,1.2,0",
                 "--duration", "2", "--record", "/dev/full", "--json", timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    rec = summary["sinks"]["record"]
    assert rec["error"] == "No space left on device" and rec["written"] == 0
    assert rec["dropped"] >= summary["cycles"] > 50
    assert len([x for x in r.stderr.splitlines() if "/dev/full" in x]) == 1, r.stderr


def test_a_live_port_in_use_is_refused_and_the_recorder_closed(room: Path,
                                                               tmp_path: Path) -> None:
    from yamabico.recording.reader import read_recording

    run = tmp_path / "run.mcap"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = yamabico("daemon", "--map", str(room), "--hal", "sim", "--start", "1.2,1.2,0",
                     "--record", str(run), "--live", f"127.0.0.1:{port}", timeout=180)
    assert r.returncode == 2 and str(port) in r.stderr
    # Its worker had started: it finished the file before the daemon exited.
    assert read_recording(run).complete
