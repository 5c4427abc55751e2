"""The fair benchmark on maps made by others: our planner beside OMPL on the same queries.

Maps: the ROS ``map_server`` maps in ``../shared/data/ros-maps`` (a TurtleBot3 office and
Willow Garage), imported as the README advises for laser-scanned maps (``--cell-size 0.1
--close-gaps 0.15``: fewer, longer walls, never more free space), and the 100-room
synthetic office of :func:`tools.bench.queries.bench_world`. The robot is
:func:`bench_config`'s: ``r0 = 0.25 m``, ``kappa_max = 2 /m``, ``kappa_dot_max = 4 /m^2``,
sonar range 0.3-1.5 m.

Queries, seeded, S and G at least :data:`CLEARANCE` from every wall: a set *anywhere*
in the building (:func:`tools.bench.queries.random_queries` without a layout) and a *near*
set whose goal lies 1-3 m from the start (:func:`tools.bench.queries.near_queries`).
Every planner gets the same queries:

* **ours**: the sensor net and :meth:`QueryPlanner.prepare` once per map (timed apart, its
  landmarks on their own), then one :meth:`QueryPlanner.plan` per query with the length
  cost (the bar RRT*'s lengths are measured by); every path it returns is checked again
  by :func:`planner.curves.validate`;
* **ours, lanes**: on the ROS maps, the same on the net the README advises for
  laser-scanned maps, with ``[planner] lane_spacing`` :data:`LANE_SPACING`
  (:mod:`planner.roadmaps.lanes`);
* **ours, default cost**: the same queries planned with the config's ``[cost] model``
  (``sonar``, with its stop and reversal penalties), the cost the robot drives: its
  stops that are not cusps are the ones a mission meets;
* **OMPL RRTConnect** (5 s budget; it returns its first solution) and **OMPL RRT\\*** (1 s,
  its best path at the end of the budget), Reeds-Shepp with turning radius
  ``1 / kappa_max``, states checked on the map's precomputed clearance grid
  (:mod:`tools.bench.clearance`), every returned path checked again with the world's exact
  distances (:mod:`tools.bench.ompl`).

Columns: success (valid paths returned), median and 95th percentile time over every query
(a query OMPL does not solve costs its budget; ours answers every query, with a path or a
reason), median length, reversals per path, the share of the paths' length driven
backward (ours: the backward pieces; OMPL: the samples' steps against the heading; a
Reeds-Shepp path drives either way at the same cost, ours drives the net forward), and
paths with a stop that is not a cusp (ours: :meth:`planner.curves.Path.stops`; OMPL:
curvature jumps away from its cusps, which a robot within ``kappa_dot_max`` takes only at
rest, :func:`tools.bench.ompl.curvature_stops`) over the solved queries, and the returned
paths that failed the independent check. The
notes give each map's build figures, the ratio of our median time to RRTConnect's and of
our median length to RRT*'s on the queries both solve, and the goals' verdicts.

Run ``python -m tools.bench realmaps`` (or ``python -m tools.bench.realmaps [--queries N]
[--maps DIR] [--no-ompl]``). Where a ROS map is absent (a clone without ``../shared``) its
row says so.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from planner.config import LimitsSection, RobotConfig, SonarSection
from planner.curves import validate
from planner.limits import Limits
from planner.query import CostModel, QueryPlanner
from planner.roadmaps import build_smooth_net
from planner.world import World, import_ros_map_report
from tools.bench.clearance import ClearanceGrid
from tools.bench.ompl import PlannerName, ompl_available, ompl_plan
from tools.bench.queries import Query, bench_world, near_queries, random_queries
from tools.bench.result import BenchResult

#: Where the ROS maps live, seen from the repository root.
MAPS_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ros-maps"
#: The maps: (name, YAML path below :data:`MAPS_DIR`).
MAPS = (("turtlebot3 office", "turtlebot3_office/map_office_raw.yaml"),
        ("willow garage", "willow/willow-full-0.05.yaml"))
#: The synthetic office's row name and rooms.
OFFICE = "100-room office"
OFFICE_ROOMS = 100
#: The import settings the README gives for laser-scanned maps [m].
CELL_SIZE = 0.1
CLOSE_GAPS = 0.15
#: The lane spacing the README gives for laser-scanned maps [m] (``[planner]
#: lane_spacing``): their ragged walls' spines a cell apart are one lane.
LANE_SPACING = 0.2
DEFAULT_QUERIES = 20
#: Least distance from S and G to every wall [m].
CLEARANCE = 0.8
#: Distance range of the near set's goals from their starts [m].
NEAR = (1.0, 3.0)
#: OMPL's planners and budgets [s].
RRTCONNECT_S = 5.0
RRTSTAR_S = 1.0
#: Goals of the real-buildings work (on this machine).
GOAL_SUCCESS = 0.99
GOAL_MEDIAN_S = 0.020
GOAL_LENGTH_RATIO = 1.1
GOAL_NEAR_LENGTH_RATIO = 1.3
#: Largest share of paths with a stop that is not a cusp, planned with the default cost.
GOAL_STOP_SHARE = 0.05

COLUMNS = ["map", "queries", "planner", "success", "median s", "p95 s", "median length m",
           "reversals/path", "backward %", "non-cusp stops", "invalid"]


def bench_config() -> RobotConfig:
    """The benchmark's robot: ``r0 = 0.25 m``, ``kappa_max = 2 /m``, ``kappa_dot_max =
    4 /m^2``, sonar range 0.3-1.5 m; every other key at its default."""
    return RobotConfig(limits_section=LimitsSection(kappa_max=2.0, kappa_dot_max=4.0),
                       sonar=SonarSection(w_min=0.3, w_max=1.5))


@dataclass(frozen=True)
class Outcome:
    """One query of one planner.

    Attributes
    ----------
    solved
        Whether a path was returned (valid or not: see ``valid``).
    seconds
        Time to the answer [s]; a query OMPL does not solve costs its planning time.
    length_m
        Path length [m], None without a path.
    reversals
        Cusps of the path (0 without one).
    backward_m
        Length of the path driven backward [m] (0 without one).
    other_stops
        Stops that are not cusps (0 without a path).
    valid
        Whether the returned path passed the independent check; None without one.
    reason
        Why there is no path (ours), or OMPL's status.
    """

    solved: bool
    seconds: float
    length_m: float | None
    reversals: int
    backward_m: float
    other_stops: int
    valid: bool | None
    reason: str | None

    @property
    def ok(self) -> bool:
        """A valid path was returned."""
        return self.solved and bool(self.valid)


def run_ours(planner: QueryPlanner, model: CostModel, queries: Sequence[Query], world: World,
             limits: Limits) -> list[Outcome]:
    """Plan every query with the prepared ``planner``; every path validated again."""
    out: list[Outcome] = []
    for q in queries:
        t0 = time.perf_counter()
        plan = planner.plan(q.start, q.goal, cost=model)
        seconds = time.perf_counter() - t0
        path = plan.path if plan.status == "ok" else None
        if path is None:
            reason = (plan.reason or "no reason given").split(":")[0]
            out.append(Outcome(False, seconds, None, 0, 0.0, 0, None, reason))
            continue
        valid = not validate(path, world, limits)
        backward = sum(p.length for p in path.pieces if p.direction < 0)
        out.append(Outcome(True, seconds, path.length, path.reversals, backward,
                           path.non_cusp_stops, valid, None))
    return out


def run_ompl(world: World, queries: Sequence[Query], limits: Limits, grid: ClearanceGrid,
             planner: PlannerName, budget_s: float, seed: int) -> list[Outcome]:
    """Plan every query with OMPL's ``planner`` (see :func:`tools.bench.ompl.ompl_plan`)."""
    out: list[Outcome] = []
    for k, q in enumerate(queries):
        r = ompl_plan(world, q, turning_radius=limits.r_turn_min, r0=limits.r0,
                      kappa_dot_max=limits.kappa_dot_max, budget_s=budget_s, planner=planner,
                      seed=seed if k == 0 else None, grid=grid)
        out.append(Outcome(r.exact, r.planning_time_s, r.length_m if r.exact else None,
                           r.cusps, r.backward_m, r.other_stops,
                           r.valid if r.exact else None, None if r.exact else r.status))
    return out


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def row(map_name: str, set_name: str, planner: str, outcomes: Sequence[Outcome]) -> list[str]:
    """One row of the table (module docstring) for a planner's outcomes on a query set."""
    n = len(outcomes)
    ok = [o for o in outcomes if o.ok]
    times = np.array([o.seconds for o in outcomes])
    lengths = [o.length_m for o in ok if o.length_m is not None]
    stopped = sum(1 for o in ok if o.other_stops > 0)
    backward = _backward_share(ok)
    return [
        map_name,
        f"{set_name} {n}",
        planner,
        f"{len(ok)}/{n}",
        _fmt(float(np.median(times)) if n else None),
        _fmt(float(np.percentile(times, 95.0)) if n else None),
        _fmt(float(np.median(lengths)) if lengths else None, 1),
        _fmt(sum(o.reversals for o in ok) / len(ok) if ok else None, 1),
        _fmt(backward, 0),
        f"{stopped} ({100.0 * stopped / len(ok):.0f}%)" if ok else "-",
        str(sum(1 for o in outcomes if o.solved and not o.valid)),
    ]


