"""The in-process backend beyond the contract: faults, shared runner, clocks, registry."""

from __future__ import annotations

import contextlib

import pytest

import hal
from hal import HalOperationError, SonarStatus, WheelSetpoint
from hal.clock import MonotonicClock
from planner.geometry import Pose
from planner.world import World
from sim_hal.clock import VirtualClock
from sim_hal.faults import FaultSet
from sim_hal.inproc import SimDrive, SimRunner, SimSonars
from sim_hal.robot import SimRobot

pytestmark = pytest.mark.asyncio


def make_runner(faults: FaultSet | None = None, **kw: bool) -> SimRunner:
    world = World.from_polygons([(0.0, 0.0), (5.0, 0.0), (5.0, 3.0), (0.0, 3.0)])
    return SimRunner(SimRobot(world, Pose(2.0, 1.5, 0.0), faults=faults), VirtualClock(), **kw)


async def cruise(d: SimDrive, r: SimRunner, left: float, right: float, seconds: float) -> None:
    for _ in range(round(seconds / 0.02)):
        with contextlib.suppress(HalOperationError):  # refused while faulted: keep going
            await d.send(WheelSetpoint(left, right))
        await r.advance(0.02)


async def test_motor_stall_is_a_controller_fault_that_stops_both_wheels() -> None:
    faults = FaultSet()
    r = make_runner(faults)
    async with r.drive() as d:
        await cruise(d, r, 0.2, 0.2, 0.6)
        faults.motor_stall = "left"
        await r.advance(0.15)  # one monitor period
        h = d.health()
        assert not h.ok
        assert h.controllers[0].fault == "motor stalled"
        with pytest.raises(HalOperationError, match="motor stalled"):
            await d.send(WheelSetpoint(0.2, 0.2))
        await r.advance(0.5)
        fb = await d.read()
        assert abs(fb.right.velocity) < 1e-6  # zero commanded to the healthy wheel too
        with pytest.raises(HalOperationError, match="remains"):
            await d.clear_faults()
        faults.motor_stall = None
        await d.clear_faults()
        assert d.health().ok
        await cruise(d, r, 0.2, 0.2, 0.6)
        assert (await d.read()).left.velocity == pytest.approx(0.2, abs=1e-3)


async def test_stuck_encoder_is_frozen_feedback() -> None:
    faults = FaultSet()
    r = make_runner(faults)
    async with r.drive() as d:
        await cruise(d, r, 0.2, 0.2, 0.5)
        faults.stuck_encoder = "right"
        await cruise(d, r, 0.2, 0.2, 0.02)
        frozen = (await d.read()).right.position
        await cruise(d, r, 0.2, 0.2, 0.5)
        fb = await d.read()
        assert fb.right.position == frozen and fb.right.velocity == 0.0
        assert fb.left.position > frozen + 0.05
        assert d.health().ok  # a stuck encoder is silent: only the feedback shows it


async def test_watchdog_does_not_latch() -> None:
    r = make_runner()
    async with r.drive(watchdog_timeout=0.2) as d:
        await cruise(d, r, 0.2, 0.2, 0.5)
        await r.advance(0.6)
        assert abs((await d.read()).left.velocity) < 1e-4
        await cruise(d, r, 0.2, 0.2, 0.6)
        assert (await d.read()).left.velocity == pytest.approx(0.2, abs=1e-3)
        assert d.health().ok


async def test_drive_and_sonars_share_the_robot() -> None:
    r = make_runner()
    async with r.drive() as d, r.sonars(scan_period=0.0) as s:
        before = (await s.read()).readings[0]
        await cruise(d, r, 0.3, 0.3, 2.0)
        after = (await s.read()).readings[0]
        assert before.status is after.status is SonarStatus.OK
        assert before.range is not None and after.range is not None
        moved = r.robot.true_pose.x - 2.0
        assert before.range - after.range == pytest.approx(moved, abs=0.03)
        assert after.stamp == pytest.approx(r.now())


async def test_scan_period_caches_scans() -> None:
    r = make_runner()
    async with r.sonars(scan_period=0.05) as s:
        first = await s.read()
        await r.advance(0.02)
        assert await s.read() is first
        await r.advance(0.04)
        fresh = await s.read()
        assert fresh.readings[0].stamp == pytest.approx(0.06)


async def test_free_run_mission_loop_in_virtual_time() -> None:
    r = make_runner(free_run=True)
    clock = r.clock
    async with r, r.drive() as d:
        for _ in range(100):
            await d.send(WheelSetpoint(0.2, 0.2))
            await clock.sleep(0.01)
        assert clock.now() == pytest.approx(1.0)
        assert r.robot.time == pytest.approx(1.0)
        fb = await d.read()
        assert fb.left.velocity == pytest.approx(0.2, abs=1e-3)
        with pytest.raises(RuntimeError, match="free_run"):
            await r.advance(0.1)


async def test_real_clock_runner_follows_the_wall_clock() -> None:
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0))
    clock = MonotonicClock(finish=0.0)
    d = SimDrive(SimRunner(robot, clock))
    async with d:
        for _ in range(10):
            await d.send(WheelSetpoint(0.2, 0.2))
            await clock.sleep(0.02)
        fb = await d.read()
        assert fb.left.position > 0.0
        assert fb.left.stamp == pytest.approx(clock.now(), abs=0.05)
    # The runner was given, not made, by the drive: it outlives the drive.
    assert d.runner.running
    await d.runner.stop()
    assert not d.runner.running


async def test_owned_runner_from_options() -> None:
    owned = SimDrive(clock=MonotonicClock(finish=0.0))
    async with owned:
        assert owned.runner.running
    assert not owned.runner.running

    d = SimDrive(start=Pose(1.0, 1.0, 0.0), faults="motor_stall=left", clock=VirtualClock())
    assert d.robot.faults.motor_stall == "left"
    assert d.robot.true_pose == Pose(1.0, 1.0, 0.0)
    s = SimSonars(clock=VirtualClock())
    assert len(s.mounts) == 7
    with pytest.raises(ValueError, match="unknown fault"):
        SimDrive(faults="nonsense=1")


async def test_registry_entry_point() -> None:
    if "sim" not in hal.drive_backends():
        pytest.skip("the 'sim' entry points are not installed yet (pyproject)")
    d = hal.open_drive("sim", clock=VirtualClock())
    s = hal.open_sonars("sim", clock=VirtualClock())
    assert isinstance(d, SimDrive) and isinstance(s, SimSonars)
