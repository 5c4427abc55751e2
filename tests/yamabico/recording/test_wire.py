"""The compact records between the loop's process and a worker: exact round trips."""

from __future__ import annotations

import logging
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.geometry import Pose
from tests.budget import examples
from yamabico.recording.model import LogEntry
from yamabico.recording.wire import (
    CycleDecoder,
    FrameReader,
    Kind,
    RecordEncoder,
    frame,
    unpickle_log,
    unpickle_operator,
)
from yamabico.telemetry import Delta, OperatorEvent, TelemetryRecord, WheelSpeeds

finite = st.floats(-1e6, 1e6, allow_nan=False)
poses = st.builds(Pose, finite, finite, st.floats(-math.pi, math.pi))
records = st.builds(
    TelemetryRecord,
    t=st.floats(0.0, 1e6), mode=st.sampled_from(["idle", "following", "fault"]),
    ref=st.none() | poses, est=poses, true=st.none() | poses,
    v_cmd=st.builds(WheelSpeeds, finite, finite), v_meas=st.builds(WheelSpeeds, finite, finite),
    sonar=st.lists(st.none() | st.floats(0.0, 10.0), max_size=7).map(tuple),
    correction=st.none() | st.builds(Delta, finite, finite, finite),
    odom=st.none() | poses, reason=st.text(max_size=30).filter(lambda s: "\0" not in s),
    plan=st.none() | st.sampled_from(["plan A", "plan B"]))


@settings(max_examples=examples(50))
@given(st.lists(records, min_size=1, max_size=20), st.integers(1, 97),
       st.lists(st.booleans(), min_size=20, max_size=20))
def test_records_come_back_exactly_whatever_the_reads_cut(
        recs: list[TelemetryRecord], cut: int, sent: list[bool]) -> None:
    enc = RecordEncoder(7)
    stream = b""
    kept: list[tuple[int, TelemetryRecord]] = []
    plan = None
    for i, rec in enumerate(recs):
        unit = enc.cycle(1000 + i, rec)
        # A unit that was dropped is not sent: the next one must carry its state again.
        if sent[i]:
            stream += unit
            enc.sent(rec)
            plan = rec.plan if rec.plan is not None else plan
            kept.append((1000 + i, TelemetryRecord(
                rec.t, rec.mode, rec.ref, rec.est, rec.true, rec.v_cmd, rec.v_meas,
                rec.sonar, rec.correction, rec.odom, rec.reason, plan)))
    reader, dec = FrameReader(), CycleDecoder()
    back = []
    for k in range(0, len(stream), cut):
        for f in reader.feed(stream[k:k + cut]):
            if f.kind is Kind.STATE:
                dec.state(f.payload)
            elif f.kind is Kind.PLAN:
                dec.plan(f.payload)
            else:
                assert f.kind is Kind.CYCLE
                back.append(dec.cycle(f.payload))
    assert reader.pending == 0
    assert back == kept


def test_log_lines_and_operator_events_come_back() -> None:
    entry = LogEntry(logging.ERROR, "yamabico.daemon", "a fault", "daemon.py", 12)
    event = OperatorEvent("GOTO", "1,2,90", False, "busy", authenticated=False)
    reader = FrameReader()
    log, op = reader.feed(RecordEncoder.log(5, entry) + RecordEncoder.operator(6, 0.5, event))
    assert unpickle_log(log.payload).entry == entry and unpickle_log(log.payload).log_time == 5
    back = unpickle_operator(op.payload)
    assert (back.log_time, back.monotonic, back.event) == (6, 0.5, event)
    with pytest.raises(ValueError, match="LOG frame holds"):
        unpickle_log(op.payload)


def test_a_corrupt_length_and_too_many_sonars_are_refused() -> None:
    with pytest.raises(ValueError, match="corrupt"):
        FrameReader(max_payload=100).feed(frame(Kind.CYCLE, bytes(101)))
    with pytest.raises(ValueError, match="sonar ranges"):
        RecordEncoder(65)
