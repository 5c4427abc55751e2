"""Graph search (thesis VII): one Dijkstra / A* from a super source to a super sink.

Procedure Graph Search runs one Dijkstra per candidate entry ``S1`` and stops each at the
first exit ``G1`` it reaches. The reading notes replace the loop by a single search on the
graph extended by two auxiliary nodes: a *super source* joined to every source node by an
edge whose weight is that node's initial cost (``S -> S0 -> S1``), and a *super sink*
joined from every target node by an edge whose weight is its final cost
(``G1 -> G0 -> G``). The shortest super-source-to-super-sink path is the least expensive
candidate solution path of the thesis, found in one search.

As in networkx the cost is an argument: ``weight`` is a function of the edge id (or an
array indexed by it), ``out_edges`` a function of the node (or the CSR arrays
``(edge_start, edge_dst)``, edges of node ``u`` being ``edge_start[u] .. edge_start[u+1]-1``).

With a ``heuristic`` the search is A*. It must be *admissible and consistent*:
``h(u) <= w(e) + h(v)`` for every edge ``e = u -> v`` and ``h(t) <= final(t)`` for every
target ``t`` (``h`` of the super sink is 0). Then every node is settled once with its
exact distance and the first time the super sink is taken from the queue its distance is
optimal. An inconsistent heuristic gives no guarantee; it is not detected.

Landmarks (ALT)
---------------
:class:`Landmarks` holds exact distances from and to a few landmark nodes, computed once
per graph and weight (Goldberg and Harrelson's ALT). For a node ``n``, a landmark ``L``
and a target ``t`` with final cost ``f_t``, the triangle inequality gives
``d(n, t) >= d(L, t) - d(L, n)`` and ``d(n, t) >= d(n, L) - d(t, L)``, so with
``A_L = min_t (d(L, t) + f_t)`` and ``B_L = max_t (d(t, L) - f_t)``::

    h(n) = max(0, max_L (A_L - d(L, n)), max_L (d(n, L) - B_L))

is a lower bound on the cost from ``n`` to the super sink. It is consistent (each term
changes along an edge ``u -> v`` by at most its weight, since ``d(L, v) <= d(L, u) + w``
and ``d(u, L) <= w + d(v, L)``) and ``h(t) <= f_t`` at every target. Unreachable pairs
are handled by the same inequalities: a node that ``L`` reaches while ``L`` reaches no
target cannot reach a target (``h = inf``); a term whose landmark distances are both
infinite says nothing.

Compiled. :func:`shortest_path_arrays` is the same search (the same queue order, so the
same result and settled count) compiled on CSR arrays (:func:`planner.query.search.astar_csr`),
for a large graph searched often; its heuristic is an array, or a :class:`GoalBound` (the
straight-line and landmark bounds above) computed only at the nodes the search reaches.
The landmarks' distances are measured by :func:`planner.query.search.dijkstra_csr`, the
plain :func:`distances` compiled (the same sums, so the same values).

Costs must be non-negative and finite: edge weights, initial and final costs. (Negative
initial costs would be harmless, negative final costs would not; both are refused alike.)
"""

from __future__ import annotations

import contextlib
import heapq
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.geometry import FloatArray

OutEdges = Callable[[int], Iterable[tuple[int, int]]]
"""``out_edges(u)`` yields ``(edge_id, v)`` for every edge ``u -> v``."""

Weight = Callable[[int], float]
"""``weight(edge_id)``: the cost of an edge (>= 0)."""

Heuristic = Callable[[int], float]
"""``heuristic(u)``: a lower bound on the cost from ``u`` to the super sink."""


@dataclass(frozen=True)
class Frontier:
    """What a search that found its path knows of every node when it stops.

    With a consistent heuristic ``h``, a node the search did not settle has
    ``g(n) + h(n) >= cost`` (it would have been settled before the path otherwise), so its
    least cost from the sources is at least ``cost - h(n)``; a settled node's is exact.

    Attributes
    ----------
    dist
        Per node, the least cost from the sources found (exact where ``settled``).
    settled
        Per node, whether the search settled it.
    cost
        The cost of the path the search found.
    """

    dist: FloatArray
    settled: NDArray[np.bool_]
    cost: float

    def lower_bounds(self, nodes: NDArray[np.intp], h: FloatArray) -> FloatArray:
        """A lower bound on the least cost from the sources to each of ``nodes``, given
        the search's heuristic ``h`` there."""
        out: FloatArray = np.where(self.settled[nodes], self.dist[nodes], self.cost - h)
        return out


