"""Bridges: maneuvers over the junctions the smoothing layer cut out of the net.

Where a door or a corridor is too narrow for a smoothed turn, the smoothing layer removes
the turns of a junction (V.D) and the net may fall apart there, although the robot can
still get through by stopping and maneuvering. A *bridge* is such a maneuver: the robot
drives along a removed turn's incoming directed spine into the junction, stops on it at
``P``, and merges into the other spine with the end portions' own construction
(Procedure Merge from the pose at ``P``: arcs with cusps, the smooth departure, the
tangent line and the final spiral, VI.C-VI.E), landing at ``Q`` from where the next
smooth piece goes on. Bridges are built only for removed turns where the net is cut,
once each, validated like end portions.

A spine may also end without a junction (a *dead end*: the stretch past its last
junction leads nowhere in the net), as where the spine through a narrow door stops short
of the room's spines, a little to its side: no turn was ever made there, so none was
removed, yet the robot can drive to the end, stop, and merge into a spine nearby. The
same construction bridges that gap: a stop at the dead end (or :data:`STOP_BACK` before
it), the merge into each spine within :data:`DEAD_END_REACH` of it; and the other way,
a stop on such a spine beside the dead end and the merge into the dead end's spine.
These are our extension of the thesis's net (which joins spines only where they cross).

Besides the merges, each stop is offered *smooth bridges*: the robot arrives at ``P`` on
its spine's line with curvature 0, which is how a direct join (:mod:`planner.query.direct`:
line, spiral, line, or spiral, line, spiral) starts, so the shortest valid direct join
from ``P`` onto a directed spine (landing within :data:`LAND_BEFORE` before to
:data:`LAND_AFTER` after the point of the spine nearest ``P``) is a bridge the robot
drives through without stopping. They are tried onto each directed spine a merge from
``P`` lands on, or onto each direction of every spine merged into where none lands. A
smooth bridge fits where the net's own turn did not because it need not turn at the
junction: its spirals may start before it, or after a line that takes the robot through
the door first. Where the merges land on a directed spine that no smooth bridge from the
stops reaches, the join may also depart earlier, from the nearest of the points
:data:`DEPART_STEP` apart back to :data:`DEPART_BACK` before the stop where one is valid:
there its turn starts elsewhere, and its landings lie elsewhere, than from the two stops.

:class:`Overlay` is the net's graph with bridges: their stops and landings become
waypoints of their directed spines, joined to the chains by runs, and each bridge an
edge from its stop to its landing. A walk through a bridge is two smooth pieces with a
stop (and maybe cusps) between them; the query planner pays them through the reversal
and stop penalties (``docs/query.md``, "Bridges"). Where the maneuver is a departure
from ``P`` with curvature 0 and no end pieces, the robot need not stop there: the spine
arrives at ``P`` on its line, so the two smooth pieces are one (:attr:`Bridge.moving`).

Lengths in [m], costs in the model's units.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.curves.path import Piece, Segment
from planner.endportions.candidates import MergeCandidate, non_cusp_stops
from planner.endportions.index import SpineIndex
from planner.endportions.procedure import end_portions
from planner.geometry import FloatArray, Point, Pose, wrap_angle
from planner.limits import Limits
from planner.query.direct import Rest, direct_join
from planner.query.geodesic import FreeGrid
from planner.query.search import reached_from_csr
from planner.roadmaps.smoothnet import EdgeKind, SmoothNet
from planner.roadmaps.spinenet import (
    DirectedSpine,
    Spine,
    SpineNet,
    directed_param,
    directed_pose,
)
from planner.world.model import World

#: How far before the junction a bridge may also stop [m] (besides on the junction).
STOP_BACK = 1.5

#: How far from a dead end a spine it may be bridged into may lie [m]: beyond the gap a
#: narrow door leaves between a spine's end and the next spine, within what three
#: maneuvers of the end portions reach from a stop.
DEAD_END_REACH = 2.0

#: How far before the point of the other spine nearest a stop a smooth bridge may land
#: [m], and how far after it; landings are tried every :data:`LAND_STEP` [m].
LAND_BEFORE = 1.0
LAND_AFTER = 5.0
LAND_STEP = 0.5

#: How far before the stop at a junction or a dead end a smooth bridge may also depart
#: [m], and the step of its departures there [m] (module docstring).
DEPART_BACK = 3.0
DEPART_STEP = 0.25

#: Two positions on a spine closer than this are the same [m].
_T_TOL = 1e-6

#: A curvature this small is zero [1/m].
_KAPPA_TOL = 1e-9


@dataclass(frozen=True)
class Bridge:
    """A maneuver from a stop on one directed spine onto another (module docstring).

    Attributes
    ----------
    junction
        The junction (its turns were all removed), ``None`` for a bridge from a dead end.
    stop_ds, stop_t
        The directed spine the robot stops on, and where [m from its start].
    land_ds, land_t
        The directed spine it merges into, and where the merge lands [m].
    merge
        The maneuver from the pose at the stop: its end pieces, then the lead-in of the
        smooth piece that lands on ``land_ds``.
    """

    junction: int | None
    stop_ds: DirectedSpine
    stop_t: float
    land_ds: DirectedSpine
    land_t: float
    merge: MergeCandidate

    @property
    def end_pieces(self) -> tuple[Piece, ...]:
        """The pieces driven between the two smooth pieces."""
        return self.merge.end_pieces

    @property
    def lead_in(self) -> tuple[Segment, ...]:
        """The first segments of the smooth piece after the bridge."""
        return self.merge.lead_in

    @property
    def length(self) -> float:
        """Length of the maneuver from the stop to the landing [m]."""
        return self.merge.length

    @functools.cached_property
    def moving(self) -> bool:
        """Whether the robot drives through ``P`` without stopping: the maneuver has no end
        pieces and its lead-in leaves ``P`` with curvature 0 (a departure spiral or a line),
        as the spine it stops on arrives there, so the smooth pieces before and after it
        are one."""
        if self.merge.end_pieces or not self.merge.lead_in:
            return False
        return abs(float(self.merge.lead_in[0].kappa([0.0])[0])) <= _KAPPA_TOL

    @property
    def directions(self) -> tuple[int, ...]:
        """Directions of every piece from the smooth piece before the bridge to the one
        after it, both included (+1 forward); one when the robot does not stop
        (:attr:`moving`)."""
        if self.moving:
            return (1,)
        return (1, *(p.direction for p in self.merge.end_pieces), 1)

    @property
    def stops(self) -> int:
        """Its stops that are not cusps (the stop at ``P`` is one when the robot leaves it
        forward)."""
        return non_cusp_stops(self.directions)


def _no_stops(directions: Sequence[int]) -> float:
    """The penalty of a smooth bridge's stops: it has none."""
    return 0.0


