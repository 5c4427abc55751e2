"""The daemon on virtual clocks: deadlines, overruns, watchdogs, e-stop, planner thread.

Most tests use an in-test drive with ideal wheels (speed = setpoint at once) on a clock
whose ``sleep`` jumps straight to the deadline, so the loop runs as fast as the host allows
and every time is exact; the last ones run the in-process simulator on its VirtualClock.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hal.base import Drive, Sonars
from hal.clock import Clock, Hold, Holds, MonotonicClock
from hal.errors import HalOperationError
from hal.types import (
    ControllerStatus,
    DriveFeedback,
    DriveHealth,
    SonarMount,
    SonarReading,
    SonarScan,
    SonarStatus,
    WheelSetpoint,
    WheelState,
    yamabico11_sonars,
)
from planner.config import RobotConfig
from planner.curves import ArcSpec, LineSpec, PieceSpec
from planner.curves import Path as PlanPath
from planner.geometry import Pose, wrap_angle
from planner.query import Plan
from planner.world import World
from sim_hal.clock import VirtualClock
from sim_hal.inproc import SimRunner
from sim_hal.robot import SimRobot
from yamabico.components import Components, LimiterLike, QueryPlannerLike, TrajectoryLike
from yamabico.config import DaemonConfig, parse_daemon_config
from yamabico.core import ConfigConflict, KanayamaTracker, RefPoint, Twist
from yamabico.daemon import Daemon
from yamabico.estimation import arc_step
from yamabico.states import Mode, TransitionError
from yamabico.telemetry import (
    JsonlTelemetry,
    MemoryTelemetry,
    TelemetryRecord,
    read_jsonl,
    validate_record,
)

pytestmark = pytest.mark.asyncio

CONFIG = DaemonConfig()
ROBOT = CONFIG.robot_config
RATE = 100.0
PERIOD = 1.0 / RATE
ZERO = WheelSetpoint(0.0, 0.0)
ORIGIN = Pose(0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- fakes


class JumpClock:
    """Virtual time that jumps to each sleeper's deadline at once.

    While held (the daemon holds its clock while it plans) a sleep first waits (wall time)
    for the release, so planning takes no virtual time however long the planner thread
    runs; with ``honour_holds`` false, time jumps on meanwhile.
    """

    def __init__(self, t: float = 10.0) -> None:
        self.t = t
        self.honour_holds = True
        self._holds = Holds()

    def now(self) -> float:
        return self.t

    def hold(self) -> Hold:
        return self._holds.hold() if self.honour_holds else Hold()

    async def sleep(self, dt: float) -> None:
        await self._holds.wait()
        self.t += max(0.0, dt)
        await asyncio.sleep(0)  # let callbacks (e.g. a finished plan) run


class FakeDrive(Drive):
    """Ideal wheels on a clock, with switches for the faults the watchdogs must catch."""

    def __init__(self, clock: Clock, start: Pose = ORIGIN) -> None:
        super().__init__()
        self.clock = clock
        self.pose = start
        self.v = (0.0, 0.0)
        self.pos = [0.0, 0.0]
        self.t_last = clock.now()
        self.fault: str | None = None  # a motor controller fault
        self.link: str | None = None  # a bus or port fault
        self.read_error: str | None = None  # reads raise
        self.estopped = False
        self.estop_calls = 0
        self.mode_of: Callable[[], Mode] | None = None
        self.sends: list[tuple[float, WheelSetpoint, Mode | None]] = []
        self._frozen: DriveFeedback | None = None

    def _advance(self) -> None:
        now = self.clock.now()
        dt = now - self.t_last
        self.t_last = now
        if dt <= 0.0:
            return
        dl, dr = self.v[0] * dt, self.v[1] * dt
        self.pos[0] += dl
        self.pos[1] += dr
        half = ROBOT.robot.half_tread
        self.pose = arc_step(self.pose, 0.5 * (dl + dr), (dr - dl) / (2.0 * half))

    def feedback(self) -> DriveFeedback:
        now = self.clock.now()
        return DriveFeedback(WheelState(self.pos[0], self.v[0], now),
                             WheelState(self.pos[1], self.v[1], now))

    async def _on_configure(self) -> None: ...
    async def _on_activate(self) -> None: ...
    async def _on_deactivate(self) -> None: ...
    async def _on_close(self) -> None: ...

    async def _send(self, setpoint: WheelSetpoint) -> None:
        self._advance()
        self.sends.append((self.clock.now(), setpoint,
                           self.mode_of() if self.mode_of is not None else None))
        if self.estopped or self.fault or self.link:
            self.v = (0.0, 0.0)
            raise HalOperationError("refused: faulted or e-stopped")
        self.v = (setpoint.left, setpoint.right)

    async def _read(self) -> DriveFeedback:
        self._advance()
        if self.read_error is not None:
            raise HalOperationError(self.read_error)
        if self._frozen is not None:
            return self._frozen
        return self.feedback()

    def cut_feedback(self, cut: bool = True) -> None:
        """Freeze the feedback as it is now (stamps stop advancing), or resume it."""
        self._advance()
        self._frozen = self.feedback() if cut else None

    async def _estop(self) -> None:
        self._advance()
        self.estopped = True
        self.estop_calls += 1
        self.v = (0.0, 0.0)

    async def _clear_faults(self) -> None:
        self.estopped = False
        if self.fault or self.link:
            raise HalOperationError(f"fault remains: {self.fault or self.link}")

    def health(self) -> DriveHealth:
        now = self.clock.now()
        return DriveHealth(
            (ControllerStatus("left", True, self.fault, now),
             ControllerStatus("right", True, None, now)),
            self.link, self.estopped,
        )


class FakeSonars(Sonars):
    """A ring that reports fixed ranges, freshly stamped on every read."""

    def __init__(self, clock: Clock) -> None:
        super().__init__()
        self.clock = clock

    @property
    def mounts(self) -> tuple[SonarMount, ...]:
        return yamabico11_sonars()

    async def _on_configure(self) -> None: ...
    async def _on_activate(self) -> None: ...
    async def _on_deactivate(self) -> None: ...
    async def _on_close(self) -> None: ...

    async def _read(self) -> SonarScan:
        t = self.clock.now()
        return SonarScan(tuple(
            SonarReading(i, 1.0 + 0.1 * i, SonarStatus.OK, t) if i % 3 else
            SonarReading(i, None, SonarStatus.NO_ECHO, t)
            for i in range(7)
        ))


class RecordingLimiter:
    """Wraps the real limiter: records the periods it is given and can slow a cycle down."""

    def __init__(self, inner: LimiterLike, clock: JumpClock | None = None) -> None:
        self.inner = inner
        self.clock = clock
        self.calls: list[tuple[float, float]] = []  # (time, dt)
        self.slow: dict[int, float] = {}  # call index -> extra time the update takes

    def limit(self, cmd: Twist, dt: float) -> WheelSetpoint:
        i = len(self.calls)
        self.calls.append((self.clock.now() if self.clock else math.nan, dt))
        if self.clock is not None and i in self.slow:
            self.clock.t += self.slow[i]
        return self.inner.limit(cmd, dt)

    def reset(self) -> None:
        self.inner.reset()


def line_planner(config: RobotConfig = ROBOT) -> Callable[[Pose, Pose], Plan]:
    """A planner that drives straight along the start heading for the goal's distance."""

    def plan(start: Pose, goal: Pose) -> Plan:
        length = math.hypot(goal.x - start.x, goal.y - start.y)
        path = PlanPath.from_segments(start, PieceSpec(1, (LineSpec(length),), smooth=True))
        return Plan.ok(start, path.end, start, path.end, path, length, config.limits())

    return plan


