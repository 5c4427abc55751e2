"""Planar geometry shared by the planner: poses and exact distances.

All functions broadcast over leading array dimensions: points are ``(..., 2)`` arrays and
results have the broadcast shape of the inputs without the last axis. Lengths in [m],
angles in [rad], counter-clockwise positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """Wrap an angle [rad] to the interval (-pi, pi]."""
    a = math.fmod(angle + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


def wrap_angles(angle: ArrayLike) -> FloatArray:
    """Vectorised :func:`wrap_angle`."""
    a = np.asarray(angle, dtype=float)
    return np.asarray(math.pi - np.mod(math.pi - a, TWO_PI))


@dataclass(frozen=True, slots=True)
class Point:
    """A point in the plane [m]."""

    x: float
    y: float

    def as_array(self) -> FloatArray:
        """The point as a ``(2,)`` array [m]."""
        return np.array([self.x, self.y], dtype=float)


@dataclass(frozen=True, slots=True)
class Pose:
    """A configuration (x [m], y [m], theta [rad]) of the robot's reference point.

    theta is the robot's heading, measured counter-clockwise from the x axis.
    """

    x: float
    y: float
    theta: float

    @property
    def point(self) -> Point:
        """Position of the pose."""
        return Point(self.x, self.y)

    def as_array(self) -> FloatArray:
        """``[x, y, theta]`` as an array."""
        return np.array([self.x, self.y, self.theta], dtype=float)

    def heading(self) -> FloatArray:
        """Unit vector of the heading."""
        return np.array([math.cos(self.theta), math.sin(self.theta)])

    def compose(self, local: Pose) -> Pose:
        """The pose ``local`` given in this pose's frame, expressed in the world frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose(
            self.x + c * local.x - s * local.y,
            self.y + s * local.x + c * local.y,
            self.theta + local.theta,
        )

    def relative(self, other: Pose) -> Pose:
        """``other`` expressed in this pose's frame (inverse of :meth:`compose`)."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        dx, dy = other.x - self.x, other.y - self.y
        return Pose(c * dx + s * dy, -s * dx + c * dy, wrap_angle(other.theta - self.theta))

    def flipped(self) -> Pose:
        """The same position with the heading turned by pi (used to drive backwards)."""
        return Pose(self.x, self.y, wrap_angle(self.theta + math.pi))

    def distance_to(self, other: Pose) -> float:
        """Euclidean distance between the two positions [m]."""
        return math.hypot(other.x - self.x, other.y - self.y)

    def to_json(self) -> list[float]:
        """``[x, y, theta]`` as JSON numbers ([m], [m], [rad]): every file writes poses so."""
        return [float(self.x), float(self.y), float(self.theta)]

    @classmethod
    def from_json(cls, obj: object) -> Pose:
        """The pose of ``[x, y, theta]`` ([m], [m], [rad]), as :meth:`to_json` writes it.

        Raises
        ------
        PoseFormatError
            When ``obj`` is not a list of three finite numbers; ``index`` names the bad
            element (None when the list itself is wrong).
        """
        if not isinstance(obj, (list, tuple)) or len(obj) != 3:
            raise PoseFormatError(None, f"expected [x, y, theta], got {obj!r}")
        for i, v in enumerate(obj):
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise PoseFormatError(i, f"expected a finite number, got {v!r}")
        return cls(float(obj[0]), float(obj[1]), float(obj[2]))


class PoseFormatError(ValueError):
    """A pose in a file is not ``[x, y, theta]`` of finite numbers.

    Attributes
    ----------
    index
        The bad element (0, 1 or 2), or None when the value is not a list of three.
    reason
        What is wrong with it.
    """

    def __init__(self, index: int | None, reason: str) -> None:
        super().__init__(reason if index is None else f"[{index}]: {reason}")
        self.index = index
        self.reason = reason


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.asarray(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])


def point_segment_distance(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Distance from points ``p`` to segments ``a``-``b`` [m] (broadcast)."""
    p_ = np.asarray(p, dtype=float)
    a_ = np.asarray(a, dtype=float)
    b_ = np.asarray(b, dtype=float)
    ab = b_ - a_
    ap = p_ - a_
    denom = np.einsum("...i,...i->...", ab, ab)
    t = np.where(
        denom > 0.0, np.einsum("...i,...i->...", ap, ab) / np.where(denom > 0, denom, 1.0), 0.0
    )
    t = np.clip(t, 0.0, 1.0)
    closest = a_ + t[..., None] * ab
    return np.asarray(np.linalg.norm(p_ - closest, axis=-1))


def segments_intersect(
    p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike, eps: float = 0.0
) -> NDArray[np.bool_]:
    """Whether segments ``p0``-``p1`` and ``q0``-``q1`` meet (touching counts)."""
    a = np.asarray(p0, dtype=float)
    b = np.asarray(p1, dtype=float)
    c = np.asarray(q0, dtype=float)
    d = np.asarray(q1, dtype=float)
    d1 = _cross(b - a, c - a)
    d2 = _cross(b - a, d - a)
    d3 = _cross(d - c, a - c)
    d4 = _cross(d - c, b - c)
    proper = (((d1 > eps) & (d2 < -eps)) | ((d1 < -eps) & (d2 > eps))) & (
        ((d3 > eps) & (d4 < -eps)) | ((d3 < -eps) & (d4 > eps))
    )
    # Collinear or touching cases are caught by the endpoint distances.
    tol = max(eps, 1e-12)
    touching = (
        (point_segment_distance(c, a, b) <= tol)
        | (point_segment_distance(d, a, b) <= tol)
        | (point_segment_distance(a, c, d) <= tol)
        | (point_segment_distance(b, c, d) <= tol)
    )
    return np.asarray(proper | touching)


