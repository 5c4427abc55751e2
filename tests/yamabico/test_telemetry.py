"""Telemetry records, their JSON schema and the non-blocking JSON Lines writer."""

from __future__ import annotations

import asyncio
import io
import json
import logging
import math
import os
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.geometry import Pose
from tests.budget import examples
from yamabico.telemetry import (
    KEYS,
    Delta,
    JsonlTelemetry,
    MemoryTelemetry,
    SinkPathError,
    TeeTelemetry,
    TelemetryRecord,
    WheelSpeeds,
    read_jsonl,
    validate_record,
)

finite = st.floats(-100.0, 100.0, allow_nan=False)
poses = st.builds(Pose, finite, finite, st.floats(-math.pi, math.pi))
speeds = st.builds(WheelSpeeds, finite, finite)
records = st.builds(
    TelemetryRecord,
    t=st.floats(0.0, 1e5),
    mode=st.sampled_from(["idle", "planning", "following", "arrived", "manual", "fault"]),
    ref=st.none() | poses,
    est=poses,
    true=st.none() | poses,
    v_cmd=speeds,
    v_meas=speeds,
    sonar=st.lists(st.none() | st.floats(0.0, 5.0), max_size=7).map(tuple),
    correction=st.none() | st.builds(Delta, finite, finite, finite),
)


def sample(i: int = 0, **kw: object) -> TelemetryRecord:
    base: dict[str, object] = dict(
        t=0.01 * i, mode="following", ref=Pose(1.0, 2.0, 0.5), est=Pose(1.01, 2.0, 0.5),
        true=None, v_cmd=WheelSpeeds(0.2, 0.3), v_meas=WheelSpeeds(0.19, 0.31),
        sonar=(1.2, None, 0.8), correction=Delta(0.001, -0.002, 0.0),
    )
    base.update(kw)
    return TelemetryRecord(**base)  # type: ignore[arg-type]


@settings(max_examples=examples(60))
@given(records)
def test_records_serialise_to_the_schema(rec: TelemetryRecord) -> None:
    obj = json.loads(json.dumps(rec.to_json()))
    assert list(obj) == list(KEYS)
    assert validate_record(obj) == []
    assert obj["est"] == [rec.est.x, rec.est.y, rec.est.theta]
    assert (obj["ref"] is None) == (rec.ref is None)
    assert obj["sonar"] == list(rec.sonar)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"est": None}, "est"),
        ({"ref": [1.0, 2.0]}, "ref"),
        ({"v_cmd": [0.1, float("nan")]}, "v_cmd"),
        ({"sonar": [1.0, -0.5]}, "sonar"),
        ({"t": "now"}, "t must"),
        ({"extra": 1}, "unknown keys: extra"),
        ({"mode": "dancing"}, "mode"),
    ],
)
def test_validate_rejects_bad_records(change: dict[str, object], needle: str) -> None:
    obj = sample().to_json()
    obj.update(change)
    problems = validate_record(obj, modes=["following", "idle"])
    assert any(needle in p for p in problems), problems


def test_validate_names_missing_keys() -> None:
    obj = sample().to_json()
    del obj["correction"], obj["true"]
    assert validate_record(obj) == ["missing keys: true, correction"]
    assert validate_record([1, 2]) != []


@pytest.mark.asyncio
async def test_jsonl_writes_every_record_in_order(tmp_path: Path) -> None:
    path = tmp_path / "t.jsonl"
    sink = JsonlTelemetry(path, batch=7)
    await sink.start()
    for i in range(50):
        sink.submit(sample(i))
        if i % 10 == 0:
            await asyncio.sleep(0)  # let the writer task run between batches
    await sink.close()
    lines = read_jsonl(path)
    assert [round(obj["t"] / 0.01) for obj in lines] == list(range(50))
    assert all(validate_record(obj) == [] for obj in lines)
    assert sink.written == 50 and sink.dropped == 0
    await sink.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        sink.submit(sample())


class _ThreadNoting(io.StringIO):
    """A stream that notes the thread of every write."""

    def __init__(self) -> None:
        super().__init__()
        self.threads: set[int] = set()

    def write(self, s: str) -> int:
        self.threads.add(threading.get_ident())
        return super().write(s)


@pytest.mark.asyncio
async def test_jsonl_never_writes_on_the_caller() -> None:
    stream = _ThreadNoting()
    sink = JsonlTelemetry(stream, batch=3)
    await sink.start()
    for i in range(10):
        sink.submit(sample(i))
    await sink.flush()
    assert len(stream.getvalue().splitlines()) == 10
    assert stream.threads and threading.get_ident() not in stream.threads
    await sink.close()
    assert not stream.closed  # a stream given by the caller stays open