async def make(
    *,
    planner: Callable[[Pose, Pose], Plan] | QueryPlannerLike | None = None,
    start: Pose = ORIGIN,
    sonars: bool = False,
    telemetry: MemoryTelemetry | JsonlTelemetry | None = None,
    slow_clock: bool = True,
    **kw: object,
) -> tuple[Daemon, FakeDrive, JumpClock, RecordingLimiter]:
    clock = JumpClock()
    drive = FakeDrive(clock, start)
    await drive.configure()
    await drive.activate()
    ring = FakeSonars(clock) if sonars else None
    if ring is not None:
        await ring.configure()
        await ring.activate()
    comps = Components.default(CONFIG, None, None)
    lim = RecordingLimiter(comps.limiter, clock if slow_clock else None)
    comps.limiter = lim
    d = Daemon(
        CONFIG, None, planner if planner is not None else line_planner(), drive, ring, clock,
        start=start, telemetry=telemetry, truth=lambda: drive.pose, rate_hz=RATE,
        components=comps, **kw,  # type: ignore[arg-type]
    )
    drive.mode_of = lambda: d.state
    return d, drive, clock, lim


def cap(d: Daemon, n: int) -> Callable[[], bool]:
    return lambda: d.cycles >= n


# ----------------------------------------------------------------------------- timing


async def test_cycles_run_on_absolute_deadlines() -> None:
    d, drive, clock, lim = await make()
    t0 = clock.now()
    await d.run(cap(d, 200))
    times = [t for t, _ in lim.calls]
    assert len(times) == 200
    for k, t in enumerate(times):
        assert t == pytest.approx(t0 + k * PERIOD, abs=1e-9)
    # The measured period is what the update gets (the nominal one on the first cycle).
    assert all(dt == pytest.approx(PERIOD, abs=1e-9) for _, dt in lim.calls)
    st = d.stats()
    assert (st.cycles, st.overruns, st.missed_deadlines) == (200, 0, 0)
    assert st.period_p50 == pytest.approx(PERIOD) and st.period_p99 == pytest.approx(PERIOD)
    assert st.jitter_p99 < 1e-9 and st.lateness_max < 1e-9
    # Holding still in IDLE keeps the drive fed with zero setpoints every cycle.
    assert len(drive.sends) >= 200 and all(sp == ZERO for _, sp, _ in drive.sends)


