"""The smooth net: graph equivalence with the thesis's graph, walks as valid paths, files.

Two kinds of nets are used. *Grid nets* are made by hand: horizontal and vertical spines
crossing in an empty rectangle, every X or T crossing with its directed turns, each turn
either "smoothed" by the symmetric spiral of a random radius (the exact geometry of 4.8,
so the turn starts and ends on its spines) or removed. They test the graph on its own.
*Real nets* come from :func:`planner.roadmaps.build_smooth_net` on generated offices and
small maps (spines, junctions, smoothing: the whole pipeline).
"""

from __future__ import annotations

import itertools
import json
import math
import warnings
from collections import deque
from dataclasses import replace
from pathlib import Path as FsPath

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import RobotConfig, SonarSection, parse_config
from planner.curves import CubicSpiral, validate
from planner.geometry import Point
from planner.limits import Limits
from planner.roadmaps import (
    DirectedSpine,
    EdgeKind,
    Junction,
    NetFileError,
    NetMismatchError,
    Removal,
    SmoothedTurn,
    SmoothNet,
    Spine,
    SpineKind,
    SpineNet,
    Turn,
    directed_heading,
    directed_param,
    directed_pose,
    load_net,
    map_digest,
    save_net,
    sonar_coverage,
)
from planner.roadmaps.netfile import NET_VERSION, content_digest
from planner.world import MapData, MapWarning, World, map_from_polygons
from tests.budget import examples

# ----------------------------------------------------------------- grid nets by hand


def grid_spine_net(xs: list[float], ys: list[float], box: tuple[float, float, float, float],
                   reverse: list[bool]) -> SpineNet:
    """Horizontal spines at ``ys`` and vertical ones at ``xs`` inside ``box``.

    ``reverse[i]`` flips spine ``i``'s a/b ends, so both directions get exercised.
    """
    x0, y0, x1, y1 = box
    raw: list[tuple[Point, Point]] = [(Point(x0, y), Point(x1, y)) for y in ys]
    raw += [(Point(x, y0), Point(x, y1)) for x in xs]
    spines = tuple(
        Spine(i, b, a, SpineKind.WALL) if reverse[i % len(reverse)] else Spine(i, a, b,
                                                                                 SpineKind.WALL)
        for i, (a, b) in enumerate(raw)
    )
    junctions: list[Junction] = []
    for h in range(len(ys)):
        for v in range(len(ys), len(spines)):
            p = Point(spines[v].a.x, spines[h].a.y)
            junctions.append(
                Junction(len(junctions), h, v, p, spines[h].param_of(p), spines[v].param_of(p))
            )
    turns: list[Turn] = []
    for j in junctions:
        for si, sj in ((j.spine_i, j.spine_j), (j.spine_j, j.spine_i)):
            for fi, fj in itertools.product((True, False), repeat=2):
                s_in, s_out = spines[si], spines[sj]
                t_in = directed_param(s_in, fi, s_in.param_of(j.point))
                t_out = directed_param(s_out, fj, s_out.param_of(j.point))
                lg_in, lg_out = t_in, s_out.length - t_out
                alpha = math.remainder(
                    directed_heading(s_out, fj) - directed_heading(s_in, fi), 2 * math.pi
                )
                if lg_in > 0 and lg_out > 0 and 0 < abs(alpha) < math.pi:
                    turns.append(Turn(len(turns), j.index, DirectedSpine(si, fi),
                                      DirectedSpine(sj, fj), alpha, lg_in, lg_out))
    index = {(t.junction, t.incoming, t.outgoing): t.index for t in turns}
    turns = [
        replace(t, twin=index[(t.junction, t.outgoing.reversed(), t.incoming.reversed())])
        for t in turns
    ]
    return SpineNet(spines, tuple(junctions), tuple(turns), "sensor")


