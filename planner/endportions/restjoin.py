"""Rest joins: one arc and a half-spiral from a pose at rest straight onto a spine.

Where the robot is at rest (at ``S``, or at a cusp of its maneuvers) it may start on an
arc of any curvature. A *rest join* is such an arc, of radius ``rho >= 1 / kappa_max``,
then the second half of the cubic spiral of :func:`planner.endportions.kernels.join_shape`
on that radius (peak curvature ``1 / rho`` down to 0, within ``kappa_dot_max``), which
ends on the directed spine's line with its heading: no tangent line and no final spiral,
so it is C2 with the smooth piece it leads into and the robot does not stop on the way.
It is the limit of a joined departure (``docs/endportions.md``, "Joined departures")
whose tangent line has shrunk to nothing, with the arc's radius free instead of the
maneuvering circle's: our construction, not the thesis's.

Fixing ``rho`` fixes everything: the final heading is the spine's, which sets the arc's
sweep, and the end point's offset from the spine's line is a function of ``rho`` alone
whose zeros are the joins. :func:`planner.endportions.kernels.rest_join_search` brackets
them on a geometric grid of radii (one table per robot), refines them and keeps, per
spine, the shortest whose arc and half keep ``r0`` (the arc's clear sweep, the
half's triangle); :func:`assemble` builds its pieces and checks that they close on the
spine. Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from planner import parallel
from planner.curves.path import ArcSegment, HalfSpiralSegment, Piece, Segment
from planner.curves.spiral import ALPHA_MAX, CubicSpiral
from planner.endportions import kernels
from planner.endportions.candidates import MergeCandidate
from planner.endportions.construction import _CHAIN_TOL, _Frame, _frame, _mode_name, _Targets
from planner.endportions.maneuvers import _ANGLE_EPS, _MIN_LENGTH, _LocalWalls
from planner.errors import InvariantError
from planner.geometry import FloatArray, Pose, wrap_angle
from planner.limits import Limits
from planner.roadmaps.spinenet import Spine
from planner.world.model import World

__all__ = ["REST_JOIN_RHO_MAX", "RestJoin", "assemble", "rest_joins", "search"]

#: Largest arc radius a rest join tries [m]: the joins are for circles that nearly touch
#: the spine's line, or reach it where the maneuvering circle cannot; on larger ones the
#: arc is a long sweep that the maneuvers' tangent lines and final spirals do better.
REST_JOIN_RHO_MAX = 4.0

#: Radii of the grid on which the offset's zeros are bracketed (geometric spacing).
_GRID = 256

#: Width of a bracket of radii at which its refinement stops [m].
_RHO_TOL = 1e-13


@dataclass(frozen=True)
class RestJoin:
    """The shortest clear rest join onto one directed spine (:func:`search`).

    Attributes
    ----------
    rho
        The arc's radius [m].
    mode
        +1 turning left, -1 right.
    t
        Where it ends on the directed spine [m from its start].
    length
        Its length [m].
    turn
        Its turn to the spine's heading [rad].
    """

    rho: float
    mode: int
    t: float
    length: float
    turn: float


@lru_cache(maxsize=8)
def _table(kappa_max: float, kappa_dot_max: float
           ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The grid of radii [m] with :func:`planner.endportions.kernels.join_shape`'s
    ``r_eff`` and ``tau`` [m] and the spiral's ``alpha`` [rad] there (radii whose
    half-spiral exceeds ``ALPHA_MAX`` left out; read-only)."""
    lo = 1.0 / kappa_max
    rho = lo * np.geomspace(1.0, max(REST_JOIN_RHO_MAX / lo, 1.0 + 1e-9), _GRID)
    shapes = np.array([kernels.join_shape(float(r), kappa_dot_max, ALPHA_MAX) for r in rho])
    keep = ~np.isnan(shapes[:, 1])
    out = (np.ascontiguousarray(rho[keep]), np.ascontiguousarray(shapes[keep, 4]),
           np.ascontiguousarray(shapes[keep, 5]), np.ascontiguousarray(shapes[keep, 1]))
    for a in out:
        a.setflags(write=False)
    return out


