"""The operator protocol (version 2): codec, authentication, replay, the key, the link.

The codec is tested end to end between a robot's and an operator's :class:`LinkCodec` with
the real framing of :mod:`hal.framing`; the link serves a fake daemon over an in-memory
port pair whose other end is the tool's own :class:`tools.cli.cmd_teleop.OperatorClient`.
Waits have generous limits and only guard against hangs: nothing asserts how fast.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import random
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hal.framing import FrameDecoder, encode_frame
from hal.types import ControllerStatus, DriveHealth, WheelSetpoint
from planner.geometry import Pose
from tools.cli.cmd_teleop import OperatorClient, TeleopError
from yamabico.operator import (
    KEY_ENV,
    MAX_PAYLOAD,
    MODES,
    Ack,
    DaemonLike,
    Drive,
    Estop,
    FaultNote,
    GoalOutcome,
    GoalResult,
    Goto,
    Hello,
    HelloReply,
    HelloResult,
    LinkCodec,
    Message,
    MsgType,
    Nack,
    OperatorKeyError,
    OperatorLink,
    PlanSummary,
    ProtocolError,
    Rejection,
    Reset,
    RobotStatus,
    Role,
    StatusReply,
    StatusRequest,
    Stop,
    Subscribe,
    TelemetrySample,
    Unsubscribe,
    WirePose,
    decode_body,
    encode_body,
    load_key,
    status_of,
)
from yamabico.states import Mode, Transition, TransitionError
from yamabico.tracking import Twist

WAIT = 10.0  # longest any wait may take before the test fails as hung [s]
KEY = b"correct horse battery staple"


# ------------------------------------------------------------------------ strategies

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
u64 = st.integers(0, 2**64 - 1)
text = st.text(max_size=40)
wposes = st.builds(WirePose, finite, finite, st.floats(-720, 720))
statuses = st.builds(
    RobotStatus,
    t=finite, mode=st.sampled_from(MODES), since=finite, reason=text, pose=wposes,
    goal=st.none() | wposes, v=finite, omega=finite, wheels=st.tuples(finite, finite),
    wheels_measured=st.none() | st.tuples(finite, finite), fault=st.none() | text,
    last_fault=st.none() | st.builds(FaultNote, finite, st.sampled_from(["fault", "estop"]),
                                     text),
    health=st.lists(text, max_size=3).map(tuple),
    plan=st.none() | st.builds(PlanSummary, st.none() | wposes,
                               st.none() | st.sampled_from([o.value for o in GoalOutcome]),
                               text, st.none() | finite, st.none() | st.integers(0, 9)),
    manual_timeout=st.floats(0.01, 10.0),
    link=st.dictionaries(st.sampled_from(["bad_mac", "replayed", "acks"]),
                         st.integers(0, 10**9)),
)
requests = st.one_of(
    st.builds(Hello, st.binary(min_size=8, max_size=8)),
    st.builds(Drive, finite, finite),
    st.builds(Goto, wposes),
    st.just(Stop()), st.just(Estop()), st.just(Reset()), st.just(StatusRequest()),
    st.builds(Subscribe, st.floats(0.01, 50.0)), st.just(Unsubscribe()),
)
request_types = st.sampled_from([t for t in MsgType if t.from_operator])
replies = st.one_of(
    st.builds(Ack, u64, request_types),
    st.builds(Nack, u64, request_types, st.text(min_size=1, max_size=60)),
    st.builds(StatusReply, u64, statuses),
    st.builds(TelemetrySample, finite, st.sampled_from(MODES), wposes, finite, finite,
              finite, finite),
    st.builds(GoalResult, u64, st.sampled_from(list(GoalOutcome)), text),
)


# ------------------------------------------------------------------------ helpers


def _frames(data: bytes) -> list[bytes]:
    return FrameDecoder(MAX_PAYLOAD).feed(data)


def _payload(data: bytes) -> bytes:
    (payload,) = _frames(data)
    return payload


@dataclass
class Pair:
    robot: LinkCodec
    op: LinkCodec


def paired(key_robot: bytes = KEY, key_op: bytes = KEY) -> Pair:
    """A robot and an operator codec after a successful handshake."""
    robot, op = LinkCodec(key_robot, Role.ROBOT), LinkCodec(key_op, Role.OPERATOR)
    hello = op.hello()
    inb = robot.open(_payload(op.seal(hello).data))
    assert inb.message == hello
    session = robot.session
    assert session is not None
    reply = robot.seal(HelloReply(hello.nonce, HelloResult.OK, 2, session, robot.floor))
    got = op.open(_payload(reply.data))
    assert isinstance(got.message, HelloReply) and op.session == session
    return Pair(robot, op)


# ------------------------------------------------------------------------ the codec


@settings(max_examples=150, deadline=None)
@given(requests)
def test_every_request_round_trips_through_seal_and_open(req: Message) -> None:
    p = paired()
    assert decode_body(req.TYPE, encode_body(req)) == req
    out = p.op.seal(req)
    inb = p.robot.open(_payload(out.data))
    assert inb.rejection is None and inb.message == req and inb.authenticated
    assert inb.counter == out.counter


@settings(max_examples=150, deadline=None)
@given(replies)
def test_every_robot_message_round_trips_through_seal_and_open(msg: Message) -> None:
    p = paired()
    out = p.robot.seal(msg)
    inb = p.op.open(_payload(out.data))
    assert inb.rejection is None, inb.detail
    assert inb.message == msg


@settings(max_examples=150, deadline=None)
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
    inb = p.robot.open(_payload(intruder.seal(Drive(1.0, 0.0)).data))
    assert inb.rejection is Rejection.BAD_MAC and inb.message is None
    assert inb.unverified == Drive(1.0, 0.0)  # readable, but not accepted
    good = _payload(p.op.seal(Drive(1.0, 0.0)).data)
    forged = good[:-1] + bytes([good[-1] ^ 1])
    assert p.robot.open(forged).rejection is Rejection.BAD_MAC
    bare = p.op.seal(Goto(WirePose(1, 2, 3)), authenticate=False)
    assert p.robot.open(_payload(bare.data)).rejection is Rejection.UNAUTHENTICATED
    # The untampered frame is still good: rejections do not move the floor.
    assert p.robot.open(good).message == Drive(1.0, 0.0)


def test_replayed_and_old_counters_are_rejected_but_hello_is_exempt() -> None:
    p = paired()
    first = _payload(p.op.seal(Drive(0.1, 0.0)).data)
    second = _payload(p.op.seal(Drive(0.2, 0.0)).data)
    assert p.robot.open(second).message == Drive(0.2, 0.0)
    old = p.robot.open(first)  # older than one accepted: a reordered or recorded frame
    assert old.rejection is Rejection.REPLAYED and "not above" in old.detail
    assert p.robot.open(second).rejection is Rejection.REPLAYED
    hello = _payload(p.op.seal(p.op.hello()).data)
    assert isinstance(p.robot.open(hello).message, Hello)
    assert isinstance(p.robot.open(hello).message, Hello)  # answered again, commands nothing


def test_a_restarted_tool_continues_above_the_floor_it_learns() -> None:
    robot = LinkCodec(KEY, Role.ROBOT)
    fast = paired().op
    # A tool whose clock ran far ahead numbered its frames high...
    fast._sent = time.time_ns() + 10**15
    fast._session = robot.session
    assert robot.open(_payload(fast.seal(Stop()).data)).message == Stop()
    # ...so a fresh tool's time-based counter would be old; the handshake lifts it.
    tool = LinkCodec(KEY, Role.OPERATOR)
    hello = tool.hello()
    robot.open(_payload(tool.seal(hello).data))
    assert robot.session is not None
    tool.open(_payload(robot.seal(HelloReply(hello.nonce, HelloResult.OK, 2, robot.session,
                                             robot.floor)).data))
    assert robot.open(_payload(tool.seal(Reset()).data)).message == Reset()


def test_frames_from_before_a_daemon_restart_fail_in_the_new_session() -> None:
    p = paired()
    recorded = _payload(p.op.seal(Drive(0.5, 0.0)).data)
    restarted = LinkCodec(KEY, Role.ROBOT)  # a new daemon: a new session, floor 0
    assert restarted.open(recorded).rejection is Rejection.BAD_MAC


def test_a_recorded_hello_reply_does_not_answer_a_new_hello() -> None:
    p = paired()
    tool = LinkCodec(KEY, Role.OPERATOR)
    old_hello = tool.hello()
    assert p.robot.session is not None
    recorded = _payload(p.robot.seal(HelloReply(old_hello.nonce, HelloResult.OK, 2,
                                                p.robot.session, 0)).data)
    tool.hello()  # a new HELLO: new nonce
    inb = tool.open(recorded)
    assert inb.rejection is Rejection.REPLAYED and tool.session is None


def test_estop_is_honoured_without_a_tag_with_a_bad_tag_and_replayed() -> None:
    p = paired()
    bare = p.op.seal(Estop(), authenticate=False)
    inb = p.robot.open(_payload(bare.data))
    assert inb.message == Estop() and not inb.authenticated
    stranger = LinkCodec(b"other", Role.OPERATOR)
    stranger._session = bytes(8)
    inb = p.robot.open(_payload(stranger.seal(Estop()).data))
    assert inb.message == Estop() and not inb.authenticated
    signed = _payload(p.op.seal(Estop()).data)
    assert p.robot.open(signed).fresh
    again = p.robot.open(signed)
    assert again.message == Estop() and again.authenticated and not again.fresh
    # A tool without any key can send it (and only it).
    keyless = LinkCodec(None, Role.OPERATOR)
    assert p.robot.open(_payload(keyless.seal(Estop(), authenticate=False).data)).message \
        == Estop()
    with pytest.raises(ValueError, match="no operator key"):
        keyless.seal(Stop())


def test_messages_only_travel_their_own_way() -> None:
    p = paired()
    reflected = _payload(p.robot.seal(Ack(5, MsgType.DRIVE)).data)
    assert p.robot.open(reflected).rejection is Rejection.UNKNOWN_TYPE
    assert p.op.open(_payload(p.op.seal(Stop()).data)).rejection is Rejection.UNKNOWN_TYPE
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


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_produce_an_accepted_message(data: bytes) -> None:
    p = paired()
    dec = FrameDecoder(MAX_PAYLOAD)
    for payload in dec.feed(data + b"\x00"):
        inb = p.robot.open(payload)
        # A CRC-valid, well-formed ESTOP by chance is 2^-32 likely: not in 300 examples.
        assert inb.message is None


@settings(max_examples=200, deadline=None)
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
    got = p.op.open(_payload(out.data)).message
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


# --------------------------------------------------------------- the fake daemon


class FakeClock:
    def now(self) -> float:
        return time.monotonic()


class FakeDrive:
    def health(self) -> DriveHealth:
        return DriveHealth((ControllerStatus("left", True, None, 0.0),), None, False)


class FakeDaemon:
    """Records calls; refuses what the real daemon refuses in FAULT and ESTOP."""

    def __init__(self) -> None:
        self._state = Mode.IDLE
        self._history: list[Transition] = []
        self.estimate = Pose(1.0, 2.0, math.pi / 2)
        self.goal: Pose | None = None
        self.plan: Any = None
        self.fault_reason: str | None = None
        self.reset_refusal: str | None = None
        self.manual_timeout = 0.3
        self.speed = Twist(0.0, 0.0)
        self.last_setpoint: WheelSetpoint | None = None
        self.last_feedback = None
        self.drive = FakeDrive()
        self.clock = FakeClock()
        self.calls: list[tuple[str, Any]] = []
        self.reset_ok = True

    @property
    def state(self) -> Mode:
        return self._state

    @property
    def state_reason(self) -> str:
        return self._history[-1].reason if self._history else "start"

    @property
    def transitions(self) -> tuple[Transition, ...]:
        return tuple(self._history)

    def to(self, mode: Mode, reason: str) -> None:
        self._history.append(Transition(self.clock.now(), self._state, mode, reason))
        self._state = mode

    def _refuse_if_stopped(self, target: Mode) -> None:
        if self._state in (Mode.FAULT, Mode.ESTOP):
            raise TransitionError(self._state, target, "refused by the fake")

    def request_goal(self, goal: Pose) -> None:
        self._refuse_if_stopped(Mode.PLANNING)
        self.calls.append(("goal", goal))
        self.goal = goal

    def manual(self, twist: Twist) -> None:
        self._refuse_if_stopped(Mode.MANUAL)
        self.calls.append(("manual", twist))
        if self._state is not Mode.MANUAL:
            self.to(Mode.MANUAL, "teleoperation command")

    def estop(self, reason: str = "emergency stop requested") -> None:
        self.calls.append(("estop", reason))
        self.fault_reason = reason
        if self._state is not Mode.ESTOP:
            self.to(Mode.ESTOP, reason)

    async def reset(self) -> bool:
        self.calls.append(("reset", None))
        if self._state not in (Mode.FAULT, Mode.ESTOP):
            return True
        if not self.reset_ok:
            self.reset_refusal = "left: motor stalled"
            return False
        self.fault_reason = None
        self.to(Mode.IDLE, "reset")
        return True


def test_the_real_daemon_is_what_the_link_expects() -> None:
    from planner.config import RobotConfig
    from planner.world import World
    from sim_hal.clock import RealClock
    from sim_hal.inproc import SimRunner
    from sim_hal.robot import SimRobot
    from yamabico.daemon import Daemon

    world = World.from_polygons([(0.0, 0.0), (6.0, 0.0), (6.0, 3.0), (0.0, 3.0)])
    start = Pose(2.0, 1.5, 0.5)
    runner = SimRunner(SimRobot(world, start), RealClock())

    def no_plan(s: Pose, g: Pose) -> Any:
        raise AssertionError("not planning here")

    daemon = Daemon(RobotConfig(), world, no_plan, runner.drive(), runner.sonars(),
                    runner.clock, start=start, manual_timeout=0.3)
    typed: DaemonLike = daemon  # checked by mypy
    st_ = status_of(typed, link={"acks": 0})
    assert st_.mode == "idle" and st_.pose == WirePose.from_pose(start)
    assert (st_.v, st_.omega, st_.wheels, st_.wheels_measured) == (0.0, 0.0, (0.0, 0.0), None)
    assert st_.manual_timeout == 0.3 and st_.plan is None and st_.last_fault is None
    assert RobotStatus.from_json(st_.to_json()) == st_


# ------------------------------------------------------------- an in-memory port pair


class PipeEnd:
    """One end of an in-memory, pyserial-like cable (blocking reads with a timeout)."""

    def __init__(self, timeout: float = 0.05) -> None:
        self.peer: PipeEnd | None = None
        self._buf = bytearray()
        self._cond = threading.Condition()
        self._timeout = timeout
        self.closed = False
        self.cut = False  # drop what this end writes (a radio out of range)

    def _push(self, data: bytes) -> None:
        with self._cond:
            self._buf += data
            self._cond.notify_all()

    @property
    def in_waiting(self) -> int:
        with self._cond:
            return len(self._buf)

    def read(self, n: int = 1) -> bytes:
        with self._cond:
            if not self._buf and not self.closed:
                self._cond.wait(self._timeout)
            if self.closed:
                raise OSError("port closed")
            out = bytes(self._buf[:n])
            del self._buf[:n]
            return out

    def write(self, data: bytes) -> int:
        if self.closed:
            raise OSError("port closed")
        if not self.cut and self.peer is not None:
            self.peer._push(bytes(data))
        return len(data)

    def flush(self) -> None: ...

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


def cable() -> tuple[PipeEnd, PipeEnd]:
    a, b = PipeEnd(), PipeEnd()
    a.peer, b.peer = b, a
    return a, b


@dataclass
class Rig:
    link: OperatorLink
    daemon: FakeDaemon
    robot_end: PipeEnd
    tool_end: PipeEnd
    client: OperatorClient


async def until(cond: Callable[[], bool], what: str) -> None:
    t_end = time.monotonic() + WAIT
    while not cond():
        assert time.monotonic() < t_end, f"timed out waiting for {what}"
        await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def rig(key: bytes = KEY, **kw: Any) -> AsyncIterator[Rig]:
    robot_end, tool_end = cable()
    d = FakeDaemon()
    link = OperatorLink("mem://", d, KEY, opener=lambda url: robot_end, tick=0.01, **kw)
    task = asyncio.create_task(link.run())
    await until(lambda: link.connected, "the link to open")
    client = OperatorClient("mem://", key, opener=lambda url: tool_end)
    try:
        yield Rig(link, d, robot_end, tool_end, client)
    finally:
        client.close()
        link.stop()
        await asyncio.wait_for(task, WAIT)


async def ask(client: OperatorClient, req: Any, timeout: float = WAIT) -> Message | None:
    """Send ``req`` and wait for its answer (in a thread: the link runs in this loop)."""
    def go() -> Message | None:
        ref = client.send(req)
        return client.wait_for(ref, timeout)

    return await asyncio.to_thread(go)


# ------------------------------------------------------------------------ the link


@pytest.mark.asyncio
async def test_commands_reach_the_daemon_and_each_gets_an_ack_or_a_nack() -> None:
    async with rig() as r:
        hello = await asyncio.to_thread(r.client.handshake, WAIT)
        assert hello.result is HelloResult.OK and hello.version == 2
        d = r.daemon
        a = await ask(r.client, Drive(0.4, 0.5))
        assert isinstance(a, Ack) and a.ref_type is MsgType.DRIVE
        assert d.calls[-1] == ("manual", Twist(0.4, 0.2)) and d.state is Mode.MANUAL
        assert isinstance(await ask(r.client, Stop()), Ack)
        assert d.calls[-1] == ("manual", Twist(0.0, 0.0))
        st_ = await ask(r.client, StatusRequest())
        assert isinstance(st_, StatusReply) and st_.status.mode == "manual"
        assert st_.status.pose == WirePose(1.0, 2.0, 90.0)
        assert st_.status.link["accepted"] == 3
        e = await ask(r.client, Estop())
        assert isinstance(e, Ack) and d.state is Mode.ESTOP
        n = await ask(r.client, Drive(0.1, 0.0))
        assert isinstance(n, Nack) and "ESTOP -> MANUAL refused" in n.reason
        n2 = await ask(r.client, Goto(WirePose(3, 4, 0)))
        assert isinstance(n2, Nack) and "PLANNING refused" in n2.reason
        assert isinstance(await ask(r.client, Stop()), Ack)  # the wheels are at zero anyway
        d.reset_ok = False
        n3 = await ask(r.client, Reset())
        assert isinstance(n3, Nack) and n3.reason == "left: motor stalled"
        d.reset_ok = True
        assert isinstance(await ask(r.client, Reset()), Ack) and d.state is Mode.IDLE
        st2 = await ask(r.client, StatusRequest())
        assert isinstance(st2, StatusReply)
        lf = st2.status.last_fault
        assert lf is not None and lf.mode == "estop" and "operator link" in lf.reason
        s = r.link.stats()
        assert (s.refused, s.nacks, s.bad_mac, s.replayed) == (3, 3, 0, 0)
        q = r.client.quality()
        assert q.sent == q.answered == 10 and q.nacks == 3 and q.rtt is not None


@pytest.mark.asyncio
async def test_a_goal_failed_before_its_ack_is_sent_is_still_reported_failed() -> None:
    # The daemon may take the goal, and fail it, while the link is still sending the ACK:
    # the outcome is "failed" (with the planner's reason), not "interrupted".
    async with rig() as r:
        await asyncio.to_thread(r.client.handshake, WAIT)
        d = r.daemon
        take = d.request_goal

        def take_and_fail(goal: Pose) -> None:
            take(goal)
            d.to(Mode.PLANNING, "goal")
            d.to(Mode.IDLE, "no path: start too close to a wall")

        d.request_goal = take_and_fail  # type: ignore[method-assign]
        ref = await asyncio.to_thread(r.client.send, Goto(WirePose(3, 4, 90)))
        res = await asyncio.to_thread(r.client.wait_for, ref, WAIT, (GoalResult,))
        assert isinstance(res, GoalResult) and res.outcome is GoalOutcome.FAILED, res
        assert "start too close to a wall" in res.reason


@pytest.mark.asyncio
async def test_goto_outcomes_come_back_as_goal_results() -> None:
    async with rig() as r:
        await asyncio.to_thread(r.client.handshake, WAIT)
        d = r.daemon

        def outcome(ref: int) -> Message | None:
            return r.client.wait_for(ref, WAIT, kinds=(GoalResult,))

        ref = await asyncio.to_thread(r.client.send, Goto(WirePose(3, 4, 90)))
        await until(lambda: bool(d.calls) and d.calls[-1][0] == "goal", "the goal")
        d.to(Mode.PLANNING, "goal")
        d.to(Mode.IDLE, "no path: the goal is inside an obstacle")
        res = await asyncio.to_thread(outcome, ref)
        assert isinstance(res, GoalResult) and res.outcome is GoalOutcome.FAILED
        assert "no path: the goal is inside an obstacle" in res.reason
        st_ = await ask(r.client, StatusRequest())
        assert isinstance(st_, StatusReply) and st_.status.plan is not None
        assert st_.status.plan.outcome == "failed" and "no path" in st_.status.plan.reason
        # Planned, then arrived.
        ref = await asyncio.to_thread(r.client.send, Goto(WirePose(5, 4, 0)))
        await until(lambda: d.goal == Pose(5, 4, 0), "the second goal")
        d.to(Mode.PLANNING, "goal")
        d.to(Mode.FOLLOWING, "plan of 3.00 m, 9.0 s")
        res = await asyncio.to_thread(outcome, ref)
        assert isinstance(res, GoalResult) and res.outcome is GoalOutcome.PLANNED
        d.to(Mode.ARRIVED, "reference ended")
        res = await asyncio.to_thread(outcome, ref)
        assert isinstance(res, GoalResult) and res.outcome is GoalOutcome.ARRIVED
        # A newer goal supersedes one still planning.
        ref1 = await asyncio.to_thread(r.client.send, Goto(WirePose(1, 1, 0)))
        await until(lambda: d.goal == Pose(1, 1, 0), "the third goal")
        d.to(Mode.PLANNING, "goal")
        ref2 = await asyncio.to_thread(r.client.send, Goto(WirePose(2, 1, 0)))
        res = await asyncio.to_thread(outcome, ref1)
        assert isinstance(res, GoalResult) and res.outcome is GoalOutcome.SUPERSEDED
        d.to(Mode.MANUAL, "teleoperation command")
        res = await asyncio.to_thread(outcome, ref2)
        assert isinstance(res, GoalResult) and res.outcome is GoalOutcome.INTERRUPTED


@pytest.mark.asyncio
async def test_telemetry_streams_while_subscribed() -> None:
    async with rig() as r:
        await asyncio.to_thread(r.client.handshake, WAIT)
        r.daemon.last_setpoint = WheelSetpoint(0.1, 0.3)
        r.daemon.speed = Twist(0.2, 0.6)
        assert isinstance(await ask(r.client, Subscribe(50.0)), Ack)
        samples: list[TelemetrySample] = []

        def collect(n: int) -> None:
            t_end = time.monotonic() + WAIT
            while len(samples) < n and time.monotonic() < t_end:
                samples.extend(m for m in r.client.poll() if isinstance(m, TelemetrySample))
                time.sleep(0.01)

        await asyncio.to_thread(collect, 5)
        assert len(samples) >= 5
        s = samples[-1]
        assert (s.mode, s.left, s.right, s.v, s.omega) == ("idle", 0.1, 0.3, 0.2, 0.6)
        assert s.pose == WirePose(1.0, 2.0, 90.0)
        assert isinstance(await ask(r.client, Unsubscribe()), Ack)
        n = r.link.stats().telemetry
        await asyncio.sleep(0.2)
        assert r.link.stats().telemetry == n


@pytest.mark.asyncio
async def test_rejected_frames_are_counted_and_change_nothing() -> None:
    async with rig() as r:
        await asyncio.to_thread(r.client.handshake, WAIT)
        d = r.daemon
        a = await ask(r.client, Drive(0.2, 0.0))
        assert isinstance(a, Ack)
        calls = list(d.calls)
        # A replay of the last frame, a forged one, an unauthenticated one, noise.
        replay = r.client.codec.seal(Drive(0.3, 0.0))
        r.tool_end.write(replay.data)
        await until(lambda: len(d.calls) == len(calls) + 1, "the original")
        calls = list(d.calls)
        r.tool_end.write(replay.data)
        # A tampered tag inside a frame with a good CRC: only the MAC can catch it.
        forged = bytearray(_payload(r.client.codec.seal(Drive(0.9, 0.0)).data))
        forged[-3] ^= 0x10
        r.tool_end.write(encode_frame(bytes(forged)))
        bad = LinkCodec(b"wrong", Role.OPERATOR)
        bad._session = r.link.codec.session
        r.tool_end.write(bad.seal(Goto(WirePose(0, 0, 0))).data)
        r.tool_end.write(r.client.codec.seal(Reset(), authenticate=False).data)
        rng = random.Random(7)
        r.tool_end.write(bytes(rng.randrange(256) for _ in range(2000)) + b"\x00")
        r.tool_end.write(encode_frame(bytes([1, 2, 0]) + bytes(8)))  # protocol 1
        r.tool_end.write(encode_frame(bytes([2, 0x7E, 0]) + bytes(8)))  # unknown type
        await until(lambda: r.link.stats().unknown_type == 1, "the frames")
        s = r.link.stats()
        assert s.replayed == 1 and s.unauthenticated == 1 and s.bad_version == 1
        assert s.bad_mac == 2 and s.corrupted >= 1
        assert d.calls == calls
        # Still in step: the next good request is served.
        assert isinstance(await ask(r.client, StatusRequest()), StatusReply)


@pytest.mark.asyncio
async def test_nacks_for_rejected_frames_are_rate_limited() -> None:
    async with rig(nack_rate=5.0) as r:
        await asyncio.to_thread(r.client.handshake, WAIT)
        bare = b"".join(r.client.codec.seal(Stop(), authenticate=False).data
                        for _ in range(50))
        r.tool_end.write(bare)
        await until(lambda: r.link.stats().unauthenticated == 50, "the rejections")
        assert r.link.stats().nacks <= 6


@pytest.mark.asyncio
async def test_a_wrong_key_is_told_by_the_handshake() -> None:
    async with rig(key=b"wrong key") as r:
        with pytest.raises(TeleopError, match="wrong operator key"):
            await asyncio.to_thread(r.client.handshake, 1.0)
        assert r.link.stats().bad_mac >= 1 and r.daemon.calls == []


@pytest.mark.asyncio
async def test_an_unauthenticated_estop_is_honoured_and_acked() -> None:
    async with rig(key=b"wrong key") as r:
        d = r.daemon
        ref = await asyncio.to_thread(r.client.send, Estop(), authenticate=False)
        assert await asyncio.to_thread(r.client.wait_unverified_ack, ref, WAIT)
        assert d.state is Mode.ESTOP
        assert r.link.stats().estops_unauthenticated == 1


@pytest.mark.asyncio
async def test_a_lost_port_stops_a_teleoperated_robot_and_reconnects() -> None:
    ends: list[tuple[PipeEnd, PipeEnd]] = []

    def opener(url: str) -> PipeEnd:
        ends.append(cable())
        return ends[-1][0]

    d = FakeDaemon()
    link = OperatorLink("mem://", d, KEY, opener=opener, reconnect_min=0.02)
    task = asyncio.create_task(link.run())
    try:
        await until(lambda: link.connected, "the link")
        client = OperatorClient("mem://", KEY, opener=lambda url: ends[0][1])
        await asyncio.to_thread(client.handshake, WAIT)
        assert isinstance(await ask(client, Drive(0.3, 0.0)), Ack)
        ends[0][0].close()  # the device goes away
        await until(lambda: len(ends) == 2 and link.connected, "the reconnect")
        assert d.calls[-1] == ("manual", Twist(0.0, 0.0))
        assert link.stats().disconnects == 1
        client.close()
        # The session survives the reconnect: a tool greets again and goes on.
        client2 = OperatorClient("mem://", KEY, opener=lambda url: ends[1][1])
        await asyncio.to_thread(client2.handshake, WAIT)
        assert isinstance(await ask(client2, StatusRequest()), StatusReply)
        client2.close()
    finally:
        link.stop()
        await asyncio.wait_for(task, WAIT)


@pytest.mark.asyncio
async def test_opening_backs_off_exponentially_and_starts_over_after_success() -> None:
    fail = {"n": 5}
    ports: list[PipeEnd] = []

    def opener(url: str) -> PipeEnd:
        if fail["n"] > 0:
            fail["n"] -= 1
            raise OSError("no such device")
        ports.append(cable()[0])
        if len(ports) == 1:
            fail["n"] = 2  # once lost, the device takes two attempts to come back
        return ports[-1]

    link = OperatorLink("/dev/ttyFAKE", FakeDaemon(), KEY, opener=opener,
                        reconnect_min=0.1, reconnect_max=0.5)
    waits: list[float] = []

    async def wait(dt: float) -> None:
        waits.append(dt)
        await asyncio.sleep(0)

    link._wait = wait  # type: ignore[method-assign]
    task = asyncio.create_task(link.run())
    await until(lambda: len(ports) == 1, "the first open")
    ports[0].close()
    await until(lambda: len(ports) == 2, "the second open")
    link.stop()
    await asyncio.wait_for(task, WAIT)
    assert waits == pytest.approx([0.1, 0.2, 0.4, 0.5, 0.5, 0.1, 0.2, 0.4])
    s = link.stats()
    assert (s.open_failures, s.connections, s.disconnects) == (7, 2, 1)


def test_bad_urls_keys_and_arguments_are_refused_at_construction() -> None:
    d = FakeDaemon()
    with pytest.raises(ValueError, match="protocol"):
        OperatorLink("bogus://nowhere", d, KEY)
    with pytest.raises(ValueError, match="key"):
        OperatorLink("loop://", d, b"")
    with pytest.raises(ValueError, match="reconnect_max"):
        OperatorLink("loop://", d, KEY, reconnect_min=1.0, reconnect_max=0.5)


@pytest.mark.asyncio
async def test_a_pty_is_served_like_a_serial_device() -> None:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    d = FakeDaemon()
    link = OperatorLink(path, d, KEY, reconnect_min=0.02)
    task = asyncio.create_task(link.run())
    try:
        await until(lambda: link.connected, "the pty to open")
        os.write(master, LinkCodec(None, Role.OPERATOR).seal(Estop(), authenticate=False).data)
        await until(lambda: d.state is Mode.ESTOP, "the e-stop")
        os.set_blocking(master, False)
        buf = b""
        t_end = time.monotonic() + WAIT
        while b"\x00" not in buf:
            assert time.monotonic() < t_end
            await asyncio.sleep(0.01)
            with contextlib.suppress(BlockingIOError):
                buf += os.read(master, 4096)
        (payload,) = _frames(buf[:buf.index(b"\x00") + 1])
        assert payload[1] == MsgType.ACK
    finally:
        link.stop()
        await asyncio.wait_for(task, WAIT)
        os.close(master)
        os.close(slave)


def test_status_of_the_real_daemon_shape() -> None:
    d = FakeDaemon()
    d.to(Mode.FAULT, "left: no heartbeat")
    d.fault_reason = "left: no heartbeat"
    st_ = status_of(d, link={"acks": 1})
    assert st_.mode == "fault" and st_.fault == "left: no heartbeat"
    assert st_.last_fault is not None and st_.last_fault.reason == "left: no heartbeat"
    assert st_.link == {"acks": 1} and st_.plan is None
    assert RobotStatus.from_json(st_.to_json()) == st_


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(statuses)
def test_status_json_round_trips(s: RobotStatus) -> None:
    assert RobotStatus.from_json(s.to_json()) == RobotStatus.from_json(
        RobotStatus.from_json(s.to_json()).to_json())
