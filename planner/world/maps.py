"""Map files: loading, validation, merging and the normalised map data.

A map is a building outline (``boundary``, a simple rectilinear polygon) and obstacles
(rectilinear polygons inside it). Free space is inside the boundary and outside every
obstacle; walls themselves count as free, as in the thesis (I.B).

File format (JSON)::

    {"name": str, "units": "m",
     "boundary": [[x, y], ...],
     "obstacles": [[[x, y], ...], ...]}

Either vertex order is accepted and a closing vertex equal to the first is dropped.
Obstacles that overlap or touch are merged (their union counts, holes included, a hole
being free space) and an obstacle touching the boundary from inside is merged into the
outer wall; both are reported with a :class:`MapWarning`. Everything else that is wrong
raises :class:`planner.errors.MapError` naming the file, the polygon, the vertex and the
reason.

Tolerance: an edge is horizontal (vertical) when |dy| (|dx|) <= ``AXIS_TOL`` = 1e-9 m, and
before validation x (and y) coordinates closer than ``AXIS_TOL`` are made equal across all
polygons, so near-vertical edges become vertical and an obstacle 1e-12 m from a wall touches
it instead of leaving a sliver of free space. Vertex indices in errors refer to the input
polygon as given (closing vertex included in the count, collinear vertices kept). Where
merging an obstacle into the outer wall would split the building or pinch its outline,
the obstacle is kept touching the wall (with a warning); :meth:`MapData.free_rings` then
resolves the shared walls.

shapely is used here, at load time, for unions and containment; nothing on a query path
depends on it.
"""

from __future__ import annotations

import itertools
import json
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from planner.config import ConfigError, RobotConfig
from planner.errors import InvariantError, MapError

FloatArray = NDArray[np.float64]

#: An edge is horizontal when |dy| <= AXIS_TOL and vertical when |dx| <= AXIS_TOL [m].
AXIS_TOL = 1e-9
#: Largest coordinate magnitude a map may have [m]: a double's spacing there (1.2e-10 m)
#: is still finer than AXIS_TOL, so the tolerances mean what they say; beyond it they do
#: not (and a building is far smaller).
MAX_COORDINATE = 1e6

#: Vertices of a polygon [m]: ``(N, 2)`` array or nested lists of numbers.
PolygonLike = Sequence[Sequence[float]] | ArrayLike

_KEYS = ("name", "units", "boundary", "obstacles")


class MapWarning(UserWarning):
    """Something in a map was accepted but changed: merged obstacles, merged walls."""


@dataclass(frozen=True, slots=True)
class Bounds:
    """Axis-aligned bounding box [m]."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    @property
    def width(self) -> float:
        """Extent along x [m]."""
        return self.xmax - self.xmin

    @property
    def height(self) -> float:
        """Extent along y [m]."""
        return self.ymax - self.ymin


def _frozen(xy: ArrayLike) -> FloatArray:
    arr = np.array(xy, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"a ring must be an (N, 2) array, got shape {arr.shape}")
    arr.setflags(write=False)
    return arr


def _next(a: NDArray[Any]) -> NDArray[Any]:
    """The ring's items shifted by one: item ``i`` is item ``i + 1`` (cyclic)."""
    return np.concatenate((a[1:], a[:1]))


def _prev(a: NDArray[Any]) -> NDArray[Any]:
    """The ring's items shifted back by one: item ``i`` is item ``i - 1`` (cyclic)."""
    return np.concatenate((a[-1:], a[:-1]))


def ring_area(xy: FloatArray) -> float:
    """Signed area of a closed ring given without its closing vertex [m^2] (CCW > 0)."""
    x = xy[:, 0]
    y = xy[:, 1]
    return 0.5 * float(np.dot(x, _next(y)) - np.dot(_next(x), y))


@dataclass(frozen=True, eq=False)
class Obstacle:
    """An obstacle after merging: exterior ring (counter-clockwise) and holes (clockwise).

    Rings are ``(N, 2)`` arrays [m] without a repeated closing vertex. A hole is free space.
    """

    exterior: FloatArray
    holes: tuple[FloatArray, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "exterior", _frozen(self.exterior))
        object.__setattr__(self, "holes", tuple(_frozen(h) for h in self.holes))

    @property
    def area(self) -> float:
        """Area covered by the obstacle, holes excluded [m^2]."""
        return abs(ring_area(self.exterior)) - sum(abs(ring_area(h)) for h in self.holes)

    def to_shapely(self) -> Polygon:
        """The obstacle as a shapely polygon (for load-time and test use)."""
        return Polygon(self.exterior, [h for h in self.holes])


