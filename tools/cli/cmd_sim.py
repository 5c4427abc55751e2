"""``yamabico sim``: one mission of the daemon and the simulated robot, in virtual time.

``yamabico sim --map MAP [--net NET] [--config robot.toml] --start X,Y,THETA_DEG
--goal X,Y,THETA_DEG [--hal sim|sim-can|sim-serial] [--faults SPEC] [--no-sonar-correction]
[--wheel-error L,R] [--slip K] [--encoder-resolution M] [--telemetry FILE]
[--telemetry-every N] [--plot FILE] [--seed N] [--timeout S] [--cost sonar|length] [--json]``
(``--cost`` defaults to the config's ``[cost] model``, ``sonar``)

The daemon (:class:`yamabico.daemon.Daemon`) runs its loop against the simulated robot
behind the chosen transport (wiring and clocks: :mod:`.mission`):

every transport runs in **virtual time**: the physics and the loop step together, as fast
as the host allows. ``sim`` (default) is in process; ``sim-can`` puts the frames on a
python-can virtual bus, read by the CAN backend on the simulation's clock (the ``can``
extra); ``sim-serial`` is the slowest, its bytes still cross real pseudo-terminals (the
``serial`` extra).

The mission: the start pose is the robot's true pose and the daemon's initial estimate; the
goal is requested at once and planned from the estimate (the first query is planned before
the loop starts, so planning time does not become simulated standstill). The mission ends
on arrival, on FAULT or ESTOP, on "no path", or ``--timeout`` seconds of the daemon's clock
after the reference ends.

The simulated robot is ideal unless told otherwise, by the config's ``[sim]``
(:mod:`sim_hal.config`) or over it by ``--wheel-error L,R`` (relative errors of the true
wheel radii), ``--slip K`` (a slip random walk of ``K sqrt(travel)`` per wheel) and
``--encoder-resolution M`` (metres of tread per count). ``--no-sonar-correction`` leaves
the daemon to dead reckoning. ``--faults`` takes :meth:`sim_hal.faults.FaultSet.parse`'s
text, e.g. ``frame_loss=0.05,latency=0.002``, ``sonar_dropout=0.2``,
``stuck_encoder=left``.

Output: one summary line on stdout (:func:`summary_text`), or with ``--json`` exactly
ONE JSON line::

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
``plan_s`` (planning time, wall), ``cycles``, ``overruns``, and the simulated robot:
``sonar_correction`` (bool), ``wheel_error`` ([left, right]), ``slip``,
``encoder_resolution``.

``--telemetry`` writes the daemon's JSON Lines records; ``--plot`` the picture of
:func:`.plot.save_mission_figure`. Exit code 0 when the robot arrived without a
collision; 2 otherwise (after the summary, one line on stderr says why) and for bad input
(``error: <message>`` on stderr, no summary).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.errors import HalError
from hal.types import yamabico11_sonars
from planner.config import ConfigError
from planner.errors import MapError, PlannerError
from planner.roadmaps import NetFileError, NetMismatchError
from sim_hal.config import SimSection
from sim_hal.faults import FaultSet
from sim_hal.robot import SimConfig
from yamabico.errors import YamabicoError
from yamabico.trajectory import cruise_speed

from .cmd_plan import user_units
from .cmd_warmup import note_if_compiling
from .common import (
    MissingExtraError,
    add_json_option,
    add_map_option,
    check_picture,
    import_settings,
    parse_pose,
    require_extra,
)
from .common import fail as _fail
from .mission import (
    DEFAULT_TIMEOUT,
    SIM_HALS,
    MissionInputs,
    MissionResult,
    PlanCache,
    load_inputs,
    run_mission,
    sim_config_for,
)
from .progress import ProgressBar
from .sinks import add_arguments, check_arguments, make_sinks, robot_info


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
    """Draw a finished mission with :func:`.plot.save_mission_figure`."""
    from .plot import save_mission_figure

    cfg = inputs.config.robot_config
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


def parse_wheel_error(text: str) -> tuple[float, float]:
    """``L,R``: the relative errors of the true left and right wheel radii [-].

    Raises
    ------
    ValueError
        Unless two finite numbers above -1.
    """
    parts = text.split(",")
    usage = f"--wheel-error must be L,R (relative errors, e.g. 0.01,0), got {text!r}"
    if len(parts) != 2:
        raise ValueError(usage)
    try:
        left, right = (float(p) for p in parts)
    except ValueError as exc:
        raise ValueError(usage) from exc
    if not all(math.isfinite(e) and e > -1.0 for e in (left, right)):
        raise ValueError(f"--wheel-error must be finite relative errors > -1, got {text!r}")
    return left, right


def sim_section(args: argparse.Namespace, base: SimSection) -> SimSection:
    """The file's ``[sim]`` with the command line's ``--wheel-error``, ``--slip`` and
    ``--encoder-resolution`` over it.

    Raises
    ------
    ValueError
        Naming the option with a bad value.
    """
    sec = base
    if args.wheel_error is not None:
        left, right = parse_wheel_error(args.wheel_error)
        sec = sec.replace(wheel_error_left=left, wheel_error_right=right)
    if args.slip is not None:
        if not (math.isfinite(args.slip) and args.slip >= 0.0):
            raise ValueError(f"--slip must be >= 0 [sqrt(m)], got {args.slip}")
        sec = sec.replace(slip=args.slip)
    if args.encoder_resolution is not None:
        if not (math.isfinite(args.encoder_resolution) and args.encoder_resolution > 0.0):
            raise ValueError(
                f"--encoder-resolution must be > 0 [m], got {args.encoder_resolution}")
        sec = sec.replace(encoder_resolution=args.encoder_resolution)
    return sec


def add_sim_options(p: argparse.ArgumentParser) -> None:
    """``--wheel-error``, ``--slip`` and ``--encoder-resolution`` (see :func:`sim_section`)."""
    g = p.add_argument_group(
        "the simulated robot's imperfections (over the config's [sim]; default: ideal)")
    g.add_argument("--wheel-error", metavar="L,R",
                   help="relative errors of the true left and right wheel radii, e.g. 0.01,0 "
                        "(a 1%% larger left wheel)")
    g.add_argument("--slip", type=float, metavar="K",
                   help="wheel slip: a random walk of K sqrt(travel) per wheel [sqrt(m)]")
    g.add_argument("--encoder-resolution", type=float, metavar="M",
                   help="tread travel per encoder count [m] (default 0.0001)")


def sim_config_of(inputs: MissionInputs, sim: SimSection) -> SimConfig:
    """The simulated robot of a mission's config with the imperfections of ``sim``."""
    return sim_config_for(
        inputs.config.robot_config, wheel_radius_error=sim.wheel_radius_error,
        slip_noise=sim.slip, encoder_resolution=sim.encoder_resolution,
    )


