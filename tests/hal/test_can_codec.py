"""hal.can_codec: every message round-trips through the DBC; wire layout; unit conversions."""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.can_codec import (
    DEFAULT_SONAR_NODE,
    AxisError,
    AxisState,
    CanFrame,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    Estop,
    GetError,
    Heartbeat,
    InputMode,
    OdriveCmd,
    OdriveMessage,
    ProcedureResult,
    SetAxisState,
    SetControllerMode,
    SetInputVel,
    SetLimits,
    SonarBoardState,
    SonarCmd,
    SonarConfig,
    SonarHeartbeat,
    SonarMessage,
    SonarRange,
    SonarRangeStatus,
    WheelScale,
    address,
    arbitration_id,
    database,
    decode_odrive,
    decode_sonar,
    decode_sonar_frame,
    describe_axis_error,
    encode_odrive,
    encode_sonar,
    encode_sonar_frame,
)
from tests.budget import examples

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
u32 = st.integers(0, 0xFFFF_FFFF)
u16 = st.integers(0, 0xFFFF)
nodes = st.integers(0, 0x3F)

odrive_messages: st.SearchStrategy[OdriveMessage] = st.one_of(
    st.builds(Heartbeat, u32, st.sampled_from(AxisState), st.sampled_from(ProcedureResult),
              st.booleans()),
    st.just(Estop()),
    st.builds(GetError, u32, u32),
    st.builds(SetAxisState, st.sampled_from(AxisState)),
    st.builds(EncoderEstimates, f32, f32),
    st.builds(SetControllerMode, st.sampled_from(ControlMode), st.sampled_from(InputMode)),
    st.builds(SetInputVel, f32, f32),
    st.builds(SetLimits, f32, f32),
    st.builds(ClearErrors, st.booleans()),
)


@st.composite
def sonar_ranges(draw: st.DrawFn) -> SonarRange:
    status = draw(st.sampled_from(SonarRangeStatus))
    mm = draw(u16) if status is SonarRangeStatus.OK else 0
    return SonarRange(draw(st.integers(0, 15)), status, mm, draw(u16), draw(u16))


sonar_messages: st.SearchStrategy[SonarMessage] = st.one_of(
    st.builds(SonarHeartbeat, st.sampled_from(SonarBoardState), st.integers(0, 255),
              st.integers(0, 16), st.integers(0, 255)),
    sonar_ranges(),
    st.builds(SonarConfig, u16, u16, u16),
)


@settings(max_examples=examples(400))
@given(nodes, odrive_messages)
def test_every_odrive_message_round_trips(node: int, msg: OdriveMessage) -> None:
    frame = encode_odrive(node, msg)
    assert address(frame.arbitration_id) is not None
    assert frame.arbitration_id == node << 5 | int(msg.CMD)
    assert len(frame.data) == database().get_message_by_frame_id(int(msg.CMD)).length
    assert decode_odrive(frame) == msg


@settings(max_examples=examples(300))
@given(nodes, sonar_messages)
def test_every_sonar_message_round_trips_on_can_and_as_bytes(node: int, msg: SonarMessage) -> None:
    payload = encode_sonar(msg)
    assert decode_sonar(int(msg.CMD), payload) == msg
    frame = encode_sonar_frame(node, msg)
    assert frame.arbitration_id == node << 5 | int(msg.CMD)
    assert frame.data == payload
    assert decode_sonar_frame(frame) == msg


def test_dbc_ids_match_the_command_enumerations() -> None:
    db = database()
    assert db is database()  # loaded once
    for cmd in OdriveCmd:
        assert db.get_message_by_frame_id(int(cmd)).frame_id == int(cmd)
    # Sonar messages sit at the board's default node in the DBC.
    sonar_names = {SonarCmd.HEARTBEAT: "Sonar_Heartbeat", SonarCmd.RANGE: "Sonar_Range",
                   SonarCmd.CONFIG: "Sonar_Config"}
    for scmd, name in sonar_names.items():
        assert db.get_message_by_name(name).frame_id == DEFAULT_SONAR_NODE << 5 | int(scmd)


def test_wire_layout_matches_odrive_cansimple() -> None:
    # Set_Input_Vel to node 1: id 0x02D, two little-endian float32.
    frame = encode_odrive(1, SetInputVel(-2.5, 0.25))
    assert frame.arbitration_id == 0x02D
    assert frame.data == struct.pack("<ff", -2.5, 0.25)
    # Heartbeat: uint32 error, uint8 state, uint8 procedure result, trajectory-done bit.
    hb = decode_odrive(CanFrame(0x021, bytes([0x00, 0x00, 0x00, 0x02, 8, 3, 1, 0])))
    assert hb == Heartbeat(int(AxisError.ESTOP_REQUESTED), AxisState.CLOSED_LOOP_CONTROL,
                           ProcedureResult.DISARMED, True)
    assert encode_odrive(3, Estop()) == CanFrame(3 << 5 | 0x02, b"")
    assert encode_odrive(0, SetAxisState(AxisState.CLOSED_LOOP_CONTROL)).data == b"\x08\0\0\0"
    assert encode_odrive(5, ClearErrors()).arbitration_id == 5 << 5 | 0x18
    # Clear_Errors without payload (firmware before 0.6) is accepted.
    assert decode_odrive(CanFrame(0x018, b"")) == ClearErrors(False)
    est = encode_odrive(0, EncoderEstimates(1.5, -0.25))
    assert est.arbitration_id == 0x009 and est.data == struct.pack("<ff", 1.5, -0.25)
    rng = encode_sonar(SonarRange(3, SonarRangeStatus.OK, 1234, 0x0102, 7))
    assert rng == struct.pack("<BBHHH", 3, 0, 1234, 0x0102, 7)


