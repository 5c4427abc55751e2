"""HAL benchmarks for ``make bench``: control-loop frame rates and the simulator's speed.

:func:`bench_hal_frames` runs the cycle of a control loop (one setpoint sent, the wheel
feedback read, the sonar ring read) as fast as the host allows through each backend
against the simulated robot:

- ``sim``: the in-process backend on a :class:`~sim_hal.inproc.SimRunner` following the
  wall clock (no transport: the counters count calls);
- ``sim-can``: :class:`~hal.can_backend.CanDrive` and :class:`~hal.can_backend.CanSonars`
  on a python-can ``virtual`` bus with the simulated ODrive and sonar nodes;
- ``sim-serial``: :class:`~hal.serial_backend.SerialDrive` and
  :class:`~hal.serial_backend.SerialSonars` on pseudo-terminals with the simulated
  RoboClaw and sonar board, the physics in step with the wall clock.

The CAN loop keeps at most a small window of setpoint frames ahead of the simulated
ODrives: python-can's virtual bus has neither a bandwidth limit nor bounded queues, so
without it the host outruns the nodes and the figures measure a growing backlog.

Backends are opened by name through :func:`hal.open_drive` and :func:`hal.open_sonars`,
as the application does. Frames are the link counters of the drive and the sonar ring
together, counted from the first timed cycle (set-up traffic left out).

:func:`bench_sim_speed` reports simulated seconds per wall-clock second of the in-process
sim (:func:`sim_hal.bench.measure_speed`).

Everything a run starts (event loop, tasks, threads, buses, ptys) is stopped before the
function returns, so ``make bench`` can go on to the next benchmark; threads that outlive
their device's close are waited for and, if still running, named in the notes.
"""

from __future__ import annotations

import asyncio
import contextlib
import statistics
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import hal
from hal.base import Drive, Sonars
from hal.clock import MonotonicClock
from hal.errors import HalError
from hal.types import LinkCounters, WheelSetpoint
from planner.geometry import Pose
from planner.world import World
from sim_hal.inproc import SimRunner
from sim_hal.robot import SimRobot
from tools.bench.result import BenchResult

__all__ = [
    "BACKENDS",
    "FrameRate",
    "SpeedRun",
    "bench_hal_frames",
    "bench_sim_speed",
    "measure_frames",
    "measure_sim_speed",
]

BACKENDS: tuple[str, ...] = ("sim", "sim-can", "sim-serial")
"""The simulated backends :func:`bench_hal_frames` measures, in table order."""

_TRANSPORT = {
    "sim": "in process",
    "sim-can": "python-can virtual bus",
    "sim-serial": "pty",
}
# Slow enough to stay well inside the room for any run length: the robot spins in place.
_SPIN = WheelSetpoint(-0.05, 0.05)
# Frames the CAN host may have sent that the simulated nodes have not handled yet: a
# python-can virtual bus has no bandwidth limit and unbounded queues, so an open loop
# buries the nodes (and the sonar ring's own bus object, which sees every frame) under
# seconds of backlog. 16 frames is eight cycles, about 1 ms at 1 Mbit/s.
_CAN_WINDOW = 16
# Longest wait for the threads a run started to end after everything was closed [s].
_THREAD_GRACE = 3.0


@dataclass(frozen=True)
class FrameRate:
    """What one backend did in a timed run of the control-loop cycle.

    Parameters
    ----------
    backend
        Backend name (``"sim"``, ``"sim-can"``, ``"sim-serial"``).
    transport
        What carries the frames, in words.
    wall
        Wall-clock length of the timed loop [s].
    cycles
        Completed cycles (send, read, sonar read).
    counters
        Drive and sonar link counters summed, counted over the timed loop only.
    has_transport
        Whether frames cross a link (dropped and corrupted mean something).
    error
        Why the run stopped early or did not start, ``None`` when it ran its course.
    """

    backend: str
    transport: str
    wall: float
    cycles: int
    counters: LinkCounters
    has_transport: bool
    error: str | None = None

    @property
    def frames(self) -> int:
        """Frames in and out together."""
        return self.counters.frames_in + self.counters.frames_out

    def per_second(self, count: int) -> float:
        """``count`` per wall-clock second of the run [1/s] (0 for an empty run)."""
        return count / self.wall if self.wall > 0.0 else 0.0

    @property
    def cycles_per_second(self) -> float:
        """Completed cycles per wall-clock second [1/s]."""
        return self.per_second(self.cycles)

    @property
    def frames_per_second(self) -> float:
        """Link frames (in + out) per wall-clock second [1/s]."""
        return self.per_second(self.frames)


