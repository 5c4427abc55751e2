"""The minimum-gate nominal configuration net (thesis III.C and V.C), method ``"nominal"``.

Nominal configurations are poses at the minimum gates of the walls' Voronoi diagram
(spine ends, skew minima, twisted pairs: III.C.2.b), joined by logical edges where the
diagram joins two gates; smoothing replaces each logical edge by one cubic spiral (a
symmetric pair) or two (a non-symmetric pair split at a split configuration), and removes
it when a spiral breaks a limit or meets a wall (V.C). The thesis presents the method as
a counter-example (V.C.3); it is built so that its weakness can be measured.

Two parts are our own derivations, not the thesis's (which says end portions do not apply
to this net, VI.A note 1, and leaves the split of a non-parallel pair to Kanayama's
paper): the *gate spines*, short spines through the gates along their orientation, onto
which end portions merge and from which they diverge; and the split configuration of a
non-parallel non-symmetric pair (:func:`split_general`). :func:`nominal_net` can leave
either out (``gate_spines=False``: each spine only holds its gate, so end portions must
meet the nominal configuration itself; ``split_nonparallel=False``: such pairs are
removed), which measures what they add. ``docs/roadmaps.md`` gives the reading.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from planner.config import RobotConfig
from planner.curves.path import Path, Piece, SpiralSegment
from planner.curves.spiral import ALPHA_MAX, CubicSpiral, chain_starts, split_parallel
from planner.curves.validator import CLEARANCE_TOL, validate
from planner.geometry import FloatArray, Point, Pose, wrap_angle
from planner.limits import Limits
from planner.roadmaps.smoothnet import Removal, SmoothedTurn, SmoothNet, finish_net
from planner.roadmaps.spinenet import DirectedSpine, Junction, Spine, SpineKind, SpineNet, Turn
from planner.roadmaps.voronoi import _POINT_TOL, ArcKind, VoronoiGraph, voronoi_graph
from planner.world.contact import first_contact
from planner.world.model import World

METHOD = "nominal"


"""Name of the method in nets and on the command line."""


"""Voronoi input scale [1/m]: walls are rounded to 0.1 mm integers for Boost.Polygon."""


MIN_REACH = 1.0


"""Default least reach of a gate's spine on each side of the gate, walls permitting [m]."""


SYMMETRY_TOL = 1e-6


"""Largest mismatch [rad] between the mean heading and the chord for a symmetric pair."""


PARALLEL_TOL = 1e-9


"""Largest heading difference [rad] of a parallel pair."""


GATE_MARGIN = 1e-3


"""A gate (and every arc) must keep ``r0 + GATE_MARGIN`` [m] from the walls to be passable.

The thesis's rule is ``>= r0``; a gate at exactly ``r0`` leaves the disc touching the walls on
both sides, and a spiral that hugs them at ``r0`` for metres costs the validator's refinement
seconds per edge (every 1 cm interval is split towards 1e-7 m). A margin of 1 mm removes
that cost and only gates that no robot could pass in practice."""


"""Points closer than this [m] are one point (gates, vertices, minima at arc ends)."""


_MIN_SPINE = 1e-6


"""A gate's spine shorter than this [m] cannot carry a net; the gate is dropped."""


GATE_ONLY_REACH = 1e-3


"""Reach of a gate's spine on each side without the gate spines [m]: just the gate."""


_BISECT_STEPS = 40


_SCREEN_POINTS = 64


"""Points per spiral of the cheap clearance screen run before the validator."""


class GateKind(enum.Enum):
    """Why a point of the Voronoi diagram is a minimum gate (III.C.2.b)."""

    SPINE_END = "spine_end"
    SKEW_MINIMUM = "skew_minimum"
    TWISTED_PAIR = "twisted_pair"


class NominalRemoval(enum.Enum):
    """Why the smoothing layer removed a logical edge."""

    COINCIDENT = "coincident_configurations"
    DEFLECTION = "deflection_above_280"
    KAPPA_MAX = "kappa_above_kappa_max"
    KAPPA_DOT_MAX = "kappa_dot_above_kappa_dot_max"
    COLLISION = "collision"
    NO_SPLIT = "non_parallel_pair_without_split"


