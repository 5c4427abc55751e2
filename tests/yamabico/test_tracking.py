"""Kanayama's tracking law: feedforward, convergence forwards and backwards, closed loop."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import RobotConfig
from planner.curves import CubicSpiral, LineSpec, Path, PieceSpec, SpiralSpec
from planner.geometry import Pose, wrap_angle
from tests.budget import examples
from yamabico.config import DaemonConfig
from yamabico.core import (
    KanayamaTracker,
    RefPoint,
    SpeedProfileLimits,
    Trajectory,
    Twist,
    WheelLimiter,
    tracking_error,
)


def unicycle(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """Exact motion under constant (v, omega) for dt: an arc (or a line).

    The chord form (length ``v dt sinc(omega dt / 2)`` at the mean heading) stays accurate
    for tiny omega, where ``r (sin(th1) - sin(th))`` with ``r = v / omega`` would lose
    everything to cancellation (an error of 1e-5 m at omega = 1e-12 rad/s).
    """
    th = pose.theta
    half = 0.5 * omega * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0)
    mid = th + half
    return Pose(pose.x + chord * math.cos(mid), pose.y + chord * math.sin(mid),
                wrap_angle(th + omega * dt))


def constant_ref(start: Pose, v: float, kappa: float, t: float) -> RefPoint:
    """The reference driving from ``start`` at constant signed v and curvature."""
    p = unicycle(start, v, v * kappa, t)
    return RefPoint(
        t=t, s=abs(v) * t, x=p.x, y=p.y, theta=p.theta, v=v, omega=v * kappa, kappa=kappa,
        direction=1 if v >= 0 else -1, piece=0,
    )


def offset(pose: Pose, ex: float, ey: float, eth: float) -> Pose:
    """A pose whose error against ``pose`` (in its own frame) is about (ex, ey, eth)."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    return Pose(pose.x - c * ex + s * ey, pose.y - s * ex - c * ey, wrap_angle(pose.theta - eth))


def simulate(
    tracker: KanayamaTracker, v: float, kappa: float, start_err: tuple[float, float, float],
    duration: float, dt: float = 0.005,
) -> list[float]:
    """Distance-and-heading error norm over time while tracking a constant reference."""
    ref0 = Pose(1.0, -2.0, 0.4)
    pose = offset(ref0, *start_err)
    errors = []
    n = round(duration / dt)
    for k in range(n):
        ref = constant_ref(ref0, v, kappa, k * dt)
        e = tracking_error(ref, pose)
        errors.append(math.hypot(e.x, e.y) + abs(e.theta))
        cmd = tracker.command(ref, pose)
        pose = unicycle(pose, cmd.v, cmd.omega, dt)
    return errors


DEFAULT = KanayamaTracker.from_config(DaemonConfig())


def test_gains_come_from_the_config() -> None:
    c = DaemonConfig().control
    assert (DEFAULT.k_x, DEFAULT.k_y, DEFAULT.k_theta) == (c.k_x, c.k_y, c.k_theta)
    with pytest.raises(ValueError, match="k_y"):
        KanayamaTracker(1.0, 0.0, 1.0)


@pytest.mark.parametrize("v", [0.3, -0.2])
def test_on_the_reference_the_command_is_the_feedforward(v: float) -> None:
    ref = constant_ref(Pose(0.5, 0.5, 2.0), v, 1.5, 3.0)
    cmd = DEFAULT.command(ref, Pose(ref.x, ref.y, ref.theta))
    assert cmd.v == pytest.approx(v, abs=1e-12)
    assert cmd.omega == pytest.approx(v * 1.5, abs=1e-12)


def test_error_is_in_the_robot_frame() -> None:
    est = Pose(1.0, 1.0, math.pi / 2)  # facing +y
    ref = RefPoint(0, 0, 1.0, 1.5, math.pi / 2 + 0.1, 0.3, 0.0, 0.0, 1, 0)
    e = tracking_error(ref, est)
    assert (e.x, e.y, e.theta) == (pytest.approx(0.5), pytest.approx(0.0), pytest.approx(0.1))
    ref = RefPoint(0, 0, 1.2, 1.0, math.pi / 2, 0.3, 0.0, 0.0, 1, 0)  # on the robot's right
    assert tracking_error(ref, est).y == pytest.approx(-0.2)


