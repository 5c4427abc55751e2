"""The minimum-gate nominal configuration net (thesis III.C, V.C): gates, edges, critique."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path as FsPath

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from planner.config import load_config
from planner.curves import (
    CubicSpiral,
    Path,
    Piece,
    SpiralSegment,
    chain_starts,
    split_parallel,
    validate,
)
from planner.geometry import Pose, wrap_angle
from planner.limits import Limits
from planner.query import QueryPlanner
from planner.roadmaps import (
    ArcKind,
    GateKind,
    NominalGraph,
    NominalRemoval,
    SmoothNet,
    build_nominal_spine_net,
    build_smooth_net,
    edge_spirals,
    load_net,
    nominal_configurations,
    nominal_graph,
    nominal_net,
    save_net,
    split_general,
)
from planner.roadmaps.nominal import GATE_ONLY_REACH
from planner.world import World
from tests.budget import examples
from tests.planner.conftest import WorldSpec, world_specs

CFG = load_config(None)
LIMITS = CFG.limits()  # r0 0.25 m, kappa_max 2 1/m, kappa_dot_max 8 1/m^2


def l_bend(width: float, legs: tuple[float, float] = (3.0, 4.0)) -> World:
    """A corridor of one width running along x, bending 90 deg left into one along y; the
    legs reach ``legs[0]`` left of the bend's inner corner and ``legs[1]`` above it [m]."""
    w = width
    lx, ly = legs
    ring = [[-lx, 0.0], [w, 0.0], [w, ly], [0.0, ly], [0.0, w], [-lx, w]]
    return World.from_polygons(ring, name="bend")


def corridor() -> World:
    return World.from_polygons([[0.0, 0.0], [6.0, 0.0], [6.0, 1.2], [0.0, 1.2]], name="corridor")


def two_corners() -> World:
    """A room with two squares whose nearest features are the corners (2, 2) and (2.8, 2.6)."""
    return World.from_polygons(
        [[0, 0], [6, 0], [6, 5], [0, 5]],
        [[[1, 1], [2, 1], [2, 2], [1, 2]], [[2.8, 2.6], [3.8, 2.6], [3.8, 3.6], [2.8, 3.6]]],
        name="two corners",
    )


def opposite_corners() -> World:
    """A corridor that steps up at x = 0: corner (0, 0.3) below, corner (0, 1.0) above."""
    return World.from_polygons(
        [[-3.0, 0.0], [0.0, 0.0], [0.0, 0.3], [3.0, 0.3], [3.0, 1.3], [0.0, 1.3], [0.0, 1.0],
         [-3.0, 1.0]],
        name="opposite corners",
    )


def narrow_t() -> World:
    """A crossbar 1 m high under a stem 2 m wide: the stem's spine ends on the crossbar.

    (Its Voronoi vertex (0, 1) is 1 m from the floor and from both corners (+-1, 1).)
    """
    return World.from_polygons(
        [[-4, 0], [4, 0], [4, 1], [1, 1], [1, 5], [-1, 5], [-1, 1], [-4, 1]], name="T",
    )


@lru_cache(maxsize=8)
def graph_of(name: str) -> NominalGraph:
    return nominal_graph(WORLDS[name](), LIMITS)


WORLDS = {
    "corridor": corridor,
    "two_corners": two_corners,
    "opposite_corners": opposite_corners,
    "narrow_t": narrow_t,
}


def gate_at(graph: NominalGraph, x: float, y: float) -> int:
    d = [math.hypot(g.point.x - x, g.point.y - y) for g in graph.gates]
    k = int(np.argmin(d))
    assert d[k] < 1e-6, f"no gate at ({x}, {y}); nearest {graph.gates[k].point}"
    return k


def same_line(a: float, b: float) -> bool:
    """Whether two orientations agree modulo pi."""
    return abs(math.sin(a - b)) < 1e-9


# ---------------------------------------------------------------------- gates