@dataclass(frozen=True)
class MinimumGate:
    """A minimum gate of ``vor(W)`` (III.C.2.b).

    Parameters
    ----------
    index
        Position in :attr:`NominalGraph.gates`.
    node
        Its node in the Voronoi graph.
    point
        Position [m].
    theta
        Orientation [rad]: tangent of the Voronoi arc at the gate.
    clearance
        Distance to the nearest wall [m].
    kind
        Spine end, skew minimum or twisted pair.
    walls
        Walls of the gate's arcs.
    reach_back, reach_fwd
        How far a disc of radius r0 slides from the gate along ``theta + pi`` and along
        ``theta`` [m], as far as the spine reaches (``docs/roadmaps.md``).
    """

    index: int
    node: int
    point: Point
    theta: float
    clearance: float
    kind: GateKind
    walls: tuple[int, ...]
    reach_back: float = 0.0
    reach_fwd: float = 0.0

    def configuration(self, k: int) -> NominalConfig:
        """Nominal configuration ``k``: 0 heads along ``theta``, 1 along ``theta + pi``."""
        th = self.theta if k == 0 else wrap_angle(self.theta + math.pi)
        return NominalConfig(self.index, k, Pose(self.point.x, self.point.y, th), self.kind,
                             self.clearance)


@dataclass(frozen=True)
class NominalConfig:
    """A nominal configuration: a minimum gate with one of its two orientations.

    Parameters
    ----------
    gate
        Index of the gate.
    k
        0 for ``theta``, 1 for ``theta + pi``.
    pose
        The configuration [m, m, rad].
    kind
        The gate's kind.
    clearance
        The gate's clearance [m].
    """

    gate: int
    k: int
    pose: Pose
    kind: GateKind
    clearance: float


@dataclass(frozen=True)
class DroppedGate:
    """A gate that cannot be used, and why (``"clearance_below_r0"``, ``"no_room_for_spine"``)."""

    point: Point
    clearance: float
    kind: GateKind
    reason: str


@dataclass(frozen=True)
class GateLink:
    """A directed logical edge between two nominal configurations.

    Parameters
    ----------
    src, dst
        Gate indices.
    src_k, dst_k
        Configurations at the two gates (0: ``theta``, 1: ``theta + pi``).
    via_spine
        Whether the Voronoi path is one spine arc.
    pseudo
        Whether it is a pseudo connection of step 2(b).
    """

    src: int
    src_k: int
    dst: int
    dst_k: int
    via_spine: bool
    pseudo: bool = False

    def reversed(self) -> GateLink:
        """The edge driven the other way (opposite configurations)."""
        return GateLink(self.dst, 1 - self.dst_k, self.src, 1 - self.src_k, self.via_spine,
                        self.pseudo)


@dataclass(frozen=True)
class NominalGraph:
    """The nominal configuration net ``M = (V, E)`` before smoothing.

    Attributes
    ----------
    voronoi
        The Voronoi graph it was extracted from.
    gates
        The passable minimum gates (two configurations each).
    dropped
        Gates that were dropped, with the reason.
    links
        Directed logical edges, the reverse of each included, sorted.
    pruned_arcs
        Number of Voronoi arcs whose clearance falls below ``r0 + GATE_MARGIN`` somewhere
        (not traversable).
    """

    voronoi: VoronoiGraph
    gates: tuple[MinimumGate, ...]
    dropped: tuple[DroppedGate, ...]
    links: tuple[GateLink, ...]
    pruned_arcs: int

    def configurations(self) -> list[NominalConfig]:
        """All nominal configurations, two per gate."""
        return [g.configuration(k) for g in self.gates for k in (0, 1)]

    def neighbours(self, gate: int) -> set[int]:
        """Gates joined to ``gate`` by a logical edge (pseudo ones included)."""
        return {lk.dst for lk in self.links if lk.src == gate} | {
            lk.src for lk in self.links if lk.dst == gate
        }


def _unit(theta: float) -> FloatArray:
    return np.array([math.cos(theta), math.sin(theta)])


