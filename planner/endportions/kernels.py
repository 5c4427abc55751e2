"""Compiled kernels of the merges (numba, nopython).

The geometry of one merging deflection (:func:`merge_point`, :func:`merge_geometry`; the
smooth and the joined departures', :func:`smooth_point`, :func:`join_point`), the
exact checks of a construction (:func:`merge_checks`), a level's triples
(:func:`level_triples`), their first descents (:func:`first_orders`) and screens
(:func:`screen_merges`), the deflections a solution range's descent stops at
(:func:`range_search`, :func:`range_searches`), and the clear sweep of a maneuvering
circle (:func:`circle_extent`). The three kernels over a level's rows run them in
parallel (launch under :data:`planner.parallel.LAUNCH_LOCK`). Conventions as in
:mod:`planner.curves.kernels`; the tests check each against the plain search.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from planner.curves.kernels import (
    TOUCH,
    TWO_PI,
    psd,
    region_clear,
    segment_closer,
    spiral_dh,
    spiral_region,
)

#: Spiral checks: the answer, or that the given walls do not cover the question.
CLEAR, BLOCKED, NOT_COVERED = 0, 1, 2


#: Merge checks (:func:`merge_checks`): pass, tangent line blocked, final spiral blocked,
#: walls do not cover the question.
PASS, LINE_BLOCKED, SPIRAL_BLOCKED, UNCOVERED = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def _covers(x: float, y: float, rho: float, px: float, py: float, cover: float) -> bool:
    return math.hypot(x - px, y - py) + rho <= cover


@njit(cache=True, nogil=True)
def _spiral_disc(x: float, y: float, theta: float, radius: float, alpha: float
                 ) -> tuple[np.ndarray, bool, float, float, float, float, float, float, float,
                            float]:
    """The spiral's region (:func:`spiral_region` of ``CubicSpiral.from_radius(radius,
    alpha)``) and a disc holding it: its vertices' centroid and the reach from there."""
    d = 2.0 * radius * math.sin(0.5 * abs(alpha))
    v, has_arc, cx, cy, rr, st, sw = spiral_region(x, y, theta, d, alpha)
    k = v.shape[0]
    mx = 0.0
    my = 0.0
    for i in range(k):
        mx += v[i, 0]
        my += v[i, 1]
    mx /= k
    my /= k
    reach = 0.0
    for i in range(k):
        reach = max(reach, math.hypot(v[i, 0] - mx, v[i, 1] - my))
    if has_arc:
        reach = max(reach, math.hypot(cx - mx, cy - my) + rr)
    return v, has_arc, cx, cy, rr, st, sw, mx, my, reach


@njit(cache=True, nogil=True)
def spiral_clear(x: float, y: float, theta: float, radius: float, alpha: float,
                 wa: np.ndarray, wb: np.ndarray, px: float, py: float, cover: float,
                 r0: float) -> int:
    """Whether BR2 of the spiral circumscribing the circle of ``radius`` with deflection
    ``alpha`` (``CubicSpiral.from_radius``), placed at ``(x, y, theta)``, keeps ``r0``
    from the walls: :data:`CLEAR`, :data:`BLOCKED`, or :data:`NOT_COVERED` when the walls
    (those within ``cover`` of ``p``) do not hold every wall within ``r0`` of the region.
    """
    v, has_arc, cx, cy, rr, st, sw, mx, my, reach = _spiral_disc(x, y, theta, radius, alpha)
    if not _covers(mx, my, reach + r0, px, py, cover):
        return NOT_COVERED
    return CLEAR if region_clear(v, has_arc, cx, cy, rr, st, sw, wa, wb, r0) else BLOCKED


@njit(cache=True, nogil=True)
def _line_blocked(qx: float, qy: float, q2x: float, q2y: float, segment: bool,
                  wa: np.ndarray, wb: np.ndarray, r0: float) -> bool:
    """Whether a wall comes within ``r0`` of the line's ends ``q``, ``q2`` or, for a
    ``segment``, of the line, in one pass that stops at the first: only walls whose box
    meets the line's box grown by ``r0`` can."""
    lox = min(qx, q2x) - r0
    loy = min(qy, q2y) - r0
    hix = max(qx, q2x) + r0
    hiy = max(qy, q2y) + r0
    for j in range(wa.shape[0]):
        ax = wa[j, 0]
        ay = wa[j, 1]
        bx = wb[j, 0]
        by = wb[j, 1]
        if (min(ax, bx) > hix or max(ax, bx) < lox or min(ay, by) > hiy
                or max(ay, by) < loy):
            continue
        if psd(qx, qy, ax, ay, bx, by) < r0 or psd(q2x, q2y, ax, ay, bx, by) < r0:
            return True
        if segment and segment_closer(qx, qy, q2x, q2y, ax, ay, bx, by, r0):
            return True
    return False


@njit(cache=True, nogil=True)
def merge_checks(qx: float, qy: float, psi: float, lam: float, radius: float,
                 alpha: float, wa: np.ndarray, wb: np.ndarray,
                 px: float, py: float, cover: float, r0: float, min_length: float) -> int:
    """The exact checks of a merge construction (``planner.endportions.construction._passes``).

    The tangent line leaves ``q`` (on a clear maneuvering arc, so in free space) with
    heading ``psi`` for ``lam`` [m] to ``q2``; the final spiral of signed deflection
    ``alpha`` circumscribes the circle of ``radius`` from ``q2``. Checks, in this order:
    the line's ends keep ``r0``, the line keeps ``r0`` (unless shorter than
    ``min_length``), the final spiral's BR2 keeps ``r0``; a line that keeps ``r0`` from
    every wall crosses none, so it lies in free space with ``q``. Returns
    :data:`PASS`, :data:`LINE_BLOCKED`, :data:`SPIRAL_BLOCKED` or :data:`UNCOVERED`
    (walls within ``cover`` of ``p`` do not answer one of the questions; a given wall
    within ``r0`` of the line blocks it whatever the cover). The walls are scanned in
    their order, which callers make nearest to ``p`` first: the blocking wall is most
    often one of the first.
    """
    q2x = qx + lam * math.cos(psi)
    q2y = qy + lam * math.sin(psi)
    if not (_covers(qx, qy, r0, px, py, cover) and _covers(q2x, q2y, r0, px, py, cover)):
        return UNCOVERED
    # The line first (most tries fail there). A wall found blocks the line whatever the
    # cover (it is a wall).
    segment = lam > min_length
    if _line_blocked(qx, qy, q2x, q2y, segment, wa, wb, r0):
        return LINE_BLOCKED
    if segment:
        hx = 0.5 * (qx + q2x)
        hy = 0.5 * (qy + q2y)
        if not _covers(hx, hy, 0.5 * math.hypot(q2x - qx, q2y - qy) + r0, px, py, cover):
            return UNCOVERED
    v, has_arc, cx, cy, rr, st, sw, mx, my, reach = _spiral_disc(q2x, q2y, psi, radius, alpha)
    if not _covers(mx, my, reach + r0, px, py, cover):
        return UNCOVERED
    # region_clear skips the walls whose box stays r0 from the region's.
    if not region_clear(v, has_arc, cx, cy, rr, st, sw, wa, wb, r0):
        return SPIRAL_BLOCKED
    return PASS


@njit(cache=True, nogil=True)
def _merge_point(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
                 extent: float, sigma: float, t_lo: float, phi: float, e0x: float,
                 e0y: float, ux: float, uy: float, nx: float, ny: float, length: float,
                 alpha: float, sa: float, ca: float
                 ) -> tuple[float, float, float, float, float, float, bool]:
    """The merge construction of deflection ``alpha`` (``sa``, ``ca`` its sine and cosine)
    from the arc's circle (centre ``c``, radius ``r``, ``mode``, direction ``dirn``, start
    heading ``theta``, ``extent``) into the directed spine (start ``e0``, heading ``phi``,
    unit ``u``, normal ``n``) with final side ``sigma``, as ``planner.endportions.
    _geometry``: ``psi``, ``q``, ``lam`` (clipped at 0), ``t``, ``delta`` and whether it
    exists (line of length >= 0, ``S1`` within ``[t_lo, length]``, departure within the
    extent)."""
    psi = phi - sigma * alpha
    # The point of the circle with robot heading psi: the centre lies mode * r to its left.
    qx = cx + mode * r * math.sin(psi)
    qy = cy - mode * r * math.cos(psi)
    rx = qx - e0x
    ry = qy - e0y
    z_q = rx * nx + ry * ny
    t_q = rx * ux + ry * uy
    lam = (sigma * z_q - r * (1.0 - ca)) / sa
    t = t_q + lam * ca + r * sa
    delta = ((psi - theta) * dirn * mode) % TWO_PI
    if delta > TWO_PI - 1e-9:
        # A departure a rounding error short of a full turn is no turn at all.
        delta = 0.0
    ok = lam >= -1e-12 and t >= t_lo and t <= length and delta <= extent
    return psi, qx, qy, max(lam, 0.0), t, delta, ok


@njit(cache=True, nogil=True)
def merge_point(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
                extent: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
                ux: float, uy: float, nx: float, ny: float, length: float, alpha: float
                ) -> tuple[float, float, float, float, float, float, bool]:
    """:func:`_merge_point` of one deflection ``alpha`` [rad]."""
    return _merge_point(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y, ux,
                        uy, nx, ny, length, alpha, math.sin(alpha), math.cos(alpha))


@njit(cache=True, nogil=True)
def _merge_ok(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
              extent: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
              ux: float, uy: float, nx: float, ny: float, length: float, alpha: float,
              sa: float, ca: float, sp: float, cp: float) -> bool:
    """``ok`` of :func:`_merge_point`, for the feasibility scans: the departure's extent
    is decided first (no sine or cosine), and the sine and cosine of ``psi = phi - sigma
    alpha`` come from those of ``phi`` (``sp``, ``cp``) and ``alpha`` by the addition
    formulas (equal to rounding)."""
    psi = phi - sigma * alpha
    delta = ((psi - theta) * dirn * mode) % TWO_PI
    if delta > TWO_PI - 1e-9:
        delta = 0.0
    if not delta <= extent:
        return False
    s_psi = sp * ca - sigma * cp * sa
    c_psi = cp * ca + sigma * sp * sa
    qx = cx + mode * r * s_psi
    qy = cy - mode * r * c_psi
    rx = qx - e0x
    ry = qy - e0y
    lam = (sigma * (rx * nx + ry * ny) - r * (1.0 - ca)) / sa
    t = rx * ux + ry * uy + lam * ca + r * sa
    return lam >= -1e-12 and t >= t_lo and t <= length


@njit(cache=True, nogil=True)
def merge_geometry(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
                   extent: float, sigma: float, t_lo: float, phi: float, e0x: float,
                   e0y: float, ux: float, uy: float, nx: float, ny: float, length: float,
                   alphas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                np.ndarray, np.ndarray, np.ndarray,
                                                np.ndarray]:
    """:func:`_merge_point` for each of ``alphas``: arrays ``psi``, ``qx``, ``qy``,
    ``lam``, ``t``, ``delta``, ``ok``."""
    m = alphas.shape[0]
    psi = np.empty(m)
    qx = np.empty(m)
    qy = np.empty(m)
    lam = np.empty(m)
    t = np.empty(m)
    delta = np.empty(m)
    ok = np.empty(m, dtype=np.bool_)
    for k in range(m):
        a = alphas[k]
        psi[k], qx[k], qy[k], lam[k], t[k], delta[k], ok[k] = _merge_point(
            r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y, ux, uy, nx, ny,
            length, a, math.sin(a), math.cos(a))
    return psi, qx, qy, lam, t, delta, ok


#: Relative margin on the size of a departure spiral below beta, so that rounding never
#: puts its curvature rate above kappa_dot_max (the validator allows 1e-9).
_KDOT_MARGIN = 1e-10


#: Most sub-spirals a departure sequence is split into (proposition 4.11).
MAX_SUBSPIRALS = 8


#: :func:`departure_count`'s answer when neither wall set covers a question.
COUNT_UNANSWERED = -1


