"""Office floors as data: room layouts, the maps they make, and a seeded generator.

An office is described by its *free* rectangles -- rooms, corridors and door openings --
plus furniture boxes inside the rooms. Walls are whatever lies between free rectangles: two
rooms placed ``wall_thickness`` apart have a wall of that thickness between them, and a door
is a rectangle that bridges the wall from a room to a corridor. :meth:`OfficeLayout.to_map`
unites the free rectangles, cuts out the furniture and writes the result in normalised form:
the outline of the free space is the map's boundary (every wall that touches the outer wall
is folded into it) and each hole -- a free-standing wall block or a furniture box -- is an
obstacle.

:func:`synthetic_office` builds floors of any size from a seed: corridors run along x with a
row of rooms on each side, several such bands are stacked along y and joined by a cross
corridor at each end, so that the floor stays roughly square. :func:`synthetic_office_layout`
returns the same floor as an :class:`OfficeLayout`, whose rooms tell tests and benchmarks
where a start or goal pose inside a room can go.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Polygon, box

from planner.geometry import Point
from planner.world.maps import MapData, map_from_polygons

FloatArray = NDArray[np.float64]

#: Coordinates of generated and normalised maps are multiples of this [m] (1 mm).
GRID = 1e-3

#: Desk footprint: length along the wall it stands against, depth [m].
DESK = (1.6, 0.8)
#: Cabinet footprint: length along the wall it stands against, depth [m].
CABINET = (1.0, 0.5)
#: Gap between furniture and the wall it stands against [m]. It keeps furniture a
#: free-standing island (maps forbid polygons that touch) while being far too narrow
#: for the robot, like furniture pushed against a wall.
FURNITURE_GAP = 0.1
#: Width of a free aisle between two pieces of furniture [m].
AISLE = 1.2
#: Depth of the furniture-free strip behind every door, across the whole room [m].
FRONT_CLEAR = 1.5
#: Smallest distance from a door jamb to the room's corner [m]; keeps the wall stub
#: next to the door a real wall instead of a sliver.
DOOR_MARGIN = 0.2


@dataclass(frozen=True, slots=True)
class Rect:
    """An axis-aligned rectangle ``[x0, x1] x [y0, y1]`` [m]."""

    x0: float
    y0: float
    x1: float
    y1: float

    def __post_init__(self) -> None:
        values = (self.x0, self.y0, self.x1, self.y1)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"Rect coordinates must be finite, got {values}")
        if not (self.x1 > self.x0 and self.y1 > self.y0):
            raise ValueError(f"Rect needs x1 > x0 and y1 > y0, got {values}")

    @property
    def width(self) -> float:
        """Extent along x [m]."""
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        """Extent along y [m]."""
        return self.y1 - self.y0

    @property
    def centre(self) -> Point:
        """Centre of the rectangle [m]."""
        return Point(0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))

    def contains(self, p: Point) -> bool:
        """Whether ``p`` lies in the closed rectangle."""
        return self.x0 <= p.x <= self.x1 and self.y0 <= p.y <= self.y1

    def polygon(self) -> Polygon:
        """The rectangle as a shapely polygon (counter-clockwise)."""
        return box(self.x0, self.y0, self.x1, self.y1)


@dataclass(frozen=True, slots=True)
class Door:
    """A door: the opening that bridges a wall, as a rectangle through the wall.

    Parameters
    ----------
    opening
        The free rectangle from the room's side of the wall to the other side [m].
    along_x
        True when the wall runs along x (the door's width is then ``opening.width``).
    """

    opening: Rect
    along_x: bool

    @property
    def width(self) -> float:
        """Clear width of the door, measured along the wall [m]."""
        return self.opening.width if self.along_x else self.opening.height

    @property
    def thickness(self) -> float:
        """Thickness of the wall the door goes through [m]."""
        return self.opening.height if self.along_x else self.opening.width

    @property
    def centre(self) -> Point:
        """Centre of the opening [m]."""
        return self.opening.centre


@dataclass(frozen=True, slots=True)
class Room:
    """A room of an office layout.

    Parameters
    ----------
    name
        Label of the room.
    interior
        Free rectangle inside the room's walls [m].
    doors
        The room's doors (at least one).
    furniture
        Furniture boxes inside the room [m].
    clear
        A furniture-free rectangle inside ``interior`` that every door opens into; a safe
        place for start and goal poses [m].
    """

    name: str
    interior: Rect
    doors: tuple[Door, ...]
    furniture: tuple[Rect, ...] = ()
    clear: Rect | None = None

    @property
    def free_point(self) -> Point:
        """Centre of the furniture-free area (of the interior when ``clear`` is unset) [m]."""
        return (self.clear if self.clear is not None else self.interior).centre


@dataclass(frozen=True, slots=True)
class OfficeLayout:
    """An office floor as rooms, corridors and furniture; see the module docstring.

    Parameters
    ----------
    name
        Name given to the map.
    rooms
        The rooms, each with its doors and furniture.
    corridors
        Free rectangles that are not rooms (corridors, lobbies); they may overlap.
    """

    name: str
    rooms: tuple[Room, ...]
    corridors: tuple[Rect, ...] = field(default_factory=tuple)

    @property
    def doors(self) -> tuple[Door, ...]:
        """Every door of every room."""
        return tuple(d for r in self.rooms for d in r.doors)

    @property
    def furniture(self) -> tuple[Rect, ...]:
        """Every furniture box of every room [m]."""
        return tuple(f for r in self.rooms for f in r.furniture)

    def validate(self) -> None:
        """Check the layout's own rules.

        Raises
        ------
        ValueError
            A room without doors, a door that does not touch its room, furniture that is not
            strictly inside its room, overlaps another box or the room's clear area.
        """
        for room in self.rooms:
            inner = room.interior.polygon()
            if not room.doors:
                raise ValueError(f"{self.name}: {room.name} has no door")
            for k, door in enumerate(room.doors):
                shared = door.opening.polygon().intersection(inner.exterior)
                if shared.length < door.width - GRID:
                    raise ValueError(
                        f"{self.name}: door {k} of {room.name} does not open on the room's wall"
                    )
            if room.clear is not None and not inner.covers(room.clear.polygon()):
                raise ValueError(f"{self.name}: clear area of {room.name} leaves the room")
            boxes = [f.polygon() for f in room.furniture]
            for k, b in enumerate(boxes):
                if not inner.contains(b) or b.distance(inner.exterior) <= 0.0:
                    raise ValueError(
                        f"{self.name}: furniture {k} of {room.name} is not strictly inside it"
                    )
                if room.clear is not None and b.intersection(room.clear.polygon()).area > 0.0:
                    raise ValueError(
                        f"{self.name}: furniture {k} of {room.name} blocks its clear area"
                    )
                for j in range(k):
                    if b.distance(boxes[j]) <= 0.0:
                        raise ValueError(
                            f"{self.name}: furniture {j} and {k} of {room.name} touch"
                        )

    def free_space(self) -> Polygon:
        """The free space of the floor: rooms, corridors and doors less the furniture.

        Raises
        ------
        ValueError
            When the free space is not one connected polygon.
        """
        rects = [r.interior for r in self.rooms]
        rects += [d.opening for r in self.rooms for d in r.doors]
        rects += list(self.corridors)
        free = shapely.union_all([r.polygon() for r in rects], grid_size=GRID)
        if self.furniture:
            boxes = shapely.union_all([f.polygon() for f in self.furniture], grid_size=GRID)
            free = shapely.difference(free, boxes, grid_size=GRID)
        if isinstance(free, MultiPolygon):
            raise ValueError(f"{self.name}: free space falls apart into {len(free.geoms)} pieces")
        if not isinstance(free, Polygon) or free.is_empty:
            raise ValueError(f"{self.name}: free space is empty")
        return free

    def polygons(self) -> tuple[FloatArray, tuple[FloatArray, ...]]:
        """Boundary and obstacle rings of :meth:`free_space` in normalised form.

        Returns
        -------
        boundary
            ``(N, 2)`` counter-clockwise outline of the free space, no repeated closing
            vertex and no collinear vertices [m].
        obstacles
            One ``(M, 2)`` counter-clockwise ring per hole of the free space [m].
        """
        self.validate()
        free = self.free_space()
        boundary = _normalised_ring(np.asarray(free.exterior.coords))
        holes = tuple(_normalised_ring(np.asarray(h.coords)) for h in free.interiors)
        return boundary, holes

    def to_map(self) -> MapData:
        """The layout as map data (through :func:`planner.world.map_from_polygons`)."""
        boundary, obstacles = self.polygons()
        return map_from_polygons(boundary, list(obstacles), name=self.name)


def _normalised_ring(coords: FloatArray) -> FloatArray:
    """A polygon ring on the millimetre grid, counter-clockwise, without redundant vertices.

    Parameters
    ----------
    coords
        ``(N, 2)`` ring, closed (last vertex repeating the first) or not [m].

    Returns
    -------
    FloatArray
        ``(M, 2)`` open ring with repeated and collinear vertices removed [m].
    """
    pts = np.round(np.asarray(coords, dtype=float) / GRID) * GRID
    pts = np.round(pts, 3)
    if len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    changed = True
    while changed and len(pts) >= 3:
        prev = np.roll(pts, 1, axis=0)
        nxt = np.roll(pts, -1, axis=0)
        u = pts - prev
        v = nxt - pts
        cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        same = np.all(np.abs(u) < 0.5 * GRID, axis=1)
        # Coordinates are grid multiples, so a cross product below a fraction of a grid cell
        # squared is exactly zero up to rounding.
        keep = ~same & (np.abs(cross) > 0.25 * GRID * GRID)
        changed = not bool(np.all(keep))
        pts = pts[keep]
    if len(pts) < 3:
        raise ValueError("ring degenerates to fewer than 3 vertices")
    x, y = pts[:, 0], pts[:, 1]
    area2 = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    if area2 < 0.0:
        pts = pts[::-1]
    return np.ascontiguousarray(pts)


def _cm(value: float) -> float:
    """``value`` rounded to whole centimetres [m]."""
    return round(value * 100.0) / 100.0


def _mm(value: float) -> float:
    """``value`` rounded to whole millimetres (the map grid) [m]."""
    return round(value * 1000.0) / 1000.0


@dataclass(frozen=True, slots=True)
class _RowPlan:
    """One row of rooms along a corridor: the corridor lies above (``+1``) or below (``-1``)."""

    y0: float
    y1: float
    widths: tuple[float, ...]
    corridor_side: int


def _band_count(n_rooms: int, width: float, depth: float, corridor: float, wall: float) -> int:
    """Bands of (row, corridor, row) that make ``n_rooms`` rooms the squarest floor.

    Uses the nominal sizes: a floor of ``b`` bands is ``ceil(n / 2b)`` rooms long plus the
    two cross corridors (when ``b > 1``) and ``b`` band heights high.
    """
    band_height = 2.0 * depth + corridor + 3.0 * wall
    best, best_score = 1, math.inf
    # More than (n + 1) // 2 bands would leave a whole band without rooms.
    for bands in range(1, min(math.isqrt(n_rooms) + 2, (n_rooms + 1) // 2 + 1)):
        per_row = math.ceil(n_rooms / (2 * bands))
        length = per_row * (width + wall) + (2.0 * (corridor + wall) if bands > 1 else 0.0)
        score = abs(math.log(length / (bands * band_height)))
        if score < best_score:
            best, best_score = bands, score
    return best


def _furnish(
    rng: np.random.Generator, interior: Rect, corridor_side: int
) -> tuple[tuple[Rect, ...], Rect]:
    """Furniture for one room and the furniture-free strip behind its door.

    Furniture is described in the room's own frame -- ``u`` along the door wall from the
    room's left end, ``v`` the depth away from the door wall -- and stays out of a strip of
    depth :data:`FRONT_CLEAR` behind the door wall: a desk bench against the back wall and
    maybe a cabinet against a side wall, at least :data:`AISLE` in front of the bench.
    """
    w, d = interior.width, interior.height
    gap = FURNITURE_GAP

    def to_world(u0: float, v0: float, u1: float, v1: float) -> Rect:
        x0, x1 = interior.x0 + u0, interior.x0 + u1
        if corridor_side > 0:  # door wall on top: depth grows downwards
            return Rect(_mm(x0), _mm(interior.y1 - v1), _mm(x1), _mm(interior.y1 - v0))
        return Rect(_mm(x0), _mm(interior.y0 + v0), _mm(x1), _mm(interior.y0 + v1))

    items: list[Rect] = []
    front = d  # depth of the first furniture from the door wall
    desk_len, desk_depth = DESK
    max_desks = int((w - 2.0 * gap) // desk_len)
    bench_front = d - gap - desk_depth
    if max_desks >= 1 and bench_front >= FRONT_CLEAR:
        n = int(rng.integers(1, max_desks + 1))
        slack = w - 2.0 * gap - n * desk_len
        u0 = gap + math.floor(100.0 * float(rng.uniform(0.0, slack))) / 100.0
        items.append(to_world(u0, bench_front, u0 + n * desk_len, d - gap))
        front = bench_front
    cab_len, cab_depth = CABINET
    v_max = (front - AISLE if items else d - gap) - cab_len
    if v_max >= FRONT_CLEAR and w - 2.0 * gap - cab_depth >= AISLE and rng.random() < 0.6:
        v0 = _cm(float(rng.uniform(FRONT_CLEAR, v_max)))
        if rng.random() < 0.5:
            items.append(to_world(gap, v0, gap + cab_depth, v0 + cab_len))
        else:
            items.append(to_world(w - gap - cab_depth, v0, w - gap, v0 + cab_len))
        front = min(front, v0)
    clear = to_world(0.0, 0.0, w, front)
    return tuple(items), clear


def synthetic_office_layout(
    n_rooms: int,
    seed: int = 0,
    *,
    room_size: tuple[float, float] = (4.0, 5.0),
    corridor_width: float = 2.0,
    door_width: float = 1.0,
    wall_thickness: float = 0.12,
    furniture: bool = True,
    jitter: float = 0.15,
    name: str | None = None,
) -> OfficeLayout:
    """The layout of a seeded synthetic office floor; see :func:`synthetic_office`.

    Returns
    -------
    OfficeLayout
        Rooms in row order (bottom band first, in each band the row below the corridor
        first, each row from left to right), with doors and furniture; the corridors.
    """
    if not isinstance(n_rooms, int | np.integer) or n_rooms < 1:
        raise ValueError(f"n_rooms must be a positive integer, got {n_rooms!r}")
    width, depth = room_size
    positive = {
        "room width": width,
        "room depth": depth,
        "corridor_width": corridor_width,
        "door_width": door_width,
        "wall_thickness": wall_thickness,
    }
    for label, value in positive.items():
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(f"{label} must be a positive finite number, got {value!r}")
    if wall_thickness < 0.01:
        raise ValueError(f"wall_thickness must be at least 0.01 m, got {wall_thickness!r}")
    if not 0.0 <= jitter < 0.5:
        raise ValueError(f"jitter must lie in [0, 0.5), got {jitter!r}")
    if width * (1.0 - jitter) < door_width + 2.0 * DOOR_MARGIN + 0.02:
        raise ValueError(
            f"rooms {width} m wide with jitter {jitter} cannot hold a {door_width} m door"
        )
    if depth * (1.0 - jitter) < 1.0:
        raise ValueError(f"rooms {depth} m deep with jitter {jitter} are too shallow")

    rng = np.random.default_rng(seed)
    t = _mm(wall_thickness)
    cw = corridor_width
    n_bands = _band_count(n_rooms, width, depth, cw, t)
    n_rows = 2 * n_bands
    counts = [n_rooms // n_rows + (1 if r < n_rooms % n_rows else 0) for r in range(n_rows)]

    def jittered(nominal: float) -> float:
        return _cm(nominal * (1.0 + float(rng.uniform(-jitter, jitter))))

    # Rows and corridor stripes, bottom to top. A band with an empty lower row (only for very
    # small floors) starts with its corridor.
    rows: list[_RowPlan] = []
    stripes: list[tuple[float, float]] = []
    y = 0.0
    for band in range(n_bands):
        lower, upper = counts[2 * band], counts[2 * band + 1]
        if lower:
            d = jittered(depth)
            rows.append(_RowPlan(y, y + d, tuple(jittered(width) for _ in range(lower)), +1))
            y += d + t
        stripes.append((y, y + cw))
        y += cw + t
        if upper:
            d = jittered(depth)
            rows.append(_RowPlan(y, y + d, tuple(jittered(width) for _ in range(upper)), -1))
            y += d + t

    lengths = [sum(r.widths) + t * (len(r.widths) - 1) for r in rows]
    row_len = max(lengths)
    x_rooms = 0.0 if n_bands == 1 else cw + t
    floor_width = row_len if n_bands == 1 else row_len + 2.0 * (cw + t)
    corridors = [Rect(0.0, _mm(y0), _mm(floor_width), _mm(y1)) for y0, y1 in stripes]
    if n_bands > 1:
        y_lo, y_hi = _mm(stripes[0][0]), _mm(stripes[-1][1])
        corridors.append(Rect(0.0, y_lo, cw, y_hi))
        corridors.append(Rect(_mm(floor_width - cw), y_lo, _mm(floor_width), y_hi))

    rooms: list[Room] = []
    for row in rows:
        x = x_rooms
        for w in row.widths:
            interior = Rect(_mm(x), _mm(row.y0), _mm(x + w), _mm(row.y1))
            offset = _cm(float(rng.uniform(DOOR_MARGIN, w - DOOR_MARGIN - door_width)))
            dx0, dx1 = _mm(interior.x0 + offset), _mm(interior.x0 + offset + door_width)
            if row.corridor_side > 0:
                opening = Rect(dx0, interior.y1, dx1, _mm(interior.y1 + t))
            else:
                opening = Rect(dx0, _mm(interior.y0 - t), dx1, interior.y0)
            if furniture:
                items, clear = _furnish(rng, interior, row.corridor_side)
            else:
                items, clear = (), interior
            rooms.append(
                Room(f"room {len(rooms)}", interior, (Door(opening, True),), items, clear)
            )
            x += w + t
    label = name if name is not None else f"synthetic_office_{n_rooms}_seed{seed}"
    return OfficeLayout(label, tuple(rooms), tuple(corridors))


def synthetic_office(
    n_rooms: int,
    seed: int = 0,
    *,
    room_size: tuple[float, float] = (4.0, 5.0),
    corridor_width: float = 2.0,
    door_width: float = 1.0,
    wall_thickness: float = 0.12,
    furniture: bool = True,
    jitter: float = 0.15,
    name: str | None = None,
) -> MapData:
    """A seeded synthetic office floor with ``n_rooms`` rooms.

    Rooms stand in rows on both sides of corridors along x; for more rooms, several such
    bands are stacked along y, back to back, and joined by a cross corridor at each end so
    that the floor stays roughly square (400 rooms make a floor about 100 m square with
    thousands of walls). Every room has one door in the wall it shares with the corridor, at
    a random position along that wall. Sizes are jittered from the seed. Furniture (a desk
    bench against the back wall, sometimes a cabinet against a side wall) never enters the
    strip of depth :data:`FRONT_CLEAR` behind the door wall and leaves :data:`AISLE` wide
    aisles. The same arguments always give identical arrays.

    Parameters
    ----------
    n_rooms
        Number of rooms (>= 1).
    seed
        Seed of the random generator.
    room_size
        Nominal room width along the corridor and depth away from it [m].
    corridor_width
        Width of every corridor [m].
    door_width
        Clear width of every door [m].
    wall_thickness
        Thickness of every wall [m] (rounded to centimetres).
    furniture
        Whether to put furniture into the rooms.
    jitter
        Relative jitter of room widths (per room) and depths (per row), in [0, 0.5).
    name
        Map name; by default built from ``n_rooms`` and ``seed``.

    Returns
    -------
    MapData
        The floor in normalised form.

    Raises
    ------
    ValueError
        For a bad argument (rooms too narrow for the door, non-positive sizes, ...).
    """
    return synthetic_office_layout(
        n_rooms,
        seed,
        room_size=room_size,
        corridor_width=corridor_width,
        door_width=door_width,
        wall_thickness=wall_thickness,
        furniture=furniture,
        jitter=jitter,
        name=name,
    ).to_map()
