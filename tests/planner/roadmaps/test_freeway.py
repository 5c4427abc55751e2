"""Freeway spines (III.D.2 step 1) against brute force, shapely and hand-made maps."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, MultiLineString
from shapely.geometry import Point as ShapelyPoint

from planner.geometry import point_segment_distance
from planner.roadmaps import (
    DEFAULT_MAX_GAP,
    Facing,
    FreewayPiece,
    Spine,
    SpineKind,
    freeway_pieces,
    freeway_spines,
    merge_pieces,
)
from planner.roadmaps.freeway import FacingPair, facing_pairs
from planner.world import MapWarning, World, synthetic_office
from tests.budget import examples
from tests.planner.conftest import WorldSpec, rect, world_specs

R0 = 0.25
# Positions are compared to this [m]: rounding of the construction, far below any feature.
TOL = 1e-7


def _world(boundary: list[list[float]], obstacles: list[list[list[float]]]) -> World:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return World.from_polygons(boundary, obstacles)


def _unit(pair: FacingPair) -> np.ndarray:
    return np.array([math.cos(pair.heading), math.sin(pair.heading)])


def _point_on(pair: FacingPair, t: float) -> np.ndarray:
    return np.array([pair.origin.x, pair.origin.y]) + t * _unit(pair)


def _wall_of(world: World, x0: float, y0: float, x1: float, y1: float) -> int:
    """Index of the wall running from (x0, y0) to (x1, y1) in either direction."""
    a, b = world.walls.a, world.walls.b
    fwd = np.all(np.isclose(a, [x0, y0]) & np.isclose(b, [x1, y1]), axis=1)
    back = np.all(np.isclose(a, [x1, y1]) & np.isclose(b, [x0, y0]), axis=1)
    found = np.flatnonzero(fwd | back)
    assert found.size == 1, f"no single wall ({x0}, {y0})-({x1}, {y1})"
    return int(found[0])


def _pieces_of(pieces: list[FreewayPiece], e1: int, e2: int) -> list[FreewayPiece]:
    lo, hi = min(e1, e2), max(e1, e2)
    return [p for p in pieces if (p.pair.e1, p.pair.e2) == (lo, hi)]


def _walls_geometry(world: World) -> MultiLineString:
    return MultiLineString(
        [[tuple(a), tuple(b)] for a, b in zip(world.walls.a, world.walls.b, strict=True)]
    )


def _free_run(
    world: World, walls: MultiLineString, m: np.ndarray, u: np.ndarray
) -> tuple[float, float]:
    """Distances from ``m`` back and forth along ``u`` to the first wall met (brute force)."""
    reach = 4.0 * (world.bounds.width + world.bounds.height)
    out = []
    for sign in (-1.0, 1.0):
        # A ray grazing a corner meets it: rounding must not let it slip past.
        ray = LineString([tuple(m), tuple(m + sign * reach * u)]).buffer(1e-9, cap_style="flat")
        hit = walls.intersection(ray)
        out.append(float(shapely.distance(ShapelyPoint(*m), hit)) if not hit.is_empty else reach)
    return out[0], out[1]


def _cross2(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _heading_class(spine: Spine) -> float:
    """Heading of the spine's line in [0, 180) [deg]."""
    return math.degrees(spine.heading) % 180.0


# ---------------------------------------------------------------- properties on generated maps


@settings(max_examples=examples(40))
@given(world_specs())
def test_spines_are_clear_and_rectilinear_or_diagonal(spec: WorldSpec) -> None:
    world = spec.world()
    spines = freeway_spines(world, r0=R0)
    for k, s in enumerate(spines):
        assert s.index == k
        assert s.kind is SpineKind.FREEWAY
        assert s.length > 0.0
        # The validator's own notion of a clear segment: exact distance, not sampling.
        assert world.segment_clearance(s.a.as_array(), s.b.as_array()) >= R0
        assert world.segment_is_clear(s.a.as_array(), s.b.as_array(), R0)
        angle = _heading_class(s)
        assert min(abs(angle - c) for c in (0.0, 45.0, 90.0, 135.0, 180.0)) < 1e-6, angle