@dataclass(frozen=True, eq=False)
class MapData:
    """A validated, normalised map.

    Attributes
    ----------
    name
        Map name.
    boundary
        Outer wall, ``(N, 2)`` [m], counter-clockwise, no repeated closing vertex, no
        collinear consecutive vertices.
    obstacles
        Obstacles after merging (pairwise interior-disjoint, inside the boundary).
    source
        File the map came from, ``None`` for in-memory data.
    warnings
        The :class:`MapWarning` messages raised while loading.
    """

    name: str
    boundary: FloatArray
    obstacles: tuple[Obstacle, ...] = ()
    source: str | None = None
    warnings: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        object.__setattr__(self, "boundary", _frozen(self.boundary))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    @property
    def bounds(self) -> Bounds:
        """Bounding box of the boundary [m]."""
        lo = self.boundary.min(axis=0)
        hi = self.boundary.max(axis=0)
        return Bounds(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    @property
    def free_area(self) -> float:
        """Area of free space [m^2]."""
        return abs(ring_area(self.boundary)) - sum(o.area for o in self.obstacles)

    def free_space(self) -> BaseGeometry:
        """Free space as a shapely (multi)polygon: load-time and test use only."""
        outer = Polygon(self.boundary)
        if not self.obstacles:
            return outer
        return outer.difference(shapely.union_all([o.to_shapely() for o in self.obstacles]))

    def free_rings(self) -> tuple[FloatArray, ...]:
        """Every ring bounding free space, oriented so that free space is on its left.

        Exteriors of free-space components are counter-clockwise and their holes clockwise;
        this is where walls come from. Obstacles touching the boundary (kept as obstacles
        when merging them into the outer wall would split the building) are resolved here,
        so no wall is listed that has obstacle on both sides.
        """
        rings: list[FloatArray] = []
        for poly in _polygons(self.free_space()):
            rings.append(_normalise_ring(np.asarray(poly.exterior.coords), ccw=True))
            rings.extend(_normalise_ring(np.asarray(r.coords), ccw=False) for r in poly.interiors)
        return tuple(rings)

    def to_json(self) -> dict[str, Any]:
        """The map in the file format.

        The file format's obstacles are simple polygons, so an obstacle with holes (a union
        of walls enclosing a room) is written as several simple rectilinear polygons whose
        union is the obstacle; they touch, so reloading merges them again (with a
        :class:`MapWarning`) into the same free space.
        """
        obstacles: list[list[list[float]]] = []
        for obstacle in self.obstacles:
            if not obstacle.holes:
                obstacles.append(_ring_to_json(obstacle.exterior))
            else:
                obstacles.extend(_ring_to_json(p) for p in _split_holes(obstacle))
        return {
            "name": self.name,
            "units": "m",
            "boundary": _ring_to_json(self.boundary),
            "obstacles": obstacles,
        }


# --------------------------------------------------------------------------- rings


def _ring_to_json(xy: FloatArray) -> list[list[float]]:
    return [[float(x), float(y)] for x, y in xy]


def _polygons(geom: BaseGeometry) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    # A GeometryCollection may carry zero-area leftovers (lines, points): they hold no area.
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and g.area > 0]


def _edge_kind(xy: FloatArray) -> tuple[NDArray[np.bool_], NDArray[np.bool_], FloatArray]:
    """Horizontal / vertical flags and edge vectors of edges ``i -> i+1`` of a closed ring."""
    d = _next(xy) - xy
    horizontal = (np.abs(d[:, 1]) <= AXIS_TOL) & (np.abs(d[:, 0]) > AXIS_TOL)
    vertical = (np.abs(d[:, 0]) <= AXIS_TOL) & (np.abs(d[:, 1]) > AXIS_TOL)
    return horizontal, vertical, d


def _collinear_mask(xy: FloatArray) -> NDArray[np.bool_]:
    """Vertices whose incoming and outgoing edges lie on one axis."""
    horizontal, vertical, _ = _edge_kind(xy)
    h_in = _prev(horizontal)
    v_in = _prev(vertical)
    return np.asarray((h_in & horizontal) | (v_in & vertical))