def segment_segment_distance(
    p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike
) -> FloatArray:
    """Minimum distance between segments ``p0``-``p1`` and ``q0``-``q1`` [m] (broadcast)."""
    dist = np.minimum(
        np.minimum(point_segment_distance(p0, q0, q1), point_segment_distance(p1, q0, q1)),
        np.minimum(point_segment_distance(q0, p0, p1), point_segment_distance(q1, p0, p1)),
    )
    return np.asarray(np.where(segments_intersect(p0, p1, q0, q1), 0.0, dist))


def angle_in_sweep(phi: ArrayLike, start: float, sweep: float) -> NDArray[np.bool_]:
    """Whether polar angles ``phi`` lie on the arc from ``start`` sweeping ``sweep`` [rad].

    ``sweep`` is signed (positive counter-clockwise); ``|sweep| >= 2 pi`` is the full circle.
    """
    if abs(sweep) >= TWO_PI:
        return np.ones(np.shape(phi), dtype=bool)
    rel = np.mod((np.asarray(phi, dtype=float) - start) * math.copysign(1.0, sweep), TWO_PI)
    return np.asarray(rel <= abs(sweep) + 1e-12)


@dataclass(frozen=True, slots=True)
class Arc:
    """A circular arc: centre [m], radius [m], start polar angle [rad], signed sweep [rad]."""

    cx: float
    cy: float
    radius: float
    start: float
    sweep: float

    def point_at(self, phi: ArrayLike) -> FloatArray:
        """Points of the circle at polar angles ``phi``."""
        ph = np.asarray(phi, dtype=float)
        return np.stack(
            [self.cx + self.radius * np.cos(ph), self.cy + self.radius * np.sin(ph)], -1
        )

    def endpoints(self) -> tuple[FloatArray, FloatArray]:
        """First and last point of the arc."""
        return self.point_at(self.start), self.point_at(self.start + self.sweep)


def point_arc_distance(p: ArrayLike, arc: Arc) -> FloatArray:
    """Distance from points ``p`` to ``arc`` [m]."""
    p_ = np.asarray(p, dtype=float)
    dx = p_[..., 0] - arc.cx
    dy = p_[..., 1] - arc.cy
    rho = np.hypot(dx, dy)
    on_span = angle_in_sweep(np.arctan2(dy, dx), arc.start, arc.sweep) & (rho > 0.0)
    e0, e1 = arc.endpoints()
    to_ends = np.minimum(np.linalg.norm(p_ - e0, axis=-1), np.linalg.norm(p_ - e1, axis=-1))
    return np.asarray(np.where(on_span, np.abs(rho - arc.radius), to_ends))


def arc_segment_distance(arc: Arc, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Exact minimum distance between ``arc`` and segments ``a``-``b`` [m], broadcast.

    The minimum is attained at an end point of one of the curves, at a crossing
    (distance 0), or where the common normal passes through the arc's centre, i.e. at
    the foot of the perpendicular from the centre onto the segment.
    """
    a_ = np.asarray(a, dtype=float)
    b_ = np.asarray(b, dtype=float)
    e0, e1 = arc.endpoints()
    best = np.minimum(point_segment_distance(e0, a_, b_), point_segment_distance(e1, a_, b_))
    best = np.minimum(best, np.minimum(point_arc_distance(a_, arc), point_arc_distance(b_, arc)))
    c = np.array([arc.cx, arc.cy])
    ab = b_ - a_
    denom = np.einsum("...i,...i->...", ab, ab)
    safe = np.where(denom > 0.0, denom, 1.0)
    t_foot = np.clip(np.einsum("...i,...i->...", c - a_, ab) / safe, 0.0, 1.0)
    foot = a_ + t_foot[..., None] * ab
    best = np.minimum(best, point_arc_distance(foot, arc))
    # Crossings of the segment's line with the circle, kept where they lie on both curves.
    fa = a_ - c
    qa = denom
    qb = 2.0 * np.einsum("...i,...i->...", fa, ab)
    qc = np.einsum("...i,...i->...", fa, fa) - arc.radius**2
    disc = qb * qb - 4.0 * qa * qc
    ok = (disc >= 0.0) & (qa > 0.0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    for sign in (-1.0, 1.0):
        t = (-qb + sign * root) / (2.0 * safe)
        pt = a_ + t[..., None] * ab
        phi = np.arctan2(pt[..., 1] - arc.cy, pt[..., 0] - arc.cx)
        hit = ok & (t >= 0.0) & (t <= 1.0) & angle_in_sweep(phi, arc.start, arc.sweep)
        best = np.where(hit, 0.0, best)
    return np.asarray(best)
