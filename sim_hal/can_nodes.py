"""Simulated CAN devices: two ODrive axes (CANSimple) and the sonar board, on python-can.

The nodes speak the frames of ``hal/yamabico.dbc`` (through :mod:`hal.can_codec`) on a
python-can bus (interface ``"virtual"`` in tests) and drive a :class:`SimRobot` stepped by a
:class:`SimRunner`, so :class:`hal.can_backend.CanDrive` and
:class:`hal.can_backend.CanSonars` talk to them exactly as to the real devices.

ODrive conventions kept (firmware 0.6.x):

- a heartbeat every ``heartbeat_period`` and Get_Encoder_Estimates every
  ``encoder_period`` (the cyclic messages of ``axis.config.can``);
- axis states IDLE and CLOSED_LOOP_CONTROL; Set_Axis_State(CLOSED_LOOP_CONTROL) is refused
  (procedure result INVALID_STATE) while an axis error is set;
- the watchdog: in closed loop, no Set_Input_Vel within ``watchdog_timeout`` disarms the
  axis (IDLE) with WATCHDOG_TIMER_EXPIRED;
- Estop disarms with ESTOP_REQUESTED; Clear_Errors clears every error;
- a stalled motor (``FaultSet.motor_stall``) disarms with CURRENT_LIMIT_VIOLATION;
- an IDLE axis lets its wheel run down (target zero, the robot decelerates at its limit).

Transport faults of the robot's :class:`FaultSet` act on every frame between the nodes and
the bus: ``frame_loss`` (each direction), ``latency`` (each direction) and ``bus_off`` (no
frame passes; an error frame CAN_ERR_BUSOFF is reported to the host, and CAN_ERR_RESTARTED
when the fault goes away).

Clocks
------
By default everything runs on the wall clock and frames are handed over by python-can
notifiers (receive threads). With ``clock=VirtualClock()`` the simulation runs in virtual
time: a notifier's thread would deliver a frame at a wall-clock moment the virtual clock
knows nothing of, so nobody uses one. The nodes read the frames waiting in their bus on
a timer every ``poll_period`` of simulated time (a host frame reaches a node at most that
late), and the host devices made by :meth:`SimCanRobot.drive` and
:meth:`SimCanRobot.sonars` run on the same clock with ``poll_receive`` (they read theirs
whenever they are used; see :mod:`hal.can_backend`). The runner free-runs (time jumps to
the next sleeper's deadline whenever every task waits) until :meth:`SimCanRobot.stepped`
hands out a :class:`SimStepClock`, whose ``sleep(dt)`` is the only thing that moves time:
the application's loop then decides when simulated time passes, and no time passes while
it waits for anything else (a planner, say: while the planner holds the clock, ``sleep``
does not begin). python-can's virtual bus puts a sent frame
into every other bus's queue at once, in the sender's thread, so this is deterministic.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import uuid
from collections.abc import AsyncIterator, Callable
from typing import Any

import can

from hal.base import Device
from hal.can_backend import (
    CAN_ERR_BUSOFF,
    CAN_ERR_RESTARTED,
    CanDrive,
    CanSonars,
    frame_of,
    message_of,
    start_notifier,
    stop_notifier,
)
from hal.can_codec import (
    DEFAULT_SONAR_NODE,
    MAX_TRANSDUCERS,
    AxisError,
    AxisState,
    CanFrame,
    ClearErrors,
    ControlMode,
    EncoderEstimates,
    Estop,
    Heartbeat,
    ProcedureResult,
    SetAxisState,
    SetControllerMode,
    SetInputVel,
    SetLimits,
    SonarBoardError,
    SonarBoardState,
    SonarConfig,
    SonarHeartbeat,
    SonarMessage,
    SonarRange,
    SonarRangeStatus,
    WheelScale,
    address,
    decode_odrive,
    decode_sonar_frame,
    encode_odrive,
    encode_sonar_frame,
)
from hal.clock import Clock, Hold, Holds, MonotonicClock
from hal.types import SonarStatus
from planner.geometry import Pose
from sim_hal.clock import VirtualClock
from sim_hal.faults import WHEELS, FaultSet
from sim_hal.inproc import AsyncService, SimRunner
from sim_hal.robot import SimConfig, SimRobot, WorldLike

__all__ = ["SimCanDrive", "SimCanPort", "SimCanRobot", "SimCanSonars", "SimOdriveNode",
           "SimSonarBoard", "SimStepClock"]

_MIN_PING_MS = 10


class SimCanPort:
    """The nodes' side of the bus: one python-can bus plus the transport faults.

    Parameters
    ----------
    runner
        The simulation (its clock times the latency).
    bus
        The nodes' bus; frames from the host arrive on it, the nodes' frames leave by it.
    faults
        The transport faults to apply (read at every frame).
    seed
        Seed of the frame-loss draws.
    poll_period
        ``None``: frames are handed over by a notifier (wall clock). A period [s] of the
        runner's clock: they are read from the bus on a timer this often (virtual time).
    """

    def __init__(
        self,
        runner: SimRunner,
        bus: can.BusABC,
        faults: FaultSet,
        seed: int = 0,
        poll_period: float | None = None,
    ) -> None:
        if poll_period is not None and not (math.isfinite(poll_period) and poll_period > 0.0):
            raise ValueError(f"poll_period must be positive, got {poll_period!r}")
        self.runner = runner
        self.bus = bus
        self.faults = faults
        self.poll_period = poll_period
        self._rng = random.Random(seed)
        self._handlers: dict[int, Callable[[CanFrame], None]] = {}
        self._notifier: can.Notifier | None = None
        self._poll_generation = 0
        self._polling = False
        self._bus_off_reported = False
        self.frames_lost = 0

    def attach(self, node_id: int, handler: Callable[[CanFrame], None]) -> None:
        """Deliver frames addressed to ``node_id`` to ``handler``."""
        self._handlers[node_id] = handler

    def start(self) -> None:
        """Start receiving (in the running loop, or on the runner's timer)."""
        if self.poll_period is not None:
            if not self._polling:
                self._polling = True
                self._poll_generation += 1
                gen = self._poll_generation
                self.runner.call_at(self.runner.now(), lambda: self._poll_tick(gen))
            return
        if self._notifier is None:
            self._notifier = start_notifier(self.bus, self._received)

    def stop(self) -> None:
        """Stop receiving."""
        self._polling = False
        stop_notifier(self._notifier)
        self._notifier = None

    def _poll_tick(self, generation: int) -> None:
        if not self._polling or generation != self._poll_generation:
            return  # stopped (and maybe started again with a timer of its own)
        self.pump()
        assert self.poll_period is not None
        self.runner.call_at(self.runner.now() + self.poll_period,
                            lambda: self._poll_tick(generation))

    def pump(self) -> None:
        """Handle every frame waiting in the bus now."""
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except can.CanError:
                return
            if msg is None:
                return
            self._received(msg)

    def _passes(self) -> bool:
        if self.faults.bus_off:
            return False
        if self.faults.frame_loss > 0.0 and self._rng.random() < self.faults.frame_loss:
            self.frames_lost += 1
            return False
        return True

    def _received(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_extended_id or not self._passes():
            return
        frame = frame_of(msg)
        addr = address(frame.arbitration_id)
        handler = self._handlers.get(addr.node_id) if addr is not None else None
        if handler is None:
            return
        self.runner.sync()  # the physics catch up to the frame's arrival
        if self.faults.latency > 0.0:
            self.runner.call_at(self.runner.now() + self.faults.latency, lambda: handler(frame))
        else:
            handler(frame)

    def send(self, frame: CanFrame) -> None:
        """Transmit a node's frame (subject to the faults)."""
        if not self._passes():
            return
        if self.faults.latency > 0.0:
            self.runner.call_at(self.runner.now() + self.faults.latency, lambda: self._tx(frame))
        else:
            self._tx(frame)

    def _tx(self, frame: CanFrame) -> None:
        with contextlib.suppress(can.CanError):
            self.bus.send(message_of(frame))

    def report_bus_state(self) -> None:
        """Emit the host controller's error frame when bus-off begins or ends."""
        if self.faults.bus_off == self._bus_off_reported:
            return
        self._bus_off_reported = self.faults.bus_off
        cls = CAN_ERR_BUSOFF if self.faults.bus_off else CAN_ERR_RESTARTED
        msg = can.Message(arbitration_id=cls, data=bytes(8), is_error_frame=True,
                          is_extended_id=False)
        with contextlib.suppress(can.CanError):
            self.bus.send(msg)


class SimOdriveNode:
    """One simulated ODrive axis driving one wheel of the robot.

    Parameters
    ----------
    runner
        The simulation.
    port
        Where the node's frames come and go.
    node_id
        CANSimple node id.
    wheel
        ``"left"`` or ``"right"``.
    scale
        The wheel's radius, gear ratio and motor sign (as configured on the host).
    heartbeat_period, encoder_period
        Periods of the cyclic Heartbeat and Get_Encoder_Estimates [s].
    watchdog_timeout
        Axis watchdog timeout [s]; ``None`` disables the watchdog.
    """

    def __init__(
        self,
        runner: SimRunner,
        port: SimCanPort,
        node_id: int,
        wheel: str,
        scale: WheelScale,
        *,
        heartbeat_period: float = 0.1,
        encoder_period: float = 0.01,
        watchdog_timeout: float | None = 0.25,
    ) -> None:
        if wheel not in WHEELS:
            raise ValueError(f"wheel must be 'left' or 'right', got {wheel!r}")
        self.runner = runner
        self.port = port
        self.node_id = node_id
        self.wheel = wheel
        self.scale = scale
        self.heartbeat_period = heartbeat_period
        self.encoder_period = encoder_period
        self.watchdog_timeout = watchdog_timeout
        self.axis_state = AxisState.IDLE
        self.axis_error = 0
        self.procedure_result = ProcedureResult.SUCCESS
        self.control_mode = ControlMode.VELOCITY_CONTROL
        self.input_vel = 0.0  # [rev/s]
        self.vel_limit = math.inf  # [rev/s]
        self.silent = False
        self.frames_handled = 0
        self.fed_at = 0.0  # last Set_Input_Vel (or arming) [s, runner clock]
        self.disarmed_at: float | None = None  # last disarm by an error [s, runner clock]
        self._running = False
        port.attach(node_id, self._on_frame)

    # -- scheduling ---------------------------------------------------------------------

    def start(self) -> None:
        """Begin the cyclic messages and the watchdog checks."""
        if self._running:
            return
        self._running = True
        now = self.runner.now()
        self.runner.call_at(now, self._heartbeat_tick)
        self.runner.call_at(now, self._encoder_tick)

    def stop(self) -> None:
        """End the cyclic messages (the timers lapse)."""
        self._running = False

    def _heartbeat_tick(self) -> None:
        if not self._running:
            return
        self._send(Heartbeat(self.axis_error, self.axis_state, self.procedure_result))
        self.runner.call_at(self.runner.now() + self.heartbeat_period, self._heartbeat_tick)

    def _encoder_tick(self) -> None:
        if not self._running:
            return
        self._supervise()
        left, right = self.runner.robot.wheel_state()
        w = left if self.wheel == "left" else right
        pos, vel = self.scale.to_motor(w.position), self.scale.to_motor(w.velocity)
        self._send(EncoderEstimates(pos, vel))
        self.runner.call_at(self.runner.now() + self.encoder_period, self._encoder_tick)

    def _supervise(self) -> None:
        if self.axis_state is not AxisState.CLOSED_LOOP_CONTROL:
            return
        now = self.runner.now()
        if self.watchdog_timeout is not None and now - self.fed_at > self.watchdog_timeout:
            self._disarm(AxisError.WATCHDOG_TIMER_EXPIRED)
            return
        stall = self.runner.robot.controller_faults()[WHEELS.index(self.wheel)]
        if stall is not None:
            self._disarm(AxisError.CURRENT_LIMIT_VIOLATION)

    # -- axis ---------------------------------------------------------------------------

    def _set_target(self, speed: float) -> None:
        left, right = self.runner.robot.targets
        if self.wheel == "left":
            self.runner.robot.command(speed, right)
        else:
            self.runner.robot.command(left, speed)

    def _disarm(self, error: AxisError) -> None:
        self.axis_error |= int(error)
        self.axis_state = AxisState.IDLE
        self.disarmed_at = self.runner.now()
        self.procedure_result = ProcedureResult.DISARMED
        self._set_target(0.0)

    def _apply_input(self) -> None:
        if self.axis_state is AxisState.CLOSED_LOOP_CONTROL and (
            self.control_mode is ControlMode.VELOCITY_CONTROL
        ):
            turns = max(-self.vel_limit, min(self.vel_limit, self.input_vel))
            self._set_target(self.scale.to_wheel(turns))
        else:
            self._set_target(0.0)

    def _on_frame(self, frame: CanFrame) -> None:
        if self.silent:
            return
        msg = decode_odrive(frame)
        if msg is None:
            return
        self.frames_handled += 1
        match msg:
            case Estop():
                self._disarm(AxisError.ESTOP_REQUESTED)
            case ClearErrors():
                self.axis_error = 0
                self.procedure_result = ProcedureResult.SUCCESS
            case SetAxisState(requested_state=AxisState.CLOSED_LOOP_CONTROL):
                if self.axis_error:
                    self.procedure_result = ProcedureResult.INVALID_STATE
                else:
                    self.axis_state = AxisState.CLOSED_LOOP_CONTROL
                    self.procedure_result = ProcedureResult.SUCCESS
                    self.input_vel = 0.0
                    self.fed_at = self.runner.now()
                self._apply_input()
            case SetAxisState(requested_state=AxisState.IDLE):
                self.axis_state = AxisState.IDLE
                self._apply_input()
            case SetAxisState():
                self.procedure_result = ProcedureResult.INVALID_STATE
            case SetControllerMode():
                self.control_mode = msg.control_mode
                self._apply_input()
            case SetLimits():
                self.vel_limit = abs(msg.velocity_limit)
                self._apply_input()
            case SetInputVel():
                self.input_vel = msg.input_vel
                self.fed_at = self.runner.now()
                self._apply_input()
            case _:
                pass  # messages an ODrive sends, not receives

    def _send(self, msg: Heartbeat | EncoderEstimates) -> None:
        if not self.silent:
            self.port.send(encode_odrive(self.node_id, msg))


class SimSonarBoard:
    """The simulated sonar board: pings the robot's transducers and reports ranges.

    Parameters
    ----------
    runner
        The simulation.
    port
        Where the board's frames come and go.
    node_id
        The board's node id.
    heartbeat_period
        Period of Sonar_Heartbeat [s].
    """

    def __init__(
        self,
        runner: SimRunner,
        port: SimCanPort,
        node_id: int = DEFAULT_SONAR_NODE,
        *,
        heartbeat_period: float = 0.1,
    ) -> None:
        self.runner = runner
        self.port = port
        self.node_id = node_id
        self.heartbeat_period = heartbeat_period
        self.transducer_count = min(len(runner.robot.mounts), MAX_TRANSDUCERS)
        self.enable_mask = 0
        self.ping_period = 0.05
        self.max_range_mm = 0xFFFF
        self.error_flags = 0
        self.silent = False
        self._hb_seq = 0
        self._ping_seq = 0
        self._running = False
        self._ping_generation = 0
        port.attach(node_id, self._on_frame)

    @property
    def board_state(self) -> SonarBoardState:
        """RUNNING while any transducer is enabled, STOPPED otherwise."""
        return SonarBoardState.RUNNING if self.enable_mask else SonarBoardState.STOPPED

    def start(self) -> None:
        """Begin the heartbeats."""
        if self._running:
            return
        self._running = True
        self.runner.call_at(self.runner.now(), self._heartbeat_tick)

    def stop(self) -> None:
        """End heartbeats and pings."""
        self._running = False
        self._ping_generation += 1

    def _send(self, msg: SonarMessage) -> None:
        if not self.silent:
            self.port.send(encode_sonar_frame(self.node_id, msg))

    def _heartbeat_tick(self) -> None:
        if not self._running:
            return
        self._send(SonarHeartbeat(self.board_state, self.error_flags, self.transducer_count,
                                  self._hb_seq))
        self._hb_seq = (self._hb_seq + 1) & 0xFF
        self.runner.call_at(self.runner.now() + self.heartbeat_period, self._heartbeat_tick)

    def _ping_tick(self, generation: int) -> None:
        if not self._running or generation != self._ping_generation or not self.enable_mask:
            return
        scan = self.runner.robot.sonar_scan()
        for reading in scan.readings[: self.transducer_count]:
            if not self.enable_mask >> reading.index & 1:
                continue
            status, mm = SonarRangeStatus.NO_ECHO, 0
            if reading.status is SonarStatus.OUT_OF_RANGE:
                status = SonarRangeStatus.OUT_OF_RANGE
            elif reading.status is SonarStatus.OK and reading.range is not None:
                mm = max(1, round(reading.range * 1000.0))
                status = SonarRangeStatus.OK
                if mm > self.max_range_mm:
                    status, mm = SonarRangeStatus.OUT_OF_RANGE, 0
            self._send(SonarRange(reading.index, status, mm, self._ping_seq, 0))
        self._ping_seq = (self._ping_seq + 1) & 0xFFFF
        self.runner.call_at(self.runner.now() + self.ping_period,
                            lambda: self._ping_tick(generation))

    def _on_frame(self, frame: CanFrame) -> None:
        if self.silent:
            return
        msg = decode_sonar_frame(frame)
        if not isinstance(msg, SonarConfig):
            return
        fitted = (1 << self.transducer_count) - 1
        if msg.ping_period_ms < _MIN_PING_MS or msg.enable_mask & ~fitted:
            self.error_flags |= int(SonarBoardError.CONFIG_REJECTED)
            return
        self.error_flags &= ~int(SonarBoardError.CONFIG_REJECTED)
        was_enabled = bool(self.enable_mask)
        self.enable_mask = msg.enable_mask
        self.ping_period = msg.ping_period_ms / 1000.0
        self.max_range_mm = msg.max_range_mm
        if self.enable_mask and not was_enabled:
            self._ping_generation += 1
            generation = self._ping_generation
            self.runner.call_at(self.runner.now(), lambda: self._ping_tick(generation))


class SimStepClock:
    """Time of a :class:`SimRunner` that moves only when this clock is slept on.

    ``sleep(dt)`` steps the physics, the nodes' timers and every task sleeping on the
    runner's :class:`VirtualClock` (in deadline order) by ``dt``; see the module docstring.
    While a :meth:`hold` is held, ``sleep`` waits (wall time) for its release first, so no
    simulated time passes meanwhile.

    Parameters
    ----------
    runner
        A runner on a virtual clock, not free-running.
    """

    def __init__(self, runner: SimRunner) -> None:
        self.runner = runner
        self._holds = Holds()

    def now(self) -> float:
        """Simulated time [s]."""
        return self.runner.clock.now()

    def hold(self) -> Hold:
        """Keep simulated time still until the hold is released (class docstring)."""
        return self._holds.hold()

    async def sleep(self, dt: float) -> None:
        """Let ``dt`` [s] of simulated time pass (yields once when ``dt <= 0``)."""
        await self._holds.wait()
        if dt > 0.0:
            await self.runner.advance(dt)
        else:
            await asyncio.sleep(0)


class SimCanRobot(AsyncService):
    """A simulated robot with two ODrive nodes and a sonar board on a virtual CAN bus.

    Owns the :class:`SimRobot`, the :class:`SimRunner` that steps it (on the wall clock,
    or in virtual time: module docstring), the nodes and their bus. Use as
    ``async with SimCanRobot(...) as sim:`` and make the host devices with :meth:`drive`
    and :meth:`sonars`.

    Parameters
    ----------
    robot
        The robot; by default one from ``world``, ``start``, ``config``, ``seed``, ``faults``.
    channel
        Virtual bus channel; a fresh unique one by default.
    interface
        python-can interface of the nodes' bus (``"virtual"``).
    left_node, right_node, sonar_node
        Node ids.
    gear_ratio
        Motor turns per wheel turn.
    left_sign, right_sign
        Motor signs (as :class:`hal.can_backend.CanDrive`'s defaults).
    heartbeat_period, encoder_period, watchdog_timeout
        ODrive settings [s] (see :class:`SimOdriveNode`).
    sonar_heartbeat_period
        The board's heartbeat period [s].
    clock
        ``None`` or a :class:`~hal.clock.MonotonicClock`: the wall clock. A
        :class:`VirtualClock`: virtual time (module docstring).
    poll_period
        Virtual time only: how often the nodes read the frames waiting in their bus [s].
    """

    def __init__(
        self,
        robot: SimRobot | None = None,
        *,
        world: WorldLike | None = None,
        start: Pose | None = None,
        config: SimConfig | None = None,
        seed: int = 0,
        faults: FaultSet | str | None = None,
        channel: str | None = None,
        interface: str = "virtual",
        left_node: int = 0,
        right_node: int = 1,
        sonar_node: int = DEFAULT_SONAR_NODE,
        gear_ratio: float = 1.0,
        left_sign: float = 1.0,
        right_sign: float = -1.0,
        heartbeat_period: float = 0.1,
        encoder_period: float = 0.01,
        watchdog_timeout: float = 0.25,
        sonar_heartbeat_period: float = 0.1,
        clock: Clock | None = None,
        poll_period: float = 0.001,
    ) -> None:
        if robot is None:
            robot = SimRobot.from_options(world, start, config, seed, faults)
        self.robot = robot
        self.clock: Clock = clock if clock is not None else MonotonicClock(finish=0.0)
        self.virtual = isinstance(self.clock, VirtualClock)
        self.runner = SimRunner(robot, self.clock, free_run=self.virtual)
        self.interface = interface
        self.channel = channel if channel is not None else f"yamabico-sim-{uuid.uuid4().hex}"
        self.bus = can.Bus(interface=interface, channel=self.channel)
        self.port = SimCanPort(self.runner, self.bus, robot.faults, seed,
                               poll_period if self.virtual else None)
        radius = robot.config.wheel_radius
        self.gear_ratio = gear_ratio
        self.left_sign, self.right_sign = left_sign, right_sign
        self.heartbeat_period = heartbeat_period
        self.watchdog_timeout = watchdog_timeout
        self.sonar_heartbeat_period = sonar_heartbeat_period
        self.left = SimOdriveNode(
            self.runner, self.port, left_node, "left", WheelScale(radius, gear_ratio, left_sign),
            heartbeat_period=heartbeat_period, encoder_period=encoder_period,
            watchdog_timeout=watchdog_timeout,
        )
        self.right = SimOdriveNode(
            self.runner, self.port, right_node, "right",
            WheelScale(radius, gear_ratio, right_sign),
            heartbeat_period=heartbeat_period, encoder_period=encoder_period,
            watchdog_timeout=watchdog_timeout,
        )
        self.sonar_board = SimSonarBoard(
            self.runner, self.port, sonar_node, heartbeat_period=sonar_heartbeat_period
        )
        self._started = False
        self._closed = False

    @property
    def faults(self) -> FaultSet:
        """The robot's (mutable) fault set, transport faults included."""
        return self.robot.faults

    def node(self, wheel: str) -> SimOdriveNode:
        """The node driving ``wheel`` (``"left"``/``"right"``)."""
        if wheel not in WHEELS:
            raise ValueError(f"wheel must be 'left' or 'right', got {wheel!r}")
        return self.left if wheel == "left" else self.right

    async def start(self) -> None:
        """Start stepping the physics and the nodes (idempotent)."""
        if self._closed:
            raise RuntimeError("SimCanRobot was stopped; make a new one")
        if self._started:
            return
        self._started = True
        await self.runner.start()
        self.port.start()
        for device in (self.left, self.right, self.sonar_board):
            device.start()
        self.runner.call_at(self.runner.now(), self._bus_tick)

    def _bus_tick(self) -> None:
        if not self._started:
            return
        self.port.report_bus_state()
        self.runner.call_at(self.runner.now() + 0.01, self._bus_tick)

    @contextlib.asynccontextmanager
    async def stepped(self) -> AsyncIterator[SimStepClock]:
        """Virtual time only: stop free-running; time then moves only through the clock given.

        Free-running resumes on exit (so that the host devices can still wait for answers
        while they are shut down).

        Raises
        ------
        RuntimeError
            On the wall clock, or before :meth:`start`.
        """
        if not self.virtual or not self._started:
            raise RuntimeError("SimCanRobot.stepped() needs a started simulation in virtual time")
        await self.runner.stop()
        try:
            yield SimStepClock(self.runner)
        finally:
            if self._started:
                await self.runner.start()

    async def stop(self) -> None:
        """Stop the nodes, the physics and the bus (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._started = False
        for device in (self.left, self.right, self.sonar_board):
            device.stop()
        self.port.stop()
        await self.runner.stop()
        with contextlib.suppress(Exception):
            self.bus.shutdown()

    def drive_options(self) -> dict[str, Any]:
        """Keyword arguments of a :class:`CanDrive` matching these nodes."""
        return {
            "interface": self.interface,
            "channel": self.channel,
            "left_node": self.left.node_id,
            "right_node": self.right.node_id,
            "wheel_radius": self.robot.config.wheel_radius,
            "gear_ratio": self.gear_ratio,
            "left_sign": self.left_sign,
            "right_sign": self.right_sign,
            "heartbeat_period": self.heartbeat_period,
            "watchdog_timeout": self.watchdog_timeout,
            # Five heartbeats: ample for the simulated nodes, and failures show quickly.
            "answer_timeout": 5.0 * self.heartbeat_period,
            **self._time_options(),
        }

    def _time_options(self) -> dict[str, Any]:
        if not self.virtual:
            return {}
        return {"clock": self.clock, "poll_receive": True}

    def sonar_options(self) -> dict[str, Any]:
        """Keyword arguments of a :class:`CanSonars` matching the board."""
        return {
            "interface": self.interface,
            "channel": self.channel,
            "mounts": self.robot.mounts,
            "sonar_node": self.sonar_board.node_id,
            "max_range": self.robot.config.sonar_max_range,
            "heartbeat_period": self.sonar_heartbeat_period,
            "answer_timeout": 5.0 * self.sonar_heartbeat_period,
            **self._time_options(),
        }

    def drive(self, **overrides: Any) -> CanDrive:
        """A host :class:`CanDrive` on its own bus object on this channel."""
        return CanDrive(**{**self.drive_options(), **overrides})

    def sonars(self, **overrides: Any) -> CanSonars:
        """A host :class:`CanSonars` on its own bus object on this channel."""
        return CanSonars(**{**self.sonar_options(), **overrides})


_SIM_KEYS = ("world", "start", "config", "seed", "faults")


class _OnSimBus(Device):
    """What both ``"sim-can"`` backends add to their CAN device: the simulation they use.

    Listed before the CAN device class among the bases, so its hooks wrap the device's:
    the simulation starts before the device configures and, when made here, stops after
    the device closed.
    """

    sim: SimCanRobot
    _owns_sim: bool

    def _take_sim(self, sim: SimCanRobot | None, options: dict[str, Any]) -> None:
        """Use ``sim``, or make one from the simulation keys popped off ``options``."""
        sim_options = {k: options.pop(k) for k in _SIM_KEYS if k in options}
        if sim is not None and sim_options:
            raise ValueError(
                f"{type(self).__name__}: {sorted(sim_options)} apply only without sim="
            )
        self._owns_sim = sim is None
        self.sim = sim if sim is not None else SimCanRobot(**sim_options)

    async def _on_configure(self) -> None:
        await self.sim.start()
        await super()._on_configure()  # type: ignore[safe-super]  # the CAN device's

    async def _on_close(self) -> None:
        try:
            await super()._on_close()  # type: ignore[safe-super]  # the CAN device's
        finally:
            if self._owns_sim:
                await self.sim.stop()


class SimCanDrive(_OnSimBus, CanDrive):
    """Backend ``"sim-can"``: a :class:`CanDrive` on a simulated bus.

    Parameters
    ----------
    sim
        The simulation to talk to (shared with a :class:`SimCanSonars`); by default one is
        made from ``sim_options`` and started on configure, stopped on close.
    **options
        ``CanDrive`` options overriding those matching the simulation; ``world``,
        ``start``, ``config``, ``seed``, ``faults`` go to the simulation it makes.
    """

    def __init__(self, sim: SimCanRobot | None = None, **options: Any) -> None:
        self._take_sim(sim, options)
        CanDrive.__init__(self, **{**self.sim.drive_options(), **options})


class SimCanSonars(_OnSimBus, CanSonars):
    """Backend ``"sim-can"``: a :class:`CanSonars` on a simulated bus (see SimCanDrive)."""

    def __init__(self, sim: SimCanRobot | None = None, **options: Any) -> None:
        self._take_sim(sim, options)
        CanSonars.__init__(self, **{**self.sim.sonar_options(), **options})
