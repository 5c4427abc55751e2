"""The segment Voronoi diagram of the walls, as the nominal configuration net reads it.

Boost.Polygon's diagram (PyPI ``pyvoronoi``) of the wall segments, on coordinates scaled
to 0.1 mm integers and mapped back; kept are the primary, finite edges inside free space
whose clearance stays above 0, as straight or parabolic :class:`VoronoiArc` objects with
their exact clearance (thesis III.C.2). ``docs/roadmaps.md`` has the details.
"""

from __future__ import annotations

import enum
import itertools
import math
from dataclasses import dataclass

import numpy as np

from planner.errors import PlannerError
from planner.geometry import FloatArray, Point, wrap_angle
from planner.world.model import World

SCALE = 1.0e4


_POINT_TOL = 1e-7


class ArcKind(enum.Enum):
    """Kinds of Voronoi arcs."""

    SPINE = "spine"
    """Straight, constant clearance (two parallel walls)."""
    SKEW = "skew"
    """Straight, varying clearance."""
    PARABOLA = "parabola"
    """A corner and a wall."""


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
    """The part of the walls' Voronoi diagram inside free space (``docs/roadmaps.md``).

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


__all__ = [
    "ArcKind",
    "VoronoiArc",
    "VoronoiGraph",
    "voronoi_graph",
]