def test_straight_corridor_has_its_spine_ends_as_gates() -> None:
    g = graph_of("corridor")
    assert [a.kind for a in g.voronoi.arcs] == [ArcKind.SPINE]
    assert len(g.gates) == 2
    for x in (0.6, 5.4):
        gate = g.gates[gate_at(g, x, 0.6)]
        assert gate.kind is GateKind.SPINE_END
        assert gate.clearance == pytest.approx(0.6)
        assert same_line(gate.theta, 0.0)
    configs = nominal_configurations(corridor(), LIMITS)
    assert len(configs) == 4
    # the two configurations of a gate are opposite
    for c0, c1 in zip(configs[::2], configs[1::2], strict=True):
        assert abs(wrap_angle(c1.pose.theta - c0.pose.theta)) == pytest.approx(math.pi)
    # one connection, two directed edges, each along the spine, each other's reverse
    assert len(g.links) == 2
    a, b = g.links
    assert a.reversed() == b and a.via_spine and not a.pseudo


def test_skew_between_two_corners_has_its_minimum_at_their_midpoint() -> None:
    g = graph_of("two_corners")
    gate = g.gates[gate_at(g, 2.4, 2.3)]
    assert gate.kind is GateKind.SKEW_MINIMUM
    assert gate.clearance == pytest.approx(0.5)
    # oriented along the bisector: perpendicular to the corners' chord (0.8, 0.6)
    assert math.cos(gate.theta) * 0.8 + math.sin(gate.theta) * 0.6 == pytest.approx(0.0, abs=1e-9)
    # it is a strict minimum of the clearance on the skew: both arcs rise away from it
    arcs = [a for a in g.voronoi.arcs if gate.node in (a.start, a.end)]
    assert len(arcs) == 2 and all(a.kind is ArcKind.SKEW for a in arcs)
    assert all(a.clearance_at(a.other(gate.node)) > gate.clearance + 1e-3 for a in arcs)
    assert sum(x.kind is GateKind.SKEW_MINIMUM for x in g.gates) == 1


def test_twisted_pair_at_two_opposite_corners() -> None:
    g = graph_of("opposite_corners")
    gate = g.gates[gate_at(g, 0.0, 0.65)]
    assert gate.kind is GateKind.TWISTED_PAIR
    assert gate.clearance == pytest.approx(0.35)
    assert same_line(gate.theta, 0.0)
    arcs = [a for a in g.voronoi.arcs if gate.node in (a.start, a.end)]
    assert len(arcs) == 2 and all(a.kind is ArcKind.PARABOLA for a in arcs)
    # clearance falls along c1 into the gate and rises along c2: higher at both far ends
    assert all(a.clearance_at(a.other(gate.node)) > gate.clearance + 0.1 for a in arcs)
    # its corners are on opposite sides of the corridor's centre line
    foci = sorted(a.focus.y for a in arcs if a.focus is not None)
    assert foci == pytest.approx([0.3, 1.0])


def test_gates_below_r0_are_dropped() -> None:
    tight = Limits(0.4, LIMITS.kappa_max, LIMITS.kappa_dot_max)
    g = nominal_graph(opposite_corners(), tight)
    assert [d.reason for d in g.dropped] == ["clearance_below_r0"]
    assert g.dropped[0].kind is GateKind.TWISTED_PAIR
    assert all(x.clearance >= 0.4 for x in g.gates)
    # nothing is joined across the dropped gate: the two halves are apart
    left = {i for i, x in enumerate(g.gates) if x.point.x < 0}
    assert left and all((lk.src in left) == (lk.dst in left) for lk in g.links)


def test_edges_join_neighbouring_gates_only() -> None:
    g = graph_of("opposite_corners")
    twisted = gate_at(g, 0.0, 0.65)
    far_left, far_right = gate_at(g, -2.5, 0.5), gate_at(g, 2.5, 0.8)
    pairs = {(lk.src, lk.dst) for lk in g.links}
    assert (far_left, twisted) not in pairs and (twisted, far_right) not in pairs
    # its neighbours: the ends of the spines on either side, where the corners take over
    # from the walls at distance 0.5 (x = +-sqrt(0.5^2 - 0.2^2))
    x = math.sqrt(0.21)
    assert g.neighbours(twisted) == {gate_at(g, -x, 0.5), gate_at(g, x, 0.8)}
    # the directed edges leave and arrive along the path: heading +x out of the twisted pair
    for lk in g.links:
        if lk.src == twisted and g.gates[lk.dst].point.x > 0:
            assert math.cos(g.gates[twisted].configuration(lk.src_k).pose.theta) > 0.99
            assert math.cos(g.gates[lk.dst].configuration(lk.dst_k).pose.theta) > 0.99


