"""Dubins' shortest forward paths: a lower bound on the length of bounded-curvature curves.

Dubins (1957) showed that among the forward curves from one pose to another whose
curvature never exceeds ``1 / radius`` (arc length parametrised, heading continuous) a
shortest one is made of at most three pieces, each an arc of that radius (``L``: left,
``R``: right) or a line (``S``): one of the six words ``LSL``, ``RSR``, ``LSR``,
``RSL``, ``RLR`` and ``LRL``. Every forward piece the planner drives (lines, arcs of
curvature at most ``kappa_max``, cubic spirals and their halves, whose curvature peaks
at most there) is such a curve, so the shortest word is a lower bound on its length:
what orders and prunes the candidates of :mod:`planner.query.direct`.

Each word is solved in closed form in the frame whose ``x`` axis runs from the start's
position to the goal's, with lengths in units of ``radius``: ``d`` is the distance, ``a``
and ``b`` the headings of the start and the goal in that frame. The words' segment
lengths ``(t, p, q)`` are returned as well, so that a test can build each word and check
that it ends at the goal. Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.geometry import FloatArray

__all__ = ["WORDS", "dubins_lengths", "dubins_words"]

#: The words in the order of :func:`dubins_words`' rows: per segment, +1 a left arc,
#: -1 a right arc, 0 a line.
WORDS = ((1, 0, 1), (-1, 0, -1), (1, 0, -1), (-1, 0, 1), (-1, 1, -1), (1, -1, 1))

#: Slack on the feasibility tests of the words (a squared length or a cosine rounded
#: just past its bound is its bound).
_SLACK = 1e-9

_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True)
def _mod(x: float) -> float:
    """``x`` in ``[0, 2 pi)``, a value rounded to just below ``2 pi`` taken as 0: an arc
    that should be empty is not made a full loop by rounding."""
    m = x - _TWO_PI * math.floor(x / _TWO_PI)
    return 0.0 if m > _TWO_PI - _SLACK else m


@njit(cache=True, nogil=True)
def _words(x0: float, y0: float, th0: float, x1: float, y1: float, th1: float,
           radius: float, out: np.ndarray) -> None:
    """The six words' ``(t, p, q)`` from ``(x0, y0, th0)`` to ``(x1, y1, th1)`` in units
    of ``radius``, one row each in ``out`` (NaN where a word has no solution; ``LSL``
    and ``RSR`` always have one)."""
    dx, dy = x1 - x0, y1 - y0
    d = math.hypot(dx, dy) / radius
    phi = math.atan2(dy, dx) if d > 0.0 else 0.0
    a, b = _mod(th0 - phi), _mod(th1 - phi)
    sa, ca, sb, cb = math.sin(a), math.cos(a), math.sin(b), math.cos(b)
    cab = math.cos(a - b)
    out[:, :] = math.nan
    # LSL: the line joins the two left circles' centres' offsets, at heading g; where
    # the circles coincide (no line) the whole turn is one arc, whatever g rounds to.
    lx, ly = d + sa - sb, cb - ca
    p = math.hypot(lx, ly)
    g = math.atan2(ly, lx) if p > _SLACK else a
    out[0, 0], out[0, 1], out[0, 2] = _mod(g - a), p, _mod(b - g)
    # RSR
    lx, ly = d - sa + sb, ca - cb
    p = math.hypot(lx, ly)
    g = math.atan2(ly, lx) if p > _SLACK else a
    out[1, 0], out[1, 1], out[1, 2] = _mod(a - g), p, _mod(g - b)
    # LSR: the line crosses between a left and a right circle.
    p2 = d * d - 2.0 + 2.0 * cab + 2.0 * d * (sa + sb)
    if p2 >= -_SLACK:
        p = math.sqrt(max(p2, 0.0))
        g = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out[2, 0], out[2, 1], out[2, 2] = _mod(g - a), p, _mod(g - b)
    # RSL
    p2 = d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb)
    if p2 >= -_SLACK:
        p = math.sqrt(max(p2, 0.0))
        g = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out[3, 0], out[3, 1], out[3, 2] = _mod(a - g), p, _mod(b - g)
    # RLR: three arcs, the middle one the other way and longer than a half turn.
    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
    if abs(c) <= 1.0 + _SLACK:
        p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
        t = _mod(a - math.atan2(ca - cb, d - sa + sb) + 0.5 * p)
        out[4, 0], out[4, 1], out[4, 2] = t, p, _mod(a - b - t + p)
    # LRL
    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
    if abs(c) <= 1.0 + _SLACK:
        p = _TWO_PI - math.acos(min(max(c, -1.0), 1.0))
        t = _mod(-a - math.atan2(ca - cb, d + sa - sb) + 0.5 * p)
        out[5, 0], out[5, 1], out[5, 2] = t, p, _mod(b - a - t + p)


@njit(cache=True, nogil=True)
def _lengths(p: np.ndarray, q: np.ndarray, radius: float) -> np.ndarray:
    n = p.shape[0]
    out = np.empty(n)
    words = np.empty((6, 3))
    for i in range(n):
        _words(p[i, 0], p[i, 1], p[i, 2], q[i, 0], q[i, 1], q[i, 2], radius, words)
        best = math.inf
        for w in range(6):
            total = words[w, 0] + words[w, 1] + words[w, 2]
            if total < best:  # NaN (no solution) compares false
                best = total
        out[i] = best * radius
    return out


def dubins_lengths(p: FloatArray, q: FloatArray, radius: float) -> FloatArray:
    """The length [m] of the shortest forward curve of curvature at most ``1 / radius``
    from each pose ``p[i]`` to ``q[i]`` (rows ``x, y, theta``; ``radius`` > 0 [m])."""
    if not radius > 0.0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    return np.asarray(_lengths(np.ascontiguousarray(p, dtype=float),
                               np.ascontiguousarray(q, dtype=float), float(radius)))


def dubins_words(p: FloatArray, q: FloatArray, radius: float) -> FloatArray:
    """The six words' segment lengths ``(t, p, q)`` [m] from the pose ``p`` to ``q``
    (``x, y, theta``), in the order of :data:`WORDS`; NaN where a word has no solution."""
    if not radius > 0.0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    out = np.empty((6, 3))
    _words(float(p[0]), float(p[1]), float(p[2]), float(q[0]), float(q[1]), float(q[2]),
           float(radius), out)
    return out * radius
