"""One merge from a maneuvering arc into a directed spine, fixed by its deflection.

From an arc the robot departs at ``q``, follows the tangent line to a final circle of
radius ``r_min`` tangent to the spine at ``S1`` and turns onto it by the merging
deflection ``alpha`` (VI.C); every merge is fixed by ``alpha`` alone. This module builds
a construction, checks it exactly (the tangent line against the walls, the final
spiral's BR2) and assembles its pieces: departure arc or spirals (the smooth departures
of proposition 4.11) or the arc joined to the line by a half-spiral (our joined
departures), line, final spiral.
``docs/endportions.md`` derives the parametrisation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from planner.curves.path import HalfSpiralSegment, Line, Piece, Segment, SpiralSegment
from planner.curves.spiral import ALPHA_MAX, CubicSpiral, D, subspiral_sequence_equal
from planner.curves.validator import validate
from planner.endportions import kernels
from planner.endportions.candidates import MergeCandidate
from planner.endportions.maneuvers import _MIN_LENGTH, ManeuverArc, _LocalWalls
from planner.errors import InvariantError
from planner.geometry import (
    FloatArray,
    Pose,
    wrap_angle,
)
from planner.limits import Limits
from planner.roadmaps.spinenet import Spine, directed_heading, directed_pose
from planner.world.model import World

TWO_PI = 2.0 * math.pi


#: Largest merging deflection [rad]: just below 180 deg (see ``docs/endportions.md``).
ALPHA_CAP = math.pi - 1e-6


#: Grid step of the merging deflection [rad] before the bisection refinement.
_ALPHA_STEP = math.radians(0.5)


#: How close a configuration must be to a directed spine's line [m] and heading [rad] to
#: count as on it (:func:`_on_spine`): well inside the validator's joint tolerances
#: (1e-6), so the lead-in's end meets the spine without a gap.
ON_SPINE_TOL = 1e-7


#: Largest mismatch between a chained lead-in's end and its entry point [m].
_CHAIN_TOL = 1e-7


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
    """The merge constructions at the deflections ``alpha``
    (:func:`planner.endportions.kernels.merge_geometry`; ``docs/endportions.md`` derives
    them)."""
    a = np.ascontiguousarray(alpha, dtype=float).reshape(-1)
    c = arc.centre
    psi, qx, qy, lam, t, delta, ok = kernels.merge_geometry(
        float(arc.radius), float(c[0]), float(c[1]), float(arc.mode), float(arc.direction),
        float(arc.start.theta), float(arc.extent), float(sigma), float(t_lo), float(fr.phi),
        float(fr.e0[0]),
        float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]), float(fr.n[0]), float(fr.n[1]),
        float(t_hi), a)
    return _Geometry(a, psi, np.stack([qx, qy], axis=1), lam, t, delta, ok)


def _smooth_geometry(arc: ManeuverArc, fr: _Frame, sigma: int, alpha: FloatArray,
                     t_lo: float, t_hi: float, beta_: float, kappa_dot_max: float
                     ) -> _Geometry:
    """The smooth merges from a forward ``arc``'s start at the deflections ``alpha``
    (:func:`planner.endportions.kernels.smooth_geometry`)."""
    a = np.ascontiguousarray(alpha, dtype=float).reshape(-1)
    c = arc.centre
    st = arc.start
    psi, qx, qy, lam, t, delta, ok = kernels.smooth_geometry(
        float(arc.radius), float(c[0]), float(c[1]), float(arc.mode), float(st.theta),
        float(st.x), float(st.y), float(sigma), float(t_lo), float(fr.phi), float(fr.e0[0]),
        float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]), float(fr.n[0]), float(fr.n[1]),
        float(t_hi), a, float(beta_), float(kappa_dot_max), _MIN_LENGTH)
    return _Geometry(a, psi, np.stack([qx, qy], axis=1), lam, t, delta, ok)


def _join_geometry(arc: ManeuverArc, fr: _Frame, sigma: int, alpha: FloatArray,
                   t_lo: float, t_hi: float, beta_: float, kappa_dot_max: float
                   ) -> _Geometry:
    """The joined merges from a forward ``arc`` at the deflections ``alpha``
    (:func:`planner.endportions.kernels.join_geometry`)."""
    a = np.ascontiguousarray(alpha, dtype=float).reshape(-1)
    c = arc.centre
    psi, qx, qy, lam, t, delta, ok = kernels.join_geometry(
        float(arc.radius), float(c[0]), float(c[1]), float(arc.mode), float(arc.start.theta),
        float(arc.extent), float(sigma), float(t_lo), float(fr.phi), float(fr.e0[0]),
        float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]), float(fr.n[0]), float(fr.n[1]),
        float(t_hi), a, float(kappa_dot_max), ALPHA_MAX, float(beta_))
    return _Geometry(a, psi, np.stack([qx, qy], axis=1), lam, t, delta, ok)


def join_spiral(radius: float, kappa_dot_max: float) -> CubicSpiral | None:
    """The (left-turning) cubic spiral whose second half joins a forward maneuvering arc
    of ``radius`` [m] to a line (:func:`planner.endportions.kernels.join_shape`), or None
    when it would turn by more than ``ALPHA_MAX``."""
    _, alpha, d, _, _, _ = kernels.join_shape(float(radius), float(kappa_dot_max), ALPHA_MAX)
    if math.isnan(alpha):
        return None
    return CubicSpiral.from_size(d, alpha)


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

    def departure_count(self, arc: ManeuverArc, delta: float) -> int:
        """:func:`planner.endportions.kernels.departure_count` of a departure of deflection
        ``delta`` [rad] from the forward ``arc``'s start: the sub-spirals it is driven as
        (0: it cannot be driven without a stop), on the local walls when they cover the
        question, else on all the world's walls."""
        lw = self.local
        w = self.world.walls
        la, lb, px, py, cover = ((lw.a, lw.b, lw.px, lw.py, lw.cover) if lw is not None
                                 else (w.a, w.b, 0.0, 0.0, math.inf))
        st = arc.start
        n = int(kernels.departure_count(float(st.x), float(st.y), float(st.theta),
                                        float(arc.radius), float(arc.mode), float(delta),
                                        self.beta, ALPHA_MAX, self.limits.kappa_dot_max, la,
                                        lb, px, py, cover, w.a, w.b, self.limits.r0))
        if n == kernels.COUNT_UNANSWERED:
            raise InvariantError(f"departure check from {st}: all the walls do not cover it")
        return n

    def merge_checks(self, q: FloatArray, psi: float, lam: float, radius: float,
                     alpha: float) -> int:
        """:func:`planner.endportions.kernels.merge_checks` of one construction (a ``PASS`` /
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

    def join_clear(self, arc: ManeuverArc, q: FloatArray, psi: float) -> bool:
        """Whether the half-spiral of a joined departure from ``arc`` that ends at ``q``
        with heading ``psi`` keeps ``r0`` from the walls
        (:func:`planner.endportions.kernels.join_clear`)."""
        _, a_j, d_j, h_j, _, _ = kernels.join_shape(float(arc.radius),
                                                    self.limits.kappa_dot_max, ALPHA_MAX)
        if math.isnan(a_j):
            return False
        lw = self.local
        w = self.world.walls
        la, lb, px, py, cover = ((lw.a, lw.b, lw.px, lw.py, lw.cover) if lw is not None
                                 else (w.a, w.b, 0.0, 0.0, math.inf))
        res = int(kernels.join_clear(float(q[0]), float(q[1]), float(psi), float(arc.mode),
                                     a_j, d_j, h_j, la, lb, px, py, cover, w.a, w.b,
                                     self.limits.r0))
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
    merge at ``alpha`` exists. The departure turn only decides how it starts. The final
    spiral circumscribes the circle of :func:`planner.endportions.kernels.final_radius`
    (the arc's ``r_min`` circle from beta up, a larger one below).

    The checks are exact (:func:`planner.endportions.kernels.merge_checks`): the line's ends and the
    line keep ``r0`` (``q`` lies on the clear sweep of a maneuvering arc from the free
    start, so in free space, and a line that keeps ``r0`` crosses no wall), and the final
    spiral's BR2 keeps ``r0``.
    """
    radius = kernels.final_radius(float(alpha), float(arc.radius), ctx.beta,
                                  ctx.limits.kappa_dot_max)
    res = ctx.merge_checks(q, psi, lam, radius, sigma * alpha)
    if res == kernels.LINE_BLOCKED:
        ctx.fail("tangent line")
        return False
    if res == kernels.SPIRAL_BLOCKED:
        ctx.fail("final spiral")
        return False
    return True


