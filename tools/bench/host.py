"""How fast the host runs plain Python at the moment: a fixed reference loop, timed.

A virtual machine's CPUs share their physical cores with other work, and its speed
changes by whole factors from one second to the next while nothing of ours runs. Every
wall-clock figure of a benchmark moves with it. A benchmark that times this loop beside
its own runs shows which state the host was in for each of them: the same loop taking
longer means a slower host, not slower code.
"""

from __future__ import annotations

import math
import time

#: Iterations of the reference loop (a few milliseconds of plain Python).
REFERENCE_ITERATIONS = 100_000


def _reference_loop(n: int) -> float:
    """Plain float arithmetic in a Python loop, like the control loop's own code."""
    acc = 0.0
    for i in range(n):
        acc += (i * 0.5) % 7.0
    return acc


def reference_ms(repeats: int = 3, iterations: int = REFERENCE_ITERATIONS) -> float:
    """The fastest of ``repeats`` timings of the reference loop [ms].

    Parameters
    ----------
    repeats
        Timings taken back to back; the fastest is the host's speed now (a slower one
        was interrupted).
    iterations
        Iterations of the loop per timing.
    """
    if repeats < 1 or iterations < 1:
        raise ValueError(f"repeats and iterations must be >= 1, got {repeats}, {iterations}")
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        _reference_loop(iterations)
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best
