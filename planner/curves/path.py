"""The path model: line, arc, cubic-spiral and half-spiral segments in pieces and paths.

A :class:`Path` is a sequence of :class:`Piece` objects (thesis I.B, reading notes "Paths").
Inside a piece the robot moves without stopping in one direction (``+1`` forward, ``-1``
backward); between two pieces it stops (:meth:`Path.stops`): a change of direction is a
cusp, and a stop between two pieces driven the same way is a stop that is not a cusp
(the robot halts at a curvature jump it cannot take moving, footnote 1 of I.B).

Conventions (a contract the validator, the plan JSON and the trajectory generator rely on)
------------------------------------------------------------------------------------------
- ``s`` is the distance travelled [m]: it grows monotonically along a segment, a piece and
  a path whichever way the robot drives.
- ``theta`` is the robot's heading [rad] (where its front points), not the direction of
  motion. Headings returned by this module are wrapped to (-pi, pi].
- ``kappa`` is the robot's curvature [1/m], defined by ``d(theta)/ds = direction * kappa``;
  equivalently ``kappa = omega / v`` with the signed speed ``v``, which is what a
  differential-drive controller needs. ``kappa_dot = d(kappa)/ds`` [1/m^2].
- The position moves along ``direction * (cos theta, sin theta)``.

Hence a backward segment (``direction = -1``) from pose ``(x, y, theta)`` with curvature
``kappa`` traces the same points as a *forward* segment from the flipped pose
``(x, y, theta + pi)`` with curvature ``-kappa``: backing up with the wheels turned left
swings the robot's rear to the right of the travel direction. A segment stores the
robot's start pose and its curvature in the robot's convention; the direction is a
property of the piece and is passed to every method that needs it.

Segments do not check their numbers when built, so that a broken path produced by a bug
still reaches :func:`planner.curves.validate`, which reports it (``BAD_SEGMENT``);
:meth:`Line.issues` and friends say what is wrong.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.curves.spiral import CubicSpiral
from planner.geometry import Arc, FloatArray, Pose, PoseFormatError, wrap_angle, wrap_angles

#: Relative tolerance between a spiral document's ``length`` and the length implied by its
#: ``d`` and ``alpha``; the field is redundant and only checked for consistency.
SPIRAL_LENGTH_RTOL = 1e-9

#: Default largest distance between consecutive samples [m] (the plan JSON contract).
DEFAULT_MAX_STEP = 0.01


class SegmentFormatError(ValueError):
    """A segment (or piece) document is malformed.

    Parameters
    ----------
    field
        Dotted name of the offending field relative to the segment (``"start"``,
        ``"kappa"``, ...), so that callers can prefix where the segment sits.
    reason
        What is wrong.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


def _as_s(s: ArrayLike) -> FloatArray:
    return np.atleast_1d(np.asarray(s, dtype=float)).ravel()


def _place(start: Pose, direction: int, local: FloatArray) -> FloatArray:
    """Turn forward local poses ``(x, y, theta)`` into the robot's world poses.

    ``local`` is the forward geometry from the origin with heading 0 and the segment's
    curvature. Driving backward mirrors it (curvature negated) and runs it from the
    flipped heading, which is ``-R(theta0) @ (x, -y)``.
    """
    d = float(direction)
    c, sn = math.cos(start.theta), math.sin(start.theta)
    lx = local[:, 0]
    ly = d * local[:, 1]
    out = np.empty((local.shape[0], 3))
    out[:, 0] = start.x + d * (c * lx - sn * ly)
    out[:, 1] = start.y + d * (sn * lx + c * ly)
    out[:, 2] = wrap_angles(start.theta + d * local[:, 2])
    return out


def _place_end(start: Pose, direction: int, lx: float, ly: float, lth: float) -> Pose:
    """:func:`_place` of one local pose, in plain floats (the end of a segment)."""
    d = float(direction)
    c, sn = math.cos(start.theta), math.sin(start.theta)
    ly = d * ly
    theta = math.pi - (math.pi - (start.theta + d * lth)) % (2.0 * math.pi)
    return Pose(start.x + d * (c * lx - sn * ly), start.y + d * (sn * lx + c * ly),
                wrap_angle(theta))


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _pose_issues(pose: object) -> list[str]:
    if not isinstance(pose, Pose):
        return [f"start is not a Pose: {pose!r}"]
    if not all(_finite(v) for v in (pose.x, pose.y, pose.theta)):
        return [f"start has a non-finite value: {pose!r}"]
    return []