@dataclass(frozen=True)
class SearchResult:
    """The least expensive super-source-to-super-sink path.

    Attributes
    ----------
    nodes
        The graph nodes from the chosen source to the chosen target (at least one).
    edges
        The edge ids between them (``len(nodes) - 1``).
    source, target
        The chosen source and target node (``nodes[0]`` and ``nodes[-1]``).
    cost
        Initial cost of the source + edge weights + final cost of the target.
    expanded
        Number of nodes settled (taken from the queue for good).
    frontier
        What the compiled search knows of every node when it stops (``None`` from the
        plain search); not part of the result's equality.
    """

    nodes: tuple[int, ...]
    edges: tuple[int, ...]
    source: int
    target: int
    cost: float
    expanded: int
    frontier: Frontier | None = field(default=None, compare=False, repr=False)


def _csr_out_edges(edge_start: NDArray[np.integer], edge_dst: NDArray[np.integer]) -> OutEdges:
    """``out_edges`` of CSR arrays; slices are converted per expanded node only."""
    start = np.asarray(edge_start)
    dst = np.asarray(edge_dst)

    def out(u: int) -> Iterable[tuple[int, int]]:
        lo, hi = int(start[u]), int(start[u + 1])
        return zip(range(lo, hi), dst[lo:hi].tolist(), strict=True)

    return out


def _check_costs(costs: Mapping[int, float], n_nodes: int, what: str) -> None:
    for node, c in costs.items():
        if not 0 <= int(node) < n_nodes:
            raise ValueError(f"{what} node {node} is not a node of a graph of {n_nodes}")
        if not (math.isfinite(c) and c >= 0.0):
            raise ValueError(f"{what} cost of node {node} must be finite and >= 0, got {c!r}")


def shortest_path(
    n_nodes: int,
    out_edges: OutEdges | tuple[NDArray[np.integer], NDArray[np.integer]],
    weight: Weight | Sequence[float] | NDArray[np.floating],
    sources: Mapping[int, float],
    targets: Mapping[int, float],
    *,
    heuristic: Heuristic | None = None,
) -> SearchResult | None:
    """Least expensive path from a super source over ``sources`` to a super sink.

    Parameters
    ----------
    n_nodes
        Number of graph nodes (ids ``0 .. n_nodes - 1``).
    out_edges
        ``out_edges(u)`` yielding ``(edge_id, v)``, or the CSR arrays
        ``(edge_start, edge_dst)`` (``edge_start`` has ``n_nodes + 1`` entries).
    weight
        ``weight(edge_id)`` or a sequence / array indexed by edge id; values >= 0.
    sources
        Source node -> initial cost (>= 0): the super source's edge weights.
    targets
        Target node -> final cost (>= 0): the weights of the edges into the super sink.
    heuristic
        Admissible, consistent lower bound on the cost to the super sink (A*);
        ``None`` for Dijkstra.

    Returns
    -------
    SearchResult or None
        The optimal path; ``None`` when no target is reachable from any source.

    Raises
    ------
    ValueError
        For a node id outside the graph, or a negative or non-finite cost (edge weights
        are checked when relaxed, or all at once when given as an array).
    """
    if n_nodes < 0:
        raise ValueError(f"n_nodes must be >= 0, got {n_nodes!r}")
    _check_costs(sources, n_nodes, "source")
    _check_costs(targets, n_nodes, "target")
    if isinstance(out_edges, tuple):
        edge_start, edge_dst = out_edges
        if np.asarray(edge_start).shape[0] != n_nodes + 1:
            raise ValueError("edge_start must have n_nodes + 1 entries")
        out = _csr_out_edges(edge_start, edge_dst)
    else:
        out = out_edges
    w: Weight
    if callable(weight):
        w = weight
        check_weights = True
    else:
        arr = np.asarray(weight, dtype=float)
        if arr.size and not (np.all(np.isfinite(arr)) and float(arr.min()) >= 0.0):
            raise ValueError("edge weights must be finite and >= 0")
        w = arr.tolist().__getitem__
        check_weights = False
    h: Heuristic = heuristic if heuristic is not None else (lambda _u: 0.0)

    sink = n_nodes  # the super sink's id; the super source needs none
    dist: dict[int, float] = {}
    pred: dict[int, tuple[int, int]] = {}  # node -> (previous node, edge id); sources absent
    heap: list[tuple[float, float, int]] = []
    for node, c in sources.items():
        u = int(node)
        c = float(c)
        if c < dist.get(u, math.inf):
            dist[u] = c
            heapq.heappush(heap, (c + h(u), c, u))
    best_target = -1
    settled: set[int] = set()
    while heap:
        _f, g, u = heapq.heappop(heap)
        if u == sink:
            if best_target < 0 or g > dist[sink]:
                continue
            return _result(pred, best_target, dist[sink], len(settled))
        if u in settled or g > dist[u]:
            continue
        settled.add(u)
        final = targets.get(u)
        if final is not None:
            total = g + float(final)
            if total < dist.get(sink, math.inf):
                dist[sink] = total
                best_target = u
                heapq.heappush(heap, (total, total, sink))
        for e, v in out(u):
            we = float(w(e))
            if check_weights and not (we >= 0.0 and math.isfinite(we)):
                raise ValueError(f"weight of edge {e} must be finite and >= 0, got {we!r}")
            gv = g + we
            if gv < dist.get(v, math.inf) and v not in settled:
                dist[v] = gv
                pred[v] = (u, e)
                heapq.heappush(heap, (gv + h(v), gv, v))
    return None


