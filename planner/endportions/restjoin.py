"""Rest joins: one arc and a half-spiral from a pose at rest straight onto a spine.

Where the robot is at rest (at ``S``, or at a cusp of its maneuvers) it may start on an
arc of any curvature. A *rest join* is such an arc, of radius ``rho >= 1 / kappa_max``,
then the second half of the cubic spiral of :func:`planner.endportions.kernels.join_shape`
on that radius (peak curvature ``1 / rho`` down to 0, within ``kappa_dot_max``), which
ends on the directed spine's line with its heading: no tangent line and no final spiral,
so it is C2 with the smooth piece it leads into and the robot does not stop on the way.

It is the limit of a joined departure (``docs/endportions.md``, "Joined departures")
whose tangent line has shrunk to nothing, with the arc's radius free instead of the
maneuvering circle's. The merge procedure offers it where a level's candidate for a spine
stops on the way (a forward departure arc that meets the tangent line with a curvature
jump): that happens where the maneuvering circle nearly touches the spine's line, which
is where a slightly larger or smaller circle reaches the line through the half-spiral.

Fixing ``rho`` fixes everything: the final heading is the spine's, which sets the arc's
sweep, and the end point's offset from the spine's line is a function of ``rho`` alone
whose zeros are the joins. They are found on a geometric grid of radii (one table per
robot) and refined by bisection. Every join is assembled and checked against the chain
tolerance here; the caller validates it like any candidate. Our construction, not the
thesis's. Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from planner.curves.path import ArcSegment, HalfSpiralSegment, Piece, Segment
from planner.curves.spiral import ALPHA_MAX, CubicSpiral
from planner.endportions import kernels
from planner.endportions.candidates import MergeCandidate
from planner.endportions.construction import _CHAIN_TOL, _Frame, _mode_name
from planner.endportions.maneuvers import _MIN_LENGTH
from planner.geometry import FloatArray, Pose, wrap_angle
from planner.limits import Limits
from planner.roadmaps.spinenet import Spine

__all__ = ["REST_JOIN_RHO_MAX", "rest_joins"]

#: Largest arc radius a rest join tries [m]: the joins are for circles that nearly touch
#: the spine's line; on larger ones the arc is a long sweep that the maneuvers' tangent
#: lines and final spirals do better (and that the validator would mostly refuse).
REST_JOIN_RHO_MAX = 4.0

#: Radii of the grid on which the offset's zeros are bracketed (geometric spacing).
_GRID = 256

#: Bisection steps on a bracket: far below the chain tolerance on any bracket of the grid.
_BISECT = 64


@dataclass(frozen=True)
class _Table:
    """:func:`planner.endportions.kernels.join_shape` on a grid of radii ``rho`` [m]:
    the half-spiral's deflection ``alpha`` (of the whole spiral) [rad], size ``d`` [m],
    and ``r_eff``, ``tau`` [m] (where it ends, from the arc's centre)."""

    rho: FloatArray
    alpha: FloatArray
    d: FloatArray
    r_eff: FloatArray
    tau: FloatArray


@lru_cache(maxsize=8)
def _table(kappa_max: float, kappa_dot_max: float) -> _Table:
    lo = 1.0 / kappa_max
    rho = lo * np.geomspace(1.0, max(REST_JOIN_RHO_MAX / lo, 1.0 + 1e-9), _GRID)
    rows = np.array([kernels.join_shape(float(r), kappa_dot_max, ALPHA_MAX) for r in rho])
    keep = ~np.isnan(rows[:, 1])
    rho, rows = rho[keep], rows[keep]
    for a in (rho, rows):
        a.setflags(write=False)
    return _Table(rho, rows[:, 1], rows[:, 2], rows[:, 4], rows[:, 5])


def _offset(start: Pose, mode: int, fr: _Frame, rho: FloatArray | float, r_eff: FloatArray |
            float, tau: FloatArray | float) -> tuple[FloatArray, FloatArray]:
    """Where the half-spiral on the circle of radius ``rho`` (side ``mode`` of
    ``start``) ends with the spine's heading: its offset from the spine's line (left
    positive) and its position along it [m]."""
    st, ct = math.sin(start.theta), math.cos(start.theta)
    sp, cp = math.sin(fr.phi), math.cos(fr.phi)
    qx = start.x - mode * np.asarray(rho) * st + mode * np.asarray(r_eff) * sp \
        + np.asarray(tau) * cp
    qy = start.y + mode * np.asarray(rho) * ct - mode * np.asarray(r_eff) * cp \
        + np.asarray(tau) * sp
    rx, ry = qx - fr.e0[0], qy - fr.e0[1]
    return rx * fr.n[0] + ry * fr.n[1], rx * fr.u[0] + ry * fr.u[1]


def _root(start: Pose, mode: int, fr: _Frame, lo: float, hi: float, kdot: float) -> float:
    """The radius in ``[lo, hi]`` [m] where the offset changes sign (bisection)."""

    def z(rho: float) -> float:
        _, _, _, _, r_eff, tau = kernels.join_shape(rho, kdot, ALPHA_MAX)
        return float(_offset(start, mode, fr, rho, r_eff, tau)[0])

    z_lo = z(lo)
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        z_mid = z(mid)
        if (z_mid > 0.0) == (z_lo > 0.0):
            lo, z_lo = mid, z_mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def rest_joins(start: Pose, prefix: tuple[Piece, ...], backward: int, fr: _Frame,
               spine: Spine, forward: bool, limits: Limits) -> list[MergeCandidate]:
    """The rest joins from ``start`` onto a directed spine (module docstring).

    Parameters
    ----------
    start
        A pose where the robot is at rest: ``S``, or a cusp reached by ``prefix``.
    prefix, backward
        The pieces driven from ``S`` to ``start`` and how many of them run backward.
    fr, spine, forward
        The directed spine and its frame.
    limits
        The robot's limits.

    Returns
    -------
    list of MergeCandidate
        Every join whose arc sweeps forward by at most one turn and whose end lies on
        the spine, shortest first; not yet validated (clearance, limits).
    """
    tab = _table(limits.kappa_max, limits.kappa_dot_max)
    kdot = limits.kappa_dot_max
    out: list[MergeCandidate] = []
    for mode in (1, -1):
        z, _ = _offset(start, mode, fr, tab.rho, tab.r_eff, tab.tau)
        sign = z > 0.0
        for k in np.flatnonzero(sign[:-1] != sign[1:]).tolist():
            rho = _root(start, mode, fr, float(tab.rho[k]), float(tab.rho[k + 1]), kdot)
            cand = _assemble(start, prefix, backward, mode, rho, fr, spine, forward, kdot)
            if cand is not None:
                out.append(cand)
    out.sort(key=lambda c: c.length)
    return out


def _assemble(start: Pose, prefix: tuple[Piece, ...], backward: int, mode: int, rho: float,
              fr: _Frame, spine: Spine, forward: bool, kdot: float) -> MergeCandidate | None:
    """The join on radius ``rho`` [m], or None where its arc would sweep backward or its
    end misses the spine (outside it, or beyond the chain tolerance)."""
    _, alpha, d, _, _, _ = kernels.join_shape(rho, kdot, ALPHA_MAX)
    if math.isnan(alpha):
        return None
    turn = ((fr.phi - start.theta) * mode) % (2.0 * math.pi)
    sweep = turn - 0.5 * alpha
    if sweep < -1e-12:
        return None
    lead: list[Segment] = []
    pose = start
    if rho * sweep > _MIN_LENGTH:
        lead.append(ArcSegment(start, rho * sweep, mode / rho))
        pose = lead[-1].end(1)
    lead.append(HalfSpiralSegment(pose, CubicSpiral(d, mode * alpha), False))
    s1 = lead[-1].end(1)
    rx, ry = s1.x - float(fr.e0[0]), s1.y - float(fr.e0[1])
    z = rx * float(fr.n[0]) + ry * float(fr.n[1])
    t = rx * float(fr.u[0]) + ry * float(fr.u[1])
    if (abs(z) > _CHAIN_TOL or abs(wrap_angle(s1.theta - fr.phi)) > _CHAIN_TOL
            or not 0.0 <= t <= fr.length):
        return None
    cx = start.x - mode * rho * math.sin(start.theta)
    cy = start.y + mode * rho * math.cos(start.theta)
    z_c = (cx - float(fr.e0[0])) * float(fr.n[0]) + (cy - float(fr.e0[1])) * float(fr.n[1])
    return MergeCandidate(spine.index, forward, start, float(t), prefix, tuple(lead),
                          backward, len(prefix) + 1, float(turn), _mode_name(z_c, rho, mode))
