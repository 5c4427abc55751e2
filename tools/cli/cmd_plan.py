"""``yamabico plan``: plan one query from a start pose to a goal pose on a map.

``yamabico plan --map MAP.json [--net NET] [--config robot.toml] [--method
sensor|freeway|visibility|nominal] --start X,Y,THETA_DEG --goal X,Y,THETA_DEG [--cost
sonar|length] [--out plan.json] [--plot plan.png]``

``--cost`` defaults to the config's ``[cost] model`` (``sonar``), the cost the daemon
drives with.

The smooth net is loaded from ``--net`` (it must have been built for this map and these
parameters: a stale net is refused with the rebuild command; with ``--method`` it must also
have been built with that method) or, without ``--net``, built on the spot with
``--method`` (default: ``[planner] method`` of the config), with a progress bar on a
terminal. The query planner
(:class:`planner.query.QueryPlanner`) then finds the path S -> S0 -> G0 -> G. ``--map``
also takes a bundled map's name (``office``).

Poses are ``X,Y,THETA`` with X and Y in metres and THETA in **degrees** (the plan JSON
holds radians). A pose starting with a minus sign must be written with ``=``, as
``--start=-1,2,90``, or the shell word is taken for an option.

Output: the plan JSON contract of :mod:`planner.query.plan_json` to ``--out`` (also for
``no_path``, whose document carries the reason), the picture of
:func:`tools.cli.plot.save_plan_figure` to ``--plot``, and one summary line on stdout::

    status ok, length 23.412 m, cost 31.204, reversals 1, non-cusp stops 0, seconds 0.013

(``cost -`` for no path; ``reversals`` counts the cusps, ``non-cusp stops`` the other
stops between pieces; ``seconds`` is the query's planning time, without loading or
building the net). Exit code 0 for a path; 2 for no path (``no path: <reason>`` on
stderr, after the summary line) and for bad input (``error: <message>`` on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

from planner.config import METHODS, ConfigError, RobotConfig, load_config
from planner.errors import InvariantError, MapError, PlannerError
from planner.geometry import Pose
from planner.query import Plan, QueryPlanner
from planner.roadmaps import NetFileError, NetMismatchError, SmoothNet, build_smooth_net, load_net
from planner.world import MapData, World, load_map
from tools.cli.common import fail as _fail
from tools.cli.progress import ProgressBar

COSTS = ("length", "sonar")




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


def _load_inputs(args: argparse.Namespace) -> tuple[MapData, RobotConfig]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # merges are listed by 'yamabico map check'
        data = load_map(args.map)
    config = load_config(args.config)
    return data, config


class MethodMismatchError(NetMismatchError):
    """``--net`` was built with another method than ``--method`` asks for."""


def _net(args: argparse.Namespace, world: World, config: RobotConfig) -> SmoothNet:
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
    with ProgressBar(f"building the net ({method})") as bar:
        return build_smooth_net(world, config, method, progress=bar)


def _write_json(plan: Plan, out: Path) -> None:
    text = json.dumps(plan.to_json(), allow_nan=False)
    out.write_text(text + "\n", encoding="utf-8")


def _cmd_plan(args: argparse.Namespace) -> int:
    try:
        start = parse_pose(args.start, "--start")
        goal = parse_pose(args.goal, "--goal")
    except ValueError as exc:
        return _fail(str(exc))
    try:
        data, config = _load_inputs(args)
        world = World(data)
        net = _net(args, world, config)
        planner = QueryPlanner(world, net, config)
    except (MapError, ConfigError, NetMismatchError, NetFileError) as exc:
        return _fail(str(exc))
    except ImportError as exc:
        return _fail(f"method {args.method!r} is not available in this installation ({exc})")
    t0 = time.perf_counter()
    try:
        plan = planner.plan(start, goal, cost=args.cost)
    except InvariantError:
        raise  # a bug in the planner, never bad input: keep the traceback
    except (PlannerError, ValueError) as exc:
        return _fail(str(exc))
    seconds = time.perf_counter() - t0
    if args.out:
        out = Path(args.out)
        try:
            _write_json(plan, out)
        except OSError as exc:
            return _fail(f"{out}: cannot write the plan ({exc.strerror or exc})")
    if args.plot:
        from tools.cli.plot import save_plan_figure

        try:
            save_plan_figure(data, net, plan, Path(args.plot))
        except OSError as exc:
            return _fail(f"{args.plot}: cannot write the picture ({exc.strerror or exc})")
    print(summary_line(plan, seconds))
    if plan.status != "ok":
        print(f"no path: {' '.join(str(plan.reason).split())}", file=sys.stderr)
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
        help="plan a path from a start pose to a goal pose",
        description=(
            "Plan a path S -> S0 -> G0 -> G on a map: end portions onto and off the smooth "
            "net, and a graph search over it. Poses are X,Y,THETA with X, Y in metres and "
            "THETA in degrees; write a pose that starts with a minus sign with '=', as "
            "--start=-1,2,90. Exit code 0 for a path, 2 for no path or bad input."
        ),
    )
    p.add_argument(
        "--map", required=True, metavar="MAP", help="map file (JSON) or a bundled map's name"
    )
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
    p.add_argument(
        "--start", required=True, metavar="X,Y,THETA_DEG",
        help="start pose [m, m, deg]; write --start=-1,2,90 when X is negative",
    )
    p.add_argument(
        "--goal", required=True, metavar="X,Y,THETA_DEG",
        help="goal pose [m, m, deg]; write --goal=-1,2,90 when X is negative",
    )
    p.add_argument(
        "--cost", choices=COSTS, default=None,
        help="search cost: the sonar cost c1/c2 of [cost] or the path length (default: "
             "[cost] model of the config, sonar)",
    )
    p.add_argument("--out", metavar="plan.json", help="write the plan JSON document here")
    p.add_argument("--plot", metavar="plan.png", help="draw the plan to this picture")
    p.set_defaults(func=_cmd_plan)