def _departure_spirals(ctx: _Context, arc: ManeuverArc, delta: float, count: int
                       ) -> tuple[CubicSpiral, ...]:
    """The spirals of a smooth departure of deflection ``delta`` [rad] driven as ``count``
    of them (:meth:`_Context.departure_count`): below beta one spiral of the least size
    that meets kappa_dot_max, else ``count`` equal sub-spirals on the arc's circle."""
    r = arc.radius
    if delta < ctx.beta:
        d = kernels.departure_size(float(delta), float(r), ctx.beta,
                                   ctx.limits.kappa_dot_max)
        return (CubicSpiral.from_size(d, arc.mode * delta),)
    return subspiral_sequence_equal(r, arc.mode * delta, count)


def _assemble(ctx: _Context, arc: ManeuverArc, fr: _Frame, sigma: int, alpha: float,
              psi: float, q: FloatArray, lam: float, t: float, delta: float,
              spine: Spine, forward: bool, mode: str,
              departure_clear: bool | None = None, smooth: bool = False,
              joined: bool = False) -> MergeCandidate:
    """The merge at ``alpha`` whose checks :func:`_passes`: departure (step 6.5), segments.

    ``departure_clear``: whether the departure is known to be drivable as spirals (False:
    it is not; None: find out). ``smooth``: the construction is the smooth merge of
    :func:`planner.endportions.kernels.smooth_point` (its ``q`` ends the departure
    spirals, whose clearance the caller has checked). ``joined``: the joined merge of
    :func:`planner.endportions.kernels.join_point` (its ``q`` ends the half-spiral after
    the arc, whose clearance the caller has checked); the smooth part starts with the arc.
    The final spiral circumscribes the circle of
    :func:`planner.endportions.kernels.final_radius` (``r_min`` from beta up; step 6.4's
    smooth and joined merges may turn less, on a larger circle).
    """
    r = arc.radius
    final = CubicSpiral.from_radius(
        kernels.final_radius(float(alpha), float(r), ctx.beta, ctx.limits.kappa_dot_max),
        sigma * alpha)
    end_pieces = list(arc.prefix)
    lead: list[Segment] = []
    arcs = len(arc.prefix)
    backward = arc.backward_count
    has_departure = delta * r > _MIN_LENGTH
    if has_departure:
        arcs += 1
    pose = arc.start
    if joined:
        half = join_spiral(r, ctx.limits.kappa_dot_max)
        if not has_departure or arc.direction < 0 or half is None:
            raise InvariantError(f"a joined merge from {arc.start} without a forward "
                                 f"departure turn ({math.degrees(delta):.3f} deg)")
        on_arc = delta - 0.5 * half.alpha
        if on_arc * r > _MIN_LENGTH:
            lead.append(arc.segment(on_arc))
            pose = lead[-1].end(1)
        lead.append(HalfSpiralSegment(pose, CubicSpiral(half.d, arc.mode * half.alpha),
                                      False))
        pose = lead[-1].end(1)
        has_departure = False
    elif (has_departure and arc.direction > 0 and (smooth or delta >= ctx.beta)
            and departure_clear is not False):
        count = ctx.departure_count(arc, delta)
        if count:
            for sp in _departure_spirals(ctx, arc, delta, count):
                lead.append(SpiralSegment(pose, sp))
                pose = lead[-1].end(1)
            has_departure = False
    if has_departure and smooth:
        raise InvariantError(f"a smooth merge from {arc.start} whose departure of "
                             f"{math.degrees(delta):.3f} deg cannot be driven as spirals")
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