@settings(max_examples=examples(30))
@given(world_specs(), st.sampled_from(["nearest", "half-planes"]))
def test_pieces_follow_steps_b_to_e(spec: WorldSpec, facing: Facing) -> None:
    """Each piece: facing walls, maximal clear run, between both walls (d), free side."""
    world = spec.world()
    walls = _walls_geometry(world)
    w = world.walls
    for piece in freeway_pieces(world, r0=R0, max_gap=None, facing=facing):
        pair = piece.pair
        u = _unit(pair)
        n1, n2 = w.normal[pair.e1], w.normal[pair.e2]
        # (a) each wall in the other's free half-plane.
        for mine, other in ((pair.e1, pair.e2), (pair.e2, pair.e1)):
            for v in (w.a[other], w.b[other]):
                assert np.dot(v - w.a[mine], w.normal[mine]) >= -TOL
        if pair.parallel:
            assert np.dot(n1, n2) == pytest.approx(-1.0)
            # Mid line: equidistant from both lines.
            m = _point_on(pair, 0.5 * (piece.t0 + piece.t1))
            assert np.dot(m - w.a[pair.e1], n1) == pytest.approx(np.dot(m - w.a[pair.e2], n2))
        else:
            # Angle bisector on the free side: along n1 + n2, starting at X or later.
            assert np.allclose(u, (n1 + n2) / np.linalg.norm(n1 + n2))
            assert piece.t0 >= -TOL
        # (c) projections are of the walls' end points.
        verts = [w.a[pair.e1], w.b[pair.e1], w.a[pair.e2], w.b[pair.e2]]
        o = np.array([pair.origin.x, pair.origin.y])
        assert np.allclose(pair.projections, [np.dot(v - o, u) for v in verts])
        # (e) the piece keeps r0 and its ends are where the clearance drops to r0 (b: it
        # was extended as far as it stays clear), or X for an angle bisector.
        a, b = piece.a.as_array(), piece.b.as_array()
        assert world.segment_clearance(a, b) >= R0
        ends = world.distance(np.stack([a, b]))
        assert ends[0] <= R0 + 1e-6 or (not pair.parallel and abs(piece.t0) <= TOL)
        assert ends[1] <= R0 + 1e-6
        # (d) the obstacle-free run of the bisector holding it holds a projected vertex of
        # each wall.
        m = 0.5 * (a + b)
        back, fwd = _free_run(world, walls, m, u)
        tm = 0.5 * (piece.t0 + piece.t1)
        f0, f1 = tm - back - TOL, tm + fwd + TOL
        p = pair.projections
        assert (f0 <= p[0] <= f1) or (f0 <= p[1] <= f1)
        assert (f0 <= p[2] <= f1) or (f0 <= p[3] <= f1)
        # It meets the span of the projected vertices.
        assert piece.t1 >= min(p) - TOL and piece.t0 <= max(p) + TOL
        assert bool(world.contains(m))


@settings(max_examples=examples(25))
@given(world_specs(), st.integers(0, 2**32 - 1))
def test_no_clear_stretch_between_facing_walls_is_missed(spec: WorldSpec, seed: int) -> None:
    """Brute force over every pair facing by half-planes: a clear point of a bisector's
    span whose obstacle-free run holds a projected vertex of each wall lies on a piece of
    that pair."""
    world = spec.world()
    walls = _walls_geometry(world)
    pieces = freeway_pieces(world, r0=R0, max_gap=None, facing="half-planes")
    by_pair: dict[tuple[int, int], list[FreewayPiece]] = {}
    for piece in pieces:
        by_pair.setdefault((piece.pair.e1, piece.pair.e2), []).append(piece)
    rng = np.random.default_rng(seed)
    w = world.walls
    n = len(w)
    for i in range(n):
        for j in range(i + 1, n):
            n1, n2 = w.normal[i], w.normal[j]
            sides = [np.dot(v - w.a[i], n1) for v in (w.a[j], w.b[j])]
            sides += [np.dot(v - w.a[j], n2) for v in (w.a[i], w.b[i])]
            if min(sides) < -1e-9:
                continue
            d1 = (w.b[i] - w.a[i]) / w.length[i]
            if abs(np.dot(n1, n2) + 1.0) < 1e-12:
                gap = float(np.dot(w.a[j] - w.a[i], n1))
                if gap <= 1e-9:
                    continue
                o, u, floor = w.a[i] + 0.5 * gap * n1, d1, -math.inf
            elif abs(np.dot(n1, n2)) < 1e-12:
                s = float(np.dot(w.a[j] - w.a[i], n2) / np.dot(d1, n2))
                o, u, floor = w.a[i] + s * d1, (n1 + n2) / np.linalg.norm(n1 + n2), 0.0
            else:
                continue
            proj = [float(np.dot(v - o, u)) for v in (w.a[i], w.b[i], w.a[j], w.b[j])]
            ts = rng.uniform(max(min(proj), floor), max(proj), size=6)
            pts = o + ts[:, None] * u
            clear = world.is_clear(pts, R0 + 1e-6)
            for t, q, ok in zip(ts, pts, clear, strict=True):
                if not ok:
                    continue
                back, fwd = _free_run(world, walls, q, u)
                f0, f1 = t - back - TOL, t + fwd + TOL
                if not (
                    (f0 <= proj[0] <= f1 or f0 <= proj[1] <= f1)
                    and (f0 <= proj[2] <= f1 or f0 <= proj[3] <= f1)
                ):
                    continue
                own = by_pair.get((i, j), [])
                assert any(p.t0 - TOL <= t <= p.t1 + TOL for p in own), (i, j, t)