def _pose_from_json(obj: object, field: str) -> Pose:
    try:
        return Pose.from_json(obj)
    except PoseFormatError as exc:
        where = field if exc.index is None else f"{field}[{exc.index}]"
        raise SegmentFormatError(where, exc.reason) from None


def _number_from_json(obj: Mapping[str, Any], key: str) -> float:
    if key not in obj:
        raise SegmentFormatError(key, "missing")
    v = obj[key]
    if not _finite(v):
        raise SegmentFormatError(key, f"expected a finite number, got {v!r}")
    return float(v)


def _check_keys(obj: Mapping[str, Any], allowed: set[str]) -> None:
    extra = sorted(set(obj) - allowed)
    if extra:
        raise SegmentFormatError(extra[0], f"unknown key (allowed: {sorted(allowed)})")


@dataclass(frozen=True, slots=True)
class Line:
    """A straight segment: robot start pose and length [m]."""

    start: Pose
    length: float

    type_name: ClassVar[str] = "line"

    def local_poses(self, s: ArrayLike) -> FloatArray:
        """Forward poses from the origin with heading 0, ``(M, 3)``."""
        s_ = _as_s(s)
        return np.stack([s_, np.zeros_like(s_), np.zeros_like(s_)], axis=-1)

    def poses(self, s: ArrayLike, direction: int = 1) -> FloatArray:
        """Robot poses ``(M, 3)`` of ``(x [m], y [m], theta [rad])`` at distances ``s`` [m]."""
        return _place(self.start, direction, self.local_poses(s))

    def kappa(self, s: ArrayLike) -> FloatArray:
        """Curvature [1/m] at ``s`` (zero)."""
        return np.zeros_like(_as_s(s))

    def kappa_dot(self, s: ArrayLike) -> FloatArray:
        """Curvature rate d(kappa)/ds [1/m^2] at ``s`` (zero)."""
        return np.zeros_like(_as_s(s))

    @property
    def max_abs_kappa(self) -> float:
        """Largest |kappa| on the segment [1/m]."""
        return 0.0

    @property
    def max_abs_kappa_dot(self) -> float:
        """Largest |d(kappa)/ds| on the segment [1/m^2]."""
        return 0.0

    def end(self, direction: int = 1) -> Pose:
        """Robot pose after the whole segment driven in ``direction``."""
        return _place_end(self.start, direction, self.length, 0.0, 0.0)

    def endpoints(self, direction: int = 1) -> tuple[FloatArray, FloatArray]:
        """First and last point ``(2,)`` [m] (for exact clearance)."""
        return self.start.point.as_array(), self.end(direction).point.as_array()

    def issues(self) -> list[str]:
        """What makes the segment unusable (empty when it is well formed)."""
        out = _pose_issues(self.start)
        if not _finite(self.length) or self.length <= 0.0:
            out.append(f"length must be a positive finite number, got {self.length!r}")
        return out

    def to_json(self) -> dict[str, Any]:
        """``{"type": "line", "start": [x, y, theta], "length": l}``."""
        return {"type": "line", "start": self.start.to_json(), "length": float(self.length)}

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> Line:
        """Inverse of :meth:`to_json`; raises :class:`SegmentFormatError`."""
        _check_keys(obj, {"type", "start", "length"})
        return cls(_pose_from_json(obj.get("start"), "start"), _number_from_json(obj, "length"))


