"""Shared hypothesis strategies: small generated rectilinear worlds.

A world is a rectangular or L-shaped building with a few rectangles in it. Coordinates are
often on a 0.5 m lattice so that rectangles overlap, touch each other and touch the outer
wall (exercising merging), and sometimes off it; sometimes four wall rectangles enclose a
room, which leaves a hole (free space) in the merged obstacle.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st
from shapely.geometry import Polygon

from planner.world import MapData, MapWarning, World, map_from_polygons


@dataclass(frozen=True)
class WorldSpec:
    """Polygons of a generated world [m], before validation and merging."""

    boundary: list[list[float]]
    obstacles: list[list[list[float]]]

    def map_data(self) -> MapData:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)
            return map_from_polygons(self.boundary, self.obstacles, name="generated")

    def world(self) -> World:
        return World(self.map_data())


def rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    """Counter-clockwise rectangle."""
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def _coordinate(lo: float, hi: float) -> st.SearchStrategy[float]:
    lattice = st.integers(int(np.ceil(lo * 2)), int(np.floor(hi * 2))).map(lambda k: k / 2)
    # 0.1 mm resolution: no sliver of free space thinner than that (the normals test steps
    # 1 um off each wall), as in real maps.
    fine = st.floats(lo, hi, allow_nan=False, allow_infinity=False).map(lambda v: round(v, 4))
    return st.one_of(lattice, fine)


@st.composite
def world_specs(draw: st.DrawFn, max_obstacles: int = 6) -> WorldSpec:
    """A building and up to ``max_obstacles`` rectangles (plus maybe a walled room)."""
    width = draw(st.sampled_from([6.0, 8.0, 10.0]))
    height = draw(st.sampled_from([5.0, 7.0, 9.0]))
    if draw(st.booleans()):
        boundary = rect(0.0, 0.0, width, height)
    else:
        cx, cy = width / 2, height / 2
        boundary = [[0.0, 0.0], [width, 0.0], [width, cy], [cx, cy], [cx, height], [0.0, height]]
    outline = Polygon(boundary)
    obstacles: list[list[list[float]]] = []
    for _ in range(draw(st.integers(0, max_obstacles))):
        x0 = draw(_coordinate(0.0, width - 0.2))
        y0 = draw(_coordinate(0.0, height - 0.2))
        w = round(draw(st.floats(0.1, width / 3)), 4)
        h = round(draw(st.floats(0.1, height / 3)), 4)
        candidate = rect(x0, y0, min(x0 + w, width), min(y0 + h, height))
        if outline.covers(Polygon(candidate)):
            obstacles.append(candidate)
    if draw(st.booleans()):
        # Four walls 0.25 m thick around a room: their union has a hole.
        x0 = draw(st.sampled_from([0.5, 1.0]))
        y0 = draw(st.sampled_from([0.5, 1.0]))
        x1, y1 = x0 + 2.0, y0 + 2.0
        t = 0.25
        obstacles += [
            rect(x0, y0, x1, y0 + t),
            rect(x0, y1 - t, x1, y1),
            rect(x0, y0, x0 + t, y1),
            rect(x1 - t, y0, x1, y1),
        ]
    return WorldSpec(boundary, obstacles)
