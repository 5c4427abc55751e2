"""The results of the end portions: candidates, their entries, and the reasons for none.

A :class:`MergeCandidate` is a way from ``S`` onto a directed spine, a
:class:`DivergeCandidate` a way from one to ``G``; an :class:`Entry` is what the graph
search needs of either (spine, where it meets it, length, directions of its end pieces)
with its pieces assembled on first use. :class:`NoCandidate` says why there is none.
"""

from __future__ import annotations

import enum
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from planner.curves.path import Path, Piece, Segment
from planner.geometry import Pose


class EndReason(enum.Enum):
    """Why there is no end-portion candidate."""

    START_NOT_FREE = "start not in free space"
    START_BLOCKED = "start too close to a wall for any maneuver"
    NO_MERGE = "no merge candidate within k maneuvers"
    SPINE_NOT_VISIBLE = "spine not visible"
    SPINE_TOO_SHORT = "spine too short"
    NO_SPINE_NEAR = "no spine within the search radius"
    NO_DIVERGE = "no diverge candidate within k maneuvers"
    GIVEN_UP = "not searched beyond a level its caller had no use for"


@dataclass(frozen=True, slots=True)
class NoCandidate:
    """No candidate: the reason and the numbers in words."""

    reason: EndReason
    detail: str


def _pieces_length(pieces: Sequence[Piece]) -> float:
    return float(sum(p.length for p in pieces))


def non_cusp_stops(directions: Sequence[int]) -> int:
    """Stops between consecutive pieces driven the same way, of pieces driven in
    ``directions`` (+1/-1, in order)."""
    return sum(1 for a, b in itertools.pairwise(directions) if a == b)


@dataclass(frozen=True)
class MergeCandidate:
    """A way from ``S`` onto a directed spine: end pieces ``S -> S0``, lead-in ``S0 -> S1``.

    Attributes
    ----------
    spine, forward
        The directed spine.
    s0
        Where the smooth part starts.
    entry_t
        Distance of ``S1`` from the directed spine's start [m].
    end_pieces
        Feasible ``S -> S0``: one arc per piece, a stop between pieces; empty when
        ``S0 == S``.
    lead_in
        Forward C2 segments ``S0 -> S1``, ending on the spine with its heading and zero
        curvature. ``S0`` is a pose at rest (``S``, a cusp or a stop), so the lead-in may
        start with any curvature: a joined departure starts with its maneuvering arc.
    backward_arcs, arcs
        Backward maneuvering arcs and all maneuvering arcs of the path (a departure arc
        replaced by a spiral counts).
    merge_deflection
        ``alpha`` of the final turn [rad], > 0; 0 for a start already on the spine; for a
        rest join (:mod:`planner.endportions.restjoin`, no final turn) its whole turn to
        the spine's heading.
    mode
        Relative configuration of the last maneuvering circle against the spine
        (``"LL"``, ``"LR"``, ``"RL"``, ``"RR"``, ``"OL"``, ``"OR"``), or ``"ON"`` for a
        start already on the spine (no end pieces, a short line as the lead-in), or
        ``"DJ"`` for a direct join (a smooth bridge, :mod:`planner.query.bridges`).
    """

    spine: int
    forward: bool
    s0: Pose
    entry_t: float
    end_pieces: tuple[Piece, ...]
    lead_in: tuple[Segment, ...]
    backward_arcs: int
    arcs: int
    merge_deflection: float
    mode: str = ""

    @property
    def length(self) -> float:
        """Length of ``S -> S1`` [m]."""
        return _pieces_length(self.end_pieces) + float(sum(s.length for s in self.lead_in))

    @property
    def s1(self) -> Pose:
        """The entry configuration on the spine."""
        return self.lead_in[-1].end(1)

    @property
    def non_cusp_stops(self) -> int:
        """Stops of ``S -> S1`` that are not cusps (0 when the robot leaves ``S``, or the
        last cusp, without halting before it is on the spine)."""
        return non_cusp_stops([*(p.direction for p in self.end_pieces), 1])

    def path(self) -> Path:
        """``S -> S1`` as a path: the end pieces and the lead-in as the smooth piece."""
        return Path((*self.end_pieces, Piece(1, self.lead_in, smooth=True)))