@dataclass(frozen=True)
class SpeedRun:
    """Real-time factors of the in-process sim with one sonar refresh setting.

    Parameters
    ----------
    label
        The sonar refresh, in words.
    scan_period
        Sonar refresh period passed to :func:`~sim_hal.bench.measure_speed` [s]
        (``None``: :class:`~sim_hal.inproc.SimSonars`' default; ``0``: every read).
    seconds
        Simulated length of each run [s].
    ratios
        Simulated seconds per wall-clock second of every repeat.
    """

    label: str
    scan_period: float | None
    seconds: float
    ratios: tuple[float, ...]

    @property
    def median(self) -> float:
        """Median real-time factor of the repeats."""
        return statistics.median(self.ratios)

    @property
    def worst(self) -> float:
        """Smallest real-time factor of the repeats."""
        return min(self.ratios)


def _room() -> World:
    # A 4 m x 3 m room with a pillar ahead: some sonars see walls near, some far.
    return World.from_polygons(
        [(0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)],
        [[(2.8, 1.2), (3.2, 1.2), (3.2, 1.8), (2.8, 1.8)]],
        name="bench-room",
    )


def _robot() -> SimRobot:
    return SimRobot(_room(), Pose(1.0, 1.5, 0.0), seed=1)


def _add(a: LinkCounters, b: LinkCounters) -> LinkCounters:
    return LinkCounters(
        frames_in=a.frames_in + b.frames_in,
        frames_out=a.frames_out + b.frames_out,
        dropped=a.dropped + b.dropped,
        corrupted=a.corrupted + b.corrupted,
        reconnects=a.reconnects + b.reconnects,
    )


def _sub(a: LinkCounters, b: LinkCounters) -> LinkCounters:
    return LinkCounters(
        frames_in=a.frames_in - b.frames_in,
        frames_out=a.frames_out - b.frames_out,
        dropped=a.dropped - b.dropped,
        corrupted=a.corrupted - b.corrupted,
        reconnects=a.reconnects - b.reconnects,
    )


@dataclass(frozen=True)
class _Rig:
    """An active drive and sonar ring, and how many sent frames the devices still owe."""

    drive: Drive
    sonars: Sonars
    backlog: Callable[[], int] = lambda: 0


@contextlib.asynccontextmanager
async def _devices(backend: str) -> AsyncIterator[_Rig]:
    """The active drive and sonar ring of ``backend`` on a fresh simulated robot."""
    robot = _robot()
    if backend == "sim":
        runner = SimRunner(robot, MonotonicClock(finish=0.0))
        async with (
            runner,
            hal.open_drive("sim", runner=runner) as drive,
            hal.open_sonars("sim", runner=runner) as sonars,
        ):
            yield _Rig(drive, sonars)
    elif backend == "sim-can":
        from sim_hal.can_nodes import SimCanRobot

        async with (
            SimCanRobot(robot) as sim,
            hal.open_drive("sim-can", sim=sim) as drive,
            hal.open_sonars("sim-can", sim=sim) as sonars,
        ):
            sent0 = drive.counters().frames_out
            handled0 = sim.left.frames_handled + sim.right.frames_handled

            def backlog() -> int:
                sent = drive.counters().frames_out - sent0
                return sent - (sim.left.frames_handled + sim.right.frames_handled - handled0)

            yield _Rig(drive, sonars, backlog)
    elif backend == "sim-serial":
        from sim_hal.serial_devices import SerialSimulation

        serial_sim = SerialSimulation(robot)
        try:
            # Physics in step with the wall clock: the backends' clock is the sim's time.
            serial_sim.start(realtime=True)
            async with (
                # The contract tests' reply timeout: the simulated RoboClaw is a Python
                # thread, late under load where the hardware would not be.
                hal.open_drive("sim-serial", simulation=serial_sim, reply_timeout=0.04) as drive,
                hal.open_sonars("sim-serial", simulation=serial_sim) as sonars,
            ):
                yield _Rig(drive, sonars)
        finally:
            # close() joins the sim's threads: off the loop, so the backends' closing
            # exchanges above have already run and nothing here blocks other tasks.
            await asyncio.to_thread(serial_sim.close)
    else:
        raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")