@pytest.mark.parametrize("kappa", [0.0, 1.0, -2.0])
@pytest.mark.parametrize("v", [0.3, -0.2])
def test_converges_on_lines_and_circles_both_ways(v: float, kappa: float) -> None:
    errors = simulate(DEFAULT, v, kappa, (0.1, 0.15, 0.3), duration=15.0)
    assert errors[0] > 0.4
    assert errors[-1] < 1e-4


@settings(max_examples=examples(15))
@given(
    st.floats(0.2, 0.6),
    st.sampled_from([1.0, -1.0]),
    st.floats(-2.0, 2.0),
    st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-1.2, 1.2)),
    st.sampled_from([(10.0, 64.0, 16.0), (3.0, 25.0, 10.0), (5.0, 100.0, 12.0)]),
)
def test_converges_from_random_offsets(
    speed: float, sign: float, kappa: float, err: tuple[float, float, float],
    gains: tuple[float, float, float],
) -> None:
    errors = simulate(KanayamaTracker(*gains), sign * speed, kappa, err, duration=15.0)
    assert errors[-1] < 1e-3 * max(errors[0], 0.01)


def test_the_naive_law_backwards_is_unstable() -> None:
    """Why the heading term uses |v_r|: with v_r there the error grows backwards."""

    class Naive(KanayamaTracker):
        def command(self, ref: RefPoint, est: Pose) -> Twist:
            e = tracking_error(ref, est)
            return Twist(
                ref.v * math.cos(e.theta) + self.k_x * e.x,
                ref.omega + ref.v * (self.k_y * e.y + self.k_theta * math.sin(e.theta)),
            )

    naive = simulate(Naive(10.0, 64.0, 16.0), -0.2, 0.0, (0.0, 0.02, 0.0), duration=5.0)
    ours = simulate(DEFAULT, -0.2, 0.0, (0.0, 0.02, 0.0), duration=5.0)
    assert max(naive) > 10 * naive[0]
    assert ours[-1] < 0.1 * ours[0]


def test_closed_loop_follows_a_trajectory_through_the_limiter() -> None:
    """Trajectory -> tracker -> limiter -> unicycle, forward smooth turn then reversing."""
    cfg = RobotConfig()
    lim = SpeedProfileLimits.from_config(cfg)
    spiral = CubicSpiral.from_size(1.2, math.pi / 2)
    path = Path.from_segments(
        Pose(0.0, 0.0, 0.0),
        PieceSpec(1, (LineSpec(1.0), SpiralSpec(spiral), LineSpec(1.0)), smooth=True),
        PieceSpec(-1, (LineSpec(0.8),)),
    )
    traj = Trajectory.from_path(path, lim)
    limiter = WheelLimiter(
        cfg.robot.half_tread, cfg.limits_section.v_wheel_max, cfg.limits_section.a_wheel_max
    )
    dt = 0.01
    pose = offset(Pose(0.0, 0.0, 0.0), 0.0, 0.03, 0.05)
    prev = limiter.last
    worst_late = 0.0
    n = round((traj.duration + 2.0) / dt)
    for k in range(n):
        ref = traj.at(k * dt)
        sp = limiter.limit(DEFAULT.command(ref, pose), dt)
        for a, b in ((sp.left, prev.left), (sp.right, prev.right)):
            assert abs(a) <= cfg.limits_section.v_wheel_max * (1 + 1e-12)
            assert abs(a - b) <= cfg.limits_section.a_wheel_max * dt * (1 + 1e-9)
        prev = sp
        tw = limiter.twist(sp)
        pose = unicycle(pose, tw.v, tw.omega, dt)
        if k * dt > 3.0:
            e = tracking_error(ref, pose)
            worst_late = max(worst_late, math.hypot(e.x, e.y))
    end = path.end
    assert pose.distance_to(end) < 0.005
    assert abs(wrap_angle(pose.theta - end.theta)) < math.radians(1.0)
    assert worst_late < 0.01
