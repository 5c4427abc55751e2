"""Graph search with a super source and a super sink (thesis VII, reading notes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.query import (
    GoalBound,
    Landmarks,
    SearchResult,
    distances,
    shortest_path,
    shortest_path_arrays,
)
from planner.query.search import (
    SEEDS,
    dijkstra_csr,
    reached_csr,
    reached_from_csr,
    strong_components,
)
from tests.budget import examples

Costs = dict[int, float]
Problem = tuple["Graph", Costs, Costs]
Point2 = tuple[float, float]
GeoProblem = tuple["Graph", list[Point2], Point2, Costs, Costs]


class Graph:
    """A small directed multigraph with edge ids in CSR order."""

    def __init__(self, n: int, edges: list[tuple[int, int, float]]) -> None:
        self.n = n
        order = sorted(range(len(edges)), key=lambda k: edges[k][0])
        self.src = [edges[k][0] for k in order]
        self.dst = [edges[k][1] for k in order]
        self.w = [edges[k][2] for k in order]
        start = [0] * (n + 1)
        for u in self.src:
            start[u + 1] += 1
        for i in range(n):
            start[i + 1] += start[i]
        self.start = start

    def out(self, u: int) -> list[tuple[int, int]]:
        return [(e, self.dst[e]) for e in range(self.start[u], self.start[u + 1])]


def bellman_ford_best(
    g: Graph, sources: dict[int, float], targets: dict[int, float]
) -> float:
    """min over sources s and targets t of init(s) + dist(s, t) + final(t), brute force."""
    dist = [math.inf] * g.n
    for s, c in sources.items():
        dist[s] = min(dist[s], c)
    for _ in range(g.n):
        changed = False
        for e in range(len(g.src)):
            u, v = g.src[e], g.dst[e]
            if dist[u] + g.w[e] < dist[v]:
                dist[v] = dist[u] + g.w[e]
                changed = True
        if not changed:
            break
    return min((dist[t] + c for t, c in targets.items()), default=math.inf)


@st.composite
def problems(draw: st.DrawFn, max_nodes: int = 9) -> Problem:
    n = draw(st.integers(1, max_nodes))
    node = st.integers(0, n - 1)
    cost = st.one_of(st.just(0.0), st.floats(0.0, 10.0, allow_nan=False))
    edges = draw(st.lists(st.tuples(node, node, cost), max_size=3 * n))
    sources = draw(st.dictionaries(node, cost, min_size=1, max_size=n))
    targets = draw(st.dictionaries(node, cost, min_size=1, max_size=n))
    return Graph(n, edges), sources, targets


def _check_result(
    g: Graph, res: SearchResult, sources: dict[int, float], targets: dict[int, float]
) -> None:
    """The result is a walk of the graph from a source to a target costing res.cost."""
    assert res.nodes[0] == res.source and res.nodes[-1] == res.target
    assert res.source in sources and res.target in targets
    assert len(res.edges) == len(res.nodes) - 1
    total = sources[res.source] + targets[res.target]
    for k, e in enumerate(res.edges):
        assert g.src[e] == res.nodes[k] and g.dst[e] == res.nodes[k + 1]
        total += g.w[e]
    assert res.cost == pytest.approx(total, abs=1e-9)


@settings(max_examples=examples(300))
@given(problems())
def test_dijkstra_matches_bellman_ford(problem: Problem) -> None:
    g, sources, targets = problem
    want = bellman_ford_best(g, sources, targets)
    for out_edges, weight in (
        (g.out, g.w.__getitem__),  # functions
        ((np.array(g.start), np.array(g.dst, dtype=np.intp)), np.array(g.w)),  # CSR arrays
    ):
        res = shortest_path(g.n, out_edges, weight, sources, targets)
        if math.isinf(want):
            assert res is None
        else:
            assert res is not None
            assert res.cost == pytest.approx(want, abs=1e-9)
            _check_result(g, res, sources, targets)


@st.composite
def geometric_problems(draw: st.DrawFn) -> GeoProblem:
    """Nodes in the plane, edges costing at least their length, finals at least |t - G|."""
    n = draw(st.integers(2, 10))
    coord = st.floats(0.0, 10.0, allow_nan=False)
    xy = [(draw(coord), draw(coord)) for _ in range(n)]
    goal = (draw(coord), draw(coord))
    node = st.integers(0, n - 1)
    extra = st.floats(0.0, 5.0, allow_nan=False)

    def d(a: tuple[float, float], b: tuple[float, float]) -> float:
        return math.hypot(a[0] - b[0], a[1] - b[1])

    edges = [(u, v, d(xy[u], xy[v]) + draw(extra))
             for u, v in draw(st.lists(st.tuples(node, node), max_size=4 * n))]
    sources = draw(st.dictionaries(node, extra, min_size=1, max_size=3))
    targets = {t: d(xy[t], goal) + x
               for t, x in draw(st.dictionaries(node, extra, min_size=1, max_size=3)).items()}
    return Graph(n, edges), xy, goal, sources, targets


@settings(max_examples=examples(300))
@given(geometric_problems())
def test_astar_with_a_consistent_heuristic_is_optimal(problem: GeoProblem) -> None:
    g, xy, goal, sources, targets = problem
    want = bellman_ford_best(g, sources, targets)

    def h(u: int) -> float:
        return math.hypot(xy[u][0] - goal[0], xy[u][1] - goal[1])

    res = shortest_path(g.n, g.out, g.w.__getitem__, sources, targets, heuristic=h)
    plain = shortest_path(g.n, g.out, g.w.__getitem__, sources, targets)
    if math.isinf(want):
        assert res is None and plain is None
        return
    assert res is not None and plain is not None
    assert res.cost == pytest.approx(want, abs=1e-9)
    _check_result(g, res, sources, targets)
    # The heuristic only prunes: A* never settles more nodes than Dijkstra.
    assert res.expanded <= plain.expanded


def test_super_source_picks_the_cheapest_entry_not_the_nearest() -> None:
    # 0 -> 2 costs 1, 1 -> 2 costs 5; source 0 starts at 10, source 1 at 0.
    g = Graph(3, [(0, 2, 1.0), (1, 2, 5.0)])
    res = shortest_path(3, g.out, g.w.__getitem__, {0: 10.0, 1: 0.0}, {2: 0.0})
    assert res is not None
    assert (res.source, res.cost, res.nodes) == (1, 5.0, (1, 2))


def test_super_sink_counts_final_costs() -> None:
    # Target 1 is reached first (cost 1) but its final cost makes target 2 better.
    g = Graph(3, [(0, 1, 1.0), (1, 2, 1.0)])
    res = shortest_path(3, g.out, g.w.__getitem__, {0: 0.0}, {1: 5.0, 2: 1.0})
    assert res is not None
    assert res.target == 2 and res.cost == 3.0 and res.edges == (0, 1)


def test_a_node_that_is_source_and_target_is_a_one_node_path() -> None:
    g = Graph(2, [(0, 1, 1.0)])
    res = shortest_path(2, g.out, g.w.__getitem__, {0: 2.0}, {0: 3.0, 1: 0.0})
    assert res is not None
    assert res.nodes == (0, 1) and res.cost == 3.0
    res = shortest_path(2, g.out, g.w.__getitem__, {0: 2.0}, {0: 0.5})
    assert res is not None
    assert res.nodes == (0,) and res.edges == () and res.cost == 2.5


def test_unreachable_targets_give_none() -> None:
    g = Graph(3, [(1, 0, 1.0)])
    assert shortest_path(3, g.out, g.w.__getitem__, {0: 0.0}, {1: 0.0, 2: 0.0}) is None


@pytest.mark.parametrize(
    ("sources", "targets", "weights"),
    [
        ({5: 0.0}, {0: 0.0}, [1.0]),  # node outside the graph
        ({0: -1.0}, {1: 0.0}, [1.0]),  # negative initial cost
        ({0: 0.0}, {1: math.nan}, [1.0]),  # non-finite final cost
        ({0: 0.0}, {1: 0.0}, [-1.0]),  # negative edge weight
    ],
)
def test_bad_arguments_are_value_errors(
    sources: dict[int, float], targets: dict[int, float], weights: list[float]
) -> None:
    g = Graph(2, [(0, 1, weights[0])])
    with pytest.raises(ValueError):
        shortest_path(2, g.out, np.array(weights), sources, targets)
    with pytest.raises(ValueError):
        shortest_path(2, g.out, weights.__getitem__, sources, targets)


# --- landmarks (ALT) ---------------------------------------------------------------------------


def _exact_to_sink(g: Graph, targets: dict[int, float]) -> list[float]:
    """Least cost from every node to the super sink, by Bellman-Ford on the reversed graph."""
    return [bellman_ford_best(g, {u: 0.0}, targets) for u in range(g.n)]


@settings(max_examples=examples(200))
@given(problems(max_nodes=12), st.integers(1, 5))
def test_landmark_bounds_are_admissible_and_consistent(problem: Problem, count: int) -> None:
    g, _sources, targets = problem
    marks = Landmarks.build(np.array(g.src), np.array(g.dst), g.w, g.n, count=count)
    assert 1 <= len(marks.nodes) <= count
    h = marks.bounds(targets)
    exact = _exact_to_sink(g, targets)
    for u in range(g.n):
        # a lower bound, and infinite only where no target is reachable
        assert h[u] <= exact[u] + 1e-9 or (math.isinf(h[u]) and math.isinf(exact[u]))
    for e in range(len(g.src)):
        u, v = g.src[e], g.dst[e]
        if math.isfinite(h[v]):
            assert h[u] <= g.w[e] + h[v] + 1e-9
    for t, f in targets.items():
        assert h[t] <= f + 1e-9


@settings(max_examples=examples(200))
@given(problems(max_nodes=12))
def test_astar_with_landmarks_matches_dijkstra(problem: Problem) -> None:
    g, sources, targets = problem
    marks = Landmarks.build(np.array(g.src), np.array(g.dst), g.w, g.n, count=3)
    h = marks.bounds(targets).tolist()
    res = shortest_path(g.n, g.out, g.w.__getitem__, sources, targets, heuristic=h.__getitem__)
    plain = shortest_path(g.n, g.out, g.w.__getitem__, sources, targets)
    if plain is None:
        assert res is None
        return
    assert res is not None
    assert res.cost == pytest.approx(plain.cost, abs=1e-9)
    _check_result(g, res, sources, targets)
    assert res.expanded <= plain.expanded


@settings(max_examples=examples(200))
@given(problems(max_nodes=12), st.booleans())
def test_compiled_search_is_the_plain_one(problem: Problem, with_marks: bool) -> None:
    """:func:`shortest_path_arrays` gives :func:`shortest_path`'s result: nodes, edges,
    cost and settled count (the same queue order)."""
    g, sources, targets = problem
    order = sorted(range(len(g.src)), key=lambda e: g.src[e])
    src = np.array([g.src[e] for e in order], dtype=np.int64)
    dst = np.array([g.dst[e] for e in order], dtype=np.int64)
    w = np.array([g.w[e] for e in order])
    start = np.searchsorted(src, np.arange(g.n + 1)).astype(np.int64)
    h = None
    if with_marks:
        marks = Landmarks.build(src, dst, w, g.n, count=3)
        h = marks.bounds(targets)
    plain = shortest_path(g.n, (start, dst), w, sources, targets,
                          heuristic=None if h is None else h.tolist().__getitem__)
    fast = shortest_path_arrays(start, dst, w, sources, targets, heuristic=h)
    assert fast == plain


@settings(max_examples=examples(200))
@given(problems(max_nodes=12), st.integers(0, 2**31 - 1), st.booleans())
def test_goal_bound_is_its_full_array(problem: Problem, seed: int, with_marks: bool) -> None:
    """A :class:`GoalBound` made as the search goes gives the search of its full array
    (straight line and landmarks, the larger), queue order included."""
    g, sources, targets = problem
    order = sorted(range(len(g.src)), key=lambda e: g.src[e])
    src = np.array([g.src[e] for e in order], dtype=np.int64)
    dst = np.array([g.dst[e] for e in order], dtype=np.int64)
    start = np.searchsorted(src, np.arange(g.n + 1)).astype(np.int64)
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1.0, 1.0, (g.n, 2))
    goal = (float(xy[0, 0]), float(xy[0, 1]))
    # Edges at least as long as their displacement keep the straight line consistent.
    w = np.array([max(g.w[e], float(np.hypot(*(xy[g.dst[e]] - xy[g.src[e]]))))
                  for e in order])
    # and a final cost at least the way left to the goal keeps it admissible.
    targets = {t: max(f, float(np.hypot(*(xy[t] - xy[0])))) for t, f in targets.items()}
    marks = Landmarks.build(src, dst, w, g.n, count=3) if with_marks else None
    full = np.hypot(xy[:, 0] - goal[0], xy[:, 1] - goal[1])
    if marks is not None:
        full = np.maximum(marks.bounds(targets), full)
    bound = GoalBound(xy, goal, 1.0, marks)
    assert bound.values(targets).tolist() == full.tolist()
    lazy = shortest_path_arrays(start, dst, w, sources, targets, heuristic=bound)
    eager = shortest_path_arrays(start, dst, w, sources, targets, heuristic=full)
    assert lazy == eager
    plain = shortest_path(g.n, (start, dst), w, sources, targets)
    assert (lazy is None) == (plain is None)
    if lazy is not None and plain is not None:
        assert lazy.cost == pytest.approx(plain.cost, abs=1e-9)


@settings(max_examples=examples(200))
@given(problems(max_nodes=12), st.integers(1, 5))
def test_landmark_pair_bounds_bound_every_pair(problem: Problem, count: int) -> None:
    """:meth:`Landmarks.between` never exceeds the least cost from a node to another, and
    is infinite only where there is no way."""
    g, _sources, _targets = problem
    marks = Landmarks.build(np.array(g.src), np.array(g.dst), g.w, g.n, count=count)
    nodes = np.arange(g.n, dtype=np.intp)
    lb = marks.between(nodes, nodes)
    assert lb.shape == (g.n, g.n)
    for s in range(g.n):
        for t in range(g.n):
            exact = bellman_ford_best(g, {s: 0.0}, {t: 0.0})
            assert lb[s, t] <= exact + 1e-9 or (math.isinf(lb[s, t]) and math.isinf(exact))
            assert lb[s, t] >= 0.0


@settings(max_examples=examples(200))
@given(problems(max_nodes=12), st.integers(0, 2**31 - 1), st.booleans())
def test_goal_bound_at_some_nodes_is_its_full_array_there(
    problem: Problem, seed: int, with_marks: bool
) -> None:
    """:meth:`GoalBound.at` is :meth:`GoalBound.values` at the nodes asked, and
    :meth:`GoalBound.between` bounds the least cost of every pair where every edge costs
    at least its displacement."""
    g, _sources, targets = problem
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1.0, 1.0, (g.n, 2))
    w = [max(g.w[e], float(np.hypot(*(xy[g.dst[e]] - xy[g.src[e]])))) for e in range(len(g.src))]
    g2 = Graph(g.n, [(g.src[e], g.dst[e], w[e]) for e in range(len(g.src))])
    marks = (Landmarks.build(np.array(g2.src), np.array(g2.dst), g2.w, g2.n, count=3)
             if with_marks else None)
    bound = GoalBound(xy, (float(xy[0, 0]), float(xy[0, 1])), 1.0, marks)
    nodes = rng.permutation(g.n)[: max(1, g.n // 2)].astype(np.intp)
    assert bound.at(nodes, targets).tolist() == bound.values(targets)[nodes].tolist()
    every = np.arange(g.n, dtype=np.intp)
    lb = bound.between(every, every)
    for s in range(g.n):
        for t in range(g.n):
            exact = bellman_ford_best(g2, {s: 0.0}, {t: 0.0})
            assert lb[s, t] <= exact + 1e-9 or (math.isinf(lb[s, t]) and math.isinf(exact))


@settings(max_examples=examples(200))
@given(problems(max_nodes=12), st.booleans())
def test_a_searchs_frontier_bounds_every_node(problem: Problem, with_marks: bool) -> None:
    """After a compiled search that found its path, :meth:`Frontier.lower_bounds` (with
    the heuristic it searched with) never exceeds a node's least cost from the sources, and
    is that cost where the search settled the node."""
    g, sources, targets = problem
    start = np.array(g.start, dtype=np.int64)
    dst = np.array(g.dst, dtype=np.int64)
    w = np.array(g.w)
    h = (Landmarks.build(np.array(g.src), dst, w, g.n, count=3).bounds(targets)
         if with_marks else np.zeros(g.n))
    res = shortest_path_arrays(start, dst, w, sources, targets, heuristic=h)
    assume(res is not None)
    assert res is not None and res.frontier is not None
    nodes = np.arange(g.n, dtype=np.intp)
    lb = res.frontier.lower_bounds(nodes, h)
    for v in range(g.n):
        exact = bellman_ford_best(g, sources, {v: 0.0})
        assert lb[v] <= exact + 1e-9
        if res.frontier.settled[v]:
            assert lb[v] == pytest.approx(exact, abs=1e-9)


def test_compiled_search_refuses_bad_arrays() -> None:
    start, dst = np.array([0, 1, 1]), np.array([1])
    with pytest.raises(ValueError, match="finite and >= 0"):
        shortest_path_arrays(start, dst, np.array([-1.0]), {0: 0.0}, {1: 0.0})
    with pytest.raises(ValueError, match="one entry per edge"):
        shortest_path_arrays(start, dst, np.array([1.0, 2.0]), {0: 0.0}, {1: 0.0})
    with pytest.raises(ValueError, match="one entry per node"):
        shortest_path_arrays(start, dst, np.array([1.0]), {0: 0.0}, {1: 0.0},
                             heuristic=np.zeros(3))
    with pytest.raises(ValueError):
        shortest_path_arrays(start, dst, np.array([1.0]), {5: 0.0}, {1: 0.0})


def test_landmarks_bound_a_ring_exactly() -> None:
    # A one-way ring: from node u to the target the way is all the way round. With the
    # target among the landmarks (here every node is one) the bound is the exact distance.
    n = 12
    g = Graph(n, [(u, (u + 1) % n, 1.0) for u in range(n)])
    marks = Landmarks.build(np.array(g.src), np.array(g.dst), g.w, n, count=n)
    assert sorted(marks.nodes) == list(range(n))
    h = marks.bounds({0: 0.0})
    assert h.tolist() == pytest.approx([(n - u) % n for u in range(n)])


def test_distances_match_bellman_ford() -> None:
    g = Graph(5, [(0, 1, 2.0), (1, 2, 1.0), (0, 2, 4.0), (3, 4, 1.0)])
    d = distances(g.n, g.out, g.w, {0: 0.5})
    assert d.tolist() == [0.5, 2.5, 3.5, math.inf, math.inf]


def test_landmarks_reject_bad_weights() -> None:
    with pytest.raises(ValueError, match="finite and >= 0"):
        Landmarks.build(np.array([0]), np.array([1]), [-1.0], 2)
    with pytest.raises(ValueError, match="count"):
        Landmarks.build(np.array([0]), np.array([1]), [1.0], 2, count=0)


# --- the landmarks' compiled searches against the plain ones -----------------------------------


@st.composite
def random_graphs(draw: st.DrawFn) -> Graph:
    """Graphs of up to 60 nodes with many equal-cost routes (weights on a coarse grid) and
    many that differ by rounding only (weights of arbitrary bits), duplicates and loops."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 61))
    m = int(rng.integers(0, 4 * n + 1))
    u, v = rng.integers(0, n, m), rng.integers(0, n, m)
    coarse = draw(st.booleans())
    w = rng.integers(0, 4, m) * 0.5 if coarse else rng.uniform(0.0, 3.0, m)
    return Graph(n, [(int(a), int(b), float(c)) for a, b, c in zip(u, v, w, strict=True)])