@pytest.mark.asyncio
async def test_jsonl_drops_and_counts_when_behind() -> None:
    stream = io.StringIO()
    sink = JsonlTelemetry(stream, batch=5, max_pending=5)
    for i in range(8):  # not started: nothing drains
        sink.submit(sample(i))
    assert sink.dropped == 3
    await sink.close()
    assert len(stream.getvalue().splitlines()) == 5


def test_bad_parameters() -> None:
    with pytest.raises(ValueError, match="every"):
        MemoryTelemetry(every=0)
    with pytest.raises(ValueError, match="every"):
        JsonlTelemetry(io.StringIO(), every=True)
    with pytest.raises(ValueError, match="batch"):
        JsonlTelemetry(io.StringIO(), batch=10, max_pending=5)


@pytest.mark.asyncio
async def test_non_finite_records_are_skipped_and_counted() -> None:
    # JSON has no NaN: such a record is skipped (and counted) rather than written invalid
    # or allowed to stop the writer.
    stream = io.StringIO()
    sink = JsonlTelemetry(stream)
    sink.submit(sample(0))
    sink.submit(sample(1, est=Pose(float("nan"), 0.0, 0.0)))
    sink.submit(sample(2))
    await sink.close()
    lines = [json.loads(x) for x in stream.getvalue().splitlines()]
    assert [round(obj["t"] / 0.01) for obj in lines] == [0, 2]
    assert (sink.written, sink.invalid) == (2, 1)


# ------------------------------------------------------------- sinks that cannot write


@pytest.mark.asyncio
async def test_a_full_disk_closes_the_sink_with_one_error_line(
        caplog: pytest.LogCaptureFixture) -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("this system has no /dev/full")
    sink = JsonlTelemetry("/dev/full", batch=10)
    await sink.start()
    with caplog.at_level(logging.ERROR, logger="yamabico.telemetry"):
        for i in range(25):
            sink.submit(sample(i))
        await sink.flush()
        for i in range(5):
            sink.submit(sample(100 + i))  # after the failure: dropped at once
        await sink.close()
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1, [r.getMessage() for r in errors]
    assert "/dev/full" in errors[0].getMessage()
    assert "No space left on device" in errors[0].getMessage()
    st = sink.stats()
    assert st.written == 0 and st.dropped == 30 and st.error == "No space left on device"


@pytest.mark.asyncio
async def test_a_fifo_nobody_reads_costs_the_caller_a_bounded_wait(tmp_path: Path,
        caplog: pytest.LogCaptureFixture) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    sink = JsonlTelemetry(fifo, timeout=0.2)
    t0 = time.monotonic()
    await sink.start()  # the open of the FIFO blocks in the writer thread only
    for i in range(7):
        sink.submit(sample(i))
    await sink.flush()
    with caplog.at_level(logging.ERROR, logger="yamabico.telemetry"):
        await sink.close()
    assert time.monotonic() - t0 < 2.0
    assert sink.written == 0 and sink.dropped == 7
    assert any("gave up" in r.getMessage() and str(fifo) in r.getMessage()
               for r in caplog.records)


@pytest.mark.parametrize(("target", "why"), [
    ("/proc/nope/x.jsonl", "does not exist"),
    (".", "it is a folder"),
])
def test_bad_targets_are_refused_when_the_sink_is_made(target: str, why: str) -> None:
    with pytest.raises(SinkPathError, match=why) as info:
        JsonlTelemetry(target)
    assert target in str(info.value)


def test_a_read_only_folder_is_refused(tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root writes anywhere")
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o500)
    with pytest.raises(SinkPathError, match="not writable"):
        JsonlTelemetry(folder / "t.jsonl")


@pytest.mark.asyncio
async def test_tee_hands_each_sink_its_own_cycles() -> None:
    a, b = MemoryTelemetry(every=2), MemoryTelemetry(every=3)
    tee = TeeTelemetry([a, b])
    assert tee.every == 1
    for k in range(12):  # the daemon submits on cycles k % tee.every == 0: all of them
        tee.submit(sample(k))
    assert [round(r.t / 0.01) for r in a.records] == [0, 2, 4, 6, 8, 10]
    assert [round(r.t / 0.01) for r in b.records] == [0, 3, 6, 9]
    c = TeeTelemetry([MemoryTelemetry(every=4), MemoryTelemetry(every=6)])
    assert c.every == 2
    await tee.close()
