"""The record model: what the robot publishes, topic by topic, in Foxglove's schemas.

Every recorder and the live server turn the daemon's records (:class:`TelemetryRecord`),
its log lines and the operator link's requests into the same :class:`Message` values,
with :class:`MessageBuilder`; a message is a topic, a log time [ns since the Unix epoch]
and a JSON-ready dict in the topic's schema (:mod:`yamabico.recording.schemas`).

Frames are named as ROS names them (REP 105): ``map`` (the map's fixed frame), ``odom``
(where dead reckoning from the start puts the robot: continuous, drifting) and
``base_link`` (the robot: x forward, y left); each sonar transducer has its frame
``sonar_<name>`` fixed to ``base_link``. ``/tf`` carries ``map -> odom`` (the sonar
corrections' sum) and ``odom -> base_link`` (odometry) every cycle, ``/tf_static`` the
transducers' mounts.

Topics (:func:`topics`; per cycle unless said otherwise):

==================== ========================= ============================================
``/map``             foxglove.SceneUpdate      walls, once
``/net``             foxglove.SceneUpdate      the smooth net (faint grey), once
``/plan``            foxglove.SceneUpdate      the plan by piece, cusps, S0/G0, S and G;
                                               on each plan adopted
``/plan/path``       foxglove.PosesInFrame     the plan's poses, on each plan
``/plan/document``   yamabico.PlanDocument     the plan's JSON document, on each plan
``/tf``              foxglove.FrameTransforms  map -> odom -> base_link
``/tf_static``       foxglove.FrameTransforms  base_link -> sonar_<name>, once
``/pose/estimate``   foxglove.PoseInFrame      the estimate, in ``map``
``/pose/true``       foxglove.PoseInFrame      the simulator's ground truth (sim only)
``/pose/reference``  foxglove.PoseInFrame      the trajectory's reference (following only)
``/odom``            foxglove.PoseInFrame      dead reckoning, in ``odom``
``/sonar/<name>``    foxglove.LaserScan        a transducer's range (none: no echo), each
                                               time it changes (a new echo)
``/wheels``          yamabico.Wheels           commands, feedback, speed and curvature
``/cycle``           yamabico.Cycle            the cycle's index, clock and mode
``/mode``            yamabico.Mode             mode and reason, on each change
``/faults``          foxglove.Log              entering FAULT or ESTOP, with the reason
``/correction``      yamabico.Correction       each sonar correction applied
``/operator``        yamabico.OperatorEvent    each request over the operator link
``/log``             foxglove.Log              the application's log lines
==================== ========================= ============================================

Log time is wall-clock time; every ``yamabico.*`` message also carries the daemon's clock
as ``monotonic`` [s] (and ``/cycle`` does so for the cycle's Foxglove messages, which share
its log time). :class:`TimeBase` says how the daemon's clock maps to log time: on a robot
the wall clock read as the record is handed over; in a simulation in virtual time the
virtual clock shifted to the wall-clock time the mission started, so a replay runs at the
mission's own pace.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hal.types import SonarMount
from planner.geometry import Pose
from yamabico.telemetry import OperatorEvent, TelemetryRecord

__all__ = [
    "FAINT",
    "PIECE_COLOURS",
    "LogEntry",
    "Message",
    "MessageBuilder",
    "RobotInfo",
    "TimeBase",
    "Topic",
    "net_polylines",
    "piece_colour",
    "sonar_frame",
    "sonar_topic",
    "static_messages",
    "topics",
]

#: Colours of the plan's pieces (the smooth piece S0 -> G0 first), as the plots use them.
PIECE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
#: The net's colour under a plan.
FAINT = "#c7c7c7"
_WALL = "#000000"
_MARK = "#17becf"
#: Below this speed the curvature of the wheel speeds means nothing [m/s].
_V_MIN = 0.01


@dataclass(frozen=True, slots=True)
class Topic:
    """One channel of a recording or of the live view.

    Parameters
    ----------
    name
        The topic (``/pose/estimate``).
    schema
        Its schema's name (a key of :data:`~yamabico.recording.schemas.SCHEMAS`).
    latched
        Whether a client that joins needs the latest message at once (static content).
    """

    name: str
    schema: str
    latched: bool = False


@dataclass(frozen=True, slots=True)
class Message:
    """One message: topic, log time [ns since the epoch], data in the topic's schema."""

    topic: str
    log_time: int
    data: dict[str, Any]


