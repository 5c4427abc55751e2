"""The minimum-gate nominal configuration net (thesis III.C and V.C), method ``"nominal"``.

The global layer of this method is a graph of *nominal configurations*: poses at the
*minimum gates* of the Voronoi diagram of the walls, joined by *logical* edges wherever the
diagram joins two gates. The smoothing layer replaces each logical edge by one cubic spiral
(a symmetric pair) or two (a non-symmetric pair split at a *split configuration*), and
removes the edge when the spiral breaks a curvature limit or meets a wall. The thesis
presents the method as a counter-example of an appealing idea (V.C.3); this module builds
it so that its weakness can be measured against the spine nets.

The Voronoi diagram
-------------------
``vor(W)`` is Boost.Polygon's segment Voronoi diagram (PyPI ``pyvoronoi``) of the walls,
with coordinates scaled by :data:`SCALE` per metre and rounded to integers (0.1 mm), and
vertices mapped back. Of its edges we keep:

- *primary* edges only: Boost's secondary edges separate a wall's interior from its own end
  point; in the thesis's diagram a wall with its end points is one site, so they are not
  arcs there;
- finite edges inside free space (tested at the arc's middle point), which drops the parts
  inside obstacles and outside the building;
- edges whose clearance stays above 0: the bisectors running into concave corners (and any
  edge touching a wall) are dropped whole.

A point's clearance on an arc is computed exactly from the arc's two sites (taken from the
world's own walls, not the rounded ones): the distance to the point site where there is one,
otherwise the distance to either wall's line. A parabolic arc (a corner and a wall) is
``y = ((x - p_u)^2 + p_n^2) / (2 p_n)`` in the wall's frame (``x`` along the wall, ``y``
towards the corner at ``(p_u, p_n)``); its clearance is ``y``.

Minimum gates (III.C.2.b)
-------------------------
1. a *spine* is a straight arc of constant clearance (two parallel walls): both its end
   points are gates (:attr:`GateKind.SPINE_END`), oriented along the spine;
2. a *skew* is a straight arc of varying clearance; a gate is its *interior* point of strict
   minimum clearance (:attr:`GateKind.SKEW_MINIMUM`): for the bisector of two corners, the
   midpoint of the corners when it lies inside the arc (a skew between two walls or a wall
   and a collinear corner is monotone and has none), oriented along the skew;
3. a *twisted pair* is two consecutive parabolic arcs ``c1, c2`` with the clearance falling
   along ``c1`` into their common point and rising along ``c2``: the common point is a gate
   (:attr:`GateKind.TWISTED_PAIR`), oriented along the mean of the two arcs' tangents there.

Reading: the definitions take each arc's clearance to be monotone or constant, which straight
arcs are (apart from the skew minimum of 2.) but a parabolic arc is not when it contains its
apex (the point nearest to its corner). Such an arc is split at its apex into two monotone
arcs, so the apex becomes the common point of a twisted pair, the "closest point bisecting"
the corner and the wall. A point that is a gate for several reasons is one gate; its
orientation is taken from the longest spine ending there, else from the twisted pair, else
from the skew.

Each gate has two nominal configurations, ``theta`` and ``theta + pi``. A gate whose
clearance is below ``r0`` cannot be passed and is dropped (:attr:`NominalGraph.dropped`), and
so is every arc whose clearance falls below ``r0`` somewhere: the diagram's paths through
them are not paths of the robot. Both tests keep :data:`GATE_MARGIN` (1 mm) beyond ``r0``.

Logical edges (III.C.2.c step 2)
--------------------------------
(a) Two gates are connected when a path of kept arcs joins them without passing another
gate (every arc and every vertex above ``r0``). The connection gives two directed edges: from
the configuration at the first gate that points along the path's departure (its heading
within 90 deg of the arc's tangent there) to the configuration at the second that points
along the arrival, and the reverse pair of the two opposite configurations. A departure at
exactly 90 deg from the gate's orientation (a T) matches both configurations; both are used.

(b) Pseudo connections: the thesis treats a gate ``v1`` of degree three joined to
``v2, v3, v4`` where ``v3`` and ``v4`` are not joined to ``v1`` by spines, and joins ``v3``
and ``v4``. We apply it to every gate of degree three or more and every pair of its
neighbours not joined to it by a spine (a path made of one spine arc), unless the pair is
already connected; the pseudo edge leaves ``v3`` in the configuration of its connection to
``v1`` and arrives at ``v4`` in the configuration of ``v1``'s connection to ``v4``.

Smoothing (V.C.1)
-----------------
A logical edge from ``p1 = (x1, y1, theta1)`` to ``p2`` becomes:

- one cubic spiral when the pair is symmetric (4.2): the chord's direction is the mean
  heading modulo pi (method ``"symmetric"``, :meth:`CubicSpiral.from_poses`);
- two spirals through the midpoint split configuration when it is parallel
  (``theta1 == theta2``, method ``"split_parallel"``, :func:`planner.spiral.split_parallel`);
- two spirals through a split configuration otherwise (method ``"split_kanayama"``).

The split configuration of a non-parallel non-symmetric pair ([Ref. 12] is not available;
this is our derivation). Let ``A = theta2 - theta1`` be the total deflection, ``phi`` and
``d`` the chord's direction and length. A split ``q`` with heading ``psi`` makes both halves
symmetric when the chord ``p1 q`` points along ``(theta1 + psi) / 2`` and the chord ``q p2``
along ``(psi + theta2) / 2``. The two chords then meet at ``q`` at the constant angle
``pi - A / 2``, so the split points form the circle through ``p1`` and ``p2`` on which the
chord ``p1 p2`` subtends that inscribed angle (for ``A = 0`` the circle is the chord's line).
We take the point of that circle on the chord's perpendicular bisector, where the two
sub-spirals have equal size: the triangle ``p1 q p2`` is isosceles, the chord ``p1 q`` points
along ``phi + delta`` and ``q p2`` along ``phi - delta``; the two symmetry conditions give
``delta = -A / 4``, the deflections ``a1 = 2 (phi - theta1) - A / 2`` and ``a2 = A - a1``,
and the sizes ``d1 = d2 = d / (2 cos delta)``. For ``A = 0`` this is the midpoint
construction of the parallel pair. Of the representatives ``A`` and ``A -+ 2 pi`` the one with
the smaller peak curvature that keeps both deflections within 280 deg is used; one whose
split lies out of all proportion to the pair (``cos delta < 1e-6``, sub-spirals over
500,000 times the chord: only where ``A`` is within a hair of ``+-2 pi``) is not a way
between them and is left out (its low curvature would otherwise win).

Each spiral must meet ``kappa_max`` and ``kappa_dot_max``; the edge's path (its spirals from
``p1``) must pass :func:`planner.validate.validate` against the world with ``r0`` (exact
clearance of every segment, sampled curvature). An edge that fails is removed with a
:class:`NominalRemoval` reason. A screen of 64 points per spiral (each within free space and
``r0`` of no wall) runs first: a spiral of large deflection is long (``l = d / D(alpha)``)
and usually leaves the building, and the validator's 1 cm samples of it would dominate the
build; a point the screen rejects breaks the validator's rule as well.

Encoding in the spine-net types
-------------------------------
So that :meth:`planner.roadmap.SmoothNet.assemble`, the net files, the query planner and the
validator work unchanged, every gate becomes one :class:`~planner.spinenet.Spine`
through the gate along its orientation: its forward direction is the configuration
``theta``, its backward direction ``theta + pi``. On each side of the gate it reaches as far
as the farthest gate joined to it by a logical edge lies along that side (its projection on
the line), at least ``min_reach`` (default :data:`MIN_REACH`, 1 m), and never farther than a
disc of radius ``r0`` slides along the line without touching a wall (bisection to 1e-9 of
the map's diagonal). So end portions can join the net anywhere between a gate and its
neighbours (with spines of a fixed short length, a start between the two gates of a long
corridor lies behind the one gate and short of the other's spine), but the gates' lines do
not become a freeway net of their own across the map.

Every directed logical edge becomes a :class:`~planner.spinenet.Turn` from the source
configuration's directed spine to the target's, and its smoothed spiral(s) a
:class:`~planner.roadmap.SmoothedTurn` from ``exit_t`` (the gate's position on the source's
directed spine) to ``entry_t`` (the gate's position on the target's): the spirals join the
nominal configurations themselves, the thesis's vertices. A walk arriving at a gate leaves
it from the same point (entries sort before exits at equal positions).

The roadmap layer uses a turn's junction only to group turns for display and ``why``
queries; each unordered pair of gates gets one :class:`~planner.spinenet.Junction` at the
midpoint of the two gates (the spines need not cross, and parallel ones never do), with
``t_i``, ``t_j`` the gates' positions on their spines. ``Turn.alpha`` is the heading change
``wrap(theta2 - theta1)`` (it may be 0 or pi here), ``lg_in`` / ``lg_out`` the lengths of the
directed spines before and after the gates. Spines get the kind
:attr:`~planner.spinenet.SpineKind.BISECTOR` (a Voronoi arc bisects its walls) and the
indices of the walls of the gate's arcs. A straight edge has no inscribing circle; its
``radius`` is recorded as 0.
"""

