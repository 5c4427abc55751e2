"""Generated worlds of the end-portion tests (shared by them)."""

from __future__ import annotations

from planner.geometry import Point, Pose
from planner.roadmaps import Spine, SpineKind
from planner.world import World


def room_with_a_spine(width: float, height: float, x0: float, fx: float, fy: float,
                      theta: float, r0: float) -> tuple[World, Spine, Pose]:
    """A room ``width`` x ``height`` [m] with a spine along its middle from ``x0`` to
    ``width - x0`` [m], and a pose at the fractions ``fx``, ``fy`` of its part more than
    ``r0`` and 5 cm from the walls."""
    world = World.from_polygons([[0, 0], [width, 0], [width, height], [0, height]],
                                name="room")
    spine = Spine(0, Point(x0, 0.5 * height), Point(width - x0, 0.5 * height),
                  SpineKind.WALL)
    margin = r0 + 0.05
    p = Pose(margin + fx * (width - 2 * margin), margin + fy * (height - 2 * margin), theta)
    return world, spine, p
