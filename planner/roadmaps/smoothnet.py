"""The smooth net: the graph of smoothed turns that every smooth path is a walk through.

Vertices are the surviving directed turns (thesis V.D); the thesis's edges ``v1 -> v2``
(both on one directed spine, ``entry_t(v1) <= exit_t(v2)``, III.D.4 item 5) are not
materialised: every directed spine carries a chain of waypoint nodes, one per entry and
exit point, joined in order by straight runs, so a walk ``v1 -> waypoints -> v2`` exists
exactly when the thesis has the edge, with the same length, in O(V) nodes and edges.
Edges are CSR arrays with their kind, length and sonar-covered fraction.
:func:`finish_net` is where every global-layer method ends. ``docs/roadmaps.md`` has more.
"""

from __future__ import annotations

import enum
import hashlib
import itertools
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from planner.config import RobotConfig
from planner.curves.path import Line, Path, Piece, Segment, SpiralSegment
from planner.curves.spiral import CubicSpiral, D, chain_starts
from planner.errors import InvariantError
from planner.geometry import FloatArray, Point, Pose
from planner.roadmaps.coverage import IntArray, _covered, sonar_coverage
from planner.roadmaps.spinenet import (
    DirectedSpine,
    SpineNet,
    directed_pose,
)
from planner.world.maps import MapData
from planner.world.model import World

#: Largest mismatch accepted between a smoothed turn's start/end pose and the pose of its
#: exit/entry point on the spines [m] / [rad]: the validator's own tolerance.
POSE_TOL = 1e-6


#: Slack on ``entry_t <= exit_t`` when checking a turn sequence given to route_path [m].
ORDER_TOL = 1e-9


class EdgeKind(enum.IntEnum):
    """What an edge of the smooth net stands for."""

    RUN = 0
    """Straight run along a directed spine between consecutive waypoints."""
    EXIT = 1
    """From the waypoint of a turn's exit point to the turn's vertex (length 0)."""
    TURN = 2
    """From a vertex to the waypoint of its entry point: the spiral (its length)."""


@dataclass(frozen=True)
class SmoothedTurn:
    """A vertex of the smooth net: a directed turn replaced by its spiral(s).

    Parameters
    ----------
    turn
        Index of the turn in the spine net.
    spirals
        The spiral, or the sub-spiral sequence, driven forward from ``start``.
    radius
        Radius of the inscribing circle [m].
    exit_t
        Where the spiral starts on the incoming directed spine [m from its start].
    entry_t
        Where it ends on the outgoing directed spine [m from its start].
    start, end
        Poses at the spiral's two ends.
    method
        How smoothing found it (``"br1"``, ``"br2"``, ``"subspirals"``, ...).
    """

    turn: int
    spirals: tuple[CubicSpiral, ...]
    radius: float
    exit_t: float
    entry_t: float
    start: Pose
    end: Pose
    method: str

    @property
    def length(self) -> float:
        """Length of the spiral(s) [m]."""
        return float(sum(sp.length for sp in self.spirals))


@dataclass(frozen=True)
class Removal:
    """A directed turn the smoothing layer removed, and why.

    ``reason`` is the short snake_case value of the smoothing layer's ``RemovalReason``
    (``"r_max_below_r_min"``, ...); ``detail`` gives the numbers.
    """

    turn: int
    reason: str
    detail: str


class SmoothTurnLike(Protocol):
    """What :func:`SmoothNet.assemble` reads of :class:`planner.roadmaps.SmoothTurn`."""

    @property
    def turn(self) -> int: ...
    @property
    def spirals(self) -> tuple[CubicSpiral, ...]: ...
    @property
    def radius(self) -> float: ...
    @property
    def exit_t(self) -> float: ...
    @property
    def entry_t(self) -> float: ...
    @property
    def start(self) -> Pose: ...
    @property
    def end(self) -> Pose: ...
    @property
    def method(self) -> str: ...


class RemovedTurnLike(Protocol):
    """What :func:`SmoothNet.assemble` reads of :class:`planner.roadmaps.RemovedTurn`."""

    @property
    def turn(self) -> int: ...
    @property
    def reason(self) -> Any: ...
    @property
    def detail(self) -> str: ...


