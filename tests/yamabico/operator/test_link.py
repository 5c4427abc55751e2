"""The operator link's server: a fake daemon served over an in-memory port pair.

The other end of the pair is the tool's own :class:`tools.cmd_teleop.OperatorClient`.
Waits have generous limits and only guard against hangs: nothing asserts how fast.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import random
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

import pytest

from hal.framing import encode_frame
from hal.types import WheelSetpoint
from planner.geometry import Pose
from tests.yamabico.operator.support import KEY, WAIT, FakeDaemon, frames_of, payload_of
from tools.cli.cmd_teleop import OperatorClient, TeleopError
from yamabico.operator.codec import LinkCodec, Role
from yamabico.operator.link import OperatorLink
from yamabico.operator.messages import (
    Ack,
    Drive,
    Estop,
    GoalOutcome,
    GoalResult,
    Goto,
    HelloResult,
    Message,
    MsgType,
    Nack,
    Reset,
    StatusReply,
    StatusRequest,
    Stop,
    Subscribe,
    TelemetrySample,
    Unsubscribe,
    WirePose,
)
from yamabico.states import Mode
from yamabico.tracking import Twist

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
        forged = bytearray(payload_of(r.client.codec.seal(Drive(0.9, 0.0)).data))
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
        (payload,) = frames_of(buf[:buf.index(b"\x00") + 1])
        assert payload[1] == MsgType.ACK
    finally:
        link.stop()
        await asyncio.wait_for(task, WAIT)
        os.close(master)
        os.close(slave)

