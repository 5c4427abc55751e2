"""What a query answers: the path with its parts, or why there is none."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from planner.curves.path import Path
from planner.errors import PlannerError
from planner.geometry import Pose
from planner.query.cost import CostModel
from planner.query.netend import NetEnd
from planner.query.search import SearchResult


class NoPathReason(enum.Enum):
    """Why a query has no path (the value is the reason in words)."""

    START_NOT_FREE = "start not in free space"
    GOAL_NOT_FREE = "goal not in free space"
    START_TOO_CLOSE = "start too close to a wall for any maneuver"
    GOAL_TOO_CLOSE = "goal too close to a wall for any maneuver"
    NO_MERGE = "no merge candidate within k maneuvers"
    NO_DIVERGE = "no diverge candidate within k maneuvers"
    DISCONNECTED = "start and goal in disconnected parts of the net"


class NoPathError(PlannerError):
    """A query without a path: ``reason`` (:class:`NoPathReason`) and ``detail`` (numbers)."""

    def __init__(self, reason: NoPathReason, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason.value}: {detail}" if detail else reason.value)


@dataclass(frozen=True)
class QueryResult:
    """A planned query.

    Attributes
    ----------
    start, goal
        ``S`` and ``G``.
    path
        The validated path ``S -> S0 -> G0 -> G``.
    cost
        Its cost under ``model``.
    model
        The cost model.
    s0, g0
        Start of the first smooth piece and end of the last (the one smooth piece
        where no bridge is used).
    start_reversed, goal_reversed
        Whether the reversed-start refinement was used at either end.
    merges, diverges
        Numbers of merge and diverge candidates given to the search.
    search
        The graph search's result, ``None`` when a direct run along one spine won.
    sources, targets
        Every way onto and off the net the final search was given, the chosen ones
        among them.
    seconds
        Time spent on the query [s].
    """

    start: Pose
    goal: Pose
    path: Path
    cost: float
    model: CostModel
    s0: Pose
    g0: Pose
    start_reversed: bool
    goal_reversed: bool
    merges: int
    diverges: int
    search: SearchResult | None
    sources: tuple[NetEnd, ...] = ()
    targets: tuple[NetEnd, ...] = ()
    seconds: float = 0.0


__all__ = [
    "NoPathError",
    "NoPathReason",
    "QueryResult",
]
