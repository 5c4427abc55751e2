"""``python -m tools.bench sim``: how fast ``yamabico sim`` runs the demo mission.

The mission of ``make demo`` (bundled office, meeting room -> office N5) through
:func:`tools.cli.mission.run_mission` on the in-process simulated robot, as ``yamabico
sim`` runs it (sonar correction on, ideal robot), ``repeats`` times on one prepared
planner, uninstrumented. Reported per run: simulated seconds, wall seconds of the loop,
simulated seconds per wall second (and per CPU second of the process, which another
program on the machine disturbs less), and the planner's time: the query, planned before
the loop starts, and what the daemon's requests cost inside the loop. Goal: at least 100
simulated seconds per wall second. Before each run the host's speed is timed
(:func:`tools.bench.host.reference_ms`): a run with a slower reference ran on a slower
host.

Then one more run with every component's calls timed (:data:`COMPONENTS`; the wrappers'
own cost, a few tenths of a microsecond per call, lands in the components): the wall
microseconds per control cycle of each and of the rest (the daemon's cycle around them,
the in-process HAL, the virtual clock and the event loop).
"""

from __future__ import annotations

import asyncio
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any

from sim_hal.inproc import SimRunner
from sim_hal.robot import SimRobot
from tools.bench.host import reference_ms
from tools.bench.result import BenchResult
from tools.cli.cmd_demo import demo_mission
from tools.cli.mission import MissionInputs, PlanCache, load_inputs, run_mission
from yamabico.daemon import Daemon
from yamabico.estimation import Odometry, SonarCorrector
from yamabico.limiter import WheelLimiter
from yamabico.plausibility import DrivePlausibility
from yamabico.tracking import KanayamaTracker, SettleController
from yamabico.trajectory import Trajectory

GOAL = 100.0

#: The parts of a cycle timed apart: (name, the methods whose calls are its time). None
#: of these calls another of them.
COMPONENTS: tuple[tuple[str, tuple[tuple[type, str], ...]], ...] = (
    ("planner (in the loop)", ((PlanCache, "plan"),)),
    ("physics", ((SimRunner, "run_until"),)),
    ("simulated sonars", ((SimRobot, "sonar_scan"),)),
    ("odometry + EKF", ((Odometry, "update"), (SonarCorrector, "predict"),
                        (SonarCorrector, "correct"))),
    ("reference + tracker + limiter", ((Trajectory, "at"), (KanayamaTracker, "command"),
                                       (SettleController, "step"), (WheelLimiter, "limit"))),
    ("watchdogs + plausibility", ((Daemon, "_watchdog"), (DrivePlausibility, "check_wheels"),
                                  (DrivePlausibility, "check_sonars"))),
)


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
    """One mission: simulated, wall and CPU seconds, the planner's seconds [s], cycles, and
    the host's reference time just before it [ms]."""

    virtual_s: float
    wall_s: float
    cpu_s: float
    plan_s: float
    planner_s: float
    cycles: int
    arrived: bool
    host_ms: float


@dataclass(frozen=True)
class Breakdown:
    """Wall time per control cycle of each component of :data:`COMPONENTS` [s]."""

    cycles: int
    wall_s: float
    parts: dict[str, float]

    @property
    def rest(self) -> float:
        """The loop's wall time outside the components [s]."""
        return self.wall_s - sum(self.parts.values())


def _run(inputs: MissionInputs, cache: PlanCache) -> SimRun:
    start, goal = demo_mission()
    host = reference_ms()
    planner = _Clock()
    with _timed(PlanCache, "plan", planner):
        c0 = time.process_time()
        result = asyncio.run(run_mission(inputs, start, goal, planner=cache))
        cpu = time.process_time() - c0
    s = result.summary
    # The query planned before the loop is in plan_s; what the loop's requests cost is
    # the rest of the planner's time.
    return SimRun(s["virtual_s"], s["wall_s"], cpu, s["plan_s"],
                  max(planner.seconds - s["plan_s"], 0.0), int(s["cycles"]),
                  bool(s["arrived"]), host)


def measure(repeats: int = 3) -> list[SimRun]:
    """Run the demo mission ``repeats`` times; the first plan is made (and kept) before."""
    inputs = load_inputs("office")
    cache = PlanCache(inputs.planner())
    return [_run(inputs, cache) for _ in range(repeats)]


def breakdown() -> Breakdown:
    """One more run of the demo mission with the components timed (module docstring)."""
    inputs = load_inputs("office")
    cache = PlanCache(inputs.planner())
    start, goal = demo_mission()
    asyncio.run(run_mission(inputs, start, goal, planner=cache))  # plans, warms up
    clocks = {name: _Clock() for name, _ in COMPONENTS}
    with ExitStack() as stack:
        for name, methods in COMPONENTS:
            for owner, method in methods:
                stack.enter_context(_timed(owner, method, clocks[name]))
        result = asyncio.run(run_mission(inputs, start, goal, planner=cache))
    s = result.summary
    return Breakdown(int(s["cycles"]), s["wall_s"],
                     {name: c.seconds for name, c in clocks.items()})


def bench_sim(repeats: int = 3) -> BenchResult:
    """The table of :func:`measure`, and :func:`breakdown` in the notes."""
    runs = measure(repeats)
    res = BenchResult(
        "yamabico sim: the demo mission (office, meeting room -> office N5, in process)",
        ["run", "sim s", "wall s", "sim s / wall s", "sim s / CPU s", "planning s (before)",
         "planner in loop s", "us per cycle", "arrived", "host ref ms"],
    )
    for i, r in enumerate(runs):
        res.rows.append([
            str(i + 1), f"{r.virtual_s:.1f}", f"{r.wall_s:.2f}", f"{r.virtual_s / r.wall_s:.0f}x",
            f"{r.virtual_s / r.cpu_s:.0f}x", f"{r.plan_s:.3f}", f"{r.planner_s:.3f}",
            f"{1e6 * r.wall_s / r.cycles:.0f}", "yes" if r.arrived else "no",
            f"{r.host_ms:.1f}",
        ])
    median = statistics.median(r.virtual_s / r.wall_s for r in runs)
    res.notes.append(f"median {median:.0f}x real time; goal: at least {GOAL:.0f}x "
                     f"({'met' if median >= GOAL else 'not met'})")
    res.notes.append("the CPU column counts the whole process (the loop and any other "
                     "thread)")
    res.notes.append("host ref: a fixed pure-Python loop timed before the run "
                     "(tools.bench.host); a larger value is a slower host")
    b = breakdown()
    parts = [*b.parts.items(), ("the rest: daemon cycle, HAL, clock, event loop", b.rest)]
    res.notes.append(f"wall time per cycle, one timed run ({1e6 * b.wall_s / b.cycles:.0f} us "
                     "per cycle with the timing wrappers): " + "; ".join(
                         f"{name} {1e6 * sec / b.cycles:.1f} us ({100 * sec / b.wall_s:.0f}%)"
                         for name, sec in parts))
    return res
