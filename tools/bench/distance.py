"""Benchmark of the world's nearest-wall distance on many points of a large office."""

from __future__ import annotations

import time

import numpy as np

from tools.bench.result import BenchResult


def bench_distance(n_rooms: int = 400, n_points: int = 100_000, seed: int = 0) -> BenchResult:
    """Distance to the nearest wall for many points on a large synthetic office."""
    from planner.world import World, synthetic_office

    t0 = time.perf_counter()
    data = synthetic_office(n_rooms, seed=seed)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    world = World(data)
    t_index = time.perf_counter() - t0
    xmin, ymin, xmax, ymax = (
        float(data.boundary[:, 0].min()),
        float(data.boundary[:, 1].min()),
        float(data.boundary[:, 0].max()),
        float(data.boundary[:, 1].max()),
    )
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(xmin, xmax, n_points), rng.uniform(ymin, ymax, n_points)])
    world.distance(pts[:1000])  # warm caches before timing
    t0 = time.perf_counter()
    world.distance(pts)
    t_query = time.perf_counter() - t0
    res = BenchResult(
        f"distance to nearest wall ({n_rooms}-room synthetic office)",
        ["walls", "points", "seconds", "points/s", "generate s", "index s"],
    )
    res.rows.append(
        [
            str(len(world.walls.a)),
            str(n_points),
            f"{t_query:.3f}",
            f"{n_points / t_query:,.0f}",
            f"{t_gen:.2f}",
            f"{t_index:.2f}",
        ]
    )
    return res
