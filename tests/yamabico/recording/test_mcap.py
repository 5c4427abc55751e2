"""The MCAP recorder and the reader: channels with schemas, a crash, a full disk."""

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

from mcap.reader import make_reader

from hal.types import yamabico11_sonars
from planner.geometry import Pose
from yamabico.recording.mcap_writer import McapRecorder
from yamabico.recording.model import LogEntry, RobotInfo, TimeBase, topics
from yamabico.recording.reader import RecordingError, read_recording
from yamabico.telemetry import OperatorEvent, SinkPathError, TelemetryRecord, WheelSpeeds

ROBOT = RobotInfo(0.165, 0.25, yamabico11_sonars(), "room", 2.0, 0.3, 0.1, "test")


def record(i: int) -> TelemetryRecord:
    p = Pose(0.01 * i, 1.0, 0.0)
    return TelemetryRecord(
        t=0.01 * i, mode="following", ref=p, est=p, true=p, v_cmd=WheelSpeeds(1.0, 1.0),
        v_meas=WheelSpeeds(1.0, 1.0), sonar=tuple(1.0 + 0.001 * i for _ in range(7)),
        correction=None, odom=p, reason="plan")


@pytest.mark.asyncio
async def test_every_topic_has_its_channel_and_schema(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, ROBOT, time_base=TimeBase(wall=False, epoch_ns=10**18),
                       attachments={"map.json": ("application/json", b"{}")})
    await rec.start()
    for i in range(50):
        rec.submit(record(i))
    rec.log(LogEntry(logging.WARNING, "yamabico.test", "a warning"))
    rec.operator(OperatorEvent("GOTO", "1,2,90", True))
    await rec.close()
    assert rec.stats().written == 52 and rec.stats().dropped == 0
    with path.open("rb") as f:  # the mcap package's own reader, with the summary
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        by_topic = {c.topic: summary.schemas[c.schema_id].name
                    for c in summary.channels.values()}
        assert by_topic == {t.name: t.schema for t in topics(ROBOT.mounts)}
        counts = {summary.channels[k].topic: n
                  for k, n in summary.statistics.channel_message_counts.items()}
        times = [m.log_time for _, ch, m in reader.iter_messages(topics=["/cycle"])]
    assert counts["/pose/estimate"] == counts["/cycle"] == counts["/wheels"] == 50
    assert counts["/log"] == 1 and counts["/operator"] == 1
    assert times == [10**18 + round(0.01 * i * 1e9) for i in range(50)]
    back = read_recording(path)
    assert back.complete and back.note == ""
    assert back.robot() == ROBOT
    assert back.attachments["map.json"] == ("application/json", b"{}")
    assert back.of("/log")[0].data["message"] == "a warning"
    assert back.of("/operator")[0].data["detail"] == "1,2,90"


_CRASH = textwrap.dedent("""
    import asyncio, sys
    from hal.types import yamabico11_sonars
    from planner.geometry import Pose
    from yamabico.recording.mcap_writer import McapRecorder
    from yamabico.recording.model import RobotInfo
    from yamabico.telemetry import TelemetryRecord, WheelSpeeds

    async def main():
        rec = McapRecorder(sys.argv[1], RobotInfo(0.165, 0.25, yamabico11_sonars()),
                           flush_every=0.05, poll=0.01)
        await rec.start()
        i = 0
        while True:
            p = Pose(0.01 * i, 1.0, 0.0)
            rec.submit(TelemetryRecord(0.01 * i, "following", p, p, None,
                                       WheelSpeeds(1, 1), WheelSpeeds(1, 1), (), None, p))
            i += 1
            if i == 300:
                print("recording", flush=True)
            await asyncio.sleep(0.001)

    asyncio.run(main())
""")


def test_a_crash_loses_only_the_last_chunk(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _CRASH, str(path)], stdout=subprocess.PIPE,
                            text=True, cwd=Path(__file__).resolve().parents[3])
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "recording"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    back = read_recording(path)
    assert not back.complete and "did not finish" in back.note
    cycles = [m.data["cycle"] for m in back.of("/cycle")]
    # Everything up to the last chunk written, in order, without a gap.
    assert len(cycles) > 100 and cycles == list(range(len(cycles)))
    assert back.robot().half_tread == 0.165


@pytest.mark.asyncio
async def test_a_full_disk_stops_the_recorder_not_the_caller(
        caplog: pytest.LogCaptureFixture) -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("this system has no /dev/full")
    rec = McapRecorder("/dev/full", ROBOT)
    await rec.start()
    with caplog.at_level(logging.ERROR, logger="yamabico.telemetry"):
        for i in range(20):
            rec.submit(record(i))
        await rec.flush()
        rec.submit(record(20))
        await rec.close()
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "/dev/full" in errors[0]
    assert rec.stats().error == "No space left on device" and rec.stats().dropped == 21


def test_bad_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(SinkPathError, match="folder"):
        McapRecorder(tmp_path, ROBOT)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match=r"junk\.mcap: not an MCAP file"):
        read_recording(junk)
    with pytest.raises(RecordingError, match="cannot read"):
        read_recording(tmp_path / "absent.mcap")
