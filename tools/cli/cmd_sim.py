"""``yamabico sim``: one mission of the daemon and the simulated robot, in virtual time.

``yamabico sim --map MAP.json [--net NET] [--config robot.toml] --start X,Y,THETA_DEG
--goal X,Y,THETA_DEG [--hal sim|sim-can|sim-serial] [--faults SPEC] [--no-sonar-correction]
[--telemetry FILE] [--telemetry-every N] [--plot FILE] [--seed N] [--timeout S]
[--cost sonar|length]`` (``--cost`` defaults to the config's ``[cost] model``, ``sonar``)

The daemon (:class:`yamabico.daemon.Daemon`) runs its loop against the simulated robot
behind the chosen transport (wiring and clocks: :mod:`tools.cli.mission`):

every transport runs in **virtual time**: the physics and the loop step together, as fast
as the host allows. ``sim`` (default) is in process; ``sim-can`` puts the frames on a
python-can virtual bus, read by the CAN backend on the simulation's clock; ``sim-serial``
is the slowest, its bytes still cross real pseudo-terminals.

The mission: the start pose is the robot's true pose and the daemon's initial estimate; the
goal is requested at once and planned from the estimate (the first query is planned before
the loop starts, so planning time does not become simulated standstill). The mission ends
on arrival, on FAULT or ESTOP, on "no path", or ``--timeout`` seconds of the daemon's clock
after the reference ends.

``--faults`` takes :meth:`sim_hal.faults.FaultSet.parse`'s text, e.g.
``frame_loss=0.05,latency=0.002``, ``sonar_dropout=0.2``, ``stuck_encoder=left``.

Output: exactly ONE JSON line on stdout::

    {"arrived": bool, "final_error_m": x, "final_heading_error_deg": x, "collisions": n,
     "max_cross_track_m": x, "rms_cross_track_m": x, "max_wheel_accel": x,
     "sonar_corrections": n, "reversals": n, "non_cusp_stops": n, "virtual_s": x,
     "wall_s": x, ...}

Errors compare the simulator's ground truth with the goal; cross-track errors are the true
pose's lateral offsets from the reference [m]; ``max_wheel_accel`` is the largest
commanded wheel acceleration [m/s^2]; ``virtual_s`` the mission's duration on the daemon's
clock and ``wall_s`` on the host's [s]. Further keys: ``hal``, ``clock`` (``"virtual"`` or
``"real"``), ``mode`` (the daemon's final mode), ``reason`` (why the mission ended),
``max_wheel_accel_measured`` (from the encoder speeds), ``length_m`` (of the plan),
``plan_s`` (planning time, wall), ``cycles``, ``overruns``.

``--telemetry`` writes the daemon's JSON Lines records; ``--plot`` the picture of
:func:`tools.cli.plot.save_mission_figure`. Exit code 0 when the robot arrived without a
collision; 2 otherwise (after the summary, one line on stderr says why) and for bad input
(``error: <message>`` on stderr, no summary).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
from pathlib import Path
from typing import Any

from planner.config import ConfigError
from planner.errors import MapError, PlannerError
from planner.roadmaps import NetFileError, NetMismatchError
from sim_hal.faults import FaultSet
from tools.cli.cmd_plan import parse_pose
from tools.cli.common import fail as _fail
from tools.cli.mission import (
    DEFAULT_TIMEOUT,
    SIM_HALS,
    MissionInputs,
    MissionResult,
    PlanCache,
    load_inputs,
    run_mission,
    sim_config_for,
)
from tools.cli.progress import ProgressBar
from yamabico.errors import YamabicoError
from yamabico.telemetry import JsonlTelemetry, MemoryTelemetry, TelemetrySink, read_jsonl
from yamabico.trajectory import cruise_speed


def _finite(summary: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN: non-finite numbers become ``null``."""
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v)
        for k, v in summary.items()
    }


def summary_json(summary: dict[str, Any]) -> str:
    """The one-line JSON of a mission summary."""
    return json.dumps(_finite(summary), allow_nan=False)


def plot_mission(inputs: MissionInputs, result: MissionResult,
                 records: list[dict[str, Any]], out: Path) -> Path:
    """Draw a finished mission with :func:`tools.cli.plot.save_mission_figure`."""
    from tools.cli.plot import save_mission_figure

    cfg = inputs.config
    s = result.summary
    err = s["final_error_m"]
    title = (
        f"{inputs.map_data.name}: {s['hal']} ({s['clock']} time), "
        f"{'arrived' if s['arrived'] else s['reason']}"
        + (f", error {100 * err:.1f} cm" if err is not None else "")
        + f", {s['collisions']} collision(s), {s['sonar_corrections']} sonar corrections"
    )
    return save_mission_figure(
        inputs.map_data, inputs.net, result.plan, records, out,
        half_tread=cfg.robot.half_tread, mounts=result.backends.robot.mounts,
        r0=cfg.limits().r0, v_limits=(cfg.limits_section.v_reverse, cruise_speed(cfg)),
        kappa_max=cfg.kappa_max, title=title,
    )