from __future__ import annotations

import enum
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from planner.errors import PlannerError
from planner.geometry import FloatArray, Point, Pose, wrap_angle
from planner.limits import Limits
from planner.path import Path, Piece, SpiralSegment
from planner.roadmap import Removal, SmoothedTurn, SmoothNet, finish_net
from planner.spinenet import DirectedSpine, Junction, Spine, SpineKind, SpineNet, Turn
from planner.spiral import ALPHA_MAX, CubicSpiral, chain_starts, split_parallel
from planner.validate import CLEARANCE_TOL, validate

if TYPE_CHECKING:
    from planner.config import RobotConfig
    from planner.world import World

METHOD = "nominal"
"""Name of the method in nets and on the command line."""

SCALE = 1.0e4
"""Voronoi input scale [1/m]: walls are rounded to 0.1 mm integers for Boost.Polygon."""

MIN_REACH = 1.0
"""Default least reach of a gate's spine on each side of the gate, walls permitting [m]."""

SYMMETRY_TOL = 1e-6
"""Largest mismatch [rad] between the mean heading and the chord for a symmetric pair."""

PARALLEL_TOL = 1e-9
"""Largest heading difference [rad] of a parallel pair."""

GATE_MARGIN = 1e-3
"""A gate (and every arc) must keep ``r0 + GATE_MARGIN`` [m] from the walls to be passable.

The thesis's rule is ``>= r0``; a gate at exactly ``r0`` leaves the disc touching the walls on
both sides, and a spiral that hugs them at ``r0`` for metres costs the validator's refinement
seconds per edge (every 1 cm interval is split towards 1e-7 m). A margin of 1 mm removes
that cost and only gates that no robot could pass in practice."""

_POINT_TOL = 1e-7
"""Points closer than this [m] are one point (gates, vertices, minima at arc ends)."""

_MIN_SPINE = 1e-6
"""A gate's spine shorter than this [m] cannot carry a net; the gate is dropped."""

_BISECT_STEPS = 40

_SCREEN_POINTS = 64
"""Points per spiral of the cheap clearance screen run before the validator."""


class GateKind(enum.Enum):
    """Why a point of the Voronoi diagram is a minimum gate (III.C.2.b)."""

    SPINE_END = "spine_end"
    SKEW_MINIMUM = "skew_minimum"
    TWISTED_PAIR = "twisted_pair"


class ArcKind(enum.Enum):
    """Kinds of Voronoi arcs."""

    SPINE = "spine"
    """Straight, constant clearance (two parallel walls)."""
    SKEW = "skew"
    """Straight, varying clearance."""
    PARABOLA = "parabola"
    """A corner and a wall."""


class NominalRemoval(enum.Enum):
    """Why the smoothing layer removed a logical edge."""

    COINCIDENT = "coincident_configurations"
    DEFLECTION = "deflection_above_280"
    KAPPA_MAX = "kappa_above_kappa_max"
    KAPPA_DOT_MAX = "kappa_dot_above_kappa_dot_max"
    COLLISION = "collision"


# ---------------------------------------------------------------------- Voronoi arcs


