"""The shared query sets of the query-planner benchmarks.

Both sides of the benchmark -- our query planner and the OMPL baseline of
:mod:`tools.bench.ompl` -- run the same seeded list of :class:`Query` objects, so that their
figures can be printed side by side.

A query is a start pose S and a goal pose G in free space, each at least ``clearance`` from
every wall (the plan benchmark takes ``r_min = 3 / (2 kappa_max)``, 0.75 m with the default
``kappa_max = 2 /m``, so that every end portion has room for its maneuvers), with a uniform
random heading. Given the :class:`~planner.world.OfficeLayout` of the map, S and G are
drawn in the interiors of two different rooms, which makes every query a room-to-room trip
through at least one door and a corridor; otherwise they are drawn anywhere in the map's
bounding box. :func:`near_queries` draws G in a ring round S instead (a goal 1-3 m away).
Rejection sampling keeps the draws uniform over the clear part of each room (or of the
map, or of the ring).

Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from planner.geometry import Pose
from planner.world import MapData, OfficeLayout, Rect, World, synthetic_office_layout

# Candidates drawn per rejection round: World.is_clear has a fixed cost of a fraction of a
# millisecond per call, so points are tested in batches rather than one by one.
_BATCH = 256
# Rounds of _BATCH candidates tried in one room before that room is given up for the draw.
_ROOM_ROUNDS = 4
# Rounds tried over the whole map (no layout) before giving up.
_MAP_ROUNDS = 400


@dataclass(frozen=True)
class Query:
    """One benchmark query: plan from ``start`` to ``goal``.

    Attributes
    ----------
    start, goal
        Start pose S and goal pose G (x [m], y [m], theta [rad]).
    """

    start: Pose
    goal: Pose


class BenchWorld(NamedTuple):
    """The benchmark's map in its three forms; unpacks as ``(map_data, world, layout)``."""

    map_data: MapData
    world: World
    layout: OfficeLayout


def bench_world(n_rooms: int = 100, seed: int = 0) -> BenchWorld:
    """The synthetic office of the benchmark (100 rooms by default).

    Parameters
    ----------
    n_rooms
        Number of rooms of :func:`planner.world.synthetic_office_layout`.
    seed
        Seed of the floor generator.

    Returns
    -------
    BenchWorld
        The map data, its :class:`~planner.world.World` and the layout it was made from.
    """
    layout = synthetic_office_layout(n_rooms, seed=seed)
    map_data = layout.to_map()
    return BenchWorld(map_data, World(map_data), layout)


def _clear_points(
    world: World, rng: np.random.Generator, box: Rect, clearance: float, rounds: int
) -> np.ndarray | None:
    """Uniform candidates in ``box`` that are ``clearance`` clear; None when none was found.

    Returns the accepted candidates of the first round that had any, in draw order, so the
    caller can take the first one: the first accepted candidate of a rejection sampler is
    uniform over the clear part of ``box``.
    """
    for _ in range(rounds):
        pts = np.column_stack(
            [rng.uniform(box.x0, box.x1, _BATCH), rng.uniform(box.y0, box.y1, _BATCH)]
        )
        ok = world.is_clear(pts, clearance)
        if np.any(ok):
            return np.asarray(pts[ok])
    return None


def _pose(rng: np.random.Generator, xy: np.ndarray) -> Pose:
    return Pose(float(xy[0]), float(xy[1]), float(rng.uniform(-math.pi, math.pi)))


