"""``yamabico daemon``: the onboard program.

``yamabico daemon --config robot.toml --map MAP [--net NET] --hal
can|serial|sim|sim-can|sim-serial [--start X,Y,THETA_DEG] [--goal X,Y,THETA_DEG]
[--operator-port URL --key-file F] [--telemetry FILE] [--telemetry-every N]
[--record FILE.mcap] [--live [HOST:]PORT]
[--hal-config hal.toml] [--drive-option KEY=VALUE] [--sonar-option KEY=VALUE]
[--duration S] [--faults SPEC] [--seed N] [--json]``

At start it loads the config, the map and the net (a stale net is refused with the
rebuild command; without ``--net`` the net is built, with a progress bar on a terminal),
opens the wheel drive and the sonar ring of the chosen backend (configure, activate),
and runs the daemon's loop on the host's monotonic clock until SIGINT or SIGTERM (or for
``--duration`` seconds). On the way out the wheels are commanded to zero, the devices are
deactivated and closed, the sinks are flushed, and one line with the final mode is
printed on stdout (with ``--json``: one JSON line of the final mode, its reason, the goal
``[x, y, theta_deg]``, ``arrived``, the loop statistics and what each sink wrote or
dropped, ``"sinks"``). ``--record`` and ``--live`` record the run and serve its live view
(:mod:`tools.cli.sinks`, :mod:`yamabico.recording`). Mode changes are logged on stderr.

``--start`` is the robot's pose at start (the estimate's initial value; default the
origin); a start where the robot's disc (``[robot] r0``) is not in free space is refused
before anything is opened. ``--goal`` requests a mission at once (handy with a simulated
robot); goals, teleoperation and e-stops otherwise come over ``--operator-port`` (any pyserial URL,
served by :class:`yamabico.operator.OperatorLink`). The link needs the pre-shared key, from
``--key-file F`` (mode 600) or the environment variable ``YAMABICO_OPERATOR_KEY``, never
the command line; without one the daemon refuses to start (exit 2). With the link the
manual timeout is 0.3 s: no DRIVE for 0.3 s stops a teleoperated robot.

Backends
--------
``sim``, ``sim-can`` and ``sim-serial`` run the simulated robot (:mod:`.mission`) in **real
time**, starting at ``--start``; ``--faults``, ``--seed``, the config's ``[sim]`` and
``--wheel-error``, ``--slip``, ``--encoder-resolution`` configure it. ``can``, ``sim-can``
need the ``can`` extra; ``serial``, ``sim-serial`` and ``--operator-port`` the ``serial``
extra.

``can`` and ``serial`` open the hardware through :func:`hal.open_drive` and
:func:`hal.open_sonars`. Their options are the keyword arguments of the backend classes,
from the ``[drive]`` and ``[sonars]`` tables of ``--hal-config`` (TOML), overridden by
``--drive-option`` / ``--sonar-option KEY=VALUE`` (repeatable; VALUE is read as TOML, so
``left_node=3``, ``url="/dev/ttyUSB0"`` or bare ``url=/dev/ttyUSB0``). Keys read:

- ``can`` drive (:class:`hal.can_backend.CanDrive`): ``interface``, ``channel``,
  ``bitrate`` and any further python-can bus option (all omitted by default, so
  python-can's own configuration -- ``~/.canrc``, ``CAN_INTERFACE``, ... -- decides),
  ``left_node``, ``right_node``, ``gear_ratio``, ``left_sign``, ``right_sign``,
  ``heartbeat_period``, ``watchdog_timeout``, ``velocity_limit`` (default ``[limits]
  v_wheel_max``), ``current_limit``, ``answer_timeout``, ``wheel_radius`` (default
  ``[robot] wheel_radius``);
- ``can`` sonars (:class:`hal.can_backend.CanSonars`): ``interface``, ``channel``,
  ``bitrate``, ``sonar_node``, ``ping_period``, ``max_range``, ``heartbeat_period``,
  ``answer_timeout``;
- ``serial`` drive (:class:`hal.serial_backend.SerialDrive`): ``url``, ``baudrate``,
  ``address``, ``counts_per_turn``, ``gear_ratio``, ``counts_per_metre``,
  ``acceleration`` (default ``[limits] a_wheel_max``), ``watchdog_timeout``,
  ``reply_timeout``, ``retries``, ``max_failures``, ``feedback_timeout``,
  ``status_period``, ``backoff_initial``, ``backoff_max``, ``wheel_radius`` (default
  ``[robot] wheel_radius``);
- ``serial`` sonars (:class:`hal.serial_backend.SerialSonars`): ``url``, ``baudrate``,
  ``ping_period``, ``max_range``, ``heartbeat_period``, ``startup_timeout``,
  ``poll_timeout``, ``backoff_initial``, ``backoff_max``.

A key the backend does not take is refused at start, naming the key and the file.

Exit code 0 after a clean shutdown, 2 for bad input or a backend that cannot be opened
(one line on stderr).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import inspect
import json
import logging
import math
import signal
import tomllib
from collections.abc import AsyncIterator, Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import hal
from hal.base import Drive, Sonars
from hal.clock import Clock, MonotonicClock
from hal.errors import HalError
from planner.config import ConfigError, RobotConfig
from planner.errors import MapError
from planner.geometry import Pose
from planner.roadmaps import NetFileError, NetMismatchError
from planner.world import World
from sim_hal.faults import FaultSet
from yamabico.daemon import Daemon
from yamabico.errors import YamabicoError

from .cmd_sim import add_sim_options, require_hal_extra, sim_config_of, sim_section
from .cmd_warmup import note_if_compiling
from .common import (
    MissingExtraError,
    add_json_option,
    add_map_option,
    import_settings,
    load_config,
    parse_pose,
    pose_text,
    read_map,
    require_extra,
)
from .common import fail as _fail
from .mission import (
    SIM_HALS,
    MissionInputs,
    PlanCache,
    load_inputs,
    open_sim_backends,
    realtime_interpreter,
)
from .progress import ProgressBar
from .sinks import RunSinks, add_arguments, check_arguments, make_sinks, robot_info

HALS = ("can", "serial", *SIM_HALS)
#: Manual timeout when the operator link is served [s]: no DRIVE for this long stops.
OPERATOR_MANUAL_TIMEOUT = 0.3

_log = logging.getLogger("yamabico.cmd_daemon")


class OptionError(ValueError):
    """A HAL option that cannot be used, with where it came from."""




def parse_option(text: str, flag: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with VALUE read as TOML (a bare word is a string)."""
    key, eq, raw = text.partition("=")
    key = key.strip()
    if not eq or not key.isidentifier():
        raise OptionError(f"{flag} must be KEY=VALUE, got {text!r}")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError, ValueError):
        value = raw
    return key, value


