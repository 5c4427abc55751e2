"""Drive plausibility: do the wheels do what they are told, and do the sonars agree?

The feedback watchdog only sees feedback that stops coming. A stuck encoder, a jammed wheel,
a controller that ignores its setpoints or a wheel that spins on a slippery floor all keep
the feedback coming, and dead reckoning then integrates a lie: the robot drives off its path
while its estimate says it is on it. :class:`DrivePlausibility` compares what the loop
commands with what the encoders measure, and the estimate with what the sonars see, and
says when either stops being plausible. Plain synchronous code: the setpoint in force, the
feedback and the time in, a verdict out.

Wheels
------
Each wheel's controller is expected to follow its setpoint like a first-order lag of time
constant ``response_time`` (the limiter keeps the commanded accelerations within what the
motors do, so a lag is all a healthy wheel adds). Between two feedbacks whose stamps
advanced, the model moves towards the setpoint in force. The measured speed is the
encoder's travel over the last ``speed_window`` seconds (of feedback stamps) divided by
that span: the same travel that odometry integrates, so a plausible speed is a plausible
odometry step, and over a span of several cycles an encoder's quantisation (a count or
two) no longer looks like a speed error. The expected speed is the model's travel over the
same span divided by it. A wheel is off when

    |measured - expected| > speed_tolerance + speed_tolerance_rel * max(|expected|, |commanded|)

The time a wheel has been off is counted up by every interval it is off and down by every
interval it is not (never below zero), so that a fault the control loop partly hides does
not escape: a slipping wheel's encoder makes the estimate turn, the tracking law then
commands that wheel slower, and its residual dips under the tolerance for a cycle or two.
A wheel whose count reaches ``fault_time`` (by its feedback stamps) is a fault: slower than
expected (a stuck encoder, a jammed wheel, a controller that does not follow) or faster (a
wheel spinning on the floor: slip, or an encoder that over-counts). A slip ratio ``s``
shows as a residual of ``s / (1 - s)`` times the speed, so slip is seen beyond
``s / (1 - s) > speed_tolerance_rel + speed_tolerance / speed``. Faults that start while a
wheel is commanded to creep below ``speed_tolerance`` cannot be seen until it is commanded
faster; that is the price of not tripping on quantised, jittery encoder speeds.

Sonars
------
Where the sonar EKF runs, every reading that should see a single wall within the sonar
range is either fused or rejected by its innovation gate. A healthy estimate has most of
them fused (multipath and specular echoes are rejected, a minority); an estimate that
dead reckoning has carried away from the truth has nearly all of them rejected. Over the
last ``sonar_window`` seconds, at least ``sonar_min_readings`` such readings of which more
than ``sonar_reject_share`` were rejected is a fault: the estimate no longer agrees with
the walls.

Units: speeds [m/s], times [s].
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

from hal.types import DriveFeedback, WheelSetpoint, WheelState

__all__ = ["DrivePlausibility", "Implausible", "PlausibilityLimits", "WheelResidual"]

_WHEELS = ("left", "right")
#: Slack on stamp comparisons [s].
_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class PlausibilityLimits:
    """Thresholds of :class:`DrivePlausibility` (``[control]`` keys of the same names).

    Parameters
    ----------
    speed_tolerance
        Absolute part of the wheel-speed tolerance [m/s].
    speed_tolerance_rel
        Part of the tolerance proportional to the expected (or commanded) speed [-].
    fault_time
        How long a wheel may stay off before it is a fault [s].
    response_time
        Time constant of the expected response of a wheel to its setpoint [s].
    speed_window
        Span over which the measured and the expected speeds are averaged [s].
    sonar_window
        Span of the sonar check [s].
    sonar_reject_share
        Share of rejected readings above which the estimate is inconsistent [-].
    sonar_min_readings
        Fewest readings within the window that the sonar check decides on.
    """

    speed_tolerance: float = 0.05
    speed_tolerance_rel: float = 0.2
    fault_time: float = 0.2
    response_time: float = 0.05
    speed_window: float = 0.05
    sonar_window: float = 2.0
    sonar_reject_share: float = 0.9
    sonar_min_readings: float = 20.0

    def __post_init__(self) -> None:
        for name in ("speed_tolerance", "fault_time", "response_time", "speed_window",
                     "sonar_window"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"PlausibilityLimits.{name} must be positive, got {v!r}")
        if not (math.isfinite(self.speed_tolerance_rel) and self.speed_tolerance_rel >= 0.0):
            raise ValueError("PlausibilityLimits.speed_tolerance_rel must be >= 0, got "
                             f"{self.speed_tolerance_rel!r}")
        if not 0.0 < self.sonar_reject_share <= 1.0:
            raise ValueError("PlausibilityLimits.sonar_reject_share must be in (0, 1], got "
                             f"{self.sonar_reject_share!r}")
        if self.sonar_min_readings < 1:
            raise ValueError("PlausibilityLimits.sonar_min_readings must be >= 1, got "
                             f"{self.sonar_min_readings!r}")


@dataclass(frozen=True, slots=True)
class WheelResidual:
    """One wheel's check at one feedback.

    Parameters
    ----------
    wheel
        ``"left"`` or ``"right"``.
    commanded
        The setpoint in force [m/s].
    expected
        What the lag model makes of it [m/s].
    measured
        The encoder's travel over the interval divided by its length [m/s].
    tolerance
        The allowed ``|measured - expected|`` [m/s].
    """

    wheel: str
    commanded: float
    expected: float
    measured: float
    tolerance: float

    @property
    def ratio(self) -> float:
        """``|measured - expected| / tolerance``: above 1 the wheel is off [-]."""
        return abs(self.measured - self.expected) / self.tolerance


@dataclass(frozen=True, slots=True)
class Implausible:
    """A verdict: the drive or the estimate cannot be trusted.

    Parameters
    ----------
    reason
        What was seen, with the numbers.
    wheel
        The wheel concerned, ``None`` for the sonar check.
    """

    reason: str
    wheel: str | None = None


@dataclass(slots=True)
class _Wheel:
    expected: float  # the lag model's speed now [m/s]
    travel: float = 0.0  # the model's travel since the start [m]
    # (stamp, encoder position, model travel) of the recent feedbacks, oldest first.
    history: collections.deque[tuple[float, float, float]] = field(
        default_factory=collections.deque)
    off: float = 0.0  # time off, counted up while off and down while not [s]
    off_since: float | None = None  # stamp at which the count last rose from zero


class DrivePlausibility:
    """Commanded against measured wheel speeds, and the estimate against the sonars.

    Parameters
    ----------
    limits
        The thresholds.
    """

    def __init__(self, limits: PlausibilityLimits | None = None) -> None:
        self.limits = limits if limits is not None else PlausibilityLimits()
        self._wheels: tuple[_Wheel, _Wheel] | None = None
        self._sonar: collections.deque[tuple[float, int, int]] = collections.deque()
        self._sonar_sums = [0, 0]
        #: Largest :attr:`WheelResidual.ratio` seen since the last reset [-].
        self.peak_ratio = 0.0
        #: Largest count of a wheel's time off, as a share of ``fault_time`` (1: a fault).
        self.peak_off_share = 0.0
        #: Largest rejected share over a window of at least ``sonar_min_readings`` [-].
        self.peak_reject_share = 0.0
        # The numbers of the last residuals; WheelResiduals are made only when asked for.
        self._last: tuple[tuple[str, float, float, float, float],
                          tuple[str, float, float, float, float]] | None = None

    def reset(self) -> None:
        """Forget the wheels' history: the next feedback starts the model afresh.

        Call it whenever the wheels were not commanded by the loop for a while (after a
        fault or an e-stop, at start); the peaks are kept.
        """
        self._wheels = None
        self._sonar.clear()
        self._sonar_sums = [0, 0]
        self._last = None

    # ------------------------------------------------------------------ wheels

    def check_wheels(
        self, commanded: WheelSetpoint | None, fb: DriveFeedback
    ) -> Implausible | None:
        """Check one feedback against the setpoint in force since the previous one.

        Parameters
        ----------
        commanded
            The setpoint sent last (in force while this feedback was measured); ``None``
            when none was sent yet (taken as zero).
        fb
            The feedback; a wheel whose stamp did not advance is not checked.

        Returns
        -------
        Implausible or None
            The fault, once a wheel has been off for ``fault_time``.
        """
        if self._wheels is None:
            self._wheels = (_Wheel(fb.left.velocity), _Wheel(fb.right.velocity))
            for w, st in zip(self._wheels, (fb.left, fb.right), strict=True):
                w.history.append((st.stamp, st.position, 0.0))
            return None
        c_l, c_r = (0.0, 0.0) if commanded is None else (commanded.left, commanded.right)
        wl, wr = self._wheels
        res_l, verdict = self._check_wheel(_WHEELS[0], wl, fb.left, c_l, None)
        res_r, verdict = self._check_wheel(_WHEELS[1], wr, fb.right, c_r, verdict)
        self._last = (res_l, res_r)
        return verdict

    def _check_wheel(
        self, name: str, w: _Wheel, st: WheelState, c: float, verdict: Implausible | None
    ) -> tuple[tuple[str, float, float, float, float], Implausible | None]:
        """One wheel of :meth:`check_wheels`: its residual's numbers (the fields of
        :class:`WheelResidual`) and the verdict so far (the first fault wins)."""
        lim = self.limits
        stamp = st.stamp
        h = w.history
        dt = stamp - h[-1][0]
        if not dt > _EPS:
            tol = lim.speed_tolerance + lim.speed_tolerance_rel * abs(w.expected)
            return (name, c, w.expected, w.expected, tol), verdict
        # The lag's exact step (speed and travel) for a setpoint held over the interval.
        response = lim.response_time
        decay = math.exp(-dt / response)
        w.travel += c * dt + (w.expected - c) * response * (1.0 - decay)
        w.expected = c + (w.expected - c) * decay
        h.append((stamp, st.position, w.travel))
        # Keep one feedback at least speed_window old: both speeds are taken over that
        # span, which bounds the encoder's quantisation (two counts over the span).
        window = lim.speed_window - _EPS
        while len(h) > 2 and stamp - h[1][0] >= window:
            h.popleft()
        t0, p0, d0 = h[0]
        span = stamp - t0
        measured = (st.position - p0) / span
        expected = (w.travel - d0) / span
        # max(|expected|, |c|), in the builtin's order of comparison.
        a_exp, a_c = abs(expected), abs(c)
        tol = lim.speed_tolerance + lim.speed_tolerance_rel * (a_c if a_c > a_exp else a_exp)
        ratio = abs(measured - expected) / tol  # WheelResidual.ratio
        if ratio > self.peak_ratio:
            self.peak_ratio = ratio
        numbers = (name, c, expected, measured, tol)
        if ratio <= 1.0:
            if w.off != 0.0 or w.off_since is not None:
                off = w.off - dt
                w.off = off if off > 0.0 else 0.0  # max(0.0, off)
                if w.off == 0.0:
                    w.off_since = None
            return numbers, verdict
        if w.off_since is None:
            w.off_since = st.stamp - dt
        w.off += dt
        self.peak_off_share = max(self.peak_off_share, w.off / lim.fault_time)
        if w.off >= lim.fault_time - _EPS and verdict is None:
            verdict = Implausible(_wheel_reason(WheelResidual(*numbers), w.off,
                                                st.stamp - w.off_since), name)
        return numbers, verdict

    @property
    def last(self) -> tuple[WheelResidual, WheelResidual] | None:
        """Both wheels' residuals at the last checked feedback, ``None`` before one."""
        if self._last is None:
            return None
        left, right = self._last
        return WheelResidual(*left), WheelResidual(*right)

    # ------------------------------------------------------------------ sonars

    def check_sonars(self, accepted: int, rejected: int, t: float) -> Implausible | None:
        """Count one correction's readings; a fault when the window rejects nearly all.

        Parameters
        ----------
        accepted, rejected
            Readings the EKF fused and readings its gate rejected, since the last call.
        t
            Time [s].
        """
        if accepted < 0 or rejected < 0:
            raise ValueError(f"reading counts must be >= 0, got {accepted}, {rejected}")
        lim = self.limits
        q = self._sonar
        if accepted or rejected:
            q.append((t, accepted, rejected))
            self._sonar_sums[0] += accepted
            self._sonar_sums[1] += rejected
        while q and t - q[0][0] > lim.sonar_window + _EPS:
            _, a, r = q.popleft()
            self._sonar_sums[0] -= a
            self._sonar_sums[1] -= r
        acc, rej = self._sonar_sums
        n = acc + rej
        if n < lim.sonar_min_readings:
            return None
        share = rej / n
        self.peak_reject_share = max(self.peak_reject_share, share)
        if share > lim.sonar_reject_share:
            return Implausible(
                f"the estimate disagrees with the sonars: {rej} of the {n} readings of "
                f"the last {lim.sonar_window:g} s that should see a wall failed the EKF's "
                f"gate (more than {100 * lim.sonar_reject_share:g} %): the odometry has "
                "carried the estimate away (wheel slip, a stuck encoder)"
            )
        return None


def _wheel_reason(r: WheelResidual, off: float, span: float) -> str:
    slower = abs(r.measured) < abs(r.expected) or r.measured * r.expected < 0.0
    head = (f"{r.wheel} wheel does not follow its setpoint" if slower
            else f"{r.wheel} wheel turns faster than commanded")
    cause = ("a stuck encoder, a jammed wheel or a controller that does not follow" if slower
             else "the wheel slips, or its encoder over-counts")
    within = "" if span - off < 0.005 else f" within {span:.2f} s"
    return (f"{head}: commanded {r.commanded:.2f} m/s, expected {r.expected:.2f} "
            f"+- {r.tolerance:.2f} m/s, the encoder measures {r.measured:.2f} m/s; off for "
            f"{off:.2f} s{within} ({cause})")
