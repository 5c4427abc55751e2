"""Compiled exact geometry of lines, arcs and spirals (numba, nopython).

The questions the upper layers ask tens of thousands of times per query, answered in
compiled loops with early exits: point-segment, segment-segment and arc-segment
distances, the exact test of a bounding region against walls (:func:`region_clear`, the
implementation behind :meth:`planner.curves.BoundingRegion.is_clear`), ``D``/``H`` of a
spiral by a 16-node Gauss-Legendre rule (:func:`spiral_dh`), its BR2
(:func:`spiral_region`), and the validator's clearance proofs of every segment of a path
in one pass (:func:`clearance_proofs`). They are the implementation, not a second copy;
the tests check them against the numpy geometry of :mod:`planner.geometry` and
:mod:`planner.curves`.

Conventions shared by every kernel module of the planner: walls are two ``(N, 2)`` float
arrays of end points ``a``, ``b``; a region is a chain of ``(K, 2)`` vertices with, when
``has_arc``, the closing arc ``(cx, cy, radius, start, sweep)``; "closer than ``rho``"
counts touching (distance at most :data:`TOUCH`). Kernels are cached on disk
(``cache=True``) and release the GIL (``nogil=True``), so a planning thread does not
stall a control loop. numba keys a cached kernel on its own file only: after editing this
module, ``make clean-cache`` drops the stale compiled copies of the kernels that call it.

Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


#: Distances up to this count as touching [m].
TOUCH = 1e-12


#: Margin of the region test's pre-filter on the arc's circle [m], far above the rounding
#: of the distances it compares.
CIRCLE_MARGIN = 1e-9


#: Below this deflection [rad] a spiral's region is closed by its chord, not its arc (the
#: inscribing circle's rounding would be of order ``eps d / |alpha|``; planner.curves.regions
#: uses the same bound).
ARC_MIN_DEFLECTION = 1e-4


_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


#: Gauss-Legendre rule for ``D`` and ``H`` on ``[0, 1/2]``: 16 nodes agree with the 48 of
#: :func:`planner.curves.D` to rounding (1.5e-15 over ``|alpha| <= 2 pi``) at a third of
#: the cost; the region of every try of a merge needs them.
_DH_T = 0.25 * (_GL_X + 1.0)


_DH_W = 0.5 * _GL_W


@njit(cache=True, nogil=True)
def spiral_dh(a: float) -> tuple[float, float]:
    """``D(a)`` and ``H(a)`` of :mod:`planner.curves.spiral` (to rounding) [-]."""
    d = 0.0
    h = 0.0
    for i in range(_DH_T.shape[0]):
        t = _DH_T[i]
        ph = a * (1.5 - 2.0 * t * t) * t
        d += math.cos(ph) * _DH_W[i]
        h += math.sin(ph) * _DH_W[i]
    return d, 0.5 * h


@njit(cache=True, nogil=True)
def psd(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from the point ``p`` to the segment ``a``-``b`` [m]."""
    dx = bx - ax
    dy = by - ay
    dd = dx * dx + dy * dy
    t = 0.0
    if dd > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / dd
        t = min(max(t, 0.0), 1.0)
    ex = px - (ax + t * dx)
    ey = py - (ay + t * dy)
    return math.sqrt(ex * ex + ey * ey)


@njit(cache=True, nogil=True)
def _near(d: float, rho: float) -> bool:
    return d < rho or d <= TOUCH


@njit(cache=True, nogil=True)
def crosses(p0x: float, p0y: float, p1x: float, p1y: float,
            q0x: float, q0y: float, q1x: float, q1y: float) -> bool:
    """Whether segment ``p0``-``p1`` properly crosses ``q0``-``q1`` (strict signs)."""
    ux = p1x - p0x
    uy = p1y - p0y
    vx = q1x - q0x
    vy = q1y - q0y
    d1 = ux * (q0y - p0y) - uy * (q0x - p0x)
    d2 = ux * (q1y - p0y) - uy * (q1x - p0x)
    d3 = vx * (p0y - q0y) - vy * (p0x - q0x)
    d4 = vx * (p1y - q0y) - vy * (p1x - q0x)
    return (((d1 > 0.0) and (d2 < 0.0)) or ((d1 < 0.0) and (d2 > 0.0))) and (
        ((d3 > 0.0) and (d4 < 0.0)) or ((d3 < 0.0) and (d4 > 0.0)))