def _smooth_bridge(junction: int | None, ds: DirectedSpine, t: float, pose: Pose,
                   land: DirectedSpine, spine: Spine, world: World, limits: Limits,
                   grid: FreeGrid | None) -> Bridge | None:
    """The smooth bridge (module docstring) from ``pose``, at ``t`` [m] on ``ds``, onto
    ``land`` (whose spine is ``spine``), or None where no direct join is valid."""
    near = directed_param(spine, land.forward,
                          min(max(spine.param_of(Point(pose.x, pose.y)), 0.0), spine.length))
    lands = np.arange(max(near - LAND_BEFORE, 0.0), min(near + LAND_AFTER, spine.length)
                      + _T_TOL, LAND_STEP)
    if lands.size == 0:
        return None
    goals = [Rest(directed_pose(spine, land.forward, float(x))) for x in lands.tolist()]
    # Cost per metre 1: the shortest join; the bridge's cost is the query model's.
    join = direct_join(world, limits, [Rest(pose)], goals, 1.0, _no_stops, grid=grid)
    if join is None:
        return None
    lead_in = join.pieces[-1].segments
    turn = abs(wrap_angle(goals[join.goal].pose.theta - pose.theta))
    merge = MergeCandidate(spine=land.spine, forward=land.forward, s0=pose,
                           entry_t=float(lands[join.goal]), end_pieces=(), lead_in=lead_in,
                           backward_arcs=0, arcs=0, merge_deflection=turn, mode="DJ")
    return Bridge(junction, ds, t, land, merge.entry_t, merge)