@dataclass(frozen=True, slots=True, init=False)
class ArcSegment:
    """A circular arc: robot start pose, length [m] and signed curvature kappa [1/m] != 0.

    Built as ``ArcSegment(start, length, kappa)``; the curvature is stored as
    ``curvature`` because ``kappa(s)`` is the vectorised method every segment has.
    """

    start: Pose
    length: float
    curvature: float

    type_name: ClassVar[str] = "arc"

    def __init__(
        self,
        start: Pose,
        length: float,
        kappa: float | None = None,
        *,
        curvature: float | None = None,
    ) -> None:
        # ``curvature=`` is accepted too so that dataclasses.replace works.
        if (kappa is None) == (curvature is None):
            raise TypeError("ArcSegment needs exactly one of kappa and curvature")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "curvature", kappa if kappa is not None else curvature)

    def local_poses(self, s: ArrayLike) -> FloatArray:
        """Forward poses from the origin with heading 0, ``(M, 3)``."""
        s_ = _as_s(s)
        k = self.curvature
        phi = k * s_
        return np.stack([np.sin(phi) / k, (1.0 - np.cos(phi)) / k, phi], axis=-1)

    def poses(self, s: ArrayLike, direction: int = 1) -> FloatArray:
        """Robot poses ``(M, 3)`` of ``(x [m], y [m], theta [rad])`` at distances ``s`` [m]."""
        return _place(self.start, direction, self.local_poses(s))

    def kappa(self, s: ArrayLike) -> FloatArray:
        """Curvature [1/m] at ``s`` (constant)."""
        return np.full_like(_as_s(s), self.curvature)

    def kappa_dot(self, s: ArrayLike) -> FloatArray:
        """Curvature rate d(kappa)/ds [1/m^2] at ``s`` (zero)."""
        return np.zeros_like(_as_s(s))

    @property
    def max_abs_kappa(self) -> float:
        """Largest |kappa| on the segment [1/m]."""
        return abs(self.curvature)

    @property
    def max_abs_kappa_dot(self) -> float:
        """Largest |d(kappa)/ds| on the segment [1/m^2]."""
        return 0.0

    def end(self, direction: int = 1) -> Pose:
        """Robot pose after the whole segment driven in ``direction``."""
        k = self.curvature
        phi = k * self.length
        return _place_end(self.start, direction, math.sin(phi) / k, (1.0 - math.cos(phi)) / k,
                          phi)

    def arc(self, direction: int = 1) -> Arc:
        """The geometric circular arc traced (centre, radius, polar start, signed sweep).

        The geometric curvature is ``direction * kappa`` (see the module docstring), the
        centre lies on that side of the travel direction, and the polar angle of the point
        advances with the heading.
        """
        d = float(direction)
        k = self.curvature
        th = self.start.theta
        cx = self.start.x - math.sin(th) / k
        cy = self.start.y + math.cos(th) / k
        start = math.atan2(self.start.y - cy, self.start.x - cx)
        return Arc(cx, cy, 1.0 / abs(k), start, d * k * self.length)

    def issues(self) -> list[str]:
        """What makes the segment unusable (empty when it is well formed)."""
        out = _pose_issues(self.start)
        if not _finite(self.length) or self.length <= 0.0:
            out.append(f"length must be a positive finite number, got {self.length!r}")
        if not _finite(self.curvature) or self.curvature == 0.0:
            out.append(f"arc kappa must be finite and non-zero, got {self.curvature!r}")
        return out

    def to_json(self) -> dict[str, Any]:
        """``{"type": "arc", "start": [x, y, theta], "length": l, "kappa": k}``."""
        return {
            "type": "arc",
            "start": self.start.to_json(),
            "length": float(self.length),
            "kappa": float(self.curvature),
        }

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> ArcSegment:
        """Inverse of :meth:`to_json`; raises :class:`SegmentFormatError`."""
        _check_keys(obj, {"type", "start", "length", "kappa"})
        return cls(
            _pose_from_json(obj.get("start"), "start"),
            _number_from_json(obj, "length"),
            _number_from_json(obj, "kappa"),
        )


