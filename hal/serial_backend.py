"""Serial backend: a RoboClaw in packet-serial mode for the wheels, the sonar board over COBS.

Both devices take any pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``, ``loop://``,
``rfc2217://...``) opened through :func:`serial.serial_for_url`.

Threads and the event loop
--------------------------
pyserial blocks, so no port call runs on the event loop. :class:`SerialDrive` runs every
request/response exchange in its own single-thread executor (one worker, so exchanges never
interleave on the wire) and awaits it; an exchange takes at most ``reply_timeout`` per try.
:class:`SerialSonars` owns a reader thread, because the sonar board streams frames by
itself; the thread decodes frames and keeps the latest reading of every transducer, and
``read()`` only copies them.

Faults
------
* A request that gets no valid answer (timeout, short, bad CRC) is counted (``dropped`` or
  ``corrupted`` in :meth:`SerialDrive.counters`) and retried ``retries`` times; it never
  raises by itself. ``max_failures`` unanswered tries in a row make the controller not
  *alive* in :meth:`SerialDrive.health` (the RoboClaw sends no heartbeat: its answers are
  the heartbeat).
* Faults latch: a controller that stopped answering, or an error in its status word
  (command 90, polled every ``status_period``), is latched; the backend commands zero at
  once, and every later ``send`` commands zero again and raises
  :class:`~hal.errors.HalOperationError` (:class:`~hal.errors.HalTimeoutError` when the
  controller is silent) until :meth:`~hal.base.Drive.clear_faults` finds the cause gone.
* The port disappearing (USB unplugged: pyserial or the OS raise) is a *link fault*: the
  port is closed, ``health().link_fault`` says why, ``send`` and ``read`` raise
  :class:`~hal.errors.HalOperationError`, and a background task reopens the port with
  exponential back-off. On reconnect the first thing sent is a zero speed command (and the
  serial timeout again when active); only once that is acknowledged is the link fault
  cleared and ``reconnects`` counted. The link fault does not latch: setpoints are
  accepted again after the reconnect.
* Watchdog, two layers: at activate the RoboClaw's own serial timeout (command 14) is set to
  ``watchdog_timeout``, so the controller stops the motors when the host goes quiet. Any
  packet resets that timer, reads included, so the backend also stops the wheels itself
  when ``read()`` is called more than ``watchdog_timeout`` after the last ``send()``.

Library exceptions never leave this module: they become :class:`~hal.errors.HalError`
subclasses or link faults.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

import serial

from hal import can_codec
from hal.base import Drive, LifecycleState, Sonars
from hal.clock import Clock, MonotonicClock
from hal.errors import HalInitError, HalOperationError, HalTimeoutError
from hal.framing import FrameDecoder, encode_frame
from hal.roboclaw import (
    DEFAULT_ADDRESS,
    Ack,
    DriveSpeeds,
    DriveSpeedsAccel,
    EncoderPair,
    EncoderScale,
    ReadEncoders,
    ReadSpeeds,
    ReadStatus,
    Reply,
    Request,
    SetSerialTimeout,
    SpeedPair,
    Status,
    decode_reply,
    encode_request,
    reply_length,
)
from hal.types import (
    ControllerStatus,
    DriveFeedback,
    DriveHealth,
    LinkCounters,
    SonarMount,
    SonarReading,
    SonarScan,
    SonarStatus,
    WheelSetpoint,
    WheelState,
    yamabico11_sonars,
)

try:  # termios exists on POSIX only; its error is what a vanished tty raises on flush.
    import termios

    _PORT_ERRORS: tuple[type[BaseException], ...] = (
        serial.SerialException,
        OSError,
        termios.error,
    )
except ImportError:  # pragma: no cover - not POSIX
    _PORT_ERRORS = (serial.SerialException, OSError)

__all__ = ["SerialDrive", "SerialSonars"]

_T = TypeVar("_T")
_WRAP = 2**32


def _default_clock(clock: Clock | None) -> Clock:
    # Plain asyncio sleeps: the back-off needs no sub-millisecond deadlines, and must not
    # block the event loop.
    return clock if clock is not None else MonotonicClock(finish=0.0)


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _open_port(url: str, baudrate: int, timeout: float, options: dict[str, Any]) -> Any:
    port = serial.serial_for_url(url, baudrate=baudrate, timeout=timeout, **options)
    with contextlib.suppress(*_PORT_ERRORS):
        port.reset_input_buffer()
    return port


def _close_quietly(port: Any) -> None:
    if port is not None:
        with contextlib.suppress(*_PORT_ERRORS):
            port.close()


def _port_lost(url: str, reason: str) -> str:
    return f"serial port {url} lost ({reason})"


def _what(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


@dataclass(frozen=True, slots=True)
class _Backoff:
    """Delays between attempts to reopen a lost port [s]: ``initial``, doubling to ``largest``."""

    initial: float
    largest: float

    @classmethod
    def checked(cls, initial: float, largest: float) -> _Backoff:
        """From the ``backoff_initial`` / ``backoff_max`` options; ``ValueError`` if not > 0."""
        first = _positive("backoff_initial", initial)
        return cls(first, max(first, _positive("backoff_max", largest)))

    def delays(self) -> Iterator[float]:
        """The delay before each attempt of one outage, in order (endless)."""
        delay = self.initial
        while True:
            yield delay
            delay = min(2.0 * delay, self.largest)


def _unwrap(previous: int, raw: int) -> int:
    """Signed difference of two 32-bit counter readings (the counter wraps at 2^32)."""
    return (raw - previous + _WRAP // 2) % _WRAP - _WRAP // 2


@dataclass(frozen=True, slots=True)
class _Exchange:
    """Outcome of one request on the wire: the reply, or ``None`` with the bytes received."""

    reply: Reply | None
    received: int


class SerialDrive(Drive):
    """Both wheels on one RoboClaw in packet-serial mode: M1 is the left wheel, M2 the right.

    Parameters
    ----------
    url
        pyserial URL of the controller's port.
    baudrate
        Line speed [baud] (the RoboClaw's packet-serial setting).
    address
        Packet-serial address, 0x80..0x87.
    counts_per_turn, wheel_radius, gear_ratio
        Encoder geometry: quadrature counts per encoder-shaft turn, wheel radius [m],
        encoder-shaft turns per wheel turn (see :class:`hal.roboclaw.EncoderScale`).
    counts_per_metre
        Counts per metre of tread travel [1/m]; overrides the three above when given.
    acceleration
        Ramp of every speed change, sent with each setpoint [m/s^2].
    watchdog_timeout
        The controller stops both motors when no packet came for this long [s] (rounded up
        to 0.1 s, command 14); the backend stops them when no setpoint came for this long.
    reply_timeout
        Longest wait for an answer [s]. Above the RoboClaw's 10 ms packet timeout, so a
        garbled packet has been discarded by the controller before the retry.
    retries
        Further tries of a request that got no valid answer.
    max_failures
        Unanswered tries in a row after which the controller counts as not alive.
    feedback_timeout
        When a read fails, the last feedback is returned if not older than this [s] (of
        ``clock``); otherwise :class:`~hal.errors.HalTimeoutError` is raised.
    status_period
        Period of the status-word poll done within ``read()`` [s] of ``clock``.
    backoff_initial, backoff_max
        First and largest delay between reconnect attempts [s] (of ``backoff_clock``); the
        delay doubles after each failed attempt.
    clock
        Source of the stamps and of every period above but the back-off [s]; the host's
        monotonic clock when ``None``.
    backoff_clock
        The clock the reconnect task waits out its back-off on; the host's monotonic clock
        when ``None``. Reopening a port is real I/O, so its delays are wall time even when
        ``clock`` is a simulation's.
    serial_options
        Further keyword arguments of :func:`serial.serial_for_url`.
    """

    def __init__(
        self,
        url: str = "/dev/ttyUSB0",
        *,
        baudrate: int = 115200,
        address: int = DEFAULT_ADDRESS,
        counts_per_turn: float = 4096.0,
        wheel_radius: float = 0.05,
        gear_ratio: float = 1.0,
        counts_per_metre: float | None = None,
        acceleration: float = 1.0,
        watchdog_timeout: float = 0.5,
        reply_timeout: float = 0.02,
        retries: int = 1,
        max_failures: int = 3,
        feedback_timeout: float = 0.1,
        status_period: float = 0.1,
        backoff_initial: float = 0.05,
        backoff_max: float = 2.0,
        clock: Clock | None = None,
        backoff_clock: Clock | None = None,
        serial_options: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if not 0x80 <= address <= 0x87:
            raise ValueError(f"SerialDrive: address must be 0x80..0x87, got {address:#x}")
        if retries < 0 or max_failures < 1:
            raise ValueError(
                f"SerialDrive: need retries >= 0 and max_failures >= 1, got {retries},"
                f" {max_failures}"
            )
        self._url = url
        self._baudrate = int(baudrate)
        self._address = address
        self._scale = (
            EncoderScale.from_counts_per_metre(counts_per_metre)
            if counts_per_metre is not None
            else EncoderScale(counts_per_turn, wheel_radius, gear_ratio)
        )
        self._accel = self._scale.to_counts(_positive("acceleration", acceleration))
        self._timeout_cmd = SetSerialTimeout.from_seconds(
            _positive("watchdog_timeout", watchdog_timeout)
        )
        self._watchdog = float(watchdog_timeout)
        self._reply_timeout = _positive("reply_timeout", reply_timeout)
        self._retries = int(retries)
        self._max_failures = int(max_failures)
        self._feedback_timeout = _positive("feedback_timeout", feedback_timeout)
        self._status_period = _positive("status_period", status_period)
        self._backoff = _Backoff.checked(backoff_initial, backoff_max)
        self._clock = _default_clock(clock)
        self._backoff_clock = _default_clock(backoff_clock)
        self._options = dict(serial_options or {})

        self._executor: ThreadPoolExecutor | None = None
        self._port: Any = None
        self._link_fault: str | None = None
        self._reconnect_task: asyncio.Task[None] | None = None
        self._estopped = False
        self._latched: str | None = None
        self._failures = 0
        self._answered = False
        self._last_seen: float | None = None
        self._status: Status | None = None
        self._status_at = -math.inf
        self._raw: tuple[int, int] | None = None
        self._counts = [0, 0]
        self._feedback: DriveFeedback | None = None
        self._last_setpoint: float | None = None
        self._watchdog_tripped = False
        self._frames_in = 0
        self._frames_out = 0
        self._dropped = 0
        self._corrupted = 0
        self._reconnects = 0

    @property
    def scale(self) -> EncoderScale:
        """The conversion between metres and encoder counts in use."""
        return self._scale

    # -- plumbing ----------------------------------------------------------------------

    async def _run(self, fn: Callable[..., _T], *args: Any) -> _T:
        if self._executor is None:
            raise HalOperationError("SerialDrive: the port is not open")
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._executor, fn, *args)

    def _open_blocking(self) -> Any:
        return _open_port(self._url, self._baudrate, self._reply_timeout, self._options)

    def _io(self, request: Request) -> bytes:
        port = self._port
        if port is None:
            raise serial.SerialException("port closed")
        # Late bytes of an earlier, timed-out answer would be read as this one's.
        port.reset_input_buffer()
        port.write(encode_request(request, self._address))
        return bytes(port.read(reply_length(request)))

    def _close_blocking(self) -> None:
        port, self._port = self._port, None
        _close_quietly(port)

    async def _exchange(self, request: Request, *, retry: bool = True) -> Reply | None:
        """Send ``request`` and return the valid answer, or ``None`` (counted, not raised)."""
        for _ in range(1 + self._retries if retry else 1):
            if self._port is None:
                return None
            try:
                raw = await self._run(self._io, request)
            except _PORT_ERRORS as exc:
                await self._lose_link(_what(exc))
                return None
            self._frames_out += 1
            reply = decode_reply(request, raw, self._address)
            if reply is not None:
                self._frames_in += 1
                self._failures = 0
                self._answered = True
                self._last_seen = self._clock.now()
                return reply
            if len(raw) < reply_length(request):
                self._dropped += 1
            else:
                self._corrupted += 1
            self._failures += 1
        return None

    async def _lose_link(self, reason: str) -> None:
        if self._link_fault is None:
            self._link_fault = _port_lost(self._url, reason)
        with contextlib.suppress(HalOperationError):
            await self._run(self._close_blocking)
        self._port = None
        # Only a configured device reconnects; a failing configure reports instead.
        if self.state in (LifecycleState.INACTIVE, LifecycleState.ACTIVE) and (
            self._reconnect_task is None or self._reconnect_task.done()
        ):
            self._reconnect_task = asyncio.get_running_loop().create_task(self._reconnect())

    async def _reconnect(self) -> None:
        delays = self._backoff.delays()
        while self.state is not LifecycleState.CLOSED:
            await self._backoff_clock.sleep(next(delays))
            try:
                self._port = await self._run(self._open_blocking)
            except _PORT_ERRORS:
                continue
            except HalOperationError:
                return  # closed meanwhile
            # Zero first: whatever the controller last obeyed must not resume.
            if not isinstance(await self._exchange(DriveSpeeds(0, 0)), Ack):
                await self._drop_port()
                continue
            if self.state is LifecycleState.ACTIVE and not isinstance(
                await self._exchange(self._timeout_cmd), Ack
            ):
                await self._drop_port()
                continue
            self._reconnects += 1
            self._link_fault = None
            self._last_setpoint = None
            return

    async def _drop_port(self) -> None:
        with contextlib.suppress(HalOperationError):
            await self._run(self._close_blocking)
        self._port = None

    def _alive(self) -> bool:
        return self._link_fault is None and self._answered and self._failures < self._max_failures

    def _status_fault(self) -> str | None:
        if self._status is None:
            return None
        faults = [
            f"{name}: {text}"
            for name, text in (
                ("left", self._status.m1_fault()),
                ("right", self._status.m2_fault()),
            )
            if text is not None
        ]
        return "; ".join(faults) or None

    async def _command_zero(self) -> bool:
        """Stop both wheels at once (command 37, no ramp); whether it was acknowledged."""
        # A silent controller gets one try per call, so a loop sending into it is not slowed
        # by the retries too.
        request = DriveSpeeds(0, 0)
        return isinstance(await self._exchange(request, retry=self._alive()), Ack)

    # -- lifecycle ---------------------------------------------------------------------

    async def _on_configure(self) -> None:
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="roboclaw")
        try:
            self._port = await self._run(self._open_blocking)
        except _PORT_ERRORS as exc:
            self._shutdown_executor()
            raise HalInitError(f"SerialDrive: cannot open {self._url!r}: {exc}") from exc
        status = await self._exchange(ReadStatus())
        if not isinstance(status, Status):
            await self._drop_port()
            self._shutdown_executor()
            raise HalInitError(
                f"SerialDrive: no RoboClaw answered at address {self._address:#x} on {self._url!r}"
            )
        self._status, self._status_at = status, self._clock.now()
        await self._command_zero()

    async def _on_activate(self) -> None:
        if self._link_fault is not None:
            raise HalOperationError(f"SerialDrive: cannot activate: {self._link_fault}")
        if not isinstance(await self._exchange(self._timeout_cmd), Ack):
            raise HalOperationError(
                f"SerialDrive: the RoboClaw on {self._url!r} did not acknowledge its serial"
                " timeout (command 14)"
            )
        await self._command_zero()
        self._last_setpoint = None
        self._watchdog_tripped = False

    async def _on_deactivate(self) -> None:
        if self._port is not None:
            await self._command_zero()
        self._last_setpoint = None

    async def _on_close(self) -> None:
        task, self._reconnect_task = self._reconnect_task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._port is not None:
            await self._command_zero()
        with contextlib.suppress(HalOperationError):
            await self._run(self._close_blocking)
        self._shutdown_executor()

    def _shutdown_executor(self) -> None:
        executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)

    # -- commands ----------------------------------------------------------------------

    def _check_faults(self) -> str | None:
        """Latch a new controller fault (status error, no answers); the latched reason."""
        if self._latched is None:
            fault = self._status_fault()
            if fault is None and self._answered and not self._alive() and self._link_fault is None:
                fault = f"RoboClaw {self._address:#x} not answering"
            self._latched = fault
        return self._latched

    async def _send(self, setpoint: WheelSetpoint) -> None:
        if self._link_fault is not None:
            raise HalOperationError(f"SerialDrive: setpoint not sent: {self._link_fault}")
        if not (math.isfinite(setpoint.left) and math.isfinite(setpoint.right)):
            raise ValueError(f"SerialDrive: setpoint must be finite, got {setpoint!r}")
        self._last_setpoint = self._clock.now()
        self._watchdog_tripped = False
        if self._estopped:
            await self._command_zero()  # ignored while latched; keep the wheels held
            return
        latched = self._check_faults()
        if latched is not None:
            await self._command_zero()
            raise HalOperationError(
                f"SerialDrive: fault latched, zero commanded ({latched}); clear_faults resumes"
            )
        request = DriveSpeedsAccel(
            self._accel, self._scale.to_counts(setpoint.left), self._scale.to_counts(setpoint.right)
        )
        if await self._exchange(request) is None:
            if self._link_fault is not None:
                raise HalOperationError(f"SerialDrive: setpoint not sent: {self._link_fault}")
            if self._check_faults() is not None:
                await self._command_zero()
                raise HalTimeoutError(
                    f"SerialDrive: RoboClaw {self._address:#x} on {self._url!r} did not"
                    f" acknowledge {self._max_failures} packets in a row"
                )

    async def _read(self) -> DriveFeedback:
        if self._link_fault is not None:
            raise HalOperationError(f"SerialDrive: no feedback: {self._link_fault}")
        now = self._clock.now()
        if (
            self.state is LifecycleState.ACTIVE
            and self._last_setpoint is not None
            and not self._watchdog_tripped
            and now - self._last_setpoint > self._watchdog
        ):
            # Reads keep the controller's own timer alive, so the setpoint watchdog is ours.
            self._watchdog_tripped = await self._command_zero()
        if now - self._status_at >= self._status_period:
            status = await self._exchange(ReadStatus())
            if isinstance(status, Status):
                self._status, self._status_at = status, self._clock.now()
                if self._latched is None and self._check_faults() is not None:
                    await self._command_zero()  # a fault stops the wheels first
        encoders = await self._exchange(ReadEncoders())
        speeds = await self._exchange(ReadSpeeds()) if encoders is not None else None
        if isinstance(encoders, EncoderPair) and isinstance(speeds, SpeedPair):
            stamp = self._clock.now()
            raw = (encoders.m1, encoders.m2)
            if self._raw is None:
                self._counts = list(raw)
            else:
                for i in range(2):
                    self._counts[i] += _unwrap(self._raw[i], raw[i])
            self._raw = raw
            to_m = self._scale.to_metres
            self._feedback = DriveFeedback(
                WheelState(to_m(self._counts[0]), to_m(speeds.m1), stamp),
                WheelState(to_m(self._counts[1]), to_m(speeds.m2), stamp),
            )
            return self._feedback
        if self._link_fault is not None:
            raise HalOperationError(f"SerialDrive: no feedback: {self._link_fault}")
        if self._feedback is not None and (
            self._clock.now() - self._feedback.left.stamp <= self._feedback_timeout
        ):
            return self._feedback
        raise HalTimeoutError(
            f"SerialDrive: RoboClaw {self._address:#x} on {self._url!r} sent no valid feedback"
        )

    async def _estop(self) -> None:
        self._estopped = True
        if self._port is not None:
            await self._command_zero()

    async def _clear_faults(self) -> None:
        if self._link_fault is not None:
            raise HalOperationError(f"SerialDrive: cannot clear faults: {self._link_fault}")
        status = await self._exchange(ReadStatus())
        if not isinstance(status, Status):
            raise HalTimeoutError(
                f"SerialDrive: RoboClaw {self._address:#x} on {self._url!r} did not answer"
            )
        self._status, self._status_at = status, self._clock.now()
        fault = self._status_fault()
        if fault is not None:
            raise HalOperationError(f"SerialDrive: cannot clear, the fault remains: {fault}")
        self._latched = None
        self._estopped = False

    # -- health ------------------------------------------------------------------------

    def health(self) -> DriveHealth:
        """Liveness (answers), controller errors, link fault and e-stop; no I/O."""
        alive = self._alive()
        status = self._status
        m1 = status.m1_fault() if status is not None else None
        m2 = status.m2_fault() if status is not None else None
        if self._latched is not None:
            m1, m2 = m1 or self._latched, m2 or self._latched
        return DriveHealth(
            controllers=(
                ControllerStatus("left", alive, m1, self._last_seen),
                ControllerStatus("right", alive, m2, self._last_seen),
            ),
            link_fault=self._link_fault,
            estopped=self._estopped,
        )

    def counters(self) -> LinkCounters:
        """Packets sent and answered, answers lost or corrupted, reconnects."""
        return LinkCounters(
            frames_in=self._frames_in,
            frames_out=self._frames_out,
            dropped=self._dropped,
            corrupted=self._corrupted,
            reconnects=self._reconnects,
        )


# ---------------------------------------------------------------------------------------
# Sonars


_STATUS = {
    can_codec.SonarRangeStatus.OK: SonarStatus.OK,
    can_codec.SonarRangeStatus.NO_ECHO: SonarStatus.NO_ECHO,
    can_codec.SonarRangeStatus.OUT_OF_RANGE: SonarStatus.OUT_OF_RANGE,
}


def sonar_payload(msg: can_codec.SonarMessage) -> bytes:
    """The serial payload of a sonar message: command id byte, then the CAN payload."""
    return bytes([int(msg.CMD)]) + can_codec.encode_sonar(msg)


def parse_sonar_payload(payload: bytes) -> can_codec.SonarMessage | None:
    """The sonar message of a serial payload; ``None`` when it is not valid."""
    if len(payload) < 1:
        return None
    return can_codec.decode_sonar(payload[0], payload[1:])


class SerialSonars(Sonars):
    """The sonar board on a serial link: COBS + CRC16 frames carrying the CAN sonar messages.

    Each frame's payload is the message's command id (:class:`hal.can_codec.SonarCmd`)
    followed by the same bytes the message has on CAN. At configure the backend sends
    ``Sonar_Config`` (every mount enabled, ``ping_period``, ``max_range``) and waits for the
    board's heartbeat; at deactivate it sends an enable mask of 0.

    A reading is stamped at its receive time minus the board's ``Age``, on ``clock``. Until a
    transducer's first range arrives its reading is NO_ECHO, stamped with the configure time.
    The board's liveness (a heartbeat within 3 heartbeat periods) and a lost port show in
    :meth:`board_status` and :attr:`link_fault`; the port is reopened with exponential
    back-off, and the configuration sent again, by the reader thread.

    Parameters
    ----------
    url
        pyserial URL of the board's port.
    mounts
        Mounting pose of transducer 0, 1, ... (default :func:`hal.types.yamabico11_sonars`).
    ping_period
        Period of a ping cycle [s] (10 ms to 65 s).
    max_range
        Ranges beyond this are OUT_OF_RANGE [m].
    heartbeat_period
        The board's heartbeat period [s]; silent for 3 periods (of ``clock``) is a fault.
    startup_timeout
        Longest wait for the board's first heartbeat at configure [s] (wall clock).
    baudrate
        Line speed [baud].
    poll_timeout
        Longest blocking read of the reader thread [s]; bounds how late a stop is seen.
    backoff_initial, backoff_max
        First and largest delay between reopen attempts [s] (wall clock, doubling).
    clock
        Source of the stamps and of the heartbeat timeout [s]; the host's monotonic clock
        when ``None``.
    serial_options
        Further keyword arguments of :func:`serial.serial_for_url`.
    """

    def __init__(
        self,
        url: str = "/dev/ttyACM0",
        *,
        baudrate: int = 115200,
        mounts: Sequence[SonarMount] | None = None,
        ping_period: float = 0.1,
        max_range: float = 3.0,
        heartbeat_period: float = 0.1,
        startup_timeout: float = 1.0,
        poll_timeout: float = 0.01,
        backoff_initial: float = 0.05,
        backoff_max: float = 2.0,
        clock: Clock | None = None,
        serial_options: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self._mounts = tuple(mounts) if mounts is not None else yamabico11_sonars()
        if not 1 <= len(self._mounts) <= can_codec.MAX_TRANSDUCERS:
            raise ValueError(
                f"SerialSonars: need 1..{can_codec.MAX_TRANSDUCERS} mounts, got {len(self._mounts)}"
            )
        period_ms = round(_positive("ping_period", ping_period) * 1000.0)
        range_mm = round(_positive("max_range", max_range) * 1000.0)
        if not (10 <= period_ms <= 0xFFFF and range_mm <= 0xFFFF):
            raise ValueError(
                f"SerialSonars: ping_period must be 0.01..65.535 s and max_range <= 65.535 m,"
                f" got {ping_period!r}, {max_range!r}"
            )
        self._config = can_codec.SonarConfig((1 << len(self._mounts)) - 1, period_ms, range_mm)
        self._url = url
        self._baudrate = int(baudrate)
        self._heartbeat_timeout = 3.0 * _positive("heartbeat_period", heartbeat_period)
        self._startup_timeout = _positive("startup_timeout", startup_timeout)
        self._poll_timeout = _positive("poll_timeout", poll_timeout)
        self._backoff = _Backoff.checked(backoff_initial, backoff_max)
        self._clock = _default_clock(clock)
        self._options = dict(serial_options or {})

        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port: Any = None
        self._pending: can_codec.SonarConfig | None = None
        self._wanted: can_codec.SonarConfig | None = None
        self._decoder = FrameDecoder()
        self._readings: dict[int, SonarReading] = {}
        self._since = 0.0
        self._heartbeat: can_codec.SonarHeartbeat | None = None
        self._heartbeat_at: float | None = None
        self._heartbeats = 0
        self._link_fault: str | None = None
        self._frames_out = 0
        self._undecodable = 0
        self._reconnects = 0

    @property
    def mounts(self) -> tuple[SonarMount, ...]:
        """Mounting pose of every transducer, in reading order."""
        return self._mounts

    @property
    def link_fault(self) -> str | None:
        """Why the port is down, ``None`` while it is open."""
        with self._lock:
            return self._link_fault

    def board_status(self) -> ControllerStatus:
        """Heartbeat and error state of the board (no I/O)."""
        with self._lock:
            hb, at = self._heartbeat, self._heartbeat_at
            link = self._link_fault
        now = self._clock.now()
        alive = link is None and at is not None and now - at <= self._heartbeat_timeout
        fault: str | None = None
        if hb is not None and (hb.error_flags or hb.board_state is can_codec.SonarBoardState.FAULT):
            flags = can_codec.SonarBoardError(hb.error_flags)
            fault = f"board {hb.board_state.name.lower()}, errors {flags!r}"
        return ControllerStatus("sonar_board", alive, fault, at)

    def counters(self) -> LinkCounters:
        """Frames received, sent, dropped, corrupted (bad CRC or undecodable), reconnects."""
        with self._lock:
            c = self._decoder.counters
            return LinkCounters(
                frames_in=c.frames,
                frames_out=self._frames_out,
                dropped=c.dropped,
                corrupted=c.corrupted + self._undecodable,
                reconnects=self._reconnects,
            )

    # -- reader thread -----------------------------------------------------------------

    def _run_thread(self) -> None:
        delays = self._backoff.delays()
        while not self._stop.is_set():
            if self._port is None:
                try:
                    port = _open_port(self._url, self._baudrate, self._poll_timeout, self._options)
                except _PORT_ERRORS as exc:
                    with self._lock:
                        self._link_fault = _port_lost(self._url, str(exc))
                    self._stop.wait(next(delays))
                    continue
                delays = self._backoff.delays()
                with self._lock:
                    self._port = port
                    self._decoder.reset()
                    self._link_fault = None
                    self._reconnects += 1
                    self._pending = self._wanted  # the board may have restarted: configure again
            try:
                self._pump()
            except _PORT_ERRORS as exc:
                with self._lock:
                    self._link_fault = _port_lost(self._url, _what(exc))
                    port, self._port = self._port, None
                _close_quietly(port)

    def _pump(self) -> None:
        port = self._port
        with self._lock:
            config, self._pending = self._pending, None
        if config is not None:
            port.write(encode_frame(sonar_payload(config)))
            with self._lock:
                self._frames_out += 1
        data = port.read(max(1, port.in_waiting))
        if not data:
            return
        now = self._clock.now()
        with self._lock:
            for payload in self._decoder.feed(data):
                self._handle(parse_sonar_payload(payload), now)

    def _handle(self, msg: can_codec.SonarMessage | None, now: float) -> None:
        match msg:
            case can_codec.SonarHeartbeat():
                self._heartbeat, self._heartbeat_at = msg, now
                self._heartbeats += 1
            case can_codec.SonarRange(index=index) if index < len(self._mounts):
                status = _STATUS[msg.status]
                rng: float | None = msg.range_mm / 1000.0 if status is SonarStatus.OK else None
                if status is SonarStatus.OK and not rng:
                    status, rng = SonarStatus.NO_ECHO, None  # an OK range of 0 mm is no echo
                self._readings[index] = SonarReading(index, rng, status, now - msg.age_ms / 1000.0)
            case _:
                self._undecodable += 1

    def _request(self, config: can_codec.SonarConfig) -> None:
        with self._lock:
            self._wanted = config
            self._pending = config

    # -- lifecycle ---------------------------------------------------------------------

    async def _on_configure(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            port = await loop.run_in_executor(
                None, _open_port, self._url, self._baudrate, self._poll_timeout, self._options
            )
        except _PORT_ERRORS as exc:
            raise HalInitError(f"SerialSonars: cannot open {self._url!r}: {exc}") from exc
        self._port = port
        self._since = self._clock.now()
        before = self._heartbeats
        self._request(self._config)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run_thread, name="sonar-reader", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + self._startup_timeout
        while time.monotonic() < deadline:
            with self._lock:
                if self._heartbeats > before:
                    return
            await asyncio.sleep(0.002)
        await self._on_close()
        raise HalInitError(
            f"SerialSonars: no heartbeat from the sonar board on {self._url!r} within"
            f" {self._startup_timeout} s"
        )

    async def _on_activate(self) -> None:
        self._request(self._config)

    async def _on_deactivate(self) -> None:
        self._request(
            can_codec.SonarConfig(0, self._config.ping_period_ms, self._config.max_range_mm)
        )

    async def _on_close(self) -> None:
        thread, self._thread = self._thread, None
        loop = asyncio.get_running_loop()
        if thread is not None:
            self._stop.set()
            await loop.run_in_executor(None, thread.join, 2.0)
        with self._lock:
            port, self._port = self._port, None
            config, self._pending = self._pending, None
        if port is not None and config is not None:
            # The reader stopped before it could send the last configuration (the stop
            # request of deactivate): send it now, so the board does not ping on.
            with contextlib.suppress(*_PORT_ERRORS):
                await loop.run_in_executor(None, port.write, encode_frame(sonar_payload(config)))
        _close_quietly(port)

    async def _read(self) -> SonarScan:
        with self._lock:
            readings = dict(self._readings)
        return SonarScan(
            tuple(
                readings.get(i, SonarReading(i, None, SonarStatus.NO_ECHO, self._since))
                for i in range(len(self._mounts))
            )
        )
