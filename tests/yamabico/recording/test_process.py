"""The recorder in a worker process: what it records, what a crash of either side loses,
a worker that stops reading, one that dies, a full disk."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("mcap", reason="the 'record' extra is not installed")

from hal.types import yamabico11_sonars
from planner.geometry import Pose
from yamabico.recording.model import LogEntry, RobotInfo, TimeBase
from yamabico.recording.process import recorder_process
from yamabico.recording.reader import read_recording
from yamabico.telemetry import OperatorEvent, TelemetryRecord, WheelSpeeds

pytestmark = pytest.mark.wallclock

ROBOT = RobotInfo(0.165, 0.25, yamabico11_sonars(), "room", 2.0, 0.3, 0.1, "test")
ROOT = Path(__file__).resolve().parents[3]


def record(i: int) -> TelemetryRecord:
    p = Pose(0.01 * i, 1.0, 0.0)
    return TelemetryRecord(
        t=0.01 * i, mode="following", ref=p, est=p, true=None, v_cmd=WheelSpeeds(1.0, 1.0),
        v_meas=WheelSpeeds(1.0, 1.0), sonar=(None,) + (1.0 + 0.001 * i,) * 6,
        correction=None, odom=p, reason="plan")


@pytest.mark.asyncio
async def test_the_worker_records_what_the_loops_process_stamped(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    rec = recorder_process(path, ROBOT, time_base=TimeBase(wall=False, epoch_ns=10**18))
    rec.ready()
    for i in range(300):
        rec.submit(record(i))
    rec.log(LogEntry(logging.WARNING, "yamabico.test", "a warning"))
    rec.operator(OperatorEvent("GOTO", "1,2,90", True))
    await rec.flush()
    assert rec.stats().written == 302  # the worker's count, before the file is closed
    await rec.close()
    assert rec.stats().written == 302 and rec.stats().dropped == 0
    assert rec.stats().error is None
    back = read_recording(path)
    assert back.complete
    assert [m.log_time for m in back.of("/cycle")] == [
        10**18 + round(0.01 * i * 1e9) for i in range(300)]
    assert [m.data["monotonic"] for m in back.of("/wheels")] == [0.01 * i for i in range(300)]
    front = back.of("/sonar/front")  # never an echo: published once, empty
    assert len(front) == 1 and front[0].data["ranges"] == []
    assert len(back.of("/sonar/" + ROBOT.mounts[1].name)) == 300
    assert back.of("/log")[0].data["message"] == "a warning"
    assert back.of("/operator")[0].data["detail"] == "1,2,90"


_KILLED = textwrap.dedent("""
    import sys, time
    from hal.types import yamabico11_sonars
    from planner.geometry import Pose
    from yamabico.recording.model import RobotInfo
    from yamabico.recording.process import recorder_process
    from yamabico.telemetry import TelemetryRecord, WheelSpeeds

    rec = recorder_process(sys.argv[1], RobotInfo(0.165, 0.25, yamabico11_sonars()))
    rec.ready()
    print(rec.pid, flush=True)
    i = 0
    while True:
        p = Pose(0.01 * i, 1.0, 0.0)
        rec.submit(TelemetryRecord(0.01 * i, "following", p, p, None, WheelSpeeds(1, 1),
                                   WheelSpeeds(1, 1), (), None, p))
        i += 1
        if i % 100 == 0:
            print(i, flush=True)
        time.sleep(0.001)
""")


def test_a_killed_loop_process_leaves_a_whole_file(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED, str(path)], stdout=subprocess.PIPE,
                            text=True, cwd=ROOT)
    assert proc.stdout is not None
    try:
        worker = int(proc.stdout.readline())
        while int(proc.stdout.readline()) < 500:
            pass
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    # The worker reads the pipe to its end, closes the file and exits.
    _wait_gone(worker)
    back = read_recording(path)
    assert back.complete and back.note == ""
    cycles = [m.data["cycle"] for m in back.of("/cycle")]
    times = [m.data["monotonic"] for m in back.of("/wheels")]
    # Every record handed over up to the kill, in order, without a gap.
    assert len(cycles) >= 500 and times == [0.01 * i for i in range(len(times))]


def _wait_gone(pid: int, seconds: float = 30.0) -> None:
    """Wait until ``pid`` (not our child) has exited."""
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return
        if stat.rsplit(")", 1)[1].split()[0] == "Z":
            return
        time.sleep(0.05)
    raise AssertionError(f"process {pid} still runs")


@pytest.mark.asyncio
async def test_a_stalled_worker_costs_drops_not_waits(tmp_path: Path) -> None:
    path = tmp_path / "stalled.mcap"
    rec = recorder_process(path, ROBOT, max_backlog=1 << 16)
    rec.ready()
    os.kill(rec.pid, signal.SIGSTOP)
    n = 20_000  # beyond the pipe and the backlog: a submit that waited would never end
    try:
        for i in range(n):
            rec.submit(record(i))
        dropped_here = rec.stats().dropped
    finally:
        os.kill(rec.pid, signal.SIGCONT)
    await rec.close()
    st = rec.stats()
    assert dropped_here > 0
    assert st.written + st.dropped == n and st.error is None
    assert len(read_recording(path).of("/cycle")) == st.written


@pytest.mark.asyncio
async def test_a_dead_worker_is_one_error_line_then_drops(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    rec = recorder_process(tmp_path / "dead.mcap", ROBOT)
    rec.ready()
    os.kill(rec.pid, signal.SIGKILL)
    # Until all its threads are gone (left for the proxy to reap): its pipe then has no reader.
    os.waitid(os.P_PID, rec.pid, os.WEXITED | os.WNOWAIT)
    with caplog.at_level(logging.ERROR, logger="yamabico.recording.process"):
        for i in range(50):
            rec.submit(record(i))
        await rec.close()
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "exit code -9" in errors[0]
    st = rec.stats()
    assert st.written == 0 and st.dropped == 50 and "exit code -9" in (st.error or "")


@pytest.mark.asyncio
async def test_a_full_disk_is_the_workers_one_error_line(capfd: pytest.CaptureFixture[str]
                                                          ) -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("this system has no /dev/full")
    rec = recorder_process("/dev/full", ROBOT)
    rec.ready()
    os.kill(rec.pid, signal.SIGINT)  # a Ctrl-C reaches the worker too: it goes on
    for i in range(20):
        rec.submit(record(i))
    await rec.close()
    st = rec.stats()
    assert st.error == "No space left on device" and st.written == 0 and st.dropped == 20
    errors = [x for x in capfd.readouterr().err.splitlines() if "/dev/full" in x]
    assert len(errors) == 1, errors
