"""Fingerprints of simulated missions, for checking that a change keeps what they do.

Runs missions as ``yamabico sim`` runs them (in process, virtual time, sonar correction
on, ideal robot) and reduces each to a JSON fingerprint: the mission summary without its
wall-clock figures, the true and estimated end poses, the collisions, and the telemetry
(the number of records, sums over every record's numbers, and every 100th record whole).
A change to the simulation or to the daemon's cycle that only makes them faster keeps
every number to within floating point; :func:`compare` says where two fingerprints part.

The missions: the demo mission of ``make demo`` (bundled office, meeting room -> office
N5), run with and without a telemetry sink (a cycle must not behave differently because
somebody listens), and, where ``../shared/data/ros-maps`` is present, the first seeded
query of ``python -m tools.bench realmaps`` on the TurtleBot3 office (imported with
``--cell-size 0.1 --close-gaps 0.15``).

How close is "within floating point"? These missions amplify rounding: an encoder count
(0.1 mm) that rounds the other way moves the estimate, the tracker answers, and the end
pose moves by tens of micrometres. ``--nudge`` runs every mission with the simulated
robot's true start moved by one ulp in x (the plan and the daemon's estimate unchanged)
and prints how many numbers then differ at a few tolerances: that is the missions' own
floating-point noise, the scale a change that only reorders arithmetic is measured against.

``python -m tools.dev.sim_identity --out FILE [--compare OLD_FILE] [--nudge]``
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from planner.curves import r_min_circle
from planner.geometry import Pose
from planner.world import ImportSettings
from sim_hal.robot import SimRobot
from tools.bench.queries import random_queries
from tools.bench.realmaps import CELL_SIZE, CLOSE_GAPS, MAPS, MAPS_DIR
from tools.cli.cmd_demo import demo_mission
from tools.cli.mission import MissionInputs, load_inputs, run_mission
from yamabico.telemetry import MemoryTelemetry

#: Summary keys that measure the host, not the mission.
WALL_KEYS = ("wall_s", "plan_s")
#: Every this many telemetry records one is kept whole.
KEEP_EVERY = 100
#: The map of the real-map mission (a name of :data:`tools.bench.realmaps.MAPS`).
REAL_MAP = "turtlebot3 office"
#: The tolerances ``--compare`` reports the number of differences at.
TOLERANCES = (0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3)


@contextlib.contextmanager
def nudged_start() -> Iterator[None]:
    """Meanwhile every new simulated robot starts one ulp east of where it is asked to."""
    init = SimRobot.__init__

    def nudged(self: SimRobot, world: Any, start: Pose, *args: Any, **kwargs: Any) -> None:
        init(self, world, Pose(math.nextafter(start.x, math.inf), start.y, start.theta),
             *args, **kwargs)

    SimRobot.__init__ = nudged  # type: ignore[method-assign]
    try:
        yield
    finally:
        SimRobot.__init__ = init  # type: ignore[method-assign]


def _pose(p: Pose) -> list[float]:
    return [p.x, p.y, p.theta]


def _numbers(value: Any) -> Iterator[float]:
    """Every number inside a record's JSON, in order (``None`` counts as nothing)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return
    if isinstance(value, int | float):
        yield float(value)
        return
    if isinstance(value, list | tuple):
        for v in value:
            yield from _numbers(v)
        return
    if isinstance(value, dict):
        for v in value.values():
            yield from _numbers(v)


def _telemetry(records: list[dict[str, Any]]) -> dict[str, Any]:
    sums: dict[str, float] = {}
    modes: dict[str, int] = {}
    for rec in records:
        modes[rec["mode"]] = modes.get(rec["mode"], 0) + 1
        for key, value in rec.items():
            nums = list(_numbers(value))
            if nums:
                sums[key] = sums.get(key, 0.0) + math.fsum(nums)
    return {"records": len(records), "modes": modes, "sums": sums,
            "kept": records[::KEEP_EVERY]}


