"""The operator link's server: the protocol served on a serial port for a daemon.

:class:`OperatorLink` opens a :func:`serial.serial_for_url` URL (reopening it with back-off
when it fails), opens every frame with its :class:`~yamabico.operator.codec.LinkCodec`,
carries out the accepted requests on the daemon, answers each with an ACK or a NACK,
streams telemetry to a subscriber and reports what became of each GOTO
(:mod:`yamabico.operator`: the protocol, "Manual commands are a keep-alive", "Threads and
clocks").
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from yamabico.errors import YamabicoError
from yamabico.operator.codec import Inbound, LinkCodec, Rejection, Role
from yamabico.operator.intake import FrameIntake, IntakeBatch
from yamabico.operator.messages import (
    MAX_PAYLOAD,
    PROTOCOL_VERSION,
    SESSION_SIZE,
    Ack,
    Drive,
    Estop,
    GoalOutcome,
    GoalResult,
    Goto,
    Hello,
    HelloReply,
    HelloResult,
    Message,
    MsgType,
    Nack,
    PlanSummary,
    Reset,
    RobotMessage,
    RobotStatus,
    StatusReply,
    StatusRequest,
    Stop,
    Subscribe,
    TelemetrySample,
    Unsubscribe,
    WirePose,
)
from yamabico.operator.status import DaemonLike, status_of
from yamabico.states import Mode, Transition
from yamabico.telemetry import OperatorEvent
from yamabico.tracking import Twist

__all__ = ["LinkStats", "OperatorLink", "PortOpener"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of an :class:`OperatorLink`.

    Parameters
    ----------
    connections, open_failures, disconnects
        Times the port was opened, failed to open, failed while open.
    frames
        Frames checked with a good CRC.
    corrupted, dropped
        Frames that failed COBS/CRC; overlong or cut-short frames (:mod:`hal.framing`).
    shed
        Frames skipped unchecked because rejected traffic used up the checking budget
        (:mod:`yamabico.operator.intake`; ESTOPs among them are still found).
    bad_version, malformed, unknown_type, bad_mac, unauthenticated, replayed
        Frames rejected (:class:`Rejection`).
    accepted
        Requests accepted (authenticated, fresh, well-formed; ESTOPs whatever their tag).
    refused
        Accepted requests the daemon refused (NACKed with its reason).
    estops_unauthenticated
        ESTOPs honoured without a good tag or with an old counter.
    hellos
        Handshakes answered.
    acks, nacks, status_replies, telemetry, goal_results
        Messages handed to the port.
    connected
        Whether the port is open now.
    """

    connections: int = 0
    open_failures: int = 0
    disconnects: int = 0
    frames: int = 0
    corrupted: int = 0
    dropped: int = 0
    shed: int = 0
    bad_version: int = 0
    malformed: int = 0
    unknown_type: int = 0
    bad_mac: int = 0
    unauthenticated: int = 0
    replayed: int = 0
    accepted: int = 0
    refused: int = 0
    estops_unauthenticated: int = 0
    hellos: int = 0
    acks: int = 0
    nacks: int = 0
    status_replies: int = 0
    telemetry: int = 0
    goal_results: int = 0
    connected: bool = False

    def to_json(self) -> dict[str, int]:
        """The counters (not ``connected``) by name."""
        return {k: int(getattr(self, k)) for k in self.__dataclass_fields__
                if k != "connected"}


#: Frames checked per batch at most when the link is served from the event loop's thread.
BATCH_FRAMES = 16

_COUNTERS = tuple(k for k in LinkStats.__dataclass_fields__
                  if k not in ("frames", "corrupted", "dropped", "shed", "connected"))


class _LinkLostError(Exception):
    """The open port failed."""


PortOpener = Callable[[str], Any]
"""Opens a URL and returns a pyserial-like port (``read``, ``write``, ``in_waiting``...)."""