@dataclass(frozen=True)
class VoronoiArc:
    """One arc of ``vor(W)`` in free space, monotone or constant in clearance.

    Parameters
    ----------
    start, end
        Node indices of the two end points (into :attr:`VoronoiGraph.nodes`).
    kind
        Spine, skew or parabola.
    p0, p1
        End points [m].
    focus
        The corner (point site) [m], ``None`` between two walls.
    directrix
        For a parabola, the wall's end points ``(a, b)`` [m]; else ``None``.
    walls
        Indices of the walls of the two sites (into ``World.walls``).
    clearance0, clearance1
        Clearance at ``p0`` and ``p1`` [m].
    """

    start: int
    end: int
    kind: ArcKind
    p0: Point
    p1: Point
    focus: Point | None
    directrix: tuple[Point, Point] | None
    walls: tuple[int, ...]
    clearance0: float
    clearance1: float

    @property
    def min_clearance(self) -> float:
        """Smallest clearance on the arc [m] (monotone arcs: at an end)."""
        return min(self.clearance0, self.clearance1)

    def _frame(self) -> tuple[FloatArray, FloatArray, FloatArray, float, float]:
        """Directrix frame: origin, u, n (towards the focus), focus coordinates (p_u, p_n)."""
        assert self.directrix is not None and self.focus is not None
        a = np.array([self.directrix[0].x, self.directrix[0].y])
        b = np.array([self.directrix[1].x, self.directrix[1].y])
        u = (b - a) / float(np.linalg.norm(b - a))
        n = np.array([-u[1], u[0]])
        f = np.array([self.focus.x, self.focus.y]) - a
        pn = float(f @ n)
        if pn < 0.0:
            n, pn = -n, -pn
        return a, u, n, float(f @ u), pn

    def _x_range(self) -> tuple[float, float]:
        a, u, _, _, _ = self._frame()
        return (
            float((np.array([self.p0.x, self.p0.y]) - a) @ u),
            float((np.array([self.p1.x, self.p1.y]) - a) @ u),
        )

    def points(self, n: int = 16) -> FloatArray:
        """``(n, 2)`` points from ``p0`` to ``p1`` [m] (exact points of the arc)."""
        s = np.linspace(0.0, 1.0, max(n, 2))
        if self.kind is not ArcKind.PARABOLA:
            p0 = np.array([self.p0.x, self.p0.y])
            p1 = np.array([self.p1.x, self.p1.y])
            return np.asarray(p0[None, :] + s[:, None] * (p1 - p0)[None, :])
        a, u, nrm, pu, pn = self._frame()
        x0, x1 = self._x_range()
        x = x0 + s * (x1 - x0)
        y = ((x - pu) ** 2 + pn * pn) / (2.0 * pn)
        return np.asarray(a[None, :] + x[:, None] * u[None, :] + y[:, None] * nrm[None, :])

    def tangent(self, at_end: bool) -> float:
        """Heading of travel from ``p0`` towards ``p1``, at ``p0`` or at ``p1`` [rad]."""
        if self.kind is not ArcKind.PARABOLA:
            return math.atan2(self.p1.y - self.p0.y, self.p1.x - self.p0.x)
        _, u, nrm, pu, pn = self._frame()
        x0, x1 = self._x_range()
        x = x1 if at_end else x0
        sign = 1.0 if x1 >= x0 else -1.0
        v = sign * (u + ((x - pu) / pn) * nrm)
        return math.atan2(float(v[1]), float(v[0]))

    def departure(self, node: int) -> float:
        """Heading of travel leaving ``node`` (an end of the arc) into the arc [rad]."""
        if node == self.start:
            return self.tangent(at_end=False)
        return wrap_angle(self.tangent(at_end=True) + math.pi)

    def arrival(self, node: int) -> float:
        """Heading of travel arriving at ``node`` (an end of the arc) along the arc [rad]."""
        if node == self.end:
            return self.tangent(at_end=True)
        return wrap_angle(self.tangent(at_end=False) + math.pi)

    def other(self, node: int) -> int:
        """The arc's other end."""
        return self.end if node == self.start else self.start

    def clearance_at(self, node: int) -> float:
        """Clearance at an end node [m]."""
        return self.clearance0 if node == self.start else self.clearance1

    @property
    def length(self) -> float:
        """Length [m] (a parabola by 64 exact points)."""
        p = self.points(2 if self.kind is not ArcKind.PARABOLA else 64)
        return float(np.hypot(*np.diff(p, axis=0).T).sum())


@dataclass(frozen=True)
class VoronoiGraph:
    """The kept part of ``vor(W)``: nodes (vertices and split points) and arcs.

    Attributes
    ----------
    nodes
        Node positions [m].
    clearance
        Per node, its clearance [m].
    arcs
        The arcs, each monotone or constant in clearance.
    skew_minima
        Nodes that split a skew at its interior minimum.
    apexes
        Nodes that split a parabola at its apex.
    """

    nodes: tuple[Point, ...]
    clearance: tuple[float, ...]
    arcs: tuple[VoronoiArc, ...]
    skew_minima: frozenset[int]
    apexes: frozenset[int]

    def incident(self) -> list[list[int]]:
        """Per node, the indices of its arcs."""
        out: list[list[int]] = [[] for _ in self.nodes]
        for k, arc in enumerate(self.arcs):
            out[arc.start].append(k)
            if arc.end != arc.start:
                out[arc.end].append(k)
        return out


def _scaled(p: FloatArray) -> list[int]:
    return [round(float(p[0]) * SCALE), round(float(p[1]) * SCALE)]


@dataclass
class _Site:
    """A Voronoi site: a wall (``point is None``) or one end point of a wall."""

    wall: int
    point: FloatArray | None
    a: FloatArray
    b: FloatArray


def _site_of(cell: object, world: World) -> _Site:
    wall = int(cell.site)  # type: ignore[attr-defined]
    a = np.asarray(world.walls.a[wall], dtype=float)
    b = np.asarray(world.walls.b[wall], dtype=float)
    if cell.contains_point:  # type: ignore[attr-defined]
        # Boost's source categories: 1 = a segment's start point, 2 = its end point.
        start = int(cell.source_category) == 1  # type: ignore[attr-defined]
        return _Site(wall, a if start else b, a, b)
    return _Site(wall, None, a, b)


def _site_distance(site: _Site, p: FloatArray) -> float:
    if site.point is not None:
        return float(np.hypot(*(p - site.point)))
    ab = site.b - site.a
    t = float(np.clip((p - site.a) @ ab / float(ab @ ab), 0.0, 1.0))
    return float(np.hypot(*(p - (site.a + t * ab))))


class _GraphBuilder:
    """Collects nodes (merged by position) and arcs while reading Boost's diagram."""

    def __init__(self) -> None:
        self.nodes: list[Point] = []
        self.clear: list[float] = []
        self.key: dict[tuple[int, int], int] = {}
        self.arcs: list[VoronoiArc] = []
        self.skew_minima: set[int] = set()
        self.apexes: set[int] = set()

    def node(self, p: FloatArray, clearance: float) -> int:
        k = (round(float(p[0]) / _POINT_TOL), round(float(p[1]) / _POINT_TOL))
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                hit = self.key.get((k[0] + dx, k[1] + dy))
                if hit is not None:
                    return hit
        self.key[k] = len(self.nodes)
        self.nodes.append(Point(float(p[0]), float(p[1])))
        self.clear.append(clearance)
        return len(self.nodes) - 1