def ideal_smoothing(net: SpineNet, radius: float, turn: Turn) -> SmoothedTurn | None:
    """The symmetric spiral of inscribing radius ``radius`` at ``turn`` (None if too big)."""
    half = abs(turn.alpha) / 2
    off = radius * math.tan(half)
    if off >= min(turn.lg_in, turn.lg_out):
        return None
    s_in = net.spines[turn.incoming.spine]
    s_out = net.spines[turn.outgoing.spine]
    exit_t = turn.lg_in - off
    entry_t = s_out.length - turn.lg_out + off
    start = directed_pose(s_in, turn.incoming.forward, exit_t)
    end = directed_pose(s_out, turn.outgoing.forward, entry_t)
    return SmoothedTurn(turn.index, (CubicSpiral.from_radius(radius, turn.alpha),), radius,
                        exit_t, entry_t, start, end, "test")


@st.composite
def grid_nets(draw: st.DrawFn) -> tuple[SmoothNet, World]:
    """A grid net in a 12 x 10 m room with random radii and removals."""
    xs = sorted(draw(st.sets(st.sampled_from([2.0, 4.0, 5.0, 6.0, 8.0, 10.0]), min_size=1,
                             max_size=4)))
    ys = sorted(draw(st.sets(st.sampled_from([2.0, 4.0, 5.0, 6.0, 8.0]), min_size=1,
                             max_size=3)))
    # Spines may stop at the outermost crossing (T junctions) or run on.
    x_lo = draw(st.sampled_from([1.0, xs[0]]))
    y_lo = draw(st.sampled_from([1.0, ys[0]]))
    box = (x_lo, y_lo, 11.0, 9.0)
    reverse = draw(st.lists(st.booleans(), min_size=1, max_size=7))
    net = grid_spine_net(xs, ys, box, reverse)
    smoothed: list[SmoothedTurn] = []
    removed: list[Removal] = []
    for turn in net.turns:
        if turn.twin < turn.index:
            continue
        r = draw(st.sampled_from([0.5, 1.0, 1.5, 0.8, None]))
        rec = None if r is None else ideal_smoothing(net, r, turn)
        twin = net.turns[turn.twin]
        if rec is None:
            removed += [Removal(turn.index, "test_removed", "by the test"),
                        Removal(twin.index, "test_removed", "by the test")]
        else:
            rec_twin = ideal_smoothing(net, r, twin)  # type: ignore[arg-type]
            assert rec_twin is not None
            smoothed += [rec, rec_twin]
    world = World.from_polygons([[0, 0], [12, 0], [12, 10], [0, 10]])
    return SmoothNet.assemble(net, smoothed, removed), world


def thesis_successors(net: SmoothNet) -> dict[int, set[int]]:
    """The thesis's edges by brute force: v1 -> v2 when v2 exits ahead of v1's entry."""
    turns = net.spine_net.turns
    out: dict[int, set[int]] = {v.turn: set() for v in net.vertices}
    for v1, v2 in itertools.product(net.vertices, repeat=2):
        if turns[v1.turn].outgoing == turns[v2.turn].incoming and v1.entry_t <= v2.exit_t:
            out[v1.turn].add(v2.turn)
    return out


def graph_successors(net: SmoothNet) -> dict[int, set[int]]:
    """Turns reached from each vertex through waypoints only, by BFS on the raw edges."""
    out: dict[int, set[int]] = {}
    for v in range(net.n_vertices):
        seen: set[int] = set()
        found: set[int] = set()
        queue = deque(int(n) for n in net.successors(v))
        while queue:
            node = queue.popleft()
            if node in seen:
                continue
            seen.add(node)
            if node < net.n_vertices:
                found.add(net.vertices[node].turn)
                continue
            queue.extend(int(n) for n in net.successors(node))
        out[net.vertices[v].turn] = found
    return out


def closure(succ: dict[int, set[int]]) -> dict[int, set[int]]:
    out = {}
    for v in succ:
        seen: set[int] = set()
        stack = list(succ[v])
        while stack:
            u = stack.pop()
            if u not in seen:
                seen.add(u)
                stack.extend(succ[u])
        out[v] = seen
    return out


