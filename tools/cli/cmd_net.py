"""``yamabico build-net`` and ``yamabico net why``: build, save and question smooth nets.

``yamabico build-net --map MAP.json [--config robot.toml] [--method
sensor|freeway|visibility|nominal] --out NET [--plot net.png] [--json]`` builds the smooth
net of a map (spines, junctions, smoothing, graph; for the visibility net the tangent edges
are the spines and the turns round the circles the junctions' turns), writes the net file
and prints a summary; ``--json`` prints exactly one
line ``{"spines": n, "junctions": n, "turns": n, "turns_smoothed": n, "turns_removed":
{reason: n}, "seconds": t}``. ``--map`` also takes a bundled map's name (``office``) or a
ROS ``map_server`` YAML (imported with ``--cell-size``, ``--close-gaps``, ...).

``yamabico net why --net NET --map MAP [--config robot.toml] --junction X,Y [--radius R]
[--json]`` lists every turn at the junctions near a point, with the radius it was smoothed
with or the reason it was removed; ``--json``: ``{"junctions": [{"junction", "x", "y",
"spines", "turns": [{"turn", "incoming", "outgoing", "alpha_deg", "smoothed", "radius_m",
"reason", "detail"}]}]}``.

Handlers return the exit code: 0 on success, 2 on bad input, with one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from planner.config import METHODS, ConfigError, RobotConfig
from planner.errors import MapError
from planner.geometry import Point
from planner.roadmaps import (
    DirectedSpine,
    NetFileError,
    NetMismatchError,
    SmoothNet,
    build_smooth_net,
    load_net,
    save_net,
)
from planner.world import MapData, World

from .cmd_warmup import note_if_compiling
from .common import (
    MissingExtraError,
    add_json_option,
    add_map_option,
    check_picture,
    import_settings,
    json_line,
    load_planner_config,
    read_map,
)
from .common import fail as _fail
from .progress import ProgressBar


def _load_inputs(args: argparse.Namespace) -> tuple[MapData, RobotConfig]:
    data = read_map(args.map, import_settings(args))
    config = load_planner_config(args.config)
    return data, config


def _summary(net: SmoothNet, walls: int, out: Path, config: RobotConfig) -> list[str]:
    st = net.stats()
    removed = sum(st.turns_removed.values())
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(st.turns_removed.items()))
    src = config.limit_sources()
    lim = config.limits()
    return [
        f"wrote {out}: {net.method} net of map {net.map_name!r} ({walls} walls)",
        f"spines: {st.spines}, junctions: {st.junctions}, turns: {st.turns} "
        f"({st.turns_smoothed} smoothed, {removed} removed"
        + (f": {reasons})" if reasons else ")"),
        f"graph: {net.n_nodes} nodes, {net.n_edges} edges; built in {net.seconds:.2f} s",
        f"limits: r0 {lim.r0:g} m, kappa_max {lim.kappa_max:g} 1/m ({src['kappa_max']}), "
        f"kappa_dot_max {lim.kappa_dot_max:g} 1/m^2 ({src['kappa_dot_max']}); "
        f"sonar [{config.sonar.w_min:g}, {config.sonar.w_max:g}] m, w0 {config.sonar.w0:g} m",
    ]


def _cmd_build(args: argparse.Namespace) -> int:
    try:
        if args.plot:
            check_picture(args.plot, job="yamabico build-net")
        data, config = _load_inputs(args)
    except (MapError, ConfigError, ValueError, MissingExtraError) as exc:
        return _fail(str(exc))
    note_if_compiling()
    method = args.method or config.planner.method
    out = Path(args.out)
    t0 = time.perf_counter()
    world = World(data)
    try:
        with ProgressBar(f"smoothing turns ({method})") as bar:
            net = build_smooth_net(world, config, method, progress=bar)
    except ImportError as exc:
        return _fail(f"method {method!r} is not available in this installation ({exc})")
    except ConfigError as exc:  # a robot that fits nowhere in the map
        return _fail(str(exc))
    seconds = time.perf_counter() - t0
    try:
        save_net(net, out)
    except OSError as exc:
        return _fail(f"{out}: cannot write the net ({exc.strerror or exc})")
    if args.plot:
        from .plot import save_net_figure

        try:
            save_net_figure(data, net, Path(args.plot), r0=config.limits().r0)
        except OSError as exc:
            return _fail(f"{args.plot}: cannot write the picture ({exc.strerror or exc})")
    if args.json:
        line = {**net.stats().as_dict(), "seconds": round(seconds, 3)}
        print(json.dumps(line, separators=(", ", ": ")))
    else:
        print("\n".join(_summary(net, len(world.walls), out, config)))
    return 0


def _parse_point(text: str) -> Point:
    parts = text.split(",")
    if len(parts) != 2:
        raise ValueError(f"--junction must be X,Y in metres, got {text!r}")
    try:
        x, y = (float(p) for p in parts)
    except ValueError as exc:
        raise ValueError(f"--junction must be X,Y in metres, got {text!r}") from exc
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"--junction must be finite, got {text!r}")
    return Point(x, y)


def _ds_name(ds: DirectedSpine) -> str:
    """``spine 3+`` (a -> b) or ``spine 3-`` (b -> a)."""
    return f"spine {ds.spine}{'+' if ds.forward else '-'}"


def _turn_line(net: SmoothNet, turn_index: int) -> str:
    turn = net.spine_net.turns[turn_index]
    deg = math.degrees(turn.alpha)

    head = (
        f"  turn {turn_index}: {_ds_name(turn.incoming)} -> {_ds_name(turn.outgoing)}, "
        f"{deg:+.0f} deg"
    )
    rec = net.smoothed(turn_index)
    if rec is not None:
        return (
            f"{head}: smoothed, r = {rec.radius:.3f} m "
            f"({rec.method}, {len(rec.spirals)} spiral(s))"
        )
    why = net.why_removed(turn=turn_index)
    if why:
        return f"{head}: removed, {why[0].reason}: {why[0].detail}"
    return f"{head}: unknown"


def _junction_json(net: SmoothNet, j: int) -> dict[str, Any]:
    junction = net.spine_net.junctions[j]
    turns = []
    for t in (t for t in net.spine_net.turns if t.junction == j):
        rec = net.smoothed(t.index)
        why = net.why_removed(turn=t.index) if rec is None else []
        turns.append({
            "turn": t.index, "incoming": _ds_name(t.incoming), "outgoing": _ds_name(t.outgoing),
            "alpha_deg": math.degrees(t.alpha),
            "smoothed": rec is not None,
            "radius_m": rec.radius if rec is not None else None,
            "reason": why[0].reason if why else None,
            "detail": why[0].detail if why else None,
        })
    return {"junction": j, "x": junction.point.x, "y": junction.point.y,
            "spines": [junction.spine_i, junction.spine_j], "turns": turns}


def _cmd_why(args: argparse.Namespace) -> int:
    try:
        point = _parse_point(args.junction)
    except ValueError as exc:
        return _fail(str(exc))
    if not (args.radius > 0 and math.isfinite(args.radius)):
        return _fail(f"--radius must be a positive number of metres, got {args.radius}")
    try:
        data, config = _load_inputs(args)
        net = load_net(args.net, data, config)
    except (MapError, ConfigError, NetMismatchError, NetFileError, ValueError) as exc:
        return _fail(str(exc))
    found = net.junctions_near(point, args.radius)
    if not found:
        near = net.junctions_near(point, math.inf)
        hint = ""
        if near:
            p = net.spine_net.junctions[near[0]].point
            hint = f"; the nearest is at {p.x:.3f},{p.y:.3f}"
        return _fail(
            f"no junction within {args.radius:g} m of {point.x:g},{point.y:g}{hint}"
        )
    if args.json:
        print(json_line({"junctions": [_junction_json(net, j) for j in found]}))
        return 0
    lines = []
    for j in found:
        junction = net.spine_net.junctions[j]
        turns = [t.index for t in net.spine_net.turns if t.junction == j]
        n_removed = len(net.why_removed(junction=j))
        lines.append(
            f"junction {j} at {junction.point.x:.3f},{junction.point.y:.3f} (spines "
            f"{junction.spine_i} x {junction.spine_j}): {len(turns)} turns, "
            f"{len(turns) - n_removed} smoothed, {n_removed} removed"
        )
        lines.extend(_turn_line(net, t) for t in turns)
    print("\n".join(lines))
    return 0


def _add_inputs(p: argparse.ArgumentParser) -> None:
    add_map_option(p)
    p.add_argument("--config", metavar="robot.toml", help="robot configuration (TOML)")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``build-net`` command and the ``net why`` sub-command.

    Parameters
    ----------
    subparsers
        The sub-command table of the ``yamabico`` parser.
    """
    build = subparsers.add_parser(
        "build-net",
        help="build and save the smooth net of a map",
        description=(
            "Build the smooth net of a map (spines, junctions, cubic-spiral smoothing of "
            "every turn, the graph) and write it to a net file."
        ),
    )
    _add_inputs(build)
    build.add_argument(
        "--method",
        choices=METHODS,
        help=(
            "global layer method: the spine nets 'sensor' and 'freeway', the 'visibility' "
            "net or the 'nominal' configuration net (default: [planner] method of the "
            "config, 'sensor')"
        ),
    )
    build.add_argument("--out", required=True, metavar="NET", help="net file to write")
    build.add_argument("--plot", metavar="PNG", help="also draw the net to this picture")
    build.add_argument(
        "--json", action="store_true", help="print one JSON line of counts instead"
    )
    build.set_defaults(func=_cmd_build)

    net = subparsers.add_parser(
        "net", help="question a smooth net", description="Question a saved smooth net."
    )
    sub = net.add_subparsers(dest="net_command", metavar="SUBCOMMAND")
    sub.required = True
    why = sub.add_parser(
        "why",
        help="why the turns near a point were removed",
        description="List the turns at the junctions near a point: smoothed, or why not.",
    )
    why.add_argument("--net", required=True, metavar="NET", help="net file")
    _add_inputs(why)
    why.add_argument(
        "--junction", required=True, metavar="X,Y",
        help="point [m]; write --junction=-1,2 when X is negative",
    )
    why.add_argument(
        "--radius", type=float, default=0.5, metavar="M",
        help="look for junctions within this distance [m] (default 0.5)",
    )
    add_json_option(why, "the junctions and their turns")
    why.set_defaults(func=_cmd_why)