def _backward_share(solved: Sequence[Outcome]) -> float | None:
    """The share of the ``solved`` paths' whole length driven backward [%], so that long
    paths weigh as they drive; None without any length."""
    total = sum(_length(o) for o in solved)
    return 100.0 * sum(o.backward_m for o in solved) / total if total > 0.0 else None


def _both(a: Sequence[Outcome], b: Sequence[Outcome]) -> list[int]:
    return [k for k, (x, y) in enumerate(zip(a, b, strict=True)) if x.ok and y.ok]


def _median(values: Sequence[float]) -> float:
    return float(np.median(np.array(values)))


@dataclass(frozen=True)
class MapCase:
    """A map of the table: its world and how long it took to get there.

    Attributes
    ----------
    name
        Row name.
    world
        The map's world.
    import_s
        Import time [s] (None for the synthetic office, which is generated).
    """

    name: str
    world: World
    import_s: float | None


def _cases(maps_dir: Path, office: bool, res: BenchResult) -> list[MapCase | str]:
    """The maps in table order; an absent ROS map is its name (a row says so)."""
    out: list[MapCase | str] = []
    for name, rel in MAPS:
        yaml_path = maps_dir / rel
        if not yaml_path.is_file():
            out.append(name)
            res.notes.append(f"{name}: {yaml_path} is absent")
            continue
        t0 = time.perf_counter()
        report = import_ros_map_report(yaml_path, cell_size=CELL_SIZE, close_gaps=CLOSE_GAPS)
        world = World(report.map_data)
        out.append(MapCase(name, world, time.perf_counter() - t0))
    if office:
        out.append(MapCase(OFFICE, bench_world(OFFICE_ROOMS, seed=0).world, None))
    return out