@dataclass(frozen=True)
class GoalBound:
    """A heuristic made as the search reaches nodes: ``h(n) = max(c_min |xy[n] - goal|,
    marks.bounds(targets)[n])`` (the landmark term only with ``marks``), consistent when
    every edge costs at least ``c_min`` times the displacement it makes.

    Attributes
    ----------
    xy
        Node positions ``(N, 2)`` [m].
    goal
        The goal point ``(x, y)`` [m].
    c_min
        Least cost per metre.
    marks
        The graph's landmarks, or None.
    """

    xy: FloatArray
    goal: tuple[float, float]
    c_min: float
    marks: Landmarks | None = None

    def values(self, targets: Mapping[int, float]) -> FloatArray:
        """The bound at every node, for ``targets`` (node -> final cost)."""
        h = self.c_min * np.hypot(self.xy[:, 0] - self.goal[0], self.xy[:, 1] - self.goal[1])
        if self.marks is not None:
            h = np.maximum(self.marks.bounds(targets), h)
        return h

    def at(self, nodes: NDArray[np.intp], targets: Mapping[int, float]) -> FloatArray:
        """:meth:`values` at ``nodes`` only."""
        xy = self.xy[nodes]
        h = self.c_min * np.hypot(xy[:, 0] - self.goal[0], xy[:, 1] - self.goal[1])
        if self.marks is not None:
            h = np.maximum(self.marks.bounds(targets, nodes), h)
        return np.asarray(h, dtype=float)

    def between(self, sources: NDArray[np.intp], targets: NDArray[np.intp]) -> FloatArray:
        """A lower bound on the least cost from each of ``sources`` to each of
        ``targets`` ``(S, T)``: ``c_min`` times the displacement, and the landmarks'
        (:meth:`Landmarks.between`), the larger."""
        a, b = self.xy[sources], self.xy[targets]
        h = self.c_min * np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
        if self.marks is not None:
            h = np.maximum(self.marks.between(sources, targets), h)
        return np.asarray(h, dtype=float)


