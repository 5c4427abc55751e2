"""The query layer: graph search (thesis VII), the query planner and the plan JSON.

:class:`QueryPlanner` answers ``S -> G`` on a prebuilt smooth net: end portions, one A*
over the net from a super source to a super sink, and the assembled path, which must pass
the validator; :class:`Plan` is the document it writes. ``docs/query.md`` has the
reading of the search and of the reversed-start refinement.
"""

from planner.query.cost import CostModel, edge_costs
from planner.query.netend import NetEnd
from planner.query.plan_json import (
    KAPPA_TOL,
    KEYS,
    LIMIT_KEYS,
    MAX_SAMPLE_STEP,
    POSE_TOL,
    S_TOL,
    Plan,
    PlanFormatError,
    Status,
    check_plan_json,
)
from planner.query.planner import QueryPlanner
from planner.query.result import NoPathError, NoPathReason, QueryResult
from planner.query.search import (
    GoalBound,
    Heuristic,
    Landmarks,
    OutEdges,
    SearchResult,
    Weight,
    distances,
    shortest_path,
    shortest_path_arrays,
)
from planner.query.warmup import (
    warm_up,
)

__all__ = [
    "KAPPA_TOL",
    "KEYS",
    "LIMIT_KEYS",
    "MAX_SAMPLE_STEP",
    "POSE_TOL",
    "S_TOL",
    "CostModel",
    "GoalBound",
    "Heuristic",
    "Landmarks",
    "NetEnd",
    "NoPathError",
    "NoPathReason",
    "OutEdges",
    "Plan",
    "PlanFormatError",
    "QueryPlanner",
    "QueryResult",
    "SearchResult",
    "Status",
    "Weight",
    "check_plan_json",
    "distances",
    "edge_costs",
    "shortest_path",
    "shortest_path_arrays",
    "warm_up",
]