def _find_gates(vg: VoronoiGraph) -> list[tuple[int, GateKind, float, tuple[int, ...]]]:
    """Candidate gates ``(node, kind, theta, walls)``, one per node (``docs/roadmaps.md``)."""
    inc = vg.incident()
    found: dict[int, tuple[int, GateKind, float, tuple[int, ...], float]] = {}
    priority = {GateKind.SPINE_END: 0, GateKind.TWISTED_PAIR: 1, GateKind.SKEW_MINIMUM: 2}

    def offer(node: int, kind: GateKind, theta: float, walls: tuple[int, ...], key: float) -> None:
        old = found.get(node)
        rank = (priority[kind], key)
        if old is None or rank < (priority[old[1]], old[4]):
            found[node] = (node, kind, theta, walls, key)

    for arc in vg.arcs:
        if arc.kind is ArcKind.SPINE:
            theta = arc.tangent(at_end=False)
            for node in (arc.start, arc.end):
                offer(node, GateKind.SPINE_END, theta, arc.walls, -arc.length)
    for node in vg.skew_minima:
        arcs = [vg.arcs[k] for k in inc[node] if vg.arcs[k].kind is ArcKind.SKEW]
        if arcs:
            walls = tuple(sorted({w for a in arcs for w in a.walls}))
            offer(node, GateKind.SKEW_MINIMUM, arcs[0].tangent(at_end=False), walls, 0.0)
    for node, ks in enumerate(inc):
        w = vg.clearance[node]
        falling = [vg.arcs[k] for k in ks if vg.arcs[k].kind is ArcKind.PARABOLA
                   and vg.arcs[k].clearance_at(vg.arcs[k].other(node)) > w + 1e-12]
        if len(falling) < 2:
            continue
        # c1 arrives falling into the node, c2 leaves rising: any two such parabolas. Of the
        # pairs take the one that continues straightest (the apex split has a smooth pair).
        best: tuple[float, float, tuple[int, ...]] | None = None
        for i, c1 in enumerate(falling):
            for c2 in falling[i + 1:]:
                t_in = _unit(c1.arrival(node))
                t_out = _unit(c2.departure(node))
                m = t_in + t_out
                straight = float(t_in @ t_out)
                if float(np.linalg.norm(m)) < 1e-12:
                    m = t_in
                theta = math.atan2(float(m[1]), float(m[0]))
                walls = tuple(sorted(set(c1.walls) | set(c2.walls)))
                if best is None or straight > best[0]:
                    best = (straight, theta, walls)
        assert best is not None
        offer(node, GateKind.TWISTED_PAIR, best[1], best[2], -best[0])
    return [(n, k, th, w) for n, k, th, w, _ in found.values()]


def _config_for(theta: float, heading: float) -> list[int]:
    """Configurations of a gate oriented ``theta`` that point along ``heading``."""
    c = math.cos(heading - theta)
    if abs(c) <= 1e-6:
        return [0, 1]
    return [0] if c > 0.0 else [1]