def shortest_path_arrays(
    edge_start: NDArray[np.integer],
    edge_dst: NDArray[np.integer],
    weight: NDArray[np.floating],
    sources: Mapping[int, float],
    targets: Mapping[int, float],
    *,
    heuristic: NDArray[np.floating] | GoalBound | None = None,
) -> SearchResult | None:
    """:func:`shortest_path` on CSR arrays with the weights as an array, compiled
    (:func:`planner.query.search.astar_csr`): the same search, queue order included, so the
    same result. For large graphs searched often (the query planner's net).

    ``heuristic``: one value per node, or a :class:`GoalBound` evaluated only at the nodes
    the search reaches (the same values as its full array, at a fraction of the cost on
    a large graph). The weights are checked here (finite, >= 0) like the costs.
    """
    start = np.ascontiguousarray(edge_start, dtype=np.int64)
    dst = np.ascontiguousarray(edge_dst, dtype=np.int64)
    n_nodes = start.shape[0] - 1
    if n_nodes < 0:
        raise ValueError("edge_start needs n_nodes + 1 entries")
    w = np.ascontiguousarray(weight, dtype=float)
    if w.shape != dst.shape:
        raise ValueError("weight must have one entry per edge")
    if w.size and not (np.all(np.isfinite(w)) and float(w.min()) >= 0.0):
        raise ValueError("edge weights must be finite and >= 0")
    _check_costs(sources, n_nodes, "source")
    _check_costs(targets, n_nodes, "target")
    none = np.zeros(0)
    xy, gx, gy, c_min = np.zeros((n_nodes, 2)), 0.0, 0.0, 0.0
    d_from, d_to, a_l, b_l = np.zeros((0, n_nodes)), np.zeros((0, n_nodes)), none, none
    if isinstance(heuristic, GoalBound):
        h = none
        xy = np.ascontiguousarray(heuristic.xy, dtype=float)
        if xy.shape != (n_nodes, 2):
            raise ValueError("the bound's positions must be one (x, y) per node")
        gx, gy = float(heuristic.goal[0]), float(heuristic.goal[1])
        c_min = float(heuristic.c_min)
        marks = heuristic.marks
        if marks is not None and marks.nodes and targets:
            d_from, d_to = marks.d_from, marks.d_to
            a_l, b_l = marks.terms(targets)
    else:
        h = (np.zeros(n_nodes) if heuristic is None
             else np.ascontiguousarray(heuristic, dtype=float))
        if h.shape != (n_nodes,):
            raise ValueError("heuristic must have one entry per node")
    final = np.full(n_nodes, np.nan)
    for node, c in targets.items():
        final[int(node)] = float(c)
    src = np.fromiter((int(u) for u in sources), dtype=np.int64, count=len(sources))
    src_cost = np.fromiter((float(c) for c in sources.values()), dtype=float,
                           count=len(sources))
    target, cost, expanded, pred_node, pred_edge, dist, settled = astar_csr(
        start, dst, w, src, src_cost, final, h, xy, gx, gy, c_min, d_from, d_to, a_l, b_l)
    if target < 0:
        return None
    nodes = [int(target)]
    edges: list[int] = []
    while pred_node[nodes[-1]] >= 0:
        edges.append(int(pred_edge[nodes[-1]]))
        nodes.append(int(pred_node[nodes[-1]]))
    nodes.reverse()
    edges.reverse()
    return SearchResult(tuple(nodes), tuple(edges), nodes[0], int(target), float(cost),
                        int(expanded), Frontier(dist[:n_nodes], settled, float(cost)))


def distances(
    n_nodes: int,
    out_edges: OutEdges,
    weight: Sequence[float],
    sources: Mapping[int, float],
) -> FloatArray:
    """Exact least cost from the ``sources`` (node -> initial cost) to every node (Dijkstra).

    ``weight`` must be checked (finite, >= 0) by the caller; unreachable nodes get ``inf``.
    """
    adj = [[(v, weight[e]) for e, v in out_edges(u)] for u in range(n_nodes)]
    return _dijkstra(adj, sources)


#: Seed nodes tried when looking for the largest strongly connected part.
SEEDS = 8