def _stop_and_merge(net: SmoothNet, junction: int | None, ds: DirectedSpine, t: float,
                    rows: NDArray[np.intp], world: World, limits: Limits, index: SpineIndex,
                    max_maneuvers: int, grid: FreeGrid | None) -> list[Bridge]:
    """The bridges from a stop on ``ds`` at ``t`` [m]: Procedure Merge (validated) from the
    pose there into each direction of the spines ``rows``, and the smooth bridge
    (module docstring) into each directed spine a merge lands on (into each direction
    of ``rows`` where none does)."""
    spines = net.spine_net.spines
    pose = directed_pose(spines[ds.spine], ds.forward, t)
    res = end_portions(pose, spines, world, limits, index=index, max_maneuvers=max_maneuvers,
                       validated=True, reasons=None, rows=rows)
    out = [Bridge(junction, ds, t, DirectedSpine(m.spine, m.forward), m.entry_t, m)
           for m in res.merges]
    # Where a merge lands, or onto every spine where none does: near a ragged dead end
    # dozens of spines lie within reach, and a join onto each costs more than all the
    # merges, so the joins go where the merges say a spine is worth landing on, and
    # everywhere only where the merges give no way on at all.
    lands = list(dict.fromkeys(b.land_ds for b in out)) or [
        DirectedSpine(row, forward) for row in rows.tolist() for forward in (True, False)]
    for land in lands:
        smooth = _smooth_bridge(junction, ds, t, pose, land, spines[land.spine], world,
                                limits, grid)
        if smooth is not None:
            out.append(smooth)
    return out


def _depart_earlier(junction: int | None, ds: DirectedSpine, t_end: float,
                    built: Sequence[Bridge], spines: Sequence[Spine], world: World,
                    limits: Limits, grid: FreeGrid | None) -> list[Bridge]:
    """Smooth bridges that leave ``ds`` before the stop at ``t_end`` [m]: onto each
    directed spine a bridge of ``built`` lands on and no smooth bridge of them does, from
    the first of the points :data:`DEPART_STEP` apart, back to :data:`DEPART_BACK`
    before ``t_end``, where a direct join onto it is valid (nearest first; ``built``'s
    own stops are not tried again)."""
    tried = {round(b.stop_t, 6) for b in built if b.stop_ds == ds}
    smooth = {b.land_ds for b in built if b.merge.mode == "DJ"}
    lands = [d for d in dict.fromkeys(b.land_ds for b in built) if d not in smooth]
    steps = round(DEPART_BACK / DEPART_STEP)
    ts = [t for t in (t_end - k * DEPART_STEP for k in range(1, steps + 1))
          if t >= 0.0 and round(t, 6) not in tried]
    spine = spines[ds.spine]
    out: list[Bridge] = []
    for land in lands:
        for t in ts:
            pose = directed_pose(spine, ds.forward, t)
            bridge = _smooth_bridge(junction, ds, t, pose, land, spines[land.spine], world,
                                    limits, grid)
            if bridge is not None:
                out.append(bridge)
                break
    return out