def _verdict(ok: bool) -> str:
    return "ok" if ok else "MISSED"


def bench_realmaps(n_queries: int = DEFAULT_QUERIES, seed: int = 0, *,
                   maps_dir: Path = MAPS_DIR, office: bool = True, with_ompl: bool = True,
                   rrtconnect_s: float = RRTCONNECT_S, rrtstar_s: float = RRTSTAR_S
                   ) -> BenchResult:
    """The table of the module docstring.

    Parameters
    ----------
    n_queries
        Queries of each set (anywhere, near) per map (>= 1).
    seed
        Seed of the queries and of OMPL.
    maps_dir
        Folder of the ROS maps.
    office
        Whether to add the 100-room synthetic office.
    with_ompl
        Whether to run OMPL (skipped with a note when its bindings do not import).
    rrtconnect_s, rrtstar_s
        OMPL's budgets per query [s].
    """
    if n_queries < 1:
        raise ValueError(f"n_queries must be >= 1, got {n_queries}")
    config = bench_config()
    lanes_config = replace(config, planner=replace(config.planner, lane_spacing=LANE_SPACING))
    limits = config.limits()
    res = BenchResult(
        f"maps made by others: ours beside OMPL on the same queries (S and G >= {CLEARANCE:g} m "
        f"from walls; r0 {limits.r0:g} m, kappa_max {limits.kappa_max:g} 1/m, kappa_dot_max "
        f"{limits.kappa_dot_max:g} 1/m^2, sonar {config.sonar.w_min:g}-{config.sonar.w_max:g} m;"
        " length cost)",
        list(COLUMNS),
    )
    ompl = with_ompl and ompl_available()
    if with_ompl and not ompl:
        res.notes.append("OMPL skipped: its bindings cannot be imported (PyPI 'ompl', the "
                         "optional 'bench' extra)")
    reasons: Counter[str] = Counter()
    goals: list[str] = []
    for case in _cases(maps_dir, office, res):
        if isinstance(case, str):
            res.rows.append([case, "0"] + ["-"] * (len(COLUMNS) - 2))
            continue
        world = case.world
        # The README's advice for laser-scanned maps includes their lanes.
        variants = [("ours", config)] + ([] if case.import_s is None else [
            (f"ours, lanes {LANE_SPACING:g} m", lanes_config)])
        prepared = []
        for label, cfg in variants:
            t0 = time.perf_counter()
            net = build_smooth_net(world, cfg)
            t_net = time.perf_counter() - t0
            planner = QueryPlanner(world, net, cfg)
            t0 = time.perf_counter()
            # The landmarks first, timed on their own; prepare then finds them made.
            planner.landmarks(planner.cost_model("length"))
            t_marks = time.perf_counter() - t0
            model = planner.prepare("length")
            t_prepare = time.perf_counter() - t0
            prepared.append((label, planner, model, planner.prepare(None)))
            imported = ("generated" if case.import_s is None
                        else f"import {case.import_s:.2f} s")
            res.notes.append(
                f"{case.name}, {label}: {len(world.walls)} walls ({imported}), sensor net "
                f"{t_net:.2f} s ({len(net.spine_net.spines)} spines, {net.n_vertices} turns, "
                f"{net.n_nodes} nodes), prepare {t_prepare:.2f} s (landmarks {t_marks:.2f} s)")
        grid: ClearanceGrid | None = None
        if ompl:
            t0 = time.perf_counter()
            grid = ClearanceGrid.build(world, limits.r0)
            res.notes.append(f"{case.name}: clearance grid {time.perf_counter() - t0:.2f} s")
        sets = (("anywhere", random_queries(world, n_queries, seed, clearance=CLEARANCE)),
                ("near", near_queries(world, n_queries, seed, clearance=CLEARANCE, near=NEAR)))
        for set_name, queries in sets:
            # Per net: its label, its outcomes with the length cost and with the default.
            mine: list[tuple[str, list[Outcome], list[Outcome]]] = []
            for label, planner, model, default in prepared:
                ours = run_ours(planner, model, queries, world, limits)
                res.rows.append(row(case.name, set_name, label, ours))
                for o in ours:
                    if o.reason is not None:
                        reasons[f"{case.name}, {set_name}, {label}: {o.reason}"] += 1
                driven = run_ours(planner, default, queries, world, limits)
                res.rows.append(row(case.name, set_name,
                                    f"{label}, {default.name} cost (default)", driven))
                mine.append((label, ours, driven))
                head = f"{case.name}, {set_name}, {label}"
                ok = sum(o.ok for o in ours) / len(ours)
                median = _median([o.seconds for o in ours])
                goals.append(f"{head}: success {100 * ok:.0f}% (goal >= "
                             f"{100 * GOAL_SUCCESS:.0f}%: {_verdict(ok >= GOAL_SUCCESS)}), "
                             f"median {1e3 * median:.1f} ms (goal <= {1e3 * GOAL_MEDIAN_S:g} "
                             f"ms: {_verdict(median <= GOAL_MEDIAN_S)})")
                solved = [o for o in driven if o.ok]
                share = sum(o.other_stops > 0 for o in solved) / max(len(solved), 1)
                goals.append(f"{head}: paths with a stop that is not a cusp, with the cost "
                             f"the robot drives ({default.name}): {100 * share:.0f}% (goal <= "
                             f"{100 * GOAL_STOP_SHARE:.0f}%: "
                             f"{_verdict(share <= GOAL_STOP_SHARE)})")
            for label, ours, driven in mine[1:]:
                goals.extend(_per_query(f"{case.name}, {set_name}, {label}", mine[0][1:],
                                        (ours, driven)))
            if grid is None:
                continue
            runs: dict[str, list[Outcome]] = {}
            ompl_runs: tuple[tuple[str, PlannerName, float], ...] = (
                ("OMPL RRTConnect", "rrtconnect", rrtconnect_s),
                ("OMPL RRT*", "rrtstar", rrtstar_s))
            for label, name, budget in ompl_runs:
                runs[name] = run_ompl(world, queries, limits, grid, name, budget, seed)
                res.rows.append(row(case.name, set_name, f"{label} ({budget:g} s)",
                                    runs[name]))
            for label, ours, _ in mine:
                goals.extend(_comparisons(f"{case.name}, {set_name}, {label}", set_name,
                                          ours, runs))
    for why, count in sorted(reasons.items()):
        res.notes.append(f"ours, no path, {why}: {count}")
    res.notes.extend(goals)
    res.notes.append(
        "times: every query, to its answer (OMPL's unsolved ones cost their budget); "
        "lengths, reversals and stops: the solved queries; invalid: returned paths that "
        "failed the independent check (ours: planner.curves.validate; OMPL: World's exact "
        "distances every 2 mm), not counted as solved")
    return res


