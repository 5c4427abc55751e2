"""End portions (thesis chapter VI): merging a configuration into a spine, diverging out.

Given a start configuration ``S`` this module finds, for directed spines near it, a path
``S -> S0`` made of *end pieces* (single circular arcs driven forward or backward, with a
stop after each) and a *lead-in* ``S0 -> S1``, forward, C2 and within kappa_max and
kappa_dot_max, that ends on the spine at the entry point ``S1`` with the spine's heading
and zero curvature (Procedure Merge, VI.C and VI.E). Diverging out of a spine into a goal
``G`` is merging with the problem inverted (Procedure Diverge, VI.D). Procedure End
Portions (VI.F) applies both to the directed spines a circle of the configuration can
reach, found through a small spatial index (:class:`SpineIndex`).

The thesis's figures for this chapter are lost; below is how we read the geometry.

Circles and maneuvering arcs
----------------------------
A configuration ``p`` has two tangent circles: ``L`` (centre on its left, driven
counter-clockwise going forward) and ``R`` (centre on its right, clockwise). All circles
here have the radius ``r_min = 3 / (2 kappa_max)`` (4.15) so that any arc on them can be
replaced by the cubic spiral circumscribing it (full kappa_max-admissibility, VI.E.1); the
footnote's optimisation (radius ``1 / kappa_max`` for arcs driven with stops) is not used.
On its circle ``p`` can drive forward or backward: four *maneuvering arcs*. Each runs from
``p`` to its *extremity*, the largest sweep before the robot would come closer than
``r0`` to a wall, solved in closed form: the circle's crossings with the boundaries of the
``r0``-capsules of the walls near it split it into intervals whose status the exact wall
distance at their middle decides (no sampling of the arc); a collision-free circle has no
extremity (the arc may sweep up to a full turn). From the extremity of an arc the robot
stops and drives the arc of the *opposite mode and opposite direction* (a forward ``L``
arc is followed by a backward ``R`` arc), which shares the tangent at the extremity
(Fig. 6.4). Level ``i`` of the search holds the four chains after ``i`` such cusps;
``max_maneuvers = k`` caps ``i`` (steps 5, 8, 9). With ``k = 0`` only the arcs from ``p``
itself are used. As in the thesis, a collision-free circle has no extremity and so no
cusp is planned from it. Steps 1 to 4 (collision-free circles) are the special case of
arcs without an extremity; a clear circle is also driven backward, which the selection
ranks after driving it forward.

Merging from an arc into a directed segment ``e``
--------------------------------------------------
Frame: ``e`` has heading ``phi``; ``l(e)`` is its line. A merge leaves the arc at a
departure configuration ``q``, follows the tangent line from ``q`` to a *final circle* of
radius ``r_min`` tangent to ``e`` at ``S1`` with ``e``'s direction, and turns along it onto
``e`` by the *merging deflection* ``alpha``. The final circle is either counter-clockwise
on the left of ``e`` (``sigma = +1``) or clockwise on its right (``sigma = -1``). Because
the line is tangent to both circles, every merge is fixed by ``alpha`` alone: the line's
heading is ``psi = phi - sigma alpha``, ``q`` is the point of the arc's circle with
heading ``psi``, and with ``z_q`` the signed distance of ``q`` from ``l(e)`` the line has
length ``lambda = (sigma z_q - r (1 - cos alpha)) / sin alpha`` (it must be >= 0) and
``S1`` lies ``lambda cos alpha + r sin alpha`` beyond ``q``'s projection on ``e``.
Same orientations of the two circles give outer tangents (``LL``/``RR``: the path does
not cross between the circles), opposite orientations inner ones (``LR``/``RL``: the line
crosses between them, which needs centre distance >= ``2 r``): the parametrisation by
``alpha`` covers both without a case split, and :func:`common_tangents` gives the
classical construction the tests compare it with.

Relative configurations and limited solution ranges (VI.B, VI.C.2)
-------------------------------------------------------------------
With ``z`` the signed distance of the arc's circle centre from ``l(e)`` (positive on the
left), the circle is ``L`` (``z >= r``), ``R`` (``z <= -r``) or ``O`` (on ``l(e)``,
``|z| < r``); its orientation is its mode, giving the six relative configurations
``LL, LR, RL, RR, OL, OR`` of Fig. 6.2. Our limited solution range of an arc against ``e``:

- no crossing over: an ``L`` circle merges through the final circle on the left of ``e``
  and an ``R`` circle through the one on the right; an ``O`` circle already lies on both
  sides and may use either;
- forward mergings only: ``S1`` is not behind the projection of the circle on ``e``,
  ``t(S1) >= t(centre) - r`` (Fig. 6.6), and lies on the directed spine;
- ``beta <= alpha < 180 deg``: ``beta = planner.spiral.beta(kappa_max, kappa_dot_max)``
  (4.17) makes the final spiral on the ``r_min`` circle meet kappa_dot_max (VI.E.2); the
  upper cap keeps the final turn a single spiral with a BR1 (we do not loop around);
- the departure ``q`` lies on the arc, within its extremity.

Along a range ``S1`` moves away from the projection as ``alpha`` shrinks, so "the largest
merging deflection, closest to the projection" (step 10) is the largest feasible
``alpha``: we find it on a fine grid in ``alpha`` refined by bisection to the boundary.

Obstacles and visibility (VI.C.3, Fig. 6.7, 6.8)
-------------------------------------------------
Instead of computing the visible intervals of ``e`` and relying on Proposition 6.2, every
construction is checked exactly: the arcs by their exact clearance, the tangent line by
:meth:`World.segment_is_clear`, and every cubic spiral through its bounding region BR2
(:mod:`planner.regions`, inside BR1), all against ``r0``. Starting from the largest
``alpha`` the candidate descends in ``alpha`` (``S1`` moving forward along ``e``) to the
first construction that passes (at most :data:`_MAX_TRIES` tries spread over the range,
then a bisection to 1e-4 rad between the last failing and the first passing try): that is
the one with the largest deflection inside the visible interval that contains, or is
nearest in front of, the projection. A spine for which every construction fails the line
or spiral test is "not visible".

How the search is kept cheap (same choices as the plain search)
-----------------------------------------------------------------
Most directed spines near ``S`` are behind walls, and most tries fail on the tangent
line. Per level, the (arc, final side, directed spine) triples of all the spines still
searching are arrays (:class:`_Pairs`, formed in one call,
:func:`planner.kernels.level_triples`, from the level's arcs and the spines' frames,
which the :class:`SpineIndex` keeps). The first descent of every triple is
computed at once (:func:`planner.kernels.first_orders`: the feasibility grid in the
closed-form window where the line and ``S1`` can exist, the boundary of each range by
bisection; a triple with no feasible alpha is never looked at again), then every try of
it gets the exact checks of :func:`_passes` (:func:`planner.kernels.screen_merges`: the
line's ends and the line, then the final spiral's BR2), against the walls near ``S``,
fetched once per configuration, nearest first (:class:`_LocalWalls`, shared through
:class:`Maneuvers`). A triple every try of which fails is dropped with its failure
counts; for the others :func:`planner.kernels.range_search` finds the deflection the
descent stops at (and step 6.4's), so only that merge is built. Questions the local
walls do not cover go to all the world's walls. The kernels (:mod:`planner.kernels`) are
compiled loops with early exits; the tests check them against the numpy geometry, the
plain search and the exact distances.

Step 10 keeps one candidate per directed spine (End Portions): the first in the
selection order that validates. The fast search does not build candidates that cannot
come first: per level, every (arc, final side) pair gets a lower bound of its candidate's
selection key before anything is built (:func:`_key_bounds`: a departure that cannot
vanish over the pair's alpha range adds an arc, and a backward arc for a backward arc;
the length is at least the prefix plus the straight distance to the reachable part of
the spine plus the final spiral's excess over its chord at ``beta``, or plus ``r
delta_min`` and the final spiral's length at ``beta``; ``-alpha`` is at least minus the
first try). Pairs are built in the order of their bounds and a built candidate is
validated as soon as no unbuilt pair can precede it (:func:`_first_valid`), which picks
the candidate that sorting all of them would (ties broken by pair order, as the stable
sort does).

The answers are exact, so the candidates and the reasons are those of the plain search
(``_merge_candidates(..., fast=False)``, which the tests compare with). Every returned
candidate is validated, unless the caller asks for candidates checked by construction
only (``validated=False`` of :func:`end_portions`): every piece of a construction has
passed its exact check, so the validator has never refused one (none in 11,000
validations over 240 queries on the 25- and 100-room offices, sensor and freeway nets),
and the query planner, which validates the path it assembles anyway, saves the
validation of the thousands of candidates it does not use; should its path fail, it
plans again with validated candidates.

Without validation nothing can fail after construction, so the first in the selection
order is known before anything is assembled: the deflections of every live triple of a
level are found in one call (:func:`planner.kernels.range_searches`), with the departure
kind and the lengths after the prefix that give each its selection key, and per spine
only the first is kept, as an :class:`Entry`: what the graph search needs of it (the
directed spine, where it enters it, its length and the directions of its end pieces)
without its pieces, which are assembled when first asked for; the query planner asks
for those of the two it chooses. The assembled candidate's key and entry point are
checked against the computed ones. When two keys of a spine are closer than
:data:`_KEY_TOL` in length, that spine takes the lazy selection above instead, which
orders the assembled candidates. The tests compare both ways with the lazy, validated
selection, and the entries with their assembled candidates.

The kernels over a level's triples run their rows on numba's threads (both cores here);
their results do not depend on the number of threads.

S0: where the smooth part starts (steps 6.3 to 6.5)
----------------------------------------------------
Let ``delta`` be the deflection of the departure arc from its start ``p_i`` to ``q``.

- ``delta = 0``: ``S0 = p_i`` (no departure arc);
- a backward departure arc: the robot backs up to ``q`` and stops (a cusp): ``S0 = q``;
- a forward arc with ``beta <= delta <= 280 deg`` whose circumscribing spiral has a clear
  BR2: the arc becomes that spiral and ``S0 = p_i`` (the robot does not stop at ``q``);
- otherwise the arc is an end piece, the robot stops at ``q``: ``S0 = q``. (Near 280 deg
  the BR2 of a single spiral becomes huge; a sequence of sub-spirals, proposition 4.11,
  would bound it better but is not used here.)

The lead-in is then [departure spiral], [line], final spiral. Step 6.4: when the largest
``alpha`` of a forward arc needs that stop, the range is searched further (smaller
``alpha``, ``S1`` further along ``e``) for the largest ``alpha`` whose departure becomes a
spiral (``delta >= beta`` and a clear BR2); the thesis takes the smallest such ``alpha``
and empties the range when there is none, we keep the stopping candidate instead.

Selection (step 10)
-------------------
The search stops at the first level that gives a candidate. Of the candidates of that
level (one per arc and final-circle side) we keep those whose assembled path passes
:func:`planner.validate.validate` and choose the one with the fewest backward arcs, then
the fewest arcs, then (instead of the thesis's random pick) the shortest, then the larger
``alpha``. A construction that fails a check is dropped, never returned.
:func:`merge_candidates` returns all of them in that order.

What the default limits imply
-----------------------------
With ``kappa_max = 2 1/m`` and ``kappa_dot_max = 4 1/m^2`` (the project default is 8),
``beta`` is about 124 deg: the final turn is a sharp one, so a forward merging enters
``e`` within a few metres of the configuration (see :func:`default_radius`), same-
orientation merges (``LL``/``RR``) enter behind the circle centre's projection, and ``O``
circles (straddling ``l(e)``) practically never have a forward merge below 180 deg. With
a larger ``kappa_dot_max`` (smaller ``beta``) all six relative configurations occur.

Diverge (VI.D) and inversion
----------------------------
``diverge(g, e)`` merges ``g`` with its heading reversed into ``e`` reversed and inverts
the result (:func:`invert_pieces`): the order of pieces and segments is reversed and every
heading turned by pi; a forward piece stays forward, so the lead-out ``G1 -> G0`` is a
forward smooth piece. :func:`reverse_pieces` is the same motion played backwards by the
same robot (order reversed, directions negated, headings kept) and :func:`flip_pieces`
the same trace driven with the robot turned around (order kept, directions negated,
headings turned by pi): the reversed-start refinement of VI.F plans for ``S`` turned
around (``reverse=True``) and drives that plan with :func:`flip_pieces`.

Spatial pruning (VI.F)
----------------------
:func:`end_portions` only tries the spines within ``radius`` of the configuration, from a
:class:`SpineIndex` (uniform grid of spine segments). The default radius
(:func:`default_radius`) is what ``k`` maneuvers and the final turn can reach,
``2 r_min (k + 1) + 2 r_min``, plus the tangent line: at most :data:`VISIBILITY_RANGE`,
and with ``beta > 90 deg`` at most ``3 r_min / |cos(beta)|`` (forward mergings with such
deflections enter ``e`` close to the projection); callers widen it with ``radius=``.

Lengths in [m], angles in [rad], curvatures in [1/m].
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache, partial
from typing import Generic, TypeVar, overload

import numpy as np
from numpy.typing import NDArray

from planner import kernels
from planner.errors import InvariantError
from planner.geometry import (
    FloatArray,
    Point,
    Pose,
    point_segment_distance,
    wrap_angle,
)
from planner.limits import Limits
from planner.path import ArcSegment, Line, Path, Piece, Segment, SpiralSegment
from planner.spinenet import Spine, directed_heading, directed_pose
from planner.spiral import ALPHA_MAX, CubicSpiral, D, beta, r_min_circle
from planner.validate import validate
from planner.world import World

TWO_PI = 2.0 * math.pi

_T = TypeVar("_T")

#: Range of the tangent line counted into the default search radius [m].
VISIBILITY_RANGE = 8.0

#: Default cap on the maneuvers of an end portion (config ``[planner] max_maneuvers``).
DEFAULT_MAX_MANEUVERS = 3

#: Largest merging deflection [rad]: just below 180 deg (see the module docstring).
ALPHA_CAP = math.pi - 1e-6

#: Grid step of the merging deflection [rad] before the bisection refinement.
_ALPHA_STEP = math.radians(0.5)

#: Bisection tolerance on the boundary of a solution range [rad].
_ALPHA_TOL = 1e-9

#: Parts a bracket of the solution range's boundary is split into per search round: 2, a
#: bisection (fewest evaluations in the compiled descents; the plain search does the same).
_SPLIT_K = 2

#: Shorter lines or arcs than this are left out of a path [m] (segments need length > 0).
_MIN_LENGTH = 1e-9

#: Resolution of the largest alpha that passes the exact checks [rad].
_PASS_TOL = 1e-4

#: How close a configuration must be to a directed spine's line [m] and heading [rad] to
#: count as on it (:func:`_on_spine`): well inside the validator's joint tolerances
#: (1e-6), so the lead-in's end meets the spine without a gap.
ON_SPINE_TOL = 1e-7

#: Length of the lead-in of a configuration on its spine [m].
ON_SPINE_LEAD = 1e-3

#: Most exact checks spent descending one solution range (before the bisection).
_MAX_TRIES = 12

#: Largest mismatch between a chained lead-in's end and its entry point [m].
_CHAIN_TOL = 1e-7

#: Candidates of one spine whose compiled lengths differ by no more than this [m] are
#: ordered on their assembled lengths (the compiled ones agree with them to rounding).
_KEY_TOL = 1e-9

#: Largest gap between a candidate's compiled and assembled lengths before it is a bug [m].
_KEY_CHECK = 1e-7


class EndReason(enum.Enum):
    """Why there is no end-portion candidate."""

    START_NOT_FREE = "start not in free space"
    START_BLOCKED = "start too close to a wall for any maneuver"
    NO_MERGE = "no merge candidate within k maneuvers"
    SPINE_NOT_VISIBLE = "spine not visible"
    SPINE_TOO_SHORT = "spine too short"
    NO_SPINE_NEAR = "no spine within the search radius"
    NO_DIVERGE = "no diverge candidate within k maneuvers"


@dataclass(frozen=True, slots=True)
class NoCandidate:
    """No candidate: the reason and the numbers in words."""

    reason: EndReason
    detail: str


def _pieces_length(pieces: Sequence[Piece]) -> float:
    return float(sum(p.length for p in pieces))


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
        curvature.
    backward_arcs, arcs
        Backward maneuvering arcs and all maneuvering arcs of the path (a departure arc
        replaced by a spiral counts).
    merge_deflection
        ``alpha`` of the final turn [rad], > 0; 0 for a start already on the spine.
    mode
        Relative configuration of the last maneuvering circle against the spine
        (``"LL"``, ``"LR"``, ``"RL"``, ``"RR"``, ``"OL"``, ``"OR"``), or ``"ON"`` for a
        start already on the spine (no end pieces, a short line as the lead-in).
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
        curvature.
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
        "t",
    )

    def __init__(self, spine: int, forward: bool, t: float, length: float,
                 directions: tuple[int, ...], backward_arcs: int, arcs: int,
                 merge_deflection: float, build: Callable[[], _C]) -> None:
        self.spine, self.forward, self.t, self.length = spine, forward, t, length
        self.directions, self.backward_arcs, self.arcs = directions, backward_arcs, arcs
        self.merge_deflection = merge_deflection
        self._build: Callable[[], _C] = build
        self._made: _C | None = None

    @classmethod
    def of(cls, c: _C) -> Entry[_C]:
        """The entry of a candidate already assembled."""
        t = c.entry_t if isinstance(c, MergeCandidate) else c.exit_t
        out = cls(c.spine, c.forward, t, c.length, tuple(p.direction for p in c.end_pieces),
                  c.backward_arcs, c.arcs, c.merge_deflection, lambda: c)
        out._made = c
        return out

    @property
    def candidate(self) -> _C:
        """The assembled candidate (assembled once, on first use)."""
        if self._made is None:
            self._made = self._build()
        return self._made

    @property
    def key(self) -> tuple[int, int, float, float]:
        """The step-10 order: fewest backward arcs, fewest arcs, shortest, larger alpha."""
        return (self.backward_arcs, self.arcs, self.length, -self.merge_deflection)

    def __repr__(self) -> str:
        return (f"Entry(spine={self.spine}, forward={self.forward}, t={self.t:.6g}, "
                f"length={self.length:.6g}, directions={self.directions})")


# --- reversing pieces ------------------------------------------------------------------


def _flip_segment(seg: Segment) -> Segment:
    """The same trace with the heading turned by pi (driven in the other direction)."""
    start = seg.start.flipped()
    if isinstance(seg, Line):
        return Line(start, seg.length)
    if isinstance(seg, ArcSegment):
        return ArcSegment(start, seg.length, -seg.curvature)
    return SpiralSegment(start, CubicSpiral(seg.spiral.d, -seg.spiral.alpha))


def _reverse_segment(seg: Segment, direction: int) -> Segment:
    """The segment driven from its end back to its start, heading kept."""
    start = seg.end(direction)
    if isinstance(seg, Line):
        return Line(start, seg.length)
    if isinstance(seg, ArcSegment):
        return ArcSegment(start, seg.length, seg.curvature)
    # A cubic spiral is symmetric: played backwards it is the same spiral from the end.
    return SpiralSegment(start, seg.spiral)


def flip_pieces(pieces: Sequence[Piece]) -> tuple[Piece, ...]:
    """The same trace, in the same order, with the robot turned around.

    Each heading turns by pi, each direction is negated and each curvature negated, so the
    positions are unchanged. Applied twice it is the identity (headings up to wrapping).
    """
    return tuple(
        Piece(-p.direction, tuple(_flip_segment(s) for s in p.segments), p.smooth)
        for p in pieces
    )


def reverse_pieces(pieces: Sequence[Piece]) -> tuple[Piece, ...]:
    """The same motion played backwards by the same robot.

    The order of pieces and of segments is reversed, each piece is driven in the opposite
    direction, headings and curvatures are kept. Applied twice it is the identity.
    """
    return tuple(
        Piece(
            -p.direction,
            tuple(_reverse_segment(s, p.direction) for s in reversed(p.segments)),
            p.smooth,
        )
        for p in reversed(pieces)
    )


def invert_pieces(pieces: Sequence[Piece]) -> tuple[Piece, ...]:
    """Procedure Diverge's inversion: order reversed, headings turned by pi, directions kept.

    ``reverse_pieces(flip_pieces(pieces))``: the path of the inverted problem becomes the
    path of the original one (forward pieces stay forward).
    """
    return reverse_pieces(flip_pieces(pieces))


# --- tangents --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Tangent:
    """A directed common tangent from circle 1 to circle 2: departure ``p1``, arrival ``p2``."""

    p1: Point
    p2: Point
    heading: float


def common_tangents(
    c1: Point, o1: int, c2: Point, o2: int, r: float
) -> Tangent | None:
    """The directed tangent line leaving circle 1 and joining circle 2 (equal radii ``r``).

    A robot driving circle 1 with orientation ``o1`` (+1 counter-clockwise, -1 clockwise)
    leaves it along the tangent and continues on circle 2 with orientation ``o2``. Same
    orientations use the outer tangent (parallel to the centre line), opposite ones the
    inner tangent (through the centre line), which needs centre distance >= ``2 r``.

    Returns
    -------
    Tangent or None
        ``None`` when the circles admit no such tangent.
    """
    dx, dy = c2.x - c1.x, c2.y - c1.y
    d = math.hypot(dx, dy)
    if d == 0.0:
        return None
    w = math.atan2(dy, dx)
    if o1 == o2:
        psi = w
    else:
        if d < 2.0 * r:
            return None
        # In the line's frame c2 - c1 = (lambda, -2 o1 r): the line passes between them.
        psi = w + o1 * math.asin(2.0 * r / d)
    # The centre lies o * r to the left of the heading, so the contact is o * r to the right.
    rx, ry = math.sin(psi), -math.cos(psi)
    p1 = Point(c1.x + o1 * r * rx, c1.y + o1 * r * ry)
    p2 = Point(c2.x + o2 * r * rx, c2.y + o2 * r * ry)
    return Tangent(p1, p2, psi)


# --- maneuvering arcs ------------------------------------------------------------------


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


#: Break points closer than this to the start of an arc are ignored [rad]; the extremity
#: is backed off by the same amount, so that rounding never puts it inside a wall's r0.
_ANGLE_EPS = 1e-9


class _LocalWalls:
    """The walls within ``cover`` [m] of a configuration, fetched once for the kernels.

    A question about the walls within ``rho`` of a point ``x`` is answered from this set
    exactly when ``|x - p| + rho <= cover`` (every such wall is in the set); the kernels
    (:mod:`planner.kernels`) check that and say when it fails, and the caller then asks
    the world's walls around the question.
    """

    def __init__(self, world: World, p: FloatArray, cover: float) -> None:
        self.p = p
        self.px, self.py = float(p[0]), float(p[1])
        self.cover = cover
        idx = world.walls_near(p, cover)
        a, b = world.walls.a[idx], world.walls.b[idx]
        # Nearest first: the kernels stop at the first wall that blocks, most often one
        # of the walls around p.
        order = np.argsort(point_segment_distance(p, a, b), kind="stable")
        self.a = np.ascontiguousarray(a[order])
        self.b = np.ascontiguousarray(b[order])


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
        self._local: _LocalWalls | None = None

    @property
    def local(self) -> _LocalWalls:
        """The walls near ``p`` (built on first use, shared by every spine of ``p``)."""
        if self._local is None:
            cover = default_radius(self.limits, DEFAULT_MAX_MANEUVERS) + 2.0 * self.radius
            self._local = _LocalWalls(self.world, np.array([self.p.x, self.p.y]), cover)
        return self._local

    def level(self, i: int) -> tuple[ManeuverArc, ...]:
        """The arcs after ``i`` cusps (empty when every chain has ended)."""
        while len(self._levels) <= i:
            self._levels.append(self._next_level())
        return self._levels[i]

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


# --- merging ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Frame:
    """A directed spine: start ``e0`` [m], heading ``phi``, unit ``u``, left normal ``n``."""

    e0: FloatArray
    phi: float
    u: FloatArray
    n: FloatArray
    length: float


def _frame(spine: Spine, forward: bool) -> _Frame:
    start = directed_pose(spine, forward, 0.0)
    phi = directed_heading(spine, forward)
    u = np.array([math.cos(phi), math.sin(phi)])
    n = np.array([-u[1], u[0]])
    return _Frame(np.array([start.x, start.y]), phi, u, n, spine.length)


@dataclass(frozen=True)
class _Targets:
    """Directed spines as arrays: row ``j`` has start ``e0``, heading ``phi``, unit ``u``,
    left normal ``n`` and length; :meth:`frame` gives it as a :class:`_Frame`."""

    base: tuple[_Frame, ...]
    #: Row ``j`` is ``base[rows[j]]`` (``None``: ``base[j]``).
    rows: NDArray[np.intp] | None
    e0: FloatArray
    phi: FloatArray
    u: FloatArray
    n: FloatArray
    length: FloatArray

    @classmethod
    def of(cls, frames: Sequence[_Frame]) -> _Targets:
        """The arrays of ``frames``."""
        m = len(frames)
        return cls(
            tuple(frames), None,
            np.array([f.e0 for f in frames], dtype=float).reshape(m, 2),
            np.array([f.phi for f in frames], dtype=float),
            np.array([f.u for f in frames], dtype=float).reshape(m, 2),
            np.array([f.n for f in frames], dtype=float).reshape(m, 2),
            np.array([f.length for f in frames], dtype=float),
        )

    def __len__(self) -> int:
        return int(self.phi.shape[0])

    def frame(self, j: int) -> _Frame:
        """Row ``j`` as a :class:`_Frame`."""
        return self.base[j if self.rows is None else int(self.rows[j])]

    def take(self, rows: NDArray[np.intp]) -> _Targets:
        """The rows ``rows``, in that order."""
        kept = rows if self.rows is None else self.rows[rows]
        return _Targets(self.base, kept, self.e0[rows], self.phi[rows], self.u[rows],
                        self.n[rows], self.length[rows])

    def on_line(self, p: Pose) -> NDArray[np.intp]:
        """Rows whose directed spine ``p`` may lie on (:func:`_on_spine`'s line and heading
        tests with a margin; that function decides)."""
        d = np.array([p.x, p.y]) - self.e0
        off = d[:, 0] * self.n[:, 0] + d[:, 1] * self.n[:, 1]
        turn = np.abs(np.mod(p.theta - self.phi + math.pi, TWO_PI) - math.pi)
        return np.flatnonzero((np.abs(off) <= 2.0 * ON_SPINE_TOL)
                              & (turn <= 2.0 * ON_SPINE_TOL))


@dataclass(frozen=True, slots=True)
class _Geometry:
    """Merge constructions of one arc and final side on an ``alpha`` grid (vectorised)."""

    alpha: FloatArray
    psi: FloatArray
    q: FloatArray
    lam: FloatArray
    t: FloatArray
    delta: FloatArray
    ok: NDArray[np.bool_]


def _geometry(arc: ManeuverArc, fr: _Frame, sigma: int, alpha: FloatArray,
              t_lo: float, t_hi: float) -> _Geometry:
    """The merge constructions at the deflections ``alpha`` (:func:`planner.kernels.
    merge_geometry`; the module docstring derives them)."""
    a = np.ascontiguousarray(alpha, dtype=float).reshape(-1)
    c = arc.centre
    psi, qx, qy, lam, t, delta, ok = kernels.merge_geometry(
        float(arc.radius), float(c[0]), float(c[1]), float(arc.mode), float(arc.direction),
        float(arc.start.theta), float(arc.extent), float(sigma), float(t_lo), float(fr.phi),
        float(fr.e0[0]),
        float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]), float(fr.n[0]), float(fr.n[1]),
        float(t_hi), a)
    return _Geometry(a, psi, np.stack([qx, qy], axis=1), lam, t, delta, ok)


def _mode_name(z: float, r: float, mode: int) -> str:
    pos = "L" if z >= r else ("R" if z <= -r else "O")
    return pos + ("L" if mode > 0 else "R")


@dataclass
class _Context:
    world: World
    limits: Limits
    beta: float
    local: _LocalWalls | None
    fast: bool = False
    failures: dict[str, int] = field(default_factory=dict)

    def merge_checks(self, q: FloatArray, psi: float, lam: float, radius: float,
                     alpha: float) -> int:
        """:func:`planner.kernels.merge_checks` of one construction (a ``PASS`` /
        ``LINE_BLOCKED`` / ``SPIRAL_BLOCKED`` code), on the local walls when they cover it,
        else on all the world's walls (the kernel keeps those near the construction in one
        pass, cheaper than a spatial query)."""
        r0 = self.limits.r0
        qx, qy = float(q[0]), float(q[1])
        psi, lam, radius, alpha = float(psi), float(lam), float(radius), float(alpha)
        lw = self.local
        if lw is not None:
            res = int(kernels.merge_checks(qx, qy, psi, lam, radius, alpha, lw.a, lw.b,
                                           lw.px, lw.py, lw.cover, r0, _MIN_LENGTH))
            if res != kernels.UNCOVERED:
                return res
        w = self.world.walls
        res = int(kernels.merge_checks(qx, qy, psi, lam, radius, alpha, w.a, w.b, 0.0, 0.0,
                                       math.inf, r0, _MIN_LENGTH))
        if res == kernels.UNCOVERED:
            raise InvariantError(f"merge checks at {q.tolist()}: all the walls do not cover "
                                 "the construction")
        return res

    def spiral_clear(self, start: Pose, radius: float, alpha: float) -> bool:
        """Whether BR2 of the spiral circumscribing the circle of ``radius`` [m] with
        deflection ``alpha`` [rad], placed at ``start``, keeps ``r0`` from every wall."""
        r0 = self.limits.r0
        x, y, th, rad, al = (float(start.x), float(start.y), float(start.theta),
                             float(radius), float(alpha))
        lw = self.local
        if lw is not None:
            res = int(kernels.spiral_clear(x, y, th, rad, al, lw.a, lw.b, lw.px, lw.py,
                                           lw.cover, r0))
            if res != kernels.NOT_COVERED:
                return res == kernels.CLEAR
        w = self.world.walls
        res = int(kernels.spiral_clear(x, y, th, rad, al, w.a, w.b, 0.0, 0.0, math.inf, r0))
        if res == kernels.NOT_COVERED:
            raise InvariantError(f"spiral check at {start}: all the walls do not cover it")
        return res == kernels.CLEAR

    def fail(self, what: str) -> None:
        self.failures[what] = self.failures.get(what, 0) + 1


def _build(ctx: _Context, arc: ManeuverArc, fr: _Frame, sigma: int, alpha: float,
           psi: float, q: FloatArray, lam: float, t: float, delta: float,
           spine: Spine, forward: bool, mode: str) -> MergeCandidate | None:
    """The merge at deflection ``alpha`` if every piece passes its exact check."""
    if not _passes(ctx, arc, sigma, alpha, psi, q, lam):
        return None
    return _assemble(ctx, arc, fr, sigma, alpha, psi, q, lam, t, delta, spine, forward, mode)


def _passes(ctx: _Context, arc: ManeuverArc, sigma: int, alpha: float, psi: float,
            q: FloatArray, lam: float) -> bool:
    """:func:`_build`'s checks (tangent line, final spiral), failures counted: whether the
    merge at ``alpha`` exists. The departure turn only decides how it starts.

    The checks are exact (:func:`planner.kernels.merge_checks`): the line's ends and the
    line keep ``r0`` (``q`` lies on the clear sweep of a maneuvering arc from the free
    start, so in free space, and a line that keeps ``r0`` crosses no wall), and the final
    spiral's BR2 keeps ``r0``.
    """
    res = ctx.merge_checks(q, psi, lam, arc.radius, sigma * alpha)
    if res == kernels.LINE_BLOCKED:
        ctx.fail("tangent line")
        return False
    if res == kernels.SPIRAL_BLOCKED:
        ctx.fail("final spiral")
        return False
    return True


def _assemble(ctx: _Context, arc: ManeuverArc, fr: _Frame, sigma: int, alpha: float,
              psi: float, q: FloatArray, lam: float, t: float, delta: float,
              spine: Spine, forward: bool, mode: str,
              departure_clear: bool | None = None) -> MergeCandidate:
    """The merge at ``alpha`` whose checks :func:`_passes`: departure (step 6.5), segments.

    ``departure_clear``: the answer of the departure spiral's BR2 test when already known.
    """
    r = arc.radius
    final = CubicSpiral.from_radius(r, sigma * alpha)
    end_pieces = list(arc.prefix)
    lead: list[Segment] = []
    arcs = len(arc.prefix)
    backward = arc.backward_count
    has_departure = delta * r > _MIN_LENGTH
    if has_departure:
        arcs += 1
    pose = arc.start
    if has_departure and arc.direction > 0 and ctx.beta <= delta <= ALPHA_MAX:
        dep = CubicSpiral.from_radius(r, arc.mode * delta)
        if departure_clear is None:
            departure_clear = ctx.spiral_clear(arc.start, r, arc.mode * delta)
        if departure_clear:
            lead.append(SpiralSegment(arc.start, dep))
            pose = lead[-1].end(1)
            has_departure = False
    if has_departure:
        seg = arc.segment(delta)
        end_pieces.append(Piece(arc.direction, (seg,)))
        pose = seg.end(arc.direction)
        if arc.direction < 0:
            backward += 1
    s0 = lead[0].start if lead else pose
    if lam > _MIN_LENGTH:
        lead.append(Line(pose, lam))
        pose = lead[-1].end(1)
    lead.append(SpiralSegment(pose, final))
    s1 = lead[-1].end(1)
    # S1 = e0 + t u on the directed spine, with its heading.
    ex = float(fr.e0[0]) + t * float(fr.u[0])
    ey = float(fr.e0[1]) + t * float(fr.u[1])
    if (math.hypot(s1.x - ex, s1.y - ey) > _CHAIN_TOL
            or abs(wrap_angle(s1.theta - fr.phi)) > _CHAIN_TOL):
        raise InvariantError(
            f"merge construction ends at {s1} instead of {Pose(ex, ey, fr.phi)} "
            f"(spine {spine.index})"
        )
    return MergeCandidate(
        spine.index, forward, s0, float(t), tuple(end_pieces), tuple(lead), backward, arcs,
        float(alpha), mode,
    )


def _screen(ctx: _Context, arc: ManeuverArc, fr: _Frame, sigma: int, alphas: Sequence[float]
            ) -> dict[float, str]:
    """:func:`_screen_pairs` for the tries ``alphas`` of one (arc, final side) pair."""
    if not alphas:
        return {}
    one = _Orders(np.array([list(alphas)], dtype=float),
                  np.array([len(alphas)], dtype=np.int64))
    return _screen_pairs(ctx, _Pairs.of([(arc, sigma, fr)]), one, drop_dead=False).tries[0]


#: The screen's word for each merge-check code of :func:`planner.kernels.screen_merges`.
_SCREEN_WORDS = {kernels.PASS: "", kernels.LINE_BLOCKED: "tangent line",
                 kernels.SPIRAL_BLOCKED: "final spiral"}
_SCREEN_CODES = {word: code for code, word in _SCREEN_WORDS.items()}


@dataclass(frozen=True)
class _Orders:
    """The tries of the first descents of a level's triples (:func:`_first_orders`): row
    ``i``'s are ``tries[i, :counts[i]]``, descending (none: nothing to try)."""

    tries: FloatArray
    counts: NDArray[np.int64]

    def of(self, i: int) -> list[float] | None:
        """Row ``i``'s tries, or None."""
        c = int(self.counts[i])
        return self.tries[i, :c].tolist() if c else None

    def rows(self) -> NDArray[np.intp]:
        """The rows with something to try."""
        return np.flatnonzero(self.counts)


