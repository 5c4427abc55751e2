"""The onboard daemon: a fixed-rate read -> update -> write loop on asyncio.

One cycle, every ``1 / [control] rate_hz`` seconds on deadlines ``start + k * period``::

    read     drive.read()
    guard    watchdogs: stale feedback, drive.health(), a failed read; a trip commands zero
             at once, then enters FAULT with the reason (zero first, report second)
    read     the latest sonar scan
    update   plain synchronous code: odometry -> EKF predict / sonar correct -> mode
             -> reference at t -> Kanayama -> wheel limiter -> WheelSetpoint
    write    drive.send(setpoint); telemetry record (never waits for a disk)

When a cycle ends after the next deadline it is counted as an overrun and the schedule
skips to the first deadline still ahead, so a slow cycle never causes a burst of late ones.
The measured period (time since the previous cycle's start) is what the limiter is given.

The query planner runs in a worker thread (``loop.run_in_executor``): a goal request
plans from the current estimate while the loop keeps cycling and holds the robot still (a
zero twist through the limiter, so a robot that was moving brakes within ``a_wheel_max``;
the zero setpoints keep the controllers' watchdogs fed); the plan is taken up by the first
cycle after it is ready. Mode changes happen inside cycles (except :meth:`Daemon.estop`,
which acts at once, and :meth:`Daemon.reset`), so they are ordered with the cycles and
reproducible on a virtual clock. In FAULT and ESTOP the setpoint is zero outright.

The clock is injected: anything with ``now()`` and ``async sleep(dt)`` (:class:`Clock`),
e.g. :class:`MonotonicClock` on a robot or the simulator's virtual clock, which ``tools/``
passes in (this package never imports the simulator).
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from hal.base import Drive, Sonars
from hal.errors import HalError
from hal.types import DriveFeedback, SonarScan, WheelSetpoint
from planner.config import RobotConfig
from planner.curves import Path
from planner.geometry import Pose, wrap_angle
from planner.query import Plan
from yamabico.core import (
    ConfigConflict,
    KanayamaTracker,
    RefPoint,
    SpeedProfileLimits,
    Trajectory,
    Twist,
    WheelLimiter,
    check_limits,
)
from yamabico.estimation import Correction, Odometry, OdometryStep, SonarCorrector
from yamabico.states import Mode, StateMachine, Transition, TransitionError
from yamabico.telemetry import Delta, TelemetryRecord, TelemetrySink, WheelSpeeds
from yamabico.tracking import SettleController, SettleStatus, SettleStep, tracking_error

__all__ = [
    "Clock",
    "Components",
    "CorrectorLike",
    "CycleStats",
    "Daemon",
    "LimiterLike",
    "MonotonicClock",
    "OdometryLike",
    "PlanFunction",
    "QueryPlannerLike",
    "TrackerLike",
    "TrajectoryFactory",
    "TrajectoryLike",
]

_log = logging.getLogger(__name__)

#: Slack on clock comparisons [s]: virtual clocks wake sleepers within 1e-9 s of a deadline.
_EPS = 1e-9
#: Periods kept for the statistics (10 min at 100 Hz).
_STATS_WINDOW = 60_000


# ------------------------------------------------------------------------- protocols


@runtime_checkable
class Clock(Protocol):
    """A source of time [s] and a way to wait on it."""

    def now(self) -> float:
        """Current time [s]."""
        ...

    async def sleep(self, dt: float) -> None:
        """Wait ``dt`` seconds [s] of this clock's time."""
        ...


class MonotonicClock:
    """The host's monotonic clock (``time.monotonic``) with deadline-precise sleeps.

    Parameters
    ----------
    finish
        The last part of every sleep [s] that is slept with ``time.sleep`` instead of
        ``asyncio.sleep``. The event loop's poll rounds its timeout up to whole
        milliseconds, so an ``asyncio.sleep`` alone wakes up to 1 ms late and the cycle
        period jitters by as much; ``time.sleep`` (``clock_nanosleep``) ends within tens
        of microseconds. It blocks the event loop for at most ``finish``, which the other
        tasks (telemetry, the operator link) tolerate, and costs no CPU (no spinning).
        0 gives plain ``asyncio.sleep``.
    """

    def __init__(self, finish: float = 0.0015) -> None:
        if not 0.0 <= finish < 0.1:
            raise ValueError(f"finish must be in [0, 0.1) s, got {finish!r}")
        self.finish = float(finish)

    def now(self) -> float:
        """Current monotonic time [s]."""
        return time.monotonic()

    async def sleep(self, dt: float) -> None:
        """Sleep ``dt`` [s] of wall time (yields once when ``dt <= 0``)."""
        end = time.monotonic() + dt
        await asyncio.sleep(max(0.0, dt - self.finish))
        rest = end - time.monotonic()
        if rest > 0.0:
            time.sleep(rest)


@runtime_checkable
class QueryPlannerLike(Protocol):
    """Anything with ``plan(start, goal) -> Plan`` (the query planner)."""

    def plan(self, start: Pose, goal: Pose) -> Plan:
        """Plan from ``start`` to ``goal``."""
        ...


PlanFunction = Callable[[Pose, Pose], Plan]
"""A planner as a plain function ``(start, goal) -> Plan``."""


class OdometryLike(Protocol):
    """Dead reckoning from the wheel encoders (see :class:`yamabico.estimation.Odometry`)."""

    def reset(self, pose: Pose) -> None:
        """Restart from ``pose``."""
        ...

    def update(self, fb: DriveFeedback) -> OdometryStep:
        """Integrate new feedback."""
        ...


