"""``yamabico plot RUN --out mission.png``: the picture of ``sim --plot``, from any run.

``RUN`` is an MCAP recording (``--record``: of a simulation or of a real robot) or a JSON
Lines telemetry file (``--telemetry``; then ``--map`` is needed, ``--net``, ``--config``
and ``--plan`` are optional): see :mod:`tools.cli.runs`. The picture is
:func:`tools.cli.plot.save_mission_figure`'s: the map, the net, the plan by piece, the
true and estimated trajectories and the sonar hits above, speed and curvature below.
Exit code 0, or 2 with one line on stderr.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from planner.config import ConfigError
from planner.errors import MapError, PlannerError
from planner.roadmaps import NetFileError, NetMismatchError
from yamabico.errors import YamabicoError

from .common import fail
from .runs import load_run


def _cmd_plot(args: argparse.Namespace) -> int:
    from .plot import save_mission_figure

    try:
        run, _ = load_run(args.run, map_source=args.map, config=args.config, net=args.net,
                          plan=args.plan)
    except ImportError as exc:
        return fail(f"reading an MCAP recording needs the project's 'record' extra: {exc}")
    except (YamabicoError, MapError, ConfigError, NetMismatchError, NetFileError,
            PlannerError, ValueError) as exc:
        return fail(str(exc))
    r = run.robot
    last = run.records[-1]
    title = (f"{run.map_data.name}: {r.source or 'run'} of {last['t'] - run.records[0]['t']:.1f} "
             f"s, final mode {last['mode']}" + (f" [{run.note}]" if run.note else ""))
    try:
        save_mission_figure(run.map_data, run.net, run.plan, run.records, Path(args.out),
                            half_tread=r.half_tread, mounts=r.mounts, r0=r.r0,
                            v_limits=(r.v_reverse, r.v_cruise), kappa_max=r.kappa_max,
                            title=title)
    except OSError as exc:
        return fail(f"{args.out}: cannot write the picture ({exc.strerror or exc})")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``plot`` command."""
    p = subparsers.add_parser(
        "plot", help="draw a run (an MCAP recording or JSON Lines telemetry)",
        description="Draw a run as 'yamabico sim --plot' does, from an MCAP recording "
                    "(--record) or a JSON Lines telemetry file (--telemetry, with --map).")
    p.add_argument("run", metavar="RUN", help="run.mcap or telemetry.jsonl")
    p.add_argument("--out", required=True, metavar="FILE", help="the picture (PNG)")
    p.add_argument("--map", metavar="MAP", help="the map of a telemetry file")
    p.add_argument("--net", metavar="NET", help="its net file (default: built)")
    p.add_argument("--config", metavar="robot.toml", help="the robot configuration")
    p.add_argument("--plan", metavar="plan.json", help="the plan followed (telemetry only)")
    p.set_defaults(func=_cmd_plot)
