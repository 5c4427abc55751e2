"""Helpers shared by the ``yamabico`` sub-commands: failing, extras, poses, pictures, output."""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planner.config import ConfigError, RobotConfig, load_config_file
from planner.geometry import Pose
from planner.world import ImportSettings, MapData, open_map
from sim_hal.config import SIM_SECTION, SimSection
from yamabico.config import CONTROL_SECTION, DaemonConfig, check_control

#: The project's optional extras and the modules each one brings.
EXTRAS: dict[str, tuple[str, ...]] = {
    "can": ("can", "cantools"),
    "serial": ("serial", "cobs", "cantools"),
    "plot": ("matplotlib",),
}

#: The extra that brings a top-level module (for an import that fails anyway).
_EXTRA_OF_MODULE = {"can": "can", "cantools": "can", "serial": "serial", "cobs": "serial",
                    "matplotlib": "plot"}


class MissingExtraError(Exception):
    """A job needs one of the project's optional extras, which is not installed."""


def fail(message: str) -> int:
    """Print ``message`` as one ``error:`` line on stderr and return exit code 2.

    The message is folded to one line, whatever the underlying error put in it, so that
    scripts reading stderr see exactly one line per failure.
    """
    print(f"error: {' '.join(message.split())}", file=sys.stderr)
    return 2


def note(message: str) -> None:
    """Print ``message`` as one ``note:`` line on stderr."""
    print(f"note: {' '.join(message.split())}", file=sys.stderr, flush=True)


def _installed(module: str) -> bool:
    if sys.modules.get(module, ...) is None:
        return False  # blocked, as tests do to stand for a missing package
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require_extra(extra: str, job: str) -> None:
    """Check that the modules of ``extra`` are importable before ``job`` starts.

    Raises
    ------
    MissingExtraError
        Naming the job, the extra and the command that installs it.
    """
    missing = [m for m in EXTRAS[extra] if not _installed(m)]
    if missing:
        raise MissingExtraError(missing_extra_message(extra, job, missing[0]))


def missing_extra_message(extra: str, job: str, module: str) -> str:
    """``JOB needs the 'EXTRA' extra (no module M): pip install 'yamabico[EXTRA]'``."""
    return (f"{job} needs the '{extra}' extra (no module {module!r}): "
            f"pip install 'yamabico[{extra}]'")


def extra_of_module(name: str | None) -> str | None:
    """The extra that brings module ``name`` (a dotted name is cut to its top level)."""
    return _EXTRA_OF_MODULE.get((name or "").split(".")[0])


def check_picture(path: str, option: str = "--plot", job: str = "yamabico") -> Path:
    """Check, before any work, that a picture can be written to ``path``.

    Needs the ``plot`` extra; the suffix must be one of matplotlib's formats and no file
    may stand where a folder of the path must be.

    Raises
    ------
    MissingExtraError
        Without matplotlib.
    ValueError
        For an unknown format or a file in the folder's place (naming the option and the
        file).
    """
    require_extra("plot", f"{job} {option}")
    from matplotlib.figure import Figure

    formats = Figure().canvas.get_supported_filetypes()
    out = Path(path)
    suffix = out.suffix[1:].lower()
    if suffix not in formats:
        what = f"unknown picture format {suffix!r}" if suffix else "no picture format suffix"
        raise ValueError(f"{option} {path}: {what} (known: {', '.join(sorted(formats))})")
    # The picture's folders are made when it is saved: only a file in their way is wrong.
    folder = out.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ValueError(f"{option} {path}: {str(folder)!r} is not a folder")
    return out


@dataclass(frozen=True)
class FileConfig:
    """The whole ``robot.toml`` as the commands read it.

    Parameters
    ----------
    daemon
        The planner's sections and the daemon's ``[control]``.
    sim
        The simulated robot's ``[sim]`` (the defaults when the file has none).
    """

    daemon: DaemonConfig
    sim: SimSection


def load_config(path: str | os.PathLike[str] | None) -> FileConfig:
    """Load ``robot.toml`` with every section a command may meet (the defaults for ``None``).

    Raises
    ------
    planner.config.ConfigError
        For an unreadable file or a bad section, key or value (the message names them).
    """
    try:
        parsed = load_config_file(path, extra={"control": CONTROL_SECTION, "sim": SIM_SECTION})
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        # a section's own check of a relation between its keys
        raise ConfigError(str(exc), source=None if path is None else str(path)) from exc
    control = parsed.extra["control"]
    check_control(control, parsed.config, parsed.config.source)
    daemon = DaemonConfig(parsed.config, control)
    return FileConfig(daemon, parsed.extra["sim"])


def load_planner_config(path: str | os.PathLike[str] | None) -> RobotConfig:
    """The planner's sections of a ``robot.toml`` (the defaults for ``None``).

    The file is the one the daemon and the simulation read too, so its ``[control]`` and
    ``[sim]`` are accepted here, and checked as strictly as the rest.

    Raises
    ------
    planner.config.ConfigError
        For an unreadable file or a bad section, key or value (the message names them).
    """
    return load_config(path).daemon.robot_config


# ----------------------------------------------------------------------------- maps


