"""The operator protocol's messages: what their constructors refuse, the status's JSON."""

from __future__ import annotations

import math

import pytest
from hypothesis import given

from tests.yamabico.operator.support import statuses
from yamabico.operator.messages import (
    MAX_TEXT,
    GoalOutcome,
    GoalResult,
    Hello,
    MsgType,
    Nack,
    ProtocolError,
    RobotStatus,
    Subscribe,
    TelemetrySample,
    WirePose,
)


def test_constructors_refuse_what_the_wire_cannot_carry() -> None:
    with pytest.raises(ValueError, match="finite"):
        WirePose(math.nan, 0.0, 0.0)
    with pytest.raises(ValueError, match="8 bytes"):
        Hello(b"short")
    with pytest.raises(ValueError, match="version range"):
        Hello(bytes(8), min_version=3, max_version=2)
    for rate in (0.0, 50.5, math.inf):
        with pytest.raises(ValueError):
            Subscribe(rate)
    assert Subscribe(50.0).rate_hz == 50.0
    with pytest.raises(ValueError, match="unsigned 64-bit"):
        Nack(-1, MsgType.STOP, "why")
    with pytest.raises(ValueError, match="reason"):
        Nack(1, MsgType.STOP, "")
    with pytest.raises(ValueError, match="mode"):
        TelemetrySample(0.0, "flying", WirePose(0, 0, 0), 0.0, 0.0, 0.0, 0.0)


def test_texts_are_cut_to_max_text_bytes_never_inside_a_character() -> None:
    reason = "\u00e9" * MAX_TEXT  # two bytes each in UTF-8
    cut = GoalResult(1, GoalOutcome.FAILED, reason).reason
    assert len(cut.encode("utf-8")) <= MAX_TEXT and cut == "\u00e9" * (MAX_TEXT // 2)
    assert Nack(1, MsgType.DRIVE, "short").reason == "short"


def test_a_status_that_is_not_one_is_refused_with_the_reason() -> None:
    good = RobotStatus(1.0, "idle", 0.0, "start", WirePose(0, 0, 0)).to_json()
    with pytest.raises(ProtocolError, match="unknown"):
        RobotStatus.from_json({**good, "extra": 1})
    with pytest.raises(ProtocolError, match="finite number"):
        RobotStatus.from_json({**good, "v": "fast"})
    with pytest.raises(ProtocolError, match="must be an object"):
        RobotStatus.from_json([good])


@given(statuses)
def test_status_json_round_trips(s: RobotStatus) -> None:
    assert RobotStatus.from_json(s.to_json()) == RobotStatus.from_json(
        RobotStatus.from_json(s.to_json()).to_json())