@pytest.mark.parametrize(
    ("node", "msg"),
    [
        (64, Estop()),
        (-1, Estop()),
        (0, SetInputVel(math.nan)),
        (0, SetInputVel(math.inf)),
        (0, SetLimits(1e39, 1.0)),
        (0, Heartbeat(2**32, AxisState.IDLE)),
        (0, GetError(-1, 0)),
    ],
)
def test_encoding_bad_values_raises_value_error(node: int, msg: OdriveMessage) -> None:
    with pytest.raises(ValueError):
        encode_odrive(node, msg)


@pytest.mark.parametrize(
    "msg",
    [
        SonarRange(16, SonarRangeStatus.OK, 1, 0),
        SonarRange(0, SonarRangeStatus.NO_ECHO, 5, 0),
        SonarRange(0, SonarRangeStatus.OK, 70000, 0),
        SonarHeartbeat(SonarBoardState.RUNNING, 0, 17, 0),
        SonarConfig(0x1_0000, 50, 3000),
    ],
)
def test_encoding_bad_sonar_values_raises_value_error(msg: SonarMessage) -> None:
    with pytest.raises(ValueError):
        encode_sonar(msg)


def test_decoders_reject_wrong_lengths_unknown_values_and_nan() -> None:
    good = encode_odrive(0, SetInputVel(1.0)).data
    assert decode_odrive(CanFrame(0x00D, good[:7])) is None
    assert decode_odrive(CanFrame(0x00D, good + b"\0")) is None
    assert decode_odrive(CanFrame(0x00D, struct.pack("<ff", math.nan, 0.0))) is None
    assert decode_odrive(CanFrame(0x00D, good, is_remote=True)) is None
    assert decode_odrive(CanFrame(0x01F, good)) is None  # no such command here
    assert decode_odrive(CanFrame(0x800, good)) is None  # not an 11-bit id
    assert decode_odrive(CanFrame(0x001, bytes([0, 0, 0, 0, 5, 0, 0, 0]))) is None  # state 5
    assert decode_sonar(int(SonarCmd.RANGE), struct.pack("<BBHHH", 16, 0, 1, 0, 0)) is None
    assert decode_sonar(int(SonarCmd.RANGE), struct.pack("<BBHHH", 0, 3, 0, 0, 0)) is None
    assert decode_sonar(int(SonarCmd.RANGE), struct.pack("<BBHHH", 0, 1, 9, 0, 0)) is None
    assert decode_sonar(9, b"") is None


def test_arbitration_id_arithmetic() -> None:
    assert arbitration_id(0x3F, 0x1F) == 0x7FF
    with pytest.raises(ValueError):
        arbitration_id(0, 32)
    addr = address(0x2AD)
    assert addr is not None and (addr.node_id, addr.cmd_id) == (0x15, 0x0D)
    assert address(-1) is None


def test_describe_axis_error() -> None:
    assert describe_axis_error(0) == "NONE"
    text = describe_axis_error(int(AxisError.ESTOP_REQUESTED | AxisError.DRV_FAULT) | 1 << 31)
    assert "ESTOP_REQUESTED" in text and "DRV_FAULT" in text and "0x80000000" in text


@settings(max_examples=examples(200))
@given(
    st.floats(0.01, 0.5),
    st.floats(0.1, 50.0),
    st.sampled_from([1.0, -1.0]),
    st.floats(-3.0, 3.0),
)
def test_wheel_scale_inverts(radius: float, ratio: float, sign: float, speed: float) -> None:
    scale = WheelScale(radius, ratio, sign)
    turns = scale.to_motor(speed)
    assert math.isclose(scale.to_wheel(turns), speed, rel_tol=1e-12, abs_tol=1e-12)
    # One wheel turn is gear_ratio motor turns and 2 pi r of tread.
    assert math.isclose(abs(scale.to_motor(2 * math.pi * radius)), ratio, rel_tol=1e-12)
    assert math.copysign(1.0, turns) == sign * math.copysign(1.0, speed) or speed == 0.0


def test_wheel_scale_known_value_and_bad_arguments() -> None:
    assert math.isclose(WheelScale(0.05, 10.0).to_motor(1.0), 10.0 / (2 * math.pi * 0.05))
    for args in ((0.0, 1.0, 1.0), (0.05, -1.0, 1.0), (0.05, 1.0, 0.5), (math.nan, 1.0, 1.0)):
        with pytest.raises(ValueError):
            WheelScale(*args)


def test_import_hal_does_not_import_python_can() -> None:
    code = (
        "import sys, hal\n"
        "assert 'can' not in sys.modules, 'hal imported python-can'\n"
        "assert 'cantools' not in sys.modules, 'hal imported cantools'\n"
        "assert hal.drive_backends()\n"
        "assert 'can' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
