"""The ``yamabico`` command starts with only the extras a job needs."""

from __future__ import annotations

import subprocess
import sys


def test_cli_starts_without_pyserial_and_names_the_missing_extra() -> None:
    # A None entry in sys.modules makes "import serial" raise ImportError, as on an
    # install without the serial extra.
    code = (
        "import sys; sys.modules['serial'] = None\n"
        "from tools.cli.main import build_parser\n"
        "args = build_parser().parse_args(['teleop'])\n"
        "sys.exit(args.func(args))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 2, run.stderr
    assert "'serial' extra" in run.stderr
    assert run.stderr.count("\n") == 1


def test_a_closed_pipe_ends_quietly() -> None:
    # `yamabico ... | head`: the reader leaves, the command stops without a traceback.
    code = (
        "import argparse, sys\n"
        "import tools.cli.main as c\n"
        "orig = argparse.ArgumentParser.parse_args\n"
        "def boom(args):\n"
        "    raise BrokenPipeError\n"
        "def parse(self, *a, **k):\n"
        "    ns = orig(self, *a, **k)\n"
        "    ns.func = boom\n"
        "    return ns\n"
        "argparse.ArgumentParser.parse_args = parse\n"
        "sys.exit(c.main(['demo']))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=False)
    assert run.returncode == 141, run.stderr
    assert "Traceback" not in run.stderr
