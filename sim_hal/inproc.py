"""The in-process simulated backend: :class:`SimDrive` and :class:`SimSonars` on a SimRobot.

A :class:`SimRunner` owns the robot and a clock and steps the physics at its rate (1 kHz by
default). With a :class:`~sim_hal.clock.VirtualClock` time moves only when asked: by
:meth:`SimRunner.advance` (tests) or, with ``free_run=True``, by a background task that
jumps to the next sleeper's deadline whenever every task is waiting on the clock (a
mission loop then runs as fast as the host allows). With a wall clock
(:class:`~hal.clock.MonotonicClock`) a background task keeps the physics in step with it.

The drive keeps the conventions of the real motor controllers:

- setpoints must keep coming: ``watchdog_timeout`` [s] after the last setpoint the
  controllers command zero (not a fault; the next setpoint moves the wheels again);
- the controllers send heartbeats every ``heartbeat_period`` [s]; a controller silent for
  three periods is a fault;
- a fault (silent controller, stalled motor, broken link) commands zero first, then shows in
  :meth:`SimDrive.health`, and latches: setpoints are refused with
  :class:`~hal.errors.HalOperationError` until :meth:`~hal.base.Drive.clear_faults`
  succeeds once the cause is gone;
- the e-stop latches the same way.

``FaultSet.motor_stall`` shows as a controller fault and ``stuck_encoder`` as frozen
feedback (both from the robot); ``bus_off`` or ``port_unplugged`` act on the in-process
link as a link fault. Frame loss and latency belong to the CAN and serial transports and
have no effect here.
"""

from __future__ import annotations

import abc
import asyncio
import heapq
import itertools
import math
from collections.abc import Callable
from types import TracebackType
from typing import Self

from hal.base import Drive, Sonars
from hal.clock import Clock, MonotonicClock
from hal.errors import HalOperationError
from hal.types import (
    ControllerStatus,
    DriveFeedback,
    DriveHealth,
    LinkCounters,
    SonarMount,
    SonarReading,
    SonarScan,
    WheelSetpoint,
    WheelState,
)
from planner.geometry import Pose
from sim_hal.clock import VirtualClock
from sim_hal.faults import WHEELS, FaultSet
from sim_hal.robot import SimConfig, SimRobot, WorldLike

__all__ = ["AsyncService", "SimDrive", "SimRunner", "SimSonars"]

_EPS = 1e-9


class AsyncService(abc.ABC):
    """Something the simulation starts and stops: ``async with`` starts it, and stops it on exit."""

    @abc.abstractmethod
    async def start(self) -> None:
        """Start (idempotent)."""

    @abc.abstractmethod
    async def stop(self) -> None:
        """Stop (idempotent)."""

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()