@dataclass(frozen=True, slots=True)
class SpiralSegment:
    """A cubic spiral (Kanayama) from a robot start pose.

    The spiral's signed deflection ``alpha`` [rad] is in the robot's curvature convention:
    the heading changes by ``direction * alpha`` over the segment.
    """

    start: Pose
    spiral: CubicSpiral

    type_name: ClassVar[str] = "spiral"

    @property
    def length(self) -> float:
        """Arc length of the spiral [m]."""
        return float(self.spiral.length)

    def local_poses(self, s: ArrayLike) -> FloatArray:
        """Forward poses from the origin with heading 0, ``(M, 3)``."""
        return np.asarray(self.spiral.local_poses(_as_s(s)), dtype=float).reshape(-1, 3)

    def poses(self, s: ArrayLike, direction: int = 1) -> FloatArray:
        """Robot poses ``(M, 3)`` of ``(x [m], y [m], theta [rad])`` at distances ``s`` [m]."""
        return _place(self.start, direction, self.local_poses(s))

    def kappa(self, s: ArrayLike) -> FloatArray:
        """Curvature [1/m] at ``s``."""
        return np.asarray(self.spiral.kappa(_as_s(s)), dtype=float).ravel()

    def kappa_dot(self, s: ArrayLike) -> FloatArray:
        """Curvature rate d(kappa)/ds [1/m^2] at ``s``."""
        return np.asarray(self.spiral.kappa_dot(_as_s(s)), dtype=float).ravel()

    @property
    def max_abs_kappa(self) -> float:
        """Largest |kappa| on the segment, at its middle [1/m]."""
        return abs(float(self.spiral.kappa_peak))

    @property
    def max_abs_kappa_dot(self) -> float:
        """Largest |d(kappa)/ds| on the segment, at its ends [1/m^2]."""
        return abs(float(self.spiral.kappa_dot_peak))

    def end(self, direction: int = 1) -> Pose:
        """Robot pose after the whole segment driven in ``direction``."""
        e = self.spiral.end_local()
        return _place_end(self.start, direction, e.x, e.y, e.theta)

    def issues(self) -> list[str]:
        """What makes the segment unusable (empty when it is well formed)."""
        out = _pose_issues(self.start)
        if not isinstance(self.spiral, CubicSpiral):
            return [*out, f"spiral is not a CubicSpiral: {self.spiral!r}"]
        if not _finite(self.spiral.d) or self.spiral.d <= 0.0:
            out.append(f"spiral size d must be a positive finite number, got {self.spiral.d!r}")
        if not _finite(self.spiral.alpha):
            out.append(f"spiral alpha must be finite, got {self.spiral.alpha!r}")
        return out

    def to_json(self) -> dict[str, Any]:
        """``{"type": "spiral", "start": [x, y, theta], "d": d, "alpha": a, "length": l}``."""
        return {
            "type": "spiral",
            "start": self.start.to_json(),
            "d": float(self.spiral.d),
            "alpha": float(self.spiral.alpha),
            "length": self.length,
        }

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> SpiralSegment:
        """Inverse of :meth:`to_json`; ``length`` must agree with ``d`` and ``alpha``."""
        _check_keys(obj, {"type", "start", "d", "alpha", "length"})
        start = _pose_from_json(obj.get("start"), "start")
        d = _number_from_json(obj, "d")
        alpha = _number_from_json(obj, "alpha")
        length = _number_from_json(obj, "length")
        if d <= 0.0:
            raise SegmentFormatError("d", f"must be positive, got {d!r}")
        try:
            spiral = CubicSpiral.from_size(d, alpha)
        except ValueError as exc:
            raise SegmentFormatError("alpha", f"no cubic spiral with d={d!r}: {exc}") from exc
        if abs(spiral.length - length) > SPIRAL_LENGTH_RTOL * max(1.0, abs(length)):
            raise SegmentFormatError(
                "length",
                f"{length!r} does not match d={d!r}, alpha={alpha!r} (length {spiral.length!r})",
            )
        return cls(start, spiral)


def _half_ends(spiral: CubicSpiral) -> tuple[Pose, Pose]:
    """The middle of ``spiral`` in its start frame, and its end in the middle's frame
    (:meth:`CubicSpiral.middle_local`)."""
    mid = spiral.middle_local()
    return mid, Pose(0.5 * spiral.d, math.copysign(spiral.height, spiral.alpha), mid.theta)


