"""The daemon's configuration: the planner's ``robot.toml`` and its ``[control]`` section.

One file configures the robot for both the planner and the onboard application. The
planner reads its own sections (:mod:`planner.config`); this module adds the section
only the daemon reads, with the same strictness (an unknown key or a bad value is refused
naming the file, the section and the key)::

    [control]
    rate_hz = 100.0       # control loop rate [1/s], 20 .. 1000
    k_x = 10.0            # Kanayama tracking gains: [1/s]
    k_y = 64.0            # [1/m^2]
    k_theta = 16.0        # [1/m]
    settle_timeout = 3.0  # cap on each turn-on-the-spot settle phase at a stop [s]
    goal_tolerance = 0.03             # arrival: distance of the estimate from G [m]
    goal_heading_tolerance_deg = 2.0  # arrival: heading error at G [deg]
    # drive plausibility (yamabico.plausibility)
    wheel_speed_tolerance = 0.05      # a wheel is off beyond this [m/s] ...
    wheel_speed_tolerance_rel = 0.2   # ... plus this share of its speed [-]
    wheel_fault_time = 0.2            # off this long (net of the time on) is a fault [s]
    wheel_response_time = 0.05        # time constant of a healthy wheel's response [s]
    wheel_speed_window = 0.05         # speeds are averaged over this span [s]
    sonar_check_window = 2.0          # the estimate against the sonars over this span [s]:
    sonar_reject_share = 0.9          # ... more than this share of the readings rejected
    sonar_min_readings = 20           # ... out of at least this many is a fault
    realtime_priority = 0             # SCHED_FIFO priority of the loop's thread (0: off)

Every key has a default. Bounds (each refusal names the key):

- ``rate_hz`` in [20, 1000]: at least two cycles within the feedback watchdog's 0.1 s, and
  no faster than the loop's clock and the controllers' setpoint rate serve;
- ``k_x / rate_hz <= 1`` and ``k_theta * [limits] v_wheel_max / rate_hz <= 1``: the tracking
  law's linearised error dynamics (rates ``k_x`` and ``k_theta v``) must not overshoot
  within one period, or the sampled loop oscillates;
- ``k_y``, ``settle_timeout``, ``goal_tolerance`` > 0; ``goal_heading_tolerance_deg`` in
  (0, 180];
- ``wheel_fault_time`` in [2 / rate_hz, 0.5]: two feedbacks at least, and a wheel that does
  not follow is caught within half a second; ``wheel_response_time`` in (0, 0.5];
  ``wheel_speed_window`` in [1 / rate_hz, wheel_fault_time];
  ``wheel_speed_tolerance`` in (0, 1] [m/s]; ``wheel_speed_tolerance_rel`` in [0, 1];
- ``sonar_reject_share`` in (0, 1]; ``sonar_check_window`` in (0, 60];
  ``sonar_min_readings`` a whole number >= 1;
- ``realtime_priority`` a whole number in [0, 98]: with 1 or more the loop's thread runs
  under ``SCHED_FIFO`` at that priority while the daemon runs, as ros2_control's
  controller manager does, so other programs on the computer cannot delay its cycles
  (it needs ``CAP_SYS_NICE``; without it the daemon warns and runs as usual). The loop
  sleeps most of each period; a rate the host cannot serve with it would keep a core
  busy (the kernel leaves other programs 5 % of it).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from planner.config import (
    ConfigError,
    ExtraSection,
    RobotConfig,
    load_config_file,
    parse_config_file,
    section_toml,
)
from yamabico.plausibility import PlausibilityLimits

__all__ = [
    "CONTROL_SECTION",
    "RATE_HZ_RANGE",
    "ControlSection",
    "DaemonConfig",
    "check_control",
    "load_daemon_config",
    "parse_daemon_config",
]


#: The loop rates the daemon serves [1/s] (module docstring).
RATE_HZ_RANGE = (20.0, 1000.0)


@dataclass(frozen=True)
class ControlSection:
    """``[control]``: the onboard loop's rate [1/s], tracking, arrival and plausibility.

    Gains of Kanayama's tracking law: ``k_x`` [1/s], ``k_y`` [1/m^2], ``k_theta`` [1/m].
    At every stop the robot settles on the spot for at most ``settle_timeout`` [s]; a
    mission has arrived when the estimate is within ``goal_tolerance`` [m] and
    ``goal_heading_tolerance_deg`` [deg] of G. The ``wheel_*`` and ``sonar_*`` keys are the
    thresholds of :class:`yamabico.plausibility.PlausibilityLimits` (see
    :meth:`plausibility`).
    """

    rate_hz: float = 100.0
    k_x: float = 10.0
    k_y: float = 64.0
    k_theta: float = 16.0
    settle_timeout: float = 3.0
    goal_tolerance: float = 0.03
    goal_heading_tolerance_deg: float = 2.0
    wheel_speed_tolerance: float = 0.05
    wheel_speed_tolerance_rel: float = 0.2
    wheel_fault_time: float = 0.2
    wheel_response_time: float = 0.05
    wheel_speed_window: float = 0.05
    sonar_check_window: float = 2.0
    sonar_reject_share: float = 0.9
    sonar_min_readings: float = 20.0
    realtime_priority: float = 0.0

    def plausibility(self) -> PlausibilityLimits:
        """The drive plausibility monitor's thresholds."""
        return PlausibilityLimits(
            speed_tolerance=self.wheel_speed_tolerance,
            speed_tolerance_rel=self.wheel_speed_tolerance_rel,
            fault_time=self.wheel_fault_time,
            response_time=self.wheel_response_time,
            speed_window=self.wheel_speed_window,
            sonar_window=self.sonar_check_window,
            sonar_reject_share=self.sonar_reject_share,
            sonar_min_readings=self.sonar_min_readings,
        )


