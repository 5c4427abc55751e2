"""The settle phase at a stop: turn on the spot, nudge along the heading (pure core).

The closed-loop tests drive an ideal differential-drive robot (wheel speeds as commanded)
through the real wheel-velocity limiter at 100 Hz, without an event loop.
"""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import WheelSetpoint
from planner.config import RobotConfig
from planner.curves import ArcSpec, LineSpec, PieceSpec
from planner.curves import Path as PlanPath
from planner.geometry import Pose, wrap_angle
from tests.budget import examples
from yamabico.estimation import arc_step
from yamabico.limiter import WheelLimiter
from yamabico.tracking import (
    SettleController,
    SettleStatus,
    SettleStep,
    Twist,
    tracking_error,
)
from yamabico.trajectory import SpeedProfileLimits, Trajectory

CONFIG = RobotConfig()
W = CONFIG.robot.half_tread
DT = 0.01
TIMEOUT = 3.0


def limiter() -> WheelLimiter:
    return WheelLimiter.from_config(CONFIG)


def settle(
    ctrl: SettleController, target: Pose, start: Pose, timeout: float = TIMEOUT
) -> tuple[SettleStep, Pose, list[Pose], list[WheelSetpoint], float]:
    """Run a settle phase to its end on ideal wheels; (last step, pose, poses, setpoints, t)."""
    lim = limiter()
    pose = start
    poses = [pose]
    sps: list[WheelSetpoint] = []
    last = WheelSetpoint(0.0, 0.0)
    t = 0.0
    while True:
        step = ctrl.step(target, pose, elapsed=t, timeout=timeout,
                         wheels=max(abs(last.left), abs(last.right)))
        last = lim.limit(step.twist, DT)
        sps.append(last)
        if step.status is not SettleStatus.SETTLING:
            return step, pose, poses, sps, t
        dl, dr = last.left * DT, last.right * DT
        pose = arc_step(pose, 0.5 * (dl + dr), (dr - dl) / (2.0 * W))
        poses.append(pose)
        t += DT
        assert t < 10 * timeout, "the phase must end by its cap"


def offset(target: Pose, dx: float, dy: float, dtheta: float) -> Pose:
    """A pose (dx, dy) [m] from ``target`` in its frame, heading off by ``dtheta`` [rad]."""
    c, s = math.cos(target.theta), math.sin(target.theta)
    return Pose(target.x + c * dx - s * dy, target.y + s * dx + c * dy,
                wrap_angle(target.theta + dtheta))


# ----------------------------------------------------------------------------- one step


@pytest.mark.parametrize(
    "kw", [{"k_theta": 0.0}, {"k_x": -1.0}, {"omega_max": math.inf}, {"v_max": math.nan},
           {"heading_tol": 0.0}, {"along_tol": -0.001}, {"still_speed": 0.0}],
)
def test_bad_parameters_are_refused(kw: dict[str, float]) -> None:
    name = next(iter(kw))
    with pytest.raises(ValueError, match=name):
        SettleController(**kw)


def test_command_turns_towards_the_heading_and_nudges_along_it() -> None:
    ctrl = SettleController()
    target = Pose(1.0, 2.0, 0.5)
    # Heading 0.1 rad short of the target's, target 1 cm ahead: turn left, move forward.
    cmd = ctrl.command(target, offset(target, -0.01, 0.0, -0.1))
    assert cmd.omega == pytest.approx(ctrl.k_theta * 0.1)
    assert cmd.v > 0.0
    # Past the target and turned too far left: back up, turn right.
    cmd = ctrl.command(target, offset(target, 0.01, 0.0, 0.1))
    assert cmd.v < 0.0 and cmd.omega < 0.0
    # A purely lateral offset is not the controller's to remove: no nudge.
    cmd = ctrl.command(target, offset(target, 0.0, 0.02, 0.0))
    assert cmd.v == pytest.approx(0.0, abs=1e-12) and cmd.omega == 0.0


@settings(max_examples=examples(60))
@given(
    dx=st.floats(-1.0, 1.0), dy=st.floats(-1.0, 1.0), dth=st.floats(-math.pi, math.pi),
    th=st.floats(-math.pi, math.pi),
)
def test_command_is_bounded(dx: float, dy: float, dth: float, th: float) -> None:
    ctrl = SettleController()
    target = Pose(0.0, 0.0, th)
    cmd = ctrl.command(target, offset(target, dx, dy, dth))
    assert abs(cmd.v) <= ctrl.v_max and abs(cmd.omega) <= ctrl.omega_max


def test_within_tolerance_it_brakes_then_reports_settled() -> None:
    ctrl = SettleController()
    target = Pose(0.0, 0.0, 0.0)
    near = offset(target, 0.001, 0.01, math.radians(0.1))  # lateral 1 cm is allowed
    moving = ctrl.step(target, near, elapsed=0.5, timeout=TIMEOUT, wheels=0.02)
    assert moving.status is SettleStatus.SETTLING and moving.twist == Twist(0.0, 0.0)
    still = ctrl.step(target, near, elapsed=0.5, timeout=TIMEOUT, wheels=0.0)
    assert still.status is SettleStatus.SETTLED and still.twist == Twist(0.0, 0.0)
    assert still.error == tracking_error(target, near)


def test_the_cap_ends_the_phase() -> None:
    ctrl = SettleController()
    target = Pose(0.0, 0.0, 0.0)
    far = offset(target, 0.0, 0.0, 0.3)
    before = ctrl.step(target, far, elapsed=TIMEOUT - 0.01, timeout=TIMEOUT, wheels=0.05)
    assert before.status is SettleStatus.SETTLING and before.twist.omega < 0.0
    after = ctrl.step(target, far, elapsed=TIMEOUT, timeout=TIMEOUT, wheels=0.05)
    assert after.status is SettleStatus.TIMED_OUT and after.twist == Twist(0.0, 0.0)