@dataclass(frozen=True, slots=True)
class LogEntry:
    """A log line of the application.

    Parameters
    ----------
    level
        Python's logging level (``logging.WARNING``, ...).
    name
        The logger's name.
    message
        The formatted message.
    file, line
        Where it was logged.
    """

    level: int
    name: str
    message: str
    file: str = ""
    line: int = 0


@dataclass(frozen=True)
class RobotInfo:
    """What a viewer needs to know of the robot and the run, beside the messages.

    Parameters
    ----------
    half_tread
        W [m], for the curvature of the wheel speeds.
    r0
        The robot's disc radius [m].
    mounts
        The sonar transducers, in reading order.
    map_name
        The map's name.
    kappa_max
        Curvature bound [1/m].
    v_cruise, v_reverse
        Speed limits forward and backward [m/s] (``v_reverse`` as a positive number).
    source
        Where the run came from (``"sim"``, ``"daemon --hal can"``, ...).
    """

    half_tread: float
    r0: float
    mounts: tuple[SonarMount, ...] = ()
    map_name: str = ""
    kappa_max: float = 0.0
    v_cruise: float = 0.0
    v_reverse: float = 0.0
    source: str = ""

    def to_metadata(self) -> dict[str, str]:
        """As MCAP metadata or the live server's info (string values)."""
        return {
            "half_tread": repr(self.half_tread), "r0": repr(self.r0),
            "map_name": self.map_name, "kappa_max": repr(self.kappa_max),
            "v_cruise": repr(self.v_cruise), "v_reverse": repr(self.v_reverse),
            "source": self.source,
            "mounts": ";".join(f"{m.name},{m.x!r},{m.y!r},{m.theta!r}" for m in self.mounts),
        }

    @classmethod
    def from_metadata(cls, meta: dict[str, str]) -> RobotInfo:
        """Read :meth:`to_metadata`'s form back.

        Raises
        ------
        ValueError
            For a missing key or a bad number, naming it.
        """
        def num(key: str) -> float:
            try:
                v = float(meta[key])
            except KeyError:
                raise ValueError(f"robot metadata: missing {key!r}") from None
            except ValueError:
                raise ValueError(f"robot metadata: {key} must be a number, got "
                                 f"{meta[key]!r}") from None
            if not math.isfinite(v):
                raise ValueError(f"robot metadata: {key} must be finite, got {v!r}")
            return v

        mounts: list[SonarMount] = []
        for part in filter(None, meta.get("mounts", "").split(";")):
            fields = part.split(",")
            try:
                name, x, y, th = fields[0], *map(float, fields[1:4])
            except (ValueError, IndexError):
                raise ValueError(f"robot metadata: bad mount {part!r} (want name,x,y,theta)"
                                 ) from None
            mounts.append(SonarMount(name, x, y, th))
        return cls(num("half_tread"), num("r0"), tuple(mounts), meta.get("map_name", ""),
                   num("kappa_max"), num("v_cruise"), num("v_reverse"), meta.get("source", ""))


@dataclass
class TimeBase:
    """How the daemon's clock becomes log time (module docstring).

    Parameters
    ----------
    wall
        ``True``: log time is the wall clock when the record is handed over. ``False``:
        ``epoch_ns`` plus the daemon's clock since its first reading.
    epoch_ns
        Wall-clock time of the first reading of a virtual clock [ns].
    """

    wall: bool = True
    epoch_ns: int = field(default_factory=time.time_ns)
    _t0: float | None = None

    def log_time(self, t: float) -> int:
        """The log time [ns] of daemon-clock time ``t`` [s]."""
        if self.wall:
            return time.time_ns()
        if self._t0 is None:
            self._t0 = t
        return self.epoch_ns + round((t - self._t0) * 1e9)