def nominal_graph(
    world: World, limits: Limits, *, min_reach: float = MIN_REACH
) -> NominalGraph:
    """Minimum gates, nominal configurations and logical edges (III.C.2.c).

    Parameters
    ----------
    world
        The world.
    limits
        The robot's limits (``r0`` decides which gates and arcs are passable).
    min_reach
        Least reach of a gate's spine on each side [m], walls permitting (module
        docstring). A gate where the disc cannot slide 1 um along its orientation is
        dropped (``"no_room_for_spine"``).
    """
    vg = voronoi_graph(world)
    r0 = limits.r0
    candidates = sorted(_find_gates(vg), key=lambda c: c[0])
    gates: list[MinimumGate] = []
    dropped: list[DroppedGate] = []
    gate_of: dict[int, int] = {}
    blocked: set[int] = set()
    origin = np.array([[vg.nodes[c[0]].x, vg.nodes[c[0]].y] for c in candidates]).reshape(-1, 2)
    ahead = np.array([_unit(c[2]) for c in candidates]).reshape(-1, 2)
    contact_fwd = first_contact(world, origin, ahead, r0)
    contact_back = first_contact(world, origin, -ahead, r0)
    for i, (node, kind, theta, walls) in enumerate(candidates):
        p = vg.nodes[node]
        w = vg.clearance[node]
        if w < r0 + GATE_MARGIN:
            dropped.append(DroppedGate(p, w, kind, "clearance_below_r0"))
            blocked.add(node)
            continue
        # Exact slide distances for now; cut to the neighbours' extent once links are known.
        back, fwd = float(contact_back[i]), float(contact_fwd[i])
        if back + fwd < _MIN_SPINE:
            dropped.append(DroppedGate(p, w, kind, "no_room_for_spine"))
            blocked.add(node)
            continue
        gate_of[node] = len(gates)
        gates.append(MinimumGate(len(gates), node, p, theta, w, kind, walls, back, fwd))
    ok_arc = [a.min_clearance >= r0 + GATE_MARGIN for a in vg.arcs]
    pruned = sum(1 for ok in ok_arc if not ok)
    inc = vg.incident()
    links: set[GateLink] = set()
    spine_link: dict[tuple[int, int], bool] = {}
    # Per gate and neighbour: the configurations used to leave towards / arrive from it.
    leave_k: dict[tuple[int, int], set[int]] = {}
    arrive_k: dict[tuple[int, int], set[int]] = {}
    for gate in gates:
        for k0 in inc[gate.node]:
            if not ok_arc[k0]:
                continue
            first = vg.arcs[k0]
            out_ks = _config_for(gate.theta, first.departure(gate.node))
            seen = {gate.node}
            stack = [(first.other(gate.node), k0, 1)]
            while stack:
                node, via, n_arcs = stack.pop()
                if node in seen or node in blocked:
                    continue
                if node in gate_of:
                    other = gates[gate_of[node]]
                    arc = vg.arcs[via]
                    in_ks = _config_for(other.theta, arc.arrival(node))
                    one_spine = n_arcs == 1 and first.kind is ArcKind.SPINE
                    key = (gate.index, other.index)
                    spine_link[key] = spine_link.get(key, False) or one_spine
                    for a in out_ks:
                        leave_k.setdefault(key, set()).add(a)
                        for b in in_ks:
                            arrive_k.setdefault(key, set()).add(b)
                            lk = GateLink(gate.index, a, other.index, b, one_spine)
                            links.add(lk)
                            links.add(lk.reversed())
                    continue
                seen.add(node)
                for k in inc[node]:
                    if k != via and ok_arc[k]:
                        stack.append((vg.arcs[k].other(node), k, n_arcs + 1))
    real = {(lk.src, lk.dst) for lk in links}
    adjacent: dict[int, set[int]] = {}
    for a, b in real:
        adjacent.setdefault(a, set()).add(b)
    for v1 in range(len(gates)):
        nbrs = sorted(adjacent.get(v1, set()) - {v1})
        if len(nbrs) < 3:
            continue
        loose = [v for v in nbrs if not spine_link.get((v1, v), False)]
        for i, v3 in enumerate(loose):
            for v4 in loose[i + 1:]:
                if (v3, v4) in real:
                    continue
                for a in sorted(leave_k.get((v3, v1), set())):
                    for b in sorted(arrive_k.get((v1, v4), set())):
                        lk = GateLink(v3, a, v4, b, False, pseudo=True)
                        links.add(lk)
                        links.add(lk.reversed())
    ordered = tuple(sorted(links, key=lambda lk: (lk.src, lk.src_k, lk.dst, lk.dst_k, lk.pseudo)))
    # A link found both as real and pseudo keeps the real one.
    uniq: dict[tuple[int, int, int, int], GateLink] = {}
    for lk in ordered:
        uniq.setdefault((lk.src, lk.src_k, lk.dst, lk.dst_k), lk)
    final = tuple(uniq.values())
    return NominalGraph(vg, _reach_neighbours(world, r0, gates, final, min_reach),
                        tuple(dropped), final, pruned)