@dataclass(frozen=True)
class NetStats:
    """Counts of a smooth net (the ``build-net --json`` line)."""

    spines: int
    junctions: int
    turns: int
    turns_smoothed: int
    turns_removed: dict[str, int]

    def as_dict(self) -> dict[str, Any]:
        """The counts as a JSON-ready dict (reasons sorted)."""
        return {
            "spines": self.spines,
            "junctions": self.junctions,
            "turns": self.turns,
            "turns_smoothed": self.turns_smoothed,
            "turns_removed": dict(sorted(self.turns_removed.items())),
        }


def _ds_id(ds: DirectedSpine) -> int:
    """Directed spine as one integer: ``2 * spine`` forward, ``2 * spine + 1`` backward."""
    return 2 * ds.spine + (0 if ds.forward else 1)


@dataclass(frozen=True, eq=False)
class SmoothNet:
    """The smooth net of one map and one set of parameters (build with :func:`assemble`).

    Attributes
    ----------
    spine_net
        The global layer's spines, junctions and directed turns.
    vertices
        The smoothed turns, one per vertex node, sorted by turn index, as given to
        :meth:`assemble` (``planner.roadmaps.SmoothTurn``, or :class:`SmoothedTurn` when
        read from a file).
    removed
        The removed turns, sorted by turn index, as given (:meth:`removals` and
        :meth:`why_removed` return them as :class:`Removal` with the reason's string).
    vertex_length
        Per vertex, the length of its spiral(s) [m].
    sonar
        Per spine, ``(K, 2)`` disjoint sorted intervals ``[t0, t1]`` [m from its ``a``
        end] covered by the sonar (``docs/roadmaps.md``).
    node_ds, node_t
        Per node: directed spine id (``2 * spine + (0 forward | 1 backward)``) and
        position on it [m]; for a vertex, its *entry* point on its outgoing spine.
    edge_src, edge_dst, edge_kind, edge_length, edge_sonar
        Edges sorted by source (CSR with ``edge_start``): end nodes, :class:`EdgeKind`,
        length [m] and sonar fraction in [0, 1].
    map_name, map_digest, params, params_digest
        What the net was built for.
    seconds
        Build time [s] (0 when unknown).
    """

    spine_net: SpineNet
    vertices: tuple[SmoothTurnLike, ...]
    removed: tuple[RemovedTurnLike, ...]
    sonar: tuple[FloatArray, ...]
    vertex_length: FloatArray
    node_ds: IntArray
    node_t: FloatArray
    edge_start: IntArray
    edge_src: IntArray
    edge_dst: IntArray
    edge_kind: NDArray[np.int8]
    edge_length: FloatArray
    edge_sonar: FloatArray
    map_name: str
    map_digest: str
    params: dict[str, float]
    params_digest: str
    seconds: float = 0.0
    _vertex_of_turn: dict[int, int] = field(default_factory=dict, repr=False)
    _removal_of_turn: dict[int, RemovedTurnLike] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ building

    @classmethod
    def assemble(
        cls,
        spine_net: SpineNet,
        smoothed: Iterable[SmoothTurnLike | SmoothedTurn],
        removed: Iterable[RemovedTurnLike | Removal],
        *,
        sonar: Sequence[FloatArray] | None = None,
        map_name: str = "",
        map_digest: str = "",
        params: dict[str, float] | None = None,
        params_digest: str = "",
        seconds: float = 0.0,
    ) -> SmoothNet:
        """Build the graph from a spine net and the smoothing layer's results.

        Raises
        ------
        InvariantError
            If a smoothed turn's start or end pose is not its exit or entry point on the
            spines, a turn is both smoothed and removed, or a turn index is unknown.
        """
        # Kept as given (SmoothTurn / RemovedTurn of planner.roadmaps, or the records
        # read from a file): converting tens of thousands of them would dominate assembly.
        verts = _sorted_by_turn(list(smoothed))
        rems = _sorted_by_turn(list(removed))
        vertex_of = {v.turn: i for i, v in enumerate(verts)}
        removal_of = {r.turn: r for r in rems}
        if len(vertex_of) != len(verts) or len(removal_of) != len(rems):
            raise InvariantError("a turn is listed twice among the smoothed or removed turns")
        both = set(vertex_of) & set(removal_of)
        if both:
            raise InvariantError(f"turns {sorted(both)[:5]} are both smoothed and removed")
        _check_records(spine_net, verts)
        n_sp = len(spine_net.spines)
        cover = tuple(sonar) if sonar is not None else tuple(np.zeros((0, 2)) for _ in range(n_sp))
        if len(cover) != n_sp:
            raise ValueError(f"sonar has {len(cover)} entries for {n_sp} spines")
        graph = _build_graph(spine_net, verts, cover)
        return cls(
            spine_net=spine_net,
            vertices=tuple(verts),
            removed=tuple(rems),
            sonar=cover,
            map_name=map_name,
            map_digest=map_digest,
            params=dict(params or {}),
            params_digest=params_digest,
            seconds=seconds,
            _vertex_of_turn=vertex_of,
            _removal_of_turn=removal_of,
            **graph,
        )

    # ------------------------------------------------------------------ queries

    @property
    def method(self) -> str:
        """The global layer's method (``"sensor"``, ``"freeway"``, ``"visibility"``, ...)."""
        return self.spine_net.method

    @property
    def n_vertices(self) -> int:
        """Number of vertex nodes (surviving directed turns)."""
        return len(self.vertices)

    @property
    def n_nodes(self) -> int:
        """Number of nodes, vertices and waypoints."""
        return int(self.node_ds.shape[0])

    @property
    def n_edges(self) -> int:
        """Number of edges."""
        return int(self.edge_src.shape[0])

    def stats(self) -> NetStats:
        """Counts of spines, junctions, turns, smoothed and removed turns by reason."""
        by_reason: dict[str, int] = {}
        for r in self.removed:
            reason = reason_value(r.reason)
            by_reason[reason] = by_reason.get(reason, 0) + 1
        sn = self.spine_net
        return NetStats(
            len(sn.spines), len(sn.junctions), len(sn.turns), len(self.vertices), by_reason
        )

    def vertex_of_turn(self, turn: int) -> int | None:
        """Vertex node of a spine-net turn index, ``None`` if the turn was removed."""
        return self._vertex_of_turn.get(turn)

    def turn_length(self, turn: int) -> float:
        """Length [m] of the spiral(s) of a smoothed turn (a spine-net turn index)."""
        v = self._vertex_of_turn.get(turn)
        if v is None:
            raise ValueError(f"turn {turn} is not a vertex of the smooth net")
        return float(self.vertex_length[v])

    def removals(self) -> tuple[Removal, ...]:
        """Every removed turn with its reason, sorted by turn index."""
        return tuple(_as_removal(r) for r in self.removed)

    def smoothed(self, turn: int) -> SmoothTurnLike | None:
        """The smoothed turn of a spine-net turn index, ``None`` if it was removed."""
        v = self._vertex_of_turn.get(turn)
        return None if v is None else self.vertices[v]

    def out_edges(self, node: int) -> IntArray:
        """Indices of the edges leaving ``node``."""
        return np.arange(self.edge_start[node], self.edge_start[node + 1], dtype=np.intp)

    def successors(self, node: int) -> IntArray:
        """Nodes reachable from ``node`` by one edge."""
        return np.asarray(self.edge_dst[self.edge_start[node] : self.edge_start[node + 1]])

    def turn_successors(self, turn: int) -> frozenset[int]:
        """Turn indices reachable from smoothed ``turn`` by one straight run (thesis edges)."""
        v = self._vertex_of_turn.get(turn)
        if v is None:
            return frozenset()
        out: set[int] = set()
        for e in self.out_edges(v):
            node = int(self.edge_dst[e])
            while True:
                lo, hi = int(self.edge_start[node]), int(self.edge_start[node + 1])
                nxt = -1
                for k in range(lo, hi):
                    kind = self.edge_kind[k]
                    if kind == EdgeKind.EXIT:
                        out.add(self.vertices[int(self.edge_dst[k])].turn)
                    elif kind == EdgeKind.RUN:
                        nxt = int(self.edge_dst[k])
                if nxt < 0:
                    break
                node = nxt
        return frozenset(out)

    def waypoints(self, ds: DirectedSpine) -> tuple[IntArray, FloatArray]:
        """Waypoint nodes on a directed spine in chain order, with their positions [m].

        Waypoints are numbered by directed spine, then position, so this is a slice.
        """
        ids = self.node_ds[self.n_vertices :]
        key = _ds_id(ds)
        lo = int(np.searchsorted(ids, key, side="left"))
        hi = int(np.searchsorted(ids, key, side="right"))
        nodes = self.n_vertices + np.arange(lo, hi, dtype=np.intp)
        return nodes, self.node_t[nodes]

    def sonar_length(self, ds: DirectedSpine, t0: float, t1: float) -> float:
        """Length of ``[t0, t1]`` on a directed spine covered by the sonar [m]."""
        spine = self.spine_net.spines[ds.spine]
        a, b = (t0, t1) if ds.forward else (spine.length - t1, spine.length - t0)
        return _covered(self.sonar[ds.spine], a, b)

    def why_removed(
        self, *, turn: int | None = None, junction: int | None = None
    ) -> tuple[Removal, ...]:
        """Why a turn, or the turns of a junction, were removed (empty if none was)."""
        if (turn is None) == (junction is None):
            raise ValueError("why_removed needs exactly one of turn= and junction=")
        if turn is not None:
            r = self._removal_of_turn.get(turn)
            return () if r is None else (_as_removal(r),)
        return tuple(
            _as_removal(self._removal_of_turn[t.index])
            for t in self.spine_net.turns
            if t.junction == junction and t.index in self._removal_of_turn
        )

    def junctions_near(self, point: Point, radius: float) -> list[int]:
        """Junction indices within ``radius`` [m] of ``point``, nearest first."""
        js = self.spine_net.junctions
        if not js:
            return []
        xy = np.array([[j.point.x, j.point.y] for j in js])
        d = np.hypot(xy[:, 0] - point.x, xy[:, 1] - point.y)
        idx = np.flatnonzero(d <= radius)
        return [int(i) for i in idx[np.argsort(d[idx], kind="stable")]]

    # ------------------------------------------------------------------ paths

    def route_path(
        self,
        turns: Sequence[int],
        start_t: float,
        end_t: float,
        *,
        spine: DirectedSpine | None = None,
    ) -> Path:
        """The smooth path of a walk: lines along the spines and the turns' spirals.

        Parameters
        ----------
        turns
            Spine-net turn indices, each a smoothed turn; consecutive turns must share a
            directed spine (``turns[i]``'s outgoing is ``turns[i+1]``'s incoming) with
            ``entry_t(turns[i]) <= exit_t(turns[i+1])``.
        start_t
            Start on the first turn's incoming directed spine [m], ``<= its exit_t``.
        end_t
            End on the last turn's outgoing directed spine [m], ``>= its entry_t``.
        spine
            The directed spine of a walk without turns (then ``turns`` is empty).

        Returns
        -------
        Path
            One forward piece marked smooth.

        Raises
        ------
        ValueError
            If the sequence is not a walk of the net.
        """
        sn = self.spine_net
        recs: list[SmoothTurnLike] = []
        for t in turns:
            rec = self.smoothed(int(t))
            if rec is None:
                why = self.why_removed(turn=int(t)) if 0 <= int(t) < len(sn.turns) else ()
                reason = f" (removed: {why[0].reason})" if why else ""
                raise ValueError(f"turn {t} is not a vertex of the smooth net{reason}")
            recs.append(rec)
        if not recs:
            if spine is None:
                raise ValueError("a walk without turns needs spine=")
            return Path((Piece(1, tuple(self._run(spine, start_t, end_t, [])), smooth=True),))
        if spine is not None and spine != sn.turns[recs[0].turn].incoming:
            raise ValueError(f"spine={spine} is not the first turn's incoming spine")
        segments: list[Segment] = []
        ds = sn.turns[recs[0].turn].incoming
        t_from = start_t
        for k, rec in enumerate(recs):
            turn = sn.turns[rec.turn]
            if turn.incoming != ds:
                raise ValueError(
                    f"turn {rec.turn} does not leave directed spine {ds} "
                    f"(turn {recs[k - 1].turn} enters it)"
                )
            if rec.exit_t < t_from - ORDER_TOL:
                what = "start_t" if k == 0 else f"the entry point of turn {recs[k - 1].turn}"
                raise ValueError(
                    f"turn {rec.turn} exits at {rec.exit_t:.6g} m, behind {what} at "
                    f"{t_from:.6g} m on directed spine {ds}"
                )
            self._run(ds, t_from, rec.exit_t, segments)
            for start, sp in zip(chain_starts(rec.spirals, rec.start), rec.spirals, strict=True):
                segments.append(SpiralSegment(start, sp))
            ds = turn.outgoing
            t_from = rec.entry_t
        if end_t < t_from - ORDER_TOL:
            raise ValueError(
                f"end_t = {end_t:.6g} m lies behind the last entry point {t_from:.6g} m"
            )
        self._run(ds, t_from, end_t, segments)
        return Path((Piece(1, tuple(segments), smooth=True),))

    def _run(self, ds: DirectedSpine, t0: float, t1: float, out: list[Segment]) -> list[Segment]:
        """Append the line from ``t0`` to ``t1`` on a directed spine (nothing if empty)."""
        spine = self.spine_net.spines[ds.spine]
        length = t1 - t0
        if not (t0 >= -ORDER_TOL and t1 <= spine.length + ORDER_TOL):
            raise ValueError(
                f"[{t0:.6g}, {t1:.6g}] m is not on directed spine {ds} (length {spine.length:.6g})"
            )
        if length > ORDER_TOL:
            out.append(Line(directed_pose(spine, ds.forward, t0), length))
        elif length < -ORDER_TOL:
            raise ValueError(f"run from {t0:.6g} to {t1:.6g} m on {ds} goes backward")
        return out