def test_pseudo_connection_at_a_degree_three_gate() -> None:
    g = graph_of("narrow_t")
    v1 = gate_at(g, 0.0, 1.0)
    v3, v4 = gate_at(g, -1.0, 0.5), gate_at(g, 1.0, 0.5)
    assert g.gates[v1].kind is GateKind.SPINE_END and same_line(g.gates[v1].theta, math.pi / 2)
    assert len(g.neighbours(v1)) == 3
    pseudo = [lk for lk in g.links if lk.pseudo]
    assert {(lk.src, lk.dst) for lk in pseudo} == {(v3, v4), (v4, v3)}
    # the pseudo edge runs along the crossbar: +x from v3 to v4, -x back
    for lk in pseudo:
        h_src = g.gates[lk.src].configuration(lk.src_k).pose.theta
        h_dst = g.gates[lk.dst].configuration(lk.dst_k).pose.theta
        sign = 1.0 if lk.src == v3 else -1.0
        assert math.cos(h_src) == pytest.approx(sign) and math.cos(h_dst) == pytest.approx(sign)
    # no real (Voronoi) edge joins v3 and v4: every Voronoi path between them passes v1
    assert not [lk for lk in g.links if {lk.src, lk.dst} == {v3, v4} and not lk.pseudo]


def reachable(net: SmoothNet, turn: int, allowed: set[int]) -> set[int]:
    """Turns reachable from ``turn`` by walks through ``allowed`` turns."""
    seen, todo = {turn}, [turn]
    while todo:
        for nxt in net.turn_successors(todo.pop()):
            if nxt in allowed and nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_the_pseudo_edge_carries_the_crossbar() -> None:
    world = narrow_t()
    net = nominal_net(world, CFG)
    nsn = build_nominal_spine_net(world, LIMITS)
    g = nsn.graph
    v3, v4 = gate_at(g, -1.0, 0.5), gate_at(g, 1.0, 0.5)
    left, right = gate_at(g, -3.5, 0.5), gate_at(g, 3.5, 0.5)
    turns = list(zip(nsn.net.turns, nsn.links, strict=True))
    pseudo = {t.index for t, lk in turns if lk.pseudo}
    assert pseudo and all(net.smoothed(t) is not None for t in pseudo)
    # eastward along the crossbar: left -> v3, ..., v4 -> right
    into = next(t.index for t, lk in turns if (lk.src, lk.dst) == (left, v3))
    out = next(t.index for t, lk in turns if (lk.src, lk.dst) == (v4, right))
    smoothed = {v.turn for v in net.vertices}
    assert out not in reachable(net, into, smoothed - pseudo)
    assert out in reachable(net, into, smoothed)
    walk = [into, next(iter(pseudo & net.turn_successors(into))), out]
    first, last = net.smoothed(into), net.smoothed(out)
    assert first is not None and last is not None
    path = net.route_path(walk, 0.5 * first.exit_t, last.entry_t + 0.1)
    assert validate(path, world, LIMITS) == []
    # the turn through v1 (up the stem and back) cannot be smoothed: hence the pseudo edge
    through_v1 = [r for r in net.removals()
                  if gate_at(g, 0.0, 1.0) in (nsn.links[r.turn].src, nsn.links[r.turn].dst)]
    assert through_v1


# ---------------------------------------------------------------------- smoothing