@settings(max_examples=examples(30))
@given(world_specs())
def test_merging_keeps_every_piece_and_leaves_no_overlap(spec: WorldSpec) -> None:
    world = spec.world()
    pieces = freeway_pieces(world, r0=R0)
    spines = merge_pieces(pieces)
    assert len(spines) <= len(pieces)

    def covers(s: Spine, q: np.ndarray) -> bool:
        return bool(
            np.asarray(
                shapely.distance(LineString([(s.a.x, s.a.y), (s.b.x, s.b.y)]), ShapelyPoint(*q))
            )
            <= 1e-6
        )

    for piece in pieces:
        a, b = piece.a.as_array(), piece.b.as_array()
        assert any(
            covers(s, a) and covers(s, b) and {piece.pair.e1, piece.pair.e2} <= set(s.walls)
            for s in spines
        )
    for k, s in enumerate(spines):
        u = s.unit()
        for t in spines[k + 1 :]:
            same_dir = abs(_cross2(u, t.unit())) <= 1e-9
            rel = t.a.as_array() - s.a.as_array()
            on_line = abs(_cross2(u, rel)) <= 1e-6
            if not (same_dir and on_line):
                continue
            # Collinear spines are apart: their intervals on the line do not meet.
            lo_t, hi_t = sorted((s.param_of(t.a), s.param_of(t.b)))
            assert hi_t < -1e-6 or lo_t > s.length + 1e-6


# ---------------------------------------------------------------- the thesis's cases


def test_corridor_gives_its_mid_line() -> None:
    world = _world(rect(0.0, 0.0, 10.0, 2.0), [])
    bottom, top = _wall_of(world, 0, 0, 10, 0), _wall_of(world, 10, 2, 0, 2)
    mids = [
        s
        for s in freeway_spines(world, r0=R0)
        if abs(s.a.y - 1.0) < 1e-9 and abs(s.b.y - 1.0) < 1e-9
    ]
    assert len(mids) == 1
    s = mids[0]
    assert {bottom, top} <= set(s.walls)
    # Extended until it meets the end walls, then cut by r0 (steps b, e).
    assert min(s.a.x, s.b.x) == pytest.approx(R0, abs=1e-6)
    assert max(s.a.x, s.b.x) == pytest.approx(10.0 - R0, abs=1e-6)


@given(st.floats(0.6, 3.0), st.floats(0.0, 1.0), st.floats(-1.0, 0.7))
@settings(max_examples=examples(25))
def test_mid_line_between_two_boxes(gap: float, length: float, shift: float) -> None:
    """Two boxes facing across a gap in a hall: the mid line at gap / 2 spans the hall."""
    gap, length, shift = round(gap, 3), round(length, 3) + 1.0, round(shift, 3)
    y0 = 3.0
    world = _world(
        rect(0.0, 0.0, 12.0, 10.0),
        [rect(2.0, y0 - 1.0, 2.0 + length, y0), rect(2.0 + shift, y0 + gap, 4.0 + shift, 8.0)],
    )
    e1 = _wall_of(world, 2.0 + length, y0, 2.0, y0)
    e2 = _wall_of(world, 2.0 + shift, y0 + gap, 4.0 + shift, y0 + gap)
    own = _pieces_of(freeway_pieces(world, r0=R0), e1, e2)
    assert len(own) == 1
    p = own[0]
    assert p.a.y == pytest.approx(y0 + gap / 2) and p.b.y == pytest.approx(y0 + gap / 2)
    # The hall's side walls stop it at r0.
    assert min(p.a.x, p.b.x) == pytest.approx(R0, abs=1e-6)
    assert max(p.a.x, p.b.x) == pytest.approx(12.0 - R0, abs=1e-6)