class CorrectorLike(Protocol):
    """The EKF with sonar correction (see :class:`yamabico.estimation.SonarCorrector`)."""

    def reset(self, pose: Pose, cov: Any = None) -> None:
        """Restart from ``pose`` with covariance ``cov``."""
        ...

    def predict(self, step: OdometryStep) -> None:
        """Propagate with one odometry step."""
        ...

    def correct(self, scan: SonarScan) -> Correction | None:
        """Fuse a scan; the correction applied, ``None`` if none."""
        ...

    @property
    def pose(self) -> Pose:
        """Current estimate."""
        ...


class TrackerLike(Protocol):
    """A tracking law (see :class:`yamabico.core.KanayamaTracker`)."""

    def command(self, ref: RefPoint, est: Pose) -> Twist:
        """Twist that brings ``est`` onto ``ref``."""
        ...


class LimiterLike(Protocol):
    """The wheel-velocity limiter (see :class:`yamabico.core.WheelLimiter`)."""

    def limit(self, cmd: Twist, dt: float) -> WheelSetpoint:
        """Wheel setpoints for ``cmd`` within the limits, ``dt`` [s] after the last call."""
        ...

    def reset(self) -> None:
        """Forget the previous output (the wheels are known to stand still)."""
        ...


class TrajectoryLike(Protocol):
    """A time-parameterised reference (see :class:`yamabico.core.Trajectory`)."""

    @property
    def duration(self) -> float:
        """Duration [s]."""
        ...

    def at(self, t: float) -> RefPoint:
        """Reference at ``t`` [s] (clamped)."""
        ...

    @property
    def end(self) -> RefPoint:
        """The last reference point."""
        ...

    @property
    def stop_times(self) -> tuple[float, ...]:
        """Times [s] of the stops between pieces (start and end excluded), ascending."""
        ...


TrajectoryFactory = Callable[[Path], TrajectoryLike]


@dataclass
class Components:
    """The pure-core pieces the update step uses; :meth:`default` builds the real ones.

    Parameters
    ----------
    odometry
        Dead reckoning.
    corrector
        EKF with sonar correction, ``None`` to use odometry alone.
    tracker
        Tracking law.
    limiter
        Wheel-velocity limiter.
    trajectory
        Makes the reference of a planned path.
    settler
        Turns on the spot and nudges onto the pose of each stop and of the goal once the
        reference stands still there (Kanayama's law cannot steer at ``v_r = 0``).
    """

    odometry: OdometryLike
    corrector: CorrectorLike | None
    tracker: TrackerLike
    limiter: LimiterLike
    trajectory: TrajectoryFactory
    settler: SettleController = field(default_factory=SettleController)

    @classmethod
    def default(
        cls, config: RobotConfig, world: Any, sonars: Sonars | None
    ) -> Components:
        """Odometry, SonarCorrector (when there are sonars and a world), Kanayama, limiter."""
        lim = config.limits_section
        profile = SpeedProfileLimits.from_config(config)
        corrector: CorrectorLike | None = None
        if sonars is not None and world is not None:
            corrector = SonarCorrector(
                world, sonars.mounts, w_min=config.sonar.w_min, w_max=config.sonar.w_max
            )

        def trajectory(path: Path) -> TrajectoryLike:
            return Trajectory.from_path(path, profile)

        return cls(
            odometry=Odometry(config.robot.half_tread),
            corrector=corrector,
            tracker=KanayamaTracker(config.control.k_x, config.control.k_y, config.control.k_theta),
            limiter=WheelLimiter(config.robot.half_tread, lim.v_wheel_max, lim.a_wheel_max),
            trajectory=trajectory,
        )


# ------------------------------------------------------------------------- statistics


@dataclass(frozen=True, slots=True)
class CycleStats:
    """Timing of the loop so far (times on the daemon's clock unless said otherwise).

    Parameters
    ----------
    cycles
        Cycles run.
    overruns
        Cycles that ended after the next deadline.
    missed_deadlines
        Deadlines skipped because of overruns.
    period_nominal
        ``1 / rate_hz`` [s].
    period_p50, period_p99, period_max
        Median, 99th percentile and largest measured period [s] (``nan`` before 2 cycles).
    jitter_p99, jitter_max
        99th percentile and largest ``|period - nominal|`` [s].
    lateness_max
        Largest delay of a cycle's start after its deadline [s].
    cpu_s
        CPU time of the loop thread spent inside cycles [s] (thread CPU time, so the
        planner's worker thread is not included).
    cpu_share
        ``cpu_s`` over the clock time the loop ran (meaningful on a real clock only).
    """

    cycles: int
    overruns: int
    missed_deadlines: int
    period_nominal: float
    period_p50: float
    period_p99: float
    period_max: float
    jitter_p99: float
    jitter_max: float
    lateness_max: float
    cpu_s: float
    cpu_share: float

    def to_json(self) -> dict[str, float | int]:
        """The statistics as a JSON-ready dict."""
        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "missed_deadlines": self.missed_deadlines,
            "period_nominal_s": self.period_nominal,
            "period_p50_s": self.period_p50,
            "period_p99_s": self.period_p99,
            "period_max_s": self.period_max,
            "jitter_p99_s": self.jitter_p99,
            "jitter_max_s": self.jitter_max,
            "lateness_max_s": self.lateness_max,
            "cpu_s": self.cpu_s,
            "cpu_share": self.cpu_share,
        }


# ------------------------------------------------------------------------- the daemon


@dataclass(frozen=True, slots=True)
class _ManualCommand:
    twist: Twist
    t: float


