"""The classical construction of the common tangents of two circles, for the tests.

The merges of :mod:`planner.endportions` parametrise the tangent line by the merging
deflection alone; the tests compare that with this textbook construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.geometry import Point


@dataclass(frozen=True, slots=True)
class Tangent:
    """A directed common tangent from circle 1 to circle 2: departure ``p1``, arrival ``p2``."""

    p1: Point
    p2: Point
    heading: float


def common_tangents(
    c1: Point, o1: int, c2: Point, o2: int, r: float
) -> Tangent | None:
    """The directed tangent line leaving circle 1 and joining circle 2 (equal radii ``r``).

    A robot driving circle 1 with orientation ``o1`` (+1 counter-clockwise, -1 clockwise)
    leaves it along the tangent and continues on circle 2 with orientation ``o2``. Same
    orientations use the outer tangent (parallel to the centre line), opposite ones the
    inner tangent (through the centre line), which needs centre distance >= ``2 r``.

    Returns
    -------
    Tangent or None
        ``None`` when the circles admit no such tangent.
    """
    dx, dy = c2.x - c1.x, c2.y - c1.y
    d = math.hypot(dx, dy)
    if d == 0.0:
        return None
    w = math.atan2(dy, dx)
    if o1 == o2:
        psi = w
    else:
        if d < 2.0 * r:
            return None
        # In the line's frame c2 - c1 = (lambda, -2 o1 r): the line passes between them.
        psi = w + o1 * math.asin(2.0 * r / d)
    # The centre lies o * r to the left of the heading, so the contact is o * r to the right.
    rx, ry = math.sin(psi), -math.cos(psi)
    p1 = Point(c1.x + o1 * r * rx, c1.y + o1 * r * ry)
    p2 = Point(c2.x + o2 * r * rx, c2.y + o2 * r * ry)
    return Tangent(p1, p2, psi)


__all__ = [
    "Tangent",
    "common_tangents",
]