def random_queries(
    world: World,
    n: int,
    seed: int,
    *,
    clearance: float,
    layout: OfficeLayout | None = None,
) -> list[Query]:
    """``n`` seeded random queries with S and G ``clearance`` clear of every wall.

    Parameters
    ----------
    world
        The map's world; the clearance test is ``world.is_clear(point, clearance)``.
    n
        Number of queries (>= 0).
    seed
        Seed of the generator: the same arguments always give the same queries.
    clearance
        Least distance from S and from G to every wall [m] (> 0).
    layout
        The office layout the world was made from. When given, S and G lie in the interiors
        of two different rooms, chosen uniformly; a room without any clear point (too small
        or too full of furniture for ``clearance``) is skipped for that draw.

    Returns
    -------
    list[Query]
        The queries, headings uniform in [-pi, pi).

    Raises
    ------
    ValueError
        For ``n < 0``, a non-positive clearance, a layout with fewer than two rooms, or when
        no clear point (or no second room with one) can be found.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not math.isfinite(clearance) or clearance <= 0.0:
        raise ValueError(f"clearance must be a positive finite distance, got {clearance!r}")
    rng = np.random.default_rng(seed)
    queries: list[Query] = []
    if layout is None:
        b = world.bounds
        box = Rect(b.xmin, b.ymin, b.xmax, b.ymax)
        for _ in range(n):
            s = _clear_points(world, rng, box, clearance, _MAP_ROUNDS)
            g = _clear_points(world, rng, box, clearance, _MAP_ROUNDS)
            if s is None or g is None:
                raise ValueError(f"{world.name}: no point {clearance} m clear of the walls found")
            queries.append(Query(_pose(rng, s[0]), _pose(rng, g[0])))
        return queries

    rooms = layout.rooms
    if len(rooms) < 2:
        raise ValueError(f"{layout.name}: room-to-room queries need two rooms, not {len(rooms)}")
    # Rooms found without a clear point are remembered, so a hopeless room costs its
    # rejection rounds once, not on every draw.
    hopeless: set[int] = set()
    for _ in range(n):
        poses: list[Pose] = []
        used: set[int] = set()
        while len(poses) < 2:
            pool = [k for k in range(len(rooms)) if k not in hopeless and k not in used]
            if not pool:
                raise ValueError(
                    f"{layout.name}: fewer than two rooms have a point {clearance} m clear"
                )
            k = pool[int(rng.integers(len(pool)))]
            pts = _clear_points(world, rng, rooms[k].interior, clearance, _ROOM_ROUNDS)
            if pts is None:
                hopeless.add(k)
                continue
            used.add(k)
            poses.append(_pose(rng, pts[0]))
        queries.append(Query(poses[0], poses[1]))
    return queries


def near_queries(
    world: World,
    n: int,
    seed: int,
    *,
    clearance: float,
    near: tuple[float, float] = (1.0, 3.0),
) -> list[Query]:
    """``n`` seeded queries whose goal lies ``near[0]`` to ``near[1]`` from the start.

    S is drawn as in :func:`random_queries` without a layout (anywhere in the map), G
    uniformly over the clear part of the ring of those radii round S; a start without a
    clear point in its ring is drawn again. Headings are uniform in [-pi, pi).

    Parameters
    ----------
    world
        The map's world.
    n
        Number of queries (>= 0).
    seed
        Seed of the generator.
    clearance
        Least distance from S and from G to every wall [m] (> 0).
    near
        Least and largest distance from S to G [m], ``0 < near[0] <= near[1]``.

    Raises
    ------
    ValueError
        For bad arguments, or when no start with a clear goal in its ring can be found.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not math.isfinite(clearance) or clearance <= 0.0:
        raise ValueError(f"clearance must be a positive finite distance, got {clearance!r}")
    lo, hi = near
    if not (math.isfinite(hi) and 0.0 < lo <= hi):
        raise ValueError(f"near must be two distances 0 < lo <= hi, got {near!r}")
    rng = np.random.default_rng(seed)
    b = world.bounds
    box = Rect(b.xmin, b.ymin, b.xmax, b.ymax)
    queries: list[Query] = []
    for _ in range(n):
        for _attempt in range(_MAP_ROUNDS):
            s = _clear_points(world, rng, box, clearance, _MAP_ROUNDS)
            if s is None:
                raise ValueError(f"{world.name}: no point {clearance} m clear of the walls found")
            # Uniform over the ring's area: the radius's square is uniform.
            r = np.sqrt(rng.uniform(lo * lo, hi * hi, _BATCH))
            phi = rng.uniform(-math.pi, math.pi, _BATCH)
            g = s[0] + np.column_stack([r * np.cos(phi), r * np.sin(phi)])
            ok = world.is_clear(g, clearance)
            if np.any(ok):
                queries.append(Query(_pose(rng, s[0]), _pose(rng, g[ok][0])))
                break
        else:
            raise ValueError(f"{world.name}: no start with a goal {lo}-{hi} m away and "
                             f"{clearance} m clear of the walls found")
    return queries


def room_of(layout: OfficeLayout, pose: Pose) -> int | None:
    """Index of the room whose interior contains ``pose``, None outside every room."""
    for k, room in enumerate(layout.rooms):
        if room.interior.contains(pose.point):
            return k
    return None
