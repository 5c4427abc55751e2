"""Sensor-oriented spines (III.D.3 step 1) and the spine net's junctions and turns (step 2)."""

from __future__ import annotations

import math
import warnings
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.geometry import Point, point_segment_distance, segments_intersect
from planner.roadmaps import Spine, SpineKind, SpineNet, build_spine_net, sensor_oriented_spines
from planner.roadmaps.sensor import facing_pairs
from planner.world import (
    MapWarning,
    OfficeLayout,
    World,
    load_map,
    map_from_polygons,
    synthetic_office_layout,
)
from planner.world.office import office_layout
from tests.budget import examples
from tests.planner.conftest import WorldSpec, world_specs

R0 = 0.25
W0 = 1.0
W_MIN = 0.4
#: Slack for "the same point" in these maps' coordinates [m].
EPS = 1e-9


def spines_of(world: World, r0: float = R0, w0: float = W0, w_min: float = W_MIN) -> list[Spine]:
    return sensor_oriented_spines(world, r0=r0, w0=w0, w_min=w_min)


def ends(s: Spine) -> tuple[np.ndarray, np.ndarray]:
    return s.a.as_array(), s.b.as_array()


def horizontal(s: Spine) -> bool:
    return s.a.y == s.b.y


@cache
def office_world(n_rooms: int, seed: int) -> tuple[World, OfficeLayout]:
    layout = synthetic_office_layout(n_rooms, seed)
    return World(layout.to_map()), layout


def generated_world(spec: WorldSpec) -> World:
    return spec.world()


worlds = st.one_of(
    world_specs().map(generated_world),
    st.tuples(st.integers(1, 6), st.integers(0, 50)).map(lambda ns: office_world(*ns)[0]),
)


# ---------------------------------------------------------------------- invariants


@settings(max_examples=examples(25))
@given(worlds)
def test_spines_are_axis_aligned_clear_and_maximal(world: World) -> None:
    spines = spines_of(world)
    for k, s in enumerate(spines):
        assert s.index == k
        a, b = ends(s)
        # Axis-aligned, running in +x or +y.
        assert (s.a.y == s.b.y and s.a.x < s.b.x) or (s.a.x == s.b.x and s.a.y < s.b.y)
        # Validator-grade: exact clearance over the whole length, and in free space.
        assert world.segment_clearance(a, b) >= R0, s
        assert bool(np.all(world.contains(np.stack([a, b]))))
        # Extended to the obstacles: neither end can be pushed on by r0 + a little and
        # keep clearance r0 on the way (a head-on wall is then crossed, a corner grazed).
        u = s.unit()
        for p, d in ((a, -u), (b, u)):
            assert world.segment_clearance(p, p + (R0 + 1e-3) * d) < R0 + 1e-6, (s, p)


@settings(max_examples=examples(25))
@given(worlds)
def test_spines_lie_at_w0_or_on_a_bisector(world: World) -> None:
    w = world.walls
    for s in spines_of(world):
        hor = horizontal(s)
        assert s.walls, s
        offsets = {}
        for k in s.walls:
            wall_hor = bool(w.a[k, 1] == w.b[k, 1])
            assert wall_hor == hor, (s, k)
            axis = 1 if hor else 0
            line = s.a.y if hor else s.a.x
            offsets[k] = (line - w.a[k, axis]) * w.normal[k, axis]
            assert offsets[k] > 0.0, (s, k)
        for k, off in offsets.items():
            if abs(off - W0) <= EPS:
                continue
            # Otherwise the spine is the bisector of k and a facing partner among its walls.
            partners = [
                j
                for j, o in offsets.items()
                if j != k and abs(o - off) <= EPS and np.dot(w.normal[j], w.normal[k]) < 0
            ]
            assert partners, (s, k, off)
            # The facing walls' gap, from their coordinates: twice the offset from the
            # bisector's line can round across the bound when the gap lies just below it.
            for j in partners:
                gap = abs(float(w.a[j, axis] - w.a[k, axis]))
                assert 2 * R0 < gap < W_MIN + W0, (s, k, j, gap)


