"""Wheel-velocity limiter that keeps the commanded curvature (thesis 8.1, 8.2).

A command ``(v, omega)`` asks for the wheel speeds

    v_l = v - W omega = (1 - W kappa) v,    v_r = v + W omega = (1 + W kappa) v

(``kappa = omega / v``), i.e. the point ``d = (v_l, v_r)``. The wheels may go no faster
than ``v_wheel_max`` and change by at most ``a_wheel_max dt`` per cycle from the previous
output ``p``, so the reachable set is the rectangle

    F = {q : |q_k| <= v_wheel_max, |q_k - p_k| <= a_wheel_max dt, k = l, r}.

The curvature of a wheel pair is fixed by the ratio ``v_l : v_r``, so the output is chosen
on the ray ``{lam d : lam >= 0}``, which keeps the commanded curvature and direction:

1. If the ray meets ``F`` (``lam`` in ``[lam_lo, lam_hi]``), the output is ``lam d`` with
   ``lam = clip(1, lam_lo, lam_hi)``: the command itself when it is reachable, otherwise
   both wheels scaled together (``lam < 1``: slower, under a speed or acceleration limit;
   ``lam > 1``: the robot cannot brake down to the command in one cycle).
2. If it does not (the curvature asked for differs too much from the current one to be
   reached in one cycle), the output is the point of ``F`` nearest to the ray (ties: the
   nearest to ``d``); the curvature then converges over the following cycles.
3. A zero command (``d = 0``) has no curvature: the robot brakes along its *current* ratio,
   so it stays on the arc it is on.

ros2_control's diff_drive_controller limits ``v`` and ``omega`` separately, which changes
the curvature when a limit binds; here both wheels are always scaled together. The limiter
is for normal driving: an emergency stop commands zero directly and then calls
:meth:`WheelLimiter.reset`.
"""

from __future__ import annotations

import math

from hal.types import WheelSetpoint
from planner.config import RobotConfig
from yamabico.tracking import Twist

#: Relative slack of the feasibility tests against rounding [-].
_SLACK = 1e-12


def _ray_interval(
    d: tuple[float, float], lo: tuple[float, float], hi: tuple[float, float]
) -> tuple[float, float] | None:
    """``[lam_lo, lam_hi]`` with ``lam >= 0`` and ``lo <= lam d <= hi``, or ``None``."""
    lam_lo, lam_hi = 0.0, math.inf
    for k in (0, 1):
        dk, lk, hk = d[k], lo[k], hi[k]
        if dk == 0.0:
            if not lk <= 0.0 <= hk:
                return None
            continue
        a, b = lk / dk, hk / dk
        if a > b:
            a, b = b, a
        if a > lam_lo:
            lam_lo = a
        if b < lam_hi:
            lam_hi = b
    if lam_lo > lam_hi:
        # Rounding can make a single-point intersection look empty.
        if lam_lo - lam_hi <= _SLACK * max(1.0, lam_lo):
            return lam_hi, lam_hi
        return None
    return lam_lo, lam_hi


def _nearest_to_ray(
    d: tuple[float, float], lo: tuple[float, float], hi: tuple[float, float]
) -> tuple[float, float]:
    """The point of the box ``[lo, hi]`` nearest to the ray ``{lam d : lam >= 0}``.

    The box and the ray do not meet, so the nearest pair has a box corner or the ray's
    origin in it (a box edge parallel to the ray can be slid to its corner); ties go to
    the candidate nearest to ``d``.
    """
    dd = d[0] * d[0] + d[1] * d[1]
    candidates = [
        (lo[0], lo[1]), (lo[0], hi[1]), (hi[0], lo[1]), (hi[0], hi[1]),
        (min(max(0.0, lo[0]), hi[0]), min(max(0.0, lo[1]), hi[1])),
    ]
    best: tuple[float, float] | None = None
    best_key = (math.inf, math.inf)
    for q in candidates:
        lam = max(0.0, (q[0] * d[0] + q[1] * d[1]) / dd)
        dist = math.hypot(q[0] - lam * d[0], q[1] - lam * d[1])
        key = (dist, math.hypot(q[0] - d[0], q[1] - d[1]))
        # A relative tolerance makes equal distances compare as ties.
        if best is None or key[0] < best_key[0] - 1e-12 * (1.0 + best_key[0]) or (
            abs(key[0] - best_key[0]) <= 1e-12 * (1.0 + best_key[0]) and key[1] < best_key[1]
        ):
            best, best_key = q, key
    assert best is not None
    return best


