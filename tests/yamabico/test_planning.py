"""The planning worker: queries in a thread, numbered by generation, handed back once, and
the clock held while the current one runs."""

from __future__ import annotations

import asyncio
import math
import threading

import pytest

from hal.clock import Hold, Holds
from planner.config import RobotConfig
from planner.curves import LineSpec, PieceSpec
from planner.curves import Path as PlanPath
from planner.geometry import Pose
from planner.query import Plan
from yamabico.components import TrajectoryLike
from yamabico.planning import PlanningWorker

pytestmark = pytest.mark.asyncio

LIMITS = RobotConfig().limits()
WAIT = 10.0  # longest any wait may take before the test fails as hung [s]


class HeldClock:
    """A clock that only keeps count of its holds (time itself plays no part here)."""

    def __init__(self) -> None:
        self.holds = Holds()
        self.taken = 0

    def now(self) -> float:
        return 0.0

    async def sleep(self, dt: float) -> None:
        await asyncio.sleep(0)

    def hold(self) -> Hold:
        self.taken += 1
        return self.holds.hold()


def line(start: Pose, goal: Pose) -> Plan:
    length = math.hypot(goal.x - start.x, goal.y - start.y)
    path = PlanPath.from_segments(start, PieceSpec(1, (LineSpec(length),), smooth=True))
    return Plan.ok(start, path.end, start, path.end, path, length, LIMITS)


def no_reference(path: PlanPath) -> TrajectoryLike:
    raise RuntimeError("generator bug")


class Reference:
    def __init__(self) -> None:
        self.thread = ""

    def __call__(self, path: PlanPath) -> TrajectoryLike:
        self.thread = threading.current_thread().name
        return path  # type: ignore[return-value]  # stands in for a trajectory


async def settled(worker: PlanningWorker) -> None:
    for _ in range(int(WAIT / 0.001)):
        if not worker.pending:
            await asyncio.sleep(0)  # the done callback has run: pending is cleared there
            return
        await asyncio.sleep(0.001)
    raise AssertionError("the query did not end")


async def test_a_result_comes_back_once_made_off_the_loop() -> None:
    worker = PlanningWorker(line, HeldClock())
    ref = Reference()
    goal = Pose(1.0, 0.0, 0.0)
    assert worker.take() is None and not worker.pending
    worker.start(Pose(0.0, 0.0, 0.0), goal, ref)
    assert worker.pending
    await settled(worker)
    result = worker.take()
    assert result is not None and result.goal == goal and result.error is None
    assert result.plan is not None and result.trajectory is result.plan.path
    assert ref.thread.startswith("yamabico-planner")
    assert worker.take() is None  # taken once
    assert not worker.clock.holds.held  # type: ignore[attr-defined]
    worker.start(Pose(0.0, 0.0, 0.0), goal, ref)
    worker.close()  # a run that ends drops its query: the clock is free again
    assert not worker.clock.holds.held  # type: ignore[attr-defined]


async def test_a_dropped_or_superseded_query_is_never_handed_back() -> None:
    release = threading.Event()
    clock = HeldClock()

    def slow(start: Pose, goal: Pose) -> Plan:
        release.wait(WAIT)
        return line(start, goal)

    worker = PlanningWorker(slow, clock)
    worker.start(Pose(0.0, 0.0, 0.0), Pose(1.0, 0.0, 0.0), Reference())
    assert clock.holds.held
    worker.drop()
    # The current generation runs nothing: the clock is free though the thread works on.
    assert not worker.pending and not clock.holds.held
    worker.start(Pose(0.0, 0.0, 0.0), Pose(2.0, 0.0, 0.0), Reference())
    first = worker.generation
    worker.start(Pose(0.0, 0.0, 0.0), Pose(3.0, 0.0, 0.0), Reference())
    assert worker.generation == first + 1 and worker.pending
    assert clock.holds.held and clock.taken == 3  # held throughout the superseding
    release.set()
    await settled(worker)
    assert not clock.holds.held
    result = worker.take()
    assert result is not None and result.goal == Pose(3.0, 0.0, 0.0)
    worker.close()


async def test_failures_come_back_as_results_with_the_reason() -> None:
    def broken(start: Pose, goal: Pose) -> Plan:
        raise ValueError("no map")

    worker = PlanningWorker(broken, HeldClock())
    worker.start(Pose(0.0, 0.0, 0.0), Pose(1.0, 0.0, 0.0), Reference())
    await settled(worker)
    result = worker.take()
    assert result is not None and result.plan is None
    assert result.error is not None and "no map" in result.error
    worker.plan_fn = line
    worker.start(Pose(0.0, 0.0, 0.0), Pose(1.0, 0.0, 0.0), no_reference)
    await settled(worker)
    result = worker.take()
    assert result is not None and result.plan is not None and result.trajectory is None
    assert isinstance(result.trajectory_error, RuntimeError)
    worker.close()