@settings(max_examples=examples(25))
@given(worlds, st.data())
def test_every_wall_that_sees_its_w0_point_has_a_spine_there(
    world: World, data: st.DataObject
) -> None:
    """Where nothing stands within w0 + r0 across a wall, step 1 a makes a spine at w0."""
    w = world.walls
    spines = spines_of(world)
    k = data.draw(st.integers(0, len(w) - 1))
    f = data.draw(st.floats(0.05, 0.95))
    p = w.a[k] + f * (w.b[k] - w.a[k])
    n = w.normal[k]
    reach = W0 + R0 + 0.01
    hits = world.ray_cast(p + 1e-7 * n, math.atan2(n[1], n[0]), reach + 1.0)
    q = p + W0 * n
    seen = float(hits.distance[0]) >= reach and world.distance(q) >= R0 + 0.01
    if not seen:
        return
    hor = bool(w.a[k, 1] == w.b[k, 1])
    on = [
        s
        for s in spines
        if horizontal(s) == hor and float(point_segment_distance(q, *ends(s))) <= EPS
    ]
    assert len(on) == 1, (k, q, on)
    # Merging keeps the wall among the spine's walls.
    assert k in on[0].walls


def brute_facing(world: World, max_gap: float) -> dict[tuple[int, int], float]:
    """Facing pairs by testing every pair of walls at many sample points (small maps only)."""
    w = world.walls
    out: dict[tuple[int, int], float] = {}
    for f in range(len(w)):
        for e in range(len(w)):
            nf, ne = w.normal[f], w.normal[e]
            if np.dot(nf, ne) > -0.5:
                continue
            axis = 1 if abs(nf[1]) > 0.5 else 0
            gap = (w.a[e, axis] - w.a[f, axis]) * nf[axis]
            if not 0.0 < gap < max_gap:
                continue
            along = 1 - axis
            lo = max(min(w.a[f, along], w.b[f, along]), min(w.a[e, along], w.b[e, along]))
            hi = min(max(w.a[f, along], w.b[f, along]), max(w.a[e, along], w.b[e, along]))
            if hi - lo <= 1e-6:
                continue
            free = 0.0
            xs = np.linspace(lo, hi, 41)[1:-1]
            for x in xs:
                p = np.array([x, w.a[f, axis]]) if axis == 1 else np.array([w.a[f, axis], x])
                q = p.copy()
                q[axis] = w.a[e, axis]
                # Shrunk a hair at both ends so the walls themselves do not count.
                d = (q - p) / np.linalg.norm(q - p)
                if not world.intersect_segment(p + 1e-7 * d, q - 1e-7 * d):
                    free += 1
            if free:
                out[(f, e) if nf[axis] > 0 else (e, f)] = free / xs.size
    return out


@settings(max_examples=examples(20))
@given(world_specs(max_obstacles=4).map(generated_world))
def test_facing_pairs_match_brute_force(world: World) -> None:
    g = W_MIN + W0
    found = {(p.low, p.high): p for p in facing_pairs(world, g)}
    brute = brute_facing(world, g)
    assert set(found) == set(brute)
    for key, fraction in brute.items():
        p = found[key]
        w = world.walls
        along = 0 if p.horizontal else 1
        lo = max(
            min(w.a[key[0], along], w.b[key[0], along]), min(w.a[key[1], along], w.b[key[1], along])
        )
        hi = min(
            max(w.a[key[0], along], w.b[key[0], along]), max(w.a[key[1], along], w.b[key[1], along])
        )
        covered = sum(s.length for s in p.spans) / (hi - lo)
        # 39 samples resolve the covered fraction to about 1/40.
        assert abs(covered - fraction) <= 1.0 / 20.0, (key, covered, fraction)


# ---------------------------------------------------------------------- facing-wall cases


def corridor_world(g: float) -> World:
    """Two 4 m x 4 m rooms joined by a 6 m corridor of width g centred on y = 2."""
    y0, y1 = 2.0 - g / 2, 2.0 + g / 2
    boundary: list[list[float]] = [
        [0, 0], [4, 0], [4, y0], [10, y0], [10, 0], [14, 0],
        [14, 4], [10, 4], [10, y1], [4, y1], [4, 4], [0, 4],
    ]  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return World(map_from_polygons(boundary, [], name=f"corridor {g}"))


def in_corridor(world: World, spines: list[Spine], g: float) -> list[Spine]:
    """Spines with a point strictly inside the corridor (4, 10) x (y0, y1)."""
    y0, y1 = 2.0 - g / 2, 2.0 + g / 2
    out = []
    for s in spines:
        if horizontal(s):
            if y0 < s.a.y < y1 and s.a.x < 10 and s.b.x > 4:
                out.append(s)
        elif 4 < s.a.x < 10 and s.a.y < y1 and s.b.y > y0:
            out.append(s)
    return out