async def test_slow_cycles_are_counted_and_skip_ahead_without_bursting() -> None:
    d, _drive, clock, lim = await make()
    lim.slow = {10: 0.025, 11: 0.025, 30: 0.005, 50: 0.0105, 60: 0.016}
    t0 = clock.now()
    await d.run(cap(d, 80))
    st = d.stats()
    # 0.005 s fits in the period; the others end after the next deadline.
    assert st.overruns == 4
    # 0.025 s from a deadline ends 2.5 periods later: two deadlines are lost, twice;
    # 0.016 s ends 0.6 periods after the next one: lost too. 0.0105 s ends 0.05 periods
    # after it: that cycle runs at once, late, instead.
    assert st.missed_deadlines == 2 + 2 + 1
    times = [t for t, _ in lim.calls]
    ks = [(t - t0) / PERIOD for t in times]
    off_grid = [i for i, k in enumerate(ks) if abs(k - round(k)) > 1e-6]
    assert off_grid == [51]  # every other start on the grid
    assert ks[51] == pytest.approx(51 + 4 + 0.05)  # cycles 10 and 11 lost four deadlines
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert min(gaps) >= 0.5 * PERIOD - 1e-9  # never a burst of late cycles
    # The period after a slow cycle is measured, not assumed.
    assert lim.calls[11][1] == pytest.approx(3 * PERIOD)
    assert lim.calls[51][1] == pytest.approx(1.05 * PERIOD)
    assert lim.calls[52][1] == pytest.approx(0.95 * PERIOD)
    assert lim.calls[61][1] == pytest.approx(2 * PERIOD)
    assert st.period_max == pytest.approx(3 * PERIOD)


# ----------------------------------------------------------------------------- missions


async def test_goal_is_planned_followed_and_reached() -> None:
    d, drive, _clock, _lim = await make()
    d.request_goal(Pose(1.0, 0.0, 0.0))
    await d.run(lambda: d.arrived.is_set() or d.cycles > 3000)
    assert d.state is Mode.ARRIVED and d.arrived.is_set()
    path = [(tr.source, tr.target) for tr in d.transitions]
    assert path == [(Mode.IDLE, Mode.PLANNING), (Mode.PLANNING, Mode.FOLLOWING),
                    (Mode.FOLLOWING, Mode.ARRIVED)]
    s = d.summary()
    assert s["arrived"] is True
    assert s["final_error_m"] < 0.01
    assert s["max_cross_track_m"] < 1e-6  # a straight line on ideal wheels
    assert s["max_wheel_accel"] <= ROBOT.limits_section.a_wheel_max + 1e-6
    assert s["reversals"] == 0
    assert abs(drive.pose.x - 1.0) < 0.01
    # The robot moved forward, and stands still at the end.
    assert max(sp.left for _, sp, _ in drive.sends) > 0.05
    assert drive.sends[-1][1] == ZERO


async def test_no_path_and_planner_errors_return_to_idle() -> None:
    def no_path(start: Pose, goal: Pose) -> Plan:
        return Plan("no_path", "goal inside a wall", start, goal, None, None, None, None,
                    ROBOT.limits())

    d, _, _, _ = await make(planner=no_path)
    d.request_goal(Pose(1.0, 0.0, 0.0))
    await d.run(lambda: (d.state is Mode.IDLE and len(d.transitions) >= 2)
                or d.cycles > 500)
    assert d.state is Mode.IDLE and "goal inside a wall" in d.state_reason

    def broken(start: Pose, goal: Pose) -> Plan:
        raise RuntimeError("net file corrupt")

    d, _drive, _clock, _ = await make(planner=broken)
    d.request_goal(Pose(1.0, 0.0, 0.0))
    await d.run(lambda: len(d.transitions) >= 2 or d.cycles > 500)
    assert d.state is Mode.IDLE and "net file corrupt" in d.state_reason


class LeakyTracker:
    """Kanayama's law plus a turn-rate bias: it leaves a heading error where it stops."""

    def __init__(self, bias: float) -> None:
        self.inner = KanayamaTracker(CONFIG.control.k_x, CONFIG.control.k_y,
                                     CONFIG.control.k_theta)
        self.bias = bias

    def command(self, ref: RefPoint, est: Pose) -> Twist:
        cmd = self.inner.command(ref, est)
        return Twist(cmd.v, cmd.omega + self.bias)


def fixed_planner(*pieces: PieceSpec) -> Callable[[Pose, Pose], Plan]:
    """A planner that returns the same pieces from any start."""

    def plan(start: Pose, goal: Pose) -> Plan:
        path = PlanPath.from_segments(start, *pieces)
        return Plan.ok(start, path.end, start, path.end, path, path.length, ROBOT.limits())

    return plan


def held_runs(records: list[TelemetryRecord]) -> list[list[dict[str, Any]]]:
    """Runs of consecutive following records whose reference does not change."""
    runs: list[list[dict[str, Any]]] = []
    prev = None
    for r in records:
        obj = r.to_json()
        if obj["mode"] != "following":
            prev = None
            continue
        if prev is not None and obj["ref"] == prev["ref"]:
            runs[-1].append(obj)
        else:
            runs.append([obj])
        prev = obj
    return [run for run in runs if len(run) > 1]