@dataclass(frozen=True, slots=True)
class HalfSpiralSegment:
    """One half of a symmetric cubic spiral, from a robot start pose.

    ``first`` is the half from the spiral's start to its middle (curvature 0 up to the
    peak ``3 alpha / (2 l)``); otherwise the half from the middle to its end (peak down to
    0). The curvature rate is 0 at the peak end, so a half joins a circular arc of the
    peak curvature and a line (or a spiral's end) with continuous curvature: the join of
    a maneuvering arc with the smooth piece. Its length is half the spiral's [m]; the
    signed deflection ``alpha`` is the whole spiral's, in the robot's curvature
    convention (the heading changes by ``direction * alpha / 2`` over the segment).
    """

    start: Pose
    spiral: CubicSpiral
    first: bool

    type_name: ClassVar[str] = "half_spiral"

    @property
    def length(self) -> float:
        """Arc length of the half [m]."""
        return 0.5 * float(self.spiral.length)

    def _offset(self) -> float:
        return 0.0 if self.first else self.length

    def local_poses(self, s: ArrayLike) -> FloatArray:
        """Forward poses from the origin with heading 0, ``(M, 3)``."""
        s_ = _as_s(s)
        full = np.asarray(self.spiral.local_poses(s_ + self._offset()), dtype=float)
        full = full.reshape(-1, 3)
        if self.first:
            return full
        mid, _ = _half_ends(self.spiral)
        c, sn = math.cos(mid.theta), math.sin(mid.theta)
        dx = full[:, 0] - mid.x
        dy = full[:, 1] - mid.y
        return np.stack([c * dx + sn * dy, -sn * dx + c * dy, full[:, 2] - mid.theta],
                        axis=-1)

    def poses(self, s: ArrayLike, direction: int = 1) -> FloatArray:
        """Robot poses ``(M, 3)`` of ``(x [m], y [m], theta [rad])`` at distances ``s`` [m]."""
        return _place(self.start, direction, self.local_poses(s))

    def kappa(self, s: ArrayLike) -> FloatArray:
        """Curvature [1/m] at ``s``."""
        return np.asarray(self.spiral.kappa(_as_s(s) + self._offset()), dtype=float).ravel()

    def kappa_dot(self, s: ArrayLike) -> FloatArray:
        """Curvature rate d(kappa)/ds [1/m^2] at ``s``."""
        return np.asarray(self.spiral.kappa_dot(_as_s(s) + self._offset()),
                          dtype=float).ravel()

    @property
    def max_abs_kappa(self) -> float:
        """Largest |kappa| on the half, at its peak end [1/m]."""
        return abs(float(self.spiral.kappa_peak))

    @property
    def max_abs_kappa_dot(self) -> float:
        """Largest |d(kappa)/ds| on the half, at its zero-curvature end [1/m^2]."""
        return abs(float(self.spiral.kappa_dot_peak))

    @property
    def peak_at(self) -> float:
        """Where the curvature peaks, from the half's start [m]."""
        return self.length if self.first else 0.0

    def end(self, direction: int = 1) -> Pose:
        """Robot pose after the whole half driven in ``direction``."""
        mid, rest = _half_ends(self.spiral)
        e = mid if self.first else rest
        return _place_end(self.start, direction, e.x, e.y, e.theta)

    def issues(self) -> list[str]:
        """What makes the segment unusable (empty when it is well formed)."""
        out = _pose_issues(self.start)
        if not isinstance(self.spiral, CubicSpiral):
            return [*out, f"spiral is not a CubicSpiral: {self.spiral!r}"]
        if not _finite(self.spiral.d) or self.spiral.d <= 0.0:
            out.append(f"spiral size d must be a positive finite number, got {self.spiral.d!r}")
        if not _finite(self.spiral.alpha) or self.spiral.alpha == 0.0:
            out.append(f"half-spiral alpha must be finite and non-zero, got "
                       f"{self.spiral.alpha!r}")
        if not isinstance(self.first, bool):
            out.append(f"first must be true or false, got {self.first!r}")
        return out

    def to_json(self) -> dict[str, Any]:
        """``{"type": "half_spiral", "start": [x, y, theta], "d": d, "alpha": a, "half":
        "first" | "second", "length": l / 2}`` (``d``, ``alpha``: the whole spiral's)."""
        return {
            "type": "half_spiral",
            "start": self.start.to_json(),
            "d": float(self.spiral.d),
            "alpha": float(self.spiral.alpha),
            "half": "first" if self.first else "second",
            "length": self.length,
        }

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> HalfSpiralSegment:
        """Inverse of :meth:`to_json`; ``length`` must be half the spiral's."""
        _check_keys(obj, {"type", "start", "d", "alpha", "half", "length"})
        start = _pose_from_json(obj.get("start"), "start")
        d = _number_from_json(obj, "d")
        alpha = _number_from_json(obj, "alpha")
        length = _number_from_json(obj, "length")
        half = obj.get("half")
        if half not in ("first", "second"):
            raise SegmentFormatError("half", f"expected 'first' or 'second', got {half!r}")
        if d <= 0.0:
            raise SegmentFormatError("d", f"must be positive, got {d!r}")
        if alpha == 0.0:
            raise SegmentFormatError("alpha", "a half-spiral needs a non-zero deflection")
        try:
            spiral = CubicSpiral.from_size(d, alpha)
        except ValueError as exc:
            raise SegmentFormatError("alpha", f"no cubic spiral with d={d!r}: {exc}") from exc
        seg = cls(start, spiral, half == "first")
        if abs(seg.length - length) > SPIRAL_LENGTH_RTOL * max(1.0, abs(length)):
            raise SegmentFormatError(
                "length",
                f"{length!r} is not half the length of the spiral d={d!r}, alpha={alpha!r} "
                f"({seg.length!r})",
            )
        return seg


Segment = Line | ArcSegment | SpiralSegment | HalfSpiralSegment
"""Any path segment."""

