"""Benchmark of the query planner against OMPL on the 100-room synthetic office.

The query set is :func:`tools.bench.queries.random_queries` on the synthetic office of
:func:`tools.bench.queries.bench_world` (100 rooms): room-to-room trips with S and G at
least ``r_min = 3 / (2 kappa_max)`` from every wall. The smooth net is built once before
any query and is not timed (its build time is noted).

Our planner. A query's time is one :meth:`planner.query.QueryPlanner.plan` call with the
``length`` cost (end portions, graph search, the validator), and again with the sonar
cost, the config's and the onboard default (the rows OMPL is compared with use the
``length`` cost, the one its paths minimise). Figures: success rate,
median and 95th percentile query time, median length, and the share of paths whose
smooth piece S0 -> G0, sampled every 1 cm, passes :func:`tools.bench.ompl.c2_bounded`
(the same finite-difference check OMPL's paths get), and the share of paths with a stop
that is not a cusp (:meth:`planner.curves.Path.stops`); every path is also re-validated
by :func:`planner.curves.validate`. The planner's per-model edge costs and search landmarks
(:meth:`planner.query.QueryPlanner.prepare`) are computed before the timing starts, so the
first query does not carry them.

OMPL (optional, when its bindings import): :func:`tools.bench.ompl.bench_ompl` with RRT*
and BIT* on the first ``n_ompl`` queries (1 s each by default, so the set is smaller than
ours: 200 s per planner would dominate ``make bench``). Its time is the time to first
solution; its C2 share is over the whole path (Reeds-Shepp paths have curvature jumps),
and so are its stops that are not cusps (curvature jumps away from its cusps). Its states
are checked on the office's clearance grid and its paths again with the world
(:mod:`tools.bench.ompl`). A row of ours on the same ``n_ompl`` queries is printed next to
them.

Times in [ms] in the table, lengths in [m].
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.config import RobotConfig
from planner.curves import Path, validate
from planner.limits import Limits
from planner.query import CostModel, QueryPlanner
from planner.roadmaps import build_smooth_net
from planner.world import World
from tools.bench.clearance import ClearanceGrid
from tools.bench.ompl import OmplUnavailableError, bench_ompl, c2_bounded, ompl_available
from tools.bench.queries import Query, bench_world, random_queries
from tools.bench.result import BenchResult

#: Goals on the 2-core reference machine [s].
GOAL_MEDIAN_S = 0.020
GOAL_P95_S = 0.050
#: Rooms of the benchmark office.
ROOMS = 100
#: Sample spacing of the smooth piece for the C2 check [m].
C2_STEP = 0.01

COLUMNS = ["planner", "queries", "success", "median ms", "p95 ms", "median length m",
           "C2 bounded", "non-cusp stops"]


@dataclass(frozen=True)
class QueryOutcome:
    """One query of our planner.

    Attributes
    ----------
    query
        The query.
    seconds
        Planning time [s].
    ok
        Whether a path was found.
    reason
        The ``no_path`` reason, None for a path.
    length_m
        Path length [m], None without a path.
    c2_smooth
        Whether the smooth piece passed the C2 check, None without a path.
    valid
        Whether the path passed the validator again, None without a path.
    other_stops
        The path's stops that are not cusps (:meth:`planner.curves.Path.stops`), None
        without a path.
    """

    query: Query
    seconds: float
    ok: bool
    reason: str | None
    length_m: float | None
    c2_smooth: bool | None
    valid: bool | None
    other_stops: int | None = None


def _fmt_ms(values: Sequence[float], q: float) -> str:
    return "-" if not values else f"{1e3 * float(np.percentile(values, q)):.1f}"


def _row(label: str, outcomes: Sequence[QueryOutcome]) -> list[str]:
    n = len(outcomes)
    solved = [o for o in outcomes if o.ok]
    times = [o.seconds for o in outcomes]
    lengths = [o.length_m for o in solved if o.length_m is not None]
    c2 = [bool(o.c2_smooth) for o in solved]
    stopped = sum(1 for o in solved if o.other_stops)
    return [
        label,
        str(n),
        f"{100.0 * len(solved) / n:.1f}%" if n else "-",
        _fmt_ms(times, 50.0),
        _fmt_ms(times, 95.0),
        f"{float(np.median(lengths)):.2f}" if lengths else "-",
        f"{100.0 * sum(c2) / len(c2):.0f}%" if c2 else "-",
        f"{100.0 * stopped / len(solved):.0f}%" if solved else "-",
    ]


def run_ours(
    queries: Sequence[Query], planner: QueryPlanner, limits: Limits, world: World,
    cost: str | CostModel = "length",
) -> list[QueryOutcome]:
    """Plan every query with ``planner`` (a QueryPlanner), timed one by one.

    Parameters
    ----------
    queries
        The query set.
    planner
        The query planner (its net prebuilt).
    limits
        The limits the paths are checked against.
    world
        The world the paths are re-validated in.
    cost
        The cost model, or its name (``"length"``, or ``"sonar"``: the config's, the
        onboard default).
    """
    out: list[QueryOutcome] = []
    for q in queries:
        t0 = time.perf_counter()
        plan = planner.plan(q.start, q.goal, cost=cost)
        seconds = time.perf_counter() - t0
        if plan.path is None:
            out.append(QueryOutcome(q, seconds, False, plan.reason, None, None, None))
            continue
        smooth = [p for p in plan.path.pieces if p.smooth]
        c2 = False
        if len(smooth) == 1 and smooth[0].length > 0.0:
            smp = Path((smooth[0],)).sample(C2_STEP)
            poses = np.column_stack([smp.x, smp.y, np.unwrap(smp.theta)])
            c2 = c2_bounded(poses, limits.kappa_max, limits.kappa_dot_max)
        valid = not validate(plan.path, world, limits)
        out.append(QueryOutcome(q, seconds, True, None, plan.path.length, c2, valid,
                                plan.path.non_cusp_stops))
    return out


def _goal_note(label: str, value: float | None, goal: float) -> str:
    if value is None:
        return f"{label}: - (no query ran; goal <= {1e3 * goal:g} ms)"
    verdict = "ok" if value <= goal else "MISSED"
    return f"{label}: {1e3 * value:.1f} ms (goal <= {1e3 * goal:g} ms: {verdict})"


def bench_plan(
    n_queries: int = 200,
    seed: int = 0,
    budget_s: float = 1.0,
    with_ompl: bool = True,
    n_ompl: int = 50,
    rooms: int = ROOMS,
) -> BenchResult:
    """Our query planner and OMPL's Reeds-Shepp RRT*/BIT* on the same queries.

    Parameters
    ----------
    n_queries
        Queries planned by our planner.
    seed
        Seed of the office and of the queries.
    budget_s
        OMPL's planning budget per query [s].
    with_ompl
        Whether to run the OMPL baseline (skipped with a note when OMPL is missing).
    n_ompl
        Queries given to OMPL: the first ``min(n_ompl, n_queries)`` of the set.
    rooms
        Rooms of the synthetic office.

    Returns
    -------
    BenchResult
        One table, ours and OMPL side by side, with the goals and the verdicts as notes.
    """
    if n_queries < 1:
        raise ValueError(f"n_queries must be >= 1, got {n_queries}")
    if n_ompl < 0:
        raise ValueError(f"n_ompl must be >= 0, got {n_ompl}")
    config = RobotConfig()
    limits = config.limits()
    r_min = 3.0 / (2.0 * limits.kappa_max)
    bw = bench_world(rooms, seed=seed)
    queries = random_queries(bw.world, n_queries, seed, clearance=r_min, layout=bw.layout)
    t0 = time.perf_counter()
    net = build_smooth_net(bw.world, config)
    t_net = time.perf_counter() - t0
    planner = QueryPlanner(bw.world, net, config)
    # Edge costs and landmarks: once per model, not per query.
    planner.prepare(CostModel.length())
    sonar = planner.prepare("sonar")
    ours = run_ours(queries, planner, limits, bw.world)
    ours_sonar = run_ours(queries, planner, limits, bw.world, cost=sonar)

    res = BenchResult(
        f"query planner vs OMPL ({rooms}-room synthetic office, room-to-room queries, "
        f"S and G >= r_min = {r_min:g} m from walls)",
        list(COLUMNS),
    )
    res.rows.append(_row("ours (length cost)", ours))
    res.rows.append(_row("ours (sonar cost, the default)", ours_sonar))
    for label, outcomes in (("ours", ours), ("ours, sonar cost", ours_sonar)):
        times = [o.seconds for o in outcomes]
        res.notes.append(_goal_note(f"{label}, median query time", float(np.median(times)),
                                    GOAL_MEDIAN_S))
        res.notes.append(_goal_note(f"{label}, p95 query time",
                                    float(np.percentile(times, 95.0)), GOAL_P95_S))
    solved = [o for o in (*ours, *ours_sonar) if o.ok]
    invalid = sum(1 for o in solved if not o.valid)
    not_c2 = sum(1 for o in solved if not o.c2_smooth)
    res.notes.append(
        f"ours: {len(solved)} paths, {invalid} failed re-validation, {not_c2} smooth pieces "
        f"failed the C2 check (goal: 0 and 0, C2 share 100%)"
    )
    reasons = Counter(o.reason for o in (*ours, *ours_sonar) if not o.ok)
    if reasons:
        res.notes.append(
            "ours, no path: " + "; ".join(f"{n} x {r}" for r, n in reasons.most_common())
        )
    res.notes.append(
        f"net built once in {t_net:.2f} s ({net.method}; not timed per query); limits "
        f"r0 {limits.r0:g} m, kappa_max {limits.kappa_max:g} 1/m, kappa_dot_max "
        f"{limits.kappa_dot_max:g} 1/m^2"
    )
    res.notes.append(
        "times: ours = the whole query (end portions, search, validation); OMPL = time to "
        f"first solution within a {budget_s:g} s budget. C2: ours = the smooth piece S0 -> G0"
        " (the end pieces before a cusp are arcs by design); OMPL = the whole path. Non-cusp "
        "stops: share of the paths with a stop that is not a cusp (ours: between two pieces "
        "in the same direction; OMPL: a curvature jump away from a cusp)"
    )

    m = min(n_ompl, n_queries)
    if not with_ompl:
        res.notes.append("OMPL baseline skipped (with_ompl=False)")
    elif m == 0:
        res.notes.append("OMPL baseline skipped (n_ompl=0)")
    elif not ompl_available():
        res.notes.append(
            "OMPL baseline skipped: its bindings cannot be imported (PyPI 'ompl', the "
            "optional 'bench' extra)"
        )
    else:
        subset = queries[:m]
        res.rows.append(_row(f"ours (length cost), on the {m} OMPL queries", ours[:m]))
        grid = ClearanceGrid.build(bw.world, limits.r0)
        res.notes.append(
            f"OMPL ran the first {m} of the {n_queries} queries ({budget_s:g} s budget each), "
            f"Reeds-Shepp radius {limits.r_turn_min:g} m, clearance r0 {limits.r0:g} m on a "
            f"{grid.cell:g} m clearance grid, every path checked again with the world"
        )
        for name in ("rrtstar", "bitstar"):
            try:
                summary = bench_ompl(subset, bw.world, limits, budget_s, planner=name,
                                     seed=seed, grid=grid)
            except (OmplUnavailableError, RuntimeError, ValueError) as exc:
                res.notes.append(f"OMPL {name} failed: {type(exc).__name__}: {exc}")
                continue
            row = summary.as_row()
            res.rows.append([row[k] for k in (
                "planner", "queries", "success", "median first ms", "p95 first ms",
                "median length m", "C2 bounded", "non-cusp stops",
            )])
            if summary.invalid:
                res.notes.append(f"OMPL {name}: {summary.invalid} paths failed the "
                                 "independent check (not counted as solved)")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tools.bench.plan [--queries N] [--no-ompl] [--ompl-queries M]``."""
    parser = argparse.ArgumentParser(prog="python -m tools.bench.plan", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--queries", type=int, default=200, help="queries (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--no-ompl", action="store_true", help="skip the OMPL baseline")
    parser.add_argument("--ompl-queries", type=int, default=50,
                        help="queries given to OMPL (default 50)")
    parser.add_argument("--budget", type=float, default=1.0,
                        help="OMPL budget per query [s] (default 1)")
    args = parser.parse_args(argv)
    print(bench_plan(args.queries, args.seed, args.budget, not args.no_ompl,
                     args.ompl_queries).render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