def voronoi_graph(world: World) -> VoronoiGraph:
    """The part of the walls' Voronoi diagram inside free space (module docstring).

    Raises
    ------
    PlannerError
        If the walls, rounded to 0.1 mm, are degenerate or cross (Boost would fail).
    """
    import pyvoronoi  # lazily: only this method needs it

    walls = world.walls
    pv = pyvoronoi.Pyvoronoi(1)
    for i in range(len(walls)):
        pv.AddSegment([_scaled(walls.a[i]), _scaled(walls.b[i])])
    # (pyvoronoi's GetIntersectingSegments reports disjoint walls of one ring; the map's
    # validation already rules out crossing walls.)
    bad = sorted(set(pv.GetDegenerateSegments()))
    if bad:
        raise PlannerError(
            f"{world.name}: walls {bad[:5]} are shorter than {1.0 / SCALE:g} m once rounded; "
            "the Voronoi diagram cannot be built"
        )
    pv.Construct()
    g = _GraphBuilder()
    for i in range(pv.CountEdges()):
        e = pv.GetEdge(i)
        if not e.is_primary or e.start < 0 or e.end < 0 or e.twin < i:
            continue
        v0, v1 = pv.GetVertex(e.start), pv.GetVertex(e.end)
        p0 = np.array([v0.X, v0.Y]) / SCALE
        p1 = np.array([v1.X, v1.Y]) / SCALE
        if float(np.hypot(*(p1 - p0))) <= _POINT_TOL:
            continue
        s1 = _site_of(pv.GetCell(e.cell), world)
        s2 = _site_of(pv.GetCell(pv.GetEdge(e.twin).cell), world)
        _add_edge(world, g, bool(e.is_linear), p0, p1, s1, s2)
    return VoronoiGraph(
        tuple(g.nodes), tuple(g.clear), tuple(g.arcs), frozenset(g.skew_minima),
        frozenset(g.apexes),
    )


def _add_edge(
    world: World, g: _GraphBuilder, linear: bool, p0: FloatArray, p1: FloatArray,
    s1: _Site, s2: _Site,
) -> None:
    """Add one Boost edge (split at its interior clearance minimum) if it lies in free space."""
    focus_site = s1 if s1.point is not None else (s2 if s2.point is not None else None)
    line_site = s2 if focus_site is s1 else s1
    walls = tuple(sorted({s1.wall, s2.wall}))

    def clearance(p: FloatArray) -> float:
        return _site_distance(focus_site if focus_site is not None else s1, p)

    directrix: tuple[Point, Point] | None = None
    if linear:
        mid = 0.5 * (p0 + p1)
        if focus_site is None:
            u1, u2 = s1.b - s1.a, s2.b - s2.a
            parallel = abs(float(u1[0] * u2[1] - u1[1] * u2[0])) <= 1e-9 * float(
                np.linalg.norm(u1) * np.linalg.norm(u2)
            )
            kind = ArcKind.SPINE if parallel else ArcKind.SKEW
            split = None
        else:
            kind = ArcKind.SKEW
            # Clearance is the distance to the corner: least at its foot on the arc.
            f = focus_site.point
            assert f is not None
            d = p1 - p0
            t = float((f - p0) @ d / float(d @ d))
            split = p0 + t * d if 0.0 < t < 1.0 else None
    else:
        f = focus_site.point if focus_site is not None else None
        if f is None or line_site.point is not None:
            return  # a parabola needs a corner and a wall; Boost never gives otherwise
        directrix = (Point(*map(float, line_site.a)), Point(*map(float, line_site.b)))
        kind = ArcKind.PARABOLA
        arc0 = VoronoiArc(0, 0, kind, Point(*map(float, p0)), Point(*map(float, p1)),
                          Point(*map(float, f)), directrix, walls, 0.0, 0.0)
        mid = arc0.points(3)[1]
        a, u, n, pu, pn = arc0._frame()
        x0, x1 = arc0._x_range()
        lo, hi = min(x0, x1), max(x0, x1)
        split = a + pu * u + 0.5 * pn * n if lo < pu < hi else None
    if not bool(world.contains(mid)):
        return
    c0, c1 = clearance(p0), clearance(p1)
    if min(c0, c1) <= 1e-9 or (split is not None and clearance(split) <= 1e-9):
        return
    if split is not None and (
        float(np.hypot(*(split - p0))) <= _POINT_TOL or float(np.hypot(*(split - p1))) <= _POINT_TOL
    ):
        split = None
    n0 = g.node(p0, c0)
    n1 = g.node(p1, c1)
    focus = Point(*map(float, focus_site.point)) if focus_site is not None and \
        focus_site.point is not None else None
    ends = [(n0, c0), (n1, c1)]
    if split is not None:
        cs = clearance(split)
        ns = g.node(split, cs)
        (g.skew_minima if kind is ArcKind.SKEW else g.apexes).add(ns)
        ends.insert(1, (ns, cs))
    for (na, ca), (nb, cb) in itertools.pairwise(ends):
        if na != nb:
            g.arcs.append(VoronoiArc(
                na, nb, kind, g.nodes[na], g.nodes[nb], focus, directrix, walls, ca, cb,
            ))


# ---------------------------------------------------------------------- gates


@dataclass(frozen=True)
class MinimumGate:
    """A minimum gate of ``vor(W)`` (III.C.2.b).

    Parameters
    ----------
    index
        Position in :attr:`NominalGraph.gates`.
    node
        Its node in the Voronoi graph.
    point
        Position [m].
    theta
        Orientation [rad]: tangent of the Voronoi arc at the gate.
    clearance
        Distance to the nearest wall [m].
    kind
        Spine end, skew minimum or twisted pair.
    walls
        Walls of the gate's arcs.
    reach_back, reach_fwd
        How far a disc of radius r0 slides from the gate along ``theta + pi`` and along
        ``theta`` [m], as far as the spine reaches (module docstring).
    """

    index: int
    node: int
    point: Point
    theta: float
    clearance: float
    kind: GateKind
    walls: tuple[int, ...]
    reach_back: float = 0.0
    reach_fwd: float = 0.0

    def configuration(self, k: int) -> NominalConfig:
        """Nominal configuration ``k``: 0 heads along ``theta``, 1 along ``theta + pi``."""
        th = self.theta if k == 0 else wrap_angle(self.theta + math.pi)
        return NominalConfig(self.index, k, Pose(self.point.x, self.point.y, th), self.kind,
                             self.clearance)


@dataclass(frozen=True)
class NominalConfig:
    """A nominal configuration: a minimum gate with one of its two orientations.

    Parameters
    ----------
    gate
        Index of the gate.
    k
        0 for ``theta``, 1 for ``theta + pi``.
    pose
        The configuration [m, m, rad].
    kind
        The gate's kind.
    clearance
        The gate's clearance [m].
    """

    gate: int
    k: int
    pose: Pose
    kind: GateKind
    clearance: float


@dataclass(frozen=True)
class DroppedGate:
    """A gate that cannot be used, and why (``"clearance_below_r0"``, ``"no_room_for_spine"``)."""

    point: Point
    clearance: float
    kind: GateKind
    reason: str


