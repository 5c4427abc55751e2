"""Drive plausibility: wheels against their setpoints, the estimate against the sonars."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import DriveFeedback, WheelSetpoint, WheelState
from tests.budget import examples
from yamabico.plausibility import DrivePlausibility, PlausibilityLimits

DT = 0.01
LIMITS = PlausibilityLimits()


class Wheels:
    """Two wheels that follow their setpoints with a lag (tau) and an encoder resolution."""

    def __init__(self, tau: float = 0.03, resolution: float = 1e-4) -> None:
        self.tau = tau
        self.res = resolution
        self.speed = [0.0, 0.0]
        self.pos = [0.0, 0.0]
        self.t = 0.0
        self.spin = [1.0, 1.0]  # encoder counts per unit of driven travel
        self.stuck = [False, False]
        self.jammed = [False, False]

    def step(self, cmd: WheelSetpoint, dt: float = DT) -> DriveFeedback:
        states = []
        for i, c in enumerate((cmd.left, cmd.right)):
            if self.jammed[i]:
                self.speed[i] = 0.0
            else:
                self.speed[i] = c + (self.speed[i] - c) * math.exp(-dt / self.tau)
            if not self.stuck[i]:
                self.pos[i] += self.speed[i] * self.spin[i] * dt
            q = round(self.pos[i] / self.res) * self.res
            v = 0.0 if self.stuck[i] else self.speed[i] * self.spin[i]
            states.append(WheelState(q, v, self.t + dt))
        self.t += dt
        return DriveFeedback(states[0], states[1])


def profile(t: float, v: float) -> WheelSetpoint:
    """Accelerate at 1 m/s^2 to v, cruise with a turn, brake: what the limiter lets out."""
    base = min(t * 1.0, v, max(0.0, (6.0 - t) * 1.0))
    turn = 0.1 * math.sin(t)
    return WheelSetpoint(base - turn, base + turn)


def drive(mon: DrivePlausibility, wheels: Wheels, seconds: float, v: float,
          t0: float = 0.0) -> tuple[float, str | None]:
    """Run the profile; the time of the first verdict and its reason (None: none)."""
    last: WheelSetpoint | None = None
    t = t0
    while t < t0 + seconds:
        cmd = profile(t, v)
        fb = wheels.step(last if last is not None else WheelSetpoint(0.0, 0.0))
        verdict = mon.check_wheels(last, fb)
        if verdict is not None:
            return t, verdict.reason
        last = cmd
        t += DT
    return math.inf, None


@settings(max_examples=examples(30))
@given(v=st.floats(0.05, 1.2), tau=st.floats(0.0, 0.06),
       resolution=st.sampled_from([2.5e-5, 1e-4, 2.5e-4]))
def test_healthy_wheels_never_trip(v: float, tau: float, resolution: float) -> None:
    mon = DrivePlausibility()
    _t, reason = drive(mon, Wheels(max(tau, 1e-6), resolution), 6.5, v)
    assert reason is None, reason
    assert mon.peak_off_share < 1.0


@pytest.mark.parametrize("fault", ["stuck", "jammed"])
def test_a_wheel_that_does_not_follow_trips_within_the_fault_time(fault: str) -> None:
    mon = DrivePlausibility()
    wheels = Wheels()
    assert drive(mon, wheels, 2.0, 0.4)[1] is None  # cruising at 0.4 m/s
    getattr(wheels, fault)[0] = True
    t, reason = drive(mon, wheels, 2.0, 0.4, t0=2.0)
    assert reason is not None and reason.startswith("left wheel does not follow")
    # Off from the first interval on: the verdict at fault_time, plus one averaging span.
    assert t - 2.0 <= LIMITS.fault_time + LIMITS.speed_window + 2 * DT


@pytest.mark.parametrize(("ratio", "caught"), [(0.5, True), (0.1, False)])
def test_slip_beyond_the_threshold_trips(ratio: float, caught: bool) -> None:
    mon = DrivePlausibility()
    wheels = Wheels()
    drive(mon, wheels, 2.0, 0.4)
    wheels.spin[1] = 1.0 / (1.0 - ratio)
    t, reason = drive(mon, wheels, 1.0, 0.4, t0=2.0)
    if caught:
        assert reason is not None and reason.startswith("right wheel turns faster")
        assert t - 2.0 <= 0.5
    else:
        assert reason is None
        # 10 % slip at 0.4 m/s is a residual of 0.044 m/s against a tolerance of 0.13.
        assert mon.peak_ratio < 0.5


def test_brief_dips_under_the_tolerance_do_not_reset_the_count() -> None:
    # A wheel that is off, then on for one interval, then off again: the count goes up by
    # two intervals for every one it goes down, so it still reaches the fault time.
    lim = PlausibilityLimits(speed_tolerance=0.05, speed_tolerance_rel=0.0, speed_window=DT)
    mon = DrivePlausibility(lim)
    pos = 0.0
    t = 0.0
    mon.check_wheels(None, DriveFeedback(WheelState(0.0, 0.0, 0.0), WheelState(0.0, 0.0, 0.0)))
    verdict = None
    k = 0
    while verdict is None and t < 2.0:
        k += 1
        t = k * DT
        speed = 0.0 if k % 3 == 0 else 0.2  # commanded 0: off twice, on once
        pos += speed * DT
        fb = DriveFeedback(WheelState(pos, speed, t), WheelState(0.0, 0.0, t))
        verdict = mon.check_wheels(WheelSetpoint(0.0, 0.0), fb)
    assert verdict is not None and "off for 0.20 s within" in verdict.reason
    # After 3j intervals the count is j intervals; at 3j + 2 it is j + 2: 20 at k = 56.
    assert t == pytest.approx(0.56)


def test_stale_feedback_is_not_checked_and_reset_forgets() -> None:
    mon = DrivePlausibility()
    fb = DriveFeedback(WheelState(0.0, 0.0, 1.0), WheelState(0.0, 0.0, 1.0))
    for _ in range(100):  # commanded 1 m/s, the same stamps: nothing to compare
        assert mon.check_wheels(WheelSetpoint(1.0, 1.0), fb) is None
    assert mon.peak_ratio == 0.0
    mon.reset()
    # After a reset the first feedback only starts the model, whatever it says.
    moving = DriveFeedback(WheelState(5.0, 1.0, 2.0), WheelState(5.0, 1.0, 2.0))
    assert mon.check_wheels(None, moving) is None


def test_sonar_check_needs_enough_readings_and_a_large_share() -> None:
    lim = PlausibilityLimits(sonar_window=2.0, sonar_reject_share=0.9, sonar_min_readings=20)
    mon = DrivePlausibility(lim)
    t = 0.0
    for _ in range(50):  # healthy: one in five rejected
        t += 0.1
        assert mon.check_sonars(4, 1, t) is None
    assert mon.peak_reject_share == pytest.approx(0.2)
    for _ in range(3):  # few readings, all rejected: not enough to decide on
        t += 0.1
        assert mon.check_sonars(0, 5, t) is None
    verdict = None
    while verdict is None:  # the old healthy ones leave the window, the rejections stay
        t += 0.1
        verdict = mon.check_sonars(0, 3, t)
    assert "the estimate disagrees with the sonars" in verdict.reason
    assert t < 10.0
    with pytest.raises(ValueError, match="counts"):
        mon.check_sonars(-1, 0, t)


@pytest.mark.parametrize("bad", [
    {"speed_tolerance": 0.0}, {"speed_tolerance_rel": -0.1}, {"fault_time": math.nan},
    {"response_time": -1.0}, {"speed_window": 0.0}, {"sonar_reject_share": 0.0},
    {"sonar_reject_share": 1.5}, {"sonar_min_readings": 0.0},
])
def test_limits_are_checked(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        PlausibilityLimits(**bad)