def _csr_of(g: Graph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.array(g.start, dtype=np.int64), np.array(g.dst, dtype=np.int64),
            np.array(g.w, dtype=float))


def _plain_landmarks(g: Graph, count: int) -> tuple[list[int], list[list[float]],
                                                    list[list[float]]]:
    """The landmark selection of :meth:`Landmarks.build` written with the plain search
    (:func:`distances`) and plain walks, as the reference of the compiled one."""
    rev = Graph(g.n, list(zip(g.dst, g.src, g.w, strict=True)))

    def reach(h: Graph, s: int) -> set[int]:
        return {u for u, d in enumerate(distances(h.n, h.out, h.w, {s: 0.0})) if d < math.inf}

    seeds = sorted(set(np.linspace(0, g.n - 1, SEEDS).astype(int).tolist()))
    core: set[int] = set()
    seed = 0
    for u in seeds:
        if u in core:
            continue
        if 2 * len(core) > g.n:
            break
        part = reach(g, u) & reach(rev, u)
        if len(part) > len(core):
            core, seed = part, u
    d_seed = distances(g.n, g.out, g.w, {seed: 0.0}).tolist()
    extra = [(b, a, c) for a, b, c in zip(g.src, g.dst, g.w, strict=True)
             if not (a in core and b in core)]
    fwd = Graph(g.n, list(zip(g.src, g.dst, g.w, strict=True)) + extra)
    bwd = Graph(g.n, [(b, a, c) for a, b, c in zip(fwd.src, fwd.dst, fwd.w, strict=True)])
    nodes: list[int] = []
    d_from: list[list[float]] = []
    d_to: list[list[float]] = []
    score = [d_seed[u] if u in core else -1.0 for u in range(g.n)]
    for _ in range(min(count, len(core))):
        if nodes:
            score = [min(d[u] for d in d_from) if u in core and u not in nodes else -1.0
                     for u in range(g.n)]
        node = int(np.argmax(score))
        if score[node] < 0.0:
            break
        nodes.append(node)
        d_from.append(distances(fwd.n, fwd.out, fwd.w, {node: 0.0}).tolist())
        d_to.append(distances(bwd.n, bwd.out, bwd.w, {node: 0.0}).tolist())
    return nodes, d_from, d_to