def hal_options(
    backend: str, hal_config: str | None, drive_opts: Sequence[str], sonar_opts: Sequence[str],
    inputs: MissionInputs,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The keyword arguments of the drive and the sonar ring of ``backend`` (module doc).

    Raises
    ------
    OptionError
        For an unreadable file, a bad table or a key the backend does not take.
    """
    tables: dict[str, Any] = {}
    if hal_config is not None:
        try:
            tables = tomllib.loads(Path(hal_config).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise OptionError(f"{hal_config}: cannot read the HAL config: {exc}") from exc
        except (RecursionError, ValueError):  # nested too deeply, integers too long
            raise OptionError(f"{hal_config}: cannot read the HAL config: not valid TOML "
                              "(nested too deeply or a number too long)") from None
        unknown = sorted(set(tables) - {"drive", "sonars"})
        if unknown:
            raise OptionError(f"{hal_config}: unknown table(s) {unknown}; known: drive, sonars")
    cfg = inputs.config.robot_config
    drive: dict[str, Any] = {"wheel_radius": cfg.robot.wheel_radius}
    if backend == "can":
        drive["velocity_limit"] = cfg.limits_section.v_wheel_max
    else:
        drive["acceleration"] = cfg.limits_section.a_wheel_max
    sonars: dict[str, Any] = {}
    for name, out, flags, flag in (("drive", drive, drive_opts, "--drive-option"),
                                   ("sonars", sonars, sonar_opts, "--sonar-option")):
        table = tables.get(name, {})
        if not isinstance(table, dict):
            raise OptionError(f"{hal_config}: [{name}] must be a table")
        out.update(table)
        out.update(parse_option(t, flag) for t in flags)
    return drive, sonars


def _check_keys(cls: type, options: dict[str, Any], what: str, takes_bus_options: bool) -> None:
    params = inspect.signature(cls).parameters
    if takes_bus_options:
        return  # python-can takes any further bus option; the bus itself checks them
    bad = sorted(k for k in options if k not in params)
    if bad:
        known = ", ".join(p for p in params if p not in ("self", "serial_options", "clock",
                                                         "backoff_clock"))
        raise OptionError(f"{what}: unknown option(s) {bad}; known: {known}")


@contextlib.asynccontextmanager
async def open_hardware(
    backend: str, drive_options: dict[str, Any], sonar_options: dict[str, Any]
) -> AsyncIterator[tuple[Drive, Sonars]]:
    """Open (configure, activate) the drive and the sonar ring of ``can`` or ``serial``."""
    if backend == "serial":
        from hal.serial_backend import SerialDrive, SerialSonars

        _check_keys(SerialDrive, drive_options, "serial drive", False)
        _check_keys(SerialSonars, sonar_options, "serial sonars", False)
    try:
        drive = hal.open_drive(backend, **drive_options)
        sonars = hal.open_sonars(backend, **sonar_options)
    except TypeError as exc:
        raise OptionError(f"{backend}: {exc}") from exc
    async with drive, sonars:
        yield drive, sonars


async def _serve(args: argparse.Namespace, inputs: MissionInputs, start: Pose,
                 goal: Pose | None, key: bytes | None = None) -> dict[str, Any]:
    realtime_interpreter()
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    planner = PlanCache(inputs.planner(), cost=args.cost)
    sinks = RunSinks()
    async with contextlib.AsyncExitStack() as stack:
        stack.push_async_callback(sinks.close)
        clock: Clock = MonotonicClock()
        truth: Callable[[], Pose] | None = None
        if args.hal in SIM_HALS:
            be = await stack.enter_async_context(open_sim_backends(
                args.hal, inputs.world, start, inputs.config.robot_config, seed=args.seed,
                faults=FaultSet.parse(args.faults or ""), realtime=True,
                sim_config=sim_config_of(inputs, sim_section(args, inputs.sim)),
            ))
            drive, sonars, truth = be.drive, be.sonars, be.truth
        else:
            d_opts, s_opts = hal_options(args.hal, args.hal_config, args.drive_option,
                                         args.sonar_option, inputs)
            drive, sonars = await stack.enter_async_context(
                open_hardware(args.hal, d_opts, s_opts))
        sinks = make_sinks(args, inputs, robot_info(inputs, sonars.mounts,
                                                    f"daemon --hal {args.hal}"),
                           wall_clock=True)
        if sinks.live is not None:
            _log.info("live view on %s", sinks.live.url)
        sinks.bind_clock(clock.now)
        sinks.forward_logs()
        daemon = Daemon(inputs.config, inputs.world, planner, drive, sonars, clock,
                        start=start, telemetry=sinks.sink, truth=truth)
        if key:
            # DRIVE is the operator's keep-alive: the link's own, shorter timeout.
            daemon.manual_timeout = OPERATOR_MANUAL_TIMEOUT
        link = None
        if args.operator_port and key:
            from yamabico.operator import OperatorLink

            link = OperatorLink(args.operator_port, daemon, key)
            for recorder in sinks.message_sinks:
                link.on_event.append(recorder.operator)
        if goal is not None:
            daemon.request_goal(goal)

        async def watch() -> None:
            if args.duration is not None:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), args.duration)
            else:
                await stop.wait()
            daemon.stop()
            if link is not None:
                link.stop()

        tasks = [daemon.run(), watch()]
        if link is not None:
            tasks.append(link.run())
        try:
            await asyncio.gather(*tasks)
        finally:
            await sinks.close()
        st = daemon.stats().to_json()
        return {
            "mode": daemon.state.value,
            "reason": daemon.state_reason,
            "goal": None if daemon.goal is None else [
                daemon.goal.x, daemon.goal.y, math.degrees(daemon.goal.theta)],
            "arrived": daemon.arrived.is_set(),
            **{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
               for k, v in st.items()},
            "sinks": sinks.stats(),
        }


def _cmd_daemon(args: argparse.Namespace) -> int:
    try:
        start = parse_pose(args.start, "--start")
        goal = parse_pose(args.goal, "--goal") if args.goal else None
        if args.faults and args.hal not in SIM_HALS:
            raise ValueError("--faults applies to the simulated backends only")
        FaultSet.parse(args.faults or "")
        if args.duration is not None and not (math.isfinite(args.duration)
                                              and args.duration > 0):
            raise ValueError(f"--duration must be a positive number of seconds, got "
                             f"{args.duration}")
        if args.key_file and not args.operator_port:
            raise ValueError("--key-file is the operator link's key: it needs --operator-port")
        settings = import_settings(args)
        if args.hal in ("can", "serial"):
            require_extra(args.hal, f"yamabico daemon --hal {args.hal}")
        require_hal_extra(args.hal, "yamabico daemon")
        if args.operator_port:
            require_extra("serial", "yamabico daemon --operator-port")
        check_arguments(args)
    except (ValueError, MissingExtraError, YamabicoError) as exc:
        return _fail(str(exc))
    key: bytes | None = None
    if args.operator_port:
        from yamabico.operator import OperatorKeyError, load_key

        try:
            key = load_key(args.key_file)
        except OperatorKeyError as exc:
            return _fail(f"--operator-port needs the operator key: {exc}")
    logging.getLogger("yamabico").setLevel(
        logging.DEBUG if logging.getLogger().level <= logging.DEBUG else logging.INFO)
    if not logging.getLogger().handlers:
        logging.basicConfig(format="%(levelname)s %(name)s: %(message)s")
    try:
        data = read_map(args.map, settings)
        check_start(start, World(data), load_config(args.config).daemon.robot_config)
        note_if_compiling()
        with ProgressBar("building the net") as bar:
            inputs = load_inputs(args.map, args.config, args.net, progress=bar,
                                 map_settings=settings)
        sim_section(args, inputs.sim)
    except (MapError, ConfigError, NetMismatchError, NetFileError, ValueError) as exc:
        return _fail(str(exc))
    try:
        summary = asyncio.run(_serve(args, inputs, start, goal, key))
    except (OptionError, HalError, YamabicoError, ValueError) as exc:
        return _fail(str(exc))
    except OSError as exc:  # the live server's address
        return _fail(f"--live {args.live}: {exc.strerror or exc}")
    if args.json:
        print(json.dumps(summary, allow_nan=False), flush=True)
    else:
        print(f"daemon stopped in {summary['mode']}"
              + (f" ({summary['reason']})" if summary.get("reason") else "")
              + (", arrived" if summary["arrived"] else ""), flush=True)
    return 0


def check_start(start: Pose, world: World, config: RobotConfig) -> None:
    """Refuse a start pose where the robot's disc would not be in free space.

    Raises
    ------
    ValueError
        Naming the pose (in degrees), the map and how far it is from the walls.
    """
    p = np.array([[start.x, start.y]])
    r0 = config.robot.r0
    b = world.map_data.bounds
    where = (f"the map {world.map_data.name!r} spans x {b.xmin:g}..{b.xmax:g} m, "
             f"y {b.ymin:g}..{b.ymax:g} m")
    if not bool(world.contains(p)[0]):
        raise ValueError(f"--start {pose_text(start)} lies inside a wall or outside the map "
                         f"({where}); give the robot's pose as --start X,Y,THETA_DEG")
    d = float(world.distance(p)[0])
    if d < r0:
        raise ValueError(f"--start {pose_text(start)} is {d:.3f} m from a wall, closer than "
                         f"the robot's radius [robot] r0 = {r0:g} m: the robot would be in "
                         "collision; give its pose as --start X,Y,THETA_DEG")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``daemon`` command.

    Parameters
    ----------
    subparsers
        The sub-command table of the ``yamabico`` parser.
    """
    p = subparsers.add_parser(
        "daemon",
        help="run the onboard daemon (control loop) on a robot or the simulated robot",
        description=(
            "Run the onboard daemon until SIGINT or SIGTERM: load config, map and net, "
            "open the drive and the sonars, and cycle the control loop. 'sim*' backends "
            "run the simulated robot in real time. Poses are X,Y,THETA_DEG."
        ),
    )
    p.add_argument("--config", metavar="robot.toml", help="robot configuration (TOML)")
    add_map_option(p)
    p.add_argument("--net", metavar="NET", help="net file (default: build the net now)")
    p.add_argument("--hal", required=True, choices=HALS, help="drive and sonar backend")
    p.add_argument("--start", default="0,0,0", metavar="X,Y,THETA_DEG",
                   help="pose at start [m, m, deg] (default 0,0,0; refused unless the "
                        "robot's disc is in free space there)")
    p.add_argument("--goal", metavar="X,Y,THETA_DEG", help="request this goal at start")
    p.add_argument("--operator-port", metavar="URL",
                   help="serve the operator protocol on this pyserial URL (needs the key)")
    p.add_argument("--key-file", metavar="F",
                   help="the operator link's pre-shared key (a mode-600 file); default: "
                        "$YAMABICO_OPERATOR_KEY")
    p.add_argument("--telemetry", metavar="FILE", help="write JSON Lines telemetry here")
    p.add_argument("--telemetry-every", type=int, default=1, metavar="N",
                   help="keep one cycle in N in the telemetry (default 1: every cycle)")
    add_arguments(p)
    p.add_argument("--hal-config", metavar="hal.toml",
                   help="[drive] and [sonars] options of the can/serial backends (TOML)")
    p.add_argument("--drive-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a drive option of the can/serial backend (repeatable)")
    p.add_argument("--sonar-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a sonar option of the can/serial backend (repeatable)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    p.add_argument("--faults", metavar="SPEC", help="injected faults (sim backends only)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated robot")
    p.add_argument("--cost", choices=("sonar", "length"), default=None,
                   help="search cost of the planner (default: [cost] model of the config, "
                        "sonar)")
    add_sim_options(p)
    add_json_option(p, "the final summary")
    p.set_defaults(func=_cmd_daemon)
