"""Spine nets (thesis III.D): spines, directed spines, junctions and directed turns.

A spine is a straight segment of free space kept at least r0 from every wall. Each spine
has two directions; every pair of crossing spines makes a junction, and at a junction the
directed turns from one directed spine onto another (deflection below 180 deg) are the
vertices of the net. The smoothing layer (:mod:`planner.roadmaps`) replaces each turn by
a cubic spiral or removes it with a reason; :mod:`planner.roadmaps` builds the graph.

Conventions
-----------
- A spine runs from ``a`` to ``b``; its forward direction is ``a -> b``.
- Positions along a *directed* spine are distances from its own start: ``a`` for the
  forward direction, ``b`` for the backward one.
- A turn's deflection ``alpha`` is signed: positive turns left (counter-clockwise).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from planner.geometry import FloatArray, Point, Pose, wrap_angle


class SpineKind(enum.Enum):
    """How a spine was made."""

    WALL = "wall"
    """Parallel to one wall at distance w0 (sensor-oriented step 1a)."""
    BISECTOR = "bisector"
    """Bisector of two facing parallel walls (sensor-oriented step 1c ii/iii)."""
    FREEWAY = "freeway"
    """Bisector of two facing walls, possibly at 45 deg (freeway method)."""
    TANGENT = "tangent"
    """Common tangent of two circles of the visibility net (:mod:`planner.roadmaps`)."""
    POSE_LINE = "pose_line"
    """The heading line of a query's start or goal: a spine of that query only
    (:mod:`planner.query.planner`, near goals), never of a net."""


@dataclass(frozen=True, slots=True)
class Spine:
    """A spine: a straight segment of free space with clearance >= r0 everywhere.

    Parameters
    ----------
    index
        Position of the spine in its net's list.
    a, b
        End points [m]; ``a != b``.
    kind
        How it was made.
    walls
        Indices (into ``World.walls``) of the walls it was built from.
    """

    index: int
    a: Point
    b: Point
    kind: SpineKind
    walls: tuple[int, ...] = ()

    @property
    def length(self) -> float:
        """Length [m]."""
        return math.hypot(self.b.x - self.a.x, self.b.y - self.a.y)

    @property
    def heading(self) -> float:
        """Heading of the forward direction a -> b [rad]."""
        return math.atan2(self.b.y - self.a.y, self.b.x - self.a.x)

    def unit(self) -> FloatArray:
        """Unit vector a -> b."""
        d = np.array([self.b.x - self.a.x, self.b.y - self.a.y])
        return np.asarray(d / np.linalg.norm(d))

    def point_at(self, t: float) -> Point:
        """The point at distance ``t`` from ``a`` towards ``b`` [m]."""
        u = self.unit()
        return Point(self.a.x + t * float(u[0]), self.a.y + t * float(u[1]))

    def param_of(self, p: Point) -> float:
        """Distance from ``a`` of the projection of ``p`` onto the spine's line [m]."""
        u = self.unit()
        return float((p.x - self.a.x) * u[0] + (p.y - self.a.y) * u[1])


@dataclass(frozen=True, slots=True)
class DirectedSpine:
    """One of the two directions of a spine."""

    spine: int
    forward: bool

    def reversed(self) -> DirectedSpine:
        """The other direction of the same spine."""
        return DirectedSpine(self.spine, not self.forward)


def directed_heading(spine: Spine, forward: bool) -> float:
    """Heading of a directed spine [rad]."""
    return spine.heading if forward else wrap_angle(spine.heading + math.pi)


def directed_param(spine: Spine, forward: bool, t_from_a: float) -> float:
    """Convert a distance from ``a`` to a distance from the directed spine's start [m]."""
    return t_from_a if forward else spine.length - t_from_a


def directed_pose(spine: Spine, forward: bool, t: float) -> Pose:
    """The pose at distance ``t`` from the start of the directed spine, heading along it."""
    p = spine.point_at(t if forward else spine.length - t)
    return Pose(p.x, p.y, directed_heading(spine, forward))


@dataclass(frozen=True, slots=True)
class Junction:
    """Where two spines cross.

    ``t_i`` and ``t_j`` are the crossing's distances from the ``a`` end of spine ``i`` and
    spine ``j`` [m].
    """

    index: int
    spine_i: int
    spine_j: int
    point: Point
    t_i: float
    t_j: float


@dataclass(frozen=True, slots=True)
class Turn:
    """A directed turn at a junction: leave ``incoming`` and continue on ``outgoing``.

    Parameters
    ----------
    index
        Position in the net's list of turns.
    junction
        Index of the junction.
    incoming, outgoing
        The two directed spines.
    alpha
        Signed deflection from the incoming to the outgoing heading [rad], 0 < |alpha| < pi.
    lg_in
        Length of the incoming directed spine before the junction [m] (lg_1 of 5.4).
    lg_out
        Length of the outgoing directed spine after the junction [m] (lg_2 of 5.4).
    twin
        Index of the turn that drives the same spiral the other way (reversed outgoing ->
        reversed incoming), or -1 while unknown.
    """

    index: int
    junction: int
    incoming: DirectedSpine
    outgoing: DirectedSpine
    alpha: float
    lg_in: float
    lg_out: float
    twin: int = -1


@dataclass(frozen=True, slots=True)
class SpineNet:
    """The global layer's result: spines, their junctions and directed turns."""

    spines: tuple[Spine, ...]
    junctions: tuple[Junction, ...]
    turns: tuple[Turn, ...]
    method: str