@njit(cache=True, nogil=True)
def departure_size(delta: float, r: float, beta: float, kdot: float) -> float:
    """Size ``d`` [m] of the spiral a smooth departure of deflection ``delta`` [rad] starts
    with: for ``delta >= beta`` the chord of the maneuvering circle of radius ``r``
    (``r_min``: its spirals meet both limits), below ``beta`` the least size that meets
    ``kappa_dot_max`` (4.12, ``D(delta) sqrt(6 delta / kdot)``), whose inscribing circle
    is larger than ``r`` (it meets kappa_max too: 4.11 needs less)."""
    if delta >= beta:
        return 2.0 * r * math.sin(0.5 * delta)
    return spiral_dh(delta)[0] * math.sqrt(6.0 * delta / kdot) * (1.0 + _KDOT_MARGIN)


#: Smallest final turn of a smooth or joined merge (step 6.4), as a fraction of beta
#: (``docs/endportions.md``, "Final turns below beta": there the final spiral is the least
#: one that meets kappa_dot_max). Smaller turns put ``S1`` ever further along the spine,
#: beyond the places the larger turns have tried.
LOW_TURN_FRACTION = 0.5


#: Grid step of those final turns below beta [rad] (the descent refines by bisection).
LOW_TURN_STEP = math.radians(2.0)


#: Most tries of a descent below beta: a fallback where every try from beta up failed,
#: so fewer than the first descent's (the first four, then spread; at least five).
LOW_TURN_TRIES = 6


@njit(cache=True, nogil=True)
def final_radius(alpha: float, r: float, beta: float, kdot: float) -> float:
    """Radius [m] of the circle a final spiral of deflection ``alpha`` [rad]
    circumscribes: the ``r_min`` circle ``r`` from ``beta`` up (VI.E.2), and below
    ``beta`` the larger circle of the least spiral that meets kappa_dot_max
    (:func:`departure_size`, 4.12 and 4.16), which is ``r`` again at ``beta``."""
    a = abs(alpha)
    if a >= beta:
        return r
    return departure_size(a, r, beta, kdot) / (2.0 * math.sin(0.5 * a))


@njit(cache=True, nogil=True)
def low_turn_grid(beta: float, step: float) -> np.ndarray:
    """The merging deflections below ``beta`` that step 6.4's descents (smooth and joined
    merges) scan when none from ``beta`` up passes [rad]: descending by ``step`` from
    ``beta - step`` to :data:`LOW_TURN_FRACTION` of ``beta``, its last point."""
    floor = LOW_TURN_FRACTION * beta
    n_low = max(math.ceil((beta - floor) / step) - 1, 0)
    out = np.empty(n_low + 1)
    for j in range(n_low):
        out[j] = beta - (j + 1) * step
    out[n_low] = floor
    return out


@njit(cache=True, nogil=True)
def _smooth_point(r: float, cx: float, cy: float, mode: float, theta: float, sx: float,
                  sy: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
                  ux: float, uy: float, nx: float, ny: float, length: float, alpha: float,
                  sa: float, ca: float, beta: float, kdot: float, min_length: float
                  ) -> tuple[float, float, float, float, float, float, bool]:
    """The smooth merge of deflection ``alpha`` from a forward arc's start ``s = (sx, sy,
    theta)`` (``docs/endportions.md``, "Smooth departures"): the departure spiral(s) of
    deflection ``delta`` (turning with the arc's ``mode``) end at ``q`` with heading
    ``psi = phi - sigma alpha``; ``q`` is the point of the arc's circle for ``delta >=
    beta`` (a spiral or a sequence of sub-spirals on it) and the end of the spiral of
    :func:`departure_size` below it. The final spiral circumscribes the circle of
    :func:`final_radius`. Then as :func:`_merge_point`: ``psi``, ``q``, ``lam``, ``t``,
    ``delta`` and whether the construction exists (``lam >= 0``, ``S1`` within ``[t_lo,
    length]``; the departure's clearance is :func:`departure_count`'s)."""
    psi = phi - sigma * alpha
    delta = ((psi - theta) * mode) % TWO_PI
    if delta > TWO_PI - 1e-9:
        delta = 0.0
    if not delta * r > min_length:
        qx = sx
        qy = sy
    elif delta < beta:
        d = departure_size(delta, r, beta, kdot)
        h = theta + mode * 0.5 * delta
        qx = sx + d * math.cos(h)
        qy = sy + d * math.sin(h)
    else:
        qx = cx + mode * r * math.sin(psi)
        qy = cy - mode * r * math.cos(psi)
    rx = qx - e0x
    ry = qy - e0y
    z_q = rx * nx + ry * ny
    t_q = rx * ux + ry * uy
    r_f = final_radius(alpha, r, beta, kdot)
    lam = (sigma * z_q - r_f * (1.0 - ca)) / sa
    t = t_q + lam * ca + r_f * sa
    ok = lam >= -1e-12 and t >= t_lo and t <= length
    return psi, qx, qy, max(lam, 0.0), t, delta, ok


@njit(cache=True, nogil=True)
def smooth_point(r: float, cx: float, cy: float, mode: float, theta: float, sx: float,
                 sy: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
                 ux: float, uy: float, nx: float, ny: float, length: float, alpha: float,
                 beta: float, kdot: float, min_length: float
                 ) -> tuple[float, float, float, float, float, float, bool]:
    """:func:`_smooth_point` of one deflection ``alpha`` [rad]."""
    return _smooth_point(r, cx, cy, mode, theta, sx, sy, sigma, t_lo, phi, e0x, e0y, ux, uy,
                         nx, ny, length, alpha, math.sin(alpha), math.cos(alpha), beta,
                         kdot, min_length)


@njit(cache=True, nogil=True)
def smooth_geometry(r: float, cx: float, cy: float, mode: float, theta: float, sx: float,
                    sy: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
                    ux: float, uy: float, nx: float, ny: float, length: float,
                    alphas: np.ndarray, beta: float, kdot: float, min_length: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                               np.ndarray, np.ndarray]:
    """:func:`_smooth_point` for each of ``alphas`` (arrays as :func:`merge_geometry`)."""
    m = alphas.shape[0]
    psi = np.empty(m)
    qx = np.empty(m)
    qy = np.empty(m)
    lam = np.empty(m)
    t = np.empty(m)
    delta = np.empty(m)
    ok = np.empty(m, dtype=np.bool_)
    for k in range(m):
        a = alphas[k]
        psi[k], qx[k], qy[k], lam[k], t[k], delta[k], ok[k] = _smooth_point(
            r, cx, cy, mode, theta, sx, sy, sigma, t_lo, phi, e0x, e0y, ux, uy, nx, ny,
            length, a, math.sin(a), math.cos(a), beta, kdot, min_length)
    return psi, qx, qy, lam, t, delta, ok


@njit(cache=True, nogil=True)
def departure_count(sx: float, sy: float, theta: float, r: float, mode: float,
                    delta: float, beta: float, alpha_max: float, kdot: float,
                    la: np.ndarray, lb: np.ndarray, px: float, py: float, cover: float,
                    wa: np.ndarray, wb: np.ndarray, r0: float) -> int:
    """How many sub-spirals the smooth departure of deflection ``delta`` [rad] from ``s``
    is driven as (proposition 4.11): below ``beta`` the one spiral of
    :func:`departure_size`; from ``beta`` on, the most ``n`` equal sub-spirals on the
    circle of radius ``r`` (each of deflection ``delta / n``, at least ``beta``, at most
    ``alpha_max``, ``n`` at most :data:`MAX_SUBSPIRALS`) whose bounding regions BR2 all
    keep ``r0`` from the walls: the more sub-spirals, the closer they keep to the circle
    (smaller regions, a shorter way; one spiral near 280 deg would swing metres out).
    0: no such departure; :data:`COUNT_UNANSWERED` when a question is covered by neither
    wall set. Checked on the local walls, else on all of them."""
    if delta < beta:
        d = departure_size(delta, r, beta, kdot)
        s_half = math.sin(0.5 * delta)
        if not s_half > 0.0:
            return 1
        res = _spiral_anywhere(sx, sy, theta, d / (2.0 * s_half), mode * delta, la, lb, px,
                               py, cover, wa, wb, r0)
        if res == UNANSWERED:
            return COUNT_UNANSWERED
        return 1 if res == CLEAR else 0
    n0 = 1 if delta <= alpha_max else math.ceil(delta / alpha_max)
    n_hi = min(MAX_SUBSPIRALS, math.floor(delta / beta))
    cx = sx - mode * r * math.sin(theta)
    cy = sy + mode * r * math.cos(theta)
    for n in range(n_hi, n0 - 1, -1):
        part = delta / n
        clear = True
        for k in range(n):
            h = theta + mode * k * part
            x = cx + mode * r * math.sin(h)
            y = cy - mode * r * math.cos(h)
            if k == 0:
                x = sx
                y = sy
            res = _spiral_anywhere(x, y, h, r, mode * part, la, lb, px, py, cover, wa, wb,
                                   r0)
            if res == UNANSWERED:
                return COUNT_UNANSWERED
            if res != CLEAR:
                clear = False
                break
        if clear:
            return n
    return 0


@njit(cache=True, nogil=True)
def departure_length(r: float, delta: float, beta: float, kdot: float, count: int) -> float:
    """Length [m] of the smooth departure of :func:`departure_count` ``count``."""
    if delta < beta:
        return departure_size(delta, r, beta, kdot) / spiral_dh(delta)[0]
    return count * _spiral_length(r, delta / count)


@njit(cache=True, nogil=True)
def join_shape(r: float, kdot: float, alpha_max: float
               ) -> tuple[float, float, float, float, float, float]:
    """The half-spiral that joins a forward maneuvering arc of radius ``r`` [m] to the
    line it departs on (``docs/endportions.md``, "Joined departures"): the second half
    of the cubic spiral whose peak curvature is the arc's ``k = 1 / r`` and whose
    curvature rate at its zero-curvature end is ``kdot`` (the least length that meets
    kappa_dot_max: ``2 k / half_length`` by 4.7 with ``l = 2 half_length``). Its
    curvature rate is 0 at the peak, so it meets the arc and the line C2.

    Returns ``(half_length, alpha, d, height, r_eff, tau)``: the half's length [m], the
    whole spiral's deflection ``4 k half_length / 3`` [rad] (the half turns by half of
    it), size and height [m]; ``r_eff``, the distance from the arc's centre of the line
    the half ends on, and ``tau``, how far along that line its end lies beyond the foot
    of the centre's perpendicular [m]. NaNs when the spiral would exceed ``alpha_max``.
    """
    k = 1.0 / r
    half_length = 2.0 * k / kdot * (1.0 + _KDOT_MARGIN)
    alpha = 4.0 * k * half_length / 3.0
    if not alpha <= alpha_max:
        return math.nan, math.nan, math.nan, math.nan, math.nan, math.nan
    dd, hh = spiral_dh(alpha)
    full = 2.0 * half_length
    d = full * dd
    height = full * hh
    # The half's end seen from its start (the spiral's middle): half the chord ahead and
    # the height to the inside, heading eta = alpha / 2; from the arc's centre, r - height
    # to the inside of the start.
    eta = 0.5 * alpha
    x = 0.5 * d
    inner = r - height
    r_eff = x * math.sin(eta) + inner * math.cos(eta)
    tau = x * math.cos(eta) - inner * math.sin(eta)
    return half_length, alpha, d, height, r_eff, tau