_T = TypeVar("_T", SmoothTurnLike, RemovedTurnLike)


def _sorted_by_turn(items: list[_T]) -> list[_T]:
    turns = [int(x.turn) for x in items]
    if all(a < b for a, b in itertools.pairwise(turns)):
        return items
    return sorted(items, key=lambda x: int(x.turn))


def reason_value(reason: object) -> str:
    """A removal reason as its short snake_case string (an Enum's value, or the string)."""
    return str(reason.value) if isinstance(reason, enum.Enum) else str(reason)


def _as_removal(r: RemovedTurnLike) -> Removal:
    if isinstance(r, Removal):
        return r
    return Removal(int(r.turn), reason_value(r.reason), str(r.detail))


def _directed_poses(
    net: SpineNet, spine_ids: IntArray, forward: NDArray[np.bool_], t: FloatArray
) -> FloatArray:
    """Poses ``(M, 3)`` at positions ``t`` [m] on directed spines (as ``directed_pose``)."""
    ab = np.array([[s.a.x, s.a.y, s.b.x, s.b.y] for s in net.spines], dtype=float)
    a, b = ab[spine_ids, :2], ab[spine_ids, 2:]
    length = np.hypot(*(b - a).T)
    u = (b - a) / length[:, None]
    along = np.where(forward, t, length - t)
    p = a + along[:, None] * u
    heading = np.arctan2(u[:, 1], u[:, 0]) + np.where(forward, 0.0, math.pi)
    return np.column_stack([p, heading])


