"""The query planner: end portions, one graph search, and the assembled, validated plan.

A query ``S -> G`` (thesis VI.F and VII): ``S`` and ``G`` must have clearance ``r0``;
Procedure End Portions merges ``S`` into directed spines and diverges ``G`` out of them,
every spine a candidate, examined lazily in the order of a bound on the path's cost
(:mod:`planner.query.reach`, its distances the geodesic bounds of
:mod:`planner.query.geodesic`); an A* over the smooth net (:mod:`planner.query.search`) runs
from a super source (every entry ``S1`` with its initial cost) to a super sink (every
exit ``G1`` with its final cost); the path is the end pieces, ONE forward smooth piece
(lead-in, the walk's lines and spirals, lead-out) and the end pieces to ``G``. Two paths
that need not use the net (the goal's and the start's heading lines) compete; where the
net does not join the ends, bridges over its removed turns may (:mod:`planner.query.
bridges`: a smooth piece per leg, maneuvers between). The path must pass
:func:`planner.curves.check` and meet ``S`` and ``G``; otherwise that is a bug and
:class:`~planner.errors.InvariantError` is raised, never a path returned. The lazy
examination, near goals and bridges are our reading of VI.F's "every directed spine"
(``docs/query.md``).

Costs are :class:`CostModel` (8.6: ``c1`` per metre along walls within sonar range,
``c2`` elsewhere, penalties per turn, per cusp and per stop that is not a cusp; by default
the config's ``[cost] model``); the A* bound is the larger of the
straight-line and the landmark (ALT) bounds. When ``S`` (``G``) has no forward merge
(diverge), the reversed-start refinement of VI.F plans for it turned around and backs
along the spine to a junction. ``docs/query.md`` has the details.

Lengths in [m], angles in [rad], costs in the model's units (metres for ``length``).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, partial

import numpy as np
from numpy.typing import NDArray

from planner import parallel
from planner.config import RobotConfig
from planner.curves.path import Line, Path, Piece, Segment
from planner.curves.spiral import r_min_circle
from planner.curves.validator import PathInvariantError, check
from planner.endportions.candidates import DivergeCandidate, EndReason, Entry, MergeCandidate
from planner.endportions.index import SpineIndex
from planner.endportions.maneuvers import Maneuvers, default_radius
from planner.endportions.procedure import EndPortionResult, diverge_portions, end_portions
from planner.errors import InvariantError, PlannerWarning
from planner.geometry import FloatArray, Pose, point_segment_distance
from planner.limits import Limits
from planner.query.bridges import (
    DEAD_END_REACH,
    Bridge,
    DeadEnd,
    Overlay,
    dead_end_bridges,
    dead_ends,
    dead_start_bridges,
    reached,
    reversed_csr,
    turn_bridges,
)
from planner.query.cost import CostModel, edge_costs
from planner.query.geodesic import FreeGrid
from planner.query.near import END_TOL, NearPath, near_path, pose_gap
from planner.query.netend import (
    NetEnd,
    _diverge_ends,
    _diverge_flipped,
    _Flipped,
    _merge_ends,
    _merge_flipped,
)
from planner.query.plan_json import Plan
from planner.query.reach import (
    SpineMarks,
    end_bounds,
    spine_distances,
    walk_from_start,
    walk_to_goal,
    walk_to_nodes,
)
from planner.query.result import NoPathError, NoPathReason, QueryResult
from planner.query.search import (
    Frontier,
    GoalBound,
    Landmarks,
    SearchResult,
    extend_reached,
    shortest_path,
    shortest_path_arrays,
    strong_components,
)
from planner.query.warmup import warm_up
from planner.roadmaps.netfile import NetMismatchError
from planner.roadmaps.smoothnet import EdgeKind, SmoothNet, map_digest
from planner.roadmaps.spinenet import DirectedSpine, directed_pose
from planner.world.model import World

#: Slack when positions along a directed spine are compared [m].
T_TOL = 1e-9




#: ALT landmarks per cost model (:class:`planner.query.Landmarks`).
LANDMARKS = 8


_Leg = tuple[list[int], "Bridge | None"]


"""The turns of one smooth piece of a walk, and the bridge that ends it (None: the last)."""


_Found = tuple[NetEnd, NetEnd, list[_Leg], float, SearchResult | None]


"""(source, target, legs, cost, search) of the best path found."""


@dataclass
class _Attached:
    """The ends of a query met with one graph so far (:meth:`QueryPlanner._attach_new`):
    how many of the sources and targets, per node the least cost onto (off) it and its
    end (``src_still``: the sources without a run to their waypoint, with its position in
    the chain; ``tgt_moving``: the targets with a lead or a run; ``still_at``: the nodes
    of the others), the ends' numbers per directed spine, and the best direct run along
    one directed spine ``(cost, source number, target number, source, target)``."""

    n_sources: int = 0
    n_targets: int = 0
    src_of: dict[int, tuple[float, NetEnd]] = field(default_factory=dict)
    src_still: dict[int, tuple[float, NetEnd, int]] = field(default_factory=dict)
    tgt_of: dict[int, tuple[float, NetEnd]] = field(default_factory=dict)
    tgt_moving: dict[int, tuple[float, NetEnd]] = field(default_factory=dict)
    still_at: set[int] = field(default_factory=set)
    src_by_ds: dict[DirectedSpine, list[int]] = field(default_factory=dict)
    tgt_by_ds: dict[DirectedSpine, list[int]] = field(default_factory=dict)
    direct: tuple[float, int, int, NetEnd, NetEnd] | None = None
    #: Per node of a still source, the waypoints of its directed spine at its position.
    groups: dict[int, list[int]] = field(default_factory=dict)


@dataclass
class _OverlayMemo:
    """The graph with ``bridges`` (:class:`Overlay`) and its edge costs per model."""

    bridges: tuple[Bridge, ...]
    overlay: Overlay
    weights: dict[CostModel, FloatArray] = field(default_factory=dict)


@dataclass
class _LastSearch:
    """A search of the net without bridges: its sources' and targets' costs (node ->
    cost) and what it found."""

    sources: dict[int, float]
    targets: dict[int, float]
    found: _Found | None
    frontier: Frontier | None = None


@dataclass
class _Ends:
    """The sources and targets of one query, and what was tried.

    ``target_costs`` are the net nodes the last search ended at with their final costs
    (the start's bounds of the next round of examination are made from them)."""

    sources: list[NetEnd] = field(default_factory=list)
    targets: list[NetEnd] = field(default_factory=list)
    start_tried_reverse: bool = False
    goal_tried_reverse: bool = False
    n_merges: int = 0
    n_diverges: int = 0
    target_costs: dict[int, float] = field(default_factory=dict)
    #: Per source (target), where it meets the net, made once: its waypoint node, the
    #: cost to it, the waypoint's position in its chain, and whether it is still (a
    #: reversed end without a run to its waypoint). ``None``: no waypoint.
    attached: dict[tuple[int, int], tuple[int, float, int, bool] | None] = field(
        default_factory=dict)
    #: The graphs with bridges whose ids key :attr:`attached`, held so that no later
    #: graph of the query takes one of their ids.
    overlays: dict[int, Overlay] = field(default_factory=dict)
    #: The net's nodes a walk from the sources' nodes reaches (grown as sources join),
    #: so that a search that cannot reach a target is not run.
    reached: NDArray[np.bool_] | None = None
    #: The ends met with the net so far.
    on_net: _Attached = field(default_factory=_Attached)
    #: The last search of the net (without twins), for the next round's.
    last_search: _LastSearch | None = None


#: Goals within this many radii of the least admissible circle (``r_min_circle``) of the
#: start get their near path before the net's first round, which then stays below it.
NEAR_FIRST = 4.0


#: Spines each end examines first (nearest first): at least this many, and every spine
#: within :data:`FIRST_RADIUS` [m] of the end's pose.
FIRST_SPINES = 24


FIRST_RADIUS = 2.0


#: Most spines an end examines per round after the first, cheapest bound first.
EXAMINE_BATCH = 128

#: A search that settled at least this many nodes is not run again between the goal's
#: round of examination and the start's (:meth:`QueryPlanner._query`): on a large net it
#: costs more than the start's spines a cheaper path could spare.
DEFER_SEARCH = 20_000


#: Removed turns and dead ends bridged per round (those joining the two parts first,
#: then the nearest at the smaller part's edge), and the most a query tries.
BRIDGE_BATCH = 16


BRIDGE_BUDGET = 160


#: :class:`_Gaps` kinds of a dead-end pair: from the dead end into a spine near it, and
#: from that spine into the dead end's.
_FROM_END, _INTO_END = 1, 2


@dataclass(frozen=True)
class _Gaps:
    """Where the net may be bridged (:meth:`QueryPlanner._gaps`): per gap its key (a
    removed turn's index, or ``-1 - p`` for dead-end pair ``p``), the spine it leaves and
    the spine it lands on, its point ``(n, 2)`` [m], its dead end (an index into
    ``ends``, -1 for a turn) and its kind (0 a turn, :data:`_FROM_END` or
    :data:`_INTO_END`); the turns' count (they come first, the pairs after them); per dead
    end, the spines near it."""

    keys: NDArray[np.intp]
    inc: NDArray[np.intp]
    out: NDArray[np.intp]
    xy: FloatArray
    end_of: NDArray[np.intp]
    kind: NDArray[np.int8]
    n_turns: int
    ends: tuple[DeadEnd, ...]
    near: tuple[NDArray[np.intp], ...]


@dataclass
class _Side:
    """One way a query meets the net at one of its ends (the start or the goal, driven
    forward or turned around, VI.F): the spines examined so far (``docs/query.md``,
    "Reach").

    Attributes
    ----------
    goal
        The goal's end (diverges) rather than the start's (merges).
    reverse
        The reversed-start refinement (the robot turned around).
    maneuvers
        The maneuvering arcs of the configuration the merges start from, shared by every
        round of examination.
    dist
        Per spine (position in the net's spines), its distance from this end's pose [m].
    lower
        Per spine, a lower bound on the length of any end portion from this end's pose
        onto it [m]: ``dist``, or the geodesic bound of :mod:`planner.query.geodesic`
        where that is larger.
    bound
        Per spine, a lower bound on the cost of any path with this end on it
        (:func:`planner.query.reach.end_bounds` plus the end's least penalty).
    order
        The spines by ``bound``, ascending.
    examined
        Per spine, whether it has been examined (both of its directions).
    results
        Every round's result, for the reasons when none of them has a candidate.
    found
        How many candidates the rounds gave.
    found_near
        How many of them lie on spines within the thesis's practical reach
        (:func:`planner.endportions.default_radius`).
    given_up
        Per spine, whether a search onto it was given up at a level that could not beat
        the best path (:meth:`QueryPlanner._beyond_best`): it may have had a candidate.
    """

    goal: bool
    reverse: bool
    maneuvers: Maneuvers
    dist: FloatArray
    lower: FloatArray
    bound: FloatArray
    order: NDArray[np.intp]
    examined: NDArray[np.bool_]
    results: list[EndPortionResult] = field(default_factory=list)
    found: int = 0
    found_near: int = 0
    given_up: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def next_rows(self, best: float, count: int) -> NDArray[np.intp]:
        """Up to ``count`` times the rounds so far spines not examined yet whose bound is
        below ``best``, in the order of their bounds (the rounds grow, so that a dense
        net does not cost a search per few spines)."""
        left = self.order[~self.examined[self.order]]
        return left[self.bound[left] < best][:count * max(1, len(self.results))]

    def exhausted_within(self, radius: float) -> bool:
        """Whether every spine within ``radius`` [m] has been examined."""
        return bool(np.all(self.examined[self.dist <= radius]))

    def none_within(self, radius: float) -> bool:
        """Whether every spine within ``radius`` [m] has been examined to the end and gave
        no candidate (a search given up proves nothing)."""
        return (not self.found_near and self.exhausted_within(radius)
                and not bool(self.given_up[self.dist <= radius].any()))


class QueryPlanner:
    """Plans queries on one net: precomputes what every query needs.

    Parameters
    ----------
    world
        The world the net was built for.
    net
        The smooth net (:func:`planner.roadmaps.build_smooth_net` or ``load_net``).
    config
        The robot configuration: limits, ``[planner] max_maneuvers``, ``[cost]``.

    Raises
    ------
    NetMismatchError
        If the net records a map or parameter digest that does not match ``world`` and
        ``config``.
    """

    def __init__(self, world: World, net: SmoothNet, config: RobotConfig) -> None:
        if net.params_digest and net.params_digest != config.digest():
            raise NetMismatchError("the net was built with other parameters than the config's")
        if net.map_digest and net.map_digest != map_digest(world.map_data):
            raise NetMismatchError(f"the net was built for another map ({net.map_name!r})")
        self.world = world
        self.net = net
        self.config = config
        self.limits: Limits = config.limits()
        self.max_maneuvers = int(config.planner.max_maneuvers)
        #: Threads of the compiled loops while a query plans (``[planner] threads``).
        self.threads = int(config.planner.threads)
        self.spines = net.spine_net.spines
        self.index = SpineIndex(self.spines)
        self._cost_cache: dict[CostModel, list[float]] = {}
        self._cost_arrays: dict[CostModel, FloatArray] = {}
        # The net's CSR arrays for the compiled search (own writable copies: one
        # compiled signature whatever the net's arrays are).
        self._csr = (np.array(net.edge_start, dtype=np.int64),
                     np.array(net.edge_dst, dtype=np.int64))
        self._landmarks: dict[CostModel, Landmarks] = {}
        self._spine_marks: dict[CostModel, SpineMarks] = {}
        #: Bridges over the net's gaps (removed turns, dead-end pairs), per gap key, built
        #: when a query first needs them and kept for the next; a dead end's bridges into
        #: all its spines, per dead end.
        self._bridges: dict[int, tuple[Bridge, ...]] = {}
        self._removed: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]] | None = None
        self._grid: FreeGrid | None = None
        self._removed_xy: FloatArray | None = None
        self._gap_rank: dict[int, int] | None = None
        self._gaps_made: _Gaps | None = None
        self._end_bridges: dict[int, tuple[Bridge, ...]] = {}
        # The graph with the bridges last searched, and its edge costs per model: a later
        # query that needs no new bridge searches the same graph.
        self._overlay: _OverlayMemo | None = None
        n_v = net.n_vertices
        n = net.n_nodes
        self._csr_as_lists: tuple[list[int], list[int]] | None = None
        # Node positions for the heuristic (``docs/query.md``, "A* heuristic").
        xy = np.zeros((n, 2))
        if n_v:
            xy[:n_v] = [(v.start.x, v.start.y) for v in net.vertices]
        if n > n_v:
            ab = np.array([[s.a.x, s.a.y, s.b.x, s.b.y] for s in self.spines], dtype=float)
            ds = net.node_ds[n_v:]
            sid, backward = ds // 2, (ds % 2) == 1
            a, b = ab[sid, :2], ab[sid, 2:]
            length = np.hypot(*(b - a).T)
            u = (b - a) / length[:, None]
            along = np.where(backward, length - net.node_t[n_v:], net.node_t[n_v:])
            xy[n_v:] = a + along[:, None] * u
        self._xy = xy
        # Waypoints per directed spine id (numbered by spine, then position).
        self._waypoints: dict[int, tuple[np.ndarray, FloatArray]] = {}
        self._no_waypoints = (np.zeros(0, dtype=np.intp), np.zeros(0))
        wds = net.node_ds[n_v:]
        # The same, as ranges of node numbers per directed spine id, for the bounds.
        m = len(self.spines)
        self._wp_lo = np.zeros(2 * m, dtype=np.intp)
        self._wp_count = np.zeros(2 * m, dtype=np.intp)
        if wds.size:
            cuts = np.flatnonzero(np.diff(wds)) + 1
            for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, wds.size], strict=True):
                nodes = n_v + np.arange(lo, hi, dtype=np.intp)
                self._waypoints[int(wds[lo])] = (nodes, net.node_t[nodes])
                self._wp_lo[int(wds[lo])] = n_v + lo
                self._wp_count[int(wds[lo])] = hi - lo
        if any(sp.index != k for k, sp in enumerate(self.spines)):
            raise InvariantError("the net's spines are not numbered by their position")
        self._seg_a = np.array([[sp.a.x, sp.a.y] for sp in self.spines], dtype=float
                               ).reshape(m, 2)
        self._seg_b = np.array([[sp.b.x, sp.b.y] for sp in self.spines], dtype=float
                               ).reshape(m, 2)
        kind = net.edge_kind
        self._is_exit = np.zeros(n, dtype=bool)
        self._is_exit[net.edge_src[kind == EdgeKind.EXIT]] = True
        self._is_entry = np.zeros(n, dtype=bool)
        self._is_entry[net.edge_dst[kind == EdgeKind.TURN]] = True

    @property
    def free_grid(self) -> FreeGrid:
        """The open cells of the world for the robot's disc and the spines' cells, whose
        breadth-first steps bound the length of any path from below
        (:class:`planner.query.geodesic.FreeGrid`; made on first use)."""
        if self._grid is None:
            w = self.world.walls
            self._grid = FreeGrid.build(w.a, w.b, self.limits.r0, self._seg_a, self._seg_b)
        return self._grid

    @cached_property
    def _components(self) -> NDArray[np.int64]:
        """The strongly connected component of every node of the net's graph
        (:func:`planner.query.search.strong_components`; made on first use)."""
        labels: NDArray[np.int64] = strong_components(*self._csr)
        return labels

    @property
    def _csr_lists(self) -> tuple[list[int], list[int]]:
        """The net's CSR arrays as Python lists, for the plain search of a query with twin
        nodes (made on first use)."""
        if self._csr_as_lists is None:
            self._csr_as_lists = _as_lists(*self._csr)
        return self._csr_as_lists

    def _xy_same(self, u: int, v: int, xy: FloatArray | None = None) -> bool:
        """Whether nodes ``u`` and ``v`` lie at one point (within :data:`T_TOL`)."""
        xy = self._xy if xy is None else xy
        return bool(abs(xy[u, 0] - xy[v, 0]) <= T_TOL and abs(xy[u, 1] - xy[v, 1]) <= T_TOL)

    def _wp(self, ds: DirectedSpine, overlay: Overlay | None = None
            ) -> tuple[np.ndarray, FloatArray]:
        """Waypoint nodes of a directed spine in chain order and their positions [m] (with
        the bridges' stops and landings of ``overlay``)."""
        if overlay is not None:
            got = overlay.waypoints(ds)
            if got is not None:
                return got
        return self._waypoints.get(_ds_key(ds), self._no_waypoints)

    # ------------------------------------------------------------------ costs

    def cost_model(self, cost: str | CostModel | None = None) -> CostModel:
        """``"length"``, ``"sonar"`` (with the config's ``[cost]``), a model as given, or
        for ``None`` the config's ``[cost] model`` (``"sonar"`` by default: what a user
        plans is what the robot drives)."""
        if isinstance(cost, CostModel):
            return cost
        if cost is None:
            cost = self.config.cost.model
        if cost == "length":
            return CostModel.length()
        if cost == "sonar":
            c = self.config.cost
            return CostModel.sonar(c.c1, c.c2, turn_penalty=c.turn_penalty,
                                   reversal_penalty=c.reversal_penalty,
                                   stop_penalty=c.stop_penalty)
        raise ValueError(f"cost must be 'length', 'sonar' or a CostModel, got {cost!r}")

    def edge_costs(self, model: CostModel) -> list[float]:
        """Per-edge costs of the net under ``model`` (computed once per model)."""
        cached = self._cost_cache.get(model)
        if cached is None:
            cached = edge_costs(self.net, model).tolist()
            self._cost_cache[model] = cached
        return cached

    def _edge_cost_array(self, model: CostModel) -> FloatArray:
        """:meth:`edge_costs` as an array (made once per model)."""
        arr = self._cost_arrays.get(model)
        if arr is None:
            arr = self._cost_arrays[model] = np.asarray(self.edge_costs(model), dtype=float)
        return arr

    def landmarks(self, model: CostModel) -> Landmarks:
        """The net's ALT landmarks under ``model`` (computed once per model: a search from and
        to each landmark over the whole net)."""
        marks = self._landmarks.get(model)
        if marks is None:
            marks = Landmarks.build(self.net.edge_src, self.net.edge_dst,
                                    self.edge_costs(model), self.net.n_nodes,
                                    count=LANDMARKS)
            self._landmarks[model] = marks
        return marks

    def prepare(self, cost: str | CostModel | None = None) -> CostModel:
        """Compute what the queries under ``cost`` share now: edge costs, the search
        landmarks, the directed spines' frames, the free grid and the net's arrays as lists
        for the plain search; returns the model.

        A planner that answers many queries (the daemon, the benchmarks) calls it once at
        start-up; its searches then use the landmark bound, and the planner's compiled
        kernels are ready (:func:`planner.query.warm_up`). A one-off query (``yamabico
        plan``) does without: the landmarks cost more than they save in one search.
        """
        model = self.cost_model(cost)
        self.landmarks(model)
        self._edge_cost_array(model)
        self.index.frames(())
        _ = self._csr_lists  # for the rare query with twin nodes
        _ = self._components
        _ = self.free_grid
        warm_up()
        return model

    def _run_cost(self, model: CostModel, ds: DirectedSpine, t0: float, t1: float) -> float:
        length = max(t1 - t0, 0.0)
        if length <= 0.0:
            return 0.0
        covered = self.net.sonar_length(ds, t0, t1) if model.c2 != model.c1 else 0.0
        return max(model.run_cost(length, covered), 0.0)

    # ------------------------------------------------------------------ public API

    def plan(self, start: Pose, goal: Pose, *, cost: str | CostModel | None = None) -> Plan:
        """Plan ``start -> goal``: a :class:`Plan` that is ok, or no_path with the reason."""
        try:
            res = self.query(start, goal, cost=cost)
        except NoPathError as exc:
            return Plan.no_path(start, goal, str(exc), self.limits)
        remark = None
        if res.start_reversed or res.goal_reversed:
            ends = [w for w, r in (("start", res.start_reversed), ("goal", res.goal_reversed))
                    if r]
            remark = f"reversed {' and '.join(ends)} (VI.F refinement)"
        return Plan.ok(start, goal, res.s0, res.g0, res.path, res.cost, self.limits, remark)

    def path(self, start: Pose, goal: Pose, *, cost: str | CostModel | None = None) -> Path:
        """The validated path ``start -> goal``; raises :class:`NoPathError`."""
        return self.query(start, goal, cost=cost).path

    def query(
        self, start: Pose, goal: Pose, *, cost: str | CostModel | None = None
    ) -> QueryResult:
        """Plan ``start -> goal`` with every detail (module docstring for the steps).

        Raises
        ------
        NoPathError
            With the reason when there is no path.
        InvariantError
            If the assembled path breaks the validator or misses ``S`` or ``G`` (a bug).
        """
        t_begin = time.perf_counter()
        model = self.cost_model(cost)
        self._check_free(start, "start")
        self._check_free(goal, "goal")
        with parallel.threads(self.threads):
            try:
                res = self._query(start, goal, model, validated=False)
            except PathInvariantError as exc:
                # An end-portion construction the validator refuses is a bug of ours; the
                # step-10 selection over validated candidates still finds a path around it.
                warnings.warn(
                    f"query {start} -> {goal}: the path through unvalidated end portions "
                    f"breaks the validator ({exc}); planning again with validated "
                    "candidates", PlannerWarning, stacklevel=2,
                )
                res = self._query(start, goal, model, validated=True)
        return replace(res, seconds=time.perf_counter() - t_begin)

    def _query(self, start: Pose, goal: Pose, model: CostModel, *, validated: bool,
               exhaustive: bool = False) -> QueryResult:
        """:meth:`query` with end-portion candidates ``validated`` one by one, or checked
        by construction only (the assembled path is validated either way).

        The spines are examined lazily (``docs/query.md``, "Reach"): those with the least
        bounds first, then, after each search, those whose bound could still beat the
        best path found; the reversed ends (VI.F) join when an end has no forward
        candidate within :func:`planner.endportions.default_radius`, or when no path is
        found without them. ``exhaustive`` examines every spine instead (the reference the
        tests compare the lazy examination with)."""
        ends = _Ends()
        d_start = spine_distances(self._seg_a, self._seg_b, start.x, start.y)
        d_goal = spine_distances(self._seg_a, self._seg_b, goal.x, goal.y)
        b_start, b_goal = self._end_bounds(model, d_start, d_goal)
        sides = [self._side(start, d_start, b_start, goal=False, reverse=False, model=model),
                 self._side(goal, d_goal, b_goal, goal=True, reverse=False, model=model)]
        # The near paths cost c2 per metre and are at least as long as the distance from
        # S to G (the geodesic bound, once made): tried only once the best path found so
        # far does not beat that.
        near: NearPath | None = None
        near_tried = False
        s_to_g = start.distance_to(goal)
        # The straight-line bounds first; the geodesic ones (_see_walls) once a round
        # after the first would examine a spine.
        seen_walls = exhaustive
        bounds = {False: (start, d_start, d_start, b_start),
                  True: (goal, d_goal, d_goal, b_goal)}
        reach = default_radius(self.limits, self.max_maneuvers)
        # The best cost found so far, below which the spines' searches must stay (none in
        # the exhaustive reference).
        cut = math.inf

        def near_of(cutoff: float, grid: FreeGrid | None) -> NearPath | None:
            # s_to_g: the straight-line distance, or the geodesic bound once the walls
            # were seen (a lower bound on every path's length either way).
            return near_path(self.world, self.limits, self.max_maneuvers, len(self.spines),
                             start, goal, model, sides[0].maneuvers, sides[1].maneuvers,
                             validated, cutoff, grid, s_to_g)

        if s_to_g <= NEAR_FIRST * r_min_circle(self.limits.kappa_max):
            # A goal this near is most often best reached without the net: its near path
            # first, so that the first round's searches already stay below it. (Made
            # later, it would give the same path: it is the cheapest of the same
            # candidates, and the net's path wins where it costs less.)
            near_tried = True
            near = near_of(math.inf, self.free_grid)
            if near is not None and not exhaustive:
                cut = near.cost
        for side in sides:
            # A spine whose bound is not below the near path's cost cannot end a cheaper
            # path: the first round leaves it out, as the later rounds do.
            rows = self._first_rows(side)
            self._examine(side, start, goal, rows[side.bound[rows] < cut], ends, model,
                          validated, cut)
        found: _Found | None = None
        while True:
            for goal_end in (False, True):
                mine = [sd for sd in sides if sd.goal == goal_end]
                if (len(mine) == 1 and not mine[0].found_near
                        and mine[0].exhausted_within(reach)):
                    # A search given up for the best path may still have a candidate: it
                    # is finished before the end is declared to have none.
                    self._finish_given_up(mine[0], start, goal, ends, model, validated,
                                          mine[0].dist <= reach)
                if len(mine) == 1 and mine[0].none_within(reach):
                    # No forward candidate within the thesis's reach: turned around.
                    pose, dist, low, bound = bounds[goal_end]
                    sides.append(self._side(pose, dist, bound, goal=goal_end, reverse=True,
                                            model=model, lower=low))
                    self._examine(sides[-1], start, goal, self._first_rows(sides[-1]), ends,
                                  model, validated, cut)
            found = self._search(ends, model, goal) if ends.sources and ends.targets else None
            best = found[3] if found is not None else math.inf
            if not seen_walls and _rows_left(sides, best):
                s_to_g = max(s_to_g, self._see_walls(start, goal, model, sides, bounds, best))
                seen_walls = True
            if not near_tried and (exhaustive or model.c2 * s_to_g < best):
                # A later search only lowers the best path: a near path skipped here costs
                # at least near_low >= best and could never win.
                near_tried = True
                near = near_of(math.inf if exhaustive else best, self._grid)
            if near is not None:
                best = min(best, near.cost)
            cut = math.inf if exhaustive else best
            if not seen_walls and _rows_left(sides, best):
                s_to_g = max(s_to_g, self._see_walls(start, goal, model, sides, bounds, best))
                seen_walls = True
            if exhaustive:
                # The reference: every spine, whatever its bound.
                rounds = [(sd, sd.order[~sd.examined[sd.order]]) for sd in sides]
            elif not math.isfinite(best):
                # Nothing to beat yet: both ends on, the least bounds first.
                rounds = [(sd, sd.next_rows(math.inf, EXAMINE_BATCH)) for sd in sides]
            else:
                # The goal's ends first, on bounds that need nothing of the start's; once
                # no spine of theirs can beat the best path, the start's bounds may count
                # on the targets they gave (docs/query.md, "Reach"). Every spine whose
                # bound is below the best path at once: a later search can only lower it.
                every = len(self.spines)
                rounds = [(sd, sd.next_rows(best, every)) for sd in sides if sd.goal]
                if (any(rows.size for _, rows in rounds) and found is not None
                        and found[4] is not None and found[4].expanded >= DEFER_SEARCH):
                    # A search this large costs more than the start's spines a cheaper
                    # path from it could spare: the start's round follows the goal's
                    # before the next search, which then serves both (the same path).
                    for sd, rows in rounds:
                        self._examine(sd, start, goal, rows, ends, model, validated, cut)
                    self._attach_targets(ends, model)
                    rounds = []
                if not any(rows.size for _, rows in rounds):
                    self._tighten_start(sides, model, ends, bounds[True][2])
                    rounds = [(sd, sd.next_rows(best, every)) for sd in sides if not sd.goal]
            rounds = [(sd, rows) for sd, rows in rounds if rows.size]
            if not rounds:
                if found is None and any(sd.given_up.any() for sd in sides):
                    # No path over the net, but searches given up for the best path so far
                    # (a near path) may give one: the reversed ends join only where the
                    # forward ones give none, as when nothing is given up.
                    for sd in sides:
                        self._finish_given_up(sd, start, goal, ends, model, validated,
                                              sd.given_up)
                    continue
                if found is None and len(sides) < 4:
                    # Forward ends everywhere and no path over the net: try them turned
                    # around (a near path does not settle it: the net with an end turned
                    # around may cost less).
                    for goal_end in (False, True):
                        if not any(sd.goal == goal_end and sd.reverse for sd in sides):
                            pose, dist, low, bound = bounds[goal_end]
                            sides.append(self._side(pose, dist, bound, goal=goal_end,
                                                    reverse=True, model=model, lower=low))
                            self._examine(sides[-1], start, goal,
                                          self._first_rows(sides[-1]), ends, model, validated,
                                          cut)
                    continue
                break
            for sd, rows in rounds:
                self._examine(sd, start, goal, rows, ends, model, validated, cut)
        ends.start_tried_reverse = any(sd.reverse and not sd.goal for sd in sides)
        ends.goal_tried_reverse = any(sd.reverse and sd.goal for sd in sides)
        if near is not None and (found is None or near.cost < found[3]):
            path = Path(near.pieces)
            self._check_path(path, start, goal)
            smooth = next(p for p in path.pieces if p.smooth)
            return QueryResult(
                start=start, goal=goal, path=path, cost=near.cost, model=model,
                s0=smooth.start, g0=smooth.end, start_reversed=False, goal_reversed=False,
                merges=ends.n_merges, diverges=ends.n_diverges, search=None,
                sources=tuple(ends.sources), targets=tuple(ends.targets), seconds=0.0,
            )
        for goal_end in (False, True):
            mine = [sd for sd in sides if sd.goal == goal_end]
            if not any(sd.found for sd in mine):
                raise self._end_error(mine, start=not goal_end)
        if found is None:
            # The net does not join them: bridge the junctions it lost (docs/query.md,
            # "Bridges").
            found = self._bridged(ends, model, start, goal)
        src, tgt, legs, total, search = found
        path = self._assemble(src, tgt, legs)
        self._check_path(path, start, goal, single=len(legs) == 1)
        firsts = [p for p in path.pieces if p.smooth]
        return QueryResult(
            start=start, goal=goal, path=path, cost=total, model=model, s0=firsts[0].start,
            g0=firsts[-1].end, start_reversed=src.reversed, goal_reversed=tgt.reversed,
            merges=ends.n_merges, diverges=ends.n_diverges, search=search,
            sources=tuple(ends.sources), targets=tuple(ends.targets), seconds=0.0,
        )

    # ------------------------------------------------------------------ steps

    def _check_free(self, pose: Pose, which: str) -> None:
        p = np.array([[pose.x, pose.y]])
        if not (math.isfinite(pose.x) and math.isfinite(pose.y) and math.isfinite(pose.theta)):
            raise ValueError(f"{which} {pose} is not finite")
        if not bool(self.world.contains(p)[0]):
            reason = NoPathReason.START_NOT_FREE if which == "start" else NoPathReason.GOAL_NOT_FREE
            raise NoPathError(reason, f"{which} {pose} lies inside an obstacle or outside the map")
        d = float(self.world.distance(p)[0])
        if d < self.limits.r0 - 1e-9:
            reason = (NoPathReason.START_TOO_CLOSE if which == "start"
                      else NoPathReason.GOAL_TOO_CLOSE)
            raise NoPathError(
                reason, f"{which} {pose} is {d:.4g} m from a wall, closer than r0 = "
                f"{self.limits.r0:.4g} m"
            )

    def _reversed_start(self, start: Pose, validated: bool) -> EndPortionResult:
        """The reversed-start candidates within the default reach (for the tests)."""
        return end_portions(start, self.spines, self.world, self.limits, index=self.index,
                            max_maneuvers=self.max_maneuvers, reverse=True,
                            validated=validated, reasons=False)

    def _reversed_goal(self, goal: Pose, validated: bool) -> EndPortionResult:
        """The reversed-goal candidates within the default reach (for the tests)."""
        return diverge_portions(goal, self.spines, self.world, self.limits, index=self.index,
                                max_maneuvers=self.max_maneuvers, reverse=True,
                                validated=validated, reasons=False)

    def _end_error(self, sides: Sequence[_Side], *, start: bool) -> NoPathError:
        """Why the ends ``sides`` of one end of the query (forward, and turned around)
        gave no candidate in any round of examination."""
        which = "start" if start else "goal"
        parts = []
        reasons: set[EndReason] = set()
        for sd in sides:
            why = [r.reason for r in sd.results if r.reason is not None]
            kinds = {w.reason for w in why}
            reasons |= kinds
            tried = int(sd.examined.sum())
            if EndReason.START_NOT_FREE in kinds or EndReason.START_BLOCKED in kinds:
                first = next(w for w in why if w.reason in (EndReason.START_NOT_FREE,
                                                             EndReason.START_BLOCKED))
                detail = f"{first.reason.value} ({first.detail})"
            elif not tried:
                detail = "no spine in the net"
            else:
                detail = (f"{'no merge' if start else 'no diverge'} candidate into any of "
                          f"the {tried} spines examined (both directions of each), every "
                          "one of them that could end a path")
            parts.append(f"{'reversed' if sd.reverse else 'forward'}: {detail}")
        if EndReason.START_NOT_FREE in reasons:
            reason = NoPathReason.START_NOT_FREE if start else NoPathReason.GOAL_NOT_FREE
        elif reasons == {EndReason.START_BLOCKED}:
            reason = NoPathReason.START_TOO_CLOSE if start else NoPathReason.GOAL_TOO_CLOSE
        else:
            reason = NoPathReason.NO_MERGE if start else NoPathReason.NO_DIVERGE
        pose = sides[0].results[0].pose if sides and sides[0].results else None
        return NoPathError(
            reason, f"{which} {pose}, k = {self.max_maneuvers}; " + "; ".join(parts)
        )

    # ------------------------------------------------------------------ bridges

    def _removed_turns(self) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
        """The removed turns (spine-net indices) with their incoming and outgoing spines
        (made once)."""
        if self._removed is None:
            sn = self.net.spine_net
            rem = np.array([t.index for t in sn.turns if self.net.vertex_of_turn(t.index)
                            is None], dtype=np.intp)
            inc = np.array([sn.turns[k].incoming.spine for k in rem.tolist()], dtype=np.intp)
            out = np.array([sn.turns[k].outgoing.spine for k in rem.tolist()], dtype=np.intp)
            self._removed = (rem, inc, out)
        return self._removed

    def _bridged(self, ends: _Ends, model: CostModel, start: Pose, goal: Pose) -> _Found:
        """The best path through the net with bridges over its gaps (removed turns and
        dead ends, :meth:`_gaps`), built as needed: from the part of the net the sources
        reach and the part the targets are reached from, the gaps that lead from the first
        into the second first, else those at the edge of the smaller part (into it, or out
        of it), nearest to the other end of the query first, until the parts meet; a
        :class:`NoPathError` naming where the building cuts the net when none joins them
        (``docs/query.md``, "Bridges")."""
        gaps = self._gaps()
        rem, inc, out, mid = gaps.keys, gaps.inc, gaps.out, gaps.xy
        to_s = np.hypot(mid[:, 0] - start.x, mid[:, 1] - start.y)
        to_g = np.hypot(mid[:, 0] - goal.x, mid[:, 1] - goal.y)
        tried = np.zeros(rem.shape[0], dtype=bool)
        overlay: Overlay | None = None
        known = self._known_bridges()
        budget = BRIDGE_BUDGET
        while True:
            if known:
                overlay = self._overlay_of(known)
                found = self._search(ends, model, goal, overlay)
                if found is not None:
                    return found
            part_s, part_g = self._parts(ends, model, overlay)
            in_s = np.zeros(len(self.spines), dtype=bool)
            in_s[list(part_s)] = True
            in_g = np.zeros(len(self.spines), dtype=bool)
            in_g[list(part_g)] = True
            open_ = ~tried
            meet = open_ & in_s[inc] & in_g[out]
            if meet.any():
                pick = np.flatnonzero(meet)[np.argsort(np.minimum(to_s, to_g)[meet],
                                                       kind="stable")]
            elif len(part_g) <= len(part_s):
                edge = open_ & in_g[out] & ~in_g[inc]
                pick = np.flatnonzero(edge)[np.argsort(to_s[edge], kind="stable")]
            else:
                edge = open_ & in_s[inc] & ~in_s[out]
                pick = np.flatnonzero(edge)[np.argsort(to_g[edge], kind="stable")]
            if not pick.size or budget <= 0:
                raise self._disconnected(ends, start, goal, part_s, part_g,
                                         rem[tried], budget <= 0 and bool(pick.size))
            # A round takes BRIDGE_BATCH turns or dead ends, in the order of their first
            # gap: of a dead end, the picked pairs into it, and every pair out of it (its
            # bridges into all its spines come from one construction).
            end_of, kind = gaps.end_of[pick], gaps.kind[pick]
            unit = np.where(kind == _FROM_END, -1 - 2 * end_of,
                            np.where(kind == _INTO_END, -2 - 2 * end_of, pick))
            _, first = np.unique(unit, return_index=True)
            units = unit[np.sort(first)[:BRIDGE_BATCH]]
            pick = pick[np.isin(unit, units)]
            budget -= int(units.size)
            out_of = (-1 - units[(units < 0) & (units % 2 == 1)]) // 2
            if out_of.size:
                pick = np.union1d(pick, np.flatnonzero(
                    (gaps.kind == _FROM_END) & np.isin(gaps.end_of, out_of)))
            tried[pick] = True
            todo = [int(k) for k in rem[pick].tolist() if int(k) not in self._bridges]
            for k in todo:
                self._bridges[k] = self._gap_bridges(gaps, k)
            known = self._known_bridges()

    def _gaps(self) -> _Gaps:
        """Where the net may be bridged (made once): its removed turns, then every dead end
        with each spine within :data:`planner.query.bridges.DEAD_END_REACH` of it (from the
        dead end into that spine), then the same pairs the other way (from that spine into
        the dead end's)."""
        if self._gaps_made is None:
            rem, inc, out = self._removed_turns()
            ends = dead_ends(self.net.spine_net)
            pts = np.array([[e.point.x, e.point.y] for e in ends], dtype=float).reshape(-1, 2)
            near = [rows[rows != e.ds.spine] for e, rows in zip(
                ends, self.index.near_rows_of(pts, DEAD_END_REACH), strict=True)]
            n_near = np.array([r.size for r in near], dtype=np.intp)
            end_of = np.repeat(np.arange(len(ends), dtype=np.intp), n_near)
            onto = np.concatenate([*near, np.zeros(0, dtype=np.intp)])
            own = np.array([e.ds.spine for e in ends], dtype=np.intp)[end_of]
            n_pairs = int(onto.size)
            self._gaps_made = _Gaps(
                keys=np.concatenate([rem, -1 - np.arange(2 * n_pairs, dtype=np.intp)]),
                inc=np.concatenate([inc, own, onto]),
                out=np.concatenate([out, onto, own]),
                xy=np.concatenate([self._removed_at(), pts[end_of], pts[end_of]]),
                end_of=np.concatenate([np.full(rem.size, -1, dtype=np.intp), end_of, end_of]),
                kind=np.concatenate([np.zeros(rem.size, dtype=np.int8),
                                     np.full(n_pairs, _FROM_END, dtype=np.int8),
                                     np.full(n_pairs, _INTO_END, dtype=np.int8)]),
                n_turns=int(rem.size), ends=ends, near=tuple(near))
        return self._gaps_made

    def _gap_bridges(self, gaps: _Gaps, key: int) -> tuple[Bridge, ...]:
        """The bridges of one gap of :meth:`_gaps` (``key``: a removed turn's index, or
        ``-1 - p`` for the pair ``p`` after them); a dead end's bridges into all its
        spines are built at once."""
        if key >= 0:
            return turn_bridges(self.net, [key], self.world, self.limits, self.index,
                                self.max_maneuvers, self.free_grid)
        row = gaps.n_turns - 1 - key  # the pair's row: after the turns
        e = int(gaps.end_of[row])
        if gaps.kind[row] == _INTO_END:
            return dead_start_bridges(self.net, gaps.ends[e], int(gaps.inc[row]), self.world,
                                      self.limits, self.index, self.max_maneuvers,
                                      self.free_grid)
        built = self._end_bridges.get(e)
        if built is None:
            built = self._end_bridges[e] = dead_end_bridges(
                self.net, gaps.ends[e], gaps.near[e], self.world, self.limits, self.index,
                self.max_maneuvers, self.free_grid)
        onto = int(gaps.out[row])
        return tuple(b for b in built if b.land_ds.spine == onto)

    def _removed_at(self) -> FloatArray:
        """The junction points of :meth:`_removed_turns` [m] (made once)."""
        if self._removed_xy is None:
            sn = self.net.spine_net
            pts = [sn.junctions[sn.turns[k].junction].point
                   for k in self._removed_turns()[0].tolist()]
            self._removed_xy = np.array([[p.x, p.y] for p in pts], dtype=float).reshape(-1, 2)
        return self._removed_xy

    def _overlay_of(self, bridges: Sequence[Bridge]) -> Overlay:
        """The net with ``bridges`` (the one made last when they are the same bridges)."""
        memo = self._overlay
        if memo is None or len(memo.bridges) != len(bridges) or any(
                a is not b for a, b in zip(memo.bridges, bridges, strict=True)):
            memo = self._overlay = _OverlayMemo(tuple(bridges),
                                                Overlay(self.net, bridges, self._xy))
        return memo.overlay

    def _overlay_weights(self, overlay: Overlay, model: CostModel) -> FloatArray:
        """Per CSR edge of ``overlay``, its cost under ``model`` (kept with the overlay)."""
        memo = self._overlay
        kept = memo.weights if memo is not None and memo.overlay is overlay else {}
        weights = kept.get(model)
        if weights is None:
            weights = kept[model] = overlay.costs(
                self._edge_cost_array(model), model.c1, model.c2,
                [model.stops_cost(b.directions) for b in overlay.bridges])
        return weights

    def _known_bridges(self) -> list[Bridge]:
        """The bridges built so far, in the order of the gaps (:meth:`_gaps`) they cross."""
        if self._gap_rank is None:
            self._gap_rank = {k: i for i, k in enumerate(self._gaps().keys.tolist())}
        rank = self._gap_rank
        return [b for k in sorted(self._bridges, key=rank.__getitem__) for b in self._bridges[k]]

    def _parts(self, ends: _Ends, model: CostModel, overlay: Overlay | None
               ) -> tuple[set[int], set[int]]:
        """The spines of the part of the graph the sources reach, and of the part the
        targets are reached from."""
        start_csr = self._csr if overlay is None else (overlay.edge_start, overlay.edge_dst)
        node_ds = self.net.node_ds if overlay is None else overlay.node_ds
        seeds_s, seeds_g = [], []
        for e in ends.sources:
            at = self._attach(ends, model, e, source=True, overlay=overlay)
            if at is not None:
                seeds_s.append(at[0])
        for e in ends.targets:
            at = self._attach(ends, model, e, source=False, overlay=overlay)
            if at is not None:
                seeds_g.append(at[0])
        fwd = reached(*start_csr, seeds_s)
        bwd = reached(*reversed_csr(*start_csr), seeds_g)
        part_s = {int(k) // 2 for k in np.unique(node_ds[fwd]).tolist()}
        part_s |= {e.ds.spine for e in ends.sources}
        part_g = {int(k) // 2 for k in np.unique(node_ds[bwd]).tolist()}
        part_g |= {e.ds.spine for e in ends.targets}
        return part_s, part_g

    def _disconnected(self, ends: _Ends, start: Pose, goal: Pose, part_s: set[int],
                      part_g: set[int], tried: NDArray[np.intp], gave_up: bool
                      ) -> NoPathError:
        """Why no path joins the start's part of the net and the goal's: their sizes, the
        junctions between them whose removed turns no bridge crosses, nearest first, with
        why those turns were removed, and the dead ends tried (``gave_up``: the bridge
        budget ran out first)."""
        sn = self.net.spine_net
        keys = tried.tolist()
        junctions = sorted({sn.turns[k].junction for k in keys if k >= 0}, key=lambda j: min(
            math.hypot(sn.junctions[j].point.x - start.x, sn.junctions[j].point.y - start.y),
            math.hypot(sn.junctions[j].point.x - goal.x, sn.junctions[j].point.y - goal.y)))
        where = []
        for j in junctions[:3]:
            p = sn.junctions[j].point
            why = sorted({r.reason for r in self.net.why_removed(junction=j)})
            where.append(f"({p.x:.2f}, {p.y:.2f}) (turns removed: {', '.join(why)})")
        detail = (f"none of the {ends.n_merges} merge candidates of {start} reaches any of "
                  f"the {ends.n_diverges} diverge candidates of {goal}: the part of the net "
                  f"the start reaches ({len(part_s)} spines) and the part that reaches the "
                  f"goal ({len(part_g)} spines) meet nowhere")
        gaps = self._gaps()
        ends_tried = {gaps.ends[int(gaps.end_of[gaps.n_turns - 1 - k])] for k in keys if k < 0}
        near_end = sorted(ends_tried, key=lambda e: min(
            math.hypot(e.point.x - start.x, e.point.y - start.y),
            math.hypot(e.point.x - goal.x, e.point.y - goal.y)))
        tried_what = []
        if where:
            tried_what.append(f"the {len(junctions)} junctions between them where turns were "
                              "removed, nearest " + "; ".join(where))
        if near_end:
            tried_what.append(
                f"the {len(near_end)} dead ends of spines between them (into the spines "
                f"within {DEAD_END_REACH:g} m), nearest "
                + "; ".join(f"({e.point.x:.2f}, {e.point.y:.2f})" for e in near_end[:3]))
        if tried_what:
            detail += "; no maneuver bridges " + ", nor ".join(tried_what)
        else:
            detail += ("; no junction between them lost a turn and no spine ends short of "
                       "another there")
        if gave_up:
            detail += (f" (after {BRIDGE_BUDGET} removed turns and dead ends tried; more "
                       "remain, not tried)")
        return NoPathError(NoPathReason.DISCONNECTED, detail)

    # ------------------------------------------------------------------ reach

    def _side(self, pose: Pose, dist: FloatArray, bound: FloatArray, *, goal: bool,
              reverse: bool, model: CostModel, lower: FloatArray | None = None) -> _Side:
        """An end of the query (``pose`` the start or the goal, ``dist`` its distance to
        every spine, ``bound`` the bound of a path ending on each, ``lower`` a lower bound
        on the length of an end portion onto each, by default ``dist``) with nothing
        examined yet; a reversed end pays at least one cusp more."""
        turned = pose.flipped() if reverse else pose
        # A diverge into G is a merge of G turned around (VI.D).
        merge_from = turned.flipped() if goal else turned
        bound = bound + (model.reversal_penalty if reverse else 0.0)
        order = np.lexsort((dist, bound)).astype(np.intp)
        return _Side(goal, reverse, Maneuvers(merge_from, self.world, self.limits), dist,
                     dist if lower is None else lower, bound, order,
                     np.zeros(dist.shape[0], dtype=bool),
                     given_up=np.zeros(dist.shape[0], dtype=bool))

    def _see_walls(self, start: Pose, goal: Pose, model: CostModel, sides: Sequence[_Side],
                   bounds: dict[bool, tuple[Pose, FloatArray, FloatArray, FloatArray]],
                   best: float) -> float:
        """Raise the bounds of every end with the geodesic lower bounds of the free grid
        (:mod:`planner.query.geodesic`: every path keeps the disc clear of the walls, so it
        is at least as long as they), and the ``bounds`` the ends turned around start
        from; returns the bound from ``S`` to ``G`` [m]. Two breadth-first walks, made
        only for a query whose rounds go beyond its first.

        The walks go only as far as ``best / c_min`` [m], the best path's cost (``best``)
        in metres: a spine further away gets that bound, which already puts every bound
        it enters (the spine's own, the other end's on it, the near paths') at ``best``
        or above, as its own would; ``best`` only falls from here."""
        grid = self.free_grid
        m = len(self.spines)
        up_to = best / model.c_min if model.c_min > 0.0 else math.inf
        steps_s = grid.steps_from(start.x, start.y, up_to)
        d_start, d_goal = bounds[False][1], bounds[True][1]
        lb_start = np.maximum(d_start, grid.spine_bounds(steps_s, m))
        lb_goal = np.maximum(d_goal, grid.spine_bounds(grid.steps_from(goal.x, goal.y, up_to),
                                                       m))
        b_start, b_goal = self._end_bounds(model, lb_start, lb_goal)
        bounds[False] = (start, d_start, lb_start, b_start)
        bounds[True] = (goal, d_goal, lb_goal, b_goal)
        for sd in sides:
            extra = model.reversal_penalty if sd.reverse else 0.0
            sd.lower = lb_goal if sd.goal else lb_start
            sd.bound = np.maximum(sd.bound, (b_goal if sd.goal else b_start) + extra)
            sd.order = np.lexsort((sd.dist, sd.bound)).astype(np.intp)
        return grid.point_bound(steps_s, goal.x, goal.y)

    def _first_rows(self, side: _Side) -> NDArray[np.intp]:
        """The spines an end examines first: the :data:`FIRST_SPINES` with the least
        bounds and every spine within :data:`FIRST_RADIUS`."""
        within = np.flatnonzero(side.dist <= FIRST_RADIUS)
        return np.union1d(side.order[:FIRST_SPINES], within).astype(np.intp)

    def _tighten_start(self, sides: Sequence[_Side], model: CostModel, ends: _Ends,
                       d_goal: FloatArray) -> None:
        """Raise the bounds of the start's spines not examined yet once the goal's ends
        are complete (none of their spines left can beat the best path): a path from a
        start spine ``d`` then ends on a target found (its cost from ``d``'s waypoints on
        is at least the landmark bound for those targets) or runs along ``d`` itself off
        to ``G`` (at least ``c2 dist(d, G)``, only where ``d`` has a target)."""
        sm = self._spine_marks.get(model)
        marks = self._landmarks.get(model)
        if sm is None or marks is None:
            return
        c2, c_min = model.c2, model.c_min
        via = walk_to_nodes(sm, marks, ends.target_costs)
        w = np.minimum(via[0::2], via[1::2])
        exits = self._ends_on(ends, goal_side=True)
        direct = np.where(exits, c2 * d_goal, math.inf)
        rest = np.maximum(c_min * d_goal, np.minimum(w, direct))
        for sd in sides:
            if sd.goal:
                continue
            extra = model.reversal_penalty if sd.reverse else 0.0
            sd.bound = np.maximum(sd.bound, c2 * sd.lower + extra + rest)
            sd.order = np.lexsort((sd.dist, sd.bound)).astype(np.intp)

    def _ends_on(self, ends: _Ends, *, goal_side: bool) -> NDArray[np.bool_]:
        """Per spine, whether the query has a target (``goal_side``) or a source on it."""
        out = np.zeros(len(self.spines), dtype=bool)
        for e in (ends.targets if goal_side else ends.sources):
            out[e.ds.spine] = True
        return out

    def _end_bounds(self, model: CostModel, d_start: FloatArray, d_goal: FloatArray
                    ) -> tuple[FloatArray, FloatArray]:
        """Per spine, lower bounds on the cost of any path that starts on it and of any
        that ends on it (:mod:`planner.query.reach`; the landmark terms only once
        :meth:`prepare` has made the landmarks)."""
        sm = self._spine_marks.get(model)
        if sm is None:
            marks = self._landmarks.get(model)
            if marks is not None:
                sm = self._spine_marks[model] = SpineMarks.of(marks, self._wp_lo,
                                                              self._wp_count)
        c2, c_min = model.c2, model.c_min
        ids_a = np.repeat(d_start, 2)  # per directed spine id
        ids_b = np.repeat(d_goal, 2)
        if sm is None:
            walk_g = walk_s = np.zeros(ids_a.shape[0])
        else:
            # Every waypoint a target of final cost c2 dist(G) (a source of initial cost
            # c2 dist(S)): bounds that hold whatever the examination finds.
            walk_g = walk_to_goal(sm, c2 * ids_b)
            walk_s = walk_from_start(sm, c2 * ids_a)
        return (end_bounds(d_start, d_goal, c2, c_min, walk_g),
                end_bounds(d_goal, d_start, c2, c_min, walk_s))

    def _examine(self, side: _Side, start: Pose, goal: Pose, rows: NDArray[np.intp],
                 ends: _Ends, model: CostModel, validated: bool, best: float = math.inf
                 ) -> None:
        """Procedure End Portions for ``side`` on the spines ``rows`` (both directions of
        each); its candidates join the query's sources or targets. A spine's search ends
        at the first level whose candidates cannot cost less than ``best``
        (:meth:`_beyond_best`)."""
        rows = rows[~side.examined[rows]]
        if not rows.size:
            return
        side.examined[rows] = True
        side.maneuvers.reach(float(side.dist[rows].max()))
        reach = default_radius(self.limits, self.max_maneuvers)
        give_up = (partial(self._give_up, side, model, best) if math.isfinite(best)
                   else None)
        if side.goal:
            res = diverge_portions(goal, self.spines, self.world, self.limits,
                                   index=self.index, max_maneuvers=self.max_maneuvers,
                                   reverse=side.reverse, validated=validated, reasons=None,
                                   rows=rows, maneuvers=side.maneuvers, give_up=give_up)
            side.found += len(res.diverge_entries)
            side.found_near += sum(1 for e in res.diverge_entries
                                   if side.dist[e.spine] <= reach)
            self._add_targets(ends, model, res.diverge_entries, reverse=side.reverse)
        else:
            res = end_portions(start, self.spines, self.world, self.limits, index=self.index,
                               max_maneuvers=self.max_maneuvers, reverse=side.reverse,
                               validated=validated, reasons=None, rows=rows,
                               maneuvers=side.maneuvers, give_up=give_up)
            side.found += len(res.merge_entries)
            side.found_near += sum(1 for e in res.merge_entries if side.dist[e.spine] <= reach)
            self._add_sources(ends, model, res.merge_entries, reverse=side.reverse)
        side.results.append(res)

    def _finish_given_up(self, side: _Side, start: Pose, goal: Pose, ends: _Ends,
                         model: CostModel, validated: bool, where: NDArray[np.bool_]) -> None:
        """Search the spines of ``side`` given up where ``where`` holds to the end. A spine
        is given up only at a level below which it had no candidate, so this adds only
        what the cut left out."""
        rows = np.flatnonzero(side.given_up & where).astype(np.intp)
        if not rows.size:
            return
        side.given_up[rows] = False
        side.examined[rows] = False
        self._examine(side, start, goal, rows, ends, model, validated)

    def _give_up(self, side: _Side, model: CostModel, best: float, level: int,
                 rows: NDArray[np.intp]) -> NDArray[np.bool_]:
        """:meth:`_beyond_best`, noting the spines given up on ``side``."""
        out = self._beyond_best(side, model, best, level, rows)
        side.given_up[rows[out]] = True
        return out

    def _beyond_best(self, side: _Side, model: CostModel, best: float, level: int,
                     rows: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Per spine of ``rows``, whether no end portion of ``side`` onto it from the level
        ``level`` on can give a path that costs less than ``best``.

        Such an end portion starts with the prefix of one of the level's arcs (``level``
        cusps, each at least the reversal penalty, and the arcs driven to them) and goes on
        from that arc's start to the spine, at least the straight line: its length is at
        least ``max(lower, min over the arcs (prefix + distance))``. The spine's bound
        counts ``c2 lower`` for it (``docs/query.md``, "Reach"); the rest of the bound
        holds for any end portion. Deeper levels only add cusps and prefixes."""
        if not side.maneuvers.level(level):
            return np.ones(rows.shape[0], dtype=bool)
        aa = side.maneuvers.arrays(level)
        dist = point_segment_distance(aa.start[:, None, :], self._seg_a[rows],
                                      self._seg_b[rows])
        reach = np.min(aa.prefix_length[:, None] + dist, axis=0)
        lower = side.lower[rows]
        bound = (side.bound[rows] + model.c2 * np.maximum(reach - lower, 0.0)
                 + model.reversal_penalty * level)
        return ~(bound < best)

    def _add_sources(self, ends: _Ends, model: CostModel,
                     merges: Sequence[Entry[MergeCandidate]], *, reverse: bool) -> None:
        # An end's cost is c2 per metre (end pieces and lead) plus a penalty per cusp:
        # what the entries give, without assembling their pieces.
        ends.n_merges += len(merges)
        for m in merges:
            if not reverse:
                c = model.c2 * m.length + model.stops_cost([*m.directions, 1])
                ends.sources.append(NetEnd(DirectedSpine(m.spine, m.forward), m.t, c, False,
                                           partial(_merge_ends, m)))
                continue
            ds = DirectedSpine(m.spine, not m.forward)
            p1 = self.spines[m.spine].length - m.t
            # Driven turned around: every direction negated, the lead-in one more piece.
            base = model.c2 * m.length + model.stops_cost([*(-d for d in m.directions), -1, 1])
            flipped = _Flipped(partial(_merge_flipped, m))
            ends.sources.append(NetEnd(ds, p1, base, True, flipped.ends))
            nodes, pos = self._wp(ds)
            for node, x in zip(nodes.tolist(), pos.tolist(), strict=True):
                if x < p1 - T_TOL and self._is_exit[node]:
                    c = base + self._run_cost(model, ds, x, p1)
                    ends.sources.append(NetEnd(ds, x, c, True, flipped.ends, backing=p1 - x))

    def _add_targets(self, ends: _Ends, model: CostModel,
                     diverges: Sequence[Entry[DivergeCandidate]], *, reverse: bool) -> None:
        ends.n_diverges += len(diverges)
        for d in diverges:
            if not reverse:
                c = model.c2 * d.length + model.stops_cost([1, *d.directions])
                ends.targets.append(NetEnd(DirectedSpine(d.spine, d.forward), d.t, c, False,
                                           partial(_diverge_ends, d)))
                continue
            ds = DirectedSpine(d.spine, not d.forward)
            q1 = self.spines[d.spine].length - d.t
            base = model.c2 * d.length + model.stops_cost([1, -1, *(-x for x in d.directions)])
            flipped = _Flipped(partial(_diverge_flipped, d))
            ends.targets.append(NetEnd(ds, q1, base, True, flipped.ends))
            nodes, pos = self._wp(ds)
            for node, y in zip(nodes.tolist(), pos.tolist(), strict=True):
                if y > q1 + T_TOL and self._is_entry[node]:
                    c = base + self._run_cost(model, ds, q1, y)
                    ends.targets.append(NetEnd(ds, y, c, True, flipped.ends, backing=y - q1))

    def _search(
        self, ends: _Ends, model: CostModel, goal: Pose, overlay: Overlay | None = None
    ) -> _Found | None:
        """Best (source, target, legs, cost, search) over the graph (the net, or the net
        with bridges) and the direct runs."""
        net = self.net
        n = net.n_nodes if overlay is None else overlay.n_nodes
        # A source and a target without leads, at one position x of a directed spine, joined
        # by a walk that does not move (no turn, only runs of length 0 between waypoints at
        # x) would give a smooth piece of length zero: two reversed ends backing onto one
        # junction. Such sources start on twins of the waypoints at x (their out-edges; a
        # run to another waypoint at x goes to its twin) where only the targets that add
        # a lead or a run are attached; leaving x, a walk is back on the net itself.
        # The ends met so far on the net are kept from one round to the next (a round only
        # adds ends); a graph with bridges takes them all afresh.
        acc = ends.on_net if overlay is None else _Attached()
        self._attach_new(ends, model, acc, overlay)
        src_of = dict(acc.src_of)
        tgt_of = dict(acc.tgt_of)
        src_still, tgt_moving, still_at = acc.src_still, acc.tgt_moving, acc.still_at
        twin_of: list[int] = []  # twin n + k copies node twin_of[k]
        twin: dict[int, int] = {}  # node -> its twin, for the waypoints at a still source
        for node, (c, s, i) in src_still.items():
            group = acc.groups.get(node)
            if group is None:
                nodes, pos = self._wp(s.ds, overlay)
                j = int(np.searchsorted(pos, float(pos[i]) + T_TOL, side="right"))
                group = acc.groups[node] = [int(v) for v in nodes[i:j].tolist()]
            if still_at.isdisjoint(group):
                if c < src_of.get(node, (math.inf, s))[0]:
                    src_of[node] = (c, s)
                continue
            for v in group:
                if v not in twin:
                    twin[v] = n + len(twin_of)
                    twin_of.append(v)
                    if v in tgt_moving:
                        tgt_of[twin[v]] = tgt_moving[v]
            src_of[twin[node]] = (c, s)
        best: _Found | None = None
        # The real nodes' costs, for the next round's bounds (a twin is a copy of a node
        # with a cost no lower: the bounds over the real nodes hold for it too).
        if overlay is None:
            ends.target_costs = {k: v[0] for k, v in tgt_of.items() if k < n}
        last = ends.last_search if overlay is None and not twin_of else None
        if last is not None and self._nothing_better(last, src_of, tgt_of, model, goal):
            # The ends this round added cannot beat the last search's path: searching
            # again would find none cheaper.
            best = last.found
            src_of = {}
        elif overlay is None:
            ends.last_search = None if twin_of else _LastSearch(
                {k: v[0] for k, v in src_of.items()}, {k: v[0] for k, v in tgt_of.items()},
                None)
        if src_of and tgt_of and not self._can_reach(ends, src_of, tgt_of, twin_of, overlay):
            # No target is reachable from any source: the search would find nothing (its
            # walks are walks of the graph), and it would walk all the sources reach.
            src_of = {}
        if src_of and tgt_of:
            targets = {k: v[0] for k, v in tgt_of.items()}
            # The landmarks measured the net without bridges: a bridge may shorten their
            # distances, so with one only the straight-line bound holds.
            marks = self._landmarks.get(model) if overlay is None else None
            xy = self._xy if overlay is None else overlay.xy
            if overlay is None:
                csr: tuple[np.ndarray, np.ndarray] = self._csr
                weights = self._edge_cost_array(model)
            else:
                csr = (overlay.edge_start, overlay.edge_dst)
                weights = self._overlay_weights(overlay, model)
            # The plain search's out-edges, only for a search with twins.
            starts, heads = ((self._csr_lists if overlay is None else _as_lists(*csr))
                             if twin_of else ([], []))

            def out(u: int) -> list[tuple[int, int]]:
                lo, hi = starts[u], starts[u + 1]
                return list(zip(range(lo, hi), heads[lo:hi], strict=True))

            def twin_out(u: int) -> list[tuple[int, int]]:
                if u < n:
                    return out(u)
                here = twin_of[u - n]
                # a run of length 0 to another waypoint at x stays among the twins
                return [(e, twin[v] if v in twin and self._xy_same(here, v, xy) else v)
                        for e, v in out(here)]

            sources = {k: v[0] for k, v in src_of.items()}
            bound = GoalBound(xy, (goal.x, goal.y), model.c_min, marks)
            if twin_of:
                h_arr = bound.values({k: c for k, c in targets.items() if k < n})
                h = h_arr.tolist() + [h_arr[k] for k in twin_of]
                res = shortest_path(n + len(twin_of), twin_out, weights.__getitem__, sources,
                                    targets, heuristic=h.__getitem__)
            else:
                # The same search, compiled, on the graph's arrays, the bound made only
                # where the search goes.
                res = shortest_path_arrays(*csr, weights, sources, targets, heuristic=bound)
            if res is not None:
                legs = self._legs(res.edges, overlay)
                src, tgt = src_of[res.source][1], tgt_of[res.target][1]
                if twin_of:
                    # Report the graph's own nodes, not the twins.
                    real_nodes = tuple(u if u < n else twin_of[u - n] for u in res.nodes)
                    res = replace(res, nodes=real_nodes, source=real_nodes[0],
                                  target=real_nodes[-1])
                # The frontier is for the next round only: the result does not keep it.
                frontier, res = res.frontier, replace(res, frontier=None)
                best = (src, tgt, legs, res.cost, res)
                if ends.last_search is not None and overlay is None and not twin_of:
                    ends.last_search.found = best
                    ends.last_search.frontier = frontier
        # Direct runs S1 -> G1 along one directed spine, without a waypoint in between (the
        # first of the least cost in the order of the sources, then of the targets).
        if acc.direct is not None and (best is None or acc.direct[0] < best[3]):
            c, _, _, src, tgt = acc.direct
            best = (src, tgt, [([], None)], c, None)
        return best

    def _attach_targets(self, ends: _Ends, model: CostModel) -> None:
        """Meet the net with the ends found since the last search and note the targets'
        costs (``ends.target_costs``, as :meth:`_search` does), without searching."""
        self._attach_new(ends, model, ends.on_net, None)
        n = self.net.n_nodes
        ends.target_costs = {k: v[0] for k, v in ends.on_net.tgt_of.items() if k < n}

    def _attach_new(self, ends: _Ends, model: CostModel, acc: _Attached,
                    overlay: Overlay | None) -> None:
        """Meet the graph with the ends of ``ends`` that ``acc`` has not met yet: their
        nodes' least costs (the first end of the least cost at a node, in the order the
        ends were found) and the direct runs they make with the others."""
        new_src = range(acc.n_sources, len(ends.sources))
        new_tgt = range(acc.n_targets, len(ends.targets))
        for k in new_src:
            s = ends.sources[k]
            acc.src_by_ds.setdefault(s.ds, []).append(k)
            at = self._attach(ends, model, s, source=True, overlay=overlay)
            if at is None:
                continue
            node, c, i, still = at
            if still:
                if c < acc.src_still.get(node, (math.inf,))[0]:
                    acc.src_still[node] = (c, s, i)
            elif c < acc.src_of.get(node, (math.inf, s))[0]:
                acc.src_of[node] = (c, s)
        for k in new_tgt:
            g = ends.targets[k]
            acc.tgt_by_ds.setdefault(g.ds, []).append(k)
            at = self._attach(ends, model, g, source=False, overlay=overlay)
            if at is None:
                continue
            node, c, _, still = at
            if c < acc.tgt_of.get(node, (math.inf, g))[0]:
                acc.tgt_of[node] = (c, g)
            if still:
                acc.still_at.add(node)
            elif c < acc.tgt_moving.get(node, (math.inf, g))[0]:
                acc.tgt_moving[node] = (c, g)
        # The pairs with a new source, then those of an old source with a new target.
        pairs = [(si, gi) for si in new_src
                 for gi in acc.tgt_by_ds.get(ends.sources[si].ds, ())]
        pairs += [(si, gi) for gi in new_tgt
                  for si in acc.src_by_ds.get(ends.targets[gi].ds, ()) if si < acc.n_sources]
        for si, gi in pairs:
            s, g = ends.sources[si], ends.targets[gi]
            if g.t < s.t - T_TOL:
                continue
            if g.t - s.t <= T_TOL and not (s.has_lead or g.has_lead):
                continue  # no smooth piece at all
            c = s.cost + self._run_cost(model, s.ds, s.t, g.t) + g.cost
            if acc.direct is None or (c, si, gi) < acc.direct[:3]:
                acc.direct = (c, si, gi, s, g)
        acc.n_sources, acc.n_targets = len(ends.sources), len(ends.targets)

    def _nothing_better(self, last: _LastSearch, src_of: Mapping[int, tuple[float, NetEnd]],
                        tgt_of: Mapping[int, tuple[float, NetEnd]], model: CostModel,
                        goal: Pose) -> bool:
        """Whether the search of the net over ``src_of`` and ``tgt_of`` would find no path
        cheaper than the ``last`` one's, which found a path; the last path then stands.

        Ends only join from round to round, and a node's cost only falls. A walk between
        ends the last search had costs no less than its path. A walk from a source new or
        cheaper at its node costs at least its cost plus the search's bound from there
        (:meth:`planner.query.search.GoalBound.at`, over every target); a walk to a new or
        cheaper target, at least the target's cost plus the larger of: the least over the
        sources of their cost plus the pair's bound
        (:meth:`planner.query.search.GoalBound.between`), and, from the sources the last
        search had, what it knew of the target's node (its :class:`Frontier`, with the
        bound it searched with). Nothing better when every such bound is above the last
        path's cost (by more than rounding)."""
        if last.found is None:
            return False
        top = last.found[3]
        # A bound equal to the path's cost up to rounding does not rule a walk out.
        top += 1e-9 * max(1.0, abs(top))
        new_s = [k for k, (c, _) in src_of.items() if c < last.sources.get(k, math.inf)]
        new_t = [k for k, (c, _) in tgt_of.items() if c < last.targets.get(k, math.inf)]
        if not new_s and not new_t:
            return True
        bound = GoalBound(self._xy, (goal.x, goal.y), model.c_min, self._landmarks.get(model))
        if new_s:
            targets = {k: v[0] for k, v in tgt_of.items()}
            nodes = np.array(new_s, dtype=np.intp)
            cost = np.array([src_of[k][0] for k in new_s])
            if bool(np.any(cost + bound.at(nodes, targets) <= top)):
                return False
        if new_t:
            s_nodes = np.fromiter(src_of.keys(), dtype=np.intp, count=len(src_of))
            s_cost = np.array([v[0] for v in src_of.values()])
            t_nodes = np.array(new_t, dtype=np.intp)
            t_cost = np.array([tgt_of[k][0] for k in new_t])
            reach = (s_cost[:, None] + bound.between(s_nodes, t_nodes)).min(axis=0)
            if last.frontier is not None:
                # From the sources of the last search (a new or cheaper source was ruled
                # out above, whatever the target).
                reach = np.maximum(reach, last.frontier.lower_bounds(
                    t_nodes, bound.at(t_nodes, last.targets)))
            if bool(np.any(reach + t_cost <= top)):
                return False
        return True

    def _can_reach(self, ends: _Ends, src_of: dict[int, tuple[float, NetEnd]],
                   tgt_of: dict[int, tuple[float, NetEnd]], twin_of: list[int],
                   overlay: Overlay | None) -> bool:
        """Whether a walk of the graph (the net, or the net with bridges) from a source's
        node reaches a target's node (a twin counts as the node it copies)."""
        n = self.net.n_nodes if overlay is None else overlay.n_nodes
        seeds = np.array(sorted({k if k < n else twin_of[k - n] for k in src_of}),
                         dtype=np.int64)
        heads = np.array([k if k < n else twin_of[k - n] for k in tgt_of], dtype=np.int64)
        if overlay is None:
            # A target in a source's strongly connected component is reached from it:
            # no walk needed (most of a building's net is one component).
            labels = self._components
            if bool(np.isin(labels[heads], labels[seeds]).any()):
                return True
            if ends.reached is None:
                ends.reached = np.zeros(n, dtype=bool)
            seen = ends.reached
            extend_reached(*self._csr, seen, seeds)
        else:
            seen = reached(overlay.edge_start, overlay.edge_dst, seeds.tolist())
        return bool(seen[heads].any())

    def _legs(self, walked: Sequence[int], overlay: Overlay | None) -> list[_Leg]:
        """The walk of CSR edges ``walked`` cut into its smooth pieces: each one's turns
        and the bridge that ends it."""
        net = self.net
        legs: list[_Leg] = []
        turns: list[int] = []
        for e in walked:
            edge = int(e) if overlay is None else overlay.edge_of(int(e))
            bridge = None if overlay is None else overlay.bridge_of(edge)
            if bridge is not None:
                legs.append((turns, bridge))
                turns = []
            elif edge < net.n_edges and int(net.edge_kind[edge]) == int(EdgeKind.TURN):
                turns.append(int(net.vertices[int(net.edge_src[edge])].turn))
        legs.append((turns, None))
        return legs

    def _attach(self, ends: _Ends, model: CostModel, end: NetEnd, *, source: bool,
                overlay: Overlay | None = None) -> tuple[int, float, int, bool] | None:
        """Where a source (the first waypoint at or after its ``t``) or a target (the last
        at or before) meets the graph, with the cost to (from) it: made once per end and
        graph."""
        key = (id(end), id(overlay))
        if key in ends.attached:
            return ends.attached[key]
        if overlay is not None:
            ends.overlays[id(overlay)] = overlay
        nodes, pos = self._wp(end.ds, overlay)
        out: tuple[int, float, int, bool] | None = None
        if source:
            i = int(pos.searchsorted(end.t - T_TOL, side="left"))
            if i < pos.shape[0]:
                x = float(pos[i])
                c = end.cost + self._run_cost(model, end.ds, end.t, x)
                out = (int(nodes[i]), c, i, not end.has_lead and x - end.t <= T_TOL)
        else:
            j = int(pos.searchsorted(end.t + T_TOL, side="right")) - 1
            if j >= 0:
                x = float(pos[j])
                c = end.cost + self._run_cost(model, end.ds, x, end.t)
                out = (int(nodes[j]), c, j, not end.has_lead and end.t - x <= T_TOL)
        ends.attached[key] = out
        return out

    # ------------------------------------------------------------------ assembly

    def _start_pieces(self, s: NetEnd) -> tuple[Piece, ...]:
        if s.backing <= 0.0:
            return s.pieces
        spine = self.spines[s.ds.spine]
        back = Line(directed_pose(spine, s.ds.forward, s.t + s.backing), s.backing)
        last = s.pieces[-1]
        if last.direction != -1:
            raise InvariantError("a reversed start does not end backing onto the spine")
        return (*s.pieces[:-1], Piece(-1, (*last.segments, back)))

    def _goal_pieces(self, g: NetEnd) -> tuple[Piece, ...]:
        if g.backing <= 0.0:
            return g.pieces
        spine = self.spines[g.ds.spine]
        back = Line(directed_pose(spine, g.ds.forward, g.t), g.backing)
        first = g.pieces[0]
        if first.direction != -1:
            raise InvariantError("a reversed goal does not start backing off the spine")
        return (Piece(-1, (back, *first.segments)), *g.pieces[1:])

    def _assemble(self, s: NetEnd, g: NetEnd, legs: list[_Leg]) -> Path:
        """The path of a walk: the start's pieces, one smooth piece per leg (the bridges'
        maneuvers between them; a bridge the robot drives through without stopping joins
        its two legs' pieces), the goal's pieces."""
        for end in (s, g):
            if bool(end.lead) != end.has_lead:
                raise InvariantError(f"the end {end} was searched as having a lead "
                                     f"({end.has_lead}) and was assembled otherwise")
        pieces: list[Piece] = list(self._start_pieces(s))
        ds, t_from = s.ds, s.t
        lead: tuple[Segment, ...] = s.lead
        for turns, bridge in legs:
            end_ds, t_to = (g.ds, g.t) if bridge is None else (bridge.stop_ds, bridge.stop_t)
            if turns:
                last = self.net.spine_net.turns[turns[-1]].outgoing
                if last != end_ds:
                    raise InvariantError(f"a leg of the walk ends on {last}, not on {end_ds}")
            elif ds != end_ds:
                raise InvariantError(f"a leg without turns joins {ds} and {end_ds}")
            try:
                route = self.net.route_path(turns, t_from, t_to, spine=ds)
            except ValueError as exc:
                raise InvariantError(f"the search's walk is not a walk of the net: {exc}"
                                     ) from exc
            tail = g.lead if bridge is None else ()
            segments = (*lead, *route.pieces[0].segments, *tail)
            if (bridge is not None and bridge.moving and segments
                    and abs(float(segments[-1].kappa([segments[-1].length])[0])) <= 1e-9):
                # The robot drives on through P: the next leg continues this smooth piece.
                ds, t_from, lead = bridge.land_ds, bridge.land_t, (*segments,
                                                                   *bridge.lead_in)
                continue
            if segments:
                pieces.append(Piece(1, segments, smooth=True))
            if bridge is not None:
                pieces.extend(bridge.end_pieces)
                ds, t_from, lead = bridge.land_ds, bridge.land_t, bridge.lead_in
        pieces.extend(self._goal_pieces(g))
        return Path(tuple(pieces))

    def _check_path(self, path: Path, start: Pose, goal: Pose, *, single: bool = True
                    ) -> None:
        """The validator's rules (``single``: exactly one smooth piece, as a walk of the
        net without bridges has) and the path's ends at ``S`` and ``G``."""
        check(path, self.world, self.limits, require_smooth_middle=True, single_smooth=single)
        for which, want, got in (("start", start, path.start), ("goal", goal, path.end)):
            dp, dt = pose_gap(want, got)
            if dp > END_TOL or dt > END_TOL:
                raise InvariantError(
                    f"the path's {which} {got} misses the query's {which} {want} "
                    f"({dp:.3g} m, {dt:.3g} rad)"
                )


def _as_lists(edge_start: np.ndarray, edge_dst: np.ndarray) -> tuple[list[int], list[int]]:
    """A CSR graph's arrays as Python lists: node ``u``'s out-edges are the CSR edges
    ``start[u] .. start[u + 1] - 1``, their heads ``dst[start[u]:start[u + 1]]``."""
    return edge_start.tolist(), edge_dst.tolist()


def _rows_left(sides: Sequence[_Side], best: float) -> bool:
    """Whether some end has a spine not examined yet whose bound is below ``best``."""
    return any(sd.next_rows(best, 1).size for sd in sides)


def _ds_key(ds: DirectedSpine) -> int:
    """The net's directed-spine id: ``2 * spine`` forward, ``2 * spine + 1`` backward."""
    return 2 * ds.spine + (0 if ds.forward else 1)


__all__ = [
    "QueryPlanner",
]
