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

At a cusp rest the robot is at rest and its curvature may jump, so there a ``TLT``
turn is a *cusp turn* instead (our construction): an arc of curvature ``kappa_max`` and
the half of a cubic spiral that brings its curvature to 0 within ``kappa_dot_max`` (the
joined departure's), or that half alone, the tightest that turns as far, where the turn
is smaller than the half's own deflection; into a cusp the same, driven in the opposite
order. With ``kappa_max`` 2 and ``kappa_dot_max`` 4 [1/m, 1/m^2] a 90-degree turn is
then 1.12 m long instead of 1.53 m.

Every joint inside the piece has curvature 0 or joins an arc to a half-spiral's peak
(whose curvature rate is 0 there), so the piece is C2; every spiral is at least as
large as ``d_min`` (4.13) and every half meets both bounds, so it keeps ``kappa_max``
and ``kappa_dot_max``; the robot drives the piece without stopping. Candidates are
tried in the order of their cost and each is validated (clearance, limits, continuity)
before it is returned. These joins are our extension of the thesis, which brings every
path onto the net (VI); they compete with the net's paths and the heading-line paths by
cost (``docs/query.md``, "Near goals").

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

from planner.curves.dubins import dubins_lengths
from planner.curves.kernels import spiral_dh
from planner.curves.path import (
    ArcSpec,
    HalfSpiralSegment,
    HalfSpiralSpec,
    Line,
    LineSpec,
    Path,
    Piece,
    SegmentSpec,
    SpiralSpec,
)
from planner.curves.spiral import ALPHA_MAX, CubicSpiral, D, d_min
from planner.curves.validator import validate
from planner.endportions.construction import join_spiral
from planner.endportions.kernels import illinois_step
from planner.errors import InvariantError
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

#: Relative slack of the Dubins bound's radius (a join's curvature is kappa_max at most
#: to rounding).
_DUBINS_SLACK = 1e-9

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
    cusp
        Whether the robot reverses at ``pose`` (the piece next to the join is driven
        backward): the join may then leave it (end at it) on an arc, whose curvature the
        stop lets jump (:class:`_CuspTurn`).
    """

    pose: Pose
    pieces: tuple[Piece, ...] = ()
    cusp: bool = False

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


#: Entries of a cusp turn's parameters (:class:`_CuspTurn`): the deflection of its
#: half-spiral, the arc's radius, the half's length, the end of the falling half (peak to
#: 0) in its start frame and that of the rising half (0 to peak), both turning left, and
#: ``kappa_dot_max``.
_TAU, _RADIUS, _HALF, _HX, _HY, _MX, _MY, _KDOT = range(8)

#: Relative margin of a lone half-spiral's length over the least that meets
#: kappa_dot_max, so that rounding keeps it within the bound.
_HALF_MARGIN = 1e-10


@njit(cache=True, nogil=True)
def _lone_half(a: float, kappa_dot_max: float) -> tuple[float, float, float]:
    """The tightest lone half of a cubic spiral that turns by ``|a|`` [rad], its curvature
    rate at its zero-curvature end ``kappa_dot_max`` [1/m^2]: the whole spiral's size
    and height [m] (deflection ``2 |a|``) and the half's length [m]. The whole spiral is
    ``2 sqrt(3 |a| / kappa_dot_max)`` long (4.7 with ``alpha = 2 |a|``)."""
    full = 2.0 * math.sqrt(3.0 * abs(a) / kappa_dot_max) * (1.0 + _HALF_MARGIN)
    dd, hh = spiral_dh(2.0 * abs(a))
    return full * dd, full * hh, 0.5 * full


@dataclass(frozen=True)
class _CuspTurn:
    """The tightest turn of a join at a cusp, where the robot is at rest and its curvature
    may jump: an arc of curvature ``kappa_max`` then the falling half of the cubic spiral
    that joins it to a line within ``kappa_dot_max`` (leaving a cusp), or the rising half
    then the arc (ending at one): the joined departure's half-spiral
    (:func:`planner.endportions.construction.join_spiral`). Its curvature rate is 0 at the
    peak, so the piece stays C2; it turns by the half's deflection ``tau`` and the arc's
    sweep, any sweep >= 0.

    Attributes
    ----------
    spiral
        The left-turning spiral whose halves the turn uses.
    kappa
        The arc's curvature, the spiral's peak [1/m].
    params
        ``tau``, the arc's radius, the half's length and the ends of the falling and the
        rising half in their start frames (left turns; :data:`_TAU` ...) [rad] / [m].
    """

    spiral: CubicSpiral
    kappa: float
    params: FloatArray

    def specs(self, alpha: float, first: bool) -> tuple[SegmentSpec, ...]:
        """The segment shapes of the turn of signed deflection ``alpha`` [rad]: the arc
        then the falling half (``first``: leaving a cusp), or the rising half then the
        arc."""
        sign = 1.0 if alpha > 0.0 else -1.0
        sweep = abs(alpha) - float(self.params[_TAU])
        if sweep < 0.0:
            size = _lone_half(alpha, float(self.params[_KDOT]))[0]
            return (HalfSpiralSpec(CubicSpiral.from_size(size, 2.0 * alpha), not first),)
        spiral = (self.spiral if sign > 0.0 else
                  CubicSpiral(self.spiral.d, -self.spiral.alpha))
        half = HalfSpiralSpec(spiral, not first)
        arc_length = sweep * float(self.params[_RADIUS])
        if arc_length <= _LINE_TOL:
            return (half,)
        arc = ArcSpec(arc_length, sign * self.kappa)
        return (arc, half) if first else (half, arc)


#: No cusp turn (:func:`join_candidates`' ``turn`` when the robot's has none).
_NO_TURN = np.zeros(0)


@lru_cache(maxsize=16)
def _cusp_turn(kappa_max: float, kappa_dot_max: float) -> _CuspTurn | None:
    spiral = join_spiral(1.0 / kappa_max, kappa_dot_max)
    if spiral is None:
        return None
    origin = Pose(0.0, 0.0, 0.0)
    fall = HalfSpiralSegment(origin, spiral, False).end(1)
    rise = HalfSpiralSegment(origin, spiral, True).end(1)
    params = np.array([0.5 * spiral.alpha, 1.0 / kappa_max, 0.5 * spiral.length, fall.x,
                       fall.y, rise.x, rise.y, kappa_dot_max])
    return _CuspTurn(spiral, kappa_max, params)


@njit(cache=True, nogil=True)
def _lookup(table: np.ndarray, alpha: float) -> float:
    """Linear interpolation of ``table`` (uniform on [0, ALPHA_MAX]) at ``|alpha|``."""
    x = abs(alpha) / ALPHA_MAX * (table.shape[0] - 1)
    i = min(int(x), table.shape[0] - 2)
    f = x - i
    return table[i] * (1.0 - f) + table[i + 1] * f


#: The kinds of a join's turn: a whole cubic spiral, or a cusp turn (:class:`_CuspTurn`).
_SPIRAL, _CUSP = 0.0, 1.0


@njit(cache=True, nogil=True)
def _turn_chord(kind: float, a: float, d: float, first: bool, turn: np.ndarray
                ) -> tuple[float, float]:
    """The chord of a turn of signed deflection ``a`` in the frame of its start heading:
    a cubic spiral of size ``d`` (``kind`` :data:`_SPIRAL`), or a cusp turn, the arc then
    the falling half (``first``: the turn leaves a cusp) or the rising half then the arc
    (it ends at one)."""
    if kind == _SPIRAL:
        return d * math.cos(0.5 * a), d * math.sin(0.5 * a)
    tau, r = turn[_TAU], turn[_RADIUS]
    m = abs(a)
    if m < tau:
        # A lone half: the falling one ends half its chord ahead and its height to the
        # inside of its start (the spiral's middle); the rising one ends at the middle.
        size, height, _ = _lone_half(m, turn[_KDOT])
        if first:
            return 0.5 * size, math.copysign(height, a)
        x = math.cos(m) * 0.5 * size + math.sin(m) * height
        y = math.sin(m) * 0.5 * size - math.cos(m) * height
        return x, math.copysign(y, a)
    beta = m - tau
    ax, ay = r * math.sin(beta), r * (1.0 - math.cos(beta))
    if first:
        cb, sb = math.cos(beta), math.sin(beta)
        x = ax + cb * turn[_HX] - sb * turn[_HY]
        y = ay + sb * turn[_HX] + cb * turn[_HY]
    else:
        ct, st = math.cos(tau), math.sin(tau)
        x = turn[_MX] + ct * ax - st * ay
        y = turn[_MY] + st * ax + ct * ay
    return x, math.copysign(y, a)


@njit(cache=True, nogil=True)
def _turn_length(kind: float, a: float, d: float, ratio: np.ndarray, turn: np.ndarray
                 ) -> float:
    """The length of the turn of :func:`_turn_chord` [m]."""
    if kind == _SPIRAL:
        return d / _lookup(ratio, a)
    if abs(a) < turn[_TAU]:
        return _lone_half(a, turn[_KDOT])[2]
    return (abs(a) - turn[_TAU]) * turn[_RADIUS] + turn[_HALF]


@njit(cache=True, nogil=True)
def _tlt_residual(d1: float, s1: float, s2: float, scale: float, px: float, py: float,
                  pth: float, gx: float, gy: float, delta: float, size: np.ndarray,
                  k1: float, k2: float, turn: np.ndarray
                  ) -> tuple[float, float, float, float, float]:
    """The ``TLT`` join with first deflection ``s1 d1`` and turns of kinds ``k1``, ``k2``
    (:func:`_turn_chord`): the line's offset from the heading between the turns (zero at
    a join), its length, the second deflection's magnitude and both spirals' sizes (0
    for a cusp turn)."""
    a1 = s1 * d1
    d2 = (s2 * (delta - a1)) % (2.0 * math.pi)
    size1 = scale * _lookup(size, a1) if k1 == _SPIRAL else 0.0
    size2 = scale * _lookup(size, d2) if k2 == _SPIRAL else 0.0
    phi = pth + a1
    x1, y1 = _turn_chord(k1, a1, size1, True, turn)
    x2, y2 = _turn_chord(k2, s2 * d2, size2, False, turn)
    c0, s0 = math.cos(pth), math.sin(pth)
    cp, sp = math.cos(phi), math.sin(phi)
    rx = gx - px - (c0 * x1 - s0 * y1) - (cp * x2 - sp * y2)
    ry = gy - py - (s0 * x1 + c0 * y1) - (sp * x2 + cp * y2)
    cross = cp * ry - sp * rx
    along = cp * rx + sp * ry
    return cross, along, d2, size1, size2


#: Columns of :func:`join_candidates`' rows: line, deflection and size of the first
#: turn, line, deflection and size of the second (0, 0 when there is none), line, the
#: kinds of the two turns (:data:`_SPIRAL`, with its size, or :data:`_CUSP`, size 0) and
#: the whole length (approximate: the tabled ``D``) [m] / [rad].
_L1, _A1, _D1, _L2, _A2, _D2, _L3, _K1, _K2, _LEN = range(10)


@njit(cache=True, nogil=True)
def _open_at(x: float, y: float, open_: np.ndarray, x0: float, y0: float, h: float, nx: int,
             ny: int) -> bool:
    """Whether ``(x, y)`` lies in an open cell of the grid (``FreeGrid``'s arrays)."""
    i = math.floor((x - x0) / h)
    j = math.floor((y - y0) / h)
    if i < 0 or j < 0 or i >= nx or j >= ny:
        return False
    return bool(open_[j * nx + i])


#: Heading profiles of the parts :func:`_row_open` walks: a line, a whole cubic spiral,
#: an arc, a spiral's falling half and its rising half.
_P_LINE, _P_SPIRAL, _P_ARC, _P_FALL, _P_RISE = range(5)


@njit(cache=True, nogil=True)
def _heading(shape: int, alpha: float, u: float) -> float:
    """The heading change at the fraction ``u`` of a part of :data:`_P_LINE` ... whose
    deflection is ``alpha`` (a half's: its whole spiral's) [rad]."""
    if shape == _P_SPIRAL:
        return alpha * u * u * (3.0 - 2.0 * u)
    if shape == _P_ARC:
        return alpha * u
    if shape == _P_FALL:
        v = 0.5 + 0.5 * u
        return alpha * (v * v * (3.0 - 2.0 * v) - 0.5)
    if shape == _P_RISE:
        v = 0.5 * u
        return alpha * v * v * (3.0 - 2.0 * v)
    return 0.0


@njit(cache=True, nogil=True)
def _row_parts(row: np.ndarray, ratio: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """The parts of the join of ``row`` in driving order, one row each: length [m],
    deflection [rad] (a half's: its whole spiral's) and profile (:data:`_P_LINE` ...)."""
    out = np.zeros((7, 3))
    m = 0
    for l_col, a_col, d_col, k_col, first in ((_L1, _A1, _D1, _K1, True),
                                              (_L2, _A2, _D2, _K2, False)):
        if row[l_col] > 0.0:
            out[m, 0] = row[l_col]
            m += 1
        alpha = row[a_col]
        if row[k_col] == _SPIRAL:
            if row[d_col] > 0.0:
                out[m, 0], out[m, 1], out[m, 2] = row[d_col] / _lookup(ratio, alpha), alpha, \
                    _P_SPIRAL
                m += 1
            continue
        shape = _P_FALL if first else _P_RISE
        if abs(alpha) < turn[_TAU]:
            out[m, 0], out[m, 1], out[m, 2] = _lone_half(alpha, turn[_KDOT])[2], 2.0 * alpha, \
                shape
            m += 1
            continue
        sweep = math.copysign(abs(alpha) - turn[_TAU], alpha)
        half = math.copysign(2.0 * turn[_TAU], alpha)
        arc = (abs(sweep) * turn[_RADIUS], sweep, _P_ARC)
        halfpart = (turn[_HALF], half, shape)
        for part in ((arc, halfpart) if first else (halfpart, arc)):
            if part[0] > 0.0:
                out[m, 0], out[m, 1], out[m, 2] = part
                m += 1
    if row[_L3] > 0.0:
        out[m, 0] = row[_L3]
        m += 1
    return out[:m]


@njit(cache=True, nogil=True)
def _row_open(row: np.ndarray, px: float, py: float, pth: float, ratio: np.ndarray,
              turn: np.ndarray, open_: np.ndarray, x0: float, y0: float, h: float, nx: int,
              ny: int) -> bool:
    """Whether the join of ``row`` from ``(px, py, pth)`` has every point about half a
    cell apart in an open cell (headings in closed form, positions by the midpoint rule:
    a screen, not a proof; the validator decides)."""
    x, y, th = px, py, pth
    ds = 0.5 * h
    if not _open_at(x, y, open_, x0, y0, h, nx, ny):
        return False
    parts = _row_parts(row, ratio, turn)
    for p in range(parts.shape[0]):
        length, alpha, shape = parts[p, 0], parts[p, 1], int(parts[p, 2])
        n = max(1, math.ceil(length / ds))
        step = length / n
        th0 = th
        for k in range(n):
            mid = th0 + _heading(shape, alpha, (k + 0.5) / n)
            x += step * math.cos(mid)
            y += step * math.sin(mid)
            if not _open_at(x, y, open_, x0, y0, h, nx, ny):
                return False
        th = th0 + _heading(shape, alpha, 1.0)
    return True


@njit(cache=True, nogil=True)
def _chord_max(kind: float, scale: float, size_max: float, turn: np.ndarray) -> float:
    """An upper bound on the chord of any turn of ``kind`` (:func:`_turn_chord`) [m]: a
    spiral's chord is its size; a cusp turn's is at most the arc's diameter and the
    half's length (a chord is no longer than its curve; a lone half is no longer than
    the half)."""
    if kind == _SPIRAL:
        return scale * size_max
    half = max(turn[_HALF], _lone_half(turn[_TAU], turn[_KDOT])[2])
    return 2.0 * turn[_RADIUS] + half * (1.0 + 1e-9)


@njit(cache=True, nogil=True)
def _line_window(vx: float, vy: float, chords: float, line_tol: float, step: float
                 ) -> float:
    """The half-width [rad] of the headings about that of ``(vx, vy)`` (from the pose
    to the goal) where a ``TLT`` join's line may lie, its turns' chords at most
    ``chords`` long; pi where it may lie anywhere.

    At a join the goal is reached by the first chord, the line (``L >= 0`` along its
    heading ``phi``) and the second chord: ``v = L u_phi + e`` with ``|e| <= chords``.
    The component of ``v`` across ``u_phi`` is that of ``e``, and with ``|v| > |e|`` the
    angle is acute (else ``|v|^2 < |e|^2 - L^2``): so ``phi`` lies within
    ``asin(chords / |v|)`` of ``v``'s heading. Two grid steps more keep both ends of
    every root's bracket inside (the root search sees the same brackets)."""
    reach = chords + line_tol + 1e-9
    dist = math.hypot(vx, vy)
    if dist <= reach:
        return math.pi
    return math.asin(reach / dist) + 2.0 * step


@njit(cache=True, nogil=True)
def _tlt_roots(out: np.ndarray, m: int, cap: int, s1: float, s2: float, scale: float,
               k1: float, k2: float, px: float, py: float,
               pth: float, gx: float, gy: float, delta: float, size: np.ndarray,
               ratio: np.ndarray, turn: np.ndarray, step: float, n_grid: int,
               alpha_max: float, line_tol: float, iterations: int, root_tol: float,
               psi: float, window: float) -> int:
    """The ``TLT`` joins of one choice of sides, size scale and turn kinds written to
    ``out`` from row ``m`` (:func:`join_candidates`); the rows written to. Only the grid
    points whose line heading lies within ``window`` of ``psi`` [rad] are searched (all
    of them for a window of pi or more: :func:`_line_window`)."""
    two_pi = 2.0 * math.pi
    f_prev, d2_prev = 0.0, 0.0
    have_prev = False
    for g in range(1, n_grid + 1):
        d1 = g * step
        if window < math.pi and abs((pth + s1 * d1 - psi + math.pi) % two_pi
                                    - math.pi) > window:
            have_prev = False
            continue
        f, _, d2, _, _ = _tlt_residual(d1, s1, s2, scale, px, py, pth, gx, gy, delta, size,
                                       k1, k2, turn)
        if not have_prev:
            f_prev, d2_prev, have_prev = f, d2, True
            continue
        usable = (d2 > 1e-3 * step and d2 <= alpha_max and d2_prev > 1e-3 * step
                  and d2_prev <= alpha_max and abs(d2 - d2_prev) < _WRAP_JUMP)
        if usable and (f > 0.0) != (f_prev > 0.0) and m < cap:
            # Illinois false position: the bracket [lo, hi] keeps the sign change; a side
            # kept twice has its value halved.
            lo, hi, f_lo, f_hi = d1 - step, d1, f_prev, f
            side = 0
            root = 0.5 * (lo + hi)
            for _ in range(iterations):
                root = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
                if not lo < root < hi:
                    root = 0.5 * (lo + hi)
                f_mid = _tlt_residual(root, s1, s2, scale, px, py, pth, gx, gy, delta,
                                      size, k1, k2, turn)[0]
                if f_mid == 0.0 or hi - lo <= root_tol:
                    break
                lo, f_lo, hi, f_hi, side = illinois_step(root, f_mid, lo, f_lo, hi, f_hi,
                                                         side)
            _, along, d2r, size1, size2 = _tlt_residual(root, s1, s2, scale, px, py, pth,
                                                        gx, gy, delta, size, k1, k2, turn)
            if along >= -line_tol and 0.0 < d2r <= alpha_max:
                a1, a2 = s1 * root, s2 * d2r
                out[m, _A1] = a1
                out[m, _D1] = size1
                out[m, _L2] = max(along, 0.0)
                out[m, _A2] = a2
                out[m, _D2] = size2
                out[m, _K1] = k1
                out[m, _K2] = k2
                out[m, _LEN] = (_turn_length(k1, a1, size1, ratio, turn) + max(along, 0.0)
                                + _turn_length(k2, a2, size2, ratio, turn))
                m += 1
        f_prev, d2_prev = f, d2
    return m


@njit(cache=True, nogil=True)
def join_candidates(px: float, py: float, pth: float, gx: float, gy: float, gth: float,
                    size: np.ndarray, ratio: np.ndarray, scales: np.ndarray, n_tlt: int,
                    step: float, alpha_max: float, line_tol: float, iterations: int,
                    root_tol: float, turn: np.ndarray, cusp_a: bool, cusp_b: bool,
                    open_: np.ndarray, x0: float, y0: float, h: float, nx: int, ny: int,
                    windowed: bool = True) -> np.ndarray:
    """Every ``LTL`` and ``TLT`` join from ``(px, py, pth)`` into ``(gx, gy, gth)``
    (module docstring), one row each (columns :data:`_L1` ...), unordered; ``size`` and
    ``ratio`` are :class:`_Tables`' columns, ``scales`` the size multiples (the first
    ``n_tlt`` for ``TLT``), ``step`` the root grid's step; a root is refined by at most
    ``iterations`` steps of false position, until its bracket is ``root_tol`` [rad] wide
    or its residual 0. ``cusp_a`` (``cusp_b``): the join leaves (ends at) a cusp, so
    its first (second) ``TLT`` turn is a cusp turn of parameters ``turn``
    (:class:`_CuspTurn`), the tightest of its deflection. With a grid (``open_`` not
    empty: ``FreeGrid``'s open cells,
    corner ``x0``, ``y0``, side ``h``, ``nx`` by ``ny``) the joins with a point in a
    closed cell are left out (:func:`_row_open`). ``windowed``: the ``TLT`` roots are
    searched only where a join's line can point (:func:`_line_window`; the same rows)."""
    two_pi = 2.0 * math.pi
    delta = gth - pth
    w = (delta + math.pi) % two_pi - math.pi
    vx, vy = gx - px, gy - py
    usx, usy = math.cos(pth), math.sin(pth)
    ugx, ugy = math.cos(gth), math.sin(gth)
    n_grid = int(alpha_max / step)
    cap = 2 * (scales.shape[0] + 2) + 16 * n_tlt * 16
    out = np.zeros((cap, _LEN + 1))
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
    # TLT: a turn either way, a line, a turn either way; roots in the first deflection,
    # searched where the line can point (_line_window).
    size_max = size.max()
    psi = math.atan2(vy, vx)
    # A turn next to a cusp is a cusp turn: no spiral of the same deflection is shorter.
    for k1 in (_SPIRAL, _CUSP):
        if (k1 == _CUSP) != cusp_a:
            continue
        for k2 in (_SPIRAL, _CUSP):
            if (k2 == _CUSP) != cusp_b:
                continue
            for s1 in (1.0, -1.0):
                for s2 in (1.0, -1.0):
                    for k in range(n_tlt if k1 == _SPIRAL or k2 == _SPIRAL else 1):
                        chords = (_chord_max(k1, scales[k], size_max, turn)
                                  + _chord_max(k2, scales[k], size_max, turn))
                        window = (_line_window(vx, vy, chords, line_tol, step) if windowed
                                  else math.pi)
                        m = _tlt_roots(out, m, cap, s1, s2, scales[k], k1, k2, px,
                                       py, pth, gx, gy, delta, size, ratio, turn, step,
                                       n_grid, alpha_max, line_tol, iterations, root_tol,
                                       psi, window)
    if open_.shape[0] == 0:
        return out[:m]
    keep = np.zeros(m, dtype=np.bool_)
    for i in range(m):
        keep[i] = _row_open(out[i], px, py, pth, ratio, turn, open_, x0, y0, h, nx, ny)
    return out[:m][keep]


def _specs(row: FloatArray, kappa_max: float, kappa_dot_max: float
           ) -> tuple[SegmentSpec, ...] | None:
    """The segment shapes of a :func:`join_candidates` row, None when a spiral breaks a
    bound (the tabled sizes may fall below the least size between the table's points)."""
    out: list[SegmentSpec] = []
    if row[_L1] > _LINE_TOL:
        out.append(LineSpec(float(row[_L1])))
    for a_col, d_col, k_col, l_col, first in ((_A1, _D1, _K1, _L2, True),
                                              (_A2, _D2, _K2, _L3, False)):
        alpha, d = float(row[a_col]), float(row[d_col])
        if row[k_col] == _CUSP:
            turn = _cusp_turn(float(kappa_max), float(kappa_dot_max))
            if turn is None:
                # join_shapes asks for cusp turns only where the robot has one.
                raise InvariantError("a cusp turn in a join of a robot that has none")
            out.extend(turn.specs(alpha, first))
        elif d > 0.0:
            if not d >= d_min(alpha, kappa_max, kappa_dot_max):
                return None
            out.append(SpiralSpec(CubicSpiral.from_size(d, alpha)))
        if row[l_col] > _LINE_TOL:
            out.append(LineSpec(float(row[l_col])))
    return tuple(out)


def join_shapes(p: Pose, goal: Pose, kappa_max: float, kappa_dot_max: float,
                grid: FreeGrid | None = None, cusps: tuple[bool, bool] = (False, False)
                ) -> FloatArray:
    """Every ``LTL`` and ``TLT`` join from ``p`` into ``goal`` (module docstring), as
    :func:`join_candidates` rows, shortest first; with ``grid``, those that pass its
    screen (:func:`_row_open`), else unchecked against the walls. ``cusps``: whether the
    robot reverses at ``p`` and at ``goal`` (the ``TLT`` turns there may be cusp turns,
    :class:`_CuspTurn`)."""
    t = _tables(float(kappa_max), float(kappa_dot_max))
    turn = _cusp_turn(float(kappa_max), float(kappa_dot_max))
    rows = join_candidates(p.x, p.y, p.theta, goal.x, goal.y, goal.theta, t.size, t.ratio,
                           np.array(SIZE_SCALES), _TLT_SCALES, GRID_STEP, ALPHA_MAX,
                           _LINE_TOL, _ROOT_STEPS, _ROOT_TOL,
                           _NO_TURN if turn is None else turn.params,
                           turn is not None and cusps[0], turn is not None and cusps[1],
                           *(_NO_GRID if grid is None else
                             (grid.open, grid.x0, grid.y0, grid.h, grid.nx, grid.ny)))
    return rows[np.argsort(rows[:, _LEN], kind="stable")]


def least_turn(p: FloatArray, q: FloatArray, limits: Limits,
               cusp: FloatArray | None = None) -> FloatArray:
    """Lower bounds on the length [m] of any join from each pose ``p[i]`` into ``q[i]``
    (rows ``x, y, theta``); ``cusp[i]``: the join leaves or ends at a cusp.

    The heading turns by ``a`` at least in all: from ``p``'s heading to that of the chord
    ``p -> q`` or its opposite (somewhere the tangent is parallel to the chord: the
    integral of its cross product with the chord is the chord's with itself, 0) and on
    to ``q``'s, or straight to ``q``'s when the two coincide. Every spiral of deflection
    ``a_i`` is at least ``max(3 a_i / (2 kappa_max), sqrt(6 a_i / kappa_dot_max))``
    long (4.5, 4.7), and the square root of a sum is at most the sum of the square
    roots. A join at a cusp may turn on cusp turns instead (:class:`_CuspTurn`), and the
    turns of a join are at least as long as one cusp turn by ``a``: a cusp turn by ``x``
    is ``x / kappa_max + e(x)`` long, where ``e``, 0 at 0, is concave up to the
    half-spiral's deflection ``tau`` and constant beyond it, so that ``e(x) + e(y) >=
    e(x + y)``; and a spiral is no shorter than the cusp turn of its deflection."""
    def wrapped(x: FloatArray) -> FloatArray:
        return np.abs((x + math.pi) % (2.0 * math.pi) - math.pi)

    a = wrapped(q[:, 2] - p[:, 2])
    moved = np.hypot(q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]) > 0.0
    c = np.arctan2(q[:, 1] - p[:, 1], q[:, 0] - p[:, 0])
    via = np.minimum(wrapped(c - p[:, 2]) + wrapped(q[:, 2] - c),
                     wrapped(c + math.pi - p[:, 2]) + wrapped(q[:, 2] - c - math.pi))
    a = np.where(moved, np.maximum(a, via), a)
    spirals = np.maximum(1.5 * a / limits.kappa_max, np.sqrt(6.0 * a / limits.kappa_dot_max))
    turn = _cusp_turn(float(limits.kappa_max), float(limits.kappa_dot_max))
    if cusp is None or turn is None:
        return spirals
    tau = float(turn.params[_TAU])
    lone = np.sqrt(3.0 * np.minimum(a, tau) / limits.kappa_dot_max)
    cusps = np.where(a < tau, lone, (a - tau) / limits.kappa_max + float(turn.params[_HALF]))
    return np.where(cusp, cusps, spirals)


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
    # Best first over the pairs (keyed by a lower bound on any join's cost: at least
    # Dubins' shortest forward path of curvature kappa_max, which a join is one of, the
    # least length of the turns the join must make, and what ``lower`` leaves) and their
    # candidates (keyed by their cost): the candidates are validated in the order of
    # their cost, a pair's made only once a candidate of that cost could come from it.
    cusp = (np.array([a.cusp for a in starts])[ia]) | (np.array([b.cusp for b in goals])[ib])
    dubins = dubins_lengths(pa, pb, (1.0 - _DUBINS_SLACK) / limits.kappa_max)
    low = bases + c2 * np.maximum(np.maximum(dubins, need), least_turn(pa, pb, limits, cusp))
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
                                              limits.kappa_dot_max, grid,
                                              (a.cusp, b.cusp))):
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
