"""CAN backend: two ODrive axes speaking CANSimple and the Yamabico sonar board, on python-can.

Both devices take python-can's own configuration (``interface``, ``channel``, ``bitrate`` and
any other keyword python-can accepts) or an existing :class:`can.BusABC`. Frames are
received through :class:`can.Notifier` bound to the running asyncio loop (python-can's
documented asyncio pattern), so every frame is handled in the loop's thread and
:meth:`CanDrive.health` is a plain read of state the listener keeps up to date.

Conventions kept (see ``hal.base``): setpoints must keep coming (the ODrives' watchdog stops
an axis without them); a controller whose heartbeat is silent for 3 heartbeat periods is
dead; a non-zero axis error is a fault; error frames reporting bus-off, a failed send or a
failed receive are link faults; when a fault appears the backend commands zero velocity to
every controller first and reports second; nothing but :class:`hal.HalError` comes out.

The ODrives must be set up beforehand (odrivetool): node ids, ``heartbeat_msg_rate_ms`` and
``encoder_msg_rate_ms`` (cyclic Get_Encoder_Estimates), ``enable_watchdog`` with the
``watchdog_timeout`` given here. The watchdog's trip (WATCHDOG_TIMER_EXPIRED, axis IDLE)
after the application paused its setpoints is expected, not a fault: the next setpoint
re-arms the axis. If the watchdog trips although setpoints kept coming, frames are being
lost and the controller is reported faulted until :meth:`CanDrive.clear_faults`.

Time and reception
------------------
Stamps, liveness, answer timeouts and the monitor's period are measured and waited out on
``clock`` (a :class:`hal.clock.Clock`; the host's monotonic clock with plain asyncio sleeps
by default), so a simulation can run both devices on its own clock. A notifier's receive
thread would still hand frames over at a moment that clock knows nothing of; with
``poll_receive=True`` there is no thread: the frames waiting in the bus are read in the
caller's task at every ``read``, ``send`` and ``health``, on every tick of the monitor and
while waiting for an answer (every :data:`POLL_PERIOD` of ``clock``). That is how the
simulated CAN robot runs in virtual time; on a real bus the notifier (the default) hands
each frame over as it arrives.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import can

from hal.base import Drive, LifecycleState, Sonars
from hal.can_codec import (
    DEFAULT_SONAR_NODE,
    MAX_NODE_ID,
    MAX_TRANSDUCERS,
    AxisError,
    AxisState,
    CanFrame,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    Estop,
    Heartbeat,
    InputMode,
    OdriveMessage,
    SetAxisState,
    SetControllerMode,
    SetInputVel,
    SetLimits,
    SonarBoardError,
    SonarBoardState,
    SonarConfig,
    SonarHeartbeat,
    SonarRange,
    SonarRangeStatus,
    WheelScale,
    address,
    decode_odrive,
    decode_sonar_frame,
    describe_axis_error,
    encode_odrive,
    encode_sonar_frame,
)
from hal.clock import Clock, MonotonicClock
from hal.errors import HalError, HalInitError, HalOperationError, HalTimeoutError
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
)

__all__ = [
    "CAN_ERR_BUSOFF",
    "CAN_ERR_CRTL",
    "CAN_ERR_CRTL_ACTIVE",
    "CAN_ERR_CRTL_RX_PASSIVE",
    "CAN_ERR_CRTL_TX_PASSIVE",
    "CAN_ERR_RESTARTED",
    "POLL_PERIOD",
    "CanDrive",
    "CanSonars",
    "frame_of",
    "message_of",
    "start_notifier",
    "stop_notifier",
]

# Error-frame classes in the identifier and controller status in data[1], as SocketCAN
# reports them (linux/can/error.h); other interfaces that pass error frames use the same.
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

#: How often a waiting device with ``poll_receive`` looks at the bus [s of its clock].
POLL_PERIOD = 0.001


_M = TypeVar("_M")
_SILENT_PERIODS = 3.0
# A pause between setpoints this close to the watchdog timeout explains a watchdog trip.
_PAUSE_FRACTION = 0.9
_SONAR_STATUS = {
    SonarRangeStatus.OK: SonarStatus.OK,
    SonarRangeStatus.NO_ECHO: SonarStatus.NO_ECHO,
    SonarRangeStatus.OUT_OF_RANGE: SonarStatus.OUT_OF_RANGE,
}


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return value


def _node(name: str, value: int) -> int:
    if not (isinstance(value, int) and 0 <= value <= MAX_NODE_ID):
        raise ValueError(f"{name} must be a CAN node id in 0..{MAX_NODE_ID}, got {value!r}")
    return value


# --------------------------------------------------------------------------------------
# python-can glue, shared with the simulated nodes (sim_hal.can_nodes)


def frame_of(msg: can.Message) -> CanFrame:
    """The codec's view of a received python-can data frame."""
    return CanFrame(msg.arbitration_id, bytes(msg.data), bool(msg.is_remote_frame))


