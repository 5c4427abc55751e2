"""SerialDrive and SerialSonars against the simulated devices: faults, reconnects, socket://."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

import hal
from hal import HalError, HalInitError, HalOperationError, HalTimeoutError, WheelSetpoint
from hal.clock import MonotonicClock
from hal.roboclaw import (
    DriveSpeeds,
    DriveSpeedsAccel,
    ReadEncoders,
    ReadSpeeds,
    ReadStatus,
    SetSerialTimeout,
)
from hal.serial_backend import SerialDrive, SerialSonars
from planner.geometry import Pose
from planner.world import World
from sim_hal.faults import FaultSet
from sim_hal.robot import SimRobot
from sim_hal.serial_devices import SerialSimulation, SimSerialDrive, SimSerialSonars

pytestmark = [pytest.mark.asyncio, pytest.mark.wallclock]

CRUISE = 0.2
PERIOD = 0.02


def _robot() -> SimRobot:
    room = World.from_polygons([(0.0, 0.0), (6.0, 0.0), (6.0, 3.0), (0.0, 3.0)])
    return SimRobot(room, Pose(1.0, 1.5, 0.0), seed=5, faults=FaultSet())


@pytest.fixture(params=["pty", "socket"])
def sim(request: pytest.FixtureRequest) -> Iterator[SerialSimulation]:
    with SerialSimulation(_robot(), transport=request.param) as s:
        yield s


@pytest.fixture
def pty_sim() -> Iterator[SerialSimulation]:
    with SerialSimulation(_robot()) as s:
        yield s


def _drive(sim: SerialSimulation, **options: Any) -> SerialDrive:
    # A generous reply timeout: the simulated controller is a Python thread that a loaded
    # test machine may not schedule within a real RoboClaw's ~1 ms.
    options.setdefault("reply_timeout", 0.1)
    return SerialDrive(
        sim.drive_url, counts_per_metre=sim.counts_per_metre, clock=sim.clock, **options
    )


class RecordingClock(MonotonicClock):
    """The wall clock, recording what it is asked to sleep; each sleep lasts 1 ms."""

    def __init__(self) -> None:
        super().__init__(finish=0.0)
        self.sleeps: list[float] = []

    async def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        await super().sleep(0.001)


async def _cruise(sim: SerialSimulation, drive: SerialDrive, duration: float) -> None:
    for _ in range(round(duration / PERIOD)):
        await drive.send(WheelSetpoint(CRUISE, CRUISE))
        sim.advance(PERIOD)


async def _wait_for(condition: Callable[[], bool], timeout: float = 5.0) -> None:
    """Wait on the wall clock (real port I/O and back-off) until ``condition`` holds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.005)


async def test_drive_works_on_pty_and_socket(sim: SerialSimulation) -> None:
    async with _drive(sim) as d:
        await _cruise(sim, d, 0.6)
        fb = await d.read()
        assert fb.left.velocity == pytest.approx(CRUISE, abs=0.01)
        assert fb.right.velocity == pytest.approx(CRUISE, abs=0.01)
        c = d.counters()
        assert c.frames_out == c.frames_in > 30
        assert c.dropped == c.corrupted == 0
    # Activation set the controller's own watchdog (command 14).
    assert sim.roboclaw.serial_timeout == pytest.approx(0.5)
    assert SetSerialTimeout(5) in sim.roboclaw.received


async def test_reconnect_after_unplug_commands_zero_first(sim: SerialSimulation) -> None:
    backoff = RecordingClock()
    delays = backoff.sleeps
    d = _drive(sim, backoff_clock=backoff, backoff_initial=0.05, backoff_max=0.4)
    async with d:
        await _cruise(sim, d, 0.6)
        sim.unplug("drive")
        with pytest.raises(HalOperationError):
            for _ in range(3):  # the first I/O after the unplug finds the port gone
                await d.send(WheelSetpoint(CRUISE, CRUISE))
        h = d.health()
        assert h.link_fault is not None and not h.ok
        assert not any(c.alive for c in h.controllers)
        with pytest.raises(HalOperationError):
            await d.read()
        # Meanwhile the controller's own serial timeout stops the wheels.
        sim.advance(1.0)
        assert sim.robot.wheel_state()[0].velocity == pytest.approx(0.0, abs=1e-6)
        await _wait_for(lambda: len(delays) >= 6)
        # Exponential back-off, capped.
        assert delays[:6] == pytest.approx([0.05, 0.1, 0.2, 0.4, 0.4, 0.4])
        assert d.health().link_fault is not None
        seen = len(sim.roboclaw.received)
        sim.replug("drive")
        await _wait_for(lambda: d.health().link_fault is None)
        after = list(sim.roboclaw.received)[seen:]
        assert after[0] == DriveSpeeds(0, 0)  # zero first
        assert after[1] == SetSerialTimeout(5)  # and the watchdog again
        assert d.counters().reconnects == 1
        assert d.health().ok, d.health().reasons()
        await _cruise(sim, d, 0.6)
        fb = await d.read()
        assert fb.left.velocity == pytest.approx(CRUISE, abs=0.01)


