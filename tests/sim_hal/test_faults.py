"""Parsing of injected faults."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_hal.faults import FaultSet
from tests.budget import examples


def test_parse_examples() -> None:
    assert FaultSet.parse("") == FaultSet()
    assert FaultSet.parse("frame_loss=0.05,stuck_encoder=left") == FaultSet(
        frame_loss=0.05, stuck_encoder="left"
    )
    f = FaultSet.parse(" latency = 0.02 , bus_off , port_unplugged=false, motor_stall=right ")
    assert f == FaultSet(latency=0.02, bus_off=True, port_unplugged=False, motor_stall="right")
    assert FaultSet.parse("sonar_dropout=1").sonar_dropout == 1.0


def test_wheel_faults_parse_and_are_checked() -> None:
    assert FaultSet.parse("wheel_slip=left,slip_ratio=0.5,slip_burst=0.2,slip_every=1") == \
        FaultSet(wheel_slip="left", slip_ratio=0.5, slip_burst=0.2, slip_every=1.0)
    assert FaultSet.parse("wheel_jam=right").wheel_jam == "right"
    for text, match in (("slip_ratio=1", "slip_ratio"), ("slip_ratio=nan", "slip_ratio"),
                        ("slip_burst=2,slip_every=1", "must not exceed"),
                        ("slip_every=inf", "slip_every"), ("wheel_jam=both", "left or right")):
        with pytest.raises(ValueError, match=match):
            FaultSet.parse(text)


def test_unknown_key_is_named_with_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown fault 'frameloss'.*known faults: frame_loss"):
        FaultSet.parse("frameloss=0.1")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("frame_loss=1.5", "probability"),
        ("frame_loss=abc", "not a number"),
        ("frame_loss", "needs a number"),
        ("latency=-1", "latency"),
        ("stuck_encoder=middle", "left or right"),
        ("bus_off=maybe", "true or false"),
        ("bus_off,bus_off", "twice"),
    ],
)
def test_bad_values_are_rejected(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        FaultSet.parse(text)


def test_direct_construction_is_validated() -> None:
    with pytest.raises(ValueError, match="motor_stall"):
        FaultSet(motor_stall="both")


@settings(max_examples=examples(50))
@given(
    frame_loss=st.floats(0.0, 1.0),
    latency=st.floats(0.0, 1.0),
    dropout=st.floats(0.0, 1.0),
    stuck=st.sampled_from([None, "left", "right"]),
    stall=st.sampled_from([None, "left", "right"]),
    bus_off=st.booleans(),
    unplugged=st.booleans(),
)
def test_format_parse_round_trip(
    frame_loss: float, latency: float, dropout: float, stuck: str | None, stall: str | None,
    bus_off: bool, unplugged: bool,
) -> None:
    f = FaultSet(frame_loss, latency, dropout, stuck, stall, bus_off, unplugged)
    assert FaultSet.parse(f.format()) == f
