"""``yamabico plan``: plan a query (or a file of queries) from start poses to goal poses.

``yamabico plan --map MAP [--net NET] [--config robot.toml] [--method
sensor|freeway|visibility|nominal] --start X,Y,THETA_DEG --goal X,Y,THETA_DEG [--cost
sonar|length] [--out FILE [--format json|csv|nav-path]] [--plot plan.png] [--json]``

``--cost`` defaults to the config's ``[cost] model`` (``sonar``), the cost the daemon
drives with.

The smooth net is loaded from ``--net`` (it must have been built for this map and these
parameters: a stale net is refused with the rebuild command; with ``--method`` it must also
have been built with that method) or, without ``--net``, built on the spot with
``--method`` (default: ``[planner] method`` of the config), with a progress bar on a
terminal. The query planner (:class:`planner.query.QueryPlanner`) then finds the path
S -> S0 -> G0 -> G. ``--map`` takes a map file, a bundled map's name (``office``) or a
ROS ``map_server`` YAML (imported with the ``--cell-size``/``--close-gaps``/... options
of ``yamabico map import``).

Poses are ``X,Y,THETA`` with X and Y in metres and THETA in **degrees** (files hold
radians): ``--start 1,2,90``, ``--start=-1,2,-90``, ``--start -1,2,-90`` or ``--start -1 2
-90``. Messages give poses in degrees too.

Output: the plan to ``--out`` in ``--format`` (:mod:`.export`; also for ``no_path``), the
picture of :func:`.plot.save_plan_figure` to ``--plot``, and one summary line on stdout::

    status ok, length 23.412 m, cost 31.204, reversals 1, non-cusp stops 0, seconds 0.013

(``cost -`` for no path; ``reversals`` counts the cusps, ``non-cusp stops`` the other
stops between pieces; ``seconds`` is the query's planning time, without loading or
building the net), or with ``--json`` one JSON line ``{"status", "length_m", "cost",
"reversals", "non_cusp_stops", "seconds", "start", "goal", "reason", "out", "plot"}``
(poses as ``[x, y, theta_deg]``, ``reason`` null for a path). Exit code 0 for a path; 2
for no path (``no path: <reason>`` on stderr, after the summary line) and for bad input
(``error: <message>`` on stderr).
Many queries: ``yamabico plan --map MAP [--net NET] --queries FILE --out-dir DIR`` reads
one query per line, ``X,Y,THETA_DEG X,Y,THETA_DEG`` (start then goal; blank lines and
``#`` comments skipped), prepares the planner once, writes each plan to ``DIR/<i>.json``
(no_path included; ``DIR/<i>.csv`` with ``--format csv``) and prints one JSON line per
query::

    {"i": 0, "line": 3, "status": "ok", "seconds": 0.012, "plan": "DIR/0.json", "reason": null}

``i`` counts the queries from 0, ``line`` is the file's line; ``seconds`` is the query's
planning time alone, as in the single-query summary. The whole file is read first: a
malformed line is refused (exit 2, naming the file and the line) before any planning.
Exit code 0 once every query has its line, whatever their status.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planner.config import METHODS, ConfigError, RobotConfig
from planner.errors import InvariantError, MapError, PlannerError
from planner.geometry import Pose
from planner.query import Plan, QueryPlanner
from planner.roadmaps import NetFileError, NetMismatchError, SmoothNet, build_smooth_net, load_net
from planner.world import MapData, World, is_ros_map

from .cmd_warmup import note_if_compiling
from .common import (
    MissingExtraError,
    UserPose,
    add_json_option,
    add_map_option,
    check_picture,
    fail,
    import_settings,
    json_line,
    load_planner_config,
    parse_pose,
    read_map,
)
from .export import DEFAULT_STEP, FORMATS, write_plan
from .progress import ProgressBar

COSTS = ("length", "sonar")

__all__ = [
    "COSTS",
    "MethodMismatchError",
    "Query",
    "parse_pose",
    "read_queries",
    "register",
    "summary_line",
    "user_units",
]

_NUMBER = r"(?:np\.float64\()?(-?[0-9.eE+-]+|nan|inf|-inf)\)?"
_POSE_REPR = re.compile(rf"Pose\(x={_NUMBER}, y={_NUMBER}, theta={_NUMBER}\)")


def user_units(text: str) -> str:
    """``text`` with every pose the planner wrote (``Pose(x=.., y=.., theta=rad)``) given
    in the command line's units, ``(x, y, theta deg)``."""

    def degrees(m: re.Match[str]) -> str:
        try:
            x, y, theta = (float(g) for g in m.groups())
        except ValueError:
            return m.group(0)
        return str(UserPose(x, y, math.degrees(theta)))

    return _POSE_REPR.sub(degrees, text)