def _reach_neighbours(
    world: World, r0: float, gates: list[MinimumGate], links: tuple[GateLink, ...],
    min_reach: float,
) -> tuple[MinimumGate, ...]:
    """Each gate's reach: its neighbours' extent (at least ``min_reach``), walls permitting.

    On entry a gate's reach is the exact first-contact distance of
    :func:`planner.world.contact.first_contact`.
    """
    far = {g.index: [0.0, 0.0] for g in gates}  # back, forward
    for lk in links:
        a, b = gates[lk.src], gates[lk.dst]
        along = (b.point.x - a.point.x) * math.cos(a.theta) + (b.point.y - a.point.y) * math.sin(
            a.theta)
        side = far[a.index]
        if along >= 0.0:
            side[1] = max(side[1], along)
        else:
            side[0] = max(side[0], -along)
    out = []
    for g in gates:
        back, fwd = far[g.index]
        out.append(replace(
            g,
            reach_back=_spine_reach(world, g.point, g.theta + math.pi, r0,
                                    max(back, min_reach), g.reach_back),
            reach_fwd=_spine_reach(world, g.point, g.theta, r0, max(fwd, min_reach),
                                   g.reach_fwd),
        ))
    return tuple(out)


def _spine_reach(
    world: World, p: Point, theta: float, r0: float, cap: float, exact: float
) -> float:
    """How far [m] a disc of radius r0 slides from ``p`` along ``theta``, at most ``cap``.

    ``exact`` is :func:`planner.world.contact.first_contact`'s answer; it is confirmed with
    the world's own segment test (a hair short of the contact), and bisection decides where
    that disagrees.
    """
    origin = np.array([p.x, p.y])
    u = _unit(theta)
    t = min(cap, exact * (1.0 - 1e-9))
    if t <= 0.0:
        return 0.0
    if world.segment_is_clear(origin, origin + t * u, r0):
        return t
    lo, hi = 0.0, t
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        if world.segment_is_clear(origin, origin + mid * u, r0):
            lo = mid
        else:
            hi = mid
    return lo


def nominal_configurations(
    world: World, limits: Limits, *, min_reach: float = MIN_REACH
) -> list[NominalConfig]:
    """The nominal configurations of a world, two per passable minimum gate."""
    return nominal_graph(world, limits, min_reach=min_reach).configurations()


@dataclass(frozen=True)
class NominalSpineNet:
    """A nominal configuration net in the spine-net types (``docs/roadmaps.md``).

    Attributes
    ----------
    net
        Spines (one per gate), junctions (one per joined gate pair) and turns (one per
        directed logical edge, in the order of ``links``).
    graph
        The nominal graph.
    gate_t
        Per gate, its distance from its spine's ``a`` end [m].
    """

    net: SpineNet
    graph: NominalGraph
    gate_t: tuple[float, ...]
    links: tuple[GateLink, ...] = field(default=())

    def directed(self, gate: int, k: int) -> DirectedSpine:
        """The directed spine of configuration ``k`` of ``gate``."""
        return DirectedSpine(gate, k == 0)

    def position(self, gate: int, k: int) -> float:
        """The gate's position on the directed spine of configuration ``k`` [m]."""
        t = self.gate_t[gate]
        return t if k == 0 else self.net.spines[gate].length - t