def test_staggered_walls_face_by_half_planes_only() -> None:
    """Parallel walls with no common range face by half-planes but are never each other's
    nearest walls (between them a corner is nearer)."""
    world = _world(rect(0.0, 0.0, 12.0, 10.0), [rect(2.0, 2.0, 4.0, 3.0), rect(6.0, 4.0, 8.0, 6.0)])
    e1, e2 = _wall_of(world, 4.0, 3.0, 2.0, 3.0), _wall_of(world, 6.0, 4.0, 8.0, 4.0)
    key = (min(e1, e2), max(e1, e2))
    half = {(p.e1, p.e2) for p in facing_pairs(world, facing="half-planes")}
    near = {(p.e1, p.e2) for p in facing_pairs(world, facing="nearest")}
    assert key in half and key not in near
    assert len(_pieces_of(freeway_pieces(world, r0=R0, facing="half-planes"), e1, e2)) == 1
    assert _pieces_of(freeway_pieces(world, r0=R0), e1, e2) == []


def _feet_interval(world: World, pair: FacingPair) -> tuple[float, float]:
    """Positions on the bisector whose feet fall inside both walls (free ray only)."""
    w = world.walls
    o, u = np.array([pair.origin.x, pair.origin.y]), _unit(pair)
    lo, hi = (-math.inf if pair.parallel else 0.0), math.inf
    for e in (pair.e1, pair.e2):
        d = (w.b[e] - w.a[e]) / w.length[e]
        c0, c1 = float(np.dot(o - w.a[e], d)), float(np.dot(u, d))
        ts = sorted(((0.0 - c0) / c1, (float(w.length[e]) - c0) / c1))
        lo, hi = max(lo, ts[0]), min(hi, ts[1])
    return lo, hi


@settings(max_examples=examples(20))
@given(world_specs())
def test_nearest_pairs_against_dense_sampling(spec: WorldSpec) -> None:
    """A pair is kept by "nearest" exactly when some point of its bisector has both walls
    as nearest walls; checked by sampling at spacing delta (distances are 1-Lipschitz)."""
    world = spec.world()
    half = facing_pairs(world, max_gap=None, facing="half-planes")
    near = {(p.e1, p.e2) for p in facing_pairs(world, max_gap=None, facing="nearest")}
    assert near <= {(p.e1, p.e2) for p in half}
    delta = 0.002
    w = world.walls
    for pair in half:
        lo, hi = _feet_interval(world, pair)
        kept = (pair.e1, pair.e2) in near
        if hi < lo - 1e-9:
            assert not kept
            continue
        n = max(2, math.ceil((hi - lo) / delta) + 1)
        ts = np.linspace(lo, max(lo, hi), n)
        pts = _point_on(pair, 0.0)[None, :] + ts[:, None] * _unit(pair)[None, :]
        own = point_segment_distance(pts, w.a[pair.e1], w.b[pair.e1])
        f = own - world.distance(pts)
        if kept:
            assert float(f.min()) <= delta + 1e-9
        # The world's distance is the minimum over all walls, the pair's own included.
        assert float(f.min()) >= -1e-9
        if float(f.min()) <= 1e-10:
            # A sampled point has both walls nearest (ties with a third wall included).
            assert kept, (pair.e1, pair.e2)
    nearest_pieces = freeway_pieces(world, r0=R0, max_gap=None)
    half_pieces = freeway_pieces(world, r0=R0, max_gap=None, facing="half-planes")

    def key(p: FreewayPiece) -> tuple[int, int, float, float]:
        return (p.pair.e1, p.pair.e2, round(p.t0, 9), round(p.t1, 9))

    expected = sorted(key(p) for p in half_pieces if (p.pair.e1, p.pair.e2) in near)
    assert sorted(key(p) for p in nearest_pieces) == expected


