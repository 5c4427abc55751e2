"""The ``yamabico`` command: one program, one sub-command per job.

Every handler returns its exit code: 0 for success, 2 for bad input or no result (with a
one-line message on stderr), so scripts can tell the cases apart.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence
from typing import Any

from tools.cli import (
    cmd_daemon,
    cmd_demo,
    cmd_map,
    cmd_net,
    cmd_plan,
    cmd_plot,
    cmd_sim,
    cmd_view,
)
from tools.cli.common import fail


def _register_optional(sub: Any, module: str, command: str, extra: str) -> None:
    """Register ``command`` from ``module``, or a stub that names the missing extra."""
    try:
        importlib.import_module(module).register(sub)
    except ImportError as exc:
        why = f"yamabico {command} needs the project's '{extra}' extra ({exc})"
        p = sub.add_parser(command, help=f"(not installed: needs the '{extra}' extra)")
        p.set_defaults(func=lambda args: fail(why))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="yamabico",
        description="Smooth motion planning and control for differential-drive robots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    cmd_map.register(sub)
    cmd_net.register(sub)
    cmd_plan.register(sub)
    _register_optional(sub, "tools.cli.cmd_teleop", "teleop", "serial")
    cmd_sim.register(sub)
    cmd_daemon.register(sub)
    cmd_demo.register(sub)
    cmd_plot.register(sub)
    cmd_view.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``yamabico`` command with ``argv`` (default: the process arguments)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (``yamabico ... | head``): stop quietly like other tools;
        # stdout is pointed at /dev/null so the interpreter's final flush cannot fail too.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports it
    return code


if __name__ == "__main__":
    sys.exit(main())