_SEGMENT_TYPES: dict[str, type[Line] | type[ArcSegment] | type[SpiralSegment]
                     | type[HalfSpiralSegment]] = {
    "line": Line,
    "arc": ArcSegment,
    "spiral": SpiralSegment,
    "half_spiral": HalfSpiralSegment,
}


def segment_from_json(obj: object) -> Segment:
    """Build a segment from its JSON object; raises :class:`SegmentFormatError`."""
    if not isinstance(obj, Mapping):
        raise SegmentFormatError("", f"expected an object, got {obj!r}")
    kind = obj.get("type")
    if not isinstance(kind, str) or kind not in _SEGMENT_TYPES:
        raise SegmentFormatError("type", f"expected one of {sorted(_SEGMENT_TYPES)}, got {kind!r}")
    return _SEGMENT_TYPES[kind].from_json(obj)


def _pose_of(row: FloatArray) -> Pose:
    return Pose(float(row[0]), float(row[1]), wrap_angle(float(row[2])))


# --- building chains -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LineSpec:
    """A line of ``length`` [m] to be placed where the previous segment ended."""

    length: float


@dataclass(frozen=True, slots=True)
class ArcSpec:
    """An arc of ``length`` [m] and curvature ``kappa`` [1/m] placed at the previous end."""

    length: float
    kappa: float


@dataclass(frozen=True, slots=True)
class SpiralSpec:
    """A cubic spiral placed at the previous end."""

    spiral: CubicSpiral


@dataclass(frozen=True, slots=True)
class HalfSpiralSpec:
    """Half of a cubic spiral (the ``first`` or the second) placed at the previous end."""

    spiral: CubicSpiral
    first: bool


SegmentSpec = LineSpec | ArcSpec | SpiralSpec | HalfSpiralSpec
"""A segment shape without its start pose."""


def place(spec: SegmentSpec, start: Pose) -> Segment:
    """The segment of shape ``spec`` starting at ``start``."""
    if isinstance(spec, LineSpec):
        return Line(start, spec.length)
    if isinstance(spec, ArcSpec):
        return ArcSegment(start, spec.length, spec.kappa)
    if isinstance(spec, HalfSpiralSpec):
        return HalfSpiralSegment(start, spec.spiral, spec.first)
    return SpiralSegment(start, spec.spiral)


def chain(start: Pose, direction: int, *specs: SegmentSpec) -> tuple[Segment, ...]:
    """Segments driven in ``direction``, each starting exactly where the previous one ended."""
    out: list[Segment] = []
    pose = start
    for spec in specs:
        seg = place(spec, pose)
        out.append(seg)
        pose = seg.end(direction)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class PieceSpec:
    """A piece to be chained: direction (+1/-1), segment shapes and the smooth flag."""

    direction: int
    specs: tuple[SegmentSpec, ...]
    smooth: bool = False


# --- pieces and paths ----------------------------------------------------------------------


@dataclass(frozen=True)
class Piece:
    """Segments driven without stopping in one ``direction`` (+1 forward, -1 backward).

    ``smooth`` marks the S0 -> G0 piece, which must be forward, C2 and within
    kappa_dot_max (checked by :mod:`planner.curves.validator`, not here).
    """

    direction: int
    segments: tuple[Segment, ...]
    smooth: bool = False

    def __post_init__(self) -> None:
        # Accept any sequence but store a tuple, so that pieces stay hashable and immutable.
        object.__setattr__(self, "segments", tuple(self.segments))

    @classmethod
    def chain(
        cls, start: Pose, direction: int, specs: Sequence[SegmentSpec], smooth: bool = False
    ) -> Piece:
        """A piece whose segments are chained from ``start`` (see :func:`chain`)."""
        return cls(direction, chain(start, direction, *specs), smooth)

    @property
    def length(self) -> float:
        """Sum of the segment lengths [m]."""
        return float(sum(seg.length for seg in self.segments))

    @property
    def start(self) -> Pose:
        """Start pose of the first segment."""
        return self.segments[0].start

    @property
    def end(self) -> Pose:
        """End pose of the last segment."""
        return self.segments[-1].end(self.direction)

    def to_json(self) -> dict[str, Any]:
        """``{"direction": 1|-1, "smooth": bool, "segments": [...]}``."""
        return {
            "direction": int(self.direction),
            "smooth": bool(self.smooth),
            "segments": [seg.to_json() for seg in self.segments],
        }

    @classmethod
    def from_json(cls, obj: object) -> Piece:
        """Inverse of :meth:`to_json`; raises :class:`SegmentFormatError`."""
        if not isinstance(obj, Mapping):
            raise SegmentFormatError("", f"expected an object, got {obj!r}")
        _check_keys(obj, {"direction", "smooth", "segments"})
        direction = obj.get("direction")
        if isinstance(direction, bool) or direction not in (1, -1):
            raise SegmentFormatError("direction", f"expected 1 or -1, got {direction!r}")
        smooth = obj.get("smooth")
        if not isinstance(smooth, bool):
            raise SegmentFormatError("smooth", f"expected true or false, got {smooth!r}")
        raw = obj.get("segments")
        if not isinstance(raw, list) or not raw:
            raise SegmentFormatError("segments", f"expected a non-empty list, got {raw!r}")
        segments = []
        for i, item in enumerate(raw):
            try:
                segments.append(segment_from_json(item))
            except SegmentFormatError as exc:
                field = f"segments[{i}].{exc.field}" if exc.field else f"segments[{i}]"
                raise SegmentFormatError(field, exc.reason) from exc
        return cls(int(direction), tuple(segments), smooth)