# ----------------------------------------------------------------------------- closed loop


@settings(max_examples=examples(40))
@given(
    dx=st.floats(-0.03, 0.03), dy=st.floats(-0.02, 0.02),
    dth=st.floats(math.radians(-30.0), math.radians(30.0)),
    th=st.floats(-math.pi, math.pi),
)
def test_closed_loop_settles_without_moving_away(
    dx: float, dy: float, dth: float, th: float
) -> None:
    ctrl = SettleController()
    target = Pose(2.0, 1.0, th)
    start = offset(target, dx, dy, dth)
    step, pose, poses, sps, t = settle(ctrl, target, start)
    assert step.status is SettleStatus.SETTLED, (step, t)
    e = tracking_error(target, pose)
    assert abs(e.theta) <= ctrl.heading_tol and abs(e.x) <= ctrl.along_tol
    assert max(abs(sps[-1].left), abs(sps[-1].right)) < ctrl.still_speed
    # Neither the turn nor the nudge takes the robot further from the target.
    d = [math.hypot(p.x - target.x, p.y - target.y) for p in poses]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(d))
    # The lateral offset in the target's frame stays (nothing here is meant to remove
    # it), to within what nudging along a heading still off by up to |dth| moves sideways.
    assert abs(tracking_error(pose, target).y) == pytest.approx(
        abs(dy), abs=math.hypot(dx, dy) * math.sin(abs(dth)) + 1e-3)
    # Through the limiter: wheel speeds and accelerations within the limits.
    a_max = CONFIG.limits_section.a_wheel_max
    prev = WheelSetpoint(0.0, 0.0)
    for sp in sps:
        assert max(abs(sp.left - prev.left), abs(sp.right - prev.right)) <= a_max * DT + 1e-12
        prev = sp


def test_a_large_heading_error_is_removed_within_the_cap() -> None:
    ctrl = SettleController()
    target = Pose(0.0, 0.0, 1.0)
    # 12 deg, as a short last piece has been seen to leave it.
    step, pose, poses, _, t = settle(ctrl, target, offset(target, 0.001, 0.0005,
                                                          math.radians(12.0)))
    assert step.status is SettleStatus.SETTLED and t < TIMEOUT
    assert abs(wrap_angle(pose.theta - target.theta)) <= ctrl.heading_tol
    # It turned on the spot: the centre hardly moved.
    assert max(math.hypot(p.x - poses[0].x, p.y - poses[0].y) for p in poses) < 0.002


def test_a_cap_too_short_times_out_honestly() -> None:
    ctrl = SettleController()
    target = Pose(0.0, 0.0, 0.0)
    step, pose, _, _, t = settle(ctrl, target, offset(target, 0.0, 0.0, 0.5), timeout=0.2)
    assert step.status is SettleStatus.TIMED_OUT
    assert t == pytest.approx(0.2, abs=DT + 1e-9)
    assert abs(step.error.theta) > ctrl.heading_tol
    assert step.error == tracking_error(target, pose)


# ----------------------------------------------------------------------------- the stops


def profile() -> SpeedProfileLimits:
    return SpeedProfileLimits.from_config(CONFIG)


def test_stop_times_are_the_piece_boundaries() -> None:
    path = PlanPath.from_segments(
        Pose(0.0, 0.0, 0.0),
        PieceSpec(-1, (ArcSpec(0.3, -2.0),)),
        PieceSpec(1, (LineSpec(1.0), ArcSpec(0.5, 1.0)), smooth=True),
        PieceSpec(1, (ArcSpec(0.2, 2.0),)),
    )
    tr = Trajectory.from_path(path, profile())
    stops = tr.stop_times
    assert len(stops) == 2 and 0.0 < stops[0] < stops[1] < tr.duration
    lengths = [p.length for p in path.pieces]
    for k, ts in enumerate(stops):
        ref = tr.at(ts)
        # At rest, at the start of the next piece.
        assert ref.v == 0.0 and ref.piece == k + 1
        assert ref.s == pytest.approx(sum(lengths[: k + 1]), abs=1e-9)
    # A single piece has none (its curvature jump at the arc is a stop inside the piece).
    one = Trajectory.from_path(PlanPath.from_segments(
        Pose(0.0, 0.0, 0.0), PieceSpec(1, (LineSpec(1.0), ArcSpec(0.5, 1.0)))), profile())
    assert one.stop_times == ()


@pytest.mark.parametrize("length", [0.0026, 0.011, 1e-5])
def test_a_millimetre_piece_between_stops_can_be_driven(length: float) -> None:
    # An end portion's reversing arc of 2.65 mm once made the profile zero over its only
    # grid interval ("speed profile is zero over an interval of positive length").
    path = PlanPath.from_segments(
        Pose(1.0, 1.0, 3.0),
        PieceSpec(-1, (ArcSpec(length, 2.0),)),
        PieceSpec(1, (LineSpec(1.0),), smooth=True),
    )
    tr = Trajectory.from_path(path, profile())
    assert tr.length == pytest.approx(path.length)
    assert len(tr.stop_times) == 1 and 0.0 < tr.stop_times[0] < tr.duration
    first = [r for r in tr.samples(1e-3) if r.piece == 0]
    assert max(abs(r.v) for r in first) > 0.0
    assert all(r.v <= 0.0 for r in first)