def test_l_corner_gives_a_45_degree_bisector() -> None:
    # L-shaped hall: the concave corner at the origin and the inner corner at (4, 4).
    world = _world([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]], [])
    floor, left = _wall_of(world, 0, 0, 10, 0), _wall_of(world, 0, 10, 0, 0)
    own = _pieces_of(freeway_pieces(world, r0=R0), floor, left)
    assert len(own) == 1
    p = own[0]
    assert not p.pair.parallel
    assert math.degrees(p.pair.heading) == pytest.approx(45.0)
    assert (p.pair.origin.x, p.pair.origin.y) == pytest.approx((0.0, 0.0))
    # Starts where it is r0 from both walls, ends r0 short of the reflex corner (4, 4).
    assert (p.a.x, p.a.y) == pytest.approx((R0, R0), abs=1e-6)
    end = 4.0 - R0 / math.sqrt(2.0)
    assert (p.b.x, p.b.y) == pytest.approx((end, end), abs=1e-6)
    spine = [s for s in freeway_spines(world, r0=R0) if {floor, left} <= set(s.walls)]
    assert len(spine) == 1 and _heading_class(spine[0]) == pytest.approx(45.0)


def test_perpendicular_walls_apart_meet_at_their_lines_crossing() -> None:
    """A box's side face and a floor ending below it, 1 m apart: the 45 deg ray starts at
    the crossing X of their lines, on the free side of both."""
    boundary = [[0.0, 0.0], [5.0, 0.0], [5.0, -2.0], [10.0, -2.0], [10.0, 10.0], [0.0, 10.0]]
    world = _world(boundary, [rect(5.0, 1.0, 7.0, 3.0)])
    floor, side = _wall_of(world, 0, 0, 5, 0), _wall_of(world, 5, 1, 5, 3)
    own = _pieces_of(freeway_pieces(world, r0=R0), floor, side)
    assert len(own) == 1
    p = own[0]
    assert (p.pair.origin.x, p.pair.origin.y) == pytest.approx((5.0, 0.0))
    assert math.degrees(p.pair.heading) == pytest.approx(135.0)
    # From r0 off the floor's end (5, 0) up-left until r0 before the left wall.
    assert (p.a.x, p.a.y) == pytest.approx((5.0 - R0, R0), abs=1e-6)
    assert (p.b.x, p.b.y) == pytest.approx((R0, 5.0 - R0), abs=1e-6)
    # The floor running on past X would not face the box: no bisector then.
    long_floor = _world(rect(0.0, 0.0, 10.0, 10.0), [rect(5.0, 1.0, 7.0, 3.0)])
    f2, s2 = _wall_of(long_floor, 0, 0, 10, 0), _wall_of(long_floor, 5, 1, 5, 3)
    assert _pieces_of(freeway_pieces(long_floor, r0=R0), f2, s2) == []


def test_convex_corner_faces_nothing() -> None:
    world = _world(rect(0.0, 0.0, 10.0, 10.0), [rect(4.0, 4.0, 6.0, 6.0)])
    top, right = _wall_of(world, 6, 6, 4, 6), _wall_of(world, 6, 4, 6, 6)
    assert _pieces_of(freeway_pieces(world, r0=R0), top, right) == []


def test_interval_without_vertices_of_both_walls_is_dropped() -> None:
    """Floor and a box's underside: the mid line y = 1.5 is split by a post at x in [4, 5];
    only the run left of the post holds a vertex of the box's underside (step d)."""
    world = _world(rect(0.0, 0.0, 10.0, 4.0), [rect(1.0, 3.0, 3.0, 3.5), rect(4.0, 1.0, 5.0, 2.0)])
    floor, under = _wall_of(world, 0, 0, 10, 0), _wall_of(world, 1, 3, 3, 3)
    own = _pieces_of(freeway_pieces(world, r0=R0), floor, under)
    assert len(own) == 1
    p = own[0]
    assert max(p.a.x, p.b.x) <= 4.0 - R0 + 1e-6
    # The dropped run is clear: only step (d) removes it.
    assert world.segment_clearance([5.5, 1.5], [9.5, 1.5]) >= R0