class _Screen:
    """What :func:`_screen_pairs` decided.

    Attributes
    ----------
    live
        The pairs left to search (ascending): a try, and not every try failed.
    dead
        Pairs every try of which fails (left out of ``live`` with ``drop_dead``).
    dead_line, dead_spiral
        Their tries that fail on the tangent line, and on the final spiral.
    codes
        The code of every try, laid out as the orders' tries (``UNDECIDED`` where the
        screen did not decide; None when it did not run).
    """

    def __init__(self, live: NDArray[np.intp], orders: _Orders,
                 codes: NDArray[np.int64] | None = None,
                 dead: NDArray[np.intp] | None = None,
                 dead_line: NDArray[np.int64] | None = None,
                 dead_spiral: NDArray[np.int64] | None = None) -> None:
        none = np.zeros(0, dtype=np.int64)
        self.live, self.codes, self._orders = live, codes, orders
        self.dead = dead if dead is not None else none.astype(np.intp)
        self.dead_line = dead_line if dead_line is not None else none
        self.dead_spiral = dead_spiral if dead_spiral is not None else none
        self._tries: dict[int, dict[float, str]] | None = None

    @property
    def tries(self) -> dict[int, dict[float, str]]:
        """Live pair -> decided try -> the check it fails, or ``""`` for a try that passes
        them all (made on first use: the batched selection reads the codes instead)."""
        if self._tries is None:
            tries: dict[int, dict[float, str]] = {i: {} for i in self.live.tolist()}
            if self.codes is not None:
                o = self._orders
                for i in self.live.tolist():
                    row = tries[i]
                    for a, code in zip(o.tries[i, :o.counts[i]].tolist(),
                                       self.codes[i, :o.counts[i]].tolist(), strict=True):
                        if code != kernels.UNDECIDED:
                            row[a] = _SCREEN_WORDS[code]
            self._tries = tries
        return self._tries


