"""Micro-benchmark of the end portions (thesis VI) on the 100-room synthetic office.

One :func:`planner.endportions.end_portions` and one
:func:`planner.endportions.diverge_portions` call per seeded random start (uniform in a
room, clearance at least ``r_min``, uniform heading; :func:`tools.bench.queries.
random_queries`), against the spines of the prebuilt smooth net and a shared
:class:`~planner.endportions.SpineIndex`. The net build and the world's index are not
timed. The whole query's goal (median 20 ms, p95 50 ms) leaves a few milliseconds to
each end portion. The calls are the query planner's: ``validated=False`` (candidates
checked by construction; the query validates the path it assembles) and
``reasons=False`` (no per-spine failure reasons when a candidate is found).

Times in [ms].
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.curves import r_min_circle
from planner.endportions import EndPortionResult, SpineIndex, diverge_portions, end_portions
from planner.geometry import Pose
from planner.limits import Limits
from planner.query.warmup import warm_up
from planner.roadmaps import Spine
from planner.world import World
from tools.bench.result import BenchResult

#: Per-call goals on the 2-core reference machine [ms]: a few ms each within a 20 ms query.
GOAL_MEDIAN_MS = 5.0
GOAL_P95_MS = 12.0


@dataclass(frozen=True)
class EndPortionCase:
    """The benchmark's fixed inputs: world, spines, their index, limits and the starts."""

    world: World
    spines: tuple[Spine, ...]
    index: SpineIndex
    limits: Limits
    starts: tuple[Pose, ...]


def endportion_case(n_rooms: int = 100, n_starts: int = 100, seed: int = 0) -> EndPortionCase:
    """The synthetic office, its smooth net's spines and ``n_starts`` seeded room starts."""
    import warnings

    from planner.config import RobotConfig
    from planner.roadmaps import build_smooth_net
    from planner.world import MapWarning
    from tools.bench.queries import bench_world, random_queries

    config = RobotConfig()
    limits = config.limits()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        _, world, layout = bench_world(n_rooms, seed=seed)
        net = build_smooth_net(world, config)
    spines = tuple(net.spine_net.spines)
    queries = random_queries(world, (n_starts + 1) // 2, seed,
                             clearance=r_min_circle(limits.kappa_max), layout=layout)
    starts = tuple(p for q in queries for p in (q.start, q.goal))[:n_starts]
    return EndPortionCase(world, spines, SpineIndex(spines), limits, starts)


def _time_calls(case: EndPortionCase,
                call: Callable[[Pose], EndPortionResult]) -> tuple[np.ndarray, int]:
    """Per-call times [ms] over the starts and how many calls found a candidate."""
    ms = np.empty(len(case.starts))
    found = 0
    for k, p in enumerate(case.starts):
        t0 = time.perf_counter()
        res = call(p)
        ms[k] = 1e3 * (time.perf_counter() - t0)
        found += bool(res.merge_entries or res.diverge_entries)
    return ms, found


def bench_endportions(n_rooms: int = 100, n_starts: int = 100, seed: int = 0) -> BenchResult:
    """Milliseconds per ``end_portions`` / ``diverge_portions`` call: median and p95.

    Parameters
    ----------
    n_rooms
        Rooms of the synthetic office.
    n_starts
        Seeded random starts (each used for one merge and one diverge call).
    seed
        Seed of the office and of the starts.
    """
    case = endportion_case(n_rooms, n_starts, seed)
    w, sp, ix, lim = case.world, case.spines, case.index, case.limits

    # As the query planner calls them: candidates checked by construction, the query
    # validates the path it assembles.
    def merge_call(p: Pose) -> EndPortionResult:
        return end_portions(p, sp, w, lim, index=ix, validated=False, reasons=False)

    def diverge_call(p: Pose) -> EndPortionResult:
        return diverge_portions(p, sp, w, lim, index=ix, validated=False, reasons=False)

    # Warm up (compiled kernels, imports, numpy dispatch, the index's frames) before timing.
    warm_up()
    for p in case.starts[:3]:
        merge_call(p)
        diverge_call(p)
    res = BenchResult(
        f"end portions per call ({n_rooms}-room synthetic office, {len(case.starts)} starts, "
        f"{len(sp)} spines)",
        ["procedure", "median ms", "p95 ms", "max ms", "with candidate"],
    )
    verdicts = []
    for name, call in (("end_portions", merge_call), ("diverge_portions", diverge_call)):
        ms, found = _time_calls(case, call)
        med, p95 = float(np.median(ms)), float(np.percentile(ms, 95))
        res.rows.append([name, f"{med:.2f}", f"{p95:.2f}", f"{float(ms.max()):.2f}",
                         f"{found}/{len(case.starts)}"])
        ok = med <= GOAL_MEDIAN_MS and p95 <= GOAL_P95_MS
        verdicts.append(f"{name}: {'meets' if ok else 'misses'} the goal")
    res.notes.append(f"goal per call: median <= {GOAL_MEDIAN_MS:g} ms, p95 <= {GOAL_P95_MS:g} ms "
                     "(the whole query's goals: median 20 ms, p95 50 ms); " + "; ".join(verdicts))
    return res


__all__ = ["EndPortionCase", "bench_endportions", "endportion_case"]
