"""``yamabico demo``: the pictures of ``make demo``.

The demo is a mission: ``yamabico sim`` (:mod:`.cmd_sim`) runs the daemon and the
simulated robot in virtual time on the bundled office, from the meeting room (south side,
facing west) to office N5 (north side), both spots taken from the office's own
description (:func:`planner.world.office.office_layout`). It prints the mission's one-line
JSON summary and writes ``out/demo.png`` (map, net, planned path, true and estimated
trajectories, sonar hits; speed and curvature over time) and the telemetry
``out/demo_telemetry.jsonl``.

The earlier pictures stay, as they are cheap: the map with its C-space margin
(``office_map.png``) and a hand-built room-to-room path out of the planner's segments
(``demo_path.png``, ``demo_plan.json``) — a reversal out of the start, a smooth C2 middle
of lines and cubic spirals at the smallest radius the limits allow, and a final arc,
checked by the validator before it is drawn (a violation is reported, never drawn as if it
were fine). It prints the mission's summary, the hand-built path's and the files written,
as three lines of text, or with ``--json`` as one JSON line ``{"mission": <the summary of
yamabico sim --json>, "hand_built_path": {"length_m", "reversals", "violations"},
"files": [...]}``. It needs the ``plot`` extra (checked before the mission runs). Exit
code: the mission's (0 when it arrived without a collision).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path as FsPath
from typing import Any

from planner.config import load_config
from planner.curves import (
    ArcSpec,
    CubicSpiral,
    LineSpec,
    Path,
    Piece,
    SpiralSpec,
    r_min_turn,
    validate,
)
from planner.geometry import Pose
from planner.limits import Limits
from planner.query import Plan
from planner.world import World, load_map
from planner.world.office import office_layout

from .cmd_sim import SimOutcome, summary_text
from .common import MissingExtraError, add_json_option, fail, json_line, require_extra


def demo_path(limits: Limits) -> Path:
    """A room-to-room path on the bundled office, from the office's own description.

    From the meeting room (south side) out of its door, east along the corridor's centre
    line and into office N5 (north side). The start faces west, so the robot first backs
    up on a minimum-radius arc to face its door; the middle is one smooth forward piece;
    a final forward arc ends at the goal.
    """
    layout = office_layout()
    rooms = {room.name: room for room in layout.rooms}
    corridor = layout.corridors[0]
    y_mid = 0.5 * (corridor.y0 + corridor.y1)
    door_a = rooms["meeting room"].doors[0].opening
    door_b = rooms["office N5"].doors[0].opening
    xa = 0.5 * (door_a.x0 + door_a.x1)
    xb = 0.5 * (door_b.x0 + door_b.x1)
    radius = 1.0 / limits.kappa_max
    # Backing up with heading pi and curvature kappa > 0 swings the rear to the right:
    # the robot ends facing north, radius to the east and radius to the south of S.
    start = Pose(xa - radius, y_mid - 3.1, math.pi)
    quarter = 0.5 * math.pi
    out = Piece.chain(start, -1, [ArcSpec(quarter * radius, limits.kappa_max)])
    s0 = out.end
    r_turn = r_min_turn(quarter, limits.kappa_max, limits.kappa_dot_max)
    right = CubicSpiral.from_radius(r_turn, -quarter)
    left = CubicSpiral.from_radius(r_turn, quarter)
    g0_y = door_b.y1 + 1.6
    middle = Piece.chain(
        s0,
        1,
        [
            LineSpec(y_mid - r_turn - s0.y),
            SpiralSpec(right),
            LineSpec(xb - r_turn - (xa + r_turn)),
            SpiralSpec(left),
            LineSpec(g0_y - (y_mid + r_turn)),
        ],
        smooth=True,
    )
    final = Piece.chain(middle.end, 1, [ArcSpec(0.6, limits.kappa_max)])
    return Path((out, middle, final))


def demo_mission() -> tuple[Pose, Pose]:
    """Start and goal of the demo mission: meeting room (facing west) -> office N5 [m, rad]."""
    rooms = {r.name: r for r in office_layout().rooms}
    s, g = rooms["meeting room"].free_point, rooms["office N5"].free_point
    return Pose(s.x, s.y - 1.5, math.pi), Pose(g.x, g.y + 2.0, 0.5 * math.pi)


def _pose_arg(p: Pose) -> str:
    return f"{p.x:.3f},{p.y:.3f},{math.degrees(p.theta):.1f}"


def run_demo_mission(out_dir: FsPath) -> SimOutcome:
    """Run ``yamabico sim`` for the demo mission, writing the picture and telemetry."""
    from . import cmd_sim

    parser = argparse.ArgumentParser(prog="yamabico")
    cmd_sim.register(parser.add_subparsers())
    start, goal = demo_mission()
    args = parser.parse_args([
        "sim", "--map", "office", f"--start={_pose_arg(start)}", f"--goal={_pose_arg(goal)}",
        "--telemetry", str(out_dir / "demo_telemetry.jsonl"),
        "--plot", str(out_dir / "demo.png"),
    ])
    return cmd_sim.simulate(args, quiet=True)


def _run(args: argparse.Namespace) -> int:
    try:
        require_extra("plot", "yamabico demo")
    except MissingExtraError as exc:
        return fail(str(exc))
    from .plot import save_map_figure, save_path_figure

    out_dir = FsPath(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return fail(f"{out_dir}: cannot make the folder ({exc.strerror or exc})")
    mission = run_demo_mission(out_dir)
    if mission.summary is None:
        return mission.code  # bad input, already reported
    limits = load_config(None).limits()
    office = load_map("office")
    world = World(office)
    written = [save_map_figure(office, out_dir / "office_map.png", r0=limits.r0)]

    path = demo_path(limits)
    violations = validate(path, world, limits)
    if violations:
        v = violations[0]
        return fail(f"demo path: {len(violations)} violation(s), the first {v.kind.name} at "
                    f"s = {v.s:.3f} m: {v.detail}")
    plan = Plan.ok(
        path.start, path.end, path.pieces[1].start, path.pieces[1].end, path, path.length, limits
    )
    plan_file = out_dir / "demo_plan.json"
    plan_file.write_text(json.dumps(plan.to_json()) + "\n")
    written.append(plan_file)
    written.append(
        save_path_figure(
            office,
            path,
            limits,
            out_dir / "demo_path.png",
            title=(
                f"office: meeting room -> office N5, {path.length:.2f} m, "
                f"{path.reversals} reversal, validated (r0 {limits.r0} m)"
            ),
        )
    )
    files = [str(out_dir / "demo.png"), str(out_dir / "demo_telemetry.jsonl"),
             *(str(p) for p in written)]
    if args.json:
        print(json_line({
            "mission": mission.summary,
            "hand_built_path": {"length_m": path.length, "reversals": path.reversals,
                                "violations": 0},
            "files": files,
        }))
    else:
        print(f"mission: {summary_text(mission.summary)}")
        print(f"hand-built path: {path.length:.2f} m, {path.reversals} reversal, validated")
        print("wrote " + ", ".join(files))
    return mission.code


def register(subparsers: Any) -> None:
    """Add the ``demo`` command."""
    p = subparsers.add_parser(
        "demo", help="run a simulated mission on the bundled office and draw it"
    )
    p.add_argument("--out", default="out", help="folder for the pictures (default: out)")
    add_json_option(p, "the mission's summary and the files written")
    p.set_defaults(func=_run)