def _screen_pairs(ctx: _Context, ps: _Pairs, orders: _Orders, drop_dead: bool = True
                  ) -> _Screen:
    """The exact checks of :func:`_passes` for the tries of every pair at once, on the
    local walls. Tries the local walls do not cover (and infeasible ones) are left out,
    for :func:`_passes` to decide on the world's walls."""
    listed = orders.rows()
    local = ctx.local
    if not listed.size or local is None:
        return _Screen(listed, orders)
    with kernels.LAUNCH_LOCK:
        codes, n_line, n_spiral = kernels.screen_merges(
            ps.r, ps.cx, ps.cy, ps.mode, ps.dirn, ps.theta, ps.extent, ps.sigma, ps.t_lo,
            ps.phi, ps.e0, ps.u, ps.n, ps.length, orders.tries, orders.counts, local.a,
            local.b, local.px, local.py, local.cover, ctx.limits.r0, _MIN_LENGTH)
    if not drop_dead:
        return _Screen(listed, orders, codes)
    dead = (orders.counts > 0) & (n_line + n_spiral == orders.counts)
    gone = np.flatnonzero(dead)
    return _Screen(np.flatnonzero((orders.counts > 0) & ~dead), orders, codes, gone,
                   n_line[gone], n_spiral[gone])


def _spiral_departure(g: _Geometry, beta_: float) -> NDArray[np.bool_]:
    """Where the departure turn can become the smooth part's first spiral (step 6.5)."""
    return np.asarray((g.delta >= beta_) & (g.delta <= ALPHA_MAX))