@dataclass(frozen=True)
class Landmarks:
    """Exact distances from (``d_from[i, n] = d(L_i, n)``) and to (``d_to[i, n] =
    d(n, L_i)``) landmark nodes ``nodes[i]``: the ALT lower bounds (module docstring)."""

    nodes: tuple[int, ...]
    d_from: FloatArray
    d_to: FloatArray

    @classmethod
    def build(
        cls,
        edge_src: NDArray[np.integer],
        edge_dst: NDArray[np.integer],
        weight: Sequence[float] | NDArray[np.floating],
        n_nodes: int,
        count: int = 8,
    ) -> Landmarks:
        """Pick ``count`` landmarks by farthest-point selection and measure their distances.

        Parameters
        ----------
        edge_src, edge_dst
            Tail and head of every edge (edge id = position).
        weight
            Edge weights (finite, >= 0).
        n_nodes
            Number of nodes.
        count
            Number of landmarks (>= 1; fewer when the graph has fewer nodes).

        The landmarks lie in the largest strongly connected part of the graph among those
        of a few seed nodes (the nodes a seed reaches and is reached from): the first is the
        node of that part farthest from its seed, each next one the node whose least distance from
        the landmarks so far is largest. Their distances are measured in the graph with the
        edges that touch nodes outside that part added reversed: lower distances, so valid
        (weaker) bounds, and finite ones for the lead-ins and dead ends around the part.
        Every search is a compiled kernel on CSR arrays (:func:`dijkstra_csr`,
        :func:`reached_csr`); the searches to the landmarks run on a second thread.
        """
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count!r}")
        w = np.asarray(weight, dtype=float)
        src = np.asarray(edge_src, dtype=np.intp)
        dst = np.asarray(edge_dst, dtype=np.intp)
        if not (src.shape == dst.shape == w.shape):
            raise ValueError("edge_src, edge_dst and weight must have one entry per edge")
        if w.size and not (np.all(np.isfinite(w)) and float(w.min()) >= 0.0):
            raise ValueError("edge weights must be finite and >= 0")
        if n_nodes == 0:
            empty = np.zeros((0, 0))
            return cls((), empty, empty)
        fwd = _csr(src, dst, w, n_nodes)
        rev = _csr(dst, src, w, n_nodes)
        # Landmarks only help where they reach and are reached: pick them in the largest
        # strongly connected part that one of a few seeds lies in.
        seeds = np.unique(np.linspace(0, n_nodes - 1, SEEDS).astype(np.intp)).tolist()
        core = np.zeros(n_nodes, dtype=bool)
        seed = 0
        for u in seeds:
            if core[u]:
                continue  # the part of this seed is already known
            if 2 * int(core.sum()) > n_nodes:
                break  # a part with more than half of the nodes is the largest
            part = reached_csr(fwd[0], fwd[1], u) & reached_csr(rev[0], rev[1], u)
            if part.sum() > core.sum():
                core, seed = part, u
        score = np.where(core, dijkstra_csr(*fwd, seed), -1.0)
        # Distances in a graph with more edges are lower, so the bounds stay valid; the
        # edges touching nodes outside the core, reversed, let the landmarks reach the
        # lead-ins of that part and be reached from its dead ends (where the sources and
        # targets of a query lie), instead of giving no bound there at all.
        rim = ~(core[src] & core[dst])
        if rim.any():
            w2 = np.r_[w, w[rim]]
            fwd = _csr(np.r_[src, dst[rim]], np.r_[dst, src[rim]], w2, n_nodes)
            rev = _csr(np.r_[dst, src[rim]], np.r_[src, dst[rim]], w2, n_nodes)
        nodes: list[int] = []
        d_from: list[FloatArray] = []
        nearest = np.full(n_nodes, math.inf)
        # The next landmark depends on the distances from the ones so far only, so the
        # searches towards them (the compiled kernel releases the GIL) run on a second
        # core while the selection goes on, unless numba is held to one thread.
        with ThreadPoolExecutor(max_workers=1) if numba.get_num_threads() > 1 else (
                contextlib.nullcontext()) as pool:
            to: list[Future[FloatArray] | FloatArray] = []
            for _ in range(min(count, int(core.sum()))):
                if nodes:
                    score = np.where(core, nearest, -1.0)
                    score[nodes] = -1.0
                node = int(np.argmax(score))
                if score[node] < 0.0:
                    break
                nodes.append(node)
                to.append(dijkstra_csr(*rev, node) if pool is None
                          else pool.submit(dijkstra_csr, *rev, node))
                d_from.append(dijkstra_csr(*fwd, node))
                nearest = np.minimum(nearest, d_from[-1])
            d_to = [d if isinstance(d, np.ndarray) else d.result() for d in to]
        return cls(tuple(nodes), np.array(d_from), np.array(d_to))

    def terms(self, targets: Mapping[int, float]) -> tuple[FloatArray, FloatArray]:
        """``A_L`` and ``B_L`` of the module docstring for ``targets`` (node -> final
        cost), one per landmark."""
        t = np.fromiter(targets.keys(), dtype=np.intp, count=len(targets))
        f = np.fromiter(targets.values(), dtype=float, count=len(targets))
        with np.errstate(invalid="ignore"):
            a = (self.d_from[:, t] + f).min(axis=1)
            b = (self.d_to[:, t] - f).max(axis=1)
        return a, b

    def bounds(self, targets: Mapping[int, float],
               nodes: NDArray[np.intp] | None = None) -> FloatArray:
        """``h(n)`` for every node (or for ``nodes``): a consistent lower bound on the
        cost from ``n`` to the super sink over ``targets`` (node -> final cost), ``inf``
        where no target is reachable (module docstring)."""
        n = self.d_from.shape[1] if self.d_from.ndim == 2 else 0
        if nodes is not None:
            n = int(nodes.shape[0])
        if not self.nodes or not targets:
            return np.zeros(n)
        a, b = self.terms(targets)
        d_from = self.d_from if nodes is None else self.d_from[:, nodes]
        d_to = self.d_to if nodes is None else self.d_to[:, nodes]
        with np.errstate(invalid="ignore"):
            # inf - inf is NaN: a term that says nothing, which fmax skips.
            h = np.fmax.reduce(a[:, None] - d_from, axis=0)
            h = np.fmax(h, np.fmax.reduce(d_to - b[:, None], axis=0))
        return np.fmax(h, 0.0)

    def between(self, sources: NDArray[np.intp], targets: NDArray[np.intp]) -> FloatArray:
        """A lower bound on the least cost from each of ``sources`` to each of ``targets``
        ``(S, T)``, by the triangle inequality through every landmark ``L``: ``d(s, t) >=
        d(L, t) - d(L, s)`` and ``d(s, t) >= d(s, L) - d(t, L)`` (``inf`` where ``t``
        cannot be reached from ``s``; a term of two infinite distances says nothing)."""
        shape = (int(sources.shape[0]), int(targets.shape[0]))
        if not self.nodes or 0 in shape:
            return np.zeros(shape)
        with np.errstate(invalid="ignore"):
            via_from = self.d_from[:, None, targets] - self.d_from[:, sources, None]
            via_to = self.d_to[:, sources, None] - self.d_to[:, None, targets]
            h = np.fmax(np.fmax.reduce(via_from, axis=0), np.fmax.reduce(via_to, axis=0))
        return np.fmax(h, 0.0)