def message_of(frame: CanFrame) -> can.Message:
    """The python-can message (standard identifier) that transmits ``frame``."""
    return can.Message(
        arbitration_id=frame.arbitration_id,
        data=frame.data,
        is_extended_id=False,
        is_remote_frame=frame.is_remote,
    )


def start_notifier(bus: can.BusABC, listener: can.notifier.MessageRecipient) -> can.Notifier:
    """Deliver every message ``bus`` receives to ``listener`` in the running asyncio loop.

    Raises
    ------
    ValueError
        If another notifier already reads ``bus`` (python-can allows one per bus).
    """
    # Notifier polls the bus in a thread (or a loop reader where the bus has a file
    # descriptor) and schedules the listener in this loop: no polling on our side.
    return can.Notifier(bus, [listener], timeout=0.05, loop=asyncio.get_running_loop())


def stop_notifier(notifier: can.Notifier | None) -> None:
    """Stop ``notifier`` (if any), never raising: it runs on close paths."""
    if notifier is not None:
        with contextlib.suppress(Exception):
            notifier.stop()


# --------------------------------------------------------------------------------------
# The link: bus, notifier, counters, error frames


class _Listener(can.Listener):
    """Forwards frames and receive errors to the link (called in the asyncio loop)."""

    def __init__(self, link: _CanLink) -> None:
        self._link = link

    def on_message_received(self, msg: can.Message) -> None:
        self._link.handle(msg)

    def on_error(self, exc: Exception) -> None:
        self._link.receive_failed(exc)


@dataclass
class _LinkFaults:
    bus_off: bool = False
    error_passive: bool = False
    send_error: str | None = None
    receive_error: str | None = None

    def describe(self) -> str | None:
        if self.receive_error is not None:
            return f"receive failed: {self.receive_error}"
        if self.bus_off:
            return "bus-off"
        if self.send_error is not None:
            return f"send failed: {self.send_error}"
        if self.error_passive:
            return "error passive (many bus errors)"
        return None


