"""Smoothing of the visibility net's turns (thesis V.B.4) and the method's smooth net.

A turn on a circle of radius ``r_beta`` sweeping ``delta`` becomes one cubic spiral below
``beta`` or a sequence of sub-spirals of deflection at most ``beta`` on the circle, each
checked through its bounding region; turns that meet a wall are removed with a reason.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.config import RobotConfig, load_config
from planner.curves.spiral import (
    CubicSpiral,
    D,
    H,
    chain_starts,
    subspiral_sequence,
)
from planner.geometry import FloatArray, Pose, segment_segment_distance
from planner.limits import Limits
from planner.roadmaps.smoothnet import Removal, SmoothedTurn, SmoothNet, finish_net
from planner.roadmaps.turnshapes import arc_segment_distances
from planner.roadmaps.visibility import (
    _TWO_PI,
    IntArray,
    VisibilityNet,
    VisibilityRemovalReason,
    _Clearance,
    visibility_graph,
)
from planner.world.model import World

_MERGE_ANGLE = 1e-6


@dataclass(frozen=True)
class _TurnGeom:
    """The geometry of the counter-clockwise turns, one row each (arrays)."""

    turn: IntArray  # spine-net index of the counter-clockwise turn
    alpha: FloatArray
    theta_in: FloatArray
    theta_out: FloatArray
    junction: FloatArray  # (N, 2)
    radius: FloatArray  # inscribing radius of the spiral
    ext: FloatArray  # reach beyond the contacts along each edge
    len_in: FloatArray
    len_out: FloatArray


def _turn_geometry(vnet: VisibilityNet) -> _TurnGeom:
    sn = vnet.spine_net
    g = vnet.geometry
    ccw = np.arange(0, len(sn.turns), 2, dtype=np.intp)
    turns = [sn.turns[int(i)] for i in ccw]
    alpha = np.array([t.alpha for t in turns], dtype=float)
    length = np.array([s.length for s in sn.spines], dtype=float)
    heading = np.array([s.heading for s in sn.spines], dtype=float)
    s_in = np.array([t.incoming.spine for t in turns], dtype=np.intp)
    f_in = np.array([t.incoming.forward for t in turns], dtype=bool)
    s_out = np.array([t.outgoing.spine for t in turns], dtype=np.intp)
    f_out = np.array([t.outgoing.forward for t in turns], dtype=bool)
    junction = np.array([[sn.junctions[t.junction].point.x, sn.junctions[t.junction].point.y]
                         for t in turns], dtype=float).reshape(-1, 2)
    small = alpha < g.beta
    half = 0.5 * alpha
    radius = np.where(small, 0.5 * g.d_beta / np.sin(np.where(alpha > 0, half, 1.0)), g.r_beta)
    return _TurnGeom(
        turn=ccw,
        alpha=alpha,
        theta_in=np.where(f_in, heading[s_in], heading[s_in] + math.pi),
        theta_out=np.where(f_out, heading[s_out], heading[s_out] + math.pi),
        junction=junction,
        radius=radius,
        ext=g.extension(alpha),
        len_in=length[s_in],
        len_out=length[s_out],
    )


@dataclass(frozen=True)
class _RegionPairs:
    """(region, wall) pairs of a batch of bounding regions, and which pairs collide."""

    owner: IntArray
    wall: IntArray
    bad: NDArray[np.bool_]

    def clear(self, n: int) -> NDArray[np.bool_]:
        """Per region, whether no wall comes within r0 of it."""
        return np.asarray(np.bincount(self.owner[self.bad], minlength=n) == 0)


def _region_pairs(
    p1: FloatArray, theta: FloatArray, alpha: FloatArray, r: FloatArray, clear: _Clearance,
    *, cap: bool,
) -> _RegionPairs:
    """Exact r0 test of BR1 (``cap=False``) or BR2 of many spirals at once (IV.E).

    Spiral ``i`` circumscribes the circle of radius ``r[i]`` from ``p1[i]`` with heading
    ``theta[i]`` and signed deflection ``alpha[i]`` (``0 < |alpha| < 180 deg``). The region
    is the convex polygon ``p1, Q1, Q2, p2`` (``Q1 = Q2 = T`` for BR1, the cap of 4.18 for
    BR2) minus the open inscribing disc, whose intersection with the polygon is exactly the
    circular segment between the chord and the arc facing ``T``. A wall is within r0 of the
    region iff it is within r0 of one of the three straight edges or of the arc, or lies
    inside (one end point tells: a wall that crosses no boundary piece is wholly inside or
    wholly outside).
    """
    n = p1.shape[0]
    if n == 0:
        z = np.zeros(0, dtype=np.intp)
        return _RegionPairs(z, z, np.zeros(0, dtype=bool))
    mag = np.abs(alpha)
    sign = np.where(alpha < 0.0, -1.0, 1.0)
    half = 0.5 * mag
    d = 2.0 * r * np.sin(half)
    u1 = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    u2 = np.stack([np.cos(theta + alpha), np.sin(theta + alpha)], axis=1)
    chord = theta + 0.5 * alpha
    p2 = p1 + d[:, None] * np.stack([np.cos(chord), np.sin(chord)], axis=1)
    t = 0.5 * d / np.cos(half)
    if cap:
        h = d * np.asarray(H(mag), dtype=float) / np.asarray(D(mag), dtype=float)
        t = np.minimum(t, h / np.sin(half))
    q1 = p1 + t[:, None] * u1
    q2 = p2 - t[:, None] * u2
    centre = p1 + (sign * r)[:, None] * np.stack([-u1[:, 1], u1[:, 0]], axis=1)
    mid = 0.5 * (p1 + p2)
    cover = np.maximum(np.hypot(*(q1 - mid).T), np.hypot(*(p1 - mid).T))
    owner, wall = clear.pairs(mid, cover * (1.0 + 1e-9) + clear.r0 + 1e-9)
    if owner.size == 0:
        return _RegionPairs(owner, wall, np.zeros(0, dtype=bool))
    a = clear.world.walls.a[wall]
    b = clear.world.walls.b[wall]
    v = [p1[owner], q1[owner], q2[owner], p2[owner]]
    dist = np.minimum(
        np.minimum(segment_segment_distance(v[0], v[1], a, b),
                   segment_segment_distance(v[1], v[2], a, b)),
        segment_segment_distance(v[2], v[3], a, b),
    )
    c = centre[owner]
    dist = np.minimum(dist, arc_segment_distances(
        c, r[owner], theta[owner] - sign[owner] * 0.5 * math.pi, alpha[owner], a, b))
    sides = []
    for k in range(4):
        e0, e1 = v[k], v[(k + 1) % 4]
        sides.append((e1[:, 0] - e0[:, 0]) * (a[:, 1] - e0[:, 1])
                     - (e1[:, 1] - e0[:, 1]) * (a[:, 0] - e0[:, 0]))
    st = np.stack(sides, axis=1)
    inside = np.all(st >= 0.0, axis=1) | np.all(st <= 0.0, axis=1)
    out_of_disc = np.hypot(a[:, 0] - c[:, 0], a[:, 1] - c[:, 1]) >= r[owner]
    bad = (dist < clear.r0) | (inside & out_of_disc)
    return _RegionPairs(owner, wall, np.asarray(bad))


@dataclass(frozen=True)
class _Outcome:
    spirals: tuple[CubicSpiral, ...] | None
    method: str
    reason: VisibilityRemovalReason | None
    detail: str


def _cuts(rel: FloatArray, sweep: float, beta: float) -> FloatArray:
    """Sub-spiral joints on the arc ``[0, sweep]`` from the projected collision points [rad].

    Points closer than ``beta`` to each other are one constraint (their mean): a joint for
    each of them would make a sub-spiral below beta at once.
    """
    pts = np.sort(rel[(rel > _MERGE_ANGLE) & (rel < sweep - _MERGE_ANGLE)])
    groups: list[list[float]] = []
    for x in pts.tolist():
        if groups and x - groups[-1][0] < beta:
            groups[-1].append(x)
        else:
            groups.append([x])
    return np.array([0.0, *(sum(g) / len(g) for g in groups), sweep])


def _subspirals(
    geo: _TurnGeom, rows: IntArray, pairs: _RegionPairs, world: World, clear: _Clearance,
    beta: float,
) -> dict[int, _Outcome]:
    """V.B.4 item 1 for the turns ``rows`` whose BR2 meets a wall (``pairs`` of BR2).

    The collision points are projected onto the circle: for each wall within r0 of BR2
    the point of the circle nearest to it, the radial projection of the wall's point
    nearest to the centre. The sub-spirals run between the contacts and those points.
    """
    out: dict[int, _Outcome] = {}
    pos = {int(k): i for i, k in enumerate(rows.tolist())}
    hit_owner = pairs.owner[pairs.bad]
    hit_wall = pairs.wall[pairs.bad]
    seqs: list[tuple[int, tuple[CubicSpiral, ...], Pose]] = []
    for k in rows.tolist():
        alpha = float(geo.alpha[k])
        if alpha < 2.0 * beta:
            # Two or more sub-spirals share the deflection: one of them is at most half.
            out[k] = _Outcome(
                None, "", VisibilityRemovalReason.SUBSPIRAL_BELOW_BETA,
                f"BR1 and BR2 meet a wall and alpha = {math.degrees(alpha):.4g} deg < 2 beta "
                f"= {math.degrees(2.0 * beta):.4g} deg: every sub-spiral sequence has a "
                "sub-spiral below beta",
            )
            continue
        r = float(geo.radius[k])
        start = _start_pose(geo, k)
        th = start.theta
        centre = np.array([start.x - r * math.sin(th), start.y + r * math.cos(th)])
        w = hit_wall[hit_owner == pos[k]]
        wa, wb = world.walls.a[w], world.walls.b[w]
        ab = wb - wa
        lam = np.clip(np.einsum("ij,ij->i", centre - wa, ab) / np.einsum("ij,ij->i", ab, ab),
                      0.0, 1.0)
        near = wa + lam[:, None] * ab
        phi = np.arctan2(near[:, 1] - centre[1], near[:, 0] - centre[0])
        rel = np.mod(phi - (th - 0.5 * math.pi), _TWO_PI)
        cuts = _cuts(rel, alpha, beta)
        steps = np.diff(cuts)
        if cuts.size == 2:
            out[k] = _Outcome(None, "", VisibilityRemovalReason.BOUNDING_REGIONS_COLLIDE,
                              "BR1 and BR2 meet walls whose projections onto the circle lie "
                              "outside the turn's arc")
        elif float(np.min(steps)) < beta:
            out[k] = _Outcome(
                None, "", VisibilityRemovalReason.SUBSPIRAL_BELOW_BETA,
                f"{steps.size} sub-spirals at the projected collision points, the smallest "
                f"of {math.degrees(float(np.min(steps))):.4g} deg < beta = "
                f"{math.degrees(beta):.4g} deg",
            )
        else:
            seqs.append((k, subspiral_sequence(r, steps.tolist()), start))
    if not seqs:
        return out
    owner = np.repeat(np.arange(len(seqs)), [len(sq) for _, sq, _ in seqs])
    starts = [p for _, sq, st in seqs for p in chain_starts(sq, st)]
    sp = [x for _, sq, _ in seqs for x in sq]
    pairs2 = _region_pairs(
        np.array([[p.x, p.y] for p in starts]), np.array([p.theta for p in starts]),
        np.array([x.alpha for x in sp]), np.array([x.radius for x in sp]), clear, cap=True,
    )
    ok_sub = pairs2.clear(len(sp))
    ok_seq = np.bincount(owner[~ok_sub], minlength=len(seqs)) == 0
    for (k, sq, _), ok in zip(seqs, ok_seq.tolist(), strict=True):
        if ok:
            out[k] = _Outcome(sq, "subspirals", None, "")
        else:
            out[k] = _Outcome(None, "", VisibilityRemovalReason.BOUNDING_REGIONS_COLLIDE,
                              f"BR1, BR2 and the union of the BR2 of {len(sq)} sub-spirals "
                              f"come within r0 = {clear.r0:.4g} m of a wall")
    return out


def _start_pose(geo: _TurnGeom, k: int) -> Pose:
    """Where the spiral of row ``k`` starts: ``R tan(|alpha|/2)`` before the junction."""
    r = float(geo.radius[k])
    th = float(geo.theta_in[k])
    jx, jy = (float(v) for v in geo.junction[k])
    tangent = r * math.tan(0.5 * float(geo.alpha[k]))
    return Pose(jx - tangent * math.cos(th), jy - tangent * math.sin(th), th)


def smooth_visibility(
    vnet: VisibilityNet,
    world: World,
    limits: Limits,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[SmoothedTurn], list[Removal]]:
    """Smooth every turn of a visibility net (V.B.4); each twin shares its turn's result.

    All turns go through each step at once: the room on the edges for the d_beta spirals,
    the limits, BR1, BR2 (exact tests of the regions against the walls), then the
    sub-spirals at the projected collision points.

    Returns
    -------
    tuple
        The smoothed turns and the removed ones (with a :class:`VisibilityRemovalReason`
        value), both in turn order.
    """
    g = vnet.geometry
    geo = _turn_geometry(vnet)
    n = geo.alpha.shape[0]
    total = 2 * n
    outcomes: dict[int, _Outcome] = {}
    room = (geo.ext <= geo.len_in * (1.0 + 1e-12)) & (geo.ext <= geo.len_out * (1.0 + 1e-12))
    for k in np.flatnonzero(~room).tolist():
        outcomes[k] = _Outcome(
            None, "", VisibilityRemovalReason.BETA_CHORD_TOO_LONG,
            f"alpha = {math.degrees(float(geo.alpha[k])):.4g} deg < beta = "
            f"{math.degrees(g.beta):.4g} deg: the d_beta spiral needs {float(geo.ext[k]):.4g} m "
            f"of each edge, the edges are {float(geo.len_in[k]):.4g} and "
            f"{float(geo.len_out[k]):.4g} m long",
        )
    # Peak curvature 3 alpha D / (2 d) (4.5) and rate 6 alpha D^2 / d^2 (4.7).
    d = 2.0 * geo.radius * np.sin(0.5 * geo.alpha)
    dd = np.asarray(D(geo.alpha), dtype=float)
    kappa = 1.5 * geo.alpha * dd / d
    kdot = 6.0 * geo.alpha * dd * dd / (d * d)
    slack = 1.0 + 1e-12
    bad_limits = room & ((kappa > limits.kappa_max * slack)
                         | (kdot > limits.kappa_dot_max * slack))
    for k in np.flatnonzero(bad_limits).tolist():
        outcomes[k] = _Outcome(None, "", VisibilityRemovalReason.LIMITS,
                               f"kappa {float(kappa[k]):.4g} 1/m, kappa_dot {float(kdot[k]):.4g}"
                               " 1/m^2 exceed the limits")
    clear = _Clearance(world, limits.r0)
    live = np.flatnonzero(room & ~bad_limits)
    tangent = geo.radius * np.tan(0.5 * geo.alpha)
    p1 = geo.junction - tangent[:, None] * np.stack([np.cos(geo.theta_in),
                                                     np.sin(geo.theta_in)], axis=1)
    ok1 = _region_pairs(p1[live], geo.theta_in[live], geo.alpha[live], geo.radius[live],
                        clear, cap=False).clear(live.size)
    method = np.full(n, "", dtype=object)
    method[live[ok1]] = "br1"
    rest = live[~ok1]
    if progress is not None:
        progress(2 * (n - rest.size), total)
    pairs2 = _region_pairs(p1[rest], geo.theta_in[rest], geo.alpha[rest], geo.radius[rest],
                           clear, cap=True)
    ok2 = pairs2.clear(rest.size)
    method[rest[ok2]] = "br2"
    for k in rest[~ok2 & (geo.alpha[rest] < g.beta)].tolist():
        outcomes[k] = _Outcome(None, "", VisibilityRemovalReason.BOUNDING_REGIONS_COLLIDE,
                               f"BR1 and BR2 of the d_beta spiral (r = {float(geo.radius[k]):.4g}"
                               f" m, alpha = {math.degrees(float(geo.alpha[k])):.4g} deg < beta)"
                               " come within r0 of a wall")
    sub = np.flatnonzero(~ok2 & (geo.alpha[rest] >= g.beta))
    keep = np.isin(pairs2.owner, sub)
    local = _RegionPairs(np.searchsorted(sub, pairs2.owner[keep]), pairs2.wall[keep],
                         pairs2.bad[keep])
    outcomes.update(_subspirals(geo, rest[sub], local, world, clear, g.beta))
    smoothed: list[SmoothedTurn] = []
    removed: list[Removal] = []
    ends = _Placed.of(geo)
    for k in range(n):
        t = int(geo.turn[k])
        if method[k]:
            sp = (CubicSpiral(float(d[k]), float(geo.alpha[k])),)
            smoothed.extend(ends.records(k, t, sp, str(method[k])))
            continue
        oc = outcomes[k]
        if oc.spirals is None:
            reason = oc.reason.value if oc.reason is not None else "unknown"
            removed.append(Removal(t, reason, oc.detail))
            removed.append(Removal(t + 1, reason, oc.detail))
        else:
            smoothed.extend(ends.records(k, t, oc.spirals, oc.method))
    if progress is not None:
        progress(total, total)
    return smoothed, removed


@dataclass(frozen=True)
class _Placed:
    """End poses and positions on the edges of every row's spiral, as Python lists."""

    radius: list[float]
    start: list[tuple[float, float, float]]
    end: list[tuple[float, float, float]]
    exit_t: list[float]
    entry_t: list[float]
    len_in: list[float]
    len_out: list[float]

    @classmethod
    def of(cls, geo: _TurnGeom) -> _Placed:
        tangent = geo.radius * np.tan(0.5 * geo.alpha)
        jx, jy = geo.junction[:, 0], geo.junction[:, 1]
        sx = jx - tangent * np.cos(geo.theta_in)
        sy = jy - tangent * np.sin(geo.theta_in)
        ex = jx + tangent * np.cos(geo.theta_out)
        ey = jy + tangent * np.sin(geo.theta_out)
        exit_t = np.clip(geo.len_in - geo.ext, 0.0, geo.len_in)
        entry_t = np.clip(geo.ext, 0.0, geo.len_out)
        return cls(
            geo.radius.tolist(),
            list(zip(sx.tolist(), sy.tolist(), geo.theta_in.tolist(), strict=True)),
            list(zip(ex.tolist(), ey.tolist(), geo.theta_out.tolist(), strict=True)),
            exit_t.tolist(), entry_t.tolist(), geo.len_in.tolist(), geo.len_out.tolist(),
        )

    def records(
        self, k: int, turn: int, spirals: tuple[CubicSpiral, ...], method: str
    ) -> tuple[SmoothedTurn, SmoothedTurn]:
        """The smoothed turn of row ``k`` and its twin (the same spirals driven back)."""
        sx, sy, th_in = self.start[k]
        ex, ey, th_out = self.end[k]
        r = self.radius[k]
        exit_t, entry_t = self.exit_t[k], self.entry_t[k]
        rec = SmoothedTurn(turn, spirals, r, exit_t, entry_t, Pose(sx, sy, th_in),
                           Pose(ex, ey, th_out), method)
        back = tuple(CubicSpiral(sp.d, -sp.alpha) for sp in reversed(spirals))
        twin = SmoothedTurn(
            turn + 1, back, r, self.len_out[k] - entry_t, self.len_in[k] - exit_t,
            Pose(ex, ey, th_out + math.pi), Pose(sx, sy, th_in + math.pi), method,
        )
        return rec, twin


def visibility_net(
    world: World,
    config: RobotConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SmoothNet:
    """The smooth visibility net of a world (III.B, V.B): build, smooth, assemble.

    Parameters
    ----------
    world
        The world.
    config
        Robot configuration (default: :func:`planner.config.load_config` defaults).
    progress
        Called as ``progress(done, total)`` while turns are smoothed.
    """
    cfg = config if config is not None else load_config(None)
    limits = cfg.limits()
    t0 = time.perf_counter()
    vnet = visibility_graph(world, limits)
    smoothed, removed = smooth_visibility(vnet, world, limits, progress)
    return finish_net(vnet.spine_net, smoothed, removed, world, cfg, t0)


__all__ = [
    "smooth_visibility",
    "visibility_net",
]
