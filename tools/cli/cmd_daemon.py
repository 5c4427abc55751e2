"""``yamabico daemon``: the onboard program.

``yamabico daemon --config robot.toml --map MAP.json [--net NET] --hal
can|serial|sim|sim-can|sim-serial [--start X,Y,THETA_DEG] [--goal X,Y,THETA_DEG]
[--operator-port URL --key-file F] [--telemetry FILE] [--telemetry-every N]
[--hal-config hal.toml] [--drive-option KEY=VALUE] [--sonar-option KEY=VALUE]
[--duration S] [--faults SPEC] [--seed N]``

At start it loads the config, the map and the net (a stale net is refused with the
rebuild command; without ``--net`` the net is built, with a progress bar on a terminal),
opens the wheel drive and the sonar ring of the chosen backend (configure, activate),
and runs the daemon's loop on the host's monotonic clock until SIGINT or SIGTERM (or for
``--duration`` seconds). On the way out the wheels are commanded to zero, the devices are
deactivated and closed, the telemetry is flushed, and one JSON line of loop statistics and
the final mode is printed on stdout. Mode changes are logged on stderr.

``--start`` is the robot's pose at start (the estimate's initial value; default the
origin). ``--goal`` requests a mission at once (handy with a simulated robot); goals,
teleoperation and e-stops otherwise come over ``--operator-port`` (any pyserial URL,
served by :class:`yamabico.operator.OperatorLink`). The link needs the pre-shared key, from
``--key-file F`` (mode 600) or the environment variable ``YAMABICO_OPERATOR_KEY``, never
the command line; without one the daemon refuses to start (exit 2). With the link the
manual timeout is 0.3 s: no DRIVE for 0.3 s stops a teleoperated robot.

Backends
--------
``sim``, ``sim-can`` and ``sim-serial`` run the simulated robot (:mod:`tools.cli.mission`) in
**real time**, starting at ``--start``; ``--faults`` and ``--seed`` configure it.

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

import hal
from hal.base import Drive, Sonars
from hal.errors import HalError
from planner.config import ConfigError
from planner.errors import MapError
from planner.geometry import Pose
from planner.roadmaps import NetFileError, NetMismatchError
from sim_hal.faults import FaultSet
from tools.cli.cmd_plan import parse_pose
from tools.cli.common import fail as _fail
from tools.cli.mission import SIM_HALS, MissionInputs, PlanCache, load_inputs, open_sim_backends
from tools.cli.progress import ProgressBar
from yamabico.daemon import Clock, Daemon, MonotonicClock
from yamabico.errors import YamabicoError
from yamabico.telemetry import JsonlTelemetry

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
    except tomllib.TOMLDecodeError:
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
        unknown = sorted(set(tables) - {"drive", "sonars"})
        if unknown:
            raise OptionError(f"{hal_config}: unknown table(s) {unknown}; known: drive, sonars")
    cfg = inputs.config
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
                                                         "sleep"))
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
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    planner = PlanCache(inputs.planner(), cost=args.cost)
    telemetry = (JsonlTelemetry(args.telemetry, every=args.telemetry_every)
                 if args.telemetry else None)
    async with contextlib.AsyncExitStack() as stack:
        clock: Clock = MonotonicClock()
        truth: Callable[[], Pose] | None = None
        if args.hal in SIM_HALS:
            be = await stack.enter_async_context(open_sim_backends(
                args.hal, inputs.world, start, inputs.config, seed=args.seed,
                faults=FaultSet.parse(args.faults or ""), realtime=True,
            ))
            drive, sonars, truth = be.drive, be.sonars, be.truth
        else:
            d_opts, s_opts = hal_options(args.hal, args.hal_config, args.drive_option,
                                         args.sonar_option, inputs)
            drive, sonars = await stack.enter_async_context(
                open_hardware(args.hal, d_opts, s_opts))
        daemon = Daemon(inputs.config, inputs.world, planner, drive, sonars, clock,
                        start=start, telemetry=telemetry, truth=truth)
        if key:
            # DRIVE is the operator's keep-alive: the link's own, shorter timeout.
            daemon.manual_timeout = OPERATOR_MANUAL_TIMEOUT
        link = None
        if args.operator_port and key:
            from yamabico.operator import OperatorLink

            link = OperatorLink(args.operator_port, daemon, key)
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
            if telemetry is not None:
                await telemetry.close()
        st = daemon.stats().to_json()
        return {
            "mode": daemon.state.value,
            "reason": daemon.state_reason,
            "goal": None if daemon.goal is None else [
                daemon.goal.x, daemon.goal.y, math.degrees(daemon.goal.theta)],
            "arrived": daemon.arrived.is_set(),
            **{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
               for k, v in st.items()},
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
    except ValueError as exc:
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
        with ProgressBar("building the net") as bar:
            inputs = load_inputs(args.map, args.config, args.net, progress=bar)
    except (MapError, ConfigError, NetMismatchError, NetFileError) as exc:
        return _fail(str(exc))
    try:
        summary = asyncio.run(_serve(args, inputs, start, goal, key))
    except (OptionError, HalError, YamabicoError, ValueError) as exc:
        return _fail(str(exc))
    print(json.dumps(summary, allow_nan=False), flush=True)
    return 0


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
    p.add_argument(
        "--map", required=True, metavar="MAP", help="map file (JSON) or a bundled map's name"
    )
    p.add_argument("--net", metavar="NET", help="net file (default: build the net now)")
    p.add_argument("--hal", required=True, choices=HALS, help="drive and sonar backend")
    p.add_argument("--start", default="0,0,0", metavar="X,Y,THETA_DEG",
                   help="pose at start [m, m, deg] (default 0,0,0)")
    p.add_argument("--goal", metavar="X,Y,THETA_DEG", help="request this goal at start")
    p.add_argument("--operator-port", metavar="URL",
                   help="serve the operator protocol on this pyserial URL (needs the key)")
    p.add_argument("--key-file", metavar="F",
                   help="the operator link's pre-shared key (a mode-600 file); default: "
                        "$YAMABICO_OPERATOR_KEY")
    p.add_argument("--telemetry", metavar="FILE", help="write JSON Lines telemetry here")
    p.add_argument("--telemetry-every", type=int, default=1, metavar="N",
                   help="keep one cycle in N in the telemetry (default 1: every cycle)")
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
    p.set_defaults(func=_cmd_daemon)