@njit(cache=True, nogil=True)
def _join_point(r: float, cx: float, cy: float, mode: float, theta: float, extent: float,
                sigma: float, t_lo: float, phi: float, e0x: float, e0y: float, ux: float,
                uy: float, nx: float, ny: float, length: float, alpha: float, sa: float,
                ca: float, eta: float, r_eff: float, tau: float, beta: float, kdot: float
                ) -> tuple[float, float, float, float, float, float, bool]:
    """The joined merge of deflection ``alpha`` from a forward arc (start heading
    ``theta``): the arc to the point ``q'`` of heading ``psi - mode eta``, the half-spiral
    of :func:`join_shape` (turning by ``eta``) to ``q`` with heading ``psi = phi - sigma
    alpha``, the tangent line, the final spiral. The half-spiral's end lies on the line
    tangent to the circle of radius ``r_eff`` about the arc's centre, ``tau`` beyond its
    point of contact. The final spiral circumscribes the circle of :func:`final_radius`
    (``r`` from ``beta`` up, larger below it). As :func:`_merge_point`: ``psi``, ``q``,
    ``lam``, ``t``, ``delta`` (the whole departure turn, arc and half) and whether it
    exists (the arc's part ``delta - eta`` within ``[0, extent]``, ``lam >= 0``, ``S1``
    within ``[t_lo, length]``)."""
    psi = phi - sigma * alpha
    delta = ((psi - theta) * mode) % TWO_PI
    if delta > TWO_PI - 1e-9:
        delta = 0.0
    sp = math.sin(psi)
    cp = math.cos(psi)
    qx = cx + mode * r_eff * sp + tau * cp
    qy = cy - mode * r_eff * cp + tau * sp
    rx = qx - e0x
    ry = qy - e0y
    z_q = rx * nx + ry * ny
    t_q = rx * ux + ry * uy
    r_f = final_radius(alpha, r, beta, kdot)
    lam = (sigma * z_q - r_f * (1.0 - ca)) / sa
    t = t_q + lam * ca + r_f * sa
    on_arc = delta - eta
    ok = (on_arc >= -1e-12 and on_arc <= extent and lam >= -1e-12 and t >= t_lo
          and t <= length)
    return psi, qx, qy, max(lam, 0.0), t, delta, ok


@njit(cache=True, nogil=True)
def join_point(r: float, cx: float, cy: float, mode: float, theta: float, extent: float,
               sigma: float, t_lo: float, phi: float, e0x: float, e0y: float, ux: float,
               uy: float, nx: float, ny: float, length: float, alpha: float, kdot: float,
               alpha_max: float, beta: float
               ) -> tuple[float, float, float, float, float, float, bool]:
    """:func:`_join_point` of one deflection ``alpha`` [rad] (not ok when the arc has no
    half-spiral within ``alpha_max``, :func:`join_shape`)."""
    _, a_j, _, _, r_eff, tau = join_shape(r, kdot, alpha_max)
    if math.isnan(a_j):
        return math.nan, math.nan, math.nan, 0.0, math.nan, math.nan, False
    return _join_point(r, cx, cy, mode, theta, extent, sigma, t_lo, phi, e0x, e0y, ux, uy,
                       nx, ny, length, alpha, math.sin(alpha), math.cos(alpha), 0.5 * a_j,
                       r_eff, tau, beta, kdot)


@njit(cache=True, nogil=True)
def join_geometry(r: float, cx: float, cy: float, mode: float, theta: float, extent: float,
                  sigma: float, t_lo: float, phi: float, e0x: float, e0y: float, ux: float,
                  uy: float, nx: float, ny: float, length: float, alphas: np.ndarray,
                  kdot: float, alpha_max: float, beta: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray, np.ndarray]:
    """:func:`join_point` for each of ``alphas`` (arrays as :func:`merge_geometry`)."""
    m = alphas.shape[0]
    psi = np.empty(m)
    qx = np.empty(m)
    qy = np.empty(m)
    lam = np.empty(m)
    t = np.empty(m)
    delta = np.empty(m)
    ok = np.empty(m, dtype=np.bool_)
    for k in range(m):
        psi[k], qx[k], qy[k], lam[k], t[k], delta[k], ok[k] = join_point(
            r, cx, cy, mode, theta, extent, sigma, t_lo, phi, e0x, e0y, ux, uy, nx, ny,
            length, alphas[k], kdot, alpha_max, beta)
    return psi, qx, qy, lam, t, delta, ok


@njit(cache=True, nogil=True)
def join_clear(qx: float, qy: float, psi: float, mode: float, alpha: float, d: float,
               height: float, la: np.ndarray, lb: np.ndarray, px: float, py: float,
               cover: float, wa: np.ndarray, wb: np.ndarray, r0: float) -> int:
    """Whether the half-spiral of :func:`join_shape` (whole deflection ``alpha``, size
    ``d``, height [m]) that ends at ``q`` with heading ``psi``, turning with ``mode``,
    keeps ``r0`` from the walls: its triangle of chord and end tangents
    (``planner.curves.regions.half_region``) on the local walls when they cover it, else
    on all of them: :data:`CLEAR` or :data:`BLOCKED`."""
    eta = 0.5 * alpha
    h0 = psi - mode * eta
    # The half's start (on the arc, heading h0): q less the end's offset in h0's frame,
    # half the chord ahead and the height to the inside of the turn.
    c0 = math.cos(h0)
    s0 = math.sin(h0)
    x0 = qx - (0.5 * d * c0 - mode * height * s0)
    y0 = qy - (0.5 * d * s0 + mode * height * c0)
    t = height / math.sin(eta)
    v = np.empty((3, 2))
    v[0, 0] = x0
    v[0, 1] = y0
    v[1, 0] = qx - t * math.cos(psi)
    v[1, 1] = qy - t * math.sin(psi)
    v[2, 0] = qx
    v[2, 1] = qy
    covered = True
    for i in range(3):
        if not _covers(v[i, 0], v[i, 1], r0, px, py, cover):
            covered = False
    if covered:
        return CLEAR if region_clear(v, False, 0.0, 0.0, 0.0, 0.0, 0.0, la, lb, r0) else BLOCKED
    return CLEAR if region_clear(v, False, 0.0, 0.0, 0.0, 0.0, 0.0, wa, wb, r0) else BLOCKED


@njit(cache=True, nogil=True)
def _t_at(alpha: float, m: float, a: float, t_c: float, r: float) -> float:
    """``t`` of :func:`_merge_point` in closed form: ``t_c + a cot(alpha)`` when the arc's
    mode and the final side agree (``m = sigma mode = 1``), else ``t_c + a cot(alpha) +
    2 r / sin(alpha)``, with ``a = sigma z_c - r`` (:func:`feasible_window`)."""
    s = math.sin(alpha)
    if m > 0.0:
        return t_c + a * math.cos(alpha) / s
    return t_c + (a * math.cos(alpha) + 2.0 * r) / s


