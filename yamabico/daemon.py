"""The onboard daemon: a fixed-rate read -> update -> write loop on asyncio.

One cycle, every ``1 / [control] rate_hz`` seconds on deadlines ``start + k * period``::

    read     drive.read()
    guard    watchdogs: stale feedback, drive.health(), a failed read, and the drive's
             plausibility (commanded against measured wheel speeds,
             :mod:`yamabico.plausibility`); a trip commands zero at once, then enters
             FAULT with the reason (zero first, report second); an implausible drive is
             also e-stopped (its closed loop cannot be trusted to hold zero)
    read     the latest sonar scan
    update   plain synchronous code: odometry -> EKF predict / sonar correct -> mode
             -> reference at t -> Kanayama -> wheel limiter -> WheelSetpoint; an estimate
             the sonars disagree with trips like the guard before the write
    write    drive.send(setpoint); telemetry record (never waits for a disk)

When a cycle ends after the next deadline it is counted as an overrun. If it ended less
than half a period after that deadline, the next cycle runs at once, late (a gap of a period
and a fraction in the setpoints, rather than two periods); otherwise the schedule skips to
the first deadline still ahead (counted as missed), so a slow cycle never causes a burst of
late ones: two cycles never start closer than half a period.
Every cycle yields to the event loop at least once, even when it overran, so that signal
handlers, the operator link and a ``--duration`` timer run whatever the loop's load. With
``[control] realtime_priority`` the thread that runs the loop is scheduled ``SCHED_FIFO``
while :meth:`Daemon.run` runs (Linux; without the privilege the daemon warns once and runs
as usual), so other programs on the computer cannot delay its cycles.
Repeated warnings (a sonar ring that keeps failing, refused setpoints, overruns) are
rate-limited: the first is logged, then a count every few seconds.
The measured period (time since the previous cycle's start) is what the limiter is given.

The query planner runs in a worker thread (:class:`~yamabico.planning.PlanningWorker`): a
goal request plans from the current estimate while the loop keeps cycling and holds the
robot still (a zero twist through the limiter, so a robot that was moving brakes within
``a_wheel_max``; the zero setpoints keep the controllers' watchdogs fed); the plan is taken
up by the first cycle after it is ready. Mode changes happen inside cycles (except
:meth:`Daemon.estop`, which acts at once, and :meth:`Daemon.reset`), so they are ordered
with the cycles and reproducible on a virtual clock. In FAULT and ESTOP the setpoint is zero
outright.

The pure-core pieces of the update step are :class:`~yamabico.components.Components`;
the loop's timing is reported as :class:`~yamabico.stats.CycleStats`.

The clock is injected (:class:`hal.clock.Clock`): :class:`~hal.clock.MonotonicClock` on a
robot, or the simulator's virtual clock, which ``tools/`` passes in (this package never
imports the simulator). While a query runs the planning worker holds the clock, so on a
virtual clock planning takes no simulated time, whatever the host's speed, and the plan
is adopted in the next cycle; on the wall clock the loop cycles on meanwhile.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hal.base import Drive, Sonars
from hal.clock import Clock
from hal.errors import HalError
from hal.types import DriveFeedback, DriveHealth, SonarScan, WheelSetpoint
from planner.geometry import Pose, wrap_angle
from planner.query import Plan
from yamabico.components import Components, PlanFunction, QueryPlannerLike, TrajectoryLike
from yamabico.config import RATE_HZ_RANGE, DaemonConfig
from yamabico.core import ConfigConflict, RefPoint, Twist, check_limits
from yamabico.estimation import Correction
from yamabico.planning import PlanningWorker, PlanResult
from yamabico.plausibility import DrivePlausibility, Implausible
from yamabico.ratelog import RateLimitedLog
from yamabico.states import Mode, StateMachine, Transition, TransitionError
from yamabico.stats import CycleStats
from yamabico.telemetry import Delta, TelemetryRecord, TelemetrySink, WheelSpeeds
from yamabico.tracking import SettleStatus, SettleStep, tracking_error

__all__ = ["Daemon"]

_log = logging.getLogger(__name__)

#: Slack on clock comparisons [s]: virtual clocks wake sleepers within 1e-9 s of a deadline.
_EPS = 1e-9
#: Periods kept for the statistics (10 min at 100 Hz).
_STATS_WINDOW = 60_000
#: The command of a cycle with nothing to follow (frozen, so one serves every cycle).
_STILL = Twist(0.0, 0.0)
# The modes every cycle compares with, looked up once: reading a member off its Enum class
# is a slow attribute lookup.
_FOLLOWING, _MANUAL = Mode.FOLLOWING, Mode.MANUAL


def _realtime(priority: int) -> Callable[[], None]:
    """Schedule the calling thread ``SCHED_FIFO`` at ``priority`` (0: leave it alone).

    Returns what puts the thread's scheduling back. Where the OS or the privileges do not
    allow it, one warning says why and nothing changes.
    """
    if priority <= 0:
        return lambda: None
    setter = getattr(os, "sched_setscheduler", None)
    if setter is None:
        _log.warning("realtime_priority %d ignored: this OS has no SCHED_FIFO", priority)
        return lambda: None
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        setter(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        _log.warning("realtime_priority %d ignored: %s (the loop needs CAP_SYS_NICE)",
                     priority, exc.strerror or exc)
        return lambda: None

    def restore() -> None:
        with contextlib.suppress(OSError):
            setter(0, policy, param)

    return restore


# ------------------------------------------------------------------------- the daemon


@dataclass(frozen=True, slots=True)
class _ManualCommand:
    twist: Twist
    t: float



class Daemon:
    """The onboard application: loop, modes, watchdogs, planner thread, telemetry.

    Parameters
    ----------
    config
        Robot configuration with the daemon's ``[control]``; its planning and speed limits
        must agree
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
    cpu_time
        Measure the loop thread's CPU time inside cycles (:attr:`CycleStats.cpu_s` and
        ``cpu_share``, ``nan`` without): two reads of the thread's CPU clock a cycle,
        which are system calls. A simulation on a virtual clock that never reports them
        can spare them.
    """

    def __init__(
        self,
        config: DaemonConfig,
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
        cpu_time: bool = True,
    ) -> None:
        problems = check_limits(config.robot_config)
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
        lo, hi = RATE_HZ_RANGE
        if not lo <= rate <= hi:
            raise ValueError(f"Daemon rate_hz must be within [{lo:g}, {hi:g}], got {rate!r}")
        for name, value in (("rate_hz", rate), ("feedback_timeout", feedback_timeout),
                            ("manual_timeout", manual_timeout),
                            ("settle_timeout", settle_timeout),
                            ("goal_tolerance", goal_tolerance),
                            ("goal_heading_tolerance", goal_heading_tolerance)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Daemon {name} must be a positive number, got {value!r}")
        self.config = config
        self.world = world
        plan_fn: PlanFunction = planner.plan if isinstance(planner, QueryPlannerLike) else planner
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
        self._estop_requests = 0
        self._stop = False
        self._tasks: set[asyncio.Task[None]] = set()

        # Planning.
        self._planning = PlanningWorker(plan_fn, clock)
        self.goal: Pose | None = None
        self.plans: list[Plan] = []
        self.plan: Plan | None = None
        self._trajectory: TrajectoryLike | None = None
        self._follow_start = 0.0
        self._ref: RefPoint | None = None
        # Settling: the reference's stops still ahead, and when the current phase began.
        # The reference's stops between pieces, then its end [s]: where it is held.
        self._stops: list[float] = []
        self._stop_index = 0
        self._settle_start: float | None = None

        # Watchdog.
        self.plausibility = DrivePlausibility(config.control.plausibility())
        self._sonar_counts: tuple[int, int] | None = None
        self._sonar_log = RateLimitedLog(_log, "sonar read failed")
        self._send_log = RateLimitedLog(_log, "setpoint refused")
        self._overrun_log = RateLimitedLog(_log, "control cycle overran")
        self._last_stamps: tuple[float, float] | None = None
        self._health_seen: tuple[DriveHealth, bool] | None = None
        self._advanced_at: list[float] = [clock.now(), clock.now()]
        self._fb: DriveFeedback | None = None
        self._scan: SonarScan | None = None
        self._scan_key: tuple[float, ...] | None = None
        self._scan_fused: SonarScan | None = None
        self.fault_reason: str | None = None
        self.reset_refusal: str | None = None
        self._send_errors = 0

        # Statistics.
        self._cycles = 0
        self._overruns = 0
        self._missed = 0
        self._periods: collections.deque[float] = collections.deque(maxlen=_STATS_WINDOW)
        self._lateness_max = 0.0
        self.cpu_time = bool(cpu_time)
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
        w = self.config.robot_config.robot.half_tread
        return Twist(0.5 * (cmd.left + cmd.right), (cmd.right - cmd.left) / (2.0 * w))

    @property
    def planning_pending(self) -> bool:
        """Whether the current query (with its reference) is still computed off the loop.

        The clock is held meanwhile (module docstring).
        """
        return self._planning.pending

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
        self._estop_requests += 1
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
        # Stop first: an e-stop still on its way to the drive goes out before the reset
        # may clear it, and one asked for while the reset awaits the drive wins.
        await self._send_estop()
        if self._estop_pending:
            return self._refuse_reset("the drive's emergency stop has not been delivered")
        requests = self._estop_requests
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
        if self._estop_requests != requests:
            return self._refuse_reset("an emergency stop was requested during the reset")
        self.components.limiter.reset()
        self._last_cmd = None
        self.plausibility.reset()
        self._sonar_counts = None
        self.fault_reason = None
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
        return CycleStats.from_periods(
            self._periods, self.period, cycles=self._cycles, overruns=self._overruns,
            missed_deadlines=self._missed, lateness_max=self._lateness_max,
            cpu_s=self._cpu if self.cpu_time else math.nan,
            run_time=self._run_time,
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
        their other stops between pieces (where the robot settles without reversing). The
        plausibility check's margins (:class:`~yamabico.plausibility.DrivePlausibility`),
        each a fault at 1: ``wheel_residual_peak``, the largest wheel-speed residual as a
        share of its tolerance (a brief excess is no fault); ``wheel_off_peak``, the largest
        count of a wheel's time off as a share of ``wheel_fault_time``;
        ``sonar_reject_peak``, the largest share of readings rejected within a sonar window
        of at least ``sonar_min_readings`` readings, as a share of ``sonar_reject_share``.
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
            "wheel_residual_peak": self.plausibility.peak_ratio,
            "wheel_off_peak": self.plausibility.peak_off_share,
            "sonar_reject_peak": (self.plausibility.peak_reject_share
                                  / self.plausibility.limits.sonar_reject_share),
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
        self._planning.open()
        restore = _realtime(int(self.config.control.realtime_priority))
        clock, period = self.clock, self.period
        t0 = clock.now()
        # Feedback that never arrives counts from the start of the run.
        self._advanced_at = [t0, t0]
        # Between runs the wheels got the zero of the last run's end, then nothing.
        self.plausibility.reset()
        self._sonar_counts = None
        k = 0
        t_prev: float | None = None
        try:
            while True:
                deadline = t0 + k * period
                # Sleep even when late (a sleep of <= 0 yields once): a loop that cannot
                # keep up must still let signals, timers and the link run.
                await clock.sleep(deadline - clock.now())
                t = clock.now()
                if t - deadline > self._lateness_max:
                    self._lateness_max = t - deadline
                dt = period if t_prev is None else t - t_prev
                if t_prev is not None:
                    self._periods.append(dt)
                t_prev = t
                if self.cpu_time:
                    cpu0 = time.thread_time()
                    await self._cycle(t, dt)
                    self._cpu += time.thread_time() - cpu0
                else:
                    await self._cycle(t, dt)
                self._cycles += 1
                if self._stop or (until is not None and until()):
                    break
                k += 1
                end = clock.now()
                late = end - (t0 + k * period)
                if late > _EPS:
                    self._overruns += 1
                    if late < 0.5 * period:
                        # A deadline missed by a fraction of a period: its cycle runs at
                        # once, which leaves a shorter gap in the setpoints than skipping.
                        continue
                    # Run the next cycle at the first deadline still ahead instead of
                    # catching up with a burst of late cycles.
                    k_next = math.floor((end - t0) / period + _EPS) + 1
                    self._missed += k_next - k
                    self._overrun_log.warn(end, (
                        f"t={end:.3f} s: a control cycle overran: {k_next - k} deadline(s) "
                        f"missed at {self.rate_hz:g} Hz ({self._overruns} overruns in "
                        f"{self._cycles} cycles)"))
                    k = k_next
        finally:
            self._run_time += clock.now() - t0
            await self._send_quiet(WheelSetpoint(0.0, 0.0))
            end = clock.now()
            for log in (self._sonar_log, self._send_log, self._overrun_log):
                log.clear(end, "when the loop stopped")
            self._planning.close()  # a query still running is dropped
            restore()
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
        disarm = False
        if trip is None and fresh and not self._sm.stopped:
            assert fb is not None
            verdict = self.plausibility.check_wheels(self._last_cmd, fb)
            if verdict is not None:
                trip, disarm = (Mode.FAULT, verdict.reason), True
        if trip is not None and not self._sm.stopped:
            await self._trip(trip[0], trip[1], t, disarm=disarm)
        scan: SonarScan | None = None
        if self.sonars is not None:
            try:
                scan = await self.sonars.read()
            except HalError as exc:
                # A silent sonar ring only loses corrections; it cannot move the robot.
                self._sonar_log.warn(t, f"t={t:.3f} s: sonar read failed: {exc}")
            else:
                self._sonar_log.clear(t)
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
        if not self._sm.stopped:
            verdict = self._check_sonars(t)
            if verdict is not None:
                setpoint = WheelSetpoint(0.0, 0.0)
                await self._trip(Mode.FAULT, verdict.reason, t, disarm=True)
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

    async def _trip(self, target: Mode, reason: str, t: float, *, disarm: bool) -> None:
        """Zero the wheels (and e-stop the drive when ``disarm`` or ESTOP), then report."""
        await self._send_quiet(WheelSetpoint(0.0, 0.0))
        if disarm or target is Mode.ESTOP:
            self._estop_pending = True
            await self._send_estop()
        self._enter_stopped(target, reason, t)

    def _check_sonars(self, t: float) -> Implausible | None:
        """The sonar half of the plausibility check, from the EKF's reading counts."""
        c = self.components.corrector
        if c is None or not self.sonar_correction:
            return None
        accepted, rejected = c.accepted_total, c.rejected_total
        last = self._sonar_counts
        if last is not None and last[0] == accepted and last[1] == rejected:
            return None  # no reading fused or rejected since (most cycles)
        counts = self._sonar_counts = (int(accepted), int(rejected))
        if last is None:
            return None
        return self.plausibility.check_sonars(counts[0] - last[0], counts[1] - last[1], t)

    def _note_feedback(self, fb: DriveFeedback, t: float) -> bool:
        """Record which wheels' stamps advanced; whether the feedback is new."""
        stamps = (fb.left.stamp, fb.right.stamp)
        last = self._last_stamps
        new = last is None or stamps != last
        if last is None or stamps[0] > last[0]:
            self._advanced_at[0] = t
        if last is None or stamps[1] > last[1]:
            self._advanced_at[1] = t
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
        health = self.drive.health()
        # DriveHealth is frozen and a drive may hand back the same one while nothing
        # changes: its verdict is then the one worked out last time.
        seen = self._health_seen
        if seen is not None and seen[0] is health:
            ok = seen[1]
        else:
            ok = health.ok
            self._health_seen = (health, ok)
        late = self.feedback_timeout - _EPS
        at_l, at_r = self._advanced_at
        if read_error is None and t - at_l < late and t - at_r < late and ok:
            return None  # the common case, without building the lists below
        reasons: list[str] = []
        if read_error is not None:
            reasons.append(read_error)
        stale = self._stale_wheels(t)
        if stale:
            reasons.append(
                f"no wheel feedback from {', '.join(stale)} for "
                f"{self.feedback_timeout * 1e3:.0f} ms"
            )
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
        if (scan is not None and comp.corrector is not None and self.sonar_correction
                and scan is not self._scan_fused):
            key = tuple([r.stamp for r in scan.readings])  # a list is quicker to build
            self._scan_fused = scan  # frozen: the same scan object has the same stamps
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
        sm = self._sm
        self._ref = None
        if sm.stopped:  # FAULT or ESTOP
            comp.limiter.reset()
            return WheelSetpoint(0.0, 0.0), correction
        twist = _STILL
        mode = sm.mode
        if mode is _FOLLOWING and self._trajectory is not None:
            twist = self._follow(t, est)
        elif mode is _MANUAL and self._manual is not None:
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
            self._planning.take()  # whatever a query produced is not wanted now
            return
        # Manual first: a teleoperation command pre-empts a mission.
        if self._manual is not None:
            if t - self._manual.t >= self.manual_timeout - _EPS:
                self._manual = None
                if sm.mode is Mode.MANUAL:
                    sm.to(Mode.IDLE, f"no teleoperation command for {self.manual_timeout} s", t)
            elif sm.mode is not Mode.MANUAL:
                self._planning.drop()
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
            self._planning.start(est, goal, self.components.trajectory)
        result = self._planning.take()
        if result is not None and sm.mode is Mode.PLANNING:
            self._adopt_plan(t, result)

    def _adopt_plan(self, t: float, result: PlanResult) -> None:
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
        end = traj.duration
        self._stops = [*(ts for ts in traj.stop_times if 0.0 < ts < end), end]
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
        stops = self._stops
        final = self._stop_index >= len(stops) - 1
        stop = stops[self._stop_index]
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
        if e_y > self._xt_max:
            self._xt_max = e_y
        self._xt_sq += e_y * e_y
        self._xt_n += 1

    # ------------------------------------------------------------------ helpers

    def _enter_stopped(self, target: Mode, reason: str, t: float) -> None:
        self._planning.drop()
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
            if self.drive.health().estopped:
                return  # an e-stopped drive refuses setpoints, as it should
            now = self.clock.now()
            self._send_log.warn(now, f"t={now:.3f} s: setpoint {setpoint} refused: {exc}")

    def _account(
        self, t: float, dt: float, cmd: WheelSetpoint, fb: DriveFeedback | None
    ) -> None:
        last = self._last_cmd
        if last is not None and dt > 0.0:
            d_l, d_r = abs(cmd.left - last.left), abs(cmd.right - last.right)
            a = (d_r if d_r > d_l else d_l) / dt  # max(d_l, d_r) / dt
            if a > self._max_accel_cmd:
                self._max_accel_cmd = a
        self._last_cmd = cmd
        if fb is not None:
            left, right = fb.left, fb.right
            m = (left.velocity, right.velocity, left.stamp, right.stamp)
            prev = self._last_meas
            if prev is not None:
                dts = m[2] - prev[2]
                if dts > _EPS:
                    a = abs(m[0] - prev[0]) / dts
                    if a > self._max_accel_meas:
                        self._max_accel_meas = a
                dts = m[3] - prev[3]
                if dts > _EPS:
                    a = abs(m[1] - prev[1]) / dts
                    if a > self._max_accel_meas:
                        self._max_accel_meas = a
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
            odom=self._odom_pose,
            reason=self._sm.reason,
            plan=self.plan,
        )