async def test_heading_left_at_the_goal_is_settled_on_the_spot() -> None:
    tel = MemoryTelemetry()
    d, drive, _clock, _ = await make(telemetry=tel)
    d.components.tracker = LeakyTracker(0.3)
    goal = Pose(1.0, 0.0, 0.0)
    d.request_goal(goal)
    await d.run(lambda: d.arrived.is_set() or d.cycles > 3000)
    assert d.state is Mode.ARRIVED, d.transitions
    assert d.transitions[-1].reason.startswith("settled")
    runs = held_runs(tel.records)
    assert len(runs) == 1  # the reference held once: at its end
    held = runs[0]
    # When the reference stopped, the tracker had left the heading off by over 2 deg...
    assert abs(math.degrees(held[0]["est"][2])) > 2.0
    # ...which the robot then turned away while the reference stood still. (The leak
    # also left a lateral offset of about 1.6 cm, which is within the goal tolerance.)
    s = d.summary()
    assert s["arrived"] and s["final_error_m"] < d.goal_tolerance
    assert s["final_heading_error_deg"] <= math.degrees(d.components.settler.heading_tol)
    assert abs(wrap_angle(drive.pose.theta - goal.theta)) <= d.components.settler.heading_tol
    assert s["max_wheel_accel"] <= ROBOT.limits_section.a_wheel_max + 1e-6
    assert drive.sends[-1][1] == ZERO


async def test_a_stop_between_pieces_is_settled_before_the_next_piece() -> None:
    tel = MemoryTelemetry()
    pieces = (PieceSpec(1, (LineSpec(0.6),), smooth=True),
              PieceSpec(-1, (ArcSpec(0.3, -1.5),)))
    d, _drive, _clock, _ = await make(planner=fixed_planner(*pieces), telemetry=tel)
    d.components.tracker = LeakyTracker(0.3)
    d.request_goal(PlanPath.from_segments(ORIGIN, *pieces).end)
    await d.run(lambda: d.arrived.is_set() or d.cycles > 5000)
    assert d.state is Mode.ARRIVED, d.transitions
    runs = held_runs(tel.records)
    assert len(runs) == 2  # at the cusp, then at the end
    cusp = runs[0]
    assert cusp[0]["ref"][0] == pytest.approx(0.6, abs=1e-9)
    heading = [r["est"][2] for r in cusp]
    assert abs(heading[0]) > math.radians(1.0)
    assert abs(heading[-1]) <= d.components.settler.heading_tol + 1e-9
    # The reference resumed where it stopped: the backward piece was driven in full.
    after = [r for r in tel.records if r.mode == "following" and r.t > cusp[-1]["t"]]
    assert after and min(r.v_cmd.left + r.v_cmd.right for r in after) < -0.05
    plan = d.plan
    assert plan is not None and plan.path is not None
    assert d.summary()["final_error_m"] < d.goal_tolerance


async def test_an_offset_settling_cannot_remove_is_reported_not_arrived() -> None:
    # The line planner stops on the start's heading line, 5 cm to the right of this goal.
    d, _drive, _clock, _ = await make()
    d.request_goal(Pose(1.0, 0.05, 0.0))
    await d.run(lambda: (d.state is Mode.IDLE and len(d.transitions) > 2)
                or d.arrived.is_set() or d.cycles > 3000)
    assert d.state is Mode.IDLE and not d.arrived.is_set()
    last = d.transitions[-1]
    assert last.source is Mode.FOLLOWING
    assert "goal not reached" in last.reason and "lateral offset of 5.0 cm" in last.reason
    s = d.summary()
    assert s["arrived"] is False and s["final_error_m"] == pytest.approx(0.05, abs=2e-3)


async def test_a_heading_not_reached_by_the_cap_is_reported_not_arrived() -> None:
    d, _drive, _clock, _ = await make(settle_timeout=0.05)
    d.components.tracker = LeakyTracker(0.6)
    d.request_goal(Pose(1.0, 0.0, 0.0))
    await d.run(lambda: (d.state is Mode.IDLE and len(d.transitions) > 2)
                or d.arrived.is_set() or d.cycles > 3000)
    assert d.state is Mode.IDLE, d.transitions
    reason = d.transitions[-1].reason
    assert "0.05 s cap" in reason and "heading beyond the 2 deg tolerance" in reason
    assert d.summary()["final_heading_error_deg"] > 2.0


async def test_the_reference_is_made_off_the_loop_too() -> None:
    # Generating the reference of a long path takes milliseconds: not in a cycle.
    d, _drive, _clock, _ = await make()
    made_in: list[str] = []
    make_reference = d.components.trajectory

    def recording(path: PlanPath) -> TrajectoryLike:
        made_in.append(threading.current_thread().name)
        return make_reference(path)

    d.components.trajectory = recording
    d.request_goal(Pose(1.0, 0.0, 0.0))
    await d.run(lambda: d.state is Mode.FOLLOWING or d.cycles > 10_000)
    assert d.state is Mode.FOLLOWING
    assert made_in and all(name.startswith("yamabico-planner") for name in made_in)