def _descending(arc: ManeuverArc, fr: _Frame, sigma: int, grid: FloatArray,
                mask_of: Callable[[_Geometry], NDArray[np.bool_]], t_lo: float, t_hi: float,
                extra: Sequence[float]) -> list[float]:
    """Alphas to try, largest first: the exact top of the feasible set, the feasible grid
    points below it (spread over the range when there are many) and ``extra`` ones.

    ``mask_of`` maps a :class:`_Geometry` to the boolean feasibility of its alphas.
    """
    def feasible(alphas: FloatArray) -> NDArray[np.bool_]:
        g = _geometry(arc, fr, sigma, alphas, t_lo, t_hi)
        return np.asarray(g.ok & mask_of(g))

    ok = feasible(grid)
    order: list[float] = []
    if ok.any():
        first = int(np.argmax(ok))
        lo_ok = float(grid[first])
        if first > 0:
            # The boundary of the range between the last infeasible and the first feasible
            # grid point (geometry only), by a search that splits the bracket into
            # _SPLIT_K parts per round, as the compiled descents do.
            hi_bad = float(grid[first - 1])
            while hi_bad - lo_ok > _ALPHA_TOL:
                sub = np.linspace(hi_bad, lo_ok, _SPLIT_K + 1)[1:-1]
                k_ok = feasible(sub)
                if k_ok.any():
                    j = int(np.argmax(k_ok))
                    lo_ok = float(sub[j])
                    if j > 0:
                        hi_bad = float(sub[j - 1])
                else:
                    hi_bad = float(sub[-1])
        order.append(lo_ok)
        order.extend(float(a) for a in grid[ok] if a < lo_ok)
    if extra:
        good = feasible(np.array(extra, dtype=float))
        order.extend(a for a, k in zip(extra, good, strict=True) if k)
    order = sorted(set(order), reverse=True)
    if len(order) > _MAX_TRIES:
        # The first few (closest to the projection), then spread evenly over the range.
        idx = np.unique(
            np.concatenate([np.arange(4), np.linspace(4, len(order) - 1, _MAX_TRIES - 4)])
        ).astype(int)
        order = [order[k] for k in idx]
    return order


def _nonstop(c: MergeCandidate, arc: ManeuverArc) -> bool:
    """Whether the smooth part starts where the last maneuvering arc starts (no stop at q)."""
    return len(c.end_pieces) == len(arc.prefix)


def _first_passing(
    order: Sequence[float],
    attempt: Callable[[float], _T | None],
    accept: Callable[[_T | None], bool],
) -> _T | None:
    """The construction at the largest alpha of ``order`` that ``accept`` takes.

    ``order`` descends and may skip alphas (see :func:`_descending`); between the first
    accepted alpha and the rejected one tried just before it the boundary is found by
    bisection to :data:`_PASS_TOL`, so that the result is (close to) the largest passing
    alpha even where the tries are spread out.
    """
    rejected: float | None = None
    for a in order:
        cand = attempt(a)
        if not accept(cand):
            rejected = a
            continue
        if rejected is not None:
            lo, hi = a, rejected
            while hi - lo > _PASS_TOL:
                mid = 0.5 * (lo + hi)
                trial = attempt(mid)
                if accept(trial):
                    lo, cand = mid, trial
                else:
                    hi = mid
        return cand
    return None


@lru_cache(maxsize=16)
def _alpha_grid(beta_: float) -> FloatArray:
    """The grid of merging deflections of every range, descending to ``beta`` [rad]
    (one read-only array per ``beta``)."""
    grid = np.append(np.arange(ALPHA_CAP, beta_, -_ALPHA_STEP), beta_)
    grid.setflags(write=False)
    return grid


@dataclass(frozen=True)
class _Pairs:
    """(arc, final side, directed spine) triples of one level, as arrays.

    Row ``i`` is the arc ``arcs[arc_i[i]]`` with final side ``sigma[i]`` against the
    directed spine whose frame fills the frame arrays' row ``i``.
    """

    arcs: tuple[ManeuverArc, ...]
    arc_i: NDArray[np.intp]
    r: FloatArray
    cx: FloatArray
    cy: FloatArray
    mode: FloatArray
    dirn: FloatArray
    theta: FloatArray
    extent: FloatArray
    sigma: FloatArray
    t_lo: FloatArray
    phi: FloatArray
    e0: FloatArray
    u: FloatArray
    n: FloatArray
    length: FloatArray

    def __len__(self) -> int:
        return int(self.arc_i.shape[0])

    def arc(self, i: int) -> ManeuverArc:
        """The arc of row ``i``."""
        return self.arcs[int(self.arc_i[i])]

    @classmethod
    def build(cls, arcs: Sequence[ManeuverArc], arc_i: NDArray[np.intp], sigma: FloatArray,
              tg: _Targets) -> _Pairs:
        """The triples of ``arcs[arc_i[i]]``, final side ``sigma[i]`` and row ``i`` of
        ``tg``."""
        cen = np.array([a.centre for a in arcs], dtype=float).reshape(-1, 2)[arc_i]
        r = np.array([a.radius for a in arcs], dtype=float)[arc_i]
        rel = cen - tg.e0
        t_c = rel[:, 0] * tg.u[:, 0] + rel[:, 1] * tg.u[:, 1]
        return cls(
            tuple(arcs), arc_i, r, np.ascontiguousarray(cen[:, 0]),
            np.ascontiguousarray(cen[:, 1]),
            np.array([a.mode for a in arcs], dtype=float)[arc_i],
            np.array([a.direction for a in arcs], dtype=float)[arc_i],
            np.array([a.start.theta for a in arcs], dtype=float)[arc_i],
            np.array([a.extent for a in arcs], dtype=float)[arc_i],
            np.asarray(sigma, dtype=float), np.maximum(0.0, t_c - r), tg.phi, tg.e0, tg.u,
            tg.n, tg.length,
        )

    @classmethod
    def of(cls, pairs: Sequence[tuple[ManeuverArc, int, _Frame]]) -> _Pairs:
        """The arrays of explicit ``(arc, sigma, frame)`` triples."""
        return cls.build([a for a, _, _ in pairs], np.arange(len(pairs), dtype=np.intp),
                         np.array([s for _, s, _ in pairs], dtype=float),
                         _Targets.of([f for _, _, f in pairs]))


def _triple_of(ps: _Pairs, tg: _Targets, owner: NDArray[np.intp], i: int
               ) -> tuple[ManeuverArc, int, _Frame]:
    """Row ``i`` of ``ps`` as ``(arc, final side, frame)``, its target ``owner[i]``."""
    return ps.arc(i), int(ps.sigma[i]), tg.frame(int(owner[i]))


def _level_pairs(arcs: Sequence[ManeuverArc], tg: _Targets, pending: NDArray[np.intp]
                 ) -> tuple[_Pairs, NDArray[np.intp]]:
    """The triples of one level for the targets ``pending`` (rows of ``tg``) and the target
    of each: for each target, each arc, the final sides of :func:`_sides` (``+1`` first),
    in that order (:func:`planner.kernels.level_triples`)."""
    n_arcs = len(arcs)
    cen = np.array([a.centre for a in arcs], dtype=float).reshape(n_arcs, 2)
    (owner, arc_i, sigma, r, cx, cy, mode, dirn, theta, extent, t_lo, phi, e0, u, n,
     length) = kernels.level_triples(
        np.ascontiguousarray(cen[:, 0]), np.ascontiguousarray(cen[:, 1]),
        np.array([a.radius for a in arcs], dtype=float),
        np.array([a.mode for a in arcs], dtype=float),
        np.array([a.direction for a in arcs], dtype=float),
        np.array([a.start.theta for a in arcs], dtype=float),
        np.array([a.extent for a in arcs], dtype=float), tg.e0, tg.phi, tg.u, tg.n,
        tg.length, pending)
    return _Pairs(tuple(arcs), arc_i, r, cx, cy, mode, dirn, theta, extent, sigma, t_lo,
                  phi, e0, u, n, length), owner


def _first_orders(ps: _Pairs, beta_: float) -> _Orders:
    """:func:`_descending` (feasibility only, no mask) for every pair of ``ps`` at once."""
    n = len(ps)
    if n == 0 or beta_ > ALPHA_CAP:
        return _Orders(np.zeros((n, _MAX_TRIES)), np.zeros(n, dtype=np.int64))
    with kernels.LAUNCH_LOCK:
        tries, counts = kernels.first_orders(
            ps.r, ps.cx, ps.cy, ps.mode, ps.dirn, ps.theta, ps.extent, ps.sigma, ps.t_lo,
            ps.phi, ps.e0, ps.u, ps.n, ps.length, _alpha_grid(beta_), beta_, ALPHA_CAP,
            _BOUND_SLACK, _ALPHA_TOL, _SPLIT_K, _MAX_TRIES)
    return _Orders(tries, counts)


