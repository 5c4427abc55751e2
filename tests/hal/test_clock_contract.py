"""The clock contract (:mod:`hal.clock`), one suite run against every clock there is.

The wall clock (with and without its precise finish), the simulation's virtual clock on
a free-running runner, the CAN simulation's step clock and the serial simulation's step
clock. Only the wall clocks' runs take wall time (a few milliseconds): the virtual ones
never wait for it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator
from dataclasses import dataclass

import pytest

from hal.clock import Clock, Hold, Holds, MonotonicClock
from planner.geometry import Pose
from sim_hal.can_nodes import SimStepClock
from sim_hal.clock import VirtualClock
from sim_hal.inproc import SimRunner
from sim_hal.robot import SimRobot
from sim_hal.serial_devices import SerialSimulation

pytestmark = [pytest.mark.asyncio, pytest.mark.wallclock]

CLOCKS = ("monotonic", "monotonic-plain", "virtual", "sim-can-step", "sim-serial-step")
WAIT = 10.0  # longest any wait may take before the test fails as hung [s, wall]


@dataclass
class Rig:
    clock: Clock
    virtual: bool  # time passes only as the simulation moves it


@contextlib.asynccontextmanager
async def open_clock(kind: str) -> AsyncIterator[Rig]:
    if kind == "monotonic":
        yield Rig(MonotonicClock(), False)
    elif kind == "monotonic-plain":
        yield Rig(MonotonicClock(finish=0.0), False)
    elif kind == "virtual":
        runner = SimRunner(SimRobot(None, Pose(0.0, 0.0, 0.0)), VirtualClock(), free_run=True)
        async with runner:
            yield Rig(runner.clock, True)
    elif kind == "sim-can-step":
        runner = SimRunner(SimRobot(None, Pose(0.0, 0.0, 0.0)), VirtualClock(start=3.0))
        yield Rig(SimStepClock(runner), True)
    else:
        with SerialSimulation(SimRobot(None, Pose(0.0, 0.0, 0.0))) as sim:
            yield Rig(sim.clock, True)


async def bounded(aw: asyncio.Future[None] | asyncio.Task[None]) -> None:
    await asyncio.wait_for(aw, WAIT)


async def yield_many(n: int = 300) -> None:
    # More turns of the event loop than a free-running runner lets pass before it moves
    # time to the next deadline (sim_hal.inproc's settling).
    for _ in range(n):
        await asyncio.sleep(0)


@pytest.mark.parametrize("kind", CLOCKS)
async def test_every_clock_is_a_clock(kind: str) -> None:
    async with open_clock(kind) as rig:
        assert isinstance(rig.clock, Clock)
        t = rig.clock.now()
        assert isinstance(t, float) and math.isfinite(t)


@pytest.mark.parametrize("kind", CLOCKS)
async def test_a_sleep_lasts_its_interval_and_time_never_goes_back(kind: str) -> None:
    async with open_clock(kind) as rig:
        clock = rig.clock
        for dt in (0.0005, 0.003, 0.012):
            t0 = clock.now()
            await bounded(asyncio.ensure_future(clock.sleep(dt)))
            elapsed = clock.now() - t0
            assert elapsed >= dt - 1e-9
            if rig.virtual:
                assert elapsed == pytest.approx(dt, abs=1e-9)
        t = clock.now()
        for _ in range(100):
            assert clock.now() >= t
            t = clock.now()


@pytest.mark.parametrize("kind", CLOCKS)
async def test_sleeps_of_no_time_return(kind: str) -> None:
    async with open_clock(kind) as rig:
        t0 = rig.clock.now()
        await bounded(asyncio.ensure_future(rig.clock.sleep(0.0)))
        await bounded(asyncio.ensure_future(rig.clock.sleep(-1.0)))
        if rig.virtual:
            assert rig.clock.now() == t0


@pytest.mark.parametrize("kind", CLOCKS)
async def test_a_hold_keeps_virtual_time_still_and_wall_time_running(kind: str) -> None:
    async with open_clock(kind) as rig:
        clock = rig.clock
        first, second = clock.hold(), clock.hold()
        assert isinstance(first, Hold) and not first.released
        t0 = clock.now()
        sleeper = asyncio.ensure_future(clock.sleep(0.01))
        await yield_many()
        if not rig.virtual:
            await bounded(sleeper)  # wall time passes whatever the program holds
            first.release()
            second.release()
            return
        assert not sleeper.done() and clock.now() == t0
        first.release()
        first.release()  # idempotent: the other hold still holds
        await yield_many()
        assert not sleeper.done() and clock.now() == t0
        second.release()
        await bounded(sleeper)
        assert clock.now() == pytest.approx(t0 + 0.01, abs=1e-9)
        assert first.released and second.released


# ------------------------------------------------------------------ holds


async def test_holds_count_and_a_wall_hold_holds_nothing() -> None:
    holds = Holds()
    a, b = holds.hold(), holds.hold()
    a.release()
    assert holds.held
    a.release()  # a second release does not release another hold
    assert holds.held
    b.release()
    assert not holds.held
    wall = MonotonicClock().hold()
    wall.release()
    assert wall.released


# ------------------------------------------------------------------ the wall clock's own


@pytest.mark.parametrize("finish", [0.0, 0.0015, 0.02])
async def test_monotonic_sleep_never_ends_early(finish: float) -> None:
    # The finishing time.sleep must still honour the whole interval: waking early would
    # run a cycle before its deadline.
    clock = MonotonicClock(finish=finish)
    for dt in (0.0, 0.0005, 0.003, 0.012):
        t0 = clock.now()
        await clock.sleep(dt)
        assert clock.now() - t0 >= dt


@pytest.mark.parametrize("finish", [-0.001, 0.1, float("nan")])
async def test_monotonic_clock_rejects_bad_finish(finish: float) -> None:
    with pytest.raises(ValueError, match="finish"):
        MonotonicClock(finish=finish)