def _box(
    p: tuple[float, float], step: float, vmax: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Reachable wheel speeds ``(lo, hi)`` [m/s] from ``p`` in one cycle.

    An output of this limiter is within ``vmax``, so the box is not empty; a state given
    to :meth:`WheelLimiter.reset` beyond ``vmax`` is brought back at the largest
    deceleration (the acceleration bound wins over the speed bound).
    """
    lo_l, hi_l = _wheel_box(p[0], step, vmax)
    lo_r, hi_r = _wheel_box(p[1], step, vmax)
    return (lo_l, lo_r), (hi_l, hi_r)


def _wheel_box(pk: float, step: float, vmax: float) -> tuple[float, float]:
    """One wheel's interval of :func:`_box` [m/s]."""
    a, b = pk - step, pk + step
    # max(-vmax, a) and min(vmax, b), in the builtins' order of comparison.
    if not a > -vmax:
        a = -vmax
    if not b < vmax:
        b = vmax
    if a > b:
        a = b = pk - step if pk > 0.0 else pk + step
    return a, b


class WheelLimiter:
    """Wheel speed and acceleration limits that keep the commanded curvature.

    Parameters
    ----------
    half_tread
        W, half the distance between the wheels [m].
    v_wheel_max
        Largest wheel speed [m/s].
    a_wheel_max
        Largest wheel acceleration [m/s^2].

    The previous output is the state (zero after construction and :meth:`reset`).
    """

    def __init__(self, half_tread: float, v_wheel_max: float, a_wheel_max: float) -> None:
        for name, value in (
            ("half_tread", half_tread), ("v_wheel_max", v_wheel_max), ("a_wheel_max", a_wheel_max)
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        self.half_tread = float(half_tread)
        self.v_wheel_max = float(v_wheel_max)
        self.a_wheel_max = float(a_wheel_max)
        self._last = WheelSetpoint(0.0, 0.0)

    @classmethod
    def from_config(cls, cfg: RobotConfig) -> WheelLimiter:
        """The limiter of ``[robot] half_tread`` and ``[limits] v_wheel_max, a_wheel_max``."""
        return cls(cfg.robot.half_tread, cfg.limits_section.v_wheel_max,
                   cfg.limits_section.a_wheel_max)

    @property
    def last(self) -> WheelSetpoint:
        """The previous output [m/s]."""
        return self._last

    def reset(self, state: WheelSetpoint | None = None) -> None:
        """Forget the previous output; start from ``state`` (default: at rest) [m/s]."""
        if state is None:
            state = WheelSetpoint(0.0, 0.0)
        if not (math.isfinite(state.left) and math.isfinite(state.right)):
            raise ValueError(f"reset state must be finite, got {state!r}")
        self._last = state

    def wheel_speeds(self, cmd: Twist) -> WheelSetpoint:
        """Unlimited wheel speeds of a command by 8.1/8.2: ``v -+ W omega`` [m/s]."""
        return WheelSetpoint(
            cmd.v - self.half_tread * cmd.omega, cmd.v + self.half_tread * cmd.omega
        )

    def limit(self, cmd: Twist, dt: float) -> WheelSetpoint:
        """The wheel setpoints for one cycle of length ``dt`` [s] (module docstring).

        Raises
        ------
        ValueError
            If ``dt`` is not positive or the command is not finite.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        if not (math.isfinite(cmd.v) and math.isfinite(cmd.omega)):
            raise ValueError(f"command must be finite, got {cmd!r}")
        w = self.half_tread
        d = (cmd.v - w * cmd.omega, cmd.v + w * cmd.omega)  # wheel_speeds(cmd)
        last = self._last
        p = (last.left, last.right)
        step = self.a_wheel_max * dt
        vmax = self.v_wheel_max
        # _box(p, step, vmax), written out: this runs every cycle.
        lo_l, hi_l = _wheel_box(p[0], step, vmax)
        lo_r, hi_r = _wheel_box(p[1], step, vmax)
        lo, hi = (lo_l, lo_r), (hi_l, hi_r)
        if d == (0.0, 0.0):
            if p == (0.0, 0.0):
                out = (0.0, 0.0)
            else:
                # Brake along the current wheel ratio (no curvature is asked for).
                lam = max(0.0, 1.0 - step / max(abs(p[0]), abs(p[1])))
                out = (lam * p[0], lam * p[1])
        else:
            span = _ray_interval(d, lo, hi)
            if span is not None:
                lam = min(max(1.0, span[0]), span[1])
                out = (lam * d[0], lam * d[1])
            else:
                out = _nearest_to_ray(d, lo, hi)
        # Rounding of lam * d must not step outside the box: min(max(out, lo), hi) per
        # wheel, in the builtins' order of comparison.
        q_l, q_r = out
        if lo_l > q_l:
            q_l = lo_l
        if hi_l < q_l:
            q_l = hi_l
        if lo_r > q_r:
            q_r = lo_r
        if hi_r < q_r:
            q_r = hi_r
        self._last = WheelSetpoint(q_l, q_r)
        return self._last

    def twist(self, setpoint: WheelSetpoint) -> Twist:
        """The robot velocity of wheel setpoints (inverse of 8.1/8.2)."""
        return Twist(
            0.5 * (setpoint.left + setpoint.right),
            (setpoint.right - setpoint.left) / (2.0 * self.half_tread),
        )


__all__ = ["WheelLimiter"]