@dataclass(frozen=True, slots=True)
class SegmentLocation:
    """Where a segment sits in a path.

    Attributes
    ----------
    piece, segment
        Indices of the piece and of the segment inside it.
    s_start
        Path position of the segment's start [m].
    s_local
        For :meth:`Path.segment_at`, the queried position relative to ``s_start`` [m].
    item
        The segment.
    direction
        Direction of its piece (+1/-1).
    """

    piece: int
    segment: int
    s_start: float
    s_local: float
    item: Segment
    direction: int


@dataclass(frozen=True)
class PathSamples:
    """A path sampled along s; all arrays have the same length M.

    ``s`` [m] is non-decreasing; it repeats at a piece boundary, where the end of one
    piece and the start of the next are both included (their direction, curvature and
    piece index may differ). ``theta`` [rad] is wrapped to (-pi, pi]; ``kappa`` [1/m]
    follows the module convention.
    """

    s: FloatArray
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    kappa: FloatArray
    direction: NDArray[np.int64]
    piece_index: NDArray[np.int64]
    segment_index: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.s.shape[0])

    def rows(self) -> FloatArray:
        """``(M, 7)`` rows ``[s, x, y, theta, kappa, direction, piece_index]`` (plan JSON)."""
        return np.stack(
            [
                self.s,
                self.x,
                self.y,
                self.theta,
                self.kappa,
                self.direction.astype(float),
                self.piece_index.astype(float),
            ],
            axis=-1,
        )

    def points(self) -> FloatArray:
        """``(M, 2)`` positions [m]."""
        return np.stack([self.x, self.y], axis=-1)


def sample_positions(length: float, max_step: float) -> FloatArray:
    """Evenly spaced s in [0, length] [m], both ends included, at most ``max_step`` apart."""
    if not max_step > 0.0:
        raise ValueError(f"max_step must be positive, got {max_step!r}")
    length = max(float(length), 0.0)
    # The margin keeps the spacing within max_step after s_start + s_local is rounded.
    bound = max_step * (1.0 - 1e-9)
    n = max(1, math.ceil(length / bound))
    while length / n > bound:
        n += 1
    s = np.linspace(0.0, length, n + 1)
    s[-1] = length
    return s


@dataclass(frozen=True, slots=True)
class Stop:
    """Where a path stops between two pieces.

    Attributes
    ----------
    s
        Path position of the stop [m].
    piece
        Index of the piece that starts there.
    cusp
        Whether the direction changes there (a reversal); otherwise the robot stops and
        goes on the same way.
    """

    s: float
    piece: int
    cusp: bool


