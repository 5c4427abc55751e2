"""Direct joins: one smooth piece from a pose at rest into ``G``, without the net.

A goal a few metres from the start is often best reached by a short curve of the
robot's own rather than by the net or a heading line: from the start (or from a cusp of
the start's maneuvers, where the robot is at rest after driving backward) one smooth
forward piece made of lines and Kanayama's cubic spirals that ends at ``G`` with its
heading. Two shapes are solved for in closed form or by a one-dimensional root search:

- **line, spiral, line** (``LTL``): one spiral of deflection ``theta_G - theta_P`` (or
  that less a full turn) of size ``d``, between a line along the pose's heading and a
  line along ``G``'s; for each ``d`` the two line lengths solve a 2 x 2 linear system,
  and the sizes where one of them is zero are solved for too;
- **spiral, line, spiral** (``TLT``): a turn of deflection ``delta_1`` either way, a
  line, and a turn either way that completes the heading change, each spiral of its
  least size (the tightest); the line must be parallel to the heading between them,
  which is a root in ``delta_1``, bracketed on a grid and refined by false position.

Every joint has curvature 0, so the piece is C2; every spiral is at least as large as
``d_min`` (4.13), so it meets ``kappa_max`` and ``kappa_dot_max``; the robot drives the
piece without stopping. Candidates are tried in the order of their cost and each is
validated (clearance, limits, continuity) before it is returned. These joins are our
extension of the thesis, which brings every path onto the net (VI); they compete with
the net's paths and the heading-line paths by cost (``docs/query.md``, "Near goals").

Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numba import njit

from planner.curves.path import Line, LineSpec, Path, Piece, SegmentSpec, SpiralSpec
from planner.curves.spiral import ALPHA_MAX, CubicSpiral, D, d_min
from planner.curves.validator import validate
from planner.endportions.kernels import illinois_step
from planner.geometry import FloatArray, Pose, wrap_angle
from planner.limits import Limits
from planner.query.geodesic import FreeGrid
from planner.world.model import World

__all__ = ["DirectJoin", "Rest", "direct_join", "join_shapes", "least_turn"]

#: Multiples of a spiral's least size tried (the least size first).
SIZE_SCALES = (1.0, 1.3, 1.7, 2.2, 3.0)

#: Step of the grid of first deflections on which the ``TLT`` roots are bracketed [rad].
GRID_STEP = math.radians(3.0)

#: The longest join tried from a pose ``P``: :data:`MAX_STRETCH` times the distance
#: from ``P`` to ``G`` and :data:`MAX_LOOPS` circles of radius ``1 / kappa_max`` (a
#: longer curve of the robot's own is where the net does better).
MAX_STRETCH = 4.0


MAX_LOOPS = 2.0

#: Largest number of candidates :func:`direct_join` validates: they are tried in the
#: order of their cost, and the cheapest clear one is the answer.
MAX_VALIDATED = 16

#: :func:`join_candidates`' grid arguments when there is no grid.
_NO_GRID = (np.zeros(0, dtype=np.bool_), 0.0, 0.0, 1.0, 0, 0)

#: Spacing of the samples that screen a candidate against the walls before it is
#: validated [m] (a sample nearer a wall than r0 rules it out; the validator decides).
_SAMPLE_STEP = 0.05

#: A line shorter than this is left out [m]; one shorter than minus this is infeasible.
_LINE_TOL = 1e-9

#: Largest gap between a join's end and ``G`` [m] / [rad].
_END_TOL = 1e-6

#: A change of the second deflection larger than this between grid neighbours is its
#: wrap-around, not a root [rad].
_WRAP_JUMP = 1.0

#: Points and relative margin of the table of least spiral sizes (:class:`_Tables`).
_TABLE_POINTS = 2048


_TABLE_MARGIN = 1e-3

#: The size scales the ``TLT`` joins try: the first of :data:`SIZE_SCALES`, the least
#: size (the tightest turns; the line between them takes up the rest).
_TLT_SCALES = 1

#: Most refinement steps of a ``TLT`` root, and the width of its bracket at which it
#: stops [rad].
_ROOT_STEPS = 60


_ROOT_TOL = 1e-13


@dataclass(frozen=True)
class Rest:
    """A pose where the robot is at rest at one end of a join without a stop that is
    not a cusp: ``S`` or ``G`` itself, or a cusp reached from ``S`` by ``pieces`` driven
    backward (a start rest), or one from which ``pieces`` back into ``G`` (a goal rest).

    Attributes
    ----------
    pose
        Where the join starts (a start rest) or ends (a goal rest).
    pieces
        The pieces from ``S`` to ``pose``, or from ``pose`` to ``G`` (none at ``S``, ``G``).
    """

    pose: Pose
    pieces: tuple[Piece, ...] = ()

    @cached_property
    def length(self) -> float:
        """Length of :attr:`pieces` [m]."""
        return float(sum(piece.length for piece in self.pieces))

    @cached_property
    def directions(self) -> tuple[int, ...]:
        """Directions of :attr:`pieces`."""
        return tuple(piece.direction for piece in self.pieces)


@dataclass(frozen=True)
class DirectJoin:
    """A validated direct join: the whole path and its cost.

    Attributes
    ----------
    cost
        Its cost under the caller's model.
    pieces
        The rest's prefix, then the one smooth piece into ``G``.
    goal
        The index of the goal rest it ends at, in the caller's ``goals``.
    """

    cost: float
    pieces: tuple[Piece, ...]
    goal: int = 0


@dataclass(frozen=True)
class _Tables:
    """Per deflection ``|alpha|`` on a uniform grid from 0 to ``ALPHA_MAX``
    (:data:`_TABLE_POINTS` points): the size a join gives a spiral (the least size
    raised by :data:`_TABLE_MARGIN`; every solve and its construction use the same
    interpolated sizes) and ``D`` (4.3: size over length)."""

    size: FloatArray
    ratio: FloatArray


@lru_cache(maxsize=16)
def _tables(kappa_max: float, kappa_dot_max: float) -> _Tables:
    grid = np.linspace(0.0, ALPHA_MAX, _TABLE_POINTS)
    ratio = np.asarray(D(grid), dtype=float)
    least = np.array([d_min(float(a), kappa_max, kappa_dot_max) for a in grid])
    return _Tables((1.0 + _TABLE_MARGIN) * least, ratio)


@njit(cache=True, nogil=True)
def _lookup(table: np.ndarray, alpha: float) -> float:
    """Linear interpolation of ``table`` (uniform on [0, ALPHA_MAX]) at ``|alpha|``."""
    x = abs(alpha) / ALPHA_MAX * (table.shape[0] - 1)
    i = min(int(x), table.shape[0] - 2)
    f = x - i
    return table[i] * (1.0 - f) + table[i + 1] * f


@njit(cache=True, nogil=True)
def _tlt_residual(d1: float, s1: float, s2: float, scale: float, px: float, py: float,
                  pth: float, gx: float, gy: float, delta: float, size: np.ndarray
                  ) -> tuple[float, float, float, float, float]:
    """The ``TLT`` join with first deflection ``s1 d1``: the line's offset from the
    heading between the turns (zero at a join), its length, the second deflection's
    magnitude and both sizes."""
    a1 = s1 * d1
    d2 = (s2 * (delta - a1)) % (2.0 * math.pi)
    size1 = scale * _lookup(size, a1)
    size2 = scale * _lookup(size, d2)
    c1 = pth + 0.5 * a1
    phi = pth + a1
    c2 = phi + 0.5 * s2 * d2
    rx = gx - px - size1 * math.cos(c1) - size2 * math.cos(c2)
    ry = gy - py - size1 * math.sin(c1) - size2 * math.sin(c2)
    cross = math.cos(phi) * ry - math.sin(phi) * rx
    along = math.cos(phi) * rx + math.sin(phi) * ry
    return cross, along, d2, size1, size2


#: Columns of :func:`join_candidates`' rows: line, deflection and size of the first
#: spiral, line, deflection and size of the second (0, 0 when there is none), line,
#: and the whole length (approximate: the tabled ``D``) [m] / [rad].
_L1, _A1, _D1, _L2, _A2, _D2, _L3, _LEN = range(8)


@njit(cache=True, nogil=True)
def _open_at(x: float, y: float, open_: np.ndarray, x0: float, y0: float, h: float, nx: int,
             ny: int) -> bool:
    """Whether ``(x, y)`` lies in an open cell of the grid (``FreeGrid``'s arrays)."""
    i = math.floor((x - x0) / h)
    j = math.floor((y - y0) / h)
    if i < 0 or j < 0 or i >= nx or j >= ny:
        return False
    return bool(open_[j * nx + i])


@njit(cache=True, nogil=True)
def _row_open(row: np.ndarray, px: float, py: float, pth: float, ratio: np.ndarray,
              open_: np.ndarray, x0: float, y0: float, h: float, nx: int, ny: int) -> bool:
    """Whether the join of ``row`` from ``(px, py, pth)`` has every point about half a
    cell apart in an open cell (headings in closed form, positions by the midpoint rule:
    a screen, not a proof; the validator decides)."""
    x, y, th = px, py, pth
    ds = 0.5 * h
    parts = ((row[_L1], 0.0), (row[_D1], row[_A1]), (row[_L2], 0.0), (row[_D2], row[_A2]),
             (row[_L3], 0.0))
    if not _open_at(x, y, open_, x0, y0, h, nx, ny):
        return False
    for size, alpha in parts:
        if size <= 0.0:
            continue
        length = size if alpha == 0.0 else size / _lookup(ratio, alpha)
        n = max(1, math.ceil(length / ds))
        step = length / n
        th0 = th
        for k in range(n):
            u = (k + 0.5) / n
            mid = th0 + alpha * u * u * (3.0 - 2.0 * u)
            x += step * math.cos(mid)
            y += step * math.sin(mid)
            if not _open_at(x, y, open_, x0, y0, h, nx, ny):
                return False
        th = th0 + alpha
    return True


@njit(cache=True, nogil=True)
def join_candidates(px: float, py: float, pth: float, gx: float, gy: float, gth: float,
                    size: np.ndarray, ratio: np.ndarray, scales: np.ndarray, n_tlt: int,
                    step: float, alpha_max: float, line_tol: float, iterations: int,
                    root_tol: float, open_: np.ndarray, x0: float, y0: float, h: float,
                    nx: int, ny: int) -> np.ndarray:
    """Every ``LTL`` and ``TLT`` join from ``(px, py, pth)`` into ``(gx, gy, gth)``
    (module docstring), one row each (columns :data:`_L1` ...), unordered; ``size`` and
    ``ratio`` are :class:`_Tables`' columns, ``scales`` the size multiples (the first
    ``n_tlt`` for ``TLT``), ``step`` the root grid's step; a root is refined by at most
    ``iterations`` steps of false position, until its bracket is ``root_tol`` [rad] wide
    or its residual 0. With a grid (``open_`` not empty: ``FreeGrid``'s open cells,
    corner ``x0``, ``y0``, side ``h``, ``nx`` by ``ny``) the joins with a point in a
    closed cell are left out (:func:`_row_open`)."""
    two_pi = 2.0 * math.pi
    delta = gth - pth
    w = (delta + math.pi) % two_pi - math.pi
    vx, vy = gx - px, gy - py
    usx, usy = math.cos(pth), math.sin(pth)
    ugx, ugy = math.cos(gth), math.sin(gth)
    n_grid = int(alpha_max / step)
    cap = 2 * (scales.shape[0] + 2) + 4 * n_tlt * 16
    out = np.zeros((cap, 8))
    m = 0
    # LTL: one spiral of deflection w or w less a full turn.
    for branch in range(2):
        alpha = w if branch == 0 else w - math.copysign(two_pi, w)
        if alpha == 0.0 or abs(alpha) > alpha_max:
            continue
        least = _lookup(size, alpha)
        cx, cy = math.cos(pth + 0.5 * alpha), math.sin(pth + 0.5 * alpha)
        det = usx * ugy - usy * ugx
        det2 = cx * ugy - cy * ugx
        det3 = usx * cy - usy * cx
        for k in range(scales.shape[0] + 2):
            if k < scales.shape[0]:
                if abs(det) <= 1e-9:
                    continue
                d = scales[k] * least
                rx, ry = vx - d * cx, vy - d * cy
                l1 = (rx * ugy - ry * ugx) / det
                l2 = (usx * ry - usy * rx) / det
            elif k == scales.shape[0]:
                if abs(det2) <= 1e-9:
                    continue
                l1 = 0.0
                d = (vx * ugy - vy * ugx) / det2
                l2 = (cx * vy - cy * vx) / det2
            else:
                if abs(det3) <= 1e-9:
                    continue
                l1 = (vx * cy - vy * cx) / det3
                d = (usx * vy - usy * vx) / det3
                l2 = 0.0
            if l1 < -line_tol or l2 < -line_tol or not d >= least or m >= cap:
                continue
            l1, l2 = max(l1, 0.0), max(l2, 0.0)
            out[m, _L1] = l1
            out[m, _A1] = alpha
            out[m, _D1] = d
            out[m, _L2] = l2
            out[m, _LEN] = l1 + d / _lookup(ratio, alpha) + l2
            m += 1
    # TLT: a turn either way, a line, a turn either way; roots in the first deflection.
    for s1 in (1.0, -1.0):
        for s2 in (1.0, -1.0):
            for k in range(n_tlt):
                scale = scales[k]
                f_prev, _, d2_prev, _, _ = _tlt_residual(step, s1, s2, scale, px, py, pth,
                                                         gx, gy, delta, size)
                for g in range(2, n_grid + 1):
                    d1 = g * step
                    f, _, d2, _, _ = _tlt_residual(d1, s1, s2, scale, px, py, pth, gx, gy,
                                                   delta, size)
                    usable = (d2 > 1e-3 * step and d2 <= alpha_max and d2_prev > 1e-3 * step
                              and d2_prev <= alpha_max and abs(d2 - d2_prev) < _WRAP_JUMP)
                    if usable and (f > 0.0) != (f_prev > 0.0) and m < cap:
                        # Illinois false position: the bracket [lo, hi] keeps the sign
                        # change; a side kept twice has its value halved.
                        lo, hi, f_lo, f_hi = d1 - step, d1, f_prev, f
                        side = 0
                        root = 0.5 * (lo + hi)
                        for _ in range(iterations):
                            root = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
                            if not lo < root < hi:
                                root = 0.5 * (lo + hi)
                            f_mid = _tlt_residual(root, s1, s2, scale, px, py, pth, gx, gy,
                                                  delta, size)[0]
                            if f_mid == 0.0 or hi - lo <= root_tol:
                                break
                            lo, f_lo, hi, f_hi, side = illinois_step(root, f_mid, lo, f_lo,
                                                                     hi, f_hi, side)
                        _, along, d2r, size1, size2 = _tlt_residual(
                            root, s1, s2, scale, px, py, pth, gx, gy, delta, size)
                        if along >= -line_tol and 0.0 < d2r <= alpha_max:
                            a1, a2 = s1 * root, s2 * d2r
                            out[m, _A1] = a1
                            out[m, _D1] = size1
                            out[m, _L2] = max(along, 0.0)
                            out[m, _A2] = a2
                            out[m, _D2] = size2
                            out[m, _LEN] = (size1 / _lookup(ratio, a1) + max(along, 0.0)
                                            + size2 / _lookup(ratio, a2))
                            m += 1
                    f_prev, d2_prev = f, d2
    if open_.shape[0] == 0:
        return out[:m]
    keep = np.zeros(m, dtype=np.bool_)
    for i in range(m):
        keep[i] = _row_open(out[i], px, py, pth, ratio, open_, x0, y0, h, nx, ny)
    return out[:m][keep]


def _specs(row: FloatArray, kappa_max: float, kappa_dot_max: float
           ) -> tuple[SegmentSpec, ...] | None:
    """The segment shapes of a :func:`join_candidates` row, None when a spiral breaks a
    bound (the tabled sizes may fall below the least size between the table's points)."""
    out: list[SegmentSpec] = []
    if row[_L1] > _LINE_TOL:
        out.append(LineSpec(float(row[_L1])))
    for a_col, d_col, l_col in ((_A1, _D1, _L2), (_A2, _D2, _L3)):
        alpha, d = float(row[a_col]), float(row[d_col])
        if d > 0.0:
            if not d >= d_min(alpha, kappa_max, kappa_dot_max):
                return None
            out.append(SpiralSpec(CubicSpiral.from_size(d, alpha)))
        if row[l_col] > _LINE_TOL:
            out.append(LineSpec(float(row[l_col])))
    return tuple(out)


def join_shapes(p: Pose, goal: Pose, kappa_max: float, kappa_dot_max: float,
                grid: FreeGrid | None = None) -> FloatArray:
    """Every ``LTL`` and ``TLT`` join from ``p`` into ``goal`` (module docstring), as
    :func:`join_candidates` rows, shortest first; with ``grid``, those that pass its
    screen (:func:`_row_open`), else unchecked against the walls."""
    t = _tables(float(kappa_max), float(kappa_dot_max))
    rows = join_candidates(p.x, p.y, p.theta, goal.x, goal.y, goal.theta, t.size, t.ratio,
                           np.array(SIZE_SCALES), _TLT_SCALES, GRID_STEP, ALPHA_MAX,
                           _LINE_TOL, _ROOT_STEPS, _ROOT_TOL,
                           *(_NO_GRID if grid is None else
                             (grid.open, grid.x0, grid.y0, grid.h, grid.nx, grid.ny)))
    return rows[np.argsort(rows[:, _LEN], kind="stable")]


def least_turn(p: FloatArray, q: FloatArray, limits: Limits) -> FloatArray:
    """Lower bounds on the length [m] of any join from each pose ``p[i]`` into ``q[i]``
    (rows ``x, y, theta``).

    The heading turns by ``a`` at least in all: from ``p``'s heading to that of the chord
    ``p -> q`` or its opposite (somewhere the tangent is parallel to the chord: the
    integral of its cross product with the chord is the chord's with itself, 0) and on
    to ``q``'s, or straight to ``q``'s when the two coincide. Every spiral of deflection
    ``a_i`` is at least ``max(3 a_i / (2 kappa_max), sqrt(6 a_i / kappa_dot_max))``
    long (4.5, 4.7), and the square root of a sum is at most the sum of the square
    roots."""
    def wrapped(x: FloatArray) -> FloatArray:
        return np.abs((x + math.pi) % (2.0 * math.pi) - math.pi)

    a = wrapped(q[:, 2] - p[:, 2])
    moved = np.hypot(q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]) > 0.0
    c = np.arctan2(q[:, 1] - p[:, 1], q[:, 0] - p[:, 0])
    via = np.minimum(wrapped(c - p[:, 2]) + wrapped(q[:, 2] - c),
                     wrapped(c + math.pi - p[:, 2]) + wrapped(q[:, 2] - c - math.pi))
    a = np.where(moved, np.maximum(a, via), a)
    return np.maximum(1.5 * a / limits.kappa_max, np.sqrt(6.0 * a / limits.kappa_dot_max))