def _check_records(net: SpineNet, verts: Sequence[SmoothTurnLike]) -> None:
    """Every smoothed turn starts at its exit point and ends at its entry point."""
    if not verts:
        return
    turns = net.turns
    for v in verts:
        if not 0 <= v.turn < len(turns):
            raise InvariantError(f"smoothed turn {v.turn} is not a turn of the spine net")
        if not v.spirals:
            raise InvariantError(f"smoothed turn {v.turn} has no spiral")
    lengths = np.array([s.length for s in net.spines])
    incoming = [turns[v.turn].incoming for v in verts]
    outgoing = [turns[v.turn].outgoing for v in verts]
    for name, dss, t, poses in (
        ("start", incoming, [v.exit_t for v in verts], [v.start for v in verts]),
        ("end", outgoing, [v.entry_t for v in verts], [v.end for v in verts]),
    ):
        ids = np.fromiter((ds.spine for ds in dss), dtype=np.intp, count=len(dss))
        fwd = np.fromiter((ds.forward for ds in dss), dtype=bool, count=len(dss))
        tt = np.asarray(t, dtype=float)
        got = np.array([(p.x, p.y, p.theta) for p in poses], dtype=float)
        want = _directed_poses(net, ids, fwd, tt)
        gap = np.hypot(got[:, 0] - want[:, 0], got[:, 1] - want[:, 1])
        turn_gap = np.abs(np.angle(np.exp(1j * (got[:, 2] - want[:, 2]))))
        off = (tt < -POSE_TOL) | (tt > lengths[ids] + POSE_TOL)
        bad = np.flatnonzero((gap > POSE_TOL) | (turn_gap > POSE_TOL) | off)
        if bad.size:
            k = int(bad[0])
            v = verts[k]
            want_pose = Pose(*(float(x) for x in want[k]))
            raise InvariantError(
                f"smoothed turn {v.turn}: {name} pose {poses[k]} is {gap[k]:.3g} m / "
                f"{turn_gap[k]:.3g} rad off its point on the spine {want_pose} (position "
                f"{tt[k]:.6g} m on a directed spine of length {lengths[ids[k]]:.6g} m)"
            )


