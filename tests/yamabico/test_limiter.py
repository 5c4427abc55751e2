"""Wheel-velocity limiter: limits never exceeded, curvature kept when it can be."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import WheelSetpoint
from planner.config import RobotConfig
from tests.budget import examples
from yamabico.core import Twist, WheelLimiter

W = 0.165


def cross(a: tuple[float, float], b: tuple[float, float]) -> float:
    return a[0] * b[1] - a[1] * b[0]


def ray_distance(q: tuple[float, float], d: tuple[float, float]) -> float:
    lam = max(0.0, (q[0] * d[0] + q[1] * d[1]) / (d[0] ** 2 + d[1] ** 2))
    return math.hypot(q[0] - lam * d[0], q[1] - lam * d[1])


def reachable(
    p: WheelSetpoint, q: tuple[float, float], vmax: float, step: float, margin: float
) -> bool:
    """q within the speed limit and one step of p, with ``margin`` to spare."""
    return all(
        abs(qk) <= vmax - margin and abs(qk - pk) <= step - margin
        for qk, pk in zip(q, (p.left, p.right), strict=True)
    )


def num(lo: float, hi: float) -> st.SearchStrategy[float]:
    # Commands on a 1 um/s grid: a control loop never asks for 1e-300 m/s.
    return st.floats(lo, hi).map(lambda x: round(x, 6))


commands = st.one_of(
    st.builds(Twist, num(-2.0, 2.0), num(-8.0, 8.0)),
    st.builds(Twist, st.just(0.0), num(-8.0, 8.0)),  # pure rotation
    st.just(Twist(0.0, 0.0)),
    # small changes of a steady command, as in a control loop
    st.builds(Twist, num(0.29, 0.31), num(0.59, 0.61)),
)


@settings(max_examples=examples(60))
@given(
    st.lists(st.tuples(commands, st.floats(0.005, 0.05)), min_size=1, max_size=40),
    st.floats(0.3, 2.0),
    st.floats(0.2, 3.0),
)
def test_limits_hold_and_curvature_is_kept_when_possible(
    steps: list[tuple[Twist, float]], vmax: float, amax: float
) -> None:
    lim = WheelLimiter(W, vmax, amax)
    for cmd, dt in steps:
        prev = lim.last
        out = lim.limit(cmd, dt)
        step = amax * dt
        o = (out.left, out.right)
        # Limits, always.
        assert abs(out.left) <= vmax * (1 + 1e-12) and abs(out.right) <= vmax * (1 + 1e-12)
        assert abs(out.left - prev.left) <= step * (1 + 1e-9)
        assert abs(out.right - prev.right) <= step * (1 + 1e-9)
        d = (cmd.v - W * cmd.omega, cmd.v + W * cmd.omega)
        dn = math.hypot(*d)
        if dn == 0.0:
            # No curvature asked for: brake along the current ratio.
            assert abs(cross(o, (prev.left, prev.right))) <= 1e-9
            assert math.hypot(*o) <= math.hypot(prev.left, prev.right) + 1e-12
            continue
        if reachable(prev, d, vmax, step, 1e-9):
            assert o == (pytest.approx(d[0], abs=1e-12), pytest.approx(d[1], abs=1e-12))
            continue
        # Scalings of the command reachable this cycle, found by a scan (not the
        # limiter's own interval arithmetic).
        lam_top = vmax / max(abs(d[0]), abs(d[1]))
        grid = np.linspace(0.0, lam_top, 4001)
        margin = 1e-9 * (1 + step)
        ok = np.ones_like(grid, dtype=bool)
        for dk, pk in zip(d, (prev.left, prev.right), strict=True):
            q = grid * dk
            ok &= (np.abs(q) <= vmax - margin) & (np.abs(q - pk) <= step - margin)
        feasible = grid[ok].tolist()
        parallel = abs(cross(o, d)) <= 1e-9 * dn * (1 + math.hypot(*o)) and (
            o[0] * d[0] + o[1] * d[1] >= -1e-12
        )
        if feasible:
            assert parallel, (prev, cmd, o)
            lam_out = (o[0] * d[0] + o[1] * d[1]) / (dn * dn)
            best = min(feasible, key=lambda lam: abs(lam - 1.0))
            # As close to the command as any reachable scaling (to the scan's resolution).
            assert abs(lam_out - 1.0) <= abs(best - 1.0) + 2 * (grid[1] - grid[0])
        else:
            # Curvature cannot be kept this cycle: the output is no farther from the
            # command's ray than the previous output (which was reachable too).
            assert ray_distance(o, d) <= ray_distance((prev.left, prev.right), d) + 1e-12


def test_a_speed_limit_scales_both_wheels_together() -> None:
    lim = WheelLimiter(W, v_wheel_max=1.0, a_wheel_max=100.0)
    cmd = Twist(1.2, 2.0)  # wheels 0.87 and 1.53 m/s: over the limit
    out = lim.limit(cmd, 0.1)
    assert max(abs(out.left), abs(out.right)) == pytest.approx(1.0)
    tw = lim.twist(out)
    assert tw.omega / tw.v == pytest.approx(cmd.omega / cmd.v, rel=1e-12)
    # Per-wheel clipping (what diff_drive_controller does, its issue #470) would not.
    clipped = (min(1.2 - W * 2.0, 1.0), min(1.2 + W * 2.0, 1.0))
    assert (clipped[1] - clipped[0]) / (2 * W) / (0.5 * sum(clipped)) != pytest.approx(2.0 / 1.2)


def test_an_acceleration_limit_ramps_both_wheels_in_ratio() -> None:
    lim = WheelLimiter(W, v_wheel_max=2.0, a_wheel_max=1.0)
    cmd = Twist(0.5, 1.0)
    want = (0.5 - W, 0.5 + W)
    dt = 0.01
    n = math.ceil(max(abs(want[0]), abs(want[1])) / (1.0 * dt))
    outs = [lim.limit(cmd, dt) for _ in range(n + 2)]
    for k, out in enumerate(outs[:n - 1], start=1):
        # The faster wheel gains exactly a dt each cycle, the other follows in ratio.
        assert out.right == pytest.approx(k * dt, abs=1e-12)
        assert out.left / out.right == pytest.approx(want[0] / want[1], rel=1e-12)
    assert (outs[-1].left, outs[-1].right) == (pytest.approx(want[0]), pytest.approx(want[1]))


def test_pure_rotation_is_handled() -> None:
    lim = WheelLimiter(W, v_wheel_max=1.0, a_wheel_max=0.5)
    cmd = Twist(0.0, 3.0)  # wheels -0.495 and +0.495 m/s
    for _ in range(200):
        out = lim.limit(cmd, 0.01)
        assert out.left == pytest.approx(-out.right, abs=1e-15)
    assert out.right == pytest.approx(W * 3.0)
    assert lim.twist(out).v == pytest.approx(0.0, abs=1e-15)
    assert lim.twist(out).omega == pytest.approx(3.0)


def test_zero_command_brakes_along_the_current_arc() -> None:
    lim = WheelLimiter(W, v_wheel_max=1.5, a_wheel_max=1.0)
    lim.reset(WheelSetpoint(0.2, 0.6))
    ratio = 0.2 / 0.6
    for _ in range(59):
        out = lim.limit(Twist(0.0, 0.0), 0.01)
        assert out.left == pytest.approx(ratio * out.right, abs=1e-12)
    assert lim.limit(Twist(0.0, 0.0), 0.01) == WheelSetpoint(0.0, 0.0)


def test_unreachable_curvature_is_reached_over_a_few_cycles() -> None:
    lim = WheelLimiter(W, v_wheel_max=1.5, a_wheel_max=1.0)
    lim.reset(WheelSetpoint(0.5, 0.5))  # straight at 0.5 m/s
    cmd = Twist(0.5, -2.0)  # a right turn: wheels 0.83 and 0.17 m/s
    d = (0.5 + 2 * W, 0.5 - 2 * W)
    hit = None
    for k in range(100):
        out = lim.limit(cmd, 0.01)
        if abs(cross((out.left, out.right), d)) < 1e-12:
            hit = k
            break
    assert hit is not None and hit > 0  # not reachable in the first cycle, reached later


def test_from_config() -> None:
    cfg = RobotConfig()
    lim = WheelLimiter.from_config(cfg)
    assert (lim.half_tread, lim.v_wheel_max, lim.a_wheel_max) == (
        cfg.robot.half_tread, cfg.limits_section.v_wheel_max, cfg.limits_section.a_wheel_max
    )


def test_reset_and_bad_arguments() -> None:
    lim = WheelLimiter(W, 1.0, 1.0)
    lim.limit(Twist(0.5, 0.0), 0.01)
    assert lim.last != WheelSetpoint(0.0, 0.0)
    lim.reset()
    assert lim.last == WheelSetpoint(0.0, 0.0)
    with pytest.raises(ValueError, match="dt"):
        lim.limit(Twist(0.1, 0.0), 0.0)
    with pytest.raises(ValueError, match="finite"):
        lim.limit(Twist(math.nan, 0.0), 0.01)
    with pytest.raises(ValueError, match="v_wheel_max"):
        WheelLimiter(W, -1.0, 1.0)
    # A state beyond the speed limit is brought back at the largest deceleration.
    lim.reset(WheelSetpoint(1.2, 1.2))
    out = lim.limit(Twist(1.2, 0.0), 0.01)
    assert (out.left, out.right) == (pytest.approx(1.19), pytest.approx(1.19))