def _range_candidate(ctx: _Context, arc: ManeuverArc, fr: _Frame, sigma: int,
                     spine: Spine, forward: bool, *, first_order: Sequence[float] | None = None,
                     blocked: dict[float, str] | None = None) -> MergeCandidate | None:
    """The largest-deflection construction of one limited solution range that passes.

    ``first_order`` (the tries of the first descent, from :func:`_first_orders`) and
    ``blocked`` (tries known to fail, from :func:`_screen_pairs`) skip work already done
    for all pairs of a level at once.
    """
    r = arc.radius
    c = arc.centre
    z_c = float((c - fr.e0) @ fr.n)
    t_c = float((c - fr.e0) @ fr.u)
    t_lo = max(0.0, t_c - r)
    t_hi = fr.length
    if t_lo > t_hi or ctx.beta > ALPHA_CAP:
        return None
    extra = []
    # alpha with q = start of the arc (no departure turn; step 6.3's p = q).
    a0 = float(np.mod(-sigma * (arc.start.theta - fr.phi), TWO_PI))
    if ctx.beta <= a0 <= ALPHA_CAP:
        extra.append(a0)
    mode = _mode_name(z_c, r, arc.mode)
    if blocked is None:
        blocked = {}

    def screen(order: Sequence[float]) -> list[float]:
        blocked.update(_screen(ctx, arc, fr, sigma, [a for a in order if a not in blocked]))
        return list(order)

    gargs = (float(r), float(c[0]), float(c[1]), float(arc.mode), float(arc.direction),
             float(arc.start.theta), float(arc.extent), float(sigma), float(t_lo),
             float(fr.phi), float(fr.e0[0]), float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]),
             float(fr.n[0]), float(fr.n[1]), float(t_hi))

    def geo(a: float) -> tuple[float, float, float, float, float, float, bool]:
        # _geometry of one alpha, without the arrays.
        return kernels.merge_point(*gargs, a)

    def attempt(a: float) -> MergeCandidate | None:
        why = blocked.get(a)
        if why:
            ctx.fail(why)
            return None
        psi, qx, qy, lam, t, delta, ok = geo(a)
        if not ok:
            return None
        return _build(ctx, arc, fr, sigma, a, psi, np.array([qx, qy]), lam, t, delta, spine,
                      forward, mode)

    def made(a: float, departure_clear: bool | None = None) -> MergeCandidate:
        psi, qx, qy, lam, t, delta, _ = geo(a)
        return _assemble(ctx, arc, fr, sigma, a, psi, np.array([qx, qy]), lam, t, delta,
                         spine, forward, mode, departure_clear)

    def anything(g: _Geometry) -> NDArray[np.bool_]:
        return np.ones(g.alpha.shape, dtype=bool)

    def passes(c: MergeCandidate | None) -> bool:
        return c is not None

    if first_order is None:
        first_order = screen(_descending(arc, fr, sigma, _alpha_grid(ctx.beta), anything,
                                         t_lo, t_hi, extra))
    if ctx.fast:
        # The deflections alone decide (kernels.range_search: the first descent, then
        # step 6.4 where the merge would stop at q); only the chosen merge is assembled.
        codes = np.array([_SCREEN_CODES.get(blocked.get(a, "?"), kernels.UNDECIDED)
                          for a in first_order], dtype=np.int64)
        lw, walls = ctx.local, ctx.world.walls
        if lw is None:
            raise ValueError("the fast search needs the local walls")
        k_top, k_better, n_line, n_spiral, status = kernels.range_search(
            *gargs, float(arc.start.x), float(arc.start.y),
            np.array(first_order, dtype=float), codes, lw.a, lw.b, lw.px, lw.py, lw.cover,
            walls.a, walls.b, ctx.limits.r0, _MIN_LENGTH, ctx.beta, ALPHA_MAX,
            _alpha_grid(ctx.beta), _ALPHA_TOL, _SPLIT_K, _MAX_TRIES, _PASS_TOL)
        if status == kernels.UNANSWERED:
            raise InvariantError(f"merge checks from {arc.start}: all the walls do not "
                                 "cover a construction")
        for what, count in (("tangent line", n_line), ("final spiral", n_spiral)):
            if count:
                ctx.failures[what] = ctx.failures.get(what, 0) + count
        if math.isnan(k_top):
            return None
        if not math.isnan(k_better):
            return made(k_better, departure_clear=True)
        return made(k_top)
    stopping = _first_passing(first_order, attempt, passes)
    if stopping is None or arc.direction < 0 or _nonstop(stopping, arc):
        return stopping
    # Step 6.4: the robot would stop at q. Look along the range for the largest alpha whose
    # departure turn the smooth part can start with.

    def spiral_ok(g: _Geometry) -> NDArray[np.bool_]:
        return np.asarray(_spiral_departure(g, ctx.beta) & (g.alpha < stopping.merge_deflection))

    def smooth_start(c: MergeCandidate | None) -> bool:
        return c is not None and _nonstop(c, arc)

    order = screen(_descending(arc, fr, sigma, _alpha_grid(ctx.beta), spiral_ok, t_lo, t_hi,
                               ()))
    better = _first_passing(order, attempt, smooth_start)
    return better if better is not None else stopping


class _Contexts(dict[int, _Context]):
    """Target -> its :class:`_Context`, made by ``make()`` on first access."""

    def __init__(self, make: Callable[[], _Context]) -> None:
        super().__init__()
        self._make = make

    def __missing__(self, j: int) -> _Context:
        ctx = self[j] = self._make()
        return ctx


def _sides(z_c: float, r: float) -> tuple[int, ...]:
    if z_c >= r:
        return (1,)
    if z_c <= -r:
        return (-1,)
    return (1, -1)


def _selection_key(c: MergeCandidate) -> tuple[int, int, float, float]:
    return (c.backward_arcs, c.arcs, c.length, -c.merge_deflection)


def _valid(c: MergeCandidate, world: World, limits: Limits) -> bool:
    return not validate(c.path(), world, limits, require_smooth_middle=True)


#: Slack of the lower bounds of :func:`_key_bounds`: [m] on lengths, [rad] on angles. Far
#: above the rounding of the constructions (their chains close to :data:`_CHAIN_TOL`).
_BOUND_SLACK = 1e-6


def _key_bounds(ps: _Pairs, rows: Sequence[int], orders: _Orders, beta_: float
                ) -> dict[int, tuple[int, int, float, float]]:
    """Lower bounds of the :func:`_selection_key` of each triple's candidate, per row.

    The candidate of a triple (if any) has its ``alpha`` in ``[beta, top]``, ``top`` the
    first try of its first descent (every later try, bisection point and step-6.4 try lies
    below it). Over that interval the departure deflection ``delta`` moves linearly (mod
    2 pi) with slope ``-sigma * direction * mode``, which gives its smallest value; a
    departure that cannot vanish adds an arc (and a backward arc for a backward arc).
    Lengths: the prefix, then either the straight distance from the arc's start to the
    reachable part of the spine plus ``g(beta)`` (the final spiral is longer than its
    chord by ``g(alpha) = l(alpha) - d(alpha)``, increasing in ``alpha`` below 180 deg), or
    ``r delta_min`` (a departure arc, or the spiral replacing it, which is longer) plus the
    final spiral's length at ``beta`` (also increasing in ``alpha``). ``-alpha`` is bounded
    by ``-top``. All bounds carry :data:`_BOUND_SLACK`.
    """
    out: dict[int, tuple[int, int, float, float]] = {}
    if not rows:
        return out
    idx = np.array(rows, dtype=np.intp)
    top = np.where(orders.counts[idx] > 0, orders.tries[idx, 0], beta_)
    r = ps.r[idx]
    sigma, mode, dirn = ps.sigma[idx], ps.mode[idx], ps.dirn[idx]
    psi = ps.phi[idx] - sigma * beta_
    d_beta = np.mod((psi - ps.theta[idx]) * dirn * mode, TWO_PI)
    d_beta = np.where(d_beta > TWO_PI - 1e-9, 0.0, d_beta)
    span = np.maximum(top - beta_, 0.0)
    rising = -sigma * dirn * mode > 0.0
    d_min = np.where(rising, np.where(d_beta + span >= TWO_PI - _BOUND_SLACK, 0.0, d_beta),
                     np.maximum(d_beta - span, 0.0))
    d_min = np.maximum(d_min - _BOUND_SLACK, 0.0)
    departs = d_min * r > _MIN_LENGTH
    # Distance from the arc's start to the part of the spine S1 can lie on.
    arcs = ps.arcs
    of_arc = ps.arc_i[idx]
    starts = np.array([[a.start.x, a.start.y] for a in arcs], dtype=float).reshape(-1, 2)
    starts = starts[of_arc]
    e0, u = ps.e0[idx], ps.u[idx]
    a = e0 + ps.t_lo[idx, None] * u
    b = e0 + ps.length[idx, None] * u
    dist = point_segment_distance(starts, a, b)
    s_b = math.sin(0.5 * beta_)
    d_b = _d_of(beta_)
    final = 2.0 * r * s_b / d_b
    excess = 2.0 * r * s_b * (1.0 / d_b - 1.0)
    rest = np.maximum(dist + excess, r * d_min + final)
    back = np.array([a.backward_count for a in arcs], dtype=np.int64)[of_arc]
    n_arcs = np.array([len(a.prefix) for a in arcs], dtype=np.int64)[of_arc]
    prefix = np.array([_pieces_length(a.prefix) for a in arcs], dtype=float)[of_arc]
    dep_back = departs & (ps.dirn[idx] < 0)
    keys = zip(rows, (back + dep_back).tolist(), (n_arcs + departs).tolist(),
               (prefix + rest - _BOUND_SLACK).tolist(), (-top - _BOUND_SLACK).tolist(),
               strict=True)
    return {i: (b_k, a_k, length, neg) for i, b_k, a_k, length, neg in keys}


@lru_cache(maxsize=16)
def _d_of(beta_: float) -> float:
    """``D(beta)`` (:func:`planner.spiral.D`), once per ``beta``."""
    return float(D(beta_))


def _triple_candidate(ctx: _Context, triple: Callable[[int], tuple[ManeuverArc, int, _Frame]],
                      target: tuple[Spine, bool], orders: _Orders,
                      blocked: dict[int, dict[float, str]], i: int) -> MergeCandidate | None:
    """:func:`_range_candidate` of triple ``i`` with its first descent and screen."""
    arc, sigma, fr = triple(i)
    return _range_candidate(ctx, arc, fr, sigma, target[0], target[1],
                            first_order=orders.of(i), blocked=blocked[i])


def _first_valid(rows: Sequence[int], bounds: dict[int, tuple[int, int, float, float]],
                 compute: Callable[[int], MergeCandidate | None], world: World,
                 limits: Limits, ctx: _Context, check: bool = True) -> MergeCandidate | None:
    """The first validated candidate in step-10 order, building only what can come first.

    The same choice as building every triple's candidate, sorting them by
    ``(_selection_key, row)`` (the stable sort of the plain search) and validating in
    that order: triples are built in the order of their bounds, and a built candidate is
    validated as soon as no unbuilt triple can precede it. A validation failure is counted
    as in the plain search; when nothing passes every triple has been built. Without
    ``check`` the first built candidate in that order is taken unvalidated.
    """
    todo = sorted(rows, key=lambda i: (bounds[i], i))
    built: list[tuple[tuple[int, int, float, float], int, MergeCandidate]] = []
    k = 0
    while True:
        nxt = (bounds[todo[k]], todo[k]) if k < len(todo) else None
        while built:
            first = min(range(len(built)), key=lambda m: (built[m][0], built[m][1]))
            key, i, made = built[first]
            if nxt is not None and not (key, i) < nxt:
                break
            del built[first]
            if not check or _valid(made, world, limits):
                return made
            ctx.fail("validator")
        if nxt is None:
            return None
        cand = compute(todo[k])
        if cand is not None:
            built.append((_selection_key(cand), todo[k], cand))
        k += 1


def merge_candidates(
    p: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    maneuvers: Maneuvers | None = None,
    first_only: bool = False,
) -> tuple[MergeCandidate, ...] | NoCandidate:
    """Every validated candidate of the first level that has one, in the step-10 order.

    Parameters are those of :func:`merge`; with ``first_only`` the validation stops at the
    first candidate that passes (what :func:`merge` returns).
    """
    return _merge_candidates(p, spine, forward, world, limits, max_maneuvers=max_maneuvers,
                             maneuvers=maneuvers, first_only=first_only, fast=True)


def _merge_candidates(
    p: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int,
    maneuvers: Maneuvers | None,
    first_only: bool,
    fast: bool,
) -> tuple[MergeCandidate, ...] | NoCandidate:
    """:func:`merge_candidates`; ``fast=False`` is the plain reference search (one pair at a
    time, every check through the world's queries) that the tests compare with."""
    return _merge_many(p, [(spine, forward)], world, limits, max_maneuvers=max_maneuvers,
                       maneuvers=maneuvers, first_only=first_only, fast=fast)[0]


