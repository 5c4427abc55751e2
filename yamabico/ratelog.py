"""Rate-limited logging of a warning that may repeat every cycle.

A sonar board that went silent fails every read, a hundred times a second; logging each
failure drowns everything else in the log. :class:`RateLimitedLog` logs the first
occurrence of its topic at once, then at most one line every ``interval`` seconds that
counts the occurrences since the last line (with the latest text), and one closing line
when the condition ends. The time is passed in (the daemon's clock), so the same code
behaves the same on a virtual clock.
"""

from __future__ import annotations

import logging

__all__ = ["RateLimitedLog"]


class RateLimitedLog:
    """One repeated warning of one logger: the first, then a count every ``interval``.

    Parameters
    ----------
    logger
        Where the lines go.
    topic
        What the warning is about, in words (used in the count lines).
    interval
        Least time between two lines [s].
    level
        The logging level of every line.
    """

    def __init__(self, logger: logging.Logger, topic: str, *, interval: float = 5.0,
                 level: int = logging.WARNING) -> None:
        if not interval > 0.0:
            raise ValueError(f"RateLimitedLog interval must be positive, got {interval!r}")
        self.logger = logger
        self.topic = topic
        self.interval = float(interval)
        self.level = level
        self._last_line: float | None = None  # time of the last line logged [s]
        self._pending = 0  # occurrences not logged since then
        self._latest = ""
        #: Occurrences since creation.
        self.total = 0
        #: Lines logged since creation.
        self.lines = 0

    @property
    def active(self) -> bool:
        """Whether the condition is on (an occurrence since the last :meth:`clear`)."""
        return self._last_line is not None

    def warn(self, t: float, message: str) -> bool:
        """One occurrence at time ``t`` [s]; returns whether a line was logged."""
        self.total += 1
        if self._last_line is None:
            self._emit(message)
            self._last_line = t
            return True
        self._pending += 1
        self._latest = message
        if t - self._last_line >= self.interval:
            self._emit(f"{self.topic}: {self._pending} more time(s) in the last "
                       f"{t - self._last_line:.1f} s; the latest: {message}")
            self._pending = 0
            self._last_line = t
            return True
        return False

    def clear(self, t: float, how: str = "then no more") -> bool:
        """The condition ended at time ``t`` [s] (``how``): log what was not, if anything.

        Returns whether a line was logged. The next :meth:`warn` is logged at once.
        """
        if self._last_line is None:
            return False
        logged = False
        if self._pending:
            self._emit(f"{self.topic}: {self._pending} more time(s) until t={t:.3f} s, "
                       f"{how}; the latest: {self._latest}")
            logged = True
        self._last_line = None
        self._pending = 0
        return logged

    def _emit(self, text: str) -> None:
        self.lines += 1
        self.logger.log(self.level, "%s", text)