def turn_bridges(net: SmoothNet, turns: Sequence[int], world: World, limits: Limits,
                 index: SpineIndex, max_maneuvers: int, grid: FreeGrid | None = None
                 ) -> tuple[Bridge, ...]:
    """The bridges of removed ``turns`` (spine-net turn indices): from a stop on the
    junction on the turn's incoming directed spine, and from one :data:`STOP_BACK` before
    it, the merge (validated) into each direction of the other spine, and the smooth
    bridges that depart before the junction (:func:`_depart_earlier`); each stop once."""
    sn = net.spine_net
    out: list[Bridge] = []
    seen: set[tuple[int, bool, float]] = set()
    for k in turns:
        turn = sn.turns[k]
        j = sn.junctions[turn.junction]
        a = turn.incoming
        spine_a = sn.spines[a.spine]
        other = j.spine_j if a.spine == j.spine_i else j.spine_i
        stops = [min(max(t, 0.0), spine_a.length) for t in (turn.lg_in, turn.lg_in - STOP_BACK)]
        key = (a.spine, a.forward, round(stops[0], 9))
        if key in seen:
            continue
        seen.add(key)
        here: list[Bridge] = []
        for t in dict.fromkeys(stops):
            here += _stop_and_merge(net, turn.junction, a, t,
                                    np.array([other], dtype=np.intp), world, limits, index,
                                    max_maneuvers, grid)
        out += here + _depart_earlier(turn.junction, a, stops[0], here, sn.spines, world,
                                      limits, grid)
    return tuple(out)


@dataclass(frozen=True)
class DeadEnd:
    """The end of a directed spine that no junction is at (module docstring).

    Attributes
    ----------
    ds
        The directed spine.
    point
        Its end [m].
    """

    ds: DirectedSpine
    point: Point


def dead_ends(sn: SpineNet) -> tuple[DeadEnd, ...]:
    """Every directed spine whose end no junction is at, in the order of the spines
    (forward first)."""
    n = len(sn.spines)
    length = np.array([sp.length for sp in sn.spines], dtype=float)
    spine = np.array([[j.spine_i, j.spine_j] for j in sn.junctions],
                     dtype=np.intp).reshape(-1)
    t = np.array([[j.t_i, j.t_j] for j in sn.junctions], dtype=float).reshape(-1)
    at_b = np.zeros(n, dtype=bool)  # a junction at the b end: the forward end is not dead
    at_a = np.zeros(n, dtype=bool)
    at_b[spine[t >= length[spine] - _T_TOL]] = True
    at_a[spine[t <= _T_TOL]] = True
    out: list[DeadEnd] = []
    for k, sp in enumerate(sn.spines):
        if not at_b[k]:
            out.append(DeadEnd(DirectedSpine(k, True), sp.b))
        if not at_a[k]:
            out.append(DeadEnd(DirectedSpine(k, False), sp.a))
    return tuple(out)


def dead_end_bridges(net: SmoothNet, end: DeadEnd, onto: NDArray[np.intp], world: World,
                     limits: Limits, index: SpineIndex, max_maneuvers: int,
                     grid: FreeGrid | None = None) -> tuple[Bridge, ...]:
    """The bridges from a dead end into the spines ``onto``: from a stop at the end, and
    from one :data:`STOP_BACK` before it, the merges (validated) into each direction of
    each, and the smooth bridges that depart before the end (:func:`_depart_earlier`)."""
    spine = net.spine_net.spines[end.ds.spine]
    out: list[Bridge] = []
    stops = sorted({spine.length, max(spine.length - STOP_BACK, 0.0)}, reverse=True)
    for t in stops:
        out += _stop_and_merge(net, None, end.ds, t, onto, world, limits, index,
                               max_maneuvers, grid)
    out += _depart_earlier(None, end.ds, spine.length, out, net.spine_net.spines, world,
                           limits, grid)
    return tuple(out)


def dead_start_bridges(net: SmoothNet, end: DeadEnd, spine: int, world: World,
                       limits: Limits, index: SpineIndex, max_maneuvers: int,
                       grid: FreeGrid | None = None) -> tuple[Bridge, ...]:
    """The bridges into the spine of a dead end from spine ``spine`` near it: from a stop
    on each direction of ``spine`` beside the dead end (at the dead end's projection),
    the merges (validated) into the dead end's spine (into the directed spine that starts
    there, or the other way), and the smooth bridges that depart before it."""
    other = net.spine_net.spines[spine]
    out: list[Bridge] = []
    t_a = min(max(other.param_of(end.point), 0.0), other.length)
    for fwd in (True, False):
        ds, t = DirectedSpine(spine, fwd), directed_param(other, fwd, t_a)
        here = _stop_and_merge(net, None, ds, t, np.array([end.ds.spine], dtype=np.intp),
                               world, limits, index, max_maneuvers, grid)
        out += here + _depart_earlier(None, ds, t, here, net.spine_net.spines, world, limits,
                                      grid)
    return tuple(out)