@dataclass(frozen=True)
class Path:
    """A path: pieces driven one after the other, stopping between them."""

    pieces: tuple[Piece, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "pieces", tuple(self.pieces))

    @classmethod
    def from_segments(cls, start: Pose, *pieces: PieceSpec) -> Path:
        """A path chained from ``start``: every piece starts where the previous one ended."""
        out = []
        pose = start
        for spec in pieces:
            piece = Piece.chain(pose, spec.direction, spec.specs, spec.smooth)
            out.append(piece)
            pose = piece.end
        return cls(tuple(out))

    @property
    def length(self) -> float:
        """Total length [m]."""
        return float(sum(p.length for p in self.pieces))

    @property
    def start(self) -> Pose:
        """First pose of the path."""
        return self.pieces[0].start

    @property
    def end(self) -> Pose:
        """Last pose of the path."""
        return self.pieces[-1].end

    @property
    def reversals(self) -> int:
        """Number of direction changes between consecutive pieces."""
        return sum(1 for a, b in itertools.pairwise(self.pieces) if a.direction != b.direction)

    def piece_starts(self) -> FloatArray:
        """Path position of each piece's start [m], shape ``(len(pieces),)``."""
        lengths = [p.length for p in self.pieces]
        return np.concatenate([[0.0], np.cumsum(lengths)[:-1]]) if lengths else np.zeros(0)

    def cusps(self) -> list[float]:
        """Path positions [m] where the direction changes."""
        starts = self.piece_starts()
        return [
            float(starts[i])
            for i in range(1, len(self.pieces))
            if self.pieces[i].direction != self.pieces[i - 1].direction
        ]

    def stops(self) -> tuple[Stop, ...]:
        """Every stop between two pieces, in order (the start and the end are not stops)."""
        starts = self.piece_starts()
        return tuple(
            Stop(float(starts[i]), i, self.pieces[i].direction != self.pieces[i - 1].direction)
            for i in range(1, len(self.pieces))
        )

    @property
    def non_cusp_stops(self) -> int:
        """Number of stops between pieces driven the same way (stops that are not cusps)."""
        return sum(1 for a, b in itertools.pairwise(self.pieces) if a.direction == b.direction)

    def locations(self) -> Iterator[SegmentLocation]:
        """Every segment in order with its indices and start position (``s_local`` = 0)."""
        s = 0.0
        for i, piece in enumerate(self.pieces):
            for j, seg in enumerate(piece.segments):
                yield SegmentLocation(i, j, s, 0.0, seg, piece.direction)
                s += seg.length

    def segment_at(self, s: float) -> SegmentLocation:
        """The segment containing path position ``s`` [m].

        At a boundary the later segment is returned, except at the path's end.
        """
        if not self.pieces:
            raise ValueError("empty path")
        if not 0.0 <= s <= self.length + 1e-12:
            raise ValueError(f"s={s!r} outside [0, {self.length!r}]")
        last: SegmentLocation | None = None
        for loc in self.locations():
            last = loc
            if s < loc.s_start + loc.item.length:
                break
        assert last is not None
        return SegmentLocation(
            last.piece, last.segment, last.s_start, s - last.s_start, last.item, last.direction
        )

    def pose_at(self, s: float) -> Pose:
        """Robot pose at path position ``s`` [m]."""
        loc = self.segment_at(s)
        return _pose_of(loc.item.poses(loc.s_local, loc.direction)[0])

    def sample(self, max_step: float = DEFAULT_MAX_STEP) -> PathSamples:
        """Samples at most ``max_step`` [m] apart, with every segment's end points.

        Inside a piece the joint of two segments is sampled once, from the later segment
        (as :meth:`segment_at` resolves it); a piece boundary is sampled twice, once for
        each piece.
        """
        cols: list[FloatArray] = []
        meta: list[NDArray[np.int64]] = []
        for loc in self.locations():
            seg = loc.item
            s_local = sample_positions(seg.length, max_step)
            if loc.segment < len(self.pieces[loc.piece].segments) - 1:
                s_local = s_local[:-1]
            if s_local.size == 0:
                continue
            poses = seg.poses(s_local, loc.direction)
            kappa = seg.kappa(s_local)
            s_path = loc.s_start + s_local
            cols.append(np.column_stack([s_path, poses, kappa]))
            n = s_local.size
            meta.append(
                np.column_stack(
                    [
                        np.full(n, loc.direction, dtype=np.int64),
                        np.full(n, loc.piece, dtype=np.int64),
                        np.full(n, loc.segment, dtype=np.int64),
                    ]
                )
            )
        data = np.concatenate(cols) if cols else np.zeros((0, 5))
        idx = np.concatenate(meta) if meta else np.zeros((0, 3), dtype=np.int64)
        return PathSamples(
            s=data[:, 0].copy(),
            x=data[:, 1].copy(),
            y=data[:, 2].copy(),
            theta=data[:, 3].copy(),
            kappa=data[:, 4].copy(),
            direction=idx[:, 0].copy(),
            piece_index=idx[:, 1].copy(),
            segment_index=idx[:, 2].copy(),
        )

    def to_json(self) -> list[dict[str, Any]]:
        """The ``pieces`` list of the plan JSON."""
        return [p.to_json() for p in self.pieces]