#: The screen's word for each merge-check code of :func:`planner.endportions.kernels.screen_merges`.
_SCREEN_WORDS = {kernels.PASS: "", kernels.LINE_BLOCKED: "tangent line",
                 kernels.SPIRAL_BLOCKED: "final spiral"}


_SCREEN_CODES = {word: code for code, word in _SCREEN_WORDS.items()}


def _nonstop(c: MergeCandidate, arc: ManeuverArc) -> bool:
    """Whether the smooth part starts where the last maneuvering arc starts (no stop at q)."""
    return len(c.end_pieces) == len(arc.prefix)


@lru_cache(maxsize=16)
def _alpha_grid(beta_: float) -> FloatArray:
    """The grid of merging deflections of every range, descending to ``beta`` [rad]
    (one read-only array per ``beta``)."""
    grid = np.append(np.arange(ALPHA_CAP, beta_, -_ALPHA_STEP), beta_)
    grid.setflags(write=False)
    return grid


@lru_cache(maxsize=16)
def _low_turn_grid(beta_: float) -> FloatArray:
    """The grid below ``beta`` of step 6.4's second descents (smooth and joined merges),
    :func:`_alpha_grid`'s continued (:func:`planner.endportions.kernels.low_turn_grid`;
    one read-only array per ``beta``)."""
    grid = kernels.low_turn_grid(beta_, kernels.LOW_TURN_STEP)
    grid.setflags(write=False)
    return grid


def _sides(z_c: float, r: float) -> tuple[int, ...]:
    if z_c >= r:
        return (1,)
    if z_c <= -r:
        return (-1,)
    return (1, -1)


def _selection_key(c: MergeCandidate) -> tuple[int, int, int, float, float]:
    return (c.backward_arcs, c.non_cusp_stops, c.arcs, c.length, -c.merge_deflection)


def _valid(c: MergeCandidate, world: World, limits: Limits) -> bool:
    return not validate(c.path(), world, limits, require_smooth_middle=True)


@lru_cache(maxsize=16)
def _d_of(beta_: float) -> float:
    """``D(beta)`` (:func:`planner.curves.D`), once per ``beta``."""
    return float(D(beta_))


__all__ = [
    "ALPHA_CAP",
]