def _merge_many(
    p: Pose,
    targets: Sequence[tuple[Spine, bool]],
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int,
    maneuvers: Maneuvers | None,
    first_only: bool,
    fast: bool,
    frames: _Targets | None = None,
    check: bool = True,
) -> list[tuple[MergeCandidate, ...] | NoCandidate]:
    """:func:`merge_candidates` for many directed spines, one result per target.

    Each target is searched exactly as on its own (its own level loop, its own failure
    counts); with ``fast`` the first descents and the screens of a level are computed for
    all targets still searching at once. ``frames``: the targets' frames, row by row
    (from :meth:`SpineIndex.frames`; computed when not given). ``check=False`` (with
    ``first_only`` and ``fast``) leaves the constructed candidates unvalidated: see
    :func:`end_portions`.
    """
    run = _MergeRun(p, targets, world, limits, max_maneuvers=max_maneuvers,
                    maneuvers=maneuvers, first_only=first_only, fast=fast, frames=frames,
                    check=check)
    while run.step():
        pass
    return run.outcomes()


class _MergeRun:
    """:func:`_merge_many` one level at a time (:meth:`step`). Arguments as
    :func:`_merge_many`."""

    def __init__(self, p: Pose, targets: Sequence[tuple[Spine, bool]], world: World,
                 limits: Limits, *, max_maneuvers: int, maneuvers: Maneuvers | None,
                 first_only: bool, fast: bool, frames: _Targets | None = None,
                 check: bool = True) -> None:
        if max_maneuvers < 0:
            raise ValueError(f"max_maneuvers must be >= 0, got {max_maneuvers!r}")
        man = maneuvers if maneuvers is not None else Maneuvers(p, world, limits)
        if man.p != p:
            raise ValueError("maneuvers were built for another configuration")
        self.p, self.targets, self.world, self.limits = p, targets, world, limits
        self.max_maneuvers, self.man = max_maneuvers, man
        self.first_only, self.fast, self.check = first_only, fast, check
        #: The next level to search.
        self.level = 0
        # A target's candidates; an entry (assembled on use) from the batched selection.
        self.results: list[tuple[MergeCandidate, ...] | Entry[MergeCandidate] | NoCandidate
                           | None] = [None] * len(targets)
        # Per target, the compiled tries that failed on the line or on the spiral.
        self._line_fails = np.zeros(len(targets), dtype=np.int64)
        self._spiral_fails = np.zeros(len(targets), dtype=np.int64)
        # One context per target, made when the target first needs one (most never do).
        self.ctxs = _Contexts(partial(_Context, world, limits, man.beta,
                                      man.local if fast else None, fast))
        if not man.start_free:
            free = NoCandidate(EndReason.START_NOT_FREE, f"{p} is not at clearance >= r0")
            self.results = [free] * len(targets)
            self.level = max_maneuvers + 1
            self.tg = _Targets.of([])
            return
        tg = frames if frames is not None else _Targets.of(
            [_frame(spine, forward) for spine, forward in targets])
        if len(tg) != len(targets):
            raise ValueError(f"{len(tg)} frames for {len(targets)} targets")
        self.tg = tg
        for j in np.flatnonzero(tg.length <= 0.0).tolist():
            self.results[j] = NoCandidate(EndReason.SPINE_TOO_SHORT,
                                          f"spine {targets[j][0].index} has no length")
        for j in tg.on_line(p).tolist():
            spine, forward = targets[j]
            if self.results[j] is None:
                on = _on_spine(p, spine, forward, tg.frame(j))
                if on is not None and _valid(on, world, limits):
                    self.results[j] = (on,)

    def pending(self) -> list[int]:
        """The targets the next level would search (none when no level is left)."""
        if self.level > self.max_maneuvers or not self.man.level(self.level):
            return []
        return [j for j, res in enumerate(self.results) if res is None]

    def step(self) -> bool:
        """Search the next level for the pending targets; whether a level was searched."""
        pending = self.pending()
        if not pending:
            self.level = self.max_maneuvers + 1
            return False
        arcs = self.man.level(self.level)
        self.level += 1
        self._search_level(arcs, pending)
        return True

    def _search_level(self, arcs: Sequence[ManeuverArc], pending: list[int]) -> None:
        targets, ctxs, results = self.targets, self.ctxs, self.results
        world, limits, man, check = self.world, self.limits, self.man, self.check
        tg = self.tg
        ps, owner_a = _level_pairs(arcs, tg, np.array(pending, dtype=np.intp))
        triple = partial(_triple_of, ps, tg, owner_a)
        fast = self.fast and len(ps) > 0
        if fast:
            # The first descent of every triple and its screen, all at once; the screen
            # depends only on the shared local walls, not on the target.
            orders = _first_orders(ps, man.beta)
            screen = _screen_pairs(ctxs[0], ps, orders)
            # A triple every try of which fails gives nothing: count its failures now.
            self._count_fails(owner_a[screen.dead], screen.dead_line, screen.dead_spiral)
            if self.first_only and not check:
                self._first_of_all(ps, orders, screen, owner_a, triple)
                return
        found: dict[int, list[MergeCandidate]] = {j: [] for j in pending}
        owner = owner_a.tolist()
        if fast:
            blocked = screen.tries
            tried = list(blocked)
            if self.first_only:
                bounds = _key_bounds(ps, tried, orders, man.beta)
                rows_of: dict[int, list[int]] = {}
                for i in tried:
                    rows_of.setdefault(owner[i], []).append(i)
                for j, rows in rows_of.items():
                    compute = partial(_triple_candidate, ctxs[j], triple, targets[j], orders,
                                      blocked)
                    best = _first_valid(rows, bounds, compute, world, limits, ctxs[j],
                                        check)
                    if best is not None:
                        results[j] = (best,)
                return
            for i in tried:
                arc, sigma, fr = triple(i)
                j = owner[i]
                spine, forward = targets[j]
                cand = _range_candidate(ctxs[j], arc, fr, sigma, spine, forward,
                                        first_order=orders.of(i), blocked=blocked[i])
                if cand is not None:
                    found[j].append(cand)
        else:
            for i, j in enumerate(owner):
                arc, sigma, fr = triple(i)
                spine, forward = targets[j]
                cand = _range_candidate(ctxs[j], arc, fr, sigma, spine, forward)
                if cand is not None:
                    found[j].append(cand)
        for j in pending:
            good: list[MergeCandidate] = []
            for cand in sorted(found[j], key=_selection_key):
                if _valid(cand, world, limits):
                    good.append(cand)
                    if self.first_only:
                        break
                else:
                    ctxs[j].fail("validator")
            if good:
                results[j] = tuple(good)

    def _first_of_all(self, ps: _Pairs, orders: _Orders, screen: _Screen,
                      owner_a: NDArray[np.intp],
                      triple: Callable[[int], tuple[ManeuverArc, int, _Frame]]) -> None:
        """Step 10 for every target of a level with candidates left unvalidated (``check``
        off): the deflections of every live triple at once (:func:`planner.kernels.
        range_searches`), their selection keys from the construction's lengths, and for
        each target the first only is assembled. Where two keys are too close for the
        compiled lengths to order them, the target takes the lazy selection of
        :func:`_first_valid` over the assembled candidates instead."""
        rows = screen.live
        if not rows.size or screen.codes is None:
            return
        ctx0 = self.ctxs[0]
        lw, walls, man = ctx0.local, self.world.walls, self.man
        if lw is None:
            raise ValueError("the fast search needs the local walls")
        arcs = ps.arcs
        sx = np.array([a.start.x for a in arcs], dtype=float)[ps.arc_i]
        sy = np.array([a.start.y for a in arcs], dtype=float)[ps.arc_i]
        with kernels.LAUNCH_LOCK:
            alpha, kind, rest, at, n_line, n_spiral, status = kernels.range_searches(
                ps.r, ps.cx, ps.cy, ps.mode, ps.dirn, ps.theta, ps.extent, ps.sigma,
                ps.t_lo, ps.phi, ps.e0, ps.u, ps.n, ps.length, sx, sy, rows, orders.tries,
                orders.counts, screen.codes, lw.a, lw.b, lw.px, lw.py, lw.cover, walls.a,
                walls.b, self.limits.r0, _MIN_LENGTH, man.beta, ALPHA_MAX,
                _alpha_grid(man.beta), _ALPHA_TOL, _SPLIT_K, _MAX_TRIES, _PASS_TOL)
        if status == kernels.UNANSWERED:
            raise InvariantError(f"merge checks from {self.p}: all the walls do not cover a "
                                 "construction")
        owners = owner_a[rows]
        self._count_fails(owners, n_line, n_spiral)
        # The keys of the rows with a candidate only (few).
        got = np.flatnonzero(~np.isnan(alpha))
        if not got.size:
            return
        rows, owners = rows[got], owners[got]
        alpha, kind, rest, at = alpha[got], kind[got], rest[got], at[got]
        arc_of = ps.arc_i[rows]
        departs = kind == kernels.DEPARTURE_ARC
        back = (np.array([a.backward_count for a in arcs], dtype=np.int64)[arc_of]
                + (departs & (ps.dirn[rows] < 0)))
        # A departure turn counts as an arc whether it stays one or becomes a spiral.
        turns = kind != kernels.NO_DEPARTURE
        n_arcs = np.array([len(a.prefix) for a in arcs], dtype=np.int64)[arc_of] + turns
        total = np.array([_pieces_length(a.prefix) for a in arcs], dtype=float)[arc_of] + rest
        keys = list(zip(back.tolist(), n_arcs.tolist(), total.tolist(), (-alpha).tolist(),
                        rows.tolist(), strict=True))
        by_target: dict[int, list[int]] = {}
        for k, j in enumerate(owners.tolist()):
            by_target.setdefault(j, []).append(k)
        for j, ks in by_target.items():
            ks.sort(key=keys.__getitem__)
            best = ks[0]
            b_back, b_arcs, b_total, neg_alpha, b_row = keys[best]
            if len(ks) > 1:
                n_back, n_n, n_total = keys[ks[1]][:3]
                if n_back == b_back and n_n == b_arcs and abs(n_total - b_total) <= _KEY_TOL:
                    self._first_exact(j, [keys[k][4] for k in ks], ps, orders, screen,
                                      triple)
                    continue
            arc = arcs[int(arc_of[best])]
            dirs = tuple(p.direction for p in arc.prefix)
            if kind[best] == kernels.DEPARTURE_ARC:
                dirs = (*dirs, arc.direction)
            spine, forward = self.targets[j]
            key = (b_back, b_arcs, b_total)
            t_s1 = float(at[best])
            self.results[j] = Entry(
                spine.index, forward, t_s1, b_total, dirs, b_back, b_arcs, -neg_alpha,
                partial(self._made, j, b_row, -neg_alpha, int(kind[best]), triple, key, t_s1))

    def _first_exact(self, j: int, rows: list[int], ps: _Pairs, orders: _Orders,
                     screen: _Screen,
                     triple: Callable[[int], tuple[ManeuverArc, int, _Frame]]) -> None:
        """Target ``j``'s step 10 over its live triples ``rows`` by :func:`_first_valid`."""
        bounds = _key_bounds(ps, rows, orders, self.man.beta)
        compute = partial(_triple_candidate, self.ctxs[j], triple, self.targets[j], orders,
                          screen.tries)
        best = _first_valid(rows, bounds, compute, self.world, self.limits, self.ctxs[j],
                            self.check)
        if best is not None:
            self.results[j] = (best,)

    def _made(self, j: int, i: int, alpha: float, kind: int,
              triple: Callable[[int], tuple[ManeuverArc, int, _Frame]],
              key: tuple[int, int, float], t_s1: float) -> MergeCandidate:
        """Target ``j``'s candidate from triple ``i`` at ``alpha`` with departure ``kind``,
        checked against the key its compiled lengths gave and against their entry point
        ``t_s1``."""
        arc, sigma, fr = triple(i)
        spine, forward = self.targets[j]
        c = arc.centre
        r = arc.radius
        t_lo = max(0.0, float((c - fr.e0) @ fr.u) - r)
        psi, qx, qy, lam, t, delta, _ = kernels.merge_point(
            float(r), float(c[0]), float(c[1]), float(arc.mode), float(arc.direction),
            float(arc.start.theta), float(arc.extent), float(sigma), t_lo, float(fr.phi),
            float(fr.e0[0]), float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]),
            float(fr.n[0]), float(fr.n[1]), float(fr.length), alpha)
        clear = None if kind == kernels.NO_DEPARTURE else kind == kernels.DEPARTURE_SPIRAL
        mode = _mode_name(float((c - fr.e0) @ fr.n), r, arc.mode)
        cand = _assemble(self.ctxs[0], arc, fr, sigma, alpha, psi, np.array([qx, qy]), lam, t,
                         delta, spine, forward, mode, clear)
        got = _selection_key(cand)
        if (got[:2] != key[:2] or abs(got[2] - key[2]) > _KEY_CHECK
                or abs(cand.entry_t - t_s1) > _CHAIN_TOL):
            raise InvariantError(f"merge into spine {spine.index}: key {got} and entry "
                                 f"{cand.entry_t} built, {key} and {t_s1} computed")
        return cand

    def _count_fails(self, owners: NDArray[np.intp], n_line: NDArray[np.int64],
                     n_spiral: NDArray[np.int64]) -> None:
        """Add the failed line and spiral checks of triples to their targets'
        ``owners`` counts."""
        size = len(self.targets)
        if owners.size:
            self._line_fails += np.bincount(owners, n_line, size).astype(np.int64)
            self._spiral_fails += np.bincount(owners, n_spiral, size).astype(np.int64)

    def _failures(self, j: int) -> dict[str, int]:
        """Target ``j``'s failed checks by name (the compiled tries' first)."""
        out: dict[str, int] = {}
        if self._line_fails[j]:
            out["tangent line"] = int(self._line_fails[j])
        if self._spiral_fails[j]:
            out["final spiral"] = int(self._spiral_fails[j])
        ctx = self.ctxs.get(j)
        if ctx is not None:
            for what, c in ctx.failures.items():
                out[what] = out.get(what, 0) + c
        return out

    def outcomes(self) -> list[tuple[MergeCandidate, ...] | NoCandidate]:
        """Each target's candidates, or why it has none (the targets still pending are
        given their reasons as if the search had ended)."""
        out: list[tuple[MergeCandidate, ...] | NoCandidate] = []
        blocked_start = self.man.blocked() if self.man.start_free else False
        for j, res in enumerate(self.results):
            if res is None:
                res = _no_merge(self.p, self.targets[j], blocked_start, self._failures(j),
                                self.man.beta, self.max_maneuvers)
            elif isinstance(res, Entry):
                res = (res.candidate,)
            out.append(res)
        return out

    def found_rows(self) -> list[int]:
        """The targets with a candidate so far, ascending."""
        return [j for j, res in enumerate(self.results)
                if res is not None and not isinstance(res, NoCandidate)]

    def entry(self, j: int) -> Entry[MergeCandidate]:
        """Target ``j``'s chosen candidate as an entry (one of :meth:`found_rows`)."""
        res = self.results[j]
        if isinstance(res, Entry):
            return res
        if isinstance(res, tuple):
            return Entry.of(res[0])
        raise ValueError(f"target {j} has no candidate")