def _normalise_ring(coords: ArrayLike, *, ccw: bool) -> FloatArray:
    """Drop the closing vertex and collinear vertices, orient the ring."""
    xy = np.array(coords, dtype=np.float64)
    if len(xy) > 1 and np.all(np.abs(xy[0] - xy[-1]) <= AXIS_TOL):
        xy = xy[:-1]
    # Removing all collinear vertices at once is enough: a run of same-axis edges collapses
    # to one edge from its first to its last vertex.
    xy = xy[~_collinear_mask(xy)]
    if len(xy) < 4:
        raise InvariantError(f"a normalised ring has {len(xy)} vertices")
    if (ring_area(xy) > 0) != ccw:
        xy = xy[::-1]
    return _canonical_start(xy)


def _canonical_start(xy: FloatArray) -> FloatArray:
    """Start the ring at its lowest, then leftmost vertex, so equal rings are equal arrays."""
    first = int(np.lexsort((xy[:, 0], xy[:, 1]))[0])
    return np.roll(xy, -first, axis=0)


def _split_holes(obstacle: Obstacle) -> list[FloatArray]:
    """Simple rectilinear polygons whose union is ``obstacle`` (which has holes).

    Cutting at the leftmost x of every hole opens each hole towards the cut: every piece
    of the polygon between two cuts is then free of holes.
    """
    poly = obstacle.to_shapely()
    cuts = sorted({float(h[:, 0].min()) for h in obstacle.holes})
    xmin, ymin, xmax, ymax = poly.bounds
    edges = [xmin, *[c for c in cuts if xmin < c < xmax], xmax]
    pieces: list[FloatArray] = []
    for x0, x1 in itertools.pairwise(edges):
        slab = Polygon([(x0, ymin - 1.0), (x1, ymin - 1.0), (x1, ymax + 1.0), (x0, ymax + 1.0)])
        for part in _polygons(poly.intersection(slab)):
            if part.interiors or not part.exterior.is_simple:
                raise InvariantError("splitting an obstacle with holes left a hole")
            pieces.append(_normalise_ring(np.asarray(part.exterior.coords), ccw=True))
    rebuilt = shapely.union_all([Polygon(p) for p in pieces])
    if rebuilt.symmetric_difference(poly).area > 1e-9 * max(poly.area, 1.0):
        raise InvariantError("splitting an obstacle with holes changed its area")
    return pieces


# ---------------------------------------------------------------------- validation


@dataclass(frozen=True, slots=True)
class _Ring:
    """A validated input ring: vertices as given (closing vertex dropped) and simplified."""

    label: str
    raw: FloatArray
    simple: FloatArray


def _fail(
    reason: str, source: str | None, polygon: str | None = None, vertex: int | None = None
) -> MapError:
    return MapError(reason, source=source, polygon=polygon, vertex=vertex)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _read_vertices(raw: object, label: str, source: str | None) -> FloatArray:
    if isinstance(raw, np.ndarray):
        if raw.ndim != 2 or raw.shape[1] != 2:
            raise _fail(
                f"must be a list of [x, y] pairs, got an array of shape {raw.shape}", source, label
            )
        if not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)):
            raise _fail(f"coordinates must be numbers, got dtype {raw.dtype}", source, label)
        xy = raw.astype(np.float64)
    else:
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence):
            raise _fail(f"must be a list of [x, y] pairs, got {type(raw).__name__}", source, label)
        rows: list[tuple[float, float]] = []
        for i, vertex in enumerate(raw):
            if isinstance(vertex, np.ndarray):
                vertex = vertex.tolist()
            if (
                isinstance(vertex, (str, bytes))
                or not isinstance(vertex, Sequence)
                or len(vertex) != 2
                or not all(_is_number(c) for c in vertex)
            ):
                raise _fail(f"must be a pair of numbers [x, y], got {vertex!r}", source, label, i)
            try:
                rows.append((float(vertex[0]), float(vertex[1])))
            except OverflowError:  # an integer of hundreds of digits
                raise _fail("coordinates must be finite, got an integer too large for a "
                            "float", source, label, i) from None
        xy = np.array(rows, dtype=np.float64).reshape(-1, 2)
    bad = np.flatnonzero(~np.all(np.isfinite(xy), axis=1))
    if bad.size:
        i = int(bad[0])
        raise _fail(f"coordinates must be finite, got {xy[i].tolist()}", source, label, i)
    far = np.flatnonzero(np.any(np.abs(xy) > MAX_COORDINATE, axis=1))
    if far.size:
        i = int(far[0])
        raise _fail(f"coordinates must lie within +-{MAX_COORDINATE:g} m, got "
                    f"{xy[i].tolist()}", source, label, i)
    return xy


