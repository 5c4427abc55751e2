"""A turn's frame and the shapes its smoothing tests, scaled with the radius (thesis V.D.2).

The inscribing circle's centre lies on the bisector of the two directed spines, so the
arc, BR1, BR2 and every sub-spiral sequence of radius ``r`` are images of one shape under
the homothety of centre ``J`` (the junction) and ratio ``r`` (:class:`ScaledShape`): a
contact at exactly ``r0`` with a wall is a root of a linear or quadratic equation in
``r``, which gives the critical radii of step 3 exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.curves.regions import BoundingRegion, br1, br2, sequence_region
from planner.curves.spiral import CubicSpiral, r_min_turn, subspiral_sequence_equal
from planner.errors import InvariantError
from planner.geometry import (
    Arc,
    Pose,
    angle_in_sweep,
    point_segment_distance,
    segment_segment_distance,
)
from planner.limits import Limits
from planner.roadmaps.spinenet import SpineNet, Turn, directed_heading, directed_param

FloatArray = NDArray[np.float64]


IntArray = NDArray[np.intp]


_TWO_PI = 2.0 * math.pi


_PARAM_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class TurnFrame:
    """Where a turn is and how it is oriented.

    Parameters
    ----------
    junction
        ``J``, the crossing of the two directed spines [m], shape ``(2,)``.
    theta_in
        Heading of the incoming directed spine [rad].
    alpha
        Signed deflection [rad].
    lg_in, lg_out
        Lengths of the incoming spine before ``J`` and of the outgoing one after it [m].
    j_out
        Position of ``J`` on the outgoing directed spine [m].
    """

    junction: FloatArray
    theta_in: float
    alpha: float
    lg_in: float
    lg_out: float
    j_out: float

    @property
    def tan_half(self) -> float:
        """``tan(|alpha|/2)``: distance from ``J`` to ``p1`` and ``p2`` per metre of radius."""
        return math.tan(0.5 * abs(self.alpha))

    def start_pose(self, r: float) -> Pose:
        """``p1`` of the spiral of inscribing radius ``r`` [m], heading along the incoming spine."""
        t = r * self.tan_half
        return Pose(
            float(self.junction[0]) - t * math.cos(self.theta_in),
            float(self.junction[1]) - t * math.sin(self.theta_in),
            self.theta_in,
        )

    def unit_start(self) -> Pose:
        """``p1`` for ``r = 1`` with ``J`` at the origin."""
        t = self.tan_half
        return Pose(-t * math.cos(self.theta_in), -t * math.sin(self.theta_in), self.theta_in)


def turn_frame(net: SpineNet, turn: Turn) -> TurnFrame:
    """The frame of ``turn`` in ``net``."""
    junction = net.junctions[turn.junction]
    spine_in = net.spines[turn.incoming.spine]
    spine_out = net.spines[turn.outgoing.spine]
    if turn.outgoing.spine == junction.spine_i:
        t_from_a = junction.t_i
    elif turn.outgoing.spine == junction.spine_j:
        t_from_a = junction.t_j
    else:
        raise InvariantError(
            f"turn {turn.index}: outgoing spine {turn.outgoing.spine} is not one of junction "
            f"{junction.index}'s spines ({junction.spine_i}, {junction.spine_j})"
        )
    return TurnFrame(
        junction=np.array([junction.point.x, junction.point.y], dtype=float),
        theta_in=directed_heading(spine_in, turn.incoming.forward),
        alpha=float(turn.alpha),
        lg_in=float(turn.lg_in),
        lg_out=float(turn.lg_out),
        j_out=directed_param(spine_out, turn.outgoing.forward, t_from_a),
    )


def radius_bounds(turn: Turn, limits: Limits) -> tuple[float, float]:
    """``(r_min, r_max)`` of a turn [m]: 5.3 (with kappa_dot_max) and 5.4.

    ``r_max = lg_1 / tan(|alpha|/2)``, ``lg_1 = min(lg_in, lg_out)``: the largest circle
    whose tangent points stay on both spines.
    """
    a = abs(turn.alpha)
    r_min = r_min_turn(a, limits.kappa_max, limits.kappa_dot_max)
    r_max = min(turn.lg_in, turn.lg_out) / math.tan(0.5 * a)
    return r_min, r_max


@dataclass(frozen=True, eq=False)
class _Piece:
    """One region (or one curve) of a shape at ``r = 1`` about the origin."""

    vertices: FloatArray  # (K, 2)
    edges: IntArray  # (E, 2) vertex index pairs of straight boundary edges
    arc: Arc | None


def _scaled_arc(arc: Arc, junction: FloatArray, r: float) -> Arc:
    return Arc(
        float(junction[0]) + r * arc.cx,
        float(junction[1]) + r * arc.cy,
        r * arc.radius,
        arc.start,
        arc.sweep,
    )


@dataclass(frozen=True, eq=False)
class ScaledShape:
    """A union of regions (or one curve) drawn for ``r = 1`` with the junction at the origin.

    The shape of radius ``r`` about the junction ``J`` is ``J + r * (unit shape)``.

    Parameters
    ----------
    pieces
        The unit pieces.
    curve
        ``True`` if the shape is only the pieces' boundary arcs (the inscribing arc of step
        3, or its chord for a nearly straight turn), ``False`` for regions.
    """

    pieces: tuple[_Piece, ...]
    curve: bool

    @classmethod
    def from_regions(cls, regions: Sequence[BoundingRegion]) -> ScaledShape:
        """Shape whose unit pieces are ``regions`` (built for ``r = 1`` about the origin)."""
        pieces = []
        for reg in regions:
            a, _ = reg.edges
            k = reg.vertices.shape[0]
            if reg.arc is None and k >= 3:
                idx = np.stack([np.arange(k), (np.arange(k) + 1) % k], axis=1)
            else:
                idx = np.stack([np.arange(k - 1), np.arange(1, k)], axis=1)
            if idx.shape[0] != a.shape[0]:
                raise InvariantError(
                    f"region edges ({a.shape[0]}) do not follow its vertex chain ({k})"
                )
            pieces.append(_Piece(reg.vertices, idx.astype(np.intp), reg.arc))
        return cls(tuple(pieces), curve=False)

    @classmethod
    def inscribing_arc(cls, frame: TurnFrame) -> ScaledShape:
        """The arc of the inscribing circle from ``p1`` to ``p2`` (the chord when it is dropped).

        Taken from the unit BR1, so it is exactly the arc that closes the bounding regions.
        """
        region = br1(CubicSpiral.from_radius(1.0, frame.alpha), frame.unit_start())
        v = region.vertices
        ends = np.vstack([v[0], v[-1]])
        if region.arc is None:
            return cls((_Piece(ends, np.array([[0, 1]], dtype=np.intp), None),), curve=True)
        return cls((_Piece(ends, np.zeros((0, 2), dtype=np.intp), region.arc),), curve=True)

    @property
    def extent(self) -> float:
        """Largest distance from the origin of a point of the unit shape [m]."""
        best = 0.0
        for p in self.pieces:
            best = max(best, float(np.max(np.hypot(p.vertices[:, 0], p.vertices[:, 1]))))
            arc = p.arc
            if arc is not None:
                far = math.atan2(arc.cy, arc.cx)
                if (arc.cx or arc.cy) and bool(angle_in_sweep(far, arc.start, arc.sweep)):
                    best = max(best, math.hypot(arc.cx, arc.cy) + arc.radius)
        return best

    def regions_at(self, junction: FloatArray, r: float) -> list[BoundingRegion]:
        """The regions of radius ``r`` [m] about ``junction`` (region shapes only)."""
        if self.curve:
            raise ValueError("a curve shape has no regions")
        return [
            BoundingRegion(
                junction + r * p.vertices,
                None if p.arc is None else _scaled_arc(p.arc, junction, r),
            )
            for p in self.pieces
        ]

    def distance(self, junction: FloatArray, r: float, a: FloatArray, b: FloatArray) -> float:
        """Exact distance [m] from the shape of radius ``r`` about ``junction`` to segments.

        ``inf`` when there are no segments.
        """
        if a.shape[0] == 0:
            return math.inf
        if not self.curve:
            return min(
                float(np.min(reg.distance_to_segments(a, b)))
                for reg in self.regions_at(junction, r)
            )
        return float(np.min(self.curve_distances(junction, np.array([r]), a, b)))

    def curve_distances(
        self, junction: FloatArray, radii: FloatArray, a: FloatArray, b: FloatArray
    ) -> FloatArray:
        """Exact distance [m] from the curve of each radius in ``radii`` to segments ``a``-``b``.

        Curve shapes only; all radii in one numpy pass. Returns shape ``(K,)``.
        """
        rr = np.asarray(radii, dtype=float)
        if a.shape[0] == 0:
            return np.full(rr.shape, math.inf)
        return np.asarray(np.min(self.curve_wall_distances(junction, rr, a, b), axis=1))

    def curve_wall_distances(
        self, junction: FloatArray, radii: FloatArray, a: FloatArray, b: FloatArray
    ) -> FloatArray:
        """Exact distances [m] between the curve of each radius and each segment, ``(K, M)``."""
        if not self.curve:
            raise ValueError("curve distances need a curve shape")
        rr = np.asarray(radii, dtype=float)
        best = np.full((rr.shape[0], a.shape[0]), math.inf)
        for p in self.pieces:
            if p.arc is not None:
                arc = p.arc
                centre = junction + rr[:, None] * np.array([arc.cx, arc.cy])
                d = arc_segment_distances(
                    centre[:, None, :],
                    (rr * arc.radius)[:, None],
                    arc.start,
                    arc.sweep,
                    a[None],
                    b[None],
                )
            else:
                q0 = junction + rr[:, None] * p.vertices[0]
                q1 = junction + rr[:, None] * p.vertices[1]
                d = segment_segment_distance(q0[:, None, :], q1[:, None, :], a[None], b[None])
            best = np.minimum(best, d)
        return best

    def contact_radii(
        self, junction: FloatArray, a: FloatArray, b: FloatArray, r0: float
    ) -> FloatArray:
        """Radii ``r > 0`` where a boundary piece of the shape is at exactly ``r0`` from a wall.

        With ``P(r) = J + r v`` for a unit vertex ``v``, a wall ``a``-``b`` on the line
        ``n . x = k`` and a wall end point ``W``:

        - vertex vs wall line, ``n . P(r) - k = +-r0``: linear;
        - vertex vs wall end, ``|P(r) - W| = r0``: quadratic;
        - edge line ``m . (x - J) = r m . v_a`` vs wall end, ``m . (W - J) - r m . v_a =
          +-r0``: linear (no root for an edge whose line passes through ``J``);
        - arc (centre ``J + r c``, radius ``r rho``) vs wall line, ``e (n . C - k) - r rho =
          r0`` for the side ``e = +-1``: linear;
        - arc vs wall end, ``|W - C| = r rho +- r0``: quadratic.

        A root is kept where the contact point lies on both pieces (with a small slack:
        an extra root only splits an interval). Edge-edge and arc-edge contacts between
        the interiors of two pieces are attained at one of these pairs as well.

        Returns
        -------
        FloatArray
            Sorted radii [m] (duplicates possible).
        """
        if a.shape[0] == 0:
            return np.zeros(0)
        aa = a - junction
        bb = b - junction
        dw = bb - aa
        length = np.hypot(dw[:, 0], dw[:, 1])
        ok_wall = length > 0.0
        aa, bb, dw, length = aa[ok_wall], bb[ok_wall], dw[ok_wall], length[ok_wall]
        d = dw / length[:, None]
        n = np.stack([-d[:, 1], d[:, 0]], axis=1)
        k = np.einsum("ij,ij->i", n, aa)
        ends = np.vstack([aa, bb])
        tol = _PARAM_TOL * (1.0 + length)
        roots: list[FloatArray] = []
        with np.errstate(divide="ignore", invalid="ignore"):
            for p in self.pieces:
                v = p.vertices  # for a curve: the arc's end points
                roots.append(_vertex_line(v, n, k, d, aa, length, tol, r0))
                roots.append(_vertex_point(v, ends, r0))
                if p.edges.shape[0]:
                    roots.append(_edge_point(v[p.edges[:, 0]], v[p.edges[:, 1]], ends, r0))
                if p.arc is not None:
                    roots.append(_arc_line(p.arc, n, k, d, aa, length, tol, r0))
                    roots.append(_arc_point(p.arc, ends, r0))
        out = np.concatenate(roots) if roots else np.zeros(0)
        out = out[np.isfinite(out) & (out > 0.0)]
        return np.sort(out)


def _vertex_line(
    v: FloatArray,
    n: FloatArray,
    k: FloatArray,
    d: FloatArray,
    a: FloatArray,
    length: FloatArray,
    tol: FloatArray,
    r0: float,
) -> FloatArray:
    nv = v @ n.T  # (K, M)
    out = []
    for eps in (-1.0, 1.0):
        r = (k[None, :] + eps * r0) / nv
        foot = r[..., None] * v[:, None, :] - a[None, :, :]
        s = np.einsum("kmi,mi->km", foot, d)
        good = (nv != 0.0) & (s >= -tol[None, :]) & (s <= (length + tol)[None, :])
        out.append(r[good])
    return np.concatenate(out)


def _vertex_point(v: FloatArray, w: FloatArray, r0: float) -> FloatArray:
    vv = np.einsum("ki,ki->k", v, v)[:, None]
    vw = v @ w.T
    ww = np.einsum("mi,mi->m", w, w)[None, :]
    disc = vw * vw - vv * (ww - r0 * r0)
    good = (vv > 0.0) & (disc >= 0.0)
    sq = np.sqrt(np.where(good, disc, 0.0))
    safe = np.where(vv > 0.0, vv, 1.0)
    r1 = (vw - sq) / safe
    r2 = (vw + sq) / safe
    good = np.broadcast_to(good, r1.shape)
    return np.concatenate([r1[good], r2[good]])


def _edge_point(va: FloatArray, vb: FloatArray, w: FloatArray, r0: float) -> FloatArray:
    e = vb - va
    le = np.hypot(e[:, 0], e[:, 1])
    m = np.stack([-e[:, 1], e[:, 0]], axis=1) / le[:, None]
    mva = np.einsum("ei,ei->e", m, va)[:, None]  # (E, 1)
    mw = m @ w.T  # (E, P)
    out = []
    for eps in (-1.0, 1.0):
        r = (mw - eps * r0) / mva
        # Projection of W onto the edge of radius r, as a fraction of the edge.
        rel = w[None, :, :] - r[..., None] * va[:, None, :]
        lam = np.einsum("epi,ei->ep", rel, e) / (r * (le * le)[:, None])
        good = (np.abs(mva) > 1e-12) & (lam >= -_PARAM_TOL) & (lam <= 1.0 + _PARAM_TOL)
        out.append(r[good])
    return np.concatenate(out)


def _arc_line(
    arc: Arc,
    n: FloatArray,
    k: FloatArray,
    d: FloatArray,
    a: FloatArray,
    length: FloatArray,
    tol: FloatArray,
    r0: float,
) -> FloatArray:
    c = np.array([arc.cx, arc.cy])
    nc = n @ c
    out = []
    for eps in (-1.0, 1.0):
        r = (r0 + eps * k) / (eps * nc - arc.radius)
        # Contact point C - e r rho n: on the arc and over the wall.
        x = r[:, None] * (c[None, :] - eps * arc.radius * n)
        s = np.einsum("mi,mi->m", x - a, d)
        phi = np.arctan2(-eps * n[:, 1], -eps * n[:, 0])
        good = angle_in_sweep(phi, arc.start, arc.sweep) & (s >= -tol) & (s <= length + tol)
        out.append(r[good])
    return np.concatenate(out)


def _arc_point(arc: Arc, w: FloatArray, r0: float) -> FloatArray:
    c = np.array([arc.cx, arc.cy])
    rho = arc.radius
    qa = float(c @ c) - rho * rho
    wc = w @ c
    ww = np.einsum("mi,mi->m", w, w)
    out = []
    for eps in (-1.0, 1.0):
        qb = -2.0 * (wc + eps * rho * r0)
        qc = ww - r0 * r0
        if abs(qa) < 1e-15:
            cand = [-qc / qb]
        else:
            disc = qb * qb - 4.0 * qa * qc
            sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
            cand = [(-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa)]
        for r in cand:
            rel = w - r[:, None] * c[None, :]
            phi = np.arctan2(rel[:, 1], rel[:, 0])
            good = (
                np.isfinite(r)
                & (r * rho + eps * r0 >= 0.0)
                & angle_in_sweep(phi, arc.start, arc.sweep)
            )
            out.append(r[good])
    return np.concatenate(out)


def _in_sweep(phi: FloatArray, start: ArrayLike, sweep: ArrayLike) -> NDArray[np.bool_]:
    """:func:`planner.geometry.angle_in_sweep` with array spans (``|sweep| < 2 pi``)."""
    sw = np.asarray(sweep, dtype=float)
    rel = np.mod((phi - np.asarray(start, dtype=float)) * np.where(sw < 0.0, -1.0, 1.0), _TWO_PI)
    return np.asarray(rel <= np.abs(sw) + 1e-12)


def arc_segment_distances(
    centre: FloatArray,
    radius: FloatArray,
    start: ArrayLike,
    sweep: ArrayLike,
    a: FloatArray,
    b: FloatArray,
) -> FloatArray:
    """Exact distance between arcs and segments [m], broadcast over arcs and segments.

    Arc ``i`` has centre ``centre[i]`` ``(..., 2)``, radius ``radius[i]``, start polar angle
    ``start[i]`` and signed sweep ``sweep[i]`` [rad], ``|sweep| < 2 pi``. As
    :func:`planner.geometry.arc_segment_distance`: the minimum is at an end point of either
    curve, at the foot of the perpendicular from the centre onto the segment, or zero where
    the curves cross.
    """
    st = np.asarray(start, dtype=float)
    sw = np.asarray(sweep, dtype=float)
    r_ = np.asarray(radius, dtype=float)
    e0 = centre + r_[..., None] * np.stack([np.cos(st), np.sin(st)], axis=-1)
    e1 = centre + r_[..., None] * np.stack([np.cos(st + sw), np.sin(st + sw)], axis=-1)
    best = np.minimum(point_segment_distance(e0, a, b), point_segment_distance(e1, a, b))

    def to_arc(p: FloatArray) -> FloatArray:
        rel = p - centre
        rho = np.hypot(rel[..., 0], rel[..., 1])
        on = _in_sweep(np.arctan2(rel[..., 1], rel[..., 0]), st, sw) & (rho > 0.0)
        d0 = p - e0
        d1 = p - e1
        ends = np.minimum(np.hypot(d0[..., 0], d0[..., 1]), np.hypot(d1[..., 0], d1[..., 1]))
        return np.asarray(np.where(on, np.abs(rho - r_), ends))

    ab = b - a
    denom = np.einsum("...i,...i->...", ab, ab)
    safe = np.where(denom > 0.0, denom, 1.0)
    t_foot = np.clip(np.einsum("...i,...i->...", centre - a, ab) / safe, 0.0, 1.0)
    foot = a + t_foot[..., None] * ab
    best = np.minimum(best, np.minimum(np.minimum(to_arc(a), to_arc(b)), to_arc(foot)))
    # Crossings of the segment with the circle, where they lie on the arc.
    fa = a - centre
    qb = 2.0 * np.einsum("...i,...i->...", fa, ab)
    qc = np.einsum("...i,...i->...", fa, fa) - r_ * r_
    disc = qb * qb - 4.0 * denom * qc
    ok = (disc >= 0.0) & (denom > 0.0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    for sign in (-1.0, 1.0):
        t = (-qb + sign * root) / (2.0 * safe)
        x = a + t[..., None] * ab - centre
        hit = ok & (t >= 0.0) & (t <= 1.0) & _in_sweep(np.arctan2(x[..., 1], x[..., 0]), st, sw)
        best = np.where(hit, 0.0, best)
    return np.asarray(best)


def br1_shape(frame: TurnFrame) -> ScaledShape:
    """BR1 of the turn's spiral for ``r = 1`` about the origin (``|alpha| < 180 deg``)."""
    return ScaledShape.from_regions(
        [br1(CubicSpiral.from_radius(1.0, frame.alpha), frame.unit_start())]
    )


def br2_shape(frame: TurnFrame) -> ScaledShape:
    """BR2 of the turn's spiral for ``r = 1`` about the origin."""
    return ScaledShape.from_regions(
        [br2(CubicSpiral.from_radius(1.0, frame.alpha), frame.unit_start())]
    )


def subspiral_shape(frame: TurnFrame, n: int) -> ScaledShape:
    """Union of the BR2s of ``n`` equal sub-spirals on the unit inscribing circle."""
    seq = subspiral_sequence_equal(1.0, frame.alpha, n)
    return ScaledShape.from_regions(sequence_region(seq, frame.unit_start()))


__all__ = [
    "ScaledShape",
    "TurnFrame",
    "br1_shape",
    "br2_shape",
    "radius_bounds",
    "subspiral_shape",
    "turn_frame",
]
