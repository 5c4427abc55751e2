"""Near goals: paths that need not use the net.

The heading line of ``G`` (from the wall behind it up to ``G``) is a spine of one query
only, which ``S`` merges onto and runs along into ``G``; the heading line of ``S`` is one
that ``G`` diverges off. Both are built by the end-portion procedures on that single line
and compete with the net's paths (``docs/query.md``, "Near goals"). The lines' ends are
exact: the first contact of the ``r0`` capsule with a wall, confirmed by the world's own
test.

Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.curves.path import ArcSegment, Line, Piece
from planner.endportions.index import SpineIndex
from planner.endportions.maneuvers import Maneuvers, default_radius
from planner.endportions.procedure import diverge_portions, end_portions
from planner.geometry import Point, Pose, wrap_angle
from planner.limits import Limits
from planner.query.cost import CostModel
from planner.query.direct import Rest, direct_join
from planner.query.geodesic import FreeGrid
from planner.roadmaps.spinenet import Spine, SpineKind
from planner.world.contact import first_contact
from planner.world.model import World

#: Sweeps of the backward arcs that lead to the rests of direct joins [rad]: every 20
#: degrees up to a half turn.
REST_SWEEPS = tuple(math.radians(20.0 * k) for k in range(1, 10))

#: Largest gap between a path's ends and ``S`` / ``G`` [m] / [rad].
END_TOL = 1e-6

#: Longest heading line of a near-goal path [m] (ray range), its least length [m] and
#: the resolution of its end where a wall comes within r0 of it [m].
_LINE_RANGE = 1e4


_LINE_MIN = 1e-6


_LINE_TOL = 1e-6


@dataclass(frozen=True)
class NearPath:
    """A path that does not use the net: the start merged onto the goal's heading line
    and run along it into ``G``, or the start's line run along and diverged off into
    ``G`` (``docs/query.md``, "Near goals").

    Attributes
    ----------
    cost
        Its cost under the query's model.
    pieces
        The whole path's pieces (end pieces, the one smooth piece, end pieces).
    """

    cost: float
    pieces: tuple[Piece, ...]


def pose_gap(a: Pose, b: Pose) -> tuple[float, float]:
    """Distance [m] and heading difference [rad] between two poses."""
    return a.distance_to(b), abs(wrap_angle(a.theta - b.theta))


def ends_at(pieces: Sequence[Piece], pose: Pose) -> bool:
    """Whether ``pieces`` end at ``pose`` within :data:`END_TOL`."""
    dp, dt = pose_gap(pieces[-1].end, pose)
    return dp <= END_TOL and dt <= END_TOL


def starts_at(pieces: Sequence[Piece], pose: Pose) -> bool:
    """Whether ``pieces`` start at ``pose`` within :data:`END_TOL`."""
    dp, dt = pose_gap(pieces[0].start, pose)
    return dp <= END_TOL and dt <= END_TOL


def pose_line(world: World, r0: float, pose: Pose, index: int, *, ahead: bool
              ) -> Spine | None:
    """The heading line of ``pose`` as a spine directed along the heading: from the
    pose ahead (``ahead``) or from behind up to it, as far as it keeps ``r0`` from the
    walls (exact), numbered ``index``; None when that is too short to drive on."""
    u = np.array([math.cos(pose.theta), math.sin(pose.theta)])
    p = np.array([pose.x, pose.y])
    sign = 1.0 if ahead else -1.0
    contact = float(first_contact(world, p[None, :], sign * u[None, :], r0)[0])
    far = min(contact, _LINE_RANGE) * (1.0 - 1e-9)

    def clear(length: float) -> bool:
        return bool(world.segment_is_clear(p, p + sign * length * u, r0))

    # The closed form, confirmed by the world's own test (a bisection where they
    # disagree by rounding).
    if clear(far):
        length = far
    else:
        lo, hi = 0.0, far
        while hi - lo > _LINE_TOL:
            mid = 0.5 * (lo + hi)
            if clear(mid):
                lo = mid
            else:
                hi = mid
        length = lo
    if length < _LINE_MIN:
        return None
    q = p + sign * length * u
    a, b = (p, q) if ahead else (q, p)
    return Spine(index, Point(float(a[0]), float(a[1])), Point(float(b[0]), float(b[1])),
                 SpineKind.POSE_LINE)


def backing_rests(man: Maneuvers, *, goal: bool) -> list[Rest]:
    """The rests of direct joins (:mod:`planner.query.direct`) one backward arc away:
    from ``S`` (``man`` built at ``S``) backed along either circle of radius
    ``1 / kappa_max`` by each of :data:`REST_SWEEPS` that keeps clearance, or (``goal``,
    ``man`` built at ``G`` turned around) the poses from which such an arc backs into
    ``G``."""
    out: list[Rest] = []
    # The tightest circles (curvature kappa_max): an arc between stops needs no spiral.
    for arc in man.with_radius(1.0 / man.limits.kappa_max).level(0):
        if arc.direction > 0:
            continue
        for sweep in REST_SWEEPS:
            if not (arc.full or sweep <= arc.extent):
                continue
            seg = arc.segment(sweep)
            end = seg.end(-1)
            if not goal:
                out.append(Rest(end, (Piece(-1, (seg,)),), cusp=True))
                continue
            # The same points driven the other way, the heading turned back: backward from
            # there into G, the curvature of the opposite sign.
            pose = end.flipped()
            out.append(Rest(pose, (Piece(-1, (ArcSegment(pose, seg.length, -arc.kappa),)),),
                            cusp=True))
    return out


def near_path(world: World, limits: Limits, max_maneuvers: int, n_spines: int, start: Pose,
              goal: Pose, model: CostModel, man_start: Maneuvers, man_goal: Maneuvers,
              validated: bool, cutoff: float = math.inf, grid: FreeGrid | None = None,
              lower: float = 0.0) -> NearPath | None:
    """The cheapest of the paths that need not use the net (:class:`NearPath`), or
    None: the start merged onto the line that ends at ``G`` with its heading and run
    along it into ``G``; the start's own line run along from ``S`` and diverged off
    into ``G``, both built by Procedure Merge (Diverge) on that line; and the direct
    joins (:mod:`planner.query.direct`) from ``S`` or a cusp one backward arc away
    (:func:`backing_rests`) into ``G`` or such a cusp before it (every pair), cheaper
    than ``cutoff`` and the heading-line paths (screened first on ``grid``, the open
    cells, if made) and no further apart than the end portions' reach
    (:func:`planner.endportions.default_radius`: a direct join is a merge that meets the
    goal's end itself). All validated; costed like the net's ends (``c2`` per metre of end
    portions and of the line, which follows no wall of the net's, and the penalties of
    their stops). ``lower`` is a lower bound on the length of every path from ``S`` to
    ``G`` [m] (:func:`planner.query.direct.direct_join`)."""
    out: NearPath | None = None
    one = np.zeros(1, dtype=np.intp)
    line_g = pose_line(world, limits.r0, goal, n_spines + 1, ahead=False)
    if line_g is not None:
        res = end_portions(start, [line_g], world, limits,
                           index=SpineIndex([line_g]), max_maneuvers=max_maneuvers,
                           validated=validated, reasons=None, rows=one,
                           maneuvers=man_start)
        for m in (e.candidate for e in res.merge_entries if e.forward):
            run = line_g.length - m.entry_t
            lead = (*m.lead_in, Line(m.s1, run)) if run > _LINE_MIN else m.lead_in
            pieces = (*m.end_pieces, Piece(1, lead, smooth=True))
            cost = (model.c2 * (m.length + max(run, 0.0))
                    + model.stops_cost([*(p.direction for p in m.end_pieces), 1]))
            if ends_at(pieces, goal):
                out = NearPath(cost, pieces)
    line_s = pose_line(world, limits.r0, start, n_spines, ahead=True)
    if line_s is not None:
        res = diverge_portions(goal, [line_s], world, limits,
                               index=SpineIndex([line_s]),
                               max_maneuvers=max_maneuvers, validated=validated,
                               reasons=None, rows=one, maneuvers=man_goal)
        for d in (e.candidate for e in res.diverge_entries if e.forward):
            run = d.exit_t
            lead = (Line(start, run), *d.lead_out) if run > _LINE_MIN else d.lead_out
            pieces = (Piece(1, lead, smooth=True), *d.end_pieces)
            cost = (model.c2 * (d.length + max(run, 0.0))
                    + model.stops_cost([1, *(p.direction for p in d.end_pieces)]))
            if starts_at(pieces, start) and (out is None or cost < out.cost):
                out = NearPath(cost, pieces)
    best = min(cutoff, out.cost) if out is not None else cutoff
    reach = default_radius(limits, max_maneuvers)
    # A backing arc (radius 1 / kappa_max, at most half a turn) moves a rest at most a
    # diameter from S or G: no pair of rests is within reach when S and G are not
    # within it and two diameters.
    if start.distance_to(goal) - 4.0 / limits.kappa_max > reach:
        return out
    join = direct_join(world, limits, [Rest(start), *backing_rests(man_start, goal=False)],
                       [Rest(goal), *backing_rests(man_goal, goal=True)], model.c2,
                       model.stops_cost, best, grid, reach, lower)
    if join is not None:
        out = NearPath(join.cost, join.pieces)
    return out
