"""The plan JSON document: the contract between the planner, later tools and users.

Document (angles in [rad], lengths in [m])::

    {"status": "ok" | "no_path", "reason": str | null,
     "start": [x, y, theta], "goal": [x, y, theta],
     "s0": [x, y, theta] | null, "g0": [x, y, theta] | null,
     "length": m, "cost": float | null, "reversals": int, "non_cusp_stops": int,
     "limits": {"r0": m, "kappa_max": 1/m, "kappa_dot_max": 1/m^2},
     "pieces": [{"direction": 1 | -1, "smooth": bool,
                 "segments": [{"type": "line" | "arc" | "spiral" | "half_spiral", ...}]}],
     "samples": [[s, x, y, theta, kappa, direction, piece_index], ...]}

Segments: ``{"type": "line", "start": [x, y, theta], "length": l}``, arcs add
``"kappa": k``, spirals are ``{"type": "spiral", "start": [...], "d": d, "alpha": a,
"length": l}`` (``length`` is implied by ``d`` and ``alpha`` and must agree), half-spirals
``{"type": "half_spiral", ..., "half": "first" | "second"}`` with the whole spiral's ``d``
and ``alpha`` and half its length (:class:`planner.curves.HalfSpiralSegment`). Curvature and
heading follow :mod:`planner.curves.path` (``d theta/ds = direction * kappa``, theta is where the
robot's front points).

Rules of an ``ok`` document (checked by :func:`check_plan_json`): every smooth piece has
``"smooth": true``, and there is at least one (S0 -> G0: ``s0`` is the first one's start,
``g0`` the last one's end). A path whose net connects has exactly one; a path that crosses
a junction whose turns were all removed (a door too narrow for a smoothed turn) has one
on each side of the maneuvers that bridge it, which stop (and may reverse) between them;
``start`` and ``goal``
are the path's first and last poses; ``length`` is the sum of the segment lengths and
``reversals`` the number of direction changes between pieces (the cusps) and
``non_cusp_stops`` the number of the other stops between pieces (two pieces driven the
same way: the robot halts and goes on); samples are at most
:data:`MAX_SAMPLE_STEP` apart in s, start at 0, end at ``length``, include both end points
of every piece, and agree with the segments. A ``no_path`` document has a reason,
``s0``/``g0``/``cost`` null, no pieces and no samples, length 0, no reversals and no
stops.

Compatibility: ``non_cusp_stops`` was added to the contract later; a document without it
(written before) is still read and checked, and every document written has it.

Headings in ``samples`` are wrapped to (-pi, pi]; headings in ``start``, ``goal`` and
segment starts are compared modulo 2 pi.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from planner.curves.path import DEFAULT_MAX_STEP, Path, Piece, SegmentFormatError
from planner.errors import PlannerError
from planner.geometry import Pose, PoseFormatError, wrap_angles
from planner.limits import Limits

#: Largest spacing of consecutive samples in s [m].
MAX_SAMPLE_STEP = DEFAULT_MAX_STEP
#: Tolerance on positions [m] and headings [rad] when samples and poses are compared with
#: the segments (the JSON numbers are exact; this only absorbs the integration rounding).
POSE_TOL = 1e-6
#: Tolerance on sample curvatures [1/m].
KAPPA_TOL = 1e-6
#: Tolerance on s values [m] (sums of segment lengths in a different order).
S_TOL = 1e-9

KEYS = (
    "status", "reason", "start", "goal", "s0", "g0", "length", "cost", "reversals",
    "limits", "pieces", "samples",
)
#: Keys written in every document but optional on reading (added to the contract later).
OPTIONAL_KEYS = ("non_cusp_stops",)
LIMIT_KEYS = ("r0", "kappa_max", "kappa_dot_max")

Status = Literal["ok", "no_path"]


class PlanFormatError(PlannerError):
    """A plan document is malformed.

    Parameters
    ----------
    field
        Path of the offending field, e.g. ``"pieces[1].segments[0].kappa"``.
    reason
        What is wrong.
    source
        File (or other source) the document came from, ``None`` for in-memory data.
    """

    def __init__(self, field: str, reason: str, source: str | None = None) -> None:
        self.field = field
        self.reason = reason
        self.source = source
        prefix = f"{source}: " if source is not None else ""
        super().__init__(f"{prefix}{field}: {reason}")


def _finite(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _pose(obj: object, field: str) -> Pose:
    try:
        return Pose.from_json(obj)
    except PoseFormatError:
        raise PlanFormatError(
            field, f"expected [x, y, theta] of finite numbers, got {obj!r}") from None


def _limits(obj: object) -> Limits:
    if not isinstance(obj, Mapping):
        raise PlanFormatError("limits", f"expected an object, got {obj!r}")
    for key in LIMIT_KEYS:
        if key not in obj:
            raise PlanFormatError(f"limits.{key}", "missing")
        if not _finite(obj[key]) or obj[key] <= 0:
            raise PlanFormatError(f"limits.{key}", f"expected a positive number, got {obj[key]!r}")
    extra = sorted(set(obj) - set(LIMIT_KEYS))
    if extra:
        raise PlanFormatError(f"limits.{extra[0]}", "unknown key")
    return Limits(float(obj["r0"]), float(obj["kappa_max"]), float(obj["kappa_dot_max"]))


def _pieces(obj: object) -> tuple[Piece, ...]:
    if not isinstance(obj, list):
        raise PlanFormatError("pieces", f"expected a list, got {obj!r}")
    out = []
    for i, item in enumerate(obj):
        try:
            out.append(Piece.from_json(item))
        except SegmentFormatError as exc:
            field = f"pieces[{i}].{exc.field}" if exc.field else f"pieces[{i}]"
            raise PlanFormatError(field, exc.reason) from exc
    return tuple(out)


def _angle_gap(a: float, b: float) -> float:
    return abs(float(wrap_angles(a - b)))


def _pose_gap(a: Pose, b: Pose) -> tuple[float, float]:
    return a.distance_to(b), _angle_gap(a.theta, b.theta)


@dataclass(frozen=True)
class Plan:
    """A planning result.

    Attributes
    ----------
    status
        ``"ok"`` or ``"no_path"``.
    reason
        Why there is no path (required for ``no_path``); optional remark otherwise.
    start, goal
        The query S and G.
    s0, g0
        Start of the first smooth piece and end of the last; ``None`` for ``no_path``.
    path
        The path; ``None`` for ``no_path``.
    cost
        Search cost of the path (the VIII.D integral plus penalties); ``None`` for
        ``no_path``.
    limits
        The limits the path was planned for.
    """

    status: Status
    reason: str | None
    start: Pose
    goal: Pose
    s0: Pose | None
    g0: Pose | None
    path: Path | None
    cost: float | None
    limits: Limits

    def __post_init__(self) -> None:
        if self.status == "ok":
            if self.path is None or self.s0 is None or self.g0 is None or self.cost is None:
                raise ValueError("an ok plan needs path, s0, g0 and cost")
            if not self.path.pieces:
                raise ValueError("an ok plan needs a path with at least one piece")
        elif self.status == "no_path":
            if not self.reason:
                raise ValueError("a no_path plan needs a reason")
            if any(v is not None for v in (self.path, self.s0, self.g0, self.cost)):
                raise ValueError("a no_path plan has no path, s0, g0 or cost")
        else:
            raise ValueError(f"status must be 'ok' or 'no_path', got {self.status!r}")

    @classmethod
    def ok(
        cls,
        start: Pose,
        goal: Pose,
        s0: Pose,
        g0: Pose,
        path: Path,
        cost: float,
        limits: Limits,
        reason: str | None = None,
    ) -> Plan:
        """A successful plan."""
        return cls("ok", reason, start, goal, s0, g0, path, float(cost), limits)

    @classmethod
    def no_path(cls, start: Pose, goal: Pose, reason: str, limits: Limits) -> Plan:
        """A query without a solution, with the reason in words."""
        return cls("no_path", reason, start, goal, None, None, None, None, limits)

    def to_json(self, max_step: float = MAX_SAMPLE_STEP) -> dict[str, Any]:
        """The plan document (plain ``dict``/``list``/numbers, ready for ``json.dumps``)."""
        if max_step > MAX_SAMPLE_STEP:
            raise ValueError(f"max_step {max_step} exceeds the contract's {MAX_SAMPLE_STEP} m")
        path = self.path
        samples: list[list[float]] = []
        if path is not None:
            rows = path.sample(max_step).rows()
            samples = [
                [*(float(v) for v in r[:5]), int(r[5]), int(r[6])] for r in rows
            ]
        return {
            "status": self.status,
            "reason": self.reason,
            "start": self.start.to_json(),
            "goal": self.goal.to_json(),
            "s0": self.s0.to_json() if self.s0 is not None else None,
            "g0": self.g0.to_json() if self.g0 is not None else None,
            "length": path.length if path is not None else 0.0,
            "cost": self.cost,
            "reversals": path.reversals if path is not None else 0,
            "non_cusp_stops": path.non_cusp_stops if path is not None else 0,
            "limits": self.limits.as_dict(),
            "pieces": path.to_json() if path is not None else [],
            "samples": samples,
        }

    @classmethod
    def from_json(cls, obj: object, source: str | None = None) -> Plan:
        """Rebuild a plan from its document; segments are rebuilt exactly.

        Only the format is checked here (keys, types, segment fields); the consistency
        rules are :func:`check_plan_json`'s. ``samples`` are derived data and are only
        checked to be a list.

        Raises
        ------
        PlanFormatError
            Naming the offending field (and ``source``).
        """
        try:
            return _plan_from_json(obj)
        except PlanFormatError as exc:
            raise PlanFormatError(exc.field, exc.reason, source) from exc


def _plan_from_json(obj: object) -> Plan:
    if not isinstance(obj, Mapping):
        raise PlanFormatError("document", f"expected an object, got {type(obj).__name__}")
    for key in KEYS:
        if key not in obj:
            raise PlanFormatError(key, "missing")
    extra = sorted(set(obj) - set(KEYS) - set(OPTIONAL_KEYS))
    if extra:
        raise PlanFormatError(extra[0], "unknown key")
    status = obj["status"]
    if status not in ("ok", "no_path"):
        raise PlanFormatError("status", f"expected 'ok' or 'no_path', got {status!r}")
    reason = obj["reason"]
    if reason is not None and not isinstance(reason, str):
        raise PlanFormatError("reason", f"expected a string or null, got {reason!r}")
    start = _pose(obj["start"], "start")
    goal = _pose(obj["goal"], "goal")
    limits = _limits(obj["limits"])
    if not isinstance(obj["samples"], list):
        raise PlanFormatError("samples", f"expected a list, got {obj['samples']!r}")
    if status == "no_path":
        if not reason:
            raise PlanFormatError("reason", "a no_path document needs a reason")
        for key in ("s0", "g0", "cost"):
            if obj[key] is not None:
                raise PlanFormatError(key, f"must be null for no_path, got {obj[key]!r}")
        if obj["pieces"] != []:
            raise PlanFormatError("pieces", "must be empty for no_path")
        return Plan.no_path(start, goal, reason, limits)
    s0 = _pose(obj["s0"], "s0")
    g0 = _pose(obj["g0"], "g0")
    cost = obj["cost"]
    if not _finite(cost):
        raise PlanFormatError("cost", f"expected a finite number, got {cost!r}")
    pieces = _pieces(obj["pieces"])
    if not pieces:
        raise PlanFormatError("pieces", "an ok document needs at least one piece")
    return Plan.ok(start, goal, s0, g0, Path(pieces), float(cost), limits, reason)


def check_plan_json(obj: object) -> list[str]:
    """Every broken rule of the plan contract, as ``"field: reason"`` strings.

    Checks keys, types, the ``no_path`` form, and for ``ok`` documents: at least one smooth
    piece, ``start``/``goal``/``s0``/``g0``/``length``/``reversals`` against the segments,
    and the samples (row form, spacing, first and last s, both end points of every piece,
    direction and piece index, poses and curvature equal to the segments' at their s).
    Geometry (continuity, limits, clearance) is :mod:`planner.curves.validator`'s job.
    """
    if not isinstance(obj, Mapping):
        return [f"document: expected an object, got {type(obj).__name__}"]
    errs: list[str] = []
    errs += [f"{k}: missing" for k in KEYS if k not in obj]
    errs += [f"{k}: unknown key" for k in sorted(set(obj) - set(KEYS) - set(OPTIONAL_KEYS))]
    status = obj.get("status")
    if status not in ("ok", "no_path"):
        errs.append(f"status: expected 'ok' or 'no_path', got {status!r}")
    reason = obj.get("reason")
    if reason is not None and not isinstance(reason, str):
        errs.append(f"reason: expected a string or null, got {reason!r}")
    for key in ("start", "goal"):
        if key in obj:
            errs += _try(lambda k=key: _pose(obj[k], k))
    if "limits" in obj:
        errs += _try(lambda: _limits(obj["limits"]))
    length: Any = obj.get("length")
    if "length" in obj and (not _finite(length) or length < 0):
        errs.append(f"length: expected a non-negative number, got {length!r}")
    rev: Any = obj.get("reversals")
    if "reversals" in obj and (isinstance(rev, bool) or not isinstance(rev, int) or rev < 0):
        errs.append(f"reversals: expected a non-negative integer, got {rev!r}")
    stops: Any = obj.get("non_cusp_stops")
    if "non_cusp_stops" in obj and (isinstance(stops, bool) or not isinstance(stops, int)
                                    or stops < 0):
        errs.append(f"non_cusp_stops: expected a non-negative integer, got {stops!r}")
    samples = obj.get("samples")
    if "samples" in obj and not isinstance(samples, list):
        errs.append(f"samples: expected a list, got {samples!r}")
    if status == "no_path":
        errs += _check_no_path(obj)
    elif status == "ok":
        errs += _check_ok(obj)
    return errs


def _try(fn: Any) -> list[str]:
    try:
        fn()
    except PlanFormatError as exc:
        return [f"{exc.field}: {exc.reason}"]
    return []


def _check_no_path(obj: Mapping[str, Any]) -> list[str]:
    errs = []
    if not obj.get("reason"):
        errs.append("reason: a no_path document needs a non-empty reason")
    for key in ("s0", "g0", "cost"):
        if obj.get(key) is not None:
            errs.append(f"{key}: must be null for no_path, got {obj.get(key)!r}")
    for key in ("pieces", "samples"):
        if key in obj and obj[key] != []:
            errs.append(f"{key}: must be empty for no_path")
    if "length" in obj and obj["length"] != 0:
        errs.append(f"length: must be 0 for no_path, got {obj['length']!r}")
    if "reversals" in obj and obj["reversals"] != 0:
        errs.append(f"reversals: must be 0 for no_path, got {obj['reversals']!r}")
    if obj.get("non_cusp_stops", 0) != 0:
        errs.append(f"non_cusp_stops: must be 0 for no_path, got {obj['non_cusp_stops']!r}")
    return errs


def _check_ok(obj: Mapping[str, Any]) -> list[str]:
    errs: list[str] = []
    cost: Any = obj.get("cost")
    if "cost" in obj and (not _finite(cost) or cost < 0):
        errs.append(f"cost: expected a non-negative number, got {cost!r}")
    for key in ("s0", "g0"):
        if key in obj:
            errs += _try(lambda k=key: _pose(obj[k], k))
    if "pieces" not in obj:
        return errs
    try:
        pieces = _pieces(obj["pieces"])
    except PlanFormatError as exc:
        return [*errs, f"{exc.field}: {exc.reason}"]
    if not pieces:
        return [*errs, "pieces: an ok document needs at least one piece"]
    path = Path(pieces)
    smooth = [i for i, p in enumerate(pieces) if p.smooth]
    if not smooth:
        errs.append("pieces: at least one piece must be smooth, found none")
    length: Any = obj.get("length")
    if _finite(length) and abs(length - path.length) > S_TOL * max(1.0, path.length):
        errs.append(f"length: {length!r} differs from the sum of the segments {path.length!r}")
    rev: Any = obj.get("reversals")
    if isinstance(rev, int) and not isinstance(rev, bool) and rev != path.reversals:
        errs.append(f"reversals: {rev!r} but the pieces change direction {path.reversals} times")
    stops: Any = obj.get("non_cusp_stops")
    if (isinstance(stops, int) and not isinstance(stops, bool)
            and stops != path.non_cusp_stops):
        errs.append(f"non_cusp_stops: {stops!r} but the path stops {path.non_cusp_stops} "
                    "times between pieces driven the same way")
    expected = {"start": path.start, "goal": path.end}
    if smooth:
        expected["s0"] = pieces[smooth[0]].start
        expected["g0"] = pieces[smooth[-1]].end
    for key, want in expected.items():
        try:
            got = _pose(obj.get(key), key)
        except PlanFormatError:
            continue  # reported above
        dp, dth = _pose_gap(got, want)
        if dp > POSE_TOL or dth > POSE_TOL:
            errs.append(
                f"{key}: {got.to_json()} is not the path's pose {want.to_json()} "
                f"(off by {dp:.3e} m, {dth:.3e} rad)"
            )
    samples = obj.get("samples")
    if isinstance(samples, list):
        errs += _check_samples(samples, path)
    return errs


def _check_samples(samples: list[Any], path: Path) -> list[str]:
    errs: list[str] = []
    rows = []
    for i, row in enumerate(samples):
        if not isinstance(row, list) or len(row) != 7 or not all(_finite(v) for v in row):
            errs.append(f"samples[{i}]: expected 7 finite numbers, got {row!r}")
            continue
        rows.append(row)
    if errs:
        return errs
    if not rows:
        return ["samples: an ok document needs samples"]
    data = np.asarray(rows, dtype=float)
    s = data[:, 0]
    n_pieces = len(path.pieces)
    direction = data[:, 5]
    piece = data[:, 6]
    bad_dir = np.flatnonzero((direction != 1.0) & (direction != -1.0))
    errs += [f"samples[{i}]: direction must be 1 or -1, got {direction[i]!r}" for i in bad_dir[:5]]
    bad_piece = np.flatnonzero((piece != np.round(piece)) | (piece < 0) | (piece >= n_pieces))
    errs += [f"samples[{i}]: piece_index {piece[i]!r} is not a piece" for i in bad_piece[:5]]
    if errs:
        return errs
    ds = np.diff(s)
    for i in np.flatnonzero(ds < -S_TOL)[:5]:
        errs.append(f"samples[{i + 1}]: s decreases from {s[i]!r} to {s[i + 1]!r}")
    for i in np.flatnonzero(ds > MAX_SAMPLE_STEP + S_TOL)[:5]:
        errs.append(
            f"samples[{i + 1}]: {ds[i]:.6g} m after the previous sample "
            f"(at most {MAX_SAMPLE_STEP} m)"
        )
    pi = piece.astype(int)
    for i in np.flatnonzero(np.diff(pi) < 0)[:5]:
        errs.append(f"samples[{i + 1}]: piece_index goes back from {pi[i]} to {pi[i + 1]}")
    if abs(s[0]) > S_TOL:
        errs.append(f"samples[0]: s must start at 0, got {s[0]!r}")
    if abs(s[-1] - path.length) > S_TOL * max(1.0, path.length):
        errs.append(
            f"samples[{len(s) - 1}]: s must end at the length {path.length!r}, got {s[-1]!r}"
        )
    starts = path.piece_starts()
    for p, pc in enumerate(path.pieces):
        mine = pi == p
        a, b = float(starts[p]), float(starts[p]) + pc.length
        for end_name, at in (("start", a), ("end", b)):
            if not np.any(mine & (np.abs(s - at) <= S_TOL * max(1.0, at))):
                errs.append(f"samples: no sample at the {end_name} of piece {p} (s = {at!r})")
        if not mine.any():
            continue
        idx = np.flatnonzero(mine)
        wrong = idx[direction[idx] != pc.direction]
        errs += [
            f"samples[{i}]: direction {int(direction[i])} but piece {p} has {pc.direction}"
            for i in wrong[:5]
        ]
        local = s[idx] - a
        outside = idx[(local < -S_TOL) | (local > pc.length + S_TOL * max(1.0, b))]
        errs += [
            f"samples[{i}]: s = {s[i]!r} is outside piece {p} ([{a!r}, {b!r}])" for i in outside[:5]
        ]
        errs += _compare_with_segments(data, idx, np.clip(local, 0.0, pc.length), pc)
    return errs


def _compare_with_segments(
    data: np.ndarray[Any, Any], idx: np.ndarray[Any, Any], local: np.ndarray[Any, Any], pc: Piece
) -> list[str]:
    """Samples ``idx`` of piece ``pc`` (at piece-local s ``local``) against its segments.

    A sample within :data:`S_TOL` of a joint may belong to either segment (``s`` is a sum
    of lengths rounded in some order); it passes if it matches one of them.
    """
    n = idx.size
    worst = np.full(n, np.inf)  # the best (smallest) normalised mismatch found per sample
    want_of = np.full((n, 4), np.nan)
    seg_start = 0.0
    for seg in pc.segments:
        seg_end = seg_start + seg.length
        tol = S_TOL * max(1.0, seg_end)
        sel = np.flatnonzero((local >= seg_start - tol) & (local <= seg_end + tol))
        if sel.size:
            rows = idx[sel]
            sl = np.clip(local[sel] - seg_start, 0.0, seg.length)
            want = seg.poses(sl, pc.direction)
            k_want = seg.kappa(sl)
            dp = np.hypot(data[rows, 1] - want[:, 0], data[rows, 2] - want[:, 1]) / POSE_TOL
            dth = np.abs(wrap_angles(data[rows, 3] - want[:, 2])) / POSE_TOL
            dk = np.abs(data[rows, 4] - k_want) / KAPPA_TOL
            err = np.maximum(np.maximum(dp, dth), dk)
            better = err < worst[sel]
            worst[sel[better]] = err[better]
            want_of[sel[better], :3] = want[better]
            want_of[sel[better], 3] = k_want[better]
        seg_start = seg_end
    errs = []
    for r in np.flatnonzero(worst > 1.0)[:5]:
        i = idx[r]
        errs.append(
            f"samples[{i}]: [x, y, theta, kappa] = {data[i, 1:5].tolist()} but the segments "
            f"give {want_of[r].tolist()} at s = {float(data[i, 0])!r}"
        )
    return errs