@settings(max_examples=examples(60))
@given(random_graphs())
def test_compiled_dijkstra_gives_the_plain_distances_bit_for_bit(g: Graph) -> None:
    start, dst, w = _csr_of(g)
    for s in range(min(g.n, 8)):
        plain = distances(g.n, g.out, g.w, {s: 0.0})
        assert dijkstra_csr(start, dst, w, s).tolist() == plain.tolist()
        assert reached_csr(start, dst, s).tolist() == np.isfinite(plain).tolist()


@settings(max_examples=examples(60))
@given(random_graphs(), st.integers(1, 6))
def test_landmarks_are_those_of_the_plain_searches(g: Graph, count: int) -> None:
    marks = Landmarks.build(np.array(g.src), np.array(g.dst), g.w, g.n, count=count)
    nodes, d_from, d_to = _plain_landmarks(g, count)
    assert list(marks.nodes) == nodes
    assert marks.d_from.tolist() == d_from
    assert marks.d_to.tolist() == d_to


@settings(max_examples=examples(60))
@given(st.integers(1, 25).flatmap(lambda n: st.tuples(
    st.just(n), st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)),
                         max_size=3 * n))))
def test_strong_components_are_the_mutually_reached_nodes(graph: tuple[int, list[tuple[int, int]]]
                                                          ) -> None:
    """On random directed graphs (loops and repeated edges allowed): two nodes share a
    component label exactly when each is reached from the other, and the labels run from
    0 without a gap."""
    n, edges = graph
    src = np.array([u for u, _ in edges], dtype=np.int64)
    dst = np.array([v for _, v in edges], dtype=np.int64)
    order = np.argsort(src, kind="stable")
    start = np.zeros(n + 1, dtype=np.int64)
    np.add.at(start, src + 1, 1)
    start = np.cumsum(start)
    heads = dst[order]
    labels = strong_components(start, heads)
    reach = np.array([reached_from_csr(start, heads, np.array([u], dtype=np.int64))
                      for u in range(n)])
    mutual = reach & reach.T
    assert np.array_equal(labels[:, None] == labels[None, :], mutual)
    assert set(labels.tolist()) == set(range(int(labels.max()) + 1))