def require_hal_extra(hal: str, job: str) -> None:
    """Check the extra a simulated transport needs (``sim-can``: can, ``sim-serial``: serial).

    Raises
    ------
    MissingExtraError
        Naming the extra.
    """
    if hal == "sim-can":
        require_extra("can", f"{job} --hal sim-can")
    elif hal == "sim-serial":
        require_extra("serial", f"{job} --hal sim-serial")


def summary_text(summary: dict[str, Any]) -> str:
    """The mission summary as one line of text, in centimetres and degrees."""
    s = summary
    end = "arrived" if s["arrived"] else f"did not arrive ({s['reason']})"
    err = s["final_error_m"]
    err_deg = s["final_heading_error_deg"]
    speed = s["virtual_s"] / s["wall_s"] if s["wall_s"] else math.inf
    parts = [
        f"{end} after {s['virtual_s']:.1f} s ({s['clock']} time; {s['wall_s']:.1f} s wall, "
        f"{speed:.0f}x)",
        "final error " + ("-" if err is None else f"{100 * err:.1f} cm")
        + ("" if err_deg is None else f", {err_deg:.1f} deg"),
        f"{s['collisions']} collision(s)",
        f"{s['sonar_corrections']} sonar corrections",
        "path " + ("-" if s["length_m"] is None else f"{s['length_m']:.2f} m"),
        f"{s['reversals']} reversal(s)",
        f"{s['non_cusp_stops']} non-cusp stop(s)",
    ]
    return ", ".join(parts)


@dataclass(frozen=True)
class SimOutcome:
    """What ``yamabico sim`` did: its exit code and, once a mission ran, its summary."""

    code: int
    summary: dict[str, Any] | None = None


def _cmd_sim(args: argparse.Namespace) -> int:
    outcome = simulate(args, quiet=False)
    return outcome.code


