"""Plans written for other tools: our plan JSON, a CSV of samples, a ``nav_msgs/Path``.

One rule for units: **files hold SI units** -- metres, radians, seconds, 1/m -- whatever
the format; the command line and its messages speak degrees. The formats:

``json``
    The plan JSON contract of :mod:`planner.query.plan_json` (also for ``no_path``).
``csv``
    One row per sample, every ``step`` metres along each piece and at both ends of every
    piece, with the header ``t,s,x,y,theta,kappa,direction,piece``: the time on the
    daemon's speed profile [s] (stops between pieces take no time), the arc length [m],
    the position [m], the robot's heading [rad] (where its front points, also when it
    backs up), the curvature [1/m], +1 forward / -1 backward, the piece's index. A plan
    without a path gives the header alone.
``nav-path``
    A ``nav_msgs/msg/Path`` as ROS 2 tools and Foxglove read it in JSON: ``{"header":
    {"stamp": {"sec", "nanosec"}, "frame_id"}, "poses": [{"header": ..., "pose":
    {"position": {"x", "y", "z"}, "orientation": {"x", "y", "z", "w"}}}, ...]}``, one
    ``geometry_msgs/PoseStamped`` per CSV row, stamped ``stamp + t``, the heading as the
    quaternion of a rotation about z.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from planner.config import RobotConfig
from planner.curves import Path
from planner.query import Plan
from yamabico.core import SpeedProfileLimits, Trajectory

#: The formats ``yamabico plan --format`` writes.
FORMATS = ("json", "csv", "nav-path")
#: Default spacing of the samples of ``csv`` and ``nav-path`` [m].
DEFAULT_STEP = 0.05
CSV_HEADER = ("t", "s", "x", "y", "theta", "kappa", "direction", "piece")


@dataclass(frozen=True)
class PathSample:
    """One sample of a path in time.

    Parameters
    ----------
    t
        Time on the speed profile [s].
    s
        Arc length from the start [m].
    x, y
        Position [m].
    theta
        Heading [rad], wrapped to (-pi, pi].
    kappa
        Curvature [1/m].
    direction
        +1 forward, -1 backward.
    piece
        Index of the piece.
    """

    t: float
    s: float
    x: float
    y: float
    theta: float
    kappa: float
    direction: int
    piece: int


def samples(path: Path, config: RobotConfig, step: float = DEFAULT_STEP) -> list[PathSample]:
    """The samples of ``path`` every ``step`` [m], timed on the daemon's speed profile."""
    if not (math.isfinite(step) and step > 0.0):
        raise ValueError(f"sample step must be positive [m], got {step!r}")
    ps = path.sample(step)
    grid = Trajectory.from_path(path, SpeedProfileLimits.from_config(config)).grid
    t = np.empty(len(ps))
    for k in range(len(path.pieces)):
        mine = ps.piece_index == k
        nodes = grid.piece == k
        # Within one piece s grows strictly along the profile's nodes.
        t[mine] = np.interp(ps.s[mine], grid.s[nodes], grid.t[nodes])
    return [
        PathSample(float(t[i]), float(ps.s[i]), float(ps.x[i]), float(ps.y[i]),
                   float(ps.theta[i]), float(ps.kappa[i]), int(ps.direction[i]),
                   int(ps.piece_index[i]))
        for i in range(len(ps))
    ]


def csv_text(rows: list[PathSample]) -> str:
    """The ``csv`` format of ``rows`` (module docstring)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_HEADER)
    for r in rows:
        writer.writerow([repr(r.t), repr(r.s), repr(r.x), repr(r.y), repr(r.theta),
                         repr(r.kappa), r.direction, r.piece])
    return out.getvalue()


def _stamp(seconds: float) -> dict[str, int]:
    sec = math.floor(seconds)
    nanosec = round((seconds - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return {"sec": int(sec), "nanosec": int(nanosec)}


def nav_path(rows: list[PathSample], frame_id: str = "map", stamp: float = 0.0) -> dict[str, Any]:
    """The ``nav-path`` document of ``rows`` (module docstring), stamped from ``stamp`` [s]."""
    poses = []
    for r in rows:
        half = 0.5 * r.theta
        poses.append({
            "header": {"stamp": _stamp(stamp + r.t), "frame_id": frame_id},
            "pose": {
                "position": {"x": r.x, "y": r.y, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
            },
        })
    return {"header": {"stamp": _stamp(stamp), "frame_id": frame_id}, "poses": poses}


def plan_text(plan: Plan, fmt: str, config: RobotConfig, *, step: float = DEFAULT_STEP,
              frame_id: str = "map", stamp: float = 0.0) -> str:
    """The file content of ``plan`` in format ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "json":
        return json.dumps(plan.to_json(), allow_nan=False) + "\n"
    rows = samples(plan.path, config, step) if plan.path is not None else []
    if fmt == "csv":
        return csv_text(rows)
    if fmt == "nav-path":
        return json.dumps(nav_path(rows, frame_id, stamp), allow_nan=False) + "\n"
    raise ValueError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")


def write_plan(plan: Plan, out: FsPath, fmt: str, config: RobotConfig, **options: Any) -> None:
    """Write ``plan`` to ``out`` in format ``fmt`` (see :func:`plan_text`)."""
    out.write_text(plan_text(plan, fmt, config, **options), encoding="utf-8")