def _comparisons(head: str, set_name: str, ours: Sequence[Outcome],
                 runs: dict[str, list[Outcome]]) -> list[str]:
    """The notes (each starting with ``head``) comparing ours with RRTConnect (time) and
    RRT* (length) on the queries both solve, and whether we solve every query
    RRTConnect solves."""
    notes: list[str] = []
    connect, star = runs["rrtconnect"], runs["rrtstar"]
    missed = sum(1 for a, b in zip(ours, connect, strict=True) if b.ok and not a.ok)
    common = _both(ours, connect)
    if common:
        ratio = (_median([ours[k].seconds for k in common])
                 / _median([connect[k].seconds for k in common]))
        notes.append(f"{head}: ours / RRTConnect median time {ratio:.3g} on the "
                     f"{len(common)} queries both solve; RRTConnect solved {missed} that "
                     f"ours did not (goal 0: {_verdict(missed == 0)})")
    common = _both(ours, star)
    if common:
        ratio = (_median([_length(ours[k]) for k in common])
                 / _median([_length(star[k]) for k in common]))
        goal = GOAL_NEAR_LENGTH_RATIO if set_name == "near" else GOAL_LENGTH_RATIO
        rev_ours = sum(ours[k].reversals for k in common) / len(common)
        rev_star = sum(star[k].reversals for k in common) / len(common)
        back_ours, back_star = (_backward_share([o[k] for k in common]) or 0.0
                                for o in (ours, star))
        notes.append(f"{head}: ours / RRT* median length {ratio:.3g} on the {len(common)} "
                     f"queries both solve (goal <= {goal:g}: {_verdict(ratio <= goal)}); "
                     f"reversals per path there {rev_ours:.1f} vs {rev_star:.1f}, length "
                     f"driven backward {back_ours:.0f}% vs {back_star:.0f}%")
    return notes


