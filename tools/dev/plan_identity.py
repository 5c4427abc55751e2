"""Plan JSON of every benchmark query, for checking that a change keeps the plans.

Runs the queries of ``python -m tools.bench plan`` (200 room-to-room queries on the
100-room synthetic office, length cost) and of ``python -m tools.bench realmaps`` (20
queries per ROS map of ``../shared/data/ros-maps``, where present), writes each plan JSON
(``json.dumps`` of :meth:`Plan.to_json`, sorted keys) to ``OUT/<set>/<i>.json`` and a
manifest of their SHA-256 digests to ``OUT/manifest.txt``. Two runs' manifests compare
with ``diff``; ``--compare OLD`` does it and exits 1 on any difference.

``python -m tools.dev.plan_identity --out DIR [--compare OLD_DIR] [--queries N]``
"""

from __future__ import annotations

import argparse
import hashlib
import json
from collections.abc import Iterator, Sequence
from pathlib import Path

from planner.config import RobotConfig
from planner.curves import r_min_circle
from planner.query import Plan, QueryPlanner
from planner.roadmaps import build_smooth_net
from planner.world import World, import_ros_map_report
from tools.bench.queries import Query, bench_world, random_queries
from tools.bench.realmaps import CELL_SIZE, CLOSE_GAPS, MAPS, MAPS_DIR


def _plans(world: World, queries: Sequence[Query], config: RobotConfig) -> Iterator[Plan]:
    net = build_smooth_net(world, config)
    planner = QueryPlanner(world, net, config)
    model = planner.prepare("length")
    for q in queries:
        yield planner.plan(q.start, q.goal, cost=model)


def _sets(n_plan: int, n_real: int) -> Iterator[tuple[str, World, list[Query]]]:
    config = RobotConfig()
    limits = config.limits()
    bw = bench_world(100, seed=0)
    r_min = 3.0 / (2.0 * limits.kappa_max)
    yield "plan", bw.world, random_queries(bw.world, n_plan, 0, clearance=r_min,
                                           layout=bw.layout)
    for name, rel in MAPS:
        yaml_path = MAPS_DIR / rel
        if not yaml_path.is_file():
            continue
        report = import_ros_map_report(yaml_path, cell_size=CELL_SIZE, close_gaps=CLOSE_GAPS)
        world = World(report.map_data)
        clearance = r_min_circle(limits.kappa_max)
        yield name.replace(" ", "_"), world, random_queries(world, n_real, 0,
                                                            clearance=clearance)


def write_plans(out: Path, n_plan: int = 200, n_real: int = 20) -> list[str]:
    """Write every plan and the manifest; return the manifest's lines."""
    config = RobotConfig()
    lines: list[str] = []
    for label, world, queries in _sets(n_plan, n_real):
        folder = out / label
        folder.mkdir(parents=True, exist_ok=True)
        for i, plan in enumerate(_plans(world, queries, config)):
            text = json.dumps(plan.to_json(), sort_keys=True, allow_nan=False)
            (folder / f"{i}.json").write_text(text)
            digest = hashlib.sha256(text.encode()).hexdigest()
            lines.append(f"{label}/{i} {plan.status} {digest}")
    (out / "manifest.txt").write_text("\n".join(lines) + "\n")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the module docstring."""
    parser = argparse.ArgumentParser(prog="python -m tools.dev.plan_identity",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for plans")
    parser.add_argument("--compare", type=Path, help="folder of an earlier run")
    parser.add_argument("--queries", type=int, default=200, help="bench plan queries")
    args = parser.parse_args(argv)
    lines = write_plans(args.out, args.queries)
    print(f"{len(lines)} plans written to {args.out}")
    if args.compare is None:
        return 0
    old = (args.compare / "manifest.txt").read_text().splitlines()
    differ = [f"{a} != {b}" for a, b in zip(old, lines, strict=False) if a != b]
    if len(old) != len(lines):
        differ.append(f"{len(old)} plans before, {len(lines)} now")
    for d in differ:
        print(d)
    print("identical" if not differ else f"{len(differ)} differences")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