@settings(max_examples=examples(60))
@given(
    st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
)
# A total deflection a hair from 2 pi once gave a 20,000 km split (found by hypothesis).
@example(-1.0, 0.0, 1e-7, 0.0)
def test_split_configuration_joins_any_pair(x: float, y: float, th1: float, th2: float) -> None:
    if math.hypot(x, y) < 1e-3:
        return
    p1, p2 = Pose(0.0, 0.0, th1), Pose(x, y, th2)
    phi = math.atan2(y, x)
    try:
        s1, s2 = split_general(p1, p2)
    except ValueError:
        # Only a goal far behind a heading needs a deflection above 280 deg; with the chord
        # within 90 deg of both headings every deflection is at most 180 deg.
        assert abs(wrap_angle(phi - th1)) > math.pi / 2 or abs(wrap_angle(th2 - phi)) > math.pi / 2
        return
    q = s1.end(p1)
    end = s2.end(q)
    assert math.hypot(end.x - x, end.y - y) < 1e-9
    assert abs(wrap_angle(end.theta - th2)) < 1e-9
    assert s1.d == pytest.approx(s2.d)  # the split point lies on the chord's bisector
    # each half is a symmetric pair, so from_poses rebuilds it
    assert CubicSpiral.from_poses(p1, Pose(q.x, q.y, q.theta), tol=1e-7).alpha == pytest.approx(
        s1.alpha)


def test_split_reduces_to_the_midpoint_for_parallel_pairs() -> None:
    p1, p2 = Pose(0.0, 0.0, 0.3), Pose(2.0, 1.5, 0.3)
    s1, s2 = split_general(p1, p2)
    par = split_parallel(p1, p2)
    assert (s1.d, s1.alpha, s2.alpha) == pytest.approx((par.first.d, par.first.alpha,
                                                         par.second.alpha))
    assert edge_spirals(p1, p2).method == "split_parallel"
    assert edge_spirals(Pose(0, 0, 0), Pose(1, 1, math.pi / 2)).method == "symmetric"
    assert edge_spirals(Pose(0, 0, 0), Pose(1, 2, math.pi / 2)).method == "split_kanayama"


def edge_path(rec: object) -> Path:
    spirals = rec.spirals  # type: ignore[attr-defined]
    start = rec.start  # type: ignore[attr-defined]
    segs = tuple(SpiralSegment(s, sp) for s, sp in zip(chain_starts(spirals, start), spirals,
                                                          strict=True))
    return Path((Piece(1, segs, smooth=True),))


@lru_cache(maxsize=1)
def office() -> tuple[World, SmoothNet]:
    from planner.world import synthetic_office

    world = World(synthetic_office(4, seed=1))
    return world, nominal_net(world, CFG)


def test_every_smoothed_edge_of_an_office_validates() -> None:
    world, net = office()
    assert net.method == "nominal" and net.n_vertices > 20
    sn = net.spine_net
    for rec in net.vertices:
        assert validate(edge_path(rec), world, LIMITS) == []
        assert all(sp.meets(LIMITS.kappa_max, LIMITS.kappa_dot_max) for sp in rec.spirals)
        # twins share their fate
        assert net.smoothed(sn.turns[rec.turn].twin) is not None
    reasons = {r.value for r in NominalRemoval}
    assert all(r.reason in reasons for r in net.removals())
    # every spine keeps r0 from the walls
    for s in sn.spines:
        assert world.segment_is_clear([s.a.x, s.a.y], [s.b.x, s.b.y], LIMITS.r0)


def test_removed_edges_really_break_a_limit() -> None:
    world, net = office()
    nsn = build_nominal_spine_net(world, LIMITS)
    assert net.removals()
    for r in net.removals():
        lk = nsn.links[r.turn]
        p1 = nsn.graph.gates[lk.src].configuration(lk.src_k).pose
        p2 = nsn.graph.gates[lk.dst].configuration(lk.dst_k).pose
        es = edge_spirals(p1, p2)
        fine = all(sp.meets(LIMITS.kappa_max, LIMITS.kappa_dot_max) for sp in es.spirals)
        clear = validate(edge_path(type("R", (), {"spirals": es.spirals, "start": p1})()),
                         world, LIMITS) == []
        assert not (fine and clear), r