def through(s: Spine) -> bool:
    """Whether a horizontal spine runs from room to room, r0 short of both far walls.

    (Short by r0 and the rounding margin of the module, 4e-9 of the map's scale.)
    """
    return abs(s.a.x - R0) <= 1e-6 and abs(s.b.x - (14 - R0)) <= 1e-6


@settings(max_examples=examples(10))
@given(st.floats(0.1, 2 * R0))
def test_case_i_walls_closer_than_2r0_give_no_spine(g: float) -> None:
    world = corridor_world(g)
    assert in_corridor(world, spines_of(world), g) == []


@settings(max_examples=examples(10))
@given(st.floats(2 * R0 + 0.01, R0 + W0))
def test_case_ii_one_bisector_replaces_the_wall_spines(g: float) -> None:
    world = corridor_world(g)
    inside = in_corridor(world, spines_of(world), g)
    assert len(inside) == 1
    (s,) = inside
    assert horizontal(s) and abs(s.a.y - 2.0) <= EPS
    assert s.kind is SpineKind.BISECTOR
    assert len(s.walls) == 2
    assert through(s), s


@settings(max_examples=examples(10))
@given(st.floats(R0 + W0 + 0.005, W_MIN + W0 - 0.005))
def test_case_iii_wall_spines_plus_bisector(g: float) -> None:
    world = corridor_world(g)
    inside = sorted(in_corridor(world, spines_of(world), g), key=lambda s: s.a.y)
    assert [horizontal(s) for s in inside] == [True, True, True]
    lines = [s.a.y for s in inside]
    assert lines == pytest.approx([2.0 + g / 2 - W0, 2.0, 2.0 - g / 2 + W0], abs=EPS)
    assert [s.kind for s in inside] == [SpineKind.WALL, SpineKind.BISECTOR, SpineKind.WALL]
    assert all(through(s) for s in inside)


@settings(max_examples=examples(10))
@given(st.floats(W_MIN + W0 + 0.005, 1.99))
def test_wider_corridors_have_only_wall_spines(g: float) -> None:
    # (Below 2 m the rooms' own wall spines, at y = 1 and 3, stay out of the corridor.)
    world = corridor_world(g)
    inside = sorted(in_corridor(world, spines_of(world), g), key=lambda s: s.a.y)
    assert all(s.kind is SpineKind.WALL and horizontal(s) for s in inside)
    expected = [2.0 + g / 2 - W0, 2.0 - g / 2 + W0]
    assert [s.a.y for s in inside] == pytest.approx(expected, abs=1e-8)


def test_a_two_metre_corridor_has_one_merged_spine() -> None:
    world = corridor_world(2.0)
    inside = in_corridor(world, spines_of(world), 2.0)
    assert len(inside) == 1
    (s,) = inside
    assert s.a.y == pytest.approx(2.0, abs=EPS)
    assert s.kind is SpineKind.WALL
    # Both corridor walls made it.
    w = world.walls
    ys = sorted(float(w.a[k, 1]) for k in s.walls)
    assert ys == pytest.approx([1.0, 3.0])
    assert through(s)


def test_parameters_are_checked() -> None:
    world = corridor_world(2.0)
    with pytest.raises(ValueError, match="w_min"):
        sensor_oriented_spines(world, r0=0.5, w0=1.0, w_min=0.4)
    with pytest.raises(ValueError, match="r0"):
        sensor_oriented_spines(world, r0=-1.0, w0=1.0, w_min=0.4)
    with pytest.raises(ValueError, match="w0"):
        sensor_oriented_spines(world, r0=0.25, w0=0.2, w_min=0.4)


# ---------------------------------------------------------------------- the net