def build_nominal_spine_net(
    world: World, limits: Limits, *, min_reach: float = MIN_REACH, gate_spines: bool = True
) -> NominalSpineNet:
    """The nominal graph of ``world`` encoded as a :class:`SpineNet` (``docs/roadmaps.md``).

    With ``gate_spines=False`` every spine reaches only :data:`GATE_ONLY_REACH` on each
    side of its gate (the thesis's net has none of our gate spines)."""
    graph = nominal_graph(world, limits, min_reach=min_reach)
    spines: list[Spine] = []
    gate_t: list[float] = []
    for g in graph.gates:
        back, fwd = g.reach_back, g.reach_fwd
        if not gate_spines:
            back, fwd = min(back, GATE_ONLY_REACH), min(fwd, GATE_ONLY_REACH)
        u = _unit(g.theta)
        a = Point(g.point.x - back * float(u[0]), g.point.y - back * float(u[1]))
        b = Point(g.point.x + fwd * float(u[0]), g.point.y + fwd * float(u[1]))
        spines.append(Spine(g.index, a, b, SpineKind.BISECTOR, g.walls))
        gate_t.append(back)
    junction_of: dict[tuple[int, int], int] = {}
    junctions: list[Junction] = []
    turns: list[Turn] = []
    index_of: dict[tuple[int, int, int, int], int] = {}
    links = graph.links
    for lk in links:
        pair = (min(lk.src, lk.dst), max(lk.src, lk.dst))
        j = junction_of.get(pair)
        if j is None:
            gi, gj = graph.gates[pair[0]], graph.gates[pair[1]]
            mid = Point(0.5 * (gi.point.x + gj.point.x), 0.5 * (gi.point.y + gj.point.y))
            j = len(junctions)
            junction_of[pair] = j
            junctions.append(Junction(j, pair[0], pair[1], mid, gate_t[pair[0]], gate_t[pair[1]]))
        inc = DirectedSpine(lk.src, lk.src_k == 0)
        out = DirectedSpine(lk.dst, lk.dst_k == 0)
        t_in = gate_t[lk.src] if lk.src_k == 0 else spines[lk.src].length - gate_t[lk.src]
        t_out = gate_t[lk.dst] if lk.dst_k == 0 else spines[lk.dst].length - gate_t[lk.dst]
        th_in = graph.gates[lk.src].configuration(lk.src_k).pose.theta
        th_out = graph.gates[lk.dst].configuration(lk.dst_k).pose.theta
        index_of[(lk.src, lk.src_k, lk.dst, lk.dst_k)] = len(turns)
        turns.append(Turn(len(turns), j, inc, out, wrap_angle(th_out - th_in), t_in,
                          spines[lk.dst].length - t_out))
    final = []
    for t, lk in zip(turns, links, strict=True):
        r = lk.reversed()
        twin = index_of.get((r.src, r.src_k, r.dst, r.dst_k), -1)
        final.append(Turn(t.index, t.junction, t.incoming, t.outgoing, t.alpha, t.lg_in,
                          t.lg_out, twin))
    net = SpineNet(tuple(spines), tuple(junctions), tuple(final), METHOD)
    return NominalSpineNet(net, graph, tuple(gate_t), links)


def nominal_spine_net(world: World, config: RobotConfig | None = None) -> NominalSpineNet:
    """The nominal net's global layer for a robot configuration (default parameters if None)."""
    from planner.config import load_config

    cfg = config if config is not None else load_config(None)
    return build_nominal_spine_net(world, cfg.limits())


@dataclass(frozen=True)
class EdgeSpirals:
    """The spiral(s) of one logical edge and how they were found."""

    spirals: tuple[CubicSpiral, ...]
    method: str


#: Least ``cos delta`` of a split (``docs/roadmaps.md``): sub-spirals at most 500,000 chords.
_SPLIT_COS_MIN = 1e-6


def split_general(p1: Pose, p2: Pose) -> tuple[CubicSpiral, CubicSpiral]:
    """Two equal-size spirals through the split configuration of a pair (``docs/roadmaps.md``).

    Raises
    ------
    ValueError
        If the points coincide or no representative keeps both deflections within 280 deg.
    """
    dx, dy = p2.x - p1.x, p2.y - p1.y
    d = math.hypot(dx, dy)
    if d == 0.0:
        raise ValueError("split_general: the two configurations are at the same point")
    phi = math.atan2(dy, dx)
    a0 = wrap_angle(p2.theta - p1.theta)
    rel = wrap_angle(phi - p1.theta)
    best: tuple[float, CubicSpiral, CubicSpiral] | None = None
    for big_a in (a0, a0 - 2.0 * math.pi, a0 + 2.0 * math.pi):
        delta = -0.25 * big_a
        if math.cos(delta) < _SPLIT_COS_MIN:
            continue
        a1 = 2.0 * rel - 0.5 * big_a
        a2 = big_a - a1
        if abs(a1) > ALPHA_MAX or abs(a2) > ALPHA_MAX:
            continue
        size = d / (2.0 * math.cos(delta))
        s1, s2 = CubicSpiral(size, a1), CubicSpiral(size, a2)
        peak = max(abs(s1.kappa_peak), abs(s2.kappa_peak))
        if best is None or peak < best[0]:
            best = (peak, s1, s2)
    if best is None:
        raise ValueError(
            f"split_general: no split of {p1} -> {p2} keeps both deflections within 280 deg"
        )
    return best[1], best[2]


