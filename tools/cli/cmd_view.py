"""``yamabico view [--live URL | RUN]``: the page of a run, live or as a replay.

Serves a local page (:mod:`tools.cli.viewer`: its files are package data, nothing is
downloaded) on ``--host``/``--port`` (127.0.0.1, any free port by default) and prints its
address on stdout. With ``--live ws://HOST:PORT`` the page connects to a daemon's live
server (``--live`` of ``yamabico sim`` or ``yamabico daemon``) and follows the robot;
with ``RUN`` (an MCAP recording, or a JSON Lines telemetry file with ``--map``) it
replays the run with a time slider. The page draws the map, the net, the plan by piece
with its cusps and S0/G0, the estimated and (in a simulation) true pose, the sonar rays,
and the speed and curvature traces. It only reads: nothing on it can move the robot.
Runs until interrupted (Ctrl-C); exit code 2 with one line on stderr for bad input.
"""

from __future__ import annotations

import argparse

from planner.config import ConfigError
from planner.errors import MapError, PlannerError
from planner.roadmaps import NetFileError, NetMismatchError
from yamabico.errors import YamabicoError

from .common import fail


def _cmd_view(args: argparse.Namespace) -> int:
    from .runs import is_mcap, load_run
    from .viewer.server import ViewServer, jsonl_replay, mcap_replay

    if (args.live is None) == (args.run is None):
        return fail("yamabico view needs either --live URL or a run (run.mcap or "
                    "telemetry.jsonl)")
    try:
        if args.live is not None:
            if not args.live.startswith(("ws://", "wss://")):
                raise ValueError(f"--live must be a ws:// URL, got {args.live!r}")
            server = ViewServer(args.host, args.port, live=args.live)
        elif is_mcap(args.run):
            server = ViewServer(args.host, args.port, replay=mcap_replay(args.run))
        else:
            run, inputs = load_run(args.run, map_source=args.map, config=args.config,
                                   net=args.net)
            assert inputs is not None
            server = ViewServer(args.host, args.port,
                                replay=jsonl_replay(args.run, inputs, run.robot))
    except ImportError as exc:
        return fail(f"reading an MCAP recording needs the project's 'record' extra: {exc}")
    except (YamabicoError, MapError, ConfigError, NetMismatchError, NetFileError,
            PlannerError, ValueError) as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"--host {args.host} --port {args.port}: {exc.strerror or exc}")
    print(f"view on {server.url}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``view`` command."""
    p = subparsers.add_parser(
        "view", help="show a run on a local page: live, or a replay with a time slider",
        description="Serve a local page that draws the robot: live from a daemon's "
                    "--live server, or a replay of run.mcap or telemetry.jsonl.")
    p.add_argument("run", nargs="?", metavar="RUN", help="run.mcap or telemetry.jsonl")
    p.add_argument("--live", metavar="URL", help="a live server, ws://127.0.0.1:PORT")
    p.add_argument("--map", metavar="MAP", help="the map of a telemetry file")
    p.add_argument("--net", metavar="NET", help="its net file (default: built)")
    p.add_argument("--config", metavar="robot.toml", help="the robot configuration")
    p.add_argument("--host", default="127.0.0.1", help="where to serve (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=0, help="port (default: any free one)")
    p.set_defaults(func=_cmd_view)