def _serial_module() -> Any:
    """pyserial, imported when a link is made (the ``serial`` extra), not with this module."""
    try:
        import serial
    except ImportError as exc:
        raise ImportError(
            "the operator link needs pyserial: install the project's 'serial' extra"
        ) from exc
    return serial



@dataclass
class _GoalWatch:
    """A GOTO whose outcome is still to be reported."""

    ref: int
    goal: WirePose
    mark: Transition | None  # the last transition before the request
    phase: str = "requested"  # -> "planning" -> "following"


class OperatorLink:
    """Serves the operator protocol on a pyserial URL for a daemon.

    Run it next to the daemon in the same event loop::

        link = OperatorLink(url, daemon, key)
        await asyncio.gather(daemon.run(), link.run())

    Parameters
    ----------
    url
        A :func:`serial.serial_for_url` URL; an unknown scheme raises ``ValueError`` here.
    daemon
        The daemon to command.
    key
        The pre-shared key (:func:`load_key`); must not be empty.
    baudrate
        Line speed for real serial ports [baud].
    read_timeout
        Longest a blocking read waits before the reader thread checks for :meth:`stop`
        [s]: bounds how long :meth:`stop` takes (ports without a file descriptor only; the
        others are read from the event loop without blocking).
    write_timeout
        Longest a write may block [s]; a write that takes longer counts as a lost link.
    reconnect_min, reconnect_max
        First and longest wait before reopening the port [s]: ``reconnect_min`` after a
        loss or a first failed open, doubling after each further failed attempt up to
        ``reconnect_max``; a successful open starts the sequence over.
    tick
        Period of the link's own work: goal outcomes, telemetry [s].
    nack_rate
        Most NACKs per second sent for rejected frames (refusals of accepted requests are
        always answered).
    check_rate, check_burst
        The checking budget (:class:`~yamabico.operator.intake.FrameIntake`): frames
        checked per second [1/s] and at once; accepted frames give theirs back, so only
        rejected traffic is limited, and frames beyond it are shed (ESTOP still found).
    shed_pause
        How long the reader thread rests after a read that had to shed [s]: a flood
        cannot keep a core busy reading, and the port's buffer holds what comes meanwhile.
    session
        The session id (random by default; tests fix it).
    opener
        Opens the port (default: :func:`serial.serial_for_url` with the options above);
        tests inject fakes.
    """

    def __init__(
        self,
        url: str,
        daemon: DaemonLike,
        key: bytes,
        *,
        baudrate: int = 115200,
        read_timeout: float = 0.1,
        write_timeout: float = 1.0,
        reconnect_min: float = 0.1,
        reconnect_max: float = 5.0,
        tick: float = 0.02,
        nack_rate: float = 20.0,
        check_rate: float = 500.0,
        check_burst: float = 200.0,
        shed_pause: float = 0.002,
        session: bytes | None = None,
        opener: PortOpener | None = None,
    ) -> None:
        for name, value in (("read_timeout", read_timeout), ("write_timeout", write_timeout),
                            ("reconnect_min", reconnect_min),
                            ("reconnect_max", reconnect_max), ("tick", tick),
                            ("nack_rate", nack_rate), ("check_rate", check_rate),
                            ("shed_pause", shed_pause)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"OperatorLink {name} must be a positive number, got {value!r}")
        if reconnect_max < reconnect_min:
            raise ValueError("OperatorLink reconnect_max must be >= reconnect_min")
        if not key:
            raise ValueError("OperatorLink needs a non-empty key")
        if opener is None:
            # Resolve the URL now, without opening: a typo in the scheme is a start-up
            # error, not a reconnect loop.
            _serial_module().serial_for_url(url, do_not_open=True)
        self.url = url
        self.daemon = daemon
        self.codec = LinkCodec(bytes(key), Role.ROBOT, session=session)
        self.baudrate = int(baudrate)
        self.read_timeout = float(read_timeout)
        self.write_timeout = float(write_timeout)
        self.reconnect_min = float(reconnect_min)
        self.reconnect_max = float(reconnect_max)
        self.tick = float(tick)
        self.nack_rate = float(nack_rate)
        self._opener = opener if opener is not None else self._open_serial
        self._stopping = asyncio.Event()
        self._stop_requested = False
        self._counts: dict[str, int] = dict.fromkeys(_COUNTERS, 0)
        self._intake = FrameIntake(MAX_PAYLOAD, check_rate=check_rate,
                                   check_burst=check_burst)
        self.shed_pause = float(shed_pause)
        self._port: Any = None
        self._write_lock = asyncio.Lock()
        self._telemetry_period: float | None = None
        self._telemetry_due = 0.0
        self._watch: _GoalWatch | None = None
        self._plan: PlanSummary | None = None
        self._nack_tokens = self.nack_rate
        self._nack_time = time.monotonic()
        self.last_error: str | None = None
        #: Called with every request carried out and its answer (recorders).
        self.on_event: list[Callable[[OperatorEvent], None]] = []

    # ------------------------------------------------------------------ public API

    def stats(self) -> LinkStats:
        """The counters so far."""
        fc = self._intake.counters
        return LinkStats(**self._counts, frames=fc.frames, corrupted=fc.corrupted,
                         dropped=fc.dropped, shed=fc.shed, connected=self._port is not None)

    @property
    def connected(self) -> bool:
        """Whether the port is open."""
        return self._port is not None

    @property
    def plan_summary(self) -> PlanSummary | None:
        """The latest goal that came over the link and what became of it."""
        return self._plan

    def stop(self) -> None:
        """Make :meth:`run` close the port and return (within about ``read_timeout``).

        Call it from the event loop's thread (e.g. a signal handler installed with
        ``loop.add_signal_handler``), like every other method.
        """
        self._stop_requested = True
        self._stopping.set()
        port = self._port
        if port is not None:
            # Real serial ports can abort a blocking read; sockets just time out.
            with contextlib.suppress(Exception):
                port.cancel_read()

    async def run(self) -> None:
        """Open the port and serve the protocol until :meth:`stop`.

        Reopens the port with back-off whenever it cannot be opened or fails.
        """
        reader = concurrent.futures.ThreadPoolExecutor(1, "yamabico-operator-read")
        writer = concurrent.futures.ThreadPoolExecutor(1, "yamabico-operator-write")
        loop = asyncio.get_running_loop()
        backoff = self.reconnect_min
        try:
            while not self._stop_requested:
                try:
                    port = await loop.run_in_executor(writer, self._opener, self.url)
                except Exception as exc:
                    self._counts["open_failures"] += 1
                    self._note_error(f"cannot open {self.url}: {exc}")
                    await self._wait(backoff)
                    backoff = min(2.0 * backoff, self.reconnect_max)
                    continue
                backoff = self.reconnect_min
                self._counts["connections"] += 1
                self._port = port
                self._intake.reset()
                self._telemetry_period = None
                self.last_error = None
                _log.info("operator link open on %s", self.url)
                try:
                    await self._serve(port, reader, writer)
                except _LinkLostError as exc:
                    self._counts["disconnects"] += 1
                    self._note_error(f"operator link on {self.url} lost: {exc}")
                finally:
                    self._port = None
                    await loop.run_in_executor(writer, _close_quietly, port)
                    self._link_lost()
                if not self._stop_requested:
                    await self._wait(backoff)
                    backoff = min(2.0 * backoff, self.reconnect_max)
        finally:
            self._port = None
            # Ready for another run().
            self._stop_requested = False
            self._stopping.clear()
            reader.shutdown(wait=False, cancel_futures=True)
            writer.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ internals

    def _open_serial(self, url: str) -> Any:
        return _serial_module().serial_for_url(
            url, baudrate=self.baudrate, timeout=self.read_timeout,
            write_timeout=self.write_timeout,
        )

    def _note_error(self, text: str) -> None:
        # One log line per change of cause: a robot without its radio retries for hours.
        if text != self.last_error:
            _log.warning("%s", text)
        self.last_error = text

    async def _wait(self, dt: float) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._stopping.wait(), dt)

    def _link_lost(self) -> None:
        """A lost link stops a teleoperated robot now (the timeout would, later)."""
        d = self.daemon
        if d.state is not Mode.MANUAL:
            return
        try:
            d.manual(Twist(0.0, 0.0))
        except Exception as exc:
            _log.error("could not stop the teleoperated robot: %s", exc)
        else:
            _log.warning("operator link closed in MANUAL: commanded zero")

    def _read_chunk(self, port: Any) -> bytes:
        """Block until some bytes arrive or ``read_timeout`` passes (worker thread)."""
        try:
            data = bytes(port.read(1))
            if data:
                more = int(port.in_waiting)
                while more and len(data) < 65536:
                    data += bytes(port.read(more))
                    more = int(port.in_waiting)
        except Exception as exc:
            raise _LinkLostError(str(exc) or type(exc).__name__) from exc
        return data

    def _read_batch(self, port: Any) -> list[Inbound]:
        """Read, cut and check what arrived, within the budget (worker thread).

        The frames checked, in the order they came, then any ESTOP found among those
        shed. Accepted frames give their token back.
        """
        data = self._read_chunk(port)
        if not data:
            return []
        batch = self._intake.feed(data, time.monotonic())
        out = self._check(batch)
        if batch.shed:
            # Flooded: rest, and let the port's buffer fill meanwhile.
            time.sleep(self.shed_pause)
        return out

    def _check(self, batch: IntakeBatch) -> list[Inbound]:
        """Open the frames of a batch; accepted ones give their token back.

        An ESTOP found among the frames not checked took no token, so gives none back.
        """
        out: list[Inbound] = []
        for payload in batch.payloads:
            inb = self.codec.open(payload)
            if inb.rejection is None:
                self._intake.refund()
            out.append(inb)
        out.extend(self.codec.open(payload) for payload in batch.estops)
        return out

    def _read_now(self, port: Any) -> bytes:
        """What the port holds now, up to 64 KiB, without blocking (the event loop's thread).

        The port was found readable: nothing to read then means a device that went away.
        """
        out = bytearray()
        try:
            more = int(port.in_waiting)
            if not more:
                data = bytes(port.read(1))  # a non-blocking read: b"" or an error
                if not data:
                    raise _LinkLostError("the port was readable but gave no data")
                out += data
                more = int(port.in_waiting)
            while more and len(out) < 65536:
                out += bytes(port.read(min(more, 65536 - len(out))))
                more = int(port.in_waiting)
        except _LinkLostError:
            raise
        except Exception as exc:
            raise _LinkLostError(str(exc) or type(exc).__name__) from exc
        return bytes(out)

    def _write_blocking(self, port: Any, data: bytes) -> None:
        try:
            port.write(data)
            port.flush()
        except Exception as exc:
            raise _LinkLostError(f"write failed: {exc}") from exc

    async def _send(self, port: Any, writer: concurrent.futures.Executor,
                    msg: RobotMessage) -> None:
        try:
            out = self.codec.seal(msg)
        except ValueError as exc:  # a message too long for a frame: a bug, not a lost link
            _log.error("cannot send %s: %s", msg.TYPE.name, exc)
            return
        loop = asyncio.get_running_loop()
        async with self._write_lock:
            await loop.run_in_executor(writer, self._write_blocking, port, out.data)
        name = {Ack: "acks", Nack: "nacks", StatusReply: "status_replies",
                TelemetrySample: "telemetry", GoalResult: "goal_results"}.get(type(msg))
        if name is not None:
            # Counted as handed to the port: a failed write loses the link anyway.
            self._counts[name] += 1

    async def _serve(self, port: Any, reader: concurrent.futures.Executor,
                     writer: concurrent.futures.Executor) -> None:
        fd = _file_descriptor(port)
        if fd is not None:
            await self._serve_fd(port, fd, writer)
            return
        loop = asyncio.get_running_loop()
        ticker = loop.create_task(self._ticker(port, writer))
        pending: asyncio.Future[list[Inbound]] | None = None
        try:
            while not self._stop_requested:
                pending = loop.run_in_executor(reader, self._read_batch, port)
                # Wait for bytes, or for the ticker to find the port dead.
                waits: set[asyncio.Future[Any]] = {pending, ticker}
                await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
                if ticker.done():
                    pending_done, pending = pending, None
                    await _drain(pending_done)
                    ticker.result()  # raises _LinkLostError
                    raise _LinkLostError("the link's ticker ended")
                inbounds, pending = pending.result(), None
                for inb in inbounds:
                    await self._handle(port, writer, inb)
        finally:
            ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError, _LinkLostError):
                await ticker
            if pending is not None:
                # The reader thread returns within read_timeout; close only after it did.
                await _drain(pending)

    async def _serve_fd(self, port: Any, fd: int,
                        writer: concurrent.futures.Executor) -> None:
        """Serve a port with a file descriptor from the event loop's own thread.

        No reader thread, so no other thread holds the interpreter's lock while the
        control loop wants it: the loop is told when the port is readable, reads what is
        there without blocking, and checks at most :data:`BATCH_FRAMES` frames before it
        yields (the rest of what the budget pays for follows in the next batch).
        """
        loop = asyncio.get_running_loop()
        port.timeout = 0  # reads return what is there; writes keep their own timeout
        ticker = loop.create_task(self._ticker(port, writer))
        stopping = loop.create_task(self._stopping.wait())
        try:
            while not self._stop_requested:
                data = b""
                if not self._intake.has_backlog:
                    ready: asyncio.Future[None] = loop.create_future()

                    def readable(fut: asyncio.Future[None] = ready) -> None:
                        if not fut.done():
                            fut.set_result(None)

                    loop.add_reader(fd, readable)
                    waits: set[asyncio.Future[Any]] = {ready, ticker, stopping}
                    try:
                        await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
                    finally:
                        loop.remove_reader(fd)
                    if ticker.done():
                        ticker.result()  # raises _LinkLostError
                        raise _LinkLostError("the link's ticker ended")
                    if not ready.done():
                        continue  # stopping
                    data = self._read_now(port)
                batch = self._intake.feed(data, time.monotonic(), BATCH_FRAMES)
                for inb in self._check(batch):
                    await self._handle(port, writer, inb)
                if batch.shed:
                    # Flooded: rest, and let the port's buffer fill meanwhile.
                    await self._wait(self.shed_pause)
                else:
                    await asyncio.sleep(0)  # one batch, then the others' turn
        finally:
            for task in (ticker, stopping):
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, _LinkLostError):
                    await task

    async def _ticker(self, port: Any, writer: concurrent.futures.Executor) -> None:
        while True:
            await asyncio.sleep(self.tick)
            for result in self._watch_goal():
                await self._send(port, writer, result)
            period = self._telemetry_period
            now = time.monotonic()
            if period is not None and now >= self._telemetry_due:
                # Stay on the rate's grid; after a stall, resume from now.
                self._telemetry_due = max(self._telemetry_due + period, now)
                try:
                    sample = self._sample()
                except Exception as exc:
                    _log.error("telemetry sample failed: %s", exc)
                    continue
                await self._send(port, writer, sample)

    def _sample(self) -> TelemetrySample:
        d = self.daemon
        sp = d.last_setpoint
        speed = d.speed
        return TelemetrySample(
            float(d.clock.now()), d.state.value, WirePose.from_pose(d.estimate),
            float(speed.v), float(speed.omega),
            0.0 if sp is None else float(sp.left), 0.0 if sp is None else float(sp.right))

    def _status(self) -> RobotStatus:
        return status_of(self.daemon, plan=self._plan, link=self.stats().to_json())

    # ------------------------------------------------------------------ goals

    def _start_watch(self, ref: int, goal: WirePose,
                     mark: Transition | None) -> list[GoalResult]:
        """Watch the goal of request ``ref`` from the transitions after ``mark``."""
        out: list[GoalResult] = []
        old = self._watch
        if old is not None:
            out.append(GoalResult(old.ref, GoalOutcome.SUPERSEDED,
                                  f"superseded by the goal of request {ref}"))
        self._watch = _GoalWatch(ref, goal, mark)
        self._plan = PlanSummary(goal, None, "planning")
        return out

    def _watch_goal(self) -> list[GoalResult]:
        w = self._watch
        if w is None:
            return []
        trs = self.daemon.transitions
        new: list[Transition] = []
        for tr in reversed(trs):
            if tr is w.mark:
                break
            new.append(tr)
        new.reverse()
        out: list[GoalResult] = []
        for tr in new:
            w.mark = tr
            outcome: GoalOutcome | None = None
            if w.phase == "requested":
                if tr.target is Mode.PLANNING:
                    w.phase = "planning"
                else:
                    outcome = GoalOutcome.INTERRUPTED
            elif w.phase == "planning":
                if tr.target is Mode.FOLLOWING:
                    w.phase = "following"
                    out.append(self._result(w, GoalOutcome.PLANNED, tr.reason))
                elif tr.target is Mode.IDLE:
                    outcome = GoalOutcome.FAILED
                elif tr.target is not Mode.PLANNING:
                    outcome = GoalOutcome.INTERRUPTED
            elif tr.target is Mode.ARRIVED:
                outcome = GoalOutcome.ARRIVED
            elif tr.target is Mode.PLANNING:
                w.phase = "planning"  # replanned on the way
            else:
                outcome = GoalOutcome.INTERRUPTED
            if outcome is not None:
                out.append(self._result(w, outcome,
                                        f"{tr.source.value} -> {tr.target.value}: {tr.reason}"))
                self._watch = None
                break
        return out

    def _result(self, w: _GoalWatch, outcome: GoalOutcome, reason: str) -> GoalResult:
        self._plan = PlanSummary(w.goal, outcome.value, reason)
        return GoalResult(w.ref, outcome, reason)

    # ------------------------------------------------------------------ requests

    def _may_nack(self) -> bool:
        now = time.monotonic()
        self._nack_tokens = min(self.nack_rate,
                                self._nack_tokens + (now - self._nack_time) * self.nack_rate)
        self._nack_time = now
        if self._nack_tokens < 1.0:
            return False
        self._nack_tokens -= 1.0
        return True

    async def _handle(self, port: Any, writer: concurrent.futures.Executor,
                      inb: Inbound) -> None:
        if inb.rejection is not None:
            self._counts[inb.rejection.value] += 1
            _log.debug("operator frame rejected (%s): %s", inb.rejection.value, inb.detail)
            if inb.msg_type is None or not self._may_nack():
                return
            if isinstance(inb.unverified, Hello) and inb.rejection is Rejection.BAD_MAC:
                # The tool cannot verify this either; it only tells it why nothing works
                # (so it carries no session: zero bytes).
                await self._send(port, writer, HelloReply(
                    inb.unverified.nonce, HelloResult.AUTHENTICATION_FAILED,
                    PROTOCOL_VERSION, bytes(SESSION_SIZE), 0))
                return
            with contextlib.suppress(ValueError):
                rt = MsgType(inb.msg_type)
                if rt.from_operator:
                    await self._send(port, writer, Nack(inb.counter, rt,
                                                        f"rejected: {inb.detail}"))
            return
        msg = inb.message
        assert msg is not None
        if isinstance(msg, Hello):
            self._counts["hellos"] += 1
            ok = msg.min_version <= PROTOCOL_VERSION <= msg.max_version
            session = self.codec.session
            assert session is not None
            await self._send(port, writer, HelloReply(
                msg.nonce, HelloResult.OK if ok else HelloResult.UNSUPPORTED_VERSION,
                PROTOCOL_VERSION, session, self.codec.floor))
            return
        self._counts["accepted"] += 1
        if isinstance(msg, Estop) and not (inb.authenticated and inb.fresh):
            self._counts["estops_unauthenticated"] += 1
        # The goal's watch starts from the transitions before the request: the daemon may
        # take the goal (and even fail it) while the ACK is being sent.
        trs = self.daemon.transitions
        mark = trs[-1] if trs else None
        reply = await self._execute(inb.counter, msg, inb.authenticated)
        if isinstance(reply, Nack):
            self._counts["refused"] += 1
        if self.on_event:
            event = OperatorEvent(msg.TYPE.name, _detail(msg), not isinstance(reply, Nack),
                                  reply.reason if isinstance(reply, Nack) else "",
                                  inb.authenticated)
            for cb in self.on_event:
                cb(event)
        await self._send(port, writer, reply)
        if isinstance(msg, Goto) and isinstance(reply, Ack):
            for result in self._start_watch(inb.counter, msg.pose, mark):
                await self._send(port, writer, result)

    async def _execute(self, ref: int, msg: Message, authenticated: bool) -> RobotMessage:
        d = self.daemon
        t = msg.TYPE
        try:
            if isinstance(msg, Estop):
                d.estop("emergency stop from the operator link"
                        + ("" if authenticated else " (unauthenticated)"))
            elif isinstance(msg, Drive):
                d.manual(msg.twist())
            elif isinstance(msg, Stop):
                if d.state not in (Mode.FAULT, Mode.ESTOP):  # there the wheels are at zero
                    d.manual(Twist(0.0, 0.0))
            elif isinstance(msg, Goto):
                d.request_goal(msg.pose.to_pose())
            elif isinstance(msg, Reset):
                if not await d.reset():
                    return Nack(ref, t, d.reset_refusal or "reset refused")
            elif isinstance(msg, StatusRequest):
                return StatusReply(ref, self._status())
            elif isinstance(msg, Subscribe):
                self._telemetry_period = 1.0 / msg.rate_hz
                self._telemetry_due = time.monotonic()
            elif isinstance(msg, Unsubscribe):
                self._telemetry_period = None
            else:
                return Nack(ref, t, f"{t.name} is not a request")
        except (YamabicoError, ValueError) as exc:
            return Nack(ref, t, str(exc) or type(exc).__name__)
        except Exception as exc:
            # The daemon must survive whatever an operator sends; this is a bug, logged.
            _log.exception("operator request %r failed", msg)
            return Nack(ref, t, f"internal error: {exc!r}")
        return Ack(ref, t)


def _detail(msg: Message) -> str:
    if isinstance(msg, Goto):
        p = msg.pose.to_pose()
        return f"{p.x:.3f},{p.y:.3f},{math.degrees(p.theta):.1f}"
    if isinstance(msg, Drive):
        tw = msg.twist()
        return f"v={tw.v:.3f} omega={tw.omega:.3f}"
    return ""


def _file_descriptor(port: Any) -> int | None:
    """The port's file descriptor when it has one the event loop can watch, else None."""
    fileno = getattr(port, "fileno", None)
    if not callable(fileno):
        return None
    try:
        fd = fileno()
    except Exception:
        return None
    return fd if isinstance(fd, int) and fd >= 0 else None


async def _drain(fut: asyncio.Future[Any]) -> None:
    with contextlib.suppress(Exception, asyncio.CancelledError):
        await fut


def _close_quietly(port: Any) -> None:
    with contextlib.suppress(Exception):
        port.close()