def check_net(net: SpineNet) -> None:
    spines = net.spines
    for j in net.junctions:
        si, sj = spines[j.spine_i], spines[j.spine_j]
        p = j.point.as_array()
        # On both spines, at the recorded distances.
        assert float(point_segment_distance(p, *ends(si))) <= EPS
        assert float(point_segment_distance(p, *ends(sj))) <= EPS
        assert si.point_at(j.t_i).as_array() == pytest.approx(p, abs=EPS)
        assert sj.point_at(j.t_j).as_array() == pytest.approx(p, abs=EPS)
    by_junction: dict[int, list[int]] = {}
    for t in net.turns:
        by_junction.setdefault(t.junction, []).append(t.index)
        assert net.turns[t.index] is t
        j = net.junctions[t.junction]
        assert {t.incoming.spine, t.outgoing.spine} == {j.spine_i, j.spine_j}
        assert 0.0 < abs(t.alpha) < math.pi
        s_in, s_out = spines[t.incoming.spine], spines[t.outgoing.spine]
        h_in = s_in.heading if t.incoming.forward else s_in.heading + math.pi
        h_out = s_out.heading if t.outgoing.forward else s_out.heading + math.pi
        assert math.cos(t.alpha) == pytest.approx(math.cos(h_out - h_in), abs=1e-12)
        assert math.sin(t.alpha) == pytest.approx(math.sin(h_out - h_in), abs=1e-12)
        # lg_in: from the directed spine's start to the junction; lg_out: on to its end.
        start_in = s_in.a if t.incoming.forward else s_in.b
        end_out = s_out.b if t.outgoing.forward else s_out.a
        q = j.point
        assert t.lg_in == pytest.approx(math.dist((q.x, q.y), (start_in.x, start_in.y)), abs=EPS)
        assert t.lg_out == pytest.approx(math.dist((q.x, q.y), (end_out.x, end_out.y)), abs=EPS)
        assert t.lg_in > 0 and t.lg_out > 0
        tw = net.turns[t.twin]
        assert tw.twin == t.index and tw.index != t.index
        assert tw.junction == t.junction
        assert tw.incoming == t.outgoing.reversed() and tw.outgoing == t.incoming.reversed()
        assert tw.alpha == pytest.approx(-t.alpha, abs=1e-12)
    for j in net.junctions:
        si, sj = spines[j.spine_i], spines[j.spine_j]
        interior_i = EPS < j.t_i < si.length - EPS
        interior_j = EPS < j.t_j < sj.length - EPS
        expected = {(True, True): 8, (True, False): 4, (False, True): 4, (False, False): 2}
        assert len(by_junction.get(j.index, [])) == expected[(interior_i, interior_j)]


def brute_junction_pairs(spines: list[Spine] | tuple[Spine, ...]) -> set[tuple[int, int]]:
    out = set()
    for i, si in enumerate(spines):
        for j in range(i + 1, len(spines)):
            sj = spines[j]
            ui, uj = si.unit(), sj.unit()
            if abs(ui[0] * uj[1] - ui[1] * uj[0]) <= 1e-9:
                continue
            if bool(segments_intersect(*ends(si), *ends(sj))):
                out.add((i, j))
    return out


@settings(max_examples=examples(20))
@given(worlds)
def test_net_of_generated_worlds(world: World) -> None:
    spines = spines_of(world)
    net = build_spine_net(world, spines, method="sensor", r0=R0)
    assert net.method == "sensor"
    assert net.spines == tuple(spines)
    assert {(j.spine_i, j.spine_j) for j in net.junctions} == brute_junction_pairs(spines)
    check_net(net)


def open_room() -> World:
    return World.from_polygons([[0, 0], [10, 0], [10, 10], [0, 10]], name="open room")


def spine(k: int, a: tuple[float, float], b: tuple[float, float]) -> Spine:
    return Spine(k, Point(*a), Point(*b), SpineKind.FREEWAY)


def test_x_t_and_l_junctions_at_any_angle() -> None:
    world = open_room()
    spines = [
        spine(0, (1, 1), (9, 9)),  # diagonal
        spine(1, (1, 9), (9, 1)),  # the other diagonal: X at (5, 5), turns of +-90 deg
        spine(2, (1, 3), (9, 3)),  # crosses the first at 45 deg (X at (3, 3))
        spine(3, (6, 3), (6, 8)),  # starts on spine 2: a T
        spine(4, (6, 8), (8, 8)),  # shares spine 3's end: an L
    ]
    net = build_spine_net(world, spines, method="freeway", r0=R0)
    pairs = {(j.spine_i, j.spine_j): j for j in net.junctions}
    assert set(pairs) == brute_junction_pairs(spines)
    assert pairs[(0, 1)].point == Point(5.0, 5.0)
    check_net(net)
    alphas = sorted(
        round(math.degrees(abs(t.alpha))) for t in net.turns if t.junction == pairs[(0, 2)].index
    )
    assert alphas == [45, 45, 45, 45, 135, 135, 135, 135]
    x = pairs[(0, 1)].index
    assert (
        sorted(round(math.degrees(t.alpha)) for t in net.turns if t.junction == x)
        == [-90] * 4 + [90] * 4
    )


