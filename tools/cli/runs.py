"""Runs read back for ``yamabico plot`` and ``yamabico view``: an MCAP recording, or a
JSON Lines telemetry file with the map (and net) it ran on.

A recording carries everything: the map (its ``map.json`` attachment), the net's
polylines (``/net``), the plan followed (``/plan/document``), the robot
(``yamabico.robot`` metadata) and every cycle. A telemetry file carries the cycles only:
the map comes from ``--map`` (the net from ``--net`` or built), the plan from ``--plan``
when given, and the robot is the configuration's with the Yamabico-11 sonar ring.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.types import yamabico11_sonars
from planner.query import Plan
from planner.world import MapData, parse_map
from yamabico.recording.model import RobotInfo
from yamabico.recording.reader import RecordingError, read_recording, records_from_jsonl

from .mission import MissionInputs, load_inputs
from .sinks import robot_info

__all__ = ["Run", "is_mcap", "load_run"]

_MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_mcap(path: str | Path) -> bool:
    """Whether a file starts like an MCAP file (else it is read as JSON Lines)."""
    try:
        with Path(path).open("rb") as f:
            return f.read(8) == _MCAP_MAGIC
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None


@dataclass
class Run:
    """A run for a picture.

    Attributes
    ----------
    map_data
        The map.
    net
        The net's polylines ``(n, 2)`` [m], or the smooth net itself.
    plan
        The (first) plan followed, ``None`` when none is known.
    records
        The cycles in the JSON form of :class:`~yamabico.telemetry.TelemetryRecord`.
    robot
        The robot.
    note
        What was missing from a recording cut short, else empty.
    """

    map_data: MapData
    net: Any
    plan: Plan | None
    records: list[dict[str, Any]]
    robot: RobotInfo
    note: str = ""


def _pose(msg: dict[str, Any]) -> list[float]:
    import math

    p, q = msg["pose"]["position"], msg["pose"]["orientation"]
    return [p["x"], p["y"], 2.0 * math.atan2(q["z"], q["w"])]


def _from_mcap(path: Path) -> Run:
    import numpy as np

    rec = read_recording(path)
    robot = rec.robot()
    if "map.json" not in rec.attachments:
        raise RecordingError(f"{path}: the recording has no map.json attachment")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        map_data = parse_map(json.loads(rec.attachments["map.json"][1]), f"{path}:map.json")
    net = [np.array([[p["x"], p["y"]] for p in line["points"]])
           for m in rec.of("/net") for e in m.data["entities"] for line in e["lines"]]
    docs = rec.of("/plan/document")
    plan = Plan.from_json(docs[0].data["plan"], f"{path}:/plan/document") if docs else None
    by_time: dict[str, dict[int, Any]] = {
        t: {m.log_time: m.data for m in rec.of(t)}
        for t in ("/pose/estimate", "/pose/true", "/pose/reference", "/wheels")}
    sonar_topics = [f"/sonar/{m.name}" for m in robot.mounts]
    ranges: list[float | None] = [None] * len(sonar_topics)
    sonar_msgs = sorted(((m.log_time, i, m.data) for i, t in enumerate(sonar_topics)
                         for m in rec.of(t)), key=lambda x: (x[0], x[1]))
    k = 0
    records: list[dict[str, Any]] = []
    for cyc in rec.of("/cycle"):
        lt = cyc.log_time
        while k < len(sonar_msgs) and sonar_msgs[k][0] <= lt:
            _, i, data = sonar_msgs[k]
            ranges[i] = data["ranges"][0] if data["ranges"] else None
            k += 1
        est = by_time["/pose/estimate"].get(lt)
        w = by_time["/wheels"].get(lt)
        if est is None or w is None:
            continue  # the cut of a crash may fall between a cycle's messages
        true = by_time["/pose/true"].get(lt)
        ref = by_time["/pose/reference"].get(lt)
        records.append({
            "t": cyc.data["monotonic"], "mode": cyc.data["mode"],
            "ref": None if ref is None else _pose(ref), "est": _pose(est),
            "true": None if true is None else _pose(true),
            "v_cmd": [w["command"]["left"], w["command"]["right"]],
            "v_meas": [w["feedback"]["left"], w["feedback"]["right"]],
            "sonar": list(ranges), "correction": None})
    if not records:
        raise RecordingError(f"{path}: the recording has no cycles")
    return Run(map_data, net, plan, records, robot, "" if rec.complete else rec.note)


def load_run(path: str | Path, *, map_source: str | None = None, config: str | None = None,
             net: str | None = None, plan: str | None = None) -> tuple[Run, MissionInputs | None]:
    """Read a run (module docstring); the inputs too for a telemetry file.

    Raises
    ------
    RecordingError
        For a file that is neither a recording nor telemetry, or telemetry without
        ``map_source``.
    """
    p = Path(path)
    if is_mcap(p):
        return _from_mcap(p), None
    if map_source is None:
        raise RecordingError(f"{p}: a JSON Lines telemetry file has no map: give --map "
                             "(an MCAP recording from --record has everything)")
    records = records_from_jsonl(p)
    inputs = load_inputs(map_source, config, net)
    the_plan = None
    if plan is not None:
        try:
            the_plan = Plan.from_json(json.loads(Path(plan).read_text(encoding="utf-8")), plan)
        except (OSError, ValueError) as exc:
            raise RecordingError(f"{plan}: cannot read the plan: {exc}") from None
    robot = robot_info(inputs, yamabico11_sonars(), "telemetry")
    return Run(inputs.map_data, inputs.net, the_plan, [r.to_json() for r in records],
               robot), inputs
