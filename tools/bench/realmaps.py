"""Benchmark of the importer, the net and the query planner on maps made by others.

The maps are the ROS ``map_server`` maps in ``../shared/data/ros-maps`` (a TurtleBot3
office and Willow Garage), imported as the README advises for laser-scanned maps
(``--cell-size 0.1 --close-gaps 0.15``: fewer, longer walls, never more free space). For
each map the table gives the import and net build times, the net's size, and for seeded
random queries (:func:`tools.bench.queries.random_queries`, S and G ``r_min`` clear of
every wall, anywhere in the building) the success rate, the median and 95th percentile
query time and the median length. Every path is validated again; a query without a path
is counted with its reason. The planner is prepared (:meth:`QueryPlanner.prepare`)
before the timing starts.

Run ``python -m tools.bench realmaps`` (or ``python -m tools.bench.realmaps [--queries N]
[--maps DIR]``). Where the maps are absent (a clone without ``../shared``) the table has
one row saying so.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tools.bench.result import BenchResult

#: Where the ROS maps live, seen from the repository root.
MAPS_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ros-maps"
#: The maps: (name, YAML path below :data:`MAPS_DIR`).
MAPS = (("turtlebot3 office", "turtlebot3_office/map_office_raw.yaml"),
        ("willow garage", "willow/willow-full-0.05.yaml"))
#: The import settings the README gives for laser-scanned maps [m].
CELL_SIZE = 0.1
CLOSE_GAPS = 0.15
DEFAULT_QUERIES = 20

COLUMNS = ["map", "walls", "import s", "net s", "spines", "turns", "queries", "success",
           "median s", "p95 s", "median length m"]


def bench_realmaps(n_queries: int = DEFAULT_QUERIES, seed: int = 0, *,
                   maps_dir: Path = MAPS_DIR) -> BenchResult:
    """The table of the module docstring."""
    from planner.config import RobotConfig
    from planner.curves import r_min_circle, validate
    from planner.query import QueryPlanner
    from planner.roadmaps import build_smooth_net
    from planner.world import World, import_ros_map_report
    from tools.bench.queries import random_queries

    config = RobotConfig()
    limits = config.limits()
    clearance = r_min_circle(limits.kappa_max)
    res = BenchResult(
        f"maps made by others: import (cells {CELL_SIZE:g} m, gaps below {CLOSE_GAPS:g} m "
        f"closed), sensor net, {n_queries} random queries each (length cost)",
        list(COLUMNS),
    )
    reasons: Counter[str] = Counter()
    for name, rel in MAPS:
        yaml_path = maps_dir / rel
        if not yaml_path.is_file():
            res.rows.append([name, "-", "-", "-", "-", "-", "0", "-", "-", "-", "-"])
            res.notes.append(f"{name}: {yaml_path} is absent")
            continue
        t0 = time.perf_counter()
        report = import_ros_map_report(yaml_path, cell_size=CELL_SIZE, close_gaps=CLOSE_GAPS)
        world = World(report.map_data)
        t_import = time.perf_counter() - t0
        t0 = time.perf_counter()
        net = build_smooth_net(world, config)
        planner = QueryPlanner(world, net, config)
        model = planner.prepare("length")
        t_net = time.perf_counter() - t0
        queries = random_queries(world, n_queries, seed, clearance=clearance)
        seconds: list[float] = []
        lengths: list[float] = []
        invalid = 0
        for q in queries:
            t1 = time.perf_counter()
            plan = planner.plan(q.start, q.goal, cost=model)
            seconds.append(time.perf_counter() - t1)
            if plan.status == "ok" and plan.path is not None:
                lengths.append(plan.path.length)
                if validate(plan.path, world, limits):
                    invalid += 1
            else:
                reasons[f"{name}: {(plan.reason or '').split(':')[0]}"] += 1
        t = np.array(seconds)
        rate = f"{100.0 * len(lengths) / len(queries):.0f}%" if queries else "-"
        res.rows.append([
            name, str(len(world.walls)), f"{t_import:.2f}", f"{t_net:.2f}",
            str(len(net.spine_net.spines)), str(net.n_vertices), str(len(queries)), rate,
            f"{np.median(t):.2f}" if t.size else "-",
            f"{np.percentile(t, 95):.2f}" if t.size else "-",
            f"{np.median(lengths):.2f}" if lengths else "-",
        ])
        res.notes.append(f"{name}: {invalid} of {len(lengths)} paths failed re-validation "
                         "(goal 0)")
    for why, count in sorted(reasons.items()):
        res.notes.append(f"no path, {why}: {count}")
    res.notes.append(f"S and G {clearance:g} m clear of every wall; net s includes the search "
                     "landmarks")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (``--queries N``, ``--maps DIR``)."""
    parser = argparse.ArgumentParser(prog="python -m tools.bench.realmaps",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=DEFAULT_QUERIES,
                        help=f"queries per map (default {DEFAULT_QUERIES})")
    parser.add_argument("--maps", type=Path, default=MAPS_DIR,
                        help="folder of the ROS maps (default ../shared/data/ros-maps)")
    args = parser.parse_args(argv)
    print(bench_realmaps(args.queries, maps_dir=args.maps).render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
