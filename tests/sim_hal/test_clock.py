"""The simulation's clocks: the virtual clock's sleepers and holds, the step clocks' steps.

What every clock must do is :mod:`tests.hal.test_clock_contract`'s; these are the parts
only the simulation's clocks have.
"""

from __future__ import annotations

import asyncio

import pytest

from sim_hal.clock import VirtualClock
from sim_hal.serial_devices import SerialStepClock

pytestmark = pytest.mark.asyncio


async def test_virtual_sleepers_wake_at_their_deadlines_in_order() -> None:
    clock = VirtualClock(start=5.0)
    woke: list[tuple[str, float]] = []

    async def sleeper(name: str, dt: float) -> None:
        await clock.sleep(dt)
        woke.append((name, clock.now()))

    tasks = [asyncio.create_task(sleeper(n, dt)) for n, dt in (("b", 0.3), ("a", 0.1), ("c", 0.3))]
    await asyncio.sleep(0)
    assert clock.next_deadline() == pytest.approx(5.1)
    clock.advance(0.05)
    await asyncio.sleep(0)
    assert woke == []
    clock.advance(0.05)
    await asyncio.sleep(0)
    assert [n for n, _ in woke] == ["a"]
    clock.advance(1.0)
    await asyncio.gather(*tasks)
    assert [n for n, _ in woke] == ["a", "b", "c"]  # equal deadlines keep their order
    assert clock.now() == pytest.approx(6.1)
    assert clock.next_deadline() is None


async def test_virtual_time_stands_still_without_advance() -> None:
    clock = VirtualClock()
    task = asyncio.create_task(clock.sleep(0.01))
    for _ in range(20):
        await asyncio.sleep(0)
    assert not task.done()
    assert clock.now() == 0.0
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert clock.next_deadline() is None  # a cancelled sleeper is forgotten


async def test_zero_sleep_yields_and_bad_advance_is_refused() -> None:
    clock = VirtualClock()
    await clock.sleep(0.0)
    with pytest.raises(ValueError, match="dt"):
        clock.advance(-1.0)


async def test_a_held_virtual_clock_registers_no_deadline_until_released() -> None:
    clock = VirtualClock(start=1.0)
    hold = clock.hold()
    task = asyncio.create_task(clock.sleep(0.5))
    for _ in range(20):
        await asyncio.sleep(0)
    # A runner advancing to the next deadline finds none: time stands still while held.
    assert clock.next_deadline() is None and not task.done()
    clock.advance(2.0)  # whoever owns the clock may still move it
    hold.release()
    for _ in range(5):
        await asyncio.sleep(0)
    assert clock.next_deadline() == pytest.approx(3.5)  # counted from the release
    clock.advance(0.5)
    await task


class FakeSerialSimulation:
    """What a serial step clock uses of its simulation."""

    def __init__(self, realtime: bool = False) -> None:
        self.t = 0.0
        self.settled = 0
        self.realtime = realtime

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt

    def settle(self, timeout: float) -> bool:
        self.settled += 1
        return True


async def test_serial_step_clock_steps_the_simulation() -> None:
    sim = FakeSerialSimulation()
    clock = SerialStepClock(sim)  # type: ignore[arg-type]
    await clock.sleep(0.25)
    await clock.sleep(0.0)
    assert clock.now() == pytest.approx(0.25) and sim.settled == 1
    with pytest.raises(ValueError, match="settle"):
        SerialStepClock(sim, settle=0.0)  # type: ignore[arg-type]


async def test_serial_step_clock_in_real_time_only_waits() -> None:
    sim = FakeSerialSimulation(realtime=True)
    clock = SerialStepClock(sim)  # type: ignore[arg-type]
    hold = clock.hold()  # real time cannot stand still: the hold holds nothing
    await clock.sleep(0.001)
    hold.release()
    assert sim.t == 0.0 and sim.settled == 0


async def test_a_free_running_clock_wakes_every_sleeper_at_its_deadline_in_order() -> None:
    # Sleeps step the clock themselves when nothing else can run; with several sleepers
    # each still wakes exactly at its deadline, and time never moves past a woken task
    # before it ran.
    from planner.geometry import Pose
    from sim_hal.inproc import SimRunner
    from sim_hal.robot import SimConfig, SimRobot

    clock = VirtualClock()
    runner = SimRunner(SimRobot(None, Pose(0.0, 0.0, 0.0), SimConfig()), clock,
                       physics_rate=100.0, free_run=True)
    woke: list[tuple[float, str, float]] = []

    async def sleeper(name: str, dt: float, n: int) -> None:
        for k in range(1, n + 1):
            await clock.sleep(dt)
            woke.append((clock.now(), name, k * dt))

    async with runner:
        await asyncio.gather(sleeper("fast", 0.01, 50), sleeper("slow", 0.035, 14),
                             sleeper("alone", 0.2, 3))
    assert len(woke) == 67
    assert [t for t, _, _ in woke] == sorted(t for t, _, _ in woke)
    for now, name, due in woke:
        assert now == pytest.approx(due, abs=1e-9), name
    assert runner.robot.time == pytest.approx(clock.now())