def test_bad_spines_are_rejected() -> None:
    world = open_room()
    with pytest.raises(ValueError, match="method"):
        build_spine_net(world, [], method="voronoi", r0=R0)
    with pytest.raises(ValueError, match="closer than r0"):
        build_spine_net(world, [spine(0, (0.1, 5), (5, 5))], method="freeway", r0=R0)
    with pytest.raises(ValueError, match="zero length"):
        build_spine_net(world, [spine(0, (5, 5), (5, 5))], method="freeway", r0=R0)
    # Indices are positions in the net.
    net = build_spine_net(world, [spine(7, (1, 5), (9, 5))], method="freeway", r0=R0)
    assert net.spines[0].index == 0


# ---------------------------------------------------------------------- offices


def check_doors(world: World, layout: OfficeLayout) -> None:
    spines = spines_of(world)
    net = build_spine_net(world, spines, method="sensor", r0=R0)
    crossing = {(j.spine_i, j.spine_j) for j in net.junctions}
    # Corridors along x have a spine on their middle line along their whole length but the
    # ends (less than w0 + r0 at each end).
    middles = []
    for c in layout.corridors:
        along_x = c.width >= c.height
        mid = c.centre
        found = [
            s
            for s in spines
            if horizontal(s) == along_x
            and (abs(s.a.y - mid.y) if along_x else abs(s.a.x - mid.x)) <= EPS
            and (
                (s.a.x <= c.x0 + W0 + R0 and s.b.x >= c.x1 - W0 - R0)
                if along_x
                else (s.a.y <= c.y0 + W0 + R0 and s.b.y >= c.y1 - W0 - R0)
            )
        ]
        assert found, c
        middles += [s.index for s in found]
    for room in layout.rooms:
        for door in room.doors:
            o = door.opening
            centre = door.centre
            if door.along_x:
                through_door = [
                    s
                    for s in spines
                    if not horizontal(s)
                    and abs(s.a.x - centre.x) <= EPS
                    and s.a.y < o.y0
                    and s.b.y > o.y1
                ]
            else:
                through_door = [
                    s
                    for s in spines
                    if horizontal(s)
                    and abs(s.a.y - centre.y) <= EPS
                    and s.a.x < o.x0
                    and s.b.x > o.x1
                ]
            assert len(through_door) == 1, (room.name, door)
            (s,) = through_door
            # The bisector of the two jambs ...
            jambs = [
                k for k in s.walls if abs(world.walls.normal[k, 0 if door.along_x else 1]) > 0.5
            ]
            assert len(jambs) >= 2, (room.name, s)
            # ... crosses a corridor spine.
            assert any(tuple(sorted((s.index, m))) in crossing for m in middles), (room.name, s)


def test_bundled_office_corridor_and_doors() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        world = World(load_map("office"))
    check_doors(world, office_layout())


@settings(max_examples=examples(8))
@given(st.integers(1, 8), st.integers(0, 1000))
def test_synthetic_offices_corridors_and_doors(n_rooms: int, seed: int) -> None:
    world, layout = office_world(n_rooms, seed)
    check_doors(world, layout)


def test_a_bisector_stops_near_a_parallel_wall() -> None:
    """A 1 m corridor (case ii) runs into a 0.4 m slot (case i) and on into a room."""
    boundary: list[list[float]] = [
        [0, 0], [4, 0], [4, 1.5], [8, 1.5], [8, 1.8], [9, 1.8], [9, 0], [13, 0],
        [13, 4], [9, 4], [9, 2.2], [8, 2.2], [8, 2.5], [4, 2.5], [4, 4], [0, 4],
    ]  # fmt: skip
    world = World.from_polygons(boundary, name="corridor and slot")
    on_middle = [s for s in spines_of(world) if horizontal(s) and abs(s.a.y - 2.0) <= EPS]
    # The bisector comes within r0 of the slot's walls where it is r0 from their ends
    # (0.2 m off its line), and is not continued beyond: no spine on y = 2 in the far room.
    assert len(on_middle) == 1
    (s,) = on_middle
    assert s.kind is SpineKind.BISECTOR
    assert s.a.x == pytest.approx(R0, abs=1e-6)
    assert s.b.x == pytest.approx(8.0 - math.sqrt(R0**2 - 0.2**2), abs=1e-6)
