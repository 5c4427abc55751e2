"""Benchmark of building smooth nets on synthetic offices, and its speed goals.

The time measured is :func:`planner.roadmaps.build_smooth_net`: spines, junctions and
turns, smoothing of every turn, sonar coverage and the graph. The world's index (built
once per map, shared with every other query) is reported apart.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from tools.bench.result import BenchResult

#: Rooms of the synthetic offices measured.
ROOMS = (25, 100, 400)

#: Goals on the 2-core reference machine [s] and for the log-log slope.
GOAL_100 = 1.0
GOAL_400 = 5.0
GOAL_SLOPE = 1.3


def loglog_slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of ``log y`` against ``log x``."""
    lx, ly = np.log(np.asarray(x, dtype=float)), np.log(np.asarray(y, dtype=float))
    return float(np.polyfit(lx, ly, 1)[0])


def bench_net(rooms: tuple[int, ...] = ROOMS, seed: int = 0, repeat: int = 2) -> BenchResult:
    """Build the net of synthetic offices of ``rooms`` rooms with both methods.

    Parameters
    ----------
    rooms
        Office sizes to measure.
    seed
        Seed of the generated offices.
    repeat
        Builds per case; the fastest counts (the machine may be busy).
    """
    from planner.config import RobotConfig
    from planner.roadmaps import build_smooth_net
    from planner.world import MapWarning, World, synthetic_office

    config = RobotConfig()
    res = BenchResult(
        "smooth net build (spines + junctions + smoothing + graph), synthetic offices",
        ["method", "rooms", "walls", "spines", "junctions", "turns", "smoothed", "seconds",
         "index s"],
    )
    # Warm up (imports, numpy and quadrature caches) so the smallest case is not penalised.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        warm = World(synthetic_office(4, seed=seed))
    for method in ("sensor", "freeway"):
        build_smooth_net(warm, config, method)
    series: dict[str, tuple[list[float], list[float]]] = {}
    verdicts: dict[tuple[str, int], float] = {}
    for n in rooms:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)
            data = synthetic_office(n, seed=seed)
        t0 = time.perf_counter()
        world = World(data)
        t_index = time.perf_counter() - t0
        walls = len(world.walls)
        for method in ("sensor", "freeway"):
            best = math.inf
            net = None
            for _ in range(max(1, repeat)):
                t0 = time.perf_counter()
                net = build_smooth_net(world, config, method)
                best = min(best, time.perf_counter() - t0)
            assert net is not None
            st = net.stats()
            res.rows.append([
                method, str(n), str(walls), str(st.spines), str(st.junctions), str(st.turns),
                str(st.turns_smoothed), f"{best:.3f}", f"{t_index:.2f}",
            ])
            xs, ys = series.setdefault(method, ([], []))
            xs.append(float(walls))
            ys.append(best)
            verdicts[(method, n)] = best
    for method, (xs, ys) in series.items():
        if len(xs) >= 2:
            slope = loglog_slope(xs, ys)
            ok = "ok" if slope <= GOAL_SLOPE else "MISSED"
            res.notes.append(
                f"{method}: log-log slope of seconds vs walls {slope:.2f} "
                f"(goal <= {GOAL_SLOPE}: {ok})"
            )
    for (method, n), seconds in sorted(verdicts.items()):
        goal = {100: GOAL_100, 400: GOAL_400}.get(n)
        if goal is not None:
            ok = "ok" if seconds <= goal else "MISSED"
            res.notes.append(f"{method}, {n} rooms: {seconds:.2f} s (goal <= {goal:g} s: {ok})")
    return res


if __name__ == "__main__":
    print(bench_net().render())