def test_our_extensions_can_be_left_out() -> None:
    """Without the split of non-parallel pairs exactly the edges that used it are removed,
    and without gate spines every spine only holds its gate."""
    world, net = office()
    bare = nominal_net(world, CFG, split_nonparallel=False)
    split = {rec.turn for rec in net.vertices if rec.method == "split_kanayama"}
    assert split
    kept = {rec.turn for rec in bare.vertices}
    assert kept == {rec.turn for rec in net.vertices} - split
    no_split = {r.turn for r in bare.removals() if r.reason == NominalRemoval.NO_SPLIT.value}
    assert split <= no_split
    assert edge_spirals(Pose(0, 0, 0), Pose(1, 2, math.pi / 2),
                        split_nonparallel=True).method == "split_kanayama"
    with pytest.raises(ValueError, match="no split"):
        edge_spirals(Pose(0, 0, 0), Pose(1, 2, math.pi / 2), split_nonparallel=False)
    points = nominal_net(world, CFG, gate_spines=False)
    assert max(s.length for s in points.spine_net.spines) <= 2 * GATE_ONLY_REACH + 1e-12
    assert max(s.length for s in net.spine_net.spines) > 1.0


def test_net_file_round_trip(tmp_path: FsPath) -> None:
    world, net = office()
    path = tmp_path / "nominal.json"
    save_net(net, path)
    back = load_net(path, world.map_data, CFG)
    assert back.method == "nominal"
    assert back.stats() == net.stats()
    assert back.n_edges == net.n_edges


def test_progress_reports_every_edge() -> None:
    seen: list[tuple[int, int]] = []
    net = nominal_net(corridor(), CFG, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(1, 2), (2, 2)]
    assert net.n_vertices == 2
    assert all(sp.alpha == 0.0 for v in net.vertices for sp in v.spirals)
    assert all(v.method == "symmetric" for v in net.vertices)


# ---------------------------------------------------------------------- random walks


def random_walk(net: SmoothNet, rng: np.random.Generator, steps: int) -> list[int]:
    walk = [net.vertices[int(rng.integers(net.n_vertices))].turn]
    for _ in range(steps - 1):
        nxt = sorted(net.turn_successors(walk[-1]))
        if not nxt:
            break
        walk.append(nxt[int(rng.integers(len(nxt)))])
    return walk