async def _loop(rig: _Rig, seconds: float) -> tuple[int, float, str | None]:
    """Run cycles for ``seconds`` [s] of wall time: (cycles, wall [s], error or None)."""
    drive, sonars = rig.drive, rig.sonars
    cycles = 0
    error: str | None = None
    start = time.perf_counter()
    deadline = start + seconds
    while time.perf_counter() < deadline:
        try:
            await drive.send(_SPIN)
            await drive.read()
            await sonars.read()
        except HalError as exc:
            error = f"{type(exc).__name__}: {exc}"
            break
        cycles += 1
        # A real loop awaits its period here; the CAN backend's send and read never
        # suspend, and without this the bus notifiers and the sim's tasks would starve.
        await asyncio.sleep(0)
        while rig.backlog() > _CAN_WINDOW and time.perf_counter() < deadline:
            await asyncio.sleep(0)
    return cycles, time.perf_counter() - start, error


async def _measure(backend: str, seconds: float) -> FrameRate:
    transport = _TRANSPORT[backend]
    has_transport = backend != "sim"
    zero = LinkCounters()
    try:
        async with _devices(backend) as rig:
            before = _add(rig.drive.counters(), rig.sonars.counters())
            cycles, wall, error = await _loop(rig, seconds)
            counted = _sub(_add(rig.drive.counters(), rig.sonars.counters()), before)
    except HalError as exc:
        return FrameRate(backend, transport, 0.0, 0, zero, has_transport,
                         f"set-up or shut-down failed: {type(exc).__name__}: {exc}")
    leftover = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
    if leftover:
        for task in leftover:
            task.cancel()
        await asyncio.gather(*leftover, return_exceptions=True)
        names = ", ".join(sorted(t.get_name() for t in leftover))
        leak = f"tasks left running after close (cancelled): {names}"
        error = leak if error is None else f"{error}; {leak}"
    return FrameRate(backend, transport, wall, cycles, counted, has_transport, error)


def _wait_for_threads(before: set[threading.Thread], timeout: float) -> list[str]:
    """Join the threads started since ``before``; the names of those still running."""
    deadline = time.monotonic() + timeout
    for thread in threading.enumerate():
        if thread in before or thread is threading.current_thread():
            continue
        thread.join(max(0.0, deadline - time.monotonic()))
    return sorted(t.name for t in threading.enumerate() if t not in before and t.is_alive())


