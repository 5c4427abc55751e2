"""``python -m tools.bench sim``: how fast ``yamabico sim`` runs the demo mission.

The mission of ``make demo`` (bundled office, meeting room -> office N5) through
:func:`tools.cli.mission.run_mission` on the in-process simulated robot, as ``yamabico
sim`` runs it (sonar correction on, ideal robot), ``repeats`` times on one prepared
planner. Reported per run: simulated seconds, wall seconds of the loop, simulated seconds
per wall second (and per CPU second of the process, which another program on the machine
disturbs less), and where the wall time went: the planner (the query, planned before the
loop starts, and the planner's share of the loop), the simulated robot's physics and
sonars (:meth:`sim_hal.inproc.SimRunner.run_until` and
:meth:`sim_hal.robot.SimRobot.sonar_scan`), and the rest (the daemon's cycle and the event
loop). Goal: at least 100 simulated seconds per wall second.
"""

from __future__ import annotations

import asyncio
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from sim_hal.inproc import SimRunner
from sim_hal.robot import SimRobot
from tools.bench.result import BenchResult
from tools.cli.cmd_demo import demo_mission
from tools.cli.mission import PlanCache, load_inputs, run_mission

GOAL = 100.0


@dataclass
class _Clock:
    """Wall time spent inside some functions [s]."""

    seconds: float = 0.0


@contextmanager
def _timed(owner: type, name: str, acc: _Clock) -> Iterator[None]:
    """Add the wall time of every call of ``owner.name`` to ``acc`` while inside."""
    inner: Callable[..., Any] = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            acc.seconds += time.perf_counter() - t0

    setattr(owner, name, wrapper)
    try:
        yield
    finally:
        setattr(owner, name, inner)


@dataclass(frozen=True)
class SimRun:
    """One mission: simulated, wall and CPU seconds, and the parts of the wall time [s]."""

    virtual_s: float
    wall_s: float
    cpu_s: float
    plan_s: float
    planner_s: float
    physics_s: float
    arrived: bool


def measure(repeats: int = 3) -> list[SimRun]:
    """Run the demo mission ``repeats`` times; the first plan is made (and kept) before."""
    inputs = load_inputs("office")
    cache = PlanCache(inputs.planner())
    start, goal = demo_mission()
    runs = []
    for _ in range(repeats):
        physics, planner = _Clock(), _Clock()
        with (_timed(SimRunner, "run_until", physics), _timed(SimRobot, "sonar_scan", physics),
              _timed(PlanCache, "plan", planner)):
            c0 = time.process_time()
            result = asyncio.run(run_mission(inputs, start, goal, planner=cache))
            cpu = time.process_time() - c0
        s = result.summary
        # The query planned before the loop is in plan_s; what the loop's requests cost is
        # the rest of the planner's time.
        runs.append(SimRun(s["virtual_s"], s["wall_s"], cpu, s["plan_s"],
                           max(planner.seconds - s["plan_s"], 0.0), physics.seconds,
                           bool(s["arrived"])))
    return runs


def bench_sim(repeats: int = 3) -> BenchResult:
    """The table of :func:`measure`."""
    runs = measure(repeats)
    res = BenchResult(
        "yamabico sim: the demo mission (office, meeting room -> office N5, in process)",
        ["run", "sim s", "wall s", "sim s / wall s", "sim s / CPU s", "planning s (before)",
         "planner in loop", "physics + sonars", "daemon + event loop", "arrived"],
    )
    for i, r in enumerate(runs):
        rest = r.wall_s - r.planner_s - r.physics_s
        res.rows.append([
            str(i + 1), f"{r.virtual_s:.1f}", f"{r.wall_s:.2f}", f"{r.virtual_s / r.wall_s:.0f}x",
            f"{r.virtual_s / r.cpu_s:.0f}x", f"{r.plan_s:.3f}",
            f"{100 * r.planner_s / r.wall_s:.0f}%", f"{100 * r.physics_s / r.wall_s:.0f}%",
            f"{100 * rest / r.wall_s:.0f}%", "yes" if r.arrived else "no",
        ])
    median = statistics.median(r.virtual_s / r.wall_s for r in runs)
    res.notes.append(f"median {median:.0f}x real time; goal: at least {GOAL:.0f}x "
                     f"({'met' if median >= GOAL else 'not met'})")
    res.notes.append("the CPU column counts the whole process (the loop and any other "
                     "thread); the shares are of the loop's wall time (timing wrappers "
                     "included)")
    return res
