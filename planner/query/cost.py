"""Search costs of a query: the thesis's cost 8.6 (``c1`` per metre along walls within sonar
range, ``c2`` elsewhere) or plain length, with penalties per turn, per cusp and per stop
that is not a cusp, and the per-edge costs of a smooth net under such a model.

Lengths in [m], costs in the model's units (metres for ``length``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.geometry import FloatArray
from planner.roadmaps.smoothnet import EdgeKind, SmoothNet


@dataclass(frozen=True)
class CostModel:
    """The search cost: ``integral c(p) ds`` (8.6) plus per-turn and per-stop penalties.

    Attributes
    ----------
    name
        ``"length"``, ``"sonar"`` or a user's label.
    c1
        Cost per metre of straight runs along a spine covered by the sonar (> 0).
    c2
        Cost per metre everywhere else (``>= c1``).
    turn_penalty
        Added per smoothed turn (>= 0).
    reversal_penalty
        Added per cusp of the end portions (>= 0).
    stop_penalty
        Added per stop of the end portions that is not a cusp (>= 0): two pieces driven
        the same way, between which the robot halts.
    """

    name: str
    c1: float
    c2: float
    turn_penalty: float = 0.0
    reversal_penalty: float = 0.0
    stop_penalty: float = 0.0

    def __post_init__(self) -> None:
        for label, v in (("c1", self.c1), ("c2", self.c2)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{label} must be finite and > 0, got {v!r}")
        if not self.c2 >= self.c1:
            raise ValueError(f"c2 = {self.c2!r} must be at least c1 = {self.c1!r}")
        for label, v in (("turn_penalty", self.turn_penalty),
                         ("reversal_penalty", self.reversal_penalty),
                         ("stop_penalty", self.stop_penalty)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{label} must be finite and >= 0, got {v!r}")

    @classmethod
    def length(cls, *, turn_penalty: float = 0.0, reversal_penalty: float = 0.0,
               stop_penalty: float = 0.0) -> CostModel:
        """Path length (``c1 = c2 = 1``); without penalties the cost is the length [m]."""
        return cls("length", 1.0, 1.0, turn_penalty, reversal_penalty, stop_penalty)

    @classmethod
    def sonar(
        cls, c1: float, c2: float, *, turn_penalty: float = 0.0, reversal_penalty: float = 0.0,
        stop_penalty: float = 0.0,
    ) -> CostModel:
        """The sonar cost of VIII.D: ``c1`` per metre along walls in sonar range, ``c2`` else."""
        return cls("sonar", c1, c2, turn_penalty, reversal_penalty, stop_penalty)

    def stops_cost(self, directions: Sequence[int]) -> float:
        """The penalties of the stops between pieces driven in ``directions`` (+1/-1, in
        order): ``reversal_penalty`` per cusp, ``stop_penalty`` per other stop."""
        cusps = _cusps(directions)
        return (self.reversal_penalty * cusps
                + self.stop_penalty * (max(len(directions) - 1, 0) - cusps))

    @property
    def c_min(self) -> float:
        """Least cost per metre (the A* heuristic's factor)."""
        return min(self.c1, self.c2)

    def run_cost(self, length: float, covered: float) -> float:
        """Cost of a straight run along a spine of ``length`` [m], ``covered`` by the sonar."""
        return self.c2 * length - (self.c2 - self.c1) * covered


def edge_costs(net: SmoothNet, model: CostModel) -> FloatArray:
    """Per-edge cost of a net under a model (RUN: 8.6 with the sonar fraction; EXIT: 0;
    TURN: ``c2`` times the spiral length plus the turn penalty)."""
    kind = net.edge_kind
    length = net.edge_length
    out = np.zeros(length.shape[0])
    run = kind == EdgeKind.RUN
    out[run] = model.c2 * length[run] - (model.c2 - model.c1) * length[run] * net.edge_sonar[run]
    turn = kind == EdgeKind.TURN
    out[turn] = model.c2 * length[turn] + model.turn_penalty
    return np.maximum(out, 0.0)


def _cusps(directions: Sequence[int]) -> int:
    return sum(1 for a, b in itertools.pairwise(directions) if a != b)


__all__ = [
    "CostModel",
    "edge_costs",
]