_EXTRA: Mapping[str, ExtraSection] = MappingProxyType({
    "control": ExtraSection(
        ControlSection,
        frozenset(f.name for f in dataclasses.fields(ControlSection))
        - {"wheel_speed_tolerance_rel", "realtime_priority"},
    ),
})


#: ``[control]`` as :func:`planner.config.load_config_file` takes it, for a program that
#: reads further sections of the same file.
CONTROL_SECTION = _EXTRA["control"]
def check_control(control: ControlSection, robot: RobotConfig,
                  source: str | None = None) -> None:
    """Check ``[control]``'s bounds (module docstring); :class:`ConfigError` naming the key.

    Single values were checked while parsing (numbers, finite, > 0); this checks the
    ranges and the relations with the rate and ``[limits]``.
    """
    c = control

    def bad(key: str, why: str) -> ConfigError:
        value = getattr(c, key)
        return ConfigError(f"[control] {key} = {value!r} {why}", source=source,
                           section="control", key=key)

    lo, hi = RATE_HZ_RANGE
    if not lo <= c.rate_hz <= hi:
        raise bad("rate_hz", f"must be within [{lo:g}, {hi:g}] (at least two cycles within "
                  "the feedback watchdog's 0.1 s; no faster than the loop's clock serves)")
    if c.k_x / c.rate_hz > 1.0:
        raise bad("k_x", f"is too fast for [control] rate_hz = {c.rate_hz!r}: k_x / rate_hz "
                  "must be <= 1 (the sampled tracking law would overshoot)")
    v = robot.limits_section.v_wheel_max
    if c.k_theta * v / c.rate_hz > 1.0:
        raise bad("k_theta", f"is too fast for [control] rate_hz = {c.rate_hz!r} at "
                  f"[limits] v_wheel_max = {v!r}: k_theta * v_wheel_max / rate_hz must be "
                  "<= 1 (the sampled tracking law would overshoot)")
    if c.goal_heading_tolerance_deg > 180.0:
        raise bad("goal_heading_tolerance_deg", "must be at most 180")
    if not 2.0 / c.rate_hz <= c.wheel_fault_time <= 0.5:
        raise bad("wheel_fault_time", f"must be within [2 / rate_hz, 0.5] = "
                  f"[{2.0 / c.rate_hz:g}, 0.5] s (two feedbacks at least; a wheel that does "
                  "not follow is caught within half a second)")
    if not 1.0 / c.rate_hz <= c.wheel_speed_window <= c.wheel_fault_time:
        raise bad("wheel_speed_window", f"must be within [1 / rate_hz, wheel_fault_time] = "
                  f"[{1.0 / c.rate_hz:g}, {c.wheel_fault_time:g}] s")
    if c.wheel_response_time > 0.5:
        raise bad("wheel_response_time", "must be at most 0.5 s")
    if c.wheel_speed_tolerance > 1.0:
        raise bad("wheel_speed_tolerance", "must be at most 1 m/s")
    if c.wheel_speed_tolerance_rel > 1.0:
        raise bad("wheel_speed_tolerance_rel", "must be at most 1")
    if c.sonar_reject_share > 1.0:
        raise bad("sonar_reject_share", "must be at most 1")
    if c.sonar_check_window > 60.0:
        raise bad("sonar_check_window", "must be at most 60 s")
    if c.sonar_min_readings != int(c.sonar_min_readings):
        raise bad("sonar_min_readings", "must be a whole number")
    if c.realtime_priority != int(c.realtime_priority) or c.realtime_priority > 98:
        raise bad("realtime_priority", "must be a whole number in [0, 98] (0: off)")


@dataclass(frozen=True)
class DaemonConfig:
    """The whole file as the daemon reads it: the planner's sections and ``[control]``.

    Build it with :func:`load_daemon_config` or :func:`parse_daemon_config`; construct it
    directly only from values those accept.

    Parameters
    ----------
    robot_config
        The planner's sections (robot, limits, sonar, safety, planner, cost).
    control
        The daemon's ``[control]``.
    """

    robot_config: RobotConfig = field(default_factory=RobotConfig)
    control: ControlSection = field(default_factory=ControlSection)

    @property
    def source(self) -> str | None:
        """The file the configuration came from, ``None`` for the defaults."""
        return self.robot_config.source

    def to_toml(self) -> str:
        """The configuration as TOML text; :func:`parse_daemon_config` reads it back equal."""
        return self.robot_config.to_toml() + "\n" + section_toml("control", self.control)


def parse_daemon_config(obj: object, source: str | None = None) -> DaemonConfig:
    """Build a checked :class:`DaemonConfig` from a decoded TOML document.

    Parameters
    ----------
    obj
        The decoded document (a dict of sections).
    source
        Where it came from, for error messages.

    Raises
    ------
    planner.config.ConfigError
        An unknown section or key, or a bad value; the message names the source and key.
    """
    parsed = parse_config_file(obj, source, extra=_EXTRA)
    check_control(parsed.extra["control"], parsed.config, source)
    return DaemonConfig(parsed.config, parsed.extra["control"])


def load_daemon_config(path: str | os.PathLike[str] | None = None) -> DaemonConfig:
    """Load a TOML robot config with its ``[control]``, or the defaults when ``path`` is None.

    Raises
    ------
    planner.config.ConfigError
        If the file cannot be read, is not TOML, or has a bad key or value; the message
        names the file and the key.
    """
    parsed = load_config_file(path, extra=_EXTRA)
    check_control(parsed.extra["control"], parsed.config, parsed.config.source)
    return DaemonConfig(parsed.config, parsed.extra["control"])