def _on_spine(p: Pose, spine: Spine, forward: bool, fr: _Frame) -> MergeCandidate | None:
    """The candidate of a configuration that already lies on the directed spine, or None.

    ``p`` on the spine's line within :data:`ON_SPINE_TOL` [m], with its heading within
    ``ON_SPINE_TOL`` [rad], before its last :data:`ON_SPINE_LEAD` [m]: no maneuver is
    needed, and Procedure Merge would find none (every merge turns by at least beta). The
    smooth piece then starts at ``S`` itself with a short line along the spine as its
    lead-in (mode ``"ON"``, deflection 0).
    """
    d = np.array([p.x, p.y]) - fr.e0
    t = float(d @ fr.u)
    if abs(float(d @ fr.n)) > ON_SPINE_TOL or abs(wrap_angle(p.theta - fr.phi)) > ON_SPINE_TOL:
        return None
    if not -ON_SPINE_TOL <= t <= fr.length - ON_SPINE_LEAD:
        return None
    return MergeCandidate(spine.index, forward, p, max(t, 0.0) + ON_SPINE_LEAD, (),
                          (Line(p, ON_SPINE_LEAD),), 0, 0, 0.0, "ON")


def _no_merge(p: Pose, target: tuple[Spine, bool], blocked: bool, failures: dict[str, int],
              beta_: float, max_maneuvers: int) -> NoCandidate:
    """Why the search of one directed spine found nothing (``blocked``: no maneuvering arc
    of ``p`` can move; ``failures``: the checks that failed, by name; ``beta_`` [rad])."""
    spine, forward = target
    name = f"spine {spine.index} ({'forward' if forward else 'backward'})"
    if blocked:
        return NoCandidate(EndReason.START_BLOCKED, f"no maneuvering arc of {p} can move")
    if failures and set(failures) <= {"tangent line", "final spiral"}:
        return NoCandidate(
            EndReason.SPINE_NOT_VISIBLE,
            f"{name}: every construction within {max_maneuvers} maneuvers is blocked "
            f"({failures})",
        )
    return NoCandidate(
        EndReason.NO_MERGE,
        f"{name}: no limited solution range within {max_maneuvers} maneuvers "
        f"(beta = {math.degrees(beta_):.1f} deg, failed checks: {failures or 'none'})",
    )


def merge(
    p: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    maneuvers: Maneuvers | None = None,
) -> MergeCandidate | NoCandidate:
    """Procedure Merge with the cubic-spiral final maneuver (VI.C, VI.E).

    Parameters
    ----------
    p
        The configuration to merge (``S``).
    spine, forward
        The directed spine ``e``.
    world, limits
        World and limits (``r0`` is the planning radius).
    max_maneuvers
        ``k``: the most cusps before the last maneuvering arc.
    maneuvers
        The maneuvering arcs of ``p``, to share between spines (built when ``None``).

    Returns
    -------
    MergeCandidate or NoCandidate
        The chosen candidate (step 10), validated; or why there is none.
    """
    res = merge_candidates(p, spine, forward, world, limits, max_maneuvers=max_maneuvers,
                           maneuvers=maneuvers, first_only=True)
    return res if isinstance(res, NoCandidate) else res[0]


def _invert_candidate(m: MergeCandidate, spine: Spine, forward: bool) -> DivergeCandidate:
    lead = Piece(1, m.lead_in, smooth=True)
    (out_piece,) = invert_pieces((lead,))
    end = invert_pieces(m.end_pieces)
    return DivergeCandidate(
        spine.index, forward, spine.length - m.entry_t, out_piece.segments,
        out_piece.end, end, m.backward_arcs, m.arcs, m.merge_deflection, m.mode,
    )


def diverge(
    g: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    maneuvers: Maneuvers | None = None,
) -> DivergeCandidate | NoCandidate:
    """Procedure Diverge (VI.D): merge ``g`` turned around into ``e`` reversed, then invert.

    ``maneuvers``, when given, must be built for ``g.flipped()``.
    """
    gi = g.flipped()
    res = merge(gi, spine, not forward, world, limits, max_maneuvers=max_maneuvers,
                maneuvers=maneuvers)
    return _diverge_of(res, spine, forward)


def _diverge_of(res: MergeCandidate | NoCandidate, spine: Spine, forward: bool
                ) -> DivergeCandidate | NoCandidate:
    """The diverge candidate of the inverted problem's merge result ``res``."""
    if isinstance(res, NoCandidate):
        reason = EndReason.NO_DIVERGE if res.reason is EndReason.NO_MERGE else res.reason
        return NoCandidate(reason, res.detail)
    # The merge was validated; the inversion is exact (the same trace driven the other
    # way), and the query validates the path it assembles from it again.
    return _invert_candidate(res, spine, forward)


# --- spatial index and End Portions -----------------------------------------------------


class SpineIndex:
    """A uniform grid of spine segments for "which spines come within ``radius``" queries.

    Parameters
    ----------
    spines
        The spines (their ``index`` fields are what :meth:`near` returns).
    cell
        Cell size [m]; default about twice the median spine length, at least 1 m.
    """

    def __init__(self, spines: Sequence[Spine], cell: float | None = None) -> None:
        self.spines = tuple(spines)
        n = len(self.spines)
        self._a = np.array([[s.a.x, s.a.y] for s in self.spines], dtype=float).reshape(n, 2)
        self._b = np.array([[s.b.x, s.b.y] for s in self.spines], dtype=float).reshape(n, 2)
        self._ids = np.array([s.index for s in self.spines], dtype=np.intp)
        if cell is None:
            lengths = np.hypot(*(self._b - self._a).T) if n else np.ones(1)
            cell = max(1.0, 2.0 * float(np.median(lengths)))
        if not cell > 0.0:
            raise ValueError(f"cell must be positive, got {cell!r}")
        self.cell = float(cell)
        self._frames: _Targets | None = None
        self._pos: dict[int, int] = {}
        self._bins: dict[tuple[int, int], list[int]] = {}
        for k in range(n):
            lo = np.floor(np.minimum(self._a[k], self._b[k]) / self.cell).astype(int)
            hi = np.floor(np.maximum(self._a[k], self._b[k]) / self.cell).astype(int)
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    self._bins.setdefault((i, j), []).append(k)

    def _all_frames(self) -> _Targets:
        # Row 2 i (2 i + 1) is spines[i] forward (backward); made once, on first use.
        if self._frames is None:
            self._pos = {int(k): i for i, k in enumerate(self._ids.tolist())}
            self._frames = _Targets.of([_frame(s, fwd) for s in self.spines
                                        for fwd in (True, False)])
        return self._frames

    def frames(self, keys: Sequence[tuple[int, bool]]) -> _Targets:
        """Frames of the directed spines ``(index, forward)``, row by row (every directed
        spine's frame is made once, on first use, and kept)."""
        every = self._all_frames()
        rows = np.array([2 * self._pos[k] + (0 if fwd else 1) for k, fwd in keys],
                        dtype=np.intp)
        return every.take(rows)

    def directed(self, rows: NDArray[np.intp], turned: bool = False) -> _DirectedSpines:
        """Both directed spines of each spine ``self.spines[rows[i]]`` (forward, then
        backward; each direction reversed with ``turned``) and their frames."""
        return _DirectedSpines(self, rows, turned)

    def near(self, point: Point, radius: float) -> list[int]:
        """Indices of the spines within ``radius`` [m] of ``point``, ascending."""
        return [int(k) for k in self._ids[self.near_rows(point, radius)].tolist()]

    def near_rows(self, point: Point, radius: float) -> NDArray[np.intp]:
        """:meth:`near` as positions in :attr:`spines` (in the order of :meth:`near`)."""
        if not radius >= 0.0:
            raise ValueError(f"radius must be >= 0, got {radius!r}")
        p = np.array([point.x, point.y])
        lo = np.floor((p - radius) / self.cell).astype(int)
        hi = np.floor((p + radius) / self.cell).astype(int)
        cand: set[int] = set()
        cells = (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1)
        if cells > len(self._bins):
            for ks in self._bins.values():
                cand.update(ks)
        else:
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    cand.update(self._bins.get((i, j), ()))
        if not cand:
            return np.zeros(0, dtype=np.intp)
        rows = np.array(sorted(cand), dtype=np.intp)
        d = point_segment_distance(p, self._a[rows], self._b[rows])
        kept = rows[d <= radius]
        return kept[np.argsort(self._ids[kept], kind="stable")]