async def test_silent_controller_latches_until_clear_faults(pty_sim: SerialSimulation) -> None:
    sim = pty_sim
    async with _drive(sim, reply_timeout=0.04) as d:
        await _cruise(sim, d, 0.4)
        sim.roboclaw.silent = True
        errors = 0
        for _ in range(5):
            try:
                await d.send(WheelSetpoint(CRUISE, CRUISE))
            except HalTimeoutError:
                errors += 1
            except HalOperationError:
                errors += 1
            sim.advance(PERIOD)
        assert errors >= 3
        h = d.health()
        assert not h.ok and not h.controllers[0].alive
        with pytest.raises(HalTimeoutError):
            await d.read()
        sim.advance(1.0)  # the controller's serial timeout stops the wheels
        assert sim.robot.targets == (0.0, 0.0)
        sim.roboclaw.silent = False
        # Answers again, but the fault stays latched until cleared.
        with pytest.raises(HalOperationError):
            await d.send(WheelSetpoint(CRUISE, CRUISE))
        assert sim.roboclaw.received[-1] == DriveSpeeds(0, 0)
        await d.clear_faults()
        assert d.health().ok, d.health().reasons()
        await _cruise(sim, d, 0.6)
        assert (await d.read()).left.velocity == pytest.approx(CRUISE, abs=0.01)


async def test_controller_error_commands_zero_and_latches(pty_sim: SerialSimulation) -> None:
    sim = pty_sim
    async with _drive(sim) as d:
        await _cruise(sim, d, 0.4)
        sim.robot.faults.motor_stall = "left"
        sim.advance(0.2)
        await d.read()  # polls the status word
        h = d.health()
        assert h.controllers[0].fault is not None and "m1 speed error" in h.controllers[0].fault
        assert any(r.startswith("left") for r in h.reasons())
        # The status poll found the fault, and zero went out before anything else.
        assert list(sim.roboclaw.received)[-4:] == [
            ReadStatus(),
            DriveSpeeds(0, 0),
            ReadEncoders(),
            ReadSpeeds(),
        ]
        with pytest.raises(HalOperationError):
            await d.send(WheelSetpoint(CRUISE, CRUISE))
        with pytest.raises(HalOperationError):
            await d.clear_faults()  # the cause remains
        sim.robot.faults.motor_stall = None
        await d.clear_faults()
        await _cruise(sim, d, 0.6)
        assert d.health().ok, d.health().reasons()


async def test_frame_loss_is_counted_not_raised(pty_sim: SerialSimulation) -> None:
    sim = pty_sim
    sim.robot.faults.frame_loss = 0.05
    raised = 0
    async with _drive(sim, max_failures=4, reply_timeout=0.04) as d:
        for _ in range(100):
            try:
                await d.send(WheelSetpoint(CRUISE, CRUISE))
                await d.read()
            except HalError:
                raised += 1
                await d.clear_faults()
            sim.advance(PERIOD)
        c = d.counters()
    assert c.dropped > 0
    assert c.frames_in > 200
    assert raised <= 5
    assert c.dropped >= sim.roboclaw.lost > 0  # every lost packet went unanswered


async def test_estop_holds_the_wheels(pty_sim: SerialSimulation) -> None:
    sim = pty_sim
    async with _drive(sim) as d:
        await _cruise(sim, d, 0.6)
        await d.estop()
        assert sim.roboclaw.received[-1] == DriveSpeeds(0, 0)
        await _cruise(sim, d, 0.5)
        assert not any(
            isinstance(r, DriveSpeedsAccel) and r.m1 != 0 for r in list(sim.roboclaw.received)[-20:]
        )
        assert (await d.read()).left.velocity == pytest.approx(0.0, abs=1e-3)


async def test_software_watchdog_stops_wheels_when_only_reads_come(
    pty_sim: SerialSimulation,
) -> None:
    sim = pty_sim
    async with _drive(sim) as d:
        await _cruise(sim, d, 0.6)
        # Reads alone keep the RoboClaw's own timer fed; the backend must stop the wheels.
        for _ in range(50):
            await d.read()
            sim.advance(PERIOD)
        fb = await d.read()
    assert sim.roboclaw.timeouts == 0
    assert fb.left.velocity == pytest.approx(0.0, abs=1e-3)
    assert fb.right.velocity == pytest.approx(0.0, abs=1e-3)


async def test_no_controller_is_an_init_error() -> None:
    # loop:// echoes what we send: never a valid RoboClaw answer.
    with pytest.raises(HalInitError):
        await SerialDrive("loop://").configure()
    with pytest.raises(HalInitError):
        await SerialDrive("/nonexistent/ttyUSB9").configure()
    with pytest.raises(HalInitError):
        await SerialSonars("loop://", startup_timeout=0.1).configure()


