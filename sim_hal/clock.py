"""The simulation's virtual clock: time that runs as fast as the host allows.

Everything timed in the simulated devices (watchdogs, heartbeats, control periods) reads
time and sleeps through a :class:`hal.clock.Clock`, so the same code runs against the wall
clock (:class:`hal.clock.MonotonicClock`) or against a :class:`VirtualClock`, whose time
advances only when the simulation steps it. Times are in seconds [s].
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import math
from collections.abc import Callable

from hal.clock import Hold, Holds

__all__ = ["VirtualClock"]

#: A sleeper whose deadline is this close past the present is due [s].
_DUE_TOL = 1e-9


class VirtualClock:
    """Simulated time that advances only through :meth:`advance`.

    :meth:`sleep` registers a deadline and waits until :meth:`advance` has moved time to it
    or past it; sleepers wake in deadline order. The clock never moves by itself, so a task
    that sleeps on it while nothing advances it waits forever: the simulation runner (or the
    test) is the one that advances time. While a :meth:`hold` is held a sleep does not
    begin (it waits, in wall time, for the release), so a runner that advances time only to
    its sleepers' deadlines keeps it still meanwhile.

    Parameters
    ----------
    start
        Initial time [s].
    """

    def __init__(self, start: float = 0.0) -> None:
        if not math.isfinite(start):
            raise ValueError(f"VirtualClock start must be finite, got {start!r}")
        self._now = float(start)
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self._seq = itertools.count()
        # Set whenever somebody starts sleeping, so a runner can wait for work instead of
        # spinning when no task waits on time.
        self._sleeping = asyncio.Event()
        self._holds = Holds()
        self._stepper: Callable[[float | None], None] | None = None

    def now(self) -> float:
        """Current virtual time [s]."""
        return self._now

    def hold(self) -> Hold:
        """Keep sleeps from beginning until the hold is released (class docstring)."""
        return self._holds.hold()

    async def sleep(self, dt: float) -> None:
        """Wait until virtual time has advanced by ``dt`` [s] (yields once when ``dt <= 0``).

        The ``dt`` counts from when no hold is held any more.
        """
        if self._holds.held:
            await self._holds.wait()
        if not dt > 0.0:
            await asyncio.sleep(0)
            return
        loop = asyncio.get_running_loop()
        stepper = self._stepper
        # Nothing but this task can run: the loop has no ready callbacks.
        idle = not getattr(loop, "_ready", True)
        if stepper is not None and idle:
            deadline = self._now + dt
            first = self.next_deadline()
            if first is None or first > deadline + _DUE_TOL:
                # Nothing else can run and no other sleeper is due first: the stepper
                # moves time to this deadline, and this task goes on without waiting.
                stepper(deadline)
                if self._sleepers:
                    self._sleeping.set()
                return
        fut: asyncio.Future[None] = loop.create_future()
        heapq.heappush(self._sleepers, (self._now + dt, next(self._seq), fut))
        if stepper is not None and idle:
            # Nothing else can run: the free-running stepper would move time to the next
            # deadline as soon as this task waits, so it does so now, without a round
            # through the event loop for every sleep. Tasks it wakes besides this one run
            # at this task's next wait, before time moves again (the loop is not idle then).
            stepper(None)
            if fut.done():
                if self._sleepers:
                    self._sleeping.set()
                await fut
                return
        self._sleeping.set()
        await fut

    def attach_stepper(self, stepper: Callable[[float | None], None] | None) -> None:
        """Let ``stepper(t)`` (advance the simulation and this clock to time ``t``, or with
        ``None`` to the next deadline) run inside :meth:`sleep` when the event loop has
        nothing else to run; ``None`` detaches it."""
        self._stepper = stepper

    def next_deadline(self) -> float | None:
        """Earliest deadline of a waiting sleeper [s], ``None`` when nobody waits."""
        while self._sleepers and self._sleepers[0][2].done():
            heapq.heappop(self._sleepers)  # cancelled sleepers
        return self._sleepers[0][0] if self._sleepers else None

    def advance(self, dt: float) -> None:
        """Move time forward by ``dt`` [s] and wake every sleeper whose deadline passed.

        Woken tasks run at the caller's next ``await``; the caller should yield (for
        example ``await asyncio.sleep(0)``) to let them.
        """
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"VirtualClock.advance needs a finite dt >= 0, got {dt!r}")
        self._now += dt
        while self._sleepers and self._sleepers[0][0] <= self._now + _DUE_TOL:
            _, _, fut = heapq.heappop(self._sleepers)
            if not fut.done():
                fut.set_result(None)
        if not self._sleepers:
            self._sleeping.clear()

    async def wait_for_sleeper(self) -> None:
        """Return once at least one task sleeps on this clock."""
        while self.next_deadline() is None:
            self._sleeping.clear()
            await self._sleeping.wait()