class SimRunner(AsyncService):
    """A :class:`SimRobot` stepped on a clock, with timers in simulated time.

    Parameters
    ----------
    robot
        The simulated robot.
    clock
        Time source; a :class:`VirtualClock` (default) or a wall clock
        (:class:`~hal.clock.MonotonicClock`).
    physics_rate
        Physics steps per second [1/s].
    free_run
        Virtual clock only: :meth:`start` runs a task that advances time to the next
        sleeper's deadline whenever the event loop is idle. Without it, time advances only
        through :meth:`advance`.
    """

    def __init__(
        self,
        robot: SimRobot,
        clock: Clock | None = None,
        physics_rate: float = 1000.0,
        free_run: bool = False,
    ) -> None:
        if not (math.isfinite(physics_rate) and physics_rate > 0.0):
            raise ValueError(f"physics_rate must be positive, got {physics_rate!r}")
        self.robot = robot
        self.clock: Clock = clock if clock is not None else VirtualClock()
        self.free_run = free_run
        # The clock's kind is fixed for the runner's life; sync() asks on every device call.
        self._virtual = isinstance(self.clock, VirtualClock)
        self._h = 1.0 / physics_rate
        self._offset = self.clock.now() - robot.time
        self._timers: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._task: asyncio.Task[None] | None = None

    @property
    def virtual(self) -> bool:
        """Whether time is virtual (advances only when asked)."""
        return self._virtual

    def now(self) -> float:
        """Time of the physics' present on the runner's clock [s]."""
        return self.robot.time + self._offset

    def call_at(self, when: float, callback: Callable[[], None]) -> None:
        """Run ``callback`` once the physics reaches clock time ``when`` [s].

        Callbacks run between physics steps, exactly at ``when``, in time order.
        """
        heapq.heappush(self._timers, (when, next(self._seq), callback))

    # -- stepping ----------------------------------------------------------------------

    def run_until(self, when: float) -> None:
        """Step the physics (and due timers) up to clock time ``when`` [s]."""
        robot, h = self.robot, self._h
        until = when - self._offset
        while True:
            while self._timers and self._timers[0][0] - self._offset <= robot.time + _EPS:
                _, _, cb = heapq.heappop(self._timers)
                cb()
            remaining = until - robot.time
            if remaining <= _EPS:
                return
            dt = h if remaining > h + _EPS else remaining
            if dt == h:
                # Constant wheel speeds: one exact arc up to where something may change.
                dt = max(dt, min(remaining, robot.steady_horizon()))
            if self._timers:
                dt = min(dt, max(self._timers[0][0] - self._offset - robot.time, 0.0))
            robot.step(dt)

    async def advance(self, dt: float) -> None:
        """Let ``dt`` [s] pass: step a virtual clock and the physics, or sleep on a real one.

        With a virtual clock, sleepers wake exactly at their deadlines with the physics
        brought up to that moment, and run (until they wait again) before time moves on.
        """
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"advance needs a finite dt >= 0, got {dt!r}")
        clock = self.clock
        if not isinstance(clock, VirtualClock):
            await clock.sleep(dt)
            self.run_until(clock.now())
            return
        if self._task is not None:
            raise RuntimeError("SimRunner.advance cannot be used while free_run is active")
        target = clock.now() + dt
        while True:
            deadline = clock.next_deadline()
            stop_at = target if deadline is None else min(target, deadline)
            self.run_until(stop_at)
            clock.advance(max(0.0, stop_at - clock.now()))
            await _settle()
            if stop_at >= target - _EPS:
                return

    async def start(self) -> None:
        """Start the background stepping (real clock, or virtual with ``free_run``)."""
        if self._task is not None:
            return
        if isinstance(self.clock, VirtualClock):
            if not self.free_run:
                return
            self._task = asyncio.get_running_loop().create_task(self._free_run(self.clock))
            self.clock.attach_stepper(self._step_to_next)
        else:
            self._task = asyncio.get_running_loop().create_task(self._follow_wall_clock())

    async def stop(self) -> None:
        """Stop the background stepping (idempotent)."""
        task, self._task = self._task, None
        if task is None:
            return
        if isinstance(self.clock, VirtualClock):
            self.clock.attach_stepper(None)
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            current = asyncio.current_task()
            if current is not None and current.cancelling():
                raise

    @property
    def running(self) -> bool:
        """Whether a background stepping task runs."""
        return self._task is not None

    async def _free_run(self, clock: VirtualClock) -> None:
        while True:
            await clock.wait_for_sleeper()
            await _settle()
            deadline = clock.next_deadline()
            if deadline is None:
                continue
            self.run_until(deadline)
            clock.advance(max(0.0, deadline - clock.now()))

    def _step_to_next(self, deadline: float | None = None) -> None:
        """Step the physics and the clock to ``deadline`` [s], by default the next
        sleeper's (free run)."""
        clock = self.clock
        assert isinstance(clock, VirtualClock)
        if deadline is None:
            deadline = clock.next_deadline()
            if deadline is None:
                return
        self.run_until(deadline)
        clock.advance(max(0.0, deadline - clock.now()))

    async def _follow_wall_clock(self) -> None:
        while True:
            await asyncio.sleep(self._h)
            self.run_until(self.clock.now())

    def sync(self) -> None:
        """With a real clock, bring the physics up to the wall clock now (no-op if virtual)."""
        if not self._virtual:
            self.run_until(self.clock.now())

    # -- devices -----------------------------------------------------------------------

    def drive(self, watchdog_timeout: float = 0.5, heartbeat_period: float = 0.1) -> SimDrive:
        """A :class:`SimDrive` on this runner (timeouts [s] as in :class:`SimDrive`)."""
        return SimDrive(
            runner=self, watchdog_timeout=watchdog_timeout, heartbeat_period=heartbeat_period
        )

    def sonars(self, scan_period: float = 0.03) -> SimSonars:
        """A :class:`SimSonars` on this runner (``scan_period`` [s] as in :class:`SimSonars`)."""
        return SimSonars(runner=self, scan_period=scan_period)


