"""The pure control core: trajectory generator, tracking law, wheel limiter, config check.

Plain synchronous code (state and ``dt`` in, command out), unit-tested without an event
loop. The pieces live in :mod:`yamabico.trajectory`, :mod:`yamabico.tracking` and
:mod:`yamabico.limiter` and are re-exported here; this module adds the check that a
robot config's curvature bounds and speed limits agree (:func:`check_limits`).

One control cycle::

    ref = trajectory.at(t)
    cmd = tracker.command(ref, estimated_pose)
    setpoint = limiter.limit(cmd, measured_period)

Consistency of a config (thesis VIII.B)
---------------------------------------
The planner plans with ``kappa_max`` and ``kappa_dot_max``; the robot drives forward pieces
at ``v = v_cruise`` (:func:`~yamabico.trajectory.cruise_speed`: the configured value, else
:data:`~yamabico.trajectory.DEFAULT_V_CRUISE`) and backward pieces at ``v_reverse``. A
planned path can be driven at those speeds only when

- ``kappa_max <= f_max / (mass v^2)`` (8.4; when ``mass`` and ``f_max`` are given), at
  ``v_cruise`` and at ``v_reverse`` (the end portions' arcs reach kappa_max backwards);
- ``(1 + W kappa_max) v <= v_wheel_max`` at ``v_cruise`` and at ``v_reverse`` (8.2: the
  outer wheel on the tightest turn);
- ``W v_cruise^2 kappa_dot_max <= a_wheel_max`` (8.5: the wheel acceleration at the ends
  of the sharpest spiral; only the smooth, forward piece has spirals).

:func:`check_limits` lists each violated condition with its numbers (a relative slack of
1e-9 lets bounds derived by :mod:`planner.config` from the same equations pass);
:func:`require_consistent` raises :class:`ConfigConflict` with them. The speed profile's
``headroom`` is deliberately not part of the check: it only makes the reference slower
than the limits, never faster.
"""

from __future__ import annotations

from planner.config import RobotConfig
from yamabico.errors import ConfigConflict, YamabicoError
from yamabico.limiter import WheelLimiter
from yamabico.tracking import KanayamaTracker, TrackingError, Twist, tracking_error
from yamabico.trajectory import (
    DEFAULT_DS,
    DEFAULT_HEADROOM,
    DEFAULT_V_CRUISE,
    RefPoint,
    SpeedProfileLimits,
    TimedStop,
    Trajectory,
    TrajectoryGrid,
    cruise_speed,
)

#: Relative slack of the consistency checks [-].
CHECK_RTOL = 1e-9


def _g(x: float) -> str:
    return f"{x:.6g}"


def _exceeds(value: float, bound: float) -> bool:
    return value > bound * (1.0 + CHECK_RTOL)


def check_limits(cfg: RobotConfig) -> list[str]:
    """The conflicts between the planner's curvature bounds and the speed limits.

    Parameters
    ----------
    cfg
        The robot configuration.

    Returns
    -------
    list of str
        One message per violated condition (module docstring), with the numbers; empty
        when the config is consistent.
    """
    lim = cfg.limits_section
    w = cfg.robot.half_tread
    k_max = cfg.kappa_max
    kd_max = cfg.kappa_dot_max
    sources = cfg.limit_sources()
    v_c = cruise_speed(cfg)
    cruise = (
        f"[limits] v_cruise = {_g(v_c)} m/s"
        if lim.v_cruise is not None
        else f"the default cruise speed {_g(v_c)} m/s ([limits] v_cruise not given)"
    )
    reverse = f"[limits] v_reverse = {_g(lim.v_reverse)} m/s"
    kappa = f"kappa_max = {_g(k_max)} 1/m (from {sources['kappa_max']})"
    kappa_dot = f"kappa_dot_max = {_g(kd_max)} 1/m^2 (from {sources['kappa_dot_max']})"
    out: list[str] = []
    mass, f_max = cfg.robot.mass, lim.f_max
    for v, speed in ((v_c, cruise), (lim.v_reverse, reverse)):
        if mass is not None and f_max is not None:
            bound = f_max / (mass * v * v)
            if _exceeds(k_max, bound):
                out.append(
                    f"{kappa} exceeds the no-slip curvature at {speed} (8.4): "
                    f"[limits] f_max / ([robot] mass v^2) = {_g(f_max)} / ({_g(mass)} * "
                    f"{_g(v)}^2) = {_g(bound)} 1/m"
                )
        wheel = (1.0 + w * k_max) * v
        if _exceeds(wheel, lim.v_wheel_max):
            out.append(
                f"the outer wheel at {kappa} and {speed} runs at (1 + W kappa_max) v = "
                f"(1 + {_g(w)} * {_g(k_max)}) * {_g(v)} = {_g(wheel)} m/s (8.2), more than "
                f"[limits] v_wheel_max = {_g(lim.v_wheel_max)} m/s"
            )
    accel = w * v_c * v_c * kd_max
    if _exceeds(accel, lim.a_wheel_max):
        out.append(
            f"{kappa_dot} at {cruise} needs a wheel acceleration W v^2 kappa_dot_max = "
            f"{_g(w)} * {_g(v_c)}^2 * {_g(kd_max)} = {_g(accel)} m/s^2 (8.5), more than "
            f"[limits] a_wheel_max = {_g(lim.a_wheel_max)} m/s^2"
        )
    return out


def require_consistent(cfg: RobotConfig) -> None:
    """Raise :class:`ConfigConflict` (naming the config's file) if :func:`check_limits` objects."""
    messages = check_limits(cfg)
    if messages:
        raise ConfigConflict(messages, source=cfg.source)


__all__ = [
    "CHECK_RTOL",
    "DEFAULT_DS",
    "DEFAULT_HEADROOM",
    "DEFAULT_V_CRUISE",
    "ConfigConflict",
    "KanayamaTracker",
    "RefPoint",
    "SpeedProfileLimits",
    "TimedStop",
    "TrackingError",
    "Trajectory",
    "TrajectoryGrid",
    "Twist",
    "WheelLimiter",
    "YamabicoError",
    "check_limits",
    "cruise_speed",
    "require_consistent",
    "tracking_error",
]
