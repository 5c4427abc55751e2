"""The operator protocol's codec: round trips, authentication, replay, layouts, the key.

The codec is tested end to end between a robot's and an operator's :class:`LinkCodec` with
the real framing of :mod:`hal.framing`.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.framing import FrameDecoder
from tests.budget import examples
from tests.yamabico.operator.support import (
    KEY,
    paired,
    payload_of,
    replies,
    requests,
    u64,
)
from yamabico.operator.codec import (
    KEY_ENV,
    LinkCodec,
    OperatorKeyError,
    Rejection,
    Role,
    decode_body,
    encode_body,
    load_key,
)
from yamabico.operator.messages import (
    MAX_PAYLOAD,
    Ack,
    Drive,
    Estop,
    FaultNote,
    Goto,
    Hello,
    HelloReply,
    HelloResult,
    Message,
    MsgType,
    PlanSummary,
    ProtocolError,
    Reset,
    RobotStatus,
    StatusReply,
    Stop,
    Subscribe,
    WirePose,
)


@settings(max_examples=examples(150))
@given(requests)
def test_every_request_round_trips_through_seal_and_open(req: Message) -> None:
    p = paired()
    assert decode_body(req.TYPE, encode_body(req)) == req
    out = p.op.seal(req)
    inb = p.robot.open(payload_of(out.data))
    assert inb.rejection is None and inb.message == req and inb.authenticated
    assert inb.counter == out.counter


@settings(max_examples=examples(150))
@given(replies)
def test_every_robot_message_round_trips_through_seal_and_open(msg: Message) -> None:
    p = paired()
    out = p.robot.seal(msg)
    inb = p.op.open(payload_of(out.data))
    assert inb.rejection is None, inb.detail
    assert inb.message == msg


@settings(max_examples=examples(150))
@given(requests | replies | st.builds(HelloReply, st.binary(min_size=8, max_size=8),
                                      st.sampled_from(list(HelloResult)), st.integers(0, 255),
                                      st.binary(min_size=8, max_size=8), u64))
def test_every_body_round_trips(msg: Message) -> None:
    assert decode_body(msg.TYPE, encode_body(msg)) == msg


def test_a_wrong_key_a_forged_tag_and_a_missing_tag_are_rejected() -> None:
    p = paired()
    session = p.robot.session
    intruder = LinkCodec(b"not the key", Role.OPERATOR)
    intruder._session = session  # even knowing the session does not help
    inb = p.robot.open(payload_of(intruder.seal(Drive(1.0, 0.0)).data))
    assert inb.rejection is Rejection.BAD_MAC and inb.message is None
    assert inb.unverified == Drive(1.0, 0.0)  # readable, but not accepted
    good = payload_of(p.op.seal(Drive(1.0, 0.0)).data)
    forged = good[:-1] + bytes([good[-1] ^ 1])
    assert p.robot.open(forged).rejection is Rejection.BAD_MAC
    bare = p.op.seal(Goto(WirePose(1, 2, 3)), authenticate=False)
    assert p.robot.open(payload_of(bare.data)).rejection is Rejection.UNAUTHENTICATED
    # The untampered frame is still good: rejections do not move the floor.
    assert p.robot.open(good).message == Drive(1.0, 0.0)


def test_replayed_and_old_counters_are_rejected_but_hello_is_exempt() -> None:
    p = paired()
    first = payload_of(p.op.seal(Drive(0.1, 0.0)).data)
    second = payload_of(p.op.seal(Drive(0.2, 0.0)).data)
    assert p.robot.open(second).message == Drive(0.2, 0.0)
    old = p.robot.open(first)  # older than one accepted: a reordered or recorded frame
    assert old.rejection is Rejection.REPLAYED and "not above" in old.detail
    assert p.robot.open(second).rejection is Rejection.REPLAYED
    hello = payload_of(p.op.seal(p.op.hello()).data)
    assert isinstance(p.robot.open(hello).message, Hello)
    assert isinstance(p.robot.open(hello).message, Hello)  # answered again, commands nothing


def test_a_restarted_tool_continues_above_the_floor_it_learns() -> None:
    robot = LinkCodec(KEY, Role.ROBOT)
    fast = paired().op
    # A tool whose clock ran far ahead numbered its frames high...
    fast._sent = time.time_ns() + 10**15
    fast._session = robot.session
    assert robot.open(payload_of(fast.seal(Stop()).data)).message == Stop()
    # ...so a fresh tool's time-based counter would be old; the handshake lifts it.
    tool = LinkCodec(KEY, Role.OPERATOR)
    hello = tool.hello()
    robot.open(payload_of(tool.seal(hello).data))
    assert robot.session is not None
    tool.open(payload_of(robot.seal(HelloReply(hello.nonce, HelloResult.OK, 2, robot.session,
                                             robot.floor)).data))
    assert robot.open(payload_of(tool.seal(Reset()).data)).message == Reset()


def test_frames_from_before_a_daemon_restart_fail_in_the_new_session() -> None:
    p = paired()
    recorded = payload_of(p.op.seal(Drive(0.5, 0.0)).data)
    restarted = LinkCodec(KEY, Role.ROBOT)  # a new daemon: a new session, floor 0
    assert restarted.open(recorded).rejection is Rejection.BAD_MAC


def test_a_recorded_hello_reply_does_not_answer_a_new_hello() -> None:
    p = paired()
    tool = LinkCodec(KEY, Role.OPERATOR)
    old_hello = tool.hello()
    assert p.robot.session is not None
    recorded = payload_of(p.robot.seal(HelloReply(old_hello.nonce, HelloResult.OK, 2,
                                                p.robot.session, 0)).data)
    tool.hello()  # a new HELLO: new nonce
    inb = tool.open(recorded)
    assert inb.rejection is Rejection.REPLAYED and tool.session is None


def test_estop_is_honoured_without_a_tag_with_a_bad_tag_and_replayed() -> None:
    p = paired()
    bare = p.op.seal(Estop(), authenticate=False)
    inb = p.robot.open(payload_of(bare.data))
    assert inb.message == Estop() and not inb.authenticated
    stranger = LinkCodec(b"other", Role.OPERATOR)
    stranger._session = bytes(8)
    inb = p.robot.open(payload_of(stranger.seal(Estop()).data))
    assert inb.message == Estop() and not inb.authenticated
    signed = payload_of(p.op.seal(Estop()).data)
    assert p.robot.open(signed).fresh
    again = p.robot.open(signed)
    assert again.message == Estop() and again.authenticated and not again.fresh
    # A tool without any key can send it (and only it).
    keyless = LinkCodec(None, Role.OPERATOR)
    assert p.robot.open(payload_of(keyless.seal(Estop(), authenticate=False).data)).message \
        == Estop()
    with pytest.raises(ValueError, match="no operator key"):
        keyless.seal(Stop())


def test_messages_only_travel_their_own_way() -> None:
    p = paired()
    reflected = payload_of(p.robot.seal(Ack(5, MsgType.DRIVE)).data)
    assert p.robot.open(reflected).rejection is Rejection.UNKNOWN_TYPE
    assert p.op.open(payload_of(p.op.seal(Stop()).data)).rejection is Rejection.UNKNOWN_TYPE
    with pytest.raises(ValueError, match="does not send"):
        p.op.seal(Ack(1, MsgType.STOP))


def test_bad_layouts_are_named() -> None:
    robot = LinkCodec(KEY, Role.ROBOT)
    assert robot.open(b"\x02\x02").rejection is Rejection.MALFORMED
    assert robot.open(b"\x01" + bytes(10)).rejection is Rejection.BAD_VERSION
    v2 = bytes([2, 0x7E, 0]) + bytes(8)
    assert robot.open(v2).rejection is Rejection.UNKNOWN_TYPE
    assert robot.open(bytes([2, 2, 0x80]) + bytes(8)).rejection is Rejection.MALFORMED
    for t, body, needle in ((MsgType.DRIVE, b"\x00" * 15, "needs 16"),
                            (MsgType.STOP, b"x", "no body"),
                            (MsgType.DRIVE, bytes.fromhex("7ff8000000000000") * 2, "finite"),
                            (MsgType.SUBSCRIBE, bytes.fromhex("4059000000000000"), "rate"),
                            (MsgType.NACK, bytes(8) + b"\x02\xff", "UTF-8"),
                            (MsgType.STATUS_REPLY, bytes(8) + b"{}", "missing"),
                            (MsgType.ACK, bytes(8) + b"\x7e", "MsgType")):
        with pytest.raises(ProtocolError, match=needle):
            decode_body(t, body)


@settings(max_examples=examples(300))
@given(st.binary(max_size=300))
def test_random_bytes_never_produce_an_accepted_message(data: bytes) -> None:
    p = paired()
    dec = FrameDecoder(MAX_PAYLOAD)
    for payload in dec.feed(data + b"\x00"):
        inb = p.robot.open(payload)
        # A CRC-valid, well-formed ESTOP by chance is 2^-32 likely: not in 300 examples.
        assert inb.message is None


@settings(max_examples=examples(200))
@given(st.sampled_from([Drive(0.3, 1.0), Goto(WirePose(4, 1.5, 0)), Reset(),
                        Subscribe(10.0)]),
       st.lists(st.integers(0, 10_000), min_size=1, max_size=4))
def test_corrupted_frames_are_never_accepted(req: Message, flips: list[int]) -> None:
    p = paired()
    original = p.op.seal(req).data
    data = bytearray(original)
    for f in flips:
        bit = f % (8 * (len(data) - 1))  # leave the final delimiter alone
        data[bit // 8] ^= 1 << (bit % 8)
    if bytes(data) == original:
        return  # the flips cancelled out
    for payload in FrameDecoder(MAX_PAYLOAD).feed(bytes(data)):
        assert p.robot.open(payload).message is None


def test_the_largest_status_fits_a_frame() -> None:
    long = "x" * 5000
    st_ = RobotStatus(1e9, "estop", 1e9, long, WirePose(-1e6, 1e6, 359.9), WirePose(1, 2, 3),
                      1.5, -3.0, (1.5, -1.5), (1.5, -1.5), long, FaultNote(1e9, "estop", long),
                      (long,) * 20, PlanSummary(WirePose(1, 2, 3), "failed", long, 1e4, 99),
                      0.3, {f"counter_{i:02d}": 10**18 for i in range(25)})
    p = paired()
    out = p.robot.seal(StatusReply(2**64 - 1, st_))
    assert len(out.data) <= MAX_PAYLOAD + 64
    got = p.op.open(payload_of(out.data)).message
    assert isinstance(got, StatusReply) and got.status.reason == "x" * 200


# ------------------------------------------------------------------------ the key


def test_the_key_comes_from_a_private_file_or_the_environment(tmp_path: Path) -> None:
    f = tmp_path / "operator.key"
    f.write_bytes(b"s3cret \n")
    f.chmod(0o600)
    assert load_key(f, environ={}) == b"s3cret"
    f.chmod(0o640)
    with pytest.raises(OperatorKeyError, match=f"{f}.*group or others.*chmod 600"):
        load_key(f, environ={})
    f.chmod(0o600)
    f.write_bytes(b"\n\n")
    with pytest.raises(OperatorKeyError, match=f"{f}: the operator key file is empty"):
        load_key(f, environ={})
    with pytest.raises(OperatorKeyError, match="cannot read"):
        load_key(tmp_path / "missing.key", environ={})
    assert load_key(None, environ={KEY_ENV: "  from env\n"}) == b"from env"
    with pytest.raises(OperatorKeyError, match="is empty"):
        load_key(None, environ={KEY_ENV: " "})
    with pytest.raises(OperatorKeyError, match=KEY_ENV):
        load_key(None, environ={})