@njit(cache=True, nogil=True)
def _crossing(lo: float, hi: float, level: float, m: float, a: float, t_c: float, r: float,
              iters: int) -> float:
    """The alpha in ``[lo, hi]`` where the decreasing ``t`` falls to ``level`` (``t(lo) >=
    level > t(hi)``), by bisection to ``(hi - lo) / 2**iters``."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if _t_at(mid, m, a, t_c, r) >= level:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@njit(cache=True, nogil=True)
def feasible_window(r: float, cx: float, cy: float, mode: float, sigma: float, t_lo: float,
                    e0x: float, e0y: float, ux: float, uy: float, nx: float, ny: float,
                    length: float, lo: float, hi: float) -> tuple[float, float]:
    """An interval ``[w_lo, w_hi]`` of ``[lo, hi]`` (``0 < lo <= hi < pi``) holding every
    merging deflection whose construction has ``lambda >= 0`` and ``t_lo <= t <= length``
    (:func:`_merge_point`); empty (``w_lo > w_hi``) when there is none. Accurate to about
    ``1e-4 (hi - lo)`` [rad]: callers widen it.

    With ``psi = phi - sigma alpha`` the departure point lies at ``z_q = z_c - mode r cos
    alpha`` from the spine's line and ``t_q = t_c - sigma mode r sin alpha`` along it, so
    with ``a = sigma z_c - r`` and ``m = sigma mode``: ``m = 1`` gives ``lambda = a / sin
    alpha`` and ``t = t_c + a cot alpha``; ``m = -1`` gives ``lambda = (a + 2 r cos alpha)
    / sin alpha`` and ``t = t_c + a cot alpha + 2 r / sin alpha``. In both cases ``t``
    decreases in alpha wherever ``lambda >= 0`` (``dt/dalpha = -sin(alpha)^-2`` times
    ``lambda``'s numerator), so each bound on ``t`` cuts the range at one point.
    """
    empty = (1.0, 0.0)
    z_c = (cx - e0x) * nx + (cy - e0y) * ny
    t_c = (cx - e0x) * ux + (cy - e0y) * uy
    a = sigma * z_c - r
    m = sigma * mode
    tol = 1e-9 * (1.0 + abs(z_c) + r)
    if m > 0.0:
        if a < -tol:
            return empty
        if a <= tol:
            return lo, hi  # lambda and t - t_c vanish: decided point by point
        w_hi = min(hi, math.atan2(a, t_lo - t_c))
        w_lo = max(lo, math.atan2(a, length - t_c))
        return (w_lo, w_hi) if w_lo <= w_hi else empty
    ratio = -a / (2.0 * r)
    if ratio >= 1.0:
        return empty
    top = hi if ratio <= -1.0 else min(hi, math.acos(ratio))
    if top < lo:
        return empty
    iters = 14
    if _t_at(top, m, a, t_c, r) >= t_lo:
        w_hi = top
    elif _t_at(lo, m, a, t_c, r) < t_lo:
        return empty
    else:
        w_hi = _crossing(lo, top, t_lo, m, a, t_c, r, iters)
    if _t_at(lo, m, a, t_c, r) <= length:
        w_lo = lo
    elif _t_at(top, m, a, t_c, r) > length:
        return empty
    else:
        w_lo = _crossing(lo, top, length, m, a, t_c, r, iters)
    return (w_lo, w_hi) if w_lo <= w_hi else empty


#: Grid steps the scan of :func:`first_orders` extends beyond :func:`feasible_window`.
_WINDOW_PAD = 3


#: The constructions a descent tries (:func:`_feasible`, :func:`_try`): the arc's merge,
#: the smooth merge (departure spirals from rest) and the joined one (the arc, then a
#: half-spiral onto the line).
WAY_ARC, WAY_SMOOTH, WAY_JOIN = 0, 1, 2


@njit(cache=True, nogil=True)
def _feasible(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
              extent: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
              ux: float, uy: float, nx: float, ny: float, length: float, alpha: float,
              sa: float, ca: float, sp: float, cp: float, way: int, beta: float,
              above: float, stop: float, sx: float, sy: float, kdot: float,
              min_length: float, alpha_max: float) -> bool:
    """:func:`_merge_ok` (``way`` :data:`WAY_ARC`); otherwise, with ``above < alpha <=
    stop`` (the step-6.4 descents of ``planner.endportions.merging._range_candidate``,
    over their own construction's range in parts), the smooth merge of
    :func:`_smooth_point` (:data:`WAY_SMOOTH`) or the joined one of :func:`_join_point`
    (:data:`WAY_JOIN`)."""
    if way == WAY_ARC:
        return _merge_ok(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y,
                         ux, uy, nx, ny, length, alpha, sa, ca, sp, cp)
    if not above < alpha <= stop:
        return False
    if way == WAY_JOIN:
        _, a_j, _, _, r_eff, tau = join_shape(r, kdot, alpha_max)
        if math.isnan(a_j):
            return False
        return _join_point(r, cx, cy, mode, theta, extent, sigma, t_lo, phi, e0x, e0y, ux,
                           uy, nx, ny, length, alpha, sa, ca, 0.5 * a_j, r_eff, tau, beta,
                           kdot)[6]
    return _smooth_point(r, cx, cy, mode, theta, sx, sy, sigma, t_lo, phi, e0x, e0y, ux, uy,
                         nx, ny, length, alpha, sa, ca, beta, kdot, min_length)[6]


@njit(cache=True, nogil=True)
def _descend(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
             extent: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
             ux: float, uy: float, nx: float, ny: float, length: float, scan: bool,
             grid: np.ndarray, g_sin: np.ndarray, g_cos: np.ndarray, a0: float, a0_ok: bool,
             way: int, beta: float, above: float, stop: float, sx: float, sy: float,
             kdot: float,
             min_length: float, alpha_tol: float, split_k: int, max_tries: int,
             vals: np.ndarray, out: np.ndarray, alpha_max: float) -> int:
    """One triple's descent (``planner.endportions.merging._descending``) into ``out``; returns
    how many tries it holds (``vals``: scratch of ``grid.shape[0] + 2``). ``way`` other
    than :data:`WAY_ARC`: the smooth or joined merges of step 6.4 (:func:`_feasible`),
    scanned over the whole grid (the closed-form window is that of the arc's
    construction)."""
    masked = way != WAY_ARC
    g_n = grid.shape[0]
    if not t_lo <= length:
        return 0
    sp = math.sin(phi)
    cp = math.cos(phi)
    m = 0
    k_from, k_to = 0, g_n - 1
    if scan and g_n > 1 and not masked:
        # Only the grid points in the closed-form window of lambda >= 0 and S1 on the
        # spine can be feasible: scan those (and a few more for the rounding).
        w_lo, w_hi = feasible_window(r, cx, cy, mode, sigma, t_lo, e0x, e0y, ux, uy, nx, ny,
                                     length, grid[g_n - 1], grid[0])
        if w_lo > w_hi:
            k_to = -1
        else:
            step = grid[0] - grid[1]
            k_from = max(0, int((grid[0] - w_hi) / step) - _WINDOW_PAD)
            k_to = min(g_n - 1, int((grid[0] - w_lo) / step) + 1 + _WINDOW_PAD)
            if k_to >= g_n - 2:
                k_to = g_n - 1  # the last point (beta) is closer than a step
    if scan:
        first = -1
        for k in range(k_from, k_to + 1):
            if _feasible(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y,
                         ux, uy, nx, ny, length, grid[k], g_sin[k], g_cos[k], sp, cp, way,
                         beta, above, stop, sx, sy, kdot, min_length, alpha_max):
                if first < 0:
                    first = k
                    lo_ok = grid[k]
                    if k > 0:
                        hi_bad = grid[k - 1]
                        while hi_bad - lo_ok > alpha_tol:
                            found = -1
                            prev = hi_bad
                            for j in range(1, split_k):
                                a = hi_bad + (lo_ok - hi_bad) * (j / split_k)
                                if _feasible(r, cx, cy, mode, dirn, theta, extent, sigma,
                                             t_lo, phi, e0x, e0y, ux, uy, nx, ny, length, a,
                                             math.sin(a), math.cos(a), sp, cp, way, beta,
                                             above, stop, sx, sy, kdot, min_length,
                                             alpha_max):
                                    found = j
                                    break
                                prev = a
                            if found >= 0:
                                new_lo = hi_bad + (lo_ok - hi_bad) * (found / split_k)
                                if found > 1:
                                    hi_bad = prev
                                lo_ok = new_lo
                            else:
                                hi_bad = prev
                    vals[m] = lo_ok
                    m += 1
                if grid[k] < vals[0]:
                    vals[m] = grid[k]
                    m += 1
    with_a0 = a0_ok and _feasible(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi,
                                  e0x, e0y, ux, uy, nx, ny, length, a0, math.sin(a0),
                                  math.cos(a0), sp, cp, way, beta, above, stop, sx, sy,
                                  kdot,
                                  min_length, alpha_max)
    if with_a0:
        vals[m] = a0
        m += 1
    if m == 0:
        return 0
    # vals[:m] descends strictly but for a0 (last): move it to its place and drop a
    # duplicate (an in-place np.unique(...)[::-1], without its allocation).
    if with_a0:
        j = m - 1
        while j > 0 and vals[j - 1] < a0:
            vals[j] = vals[j - 1]
            j -= 1
        vals[j] = a0
    c = 1
    for j in range(1, m):
        if vals[j] != vals[c - 1]:
            vals[c] = vals[j]
            c += 1
    order = vals
    if c > max_tries:
        step_t = (c - 5) / (max_tries - 5)
        for j in range(4):
            out[j] = order[j]
        for j in range(max_tries - 4):
            pos = 4 + j * step_t if j < max_tries - 5 else c - 1.0
            out[4 + j] = order[int(pos)]
        return max_tries
    for j in range(c):
        out[j] = order[j]
    return c


#: Side of the cells of :func:`wall_cells` [m].
WALL_CELL = 1.0


#: Local walls from which they are kept in cells: fewer are scanned faster in their order
#: (nearest first, most tries stop at one of the first) than gathered from cells. The
#: break-even lies below the few hundred short walls of a small scanned office.
CELLS_FROM = 256


#: Mean length of the local walls [m] up to which they are kept in cells (a wall is met
#: in every cell it crosses).
SHORT_WALL = 0.5 * WALL_CELL


#: Margin [m], in units of the circles' radius, around a triple's arc circle and spine
#: segment that holds its constructions' questions (:func:`_row_walls`): departures near
#: the circle, the final spiral near the spine. A question outside it is answered on the
#: walls the row was given instead.
ROW_MARGIN = 3.0


@njit(cache=True, nogil=True)
def _cell(x: float, x0: float, cell: float, n: int) -> int:
    k = math.floor((x - x0) / cell)
    return min(max(k, 0), n - 1)


@njit(cache=True, nogil=True)
def wall_cells(wa: np.ndarray, wb: np.ndarray, cell: float
               ) -> tuple[float, float, float, int, int, np.ndarray, np.ndarray, np.ndarray,
                          np.ndarray]:
    """The walls ``wa[j]``-``wb[j]`` in square cells of side ``cell`` [m] over their extent,
    each listed (in its order) in every cell its box meets: ``(x0, y0, cell, nx, ny,
    start, walls, ci0, cj0)``, cell ``(i, j)``'s walls ``walls[start[c]:start[c + 1]]``
    with ``c = i ny + j``, and each wall's first cell ``(ci0, cj0)``; ``cell <= 0``: no
    cells (``nx = 0``), the kernels then scan every wall."""
    n = wa.shape[0]
    if not cell > 0.0:
        return (0.0, 0.0, cell, 0, 1, np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64),
                np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    if n == 0:
        return (0.0, 0.0, cell, 1, 1, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64),
                np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    x0 = min(wa[0, 0], wb[0, 0])
    y0 = min(wa[0, 1], wb[0, 1])
    x1 = max(wa[0, 0], wb[0, 0])
    y1 = max(wa[0, 1], wb[0, 1])
    for j in range(1, n):
        x0 = min(x0, wa[j, 0], wb[j, 0])
        y0 = min(y0, wa[j, 1], wb[j, 1])
        x1 = max(x1, wa[j, 0], wb[j, 0])
        y1 = max(y1, wa[j, 1], wb[j, 1])
    nx = math.floor((x1 - x0) / cell) + 1
    ny = math.floor((y1 - y0) / cell) + 1
    ci0 = np.empty(n, dtype=np.int64)
    ci1 = np.empty(n, dtype=np.int64)
    cj0 = np.empty(n, dtype=np.int64)
    cj1 = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for j in range(n):
        ci0[j] = _cell(min(wa[j, 0], wb[j, 0]), x0, cell, nx)
        ci1[j] = _cell(max(wa[j, 0], wb[j, 0]), x0, cell, nx)
        cj0[j] = _cell(min(wa[j, 1], wb[j, 1]), y0, cell, ny)
        cj1[j] = _cell(max(wa[j, 1], wb[j, 1]), y0, cell, ny)
        for ci in range(ci0[j], ci1[j] + 1):
            for cj in range(cj0[j], cj1[j] + 1):
                start[ci * ny + cj + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    walls = np.empty(start[nx * ny], dtype=np.int64)
    fill = start[:nx * ny].copy()
    for j in range(n):
        for ci in range(ci0[j], ci1[j] + 1):
            for cj in range(cj0[j], cj1[j] + 1):
                c = ci * ny + cj
                walls[fill[c]] = j
                fill[c] += 1
    return x0, y0, cell, nx, ny, start, walls, ci0, cj0


@njit(cache=True, nogil=True)
def walls_in_box(cells: tuple[float, float, float, int, int, np.ndarray, np.ndarray,
                              np.ndarray, np.ndarray],
                 wa: np.ndarray, wb: np.ndarray, lox: float, loy: float, hix: float,
                 hiy: float, out_a: np.ndarray, out_b: np.ndarray) -> int:
    """Copy into ``out_a``, ``out_b`` every wall of :func:`wall_cells` ``cells`` (of the
    walls ``wa``, ``wb``) whose box meets the box ``[lox, hix] x [loy, hiy]``, and some
    others near it, each once; returns how many."""
    x0, y0, cell, nx, ny, start, walls, w_ci0, w_cj0 = cells
    ci0 = _cell(lox, x0, cell, nx)
    ci1 = _cell(hix, x0, cell, nx)
    cj0 = _cell(loy, y0, cell, ny)
    cj1 = _cell(hiy, y0, cell, ny)
    m = 0
    for ci in range(ci0, ci1 + 1):
        for cj in range(cj0, cj1 + 1):
            c = ci * ny + cj
            for k in range(start[c], start[c + 1]):
                j = walls[k]
                # Once, in the first cell both boxes meet.
                if max(w_ci0[j], ci0) != ci or max(w_cj0[j], cj0) != cj:
                    continue
                out_a[m, 0] = wa[j, 0]
                out_a[m, 1] = wa[j, 1]
                out_b[m, 0] = wb[j, 0]
                out_b[m, 1] = wb[j, 1]
                m += 1
    return m


#: Slack [m] of the boxes of :func:`merge_checks_near` over the checks' own boxes (their
#: extremes are computed another way, to rounding).
_BOX_SLACK = 1e-9


@njit(cache=True, nogil=True)
def merge_checks_near(cells: tuple[float, float, float, int, int, np.ndarray, np.ndarray,
                                   np.ndarray, np.ndarray],
                      qx: float, qy: float, psi: float, lam: float, radius: float,
                      alpha: float, wa: np.ndarray, wb: np.ndarray, px: float, py: float,
                      cover: float, r0: float, min_length: float, buf_a: np.ndarray,
                      buf_b: np.ndarray) -> int:
    """:func:`merge_checks` on the walls ``wa``, ``wb`` (:func:`wall_cells` ``cells``),
    the same questions in the same order, each scanning only the walls whose box meets
    the box of its line grown by ``r0`` or of the disc that holds the final spiral's
    region grown by the region test's pad: the checks skip every other wall by its box,
    so the answer is the same."""
    if cells[3] == 0:
        return merge_checks(qx, qy, psi, lam, radius, alpha, wa, wb, px, py, cover, r0,
                            min_length)
    q2x = qx + lam * math.cos(psi)
    q2y = qy + lam * math.sin(psi)
    if not (_covers(qx, qy, r0, px, py, cover) and _covers(q2x, q2y, r0, px, py, cover)):
        return UNCOVERED
    segment = lam > min_length
    pad = r0 + _BOX_SLACK
    k = walls_in_box(cells, wa, wb, min(qx, q2x) - pad, min(qy, q2y) - pad,
                     max(qx, q2x) + pad, max(qy, q2y) + pad, buf_a, buf_b)
    if _line_blocked(qx, qy, q2x, q2y, segment, buf_a[:k], buf_b[:k], r0):
        return LINE_BLOCKED
    if segment:
        hx = 0.5 * (qx + q2x)
        hy = 0.5 * (qy + q2y)
        if not _covers(hx, hy, 0.5 * math.hypot(q2x - qx, q2y - qy) + r0, px, py, cover):
            return UNCOVERED
    v, has_arc, cx, cy, rr, st, sw, mx, my, reach = _spiral_disc(q2x, q2y, psi, radius, alpha)
    if not _covers(mx, my, reach + r0, px, py, cover):
        return UNCOVERED
    pad = max(r0, TOUCH) + _BOX_SLACK
    k = walls_in_box(cells, wa, wb, mx - reach - pad, my - reach - pad, mx + reach + pad,
                     my + reach + pad, buf_a, buf_b)
    if not region_clear(v, has_arc, cx, cy, rr, st, sw, buf_a[:k], buf_b[:k], r0):
        return SPIRAL_BLOCKED
    return PASS


@njit(cache=True, nogil=True)
def _row_walls(cells: tuple[float, float, float, int, int, np.ndarray, np.ndarray,
                            np.ndarray, np.ndarray],
               la: np.ndarray, lb: np.ndarray, px: float, py: float, cover: float,
               r: float, cx: float, cy: float, e0x: float, e0y: float, ux: float, uy: float,
               t_lo: float, length: float, buf_a: np.ndarray, buf_b: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """The walls one triple's questions are asked on, as ``(a, b, px, py, cover)`` with
    the meaning of the local walls: every wall within ``cover`` of ``(px, py)``.

    The disc holds the box of the arc's circle (centre ``c``, radius ``r``) and of the
    spine from ``t_lo`` to its end, grown by :data:`ROW_MARGIN` radii; where it lies
    within the local walls' cover (``la``, ``lb`` within ``cover`` of ``p``), its walls
    are those of the local walls whose box meets its box (:func:`walls_in_box`, into the
    buffers): all the walls within it, so every answer is the local walls' answer, and a
    question it does not cover is asked on all the walls as before. Elsewhere the local
    walls themselves (and without cells)."""
    if cells[3] == 0:
        return la, lb, px, py, cover
    margin = ROW_MARGIN * r
    ax = e0x + ux * t_lo
    ay = e0y + uy * t_lo
    bx = e0x + ux * length
    by = e0y + uy * length
    lox = min(cx - r, ax, bx) - margin
    hix = max(cx + r, ax, bx) + margin
    loy = min(cy - r, ay, by) - margin
    hiy = max(cy + r, ay, by) + margin
    mx = 0.5 * (lox + hix)
    my = 0.5 * (loy + hiy)
    rho = 0.5 * math.hypot(hix - lox, hiy - loy)
    if not _covers(mx, my, rho, px, py, cover):
        return la, lb, px, py, cover
    m = walls_in_box(cells, la, lb, mx - rho, my - rho, mx + rho, my + rho, buf_a, buf_b)
    return buf_a[:m], buf_b[:m], mx, my, rho


#: Triples per task of the parallel kernels: enough work per task to pay for the thread
#: pool's scheduling, and many tasks per level for both cores.
_CHUNK = 32


#: Tasks of the kernels whose rows need scratch buffers (:func:`_spread`): several per
#: thread of the machines the planner runs on, so that the threads share rows of unequal
#: work evenly.
_TASKS = 16


@njit(cache=True, nogil=True)
def _spread(m: int) -> int:
    """Tasks for ``m`` rows, each task with its own scratch buffers (at least 1)."""
    return max(1, min(m, _TASKS))


@njit(cache=True, nogil=True, parallel=True)
def first_orders(r: np.ndarray, cx: np.ndarray, cy: np.ndarray, mode: np.ndarray,
                 dirn: np.ndarray, theta: np.ndarray, extent: np.ndarray, sigma: np.ndarray,
                 t_lo: np.ndarray, phi: np.ndarray, e0: np.ndarray, u: np.ndarray,
                 n: np.ndarray, length: np.ndarray, grid: np.ndarray, beta: float,
                 alpha_cap: float, slack: float, alpha_tol: float, split_k: int,
                 max_tries: int) -> tuple[np.ndarray, np.ndarray]:
    """The first descent's tries of every (arc, final side, directed spine) triple
    (``planner.endportions.triples._first_orders``): per triple the largest feasible alpha (the
    boundary between the last infeasible and the first feasible point of the descending
    ``grid`` from ``alpha_cap`` to ``beta``, split into ``split_k`` parts per round down
    to ``alpha_tol``), the feasible grid points below it and the deflection ``a0`` that
    leaves the arc at its start when ``beta <= a0 <= alpha_cap`` and it is feasible,
    distinct and descending; more than ``max_tries`` are thinned to the first four and the
    rest spread evenly.

    The departure deflection moves linearly (mod 2 pi) over the grid, from its value at
    ``beta`` with slope ``-sigma * direction * mode``: a triple whose arc's extent it
    never enters (decided with the margin ``slack``) has no feasible grid point, and only
    ``a0`` is evaluated. Of the others only the grid points in the triple's
    :func:`feasible_window`, padded by :data:`_WINDOW_PAD` steps, are evaluated (the
    others cannot be feasible). Returns the tries ``(N, max_tries)`` and their counts
    ``(N,)`` (0: nothing to try).

    The triples are independent: tasks of :data:`_CHUNK` run in parallel, each with its
    own scratch row, and the result does not depend on the number of threads.
    """
    m_pairs = r.shape[0]
    tries = np.zeros((m_pairs, max_tries))
    counts = np.zeros(m_pairs, dtype=np.int64)
    g_sin = np.sin(grid)
    g_cos = np.cos(grid)
    span = grid[0] - grid[grid.shape[0] - 1]
    n_tasks = (m_pairs + _CHUNK - 1) // _CHUNK
    for task in prange(n_tasks):
        vals = np.empty(grid.shape[0] + 2)
        for i in range(task * _CHUNK, min(m_pairs, (task + 1) * _CHUNK)):
            a0 = (-sigma[i] * (theta[i] - phi[i])) % TWO_PI
            a0_ok = beta <= a0 <= alpha_cap
            d_b = ((phi[i] - sigma[i] * beta - theta[i]) * dirn[i] * mode[i]) % TWO_PI
            if d_b > TWO_PI - 1e-9:
                d_b = 0.0
            reach = extent[i] + slack
            if -sigma[i] * dirn[i] * mode[i] > 0.0:
                enters = d_b <= reach or d_b + span >= TWO_PI - slack
            else:
                enters = d_b <= reach or d_b - span <= reach
            counts[i] = _descend(r[i], cx[i], cy[i], mode[i], dirn[i], theta[i], extent[i],
                                 sigma[i], t_lo[i], phi[i], e0[i, 0], e0[i, 1], u[i, 0],
                                 u[i, 1], n[i, 0], n[i, 1], length[i], enters, grid, g_sin,
                                 g_cos, a0, a0_ok, WAY_ARC, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                                 0.0,
                                 alpha_tol, split_k, max_tries, vals, tries[i], 0.0)
    return tries, counts


@njit(cache=True, nogil=True)
def level_triples(acx: np.ndarray, acy: np.ndarray, ar: np.ndarray, amode: np.ndarray,
                  adirn: np.ndarray, atheta: np.ndarray, aextent: np.ndarray, e0: np.ndarray,
                  phi: np.ndarray, u: np.ndarray, n: np.ndarray, length: np.ndarray,
                  pending: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray]:
    """The (arc, final side, directed spine) triples of one level, as the arrays of
    :func:`first_orders` (``planner.endportions.triples._level_pairs``).

    Arc ``a`` has centre ``(acx[a], acy[a])``, radius ``ar[a]``, mode, direction, start
    heading and extent; target ``j`` (rows of ``e0``, ``phi``, ``u``, ``n``, ``length``)
    is a directed spine. For each pending target, each arc, the final sides whose circle
    reaches that side of the spine's line (``+1`` where the centre's signed distance ``z``
    from it is above ``-r``, then ``-1`` where it is below ``r``), in that order. Returns
    the target and the arc of each triple, its side, the arc's arrays, ``t_lo`` (where
    ``S1`` may start: the centre's projection less ``r``, at least 0) and the target's
    arrays."""
    n_arcs = acx.shape[0]
    m = 0
    for k in range(pending.shape[0]):
        j = pending[k]
        for a in range(n_arcs):
            z = (acx[a] - e0[j, 0]) * n[j, 0] + (acy[a] - e0[j, 1]) * n[j, 1]
            # int(): numpy adds two booleans as a logical or (uncompiled runs)
            m += int(z > -ar[a]) + int(z < ar[a])
    owner = np.empty(m, dtype=np.intp)
    arc_i = np.empty(m, dtype=np.intp)
    sigma = np.empty(m)
    r = np.empty(m)
    cx = np.empty(m)
    cy = np.empty(m)
    mode = np.empty(m)
    dirn = np.empty(m)
    theta = np.empty(m)
    extent = np.empty(m)
    t_lo = np.empty(m)
    t_phi = np.empty(m)
    t_e0 = np.empty((m, 2))
    t_u = np.empty((m, 2))
    t_n = np.empty((m, 2))
    t_length = np.empty(m)
    i = 0
    for k in range(pending.shape[0]):
        j = pending[k]
        for a in range(n_arcs):
            rx = acx[a] - e0[j, 0]
            ry = acy[a] - e0[j, 1]
            z = rx * n[j, 0] + ry * n[j, 1]
            t_c = rx * u[j, 0] + ry * u[j, 1]
            for side in (1.0, -1.0):
                if (side > 0.0 and not z > -ar[a]) or (side < 0.0 and not z < ar[a]):
                    continue
                owner[i] = j
                arc_i[i] = a
                sigma[i] = side
                r[i] = ar[a]
                cx[i] = acx[a]
                cy[i] = acy[a]
                mode[i] = amode[a]
                dirn[i] = adirn[a]
                theta[i] = atheta[a]
                extent[i] = aextent[a]
                t_lo[i] = max(0.0, t_c - ar[a])
                t_phi[i] = phi[j]
                t_e0[i, 0] = e0[j, 0]
                t_e0[i, 1] = e0[j, 1]
                t_u[i, 0] = u[j, 0]
                t_u[i, 1] = u[j, 1]
                t_n[i, 0] = n[j, 0]
                t_n[i, 1] = n[j, 1]
                t_length[i] = length[j]
                i += 1
    return (owner, arc_i, sigma, r, cx, cy, mode, dirn, theta, extent, t_lo, t_phi, t_e0,
            t_u, t_n, t_length)


#: :func:`screen_merges`: a try the given walls do not decide (or infeasible geometry).
UNDECIDED = -1


@njit(cache=True, nogil=True, parallel=True)
def screen_merges(r: np.ndarray, cx: np.ndarray, cy: np.ndarray, mode: np.ndarray,
                  dirn: np.ndarray, theta: np.ndarray, extent: np.ndarray, sigma: np.ndarray,
                  t_lo: np.ndarray, phi: np.ndarray, e0: np.ndarray, u: np.ndarray,
                  n: np.ndarray, length: np.ndarray, tries: np.ndarray, counts: np.ndarray,
                  wa: np.ndarray, wb: np.ndarray, px: float, py: float, cover: float,
                  r0: float, min_length: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`merge_checks` of every try of :func:`first_orders`' result: row ``i``'s
    tries are the deflections ``tries[i, :counts[i]]`` of triple ``i`` (arrays as in
    :func:`first_orders`), each constructed as ``planner.endportions.construction._geometry`` does.

    Returns the code of every try, laid out as ``tries`` (:data:`UNDECIDED` for a try
    with infeasible geometry, one the walls do not cover, and the unused columns), and
    per row how many tries fail on the tangent line and on the final spiral. The rows are
    independent and run in parallel."""
    m = r.shape[0]
    codes = np.full(tries.shape, UNDECIDED, dtype=np.int64)
    n_line = np.zeros(m, dtype=np.int64)
    n_spiral = np.zeros(m, dtype=np.int64)
    for i in prange(m):
        for c in range(counts[i]):
            alpha = tries[i, c]
            psi, qx, qy, lam, _, _, ok = _merge_point(
                r[i], cx[i], cy[i], mode[i], dirn[i], theta[i], extent[i], sigma[i],
                t_lo[i], phi[i], e0[i, 0], e0[i, 1], u[i, 0], u[i, 1], n[i, 0], n[i, 1],
                length[i], alpha, math.sin(alpha), math.cos(alpha))
            if ok:
                _record(codes, n_line, n_spiral, i, c, merge_checks(
                    qx, qy, psi, lam, r[i], sigma[i] * alpha, wa, wb, px, py, cover, r0,
                    min_length))
    return codes, n_line, n_spiral


@njit(cache=True, nogil=True, parallel=True)
def screen_merges_near(r: np.ndarray, cx: np.ndarray, cy: np.ndarray, mode: np.ndarray,
                       dirn: np.ndarray, theta: np.ndarray, extent: np.ndarray,
                       sigma: np.ndarray, t_lo: np.ndarray, phi: np.ndarray, e0: np.ndarray,
                       u: np.ndarray, n: np.ndarray, length: np.ndarray, tries: np.ndarray,
                       counts: np.ndarray, wa: np.ndarray, wb: np.ndarray, px: float,
                       py: float, cover: float,
                       cells: tuple[float, float, float, int, int, np.ndarray, np.ndarray,
                                    np.ndarray, np.ndarray],
                       r0: float, min_length: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`screen_merges` where the walls are many: each try scans only the walls near
    it (:func:`merge_checks_near`, ``cells`` the :func:`wall_cells` of ``wa``, ``wb``),
    with the same codes."""
    m = r.shape[0]
    codes = np.full(tries.shape, UNDECIDED, dtype=np.int64)
    n_line = np.zeros(m, dtype=np.int64)
    n_spiral = np.zeros(m, dtype=np.int64)
    for i in prange(m):
        if not counts[i]:
            continue
        # A row's own scratch for the walls gathered (rows run in parallel).
        buf_a = np.empty_like(wa)
        buf_b = np.empty_like(wb)
        for c in range(counts[i]):
            alpha = tries[i, c]
            psi, qx, qy, lam, _, _, ok = _merge_point(
                r[i], cx[i], cy[i], mode[i], dirn[i], theta[i], extent[i], sigma[i],
                t_lo[i], phi[i], e0[i, 0], e0[i, 1], u[i, 0], u[i, 1], n[i, 0], n[i, 1],
                length[i], alpha, math.sin(alpha), math.cos(alpha))
            if ok:
                _record(codes, n_line, n_spiral, i, c, merge_checks_near(
                    cells, qx, qy, psi, lam, r[i], sigma[i] * alpha, wa, wb, px, py, cover,
                    r0, min_length, buf_a, buf_b))
    return codes, n_line, n_spiral


@njit(cache=True, nogil=True)
def _record(codes: np.ndarray, n_line: np.ndarray, n_spiral: np.ndarray, i: int, c: int,
            res: int) -> None:
    """Try ``c`` of row ``i`` of the screen gave ``res``."""
    if res != UNCOVERED:
        codes[i, c] = res
        if res == LINE_BLOCKED:
            n_line[i] += 1
        elif res == SPIRAL_BLOCKED:
            n_spiral[i] += 1


#: :func:`range_search`'s code of a try whose construction does not exist.
INFEASIBLE = 4


#: :func:`range_search`'s status: a question neither wall set covers (a broken invariant).
UNANSWERED = 5


@njit(cache=True, nogil=True)
def _checks_anywhere(qx: float, qy: float, psi: float, lam: float, radius: float,
                     alpha: float, la: np.ndarray, lb: np.ndarray, px: float, py: float,
                     cover: float, wa: np.ndarray, wb: np.ndarray, r0: float,
                     min_length: float) -> int:
    """:func:`merge_checks` on the local walls ``la``, ``lb`` (within ``cover`` of ``p``),
    else on all the walls ``wa``, ``wb``; :data:`UNANSWERED` if neither covers it."""
    res = merge_checks(qx, qy, psi, lam, radius, alpha, la, lb, px, py, cover, r0,
                       min_length)
    if res == UNCOVERED:
        res = merge_checks(qx, qy, psi, lam, radius, alpha, wa, wb, 0.0, 0.0, math.inf, r0,
                           min_length)
        if res == UNCOVERED:
            return UNANSWERED
    return res


@njit(cache=True, nogil=True)
def _spiral_anywhere(x: float, y: float, theta: float, radius: float, alpha: float,
                     la: np.ndarray, lb: np.ndarray, px: float, py: float, cover: float,
                     wa: np.ndarray, wb: np.ndarray, r0: float) -> int:
    """:func:`spiral_clear` on the local walls, else on all the walls (as
    :func:`_checks_anywhere`)."""
    res = spiral_clear(x, y, theta, radius, alpha, la, lb, px, py, cover, r0)
    if res == NOT_COVERED:
        res = spiral_clear(x, y, theta, radius, alpha, wa, wb, 0.0, 0.0, math.inf, r0)
        if res == NOT_COVERED:
            return UNANSWERED
    return res


@njit(cache=True, nogil=True)
def range_search(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
                 extent: float, sigma: float, t_lo: float, phi: float, e0x: float,
                 e0y: float, ux: float, uy: float, nx: float, ny: float, length: float,
                 sx: float, sy: float, tries: np.ndarray, codes: np.ndarray, la: np.ndarray,
                 lb: np.ndarray, px: float, py: float, cover: float, wa: np.ndarray,
                 wb: np.ndarray, r0: float, min_length: float, beta: float, alpha_max: float,
                 kdot: float, grid: np.ndarray, alpha_tol: float, split_k: int,
                 max_tries: int, pass_tol: float
                 ) -> tuple[float, float, float, int, int, int]:
    """:func:`_range_search` with the grid below ``beta`` (:func:`low_turn_grid`) and the
    sines and cosines of both grids made here."""
    low = low_turn_grid(beta, LOW_TURN_STEP)
    return _range_search(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y,
                         ux, uy, nx, ny, length, sx, sy, tries, codes, la, lb, px, py, cover,
                         wa, wb, r0, min_length, beta, alpha_max, kdot, grid, np.sin(grid),
                         np.cos(grid), low, np.sin(low), np.cos(low), alpha_tol, split_k,
                         max_tries, pass_tol)


@njit(cache=True, nogil=True)
def _range_search(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
                  extent: float, sigma: float, t_lo: float, phi: float, e0x: float,
                  e0y: float, ux: float, uy: float, nx: float, ny: float, length: float,
                  sx: float, sy: float, tries: np.ndarray, codes: np.ndarray,
                  la: np.ndarray, lb: np.ndarray, px: float, py: float, cover: float,
                  wa: np.ndarray, wb: np.ndarray, r0: float, min_length: float, beta: float,
                  alpha_max: float, kdot: float, grid: np.ndarray, g_sin: np.ndarray,
                  g_cos: np.ndarray, low: np.ndarray, l_sin: np.ndarray,
                  l_cos: np.ndarray, alpha_tol: float, split_k: int, max_tries: int,
                  pass_tol: float) -> tuple[float, float, float, int, int, int]:
    """The deflections of one limited solution range's candidate (the fast search of
    ``planner.endportions.merging._range_candidate``): ``(top, better, joined, n_line,
    n_spiral, status)``.

    ``top``: descending the first descent's ``tries`` (``codes``: their screen's
    :data:`PASS` / :data:`LINE_BLOCKED` / :data:`SPIRAL_BLOCKED`, or :data:`UNDECIDED`),
    the first that passes the exact checks, bisected to ``pass_tol`` against the failing
    try before it; NaN when none passes. ``better``: for a forward arc whose merge at
    ``top`` stops at the departure point ``q`` (start ``(sx, sy, theta)``; it does not
    when the departure is driven as spirals, :func:`departure_count`), the same search
    over the step-6.4 descents of the smooth merges (:func:`_smooth_point`, over their own
    range: their departure moves ``q``, so their ``S1`` lies elsewhere than the arc's at
    the same ``alpha``; up to ``top`` from beta, then below beta, then above ``top``, each
    part only when none before passes) for one whose departure spirals are clear; NaN
    when there is none or no need. ``joined``: in the same case, the same search over the
    joined merges (:func:`_join_point`, in the same parts: the arc, then a half-spiral
    onto the line) whose half-spiral is clear (:func:`join_clear`); NaN when there is none
    or no need.
    ``n_line``, ``n_spiral``: the failed checks met. ``status``: :data:`UNANSWERED` when a
    question was covered by no wall set (a broken invariant; the deflections are then
    meaningless), else 0. Checks run on the local walls ``la``, ``lb`` (within ``cover``
    of ``p``) and, where those do not cover them, on all the walls ``wa``, ``wb``.
    """
    top, n_line, n_spiral, status = _first_passing(
        r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y, ux, uy, nx, ny,
        length, sx, sy, tries, codes, tries.shape[0], WAY_ARC, la, lb, px, py, cover, wa,
        wb, r0, min_length, beta, alpha_max, kdot, pass_tol)
    if status == UNANSWERED:
        return math.nan, math.nan, math.nan, n_line, n_spiral, UNANSWERED
    if math.isnan(top) or dirn < 0.0:
        return top, math.nan, math.nan, n_line, n_spiral, 0
    # Does the merge at top stop at q? Not without a departure turn, nor when that turn
    # can be driven as the smooth part's first spirals (step 6.5, proposition 4.11).
    delta = _merge_point(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y,
                         ux, uy, nx, ny, length, top, math.sin(top), math.cos(top))[5]
    if not delta * r > min_length:
        return top, math.nan, math.nan, n_line, n_spiral, 0
    if delta >= beta:
        count = departure_count(sx, sy, theta, r, mode, delta, beta, alpha_max, kdot, la, lb,
                                px, py, cover, wa, wb, r0)
        if count == COUNT_UNANSWERED:
            return math.nan, math.nan, math.nan, n_line, n_spiral, UNANSWERED
        if count > 0:
            return top, math.nan, math.nan, n_line, n_spiral, 0
    # Step 6.4: the largest alpha whose smooth merge passes, and the largest whose joined
    # merge does, over their own ranges in parts, each only when none passes in the ones
    # before: from beta up to top, below beta (``low``, with its sines ``l_sin`` and
    # cosines ``l_cos``), above top.
    vals = np.empty(max(grid.shape[0], low.shape[0]) + 2)
    order = np.empty(max_tries)
    found = np.full(2, math.nan)
    for w in range(2):
        way = WAY_SMOOTH if w == 0 else WAY_JOIN
        for part in range(3):
            w_grid = low if part == 1 else grid
            w_sin = l_sin if part == 1 else g_sin
            w_cos = l_cos if part == 1 else g_cos
            w_tries = min(max_tries, LOW_TURN_TRIES) if part == 1 else max_tries
            above = top if part == 2 else -math.inf
            stop = math.inf if part == 2 else top
            c = _descend(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y,
                         ux, uy, nx, ny, length, True, w_grid, w_sin, w_cos, 0.0, False,
                         way, beta, above, stop, sx, sy, kdot,
                         min_length, alpha_tol, split_k, w_tries, vals, order, alpha_max)
            a_w, nl, ns, status = _first_passing(
                r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y, ux, uy,
                nx, ny, length, sx, sy, order, np.full(c, UNDECIDED, dtype=np.int64), c,
                way, la, lb, px, py, cover, wa, wb, r0, min_length, beta, alpha_max, kdot,
                pass_tol)
            n_line += nl
            n_spiral += ns
            if status == UNANSWERED:
                return math.nan, math.nan, math.nan, n_line, n_spiral, UNANSWERED
            found[w] = a_w
            if not math.isnan(a_w):
                break
    return top, found[0], found[1], n_line, n_spiral, 0


@njit(cache=True, nogil=True)
def _first_passing(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
                   extent: float, sigma: float, t_lo: float, phi: float, e0x: float,
                   e0y: float, ux: float, uy: float, nx: float, ny: float, length: float,
                   sx: float, sy: float, order: np.ndarray, codes: np.ndarray, count: int,
                   way: int, la: np.ndarray, lb: np.ndarray, px: float, py: float,
                   cover: float, wa: np.ndarray, wb: np.ndarray, r0: float,
                   min_length: float, beta: float, alpha_max: float, kdot: float,
                   pass_tol: float) -> tuple[float, int, int, int]:
    """The first of the descending tries ``order[:count]`` that passes (``codes``: their
    screen's codes, :data:`UNDECIDED` to evaluate), bisected to ``pass_tol`` against the
    failing try before it (``planner.endportions.merging._first_passing``): ``(alpha, n_line,
    n_spiral, status)``, alpha NaN when none passes. ``way``: the construction tried
    (:func:`_try`)."""
    n_line = 0
    n_spiral = 0
    rejected = math.nan
    for k in range(count):
        a = order[k]
        code = codes[k]
        if code == UNDECIDED:
            code, accept = _try(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x,
                                e0y, ux, uy, nx, ny, length, sx, sy, a, la, lb, px, py,
                                cover, wa, wb, r0, min_length, beta, alpha_max, kdot, way)
        else:
            accept = code == PASS
        if code == UNANSWERED:
            return math.nan, n_line, n_spiral, UNANSWERED
        n_line += code == LINE_BLOCKED
        n_spiral += code == SPIRAL_BLOCKED
        if not accept:
            rejected = a
            continue
        lo = a
        if not math.isnan(rejected):
            hi = rejected
            while hi - lo > pass_tol:
                mid = 0.5 * (lo + hi)
                code, accept = _try(r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi,
                                    e0x, e0y, ux, uy, nx, ny, length, sx, sy, mid, la, lb,
                                    px, py, cover, wa, wb, r0, min_length, beta, alpha_max,
                                    kdot, way)
                if code == UNANSWERED:
                    return math.nan, n_line, n_spiral, UNANSWERED
                n_line += code == LINE_BLOCKED
                n_spiral += code == SPIRAL_BLOCKED
                if accept:
                    lo = mid
                else:
                    hi = mid
        return lo, n_line, n_spiral, 0
    return math.nan, n_line, n_spiral, 0


#: :func:`range_searches`' departure kinds of a candidate: none, an arc with a stop at
#: ``q``, the spiral(s) the smooth part starts with, or the arc joined to the line by a
#: half-spiral (the smooth part starts with the arc).
NO_DEPARTURE, DEPARTURE_ARC, DEPARTURE_SPIRAL, DEPARTURE_JOINED = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def join_departure_length(r: float, delta: float, kdot: float, alpha_max: float,
                          min_length: float) -> float:
    """Length [m] of a joined departure of deflection ``delta`` [rad] on the arc of radius
    ``r``: the arc's part (left out when shorter than ``min_length``) and the half-spiral
    of :func:`join_shape`."""
    half_length, a_j, _, _, _, _ = join_shape(r, kdot, alpha_max)
    on_arc = r * (delta - 0.5 * a_j)
    return (on_arc if on_arc > min_length else 0.0) + half_length


@njit(cache=True, nogil=True)
def _spiral_length(radius: float, alpha: float) -> float:
    """Length of the cubic spiral circumscribing the circle of ``radius`` with deflection
    ``alpha`` (``CubicSpiral.from_radius(radius, alpha).length``, to rounding) [m]."""
    a = abs(alpha)
    d = 2.0 * radius * math.sin(0.5 * a)
    return d / spiral_dh(a)[0]


@njit(cache=True, nogil=True, parallel=True)
def range_searches(r: np.ndarray, cx: np.ndarray, cy: np.ndarray, mode: np.ndarray,
                   dirn: np.ndarray, theta: np.ndarray, extent: np.ndarray,
                   sigma: np.ndarray, t_lo: np.ndarray, phi: np.ndarray, e0: np.ndarray,
                   u: np.ndarray, n: np.ndarray, length: np.ndarray, sx: np.ndarray,
                   sy: np.ndarray, rows: np.ndarray, tries: np.ndarray, counts: np.ndarray,
                   codes: np.ndarray, la: np.ndarray, lb: np.ndarray, px: float, py: float,
                   cover: float, cells: tuple[float, float, float, int, int, np.ndarray,
                                              np.ndarray, np.ndarray, np.ndarray],
                   wa: np.ndarray, wb: np.ndarray, r0: float,
                   min_length: float, beta: float, alpha_max: float, kdot: float,
                   grid: np.ndarray, alpha_tol: float, split_k: int, max_tries: int,
                   pass_tol: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                              np.ndarray, np.ndarray, int]:
    """:func:`range_search` for the triples ``rows`` (arrays as :func:`first_orders`, arc
    starts ``sx``, ``sy``; row ``i``'s tries ``tries[i, :counts[i]]`` with their screen
    ``codes``). Returns, per row, the chosen deflection (step 6.4's when it found one:
    of the smooth and the joined merge the shorter, then the larger deflection; else the
    first descent's; NaN: no candidate), its departure kind (:data:`NO_DEPARTURE`,
    :data:`DEPARTURE_ARC`, :data:`DEPARTURE_SPIRAL`, :data:`DEPARTURE_JOINED`), the
    sub-spirals of a spiral departure (:func:`departure_count`; 0 otherwise), the length
    [m] of the construction after the arc's prefix (departure, line, final spiral; to
    rounding), where ``S1`` lies on the spine [m from its start], the failed line and
    spiral checks met, and a status (:data:`UNANSWERED` when a question was covered by no
    wall set, else 0). A row's questions are asked on the walls near it
    (:func:`_row_walls`, from ``cells``, the :func:`wall_cells` of the local walls ``la``,
    ``lb``), then on all the walls ``wa``, ``wb``. The rows are independent and run in
    parallel (:func:`_spread`)."""
    m = rows.shape[0]
    alpha = np.full(m, np.nan)
    kind = np.zeros(m, dtype=np.int64)
    sub = np.zeros(m, dtype=np.int64)
    rest = np.full(m, np.nan)
    at = np.full(m, np.nan)
    n_line = np.zeros(m, dtype=np.int64)
    n_spiral = np.zeros(m, dtype=np.int64)
    status = np.zeros(m, dtype=np.int64)
    g_sin = np.sin(grid)
    g_cos = np.cos(grid)
    low = low_turn_grid(beta, LOW_TURN_STEP)
    l_sin = np.sin(low)
    l_cos = np.cos(low)
    n_tasks = _spread(m)
    for task in prange(n_tasks):
        buf_a = np.empty_like(la)
        buf_b = np.empty_like(lb)
        for k in range(task * m // n_tasks, (task + 1) * m // n_tasks):
            i = rows[k]
            c = counts[i]
            ra, rb, rpx, rpy, rcover = _row_walls(
                cells, la, lb, px, py, cover, r[i], cx[i], cy[i], e0[i, 0], e0[i, 1],
                u[i, 0], u[i, 1], t_lo[i], length[i], buf_a, buf_b)
            top, better, joined, nl, ns, st = _range_search(
                r[i], cx[i], cy[i], mode[i], dirn[i], theta[i], extent[i], sigma[i], t_lo[i],
                phi[i], e0[i, 0], e0[i, 1], u[i, 0], u[i, 1], n[i, 0], n[i, 1], length[i],
                sx[i], sy[i], tries[i, :c], codes[i, :c], ra, rb, rpx, rpy, rcover, wa, wb,
                r0, min_length, beta, alpha_max, kdot, grid, g_sin, g_cos, low, l_sin, l_cos,
                alpha_tol, split_k, max_tries, pass_tol)
            n_line[k] = nl
            n_spiral[k] = ns
            status[k] = st
            if st == UNANSWERED or math.isnan(top):
                continue
            ri = r[i]
            smooth = not math.isnan(better)
            a = better if smooth else top
            if smooth:
                _, _, _, lam, t_s1, delta, _ = _smooth_point(
                    ri, cx[i], cy[i], mode[i], theta[i], sx[i], sy[i], sigma[i], t_lo[i],
                    phi[i], e0[i, 0], e0[i, 1], u[i, 0], u[i, 1], n[i, 0], n[i, 1], length[i],
                    a, math.sin(a), math.cos(a), beta, kdot, min_length)
            else:
                _, _, _, lam, t_s1, delta, _ = _merge_point(
                    ri, cx[i], cy[i], mode[i], dirn[i], theta[i], extent[i], sigma[i],
                    t_lo[i], phi[i], e0[i, 0], e0[i, 1], u[i, 0], u[i, 1], n[i, 0], n[i, 1],
                    length[i], a, math.sin(a), math.cos(a))
            dep = NO_DEPARTURE
            count = 0
            if delta * ri > min_length:
                dep = DEPARTURE_ARC
                if dirn[i] > 0.0 and (smooth or delta >= beta):
                    count = departure_count(sx[i], sy[i], theta[i], ri, mode[i], delta, beta,
                                            alpha_max, kdot, ra, rb, rpx, rpy, rcover, wa, wb,
                                            r0)
                    if count == COUNT_UNANSWERED:
                        status[k] = UNANSWERED
                        continue
                    if count > 0:
                        dep = DEPARTURE_SPIRAL
            dep_len = 0.0
            if dep == DEPARTURE_ARC:
                dep_len = ri * delta
            elif dep == DEPARTURE_SPIRAL:
                dep_len = departure_length(ri, delta, beta, kdot, count)
            line = lam if lam > min_length else 0.0
            alpha[k] = a
            kind[k] = dep
            sub[k] = count
            rest[k] = dep_len + line + _spiral_length(final_radius(a, ri, beta, kdot), a)
            at[k] = t_s1
            if not math.isnan(joined):
                _, _, _, lam_j, t_j, delta_j, _ = join_point(
                    ri, cx[i], cy[i], mode[i], theta[i], extent[i], sigma[i], t_lo[i],
                    phi[i], e0[i, 0], e0[i, 1], u[i, 0], u[i, 1], n[i, 0], n[i, 1],
                    length[i], joined, kdot, alpha_max, beta)
                rest_j = (join_departure_length(ri, delta_j, kdot, alpha_max, min_length)
                          + (lam_j if lam_j > min_length else 0.0)
                          + _spiral_length(final_radius(joined, ri, beta, kdot), joined))
                # Without a smooth merge the arc's stops at q: the joined one has no stop.
                if (not smooth or rest_j < rest[k]
                        or (rest_j == rest[k] and joined > a)):
                    alpha[k] = joined
                    kind[k] = DEPARTURE_JOINED
                    sub[k] = 0
                    rest[k] = rest_j
                    at[k] = t_j
    for k in range(m):
        if status[k] == UNANSWERED:
            return alpha, kind, sub, rest, at, n_line, n_spiral, UNANSWERED
    return alpha, kind, sub, rest, at, n_line, n_spiral, 0


@njit(cache=True, nogil=True)
def _try(r: float, cx: float, cy: float, mode: float, dirn: float, theta: float,
         extent: float, sigma: float, t_lo: float, phi: float, e0x: float, e0y: float,
         ux: float, uy: float, nx: float, ny: float, length: float, sx: float, sy: float,
         a: float, la: np.ndarray, lb: np.ndarray, px: float, py: float, cover: float,
         wa: np.ndarray, wb: np.ndarray, r0: float, min_length: float, beta: float,
         alpha_max: float, kdot: float, way: int) -> tuple[int, bool]:
    """One try of :func:`_first_passing`: its merge-check code (or :data:`INFEASIBLE`,
    :data:`UNANSWERED`) and whether it passes. ``way`` (step 6.4): :data:`WAY_SMOOTH`, the
    smooth merge of :func:`_smooth_point`, which also needs its departure spirals clear
    (:func:`departure_count`); :data:`WAY_JOIN`, the joined merge of :func:`_join_point`,
    which also needs its half-spiral clear (:func:`join_clear`)."""
    sa = math.sin(a)
    ca = math.cos(a)
    a_j = d_j = h_j = 0.0
    radius = r
    if way == WAY_SMOOTH:
        psi, qx, qy, lam, _, delta, ok = _smooth_point(
            r, cx, cy, mode, theta, sx, sy, sigma, t_lo, phi, e0x, e0y, ux, uy, nx, ny,
            length, a, sa, ca, beta, kdot, min_length)
        radius = final_radius(a, r, beta, kdot)
    elif way == WAY_JOIN:
        _, a_j, d_j, h_j, r_eff, tau = join_shape(r, kdot, alpha_max)
        if math.isnan(a_j):
            return INFEASIBLE, False
        psi, qx, qy, lam, _, delta, ok = _join_point(
            r, cx, cy, mode, theta, extent, sigma, t_lo, phi, e0x, e0y, ux, uy, nx, ny,
            length, a, sa, ca, 0.5 * a_j, r_eff, tau, beta, kdot)
        radius = final_radius(a, r, beta, kdot)
    else:
        psi, qx, qy, lam, _, delta, ok = _merge_point(
            r, cx, cy, mode, dirn, theta, extent, sigma, t_lo, phi, e0x, e0y, ux, uy, nx, ny,
            length, a, sa, ca)
    if not ok:
        return INFEASIBLE, False
    code = _checks_anywhere(qx, qy, psi, lam, radius, sigma * a, la, lb, px, py, cover, wa,
                            wb, r0, min_length)
    if code != PASS or way == WAY_ARC:
        return code, code == PASS
    if way == WAY_JOIN:
        return code, join_clear(qx, qy, psi, mode, a_j, d_j, h_j, la, lb, px, py, cover, wa,
                                wb, r0) == CLEAR
    if not delta * r > min_length:
        return code, True
    count = departure_count(sx, sy, theta, r, mode, delta, beta, alpha_max, kdot, la, lb, px,
                            py, cover, wa, wb, r0)
    if count == COUNT_UNANSWERED:
        return UNANSWERED, False
    return code, count > 0


#: :func:`circle_extent`'s status: the whole circle keeps the clearance.
FULL_TURN = 1


#: :func:`circle_extent`'s status: the sweep ends at an extremity.
EXTREMITY = 0


#: :func:`circle_extent`'s status: the given walls do not hold every wall the circle's
#: question needs.
CIRCLE_NOT_COVERED = -1


@njit(cache=True, nogil=True)
def circle_extent(cx: float, cy: float, radius: float, phi0: float, sg: float,
                  wa: np.ndarray, wb: np.ndarray, clearance: float, px: float, py: float,
                  cover: float, angle_eps: float) -> tuple[float, int]:
    """Largest sweep [rad] from polar angle ``phi0`` around the circle (centre ``c``,
    ``radius``), turning by ``sg = +-1``, that keeps ``clearance`` from every wall
    (the maneuvering arcs' extremities of ``planner.endportions``), with
    :data:`FULL_TURN` (the whole circle keeps it, sweep ``2 pi``), :data:`EXTREMITY`, or
    :data:`CIRCLE_NOT_COVERED` (the walls, those within ``cover`` of ``p``, may miss one
    within ``clearance`` of the circle).

    The circle meets the ``clearance``-capsule of a wall only where it crosses one of the
    capsule's two offset lines or two end circles: these break points split it into
    intervals on which the status does not change, which the exact distance at each
    interval's middle decides, in sweep order up to the first blocked one. Break points
    within ``angle_eps`` of the start are ignored and the extremity is backed off by it.
    """
    if not _covers(cx, cy, radius + clearance, px, py, cover):
        return 0.0, CIRCLE_NOT_COVERED
    n = wa.shape[0]
    bp = np.empty(8 * n + 1)
    m = 0
    reach = radius + clearance
    for j in range(n):
        ax = wa[j, 0] - cx
        ay = wa[j, 1] - cy
        bx = wb[j, 0] - cx
        by = wb[j, 1] - cy
        if psd(0.0, 0.0, ax, ay, bx, by) > reach:
            continue
        length = math.hypot(bx - ax, by - ay)
        if length > 0.0:
            ux = (bx - ax) / length
            uy = (by - ay) / length
            for eps in (1.0, -1.0):
                dx = ax - eps * clearance * uy
                dy = ay + eps * clearance * ux
                du = dx * ux + dy * uy
                disc = du * du - (dx * dx + dy * dy) + radius * radius
                if disc >= 0.0:
                    root = math.sqrt(disc)
                    for sgn in (1.0, -1.0):
                        sp = -du + sgn * root
                        if 0.0 <= sp <= length:
                            bp[m] = math.atan2(dy + sp * uy, dx + sp * ux)
                            m += 1
        for e in range(2):
            ex = ax if e == 0 else bx
            ey = ay if e == 0 else by
            dist = math.hypot(ex, ey)
            if dist > 0.0:
                cos_t = (dist * dist + radius * radius - clearance * clearance) / (
                    2.0 * dist * radius)
                if abs(cos_t) <= 1.0:
                    base = math.atan2(ey, ex)
                    half = math.acos(cos_t)
                    bp[m] = base + half
                    bp[m + 1] = base - half
                    m += 2
    rho = np.empty(m)
    k = 0
    for i in range(m):
        x = ((bp[i] - phi0) * sg) % TWO_PI
        if angle_eps < x < TWO_PI - angle_eps:
            rho[k] = x
            k += 1
    rho = np.sort(rho[:k])
    prev = 0.0
    for i in range(k + 1):
        nxt = rho[i] if i < k else TWO_PI
        ang = phi0 + sg * 0.5 * (prev + nxt)
        x = cx + radius * math.cos(ang)
        y = cy + radius * math.sin(ang)
        for j in range(n):
            if psd(x, y, wa[j, 0], wa[j, 1], wb[j, 0], wb[j, 1]) < clearance:
                return max(0.0, prev - angle_eps), EXTREMITY
        prev = nxt
    return TWO_PI, FULL_TURN


@njit(cache=True, nogil=True)
def illinois_step(x: float, fx: float, lo: float, f_lo: float, hi: float, f_hi: float,
                  side: int) -> tuple[float, float, float, float, int]:
    """One update of an Illinois false-position bracket ``[lo, hi]`` (values ``f_lo``,
    ``f_hi`` of opposite signs) with ``f(x) = fx``: the end of ``fx``'s sign moves to
    ``x``; an end kept twice running has its value halved (``side``: the end that moved
    last, -1 low, 1 high, 0 none)."""
    if (fx > 0.0) == (f_lo > 0.0):
        if side == -1:
            f_hi *= 0.5
        return x, fx, hi, f_hi, -1
    if side == 1:
        f_lo *= 0.5
    return lo, f_lo, x, fx, 1


@njit(cache=True, nogil=True)
def rest_join_search(
    sx: float, sy: float, sth: float, grid_rho: np.ndarray, grid_r_eff: np.ndarray,
    grid_tau: np.ndarray, grid_alpha: np.ndarray, e0: np.ndarray, phi: np.ndarray,
    u: np.ndarray, nrm: np.ndarray, length: np.ndarray, rows: np.ndarray, kdot: float,
    alpha_max: float, r0: float, la: np.ndarray, lb: np.ndarray, px: float, py: float,
    cover: float, wa: np.ndarray, wb: np.ndarray, angle_eps: float, tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The shortest clear rest join (``planner.endportions.restjoin``) from the pose at
    rest ``(sx, sy, sth)`` [m, m, rad] onto each directed spine ``rows`` of the frame
    arrays (``e0 (m, 2)``, ``phi``, ``u``, left normal ``nrm``, ``length``).

    On the circle of radius ``rho`` on side ``mode`` (+1 left, -1 right) of the start,
    the half-spiral that ends with the spine's heading ends at ``c + mode r_eff (sin phi,
    -cos phi) + tau (cos phi, sin phi)`` (:func:`join_shape`): its offset from the
    spine's line and its position along it are linear in ``rho``, ``r_eff`` and ``tau``.
    The offset's sign changes are bracketed on the grid (``grid_rho`` with ``r_eff``,
    ``tau`` and the spiral's ``alpha`` there); a bracket whose ends both lie off the
    spine, or both sweep the arc backward, is passed over; the others are refined (false
    position, Illinois rule, with :func:`join_shape` itself) until the bracket is
    ``tol`` [m] wide or the offset vanishes, and the radius of least offset kept when
    that is below 1e-10 m. A zero is a join when the arc sweeps forward (the turn to the
    spine's heading less the half's ``eta``), its end lies on the spine, the arc keeps
    ``r0`` over its sweep (:func:`circle_extent`, on the local walls ``la``, ``lb`` within
    ``cover`` of ``p`` or else on all walls ``wa``, ``wb``) and so does the half
    (:func:`join_clear`). Spines further from the start than any join reaches (twice
    the largest radius and a metre) are not looked at.

    Returns
    -------
    tuple of arrays
        Per row: the radius [m] (NaN for none), the mode, where the join ends on the spine
        [m], its length [m] and its turn to the spine's heading [rad].
    """
    m = rows.shape[0]
    out_rho = np.full(m, np.nan)
    out_mode = np.zeros(m)
    out_t = np.zeros(m)
    out_len = np.full(m, np.inf)
    out_turn = np.zeros(m)
    g = grid_rho.shape[0]
    if g < 2:
        return out_rho, out_mode, out_t, out_len, out_turn
    reach = 2.0 * grid_rho[g - 1] + 1.0
    st, ct = math.sin(sth), math.cos(sth)
    for k in range(m):
        j = rows[k]
        e0x, e0y = e0[j, 0], e0[j, 1]
        ux, uy, nx, ny = u[j, 0], u[j, 1], nrm[j, 0], nrm[j, 1]
        f_len = length[j]
        if psd(sx, sy, e0x, e0y, e0x + f_len * ux, e0y + f_len * uy) > reach:
            continue
        f_phi = phi[j]
        sp, cp = math.sin(f_phi), math.cos(f_phi)
        # q - e0 = (s - e0) + mode rho (-sin th, cos th) + mode r_eff (sp, -cp)
        # + tau (cp, sp), seen along n (the offset z) and u (the position t).
        z0 = (sx - e0x) * nx + (sy - e0y) * ny
        t0 = (sx - e0x) * ux + (sy - e0y) * uy
        z_rho, t_rho = -st * nx + ct * ny, -st * ux + ct * uy
        z_eff, t_eff = sp * nx - cp * ny, sp * ux - cp * uy
        z_tau, t_tau = cp * nx + sp * ny, cp * ux + sp * uy
        for mode in (1.0, -1.0):
            turn = ((f_phi - sth) * mode) % TWO_PI
            z_prev = 0.0
            t_prev = 0.0
            for i in range(g):
                rho_i, eff_i, tau_i = grid_rho[i], grid_r_eff[i], grid_tau[i]
                z = z0 + mode * (rho_i * z_rho + eff_i * z_eff) + tau_i * z_tau
                t = t0 + mode * (rho_i * t_rho + eff_i * t_eff) + tau_i * t_tau
                if i == 0 or (z > 0.0) == (z_prev > 0.0):
                    z_prev, t_prev = z, t
                    continue
                lo, hi, z_lo, z_hi = grid_rho[i - 1], rho_i, z_prev, z
                off = ((t < -0.5 and t_prev < -0.5)
                       or (t > f_len + 0.5 and t_prev > f_len + 0.5))
                z_prev, t_prev = z, t
                # alpha falls as rho grows: the sweep is largest at the bracket's top.
                if off or turn - 0.5 * grid_alpha[i] < -1e-9:
                    continue
                side = 0
                best, z_best = lo, z_lo
                for _ in range(200):
                    if hi - lo <= tol:
                        break
                    mid = (lo * z_hi - hi * z_lo) / (z_hi - z_lo)
                    if not lo < mid < hi:
                        mid = 0.5 * (lo + hi)
                    _, _, _, _, r_eff, tau = join_shape(mid, kdot, alpha_max)
                    z_mid = z0 + mode * (mid * z_rho + r_eff * z_eff) + tau * z_tau
                    if abs(z_mid) < abs(z_best):
                        best, z_best = mid, z_mid
                    if z_mid == 0.0:
                        break
                    lo, z_lo, hi, z_hi, side = illinois_step(mid, z_mid, lo, z_lo, hi, z_hi,
                                                             side)
                rho = best
                if abs(z_hi) < abs(z_best):
                    rho, z_best = hi, z_hi
                # The end on the spine's line, well inside the chain tolerance of the
                # assembly (or no join).
                if not abs(z_best) <= 1e-10:
                    continue
                half, alpha, d, height, r_eff, tau = join_shape(rho, kdot, alpha_max)
                if math.isnan(alpha):
                    continue
                sweep = turn - 0.5 * alpha
                t = t0 + mode * (rho * t_rho + r_eff * t_eff) + tau * t_tau
                if sweep < -1e-12 or not 0.0 <= t <= f_len:
                    continue
                total = rho * max(sweep, 0.0) + half
                if total >= out_len[k]:
                    continue
                cx = sx - mode * rho * st
                cy = sy + mode * rho * ct
                qx = e0x + t * ux
                qy = e0y + t * uy
                phi0 = math.atan2(sy - cy, sx - cx)
                ext, status = circle_extent(cx, cy, rho, phi0, mode, la, lb, r0, px, py,
                                            cover, angle_eps)
                if status == CIRCLE_NOT_COVERED:
                    ext, status = circle_extent(cx, cy, rho, phi0, mode, wa, wb, r0, 0.0,
                                                0.0, math.inf, angle_eps)
                if sweep > ext:
                    continue
                if join_clear(qx, qy, f_phi, mode, alpha, d, height, la, lb, px, py, cover,
                              wa, wb, r0) != CLEAR:
                    continue
                out_rho[k] = rho
                out_mode[k] = mode
                out_t[k] = t
                out_len[k] = total
                out_turn[k] = turn
    return out_rho, out_mode, out_t, out_len, out_turn
