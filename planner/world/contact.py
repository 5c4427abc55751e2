"""Where a disc sliding along a ray first touches a wall (exact, compiled).

The disc of radius ``r0`` at ``origin + t u`` touches wall ``a-b`` where the ray enters
the wall's capsule: the two lines parallel to the wall at ``r0`` over its extent and the
two circles of radius ``r0`` at its ends. The first such ``t`` over every wall is the
distance the disc slides; callers confirm it with :meth:`World.segment_is_clear`, which
decides where rounding makes the two disagree.

Lengths in [m].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.geometry import FloatArray
from planner.world.model import World

__all__ = ["first_contact"]


@njit(cache=True, nogil=True)
def _first_contacts(origin: np.ndarray, u: np.ndarray, wa: np.ndarray, wb: np.ndarray,
                    r0: float) -> np.ndarray:
    """:func:`first_contact` on the wall arrays, one origin after another."""
    m = origin.shape[0]
    out = np.full(m, np.inf)
    for i in range(m):
        ox, oy, dx, dy = origin[i, 0], origin[i, 1], u[i, 0], u[i, 1]
        best = np.inf
        for w in range(wa.shape[0]):
            ax, ay = wa[w, 0], wa[w, 1]
            ex, ey = wb[w, 0] - ax, wb[w, 1] - ay
            length = math.hypot(ex, ey)
            ex, ey = ex / length, ey / length
            nx, ny = -ey, ex
            rx, ry = ox - ax, oy - ay
            along = rx * ex + ry * ey
            across = rx * nx + ry * ny
            # Already within r0 of the wall: no room at all.
            seg = min(max(along, 0.0), length)
            if math.hypot(along - seg, across) < r0:
                best = 0.0
                break
            d_along = dx * ex + dy * ey
            d_across = dx * nx + dy * ny
            # A motion parallel to the wall never meets its sides.
            if d_across != 0.0:
                for side in (-r0, r0):
                    t = (side - across) / d_across
                    s = along + t * d_along
                    if t >= 0.0 and 0.0 <= s <= length and t < best:
                        best = t
            for cx, cy in ((ax, ay), (wb[w, 0], wb[w, 1])):
                px, py = ox - cx, oy - cy
                bb = px * dx + py * dy
                disc = bb * bb - (px * px + py * py - r0 * r0)
                if disc >= 0.0:
                    t = -bb - math.sqrt(disc)
                    if 0.0 <= t < best:
                        best = t
        out[i] = best
    return out


def first_contact(
    world: World, origin: FloatArray, u: FloatArray, r0: float
) -> FloatArray:
    """Distance [m] a disc of radius ``r0`` slides from each origin along ``u`` to a wall.

    Exact: the first ``t >= 0`` where ``origin + t u`` comes within ``r0`` of a wall, i.e.
    enters the wall's capsule (two lines parallel to the wall at ``r0`` over its extent, and
    two circles of radius ``r0`` at its ends). 0 where the disc already touches a wall, inf
    where it never does. ``origin`` and ``u`` are ``(M, 2)``.
    """
    out: FloatArray = _first_contacts(np.ascontiguousarray(origin, dtype=float).reshape(-1, 2),
                                      np.ascontiguousarray(u, dtype=float).reshape(-1, 2),
                                      world.walls.a, world.walls.b, float(r0))
    return out