async def test_registry_opens_the_serial_backend(pty_sim: SerialSimulation) -> None:
    d = hal.open_drive("serial", url=pty_sim.drive_url, counts_per_metre=pty_sim.counts_per_metre)
    s = hal.open_sonars("serial", url=pty_sim.sonar_url)
    assert isinstance(d, SerialDrive) and isinstance(s, SerialSonars)
    async with d, s:
        assert isinstance(await d.read(), hal.DriveFeedback)
        assert len((await s.read()).readings) == 7


async def test_sonars_on_pty_and_socket(sim: SerialSimulation) -> None:
    s = SerialSonars(sim.sonar_url, clock=sim.clock)
    async with s:
        assert s.board_status().alive
        sim.advance(0.1)
        await asyncio.to_thread(sim.settle)
        await _wait_for(lambda: s.counters().frames_in >= 16)
        scan = await s.read()
        c = s.counters()
    assert c.corrupted == c.dropped == 0
    front, left, right = scan.readings[:3]
    # Robot at (1, 1.5) facing +x in a 6 m x 3 m room; transducers 0.15 m off centre.
    assert front.status is hal.SonarStatus.OUT_OF_RANGE  # 4.85 m to the wall, over 3 m
    assert left.range == pytest.approx(1.35, abs=0.03)
    assert right.range == pytest.approx(1.35, abs=0.03)
    # Deactivation stopped the pinging.
    await _wait_for(lambda: sim.sonar_board.configs[-1].enable_mask == 0)
    assert not sim.sonar_board.pinging


async def test_sonars_survive_unplug(pty_sim: SerialSimulation) -> None:
    sim = pty_sim
    s = SerialSonars(sim.sonar_url, clock=sim.clock, backoff_initial=0.01, backoff_max=0.05)
    async with s:
        configs = len(sim.sonar_board.configs)
        before = (await s.read()).readings[1].stamp
        sim.unplug("sonar")
        await _wait_for(lambda: s.link_fault is not None)
        assert not s.board_status().alive
        sim.replug("sonar")
        await _wait_for(lambda: s.link_fault is None and s.counters().reconnects == 1)
        # The board is configured again (it may have restarted) and readings flow.
        await _wait_for(lambda: len(sim.sonar_board.configs) > configs)
        sim.advance(0.2)
        await asyncio.to_thread(sim.settle)
        deadline = time.monotonic() + 5.0
        while (scan := await s.read()).readings[1].stamp <= before:
            assert time.monotonic() < deadline, "no fresh reading after the reconnect"
            await asyncio.sleep(0.005)
        assert s.board_status().alive
    assert scan.readings[1].valid


async def test_port_unplugged_fault_pulls_both_ports() -> None:
    robot = _robot()
    with SerialSimulation(robot, transport="socket") as sim:
        d = SimSerialDrive(sim, backoff_initial=0.01, backoff_max=0.02)
        s = SimSerialSonars(sim, backoff_initial=0.01, backoff_max=0.02)
        async with d, s:
            await _cruise(sim, d, 0.2)
            robot.faults.port_unplugged = True
            await _wait_for(lambda: s.link_fault is not None)
            with pytest.raises(HalOperationError):
                for _ in range(5):
                    await d.send(WheelSetpoint(CRUISE, CRUISE))
                    await asyncio.sleep(0.005)
            assert d.health().link_fault is not None
            robot.faults.port_unplugged = False
            await _wait_for(lambda: d.health().link_fault is None and s.link_fault is None)
            assert d.counters().reconnects == 1
            assert s.counters().reconnects == 1
            await _cruise(sim, d, 0.6)
            assert (await d.read()).left.velocity == pytest.approx(CRUISE, abs=0.01)


async def test_latency_within_the_reply_timeout_is_tolerated(pty_sim: SerialSimulation) -> None:
    sim = pty_sim
    sim.robot.faults.latency = 0.01
    async with _drive(sim, reply_timeout=0.2) as d:
        await _cruise(sim, d, 0.6)
        fb = await d.read()
        c = d.counters()
    assert fb.left.velocity == pytest.approx(CRUISE, abs=0.01)
    assert c.frames_in == c.frames_out
    assert c.dropped == c.corrupted == 0


async def test_realtime_simulation_runs_on_the_wall_clock() -> None:
    sim = SerialSimulation(_robot())
    sim.start(realtime=True)
    try:
        async with SimSerialDrive(sim) as d:
            t0 = sim.now()
            for _ in range(15):
                await d.send(WheelSetpoint(CRUISE, CRUISE))
                await asyncio.sleep(PERIOD)
            fb = await d.read()
        # Time moved by itself (no advance) and the wheels with it.
        assert sim.now() > t0
        assert fb.left.position > 0.0
        assert fb.left.stamp > t0
    finally:
        sim.close()
