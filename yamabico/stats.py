"""Timing statistics of the daemon's loop (:class:`CycleStats`)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["CycleStats"]


@dataclass(frozen=True, slots=True)
class CycleStats:
    """Timing of the loop so far (times on the daemon's clock unless said otherwise).

    Parameters
    ----------
    cycles
        Cycles run.
    overruns
        Cycles that ended after the next deadline.
    missed_deadlines
        Deadlines skipped because of overruns.
    period_nominal
        ``1 / rate_hz`` [s].
    period_p50, period_p99, period_max
        Median, 99th percentile and largest measured period [s] (``nan`` before 2 cycles).
    jitter_p99, jitter_max
        99th percentile and largest ``|period - nominal|`` [s].
    lateness_max
        Largest delay of a cycle's start after its deadline [s].
    cpu_s
        CPU time of the loop thread spent inside cycles [s] (thread CPU time, so the
        planner's worker thread is not included); ``nan`` when the daemon does not
        measure it (``Daemon(cpu_time=False)``).
    cpu_share
        ``cpu_s`` over the clock time the loop ran (meaningful on a real clock only).
    """

    cycles: int
    overruns: int
    missed_deadlines: int
    period_nominal: float
    period_p50: float
    period_p99: float
    period_max: float
    jitter_p99: float
    jitter_max: float
    lateness_max: float
    cpu_s: float
    cpu_share: float

    def to_json(self) -> dict[str, float | int]:
        """The statistics as a JSON-ready dict."""
        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "missed_deadlines": self.missed_deadlines,
            "period_nominal_s": self.period_nominal,
            "period_p50_s": self.period_p50,
            "period_p99_s": self.period_p99,
            "period_max_s": self.period_max,
            "jitter_p99_s": self.jitter_p99,
            "jitter_max_s": self.jitter_max,
            "lateness_max_s": self.lateness_max,
            "cpu_s": self.cpu_s,
            "cpu_share": self.cpu_share,
        }

    @classmethod
    def from_periods(
        cls,
        periods: Iterable[float],
        nominal: float,
        *,
        cycles: int,
        overruns: int,
        missed_deadlines: int,
        lateness_max: float,
        cpu_s: float,
        run_time: float,
    ) -> CycleStats:
        """The statistics of the measured ``periods`` [s] around ``nominal`` [s].

        The other arguments are the loop's counters as they are; ``run_time`` is the clock
        time the loop ran [s] (``cpu_share`` is ``nan`` while it is 0).
        """
        p = np.asarray(list(periods), dtype=float)
        nan = math.nan
        if p.size:
            jit = np.abs(p - nominal)
            p50, p99, pmax = (float(np.percentile(p, 50)), float(np.percentile(p, 99)),
                              float(p.max()))
            j99, jmax = float(np.percentile(jit, 99)), float(jit.max())
        else:
            p50 = p99 = pmax = j99 = jmax = nan
        return cls(
            cycles=cycles,
            overruns=overruns,
            missed_deadlines=missed_deadlines,
            period_nominal=nominal,
            period_p50=p50,
            period_p99=p99,
            period_max=pmax,
            jitter_p99=j99,
            jitter_max=jmax,
            lateness_max=lateness_max,
            cpu_s=cpu_s,
            cpu_share=cpu_s / run_time if run_time > 0 else nan,
        )