@dataclass(frozen=True, slots=True)
class _PlanResult:
    generation: int
    goal: Pose
    plan: Plan | None
    error: str | None
    trajectory: TrajectoryLike | None = None
    trajectory_error: Exception | None = None


class Daemon:
    """The onboard application: loop, modes, watchdogs, planner thread, telemetry.

    Parameters
    ----------
    config
        Robot configuration; its planning and speed limits must agree
        (:func:`yamabico.core.check_limits`) or :class:`~yamabico.core.ConfigConflict` is
        raised with the numbers.
    world
        The map (for sonar correction); may be ``None`` without sonars.
    planner
        A query planner (``.plan(start, goal) -> Plan``) or a function ``(start, goal) ->
        Plan``; called in a worker thread.
    drive
        The wheel drive, configured and activated by the caller.
    sonars
        The sonar ring (activated by the caller), or ``None``.
    clock
        Time source and sleeper.
    start
        Initial pose of the robot (the estimate starts there).
    telemetry
        Where records go, ``None`` for none.
    sonar_correction
        Fuse sonar ranges into the estimate (``False``: odometry only).
    truth
        Simulation only: returns the true pose, for telemetry and the summary.
    rate_hz
        Loop rate [1/s]; ``[control] rate_hz`` when ``None``.
    feedback_timeout
        Wheel feedback whose stamps have not advanced for this long trips the watchdog [s].
    manual_timeout
        MANUAL returns to IDLE when no teleoperation command came for this long [s].
    settle_timeout
        Cap on each settle phase [s]: where the reference stops (between pieces and at
        the goal) the robot turns on the spot and nudges along its heading onto the stop's
        pose (:class:`~yamabico.tracking.SettleController`) until within its tolerances
        with the wheels still, or for at most this long.
        Default: ``[control] settle_timeout``.
    goal_tolerance, goal_heading_tolerance
        After the last settle phase the mission is ARRIVED only when the estimate is
        within this distance [m] and heading error [rad] of the goal; otherwise the daemon
        goes to IDLE and the reason says what was reached and why it is not enough.
        Default: ``[control] goal_tolerance`` and ``goal_heading_tolerance_deg``.
    components
        The pure-core pieces (tests inject fakes); :meth:`Components.default` when ``None``.
    initial_covariance
        Covariance of the start pose for the EKF, ``(3, 3)`` in [m^2] and [rad^2]
        (the corrector's default when ``None``).
    """

    def __init__(
        self,
        config: RobotConfig,
        world: Any,
        planner: QueryPlannerLike | PlanFunction,
        drive: Drive,
        sonars: Sonars | None,
        clock: Clock,
        *,
        start: Pose,
        telemetry: TelemetrySink | None = None,
        sonar_correction: bool = True,
        truth: Callable[[], Pose] | None = None,
        rate_hz: float | None = None,
        feedback_timeout: float = 0.1,
        manual_timeout: float = 0.5,
        settle_timeout: float | None = None,
        goal_tolerance: float | None = None,
        goal_heading_tolerance: float | None = None,
        components: Components | None = None,
        initial_covariance: Any = None,
    ) -> None:
        problems = check_limits(config)
        if problems:
            raise ConfigConflict(problems, config.source)
        ctl = config.control
        rate = ctl.rate_hz if rate_hz is None else float(rate_hz)
        if settle_timeout is None:
            settle_timeout = ctl.settle_timeout
        if goal_tolerance is None:
            goal_tolerance = ctl.goal_tolerance
        if goal_heading_tolerance is None:
            goal_heading_tolerance = math.radians(ctl.goal_heading_tolerance_deg)
        for name, value in (("rate_hz", rate), ("feedback_timeout", feedback_timeout),
                            ("manual_timeout", manual_timeout),
                            ("settle_timeout", settle_timeout),
                            ("goal_tolerance", goal_tolerance),
                            ("goal_heading_tolerance", goal_heading_tolerance)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Daemon {name} must be a positive number, got {value!r}")
        self.config = config
        self.world = world
        self._plan_fn: PlanFunction = (
            planner.plan if isinstance(planner, QueryPlannerLike) else planner
        )
        self.drive = drive
        self.sonars = sonars
        self.clock = clock
        self.telemetry = telemetry
        self.sonar_correction = bool(sonar_correction)
        self.truth = truth
        self.rate_hz = rate
        self.period = 1.0 / rate
        self.feedback_timeout = float(feedback_timeout)
        self.manual_timeout = float(manual_timeout)
        self.settle_timeout = float(settle_timeout)
        self.goal_tolerance = float(goal_tolerance)
        self.goal_heading_tolerance = float(goal_heading_tolerance)
        self.components = (
            components if components is not None else Components.default(config, world, sonars)
        )
        self.start_pose = start
        self.components.odometry.reset(start)
        if self.components.corrector is not None:
            self.components.corrector.reset(start, initial_covariance)
        self._odom_pose = start

        self._sm = StateMachine(Mode.IDLE, clock.now(), logger=_log)
        #: Set when the robot arrives at the goal (cleared by the next goal request).
        self.arrived = asyncio.Event()
        self.on_arrived: list[Callable[[Daemon], None]] = []

        # Requests (taken up by the next cycle).
        self._goal_request: Pose | None = None
        self._manual: _ManualCommand | None = None
        self._estop_pending = False
        self._stop = False
        self._tasks: set[asyncio.Task[None]] = set()

        # Planning.
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._plan_generation = 0
        self._plan_result: _PlanResult | None = None
        # Generations whose query (and reference) is still being computed off the loop.
        self._in_flight: set[int] = set()
        self.goal: Pose | None = None
        self.plans: list[Plan] = []
        self.plan: Plan | None = None
        self._trajectory: TrajectoryLike | None = None
        self._follow_start = 0.0
        self._ref: RefPoint | None = None
        # Settling: the reference's stops still ahead, and when the current phase began.
        self._stops: list[float] = []
        self._stop_index = 0
        self._settle_start: float | None = None

        # Watchdog.
        self._last_stamps: tuple[float, float] | None = None
        self._advanced_at: list[float] = [clock.now(), clock.now()]
        self._fb: DriveFeedback | None = None
        self._scan: SonarScan | None = None
        self._scan_key: tuple[float, ...] | None = None
        self.fault_reason: str | None = None
        self.reset_refusal: str | None = None
        self._send_errors = 0
        self._send_error_logged = False

        # Statistics.
        self._cycles = 0
        self._overruns = 0
        self._missed = 0
        self._periods: collections.deque[float] = collections.deque(maxlen=_STATS_WINDOW)
        self._lateness_max = 0.0
        self._cpu = 0.0
        self._run_time = 0.0

        # Mission summary accumulators.
        self._last_cmd: WheelSetpoint | None = None
        self._max_accel_cmd = 0.0
        self._last_meas: tuple[float, float, float, float] | None = None
        self._max_accel_meas = 0.0
        self._xt_max = 0.0
        self._xt_sq = 0.0
        self._xt_n = 0
        self._corrections = 0
        self._reversals = 0
        self._non_cusp_stops = 0
        self._final: tuple[float, float] | None = None
        self._last_correction: Correction | None = None

    # ------------------------------------------------------------------ public API

    @property
    def state(self) -> Mode:
        """The current mode."""
        return self._sm.mode

    @property
    def state_reason(self) -> str:
        """Why the current mode was entered."""
        return self._sm.reason

    @property
    def transitions(self) -> tuple[Transition, ...]:
        """Transitions so far, oldest first."""
        return self._sm.history

    @property
    def estimate(self) -> Pose:
        """The current pose estimate."""
        c = self.components.corrector
        return c.pose if c is not None else self._odom_pose

    @property
    def reference(self) -> RefPoint | None:
        """The reference of the last cycle, ``None`` when not following."""
        return self._ref

    @property
    def last_setpoint(self) -> WheelSetpoint | None:
        """The wheel speeds the last cycle commanded [m/s], ``None`` before the first."""
        return self._last_cmd

    @property
    def last_feedback(self) -> DriveFeedback | None:
        """The latest wheel feedback read, ``None`` before the first."""
        return self._fb

    @property
    def speed(self) -> Twist:
        """The motion the last cycle commanded: forward speed [m/s], turn rate [rad/s]."""
        cmd = self._last_cmd
        if cmd is None:
            return Twist(0.0, 0.0)
        w = self.config.robot.half_tread
        return Twist(0.5 * (cmd.left + cmd.right), (cmd.right - cmd.left) / (2.0 * w))

    @property
    def planning_pending(self) -> bool:
        """Whether the current query (with its reference) is still computed off the loop.

        Virtual clocks wait on this so that planning takes no simulated time, whatever the
        host's speed (:class:`tools.cli.mission.PlanningPausesClock`).
        """
        return self._plan_generation in self._in_flight

    def request_goal(self, goal: Pose) -> None:
        """Ask for a mission to ``goal``; planned from the estimate at the next cycle.

        A request while planning supersedes the running query. Raises
        :class:`~yamabico.states.TransitionError` in FAULT or ESTOP.
        """
        mode = self._sm.mode
        if mode is not Mode.PLANNING and not self._sm.can(Mode.PLANNING):
            raise TransitionError(mode, Mode.PLANNING, f"goal request {goal}")
        self._goal_request = goal

    def manual(self, twist: Twist) -> None:
        """A teleoperation command; the robot stops when they stop for ``manual_timeout``.

        Raises :class:`~yamabico.states.TransitionError` in FAULT or ESTOP.
        """
        mode = self._sm.mode
        if mode is not Mode.MANUAL and not self._sm.can(Mode.MANUAL):
            raise TransitionError(mode, Mode.MANUAL, "teleoperation command")
        if not (math.isfinite(twist.v) and math.isfinite(twist.omega)):
            raise ValueError(f"manual twist must be finite, got {twist!r}")
        self._manual = _ManualCommand(twist, self.clock.now())
        # The last request wins: a goal asked for earlier in this cycle is dropped, or the
        # next cycle would take it after this command (goals are taken after manual).
        self._goal_request = None

    def estop(self, reason: str = "emergency stop requested") -> None:
        """Emergency stop now: ESTOP (latched until :meth:`reset`) and ``drive.estop()``.

        The drive's e-stop is sent at once when called inside a running event loop, and
        again at the start of the next cycle if that failed.
        """
        if self._sm.mode is not Mode.ESTOP:
            self._enter_stopped(Mode.ESTOP, reason, self.clock.now())
        self._estop_pending = True
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return
        task = loop.create_task(self._send_estop())
        # The loop keeps only weak references to tasks: hold it until it is done.
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def reset(self) -> bool:
        """Leave FAULT or ESTOP for IDLE once the cause is gone.

        Clears the drive's latched faults, then requires ``drive.health()`` to be ok and
        the wheel feedback to be fresh (advanced within ``feedback_timeout``). Returns
        whether the daemon left FAULT/ESTOP; the reason for a refusal is in
        :attr:`reset_refusal` (and logged). In any other mode nothing is done and ``True``
        is returned.
        """
        if not self._sm.stopped:
            return True
        self.reset_refusal = None
        try:
            await self.drive.clear_faults()
        except HalError as exc:
            return self._refuse_reset(f"clearing the drive's faults failed: {exc}")
        try:
            fb = await self.drive.read()
        except HalError as exc:
            return self._refuse_reset(f"no wheel feedback: {exc}")
        now = self.clock.now()
        self._note_feedback(fb, now)
        health = self.drive.health()
        reasons = list(health.reasons())
        stale = self._stale_wheels(now)
        if stale:
            reasons.append(f"no wheel feedback from {', '.join(stale)} for "
                           f"{self.feedback_timeout * 1e3:.0f} ms")
        if reasons:
            return self._refuse_reset("; ".join(reasons))
        self._estop_pending = False
        self.components.limiter.reset()
        self._last_cmd = None
        self.fault_reason = None
        self._send_error_logged = False
        self._sm.to(Mode.IDLE, "reset: drive healthy and feedback fresh", now)
        return True

    def stop(self) -> None:
        """Make :meth:`run` return after the current cycle."""
        self._stop = True

    @property
    def cycles(self) -> int:
        """Cycles run so far (cheaper than :meth:`stats`)."""
        return self._cycles

    def stats(self) -> CycleStats:
        """Cycle statistics so far."""
        p = np.asarray(self._periods, dtype=float)
        nan = math.nan
        if p.size:
            jit = np.abs(p - self.period)
            p50, p99, pmax = (float(np.percentile(p, 50)), float(np.percentile(p, 99)),
                              float(p.max()))
            j99, jmax = float(np.percentile(jit, 99)), float(jit.max())
        else:
            p50 = p99 = pmax = j99 = jmax = nan
        return CycleStats(
            cycles=self._cycles,
            overruns=self._overruns,
            missed_deadlines=self._missed,
            period_nominal=self.period,
            period_p50=p50,
            period_p99=p99,
            period_max=pmax,
            jitter_p99=j99,
            jitter_max=jmax,
            lateness_max=self._lateness_max,
            cpu_s=self._cpu,
            cpu_share=self._cpu / self._run_time if self._run_time > 0 else nan,
        )

    def summary(self) -> dict[str, Any]:
        """Mission figures for the summary JSON.

        ``final_error_m`` and ``final_heading_error_deg`` compare the pose at arrival (the
        true pose when a truth source is given, else the estimate) with the goal (``null``
        before any goal); cross-track errors are the lateral offsets of that pose from the
        reference while following [m]; ``max_wheel_accel`` is the largest commanded wheel
        acceleration [m/s^2] (``max_wheel_accel_measured`` from the encoder speeds);
        ``sonar_corrections`` counts cycles where a sonar correction was applied;
        ``reversals`` the direction changes of the plans followed and ``non_cusp_stops``
        their other stops between pieces (where the robot settles without reversing).
        """
        final_err: float | None = None
        final_head: float | None = None
        if self._final is not None:
            final_err, final_head = self._final
        elif self.goal is not None:
            final_err, final_head = self._error_to(self.goal)
        rms = math.sqrt(self._xt_sq / self._xt_n) if self._xt_n else 0.0
        st = self.stats()
        return {
            "arrived": self._final is not None and self._sm.mode is Mode.ARRIVED,
            "final_error_m": final_err,
            "final_heading_error_deg": final_head,
            "max_cross_track_m": self._xt_max,
            "rms_cross_track_m": rms,
            "max_wheel_accel": self._max_accel_cmd,
            "max_wheel_accel_measured": self._max_accel_meas,
            "sonar_corrections": self._corrections,
            "reversals": self._reversals,
            "non_cusp_stops": self._non_cusp_stops,
            "mode": self._sm.mode.value,
            "fault_reason": self.fault_reason,
            "cycles": st.cycles,
            "overruns": st.overruns,
        }

    async def run(self, until: Callable[[], bool] | None = None) -> None:
        """Cycle until ``until()`` is true after a cycle, or :meth:`stop` is called.

        On the way out the wheels are commanded to zero, a running query is dropped and
        telemetry is flushed. A later ``run()`` in PLANNING or FOLLOWING plans the same
        goal again from the current estimate.
        """
        self._stop = False
        if (self._sm.mode in (Mode.PLANNING, Mode.FOLLOWING) and self.goal is not None
                and self._goal_request is None):
            # A previous run() ended mid-mission and its schedule is gone: plan again from
            # wherever the robot is now rather than resume a reference that ran on.
            self._goal_request = self.goal
        if self.telemetry is not None:
            await self.telemetry.start()
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="yamabico-planner"
            )
        clock, period = self.clock, self.period
        t0 = clock.now()
        # Feedback that never arrives counts from the start of the run.
        self._advanced_at = [t0, t0]
        k = 0
        t_prev: float | None = None
        try:
            while True:
                deadline = t0 + k * period
                wait = deadline - clock.now()
                if wait > 0.0:
                    await clock.sleep(wait)
                t = clock.now()
                self._lateness_max = max(self._lateness_max, t - deadline)
                dt = period if t_prev is None else t - t_prev
                if t_prev is not None:
                    self._periods.append(dt)
                t_prev = t
                cpu0 = time.thread_time()
                await self._cycle(t, dt)
                self._cpu += time.thread_time() - cpu0
                self._cycles += 1
                if self._stop or (until is not None and until()):
                    break
                k += 1
                end = clock.now()
                if end > t0 + k * period + _EPS:
                    # Overrun: run the next cycle at the first deadline still ahead instead
                    # of catching up with a burst of late cycles.
                    self._overruns += 1
                    k_next = math.floor((end - t0) / period + _EPS) + 1
                    self._missed += k_next - k
                    k = k_next
        finally:
            self._run_time += clock.now() - t0
            await self._send_quiet(WheelSetpoint(0.0, 0.0))
            self._plan_generation += 1  # a query still running is dropped
            if self._executor is not None:
                self._executor.shutdown(wait=False, cancel_futures=True)
                self._executor = None
            if self.telemetry is not None:
                await self.telemetry.flush()

    # ------------------------------------------------------------------ one cycle

    async def _cycle(self, t: float, dt: float) -> None:
        if self._estop_pending:
            await self._send_estop()
        # --- read
        fb: DriveFeedback | None = None
        read_error: str | None = None
        try:
            fb = await self.drive.read()
        except HalError as exc:
            read_error = f"wheel feedback read failed: {exc}"
        # --- guard: zero first, report second (before waiting for anything else)
        fresh = fb is not None and self._note_feedback(fb, t)
        trip = self._watchdog(t, read_error)
        if trip is not None and not self._sm.stopped:
            target, reason = trip
            await self._send_quiet(WheelSetpoint(0.0, 0.0))
            self._enter_stopped(target, reason, t)
            if target is Mode.ESTOP:
                self._estop_pending = True
                await self._send_estop()
        scan: SonarScan | None = None
        if self.sonars is not None:
            try:
                scan = await self.sonars.read()
            except HalError as exc:
                # A silent sonar ring only loses corrections; it cannot move the robot.
                _log.warning("t=%.3f s: sonar read failed: %s", t, exc)
        if scan is not None:
            self._scan = scan
        # --- update (synchronous)
        try:
            setpoint, correction = self._update(t, dt, fb if fresh else None, scan)
        except Exception as exc:
            # A bug in the core must not leave the wheels running on the last setpoint.
            setpoint, correction = WheelSetpoint(0.0, 0.0), None
            await self._send_quiet(setpoint)
            if not self._sm.stopped:
                _log.exception("t=%.3f s: update failed", t)
                self._enter_stopped(Mode.FAULT, f"internal error in update: {exc!r}", t)
        # --- write
        if self._sm.stopped:
            await self._send_quiet(setpoint)
        else:
            try:
                await self.drive.send(setpoint)
            except HalError as exc:
                await self._send_quiet(WheelSetpoint(0.0, 0.0))
                self._enter_stopped(Mode.FAULT, f"setpoint refused: {exc}", t)
                setpoint = WheelSetpoint(0.0, 0.0)
        self._account(t, dt, setpoint, fb)
        if self.telemetry is not None and self._cycles % self.telemetry.every == 0:
            self.telemetry.submit(self._record(t, setpoint, fb, scan, correction))

    def _note_feedback(self, fb: DriveFeedback, t: float) -> bool:
        """Record which wheels' stamps advanced; whether the feedback is new."""
        stamps = (fb.left.stamp, fb.right.stamp)
        last = self._last_stamps
        new = last is None or stamps != last
        for i in (0, 1):
            if last is None or stamps[i] > last[i]:
                self._advanced_at[i] = t
        self._fb = fb
        self._last_stamps = stamps
        return new

    def _stale_wheels(self, t: float) -> list[str]:
        return [
            name for name, at in zip(("left", "right"), self._advanced_at, strict=True)
            if t - at >= self.feedback_timeout - _EPS
        ]

    def _watchdog(self, t: float, read_error: str | None) -> tuple[Mode, str] | None:
        """What trips this cycle: ``(FAULT or ESTOP, reason)``, ``None`` when all is well."""
        reasons: list[str] = []
        if read_error is not None:
            reasons.append(read_error)
        stale = self._stale_wheels(t)
        if stale:
            reasons.append(
                f"no wheel feedback from {', '.join(stale)} for "
                f"{self.feedback_timeout * 1e3:.0f} ms"
            )
        health = self.drive.health()
        reasons += [r for r in health.reasons() if r != "emergency stop"]
        if reasons:
            return Mode.FAULT, "; ".join(reasons)
        if health.estopped:
            return Mode.ESTOP, "the drive reports an emergency stop"
        return None

    def _update(
        self, t: float, dt: float, fb: DriveFeedback | None, scan: SonarScan | None
    ) -> tuple[WheelSetpoint, Correction | None]:
        """The pure part of the cycle: estimate, mode, reference, command. No I/O."""
        comp = self.components
        # --- estimation
        if fb is not None:
            step = comp.odometry.update(fb)
            self._odom_pose = step.pose
            if comp.corrector is not None:
                comp.corrector.predict(step)
        correction: Correction | None = None
        if scan is not None and comp.corrector is not None and self.sonar_correction:
            key = tuple(r.stamp for r in scan.readings)
            if key != self._scan_key:
                # Sonar rings repeat the latest scan between pings; fuse each scan once.
                self._scan_key = key
                correction = comp.corrector.correct(scan)
                if correction is not None:
                    self._corrections += 1
        self._last_correction = correction
        est = self.estimate
        # --- mode
        self._take_requests(t, est)
        mode = self._sm.mode
        self._ref = None
        if mode in (Mode.FAULT, Mode.ESTOP):
            comp.limiter.reset()
            return WheelSetpoint(0.0, 0.0), correction
        twist = Twist(0.0, 0.0)
        if mode is Mode.FOLLOWING and self._trajectory is not None:
            twist = self._follow(t, est)
        elif mode is Mode.MANUAL and self._manual is not None:
            twist = self._manual.twist
        setpoint = comp.limiter.limit(twist, dt)
        if self._ref is not None:
            self._track_error(est)
        return setpoint, correction

    def _take_requests(self, t: float, est: Pose) -> None:
        sm = self._sm
        if sm.stopped:
            self._goal_request = None
            self._manual = None
            self._plan_result = None
            return
        # Manual first: a teleoperation command pre-empts a mission.
        if self._manual is not None:
            if t - self._manual.t >= self.manual_timeout - _EPS:
                self._manual = None
                if sm.mode is Mode.MANUAL:
                    sm.to(Mode.IDLE, f"no teleoperation command for {self.manual_timeout} s", t)
            elif sm.mode is not Mode.MANUAL:
                self._plan_generation += 1
                self._trajectory = None
                sm.to(Mode.MANUAL, "teleoperation command", t)
        if self._goal_request is not None:
            goal, self._goal_request = self._goal_request, None
            self._manual = None
            if sm.mode is not Mode.PLANNING:
                sm.to(Mode.PLANNING, f"goal ({goal.x:.3f}, {goal.y:.3f}, "
                      f"{math.degrees(goal.theta):.1f} deg) from the estimate", t)
            self.arrived.clear()
            self._final = None
            self.goal = goal
            self._trajectory = None
            self._start_planning(est, goal)
        result, self._plan_result = self._plan_result, None
        if result is not None and result.generation == self._plan_generation \
                and sm.mode is Mode.PLANNING:
            self._adopt_plan(t, result)

    def _start_planning(self, start: Pose, goal: Pose) -> None:
        self._plan_generation += 1
        gen = self._plan_generation
        loop = asyncio.get_running_loop()
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="yamabico-planner"
            )
        plan_fn, make_trajectory = self._plan_fn, self.components.trajectory

        def work() -> _PlanResult:
            # The reference is made off the loop too: for a long path it takes several
            # milliseconds, which would stretch the cycle that adopts the plan.
            plan = plan_fn(start, goal)
            if plan.status != "ok" or plan.path is None:
                return _PlanResult(gen, goal, plan, None)
            try:
                traj = make_trajectory(plan.path)
            except Exception as exc:  # a generator bug must not kill the loop
                return _PlanResult(gen, goal, plan, None, trajectory_error=exc)
            return _PlanResult(gen, goal, plan, None, trajectory=traj)

        self._in_flight.add(gen)
        fut = loop.run_in_executor(self._executor, work)

        def done(f: asyncio.Future[_PlanResult]) -> None:
            self._in_flight.discard(gen)
            if f.cancelled():
                return
            exc = f.exception()
            if exc is not None:
                _log.error("planner failed for goal %s", goal, exc_info=exc)
                self._plan_result = _PlanResult(gen, goal, None, f"planner failed: {exc!r}")
            else:
                self._plan_result = f.result()

        fut.add_done_callback(done)

    def _adopt_plan(self, t: float, result: _PlanResult) -> None:
        sm = self._sm
        plan = result.plan
        if plan is None:
            sm.to(Mode.IDLE, result.error or "planner failed", t)
            return
        if plan.status != "ok" or plan.path is None:
            sm.to(Mode.IDLE, f"no path: {plan.reason}", t)
            return
        traj = result.trajectory
        if traj is None:
            exc = result.trajectory_error
            _log.error("trajectory generation failed", exc_info=exc)
            sm.to(Mode.IDLE, f"trajectory generation failed: {exc!r}", t)
            return
        self.plan = plan
        self.plans.append(plan)
        self._reversals += plan.path.reversals
        self._non_cusp_stops += plan.path.non_cusp_stops
        self._trajectory = traj
        self._follow_start = t
        self._stops = [ts for ts in traj.stop_times if 0.0 < ts < traj.duration]
        self._stop_index = 0
        self._settle_start = None
        sm.to(Mode.FOLLOWING, f"plan of {plan.path.length:.2f} m, {traj.duration:.1f} s", t)

    def _follow(self, t: float, est: Pose) -> Twist:
        """The command of a FOLLOWING cycle: track the reference, settle at its stops.

        When the reference reaches a stop (between pieces, or its end) it is held there and
        the settler takes over; after a stop between pieces the reference resumes where
        it stopped (its clock shifted by the time spent settling), after the end the
        mission is decided (:meth:`_finish`).
        """
        tr = self._trajectory
        assert tr is not None
        final = self._stop_index >= len(self._stops)
        stop = tr.duration if final else self._stops[self._stop_index]
        if self._settle_start is None:
            t_rel = t - self._follow_start
            if t_rel < stop - _EPS:
                ref = tr.at(t_rel)
                self._ref = ref
                return self.components.tracker.command(ref, est)
            self._settle_start = t
        ref = tr.at(stop)
        self._ref = ref
        last = self._last_cmd
        wheels = 0.0 if last is None else max(abs(last.left), abs(last.right))
        step = self.components.settler.step(
            Pose(ref.x, ref.y, ref.theta), est, elapsed=t - self._settle_start,
            timeout=self.settle_timeout, wheels=wheels,
        )
        if step.status is SettleStatus.SETTLING:
            return step.twist
        if final:
            self._finish(t, step)
        else:
            self._follow_start += t - self._settle_start
            self._settle_start = None
            self._stop_index += 1
        return step.twist

    def _finish(self, t: float, step: SettleStep) -> None:
        """End a mission after its last settle phase: ARRIVED within the goal tolerances.

        The decision uses the estimate (all the robot knows); the summary's final error is
        the ground truth's when a truth source is given.
        """
        tr = self._trajectory
        assert tr is not None
        end = tr.end
        goal = self.goal if self.goal is not None else Pose(end.x, end.y, end.theta)
        est = self.estimate
        e = tracking_error(goal, est)
        dist = math.hypot(e.x, e.y)
        head = abs(e.theta)
        self._final = self._error_to(goal)
        self._trajectory = None
        self._settle_start = None
        self._ref = None  # no reference once the mission is over (telemetry: null)
        how = ("settled" if step.status is SettleStatus.SETTLED
               else f"settling stopped at its {self.settle_timeout:g} s cap")
        est_txt = f"estimated error {dist * 100:.1f} cm, {math.degrees(head):.1f} deg"
        if dist <= self.goal_tolerance and head <= self.goal_heading_tolerance:
            self._sm.to(Mode.ARRIVED, f"{how}; {est_txt}", t)
            self.arrived.set()
            for cb in self.on_arrived:
                cb(self)
            return
        why: list[str] = []
        if dist > self.goal_tolerance:
            # In the goal's frame: the along-heading part is what nudging removes.
            c, s = math.cos(goal.theta), math.sin(goal.theta)
            lateral = abs(-s * (est.x - goal.x) + c * (est.y - goal.y))
            why.append(f"position beyond the {self.goal_tolerance * 100:g} cm tolerance"
                       + (f" (a lateral offset of {lateral * 100:.1f} cm, which turning on "
                          "the spot cannot remove)" if lateral > self.goal_tolerance else ""))
        if head > self.goal_heading_tolerance:
            why.append(f"heading beyond the "
                       f"{math.degrees(self.goal_heading_tolerance):g} deg tolerance")
        self._sm.to(Mode.IDLE, f"goal not reached: {how}; {est_txt}: {'; '.join(why)}", t)

    def _error_to(self, goal: Pose) -> tuple[float, float]:
        pose = self.truth() if self.truth is not None else self.estimate
        return (math.hypot(pose.x - goal.x, pose.y - goal.y),
                abs(math.degrees(wrap_angle(pose.theta - goal.theta))))

    def _track_error(self, est: Pose) -> None:
        ref = self._ref
        if ref is None:
            return
        pose = self.truth() if self.truth is not None else est
        c, s = math.cos(ref.theta), math.sin(ref.theta)
        e_y = abs(-s * (pose.x - ref.x) + c * (pose.y - ref.y))
        self._xt_max = max(self._xt_max, e_y)
        self._xt_sq += e_y * e_y
        self._xt_n += 1

    # ------------------------------------------------------------------ helpers

    def _enter_stopped(self, target: Mode, reason: str, t: float) -> None:
        self._plan_generation += 1
        self._trajectory = None
        self._goal_request = None
        self._manual = None
        self.components.limiter.reset()
        self.fault_reason = reason
        self._sm.to(target, reason, t)

    def _refuse_reset(self, reason: str) -> bool:
        self.reset_refusal = reason
        _log.warning("reset refused in %s: %s", self._sm.mode.name, reason)
        return False

    async def _send_estop(self) -> None:
        if not self._estop_pending:
            return
        self._estop_pending = False
        try:
            await self.drive.estop()
        except HalError as exc:
            self._estop_pending = True
            _log.error("drive e-stop failed (retrying next cycle): %s", exc)

    async def _send_quiet(self, setpoint: WheelSetpoint) -> None:
        """Send, counting (not raising) refusals: used where the drive may be faulted."""
        try:
            await self.drive.send(setpoint)
        except HalError as exc:
            self._send_errors += 1
            if not self._send_error_logged:
                self._send_error_logged = True
                _log.warning("setpoint %s refused: %s", setpoint, exc)

    def _account(
        self, t: float, dt: float, cmd: WheelSetpoint, fb: DriveFeedback | None
    ) -> None:
        last = self._last_cmd
        if last is not None and dt > 0.0:
            a = max(abs(cmd.left - last.left), abs(cmd.right - last.right)) / dt
            self._max_accel_cmd = max(self._max_accel_cmd, a)
        self._last_cmd = cmd
        if fb is not None:
            m = (fb.left.velocity, fb.right.velocity, fb.left.stamp, fb.right.stamp)
            prev = self._last_meas
            if prev is not None:
                for i in (0, 1):
                    dts = m[2 + i] - prev[2 + i]
                    if dts > _EPS:
                        self._max_accel_meas = max(
                            self._max_accel_meas, abs(m[i] - prev[i]) / dts
                        )
            self._last_meas = m

    def _record(
        self,
        t: float,
        cmd: WheelSetpoint,
        fb: DriveFeedback | None,
        scan: SonarScan | None,
        correction: Correction | None,
    ) -> TelemetryRecord:
        ref = self._ref
        fbk = fb if fb is not None else self._fb
        # Before the first feedback ever arrives there is nothing to report but standstill,
        # which is what the drive was commanded to at configure time.
        meas = (WheelSpeeds(fbk.left.velocity, fbk.right.velocity) if fbk is not None
                else WheelSpeeds(0.0, 0.0))
        sc = scan if scan is not None else self._scan
        return TelemetryRecord(
            t=t,
            mode=self._sm.mode.value,
            ref=None if ref is None else Pose(ref.x, ref.y, ref.theta),
            est=self.estimate,
            true=self.truth() if self.truth is not None else None,
            v_cmd=WheelSpeeds(cmd.left, cmd.right),
            v_meas=meas,
            sonar=() if sc is None else tuple(
                r.range if r.valid else None for r in sc.readings
            ),
            correction=None if correction is None else Delta(
                correction.dx, correction.dy, correction.dtheta
            ),
        )
