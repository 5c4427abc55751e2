"""Helpers shared by the ``yamabico`` sub-commands."""

from __future__ import annotations

import sys


def fail(message: str) -> int:
    """Print ``message`` as one ``error:`` line on stderr and return exit code 2.

    The message is folded to one line, whatever the underlying error put in it, so that
    scripts reading stderr see exactly one line per failure.
    """
    print(f"error: {' '.join(message.split())}", file=sys.stderr)
    return 2