def _snap(arrays: list[FloatArray]) -> list[FloatArray]:
    """Make coordinates closer than :data:`AXIS_TOL` equal, per axis, across all polygons.

    Without this an edge 1e-10 off vertical, or an obstacle 1e-200 m from the outer wall,
    would survive as a sliver of free space far thinner than any rounding tolerance.
    Values are grouped where sorted neighbours are at most ``AXIS_TOL`` apart and each
    group takes its smallest value; two values within ``AXIS_TOL`` always share a group.
    """
    if not arrays:
        return arrays
    flat = np.concatenate(arrays)
    out = flat.copy()
    for axis in (0, 1):
        values = flat[:, axis]
        order = np.argsort(values, kind="stable")
        sorted_values = values[order]
        new_group = np.ones(sorted_values.size, dtype=bool)
        new_group[1:] = np.diff(sorted_values) > AXIS_TOL
        group = np.cumsum(new_group) - 1
        out[order, axis] = sorted_values[new_group][group]
    splits = np.cumsum([len(a) for a in arrays])[:-1]
    return list(np.split(out, splits))


def _validate_ring(xy: FloatArray, label: str, source: str | None) -> _Ring:
    """Check one polygon of the input; raise :class:`MapError` on the first problem."""
    if len(xy) > 1 and np.all(np.abs(xy[0] - xy[-1]) <= AXIS_TOL):
        xy = xy[:-1]
    n = len(xy)
    if n < 4:
        raise _fail(
            f"has {n} distinct vertices; a rectilinear polygon needs at least 4", source, label
        )
    horizontal, vertical, d = _edge_kind(xy)
    zero = np.flatnonzero(np.all(np.abs(d) <= AXIS_TOL, axis=1))
    if zero.size:
        i = int(zero[0])
        raise _fail(
            f"zero-length edge: vertex {(i + 1) % n} repeats vertex {i}", source, label, (i + 1) % n
        )
    skew = np.flatnonzero(~(horizontal | vertical))
    if skew.size:
        i = int(skew[0])
        raise _fail(
            f"not rectilinear: the edge to vertex {(i + 1) % n} is neither horizontal nor "
            f"vertical (dx={d[i, 0]:.6g}, dy={d[i, 1]:.6g}) [m]",
            source,
            label,
            i,
        )
    # Consecutive edges on one axis pointing opposite ways retrace each other.
    d_in = _prev(d)
    same_axis = (_prev(horizontal) & horizontal) | (_prev(vertical) & vertical)
    back = np.flatnonzero(same_axis & (np.einsum("ij,ij->i", d_in, d) < 0))
    if back.size:
        i = int(back[0])
        raise _fail("self-intersecting: the outline doubles back on itself", source, label, i)
    edges = shapely.linestrings(np.stack([xy, _next(xy)], axis=1))
    left, right = shapely.STRtree(edges).query(edges, predicate="intersects")
    gap = (right - left) % n
    crossing = (left < right) & (gap != 1) & (gap != n - 1)
    if np.any(crossing):
        k = int(np.flatnonzero(crossing)[np.argmin(left[crossing])])
        i, j = int(left[k]), int(right[k])
        raise _fail(
            f"self-intersecting: the edge from vertex {i} to {(i + 1) % n} meets the edge "
            f"from vertex {j} to {(j + 1) % n}",
            source,
            label,
            i,
        )
    simple = xy[~_collinear_mask(xy)]
    if ring_area(simple) < 0:
        simple = simple[::-1]
    return _Ring(label, xy, simple)


def _check_inside(ring: _Ring, outer: Polygon, source: str | None) -> None:
    inside = shapely.covers(outer, shapely.points(ring.raw))
    if not np.all(inside):
        i = int(np.flatnonzero(~inside)[0])
        raise _fail("lies outside the boundary", source, ring.label, i)
    n = len(ring.raw)
    edges = shapely.linestrings(np.stack([ring.raw, _next(ring.raw)], axis=1))
    leaving = np.flatnonzero(~shapely.covers(outer, edges))
    if leaving.size:
        i = int(leaving[0])
        raise _fail(
            f"crosses the boundary: the edge from vertex {i} to {(i + 1) % n} leaves it",
            source,
            ring.label,
            i,
        )


