"""The ``yamabico`` command: one program, one sub-command per job.

Every handler returns its exit code: 0 for success, 2 for bad input or no result (with a
one-line message on stderr), so scripts can tell the cases apart. A job that needs an
optional extra which is not installed exits 2 naming the extra to install.

This package is installed as ``yamabico_cli`` (it lives in the repository's
``tools/cli``); its modules import each other relatively, so the installed command never
depends on a top-level ``tools`` package.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence
from importlib import metadata
from typing import Any

from . import (
    cmd_daemon,
    cmd_demo,
    cmd_map,
    cmd_net,
    cmd_plan,
    cmd_plot,
    cmd_sim,
    cmd_view,
    cmd_warmup,
    ptylink,
)
from .common import (
    MissingExtraError,
    extra_of_module,
    fail,
    join_pose_words,
    missing_extra_message,
)


def version() -> str:
    """The installed distribution's version (``unknown`` when run from a bare source tree)."""
    try:
        return metadata.version("yamabico")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose refusals are one ``error:`` line on stderr, exit 2."""

    def error(self, message: str) -> Any:
        sys.exit(fail(f"{self.prog}: {message} (see {self.prog} --help)"))


def _register_optional(sub: Any, module: str, command: str, extra: str) -> None:
    """Register ``command`` from ``module``, or a stub that names the missing extra."""
    try:
        importlib.import_module(module, __package__).register(sub)
    except ImportError as exc:
        why = missing_extra_message(extra, f"yamabico {command}", exc.name or str(exc))
        p = sub.add_parser(command, help=f"(not installed: needs the '{extra}' extra)")
        p.set_defaults(func=lambda args: fail(why))


def _sub_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """Every sub-command's parser below ``parser``, nested ones included."""
    found: list[argparse.ArgumentParser] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for p in dict.fromkeys(action.choices.values()):
                found.append(p)
                found.extend(_sub_parsers(p))
    return found


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    parser = _Parser(
        prog="yamabico",
        description=(
            "Smooth motion planning and control for differential-drive robots. Poses are "
            "X,Y,THETA in metres and degrees: --start 1,2,90, --start=-1,2,-90, "
            "--start -1,2,-90 or --start -1 2 -90."
        ),
    )
    parser.add_argument("--version", action="version", version=f"yamabico {version()}")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="log debug messages (anywhere on the line)")
    sub: argparse._SubParsersAction[argparse.ArgumentParser] = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    cmd_map.register(sub)
    cmd_net.register(sub)
    cmd_plan.register(sub)
    _register_optional(sub, ".cmd_teleop", "teleop", "serial")
    cmd_sim.register(sub)
    cmd_daemon.register(sub)
    cmd_demo.register(sub)
    cmd_plot.register(sub)
    cmd_view.register(sub)
    cmd_warmup.register(sub)
    ptylink.register(sub)
    for p in _sub_parsers(parser):
        # SUPPRESS: a sub-command without -v leaves the main parser's value alone.
        p.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                       help="log debug messages")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``yamabico`` command with ``argv`` (default: the process arguments)."""
    parser = build_parser()
    words = join_pose_words(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(words)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except MissingExtraError as exc:
        return fail(str(exc))
    except ModuleNotFoundError as exc:
        # A job reached a module of an extra that no up-front check caught.
        extra = extra_of_module(exc.name)
        if extra is None:
            raise
        return fail(missing_extra_message(extra, f"yamabico {args.command}", exc.name or ""))
    except BrokenPipeError:
        # The reader went away (``yamabico ... | head``): stop quietly like other tools;
        # stdout is pointed at /dev/null so the interpreter's final flush cannot fail too.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports it
    return code


if __name__ == "__main__":
    sys.exit(main())