@njit(cache=True, nogil=True)
def segment_closer(p0x: float, p0y: float, p1x: float, p1y: float,
                   q0x: float, q0y: float, q1x: float, q1y: float, rho: float) -> bool:
    """Whether the two segments come closer than ``rho`` > 0 [m] (or touch)."""
    if (_near(psd(p0x, p0y, q0x, q0y, q1x, q1y), rho)
            or _near(psd(p1x, p1y, q0x, q0y, q1x, q1y), rho)
            or _near(psd(q0x, q0y, p0x, p0y, p1x, p1y), rho)
            or _near(psd(q1x, q1y, p0x, p0y, p1x, p1y), rho)):
        return True
    return crosses(p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y)


@njit(cache=True, nogil=True)
def in_sweep(phi: float, start: float, sweep: float) -> bool:
    """Whether the polar angle ``phi`` lies on the arc from ``start`` sweeping ``sweep``."""
    if abs(sweep) >= TWO_PI:
        return True
    s = 1.0 if sweep >= 0.0 else -1.0
    rel = ((phi - start) * s) % TWO_PI
    return rel <= abs(sweep) + 1e-12


@njit(cache=True, nogil=True)
def point_arc(px: float, py: float, cx: float, cy: float, radius: float, start: float,
              sweep: float) -> float:
    """Distance from the point ``p`` to the arc [m]."""
    dx = px - cx
    dy = py - cy
    rho = math.hypot(dx, dy)
    if rho > 0.0 and in_sweep(math.atan2(dy, dx), start, sweep):
        return abs(rho - radius)
    e0x = cx + radius * math.cos(start)
    e0y = cy + radius * math.sin(start)
    e1x = cx + radius * math.cos(start + sweep)
    e1y = cy + radius * math.sin(start + sweep)
    # sqrt of the squares, as numpy's norm in planner.geometry.point_arc_distance.
    d0 = math.sqrt((px - e0x) * (px - e0x) + (py - e0y) * (py - e0y))
    d1 = math.sqrt((px - e1x) * (px - e1x) + (py - e1y) * (py - e1y))
    return min(d0, d1)


@njit(cache=True, nogil=True)
def arc_segment(cx: float, cy: float, radius: float, start: float, sweep: float,
                ax: float, ay: float, bx: float, by: float) -> float:
    """Exact distance between the arc and the segment ``a``-``b`` [m]: the least of the
    end-point distances, the foot of the perpendicular from the centre and the
    crossings (see :func:`planner.geometry.arc_segment_distance`)."""
    e0x = cx + radius * math.cos(start)
    e0y = cy + radius * math.sin(start)
    e1x = cx + radius * math.cos(start + sweep)
    e1y = cy + radius * math.sin(start + sweep)
    best = min(psd(e0x, e0y, ax, ay, bx, by), psd(e1x, e1y, ax, ay, bx, by))
    best = min(best, point_arc(ax, ay, cx, cy, radius, start, sweep))
    best = min(best, point_arc(bx, by, cx, cy, radius, start, sweep))
    abx = bx - ax
    aby = by - ay
    denom = abx * abx + aby * aby
    safe = denom if denom > 0.0 else 1.0
    tf = ((cx - ax) * abx + (cy - ay) * aby) / safe
    tf = min(max(tf, 0.0), 1.0)
    best = min(best, point_arc(ax + tf * abx, ay + tf * aby, cx, cy, radius, start, sweep))
    if best == 0.0 or denom <= 0.0:
        return best
    fax = ax - cx
    fay = ay - cy
    qb = 2.0 * (fax * abx + fay * aby)
    qc = fax * fax + fay * fay - radius * radius
    disc = qb * qb - 4.0 * denom * qc
    if disc < 0.0:
        return best
    root = math.sqrt(disc)
    for sign in (-1.0, 1.0):
        t = (-qb + sign * root) / (2.0 * safe)
        if 0.0 <= t <= 1.0:
            phi = math.atan2(ay + t * aby - cy, ax + t * abx - cx)
            if in_sweep(phi, start, sweep):
                return 0.0
    return best


@njit(cache=True, nogil=True)
def _parity(px: float, py: float, v: np.ndarray, k: int) -> bool:
    """Crossing parity of the ray ``p + t (1, 0)``, t > 0, with the closed polygon of the
    first ``k`` vertices (half-open in y, as ``planner.curves.regions._crossing_parity``)."""
    odd = False
    for i in range(k):
        ax = v[i, 0]
        ay = v[i, 1]
        j = i + 1 if i + 1 < k else 0
        bx = v[j, 0]
        by = v[j, 1]
        if (ay > py) != (by > py):
            dy = by - ay if by != ay else 1.0
            if ax + (py - ay) * (bx - ax) / dy > px:
                odd = not odd
    return odd