def _cmd_sim(args: argparse.Namespace) -> int:
    try:
        start = parse_pose(args.start, "--start")
        goal = parse_pose(args.goal, "--goal")
        faults = FaultSet.parse(args.faults or "")
    except ValueError as exc:
        return _fail(str(exc))
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        return _fail(f"--timeout must be a positive number of seconds, got {args.timeout}")
    try:
        with ProgressBar("building the net") as bar:
            inputs = load_inputs(args.map, args.config, args.net, progress=bar)
        planner = PlanCache(inputs.planner(), cost=args.cost)
    except (MapError, ConfigError, NetMismatchError, NetFileError) as exc:
        return _fail(str(exc))
    sink: TelemetrySink | None = None
    memory: MemoryTelemetry | None = None
    try:
        if args.telemetry:
            sink = JsonlTelemetry(args.telemetry, every=args.telemetry_every)
        elif args.plot:
            memory = MemoryTelemetry(every=args.telemetry_every)
            sink = memory
    except ValueError as exc:
        return _fail(f"--telemetry-every: {exc}")
    try:
        result = asyncio.run(run_mission(
            inputs, start, goal, hal=args.hal, faults=faults,
            sonar_correction=not args.no_sonar_correction, telemetry=sink, seed=args.seed,
            sim_config=sim_config_for(inputs.config), planner=planner, timeout=args.timeout,
        ))
    except YamabicoError as exc:
        return _fail(str(exc))
    except PlannerError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"{args.telemetry or 'simulation'}: {exc.strerror or exc}")
    print(summary_json(result.summary), flush=True)
    if args.plot:
        records = ([r.to_json() for r in memory.records] if memory is not None
                   else read_jsonl(args.telemetry))
        try:
            plot_mission(inputs, result, records, Path(args.plot))
        except OSError as exc:
            return _fail(f"{args.plot}: cannot write the picture ({exc.strerror or exc})")
    if not result.ok:
        s = result.summary
        why = s["reason"] if not s["arrived"] else f"{s['collisions']} collision(s)"
        print(f"mission failed: {' '.join(str(why).split())}", file=sys.stderr)
        return 2
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sim`` command.

    Parameters
    ----------
    subparsers
        The sub-command table of the ``yamabico`` parser.
    """
    p = subparsers.add_parser(
        "sim",
        help="run one mission of the daemon on the simulated robot",
        description=(
            "Run the onboard daemon against the simulated robot for one mission from a "
            "start pose to a goal pose and print a one-line JSON summary. Poses are "
            "X,Y,THETA with X, Y in metres and THETA in degrees; write a pose that starts "
            "with a minus sign with '=', as --start=-1,2,90. Every transport runs in "
            "virtual time. Exit code 0 when the robot arrived without a collision, 2 "
            "otherwise."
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
    p.add_argument("--start", required=True, metavar="X,Y,THETA_DEG",
                   help="start pose [m, m, deg]")
    p.add_argument("--goal", required=True, metavar="X,Y,THETA_DEG",
                   help="goal pose [m, m, deg]")
    p.add_argument("--hal", choices=SIM_HALS, default="sim",
                   help="simulated transport (default sim, in process)")
    p.add_argument("--faults", metavar="SPEC",
                   help="injected faults, e.g. frame_loss=0.05,sonar_dropout=0.1")
    p.add_argument("--no-sonar-correction", action="store_true",
                   help="dead reckoning only (no sonar correction)")
    p.add_argument("--telemetry", metavar="FILE", help="write JSON Lines telemetry here")
    p.add_argument("--telemetry-every", type=int, default=1, metavar="N",
                   help="keep one cycle in N in the telemetry (default 1: every cycle)")
    p.add_argument("--plot", metavar="FILE", help="draw the mission to this picture")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    p.add_argument(
        "--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="S",
        help=f"give up S seconds after the reference ends (default {DEFAULT_TIMEOUT:g})",
    )
    p.add_argument("--cost", choices=("sonar", "length"), default=None,
                   help="search cost of the planner (default: [cost] model of the config, "
                        "sonar)")
    p.set_defaults(func=_cmd_sim)