@dataclass(frozen=True)
class GateLink:
    """A directed logical edge between two nominal configurations.

    Parameters
    ----------
    src, dst
        Gate indices.
    src_k, dst_k
        Configurations at the two gates (0: ``theta``, 1: ``theta + pi``).
    via_spine
        Whether the Voronoi path is one spine arc.
    pseudo
        Whether it is a pseudo connection of step 2(b).
    """

    src: int
    src_k: int
    dst: int
    dst_k: int
    via_spine: bool
    pseudo: bool = False

    def reversed(self) -> GateLink:
        """The edge driven the other way (opposite configurations)."""
        return GateLink(self.dst, 1 - self.dst_k, self.src, 1 - self.src_k, self.via_spine,
                        self.pseudo)


@dataclass(frozen=True)
class NominalGraph:
    """The nominal configuration net ``M = (V, E)`` before smoothing.

    Attributes
    ----------
    voronoi
        The Voronoi graph it was extracted from.
    gates
        The passable minimum gates (two configurations each).
    dropped
        Gates that were dropped, with the reason.
    links
        Directed logical edges, the reverse of each included, sorted.
    pruned_arcs
        Number of Voronoi arcs whose clearance falls below ``r0 + GATE_MARGIN`` somewhere
        (not traversable).
    """

    voronoi: VoronoiGraph
    gates: tuple[MinimumGate, ...]
    dropped: tuple[DroppedGate, ...]
    links: tuple[GateLink, ...]
    pruned_arcs: int

    def configurations(self) -> list[NominalConfig]:
        """All nominal configurations, two per gate."""
        return [g.configuration(k) for g in self.gates for k in (0, 1)]

    def neighbours(self, gate: int) -> set[int]:
        """Gates joined to ``gate`` by a logical edge (pseudo ones included)."""
        return {lk.dst for lk in self.links if lk.src == gate} | {
            lk.src for lk in self.links if lk.dst == gate
        }


def _unit(theta: float) -> FloatArray:
    return np.array([math.cos(theta), math.sin(theta)])


def _find_gates(vg: VoronoiGraph) -> list[tuple[int, GateKind, float, tuple[int, ...]]]:
    """Candidate gates ``(node, kind, theta, walls)``, one per node (module docstring)."""
    inc = vg.incident()
    found: dict[int, tuple[int, GateKind, float, tuple[int, ...], float]] = {}
    priority = {GateKind.SPINE_END: 0, GateKind.TWISTED_PAIR: 1, GateKind.SKEW_MINIMUM: 2}

    def offer(node: int, kind: GateKind, theta: float, walls: tuple[int, ...], key: float) -> None:
        old = found.get(node)
        rank = (priority[kind], key)
        if old is None or rank < (priority[old[1]], old[4]):
            found[node] = (node, kind, theta, walls, key)

    for arc in vg.arcs:
        if arc.kind is ArcKind.SPINE:
            theta = arc.tangent(at_end=False)
            for node in (arc.start, arc.end):
                offer(node, GateKind.SPINE_END, theta, arc.walls, -arc.length)
    for node in vg.skew_minima:
        arcs = [vg.arcs[k] for k in inc[node] if vg.arcs[k].kind is ArcKind.SKEW]
        if arcs:
            walls = tuple(sorted({w for a in arcs for w in a.walls}))
            offer(node, GateKind.SKEW_MINIMUM, arcs[0].tangent(at_end=False), walls, 0.0)
    for node, ks in enumerate(inc):
        w = vg.clearance[node]
        falling = [vg.arcs[k] for k in ks if vg.arcs[k].kind is ArcKind.PARABOLA
                   and vg.arcs[k].clearance_at(vg.arcs[k].other(node)) > w + 1e-12]
        if len(falling) < 2:
            continue
        # c1 arrives falling into the node, c2 leaves rising: any two such parabolas. Of the
        # pairs take the one that continues straightest (the apex split has a smooth pair).
        best: tuple[float, float, tuple[int, ...]] | None = None
        for i, c1 in enumerate(falling):
            for c2 in falling[i + 1:]:
                t_in = _unit(c1.arrival(node))
                t_out = _unit(c2.departure(node))
                m = t_in + t_out
                straight = float(t_in @ t_out)
                if float(np.linalg.norm(m)) < 1e-12:
                    m = t_in
                theta = math.atan2(float(m[1]), float(m[0]))
                walls = tuple(sorted(set(c1.walls) | set(c2.walls)))
                if best is None or straight > best[0]:
                    best = (straight, theta, walls)
        assert best is not None
        offer(node, GateKind.TWISTED_PAIR, best[1], best[2], -best[0])
    return [(n, k, th, w) for n, k, th, w, _ in found.values()]


def _config_for(theta: float, heading: float) -> list[int]:
    """Configurations of a gate oriented ``theta`` that point along ``heading``."""
    c = math.cos(heading - theta)
    if abs(c) <= 1e-6:
        return [0, 1]
    return [0] if c > 0.0 else [1]