class _DirectedSpines(Sequence[tuple[Spine, bool]]):
    """Row ``2 i`` (``2 i + 1``) is the spine ``index.spines[rows[i]]`` forward (backward),
    each direction reversed with ``turned``, as ``(spine, forward)``
    (:meth:`SpineIndex.directed`)."""

    def __init__(self, index: SpineIndex, rows: NDArray[np.intp], turned: bool) -> None:
        self._spines = index.spines
        self._rows = rows.tolist()
        self._turned = turned
        first = 1 if turned else 0
        self.frame_rows = np.stack([2 * rows + first, 2 * rows + 1 - first], axis=1).ravel()
        self._index = index

    def __len__(self) -> int:
        return 2 * len(self._rows)

    @overload
    def __getitem__(self, j: int) -> tuple[Spine, bool]: ...

    @overload
    def __getitem__(self, j: slice) -> list[tuple[Spine, bool]]: ...

    def __getitem__(self, j: int | slice) -> tuple[Spine, bool] | list[tuple[Spine, bool]]:
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(len(self)))]
        size = 2 * len(self._rows)
        if not -size <= j < size:
            raise IndexError(j)
        j %= size
        return self._spines[self._rows[j // 2]], (j % 2 == 0) != self._turned

    def __iter__(self) -> Iterator[tuple[Spine, bool]]:
        return (self[j] for j in range(len(self)))

    def frames(self) -> _Targets:
        """The frames, row by row."""
        return self._index._all_frames().take(self.frame_rows)


def default_radius(limits: Limits, max_maneuvers: int) -> float:
    """Default search radius of :func:`end_portions` [m] (see the module docstring).

    Each maneuvering arc moves the robot at most ``2 r`` (a diameter), the final turn
    another ``2 r``. The tangent line is bounded by :data:`VISIBILITY_RANGE`; when
    ``beta > 90 deg`` a forward merging also bounds it: ``S1`` lies ``lambda cos(alpha) +
    r sin(alpha)`` beyond ``q``'s projection, ``q`` at most ``r`` beyond the circle
    centre's, and ``S1`` not more than ``r`` behind it, so ``lambda |cos(alpha)| <= 3 r``.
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


@dataclass(frozen=True)
class EndPortionResult:
    """Candidates of Procedure End Portions for one configuration.

    Attributes
    ----------
    pose
        The configuration planned for (turned around with ``reverse=True``).
    merge_entries, diverge_entries
        The candidates, one per directed spine that has one, in the step-10 order, as
        entries (:class:`Entry`: what the graph search needs; the pieces are assembled on
        first use). :attr:`merges` and :attr:`diverges` are the candidates themselves.
    failures
        For each directed spine tried, ``(spine, forward)``, that gave none: why.
    reason
        Set when there is no candidate at all.
    """

    pose: Pose
    merge_entries: tuple[Entry[MergeCandidate], ...] = ()
    diverge_entries: tuple[Entry[DivergeCandidate], ...] = ()
    failures: dict[tuple[int, bool], NoCandidate] = field(default_factory=dict)
    reason: NoCandidate | None = None

    @property
    def merges(self) -> tuple[MergeCandidate, ...]:
        """The merge candidates (assembled on first use)."""
        return tuple(e.candidate for e in self.merge_entries)

    @property
    def diverges(self) -> tuple[DivergeCandidate, ...]:
        """The diverge candidates (assembled on first use)."""
        return tuple(e.candidate for e in self.diverge_entries)


def _overall_reason(pose: Pose, failures: dict[tuple[int, bool], NoCandidate], tried: int,
                    radius: float, no_candidate: EndReason) -> NoCandidate:
    if tried == 0:
        return NoCandidate(EndReason.NO_SPINE_NEAR, f"no spine within {radius:.3g} m of {pose}")
    reasons = {f.reason for f in failures.values()}
    for r in (EndReason.START_NOT_FREE, EndReason.START_BLOCKED):
        if r in reasons:
            return next(f for f in failures.values() if f.reason is r)
    if reasons == {EndReason.SPINE_NOT_VISIBLE}:
        return NoCandidate(EndReason.SPINE_NOT_VISIBLE,
                           f"none of the {tried} directed spines near {pose} is visible")
    return NoCandidate(no_candidate, f"none of the {tried} directed spines near {pose} "
                       f"gives a candidate ({len(failures)} tried)")


class _EndPortionSearch:
    """Procedure End Portions (VI.F) for one configuration, level by level: the one
    implementation of :func:`end_portions` and :func:`diverge_portions`.

    Parameters
    ----------
    p
        The configuration (``S`` to merge from, or ``G`` to diverge into).
    spines, world, limits, index, max_maneuvers, radius, reverse, validated
        As :func:`end_portions`.
    diverge
        Diverge out of the spines into ``p`` (VI.D) instead of merging ``p`` into them.

    Attributes
    ----------
    pose
        The configuration planned for (turned around with ``reverse``).
    keys
        The directed spines tried, ``(spine index, forward)``: merged into, or diverged
        out of.
    """

    def __init__(
        self,
        p: Pose,
        spines: Sequence[Spine],
        world: World,
        limits: Limits,
        *,
        index: SpineIndex | None = None,
        max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
        radius: float | None = None,
        reverse: bool = False,
        diverge: bool = False,
        validated: bool = True,
    ) -> None:
        self.pose = p.flipped() if reverse else p
        self.diverge = diverge
        idx = index if index is not None else SpineIndex(spines)
        self.radius = default_radius(limits, max_maneuvers) if radius is None else radius
        # Diverging from (k, fwd) into G is merging G turned around into (k, not fwd).
        start = self.pose.flipped() if diverge else self.pose
        man = Maneuvers(start, world, limits)
        self._free = man.start_free
        self._converted: dict[int, Entry[DivergeCandidate]] = {}
        rows = (idx.near_rows(self.pose.point, self.radius) if self._free
                else np.zeros(0, dtype=np.intp))
        #: Target j: the directed spine ``keys[j]``, and the one merged into.
        self._tried = idx.directed(rows)
        merged = idx.directed(rows, turned=diverge)
        if not self._free:
            self._run: _MergeRun | None = None
            return
        self._run = _MergeRun(start, merged, world, limits, max_maneuvers=max_maneuvers,
                              maneuvers=man, first_only=True, fast=True,
                              frames=merged.frames(), check=validated)

    @property
    def keys(self) -> list[tuple[int, bool]]:
        """The directed spines tried, ``(spine index, forward)``: merged into, or diverged
        out of."""
        return [(sp.index, fwd) for sp, fwd in self._tried]

    def step(self) -> bool:
        """Search the next level; whether there was one to search."""
        return self._run.step() if self._run is not None else False

    def merge_entries(self) -> list[Entry[MergeCandidate]]:
        """The merge candidates found so far as entries, in the step-10 order (none when
        diverging)."""
        if self._run is None or self.diverge:
            return []
        run = self._run
        found = [run.entry(j) for j in run.found_rows()]
        found.sort(key=_entry_key)
        return found

    def diverge_entries(self) -> list[Entry[DivergeCandidate]]:
        """The diverge candidates found so far as entries, in the step-10 order (none
        when merging)."""
        if self._run is None or not self.diverge:
            return []
        found: list[Entry[DivergeCandidate]] = []
        for j in self._run.found_rows():
            made = self._converted.get(j)
            if made is None:
                spine, fwd = self._tried[j]
                made = self._converted[j] = _inverted_entry(self._run.entry(j), spine, fwd)
            found.append(made)
        found.sort(key=_entry_key)
        return found

    def merges(self) -> list[MergeCandidate]:
        """The merge candidates found so far, in the step-10 order (none when
        diverging)."""
        return [e.candidate for e in self.merge_entries()]

    def diverges(self) -> list[DivergeCandidate]:
        """The diverge candidates found so far, in the step-10 order (none when
        merging)."""
        return [e.candidate for e in self.diverge_entries()]

    def found(self) -> bool:
        """Whether a candidate has been found."""
        return self._run is not None and bool(self._run.found_rows())

    def finish(self, reasons: bool = True) -> EndPortionResult:
        """Search every level left; the result (``reasons`` as :meth:`result`)."""
        while self.step():
            pass
        return self.result(reasons)

    def result(self, reasons: bool = True) -> EndPortionResult:
        """The result so far (directed spines still pending count as having failed);
        without ``reasons`` the failures of the spines are left out when a candidate was
        found."""
        pose = self.pose
        no_candidate = EndReason.NO_DIVERGE if self.diverge else EndReason.NO_MERGE
        if self._run is None:
            free = NoCandidate(EndReason.START_NOT_FREE, f"{pose} is not at clearance >= r0")
            return EndPortionResult(pose, reason=free)
        failures: dict[tuple[int, bool], NoCandidate] = {}
        if not reasons and self.found():
            return EndPortionResult(pose, tuple(self.merge_entries()),
                                    tuple(self.diverge_entries()))
        for key, res in zip(self.keys, self._run.outcomes(), strict=True):
            if isinstance(res, NoCandidate):
                if self.diverge and res.reason is EndReason.NO_MERGE:
                    res = NoCandidate(EndReason.NO_DIVERGE, res.detail)
                failures[key] = res
        reason = None if self.found() else _overall_reason(pose, failures, len(self.keys),
                                                           self.radius, no_candidate)
        return EndPortionResult(pose, tuple(self.merge_entries()),
                                tuple(self.diverge_entries()), failures=failures,
                                reason=reason)


def _entry_key(e: Entry[_C]) -> tuple[int, int, float, float]:
    return e.key


def _inverted_entry(m: Entry[MergeCandidate], spine: Spine, forward: bool
                    ) -> Entry[DivergeCandidate]:
    """The diverge entry of the inverted problem's merge entry (its pieces inverted on
    use): the end pieces run in the opposite order, each in its own direction."""
    return Entry(spine.index, forward, spine.length - m.t, m.length, m.directions[::-1],
                 m.backward_arcs, m.arcs, m.merge_deflection,
                 lambda: _invert_candidate(m.candidate, spine, forward))


def end_portions(
    p: Pose,
    spines: Sequence[Spine],
    world: World,
    limits: Limits,
    *,
    index: SpineIndex | None = None,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    radius: float | None = None,
    reverse: bool = False,
    validated: bool = True,
    reasons: bool = True,
) -> EndPortionResult:
    """Procedure End Portions, merging side (VI.F steps 1-2) over the spines near ``p``.

    Parameters
    ----------
    p
        The start configuration ``S``.
    spines
        The net's spines; both directions of each are tried.
    index
        A :class:`SpineIndex` of ``spines`` (built when ``None``; build it once per net).
    max_maneuvers
        ``k``.
    radius
        Search radius [m]; default :func:`default_radius`.
    reverse
        Plan for ``p`` turned around (the reversed-start refinement); the candidates then
        start at ``p.flipped()`` and are driven from ``p`` with :func:`flip_pieces`.
    validated
        Pass every candidate through :func:`planner.validate.validate` (the step-10
        selection keeps the first that passes). With ``False`` the candidates are checked
        by construction only (every piece's exact clearance and limits): for a caller that
        validates what it makes of them, as the query planner validates its path.
    reasons
        Give every directed spine without a candidate its reason in ``failures``. With
        ``False`` they are left out when some candidate was found (the overall reason of
        a search without any is always given): for a caller that only uses the
        candidates.
    """
    return _EndPortionSearch(p, spines, world, limits, index=index,
                             max_maneuvers=max_maneuvers, radius=radius, reverse=reverse,
                             validated=validated).finish(reasons)


def diverge_portions(
    g: Pose,
    spines: Sequence[Spine],
    world: World,
    limits: Limits,
    *,
    index: SpineIndex | None = None,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    radius: float | None = None,
    reverse: bool = False,
    validated: bool = True,
    reasons: bool = True,
) -> EndPortionResult:
    """Procedure End Portions, diverging side (VI.F steps 3-4) over the spines near ``g``.

    ``reverse=True`` plans for ``g`` turned around (the robot then reverses into ``g``);
    ``validated`` and ``reasons`` as in :func:`end_portions`.
    """
    return _EndPortionSearch(g, spines, world, limits, index=index,
                             max_maneuvers=max_maneuvers, radius=radius, reverse=reverse,
                             diverge=True, validated=validated).finish(reasons)


__all__ = [
    "ALPHA_CAP",
    "DEFAULT_MAX_MANEUVERS",
    "VISIBILITY_RANGE",
    "DivergeCandidate",
    "EndPortionResult",
    "EndReason",
    "Entry",
    "ManeuverArc",
    "Maneuvers",
    "MergeCandidate",
    "NoCandidate",
    "SpineIndex",
    "Tangent",
    "common_tangents",
    "default_radius",
    "diverge",
    "diverge_portions",
    "end_portions",
    "flip_pieces",
    "invert_pieces",
    "merge",
    "merge_candidates",
    "reverse_pieces",
]
