"""Threads of the parallel kernels: the launch lock and a per-thread thread count.

The kernels over a whole level of end-portion triples run their independent rows on
numba's threads (``parallel=True``); their results do not depend on the count. numba's
``workqueue`` layer, the one that is always there, aborts the process when two threads
launch parallel kernels at once, so every launch holds :data:`LAUNCH_LOCK`; :func:`threads`
sets the count for the planning thread only (``[planner] threads``), so that a control
loop keeps a core.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

import numba

#: Held around every launch of a parallel kernel (:func:`first_orders`,
#: :func:`screen_merges`, :func:`range_searches`). numba's ``workqueue`` threading layer, the
#: one that is always there, aborts the whole process when two threads launch parallel
#: kernels at once (``omp`` and ``tbb`` do not): planners in several threads then take
#: turns for the compiled part only.
LAUNCH_LOCK = threading.Lock()


@contextlib.contextmanager
def threads(n: int) -> Iterator[None]:
    """Run the parallel kernels launched from this thread on ``n`` threads (at most
    ``NUMBA_NUM_THREADS``) inside the block, then as before; ``0`` changes nothing.
    numba's thread count is per launching thread, so a planner thread can keep the
    other cores free for a control loop."""
    if n < 0:
        raise ValueError(f"threads must be >= 0, got {n!r}")
    if n == 0:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    try:
        yield
    finally:
        numba.set_num_threads(before)
