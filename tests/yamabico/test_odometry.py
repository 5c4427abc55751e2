"""Wheel odometry: exact PWS kinematics (8.1, 8.2), initialisation, stale feedback."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hal.types import DriveFeedback, WheelState
from planner.geometry import Pose, wrap_angle
from sim_hal.robot import SimConfig, SimRobot
from tests.budget import examples
from yamabico.estimation import Odometry, OdometryStep, arc_step

W = 0.165


def fb(left: float, right: float, t: float, t_right: float | None = None) -> DriveFeedback:
    """Feedback with wheel positions [m] and stamps [s] (velocities are not used)."""
    return DriveFeedback(
        WheelState(left, 0.0, t), WheelState(right, 0.0, t if t_right is None else t_right)
    )


def drive(odo: Odometry, v_l: float, v_r: float, times: list[float], p0: tuple[float, float]
          ) -> None:
    """Feed constant wheel speeds at the given feedback times (encoders start at ``p0``)."""
    for t in times:
        odo.update(fb(p0[0] + v_l * t, p0[1] + v_r * t, t))


def assert_pose(p: Pose, q: Pose, tol: float) -> None:
    assert p.x == pytest.approx(q.x, abs=tol)
    assert p.y == pytest.approx(q.y, abs=tol)
    assert abs(wrap_angle(p.theta - q.theta)) <= tol


times_st = st.lists(st.floats(0.001, 0.3), min_size=1, max_size=40).map(
    lambda dts: [sum(dts[: i + 1]) for i in range(len(dts))]
)


@settings(max_examples=examples(60))
@given(
    v=st.floats(-1.0, 1.0).filter(lambda x: abs(x) > 1e-3),
    theta=st.floats(-math.pi, math.pi),
    times=times_st,
    enc0=st.tuples(st.floats(-100.0, 100.0), st.floats(-100.0, 100.0)),
)
def test_equal_wheel_travel_is_a_straight_line(
    v: float, theta: float, times: list[float], enc0: tuple[float, float]
) -> None:
    start = Pose(1.0, -2.0, theta)
    odo = Odometry(W, start)
    drive(odo, v, v, [0.0, *times], enc0)
    t = times[-1]
    expected = Pose(1.0 + v * t * math.cos(theta), -2.0 + v * t * math.sin(theta), theta)
    assert_pose(odo.pose, expected, 1e-9)


@settings(max_examples=examples(80))
@given(
    v_l=st.floats(-1.0, 1.0),
    v_r=st.floats(-1.0, 1.0),
    theta=st.floats(-math.pi, math.pi),
    times=times_st,
)
def test_constant_wheel_speeds_follow_the_pws_circle_whatever_the_steps(
    v_l: float, v_r: float, theta: float, times: list[float]
) -> None:
    # 8.1 and 8.2: v = (v_r + v_l) / 2, omega = (v_r - v_l) / (2 W); closed-form circle.
    v = 0.5 * (v_r + v_l)
    omega = (v_r - v_l) / (2.0 * W)
    t = times[-1]
    assume(abs(omega) > 1e-6)  # the closed form divides by omega; straight has its own test
    odo = Odometry(W, Pose(0.5, 0.25, theta))
    drive(odo, v_l, v_r, [0.0, *times], (3.0, -7.0))
    r = v / omega
    cx, cy = 0.5 - r * math.sin(theta), 0.25 + r * math.cos(theta)
    th = theta + omega * t
    expected = Pose(cx + r * math.sin(th), cy - r * math.cos(th), th)
    assert_pose(odo.pose, expected, 1e-9 * max(1.0, abs(r)))


def test_turning_in_place_moves_nothing_but_the_heading() -> None:
    odo = Odometry(W, Pose(2.0, 3.0, 0.0))
    # The right wheel forward and the left one back by a quarter circle of radius W each.
    q = 0.5 * math.pi * W
    odo.update(fb(0.0, 0.0, 0.0))
    step = odo.update(fb(-q, q, 1.0))
    assert step.delta_s == pytest.approx(0.0, abs=1e-15)
    assert step.delta_theta == pytest.approx(0.5 * math.pi)
    assert_pose(odo.pose, Pose(2.0, 3.0, 0.5 * math.pi), 1e-12)


@settings(max_examples=examples(15))
@given(
    commands=st.lists(
        st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.integers(5, 60)),
        min_size=1,
        max_size=6,
    ),
    theta=st.floats(-math.pi, math.pi),
)
def test_odometry_reproduces_the_simulated_robot_with_ideal_encoders(
    commands: list[tuple[float, float, int]], theta: float
) -> None:
    # Real wheel dynamics (lag, acceleration clip): the speeds change inside each step, but
    # the arc of each step's exact wheel travels is what both the sim and odometry use.
    cfg = SimConfig(encoder_resolution=1e-12)
    start = Pose(0.0, 0.0, theta)
    robot = SimRobot(None, start, cfg)
    odo = Odometry(cfg.half_tread, start)
    odo.update(DriveFeedback(*robot.wheel_state()))
    for left, right, n in commands:
        robot.command(left, right)
        for _ in range(n):
            robot.step(0.01)
            odo.update(DriveFeedback(*robot.wheel_state()))
    assert_pose(odo.pose, robot.true_pose, 1e-8)


def test_first_feedback_initialises_without_moving() -> None:
    odo = Odometry(W, Pose(1.0, 1.0, 0.3))
    assert not odo.initialised
    step = odo.update(fb(12.5, -3.0, 7.0))
    assert odo.initialised
    assert (step.delta_s, step.delta_theta, step.dt) == (0.0, 0.0, 0.0)
    assert step.pose == Pose(1.0, 1.0, 0.3)
    step = odo.update(fb(12.6, -2.9, 7.1))
    assert step.delta_s == pytest.approx(0.1)
    assert step.delta_theta == pytest.approx(0.0, abs=1e-12)
    assert step.dt == pytest.approx(0.1)
    assert (step.d_left, step.d_right) == (pytest.approx(0.1), pytest.approx(0.1))


def test_stale_feedback_is_a_zero_step_and_loses_nothing() -> None:
    odo = Odometry(W)
    odo.update(fb(0.0, 0.0, 0.0))
    odo.update(fb(0.1, 0.1, 0.1))
    # The same stamps again (a frame that did not arrive): no motion, however the positions
    # read, and the baseline stays where it was.
    for _ in range(3):
        step = odo.update(fb(0.1, 0.1, 0.1))
        assert (step.delta_s, step.delta_theta, step.dt) == (0.0, 0.0, 0.0)
    # Only one wheel fresh: wait for the other, rather than read a turn into it.
    step = odo.update(fb(0.2, 0.1, 0.2, t_right=0.1))
    assert (step.delta_s, step.delta_theta) == (0.0, 0.0)
    step = odo.update(fb(0.3, 0.3, 0.3))
    assert step.delta_s == pytest.approx(0.2)
    assert step.dt == pytest.approx(0.2)
    assert_pose(odo.pose, Pose(0.3, 0.0, 0.0), 1e-12)


def test_backwards_travel_is_signed() -> None:
    odo = Odometry(W, Pose(0.0, 0.0, 0.5 * math.pi))
    odo.update(fb(1.0, 1.0, 0.0))
    step = odo.update(fb(0.6, 0.6, 1.0))
    assert step.delta_s == pytest.approx(-0.4)
    assert_pose(odo.pose, Pose(0.0, -0.4, 0.5 * math.pi), 1e-12)


def test_reset_keeps_the_encoder_baseline_and_rebase_drops_it() -> None:
    odo = Odometry(W)
    odo.update(fb(0.0, 0.0, 0.0))
    odo.update(fb(0.5, 0.5, 1.0))
    odo.reset(Pose(5.0, 5.0, 0.0))
    odo.update(fb(0.7, 0.7, 2.0))
    assert_pose(odo.pose, Pose(5.2, 5.0, 0.0), 1e-12)
    # A motor controller restarted and zeroed its encoders: without the rebase this would
    # be a 0.7 m jump backwards.
    odo.rebase()
    step = odo.update(fb(0.0, 0.0, 3.0))
    assert step.delta_s == 0.0
    odo.update(fb(0.1, 0.1, 4.0))
    assert_pose(odo.pose, Pose(5.3, 5.0, 0.0), 1e-12)


@settings(max_examples=examples(50))
@given(
    ds=st.floats(-2.0, 2.0),
    dth=st.floats(-3.0, 3.0),
    theta=st.floats(-math.pi, math.pi),
    split=st.floats(0.05, 0.95),
)
def test_arc_steps_compose(ds: float, dth: float, theta: float, split: float) -> None:
    # Two parts of one arc end where the whole arc ends (the integration is step-exact).
    p = Pose(0.3, -0.2, theta)
    whole = arc_step(p, ds, dth)
    parts = arc_step(arc_step(p, split * ds, split * dth), (1 - split) * ds, (1 - split) * dth)
    assert_pose(parts, whole, 1e-12)


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="half_tread"):
        Odometry(0.0)
    odo = Odometry(W)
    with pytest.raises(ValueError, match="finite"):
        odo.update(fb(math.nan, 0.0, 0.0))


def test_odometry_step_init_sets_exactly_its_fields_and_stays_frozen() -> None:
    pose = Pose(1.0, 2.0, 0.5)
    step = OdometryStep(pose, 0.1, 0.02, 0.01, 0.09, 0.11)
    assert vars(step) == {"pose": pose, "delta_s": 0.1, "delta_theta": 0.02, "dt": 0.01,
                          "d_left": 0.09, "d_right": 0.11}
    assert [f.name for f in dataclasses.fields(OdometryStep)] == list(vars(step))
    assert OdometryStep(pose, 0.0, 0.0, 0.0) == OdometryStep(pose, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        step.dt = 1.0  # type: ignore[misc]