def edge_spirals(p1: Pose, p2: Pose, *, split_nonparallel: bool = True) -> EdgeSpirals:
    """The spiral(s) joining two nominal configurations (V.C.1).

    Raises
    ------
    ValueError
        If the configurations coincide or every construction needs a deflection above
        280 deg; and, with ``split_nonparallel=False``, for a non-parallel non-symmetric
        pair (whose split, :func:`split_general`, is ours).
    """
    if math.hypot(p2.x - p1.x, p2.y - p1.y) == 0.0:
        raise ValueError("the two configurations are at the same point")
    try:
        return EdgeSpirals((CubicSpiral.from_poses(p1, p2, tol=SYMMETRY_TOL),), "symmetric")
    except ValueError:
        pass
    if abs(wrap_angle(p2.theta - p1.theta)) <= PARALLEL_TOL:
        pair = split_parallel(p1, p2, tol=PARALLEL_TOL)
        return EdgeSpirals((pair.first, pair.second), "split_parallel")
    if not split_nonparallel:
        raise _NoSplitError("a non-parallel non-symmetric pair, and no split of such pairs")
    s1, s2 = split_general(p1, p2)
    return EdgeSpirals((s1, s2), "split_kanayama")


class _NoSplitError(ValueError):
    """A non-parallel non-symmetric pair that is not to be split."""


@dataclass(frozen=True)
class _Outcome:
    smoothed: SmoothedTurn | None
    removed: Removal | None


def _smooth_edge(
    turn: Turn, p1: Pose, p2: Pose, exit_t: float, entry_t: float, world: World,
    limits: Limits, split_nonparallel: bool = True,
) -> _Outcome:
    def removed(reason: NominalRemoval, detail: str) -> _Outcome:
        return _Outcome(None, Removal(turn.index, reason.value, detail))

    if math.hypot(p2.x - p1.x, p2.y - p1.y) <= _POINT_TOL:
        return removed(NominalRemoval.COINCIDENT, "the two gates are at one point")
    try:
        es = edge_spirals(p1, p2, split_nonparallel=split_nonparallel)
    except _NoSplitError as exc:
        return removed(NominalRemoval.NO_SPLIT, str(exc))
    except ValueError as exc:
        return removed(NominalRemoval.DEFLECTION, str(exc))
    for sp in es.spirals:
        if abs(sp.kappa_peak) > limits.kappa_max * (1.0 + 1e-12):
            return removed(NominalRemoval.KAPPA_MAX,
                           f"{es.method}: peak curvature {abs(sp.kappa_peak):.4g} 1/m > "
                           f"kappa_max {limits.kappa_max:.4g} 1/m")
        if sp.kappa_dot_peak > limits.kappa_dot_max * (1.0 + 1e-12):
            return removed(NominalRemoval.KAPPA_DOT_MAX,
                           f"{es.method}: peak curvature rate {sp.kappa_dot_peak:.4g} 1/m^2 > "
                           f"kappa_dot_max {limits.kappa_dot_max:.4g} 1/m^2")
    starts = chain_starts(es.spirals, p1)
    # A cheap screen first: spirals of large deflection are long (l = d / D(alpha)) and
    # mostly leave the building, where sampling them every 1 cm would dominate the build.
    for start, sp in zip(starts, es.spirals, strict=True):
        pts = sp.poses(start, np.linspace(0.0, sp.length, _SCREEN_POINTS))[:, :2]
        near = world.distance(pts) < limits.r0 - CLEARANCE_TOL
        hit = np.flatnonzero(near | ~world.contains(pts))
        if hit.size:
            q = pts[int(hit[0])]
            return removed(NominalRemoval.COLLISION,
                           f"{es.method}: the point ({q[0]:.3f}, {q[1]:.3f}) of a spiral of "
                           f"length {sp.length:.3f} m is within r0 of a wall or outside")
    path = Path((Piece(1, tuple(SpiralSegment(s, sp) for s, sp in
                                zip(starts, es.spirals, strict=True)), smooth=True),))
    violations = validate(path, world, limits)
    if violations:
        v = violations[0]
        return removed(NominalRemoval.COLLISION, f"{es.method}: {v}")
    radii = [sp.radius for sp in es.spirals if math.isfinite(sp.radius)]
    return _Outcome(
        SmoothedTurn(turn.index, es.spirals, min(radii) if radii else 0.0, exit_t, entry_t,
                     p1, Pose(p2.x, p2.y, p2.theta), es.method),
        None,
    )