@settings(max_examples=examples(40))
@given(grid_nets())
def test_grid_graph_admits_exactly_the_thesis_edges(case: tuple[SmoothNet, World]) -> None:
    net, _ = case
    brute = thesis_successors(net)
    mine = graph_successors(net)
    assert mine == brute
    assert {v.turn: set(net.turn_successors(v.turn)) for v in net.vertices} == brute
    assert closure(mine) == closure(brute)
    turns = net.spine_net.turns
    for ds_id in np.unique(net.node_ds):
        ds = DirectedSpine(int(ds_id) // 2, int(ds_id) % 2 == 0)
        _, ts = net.waypoints(ds)
        assert np.all(np.diff(ts) >= 0)
        # one waypoint per entry point onto ds and per exit point from it
        points = sorted([v.entry_t for v in net.vertices if turns[v.turn].outgoing == ds]
                        + [v.exit_t for v in net.vertices if turns[v.turn].incoming == ds])
        assert ts.tolist() == points


def test_ties_admit_the_edge() -> None:
    # two junctions 2 m apart and radius 1: the entry of one turn equals the exit of the next
    net = grid_spine_net([4.0, 6.0], [5.0], (1.0, 1.0, 11.0, 9.0), [False])
    recs = [r for t in net.turns if (r := ideal_smoothing(net, 1.0, t)) is not None]
    smooth = SmoothNet.assemble(net, recs, [])
    brute = thesis_successors(smooth)
    tie = [(a, b) for a in smooth.vertices for b in smooth.vertices
           if b.turn in brute[a.turn] and abs(a.entry_t - b.exit_t) < 1e-12]
    assert tie, "the case must contain an entry point equal to an exit point"
    assert graph_successors(smooth) == brute


def random_walk(net: SmoothNet, rng: np.random.Generator, steps: int) -> list[int]:
    """A walk of turns following thesis edges (successor sets), starting anywhere."""
    if net.n_vertices == 0:
        return []
    walk = [net.vertices[int(rng.integers(net.n_vertices))].turn]
    for _ in range(steps - 1):
        nxt = sorted(net.turn_successors(walk[-1]))
        if not nxt:
            break
        walk.append(nxt[int(rng.integers(len(nxt)))])
    return walk


def walk_path_ends(net: SmoothNet, walk: list[int], rng: np.random.Generator
                   ) -> tuple[float, float]:
    first = net.smoothed(walk[0])
    last = net.smoothed(walk[-1])
    assert first is not None and last is not None
    out_spine = net.spine_net.spines[net.spine_net.turns[walk[-1]].outgoing.spine]
    start_t = float(rng.uniform(0.0, first.exit_t))
    end_t = float(rng.uniform(last.entry_t, out_spine.length))
    return start_t, end_t


@settings(max_examples=examples(25))
@given(grid_nets(), st.integers(0, 2**32 - 1))
def test_grid_walks_are_valid_smooth_paths(case: tuple[SmoothNet, World], seed: int) -> None:
    net, world = case
    rng = np.random.default_rng(seed)
    walk = random_walk(net, rng, 6)
    if not walk:
        return
    start_t, end_t = walk_path_ends(net, walk, rng)
    path = net.route_path(walk, start_t, end_t)
    assert validate(path, world, net_limits()) == []
    # the path runs the turns' spirals and the straight runs between them, nothing else
    spirals = sum(net.turn_length(t) for t in walk)
    assert path.length == pytest.approx(walk_run_lengths(net, walk, start_t, end_t) + spirals)


def walk_run_lengths(net: SmoothNet, walk: list[int], start_t: float, end_t: float) -> float:
    total = 0.0
    t_from = start_t
    for t in walk:
        rec = net.smoothed(t)
        assert rec is not None
        total += rec.exit_t - t_from
        t_from = rec.entry_t
    return total + end_t - t_from


def net_limits() -> Limits:
    # Radii >= 0.5 m and 90-degree turns: generous bounds; clearance 0.25 m in the room.
    return Limits(0.25, 10.0, 100.0)


def test_route_path_rejects_walks_that_are_not_in_the_net() -> None:
    net = grid_spine_net([4.0, 8.0], [5.0], (1.0, 1.0, 11.0, 9.0), [False])
    recs = [r for t in net.turns if (r := ideal_smoothing(net, 1.0, t)) is not None]
    smooth = SmoothNet.assemble(net, recs[:-2], [Removal(recs[-1].turn, "x", "y"),
                                                 Removal(recs[-2].turn, "x", "y")])
    a = smooth.vertices[0]
    unrelated = next(v for v in smooth.vertices
                     if net.turns[v.turn].incoming != net.turns[a.turn].outgoing)
    with pytest.raises(ValueError, match="does not leave"):
        smooth.route_path([a.turn, unrelated.turn], 0.0, 1.0)
    with pytest.raises(ValueError, match="removed: x"):
        smooth.route_path([recs[-1].turn], 0.0, 1.0)
    with pytest.raises(ValueError, match="behind"):
        smooth.route_path([a.turn], a.exit_t + 0.5, a.entry_t + 0.1)
    with pytest.raises(ValueError, match="needs spine"):
        smooth.route_path([], 0.0, 1.0)
    path = smooth.route_path([], 0.5, 2.0, spine=DirectedSpine(0, False))
    assert path.length == pytest.approx(1.5)


def test_assemble_rejects_turns_off_their_spines() -> None:
    net = grid_spine_net([4.0], [5.0], (1.0, 1.0, 11.0, 9.0), [False])
    rec = ideal_smoothing(net, 1.0, net.turns[0])
    assert rec is not None
    bad = replace(rec, exit_t=rec.exit_t + 0.01)
    from planner.errors import InvariantError

    with pytest.raises(InvariantError, match="start pose"):
        SmoothNet.assemble(net, [bad], [])
    with pytest.raises(InvariantError, match="both smoothed and removed"):
        SmoothNet.assemble(net, [rec], [Removal(rec.turn, "x", "")])


def test_why_removed_by_turn_and_junction() -> None:
    net = grid_spine_net([4.0, 8.0], [5.0], (1.0, 1.0, 11.0, 9.0), [False])
    j0 = [t for t in net.turns if t.junction == 0]
    rest = [t for t in net.turns if t.junction != 0]
    recs = [r for t in rest if (r := ideal_smoothing(net, 1.0, t)) is not None]
    rem = [Removal(t.index, "no_free_interval", f"turn {t.index}") for t in j0]
    smooth = SmoothNet.assemble(net, recs, rem)
    assert smooth.why_removed(turn=j0[0].index) == (rem[0],)
    assert smooth.why_removed(turn=rest[0].index) == ()
    assert set(smooth.why_removed(junction=0)) == set(rem)
    assert smooth.why_removed(junction=1) == ()
    assert smooth.junctions_near(Point(4.1, 5.0), 0.5) == [0]
    stats = smooth.stats()
    assert stats.turns_removed == {"no_free_interval": len(j0)}
    assert stats.turns_smoothed + len(j0) == stats.turns
    with pytest.raises(ValueError):
        smooth.why_removed()


# ----------------------------------------------------------------- sonar coverage


def corridor_world() -> World:
    # a 20 x 6 m hall with a 2 x 1 m pillar against the bottom wall from x = 8 to 10
    return World.from_polygons(
        [[0, 0], [20, 0], [20, 6], [0, 6]], [[[8, 0], [10, 0], [10, 1], [8, 1]]]
    )


def test_sonar_coverage_follows_the_nearest_parallel_face() -> None:
    world = corridor_world()
    spines = [
        Spine(0, Point(1.0, 1.0), Point(19.0, 1.0), SpineKind.WALL),  # 1 m above the floor
        Spine(1, Point(19.0, 3.0), Point(1.0, 3.0), SpineKind.WALL),  # middle: 3 m to both
        Spine(2, Point(1.0, 1.5), Point(19.0, 1.5), SpineKind.WALL),  # over the pillar
        Spine(3, Point(1.0, 1.0), Point(5.0, 5.0), SpineKind.FREEWAY),  # 45 degrees
    ]
    cov = sonar_coverage(world, spines, 0.4, 1.6)
    # spine 0: the floor at 1 m, except above the pillar, whose top face lies on its line
    assert cov[0].tolist() == [[0.0, 7.0], [9.0, 18.0]]
    assert cov[1].shape == (0, 2)
    # spine 2: floor at 1.5 m, then the pillar's top at 0.5 m: covered all along
    assert cov[2].tolist() == [[0.0, 18.0]]
    assert cov[3].shape == (0, 2)


def test_sonar_coverage_of_a_spine_too_close_to_every_wall_is_empty() -> None:
    # The floor 0.3 m away is nearer than w_min and the ceiling is beyond w_max: nothing
    # is covered (this used to raise IndexError when no face of an orientation was left).
    world = World.from_polygons([[0, 0], [10, 0], [10, 5], [0, 5]])
    spine = Spine(0, Point(1.0, 0.3), Point(9.0, 0.3), SpineKind.WALL)
    (cov,) = sonar_coverage(world, [spine], 0.4, 1.6)
    assert cov.shape == (0, 2)


def test_sonar_coverage_sees_only_the_nearest_face() -> None:
    # a thin shelf in a room: spines above, below and between it and the floor
    world = World.from_polygons(
        [[0, 0], [10, 0], [10, 6], [0, 6]], [[[4, 2.5], [6, 2.5], [6, 2.6], [4, 2.6]]]
    )
    spine = Spine(0, Point(1.0, 4.5), Point(9.0, 4.5), SpineKind.WALL)
    (cov,) = sonar_coverage(world, [spine], 0.4, 1.6)
    # the ceiling is 1.5 m away all along (the shelf's top face, 1.9 m below, is out of range)
    assert cov.tolist() == [[0.0, 8.0]]
    spine_low = Spine(0, Point(1.0, 0.7), Point(9.0, 0.7), SpineKind.WALL)
    (cov_low,) = sonar_coverage(world, [spine_low], 0.4, 1.6)
    assert cov_low.tolist() == [[0.0, 8.0]]  # floor at 0.7
    spine_mid = Spine(0, Point(1.0, 1.8), Point(9.0, 1.8), SpineKind.WALL)
    (cov_mid,) = sonar_coverage(world, [spine_mid], 0.4, 1.6)
    # floor at 1.8 (out of range); above, the shelf's bottom at 0.7 between x = 4 and 6
    assert cov_mid.tolist() == [[3.0, 5.0]]


def test_run_edges_carry_their_sonar_fraction() -> None:
    net = grid_spine_net([4.0, 8.0], [1.0, 5.0], (1.0, 1.0, 11.0, 9.0), [False])
    recs = [r for t in net.turns if (r := ideal_smoothing(net, 0.5, t)) is not None]
    world = World.from_polygons([[0, 0], [12, 0], [12, 10], [0, 10]])
    cover = sonar_coverage(world, net.spines, 0.4, 1.6)
    smooth = SmoothNet.assemble(net, recs, [], sonar=cover)
    runs = smooth.edge_kind == EdgeKind.RUN
    horizontal = np.array([smooth.node_ds[s] // 2 == 0 for s in smooth.edge_src])
    assert np.allclose(smooth.edge_sonar[runs & horizontal & (smooth.edge_length > 0)], 1.0)
    # y = 5 is 5 m from floor and ceiling, x = 4 and 8 are 4 m from the sides: no coverage
    vertical = runs & ~horizontal & (smooth.edge_length > 0)
    assert vertical.any()
    assert np.all(smooth.edge_sonar[vertical] == 0.0)
    for e in np.flatnonzero(vertical):
        ds = smooth.node_ds[smooth.edge_src[e]]
        t0, t1 = smooth.node_t[smooth.edge_src[e]], smooth.node_t[smooth.edge_dst[e]]
        d = DirectedSpine(int(ds) // 2, int(ds) % 2 == 0)
        assert smooth.edge_sonar[e] * (t1 - t0) == pytest.approx(smooth.sonar_length(d, t0, t1))


# ----------------------------------------------------------------- persistence


def small_map() -> MapData:
    return map_from_polygons([[0, 0], [12, 0], [12, 10], [0, 10]], [], name="room")


def grid_net_for(map_data: MapData, config: RobotConfig) -> SmoothNet:
    net = grid_spine_net([4.0, 8.0], [5.0], (1.0, 1.0, 11.0, 9.0), [False, True])
    recs = [r for t in net.turns[2:] if (r := ideal_smoothing(net, 1.0, t)) is not None]
    removed = [Removal(t.index, "r_max_below_r_min", "r_max 0.1 < r_min 0.7")
               for t in net.turns[:2]]
    world = World(map_data)
    return SmoothNet.assemble(
        net, recs, removed, sonar=sonar_coverage(world, net.spines, 0.4, 1.6),
        map_name=map_data.name, map_digest=map_digest(map_data),
        params=config.net_parameters(), params_digest=config.digest(), seconds=0.5,
    )


@pytest.mark.parametrize("name", ["net.json", "net.json.gz", "net"])
def test_save_load_round_trip(tmp_path: FsPath, name: str) -> None:
    data = small_map()
    cfg = RobotConfig()
    net = grid_net_for(data, cfg)
    out = tmp_path / name
    save_net(net, out)
    raw = out.read_bytes()
    assert (raw[:2] == b"\x1f\x8b") == (not name.endswith(".json"))
    back = load_net(out, data, cfg)
    assert back.spine_net == net.spine_net
    assert back.vertices == net.vertices
    assert back.removed == net.removed
    assert back.stats() == net.stats()
    for field in ("node_ds", "node_t", "edge_start", "edge_src", "edge_dst", "edge_kind",
                  "edge_length", "edge_sonar"):
        assert np.array_equal(getattr(back, field), getattr(net, field)), field
    for a, b in zip(back.sonar, net.sonar, strict=True):
        assert np.array_equal(a, b)
    walk = [net.vertices[0].turn]
    p1 = net.route_path(walk, 0.0, net.vertices[0].entry_t)
    p2 = back.route_path(walk, 0.0, net.vertices[0].entry_t)
    assert p1 == p2


def test_load_refuses_another_map(tmp_path: FsPath) -> None:
    data = small_map()
    cfg = RobotConfig()
    save_net(grid_net_for(data, cfg), tmp_path / "net")
    other = map_from_polygons([[0, 0], [12, 0], [12, 10], [0, 10]], [[[5, 5], [6, 5], [6, 6],
                                                                      [5, 6]]], name="room")
    with pytest.raises(NetMismatchError, match=r"another map.*rebuild it with: yamabico build-net"):
        load_net(tmp_path / "net", other, cfg)
    # same geometry under another name, obstacles listed in another order: same digest
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        two = [[[1, 1], [2, 1], [2, 2], [1, 2]], [[5, 5], [6, 5], [6, 6], [5, 6]]]
        m1 = map_from_polygons([[0, 0], [12, 0], [12, 10], [0, 10]], two, name="a")
        m2 = map_from_polygons([[0, 0], [12, 0], [12, 10], [0, 10]], two[::-1], name="b")
    assert map_digest(m1) == map_digest(m2)
    assert map_digest(m1) != map_digest(data)


def test_mismatch_hint_names_a_bundled_map_by_name(tmp_path: FsPath) -> None:
    from planner.world import load_map

    save_net(grid_net_for(small_map(), RobotConfig()), tmp_path / "net")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        office = load_map("office")
    with pytest.raises(NetMismatchError, match=r"build-net --map office --out "):
        load_net(tmp_path / "net", office)


def test_load_refuses_other_parameters(tmp_path: FsPath) -> None:
    data = small_map()
    save_net(grid_net_for(data, RobotConfig()), tmp_path / "net")
    other = parse_config({"limits": {"kappa_max": 1.5}}, "robot.toml")
    with pytest.raises(NetMismatchError, match=r"kappa_max 2.0 -> 1.5.*--config robot.toml"):
        load_net(tmp_path / "net", data, other)
    bumper = parse_config({"safety": {"delta_r": 0.05}})
    with pytest.raises(NetMismatchError, match=r"r0 0\.25 -> 0\.3"):
        load_net(tmp_path / "net", data, bumper)
    # parameters that do not shape the net do not matter
    cheap = parse_config({"cost": {"c2": 3.0}, "planner": {"max_maneuvers": 2}})
    load_net(tmp_path / "net", data, cheap)
    assert RobotConfig(sonar=SonarSection(w0=1.0)).digest() == RobotConfig().digest()


def test_load_reports_bad_files(tmp_path: FsPath) -> None:
    data = small_map()
    with pytest.raises(NetFileError, match="no such net file"):
        load_net(tmp_path / "missing", data)
    (tmp_path / "junk").write_bytes(b"\x1f\x8bnot gzip")
    with pytest.raises(NetFileError, match="not a net file"):
        load_net(tmp_path / "junk", data)
    (tmp_path / "other.json").write_text('{"name": "a map"}')
    with pytest.raises(NetFileError, match="not a net file"):
        load_net(tmp_path / "other.json", data)
    save_net(grid_net_for(data, RobotConfig()), tmp_path / "net.json")
    doc = json.loads((tmp_path / "net.json").read_text())
    doc["version"] = 99
    (tmp_path / "v99.json").write_text(json.dumps(doc))
    with pytest.raises(NetMismatchError, match="version 99"):
        load_net(tmp_path / "v99.json", data)
    doc["version"] = NET_VERSION
    doc["smoothed"][0]["exit_t"] += 0.5
    (tmp_path / "changed.json").write_text(json.dumps(doc))
    with pytest.raises(NetFileError, match=r"does not match its digest.*rebuild it with"):
        load_net(tmp_path / "changed.json", data)
    doc["content_digest"] = content_digest(doc)  # a change that keeps the digest right
    (tmp_path / "moved.json").write_text(json.dumps(doc))
    with pytest.raises(NetFileError, match=r"inconsistent net file.*start pose"):
        load_net(tmp_path / "moved.json", data)
    del doc["turns"]
    doc["content_digest"] = content_digest(doc)
    (tmp_path / "broken.json").write_text(json.dumps(doc))
    with pytest.raises(NetFileError, match="malformed"):
        load_net(tmp_path / "broken.json", data)


# ----------------------------------------------------------------- real nets


#: (rooms, seed, method) of the generated offices whose nets the property tests walk.
OFFICE_CASES = (
    (1, 0, "sensor"),
    (2, 0, "sensor"),
    (3, 1, "sensor"),
    (4, 2, "sensor"),
    (6, 3, "sensor"),
    (12, 7, "sensor"),
    (25, 3, "sensor"),
    (1, 0, "freeway"),
    (2, 5, "freeway"),
    (12, 7, "freeway"),
    (0, 0, "sensor"),  # 0 rooms: the bundled office floor
    (0, 0, "freeway"),
)


class NetCache:
    """Nets of generated offices, built on first use (building is the slow part)."""

    def __init__(self) -> None:
        self._nets: dict[tuple[int, int, str], tuple[SmoothNet, World]] = {}
        self._succ: dict[tuple[int, int, str], dict[int, list[int]]] = {}

    def successors(self, case: tuple[int, int, str]) -> dict[int, list[int]]:
        """Each smoothed turn's successor turns, sorted (computed once per net)."""
        if case not in self._succ:
            net, _ = self.get(case)
            self._succ[case] = {v.turn: sorted(net.turn_successors(v.turn))
                                for v in net.vertices}
        return self._succ[case]

    def get(self, case: tuple[int, int, str]) -> tuple[SmoothNet, World]:
        if case not in self._nets:
            from planner.roadmaps import build_smooth_net
            from planner.world import synthetic_office

            n, seed, method = case
            data = synthetic_office(n, seed=seed) if n else bundled_office()
            world = World(data)
            self._nets[case] = (build_smooth_net(world, RobotConfig(), method), world)
        return self._nets[case]


def bundled_office() -> MapData:
    from planner.world import load_map

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return load_map("office")


@pytest.fixture(scope="module")
def office_nets() -> NetCache:
    return NetCache()


def long_walk(
    net: SmoothNet, rng: np.random.Generator, max_turns: int, succ: dict[int, list[int]]
) -> list[int]:
    """A random walk of turns along the net's edges that avoids dead ends where it can.

    Many vertices lead nowhere (turns into short stubs), so a uniform walk stops after a
    turn or two; preferring successors that have successors of their own makes long walks
    through rooms, doors and corridors.
    """
    alive = [t for t, nxt in succ.items() if nxt]
    pool = alive or list(succ)
    walk = [pool[int(rng.integers(len(pool)))]]
    while len(walk) < max_turns:
        nxt = succ[walk[-1]]
        if not nxt:
            break
        onward = [t for t in nxt if succ[t]]
        choice = onward if onward and rng.random() < 0.9 else nxt
        walk.append(choice[int(rng.integers(len(choice)))])
    return walk


@settings(max_examples=examples(300))
@given(st.sampled_from(OFFICE_CASES), st.integers(0, 2**32 - 1))
def test_random_walks_through_office_nets_are_valid(
    office_nets: NetCache, case: tuple[int, int, str], seed: int
) -> None:
    """The main evidence of the smooth net: any walk of the smooth net is a valid smooth path."""
    net, world = office_nets.get(case)
    assert net.n_vertices > 0, f"{case}: no smoothed turn at all"
    rng = np.random.default_rng(seed)
    walk = long_walk(net, rng, 12, office_nets.successors(case))
    start_t, end_t = walk_path_ends(net, walk, rng)
    path = net.route_path(walk, start_t, end_t)
    violations = validate(path, world, RobotConfig().limits())
    assert violations == [], f"{case} walk {walk}: " + "; ".join(map(str, violations[:3]))


@pytest.mark.parametrize("case", [(2, 0, "sensor"), (4, 2, "sensor"), (1, 0, "freeway")])
def test_office_net_graph_matches_the_brute_force(
    office_nets: NetCache, case: tuple[int, int, str]
) -> None:
    net, _ = office_nets.get(case)
    turns = net.spine_net.turns
    inc = np.array([_ds(turns[v.turn].incoming) for v in net.vertices])
    out = np.array([_ds(turns[v.turn].outgoing) for v in net.vertices])
    exit_t = np.array([v.exit_t for v in net.vertices])
    entry_t = np.array([v.entry_t for v in net.vertices])
    ids = np.array([v.turn for v in net.vertices])
    # thesis: v1 -> v2 iff v1 enters the directed spine v2 leaves, ahead of v2's exit point
    edge = (out[:, None] == inc[None, :]) & (entry_t[:, None] <= exit_t[None, :])
    brute = {int(ids[i]): {int(x) for x in ids[np.flatnonzero(edge[i])]}
             for i in range(ids.size)}
    assert graph_successors(net) == brute
    assert sum(len(s) for s in brute.values()) > 0
    # the chain graph stays small: about one waypoint per entry and exit point
    assert net.n_nodes == 3 * net.n_vertices
    assert net.n_edges <= 3 * net.n_nodes


def record(v: object) -> tuple[object, ...]:
    """A smoothed turn's fields, whatever its class (SmoothTurn or SmoothedTurn)."""
    names = ("turn", "spirals", "radius", "exit_t", "entry_t", "start", "end", "method")
    return tuple(getattr(v, n) for n in names)


def _ds(ds: DirectedSpine) -> int:
    return 2 * ds.spine + (0 if ds.forward else 1)


def test_office_net_round_trips_through_a_file(office_nets: NetCache, tmp_path: FsPath) -> None:
    net, world = office_nets.get((3, 1, "sensor"))
    save_net(net, tmp_path / "office.net")
    back = load_net(tmp_path / "office.net", world.map_data, RobotConfig())
    assert [record(v) for v in back.vertices] == [record(v) for v in net.vertices]
    assert back.removals() == net.removals()
    assert np.array_equal(back.vertex_length, net.vertex_length)
    assert back.stats() == net.stats()
    assert np.array_equal(back.edge_sonar, net.edge_sonar)
    with pytest.raises(NetMismatchError, match="another map"):
        from planner.world import synthetic_office

        load_net(tmp_path / "office.net", synthetic_office(3, seed=2), RobotConfig())


def test_office_net_records_removals_and_sonar(office_nets: NetCache) -> None:
    net, _ = office_nets.get((4, 2, "sensor"))
    st_ = net.stats()
    assert st_.turns == st_.turns_smoothed + sum(st_.turns_removed.values())
    for r in net.removals():
        assert net.why_removed(turn=r.turn) == (r,)
        assert r.reason and r.detail
    assert len(net.removals()) == sum(st_.turns_removed.values())
    # sensor spines run along walls at w0 = 1 m, inside the sonar range: most run length
    runs = net.edge_kind == EdgeKind.RUN
    covered = float((net.edge_sonar[runs] * net.edge_length[runs]).sum())
    assert covered > 0.5 * float(net.edge_length[runs].sum())
