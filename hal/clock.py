"""The clock contract: a source of time, a way to wait on it, and holds.

Everything that measures or waits for time takes a :class:`Clock`: the daemon's loop,
the backends' stamps, timeouts and monitors, and the simulated devices. So the same code
runs on the host's monotonic clock (:class:`MonotonicClock`) or on a simulation's virtual
clock, whose time passes only as the simulation moves it (``sim_hal``), as fast as the
host allows. Times are in seconds [s].

A clock has

``now()``
    The current time [s]; it never decreases.
``async sleep(dt)``
    Return once ``dt`` [s] of the clock's time has passed (``dt <= 0``: yield once and
    return).
``hold()``
    Ask that the clock's time stand still for the caller until the returned
    :class:`Hold` is released. A virtual clock starts no sleep while a hold is held, so
    work done meanwhile off the event loop (a planner's thread) takes none of its time,
    however long the host takes; a wall clock cannot stand still, so its holds do nothing.

``now()`` may be called from any thread (a backend's reader thread stamps with it);
``sleep`` and holds belong to the event loop's thread. Virtual clocks keep their holds with
:class:`Holds`.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "Hold", "Holds", "MonotonicClock"]


class Hold:
    """One request that a clock's time stand still; :meth:`release` ends it.

    Parameters
    ----------
    on_release
        Called once, at the first :meth:`release`; ``None`` for a hold that holds nothing
        (a wall clock's).
    """

    def __init__(self, on_release: Callable[[], None] | None = None) -> None:
        self._on_release = on_release
        self._released = False

    @property
    def released(self) -> bool:
        """Whether :meth:`release` was called."""
        return self._released

    def release(self) -> None:
        """End the hold (idempotent)."""
        if self._released:
            return
        self._released = True
        if self._on_release is not None:
            self._on_release()


class Holds:
    """The holds of a virtual clock: its sleepers wait while any is held."""

    def __init__(self) -> None:
        self._count = 0
        self._free = asyncio.Event()

    @property
    def held(self) -> bool:
        """Whether a hold is held now."""
        return self._count > 0

    def hold(self) -> Hold:
        """A new hold, held until released."""
        self._count += 1
        return Hold(self._release)

    def _release(self) -> None:
        self._count -= 1
        if self._count == 0:
            self._free.set()

    async def wait(self) -> None:
        """Return once no hold is held (at once when none is)."""
        while self._count:
            self._free.clear()
            await self._free.wait()


@runtime_checkable
class Clock(Protocol):
    """A source of time [s], a way to wait on it, and holds (module docstring)."""

    def now(self) -> float:
        """Current time [s]."""
        ...

    async def sleep(self, dt: float) -> None:
        """Wait until ``dt`` seconds [s] of this clock's time have passed."""
        ...

    def hold(self) -> Hold:
        """A hold on this clock's time, until released (module docstring)."""
        ...


class MonotonicClock:
    """The host's monotonic clock (``time.monotonic``), optionally with deadline-precise sleeps.

    Parameters
    ----------
    finish
        The last part of every sleep [s] that is slept with ``time.sleep`` instead of
        ``asyncio.sleep``. The event loop's poll rounds its timeout up to whole
        milliseconds, so an ``asyncio.sleep`` alone wakes up to 1 ms late and a control
        loop's period jitters by as much; ``time.sleep`` (``clock_nanosleep``) ends within
        tens of microseconds. It blocks the event loop for at most ``finish``, which the
        other tasks (telemetry, the operator link) tolerate, and costs no CPU (no
        spinning). 0 gives plain ``asyncio.sleep``, which is what a device's timeouts and
        monitors need (they must not block the loop).
    """

    def __init__(self, finish: float = 0.0015) -> None:
        if not 0.0 <= finish < 0.1:
            raise ValueError(f"finish must be in [0, 0.1) s, got {finish!r}")
        self.finish = float(finish)

    def now(self) -> float:
        """Current monotonic time [s]."""
        return time.monotonic()

    async def sleep(self, dt: float) -> None:
        """Sleep ``dt`` [s] of wall time (yields once when ``dt <= 0``)."""
        end = time.monotonic() + dt
        await asyncio.sleep(max(0.0, dt - self.finish))
        rest = end - time.monotonic()
        if rest > 0.0:
            time.sleep(rest)

    def hold(self) -> Hold:
        """A hold that holds nothing: wall time passes whatever the program does."""
        return Hold()