class _CanLink:
    """One python-can bus with its notifier, shared logic of both CAN devices.

    Parameters
    ----------
    owner
        Name used in error messages ("drive", "sonar board").
    bus
        An existing bus (not shut down on close), or ``None`` to create one from ``config``.
    config
        python-can keyword arguments (``interface``, ``channel``, ``bitrate``, ...).
    on_frame
        Called in the loop with every data frame (standard identifier) received.
    clock
        Time source [s] and its waits (module docstring).
    poll
        Read frames in :meth:`pump` instead of through a notifier (module docstring).
    """

    def __init__(
        self,
        owner: str,
        bus: can.BusABC | None,
        config: dict[str, Any],
        on_frame: Callable[[CanFrame], None],
        clock: Clock,
        poll: bool = False,
    ) -> None:
        self._owner = owner
        self._given_bus = bus
        self._config = config
        self._on_frame = on_frame
        self.clock = clock
        self.poll = bool(poll)
        self.bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self.faults = _LinkFaults()
        self.frames_in = 0
        self.frames_out = 0
        self.dropped = 0
        self.corrupted = 0
        self.error_frames = 0
        self.updated = asyncio.Event()

    def open(self) -> None:
        try:
            self.bus = self._given_bus if self._given_bus is not None else can.Bus(**self._config)
        except (can.CanError, OSError, ValueError, TypeError, ImportError) as exc:
            raise HalInitError(
                f"{self._owner}: cannot open CAN bus {self._config!r}: {exc}"
            ) from exc
        if self.poll:
            return
        try:
            self._notifier = start_notifier(self.bus, _Listener(self))
        except ValueError as exc:
            self._shutdown_bus()
            raise HalInitError(
                f"{self._owner}: the CAN bus is already read by another notifier ({exc});"
                " give each device its own bus object"
            ) from exc

    def close(self) -> None:
        stop_notifier(self._notifier)
        self._notifier = None
        self._shutdown_bus()

    def _shutdown_bus(self) -> None:
        if self.bus is not None and self._given_bus is None:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
        self.bus = None

    def send(self, frame: CanFrame) -> bool:
        """Send ``frame``; on failure latch a link fault and return False (never raises)."""
        if self.bus is None:
            return False
        try:
            self.bus.send(message_of(frame), timeout=0.01)
        except (can.CanError, OSError, ValueError) as exc:
            self.dropped += 1
            self.faults.send_error = str(exc) or type(exc).__name__
            return False
        self.frames_out += 1
        return True

    def pump(self) -> None:
        """With ``poll``: handle every frame waiting in the bus now (never raises)."""
        if not self.poll or self.bus is None:
            return
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError) as exc:
                self.receive_failed(exc)
                return
            if msg is None:
                return
            self.handle(msg)

    def handle(self, msg: can.Message) -> None:
        try:
            if msg.is_error_frame:
                self._error_frame(msg)
            elif not msg.is_extended_id:
                self._on_frame(frame_of(msg))
        except Exception:  # a raising handler would be swallowed by the loop: count it
            self.corrupted += 1
        self.updated.set()

    def _error_frame(self, msg: can.Message) -> None:
        self.error_frames += 1
        self.corrupted += 1
        cls = msg.arbitration_id
        if cls & CAN_ERR_BUSOFF:
            self.faults.bus_off = True
        if cls & CAN_ERR_RESTARTED:
            # The controller recovered; the latched fault stays until clear_faults.
            self.faults.error_passive = False
        if cls & CAN_ERR_CRTL and len(msg.data) > 1:
            status = msg.data[1]
            if status & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                self.faults.error_passive = True
            if status & CAN_ERR_CRTL_ACTIVE:
                self.faults.error_passive = False

    def count_in(self, msg: _M | None) -> _M | None:
        """Count a frame for this device, decoded as ``msg`` (``None``: corrupted); ``msg``."""
        self.frames_in += 1
        if msg is None:
            self.corrupted += 1
        return msg

    def receive_failed(self, exc: Exception) -> None:
        self.faults.receive_error = str(exc) or type(exc).__name__
        self.updated.set()

    def poll_state(self) -> None:
        """Read the controller state where the interface reports it."""
        if self.bus is None:
            return
        try:
            state = self.bus.state
        except Exception:  # interfaces without a state report raise: nothing to learn
            return
        if state is can.BusState.ERROR:
            self.faults.bus_off = True

    def clear_faults(self) -> None:
        # A receive thread that died stays dead: that fault is not cleared here.
        self.faults.bus_off = False
        self.faults.error_passive = False
        self.faults.send_error = None

    def counters(self) -> LinkCounters:
        return LinkCounters(
            frames_in=self.frames_in,
            frames_out=self.frames_out,
            dropped=self.dropped,
            corrupted=self.corrupted,
        )

    async def wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``predicate()`` holds, re-checking on every frame; False on timeout.

        ``timeout`` is in seconds of the link's clock.
        """
        deadline = self.clock.now() + timeout
        while True:
            self.pump()
            if predicate():
                return True
            remaining = deadline - self.clock.now()
            if remaining <= 0.0:
                return False
            if self.poll:
                await self.clock.sleep(min(remaining, POLL_PERIOD))
                continue
            self.updated.clear()
            # The notifier sets ``updated`` on every frame; the wall-clock bound only
            # re-checks the deadline of a clock that is not the loop's.
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.updated.wait(), min(remaining, 0.05))


def _default_clock(clock: Clock | None) -> Clock:
    # Plain asyncio sleeps: a device's timeouts and monitor need no sub-millisecond
    # deadlines, and must not block the event loop.
    return clock if clock is not None else MonotonicClock(finish=0.0)


def _bus_config(
    device: str,
    bus: can.BusABC | None,
    interface: str | None,
    channel: Any,
    bitrate: int | None,
    extra: Mapping[str, Any],
) -> dict[str, Any]:
    """python-can's keyword arguments for ``device``'s bus; ``ValueError`` if none is named."""
    config: dict[str, Any] = dict(extra)
    if interface is not None:
        config["interface"] = interface
    if channel is not None:
        config["channel"] = channel
    if bitrate is not None:
        config["bitrate"] = bitrate
    if bus is None and "interface" not in config and "channel" not in config:
        raise ValueError(f"{device} needs a bus, or python-can's interface/channel")
    return config


# --------------------------------------------------------------------------------------
# Drive


@dataclass
class _Axis:
    """What the host knows about one ODrive axis."""

    name: str
    node_id: int
    scale: WheelScale
    heartbeat: Heartbeat | None = None
    heartbeat_at: float | None = None
    estimate: EncoderEstimates | None = None
    estimate_at: float | None = None
    armed_at: float | None = None  # last request of CLOSED_LOOP_CONTROL
    paused_since_arm: bool = False
    rearmed_at: float = -math.inf
    latched: str | None = None  # fault kept until clear_faults


def _heard(axis: _Axis) -> Callable[[], bool]:
    return lambda: axis.heartbeat is not None and axis.estimate is not None


class CanDrive(Drive):
    """Two ODrive axes (CANSimple) driving the left and right wheels.

    Parameters
    ----------
    interface, channel, bitrate, **bus_options
        python-can configuration of the bus to open (``can.Bus(interface=..., ...)``).
    bus
        An existing bus instead (tests: a ``virtual`` bus); it is not shut down on close.
        Give every device its own bus object: one notifier reads one bus.
    left_node, right_node
        CANSimple node ids of the axes.
    wheel_radius
        Wheel radius [m].
    gear_ratio
        Motor turns per wheel turn.
    left_sign, right_sign
        +1 or -1: the sign of motor turns that drive the robot forward. Mounted face to
        face, one motor is mirrored (by default the right one).
    heartbeat_period
        The axes' heartbeat period [s]; an axis silent for 3 periods is dead.
    watchdog_timeout
        The axes' configured watchdog timeout [s] (``axis.config.watchdog_timeout``).
    velocity_limit
        Wheel speed limit sent with Set_Limits at activation [m/s].
    current_limit
        Motor current limit sent with Set_Limits [A].
    answer_timeout
        How long configure / activate / clear_faults wait for the axes to answer [s].
    clock
        Time source of the stamps and of every period above [s], and their waits (module
        docstring); the host's monotonic clock when ``None``.
    poll_receive
        Read frames in the caller's task instead of a notifier thread (module docstring).

    Notes
    -----
    ``read`` raises :class:`HalTimeoutError` when an axis's latest encoder estimates are
    older than 3 heartbeat periods (configure the encoder rate at least as fast). ``send``
    refuses with :class:`HalOperationError`, after commanding zero, while the drive is
    e-stopped or any fault is latched; faults latch until :meth:`clear_faults`, which
    clears the axes' errors and re-arms them (when active) or raises if the cause remains.
    """

    def __init__(
        self,
        *,
        interface: str | None = None,
        channel: Any = None,
        bitrate: int | None = None,
        bus: can.BusABC | None = None,
        left_node: int = 0,
        right_node: int = 1,
        wheel_radius: float = 0.05,
        gear_ratio: float = 1.0,
        left_sign: float = 1.0,
        right_sign: float = -1.0,
        heartbeat_period: float = 0.1,
        watchdog_timeout: float = 0.5,
        velocity_limit: float = 1.5,
        current_limit: float = 10.0,
        answer_timeout: float = 1.0,
        clock: Clock | None = None,
        poll_receive: bool = False,
        **bus_options: Any,
    ) -> None:
        super().__init__()
        _node("left_node", left_node)
        _node("right_node", right_node)
        if left_node == right_node:
            raise ValueError(f"left_node and right_node must differ, both are {left_node}")
        self._heartbeat_period = _positive("heartbeat_period", heartbeat_period)
        self._watchdog_timeout = _positive("watchdog_timeout", watchdog_timeout)
        self._velocity_limit = _positive("velocity_limit", velocity_limit)
        self._current_limit = _positive("current_limit", current_limit)
        self._answer_timeout = _positive("answer_timeout", answer_timeout)
        self._axes = (
            _Axis("left", left_node, WheelScale(wheel_radius, gear_ratio, left_sign)),
            _Axis("right", right_node, WheelScale(wheel_radius, gear_ratio, right_sign)),
        )
        self._by_node = {a.node_id: a for a in self._axes}
        config = _bus_config("CanDrive", bus, interface, channel, bitrate, bus_options)
        self._clock = _default_clock(clock)
        self._link = _CanLink("CAN drive", bus, config, self._on_frame, self._clock,
                              poll_receive)
        self._estopped = False
        self._last_send: float | None = None
        self._monitor: asyncio.Task[None] | None = None
        self._arming = False
        self._link_latched: str | None = None

    # -- properties ---------------------------------------------------------------------

    @property
    def watchdog_timeout(self) -> float:
        """The axes' watchdog timeout [s]: send setpoints more often than this."""
        return self._watchdog_timeout

    @property
    def heartbeat_period(self) -> float:
        """The axes' heartbeat period [s]."""
        return self._heartbeat_period

    def counters(self) -> LinkCounters:
        """Frames in and out, failed sends (dropped), bad frames and error frames (corrupted)."""
        return self._link.counters()

    # -- frames in ----------------------------------------------------------------------

    def _on_frame(self, frame: CanFrame) -> None:
        addr = address(frame.arbitration_id)
        axis = self._by_node.get(addr.node_id) if addr is not None else None
        if axis is None:
            return  # another device on the bus
        msg = self._link.count_in(decode_odrive(frame))
        if msg is None:
            return
        now = self._clock.now()
        if isinstance(msg, Heartbeat):
            axis.heartbeat, axis.heartbeat_at = msg, now
            if not msg.axis_error & int(AxisError.WATCHDOG_TIMER_EXPIRED):
                # The axis runs (again): a later watchdog trip needs a new pause to explain.
                axis.paused_since_arm = False
        elif isinstance(msg, EncoderEstimates):
            axis.estimate, axis.estimate_at = msg, now
        # Commands from another host on the bus are not ours to act on.
        self._check_faults()

    # -- health -------------------------------------------------------------------------

    def _alive(self, axis: _Axis, now: float) -> bool:
        return (
            axis.heartbeat_at is not None
            and now - axis.heartbeat_at <= _SILENT_PERIODS * self._heartbeat_period
        )

    def _paused(self, axis: _Axis, now: float) -> bool:
        """Whether a pause in setpoints explains a watchdog trip of ``axis``."""
        if axis.paused_since_arm:
            return True
        since = self._last_send if self._last_send is not None else axis.armed_at
        return since is not None and now - since >= _PAUSE_FRACTION * self._watchdog_timeout

    def _watchdog_tripped(self, axis: _Axis) -> bool:
        hb = axis.heartbeat
        return hb is not None and hb.axis_error == int(AxisError.WATCHDOG_TIMER_EXPIRED)

    def _axis_fault(self, axis: _Axis, now: float) -> str | None:
        """The fault the axis shows right now (heartbeat contents), unlatched."""
        hb = axis.heartbeat
        if hb is None:
            return None
        errors = hb.axis_error
        if errors & int(AxisError.WATCHDOG_TIMER_EXPIRED) and not self._paused(axis, now):
            return "watchdog expired although setpoints kept coming (frames lost?)"
        errors &= ~int(AxisError.WATCHDOG_TIMER_EXPIRED)
        if self._estopped:
            errors &= ~int(AxisError.ESTOP_REQUESTED)  # our own e-stop, shown as estopped
        if errors:
            return f"axis error {describe_axis_error(errors)}"
        if (
            self._is_active()
            and not self._estopped
            and hb.axis_state is not AxisState.CLOSED_LOOP_CONTROL
            and not self._watchdog_tripped(axis)
            and axis.armed_at is not None
            and now - axis.armed_at > 2.0 * self._heartbeat_period + 0.05
        ):
            return f"axis {hb.axis_state.name}, expected CLOSED_LOOP_CONTROL"
        return None

    def _is_active(self) -> bool:
        return self.state is LifecycleState.ACTIVE

    def _link_fault(self, now: float) -> str | None:
        """The link fault right now, unlatched."""
        fault = self._link.faults.describe()
        heard_all = all(a.heartbeat_at is not None for a in self._axes)
        silent_all = not any(self._alive(a, now) for a in self._axes)
        if fault is None and self._link.bus is not None and heard_all and silent_all:
            fault = "no frame from any controller (bus down?)"
        return fault

    def _health(self, now: float) -> DriveHealth:
        controllers = tuple(
            ControllerStatus(
                name=a.name,
                alive=self._alive(a, now),
                fault=a.latched if a.latched is not None else self._axis_fault(a, now),
                last_seen=a.heartbeat_at,
            )
            for a in self._axes
        )
        link = self._link_latched if self._link_latched is not None else self._link_fault(now)
        return DriveHealth(controllers, link, self._estopped)

    def _check_faults(self) -> DriveHealth:
        """Latch new faults, commanding zero on each (zero first); the health after that.

        Faults latch until :meth:`clear_faults`: a controller that comes back or an error
        that goes away by itself does not resume motion unasked. While the axes are being
        armed, answers still in flight from before are not latched.
        """
        now = self._clock.now()
        new = False
        if not self._arming:
            for a in self._axes:
                live = self._axis_fault(a, now)
                if live is None and a.heartbeat_at is not None and not self._alive(a, now):
                    live = "heartbeat lost"
                if live is not None and a.latched is None:
                    a.latched, new = live, True
            link = self._link_fault(now)
            if link is not None and self._link_latched is None:
                self._link_latched, new = link, True
        if new:
            self._command_zero()
        return self._health(now)

    def _unlatch(self) -> None:
        for a in self._axes:
            a.latched = None
        self._link_latched = None

    def health(self) -> DriveHealth:
        """Heartbeat, axis errors, link faults and the e-stop latch (no waiting).

        The first call that notices a new fault commands zero velocity before returning.
        """
        if self.state in (LifecycleState.UNCONFIGURED, LifecycleState.CLOSED):
            return self._health(self._clock.now())
        self._link.pump()
        return self._check_faults()

    # -- frames out ---------------------------------------------------------------------

    def _tx(self, axis: _Axis, msg: OdriveMessage) -> bool:
        return self._link.send(encode_odrive(axis.node_id, msg))

    def _command_zero(self) -> None:
        for axis in self._axes:
            self._tx(axis, SetInputVel(0.0))

    def _arm(self, axis: _Axis, now: float) -> None:
        self._tx(axis, ClearErrors())
        self._tx(axis, SetControllerMode(ControlMode.VELOCITY_CONTROL, InputMode.PASSTHROUGH))
        limit = abs(axis.scale.to_motor(self._velocity_limit))
        self._tx(axis, SetLimits(limit, self._current_limit))
        self._tx(axis, SetAxisState(AxisState.CLOSED_LOOP_CONTROL))
        self._tx(axis, SetInputVel(0.0))
        axis.armed_at = now

    async def _retry(
        self, send: Callable[[_Axis], object], done: Callable[[_Axis], bool]
    ) -> bool:
        """Send to every axis not ``done`` and wait; again each 1.5 heartbeat periods.

        Frames can be lost: an answer that does not come within a heartbeat and a half is
        asked for again, until ``answer_timeout``. No fault latches meanwhile (answers
        still in flight from before the request are not news).
        """
        deadline = self._clock.now() + self._answer_timeout
        self._arming = True
        try:
            while True:
                for axis in self._axes:
                    if not done(axis):
                        send(axis)
                remaining = deadline - self._clock.now()
                if remaining <= 0.0:
                    return False
                wait = min(remaining, 1.5 * self._heartbeat_period)
                if await self._link.wait_until(lambda: all(done(a) for a in self._axes), wait):
                    return True
        finally:
            self._arming = False

    async def _arm_all(self, action: str) -> None:
        start = self._clock.now()
        self._last_send = None

        def armed(axis: _Axis) -> bool:
            hb = axis.heartbeat
            return (
                hb is not None
                and axis.heartbeat_at is not None
                and axis.heartbeat_at > start
                and hb.axis_error == 0
                and hb.axis_state is AxisState.CLOSED_LOOP_CONTROL
            )

        if not await self._retry(lambda a: self._arm(a, self._clock.now()), armed):
            for axis in self._axes:
                self._tx(axis, SetAxisState(AxisState.IDLE))
            raise HalOperationError(
                f"CanDrive: {action}: axes did not reach CLOSED_LOOP_CONTROL within"
                f" {self._answer_timeout} s: {self._describe_axes()}"
            )
        self._unlatch()

    def _describe_axes(self) -> str:
        parts = []
        for a in self._axes:
            hb = a.heartbeat
            if hb is None:
                parts.append(f"{a.name} (node {a.node_id}): no heartbeat")
            else:
                parts.append(
                    f"{a.name} (node {a.node_id}): {hb.axis_state.name},"
                    f" errors {describe_axis_error(hb.axis_error)}"
                )
        fault = self._link.faults.describe()
        return "; ".join(parts) + (f"; link: {fault}" if fault else "")

    # -- lifecycle ----------------------------------------------------------------------

    async def _on_configure(self) -> None:
        self._link.open()
        try:
            for axis in self._axes:
                ok = await self._link.wait_until(_heard(axis), self._answer_timeout)
                if not ok:
                    what = "heartbeat" if axis.heartbeat is None else "encoder estimates"
                    raise HalInitError(
                        f"CanDrive: {axis.name} motor controller (node {axis.node_id}) sent no"
                        f" {what} within {self._answer_timeout} s"
                    )
        except BaseException:
            self._link.close()
            raise
        self._monitor = asyncio.get_running_loop().create_task(self._watch())

    async def _on_activate(self) -> None:
        if self._estopped:
            return  # the e-stop latch holds until clear_faults, which arms the axes
        await self._arm_all("activate")

    async def _on_deactivate(self) -> None:
        self._command_zero()
        for axis in self._axes:
            self._tx(axis, SetAxisState(AxisState.IDLE))
            axis.armed_at = None

    async def _on_close(self) -> None:
        if self._monitor is not None:
            self._monitor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._monitor
            self._monitor = None
        self._link.close()

    async def _watch(self) -> None:
        """Notice silent controllers and bus states between frames (zero first)."""
        while True:
            await self._clock.sleep(self._heartbeat_period / 2.0)
            self._link.pump()
            self._link.poll_state()
            self._check_faults()
            if self._estopped:
                for axis in self._axes:
                    self._tx(axis, Estop())  # repeated: a lost e-stop frame must not matter

    # -- commands -----------------------------------------------------------------------

    async def _send(self, setpoint: WheelSetpoint) -> None:
        left, right = float(setpoint.left), float(setpoint.right)
        if not (math.isfinite(left) and math.isfinite(right)):
            self._command_zero()
            raise HalOperationError(f"CanDrive: setpoint not finite: {setpoint}")
        self._link.pump()
        now = self._clock.now()
        health = self._check_faults()
        if self._estopped:
            for axis in self._axes:
                self._tx(axis, Estop())  # repeated, in case the first one was lost
            raise HalOperationError("CanDrive: e-stopped; clear_faults() first")
        if not health.ok:
            self._command_zero()
            raise HalOperationError("CanDrive: drive faulted: " + "; ".join(health.reasons()))
        for axis in self._axes:
            # The first setpoint after arming counts its pause from the arming: a drive
            # activated well before the loop starts has tripped its watchdog meanwhile.
            since = self._last_send if self._last_send is not None else axis.armed_at
            if since is not None and now - since >= _PAUSE_FRACTION * self._watchdog_timeout:
                axis.paused_since_arm = True
        for axis, speed in zip(self._axes, (left, right), strict=True):
            if self._watchdog_tripped(axis) and now - axis.rearmed_at > self._heartbeat_period:
                # Tripped by the application's own pause: the new setpoint re-arms it.
                self._arm(axis, now)
                axis.rearmed_at = now
            if not self._tx(axis, SetInputVel(axis.scale.to_motor(speed))):
                self._check_faults()
                raise HalOperationError(
                    f"CanDrive: cannot send to the {axis.name} controller:"
                    f" {self._link.faults.describe()}"
                )
        self._last_send = now

    async def _read(self) -> DriveFeedback:
        self._link.pump()
        now = self._clock.now()
        states: list[WheelState] = []
        stale = _SILENT_PERIODS * self._heartbeat_period
        for axis in self._axes:
            est, at = axis.estimate, axis.estimate_at
            if est is None or at is None or now - at > stale:
                raise HalTimeoutError(
                    f"CanDrive: no encoder estimates from the {axis.name} controller"
                    f" (node {axis.node_id}) for {stale:.3g} s"
                )
            states.append(
                WheelState(
                    position=axis.scale.to_wheel(est.pos_estimate),
                    velocity=axis.scale.to_wheel(est.vel_estimate),
                    stamp=at,
                )
            )
        return DriveFeedback(states[0], states[1])

    async def _estop(self) -> None:
        self._estopped = True
        for axis in self._axes:
            self._tx(axis, Estop())

    async def _clear_faults(self) -> None:
        start = self._clock.now()
        link_fault = self._link_latched or self._link.faults.describe()
        self._link.clear_faults()
        was_estopped = self._estopped
        self._estopped = False
        try:
            if self._is_active():
                await self._arm_all("clear_faults")
            else:

                def cleared(axis: _Axis) -> bool:
                    return (
                        axis.heartbeat is not None
                        and axis.heartbeat_at is not None
                        and axis.heartbeat_at > start
                        and axis.heartbeat.axis_error == 0
                    )

                if not await self._retry(lambda a: self._tx(a, ClearErrors()), cleared):
                    raise HalOperationError(
                        f"CanDrive: clear_faults: faults remain: {self._describe_axes()}"
                    )
                self._unlatch()
        except HalError:
            self._estopped = was_estopped
            if link_fault is not None and self._link_latched is None:
                self._link_latched = f"{link_fault} (not recovered)"
            raise
        self._last_send = None