def _ends_at(piece: Piece, goal: Pose) -> bool:
    end = piece.end
    return (end.distance_to(goal) <= _END_TOL
            and abs(wrap_angle(end.theta - goal.theta)) <= _END_TOL)


def _screen(piece: Piece, world: World, r0: float) -> bool:
    """Whether ``piece`` may be clear (a necessary test; the validator decides): its
    lines exactly, its spirals at samples :data:`_SAMPLE_STEP` apart."""
    for seg in piece.segments:
        if isinstance(seg, Line):
            end = seg.end(1)
            if not world.segment_is_clear((seg.start.x, seg.start.y), (end.x, end.y), r0):
                return False
            continue
        n = max(2, math.ceil(seg.length / _SAMPLE_STEP) + 1)
        xy = seg.poses(np.linspace(0.0, seg.length, n))[:, :2]
        if not bool(np.all(world.is_clear(xy, r0))):
            return False
    return True


def direct_join(world: World, limits: Limits, starts: Sequence[Rest],
                goals: Sequence[Rest], c2: float, stops_cost: Callable[[Sequence[int]], float],
                cutoff: float = math.inf, grid: FreeGrid | None = None,
                reach: float = math.inf, lower: float = 0.0) -> DirectJoin | None:
    """The cheapest valid direct join from one of ``starts`` into one of ``goals`` that
    costs less than ``cutoff``, or None.

    Parameters
    ----------
    world, limits
        The world and the robot's limits the join is validated in.
    starts, goals
        Where the join may start and end (:class:`Rest`): every pair of a start and a
        goal is tried (the first of each list must be ``S`` and ``G``).
    c2
        Cost per metre of the whole path.
    stops_cost
        The penalties of the stops between pieces of the given directions.
    cutoff
        Only joins cheaper than this are tried.
    grid
        The world's open cells for the robot's disc, if made: a first screen of the
        shapes (:func:`join_shapes`).
    reach
        Pairs of rests further apart than this [m] are not joined.
    lower
        A lower bound on the length of every path from ``S`` to ``G`` [m] (a geodesic
        one, :mod:`planner.query.geodesic`): a join and its rests' pieces are such a
        path, so a pair's join is at least ``lower`` less its rests' pieces long.

    The joins tried are no longer than :data:`MAX_STRETCH` and :data:`MAX_LOOPS` allow;
    at most :data:`MAX_VALIDATED` candidates are validated, in the order of their cost.
    """
    if not starts or not goals or starts[0].pieces or goals[0].pieces:
        raise ValueError("the first start and goal rests must be S and G themselves")
    loop = 2.0 * math.pi / limits.kappa_max
    # Every pair's bound at once (rows: starts, columns: goals), so that pairs out of
    # reach or too dear cost no Python work.
    ps = np.array([[a.pose.x, a.pose.y, a.pose.theta] for a in starts])
    pg = np.array([[b.pose.x, b.pose.y, b.pose.theta] for b in goals])
    len_s = np.array([a.length for a in starts])
    len_g = np.array([b.length for b in goals])
    ia, ib = np.divmod(np.arange(len(starts) * len(goals)), len(goals))
    pa, pb = ps[ia], pg[ib]
    dist = np.hypot(pb[:, 0] - pa[:, 0], pb[:, 1] - pa[:, 1])
    need = lower - len_s[ia] - len_g[ib]
    longest = MAX_STRETCH * dist + MAX_LOOPS * loop
    keep = (dist <= reach) & (need <= longest)
    if not keep.any():
        return None
    ia, ib, pa, pb = ia[keep], ib[keep], pa[keep], pb[keep]
    dist, need, longest = dist[keep], need[keep], longest[keep]
    penalty: dict[tuple[int, ...], float] = {}
    bases = np.empty(ia.size)
    for k, (i, j) in enumerate(zip(ia.tolist(), ib.tolist(), strict=True)):
        dirs = (*starts[i].directions, 1, *goals[j].directions)
        if dirs not in penalty:
            penalty[dirs] = stops_cost(dirs)
        bases[k] = c2 * (len_s[i] + len_g[j]) + penalty[dirs]
    # Best first over the pairs (keyed by a lower bound on any join's cost: at least the
    # distance, the least length of spirals that turn as the join must, and what
    # ``lower`` leaves) and their candidates (keyed by their cost): the candidates are
    # validated in the order of their cost, a pair's made only once a candidate of that
    # cost could come from it.
    low = bases + c2 * np.maximum(np.maximum(dist, need), least_turn(pa, pb, limits))
    heap: list[tuple[float, int, int, FloatArray | None, float]] = [
        (float(low[k]), 0, k, None, float(bases[k]))
        for k in np.flatnonzero(low < cutoff).tolist()]
    heapq.heapify(heap)
    validated = 0
    while heap and validated < MAX_VALIDATED:
        _, _, k, row, base = heapq.heappop(heap)
        a, b = starts[int(ia[k])], goals[int(ib[k])]
        if row is None:
            for i, r in enumerate(join_shapes(a.pose, b.pose, limits.kappa_max,
                                              limits.kappa_dot_max, grid)):
                cost = base + c2 * float(r[_LEN])
                if cost < cutoff and r[_LEN] <= longest[k]:
                    heapq.heappush(heap, (cost, 1 + i, k, r, base))
            continue
        validated += 1
        specs = _specs(row, limits.kappa_max, limits.kappa_dot_max)
        if specs is None:
            continue
        piece = Piece.chain(a.pose, 1, specs, smooth=True)
        cost = base + c2 * piece.length
        if not (cost < cutoff and _ends_at(piece, b.pose)
                and _screen(piece, world, limits.r0)):
            continue
        pieces = (*a.pieces, piece, *b.pieces)
        if not validate(Path(pieces), world, limits, single_smooth=True):
            return DirectJoin(cost, pieces, int(ib[k]))
    return None