def _spiral_lengths(verts: Sequence[SmoothTurnLike]) -> FloatArray:
    """Length [m] of each smoothed turn's spiral(s), ``l = d / D(|alpha|)`` (4.3)."""
    owner = np.repeat(np.arange(len(verts)), [len(v.spirals) for v in verts])
    d = np.array([sp.d for v in verts for sp in v.spirals], dtype=float)
    alpha = np.array([sp.alpha for v in verts for sp in v.spirals], dtype=float)
    out = np.zeros(len(verts))
    np.add.at(out, owner, d / np.asarray(D(np.abs(alpha)), dtype=float))
    return out


def _run_sonar(
    sonar: Sequence[FloatArray], lengths: FloatArray, run_ds: IntArray, t0: FloatArray,
    t1: FloatArray,
) -> FloatArray:
    """Covered fraction of each run ``[t0, t1]`` on directed spine ``run_ds``.

    All spines are laid end to end on one axis (with a gap of 1 m), where the covered
    length from the origin is one piecewise-linear function: one ``np.interp`` does it.
    """
    out = np.zeros(run_ds.shape[0])
    if run_ds.size == 0 or not any(iv.shape[0] for iv in sonar):
        return out
    offset = np.concatenate([[0.0], np.cumsum(lengths + 1.0)[:-1]])
    iv = np.concatenate([np.asarray(v, dtype=float).reshape(-1, 2) for v in sonar])
    owner = np.repeat(np.arange(len(sonar)), [v.shape[0] for v in sonar])
    lo = offset[owner] + iv[:, 0]
    hi = offset[owner] + iv[:, 1]
    width = iv[:, 1] - iv[:, 0]
    before = np.concatenate([[0.0], np.cumsum(width)[:-1]])
    xp = np.column_stack([lo, hi]).ravel()
    fp = np.column_stack([before, before + width]).ravel()
    sid, backward = run_ds // 2, (run_ds % 2) == 1
    a = np.where(backward, lengths[sid] - t1, t0)
    b = np.where(backward, lengths[sid] - t0, t1)
    covered = np.interp(offset[sid] + b, xp, fp) - np.interp(offset[sid] + a, xp, fp)
    run = t1 - t0
    ok = run > 0.0
    out[ok] = np.clip(covered[ok] / run[ok], 0.0, 1.0)
    return out