_Weighted = list[list[tuple[int, float]]]
"""Per node, its out-edges as ``(head, weight)``."""


def _dijkstra(adj: _Weighted, sources: Mapping[int, float]) -> FloatArray:
    """:func:`distances` on weighted lists (the landmarks' many runs use them directly)."""
    dist = [math.inf] * len(adj)
    heap: list[tuple[float, int]] = []
    for node, c in sources.items():
        if c < dist[node]:
            dist[node] = c
            heap.append((c, node))
    heapq.heapify(heap)
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        g, u = pop(heap)
        if g > dist[u]:
            continue
        for v, we in adj[u]:
            gv = g + we
            if gv < dist[v]:
                dist[v] = gv
                push(heap, (gv, v))
    return np.array(dist, dtype=float)


def _result(
    pred: Mapping[int, tuple[int, int]], target: int, cost: float, expanded: int
) -> SearchResult:
    nodes = [target]
    edges: list[int] = []
    while nodes[-1] in pred:
        u, e = pred[nodes[-1]]
        nodes.append(u)
        edges.append(e)
    nodes.reverse()
    edges.reverse()
    return SearchResult(tuple(nodes), tuple(edges), nodes[0], target, cost, expanded)



_Csr = tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]
"""A weighted graph as CSR arrays ``(edge_start, edge_dst, weight)``."""


def _csr(src: NDArray[np.intp], dst: NDArray[np.intp], w: FloatArray, n_nodes: int) -> _Csr:
    """The edges ``src -> dst`` of weight ``w`` as CSR arrays (for the compiled searches)."""
    order = np.argsort(src, kind="stable")
    start = np.searchsorted(src[order], np.arange(n_nodes + 1)).astype(np.int64)
    return (start, np.ascontiguousarray(dst[order], dtype=np.int64),
            np.ascontiguousarray(w[order], dtype=float))


