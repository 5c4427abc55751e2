"""World queries against brute force over all walls, shapely and dense sampling."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.geometry import (
    Arc,
    arc_segment_distance,
    point_segment_distance,
    segment_segment_distance,
    segments_intersect,
)
from planner.world import MapWarning, World
from planner.world.distances import _asd_min, _ssd_min
from planner.world.model import _SMALL_POINTS
from tests.budget import examples
from tests.planner.conftest import WorldSpec, rect, world_specs

seeds = st.integers(0, 2**32 - 1)


def _points(world: World, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points over and around the map, some on a 0.25 m lattice (on walls and corners)."""
    b = world.bounds
    lo = np.array([b.xmin - 0.6 * b.width, b.ymin - 0.6 * b.height])
    hi = np.array([b.xmax + 0.6 * b.width, b.ymax + 0.6 * b.height])
    p = rng.uniform(lo, hi, size=(n, 2))
    p[: n // 4] = np.round(p[: n // 4] * 4.0) / 4.0
    return p


def _brute_distance(world: World, p: np.ndarray) -> np.ndarray:
    return point_segment_distance(p[:, None, :], world.walls.a[None], world.walls.b[None]).min(1)


def _brute_ray(world: World, o: np.ndarray, ang: np.ndarray, max_range: float) -> np.ndarray:
    """Range of the first wall hit by each ray, inf for none (solving the 2x2 systems)."""
    u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    out = np.full(len(o), np.inf)
    for k in range(len(world.walls)):
        a, b = world.walls.a[k], world.walls.b[k]
        e = b - a
        det = u[:, 0] * (-e[1]) - u[:, 1] * (-e[0])
        rhs = a - o
        ok = np.abs(det) > 1e-15
        safe = np.where(ok, det, 1.0)
        t = (rhs[:, 0] * (-e[1]) - rhs[:, 1] * (-e[0])) / safe
        s = (u[:, 0] * rhs[:, 1] - u[:, 1] * rhs[:, 0]) / safe
        hit = ok & (t >= 0) & (s >= -1e-12) & (s <= 1 + 1e-12) & (t <= max_range)
        out = np.where(hit, np.minimum(out, t), out)
        # A ray along the wall's line meets it where it first reaches it.
        along = ~ok & (np.abs(u[:, 0] * rhs[:, 1] - u[:, 1] * rhs[:, 0]) <= 1e-12)
        ta = np.einsum("ij,ij->i", rhs, u)
        tb = np.einsum("ij,ij->i", b - o, u)
        first = np.where(np.maximum(ta, tb) < 0, np.inf, np.maximum(np.minimum(ta, tb), 0.0))
        out = np.where(along & (first <= max_range), np.minimum(out, first), out)
    return out


@settings(max_examples=examples(30))
@given(world_specs(), seeds)
def test_distance_equals_brute_force(spec: WorldSpec, seed: int) -> None:
    world = spec.world()
    p = _points(world, np.random.default_rng(seed), 300)
    got = world.nearest_wall(p)
    expected = _brute_distance(world, p)
    np.testing.assert_allclose(got.distance, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(world.distance(p), expected, rtol=0, atol=1e-12)
    own = point_segment_distance(p, world.walls.a[got.index], world.walls.b[got.index])
    np.testing.assert_allclose(own, expected, rtol=0, atol=1e-12)


@settings(max_examples=examples(30))
@given(world_specs(), seeds)
def test_contains_agrees_with_shapely(spec: WorldSpec, seed: int) -> None:
    world = spec.world()
    p = _points(world, np.random.default_rng(seed), 400)
    expected = shapely.covers(world.map_data.free_space(), shapely.points(p))
    np.testing.assert_array_equal(world.contains(p), expected)


@settings(max_examples=examples(30))
@given(world_specs(), seeds, st.floats(0.0, 1.0))
def test_is_clear_is_contains_and_clearance(spec: WorldSpec, seed: int, r0: float) -> None:
    world = spec.world()
    p = _points(world, np.random.default_rng(seed), 200)
    free = shapely.covers(world.map_data.free_space(), shapely.points(p))
    expected = free & (_brute_distance(world, p) >= r0)
    np.testing.assert_array_equal(world.is_clear(p, r0), expected)


@settings(max_examples=examples(30))
@given(world_specs())
def test_normals_point_into_free_space(spec: WorldSpec) -> None:
    world = spec.world()
    walls = world.walls
    np.testing.assert_allclose(np.linalg.norm(walls.normal, axis=1), 1.0, atol=1e-12)
    free = world.map_data.free_space()
    inward = walls.midpoint + 1e-6 * walls.normal
    outward = walls.midpoint - 1e-6 * walls.normal
    assert np.all(shapely.covers(free, shapely.points(inward)))
    # No wall has free space on both sides: merging left no wall inside free space.
    assert not np.any(shapely.covers(free, shapely.points(outward)))
    assert np.all(world.contains(inward))
    assert not np.any(world.contains(outward))


@settings(max_examples=examples(30))
@given(world_specs(), seeds, st.floats(0.5, 12.0))
def test_ray_cast_equals_brute_force(spec: WorldSpec, seed: int, max_range: float) -> None:
    world = spec.world()
    rng = np.random.default_rng(seed)
    o = _points(world, rng, 200)
    ang = rng.uniform(-math.pi, math.pi, size=len(o))
    ang[:20] = rng.integers(-4, 4, size=20) * (math.pi / 2)
    hits = world.ray_cast(o, ang, max_range)
    expected = _brute_ray(world, o, ang, max_range)
    np.testing.assert_array_equal(hits.hit, np.isfinite(expected))
    np.testing.assert_allclose(
        hits.distance, np.where(np.isfinite(expected), expected, max_range), rtol=0, atol=1e-9
    )
    assert np.all(hits.wall[~hits.hit] == -1)
    assert np.all(np.isnan(hits.incidence[~hits.hit]))
    # The wall reported is one the ray meets at that range, with its incidence.
    h = hits.hit
    u = np.stack([np.cos(ang[h]), np.sin(ang[h])], axis=1)
    at = o[h] + hits.distance[h, None] * u
    w = hits.wall[h]
    gap = point_segment_distance(at, world.walls.a[w], world.walls.b[w])
    assert np.all(gap <= 1e-9)
    cosine = np.abs(np.einsum("ij,ij->i", u, world.walls.normal[w]))
    np.testing.assert_allclose(np.cos(hits.incidence[h]), cosine, atol=1e-9)


@st.composite
def _segments(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    c = st.floats(-1.0, 11.0, allow_nan=False)
    a = np.array([draw(c), draw(c)])
    b = np.array([draw(c), draw(c)])
    return a, b


@settings(max_examples=examples(40))
@given(world_specs(), _segments())
def test_segment_clearance_exact_and_matches_sampling(
    spec: WorldSpec, seg: tuple[np.ndarray, np.ndarray]
) -> None:
    world = spec.world()
    a, b = seg
    got = world.segment_clearance(a, b)
    exact = float(segment_segment_distance(a, b, world.walls.a, world.walls.b).min())
    assert got == pytest.approx(exact, abs=1e-12)
    n = 2001
    samples = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    sampled = float(_brute_distance(world, samples).min())
    spacing = float(np.linalg.norm(b - a)) / (n - 1)
    assert got <= sampled + 1e-9
    assert got >= sampled - 0.5 * spacing - 1e-9
    crosses = bool(np.any(segments_intersect(a, b, world.walls.a, world.walls.b)))
    assert world.intersect_segment(a, b) == crosses
    assert (got == 0.0) == crosses


@st.composite
def _arcs(draw: st.DrawFn) -> Arc:
    return Arc(
        cx=draw(st.floats(-1.0, 11.0)),
        cy=draw(st.floats(-1.0, 11.0)),
        radius=draw(st.floats(0.05, 4.0)),
        start=draw(st.floats(-math.pi, math.pi)),
        sweep=draw(st.floats(-2.0 * math.pi, 2.0 * math.pi)),
    )


@settings(max_examples=examples(40))
@given(world_specs(), _arcs())
def test_arc_clearance_exact_and_matches_sampling(spec: WorldSpec, arc: Arc) -> None:
    world = spec.world()
    got = world.arc_clearance(arc)
    exact = float(arc_segment_distance(arc, world.walls.a, world.walls.b).min())
    assert got == pytest.approx(exact, abs=1e-12)
    n = 4001
    samples = arc.point_at(arc.start + arc.sweep * np.linspace(0.0, 1.0, n))
    sampled = float(_brute_distance(world, samples).min())
    spacing = abs(arc.radius * arc.sweep) / (n - 1)
    assert got <= sampled + 1e-9
    assert got >= sampled - 0.5 * spacing - 1e-9


@settings(max_examples=examples(30))
@given(world_specs(), _segments(), st.floats(0.01, 1.0))
def test_segment_is_clear_definition(
    spec: WorldSpec, seg: tuple[np.ndarray, np.ndarray], r0: float
) -> None:
    world = spec.world()
    a, b = seg
    free = world.map_data.free_space()
    ends_free = bool(np.all(shapely.covers(free, shapely.points(np.stack([a, b])))))
    exact = float(segment_segment_distance(a, b, world.walls.a, world.walls.b).min())
    assert world.segment_is_clear(a, b, r0) == (ends_free and exact >= r0)
    if world.segment_is_clear(a, b, r0):
        samples = a + np.linspace(0.0, 1.0, 201)[:, None] * (b - a)
        assert np.all(shapely.covers(free, shapely.points(samples)))


@settings(max_examples=examples(30))
@given(world_specs(), seeds, st.floats(0.0, 5.0))
def test_walls_near_equals_brute_force(spec: WorldSpec, seed: int, radius: float) -> None:
    world = spec.world()
    p = _points(world, np.random.default_rng(seed), 5)
    for q in p:
        d = point_segment_distance(q, world.walls.a, world.walls.b)
        np.testing.assert_array_equal(world.walls_near(q, radius), np.flatnonzero(d <= radius))


def test_room_enclosed_by_walls_is_free_with_its_own_walls() -> None:
    walls = [rect(2, 2, 8, 3), rect(2, 7, 8, 8), rect(2, 2, 3, 8), rect(7, 2, 8, 8)]
    with pytest.warns(MapWarning):
        world = World.from_polygons(rect(0, 0, 10, 10), walls)
    assert len(world.walls) == 12
    assert set(world.walls.ring.tolist()) == {0, 1, 2}
    assert world.contains([[5.0, 5.0], [1.0, 1.0]]).tolist() == [True, True]
    assert world.contains([[2.5, 5.0], [5.0, 7.5]]).tolist() == [False, False]
    assert world.distance([5.0, 5.0]) == pytest.approx(2.0)
    hits = world.ray_cast([[5.0, 5.0]], [0.0], 10.0)
    assert hits.hit[0] and hits.distance[0] == pytest.approx(2.0)
    assert hits.incidence[0] == pytest.approx(0.0)
    assert not world.segment_is_clear([5.0, 5.0], [1.0, 1.0], 0.1)
    assert world.segment_is_clear([4.0, 4.0], [6.0, 6.0], 0.5)
    assert not world.segment_is_clear([4.0, 4.0], [6.0, 6.0], 1.5)


def test_walls_count_as_free_and_obstacles_do_not() -> None:
    world = World.from_polygons(rect(0, 0, 10, 6), [rect(4, 2, 6, 4)])
    on_wall = [[0.0, 3.0], [4.0, 3.0], [6.0, 4.0], [10.0, 6.0]]
    assert world.contains(on_wall).all()
    assert world.is_clear(on_wall, 0.0).all()
    assert not world.is_clear(on_wall, 1e-6).any()
    assert not world.contains([[5.0, 3.0], [11.0, 3.0], [-1.0, -1.0]]).any()
    assert world.distance([[5.0, 3.0], [12.0, 3.0]]).tolist() == pytest.approx([1.0, 2.0])


def test_wall_spanning_the_building_keeps_both_rooms_apart() -> None:
    with pytest.warns(MapWarning, match="split"):
        world = World.from_polygons(rect(0, 0, 10, 6), [rect(4, 0, 5, 6)])
    assert world.map_data.free_area == pytest.approx(54.0)
    assert len(world.walls) == 8
    assert world.contains([[2.0, 3.0], [8.0, 3.0]]).all()
    assert not world.contains([[4.5, 3.0]]).any()
    assert world.intersect_segment([2.0, 3.0], [8.0, 3.0])
    assert world.segment_clearance([2.0, 3.0], [8.0, 3.0]) == 0.0
    assert world.ray_cast([[2.0, 3.0]], [0.0], 20.0).distance[0] == pytest.approx(2.0)


def test_clearance_arguments_are_checked() -> None:
    world = World.from_polygons(rect(0, 0, 4, 4))
    with pytest.raises(ValueError):
        world.segment_is_clear([1.0, 1.0], [2.0, 2.0], 0.0)
    with pytest.raises(ValueError):
        world.ray_cast([[1.0, 1.0]], [0.0], -1.0)
    with pytest.raises(ValueError):
        world.distance([[math.nan, 1.0]])
    with pytest.raises(ValueError):
        world.walls_near([1.0, 1.0], -1.0)
    arc = Arc(2.0, 2.0, 1.0, 0.0, math.pi)
    assert world.arc_is_clear(arc, 0.9)
    assert not world.arc_is_clear(arc, 1.1)


def test_many_walls_query_matches_brute_force() -> None:
    rng = np.random.default_rng(7)
    obstacles = []
    for i in range(12):
        for j in range(8):
            x, y = 1.0 + 2.0 * i + rng.uniform(0, 0.5), 1.0 + 2.0 * j + rng.uniform(0, 0.5)
            obstacles.append(rect(x, y, x + rng.uniform(0.2, 1.2), y + rng.uniform(0.2, 1.2)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        world = World.from_polygons(rect(0, 0, 26, 18), obstacles)
    p = rng.uniform(-2.0, 28.0, size=(3000, 2))
    np.testing.assert_allclose(world.distance(p), _brute_distance(world, p), rtol=0, atol=1e-12)
    expected = shapely.covers(world.map_data.free_space(), shapely.points(p))
    np.testing.assert_array_equal(world.contains(p), expected)


# ---------------------------------------------------------------- small-query paths
# Small queries (a few points, one curve, a few rays) take their own paths through World;
# these tests hold them to the batch paths and to brute force bit for bit.


def _assert_same(got: np.ndarray, expected: np.ndarray) -> None:
    """Equal shapes and equal bits (NaN equal to NaN)."""
    assert got.shape == expected.shape
    np.testing.assert_array_equal(got, expected, strict=True)


@settings(max_examples=examples(30))
@given(world_specs(), seeds, st.floats(0.0, 1.0))
def test_small_point_queries_equal_batch(spec: WorldSpec, seed: int, r0: float) -> None:
    world = spec.world()
    rng = np.random.default_rng(seed)
    p = _points(world, rng, 4 * _SMALL_POINTS)
    dist = world.distance(p)
    near = world.nearest_wall(p)
    free = world.contains(p)
    clear = world.is_clear(p, r0)
    for i in range(0, 40):
        _assert_same(world.distance(p[i]), dist[i])
        _assert_same(world.nearest_wall(p[i : i + 1]).index, near.index[i : i + 1])
        _assert_same(world.contains(p[i]), free[i])
        _assert_same(world.is_clear(p[i : i + 1], r0), clear[i : i + 1])
    start = 0
    for size in (2, 3, 7, 10, _SMALL_POINTS):
        sl = slice(start, start + size)
        _assert_same(world.distance(p[sl]), dist[sl])
        _assert_same(world.nearest_wall(p[sl]).index, near.index[sl])
        _assert_same(world.contains(p[sl]), free[sl])
        _assert_same(world.is_clear(p[sl], r0), clear[sl])
        start += size
    # Leading dimensions are kept on the small path too.
    _assert_same(world.distance(p[:6].reshape(2, 3, 2)), dist[:6].reshape(2, 3))


@settings(max_examples=examples(40))
@given(world_specs(), _segments())
def test_segment_clearance_equals_brute_force_bitwise(
    spec: WorldSpec, seg: tuple[np.ndarray, np.ndarray]
) -> None:
    world = spec.world()
    a, b = seg
    exact = segment_segment_distance(a, b, world.walls.a, world.walls.b)
    assert world.segment_clearance(a, b) == float(exact.min())


@settings(max_examples=examples(40))
@given(world_specs(), _arcs())
def test_arc_clearance_equals_brute_force_bitwise(spec: WorldSpec, arc: Arc) -> None:
    world = spec.world()
    exact = arc_segment_distance(arc, world.walls.a, world.walls.b)
    assert world.arc_clearance(arc) == float(exact.min())


def test_clearance_is_the_exact_distance_not_a_rounded_sample() -> None:
    # The last sample, 3 + 1.0 * (0.01 - 3), is 0.009999999999999787: below the exact
    # clearance 0.01 of the segment's end, which must not leak into the result.
    world = World.from_polygons(
        [[0.0, 0.0], [6.0, 0.0], [6.0, 2.5], [3.0, 2.5], [3.0, 5.0], [0.0, 5.0]]
    )
    a, b = np.array([1.0, 3.0]), np.array([1.0, 0.01])
    assert world.segment_clearance(a, b) == 0.01
    assert world.segment_is_clear(a, b, 0.01)


@settings(max_examples=examples(30))
@given(world_specs(), _arcs(), st.floats(0.01, 1.0))
def test_arc_is_clear_definition(spec: WorldSpec, arc: Arc, r0: float) -> None:
    world = spec.world()
    free = world.map_data.free_space()
    e0, e1 = arc.endpoints()
    ends_free = bool(np.all(shapely.covers(free, shapely.points(np.stack([e0, e1])))))
    exact = float(arc_segment_distance(arc, world.walls.a, world.walls.b).min())
    assert world.arc_is_clear(arc, r0) == (ends_free and exact >= r0)


def test_kernels_repeat_geometry_bitwise() -> None:
    """The small paths' distance kernels return geometry's values, bit for bit."""
    rng = np.random.default_rng(11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        world = World.from_polygons(
            rect(0, 0, 12, 9), [rect(1.3, 1.1, 2.9, 4.05), rect(6, 6, 8.5, 7.25)]
        )
    walls = np.arange(len(world.walls))
    g2 = world._both_ends(walls)
    for _ in range(300):
        p0, p1 = rng.uniform(-1.0, 13.0, size=(2, 2))
        if rng.random() < 0.3:
            p0, p1 = np.round(p0 * 2) / 2, np.round(p1 * 2) / 2
        if rng.random() < 0.05:
            p1 = p0.copy()
        if rng.random() < 0.1:
            # An end within the 1e-12 touching tolerance of a wall, or just outside it.
            j = int(rng.integers(len(walls)))
            mid = world.walls.a[j] + rng.uniform(0.0, 1.0) * (world.walls.b[j] - world.walls.a[j])
            p1 = mid + rng.choice([5e-13, 2e-12]) * world.walls.normal[j]
        ends = np.stack([p0, p1], axis=1)
        ssd = segment_segment_distance(p0, p1, world.walls.a, world.walls.b)
        assert _ssd_min(g2, ends, stop_at_meet=False) == float(ssd.min())
        meets = bool(np.any(segments_intersect(p0, p1, world.walls.a, world.walls.b)))
        assert (_ssd_min(g2, ends, stop_at_meet=True) == 0.0) == meets
        arc = Arc(
            float(p0[0]),
            float(p0[1]),
            float(rng.uniform(0.05, 5.0)),
            float(rng.uniform(-4.0, 4.0)),
            float(rng.choice([-1.0, 1.0]) * rng.uniform(0.0, 7.0)),
        )
        asd = arc_segment_distance(arc, world.walls.a, world.walls.b)
        assert _asd_min(arc, g2) == float(asd.min())


@settings(max_examples=examples(30))
@given(world_specs(), seeds, st.floats(0.5, 12.0))
def test_rays_cast_alone_equal_rays_cast_together(
    spec: WorldSpec, seed: int, max_range: float
) -> None:
    world = spec.world()
    rng = np.random.default_rng(seed)
    o = _points(world, rng, 64)
    ang = rng.uniform(-math.pi, math.pi, size=len(o))
    ang[::3] = rng.integers(-4, 4, size=ang[::3].size) * (math.pi / 2)
    batch = world.ray_cast(o, ang, max_range)
    for sl in [slice(i, i + 1) for i in range(20)] + [slice(20, 27), slice(27, 43)]:
        small = world.ray_cast(o[sl], ang[sl], max_range)
        for field in ("distance", "hit", "wall", "incidence"):
            _assert_same(getattr(small, field), getattr(batch, field)[sl])


@settings(max_examples=examples(40))
@given(world_specs(), _segments(), st.floats(0.0, 6.0))
def test_block_walls_cover_every_wall_in_reach(
    spec: WorldSpec, seg: tuple[np.ndarray, np.ndarray], radius: float
) -> None:
    """Both ways of gathering walls (bounding box, exact union) miss no wall in reach."""
    world = spec.world()
    a, b = seg
    samples = a + np.linspace(0.0, 1.0, 60)[:, None] * (b - a)
    xs, ys = world._cells_xy(samples[:, 0], samples[:, 1])
    got = set(world._block_walls(xs, ys, radius).tolist())
    d = point_segment_distance(samples[:, None, :], world.walls.a[None], world.walls.b[None])
    assert set(np.flatnonzero((d <= radius).any(axis=0)).tolist()) <= got