@settings(max_examples=examples(25),
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(world_specs(), st.integers(0, 2**32 - 1))
def test_random_walks_of_generated_rooms_validate(spec: WorldSpec, seed: int) -> None:
    world = spec.world()
    net = nominal_net(world, CFG)
    if net.n_vertices == 0:
        return
    rng = np.random.default_rng(seed)
    for _ in range(3):
        walk = random_walk(net, rng, 5)
        first, last = net.smoothed(walk[0]), net.smoothed(walk[-1])
        assert first is not None and last is not None
        out = net.spine_net.spines[net.spine_net.turns[walk[-1]].outgoing.spine]
        path = net.route_path(walk, float(rng.uniform(0.0, first.exit_t)),
                              float(rng.uniform(last.entry_t, out.length)))
        assert validate(path, world, LIMITS) == []


# ---------------------------------------------------------------------- the critique


def bend_goal(width: float) -> Pose:
    return Pose(width / 2, 3.0, math.pi / 2)


def test_works_on_a_wide_symmetric_bend() -> None:
    """Figure 5.7's kind: the two gates of the bend are a symmetric pair; one spiral joins them."""
    world = l_bend(2.0)
    net = nominal_net(world, CFG)
    assert net.removals() == ()
    bends = [v for v in net.vertices if any(sp.alpha != 0.0 for sp in v.spirals)]
    assert len(bends) == 2
    for v in bends:
        assert v.method == "symmetric" and len(v.spirals) == 1
        assert abs(v.spirals[0].alpha) == pytest.approx(math.pi / 2)
    horizontal = {i for i, sp in enumerate(net.spine_net.spines) if abs(sp.a.y - sp.b.y) < 1e-6}
    assert _net_joins(net, horizontal)  # one net: the bend's spirals join the corridors
    res = QueryPlanner(world, net, CFG).query(Pose(-2.0, 1.0, 0.0), bend_goal(2.0))
    assert validate(res.path, world, LIMITS) == []


def test_fails_on_a_narrow_bend_that_the_spine_net_passes() -> None:
    """Figure 5.8's kind: the gates sit where the corridors' spines end, 0.85 m apart at 90
    deg, so the only spiral between them needs 2.38 1/m > kappa_max; the net is cut in two
    although a smooth path exists (the freeway net finds it by starting its turn earlier)."""
    world = l_bend(1.2)
    g = nominal_graph(world, LIMITS)
    a, b = gate_at(g, 0.0, 0.6), gate_at(g, 0.6, 1.2)
    net = nominal_net(world, CFG)
    bend = [r for r in net.removals() if r.reason == NominalRemoval.KAPPA_MAX.value]
    assert len(bend) == 2
    nsn = build_nominal_spine_net(world, LIMITS)
    assert all({nsn.links[r.turn].src, nsn.links[r.turn].dst} == {a, b} for r in bend)
    # the gates are a symmetric pair: the spiral is forced, not a poor choice of split
    lk = nsn.links[bend[0].turn]
    es = edge_spirals(g.gates[lk.src].configuration(lk.src_k).pose,
                      g.gates[lk.dst].configuration(lk.dst_k).pose)
    assert es.method == "symmetric" and abs(es.spirals[0].kappa_peak) > LIMITS.kappa_max
    # The net is cut in two: no walk leads from the x corridor's spines to the y one's.
    horizontal = {i for i, sp in enumerate(net.spine_net.spines) if abs(sp.a.y - sp.b.y) < 1e-6}
    assert horizontal and len(horizontal) < len(net.spine_net.spines)
    assert not _net_joins(net, horizontal)
    # End portions bridge the cut: with no fixed reach the goal's diverge may leave the x
    # corridor's spine and run the tangent line up the whole y corridor (its spines lie
    # in a part of the net the x corridor does not reach). The freeway net, which starts
    # its turn earlier, plans it through the net.
    long_world = l_bend(1.2, legs=(20.0, 20.0))
    start, goal = Pose(-18.0, 0.6, 0.0), Pose(0.6, 18.0, math.pi / 2)
    bridged = QueryPlanner(long_world, nominal_net(long_world, CFG), CFG).query(start, goal)
    assert validate(bridged.path, long_world, LIMITS) == []
    spine_net = build_smooth_net(long_world, CFG, method="freeway")
    res = QueryPlanner(long_world, spine_net, CFG).query(start, goal)
    assert validate(res.path, long_world, LIMITS) == []


def _net_joins(net: SmoothNet, spines: set[int]) -> bool:
    """Whether a walk of the net leads from a node on ``spines`` to a node on another."""
    n_v = net.n_vertices
    on = [int(net.node_ds[u]) // 2 in spines if u >= n_v else None for u in range(net.n_nodes)]
    seen = {u for u in range(n_v, net.n_nodes) if on[u]}
    todo = list(seen)
    while todo:
        u = todo.pop()
        for e in range(int(net.edge_start[u]), int(net.edge_start[u + 1])):
            v = int(net.edge_dst[e])
            if on[v] is False:
                return True
            if v not in seen:
                seen.add(v)
                todo.append(v)
    return False


@settings(max_examples=examples(10))
@given(world_specs(max_obstacles=4), st.integers(0, 2**32 - 1))
def test_first_contact_is_where_the_sliding_disc_meets_a_wall(spec: WorldSpec, seed: int) -> None:
    from planner.world.contact import first_contact

    world = spec.world()
    rng = np.random.default_rng(seed)
    b = world.bounds
    pts = rng.uniform([b.xmin, b.ymin], [b.xmax, b.ymax], size=(40, 2))
    pts = pts[world.is_clear(pts, LIMITS.r0 + 1e-3)]
    ang = rng.uniform(-math.pi, math.pi, size=pts.shape[0])
    u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    t = first_contact(world, pts, u, LIMITS.r0)
    for p, d, ti in zip(pts, u, t, strict=True):
        assert math.isfinite(ti)  # every building is closed
        assert world.segment_is_clear(p, p + ti * (1.0 - 1e-7) * d, LIMITS.r0)
        assert not world.segment_is_clear(p, p + (ti + 1e-5) * d, LIMITS.r0)