@njit(cache=True, nogil=True)
def _interior(px: float, py: float, v: np.ndarray, has_arc: bool, cx: float, cy: float,
              radius: float, start: float, sweep: float) -> bool:
    """``BoundingRegion._interior`` of one point (not on the boundary)."""
    k = v.shape[0]
    if not has_arc:
        if k < 3:
            return False
        return _parity(px, py, v, k)
    in_poly = _parity(px, py, v, k)
    c0x = v[k - 1, 0]
    c0y = v[k - 1, 1]
    chx = v[0, 0] - c0x
    chy = v[0, 1] - c0y
    mid = start + 0.5 * sweep
    mx = cx + radius * math.cos(mid)
    my = cy + radius * math.sin(mid)
    side_mid = chx * (my - c0y) - chy * (mx - c0x)
    side = chx * (py - c0y) - chy * (px - c0x)
    in_disc = math.hypot(px - cx, py - cy) <= radius
    in_seg = in_disc and side * (1.0 if side_mid >= 0.0 else -1.0) >= 0.0
    on_chord = side == 0.0 and psd(px, py, c0x, c0y, v[0, 0], v[0, 1]) == 0.0
    return (in_poly != in_seg) and not on_chord


@njit(cache=True, nogil=True)
def region_clear(v: np.ndarray, has_arc: bool, cx: float, cy: float, radius: float,
                 start: float, sweep: float, wa: np.ndarray, wb: np.ndarray,
                 clearance: float) -> bool:
    """Whether every point of the region keeps ``clearance`` [m] from every wall.

    ``all(distance_to_segments >= clearance)`` of :class:`planner.curves.BoundingRegion`,
    wall by wall: a wall whose box lies farther than ``clearance`` from the region's box
    is skipped; otherwise the region's vertices against the wall, the wall's end points
    against the straight edges, the arc (walls near its circle only), proper crossings of
    the edges and, last, whether the wall lies inside (its first end point, by parity).
    """
    n = wa.shape[0]
    if n == 0 or not clearance > 0.0:
        return True
    k = v.shape[0]
    n_edges = k - 1 if has_arc else k
    lox = v[0, 0]
    hix = v[0, 0]
    loy = v[0, 1]
    hiy = v[0, 1]
    for i in range(1, k):
        lox = min(lox, v[i, 0])
        hix = max(hix, v[i, 0])
        loy = min(loy, v[i, 1])
        hiy = max(hiy, v[i, 1])
    if has_arc:
        for m in range(4):
            ang = 0.5 * math.pi * m
            if in_sweep(ang, start, sweep):
                x = cx + radius * math.cos(ang)
                y = cy + radius * math.sin(ang)
                lox = min(lox, x)
                hix = max(hix, x)
                loy = min(loy, y)
                hiy = max(hiy, y)
    pad = max(clearance, TOUCH)
    near_c = clearance + CIRCLE_MARGIN
    for j in range(n):
        ax = wa[j, 0]
        ay = wa[j, 1]
        bx = wb[j, 0]
        by = wb[j, 1]
        if (min(ax, bx) > hix + pad or max(ax, bx) < lox - pad
                or min(ay, by) > hiy + pad or max(ay, by) < loy - pad):
            continue
        for i in range(k):
            if _near(psd(v[i, 0], v[i, 1], ax, ay, bx, by), clearance):
                return False
        for i in range(n_edges):
            i2 = i + 1 if i + 1 < k else 0
            if (_near(psd(ax, ay, v[i, 0], v[i, 1], v[i2, 0], v[i2, 1]), clearance)
                    or _near(psd(bx, by, v[i, 0], v[i, 1], v[i2, 0], v[i2, 1]), clearance)):
                return False
        if has_arc:
            d_min = psd(cx, cy, ax, ay, bx, by)
            d_max = max(math.hypot(ax - cx, ay - cy), math.hypot(bx - cx, by - cy))
            if (d_min - radius < near_c and radius - d_max < near_c
                    and arc_segment(cx, cy, radius, start, sweep, ax, ay, bx, by)
                    < clearance):
                return False
        for i in range(n_edges):
            i2 = i + 1 if i + 1 < k else 0
            if crosses(ax, ay, bx, by, v[i, 0], v[i, 1], v[i2, 0], v[i2, 1]):
                return False
        if _interior(ax, ay, v, has_arc, cx, cy, radius, start, sweep):
            return False
    return True


