"""The kinematically constrained visibility net (III.B, V.B): geometry, net, smoothing."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import RobotConfig
from planner.curves import CubicSpiral, beta, beta_of_radius, br1, br2, validate
from planner.geometry import Pose
from planner.limits import Limits
from planner.query import NoPathError, QueryPlanner
from planner.roadmaps import (
    DirectedSpine,
    SmoothNet,
    Spine,
    SpineKind,
    VisibilityNet,
    build_smooth_net,
    load_net,
    save_net,
    smooth_visibility,
    visibility_geometry,
    visibility_graph,
    visibility_net,
)
from planner.roadmaps.visibility import _Clearance
from planner.roadmaps.visibility_smoothing import _region_pairs
from planner.world import MapWarning, World, map_from_polygons, synthetic_office
from tests.budget import examples
from tests.planner.conftest import WorldSpec, rect, world_specs
from tests.planner.roadmaps.test_smoothnet import random_walk, walk_path_ends
from tools.bench.queries import random_queries

CONFIG = RobotConfig()
LIMITS = CONFIG.limits()


def _world(boundary: list[list[float]], obstacles: list[list[list[float]]]) -> World:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return World(map_from_polygons(boundary, obstacles, name="test"))


def _office(n: int, seed: int) -> World:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return World(synthetic_office(n, seed=seed))


def _turn_path_ok(net: SmoothNet, world: World, turn: int) -> bool:
    """Drive a whole incoming edge, the turn and the whole outgoing edge; validate it."""
    sn = net.spine_net
    out_len = sn.spines[sn.turns[turn].outgoing.spine].length
    path = net.route_path([turn], 0.0, out_len)
    return validate(path, world, LIMITS) == []


@pytest.fixture(scope="module")
def office3() -> tuple[World, VisibilityNet, SmoothNet]:
    world = _office(3, 0)
    vnet = visibility_graph(world, LIMITS)
    return world, vnet, visibility_net(world, CONFIG)


# ------------------------------------------------------------------ V.B.3 geometry


def test_beta_and_r_beta_follow_4_17_and_5_1() -> None:
    g = visibility_geometry(LIMITS)
    assert g.r_min == pytest.approx(max(1.5 / LIMITS.kappa_max, LIMITS.r0))
    assert g.beta == pytest.approx(beta(LIMITS.kappa_max, LIMITS.kappa_dot_max), abs=1e-9)
    assert g.r_beta == pytest.approx(g.r_min / math.cos(0.5 * g.beta))
    # the beta spiral on the r_min circle is exactly at the kappa_dot_max bound
    sp = CubicSpiral.from_radius(g.r_min, g.beta)
    assert sp.kappa_dot_peak == pytest.approx(LIMITS.kappa_dot_max, rel=1e-9)
    # a large r0 makes r0 the r_min of V.B.3, and beta is that circle's
    big = visibility_geometry(Limits(1.0, 2.0, 8.0))
    assert big.r_min == 1.0
    assert CubicSpiral.from_radius(1.0, big.beta).kappa_dot_peak == pytest.approx(8.0)
    assert beta_of_radius(1.0, 8.0) < g.beta


@settings(max_examples=examples(40))
@given(
    st.floats(0.5, 4.0), st.floats(2.0, 50.0), st.floats(0.01, 0.3), st.floats(0.02, 0.98)
)
def test_beta_chord_spirals_stay_out_of_the_r_min_circle(
    kappa_max: float, kappa_dot_max: float, r0: float, frac: float
) -> None:
    """Figure 5.4: below beta the d_beta spiral meets both limits and keeps out of r_min."""
    try:
        g = visibility_geometry(Limits(r0, kappa_max, kappa_dot_max))
    except ValueError:
        return  # beta >= 180 deg: no r_beta circle for these limits
    if g.beta > math.radians(109.0):
        return  # 4.12's monotonicity argument holds below 109 deg only
    alpha = frac * g.beta
    # r_beta circle at the origin, contact (0, -r_beta) heading +x, left turn
    tan_half = math.tan(0.5 * alpha)
    t_x = g.r_beta * tan_half
    big_r = 0.5 * g.d_beta / math.sin(0.5 * alpha)
    start = Pose(t_x - big_r * tan_half, -g.r_beta, 0.0)
    sp = CubicSpiral.from_size(g.d_beta, alpha)
    assert sp.radius == pytest.approx(big_r)
    assert sp.meets(kappa_max, kappa_dot_max)
    pts = sp.poses(start, np.linspace(0.0, sp.length, 201))
    assert float(np.min(np.hypot(pts[:, 0], pts[:, 1]))) >= g.r_min * (1.0 - 1e-9)
    # it starts before the contact by the extension and ends symmetric to it
    assert -start.x == pytest.approx(float(g.extension(alpha)))  # the contact is at x = 0
    assert float(g.extension(alpha)) <= 0.5 * g.d_beta


@settings(max_examples=examples(40))
@given(world_specs(), st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(-math.pi, math.pi),
       st.floats(0.01, 3.1), st.floats(0.3, 3.0), st.booleans())
def test_vectorised_regions_agree_with_the_regions_module(
    spec: WorldSpec, fx: float, fy: float, theta: float, alpha: float, r: float, left: bool
) -> None:
    world = spec.world()
    (x0, y0), (x1, y1) = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    start = Pose(x0 + fx * (x1 - x0), y0 + fy * (y1 - y0), theta)
    signed = alpha if left else -alpha
    sp = CubicSpiral.from_radius(r, signed)
    clear = _Clearance(world, 0.25)
    args = (np.array([[start.x, start.y]]), np.array([theta]), np.array([signed]),
            np.array([r]))
    for cap, region in ((False, br1(sp, start)), (True, br2(sp, start))):
        got = bool(_region_pairs(*args, clear, cap=cap).clear(1)[0])
        assert got == region.is_clear(world.walls.a, world.walls.b, 0.25)


# ------------------------------------------------------------------ the net


def _check_net(world: World, vnet: VisibilityNet, net: SmoothNet, rng: np.random.Generator,
               n_turns: int, n_walks: int) -> None:
    sn = net.spine_net
    g = vnet.geometry
    for s in sn.spines:
        assert s.kind is SpineKind.TANGENT
        a, b = np.array([s.a.x, s.a.y]), np.array([s.b.x, s.b.y])
        # tangent edges keep r0 (exactly; the world's clearance is sampled, hence the slack)
        assert world.segment_is_clear(a, b, LIMITS.r0 * (1.0 - 1e-6))
    for e in vnet.edges:
        s = sn.spines[e.spine]
        for circle, p in ((e.circle_a, s.a), (e.circle_b, s.b)):
            c = vnet.circles[circle].centre
            assert math.hypot(p.x - c.x, p.y - c.y) == pytest.approx(g.r_beta, abs=1e-9)
    if net.n_vertices == 0:
        return
    for k in rng.choice(net.n_vertices, size=min(n_turns, net.n_vertices), replace=False):
        v = net.vertices[int(k)]
        turn = sn.turns[v.turn]
        in_len = sn.spines[turn.incoming.spine].length
        if abs(turn.alpha) >= g.beta:
            # the spiral circumscribes the r_beta circle at the two contacts
            assert v.radius == pytest.approx(g.r_beta)
            assert v.exit_t == pytest.approx(in_len) and v.entry_t == pytest.approx(0.0)
        else:
            # the beta-chord spiral: chord d_beta, starting before the contact
            assert v.method in ("br1", "br2")
            assert v.spirals[0].d == pytest.approx(g.d_beta)
            assert v.exit_t < in_len and v.entry_t > 0.0
        assert _turn_path_ok(net, world, v.turn)
    for _ in range(n_walks):
        walk = random_walk(net, rng, 5)
        start_t, end_t = walk_path_ends(net, walk, rng)
        assert validate(net.route_path(walk, start_t, end_t), world, LIMITS) == []


@settings(max_examples=examples(15))
@given(world_specs(max_obstacles=4), st.integers(0, 2**32 - 1))
def test_generated_worlds_give_valid_visibility_nets(spec: WorldSpec, seed: int) -> None:
    world = spec.world()
    vnet = visibility_graph(world, LIMITS)
    smoothed, removed = smooth_visibility(vnet, world, LIMITS)
    net = SmoothNet.assemble(vnet.spine_net, smoothed, removed)
    assert len(smoothed) + len(removed) == len(vnet.spine_net.turns)
    _check_net(world, vnet, net, np.random.default_rng(seed), n_turns=6, n_walks=3)


def test_synthetic_office_net_turns_and_walks_validate(
    office3: tuple[World, VisibilityNet, SmoothNet]
) -> None:
    world, vnet, net = office3
    st_ = net.stats()
    assert st_.turns == len(vnet.spine_net.turns) > 0
    assert st_.turns_smoothed > 0
    # every removal says why, with one of the V.B.4 reasons
    assert set(st_.turns_removed) <= {
        "beta_chord_too_long", "limits", "subspiral_below_beta", "bounding_regions_collide"
    }
    _check_net(world, vnet, net, np.random.default_rng(7), n_turns=25, n_walks=10)
    methods = {v.method for v in net.vertices}
    assert {"br1", "br2"} <= methods


def test_net_file_round_trip(
    tmp_path: Path, office3: tuple[World, VisibilityNet, SmoothNet]
) -> None:
    world, _, net = office3
    path = tmp_path / "vis.net"
    save_net(net, path)
    back = load_net(path, world.map_data, CONFIG)
    assert back.method == "visibility"
    assert back.stats() == net.stats()
    assert back.n_edges == net.n_edges


def test_build_smooth_net_dispatches_to_the_visibility_net(
    office3: tuple[World, VisibilityNet, SmoothNet]
) -> None:
    world, _, net = office3
    again = build_smooth_net(world, CONFIG, "visibility")
    assert again.method == "visibility"
    assert again.stats() == net.stats()
    with pytest.raises(ValueError, match="'visibility'"):
        build_smooth_net(world, CONFIG, "voronoi")


# ------------------------------------------------------------------ figure 5.1(a)


def test_a_corner_is_passed_straight_when_r0_allows_it() -> None:
    """Visibility is checked against C (walls grown by r0), not against the r_beta circles.

    Three boxes in a row, the middle one 0.2 m taller: the common tangent of the outer
    boxes' top circles passes 0.37 m above the middle box (more than r0) but cuts through
    the middle box's r_beta circles. It is an edge of the net, so the robot drives past the
    middle box straight instead of turning round it.
    """
    boundary = rect(0.0, 0.0, 14.0, 8.0)
    world = _world(boundary, [rect(2, 1, 4, 3), rect(6, 1, 8, 3.2), rect(10, 1, 12, 3)])
    vnet = visibility_graph(world, LIMITS)
    g = vnet.geometry
    corners = {(c.corner.x, c.corner.y): c for c in vnet.circles if c.replaces < 0}
    left, right = corners[(4.0, 3.0)], corners[(10.0, 3.0)]
    middle = [corners[(6.0, 3.2)], corners[(8.0, 3.2)]]
    found = []
    for e in vnet.edges:
        if {e.circle_a, e.circle_b} == {left.index, right.index}:
            s = vnet.spine_net.spines[e.spine]
            if min(s.a.y, s.b.y) > 3.2:  # the outer tangent over the tops
                found.append(s)
    assert len(found) == 1
    s = found[0]
    a, b = np.array([s.a.x, s.a.y]), np.array([s.b.x, s.b.y])
    assert world.segment_is_clear(a, b, LIMITS.r0)
    for m in middle:
        # the edge cuts the middle circle: in C' it would be blocked
        assert abs(s.a.y - m.centre.y) < g.r_beta
    net = visibility_net(world, CONFIG)
    path = net.route_path([], 0.0, s.length, spine=DirectedSpine(s.index, True))
    assert validate(path, world, LIMITS) == []


# ------------------------------------------------------------------ figures 5.5 / 5.6


def test_colliding_beta_chords_get_an_extra_circle(
    office3: tuple[World, VisibilityNet, SmoothNet]
) -> None:
    world, vnet, net = office3
    g = vnet.geometry
    sn = vnet.spine_net
    extras = [c for c in vnet.circles if c.replaces >= 0]
    assert extras, "the office has no pair of close turns below beta"

    def ext(turn: int) -> float:
        return float(g.extension(sn.turns[turn].alpha))

    resolved = 0
    for c in extras:
        road = vnet.edges[c.road]
        s_road = sn.spines[c.road]
        assert road.circle_b == c.index and road.extra == c.index
        # the original edge from the same contact to the replaced circle, on the same line
        orig = [
            (e, fwd) for e in vnet.edges if e.extra < 0
            for fwd in (True, False)
            if (e.circle_a, e.circle_b)[0 if fwd else 1] == road.circle_a
            and (e.circle_a, e.circle_b)[1 if fwd else 0] == c.replaces
            and _same_start(sn.spines[e.spine], fwd, s_road)
        ]
        assert len(orig) == 1
        e, fwd = orig[0]
        ds = DirectedSpine(e.spine, fwd)
        enter = [t.index for t in sn.turns if t.outgoing == ds and abs(t.alpha) < g.beta]
        leave = [t.index for t in sn.turns if t.incoming == ds and abs(t.alpha) < g.beta]
        # the two beta-chords of the original edge overlap (figure 5.5)
        assert max(map(ext, enter)) + max(map(ext, leave)) > sn.spines[e.spine].length
        # on the road every turn below beta at A is followed by room for one at B'
        road_ds = DirectedSpine(c.road, True)
        t1s = [t.index for t in sn.turns if t.outgoing == road_ds]
        t2s = [t.index for t in sn.turns if t.incoming == road_ds]
        assert t1s  # the turns at A onto the road
        for t1 in t1s:
            for t2 in t2s:
                assert ext(t1) + ext(t2) <= s_road.length
        for t1 in t1s:
            v1 = net.smoothed(t1)
            if v1 is None or abs(sn.turns[t1].alpha) >= g.beta:
                continue
            for t2 in net.turn_successors(t1):
                if abs(sn.turns[t2].alpha) < g.beta:
                    start_t, end_t = walk_path_ends(net, [t1, t2], np.random.default_rng(0))
                    path = net.route_path([t1, t2], start_t, end_t)
                    assert validate(path, world, LIMITS) == []
                    resolved += 1
    # at least one pair of close turns below beta is now a walk of the net (figure 5.6)
    assert resolved > 0


def _same_start(spine: Spine, forward: bool, road: Spine) -> bool:
    p = spine.a if forward else spine.b
    q = spine.b if forward else spine.a
    u = (q.x - p.x, q.y - p.y)
    w = (road.b.x - road.a.x, road.b.y - road.a.y)
    cross = u[0] * w[1] - u[1] * w[0]
    return (math.hypot(p.x - road.a.x, p.y - road.a.y) < 1e-9
            and abs(cross) < 1e-9 * math.hypot(*u) * math.hypot(*w)
            and u[0] * w[0] + u[1] * w[1] > 0.0)


# ------------------------------------------------------------------ VI.A, first note


def test_end_portions_on_the_visibility_net_are_measured() -> None:
    """The same random queries on the sensor spine net and on the visibility net.

    VI.A's first note: end portions made for spines are "less satisfactory" on the
    visibility net, whose straight edges are tangents between corner circles rather than
    lines along the walls. Measured on two rooms joined by a door: success rate, median
    length and median length of the end portions (S -> S0 and G0 -> G), printed. Asserted,
    being robust: every path found is valid, and the visibility net offers more merge
    candidates per query (many short tangents instead of a few long spines), which is
    what makes its end portions costly to search.
    """
    world = _world(rect(0, 0, 12, 6), [rect(5.9, 0, 6.1, 2.4), rect(5.9, 3.6, 6.1, 6),
                                       rect(2, 2.5, 3, 3.5)])
    queries = random_queries(world, 4, 3, clearance=0.75)
    rows = {}
    for method in ("sensor", "visibility"):
        qp = QueryPlanner(world, build_smooth_net(world, CONFIG, method), CONFIG)
        ok, lengths, ends, merges = 0, [], [], []
        for q in queries:
            try:
                res = qp.query(q.start, q.goal)
            except NoPathError:
                continue
            ok += 1
            assert validate(res.path, world, LIMITS) == []
            lengths.append(res.path.length)
            ends.append(sum(p.length for p in res.path.pieces if not p.smooth))
            merges.append(res.merges)
        rows[method] = (ok, merges)
        print(f"{method}: {ok}/{len(queries)} queries, median length "
              f"{np.median(lengths) if lengths else math.nan:.2f} m, median end portions "
              f"{np.median(ends) if ends else math.nan:.2f} m, merge candidates {merges}")
    assert rows["sensor"][0] > 0 and rows["visibility"][0] > 0
    assert np.median(rows["visibility"][1]) > np.median(rows["sensor"][1])