def sonar_frame(mount: SonarMount) -> str:
    """The frame of a transducer: ``sonar_<name>`` (non-word characters as ``_``)."""
    return "sonar_" + re.sub(r"\W", "_", mount.name)


def sonar_topic(mount: SonarMount) -> str:
    """The topic of a transducer's ranges: ``/sonar/<name>``."""
    return "/sonar/" + re.sub(r"\W", "_", mount.name)


def topics(mounts: Sequence[SonarMount]) -> tuple[Topic, ...]:
    """Every topic, with the transducers' (module docstring)."""
    fixed = (
        Topic("/map", "foxglove.SceneUpdate", latched=True),
        Topic("/net", "foxglove.SceneUpdate", latched=True),
        Topic("/plan", "foxglove.SceneUpdate", latched=True),
        Topic("/plan/path", "foxglove.PosesInFrame", latched=True),
        Topic("/plan/document", "yamabico.PlanDocument", latched=True),
        Topic("/tf", "foxglove.FrameTransforms"),
        Topic("/tf_static", "foxglove.FrameTransforms", latched=True),
        Topic("/pose/estimate", "foxglove.PoseInFrame"),
        Topic("/pose/true", "foxglove.PoseInFrame"),
        Topic("/pose/reference", "foxglove.PoseInFrame"),
        Topic("/odom", "foxglove.PoseInFrame"),
    )
    sonars = tuple(Topic(sonar_topic(m), "foxglove.LaserScan") for m in mounts)
    rest = (
        Topic("/wheels", "yamabico.Wheels"),
        Topic("/cycle", "yamabico.Cycle"),
        Topic("/mode", "yamabico.Mode", latched=True),
        Topic("/faults", "foxglove.Log"),
        Topic("/correction", "yamabico.Correction"),
        Topic("/operator", "yamabico.OperatorEvent"),
        Topic("/log", "foxglove.Log"),
    )
    return fixed + sonars + rest


# ------------------------------------------------------------------ small builders


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _colour(hex_rgb: str, alpha: float = 1.0) -> dict[str, float]:
    h = hex_rgb.lstrip("#")
    return {"r": int(h[0:2], 16) / 255.0, "g": int(h[2:4], 16) / 255.0,
            "b": int(h[4:6], 16) / 255.0, "a": alpha}


def _pose3(x: float, y: float, theta: float) -> dict[str, Any]:
    return {"position": {"x": float(x), "y": float(y), "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * theta),
                            "w": math.cos(0.5 * theta)}}


_IDENTITY = _pose3(0.0, 0.0, 0.0)


def _points(xy: Any) -> list[dict[str, float]]:
    return [{"x": float(x), "y": float(y), "z": 0.0} for x, y in np.asarray(xy).reshape(-1, 2)]


def _line(xy: Any, colour: dict[str, float], thickness: float, *, loop: bool = False
          ) -> dict[str, Any]:
    return {"type": 1 if loop else 0, "pose": _IDENTITY, "thickness": thickness,
            "scale_invariant": False, "points": _points(xy), "color": colour,
            "colors": [], "indices": []}