async def _settle(limit: int = 100) -> None:
    """Yield until the tasks woken so far have run up to their next wait.

    The event loop's queue of ready callbacks is private; when it is not exposed (another
    loop implementation) a fixed number of yields stands in.
    """
    loop = asyncio.get_running_loop()
    ready = getattr(loop, "_ready", None)
    await asyncio.sleep(0)
    if ready is None:
        for _ in range(8):
            await asyncio.sleep(0)
        return
    for _ in range(limit):
        if not ready:
            return
        await asyncio.sleep(0)


def _make_runner(
    world: WorldLike | None,
    start: Pose | None,
    config: SimConfig | None,
    seed: int,
    faults: FaultSet | str | None,
    clock: Clock | None,
) -> SimRunner:
    robot = SimRobot.from_options(world, start, config, seed, faults)
    return SimRunner(robot, clock if clock is not None else MonotonicClock(finish=0.0))


class SimDrive(Drive):
    """Both wheel controllers of the simulated robot, in process.

    Parameters
    ----------
    runner
        The shared simulation. When ``None`` one is made from ``world``, ``start``,
        ``config``, ``seed``, ``faults`` on ``clock`` (the wall clock by default) and
        stepped in the background while the drive is configured.
    watchdog_timeout
        The controllers command zero this long after the last setpoint [s].
    heartbeat_period
        Period of the controllers' heartbeats [s]; three missed make a fault.
    """

    def __init__(
        self,
        runner: SimRunner | None = None,
        *,
        watchdog_timeout: float = 0.5,
        heartbeat_period: float = 0.1,
        world: WorldLike | None = None,
        start: Pose | None = None,
        config: SimConfig | None = None,
        seed: int = 0,
        faults: FaultSet | str | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__()
        for name, v in (("watchdog_timeout", watchdog_timeout),
                        ("heartbeat_period", heartbeat_period)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"SimDrive {name} must be positive [s], got {v!r}")
        self._owns_runner = runner is None
        self.runner = runner if runner is not None else _make_runner(
            world, start, config, seed, faults, clock)
        self.watchdog_timeout = float(watchdog_timeout)
        self.heartbeat_period = float(heartbeat_period)
        self._generation = 0  # bumps on close, so stale timers do nothing
        self._configured_at: float | None = None
        self._silenced: dict[str, tuple[float, WheelState]] = {}
        self._latched: dict[str, str] = {}
        self._link_latched: str | None = None
        self._link_down_since: float | None = None
        self._estopped = False
        self._last_setpoint: float | None = None
        self._watchdog_armed = False
        self._frames_out = 0
        self._frames_in = 0
        self._health: tuple[tuple[object, ...], DriveHealth] | None = None
        # health() while all is well: (configured at, heartbeat count, alive, the answer).
        self._health_ok: tuple[float, int, bool, DriveHealth] | None = None

    @property
    def robot(self) -> SimRobot:
        """The simulated robot behind this drive."""
        return self.runner.robot

    # -- test hooks --------------------------------------------------------------------

    def silence(self, controller: str, silent: bool = True) -> None:
        """Make ``controller`` (``"left"``/``"right"``) stop (or resume) answering."""
        if controller not in WHEELS:
            raise ValueError(f"unknown controller {controller!r}; known: left, right")
        if not silent:
            self._silenced.pop(controller, None)
            return
        if controller not in self._silenced:
            self.runner.sync()
            left, right = self.robot.wheel_state()
            frozen = left if controller == "left" else right
            self._silenced[controller] = (self.runner.now(), self._stamp(frozen))

    # -- lifecycle hooks ---------------------------------------------------------------

    async def _on_configure(self) -> None:
        await self.runner.start()
        self.robot.stop()
        self._configured_at = self.runner.now()
        self._schedule_monitor(self._configured_at + self.heartbeat_period, self._generation)

    async def _on_activate(self) -> None:
        self.robot.stop()
        self._last_setpoint = None

    async def _on_deactivate(self) -> None:
        self.robot.stop()

    async def _on_close(self) -> None:
        self.robot.stop()
        self._generation += 1
        if self._owns_runner:
            await self.runner.stop()

    # -- commands ----------------------------------------------------------------------

    async def _send(self, setpoint: WheelSetpoint) -> None:
        self.runner.sync()
        self._frames_out += 1
        self._monitor_now()
        if self._estopped:
            self.robot.stop()
            raise HalOperationError("SimDrive: e-stopped; clear_faults() first")
        problem = self._fault_text()
        if problem is not None:
            self.robot.stop()
            raise HalOperationError(f"SimDrive: faulted ({problem}); wheels commanded to zero")
        if not (math.isfinite(setpoint.left) and math.isfinite(setpoint.right)):
            raise HalOperationError(f"SimDrive: setpoint must be finite, got {setpoint!r}")
        self.robot.command(setpoint.left, setpoint.right)
        now = self.runner.now()
        self._last_setpoint = now
        if not self._watchdog_armed:
            self._watchdog_armed = True
            self.runner.call_at(now + self.watchdog_timeout, self._watchdog(self._generation))

    async def _read(self) -> DriveFeedback:
        self.runner.sync()
        left, right = self.robot.wheel_state()
        if self.runner.now() != self.robot.time:
            left, right = self._stamp(left), self._stamp(right)
        if "left" in self._silenced:
            left = self._silenced["left"][1]
        if "right" in self._silenced:
            right = self._silenced["right"][1]
        link = self._link_fault()
        if link is not None:
            raise HalOperationError(f"SimDrive: no feedback, link down ({link})")
        self._frames_in += 2 - len(self._silenced)
        return DriveFeedback(left, right)

    async def _estop(self) -> None:
        self.robot.stop()
        self._estopped = True

    async def _clear_faults(self) -> None:
        self.runner.sync()
        self._estopped = False
        self._latched.clear()
        self._link_latched = None
        self._monitor_now()
        problem = self._fault_text()
        if problem is not None:
            raise HalOperationError(f"SimDrive: fault remains after clearing: {problem}")

    def health(self) -> DriveHealth:
        """Heartbeats, controller faults, the link and the e-stop latch (no I/O)."""
        now = self.runner.now()
        t0 = self._configured_at
        f = self.runner.robot.faults
        if (t0 is not None and not self._silenced and not self._latched and not self._estopped
                and self._link_latched is None and self._link_down_since is None
                and f.motor_stall is None and not f.bus_off and not f.port_unplugged):
            # All is well: both controllers were last seen at the same heartbeat, so the
            # answer can change only when another heartbeat is due (_last_seen's count).
            beat = math.floor((now - t0) / self.heartbeat_period + _EPS)
            seen = t0 + max(beat, 0) * self.heartbeat_period
            alive = now - seen < 3.0 * self.heartbeat_period - _EPS
            last_ok = self._health_ok
            if (last_ok is not None and last_ok[0] == t0 and last_ok[1] == beat
                    and last_ok[2] == alive):
                return last_ok[3]
            health = self._health_of(now)
            self._health_ok = (t0, beat, alive, health)
            return health
        return self._health_of(now)

    def _health_of(self, now: float) -> DriveHealth:
        """:meth:`health` at ``now``, from every controller's status."""
        fault_l, fault_r = self.robot.controller_faults()
        key = (self._link_fault(), self._estopped, self._status(WHEELS[0], now, fault_l),
               self._status(WHEELS[1], now, fault_r))
        # Between heartbeats nothing in it changes: the answer is the last one (frozen).
        last = self._health
        if last is not None and last[0] == key:
            return last[1]
        link, estopped, left, right = key
        health = DriveHealth((ControllerStatus(WHEELS[0], *left),
                              ControllerStatus(WHEELS[1], *right)), link, estopped)
        self._health = (key, health)
        return health

    def _status(
        self, name: str, now: float, robot_fault: str | None
    ) -> tuple[bool, str | None, float | None]:
        """``alive``, ``fault`` and ``last_seen`` of one controller's status."""
        seen = self._last_seen(name, now)
        alive = seen is not None and now - seen < 3.0 * self.heartbeat_period - _EPS
        return alive, self._latched.get(name) or robot_fault, seen

    def counters(self) -> LinkCounters:
        """Setpoints sent and feedback frames received in process."""
        return LinkCounters(frames_in=self._frames_in, frames_out=self._frames_out)

    # -- internals ---------------------------------------------------------------------

    def _stamp(self, w: WheelState) -> WheelState:
        return WheelState(w.position, w.velocity, w.stamp + (self.runner.now() - self.robot.time))

    def _link_fault(self) -> str | None:
        f = self.robot.faults
        if f.bus_off:
            return "bus off"
        if f.port_unplugged:
            return "port unplugged"
        return self._link_latched

    def _last_seen(self, name: str, now: float) -> float | None:
        """Time of the last heartbeat of ``name`` at or before ``now`` [s]."""
        t0 = self._configured_at
        if t0 is None:
            return None
        cut = now
        if name in self._silenced:
            cut = min(cut, self._silenced[name][0])
        if self._link_down_since is not None:
            # Heartbeats stop arriving with the link.
            cut = min(cut, self._link_down_since)
        k = math.floor((cut - t0) / self.heartbeat_period + _EPS)
        return t0 + max(k, 0) * self.heartbeat_period

    def _fault_text(self) -> str | None:
        """The latched faults in words (after :meth:`_monitor_now`), ``None`` when none."""
        if self._link_latched is None and not self._latched:
            return None
        parts = [f"link: {self._link_latched}"] if self._link_latched is not None else []
        parts += [f"{name}: {why}" for name, why in self._latched.items()]
        return "; ".join(parts) if parts else None

    def _monitor_now(self) -> None:
        """Latch any present fault and command zero (called by timers and commands)."""
        f = self.robot.faults
        if not (self._silenced or self._latched or self._link_latched is not None
                or f.motor_stall is not None or f.bus_off or f.port_unplugged):
            # Nothing can be wrong: every heartbeat arrives and no fault is injected.
            self._link_down_since = None
            return
        now = self.runner.now()
        link = self._link_fault()
        if link is not None:
            if self._link_down_since is None:
                self._link_down_since = now
            self._link_latched = link
        else:
            self._link_down_since = None
        h = self.health()
        for c in h.controllers:
            if not c.alive:
                self._latched.setdefault(c.name, "no heartbeat for three periods")
            elif c.fault is not None:
                self._latched.setdefault(c.name, c.fault)
        if self._latched or self._link_latched is not None:
            self.robot.stop()

    def _schedule_monitor(self, when: float, generation: int) -> None:
        def tick() -> None:
            if generation != self._generation:
                return
            self._monitor_now()
            self._schedule_monitor(when + self.heartbeat_period, generation)

        self.runner.call_at(when, tick)

    def _watchdog(self, generation: int) -> Callable[[], None]:
        def check() -> None:
            if generation != self._generation:
                return
            last = self._last_setpoint
            now = self.runner.now()
            if last is None:
                self._watchdog_armed = False
                return
            due = last + self.watchdog_timeout
            if now >= due - _EPS:
                self.robot.stop()
                self._watchdog_armed = False
                self._last_setpoint = None
            else:
                self.runner.call_at(due, self._watchdog(generation))

        return check


class SimSonars(Sonars):
    """The seven simulated transducers, in process.

    Parameters
    ----------
    runner
        The shared simulation (as for :class:`SimDrive`; made here when ``None``).
    scan_period
        A fresh scan is taken at most this often [s]; reads in between return the latest
        one with its own stamps. ``0`` takes a fresh scan on every read. The default,
        30 ms, is about what a real ring can do: an echo from 3 m takes 17.5 ms to return
        and neighbouring transducers cannot ping at once without cross-talk.
    """

    def __init__(
        self,
        runner: SimRunner | None = None,
        *,
        scan_period: float = 0.03,
        world: WorldLike | None = None,
        start: Pose | None = None,
        config: SimConfig | None = None,
        seed: int = 0,
        faults: FaultSet | str | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__()
        if not (math.isfinite(scan_period) and scan_period >= 0.0):
            raise ValueError(f"SimSonars scan_period must be >= 0 [s], got {scan_period!r}")
        self._owns_runner = runner is None
        self.runner = runner if runner is not None else _make_runner(
            world, start, config, seed, faults, clock)
        self.scan_period = float(scan_period)
        self._latest: SonarScan | None = None
        self._latest_at = -math.inf
        self._reads = 0

    @property
    def mounts(self) -> tuple[SonarMount, ...]:
        """The transducers of the simulated robot, in reading order."""
        return self.runner.robot.mounts

    async def _on_configure(self) -> None:
        await self.runner.start()

    async def _on_activate(self) -> None:
        self._latest = None

    async def _on_deactivate(self) -> None:
        pass

    async def _on_close(self) -> None:
        if self._owns_runner:
            await self.runner.stop()

    async def _read(self) -> SonarScan:
        self.runner.sync()
        now = self.runner.now()
        if self._latest is None or now - self._latest_at >= self.scan_period - _EPS:
            offset = now - self.runner.robot.time
            raw = self.runner.robot.sonar_scan()
            self._latest = raw if offset == 0.0 else SonarScan(tuple(
                SonarReading(r.index, r.range, r.status, r.stamp + offset) for r in raw.readings
            ))
            self._latest_at = now
        self._reads += 1
        return self._latest

    def counters(self) -> LinkCounters:
        """Scans read in process."""
        return LinkCounters(frames_in=self._reads)