def smooth_nominal(
    nsn: NominalSpineNet,
    world: World,
    limits: Limits,
    progress: Callable[[int, int], None] | None = None,
    *,
    split_nonparallel: bool = True,
) -> tuple[list[SmoothedTurn], list[Removal]]:
    """Smooth every directed logical edge (V.C.1), or remove it with a reason
    (``split_nonparallel`` as :func:`edge_spirals`).

    The twin of a removed edge (the same pair of gates driven the other way, between the
    opposite configurations) is removed with the same reason without a second check: its
    curve is the same one driven backward, which meets the same limits and walls.
    """
    net = nsn.net
    graph = nsn.graph
    smoothed: list[SmoothedTurn] = []
    removed: list[Removal] = []
    total = len(net.turns)
    done: dict[int, _Outcome] = {}
    for i, (turn, lk) in enumerate(zip(net.turns, nsn.links, strict=True)):
        c1 = graph.gates[lk.src].configuration(lk.src_k).pose
        c2 = graph.gates[lk.dst].configuration(lk.dst_k).pose
        exit_t = nsn.position(lk.src, lk.src_k)
        entry_t = nsn.position(lk.dst, lk.dst_k)
        twin_out = done.get(turn.twin)
        if twin_out is not None and twin_out.removed is not None:
            r = twin_out.removed
            out = _Outcome(None, Removal(turn.index, r.reason, f"as its twin: {r.detail}"))
        else:
            out = _smooth_edge(turn, c1, c2, exit_t, entry_t, world, limits,
                               split_nonparallel)
        done[turn.index] = out
        if out.smoothed is not None:
            smoothed.append(out.smoothed)
        if out.removed is not None:
            removed.append(out.removed)
        if progress is not None:
            progress(i + 1, total)
    return smoothed, removed


def nominal_net(
    world: World,
    config: RobotConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    gate_spines: bool = True,
    split_nonparallel: bool = True,
) -> SmoothNet:
    """The smoothed nominal configuration net of a world, as a :class:`SmoothNet`.

    Parameters
    ----------
    world
        The world.
    config
        Robot configuration (default: :func:`planner.config.load_config` defaults).
    progress
        Called as ``progress(done, total)`` while edges are smoothed.
    gate_spines, split_nonparallel
        Our two extensions (module docstring); leaving one out measures what it adds.
    """
    from planner.config import load_config

    cfg = config if config is not None else load_config(None)
    limits = cfg.limits()
    t0 = time.perf_counter()
    nsn = build_nominal_spine_net(world, limits, gate_spines=gate_spines)
    smoothed, removed = smooth_nominal(nsn, world, limits, progress,
                                       split_nonparallel=split_nonparallel)
    return finish_net(nsn.net, smoothed, removed, world, cfg, t0)


__all__ = [
    "GATE_ONLY_REACH",
    "METHOD",
    "MIN_REACH",
    "DroppedGate",
    "EdgeSpirals",
    "GateKind",
    "GateLink",
    "MinimumGate",
    "NominalConfig",
    "NominalGraph",
    "NominalRemoval",
    "NominalSpineNet",
    "build_nominal_spine_net",
    "edge_spirals",
    "nominal_configurations",
    "nominal_graph",
    "nominal_net",
    "nominal_spine_net",
    "smooth_nominal",
    "split_general",
]