def nominal_graph(
    world: World, limits: Limits, *, min_reach: float = MIN_REACH
) -> NominalGraph:
    """Minimum gates, nominal configurations and logical edges (III.C.2.c).

    Parameters
    ----------
    world
        The world.
    limits
        The robot's limits (``r0`` decides which gates and arcs are passable).
    min_reach
        Least reach of a gate's spine on each side [m], walls permitting (module
        docstring). A gate where the disc cannot slide 1 um along its orientation is
        dropped (``"no_room_for_spine"``).
    """
    vg = voronoi_graph(world)
    r0 = limits.r0
    candidates = sorted(_find_gates(vg), key=lambda c: c[0])
    gates: list[MinimumGate] = []
    dropped: list[DroppedGate] = []
    gate_of: dict[int, int] = {}
    blocked: set[int] = set()
    origin = np.array([[vg.nodes[c[0]].x, vg.nodes[c[0]].y] for c in candidates]).reshape(-1, 2)
    ahead = np.array([_unit(c[2]) for c in candidates]).reshape(-1, 2)
    contact_fwd = _first_contact(world, origin, ahead, r0)
    contact_back = _first_contact(world, origin, -ahead, r0)
    for i, (node, kind, theta, walls) in enumerate(candidates):
        p = vg.nodes[node]
        w = vg.clearance[node]
        if w < r0 + GATE_MARGIN:
            dropped.append(DroppedGate(p, w, kind, "clearance_below_r0"))
            blocked.add(node)
            continue
        # Exact slide distances for now; cut to the neighbours' extent once links are known.
        back, fwd = float(contact_back[i]), float(contact_fwd[i])
        if back + fwd < _MIN_SPINE:
            dropped.append(DroppedGate(p, w, kind, "no_room_for_spine"))
            blocked.add(node)
            continue
        gate_of[node] = len(gates)
        gates.append(MinimumGate(len(gates), node, p, theta, w, kind, walls, back, fwd))
    ok_arc = [a.min_clearance >= r0 + GATE_MARGIN for a in vg.arcs]
    pruned = sum(1 for ok in ok_arc if not ok)
    inc = vg.incident()
    links: set[GateLink] = set()
    spine_link: dict[tuple[int, int], bool] = {}
    # Per gate and neighbour: the configurations used to leave towards / arrive from it.
    leave_k: dict[tuple[int, int], set[int]] = {}
    arrive_k: dict[tuple[int, int], set[int]] = {}
    for gate in gates:
        for k0 in inc[gate.node]:
            if not ok_arc[k0]:
                continue
            first = vg.arcs[k0]
            out_ks = _config_for(gate.theta, first.departure(gate.node))
            seen = {gate.node}
            stack = [(first.other(gate.node), k0, 1)]
            while stack:
                node, via, n_arcs = stack.pop()
                if node in seen or node in blocked:
                    continue
                if node in gate_of:
                    other = gates[gate_of[node]]
                    arc = vg.arcs[via]
                    in_ks = _config_for(other.theta, arc.arrival(node))
                    one_spine = n_arcs == 1 and first.kind is ArcKind.SPINE
                    key = (gate.index, other.index)
                    spine_link[key] = spine_link.get(key, False) or one_spine
                    for a in out_ks:
                        leave_k.setdefault(key, set()).add(a)
                        for b in in_ks:
                            arrive_k.setdefault(key, set()).add(b)
                            lk = GateLink(gate.index, a, other.index, b, one_spine)
                            links.add(lk)
                            links.add(lk.reversed())
                    continue
                seen.add(node)
                for k in inc[node]:
                    if k != via and ok_arc[k]:
                        stack.append((vg.arcs[k].other(node), k, n_arcs + 1))
    real = {(lk.src, lk.dst) for lk in links}
    adjacent: dict[int, set[int]] = {}
    for a, b in real:
        adjacent.setdefault(a, set()).add(b)
    for v1 in range(len(gates)):
        nbrs = sorted(adjacent.get(v1, set()) - {v1})
        if len(nbrs) < 3:
            continue
        loose = [v for v in nbrs if not spine_link.get((v1, v), False)]
        for i, v3 in enumerate(loose):
            for v4 in loose[i + 1:]:
                if (v3, v4) in real:
                    continue
                for a in sorted(leave_k.get((v3, v1), set())):
                    for b in sorted(arrive_k.get((v1, v4), set())):
                        lk = GateLink(v3, a, v4, b, False, pseudo=True)
                        links.add(lk)
                        links.add(lk.reversed())
    ordered = tuple(sorted(links, key=lambda lk: (lk.src, lk.src_k, lk.dst, lk.dst_k, lk.pseudo)))
    # A link found both as real and pseudo keeps the real one.
    uniq: dict[tuple[int, int, int, int], GateLink] = {}
    for lk in ordered:
        uniq.setdefault((lk.src, lk.src_k, lk.dst, lk.dst_k), lk)
    final = tuple(uniq.values())
    return NominalGraph(vg, _reach_neighbours(world, r0, gates, final, min_reach),
                        tuple(dropped), final, pruned)


def _reach_neighbours(
    world: World, r0: float, gates: list[MinimumGate], links: tuple[GateLink, ...],
    min_reach: float,
) -> tuple[MinimumGate, ...]:
    """Each gate's reach: its neighbours' extent (at least ``min_reach``), walls permitting.

    On entry a gate's reach is the exact first-contact distance of :func:`_first_contact`.
    """
    far = {g.index: [0.0, 0.0] for g in gates}  # back, forward
    for lk in links:
        a, b = gates[lk.src], gates[lk.dst]
        along = (b.point.x - a.point.x) * math.cos(a.theta) + (b.point.y - a.point.y) * math.sin(
            a.theta)
        side = far[a.index]
        if along >= 0.0:
            side[1] = max(side[1], along)
        else:
            side[0] = max(side[0], -along)
    out = []
    for g in gates:
        back, fwd = far[g.index]
        out.append(replace(
            g,
            reach_back=_spine_reach(world, g.point, g.theta + math.pi, r0,
                                    max(back, min_reach), g.reach_back),
            reach_fwd=_spine_reach(world, g.point, g.theta, r0, max(fwd, min_reach),
                                   g.reach_fwd),
        ))
    return tuple(out)


