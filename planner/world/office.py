"""The bundled office floor (``office``) as a description: rooms, corridor, doors, furniture.

About 40 m x 19 m of free space, lower-left corner at the origin: one main corridor 2 m
wide along x with twelve rooms on its two sides (an open-plan area with two doors, a
meeting room, a kitchen and nine offices). Walls are 0.12 m thick, doors 0.9 m to 1.2 m
wide; furniture stands 0.1 m off the walls and out of a 1.5 m strip behind each door
wall, with aisles of at least 1.2 m between pieces. :func:`office_layout` gives the rooms
by name (the demo mission drives between two of them); ``planner/data/office.json`` is
:func:`office_map` written out, and ``python -m tools.dev.make_office --check`` verifies
that it still is.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.world.maps import MapData
from planner.world.synthetic import FRONT_CLEAR, Door, OfficeLayout, Rect, Room

#: Wall thickness of every wall [m].
WALL = 0.12
#: Rooms below the corridor span this y range [m].
SOUTH_Y = (0.0, 8.5)
#: The corridor spans this y range [m] (2 m wide, one wall from each row of rooms).
CORRIDOR_Y = (8.62, 10.62)
#: Rooms above the corridor span this y range [m].
NORTH_Y = (10.74, 19.24)
#: Length of the floor along x [m].
LENGTH = 40.0


@dataclass(frozen=True, slots=True)
class RoomSpec:
    """One room of the description.

    Parameters
    ----------
    name
        Label of the room.
    side
        ``"south"`` (below the corridor) or ``"north"``.
    x0, x1
        Extent of the room's interior along x [m].
    doors
        ``(x of the left jamb, clear width)`` of each door in the corridor wall [m].
    furniture
        ``(x0, y0, x1, y1)`` of each furniture box [m].
    """

    name: str
    side: str
    x0: float
    x1: float
    doors: tuple[tuple[float, float], ...]
    furniture: tuple[tuple[float, float, float, float], ...] = ()


ROOMS: tuple[RoomSpec, ...] = (
    # South side, doors in the wall at y = 8.5 .. 8.62.
    RoomSpec(
        "open plan", "south", 0.0, 14.0, ((2.0, 1.2), (10.5, 1.2)),
        (
            (1.5, 4.2, 4.7, 5.8),  # four facing desks
            (6.2, 4.2, 9.4, 5.8),  # four facing desks
            (10.9, 4.2, 12.5, 5.8),  # two facing desks
            (1.5, 0.1, 6.3, 0.9),  # three desks against the back wall
            (8.0, 0.1, 10.0, 0.6),  # two cabinets against the back wall
            (6.6, 2.3, 7.0, 2.7),  # a column
        ),
    ),
    RoomSpec(
        "meeting room", "south", 14.12, 21.12, ((14.6, 1.0),),
        (
            (15.62, 3.0, 19.62, 4.4),  # meeting table
            (16.62, 0.1, 18.62, 0.6),  # sideboard against the back wall
        ),
    ),
    RoomSpec(
        "office S3", "south", 21.24, 27.24, ((26.0, 0.9),),
        ((21.74, 0.1, 24.94, 0.9), (26.64, 3.0, 27.14, 4.0)),
    ),
    RoomSpec(
        "office S4", "south", 27.36, 33.36, ((27.7, 0.9),),
        ((30.06, 0.1, 33.26, 0.9), (27.46, 4.0, 27.96, 5.0)),
    ),
    RoomSpec(
        "office S5", "south", 33.48, 40.0, ((38.5, 1.0),),
        ((33.58, 0.1, 38.38, 0.9), (39.4, 2.5, 39.9, 3.5)),
    ),
    # North side, doors in the wall at y = 10.62 .. 10.74.
    RoomSpec(
        "kitchen", "north", 0.0, 5.0, ((3.6, 1.0),),
        (
            (0.1, 18.54, 4.9, 19.14),  # counter along the back wall
            (1.7, 14.6, 3.3, 15.4),  # table
        ),
    ),
    RoomSpec(
        "office N2", "north", 5.12, 10.62, ((5.5, 0.9),),
        ((5.22, 18.34, 8.42, 19.14), (10.02, 14.0, 10.52, 15.0)),
    ),
    RoomSpec(
        "office N3", "north", 10.74, 16.74, ((15.5, 1.0),),
        ((10.84, 18.34, 15.64, 19.14), (13.0, 14.0, 14.2, 15.2)),
    ),
    RoomSpec(
        "office N4", "north", 16.86, 21.36, ((17.3, 1.0),),
        ((17.06, 18.34, 20.26, 19.14), (16.96, 13.5, 17.46, 14.5)),
    ),
    RoomSpec(
        "office N5", "north", 21.48, 27.48, ((22.0, 0.9),),
        ((24.18, 18.34, 27.38, 19.14), (21.58, 16.0, 22.08, 17.0)),
    ),
    RoomSpec(
        "office N6", "north", 27.6, 33.6, ((32.4, 0.9),),
        ((27.7, 18.34, 30.9, 19.14), (29.0, 14.5, 32.2, 15.3)),
    ),
    RoomSpec(
        "office N7", "north", 33.72, 40.0, ((34.2, 1.2),),
        ((35.1, 18.34, 39.9, 19.14), (33.82, 14.0, 34.32, 16.0)),
    ),
)


def _room(spec: RoomSpec) -> Room:
    """The :class:`Room` of one description entry."""
    if spec.side == "south":
        y0, y1 = SOUTH_Y
        interior = Rect(spec.x0, y0, spec.x1, y1)
        openings = [Rect(x, y1, round(x + w, 3), CORRIDOR_Y[0]) for x, w in spec.doors]
        clear = Rect(spec.x0, round(y1 - FRONT_CLEAR, 3), spec.x1, y1)
    elif spec.side == "north":
        y0, y1 = NORTH_Y
        interior = Rect(spec.x0, y0, spec.x1, y1)
        openings = [Rect(x, CORRIDOR_Y[1], round(x + w, 3), y0) for x, w in spec.doors]
        clear = Rect(spec.x0, y0, spec.x1, round(y0 + FRONT_CLEAR, 3))
    else:
        raise ValueError(f"{spec.name}: side must be 'south' or 'north', got {spec.side!r}")
    return Room(
        spec.name,
        interior,
        tuple(Door(o, along_x=True) for o in openings),
        tuple(Rect(*f) for f in spec.furniture),
        clear,
    )


def office_layout() -> OfficeLayout:
    """The bundled office floor as an :class:`OfficeLayout` (rooms, doors, furniture)."""
    corridor = Rect(0.0, CORRIDOR_Y[0], LENGTH, CORRIDOR_Y[1])
    return OfficeLayout("office", tuple(_room(s) for s in ROOMS), (corridor,))


def office_map() -> MapData:
    """The bundled office floor as normalised map data."""
    return office_layout().to_map()


__all__ = ["office_layout", "office_map"]