async def test_planning_runs_off_the_loop() -> None:
    release = threading.Event()
    calls: list[tuple[Pose, bool]] = []
    line = line_planner()

    def slow_planner(start: Pose, goal: Pose) -> Plan:
        # Blocks until the loop has cycled; if the query stalled the loop, nobody would
        # release it and the wait would time out.
        calls.append((goal, release.wait(timeout=20.0)))
        return line(start, goal)

    d, drive, clock, _ = await make(planner=slow_planner)
    clock.honour_holds = False  # the loop must keep cycling while the planner works
    planning_cycles = 0

    def until() -> bool:
        nonlocal planning_cycles
        if d.state is Mode.PLANNING:
            planning_cycles += 1
            if planning_cycles == 5:
                d.request_goal(Pose(2.0, 0.0, 0.0))  # supersedes the first query
            if planning_cycles >= 50:
                release.set()
        return d.state is Mode.FOLLOWING or d.cycles > 100_000

    d.request_goal(Pose(1.0, 0.0, 0.0))
    await d.run(until)
    assert [ok for _, ok in calls] == [True, True]
    assert planning_cycles >= 50
    assert d.state is Mode.FOLLOWING
    # The superseded query's plan was dropped; the second goal is followed.
    assert d.plan is not None and d.plan.goal.x == pytest.approx(2.0)
    # The robot held still while planning.
    assert all(sp == ZERO for _, sp, m in drive.sends if m is Mode.PLANNING)


async def test_manual_commands_time_out_to_idle() -> None:
    d, drive, clock, _ = await make(manual_timeout=0.3)
    d.manual(Twist(0.2, 0.0))
    last_cmd: list[float] = []

    def until() -> bool:
        t = clock.now() - 10.0
        if t < 1.0:  # an operator sending commands for one second, then nothing
            d.manual(Twist(0.2, 0.0))
            last_cmd.append(clock.now())
        return t > 3.0

    await d.run(until)
    modes = [(tr.source, tr.target) for tr in d.transitions]
    assert modes == [(Mode.IDLE, Mode.MANUAL), (Mode.MANUAL, Mode.IDLE)]
    t_idle = d.transitions[-1].t
    assert 0.3 - 1e-9 <= t_idle - last_cmd[-1] <= 0.3 + PERIOD + 1e-9
    assert max(sp.left for _, sp, _ in drive.sends) == pytest.approx(0.2, abs=1e-6)
    assert drive.sends[-1][1] == ZERO and drive.v == (0.0, 0.0)
    assert drive.pose.x > 0.1


async def test_a_manual_command_after_a_goal_request_in_one_cycle_wins() -> None:
    # STOP (a zero manual command) sent right after a GOTO, before the next cycle took
    # the goal: the robot must stay put, not start planning.
    d, drive, _clock, _ = await make(manual_timeout=0.3)
    d.request_goal(Pose(2.0, 0.0, 0.0))
    d.manual(Twist(0.0, 0.0))
    await d.run(cap(d, 60))
    assert Mode.PLANNING not in {tr.target for tr in d.transitions}
    assert d.state is Mode.IDLE and drive.pose.x == pytest.approx(0.0, abs=1e-9)


async def test_planner_object_and_resuming_a_stopped_run() -> None:
    class QueryPlanner:
        def __init__(self) -> None:
            self.starts: list[Pose] = []
            self.line = line_planner()

        def plan(self, start: Pose, goal: Pose) -> Plan:
            self.starts.append(start)
            return self.line(start, goal)

    qp = QueryPlanner()
    d, drive, clock, _ = await make(planner=qp.plan)
    d2, _, _, _ = await make(planner=qp)  # an object with .plan is called the same way
    assert d2._planning.plan_fn == qp.plan
    d.request_goal(Pose(1.0, 0.0, 0.0))
    t0 = clock.now()
    await d.run(lambda: clock.now() - t0 > 1.0)
    assert d.state is Mode.FOLLOWING
    x_stop = drive.pose.x
    assert 0.05 < x_stop < 0.9
    clock.t += 5.0  # the loop was away; the old schedule must not be resumed
    await d.run(lambda: d.arrived.is_set() or d.cycles > 5000)
    assert d.state is Mode.ARRIVED and d.summary()["final_error_m"] < 0.01
    assert (Mode.FOLLOWING, Mode.PLANNING) in [(tr.source, tr.target) for tr in d.transitions]
    # The second query started where the robot had stopped.
    assert len(qp.starts) == 2 and qp.starts[1].x == pytest.approx(x_stop, abs=0.02)


async def test_conflicting_limits_are_refused_at_start() -> None:
    clock = JumpClock()
    cfg = parse_daemon_config(
        {"limits": {"v_cruise": 1.0, "kappa_max": 2.0, "v_wheel_max": 1.1}})
    with pytest.raises(ConfigConflict, match="v_wheel_max"):
        Daemon(cfg, None, line_planner(cfg.robot_config), FakeDrive(clock), None, clock,
               start=ORIGIN)