def test_far_parts_past_a_narrow_gap_are_dropped() -> None:
    """Jambs of a door 0.4 m wide (< 2 r0): no spine of theirs, not even the clear parts of
    their mid line in the rooms on either side."""
    world = _world(
        rect(0.0, 0.0, 10.0, 10.0), [rect(0.0, 4.9, 4.8, 5.1), rect(5.2, 4.9, 10.0, 5.1)]
    )
    jamb_l = _wall_of(world, 4.8, 4.9, 4.8, 5.1)
    jamb_r = _wall_of(world, 5.2, 5.1, 5.2, 4.9)
    assert _pieces_of(freeway_pieces(world, r0=R0), jamb_l, jamb_r) == []
    # A 0.6 m door (> 2 r0) has one, through the door and across both rooms.
    wide = _world(rect(0.0, 0.0, 10.0, 10.0), [rect(0.0, 4.9, 4.7, 5.1), rect(5.3, 4.9, 10.0, 5.1)])
    jl, jr = _wall_of(wide, 4.7, 4.9, 4.7, 5.1), _wall_of(wide, 5.3, 5.1, 5.3, 4.9)
    own = _pieces_of(freeway_pieces(wide, r0=R0), jl, jr)
    assert len(own) == 1
    assert sorted((own[0].a.y, own[0].b.y)) == pytest.approx([R0, 10.0 - R0], abs=1e-6)


@given(st.floats(0.01, 2.0 * R0 - 1e-3), st.floats(0.5, 3.0), st.floats(-2.0, 2.0))
@settings(max_examples=examples(40))
def test_facing_walls_closer_than_two_r0_give_none(gap: float, length: float, shift: float) -> None:
    gap, length, shift = round(gap, 4), round(length, 3), round(shift, 3)
    if gap >= 2.0 * R0:
        return
    x0 = 4.0
    world = _world(
        rect(0.0, 0.0, 12.0, 10.0),
        [rect(x0, 2.0, x0 + length, 4.0), rect(x0 + shift, 4.0 + gap, x0 + shift + 2.0, 6.0)],
    )
    e1 = _wall_of(world, x0 + length, 4.0, x0, 4.0)
    e2 = _wall_of(world, x0 + shift, 4.0 + gap, x0 + shift + 2.0, 4.0 + gap)
    overlap = min(x0 + length, x0 + shift + 2.0) - max(x0, x0 + shift)
    own = _pieces_of(freeway_pieces(world, r0=R0), e1, e2)
    if overlap >= 0.0:
        # Their distance is the gap: no spine at all.
        assert own == []
    for p in own:
        # Staggered walls further apart than 2 r0 may have one, in the stretch between them.
        assert world.segment_clearance(p.a.as_array(), p.b.as_array()) >= R0


def test_facing_walls_just_wider_than_two_r0_give_one() -> None:
    gap = 2.0 * R0 + 0.02
    world = _world(
        rect(0.0, 0.0, 12.0, 10.0), [rect(4.0, 2.0, 8.0, 4.0), rect(4.0, 4.0 + gap, 8.0, 6.0)]
    )
    e1 = _wall_of(world, 8.0, 4.0, 4.0, 4.0)
    e2 = _wall_of(world, 4.0, 4.0 + gap, 8.0, 4.0 + gap)
    own = _pieces_of(freeway_pieces(world, r0=R0), e1, e2)
    assert len(own) == 1
    assert sorted((own[0].a.x, own[0].b.x)) == pytest.approx([R0, 12.0 - R0], abs=1e-6)


# ---------------------------------------------------------------- offices and arguments


@pytest.mark.parametrize("n_rooms", [2, 6])
def test_synthetic_office_spines(n_rooms: int) -> None:
    world = World(synthetic_office(n_rooms, seed=n_rooms))
    spines = freeway_spines(world, r0=R0)
    assert spines
    a = np.array([s.a.as_array() for s in spines])
    b = np.array([s.b.as_array() for s in spines])
    for s in spines:
        assert world.segment_clearance(s.a.as_array(), s.b.as_array()) >= R0
    assert bool(np.all(world.contains(np.concatenate([a, b]))))
    classes = {round(_heading_class(s), 6) % 180.0 for s in spines}
    assert classes <= {0.0, 45.0, 90.0, 135.0}
    # Every room's door: a vertical spine passes through it (mid line of the jambs).
    assert 90.0 in classes and 45.0 in classes and 135.0 in classes