def summary_line(plan: Plan, seconds: float) -> str:
    """The one-line summary: status, length [m], cost, reversals (the cusps), the other
    stops (between pieces driven the same way), planning time [s]."""
    length = plan.path.length if plan.path is not None else 0.0
    reversals = plan.path.reversals if plan.path is not None else 0
    stops = plan.path.non_cusp_stops if plan.path is not None else 0
    cost = "-" if plan.cost is None else f"{plan.cost:.3f}"
    return (
        f"status {plan.status}, length {length:.3f} m, cost {cost}, reversals {reversals}, "
        f"non-cusp stops {stops}, seconds {seconds:.3f}"
    )


def _reason(plan: Plan) -> str | None:
    return None if plan.status == "ok" else user_units(" ".join(str(plan.reason).split()))


class MethodMismatchError(NetMismatchError):
    """``--net`` was built with another method than ``--method`` asks for."""


def _ros_hint(args: argparse.Namespace, exc: Exception) -> str:
    text = str(exc)
    if isinstance(exc, NetMismatchError) and is_ros_map(args.map):
        text += ("; a ROS map must be imported with the same --cell-size, --close-gaps, "
                 "--min-speck and --unknown-free as when the net was built")
    return text


def load_net_for(args: argparse.Namespace, world: World, config: RobotConfig) -> SmoothNet:
    """The net of ``--net`` (checked against ``--method``), or one built now."""
    if args.net is not None:
        net = load_net(args.net, world.map_data, config)
        if args.method is not None and net.method != args.method:
            raise MethodMismatchError(
                f"{args.net}: the net was built with the {net.method!r} method, not "
                f"{args.method!r}; rebuild it with: yamabico build-net --map {args.map} "
                f"--method {args.method} --out {args.net}, or leave out --method"
            )
        return net
    method = args.method or config.planner.method
    note_if_compiling()
    with ProgressBar(f"building the net ({method})") as bar:
        return build_smooth_net(world, config, method, progress=bar)


@dataclass(frozen=True)
class Query:
    """One line of a queries file.

    Parameters
    ----------
    line
        The line's number in the file (from 1).
    start, goal
        The poses ([m], [m], [rad]).
    """

    line: int
    start: Pose
    goal: Pose