def simulate(args: argparse.Namespace, *, quiet: bool) -> SimOutcome:
    """Run ``yamabico sim`` with parsed ``args``; print its summary unless ``quiet``.

    Bad input is reported on stderr (one line) and gives code 2 without a summary.
    """
    code = _simulate(args, quiet)
    return code if isinstance(code, SimOutcome) else SimOutcome(code)


def _simulate(args: argparse.Namespace, quiet: bool) -> SimOutcome | int:
    try:
        start = parse_pose(args.start, "--start")
        goal = parse_pose(args.goal, "--goal")
        faults = FaultSet.parse(args.faults or "")
        settings = import_settings(args)
        if not (math.isfinite(args.timeout) and args.timeout > 0):
            raise ValueError(
                f"--timeout must be a positive number of seconds, got {args.timeout}")
        if args.telemetry_every < 1:
            raise ValueError(f"--telemetry-every must be >= 1, got {args.telemetry_every}")
        require_hal_extra(args.hal, "yamabico sim")
        if args.plot:
            check_picture(args.plot, job="yamabico sim")
    except (ValueError, MissingExtraError) as exc:
        return _fail(str(exc))
    try:
        check_arguments(args)
    except (YamabicoError, ValueError) as exc:
        return _fail(str(exc))
    try:
        note_if_compiling()
        with ProgressBar("building the net") as bar:
            inputs = load_inputs(args.map, args.config, args.net, progress=bar,
                                 map_settings=settings)
        sim = sim_section(args, inputs.sim)
        planner = PlanCache(inputs.planner(), cost=args.cost)
    except (MapError, ConfigError, NetMismatchError, NetFileError, ValueError) as exc:
        return _fail(str(exc))
    sim_config = sim_config_of(inputs, sim)
    robot = robot_info(inputs, yamabico11_sonars(sim_config.sonar_mount_radius),
                       f"sim --hal {args.hal}")
    try:
        sinks = make_sinks(args, inputs, robot, wall_clock=False, keep_records=bool(args.plot))
    except ValueError as exc:
        return _fail(f"--telemetry-every: {exc}")
    except (YamabicoError, OSError) as exc:
        return _fail(f"--live {args.live}: {exc}")
    if sinks.live is not None:
        print(f"live view on {sinks.live.url}", file=sys.stderr, flush=True)
    sinks.forward_logs()
    try:
        result = asyncio.run(run_mission(
            inputs, start, goal, hal=args.hal, faults=faults,
            sonar_correction=not args.no_sonar_correction, telemetry=sinks.sink,
            recorders=sinks.message_sinks, seed=args.seed, sim_config=sim_config,
            planner=planner, timeout=args.timeout,
        ))
    except YamabicoError as exc:
        return _fail(str(exc))
    except PlannerError as exc:
        return _fail(str(exc))
    except HalError as exc:  # the simulated devices could not be opened (a fault at start)
        return _fail(f"{args.hal}: {exc}")
    except OSError as exc:
        return _fail(f"simulation: {exc.strerror or exc}")
    finally:
        asyncio.run(sinks.close())
    summary = {
        **result.summary,
        "sinks": sinks.stats(),
        "sonar_correction": not args.no_sonar_correction,
        "wheel_error": list(sim.wheel_radius_error),
        "slip": sim.slip,
        "encoder_resolution": sim.encoder_resolution,
    }
    if not quiet:
        print(summary_json(summary) if args.json else summary_text(summary), flush=True)
    if args.plot:
        assert sinks.memory is not None
        records = [r.to_json() for r in sinks.memory.records]
        try:
            plot_mission(inputs, result, records, Path(args.plot))
        except OSError as exc:
            return _fail(f"{args.plot}: cannot write the picture ({exc.strerror or exc})")
    if not result.ok:
        s = result.summary
        why = s["reason"] if not s["arrived"] else f"{s['collisions']} collision(s)"
        print(f"mission failed: {user_units(' '.join(str(why).split()))}", file=sys.stderr)
        return SimOutcome(2, summary)
    return SimOutcome(0, summary)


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
    add_map_option(p)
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
    add_arguments(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    p.add_argument(
        "--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="S",
        help=f"give up S seconds after the reference ends (default {DEFAULT_TIMEOUT:g})",
    )
    p.add_argument("--cost", choices=("sonar", "length"), default=None,
                   help="search cost of the planner (default: [cost] model of the config, "
                        "sonar)")
    add_sim_options(p)
    add_json_option(p, "the summary")
    p.set_defaults(func=_cmd_sim)
