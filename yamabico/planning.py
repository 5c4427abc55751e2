"""The daemon's planning worker: goals planned in a thread while the loop keeps cycling.

A query takes from milliseconds to seconds, far longer than a control cycle, so it runs in
a worker thread (``loop.run_in_executor``), and so does the reference made from its path
(several milliseconds for a long path, which would stretch the cycle that adopts the
plan). Queries are numbered by *generation*: starting a query, or dropping the current
one, moves to a new generation, and only a result of the current generation is handed
back (:meth:`PlanningWorker.take`), so a superseded query's plan is never adopted however
late it ends. The worker is driven from the event loop's thread only.

While the current generation's query runs, the worker holds the clock
(:meth:`hal.clock.Clock.hold`): on a virtual clock no time passes meanwhile, so planning
takes no simulated time however long the host takes, and the plan is adopted in the next
cycle; a wall clock's time passes anyway, and the loop cycles on while the thread plans.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
from dataclasses import dataclass

from hal.clock import Clock, Hold
from planner.geometry import Pose
from planner.query import Plan
from yamabico.components import PlanFunction, TrajectoryFactory, TrajectoryLike

__all__ = ["PlanResult", "PlanningWorker"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class PlanResult:
    """What one query produced.

    Parameters
    ----------
    generation
        The query's generation.
    goal
        The goal it planned to.
    plan
        The planner's answer (``ok`` or ``no_path``), ``None`` when the planner raised.
    error
        Why there is no plan (the planner's exception), ``None`` otherwise.
    trajectory
        The reference of the plan's path, ``None`` without a path or when making it failed.
    trajectory_error
        Why the reference could not be made, ``None`` otherwise.
    """

    generation: int
    goal: Pose
    plan: Plan | None
    error: str | None
    trajectory: TrajectoryLike | None = None
    trajectory_error: Exception | None = None


class PlanningWorker:
    """Plans goals in one worker thread; the newest query supersedes the others.

    Parameters
    ----------
    plan_fn
        The planner ``(start, goal) -> Plan``, called in the worker thread.
    clock
        The clock held while the current query runs (module docstring).
    """

    def __init__(self, plan_fn: PlanFunction, clock: Clock) -> None:
        self.plan_fn = plan_fn
        self.clock = clock
        self._hold: Hold | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._generation = 0
        self._result: PlanResult | None = None
        # Generations whose query (and reference) is still being computed off the loop.
        self._in_flight: set[int] = set()

    @property
    def generation(self) -> int:
        """The current generation: results of any other one are dropped."""
        return self._generation

    @property
    def pending(self) -> bool:
        """Whether the current generation's query (with its reference) is still running."""
        return self._generation in self._in_flight

    def open(self) -> None:
        """Make the worker thread (idempotent)."""
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="yamabico-planner"
            )

    def close(self) -> None:
        """Drop a running query and let the thread go (queries not yet begun are cancelled)."""
        self.drop()
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    def drop(self) -> None:
        """Move to a new generation: whatever is running now will not be handed back."""
        self._generation += 1
        self._set_hold(None)

    def _set_hold(self, hold: Hold | None) -> None:
        # The new hold is taken before the old one is released, so a query superseding
        # another keeps the clock held throughout.
        old, self._hold = self._hold, hold
        if old is not None:
            old.release()

    def start(self, start: Pose, goal: Pose, make_trajectory: TrajectoryFactory) -> None:
        """Plan ``start -> goal`` and make its reference, in a new generation.

        Must be called from the running event loop, whose thread gets the result.
        """
        loop = asyncio.get_running_loop()
        self._set_hold(self.clock.hold())
        self._generation += 1
        gen = self._generation
        self.open()
        plan_fn = self.plan_fn

        def work() -> PlanResult:
            plan = plan_fn(start, goal)
            if plan.status != "ok" or plan.path is None:
                return PlanResult(gen, goal, plan, None)
            try:
                traj = make_trajectory(plan.path)
            except Exception as exc:  # a generator bug must not kill the loop
                return PlanResult(gen, goal, plan, None, trajectory_error=exc)
            return PlanResult(gen, goal, plan, None, trajectory=traj)

        self._in_flight.add(gen)
        fut = loop.run_in_executor(self._executor, work)

        def done(f: asyncio.Future[PlanResult]) -> None:
            self._in_flight.discard(gen)
            if gen == self._generation:
                self._set_hold(None)
            if f.cancelled():
                return
            exc = f.exception()
            if exc is not None:
                _log.error("planner failed for goal %s", goal, exc_info=exc)
                self._result = PlanResult(gen, goal, None, f"planner failed: {exc!r}")
            else:
                self._result = f.result()

        fut.add_done_callback(done)

    def take(self) -> PlanResult | None:
        """The latest result if it is of the current generation (taken once), else ``None``.

        A result of another generation is discarded.
        """
        result, self._result = self._result, None
        if result is not None and result.generation == self._generation:
            return result
        return None