@njit(cache=True, nogil=True)
def dijkstra_csr(edge_start: np.ndarray, edge_dst: np.ndarray, weight: np.ndarray,
                 source: int) -> np.ndarray:
    """Least cost from ``source`` to every node on CSR arrays (``inf``: not reached);
    :func:`planner.query.search.distances` compiled, the same sums, hence the same values:
    a node's distance is the least ``d(u) + w`` over its settled predecessors, whatever the
    order they are met in."""
    n = edge_start.shape[0] - 1
    dist = np.full(n, np.inf)
    dist[source] = 0.0
    heap = [(0.0, np.int64(source))]
    while len(heap) > 0:
        g, u = heapq.heappop(heap)
        if g > dist[u]:
            continue
        for e in range(edge_start[u], edge_start[u + 1]):
            v = edge_dst[e]
            gv = g + weight[e]
            if gv < dist[v]:
                dist[v] = gv
                heapq.heappush(heap, (gv, v))
    return dist


@njit(cache=True, nogil=True)
def strong_components(edge_start: np.ndarray, edge_dst: np.ndarray) -> np.ndarray:
    """The strongly connected component of every node of a CSR graph (labels from 0): two
    nodes have one label exactly when each is reached from the other. Tarjan's algorithm
    with explicit stacks (no recursion: the graphs have hundreds of thousands of
    nodes)."""
    n = edge_start.shape[0] - 1
    index = np.full(n, -1, dtype=np.int64)
    low = np.zeros(n, dtype=np.int64)
    label = np.full(n, -1, dtype=np.int64)
    on_stack = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n, dtype=np.int64)  # Tarjan's stack of open nodes
    call = np.empty(n, dtype=np.int64)  # the walk's path: a node ...
    next_e = np.empty(n, dtype=np.int64)  # ... and its next out-edge to follow
    counter = 0
    top = 0
    labels = 0
    for root in range(n):
        if index[root] >= 0:
            continue
        depth = 0
        call[0] = root
        next_e[0] = edge_start[root]
        index[root] = low[root] = counter
        counter += 1
        stack[top] = root
        top += 1
        on_stack[root] = True
        while depth >= 0:
            u = call[depth]
            e = next_e[depth]
            if e < edge_start[u + 1]:
                next_e[depth] = e + 1
                v = edge_dst[e]
                if index[v] < 0:
                    index[v] = low[v] = counter
                    counter += 1
                    stack[top] = v
                    top += 1
                    on_stack[v] = True
                    depth += 1
                    call[depth] = v
                    next_e[depth] = edge_start[v]
                elif on_stack[v]:
                    low[u] = min(low[u], index[v])
                continue
            # Every edge of u followed: u closes its component if it is its root.
            if low[u] == index[u]:
                while True:
                    top -= 1
                    w = stack[top]
                    on_stack[w] = False
                    label[w] = labels
                    if w == u:
                        break
                labels += 1
            depth -= 1
            if depth >= 0:
                parent = call[depth]
                low[parent] = min(low[parent], low[u])
    return label


@njit(cache=True, nogil=True)
def reached_from_csr(edge_start: np.ndarray, edge_dst: np.ndarray, seeds: np.ndarray
                     ) -> np.ndarray:
    """The nodes a walk from any of ``seeds`` reaches on CSR arrays (the seeds included)."""
    seen = np.zeros(edge_start.shape[0] - 1, dtype=np.bool_)
    extend_reached(edge_start, edge_dst, seen, seeds)
    return seen


@njit(cache=True, nogil=True)
def extend_reached(edge_start: np.ndarray, edge_dst: np.ndarray, seen: np.ndarray,
                   seeds: np.ndarray) -> None:
    """Mark in ``seen`` every node a walk from any of ``seeds`` reaches on CSR arrays (the
    seeds included), walking only nodes not marked yet: ``seen`` marked from earlier seeds
    grows to the nodes of all of them. A depth-first walk with an explicit stack."""
    n = edge_start.shape[0] - 1
    todo = np.empty(n + seeds.shape[0], dtype=np.int64)
    top = 0
    for k in range(seeds.shape[0]):
        u = seeds[k]
        if not seen[u]:
            seen[u] = True
            todo[top] = u
            top += 1
    while top > 0:
        top -= 1
        u = todo[top]
        for e in range(edge_start[u], edge_start[u + 1]):
            v = edge_dst[e]
            if not seen[v]:
                seen[v] = True
                todo[top] = v
                top += 1


@njit(cache=True, nogil=True)
def reached_csr(edge_start: np.ndarray, edge_dst: np.ndarray, start: int) -> np.ndarray:
    """The nodes a walk from ``start`` reaches on CSR arrays (``start`` included)."""
    seeds = np.empty(1, dtype=np.int64)
    seeds[0] = start
    return reached_from_csr(edge_start, edge_dst, seeds)


