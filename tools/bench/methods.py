"""Benchmark of the four global-layer methods on the same maps and the same queries.

For each map (the bundled office, and the 25- and 100-room synthetic offices of
:func:`tools.bench.queries.bench_world`) and each method (``sensor``, ``freeway``,
``visibility``, ``nominal``) the table gives the build time of the smooth net (with the
query planner's search landmarks, :meth:`planner.query.QueryPlanner.prepare`), the success
rate of the same seeded random queries (:func:`tools.bench.queries.random_queries`, S and
G ``r_min = 3 / (2 kappa_max)`` clear of every wall, room to room on the synthetic
offices), the median length [m] and the median sonar cost (8.6, the search cost used) of
the paths found, and the median query time.

A method that cannot be built (not installed, or failing) gets a row saying why. The
visibility net grows as the cube of the number of corners (III.B.4, V.B.5): on the
100-room office it has millions of nodes and takes minutes and gigabytes to build (the
README gives the figures of a run). With
``quick=True`` (``--quick``) a visibility net of more than ``max_circles`` circular
vertices is not built, and the row says so. Queries stop when a (map, method) pair has
used its ``budget`` seconds; the row then says how many of the queries were run, and the
rates are over those.

Run ``python -m tools.bench.methods [--queries N] [--budget S] [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planner.query.warmup import warm_up
from tools.bench.result import BenchResult

if TYPE_CHECKING:
    from planner.config import RobotConfig
    from planner.world import World
    from tools.bench.queries import Query

METHODS = ("sensor", "freeway", "visibility", "nominal")
ROOMS = (25, 100)
#: Queries per map, the same for every method of the map.
DEFAULT_QUERIES = 200
#: Seconds of queries per (map, method) pair: enough for the 200 queries of every method,
#: the visibility net's included (they take seconds each); a row that reaches it says how
#: many it ran.
DEFAULT_BUDGET = 3000.0
MAX_CIRCLES = 400

COLUMNS = ["map", "method", "build s", "queries", "success", "median m", "median cost",
           "median query s", "note"]


@dataclass(frozen=True)
class MethodRow:
    """Figures of one (map, method) pair; ``None`` where there is nothing to report."""

    map_name: str
    method: str
    build_seconds: float | None
    asked: int
    run: int
    solved: int
    lengths: tuple[float, ...]
    costs: tuple[float, ...]
    seconds: tuple[float, ...]
    note: str = ""

    def cells(self) -> list[str]:
        """The table row."""
        def med(xs: Sequence[float], fmt: str) -> str:
            return format(float(np.median(xs)), fmt) if xs else "-"

        build = "-" if self.build_seconds is None else f"{self.build_seconds:.2f}"
        rate = f"{100.0 * self.solved / self.run:.0f}%" if self.run else "-"
        queries = f"{self.run}/{self.asked}" if self.run != self.asked else str(self.run)
        return [self.map_name, self.method, build, queries, rate, med(self.lengths, ".2f"),
                med(self.costs, ".2f"), med(self.seconds, ".2f"), self.note]


def _circles(world: World, config: RobotConfig) -> int:
    from planner.roadmaps import circular_vertices, visibility_geometry

    return len(circular_vertices(world, visibility_geometry(config.limits())))


def bench_method(
    name: str, world: World, queries: Sequence[Query], method: str, *, budget: float,
    quick: bool = False, max_circles: int = MAX_CIRCLES,
) -> MethodRow:
    """Build the net of ``world`` with ``method`` and run ``queries`` on it (sonar cost)."""
    from planner.config import RobotConfig
    from planner.query import QueryPlanner
    from planner.roadmaps import build_smooth_net

    config = RobotConfig()
    n = len(queries)
    if method == "visibility" and quick:
        count = _circles(world, config)
        if count > max_circles:
            return MethodRow(name, method, None, n, 0, 0, (), (), (),
                             f"not built: {count} circular vertices > {max_circles} (turns "
                             "grow as n^3; without --quick it is built)")
    t0 = time.perf_counter()
    try:
        net = build_smooth_net(world, config, method)
    except ImportError as exc:
        return MethodRow(name, method, None, n, 0, 0, (), (), (), f"not available: {exc}")
    except Exception as exc:  # a failing method is a row, not a crash
        return MethodRow(name, method, None, n, 0, 0, (), (), (),
                         f"build failed: {type(exc).__name__}: {exc}"[:120])
    planner = QueryPlanner(world, net, config)
    planner.prepare("sonar")  # search landmarks: once per net and model, like the net
    build = time.perf_counter() - t0
    lengths: list[float] = []
    costs: list[float] = []
    seconds: list[float] = []
    run = solved = 0
    started = time.perf_counter()
    for q in queries:
        if time.perf_counter() - started > budget:
            break
        t1 = time.perf_counter()
        plan = planner.plan(q.start, q.goal, cost="sonar")
        seconds.append(time.perf_counter() - t1)
        run += 1
        if plan.status == "ok" and plan.path is not None and plan.cost is not None:
            solved += 1
            lengths.append(plan.path.length)
            costs.append(float(plan.cost))
    note = f"budget of {budget:g} s reached" if run < n else ""
    return MethodRow(name, method, build, n, run, solved, tuple(lengths), tuple(costs),
                     tuple(seconds), note)


def bench_methods(
    n_queries: int = DEFAULT_QUERIES,
    seed: int = 0,
    *,
    rooms: Sequence[int] = ROOMS,
    office: bool = True,
    methods: Sequence[str] = METHODS,
    budget: float = DEFAULT_BUDGET,
    quick: bool = False,
    max_circles: int = MAX_CIRCLES,
) -> BenchResult:
    """The table of the four methods (module docstring).

    Parameters
    ----------
    n_queries
        Queries per map (the same for every method of that map).
    seed
        Seed of the synthetic offices and of the queries.
    rooms
        Sizes of the synthetic offices.
    office
        Include the bundled office map.
    methods
        Methods to measure.
    budget
        Seconds of queries per (map, method) pair.
    quick
        Skip visibility nets of more than ``max_circles`` circular vertices.
    max_circles
        Largest number of circular vertices of a visibility net built with ``quick``.
    """
    from planner.config import RobotConfig
    from planner.curves import r_min_circle
    from planner.world import MapWarning, World, load_map
    from tools.bench.queries import bench_world, random_queries

    # The planner's compiled kernels, once (their first compile is not a build time).
    warm_up()
    clearance = r_min_circle(RobotConfig().limits().kappa_max)
    res = BenchResult(
        f"global layer methods: build, then the same {n_queries} random queries per map "
        "(sonar cost)",
        list(COLUMNS),
    )
    cases: list[tuple[str, World, list[Query]]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        if office:
            world = World(load_map("office"))
            cases.append(("office", world, list(random_queries(world, n_queries, seed,
                                                               clearance=clearance))))
        for n in rooms:
            bw = bench_world(n, seed=seed)
            cases.append((f"{n} rooms", bw.world, list(random_queries(
                bw.world, n_queries, seed, clearance=clearance, layout=bw.layout))))
    for name, world, queries in cases:
        for method in methods:
            row = bench_method(name, world, queries, method, budget=budget, quick=quick,
                               max_circles=max_circles)
            res.rows.append(row.cells())
    res.notes.append(
        f"success over the queries run; medians over the solved ones; S and G {clearance:g} m "
        "clear of every wall"
    )
    if any("/" in row[3] for row in res.rows):
        res.notes.append(
            "a row with k/N queries ran only the first k (query budget): its medians are "
            "not comparable with the full rows"
        )
    if n_queries < 200:
        res.notes.append(f"{n_queries} queries per map (the README's table: --queries 200)")
    if not math.isfinite(budget):
        res.notes.append("no query budget")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (``--queries N``, ``--budget S``, ``--quick``)."""
    parser = argparse.ArgumentParser(prog="python -m tools.bench.methods", description=__doc__)
    parser.add_argument("--queries", type=int, default=DEFAULT_QUERIES,
                        help=f"queries per map (default {DEFAULT_QUERIES})")
    parser.add_argument("--budget", type=float, default=DEFAULT_BUDGET,
                        help=f"seconds of queries per map and method (default {DEFAULT_BUDGET:g})")
    parser.add_argument("--quick", action="store_true",
                        help=f"skip visibility nets of more than {MAX_CIRCLES} circular vertices")
    args = parser.parse_args(argv)
    if args.queries < 0:
        parser.error("--queries must be >= 0")
    print(bench_methods(args.queries, budget=args.budget, quick=args.quick).render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
