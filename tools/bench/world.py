"""Benchmark of small world queries: one point, one segment, one arc, a few rays.

The per-query planner (end portions, validation of one path) asks the world thousands of
small questions, so their fixed cost matters more than their batch throughput. Each row is
the mean time of one call [us] over a fixed set of seeded inputs in the free space of a
synthetic office; the fastest of a few rounds counts (the machine may be busy).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from tools.bench.result import BenchResult

#: Goal for every single-item query on the 2-core reference machine [us].
GOAL_US = 100.0


def _time_per_call(
    fn: Callable[[int], Any], n_inputs: int, rounds: int, clock: Callable[[], float]
) -> float:
    """Fastest mean over ``rounds`` passes of ``fn(i)`` for ``i < n_inputs`` [us]."""
    fn(0)  # first call fills any lazy cache
    best = math.inf
    for _ in range(rounds):
        t0 = clock()
        for i in range(n_inputs):
            fn(i)
        best = min(best, (clock() - t0) / n_inputs)
    return best * 1e6


def measure_world_small(
    world: Any,
    seed: int = 0,
    n_inputs: int = 200,
    rounds: int = 5,
    clock: Callable[[], float] = time.perf_counter,
) -> list[tuple[str, int, float]]:
    """Time the small queries of ``world`` (a :class:`planner.world.World` or look-alike).

    Parameters
    ----------
    world
        The world measured.
    seed
        Seed of the query inputs.
    n_inputs
        Distinct inputs per query kind.
    rounds
        Passes over the inputs; the fastest counts.
    clock
        Clock read [s]: wall time by default; ``time.process_time`` leaves out the time
        other processes take on a busy machine.

    Returns
    -------
    list of (query, items, microseconds per call)
    """
    from planner.geometry import Arc

    rng = np.random.default_rng(seed)
    b = world.bounds
    lo = np.array([b.xmin, b.ymin])
    hi = np.array([b.xmax, b.ymax])
    cloud = rng.uniform(lo, hi, size=(40 * n_inputs, 2))
    # Queries of the planner start in free space, away from walls by about a robot radius.
    free = cloud[world.is_clear(cloud, 0.25)]
    n = n_inputs
    pts = free[:n]
    groups = free[: 10 * n].reshape(n, 10, 2)
    heading = rng.uniform(-math.pi, math.pi, size=n)
    length = rng.uniform(0.5, 3.0, size=n)
    seg_b = pts + length[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    arcs = [
        Arc(
            float(p[0]),
            float(p[1]),
            float(r),
            float(s),
            float(w),
        )
        for p, r, s, w in zip(
            pts,
            rng.uniform(0.4, 1.5, size=n),
            rng.uniform(-math.pi, math.pi, size=n),
            rng.choice([-1.0, 1.0], size=n) * rng.uniform(0.2, 2.5, size=n),
            strict=True,
        )
    ]
    fans = heading[:, None] + np.linspace(-math.pi / 2, math.pi / 2, 7)[None, :]
    r0 = 0.25
    cases: list[tuple[str, int, Callable[[int], Any]]] = [
        ("distance", 1, lambda i: world.distance(pts[i])),
        ("distance", 10, lambda i: world.distance(groups[i])),
        ("contains", 1, lambda i: world.contains(pts[i : i + 1])),
        ("contains", 10, lambda i: world.contains(groups[i])),
        ("is_clear", 1, lambda i: world.is_clear(pts[i : i + 1], r0)),
        ("is_clear", 10, lambda i: world.is_clear(groups[i], r0)),
        ("nearest_wall", 1, lambda i: world.nearest_wall(pts[i])),
        ("segment_clearance", 1, lambda i: world.segment_clearance(pts[i], seg_b[i])),
        ("arc_clearance", 1, lambda i: world.arc_clearance(arcs[i])),
        ("segment_is_clear", 1, lambda i: world.segment_is_clear(pts[i], seg_b[i], r0)),
        ("arc_is_clear", 1, lambda i: world.arc_is_clear(arcs[i], r0)),
        ("walls_near r=2 m", 1, lambda i: world.walls_near(pts[i], 2.0)),
        ("intersect_segment", 1, lambda i: world.intersect_segment(pts[i], seg_b[i])),
        ("ray_cast 5 m", 1, lambda i: world.ray_cast(pts[i : i + 1], heading[i : i + 1], 5.0)),
        (
            "ray_cast 5 m",
            7,
            lambda i: world.ray_cast(np.repeat(pts[i : i + 1], 7, axis=0), fans[i], 5.0),
        ),
    ]
    return [(name, items, _time_per_call(fn, n, rounds, clock)) for name, items, fn in cases]


def bench_world_small(n_rooms: int = 100, seed: int = 0) -> BenchResult:
    """Microseconds per call of each small world query on a synthetic office.

    Parameters
    ----------
    n_rooms
        Rooms of the synthetic office (100 rooms: about a thousand walls).
    seed
        Seed of the office and of the query inputs.
    """
    from planner.world import MapWarning, World, synthetic_office

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        world = World(synthetic_office(n_rooms, seed=seed))
    res = BenchResult(
        f"small world queries ({n_rooms}-room synthetic office, {len(world.walls)} walls)",
        ["query", "items", "us/call", "cpu us/call", "goal"],
    )
    wall = measure_world_small(world, seed=seed)
    # Processor time leaves out what other processes take on a busy machine.
    cpu = measure_world_small(world, seed=seed, clock=time.process_time)
    missed = 0
    for (name, items, us), (_, _, cpu_us) in zip(wall, cpu, strict=True):
        verdict = ("ok" if us <= GOAL_US else "MISSED") if items == 1 else "-"
        missed += verdict == "MISSED"
        res.rows.append([name, str(items), f"{us:.1f}", f"{cpu_us:.1f}", verdict])
    res.notes.append(
        f"goal: every single-item query <= {GOAL_US:g} us wall time "
        f"({'ok' if missed == 0 else f'{missed} MISSED'})"
    )
    return res


if __name__ == "__main__":
    print(bench_world_small().render())