# ----------------------------------------------------------------------------- watchdogs


def moving(d: Daemon, clock: JumpClock, at: float, action: Callable[[], None],
           stop_when: Callable[[], bool]) -> Callable[[], bool]:
    """``until`` for run(): after ``at`` s of following, do ``action`` once."""
    t0 = clock.now()
    done = False

    def until() -> bool:
        nonlocal done
        if not done and clock.now() - t0 >= at - 1e-9:
            done = True
            action()
        return (done and stop_when()) or clock.now() - t0 > 30.0

    return until


async def test_feedback_cut_zeroes_within_100_ms_then_faults() -> None:
    d, drive, clock, _ = await make()
    d.request_goal(Pose(5.0, 0.0, 0.0))
    t_cut: list[float] = []

    def cut() -> None:
        drive.cut_feedback()
        t_cut.append(clock.now())

    await d.run(moving(d, clock, 1.5, cut, lambda: d.state is Mode.FAULT))
    assert d.state is Mode.FAULT
    assert "no wheel feedback from left, right" in (d.fault_reason or "")
    t_fault = d.transitions[-1].t
    assert d.transitions[-1].source is Mode.FOLLOWING
    assert 0.0 < t_fault - t_cut[0] <= 0.1 + 1e-9
    # Zero first, report second: the first zero after the cut went out while still
    # FOLLOWING, in the cycle that detected the fault.
    after = [(t, sp, m) for t, sp, m in drive.sends if t >= t_fault - 1e-12]
    assert after[0] == (pytest.approx(t_fault), ZERO, Mode.FOLLOWING)
    assert all(sp == ZERO for _, sp, _ in after)
    moving_before = [sp for t, sp, _ in drive.sends if t_cut[0] - 0.05 < t < t_fault]
    assert all(sp.left > 0.05 for sp in moving_before)  # it really was driving
    assert drive.v == (0.0, 0.0)

    # Recovery only once feedback is back.
    assert await d.reset() is False and d.state is Mode.FAULT
    assert "no wheel feedback" in (d.reset_refusal or "")
    drive.cut_feedback(False)
    clock.t += PERIOD
    assert await d.reset() is True and d.state is Mode.IDLE
    # And the daemon works again.
    d.request_goal(Pose(drive.pose.x + 0.5, 0.0, 0.0))
    await d.run(lambda: d.arrived.is_set() or d.cycles > 20_000)
    assert d.state is Mode.ARRIVED


@pytest.mark.parametrize(
    ("inject", "needle"),
    [
        (lambda dr: setattr(dr, "fault", "overcurrent"), "left: overcurrent"),
        (lambda dr: setattr(dr, "link", "bus off"), "link: bus off"),
        (lambda dr: setattr(dr, "read_error", "port lost"), "read failed: port lost"),
    ],
    ids=["controller", "bus-off", "port-lost"],
)
async def test_drive_faults_zero_at_once_and_latch(
    inject: Callable[[FakeDrive], None], needle: str
) -> None:
    d, drive, clock, _ = await make()
    d.request_goal(Pose(5.0, 0.0, 0.0))
    t_inj: list[float] = []

    def fault() -> None:
        inject(drive)
        t_inj.append(clock.now())

    await d.run(moving(d, clock, 1.0, fault, lambda: d.state is Mode.FAULT))
    assert d.state is Mode.FAULT and needle in (d.fault_reason or "")
    # Caught in the very next cycle (within one period of the injection).
    t_fault = d.transitions[-1].t
    assert 0.0 < t_fault - t_inj[0] <= PERIOD + 1e-9
    first = next((t, sp, m) for t, sp, m in drive.sends if t >= t_fault - 1e-12)
    assert first == (pytest.approx(t_fault), ZERO, Mode.FOLLOWING)
    assert drive.v == (0.0, 0.0)
    # The fault latches while the cause remains, and a reset is refused.
    clock.t += 1.0
    assert await d.reset() is False and d.state is Mode.FAULT
    with pytest.raises(TransitionError):
        d.request_goal(Pose(1.0, 0.0, 0.0))
    drive.fault = drive.link = drive.read_error = None
    assert await d.reset() is True and d.state is Mode.IDLE


async def test_an_exception_in_update_zeroes_and_faults() -> None:
    d, drive, _, _ = await make()
    real = d.components.tracker
    calls = 0

    class Broken:
        def command(self, ref: object, est: Pose) -> Twist:
            nonlocal calls
            calls += 1
            if calls > 50:
                raise FloatingPointError("tracking blew up")
            return real.command(ref, est)  # type: ignore[arg-type]

    d.components.tracker = Broken()
    d.request_goal(Pose(5.0, 0.0, 0.0))
    await d.run(lambda: d.state is Mode.FAULT or d.cycles > 1000)
    assert d.state is Mode.FAULT and "tracking blew up" in (d.fault_reason or "")
    t_fault = d.transitions[-1].t
    first = next((t, sp, m) for t, sp, m in drive.sends if t >= t_fault - 1e-12)
    assert first == (pytest.approx(t_fault), ZERO, Mode.FOLLOWING)
    assert drive.v == (0.0, 0.0)


