"""``make bench``: the benchmarks behind the project's speed goals.

Each benchmark is a function returning a :class:`BenchResult`; :func:`main` runs the ones
asked for (all by default) and prints one table per benchmark. Figures depend on the
machine: the goals are stated for the project's 2-core reference machine.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass
class BenchResult:
    """Rows of one benchmark: a title, column names, rows and notes (goals, verdicts)."""

    title: str
    columns: list[str]
    rows: list[list[str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def render(self) -> str:
        """The result as a plain-text table."""
        widths = [len(c) for c in self.columns]
        for row in self.rows:
            widths = [max(w, len(v)) for w, v in zip(widths, row, strict=True)]
        lines = [f"== {self.title}"]
        lines.append("  ".join(c.ljust(w) for c, w in zip(self.columns, widths, strict=True)))
        for row in self.rows:
            lines.append("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))
        lines.extend(f"   {n}" for n in self.notes)
        return "\n".join(lines)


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


def _hal_frames() -> BenchResult:
    from tools.bench_hal import bench_hal_frames

    return bench_hal_frames()


def _sim_speed() -> BenchResult:
    from tools.bench_hal import bench_sim_speed

    return bench_sim_speed()


def _net() -> BenchResult:
    from tools.bench_net import bench_net

    return bench_net()


def _plan() -> BenchResult:
    from tools.bench_plan import bench_plan

    return bench_plan()


def _world_small() -> BenchResult:
    from tools.bench_world import bench_world_small

    return bench_world_small()


def _daemon() -> BenchResult:
    from tools.bench_daemon import bench_daemon

    return bench_daemon()


def _methods() -> BenchResult:
    from tools.bench_methods import bench_methods

    return bench_methods()


def _realmaps() -> BenchResult:
    from tools.bench_realmaps import bench_realmaps

    return bench_realmaps()


def _endportions() -> BenchResult:
    from tools.bench_endportions import bench_endportions

    return bench_endportions()


BENCHMARKS: dict[str, Callable[[], BenchResult]] = {
    "distance": bench_distance,
    "world": _world_small,
    "net": _net,
    "endportions": _endportions,
    "plan": _plan,
    "methods": _methods,
    "realmaps": _realmaps,
    "daemon": _daemon,
    "hal": _hal_frames,
    "sim": _sim_speed,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmarks named in ``argv`` (all when none) and print their tables."""
    parser = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run: {', '.join(BENCHMARKS)}")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}")
    for name in args.names or list(BENCHMARKS):
        print(BENCHMARKS[name]().render(), flush=True)
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