def _first_contact(
    world: World, origin: FloatArray, u: FloatArray, r0: float
) -> FloatArray:
    """Distance [m] a disc of radius ``r0`` slides from each origin along ``u`` to a wall.

    Exact: the first ``t >= 0`` where ``origin + t u`` comes within ``r0`` of a wall, i.e.
    enters the wall's capsule (two lines parallel to the wall at ``r0`` over its extent, and
    two circles of radius ``r0`` at its ends). 0 where the disc already touches a wall, inf
    where it never does. ``origin`` and ``u`` are ``(M, 2)``.
    """
    wa, wb = world.walls.a, world.walls.b
    e = wb - wa
    length = np.hypot(e[:, 0], e[:, 1])
    e = e / length[:, None]
    n = np.stack([-e[:, 1], e[:, 0]], axis=1)
    out = np.full(origin.shape[0], np.inf)
    for lo in range(0, origin.shape[0], 128):
        o = origin[lo:lo + 128, None, :]
        d = u[lo:lo + 128, None, :]
        rel = o - wa[None, :, :]
        along = np.einsum("mwk,wk->mw", rel, e)
        across = np.einsum("mwk,wk->mw", rel, n)
        d_along = np.einsum("mwk,wk->mw", d, e)
        d_across = np.einsum("mwk,wk->mw", d, n)
        best = np.full(along.shape, np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            for side in (-r0, r0):
                t = (side - across) / d_across
                s_ = along + t * d_along
                ok = (t >= 0.0) & (s_ >= 0.0) & (s_ <= length[None, :]) & np.isfinite(t)
                best = np.where(ok, np.minimum(best, t), best)
        for end in (wa, wb):
            c = o - end[None, :, :]
            bb = np.einsum("mwk,mwk->mw", c, np.broadcast_to(d, c.shape))
            cc = np.einsum("mwk,mwk->mw", c, c) - r0 * r0
            disc = bb * bb - cc
            t = -bb - np.sqrt(np.maximum(disc, 0.0))
            ok = (disc >= 0.0) & (t >= 0.0)
            best = np.where(ok, np.minimum(best, t), best)
        # Already within r0 of a wall: no room at all.
        seg_t = np.clip(along, 0.0, length[None, :])
        near = np.hypot(along - seg_t, across) < r0
        best = np.where(near, 0.0, best)
        out[lo:lo + 128] = best.min(axis=1)
    return out


def _spine_reach(
    world: World, p: Point, theta: float, r0: float, cap: float, exact: float
) -> float:
    """How far [m] a disc of radius r0 slides from ``p`` along ``theta``, at most ``cap``.

    ``exact`` is :func:`_first_contact`'s answer; it is confirmed with the world's own
    segment test (a hair short of the contact), and bisection decides where that disagrees.
    """
    origin = np.array([p.x, p.y])
    u = _unit(theta)
    t = min(cap, exact * (1.0 - 1e-9))
    if t <= 0.0:
        return 0.0
    if world.segment_is_clear(origin, origin + t * u, r0):
        return t
    lo, hi = 0.0, t
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        if world.segment_is_clear(origin, origin + mid * u, r0):
            lo = mid
        else:
            hi = mid
    return lo


def nominal_configurations(
    world: World, limits: Limits, *, min_reach: float = MIN_REACH
) -> list[NominalConfig]:
    """The nominal configurations of a world, two per passable minimum gate."""
    return nominal_graph(world, limits, min_reach=min_reach).configurations()


# ---------------------------------------------------------------------- spine net


@dataclass(frozen=True)
class NominalSpineNet:
    """A nominal configuration net in the spine-net types (module docstring).

    Attributes
    ----------
    net
        Spines (one per gate), junctions (one per joined gate pair) and turns (one per
        directed logical edge, in the order of ``links``).
    graph
        The nominal graph.
    gate_t
        Per gate, its distance from its spine's ``a`` end [m].
    """

    net: SpineNet
    graph: NominalGraph
    gate_t: tuple[float, ...]
    links: tuple[GateLink, ...] = field(default=())

    def directed(self, gate: int, k: int) -> DirectedSpine:
        """The directed spine of configuration ``k`` of ``gate``."""
        return DirectedSpine(gate, k == 0)

    def position(self, gate: int, k: int) -> float:
        """The gate's position on the directed spine of configuration ``k`` [m]."""
        t = self.gate_t[gate]
        return t if k == 0 else self.net.spines[gate].length - t


def build_nominal_spine_net(
    world: World, limits: Limits, *, min_reach: float = MIN_REACH
) -> NominalSpineNet:
    """The nominal graph of ``world`` encoded as a :class:`SpineNet` (module docstring)."""
    graph = nominal_graph(world, limits, min_reach=min_reach)
    spines: list[Spine] = []
    gate_t: list[float] = []
    for g in graph.gates:
        back, fwd = g.reach_back, g.reach_fwd
        u = _unit(g.theta)
        a = Point(g.point.x - back * float(u[0]), g.point.y - back * float(u[1]))
        b = Point(g.point.x + fwd * float(u[0]), g.point.y + fwd * float(u[1]))
        spines.append(Spine(g.index, a, b, SpineKind.BISECTOR, g.walls))
        gate_t.append(back)
    junction_of: dict[tuple[int, int], int] = {}
    junctions: list[Junction] = []
    turns: list[Turn] = []
    index_of: dict[tuple[int, int, int, int], int] = {}
    links = graph.links
    for lk in links:
        pair = (min(lk.src, lk.dst), max(lk.src, lk.dst))
        j = junction_of.get(pair)
        if j is None:
            gi, gj = graph.gates[pair[0]], graph.gates[pair[1]]
            mid = Point(0.5 * (gi.point.x + gj.point.x), 0.5 * (gi.point.y + gj.point.y))
            j = len(junctions)
            junction_of[pair] = j
            junctions.append(Junction(j, pair[0], pair[1], mid, gate_t[pair[0]], gate_t[pair[1]]))
        inc = DirectedSpine(lk.src, lk.src_k == 0)
        out = DirectedSpine(lk.dst, lk.dst_k == 0)
        t_in = gate_t[lk.src] if lk.src_k == 0 else spines[lk.src].length - gate_t[lk.src]
        t_out = gate_t[lk.dst] if lk.dst_k == 0 else spines[lk.dst].length - gate_t[lk.dst]
        th_in = graph.gates[lk.src].configuration(lk.src_k).pose.theta
        th_out = graph.gates[lk.dst].configuration(lk.dst_k).pose.theta
        index_of[(lk.src, lk.src_k, lk.dst, lk.dst_k)] = len(turns)
        turns.append(Turn(len(turns), j, inc, out, wrap_angle(th_out - th_in), t_in,
                          spines[lk.dst].length - t_out))
    final = []
    for t, lk in zip(turns, links, strict=True):
        r = lk.reversed()
        twin = index_of.get((r.src, r.src_k, r.dst, r.dst_k), -1)
        final.append(Turn(t.index, t.junction, t.incoming, t.outgoing, t.alpha, t.lg_in,
                          t.lg_out, twin))
    net = SpineNet(tuple(spines), tuple(junctions), tuple(final), METHOD)
    return NominalSpineNet(net, graph, tuple(gate_t), links)


def nominal_spine_net(world: World, config: RobotConfig | None = None) -> NominalSpineNet:
    """The nominal net's global layer for a robot configuration (default parameters if None)."""
    from planner.config import load_config

    cfg = config if config is not None else load_config(None)
    return build_nominal_spine_net(world, cfg.limits())


# ---------------------------------------------------------------------- smoothing


@dataclass(frozen=True)
class EdgeSpirals:
    """The spiral(s) of one logical edge and how they were found."""

    spirals: tuple[CubicSpiral, ...]
    method: str


#: Least ``cos delta`` of a split (module docstring): sub-spirals at most 500,000 chords.
_SPLIT_COS_MIN = 1e-6


def split_general(p1: Pose, p2: Pose) -> tuple[CubicSpiral, CubicSpiral]:
    """Two equal-size spirals through the split configuration of a pair (module docstring).

    Raises
    ------
    ValueError
        If the points coincide or no representative keeps both deflections within 280 deg.
    """
    dx, dy = p2.x - p1.x, p2.y - p1.y
    d = math.hypot(dx, dy)
    if d == 0.0:
        raise ValueError("split_general: the two configurations are at the same point")
    phi = math.atan2(dy, dx)
    a0 = wrap_angle(p2.theta - p1.theta)
    rel = wrap_angle(phi - p1.theta)
    best: tuple[float, CubicSpiral, CubicSpiral] | None = None
    for big_a in (a0, a0 - 2.0 * math.pi, a0 + 2.0 * math.pi):
        delta = -0.25 * big_a
        if math.cos(delta) < _SPLIT_COS_MIN:
            continue
        a1 = 2.0 * rel - 0.5 * big_a
        a2 = big_a - a1
        if abs(a1) > ALPHA_MAX or abs(a2) > ALPHA_MAX:
            continue
        size = d / (2.0 * math.cos(delta))
        s1, s2 = CubicSpiral(size, a1), CubicSpiral(size, a2)
        peak = max(abs(s1.kappa_peak), abs(s2.kappa_peak))
        if best is None or peak < best[0]:
            best = (peak, s1, s2)
    if best is None:
        raise ValueError(
            f"split_general: no split of {p1} -> {p2} keeps both deflections within 280 deg"
        )
    return best[1], best[2]


def edge_spirals(p1: Pose, p2: Pose) -> EdgeSpirals:
    """The spiral(s) joining two nominal configurations (V.C.1).

    Raises
    ------
    ValueError
        If the configurations coincide or every construction needs a deflection above
        280 deg.
    """
    if math.hypot(p2.x - p1.x, p2.y - p1.y) == 0.0:
        raise ValueError("the two configurations are at the same point")
    try:
        return EdgeSpirals((CubicSpiral.from_poses(p1, p2, tol=SYMMETRY_TOL),), "symmetric")
    except ValueError:
        pass
    if abs(wrap_angle(p2.theta - p1.theta)) <= PARALLEL_TOL:
        pair = split_parallel(p1, p2, tol=PARALLEL_TOL)
        return EdgeSpirals((pair.first, pair.second), "split_parallel")
    s1, s2 = split_general(p1, p2)
    return EdgeSpirals((s1, s2), "split_kanayama")


@dataclass(frozen=True)
class _Outcome:
    smoothed: SmoothedTurn | None
    removed: Removal | None


def _smooth_edge(
    turn: Turn, p1: Pose, p2: Pose, exit_t: float, entry_t: float, world: World, limits: Limits
) -> _Outcome:
    def removed(reason: NominalRemoval, detail: str) -> _Outcome:
        return _Outcome(None, Removal(turn.index, reason.value, detail))

    if math.hypot(p2.x - p1.x, p2.y - p1.y) <= _POINT_TOL:
        return removed(NominalRemoval.COINCIDENT, "the two gates are at one point")
    try:
        es = edge_spirals(p1, p2)
    except ValueError as exc:
        return removed(NominalRemoval.DEFLECTION, str(exc))
    for sp in es.spirals:
        if abs(sp.kappa_peak) > limits.kappa_max * (1.0 + 1e-12):
            return removed(NominalRemoval.KAPPA_MAX,
                           f"{es.method}: peak curvature {abs(sp.kappa_peak):.4g} 1/m > "
                           f"kappa_max {limits.kappa_max:.4g} 1/m")
        if sp.kappa_dot_peak > limits.kappa_dot_max * (1.0 + 1e-12):
            return removed(NominalRemoval.KAPPA_DOT_MAX,
                           f"{es.method}: peak curvature rate {sp.kappa_dot_peak:.4g} 1/m^2 > "
                           f"kappa_dot_max {limits.kappa_dot_max:.4g} 1/m^2")
    starts = chain_starts(es.spirals, p1)
    # A cheap screen first: spirals of large deflection are long (l = d / D(alpha)) and
    # mostly leave the building, where sampling them every 1 cm would dominate the build.
    for start, sp in zip(starts, es.spirals, strict=True):
        pts = sp.poses(start, np.linspace(0.0, sp.length, _SCREEN_POINTS))[:, :2]
        near = world.distance(pts) < limits.r0 - CLEARANCE_TOL
        hit = np.flatnonzero(near | ~world.contains(pts))
        if hit.size:
            q = pts[int(hit[0])]
            return removed(NominalRemoval.COLLISION,
                           f"{es.method}: the point ({q[0]:.3f}, {q[1]:.3f}) of a spiral of "
                           f"length {sp.length:.3f} m is within r0 of a wall or outside")
    path = Path((Piece(1, tuple(SpiralSegment(s, sp) for s, sp in
                                zip(starts, es.spirals, strict=True)), smooth=True),))
    violations = validate(path, world, limits)
    if violations:
        v = violations[0]
        return removed(NominalRemoval.COLLISION, f"{es.method}: {v}")
    radii = [sp.radius for sp in es.spirals if math.isfinite(sp.radius)]
    return _Outcome(
        SmoothedTurn(turn.index, es.spirals, min(radii) if radii else 0.0, exit_t, entry_t,
                     p1, Pose(p2.x, p2.y, p2.theta), es.method),
        None,
    )


def smooth_nominal(
    nsn: NominalSpineNet,
    world: World,
    limits: Limits,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[SmoothedTurn], list[Removal]]:
    """Smooth every directed logical edge (V.C.1), or remove it with a reason.

    The twin of a removed edge (the same pair of gates driven the other way, between the
    opposite configurations) is removed with the same reason without a second check: its
    curve is the same one driven backward, which meets the same limits and walls.
    """
    net = nsn.net
    graph = nsn.graph
    smoothed: list[SmoothedTurn] = []
    removed: list[Removal] = []
    total = len(net.turns)
    done: dict[int, _Outcome] = {}
    for i, (turn, lk) in enumerate(zip(net.turns, nsn.links, strict=True)):
        c1 = graph.gates[lk.src].configuration(lk.src_k).pose
        c2 = graph.gates[lk.dst].configuration(lk.dst_k).pose
        exit_t = nsn.position(lk.src, lk.src_k)
        entry_t = nsn.position(lk.dst, lk.dst_k)
        twin_out = done.get(turn.twin)
        if twin_out is not None and twin_out.removed is not None:
            r = twin_out.removed
            out = _Outcome(None, Removal(turn.index, r.reason, f"as its twin: {r.detail}"))
        else:
            out = _smooth_edge(turn, c1, c2, exit_t, entry_t, world, limits)
        done[turn.index] = out
        if out.smoothed is not None:
            smoothed.append(out.smoothed)
        if out.removed is not None:
            removed.append(out.removed)
        if progress is not None:
            progress(i + 1, total)
    return smoothed, removed


def nominal_net(
    world: World,
    config: RobotConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SmoothNet:
    """The smoothed nominal configuration net of a world, as a :class:`SmoothNet`.

    Parameters
    ----------
    world
        The world.
    config
        Robot configuration (default: :func:`planner.config.load_config` defaults).
    progress
        Called as ``progress(done, total)`` while edges are smoothed.
    """
    from planner.config import load_config

    cfg = config if config is not None else load_config(None)
    limits = cfg.limits()
    t0 = time.perf_counter()
    nsn = build_nominal_spine_net(world, limits)
    smoothed, removed = smooth_nominal(nsn, world, limits, progress)
    return finish_net(nsn.net, smoothed, removed, world, cfg, t0)


__all__ = [
    "METHOD",
    "MIN_REACH",
    "ArcKind",
    "DroppedGate",
    "EdgeSpirals",
    "GateKind",
    "GateLink",
    "MinimumGate",
    "NominalConfig",
    "NominalGraph",
    "NominalRemoval",
    "NominalSpineNet",
    "VoronoiArc",
    "VoronoiGraph",
    "build_nominal_spine_net",
    "edge_spirals",
    "nominal_configurations",
    "nominal_graph",
    "nominal_net",
    "nominal_spine_net",
    "smooth_nominal",
    "split_general",
    "voronoi_graph",
]