def _per_query(head: str, first: Sequence[Sequence[Outcome]],
               other: Sequence[Sequence[Outcome]]) -> list[str]:
    """The notes comparing another net's paths with the first's query by query: the
    geometric mean and the largest of the ratio of lengths, with each cost."""
    notes = []
    for cost, a, b in zip(("length", "default"), first, other, strict=True):
        both = [k for k in range(len(a)) if a[k].ok and b[k].ok]
        if not both:
            continue
        ratio = np.array([_length(b[k]) / _length(a[k]) for k in both])
        notes.append(f"{head} / every spine, query by query, {cost} cost: length ratio "
                     f"geometric mean {float(np.exp(np.log(ratio).mean())):.3f}, largest "
                     f"{float(ratio.max()):.2f}, on the {len(both)} queries both solve")
    return notes


def _length(o: Outcome) -> float:
    assert o.length_m is not None
    return o.length_m


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (``--queries N``, ``--maps DIR``, ``--no-ompl``)."""
    parser = argparse.ArgumentParser(prog="python -m tools.bench.realmaps",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=DEFAULT_QUERIES,
                        help=f"queries per set and map (default {DEFAULT_QUERIES})")
    parser.add_argument("--maps", type=Path, default=MAPS_DIR,
                        help="folder of the ROS maps (default ../shared/data/ros-maps)")
    parser.add_argument("--no-ompl", action="store_true", help="skip the OMPL baseline")
    args = parser.parse_args(argv)
    print(bench_realmaps(args.queries, maps_dir=args.maps, with_ompl=not args.no_ompl).render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
