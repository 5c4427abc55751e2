"""The daemon's configuration: the planner's ``robot.toml`` and its ``[control]`` section.

One file configures the robot for both the planner and the onboard application. The
planner reads its own sections (:mod:`planner.config`); this module adds the section
only the daemon reads, with the same strictness (an unknown key or a bad value is refused
naming the file, the section and the key)::

    [control]
    rate_hz = 100.0       # control loop rate [1/s]
    k_x = 10.0            # Kanayama tracking gains: [1/s]
    k_y = 64.0            # [1/m^2]
    k_theta = 16.0        # [1/m]
    settle_timeout = 3.0  # cap on each turn-on-the-spot settle phase at a stop [s]
    goal_tolerance = 0.03             # arrival: distance of the estimate from G [m]
    goal_heading_tolerance_deg = 2.0  # arrival: heading error at G [deg]

Every key has a default, and every one must be > 0.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from planner.config import (
    ExtraSection,
    RobotConfig,
    load_config_file,
    parse_config_file,
    section_toml,
)

__all__ = [
    "CONTROL_SECTION",
    "ControlSection",
    "DaemonConfig",
    "load_daemon_config",
    "parse_daemon_config",
]


@dataclass(frozen=True)
class ControlSection:
    """``[control]``: the onboard loop's rate [1/s], tracking gains and arrival.

    Gains of Kanayama's tracking law: ``k_x`` [1/s], ``k_y`` [1/m^2], ``k_theta`` [1/m].
    At every stop the robot settles on the spot for at most ``settle_timeout`` [s]; a
    mission has arrived when the estimate is within ``goal_tolerance`` [m] and
    ``goal_heading_tolerance_deg`` [deg] of G.
    """

    rate_hz: float = 100.0
    k_x: float = 10.0
    k_y: float = 64.0
    k_theta: float = 16.0
    settle_timeout: float = 3.0
    goal_tolerance: float = 0.03
    goal_heading_tolerance_deg: float = 2.0


_EXTRA: Mapping[str, ExtraSection] = MappingProxyType({
    "control": ExtraSection(
        ControlSection, frozenset(f.name for f in dataclasses.fields(ControlSection))
    ),
})


#: ``[control]`` as :func:`planner.config.load_config_file` takes it, for a program that
#: reads further sections of the same file.
CONTROL_SECTION = _EXTRA["control"]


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
    return DaemonConfig(parsed.config, parsed.extra["control"])