def _build_graph(
    net: SpineNet, verts: Sequence[SmoothTurnLike], sonar: Sequence[FloatArray]
) -> dict[str, Any]:
    """Vertex and waypoint nodes, and the CSR edge arrays (see ``docs/roadmaps.md``)."""
    n_v = len(verts)
    turn_idx = np.fromiter((v.turn for v in verts), dtype=np.intp, count=n_v)
    exit_t = np.fromiter((v.exit_t for v in verts), dtype=float, count=n_v)
    entry_t = np.fromiter((v.entry_t for v in verts), dtype=float, count=n_v)
    in_all = np.fromiter((_ds_id(t.incoming) for t in net.turns), dtype=np.intp,
                         count=len(net.turns))
    out_all = np.fromiter((_ds_id(t.outgoing) for t in net.turns), dtype=np.intp,
                          count=len(net.turns))
    vertex_entry_ds = out_all[turn_idx] if n_v else np.zeros(0, dtype=np.intp)
    vertex_entry_t = entry_t
    # Events on directed spines: entries (kind 0) sort before exits (kind 1) at equal t.
    vid = np.arange(n_v, dtype=np.intp)
    ev_ds = np.concatenate([vertex_entry_ds, in_all[turn_idx] if n_v else vertex_entry_ds])
    ev_t = np.concatenate([entry_t, exit_t])
    ev_kind = np.concatenate([np.zeros(n_v, dtype=np.intp), np.ones(n_v, dtype=np.intp)])
    ev_vertex = np.concatenate([vid, vid])
    order = np.lexsort((ev_kind, ev_t, ev_ds))
    ev_ds, ev_t, ev_kind, ev_vertex = ev_ds[order], ev_t[order], ev_kind[order], ev_vertex[order]
    n_ev = ev_ds.shape[0]
    waypoint = n_v + np.arange(n_ev, dtype=np.intp)
    node_ds = np.concatenate([vertex_entry_ds, ev_ds])
    node_t = np.concatenate([vertex_entry_t, ev_t])

    # Runs between consecutive waypoints of one directed spine.
    same = ev_ds[1:] == ev_ds[:-1] if n_ev else np.zeros(0, dtype=bool)
    run_src = waypoint[:-1][same]
    run_dst = waypoint[1:][same]
    run_t0 = ev_t[:-1][same]
    run_t1 = ev_t[1:][same]
    run_len = np.maximum(run_t1 - run_t0, 0.0)
    run_ds = ev_ds[:-1][same]
    lengths = np.array([s.length for s in net.spines]) if net.spines else np.zeros(0)
    run_sonar = _run_sonar(sonar, lengths, run_ds, run_t0, run_t1)

    is_exit = ev_kind == 1
    exit_src = waypoint[is_exit]
    exit_dst = ev_vertex[is_exit]
    is_entry = ~is_exit
    turn_src = ev_vertex[is_entry]
    turn_dst = waypoint[is_entry]
    vertex_length = _spiral_lengths(verts)
    turn_len = vertex_length[turn_src] if n_v else np.zeros(0)

    src = np.concatenate([run_src, exit_src, turn_src]).astype(np.intp)
    dst = np.concatenate([run_dst, exit_dst, turn_dst]).astype(np.intp)
    kind = np.concatenate(
        [
            np.full(run_src.shape[0], EdgeKind.RUN, dtype=np.int8),
            np.full(exit_src.shape[0], EdgeKind.EXIT, dtype=np.int8),
            np.full(turn_src.shape[0], EdgeKind.TURN, dtype=np.int8),
        ]
    )
    length = np.concatenate([run_len, np.zeros(exit_src.shape[0]), turn_len])
    son = np.concatenate([run_sonar, np.zeros(exit_src.shape[0] + turn_src.shape[0])])
    order = np.argsort(src, kind="stable")
    src, dst, kind, length, son = src[order], dst[order], kind[order], length[order], son[order]
    n_nodes = n_v + n_ev
    start = np.zeros(n_nodes + 1, dtype=np.intp)
    np.add.at(start, src + 1, 1)
    start = np.cumsum(start).astype(np.intp)
    return {
        "node_ds": node_ds,
        "node_t": node_t,
        "edge_start": start,
        "edge_src": src,
        "edge_dst": dst,
        "edge_kind": kind,
        "edge_length": length,
        "edge_sonar": son,
        "vertex_length": vertex_length,
    }


