"""Helpers shared by the ``yamabico`` sub-commands."""

from __future__ import annotations

import os
import sys

from planner.config import RobotConfig
from yamabico.config import load_daemon_config


def fail(message: str) -> int:
    """Print ``message`` as one ``error:`` line on stderr and return exit code 2.

    The message is folded to one line, whatever the underlying error put in it, so that
    scripts reading stderr see exactly one line per failure.
    """
    print(f"error: {' '.join(message.split())}", file=sys.stderr)
    return 2


def load_planner_config(path: str | os.PathLike[str] | None) -> RobotConfig:
    """The planner's sections of a ``robot.toml`` (the defaults for ``None``).

    The file is the one the daemon reads too, so its ``[control]`` is accepted here, and
    checked as strictly as the rest.

    Raises
    ------
    planner.config.ConfigError
        For an unreadable file or a bad section, key or value (the message names them).
    """
    return load_daemon_config(path).robot_config