async def test_estop_latches_until_reset() -> None:
    d, drive, clock, _ = await make()
    d.request_goal(Pose(5.0, 0.0, 0.0))
    t_stop: list[float] = []

    def stop() -> None:
        d.estop()
        t_stop.append(clock.now())

    await d.run(moving(d, clock, 1.0, stop, lambda: clock.now() - t_stop[0] > 2.0))
    assert d.state is Mode.ESTOP
    assert drive.estop_calls == 1 and drive.estopped
    assert all(sp == ZERO for t, sp, _ in drive.sends if t > t_stop[0])
    assert drive.v == (0.0, 0.0)
    # Nothing but a reset leaves ESTOP; a watchdog trip does not replace it either.
    with pytest.raises(TransitionError):
        d.request_goal(Pose(1.0, 0.0, 0.0))
    with pytest.raises(TransitionError):
        d.manual(Twist(0.1, 0.0))
    drive.fault = "overcurrent"
    await d.run(cap(d, d.cycles + 20))
    assert d.state is Mode.ESTOP
    assert await d.reset() is False and "overcurrent" in (d.reset_refusal or "")
    assert d.state is Mode.ESTOP
    drive.fault = None
    assert await d.reset() is True
    assert d.state is Mode.IDLE and not drive.estopped


async def test_estop_outside_the_loop_is_sent_by_the_next_cycle() -> None:
    d, drive, _clock, _ = await make()
    d.estop("button")  # not inside a cycle: the drive's e-stop goes out with the next one
    await asyncio.sleep(0)
    await d.run(cap(d, 3))
    assert d.state is Mode.ESTOP and d.state_reason == "button"
    assert drive.estop_calls == 1


async def test_a_reset_in_the_same_turn_as_an_estop_does_not_swallow_it() -> None:
    """ESTOP then RESET before the event loop ran the e-stop's task: the drive is still
    e-stopped first (stop first), and only then may the reset clear it."""
    d, drive, _clock, _ = await make()
    d.request_goal(Pose(5.0, 0.0, 0.0))
    await d.run(cap(d, 50))
    d.estop("button")
    assert await d.reset() is True
    assert drive.estop_calls == 1
    assert d.state is Mode.IDLE


async def test_an_estop_during_a_reset_wins() -> None:
    """An ESTOP that arrives while a reset awaits the drive keeps the daemon in ESTOP."""
    d, drive, _clock, _ = await make()
    d.estop("first")
    await asyncio.sleep(0)
    assert drive.estop_calls == 1
    clear = drive.clear_faults

    async def clear_then_estop() -> None:
        await clear()
        d.estop("second")

    drive.clear_faults = clear_then_estop  # type: ignore[method-assign]
    assert await d.reset() is False
    assert "emergency stop" in (d.reset_refusal or "")
    assert d.state is Mode.ESTOP
    await asyncio.sleep(0)
    assert drive.estop_calls == 2


async def test_reset_in_a_running_mode_does_nothing() -> None:
    d, _drive, _clock, _ = await make()
    assert await d.reset() is True and d.state is Mode.IDLE and d.transitions == ()


# ----------------------------------------------------------------------------- telemetry


async def test_telemetry_records_match_the_schema(tmp_path: Path) -> None:
    out = tmp_path / "tel.jsonl"
    sink = JsonlTelemetry(out, every=3, batch=16)
    d, _drive, _clock, _ = await make(telemetry=sink, sonars=True)
    d.request_goal(Pose(0.6, 0.0, 0.0))
    await d.run(lambda: d.arrived.is_set() or d.cycles > 3000)
    await sink.close()
    cycles = d.cycles
    lines = read_jsonl(out)
    assert len(lines) == math.ceil(cycles / 3)
    modes = [m.value for m in Mode]
    for obj in lines:
        assert validate_record(obj, modes) == [], obj
        assert len(obj["sonar"]) == 7
        assert obj["sonar"][0] is None and obj["sonar"][1] == pytest.approx(1.1)
        assert obj["correction"] is None  # no map: no correction
        # Ideal wheels and exact odometry: the estimate is the truth.
        assert obj["est"] == pytest.approx(obj["true"], abs=1e-9)
    ts = [obj["t"] for obj in lines]
    assert all(b - a == pytest.approx(3 * PERIOD) for a, b in itertools.pairwise(ts))
    following = [obj for obj in lines if obj["mode"] == "following"]
    assert following and all(obj["ref"] is not None for obj in following)
    assert all(obj["ref"] is None for obj in lines if obj["mode"] != "following")
    assert any(obj["v_cmd"][0] > 0.05 for obj in following)