def measure_frames(backend: str, seconds: float = 3.0) -> FrameRate:
    """Run the control-loop cycle through ``backend`` for ``seconds`` [s] of wall time.

    Each cycle sends one :class:`~hal.types.WheelSetpoint`, reads the drive and reads the
    sonar ring, back to back (yielding to the event loop once per cycle). The devices are
    configured and activated before the timed loop and closed after it, in an event loop
    of their own; a :class:`~hal.errors.HalError` ends the run and is kept in
    :attr:`FrameRate.error`, as are tasks or threads left running after the close.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if not seconds > 0.0:
        raise ValueError(f"seconds must be positive, got {seconds!r}")
    threads = set(threading.enumerate())
    result = asyncio.run(_measure(backend, seconds))
    stragglers = _wait_for_threads(threads, _THREAD_GRACE)
    if stragglers:
        leak = f"threads still running after close: {', '.join(stragglers)}"
        error = leak if result.error is None else f"{result.error}; {leak}"
        result = FrameRate(result.backend, result.transport, result.wall, result.cycles,
                           result.counters, result.has_transport, error)
    return result


def _count(value: int, applies: bool) -> str:
    return str(value) if applies else "-"


def bench_hal_frames(seconds: float = 3.0) -> BenchResult:
    """Frames per second through each simulated backend in a control-loop cycle.

    ``seconds`` [s] of wall time per backend (three backends, plus a second or so of
    set-up each).
    """
    res = BenchResult(
        f"HAL frames per second against the sim ({seconds:g} s per backend)",
        ["backend", "transport", "cycles", "cycles/s", "frames in/s", "frames out/s",
         "frames/s", "dropped", "corrupted"],
    )
    for backend in BACKENDS:
        run = measure_frames(backend, seconds)
        c = run.counters
        if run.wall > 0.0:
            res.rows.append([
                run.backend,
                run.transport,
                str(run.cycles),
                f"{run.cycles_per_second:,.0f}",
                f"{run.per_second(c.frames_in):,.0f}",
                f"{run.per_second(c.frames_out):,.0f}",
                f"{run.frames_per_second:,.0f}",
                _count(c.dropped, run.has_transport),
                _count(c.corrupted, run.has_transport),
            ])
        else:
            res.rows.append([run.backend, run.transport] + ["failed"] + ["-"] * 6)
        if run.error is not None:
            res.notes.append(f"{run.backend}: {run.error}")
        if c.reconnects:
            res.notes.append(f"{run.backend}: {c.reconnects} reconnect(s) during the run")
    res.notes.append(
        "cycle: send(WheelSetpoint) + drive read() + sonar read(), as fast as possible;"
        " frames: the drive's and the sonar ring's link counters together"
    )
    res.notes.append(
        "sim counts calls (no transport); sim-can frames in include the nodes' cyclic"
        " heartbeats, encoder estimates and sonar ranges; sim-serial counts request/answer"
        " packets and sonar board frames"
    )
    res.notes.append(
        f"CAN flow control: the sim-can loop waits while more than {_CAN_WINDOW} setpoint"
        " frames are not yet handled by the simulated ODrives (the virtual bus has no"
        " bandwidth limit; an open loop buries the nodes and the sonar ring's bus in"
        " backlog: the sonar board reads as silent after 0.3 s)"
    )
    return res


def measure_sim_speed(
    seconds: float = 20.0, *, scan_period: float | None = None, repeats: int = 3
) -> tuple[float, ...]:
    """Real-time factors of ``repeats`` runs of the in-process sim at 100 Hz, seven sonars.

    Each run is :func:`sim_hal.bench.measure_speed` over ``seconds`` [s] of simulated time
    with the given ``scan_period`` [s].
    """
    from sim_hal.bench import measure_speed

    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats!r}")
    return tuple(
        measure_speed(seconds, 100.0, scan_period=scan_period) for _ in range(repeats)
    )


def bench_sim_speed(seconds: float = 20.0, repeats: int = 3) -> BenchResult:
    """Simulated seconds per wall-clock second of the in-process sim at 100 Hz, 7 sonars.

    Two sonar settings: the default 30 ms refresh (about what a real ring can do) and a
    fresh scan (seven ray casts) on every cycle. Each is run ``repeats`` times over
    ``seconds`` [s] of simulated time; the goal is a factor of at least 100.
    """
    goal = 100.0
    runs = [
        SpeedRun(label, period, seconds,
                 measure_sim_speed(seconds, scan_period=period, repeats=repeats))
        for label, period in (("30 ms (default)", None), ("every cycle", 0.0))
    ]
    res = BenchResult(
        "in-process simulator speed (100 Hz, 7 sonars)",
        ["sonar refresh", "sim s", "runs", "median sim s / wall s", "worst", "goal met"],
    )
    for run in runs:
        res.rows.append([
            run.label,
            f"{run.seconds:g}",
            str(len(run.ratios)),
            f"{run.median:.0f}x",
            f"{run.worst:.0f}x",
            "yes" if run.median >= goal else "no",
        ])
    res.notes.append("goal: at least 100x real time")
    return res