def _entity(ns: int, eid: str, frame: str = "map", **prims: Any) -> dict[str, Any]:
    metadata = prims.pop("metadata", {})
    out: dict[str, Any] = {
        "timestamp": _stamp(ns), "frame_id": frame, "id": eid,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
        "metadata": [{"key": k, "value": str(v)} for k, v in metadata.items()],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        out[kind] = prims.get(kind, [])
    return out


def _arrow(pose: Pose, colour: dict[str, float], length: float = 0.6) -> dict[str, Any]:
    return {"pose": _pose3(pose.x, pose.y, pose.theta), "shaft_length": 0.7 * length,
            "shaft_diameter": 0.04, "head_length": 0.3 * length, "head_diameter": 0.12,
            "color": colour}


def _text(x: float, y: float, text: str) -> dict[str, Any]:
    return {"pose": _pose3(x, y, 0.0), "billboard": True, "font_size": 14.0,
            "scale_invariant": True, "color": _colour(_WALL), "text": text}


def _sphere(x: float, y: float, colour: dict[str, float], d: float = 0.15) -> dict[str, Any]:
    return {"pose": _pose3(x, y, 0.0), "size": {"x": d, "y": d, "z": d}, "color": colour}


def _pose_in_frame(ns: int, frame: str, p: Pose) -> dict[str, Any]:
    return {"timestamp": _stamp(ns), "frame_id": frame, "pose": _pose3(p.x, p.y, p.theta)}


def _transform(ns: int, parent: str, child: str, x: float, y: float, theta: float
               ) -> dict[str, Any]:
    q = _pose3(x, y, theta)
    return {"timestamp": _stamp(ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": q["position"], "rotation": q["orientation"]}


def piece_colour(index: int, smooth: bool) -> str:
    """The colour of a plan's piece: the smooth piece blue, the others in turn."""
    if smooth:
        return PIECE_COLOURS[0]
    return PIECE_COLOURS[1 + index % (len(PIECE_COLOURS) - 1)]


def net_polylines(net: Any, max_step: float = 0.05) -> list[Any]:
    """The smooth net as polylines ``(n, 2)`` [m]: its spines and smoothed turns' spirals.

    Spirals are sampled every ``max_step`` [m]; twin turns share one polyline.
    """
    from planner.curves import SpiralSegment, chain_starts, sample_positions

    sn = net.spine_net
    out: list[Any] = [np.array([[s.a.x, s.a.y], [s.b.x, s.b.y]]) for s in sn.spines]
    drawn: set[int] = set()
    for rec in net.vertices:
        if sn.turns[rec.turn].twin in drawn:
            continue
        drawn.add(rec.turn)
        for start, sp in zip(chain_starts(rec.spirals, rec.start), rec.spirals, strict=True):
            seg = SpiralSegment(start, sp)
            out.append(seg.poses(sample_positions(seg.length, max_step))[:, :2])
    return out


def static_messages(log_time: int, map_data: Any, net: Any, robot: RobotInfo
                    ) -> list[Message]:
    """The run's static messages: ``/map``, ``/net`` (when a net is given), ``/tf_static``.

    Parameters
    ----------
    log_time
        Their log time [ns].
    map_data
        The map (:class:`planner.world.MapData`).
    net
        Its smooth net (:class:`planner.roadmaps.SmoothNet`), or ``None``.
    robot
        The robot (its transducers' mounts).
    """
    wall = _colour(_WALL)
    rings = [map_data.boundary] + [r for o in map_data.obstacles
                                   for r in (o.exterior, *o.holes)]
    walls = _entity(log_time, "walls", lines=[_line(r, wall, 0.05, loop=True) for r in rings],
                    metadata={"name": map_data.name})
    out = [Message("/map", log_time, {"deletions": [], "entities": [walls]})]
    if net is not None:
        faint = _colour(FAINT, 0.8)
        lines = [_line(xy, faint, 0.02) for xy in net_polylines(net)]
        out.append(Message("/net", log_time, {"deletions": [], "entities": [
            _entity(log_time, "net", lines=lines, metadata={"method": net.method})]}))
    out.append(Message("/tf_static", log_time, {"transforms": [
        _transform(log_time, "base_link", sonar_frame(m), m.x, m.y, m.theta)
        for m in robot.mounts]}))
    return out


def plan_messages(log_time: int, monotonic: float, plan: Any) -> list[Message]:
    """``/plan``, ``/plan/path`` and ``/plan/document`` of a plan (``planner.query.Plan``).

    The scene has one entity per piece (``piece/<k>``, a line strip with the piece's
    ``kind``, ``direction`` and ``smooth`` in its metadata), ``cusps`` and ``stops`` (the
    joints between pieces where the direction does or does not change), ``S0``, ``G0``,
    ``start`` and ``goal`` (arrows with labels). A plan without a path clears the scene.
    """
    path = plan.path
    doc = plan.to_json()
    doc["samples"] = []  # derived from the pieces; the segments rebuild the path exactly
    out = [Message("/plan/document", log_time, {"monotonic": monotonic, "plan": doc})]
    deletion = {"timestamp": _stamp(log_time), "type": 1, "id": ""}
    if path is None:
        out.append(Message("/plan", log_time, {"deletions": [deletion], "entities": []}))
        out.append(Message("/plan/path", log_time, {"timestamp": _stamp(log_time),
                                                    "frame_id": "map", "poses": []}))
        return out
    smp = path.sample(0.02)
    entities = []
    for k, piece in enumerate(path.pieces):
        sel = smp.piece_index == k
        xy = np.column_stack((smp.x[sel], smp.y[sel]))
        kind = "smooth" if piece.smooth else ("forward" if piece.direction > 0 else "backward")
        entities.append(_entity(
            log_time, f"piece/{k}", lines=[_line(xy, _colour(piece_colour(k, piece.smooth)),
                                                 0.04)],
            metadata={"kind": kind, "direction": piece.direction, "smooth": piece.smooth,
                      "index": k}))
    cusps: list[dict[str, Any]] = []
    stops: list[dict[str, Any]] = []
    for k in range(1, len(path.pieces)):
        p = path.pieces[k].segments[0].start
        (cusps if path.pieces[k].direction != path.pieces[k - 1].direction
         else stops).append(_sphere(p.x, p.y, _colour(_WALL)))
    entities.append(_entity(log_time, "cusps", spheres=cusps, metadata={"count": len(cusps)}))
    entities.append(_entity(log_time, "stops", spheres=stops, metadata={"count": len(stops)}))
    mark = _colour(_MARK)
    for name, pose, colour in (("S0", plan.s0, mark), ("G0", plan.g0, mark),
                               ("start", plan.start, _colour(_WALL)),
                               ("goal", plan.goal, _colour(_WALL))):
        entities.append(_entity(log_time, name, arrows=[_arrow(pose, colour)],
                                texts=[_text(pose.x, pose.y, name)],
                                metadata={"x": pose.x, "y": pose.y, "theta": pose.theta}))
    out.append(Message("/plan", log_time, {"deletions": [deletion], "entities": entities}))
    coarse = path.sample(0.05)
    out.append(Message("/plan/path", log_time, {
        "timestamp": _stamp(log_time), "frame_id": "map",
        "poses": [_pose3(x, y, th) for x, y, th in zip(coarse.x, coarse.y, coarse.theta,
                                                          strict=True)]}))
    return out


_LOG_LEVELS = ((40, 4), (30, 3), (20, 2), (10, 1))


def _foxglove_level(level: int) -> int:
    if level >= 50:
        return 5
    return next((fox for py, fox in _LOG_LEVELS if level >= py), 0)


def _kappa(left: float, right: float, half_tread: float) -> float | None:
    v = 0.5 * (left + right)
    return None if abs(v) < _V_MIN else (right - left) / (2.0 * half_tread * v)


class MessageBuilder:
    """Turns the daemon's records and events into messages (module docstring).

    It keeps what is published on change only (the mode, the plan) between calls, so one
    builder serves one stream of records, in order.

    Parameters
    ----------
    robot
        The robot (wheel tread, transducers).
    """

    def __init__(self, robot: RobotInfo) -> None:
        self.robot = robot
        self._topics = [sonar_topic(m) for m in robot.mounts]
        self._frames = [sonar_frame(m) for m in robot.mounts]
        self._mode: tuple[str, str] | None = None
        self._plan: Any = None
        self._cycle = 0
        self._ranges: list[float | None] = []

    def cycle(self, log_time: int, rec: TelemetryRecord) -> list[Message]:
        """The messages of one cycle's record."""
        ns = log_time
        out: list[Message] = []
        if rec.plan is not None and rec.plan is not self._plan:
            self._plan = rec.plan
            out += plan_messages(ns, rec.t, rec.plan)
        mode = (rec.mode, rec.reason)
        if mode != self._mode:
            self._mode = mode
            out.append(Message("/mode", ns, {"monotonic": rec.t, "mode": rec.mode,
                                             "reason": rec.reason}))
            if rec.mode in ("fault", "estop"):
                out.append(Message("/faults", ns, {
                    "timestamp": _stamp(ns), "level": 4 if rec.mode == "fault" else 3,
                    "message": f"{rec.mode}: {rec.reason}", "name": "yamabico.daemon",
                    "file": "", "line": 0}))
        est = rec.est
        odom = rec.odom if rec.odom is not None else est
        # map -> odom is what the corrections moved the estimate away from odometry.
        phi = est.theta - odom.theta
        c, s = math.cos(phi), math.sin(phi)
        tx = est.x - (c * odom.x - s * odom.y)
        ty = est.y - (s * odom.x + c * odom.y)
        out.append(Message("/cycle", ns, {"cycle": self._cycle, "monotonic": rec.t,
                                          "mode": rec.mode}))
        self._cycle += 1
        out.append(Message("/tf", ns, {"transforms": [
            _transform(ns, "map", "odom", tx, ty, phi),
            _transform(ns, "odom", "base_link", odom.x, odom.y, odom.theta)]}))
        out.append(Message("/pose/estimate", ns, _pose_in_frame(ns, "map", est)))
        if rec.true is not None:
            out.append(Message("/pose/true", ns, _pose_in_frame(ns, "map", rec.true)))
        if rec.ref is not None:
            out.append(Message("/pose/reference", ns, _pose_in_frame(ns, "map", rec.ref)))
        out.append(Message("/odom", ns, _pose_in_frame(ns, "odom", odom)))
        stamp = _stamp(ns)
        last = self._ranges
        for i, (topic, frame, r) in enumerate(zip(self._topics, self._frames, rec.sonar,
                                                   strict=False)):
            # A ring repeats its latest scan between pings: publish each new range once.
            if i < len(last) and last[i] == r:
                continue
            out.append(Message(topic, ns, {
                "timestamp": stamp, "frame_id": frame, "pose": _IDENTITY,
                "start_angle": 0.0, "end_angle": 0.0,
                "ranges": [] if r is None else [float(r)], "intensities": []}))
        self._ranges = list(rec.sonar)
        w = self.robot.half_tread
        cmd, meas = rec.v_cmd, rec.v_meas
        out.append(Message("/wheels", ns, {
            "monotonic": rec.t,
            "command": {"left": cmd.left, "right": cmd.right},
            "feedback": {"left": meas.left, "right": meas.right},
            "v_command": 0.5 * (cmd.left + cmd.right),
            "v_feedback": 0.5 * (meas.left + meas.right),
            "kappa_command": _kappa(cmd.left, cmd.right, w),
            "kappa_feedback": _kappa(meas.left, meas.right, w)}))
        if rec.correction is not None:
            d = rec.correction
            out.append(Message("/correction", ns, {"monotonic": rec.t, "dx": d.dx, "dy": d.dy,
                                                   "dtheta": d.dtheta}))
        return out

    def log(self, log_time: int, entry: LogEntry) -> Message:
        """The ``/log`` message of a log line."""
        return Message("/log", log_time, {
            "timestamp": _stamp(log_time), "level": _foxglove_level(entry.level),
            "message": entry.message, "name": entry.name, "file": entry.file,
            "line": max(0, entry.line)})

    def operator(self, log_time: int, monotonic: float, event: OperatorEvent) -> Message:
        """The ``/operator`` message of a request over the operator link."""
        return Message("/operator", log_time, {
            "monotonic": monotonic, "request": event.request, "detail": event.detail,
            "accepted": event.accepted, "answer": event.answer,
            "authenticated": event.authenticated})