async def test_stats_and_summary_are_json_ready() -> None:
    import json

    mem = MemoryTelemetry()
    d, _drive, _clock, _ = await make(telemetry=mem)
    await d.run(cap(d, 20))
    st = d.stats()
    assert st.cpu_s >= 0.0 and st.cycles == 20 == len(mem.records)
    json.dumps(st.to_json())
    json.dumps(d.summary())
    assert d.summary()["arrived"] is False and d.summary()["final_error_m"] is None


async def test_cpu_time_off_reports_nan_and_changes_nothing_else() -> None:
    runs = {}
    for cpu_time in (True, False):
        mem = MemoryTelemetry()
        d, _drive, _clock, _ = await make(telemetry=mem, cpu_time=cpu_time)
        await d.run(cap(d, 30))
        runs[cpu_time] = (d.stats(), [(r.t, r.est, r.v_cmd) for r in mem.records])
    (on, rec_on), (off, rec_off) = runs[True], runs[False]
    assert on.cpu_s >= 0.0 and math.isfinite(on.cpu_share)
    assert math.isnan(off.cpu_s) and math.isnan(off.cpu_share)
    assert off.cycles == on.cycles == 30 and rec_off == rec_on


async def test_runs_on_the_monotonic_clock() -> None:
    # Smoke test of the real clock (no timing asserts: speed goals live in make bench).
    clock = MonotonicClock()
    drive = FakeDrive(clock)
    await drive.configure()
    await drive.activate()
    d = Daemon(CONFIG, None, line_planner(), drive, None, clock, start=ORIGIN, rate_hz=200.0)
    await d.run(cap(d, 5))
    st = d.stats()
    assert st.cycles == 5 and st.period_p50 > 0.0 and d.state is Mode.IDLE
    assert all(sp == ZERO for _, sp, _ in drive.sends)


async def test_arrival_tolerances_come_from_the_config() -> None:
    cfg = parse_daemon_config({"control": {"settle_timeout": 1.5, "goal_tolerance": 0.05,
                                    "goal_heading_tolerance_deg": 3.0}})
    clock = MonotonicClock()
    d = Daemon(cfg, None, line_planner(), FakeDrive(clock), None, clock, start=ORIGIN)
    assert (d.settle_timeout, d.goal_tolerance) == (1.5, 0.05)
    assert d.goal_heading_tolerance == pytest.approx(math.radians(3.0))
    # An argument still overrides the file.
    d2 = Daemon(cfg, None, line_planner(), FakeDrive(clock), None, clock, start=ORIGIN,
                goal_tolerance=0.02)
    assert d2.goal_tolerance == 0.02


# ----------------------------------------------------------------------------- simulator


def sim_world() -> World:
    return World.from_polygons([(0.0, 0.0), (8.0, 0.0), (8.0, 2.0), (0.0, 2.0)])


async def run_sim(
    action_at: float | None = None, action: str = "", distance: float = 3.0
) -> tuple[Daemon, SimRunner, list[object]]:
    world = sim_world()
    start = Pose(1.0, 1.0, 0.0)
    runner = SimRunner(SimRobot(world, start), VirtualClock(), free_run=True)
    drive, ring = runner.drive(), runner.sonars()
    marks: list[object] = []
    async with runner, drive, ring:
        d = Daemon(CONFIG, world, line_planner(), drive, ring, runner.clock, start=start,
                   truth=lambda: runner.robot.true_pose, rate_hz=RATE)
        d.request_goal(Pose(start.x + distance, start.y, 0.0))
        t0 = runner.clock.now()
        t_cut = math.inf

        def until() -> bool:
            nonlocal t_cut
            t = runner.clock.now()
            if action_at is not None and not marks and t - t0 >= action_at - 1e-9:
                drive.silence("left")
                t_cut = t
                marks.append(t)
            if marks:
                if d.state is Mode.FAULT:
                    # What the wheels were told in the detecting cycle (run() sends one
                    # more zero on its way out).
                    marks.append(runner.robot.targets)
                    return True
                return t - t_cut > 1.0
            return d.arrived.is_set() or t - t0 > 60.0

        await d.run(until)
    return d, runner, marks


async def test_sim_mission_arrives_on_deadlines() -> None:
    d, runner, _ = await run_sim()
    s = d.summary()
    assert d.state is Mode.ARRIVED, d.transitions
    assert s["final_error_m"] < 0.03 and s["final_heading_error_deg"] < 2.0
    st = d.stats()
    assert st.overruns == 0 and st.period_p99 == pytest.approx(PERIOD, abs=1e-6)
    assert runner.robot.collisions == []


async def test_sim_feedback_cut_zeroes_wheels_within_100_ms() -> None:
    d, runner, marks = await run_sim(action_at=2.0)
    assert d.state is Mode.FAULT and "left" in (d.fault_reason or "")
    t_fault = d.transitions[-1].t
    assert d.transitions[-1].source is Mode.FOLLOWING
    t_cut, targets = marks
    assert isinstance(t_cut, float)
    assert 0.0 < t_fault - t_cut <= 0.1 + 1e-6
    assert targets == (0.0, 0.0)
    assert runner.robot.true_pose.x > 1.2  # it was driving when the feedback stopped
