"""Helpers of the tests that start ``yamabico daemon --live`` in a process of their own."""

from __future__ import annotations

import re
import subprocess
import time

_LIVE_URL = re.compile(r"live view on (ws://\S+)")


def live_url(proc: subprocess.Popen[str], deadline: float) -> str | None:
    """The live server's URL, read from the daemon's stderr as it announces it; None when
    the stream ends or ``time.monotonic()`` passes ``deadline`` [s] first."""
    assert proc.stderr is not None
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            return None
        m = _LIVE_URL.search(line)
        if m:
            return m.group(1)
    return None