def _ds_id(ds: DirectedSpine) -> int:
    return 2 * ds.spine + (0 if ds.forward else 1)


@dataclass(frozen=True)
class _NewEdge:
    """An edge the overlay adds: a run on ``ds`` from ``t0`` to ``t1``, or a bridge."""

    kind: int
    ds: DirectedSpine | None
    t0: float
    t1: float
    bridge: int


#: :class:`_NewEdge` kinds.
RUN, BRIDGE = 0, 1


class Overlay:
    """The net's graph with bridges (module docstring).

    Node numbers: the net's, then two per bridge (its stop, its landing). Edge ids: the
    net's, then the overlay's runs and bridges (:attr:`new_edges`, in order).
    :attr:`edge_start` and :attr:`edge_dst` are the CSR arrays of all of them, edge
    ``k`` of the CSR being the edge id ``perm[k]``.

    Parameters
    ----------
    net
        The smooth net.
    bridges
        The bridges.
    xy
        The net's node positions ``(N, 2)`` [m].
    """

    def __init__(self, net: SmoothNet, bridges: Sequence[Bridge], xy: FloatArray) -> None:
        self.net = net
        self.bridges = tuple(bridges)
        n = net.n_nodes
        self.n_base = n
        spines = net.spine_net.spines
        # Every waypoint of every directed spine a bridge touches, old and new, in order.
        chains: dict[int, list[tuple[float, int]]] = {}
        new_xy: list[tuple[float, float]] = []
        new_ds: list[int] = []
        new_t: list[float] = []
        ends: list[tuple[int, int]] = []

        def add_node(ds: DirectedSpine, t: float) -> int:
            node = n + len(new_ds)
            p = directed_pose(spines[ds.spine], ds.forward, t)
            new_xy.append((p.x, p.y))
            new_ds.append(_ds_id(ds))
            new_t.append(t)
            key = _ds_id(ds)
            if key not in chains:
                nodes, pos = net.waypoints(ds)
                chains[key] = list(zip(pos.tolist(), nodes.tolist(), strict=True))
            chains[key].append((t, node))
            return node

        for b in self.bridges:
            ends.append((add_node(b.stop_ds, b.stop_t), add_node(b.land_ds, b.land_t)))
        self.new_edges: list[_NewEdge] = []
        src: list[int] = []
        dst: list[int] = []
        for key, chain in chains.items():
            chain.sort()
            ds = DirectedSpine(key // 2, key % 2 == 0)
            for (t0, u), (t1, v) in itertools.pairwise(chain):
                if u >= n or v >= n:
                    src.append(u)
                    dst.append(v)
                    self.new_edges.append(_NewEdge(RUN, ds, t0, t1, -1))
        for k, (u, v) in enumerate(ends):
            src.append(u)
            dst.append(v)
            self.new_edges.append(_NewEdge(BRIDGE, None, 0.0, 0.0, k))
        self.n_nodes = n + len(new_ds)
        self.node_ds = np.concatenate([net.node_ds, np.array(new_ds, dtype=net.node_ds.dtype)])
        self.node_t = np.concatenate([net.node_t, np.array(new_t, dtype=float)])
        self.xy = np.concatenate([xy, np.array(new_xy, dtype=float).reshape(-1, 2)])
        all_src = np.concatenate([net.edge_src, np.array(src, dtype=np.intp)])
        all_dst = np.concatenate([net.edge_dst, np.array(dst, dtype=np.intp)])
        self.perm: NDArray[np.intp] = np.argsort(all_src, kind="stable").astype(np.intp)
        self.edge_dst = np.ascontiguousarray(all_dst[self.perm], dtype=np.int64)
        start = np.zeros(self.n_nodes + 1, dtype=np.int64)
        np.add.at(start, all_src + 1, 1)
        self.edge_start = np.cumsum(start).astype(np.int64)
        self.n_base_edges = int(net.edge_src.shape[0])
        # The chains as arrays, for the sources' and targets' waypoints.
        self._chains = {key: (np.array([v for _, v in c], dtype=np.intp),
                              np.array([t for t, _ in c], dtype=float))
                        for key, c in chains.items()}
        self.bridge_nodes = tuple(ends)
        self.new_nodes = len(new_ds)

    def waypoints(self, ds: DirectedSpine) -> tuple[NDArray[np.intp], FloatArray] | None:
        """The waypoints of ``ds`` in chain order with their positions, where a bridge
        added some (None: the net's)."""
        return self._chains.get(_ds_id(ds))

    def costs(self, base: FloatArray, c1: float, c2: float, stop_cost: Sequence[float]
              ) -> FloatArray:
        """Per CSR edge, its cost: the net's ``base`` (per edge id), the overlay's runs
        under 8.6 (``c1`` where the sonar covers them, else ``c2``), the bridges ``c2``
        per metre plus ``stop_cost[k]`` (bridge ``k``'s penalties)."""
        extra = np.zeros(len(self.new_edges))
        for k, e in enumerate(self.new_edges):
            if e.kind == RUN and e.ds is not None:
                length = max(e.t1 - e.t0, 0.0)
                covered = self.net.sonar_length(e.ds, e.t0, e.t1) if c2 != c1 else 0.0
                extra[k] = max(c2 * length - (c2 - c1) * covered, 0.0)
            else:
                b = self.bridges[e.bridge]
                extra[k] = c2 * b.length + stop_cost[e.bridge]
        return np.concatenate([base, extra])[self.perm]

    def edge_of(self, csr_edge: int) -> int:
        """The edge id of CSR edge ``csr_edge``."""
        return int(self.perm[csr_edge])

    def is_turn(self, edge_id: int) -> bool:
        """Whether an edge id is one of the net's TURN edges."""
        return edge_id < self.n_base_edges and int(self.net.edge_kind[edge_id]) == int(
            EdgeKind.TURN)

    def bridge_of(self, edge_id: int) -> Bridge | None:
        """The bridge an edge id stands for, None for any other edge."""
        k = edge_id - self.n_base_edges
        if k < 0:
            return None
        e = self.new_edges[k]
        return self.bridges[e.bridge] if e.kind == BRIDGE else None


def reached(edge_start: NDArray[np.int64], edge_dst: NDArray[np.int64],
            seeds: Sequence[int]) -> NDArray[np.bool_]:
    """The nodes a walk from ``seeds`` reaches (the seeds included)."""
    out: NDArray[np.bool_] = reached_from_csr(
        np.ascontiguousarray(edge_start, dtype=np.int64),
        np.ascontiguousarray(edge_dst, dtype=np.int64),
        np.array(list(seeds), dtype=np.int64))
    return out


def reversed_csr(edge_start: NDArray[np.int64], edge_dst: NDArray[np.int64]
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The CSR arrays of the graph with every edge turned around."""
    n = edge_start.shape[0] - 1
    src = np.repeat(np.arange(n, dtype=np.int64), np.diff(edge_start))
    order = np.argsort(edge_dst, kind="stable")
    start = np.zeros(n + 1, dtype=np.int64)
    np.add.at(start, edge_dst + 1, 1)
    return np.cumsum(start).astype(np.int64), src[order]


__all__ = [
    "DEAD_END_REACH",
    "STOP_BACK",
    "Bridge",
    "DeadEnd",
    "Overlay",
    "dead_end_bridges",
    "dead_ends",
    "dead_start_bridges",
    "reached",
    "reversed_csr",
    "turn_bridges",
]