def map_digest(map_data: MapData) -> str:
    """sha256 (hex) of a map's normalised geometry (boundary and obstacles, not its name).

    Obstacles are taken in a canonical order, so the digest does not depend on the order
    they were listed in.
    """
    h = hashlib.sha256()
    h.update(b"boundary")
    h.update(np.ascontiguousarray(map_data.boundary, dtype="<f8").tobytes())
    blobs = []
    for obs in map_data.obstacles:
        parts = [np.ascontiguousarray(obs.exterior, dtype="<f8").tobytes()]
        parts += sorted(np.ascontiguousarray(hole, dtype="<f8").tobytes() for hole in obs.holes)
        blobs.append(b"|hole|".join(parts))
    for blob in sorted(blobs):
        h.update(b"obstacle")
        h.update(blob)
    return h.hexdigest()


def finish_net(
    spine_net: SpineNet,
    smoothed: Sequence[SmoothTurnLike],
    removed: Sequence[RemovedTurnLike],
    world: World,
    config: RobotConfig,
    started: float,
) -> SmoothNet:
    """Assemble a method's smoothed turns into the :class:`SmoothNet` every query runs on.

    Adds the sonar coverage of the spines and the map's and parameters' digests; every
    global-layer method ends here. ``started`` is the ``time.perf_counter()`` at which the
    build began (the net records its build time [s]).
    """
    sonar = sonar_coverage(world, spine_net.spines, config.sonar.w_min, config.sonar.w_max)
    return SmoothNet.assemble(
        spine_net,
        smoothed,
        removed,
        sonar=sonar,
        map_name=world.map_data.name,
        map_digest=map_digest(world.map_data),
        params=config.net_parameters(),
        params_digest=config.digest(),
        seconds=time.perf_counter() - started,
    )


__all__ = [
    "EdgeKind",
    "NetStats",
    "Removal",
    "SmoothNet",
    "SmoothedTurn",
    "finish_net",
    "map_digest",
]
