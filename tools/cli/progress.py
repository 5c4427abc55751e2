"""A small progress bar for long builds, drawn on stderr only when it is a terminal.

The bar stays hidden for the first ``delay`` seconds, so quick builds print nothing, and
redraws at most every ``interval`` seconds. Use it as the ``progress(done, total)``
callback of a long computation and close it (or use it as a context manager) at the end.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import TextIO


class ProgressBar:
    """``label [#######.......]  42%  1234/2938  3.1 s`` on one terminal line.

    Parameters
    ----------
    label
        Text in front of the bar.
    stream
        Where to draw (default ``sys.stderr``).
    enabled
        Force the bar on or off; ``None`` draws only when ``stream`` is a terminal.
    delay
        Seconds before the bar first appears [s].
    interval
        Smallest time between redraws [s].
    width
        Characters of the bar itself.
    clock
        Monotonic clock [s] (injectable for tests).
    """

    def __init__(
        self,
        label: str,
        *,
        stream: TextIO | None = None,
        enabled: bool | None = None,
        delay: float = 1.0,
        interval: float = 0.1,
        width: int = 30,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty()) if callable(isatty) else False
        self.enabled = enabled
        self.delay = delay
        self.interval = interval
        self.width = width
        self._clock = clock
        self._t0 = clock()
        self._last_draw = -float("inf")
        self._drawn = False
        self._length = 0

    def __call__(self, done: int, total: int) -> None:
        """Report ``done`` of ``total`` steps; draws when due."""
        if not self.enabled:
            return
        now = self._clock()
        elapsed = now - self._t0
        if elapsed < self.delay:
            return
        if now - self._last_draw < self.interval and done < total:
            return
        self._last_draw = now
        self._draw(done, total, elapsed)

    def render(self, done: int, total: int, elapsed: float) -> str:
        """The bar's text for ``done`` of ``total`` after ``elapsed`` seconds."""
        frac = min(1.0, max(0.0, done / total)) if total > 0 else 1.0
        fill = round(frac * self.width)
        bar = "#" * fill + "." * (self.width - fill)
        return f"{self.label} [{bar}] {100 * frac:3.0f}%  {done}/{total}  {elapsed:.1f} s"

    def _draw(self, done: int, total: int, elapsed: float) -> None:
        text = self.render(done, total, elapsed)
        pad = " " * max(0, self._length - len(text))
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._length = len(text)
        self._drawn = True

    def close(self) -> None:
        """Erase the bar if it was drawn, leaving the line clean for the next output."""
        if self._drawn:
            self.stream.write("\r" + " " * self._length + "\r")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