def search(start: Pose, tg: _Targets, rows: NDArray[np.intp], local: _LocalWalls,
           world: World, limits: Limits) -> dict[int, RestJoin]:
    """The shortest clear rest join from ``start`` (at rest) onto each directed spine of
    ``rows`` (rows of ``tg``), for those that have one.

    ``local`` holds the walls near the configuration the maneuvers start from; questions
    it does not cover go to all of the world's walls.
    """
    if not rows.size:
        return {}
    grid = _table(limits.kappa_max, limits.kappa_dot_max)
    walls = world.walls
    with parallel.LAUNCH_LOCK:
        rho, mode, t, length, turn = kernels.rest_join_search(
            start.x, start.y, start.theta, *grid, tg.e0, tg.phi, tg.u, tg.n, tg.length,
            rows, limits.kappa_dot_max, ALPHA_MAX, limits.r0, local.a, local.b, local.px,
            local.py, local.cover, walls.a, walls.b, _ANGLE_EPS, _RHO_TOL)
    got = np.flatnonzero(~np.isnan(rho))
    return {int(rows[k]): RestJoin(float(rho[k]), int(mode[k]), float(t[k]),
                                   float(length[k]), float(turn[k]))
            for k in got.tolist()}


def assemble(start: Pose, prefix: tuple[Piece, ...], backward: int, join: RestJoin,
             fr: _Frame, spine: Spine, forward: bool, limits: Limits) -> MergeCandidate:
    """The merge of ``join`` from ``start``, reached by ``prefix`` (``backward`` of its
    pieces run backward): the arc, then the half-spiral, as the lead-in.

    Raises
    ------
    InvariantError
        When the pieces do not end on the spine with its heading, where and as long as
        :func:`search` computed.
    """
    rho, mode = join.rho, join.mode
    _, alpha, d, _, _, _ = kernels.join_shape(rho, limits.kappa_dot_max, ALPHA_MAX)
    sweep = max(join.turn - 0.5 * alpha, 0.0)
    lead: list[Segment] = []
    pose = start
    if rho * sweep > _MIN_LENGTH:
        lead.append(ArcSegment(start, rho * sweep, mode / rho))
        pose = lead[-1].end(1)
    lead.append(HalfSpiralSegment(pose, CubicSpiral(d, mode * alpha), False))
    s1 = lead[-1].end(1)
    ex = float(fr.e0[0]) + join.t * float(fr.u[0])
    ey = float(fr.e0[1]) + join.t * float(fr.u[1])
    total = sum(s.length for s in lead)
    if (math.hypot(s1.x - ex, s1.y - ey) > _CHAIN_TOL
            or abs(wrap_angle(s1.theta - fr.phi)) > _CHAIN_TOL
            or abs(total - join.length) > _CHAIN_TOL):
        raise InvariantError(f"rest join from {start} ends at {s1} after {total} m instead "
                             f"of {Pose(ex, ey, fr.phi)} after {join.length} m "
                             f"(spine {spine.index})")
    cx = start.x - mode * rho * math.sin(start.theta)
    cy = start.y + mode * rho * math.cos(start.theta)
    z_c = (cx - float(fr.e0[0])) * float(fr.n[0]) + (cy - float(fr.e0[1])) * float(fr.n[1])
    return MergeCandidate(spine.index, forward, start, join.t, prefix, tuple(lead),
                          backward, len(prefix) + 1, join.turn, _mode_name(z_c, rho, mode))


def rest_joins(start: Pose, spine: Spine, forward: bool, world: World, limits: Limits,
               cover: float = 20.0) -> MergeCandidate | None:
    """The shortest clear rest join from ``start`` (at rest) onto one directed spine,
    assembled (walls within ``cover`` [m] of ``start`` first), or None."""
    fr = _frame(spine, forward)
    tg = _Targets.of([fr])
    local = _LocalWalls(world, np.array([start.x, start.y]), cover)
    found = search(start, tg, np.zeros(1, dtype=np.intp), local, world, limits)
    if 0 not in found:
        return None
    return assemble(start, (), 0, found[0], fr, spine, forward, limits)