def read_queries(path: str) -> list[Query]:
    """Every query of a file of ``X,Y,THETA_DEG X,Y,THETA_DEG`` lines.

    Raises
    ------
    ValueError
        Naming the file, the line and what is wrong with it; or that it cannot be read.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the queries ({exc})") from None
    queries: list[Query] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        words = body.split()
        where = f"{path}: line {number}"
        if len(words) != 2:
            raise ValueError(
                f"{where}: expected 'X,Y,THETA_DEG X,Y,THETA_DEG' (start then goal), got "
                f"{body!r}"
            )
        try:
            start = parse_pose(words[0], "the start")
            goal = parse_pose(words[1], "the goal")
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        queries.append(Query(number, start, goal))
    if not queries:
        raise ValueError(f"{path}: no query in the file")
    return queries


def _check_args(args: argparse.Namespace) -> None:
    """Refuse bad combinations and values before any work."""
    if args.queries is not None:
        for option, value in (("--start", args.start), ("--goal", args.goal),
                              ("--out", args.out), ("--plot", args.plot)):
            if value is not None:
                raise ValueError(f"{option} is for one query; --queries takes its poses "
                                 "from the file and writes into --out-dir")
        if args.out_dir is None:
            raise ValueError("--queries needs --out-dir DIR for the plans")
        if args.json:
            raise ValueError("--queries always prints one JSON line per query; leave out "
                             "--json")
    else:
        if args.out_dir is not None:
            raise ValueError("--out-dir goes with --queries")
        for option, value in (("--start", args.start), ("--goal", args.goal)):
            if value is None:
                raise ValueError(f"{option} X,Y,THETA_DEG is required (or --queries FILE)")
    if args.format != "json" and args.out is None and args.queries is None:
        raise ValueError(f"--format {args.format} is the format of --out; give --out FILE")
    if not (math.isfinite(args.sample_step) and args.sample_step > 0.0):
        raise ValueError(f"--sample-step must be positive [m], got {args.sample_step}")
    if not math.isfinite(args.stamp) or args.stamp < 0.0:
        raise ValueError(f"--stamp must be >= 0 [s], got {args.stamp}")


def _prepare(args: argparse.Namespace) -> tuple[MapData, RobotConfig, SmoothNet, QueryPlanner]:
    data = read_map(args.map, import_settings(args))
    config = load_planner_config(args.config)
    world = World(data)
    net = load_net_for(args, world, config)
    note_if_compiling()
    return data, config, net, QueryPlanner(world, net, config)


def _export_options(args: argparse.Namespace) -> dict[str, Any]:
    return {"step": args.sample_step, "frame_id": args.frame_id, "stamp": args.stamp}


def _plan_one(planner: QueryPlanner, start: Pose, goal: Pose, cost: str) -> tuple[Plan, float]:
    t0 = time.perf_counter()
    plan = planner.plan(start, goal, cost=cost)
    return plan, time.perf_counter() - t0


def _run_queries(args: argparse.Namespace, queries: list[Query], config: RobotConfig,
                 planner: QueryPlanner) -> int:
    out_dir = Path(args.out_dir)
    suffix = ".csv" if args.format == "csv" else ".json"
    planner.prepare(args.cost)
    for i, q in enumerate(queries):
        try:
            plan, seconds = _plan_one(planner, q.start, q.goal, args.cost)
        except InvariantError:
            raise
        except (PlannerError, ValueError) as exc:
            return fail(f"{args.queries}: line {q.line}: {user_units(str(exc))}")
        out = out_dir / f"{i}{suffix}"
        try:
            write_plan(plan, out, args.format, config, **_export_options(args))
        except OSError as exc:
            return fail(f"{out}: cannot write the plan ({exc.strerror or exc})")
        print(json_line({"i": i, "line": q.line, "status": plan.status,
                         "seconds": round(seconds, 6), "plan": str(out),
                         "reason": _reason(plan)}), flush=True)
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    try:
        _check_args(args)
        queries = read_queries(args.queries) if args.queries is not None else []
        start = parse_pose(args.start, "--start") if args.start is not None else None
        goal = parse_pose(args.goal, "--goal") if args.goal is not None else None
        if args.plot:
            check_picture(args.plot, job="yamabico plan")
        if args.out_dir is not None:
            Path(args.out_dir).mkdir(parents=True, exist_ok=True)
    except MissingExtraError as exc:
        return fail(str(exc))
    except ValueError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"{args.out_dir}: cannot make the folder ({exc.strerror or exc})")
    try:
        data, config, net, planner = _prepare(args)
    except (MapError, ConfigError, NetMismatchError, NetFileError, ValueError) as exc:
        return fail(_ros_hint(args, exc))
    except ImportError as exc:
        return fail(f"method {args.method!r} is not available in this installation ({exc})")
    if queries:
        return _run_queries(args, queries, config, planner)
    assert start is not None and goal is not None
    try:
        plan, seconds = _plan_one(planner, start, goal, args.cost)
    except InvariantError:
        raise  # a bug in the planner, never bad input: keep the traceback
    except (PlannerError, ValueError) as exc:
        return fail(user_units(str(exc)))
    if args.out:
        out = Path(args.out)
        try:
            write_plan(plan, out, args.format, config, **_export_options(args))
        except OSError as exc:
            return fail(f"{out}: cannot write the plan ({exc.strerror or exc})")
    if args.plot:
        from .plot import save_plan_figure

        try:
            save_plan_figure(data, net, plan, Path(args.plot))
        except OSError as exc:
            return fail(f"{args.plot}: cannot write the picture ({exc.strerror or exc})")
    if args.json:
        path = plan.path
        print(json_line({
            "status": plan.status,
            "length_m": path.length if path is not None else None,
            "cost": plan.cost,
            "reversals": path.reversals if path is not None else None,
            "non_cusp_stops": path.non_cusp_stops if path is not None else None,
            "seconds": seconds,
            "start": UserPose.of(start).to_json(),
            "goal": UserPose.of(goal).to_json(),
            "reason": _reason(plan),
            "out": args.out,
            "plot": args.plot,
        }))
    else:
        print(summary_line(plan, seconds))
    if plan.status != "ok":
        print(f"no path: {_reason(plan)}", file=sys.stderr)
        return 2
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``plan`` command.

    Parameters
    ----------
    subparsers
        The sub-command table of the ``yamabico`` parser.
    """
    p = subparsers.add_parser(
        "plan",
        help="plan a path from a start pose to a goal pose (or a file of queries)",
        description=(
            "Plan a path S -> S0 -> G0 -> G on a map: end portions onto and off the smooth "
            "net, and a graph search over it. Poses are X,Y,THETA with X, Y in metres and "
            "THETA in degrees: --start 1,2,90, --start=-1,2,-90, --start -1,2,-90 or "
            "--start -1 2 -90. Exit code 0 for a path, 2 for no path or bad input."
        ),
    )
    add_map_option(p)
    p.add_argument(
        "--net", metavar="NET",
        help="net file from 'yamabico build-net' (default: build the net now)",
    )
    p.add_argument("--config", metavar="robot.toml", help="robot configuration (TOML)")
    p.add_argument(
        "--method", choices=METHODS,
        help=(
            "global layer method of the net built when --net is not given (default: "
            "[planner] method of the config); with --net, the method the net must have"
        ),
    )
    p.add_argument("--start", metavar="X,Y,THETA_DEG", help="start pose [m, m, deg]")
    p.add_argument("--goal", metavar="X,Y,THETA_DEG", help="goal pose [m, m, deg]")
    p.add_argument(
        "--cost", choices=COSTS, default=None,
        help="search cost: the sonar cost c1/c2 of [cost] or the path length (default: "
             "[cost] model of the config, sonar)",
    )
    p.add_argument("--out", metavar="FILE", help="write the plan here (see --format)")
    p.add_argument(
        "--format", choices=FORMATS, default="json",
        help=("format of --out and of --out-dir's files: our plan JSON (default), a CSV of "
              "samples (t,s,x,y,theta,kappa,direction,piece) or a nav_msgs/Path as JSON; "
              "files hold metres, radians and seconds"),
    )
    p.add_argument("--sample-step", type=float, default=DEFAULT_STEP, metavar="M",
                   help=f"spacing of the csv and nav-path samples [m] (default {DEFAULT_STEP})")
    p.add_argument("--frame-id", default="map",
                   help="frame_id of a nav-path (default map)")
    p.add_argument("--stamp", type=float, default=0.0, metavar="S",
                   help="time of a nav-path's start [s] (default 0; each pose is stamped "
                        "with its time along the speed profile after it)")
    p.add_argument("--plot", metavar="plan.png", help="draw the plan to this picture")
    add_json_option(p, "the summary")
    p.add_argument("--queries", metavar="FILE",
                   help="plan every 'X,Y,THETA_DEG X,Y,THETA_DEG' line of FILE (start then "
                        "goal) with one prepared planner; one JSON line per query")
    p.add_argument("--out-dir", metavar="DIR",
                   help="where --queries writes each plan, as DIR/<i>.json")
    p.set_defaults(func=_cmd_plan)