@njit(cache=True, nogil=True)
def _heuristic(v: int, h_given: np.ndarray, xy: np.ndarray, gx: float, gy: float,
               c_min: float, d_from: np.ndarray, d_to: np.ndarray, a_l: np.ndarray,
               b_l: np.ndarray) -> float:
    """``h_given[v]`` when given, else the larger of ``c_min |xy[v] - g|`` and the landmark
    bound of ``planner.query.search.Landmarks.bounds`` (``a_l``, ``b_l``: its ``A_L``, ``B_L``;
    terms of two infinite distances say nothing)."""
    if h_given.shape[0] > 0:
        return h_given[v]
    h = 0.0
    for k in range(a_l.shape[0]):
        x = a_l[k] - d_from[k, v]
        if x > h:
            h = x
        y = d_to[k, v] - b_l[k]
        if y > h:
            h = y
    e = c_min * math.hypot(xy[v, 0] - gx, xy[v, 1] - gy)
    return e if e > h else h


@njit(cache=True, nogil=True)
def astar_csr(edge_start: np.ndarray, edge_dst: np.ndarray, weight: np.ndarray,
              src_nodes: np.ndarray, src_cost: np.ndarray, final: np.ndarray,
              h_given: np.ndarray, xy: np.ndarray, gx: float, gy: float, c_min: float,
              d_from: np.ndarray, d_to: np.ndarray, a_l: np.ndarray, b_l: np.ndarray
              ) -> tuple[int, float, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A* from a super source to a super sink on CSR arrays (``planner.query.search.
    shortest_path``, same queue order): ``src_nodes`` with initial costs ``src_cost``,
    ``final[u]`` the final cost of target ``u`` (NaN: not a target). The heuristic is
    ``h_given`` per node, or when that is empty :func:`_heuristic`'s straight-line and
    landmark bound, computed for the nodes the search reaches only. Returns ``(target,
    cost, expanded, pred_node, pred_edge, dist, settled)``; target ``-1`` when no target
    is reachable (``pred_node[v] = -1``: no predecessor); ``dist`` the least costs found
    (one more entry, the sink's), ``settled`` the nodes settled (:class:`Frontier`)."""
    n = edge_start.shape[0] - 1
    sink = n
    dist = np.full(n + 1, np.inf)
    pred_node = np.full(n, -1, dtype=np.int64)
    pred_edge = np.full(n, -1, dtype=np.int64)
    settled = np.zeros(n, dtype=np.bool_)
    heap = [(0.0, 0.0, np.int64(0))]
    heap.pop()
    for k in range(src_nodes.shape[0]):
        u = src_nodes[k]
        c = src_cost[k]
        if c < dist[u]:
            dist[u] = c
            hu = _heuristic(u, h_given, xy, gx, gy, c_min, d_from, d_to, a_l, b_l)
            heapq.heappush(heap, (c + hu, c, np.int64(u)))
    best_target = -1
    expanded = 0
    while len(heap) > 0:
        _f, g, u = heapq.heappop(heap)
        if u == sink:
            if best_target < 0 or g > dist[sink]:
                continue
            return best_target, dist[sink], expanded, pred_node, pred_edge, dist, settled
        if settled[u] or g > dist[u]:
            continue
        settled[u] = True
        expanded += 1
        fu = final[u]
        if not math.isnan(fu):
            total = g + fu
            if total < dist[sink]:
                dist[sink] = total
                best_target = int(u)
                heapq.heappush(heap, (total, total, np.int64(sink)))
        for e in range(edge_start[u], edge_start[u + 1]):
            v = edge_dst[e]
            gv = g + weight[e]
            if gv < dist[v] and not settled[v]:
                dist[v] = gv
                pred_node[v] = u
                pred_edge[v] = e
                hv = _heuristic(v, h_given, xy, gx, gy, c_min, d_from, d_to, a_l, b_l)
                heapq.heappush(heap, (gv + hv, gv, np.int64(v)))
    return -1, np.inf, expanded, pred_node, pred_edge, dist, settled


__all__ = [
    "Frontier",
    "GoalBound",
    "Heuristic",
    "Landmarks",
    "OutEdges",
    "SearchResult",
    "Weight",
    "distances",
    "shortest_path",
    "shortest_path_arrays",
]