def add_import_options(p: argparse.ArgumentParser) -> None:
    """The options of a ROS map's import (``map import``, and ``--map X.yaml`` anywhere)."""
    g = p.add_argument_group("ROS map import (for a map_server YAML)")
    g.add_argument("--unknown-free", action="store_true",
                   help="count unknown cells as free (default: occupied)")
    g.add_argument("--min-speck", type=float, default=0.05, metavar="M2",
                   help="drop occupied specks and free pockets below this area [m^2] "
                        "(default 0.05)")
    g.add_argument("--cell-size", type=float, default=None, metavar="M",
                   help="vectorise square cells of M metres, a multiple of the map's "
                        "resolution: a cell is free only if all its pixels are free "
                        "(fewer, longer walls; default: the map's own cells)")
    g.add_argument("--close-gaps", type=float, default=0.0, metavar="M",
                   help="fill free slits and notches narrower than M metres (never frees "
                        "a cell; default 0: off)")


def add_map_option(p: argparse.ArgumentParser) -> None:
    """``--map`` (a map file, a bundled map's name or a ROS YAML) and the import options."""
    p.add_argument(
        "--map", required=True, metavar="MAP",
        help="map file (JSON), a bundled map's name (office) or a ROS map_server YAML",
    )
    add_import_options(p)


def import_settings(args: argparse.Namespace) -> ImportSettings:
    """The import options of a command line.

    Raises
    ------
    ValueError
        Naming the option with a bad value.
    """
    for option, value, positive in (("--min-speck", args.min_speck, False),
                                    ("--cell-size", args.cell_size, True),
                                    ("--close-gaps", args.close_gaps, False)):
        if value is None:
            continue
        if not math.isfinite(value) or value < 0.0 or (positive and value == 0.0):
            kind = "positive" if positive else ">= 0"
            raise ValueError(f"{option} must be {kind}, got {value}")
    return ImportSettings(unknown_is_free=args.unknown_free, min_speck_area=args.min_speck,
                          cell_size=args.cell_size, close_gaps=args.close_gaps)


def read_map(source: str, settings: ImportSettings | None = None) -> MapData:
    """:func:`planner.world.open_map`, its merge warnings kept off stderr (``map check``
    lists them).

    Raises
    ------
    planner.errors.MapError
        Naming the file and the reason.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return open_map(source, settings)


# ----------------------------------------------------------------------------- poses


#: Options whose value is a pose ``X,Y,THETA_DEG``, and a point ``X,Y``, with their arity.
POSE_OPTIONS = {"--start": 3, "--goal": 3, "--junction": 2}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def join_pose_words(argv: Sequence[str]) -> list[str]:
    """Rewrite the pose options of a command line to ``--start=X,Y,THETA``.

    Accepted forms: ``--start=-1,2,-90``, ``--start -1,2,-90`` (a word that begins with a
    minus sign would otherwise read as an option) and ``--start -1 2 -90`` (three
    numbers). Anything else is left for the parser to refuse. Words after ``--`` are
    left alone.
    """
    out: list[str] = []
    words = list(argv)
    i = 0
    while i < len(words):
        w = words[i]
        if w == "--":
            out.extend(words[i:])
            break
        arity = POSE_OPTIONS.get(w)
        if arity is not None and i + 1 < len(words):
            nxt = words[i + 1]
            if "," in nxt:
                out.append(f"{w}={nxt}")
                i += 2
                continue
            group = words[i + 1 : i + 1 + arity]
            if len(group) == arity and all(_is_number(g) for g in group):
                out.append(f"{w}={','.join(group)}")
                i += 1 + arity
                continue
        out.append(w)
        i += 1
    return out


def parse_pose(text: str, option: str = "pose") -> Pose:
    """``X,Y,THETA_DEG`` (metres, metres, degrees) as a :class:`Pose` (theta in [rad]).

    Raises
    ------
    ValueError
        Naming ``option`` and the text, when it is not three finite numbers.
    """
    parts = text.split(",")
    usage = f"{option} must be X,Y,THETA_DEG (metres, metres, degrees), got {text!r}"
    if len(parts) != 3:
        raise ValueError(usage)
    try:
        x, y, theta_deg = (float(p) for p in parts)
    except ValueError as exc:
        raise ValueError(usage) from exc
    if not all(math.isfinite(v) for v in (x, y, theta_deg)):
        raise ValueError(f"{option} must be finite numbers, got {text!r}")
    return Pose(x, y, math.radians(theta_deg))


@dataclass(frozen=True)
class UserPose:
    """A pose in the units the command line uses: metres and degrees.

    Parameters
    ----------
    x, y
        Position [m].
    theta_deg
        Heading [deg].
    """

    x: float
    y: float
    theta_deg: float

    @classmethod
    def of(cls, pose: Pose) -> UserPose:
        """The pose ``pose`` (heading in [rad]) in metres and degrees."""
        return cls(pose.x, pose.y, math.degrees(pose.theta))

    def __str__(self) -> str:
        return f"({self.x:.3f}, {self.y:.3f}, {self.theta_deg:.1f} deg)"

    def to_json(self) -> list[float]:
        """``[x, y, theta_deg]``."""
        return [self.x, self.y, self.theta_deg]


def pose_text(pose: Pose) -> str:
    """``(x, y, theta deg)`` of a pose, in the command line's units."""
    return str(UserPose.of(pose))


# ----------------------------------------------------------------------------- output


def add_json_option(p: argparse.ArgumentParser, what: str) -> None:
    """Add ``--json``: print ``what`` as exactly one JSON line instead of text."""
    p.add_argument("--json", action="store_true", help=f"print {what} as one JSON line")


def finite(value: Any) -> Any:
    """``value`` with every non-finite float (at any depth) replaced by ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def json_line(obj: Any) -> str:
    """One JSON line (non-finite numbers as ``null``)."""
    return json.dumps(finite(obj), allow_nan=False)