@njit(cache=True, nogil=True)
def spiral_region(x: float, y: float, theta: float, d: float, alpha: float
                  ) -> tuple[np.ndarray, bool, float, float, float, float, float]:
    """BR2 of the cubic spiral of size ``d`` and signed deflection ``alpha`` placed at
    ``(x, y, theta)`` (``planner.curves.br2``, BR1 where the cap does not cut it):
    the vertex chain and the closing arc ``(has_arc, cx, cy, radius, start, sweep)``."""
    a = abs(alpha)
    dd, hh = spiral_dh(a)
    height = d * hh / dd
    s_half = math.sin(0.5 * a)
    t = height / s_half
    c1 = math.cos(theta)
    s1 = math.sin(theta)
    half = 0.5 * alpha
    lx = d * math.cos(half)
    ly = d * math.sin(half)
    ex = x + c1 * lx - s1 * ly
    ey = y + s1 * lx + c1 * ly
    et = theta + alpha
    if a < math.pi and t >= 0.5 * d / math.cos(0.5 * a):
        t_corner = 0.5 * d / math.cos(0.5 * a)
        v = np.empty((3, 2))
        v[0, 0] = x
        v[0, 1] = y
        v[1, 0] = x + t_corner * c1
        v[1, 1] = y + t_corner * s1
        v[2, 0] = ex
        v[2, 1] = ey
    else:
        v = np.empty((4, 2))
        v[0, 0] = x
        v[0, 1] = y
        v[1, 0] = x + t * c1
        v[1, 1] = y + t * s1
        v[2, 0] = ex - t * math.cos(et)
        v[2, 1] = ey - t * math.sin(et)
        v[3, 0] = ex
        v[3, 1] = ey
    if a < ARC_MIN_DEFLECTION:
        return v, False, 0.0, 0.0, 0.0, 0.0, 0.0
    sign = 1.0 if alpha >= 0.0 else -1.0
    r = d / (2.0 * s_half)
    return (v, True, x - sign * r * math.sin(theta), y + sign * r * math.cos(theta), r,
            theta - sign * 0.5 * math.pi, alpha)


#: :func:`clearance_proofs`' kinds of segment: a line ``(x0, y0, x1, y1)``, a circular arc
#: ``(cx, cy, radius, start, sweep)``, a cubic spiral ``(x, y, theta, d, alpha)`` (its BR2).
PROOF_LINE, PROOF_ARC, PROOF_SPIRAL = 0, 1, 2


@njit(cache=True, nogil=True)
def _box_gap(lox: float, loy: float, hix: float, hiy: float, ax: float, ay: float,
             bx: float, by: float, rho: float) -> bool:
    """Whether the segment ``a``-``b`` lies farther than ``rho`` from the box in x or y
    (then farther than ``rho`` from anything in the box)."""
    return (min(ax, bx) > hix + rho or max(ax, bx) < lox - rho
            or min(ay, by) > hiy + rho or max(ay, by) < loy - rho)


@njit(cache=True, nogil=True)
def clearance_proofs(kind: np.ndarray, geo: np.ndarray, wa: np.ndarray, wb: np.ndarray,
                     clearance: float) -> np.ndarray:
    """Whether each segment keeps at least ``clearance`` > 0 [m] from every wall, exactly:
    row ``k`` of ``geo`` is a segment of kind ``kind[k]`` (:data:`PROOF_LINE`,
    :data:`PROOF_ARC`: its exact distance to each wall; :data:`PROOF_SPIRAL`: its BR2,
    :func:`spiral_region`, by :func:`region_clear`, which contains the spiral; a spiral so
    straight that its half-sine rounds to 0 is left unproven). Walls whose box lies
    farther than ``clearance`` from the segment's box are skipped."""
    m = kind.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    for k in range(m):
        if kind[k] == PROOF_SPIRAL:
            if math.sin(0.5 * abs(geo[k, 4])) == 0.0:
                continue  # a straight spiral (planner.curves.regions' own bound): not proven here
            v, has_arc, cx, cy, rr, st, sw = spiral_region(geo[k, 0], geo[k, 1], geo[k, 2],
                                                           geo[k, 3], geo[k, 4])
            out[k] = region_clear(v, has_arc, cx, cy, rr, st, sw, wa, wb, clearance)
            continue
        line = kind[k] == PROOF_LINE
        g0, g1, g2, g3, g4 = geo[k, 0], geo[k, 1], geo[k, 2], geo[k, 3], geo[k, 4]
        if line:
            lox, hix, loy, hiy = min(g0, g2), max(g0, g2), min(g1, g3), max(g1, g3)
        else:
            lox, hix, loy, hiy = g0 - g2, g0 + g2, g1 - g2, g1 + g2
        ok = True
        for w in range(wa.shape[0]):
            ax, ay, bx, by = wa[w, 0], wa[w, 1], wb[w, 0], wb[w, 1]
            if _box_gap(lox, loy, hix, hiy, ax, ay, bx, by, clearance):
                continue
            if line:
                if segment_closer(g0, g1, g2, g3, ax, ay, bx, by, clearance):
                    ok = False
                    break
            elif arc_segment(g0, g1, g2, g3, g4, ax, ay, bx, by) < clearance:
                ok = False
                break
        out[k] = ok
    return out