# --------------------------------------------------------------------------------------
# Sonars


def _mount(value: SonarMount | Mapping[str, Any]) -> SonarMount:
    if isinstance(value, SonarMount):
        return value
    return SonarMount(
        name=str(value["name"]), x=float(value["x"]), y=float(value["y"]),
        theta=float(value["theta"]),
    )


class CanSonars(Sonars):
    """The Yamabico sonar board on CAN (messages of ``yamabico.dbc``).

    Parameters
    ----------
    mounts
        Mounting pose of every transducer, in the board's index order (transducer ``i`` is
        ``mounts[i]``); SonarMount objects or mappings with name, x, y, theta.
    interface, channel, bitrate, **bus_options
        python-can configuration of the bus to open.
    bus
        An existing bus instead (not shut down on close); not shared with another device.
    sonar_node
        Node id of the board (frames ``node << 5 | cmd``).
    ping_period
        Ping cycle period requested from the board [s], at least 0.01.
    max_range
        Range beyond which the board reports OUT_OF_RANGE [m].
    heartbeat_period
        The board's heartbeat period [s]; silent for 3 periods means dead.
    answer_timeout
        How long configure / activate wait for the board [s].
    clock, poll_receive
        As for :class:`CanDrive`.
    """

    def __init__(
        self,
        *,
        mounts: Sequence[SonarMount | Mapping[str, Any]],
        interface: str | None = None,
        channel: Any = None,
        bitrate: int | None = None,
        bus: can.BusABC | None = None,
        sonar_node: int = DEFAULT_SONAR_NODE,
        ping_period: float = 0.05,
        max_range: float = 3.0,
        heartbeat_period: float = 0.1,
        answer_timeout: float = 1.0,
        clock: Clock | None = None,
        poll_receive: bool = False,
        **bus_options: Any,
    ) -> None:
        super().__init__()
        self._mounts = tuple(_mount(m) for m in mounts)
        if not 1 <= len(self._mounts) <= MAX_TRANSDUCERS:
            raise ValueError(
                f"CanSonars needs 1..{MAX_TRANSDUCERS} mounts, got {len(self._mounts)}"
            )
        self._node = _node("sonar_node", sonar_node)
        self._ping_ms = round(_positive("ping_period", ping_period) * 1000.0)
        if not 10 <= self._ping_ms <= 0xFFFF:
            raise ValueError(f"ping_period must be in 0.01..65.535 s, got {ping_period}")
        self._max_range_mm = round(_positive("max_range", max_range) * 1000.0)
        if self._max_range_mm > 0xFFFF:
            raise ValueError(f"max_range must be at most 65.535 m, got {max_range}")
        self._heartbeat_period = _positive("heartbeat_period", heartbeat_period)
        self._answer_timeout = _positive("answer_timeout", answer_timeout)
        config = _bus_config("CanSonars", bus, interface, channel, bitrate, bus_options)
        self._clock = _default_clock(clock)
        self._link = _CanLink("CAN sonar board", bus, config, self._on_frame, self._clock,
                              poll_receive)
        self._heartbeat: SonarHeartbeat | None = None
        self._heartbeat_at: float | None = None
        self._latest: list[SonarReading | None] = [None] * len(self._mounts)

    @property
    def mounts(self) -> tuple[SonarMount, ...]:
        """Mounting pose of every transducer, in index order."""
        return self._mounts

    def counters(self) -> LinkCounters:
        """Frames in and out, failed sends (dropped), bad and error frames (corrupted)."""
        return self._link.counters()

    @property
    def board_alive(self) -> bool:
        """A board heartbeat arrived within 3 heartbeat periods."""
        self._link.pump()
        at = self._heartbeat_at
        return at is not None and self._clock.now() - at <= _SILENT_PERIODS * self._heartbeat_period

    def _on_frame(self, frame: CanFrame) -> None:
        addr = address(frame.arbitration_id)
        if addr is None or addr.node_id != self._node:
            return
        msg = self._link.count_in(decode_sonar_frame(frame))
        if msg is None:
            return
        now = self._clock.now()
        if isinstance(msg, SonarHeartbeat):
            self._heartbeat, self._heartbeat_at = msg, now
        elif isinstance(msg, SonarRange):
            if msg.index >= len(self._mounts):
                return  # a transducer we were not told about
            status = _SONAR_STATUS[msg.status]
            ok = status is SonarStatus.OK
            self._latest[msg.index] = SonarReading(
                index=msg.index,
                range=msg.range_mm / 1000.0 if ok else None,
                status=status,
                stamp=now - msg.age_ms / 1000.0,
            )

    def _send_config(self, mask: int) -> bool:
        config = SonarConfig(mask, self._ping_ms, self._max_range_mm)
        return self._link.send(encode_sonar_frame(self._node, config))

    async def _on_configure(self) -> None:
        self._link.open()
        try:
            if not await self._link.wait_until(
                lambda: self._heartbeat is not None, self._answer_timeout
            ):
                raise HalInitError(
                    f"CanSonars: sonar board (node {self._node}) sent no heartbeat within"
                    f" {self._answer_timeout} s"
                )
            assert self._heartbeat is not None
            fitted = self._heartbeat.transducer_count
            if fitted < len(self._mounts):
                raise HalInitError(
                    f"CanSonars: sonar board (node {self._node}) has {fitted} transducers,"
                    f" {len(self._mounts)} mounts were given"
                )
        except BaseException:
            self._link.close()
            raise

    async def _on_activate(self) -> None:
        self._latest = [None] * len(self._mounts)  # a complete scan after this moment
        mask = (1 << len(self._mounts)) - 1

        def complete() -> bool:
            rejected = self._heartbeat is not None and bool(
                self._heartbeat.error_flags & int(SonarBoardError.CONFIG_REJECTED)
            )
            return not rejected and all(r is not None for r in self._latest)

        timeout = self._answer_timeout + 3 * self._ping_ms / 1000.0
        deadline = self._clock.now() + timeout
        # Sent again until a scan is complete: the config frame may be lost.
        retry = max(3 * self._ping_ms / 1000.0, 1.5 * self._heartbeat_period)
        while True:
            if not self._send_config(mask):
                raise HalOperationError(
                    f"CanSonars: cannot configure the board: {self._link.faults.describe()}"
                )
            remaining = deadline - self._clock.now()
            if await self._link.wait_until(complete, min(retry, max(remaining, 0.0))):
                return
            if self._clock.now() >= deadline:
                break
        missing = [self._mounts[i].name for i, r in enumerate(self._latest) if r is None]
        raise HalTimeoutError(
            f"CanSonars: no complete scan from the sonar board (node {self._node}) within"
            f" {timeout:.3g} s; missing: {', '.join(missing) or 'none (config rejected)'}"
        )

    async def _on_deactivate(self) -> None:
        self._send_config(0)

    async def _on_close(self) -> None:
        self._link.close()

    async def _read(self) -> SonarScan:
        if not self.board_alive:
            raise HalTimeoutError(
                f"CanSonars: sonar board (node {self._node}) silent for"
                f" {_SILENT_PERIODS * self._heartbeat_period:.3g} s"
            )
        fault = self._link.faults.describe()
        if fault is not None:
            raise HalOperationError(f"CanSonars: link fault: {fault}")
        hb = self._heartbeat
        if hb is not None and hb.board_state is SonarBoardState.FAULT:
            raise HalOperationError(
                f"CanSonars: sonar board (node {self._node}) in FAULT, flags"
                f" {SonarBoardError(hb.error_flags)!r}"
            )
        readings = tuple(r for r in self._latest if r is not None)
        if len(readings) != len(self._mounts):  # activation waits for a complete scan
            raise HalOperationError("CanSonars: no complete scan yet")
        return SonarScan(readings)