async def fingerprint(
    inputs: MissionInputs, start: Pose, goal: Pose, *, telemetry: bool = True
) -> dict[str, Any]:
    """One mission's fingerprint (module docstring)."""
    sink = MemoryTelemetry() if telemetry else None
    result = await run_mission(inputs, start, goal, telemetry=sink)
    summary = {k: v for k, v in result.summary.items() if k not in WALL_KEYS}
    out: dict[str, Any] = {
        "summary": summary,
        "true_end": _pose(result.backends.robot.true_pose),
        "estimate_end": _pose(result.daemon.estimate),
        "collisions": [[c.time, *_pose(c.pose), c.clearance]
                       for c in result.backends.robot.collisions],
    }
    if sink is not None:
        out["telemetry"] = _telemetry([r.to_json() for r in sink.records])
    return out


def real_map_path() -> Path:
    """The YAML of the real-map mission's map (it may be absent)."""
    return MAPS_DIR / dict(MAPS)[REAL_MAP]


def real_map_inputs() -> tuple[MissionInputs, Pose, Pose]:
    """Inputs, start and goal of the real-map mission (its map must be present)."""
    settings = ImportSettings(cell_size=CELL_SIZE, close_gaps=CLOSE_GAPS)
    inputs = load_inputs(str(real_map_path()), map_settings=settings)
    kappa_max = inputs.config.robot_config.limits().kappa_max
    q = random_queries(inputs.world, 1, 0, clearance=r_min_circle(kappa_max))[0]
    return inputs, q.start, q.goal


def fingerprints() -> dict[str, Any]:
    """The fingerprints of every mission whose map is present."""
    office = load_inputs("office")
    start, goal = demo_mission()
    out = {
        "demo": asyncio.run(fingerprint(office, start, goal)),
        "demo_no_sink": asyncio.run(fingerprint(office, start, goal, telemetry=False)),
    }
    if real_map_path().is_file():
        inputs, s, g = real_map_inputs()
        out["turtlebot3_office"] = asyncio.run(fingerprint(inputs, s, g))
    return out


def compare(old: Any, new: Any, *, rel: float = 1e-9, abs_tol: float = 1e-9,
            where: str = "") -> list[str]:
    """Where ``new`` differs from ``old``: numbers beyond ``rel`` [-] and ``abs_tol``, any
    other value at all; an empty list when they agree."""
    if isinstance(old, bool) or isinstance(new, bool) or old is None or new is None \
            or isinstance(old, str) or isinstance(new, str):
        return [] if old == new else [f"{where}: {old!r} -> {new!r}"]
    if isinstance(old, int | float) and isinstance(new, int | float):
        if math.isclose(old, new, rel_tol=rel, abs_tol=abs_tol):
            return []
        return [f"{where}: {old!r} -> {new!r}"]
    if isinstance(old, dict) and isinstance(new, dict):
        diffs = [f"{where}.{k}: missing" for k in old if k not in new]
        diffs += [f"{where}.{k}: new" for k in new if k not in old]
        for k in old:
            if k in new:
                diffs += compare(old[k], new[k], rel=rel, abs_tol=abs_tol, where=f"{where}.{k}")
        return diffs
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return [f"{where}: length {len(old)} -> {len(new)}"]
        diffs = []
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            diffs += compare(a, b, rel=rel, abs_tol=abs_tol, where=f"{where}[{i}]")
        return diffs
    return [f"{where}: {old!r} -> {new!r}"]


def main(argv: list[str] | None = None) -> int:
    """Write the fingerprints; with ``--compare``, exit 1 when they differ from the old."""
    ap = argparse.ArgumentParser(prog="python -m tools.dev.sim_identity")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--compare", type=Path, default=None)
    ap.add_argument("--nudge", action="store_true",
                    help="start the simulated robots one ulp east (module docstring)")
    args = ap.parse_args(argv)
    with nudged_start() if args.nudge else contextlib.nullcontext():
        prints = fingerprints()
    args.out.write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
    if args.compare is None:
        return 0
    old = json.loads(args.compare.read_text())
    new = json.loads(args.out.read_text())
    for tol in TOLERANCES:
        print(f"at {tol:g}: {len(compare(old, new, rel=tol, abs_tol=tol))} difference(s)")
    diffs = compare(old, new)
    for d in diffs[:20]:
        print(d)
    return 1 if diffs else 0


if __name__ == "__main__":
    raise SystemExit(main())
