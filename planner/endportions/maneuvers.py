"""Maneuvering arcs of a configuration and the walls near it (thesis VI.B, VI.F steps 5-9).

A configuration has two tangent circles of radius ``r_min = 3 / (2 kappa_max)`` (4.15)
and four maneuvering arcs on them (forward or backward, left or right), each running to
its extremity, where the robot would come within ``r0`` of a wall (closed form, no
sampling). From an extremity the robot stops and drives the arc of the opposite mode and
direction; level ``i`` holds the chains after ``i`` such cusps, up to ``max_maneuvers``.
:class:`Maneuvers` keeps them with the walls near the configuration, nearest first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planner.curves.path import ArcSegment, Piece
from planner.curves.spiral import beta, r_min_circle
from planner.endportions import kernels
from planner.endportions.candidates import _pieces_length
from planner.geometry import (
    FloatArray,
    Pose,
    point_segment_distance,
)
from planner.limits import Limits
from planner.world.model import World

#: Range of the tangent line counted into the default search radius [m].
VISIBILITY_RANGE = 8.0


#: Default cap on the maneuvers of an end portion (config ``[planner] max_maneuvers``).
DEFAULT_MAX_MANEUVERS = 3


#: Shorter lines or arcs than this are left out of a path [m] (segments need length > 0).
_MIN_LENGTH = 1e-9


@dataclass(frozen=True)
class ManeuverArc:
    """A maneuvering arc: from ``start`` on its circle in one direction up to its extremity.

    Attributes
    ----------
    start
        Where the arc starts (``S`` or the previous arc's extremity).
    mode
        +1 for the L circle (centre on the left of the heading), -1 for R.
    direction
        +1 forward, -1 backward.
    radius
        Radius of the circle [m].
    extent
        Largest sweep [rad] that keeps clearance >= r0; ``2 pi`` for a clear circle.
    full
        Whether the whole circle is clear (no extremity).
    prefix
        The pieces driven from ``S`` to ``start`` (arcs to earlier extremities).
    level
        Number of cusps before this arc.
    """

    start: Pose
    mode: int
    direction: int
    radius: float
    extent: float
    full: bool
    prefix: tuple[Piece, ...]
    level: int
    _centre: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        th = self.start.theta
        centre = np.array([self.start.x - self.mode * self.radius * math.sin(th),
                           self.start.y + self.mode * self.radius * math.cos(th)])
        centre.setflags(write=False)
        object.__setattr__(self, "_centre", centre)

    @property
    def kappa(self) -> float:
        """Robot curvature on the arc [1/m]."""
        return self.mode / self.radius

    @property
    def centre(self) -> FloatArray:
        """Centre of the circle [m] (read-only)."""
        return self._centre

    def segment(self, sweep: float) -> ArcSegment:
        """The arc segment sweeping ``sweep`` [rad] from ``start``."""
        return ArcSegment(self.start, self.radius * sweep, self.kappa)

    @property
    def backward_count(self) -> int:
        """Backward arcs in the prefix."""
        return sum(1 for p in self.prefix if p.direction < 0)


@dataclass(frozen=True)
class ArcArrays:
    """The arcs of one level as arrays, one row per arc: what every batch of triples
    and bound of the level reads.

    Attributes
    ----------
    cx, cy, r
        Centre and radius of each arc's circle [m].
    mode, direction
        Its mode and direction (+1 / -1).
    theta
        Heading at its start [rad].
    extent
        How far it may turn [rad].
    start
        Its start ``(n, 2)`` [m].
    backward, n_prefix
        Backward arcs, and arcs, of its prefix.
    prefix_length
        Length of its prefix [m].
    """

    cx: FloatArray
    cy: FloatArray
    r: FloatArray
    mode: FloatArray
    direction: FloatArray
    theta: FloatArray
    extent: FloatArray
    start: FloatArray
    backward: NDArray[np.int64]
    n_prefix: NDArray[np.int64]
    prefix_length: FloatArray

    @classmethod
    def of(cls, arcs: Sequence[ManeuverArc]) -> ArcArrays:
        """The arrays of ``arcs``."""
        n = len(arcs)
        cen = np.array([a.centre for a in arcs], dtype=float).reshape(n, 2)
        return cls(
            np.ascontiguousarray(cen[:, 0]), np.ascontiguousarray(cen[:, 1]),
            np.array([a.radius for a in arcs], dtype=float),
            np.array([a.mode for a in arcs], dtype=float),
            np.array([a.direction for a in arcs], dtype=float),
            np.array([a.start.theta for a in arcs], dtype=float),
            np.array([a.extent for a in arcs], dtype=float),
            np.array([[a.start.x, a.start.y] for a in arcs], dtype=float).reshape(n, 2),
            np.array([a.backward_count for a in arcs], dtype=np.int64),
            np.array([len(a.prefix) for a in arcs], dtype=np.int64),
            np.array([_pieces_length(a.prefix) for a in arcs], dtype=float),
        )


#: Break points closer than this to the start of an arc are ignored [rad]; the extremity
#: is backed off by the same amount, so that rounding never puts it inside a wall's r0.
_ANGLE_EPS = 1e-9


class _LocalWalls:
    """The walls within ``cover`` [m] of a configuration, fetched once for the kernels.

    A question about the walls within ``rho`` of a point ``x`` is answered from this set
    exactly when ``|x - p| + rho <= cover`` (every such wall is in the set); the kernels
    (:mod:`planner.endportions.kernels`) check that and say when it fails, and the caller then asks
    the world's walls around the question.
    """

    def __init__(self, world: World, p: FloatArray, cover: float,
                 by_distance: tuple[FloatArray, NDArray[np.intp]] | None = None) -> None:
        self.p = p
        self.px, self.py = float(p[0]), float(p[1])
        self.cover = cover
        if by_distance is None:
            idx = world.walls_near(p, cover)
            a, b = world.walls.a[idx], world.walls.b[idx]
            # Nearest first: the kernels stop at the first wall that blocks, most often
            # one of the walls around p.
            order = np.argsort(point_segment_distance(p, a, b), kind="stable")
            a, b = a[order], b[order]
        else:
            # Every wall's distance from p, sorted once (:meth:`Maneuvers.reach`): the
            # walls within the cover are a prefix, nearest first.
            dist, order = by_distance
            near = order[:int(np.searchsorted(dist, cover, side="right"))]
            a, b = world.walls.a[near], world.walls.b[near]
        self.a = np.ascontiguousarray(a)
        self.b = np.ascontiguousarray(b)
        # In cells, so that a triple's questions scan only the walls near it, where there
        # are many short ones (a scanned map's): few walls are scanned faster in their
        # order, and long ones would be met again in every cell they cross.
        many = self.a.shape[0] >= kernels.CELLS_FROM
        short = many and float(np.mean(np.hypot(*(self.b - self.a).T))) <= kernels.SHORT_WALL
        self.cells = kernels.wall_cells(self.a, self.b, kernels.WALL_CELL if short else 0.0)


class Maneuvers:
    """The maneuvering arcs of a configuration, level by level (steps 5, 8 and 9).

    Level 0 holds the four arcs of ``p``; level ``i + 1`` the arc of opposite mode and
    direction from the extremity of each arc of level ``i`` that has one. Levels are built
    on demand and shared between the spines of :func:`end_portions`.

    Parameters
    ----------
    p
        The configuration; it must have clearance >= r0 (see :attr:`start_free`).
    world, limits
        The world and the robot's limits.
    radius
        Radius of the circles [m]; default ``r_min = 3 / (2 kappa_max)``.
    """

    def __init__(self, p: Pose, world: World, limits: Limits, radius: float | None = None) -> None:
        self.p = p
        self.world = world
        self.limits = limits
        self.radius = r_min_circle(limits.kappa_max) if radius is None else radius
        pt = np.array([[p.x, p.y]])
        self.start_free = bool(world.is_clear(pt, limits.r0)[0])
        try:
            self.beta = beta(limits.kappa_max, limits.kappa_dot_max)
        except ValueError:
            # No deflection up to 280 deg meets kappa_dot_max on the r_min circle: no merge.
            self.beta = math.inf
        self._levels: list[tuple[ManeuverArc, ...]] = []
        self._arrays: list[ArcArrays] = []
        self._local: _LocalWalls | None = None
        self._by_distance: tuple[FloatArray, NDArray[np.intp]] | None = None

    def with_radius(self, radius: float) -> Maneuvers:
        """The maneuvers of the same configuration on circles of ``radius`` [m], sharing
        the walls near ``p`` already fetched."""
        out = Maneuvers(self.p, self.world, self.limits, radius)
        out._local = self.local
        out._by_distance = self._by_distance
        return out

    @property
    def local(self) -> _LocalWalls:
        """The walls near ``p`` (built on first use, shared by every spine of ``p``)."""
        if self._local is None:
            cover = default_radius(self.limits, DEFAULT_MAX_MANEUVERS) + 2.0 * self.radius
            self._local = _LocalWalls(self.world, np.array([self.p.x, self.p.y]), cover)
        return self._local

    def reach(self, distance: float) -> None:
        """Make the walls near ``p`` cover the constructions onto spines up to
        ``distance`` [m] from it (the final turn ends within ``2 r`` of the spine, the
        tangent line starts within the maneuvers' reach): the checks then stop at the
        nearest walls first instead of scanning all of the world's. The answers are the
        same either way (every check is exact on whichever walls cover it). The cover
        grows by half again at least, so that few rounds rebuild it."""
        need = distance + 2.0 * self.radius * (DEFAULT_MAX_MANEUVERS + 3)
        cover = self.local.cover
        if cover < need:
            p = np.array([self.p.x, self.p.y])
            if self._by_distance is None:
                # A cover that grows once grows again: every wall sorted by its distance
                # once, each cover after is a prefix of them.
                walls = self.world.walls
                dist = point_segment_distance(p, walls.a, walls.b)
                order = np.argsort(dist, kind="stable").astype(np.intp)
                self._by_distance = (dist[order], order)
            self._local = _LocalWalls(self.world, p, max(need, 1.5 * cover),
                                      self._by_distance)

    def level(self, i: int) -> tuple[ManeuverArc, ...]:
        """The arcs after ``i`` cusps (empty when every chain has ended)."""
        while len(self._levels) <= i:
            self._levels.append(self._next_level())
        return self._levels[i]

    def arrays(self, i: int) -> ArcArrays:
        """The arcs of :meth:`level` ``i`` as arrays (made once)."""
        while len(self._arrays) <= i:
            self._arrays.append(ArcArrays.of(self.level(len(self._arrays))))
        return self._arrays[i]

    def _make(self, start: Pose, mode: int, direction: int, prefix: tuple[Piece, ...],
              level: int) -> ManeuverArc:
        r = self.radius
        th = start.theta
        cx = start.x - mode * r * math.sin(th)
        cy = start.y + mode * r * math.cos(th)
        # Exact (kernels.circle_extent): on the walls near p, or where those do not hold
        # every wall near the circle, on all the world's walls.
        lw = self.local
        phi0 = math.atan2(start.y - cy, start.x - cx)
        ext, status = kernels.circle_extent(cx, cy, r, phi0, float(direction * mode), lw.a,
                                            lw.b, self.limits.r0, lw.px, lw.py, lw.cover,
                                            _ANGLE_EPS)
        if status == kernels.CIRCLE_NOT_COVERED:
            walls = self.world.walls
            ext, status = kernels.circle_extent(cx, cy, r, phi0, float(direction * mode),
                                                walls.a, walls.b, self.limits.r0, 0.0, 0.0,
                                                math.inf, _ANGLE_EPS)
        return ManeuverArc(start, mode, direction, r, ext, status == kernels.FULL_TURN,
                           prefix, level)

    def _next_level(self) -> tuple[ManeuverArc, ...]:
        if not self._levels:
            if not self.start_free:
                return ()
            return tuple(
                self._make(self.p, mode, direction, (), 0)
                for mode in (1, -1)
                for direction in (1, -1)
            )
        out = []
        level = len(self._levels)
        for arc in self._levels[-1]:
            if arc.full or arc.extent * arc.radius <= _MIN_LENGTH:
                continue
            seg = arc.segment(arc.extent)
            piece = Piece(arc.direction, (seg,))
            out.append(
                self._make(seg.end(arc.direction), -arc.mode, -arc.direction,
                           (*arc.prefix, piece), level)
            )
        return tuple(out)

    def blocked(self) -> bool:
        """Whether no arc of ``p`` can move at all."""
        return all(a.extent * a.radius <= _MIN_LENGTH for a in self.level(0))


def default_radius(limits: Limits, max_maneuvers: int) -> float:
    """Default search radius of :func:`end_portions` [m] (see ``docs/endportions.md``).

    Each maneuvering arc moves the robot at most ``2 r`` (a diameter), the final turn
    another ``2 r``. The tangent line is bounded by :data:`VISIBILITY_RANGE`; when
    ``beta > 90 deg`` a forward merging also bounds it: ``S1`` lies ``lambda cos(alpha) +
    r sin(alpha)`` beyond ``q``'s projection, ``q`` at most ``r`` beyond the circle
    centre's, and ``S1`` not more than ``r`` behind it, so ``lambda |cos(alpha)| <= 3 r``.
    It is the thesis's reach: step 6.4's merges that turn below beta (ours) may enter a
    spine further away, which callers that choose the spines (``rows``) still find.
    """
    r = r_min_circle(limits.kappa_max)
    line = VISIBILITY_RANGE
    try:
        b = beta(limits.kappa_max, limits.kappa_dot_max)
    except ValueError:
        b = math.pi
    if b > 0.5 * math.pi:
        line = min(line, 3.0 * r / max(abs(math.cos(b)), 1e-9))
    return 2.0 * r * (max_maneuvers + 1) + 2.0 * r + line


__all__ = [
    "DEFAULT_MAX_MANEUVERS",
    "VISIBILITY_RANGE",
    "ArcArrays",
    "ManeuverArc",
    "Maneuvers",
    "default_radius",
]