@dataclass(frozen=True)
class DivergeCandidate:
    """A way from a directed spine to ``G``: lead-out ``G1 -> G0``, end pieces ``G0 -> G``.

    Attributes
    ----------
    spine, forward
        The directed spine.
    exit_t
        Distance of ``G1`` from the directed spine's start [m].
    lead_out
        Forward C2 segments ``G1 -> G0`` starting on the spine with its heading and zero
        curvature; it may end with a maneuvering arc into ``G0``, where the robot stops.
    g0
        Where the smooth part ends.
    end_pieces
        Feasible ``G0 -> G``; empty when ``G0 == G``.
    backward_arcs, arcs, merge_deflection, mode
        As for the inverted merge (:class:`MergeCandidate`).
    """

    spine: int
    forward: bool
    exit_t: float
    lead_out: tuple[Segment, ...]
    g0: Pose
    end_pieces: tuple[Piece, ...]
    backward_arcs: int
    arcs: int
    merge_deflection: float
    mode: str = ""

    @property
    def length(self) -> float:
        """Length of ``G1 -> G`` [m]."""
        return _pieces_length(self.end_pieces) + float(sum(s.length for s in self.lead_out))

    @property
    def g1(self) -> Pose:
        """The exit configuration on the spine."""
        return self.lead_out[0].start

    @property
    def non_cusp_stops(self) -> int:
        """Stops of ``G1 -> G`` that are not cusps."""
        return non_cusp_stops([1, *(p.direction for p in self.end_pieces)])

    def path(self) -> Path:
        """``G1 -> G`` as a path: the lead-out as the smooth piece, then the end pieces."""
        return Path((Piece(1, self.lead_out, smooth=True), *self.end_pieces))


_C = TypeVar("_C", MergeCandidate, DivergeCandidate)


class Entry(Generic[_C]):
    """A candidate as the graph search needs it, its pieces assembled on first use.

    The search needs every candidate's directed spine, where it meets it, its length and
    the directions of its end pieces (its cost); the pieces only of the one it chooses.
    The query planner's candidates (``validated=False``) are therefore assembled when
    :attr:`candidate` is first asked for, and their assembly checks the length and the
    counts given here against the pieces (an :class:`planner.errors.InvariantError` if
    they differ by more than ``1e-7`` m).

    Attributes
    ----------
    spine, forward
        The directed spine.
    t
        Where ``S1`` (a merge) or ``G1`` (a diverge) lies [m from the directed spine's
        start].
    length
        Length of ``S -> S1`` (``G1 -> G``) [m].
    directions
        The directions of the end pieces, in the order of the path (+1 forward).
    backward_arcs, arcs, merge_deflection
        As the candidate's.
    stops
        Its stops that are not cusps (default: those of a merge, ``directions`` then the
        forward lead-in).
    """

    __slots__ = (
        "_build",
        "_made",
        "arcs",
        "backward_arcs",
        "directions",
        "forward",
        "length",
        "merge_deflection",
        "spine",
        "stops",
        "t",
    )

    def __init__(self, spine: int, forward: bool, t: float, length: float,
                 directions: tuple[int, ...], backward_arcs: int, arcs: int,
                 merge_deflection: float, build: Callable[[], _C], *,
                 stops: int | None = None) -> None:
        self.spine, self.forward, self.t, self.length = spine, forward, t, length
        self.directions, self.backward_arcs, self.arcs = directions, backward_arcs, arcs
        self.merge_deflection = merge_deflection
        self.stops = non_cusp_stops([*directions, 1]) if stops is None else stops
        self._build: Callable[[], _C] = build
        self._made: _C | None = None

    @classmethod
    def of(cls, c: _C) -> Entry[_C]:
        """The entry of a candidate already assembled."""
        t = c.entry_t if isinstance(c, MergeCandidate) else c.exit_t
        out = cls(c.spine, c.forward, t, c.length, tuple(p.direction for p in c.end_pieces),
                  c.backward_arcs, c.arcs, c.merge_deflection, lambda: c,
                  stops=c.non_cusp_stops)
        out._made = c
        return out

    @property
    def candidate(self) -> _C:
        """The assembled candidate (assembled once, on first use)."""
        if self._made is None:
            self._made = self._build()
        return self._made

    @property
    def key(self) -> tuple[int, int, int, float, float]:
        """The step-10 order: fewest backward arcs, fewest stops that are not cusps,
        fewest arcs, shortest, larger alpha."""
        return (self.backward_arcs, self.stops, self.arcs, self.length,
                -self.merge_deflection)

    def __repr__(self) -> str:
        return (f"Entry(spine={self.spine}, forward={self.forward}, t={self.t:.6g}, "
                f"length={self.length:.6g}, directions={self.directions})")


__all__ = [
    "DivergeCandidate",
    "EndReason",
    "Entry",
    "MergeCandidate",
    "NoCandidate",
]