def test_cap_on_facing_distance() -> None:
    """Walls 6 m apart give a mid line without a cap and none with a 5 m cap."""
    world = _world(rect(0.0, 0.0, 20.0, 6.0), [])
    bottom, top = _wall_of(world, 0, 0, 20, 0), _wall_of(world, 20, 6, 0, 6)
    assert len(_pieces_of(freeway_pieces(world, r0=R0), bottom, top)) == 1
    assert _pieces_of(freeway_pieces(world, r0=R0, max_gap=5.0), bottom, top) == []


def test_a_wide_hall_keeps_its_mid_line() -> None:
    """An empty 30 x 12 m room: the thesis's freeway net is its 4 corner diagonals and the
    mid-line between the long walls (the straight Voronoi edges); no default cap drops it."""
    assert DEFAULT_MAX_GAP is None
    world = _world(rect(0.0, 0.0, 30.0, 12.0), [])
    spines = freeway_spines(world, r0=R0)
    classes = sorted(round(_heading_class(s), 6) % 180.0 for s in spines)
    assert classes == [0.0, 45.0, 45.0, 135.0, 135.0]
    (mid,) = [s for s in spines if round(_heading_class(s), 6) % 180.0 == 0.0]
    assert mid.a.y == pytest.approx(6.0) and mid.b.y == pytest.approx(6.0)
    # Extended to the short walls (step b), r0 clear of them (step e).
    assert sorted([mid.a.x, mid.b.x]) == pytest.approx([R0, 30.0 - R0])


@settings(max_examples=examples(20))
@given(world_specs())
def test_ray_candidates_find_a_subset_of_all_pairs(spec: WorldSpec) -> None:
    world = spec.world()
    for facing in ("nearest", "half-planes"):
        every = {(p.e1, p.e2) for p in facing_pairs(world, facing=facing, candidates="all")}
        rays = {(p.e1, p.e2) for p in facing_pairs(world, facing=facing, candidates="rays")}
        auto = {(p.e1, p.e2) for p in facing_pairs(world, facing=facing)}
        assert rays <= every
        # Small maps are searched completely.
        assert auto == every


@pytest.mark.parametrize("n_rooms", [3, 8])
def test_ray_candidates_match_on_offices(n_rooms: int) -> None:
    """Offices have no stretch of empty discs narrower than the ray spacing."""
    world = World(synthetic_office(n_rooms, seed=11))
    rays = freeway_spines(world, r0=R0, candidates="rays")
    every = freeway_spines(world, r0=R0, candidates="all")
    assert [(s.a, s.b, s.walls) for s in rays] == [(s.a, s.b, s.walls) for s in every]


def test_spine_net_of_freeway_spines_has_45_and_135_degree_turns() -> None:
    spines_mod = pytest.importorskip("planner.roadmaps")
    world = World(synthetic_office(4, seed=3))
    spines = freeway_spines(world, r0=R0)
    net = spines_mod.build_spine_net(world, spines, method="freeway", r0=R0)
    assert net.method == "freeway" and net.junctions
    angles = {round(math.degrees(abs(t.alpha)), 6) for t in net.turns}
    assert {45.0, 90.0, 135.0} <= angles
    assert all(0.0 < abs(t.alpha) < math.pi for t in net.turns)


@pytest.mark.parametrize("r0", [0.0, -1.0, math.nan, math.inf])
def test_bad_r0_is_rejected(r0: float) -> None:
    world = _world(rect(0.0, 0.0, 4.0, 4.0), [])
    with pytest.raises(ValueError, match="r0"):
        freeway_spines(world, r0=r0)


@pytest.mark.parametrize("gap", [0.0, -2.0, math.nan])
def test_bad_max_gap_is_rejected(gap: float) -> None:
    world = _world(rect(0.0, 0.0, 4.0, 4.0), [])
    with pytest.raises(ValueError, match="max_gap"):
        freeway_spines(world, r0=R0, max_gap=gap)


def test_bad_modes_are_rejected() -> None:
    world = _world(rect(0.0, 0.0, 4.0, 4.0), [])
    with pytest.raises(ValueError, match="facing"):
        freeway_spines(world, r0=R0, facing="everything")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="candidates"):
        freeway_spines(world, r0=R0, candidates="some")  # type: ignore[arg-type]