def _groups(polys: list[Polygon]) -> list[list[int]]:
    """Connected groups of polygons that overlap or touch (union-find)."""
    parent = list(range(len(polys)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if polys:
        left, right = shapely.STRtree(polys).query(polys, predicate="intersects")
        for i, j in zip(left.tolist(), right.tolist(), strict=True):
            ri, rj = find(i), find(j)
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
    groups: dict[int, list[int]] = {}
    for i in range(len(polys)):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


def _build(name: object, boundary: object, obstacles: object, source: str | None) -> MapData:
    if not isinstance(name, str):
        raise _fail(f"'name' must be a string, got {type(name).__name__}", source)
    if isinstance(obstacles, (str, bytes)) or not isinstance(obstacles, (Sequence, np.ndarray)):
        raise _fail(
            f"'obstacles' must be a list of polygons, got {type(obstacles).__name__}", source
        )
    names = ["boundary", *(f"obstacle {k}" for k in range(len(obstacles)))]
    raw = [
        _read_vertices(p, lab, source) for p, lab in zip([boundary, *obstacles], names, strict=True)
    ]
    checked = [_validate_ring(xy, lab, source) for xy, lab in zip(_snap(raw), names, strict=True)]
    outer_ring, rings = checked[0], checked[1:]
    outer = Polygon(outer_ring.simple)
    shapely.prepare(outer)
    for ring in rings:
        _check_inside(ring, outer, source)

    messages: list[str] = []
    where = f"{source}: " if source is not None else ""
    polys = [Polygon(r.simple) for r in rings]
    for group in _groups(polys):
        if len(group) > 1:
            labels = ", ".join(str(k) for k in group)
            messages.append(f"{where}obstacles {labels} overlap or touch; their union is used")

    union = shapely.union_all(polys) if polys else Polygon()
    boundary_line = outer.exterior
    kept: list[Polygon] = []
    for part in _polygons(union):
        if not part.intersects(boundary_line):
            kept.append(part)
            continue
        members = [k for k, p in enumerate(polys) if p.intersects(boundary_line) and part.covers(p)]
        labels = ("obstacle " if len(members) == 1 else "obstacles ") + ", ".join(
            str(k) for k in members
        )
        touch = "touches" if len(members) == 1 else "touch"
        merged = outer.difference(part)
        pieces = _polygons(merged)
        if not pieces:
            raise _fail(f"{labels} leave no free space inside the boundary", source)
        if len(pieces) == 1 and not pieces[0].interiors and pieces[0].exterior.is_simple:
            outer = pieces[0]
            boundary_line = outer.exterior
            messages.append(f"{where}{labels} {touch} the boundary; merged into the outer wall")
        else:
            # Cutting the outline here would split the building or pinch it at a point,
            # which one outer ring cannot describe: the obstacle stays, touching the wall.
            kept.append(part)
            messages.append(
                f"{where}{labels} {touch} the boundary; kept as an obstacle touching the outer "
                "wall (merging would split the building or pinch its outline)"
            )

    data = MapData(
        name=name,
        boundary=_normalise_ring(np.asarray(outer.exterior.coords), ccw=True),
        obstacles=tuple(
            Obstacle(
                _normalise_ring(np.asarray(p.exterior.coords), ccw=True),
                tuple(_normalise_ring(np.asarray(h.coords), ccw=False) for h in p.interiors),
            )
            for p in kept
        ),
        source=source,
        warnings=tuple(messages),
    )
    if data.free_area <= 0.0:
        raise _fail("the obstacles leave no free space", source)
    for message in messages:
        warnings.warn(message, MapWarning, stacklevel=3)
    return data


# ------------------------------------------------------------------------- public API


def parse_map(obj: object, source: str | None = None) -> MapData:
    """Validate a decoded map file and build its :class:`MapData`.

    Parameters
    ----------
    obj
        The decoded JSON object (see the module docstring for the format).
    source
        Where it came from, used in error and warning messages.

    Raises
    ------
    MapError
        For any invalid content, naming ``source``, the polygon, the vertex and the reason.
    """
    if not isinstance(obj, dict):
        raise _fail(f"a map must be a JSON object, got {type(obj).__name__}", source)
    missing = [k for k in _KEYS if k not in obj]
    if missing:
        raise _fail(f"missing key {missing[0]!r} (a map has keys {', '.join(_KEYS)})", source)
    extra = sorted(str(k) for k in obj if k not in _KEYS)
    if extra:
        raise _fail(f"unknown key {extra[0]!r} (a map has keys {', '.join(_KEYS)})", source)
    units = obj["units"]
    if units != "m" or not isinstance(units, str):
        raise _fail(f"'units' must be \"m\", got {units!r}", source)
    if not isinstance(obj["obstacles"], list):
        raise _fail(
            f"'obstacles' must be a list of polygons, got {type(obj['obstacles']).__name__}",
            source,
        )
    return _build(obj["name"], obj["boundary"], obj["obstacles"], source)


def map_from_polygons(
    boundary: PolygonLike,
    obstacles: Sequence[PolygonLike] = (),
    name: str = "map",
    source: str | None = None,
) -> MapData:
    """Build a :class:`MapData` from polygons [m] with the same validation as files.

    Parameters
    ----------
    boundary
        ``(N, 2)`` vertices of the outer wall [m].
    obstacles
        Obstacle polygons, each ``(N, 2)`` [m].
    name
        Map name.
    source
        Used in error and warning messages.
    """
    return _build(name, boundary, list(obstacles), source)


def check_robot_fits(data: MapData, config: RobotConfig) -> None:
    """Refuse a robot whose planning radius fits nowhere in the map's free space.

    The robot fits when free space shrunk by the planning radius (the configuration space
    of its centre) is not empty.

    Raises
    ------
    planner.config.ConfigError
        Naming ``[robot] r0`` (and the bumpers, when they count), the map and how far
        from the walls its free space reaches (the radius of the largest disc inside it).
    """
    r = config.r_planning
    free = data.free_space()
    if not free.buffer(-r).is_empty:
        return
    best = 0.0
    for poly in _polygons(free):
        xmin, ymin, xmax, ymax = poly.bounds
        tol = 1e-6 * max(xmax - xmin, ymax - ymin)
        best = max(best, float(shapely.maximum_inscribed_circle(poly, tol).length))
    where = f"map {data.name!r}" + (f" ({data.source})" if data.source else "")
    if config.safety.delta_r or config.safety.delta_e:
        radius_text = (f"the planning radius [robot] r0 + [safety] delta_r + delta_e = "
                       f"{r!r} m")
    else:
        radius_text = f"[robot] r0 = {config.robot.r0!r} m"
    raise ConfigError(f"{radius_text} does not fit in {where}: no point of its free space "
                      f"is more than {best:.4g} m from a wall", source=config.source,
                      section="robot", key="r0")


def _bundled_dir() -> Any:
    return resources.files("planner").joinpath("data")


def bundled_maps() -> list[str]:
    """Names of the maps shipped in ``planner/data`` (``load_map`` accepts them)."""
    folder = _bundled_dir()
    if not folder.is_dir():
        return []
    return sorted(
        entry.name[: -len(".json")]
        for entry in folder.iterdir()
        if entry.name.endswith(".json") and entry.is_file()
    )


def _decode(text: str, source: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(
            f"malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", source
        ) from exc
    except RecursionError:
        raise _fail("malformed JSON: nested too deeply", source) from None
    except ValueError as exc:  # an integer of thousands of digits
        raise _fail(f"malformed JSON: {exc}".split("; use sys.")[0], source) from None


def load_map(source: str | os.PathLike[str]) -> MapData:
    """Load a map file, or a bundled map by name.

    Parameters
    ----------
    source
        A path to a JSON map file, or the name of a bundled map (``"office"``) when no file
        of that name exists.

    Raises
    ------
    MapError
        If the file cannot be read or is invalid.
    """
    path = Path(source)
    text_source = str(source)
    if not path.exists() and isinstance(source, str) and source in bundled_maps():
        entry = _bundled_dir().joinpath(f"{source}.json")
        return parse_map(
            _decode(entry.read_text(encoding="utf-8"), f"bundled map {source!r}"),
            f"bundled map {source!r}",
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        known = ", ".join(bundled_maps()) or "none"
        raise _fail(f"no such file, and not a bundled map (bundled: {known})", text_source) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(f"cannot read the file: {exc}", text_source) from exc
    return parse_map(_decode(text, text_source), text_source)


def save_map(data: MapData, path: str | os.PathLike[str]) -> None:
    """Write ``data`` as a map file (see :meth:`MapData.to_json`)."""
    text = json.dumps(data.to_json(), indent=2)
    Path(path).write_text(text + "\n", encoding="utf-8")


__all__ = [
    "AXIS_TOL",
    "MAX_COORDINATE",
    "Bounds",
    "MapData",
    "MapWarning",
    "Obstacle",
    "PolygonLike",
    "bundled_maps",
    "check_robot_fits",
    "load_map",
    "map_from_polygons",
    "parse_map",
    "ring_area",
    "save_map",
]
