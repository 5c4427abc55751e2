"""The path validator: every path the planner returns must pass it.

:func:`validate` returns *every* violation of the rules of thesis I.B/I.C and the reading
notes ("Paths"), not just the first; :func:`check` raises with all of them listed.

Rules
-----
- Continuity of position and heading between consecutive segments, inside a piece and
  across pieces (the heading does not change at a stop or a cusp: the robot cannot turn
  on the spot).
- Continuity of curvature inside every piece: the robot does not stop inside a piece and a
  differential-drive robot cannot jump curvature at speed. Between pieces it stops, so
  the curvature may jump there (footnote 1 of I.B).
- ``|kappa| <= kappa_max`` everywhere (lines and arcs exactly, spirals by their peak,
  which lies at the middle).
- ``|dkappa/ds| <= kappa_dot_max`` in the smooth piece (spirals by their peak at the ends;
  lines and arcs have none; jumps are the curvature rule above).
- With ``require_smooth_middle``: at least one piece is marked smooth (S0 -> G0; a path
  through a junction whose turns were all removed has one smooth piece on each side of
  the maneuvers that bridge it, and stops between them), and every smooth piece is driven
  forward. With ``single_smooth`` exactly one is (a path whose net connects).
- Clearance ``>= r0`` from every wall: lines and arcs exactly through the world's exact
  distances; a spiral by its bounding region BR2 (proposition 4.10: the spiral lies in
  it) and a half-spiral by the triangle of its chord and end tangents
  (:func:`planner.curves.regions.half_region`), whose exact clearance proves the
  segment clear, and otherwise on samples at most
  :data:`SAMPLE_STEP` apart, refined by branch and bound wherever the distance could dip
  below r0 between samples (the wall distance is 1-Lipschitz), so that a dip between
  samples is not missed; the worst point is reported.
  The samples of a line or arc are taken only when its exact clearance breaks r0, to
  locate the worst point. All segments first go through one compiled pass of the same
  exact tests (:meth:`planner.world.World.clearance_proofs`); only those it does not
  prove clear take the per-segment route above, which measures and reports.
- Every sample lies in free space (an excursion between samples crosses a wall, where the
  clearance is 0, so it is reported as ``CLEARANCE`` all the same). A segment proven to
  keep a positive distance from every wall crosses none, so it lies wholly inside or
  wholly outside free space and one point of it decides.
- Malformed segments or pieces (non-finite numbers, non-positive lengths, zero arc
  curvature, a direction other than +1/-1, empty pieces) are ``BAD_SEGMENT``; geometric
  rules are not evaluated on them.

Tolerances
----------
They are fixed here and in :class:`Tolerances`; tests never loosen them.

- :data:`POSITION_TOL` = 1e-6 m and :data:`HEADING_TOL` = 1e-6 rad between segments;
- :data:`CURVATURE_TOL` = 1e-6 1/m for curvature jumps inside a piece;
- :data:`LIMIT_RTOL` = 1e-9, the relative slack on kappa_max and kappa_dot_max, so that a
  spiral built to meet a limit with equality is not rejected for rounding;
- :data:`CLEARANCE_TOL` = 1e-9 m of slack on r0, for the same reason (maneuvering arcs
  run until they come within r0 of a wall);
- :data:`SAMPLE_STEP` = 0.01 m, the spacing of the samples for spirals and free space.
"""

from __future__ import annotations

import enum
import itertools
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from planner.curves import kernels as curve_kernels
from planner.curves.path import (
    ArcSegment,
    HalfSpiralSegment,
    Line,
    Path,
    Segment,
    SegmentLocation,
    SpiralSegment,
    sample_positions,
)
from planner.curves.regions import BoundingRegion, br2, half_region
from planner.curves.spiral import CubicSpiral
from planner.errors import InvariantError
from planner.geometry import Arc, FloatArray, wrap_angle
from planner.limits import Limits

POSITION_TOL = 1e-6
HEADING_TOL = 1e-6
CURVATURE_TOL = 1e-6
LIMIT_RTOL = 1e-9
CLEARANCE_TOL = 1e-9
SAMPLE_STEP = 0.01

#: Refinement of the clearance samples (see ``_worst_point``): parts an interval is split
#: into, the shortest interval split [m], the distance resolution of the reported worst
#: point [m], and a cap on the points evaluated per round.
_SPLIT = 8
_MIN_STEP = 1e-7
_LOCATE_TOL = 1e-4
_MAX_REFINE = 1_000_000


class WorldLike(Protocol):
    """What the validator needs of :class:`planner.world.World`."""

    def distance(self, points: FloatArray, /) -> FloatArray:
        """Exact distance [m] from each point ``(M, 2)`` to the nearest wall."""
        ...

    def contains(self, points: FloatArray, /) -> NDArray[np.bool_]:
        """Whether each point lies in free space (walls included)."""
        ...

    def segment_clearance(self, a: FloatArray, b: FloatArray, /) -> float:
        """Exact minimum distance [m] from the segment a-b to the walls."""
        ...

    def arc_clearance(self, arc: Arc, /) -> float:
        """Exact minimum distance [m] from the arc to the walls."""
        ...

    def region_is_clear(self, region: BoundingRegion, clearance: float, /) -> bool:
        """Whether every point of the region is at least ``clearance`` [m] from the walls."""
        ...

    def clearance_proofs(self, kinds: NDArray[np.int64], geometry: FloatArray,
                         clearance: float, /) -> NDArray[np.bool_]:
        """Whether each line, arc or spiral (BR2) keeps ``clearance`` > 0 [m] from the walls
        (:meth:`planner.world.World.clearance_proofs`)."""
        ...


class ViolationKind(enum.Enum):
    """What rule a violation breaks."""

    POSITION_GAP = "position_gap"
    HEADING_GAP = "heading_gap"
    CURVATURE_JUMP = "curvature_jump"
    KAPPA_MAX = "kappa_max"
    KAPPA_DOT_MAX = "kappa_dot_max"
    BACKWARD_SMOOTH_PIECE = "backward_smooth_piece"
    SMOOTH_PIECE_COUNT = "smooth_piece_count"
    CLEARANCE = "clearance"
    OUTSIDE_FREE_SPACE = "outside_free_space"
    BAD_SEGMENT = "bad_segment"


@dataclass(frozen=True, slots=True)
class Violation:
    """One broken rule.

    Attributes
    ----------
    kind
        The rule.
    s
        Position along the path where it is broken (the first or the worst point) [m].
    piece, segment
        Indices of the piece and of the segment inside it; ``None`` when the violation
        concerns the whole path (``segment`` also for whole pieces).
    detail
        The numbers, in words.
    """

    kind: ViolationKind
    s: float
    piece: int | None
    segment: int | None
    detail: str

    def __str__(self) -> str:
        where = []
        if self.piece is not None:
            where.append(f"piece {self.piece}")
        if self.segment is not None:
            where.append(f"segment {self.segment}")
        loc = ", ".join(where)
        head = f"{self.kind.name} at s={self.s:.6f} m" + (f" ({loc})" if loc else "")
        return f"{head}: {self.detail}"


@dataclass(frozen=True, slots=True)
class Tolerances:
    """The validator's tolerances (see the module docstring for their meaning and units)."""

    position: float = POSITION_TOL
    heading: float = HEADING_TOL
    curvature: float = CURVATURE_TOL
    limit_rtol: float = LIMIT_RTOL
    clearance: float = CLEARANCE_TOL
    sample_step: float = SAMPLE_STEP


DEFAULT_TOLERANCES = Tolerances()


class PathInvariantError(InvariantError):
    """A path the planner built breaks the validator's rules; ``violations`` lists them all."""

    def __init__(self, violations: list[Violation]) -> None:
        self.violations = tuple(violations)
        lines = "\n".join(f"  - {v}" for v in self.violations)
        super().__init__(f"path breaks {len(self.violations)} rule(s):\n{lines}")


def _segment_ok(loc: SegmentLocation) -> bool:
    return loc.direction in (1, -1) and not loc.item.issues()


def _worst_point(
    world: WorldLike, seg: Segment, direction: int, step: float, bound: float
) -> tuple[float, float, FloatArray, FloatArray, bool]:
    """Smallest wall distance on a segment, by branch and bound on the samples.

    The wall distance is 1-Lipschitz and a point at arc length t from a sample is at most
    t away from it, so between samples ``h`` apart with distances ``d0, d1`` no point is
    closer than ``(d0 + d1 - h) / 2``. Intervals whose bound is below ``bound`` (or below
    the best distance found, once that breaks ``bound``) are split until none is left or
    they are :data:`_MIN_STEP` long. So a dip below ``bound`` between the 1 cm samples is
    found too, and the worst point is located to :data:`_LOCATE_TOL` in distance.

    Returns the local s [m] and distance [m] of the worst point, the coarse sample
    positions with their points ``(M, 2)`` so the caller can reuse them, and whether the
    refinement proved that no point of the segment is closer than ``bound`` (it ran out
    of intervals to split, not into :data:`_MAX_REFINE` or :data:`_MIN_STEP`).
    """
    s = sample_positions(seg.length, step)
    pts = seg.poses(s, direction)[:, :2]
    d = np.asarray(world.distance(pts), dtype=float)
    i = int(np.argmin(d))
    s_best, d_best = float(s[i]), float(d[i])
    lo, hi, dl, dh = s[:-1], s[1:], d[:-1], d[1:]
    t = np.linspace(0.0, 1.0, _SPLIT + 1)
    proven = False
    while lo.size:
        h = hi - lo
        target = bound if d_best >= bound else d_best - _LOCATE_TOL
        low = (dl + dh - h) / 2.0 < target
        keep = low & (h > _MIN_STEP)
        if not low.any():
            proven = d_best >= bound
            break
        if not keep.any() or keep.sum() * _SPLIT > _MAX_REFINE:
            break
        lo, hi, dl, dh = lo[keep], hi[keep], dl[keep], dh[keep]
        grid = lo[:, None] + (hi - lo)[:, None] * t[None, :]
        inner = np.minimum(grid[:, 1:-1], seg.length)
        di = np.asarray(
            world.distance(seg.poses(inner.ravel(), direction)[:, :2]), dtype=float
        ).reshape(inner.shape)
        k = int(np.argmin(di))
        if di.flat[k] < d_best:
            s_best, d_best = float(inner.flat[k]), float(di.flat[k])
        dall = np.concatenate([dl[:, None], di, dh[:, None]], axis=1)
        lo, hi = grid[:, :-1].ravel(), grid[:, 1:].ravel()
        dl, dh = dall[:, :-1].ravel(), dall[:, 1:].ravel()
    else:
        proven = d_best >= bound
    return s_best, d_best, s, pts, proven


def _check_structure(path: Path, out: list[Violation]) -> None:
    s = 0.0
    for i, piece in enumerate(path.pieces):
        if isinstance(piece.direction, bool) or piece.direction not in (1, -1):
            out.append(
                Violation(
                    ViolationKind.BAD_SEGMENT, s, i, None,
                    f"piece direction must be +1 or -1, got {piece.direction!r}",
                )
            )
        if not piece.segments:
            out.append(Violation(ViolationKind.BAD_SEGMENT, s, i, None, "piece has no segments"))
        for j, seg in enumerate(piece.segments):
            for issue in seg.issues():
                out.append(Violation(ViolationKind.BAD_SEGMENT, s, i, j, issue))
            if _finite_positive(seg.length):
                s += seg.length


def _finite_positive(x: float) -> bool:
    return math.isfinite(x) and x > 0.0


def _check_continuity(
    locs: list[SegmentLocation], tol: Tolerances, out: list[Violation]
) -> None:
    for a, b in itertools.pairwise(locs):
        if not (_segment_ok(a) and _segment_ok(b)):
            continue
        end = a.item.end(a.direction)
        start = b.item.start
        gap = end.distance_to(start)
        if gap > tol.position:
            out.append(
                Violation(
                    ViolationKind.POSITION_GAP, b.s_start, b.piece, b.segment,
                    f"previous segment ends at ({end.x:.9g}, {end.y:.9g}), this one starts at "
                    f"({start.x:.9g}, {start.y:.9g}): gap {gap:.3e} m > {tol.position:.1e} m",
                )
            )
        turn = abs(wrap_angle(start.theta - end.theta))
        if turn > tol.heading:
            out.append(
                Violation(
                    ViolationKind.HEADING_GAP, b.s_start, b.piece, b.segment,
                    f"previous segment ends with heading {end.theta:.9g} rad, this one starts "
                    f"with {start.theta:.9g} rad: gap {turn:.3e} rad > {tol.heading:.1e} rad",
                )
            )
        if a.piece == b.piece:
            ka = float(a.item.kappa(a.item.length)[0])
            kb = float(b.item.kappa(0.0)[0])
            if abs(kb - ka) > tol.curvature:
                out.append(
                    Violation(
                        ViolationKind.CURVATURE_JUMP, b.s_start, b.piece, b.segment,
                        f"curvature jumps from {ka:.9g} to {kb:.9g} 1/m inside a piece "
                        f"(|jump| {abs(kb - ka):.3e} > {tol.curvature:.1e} 1/m)",
                    )
                )


def _check_limits(
    path: Path, locs: list[SegmentLocation], limits: Limits, tol: Tolerances,
    out: list[Violation],
) -> None:
    k_bound = limits.kappa_max * (1.0 + tol.limit_rtol)
    kd_bound = limits.kappa_dot_max * (1.0 + tol.limit_rtol)
    for loc in locs:
        if not _segment_ok(loc):
            continue
        seg = loc.item
        k = seg.max_abs_kappa
        if k > k_bound:
            # Arcs break the bound from their start; a spiral's curvature peaks at its middle,
            # a half-spiral's at one end.
            if isinstance(seg, HalfSpiralSegment):
                peak = seg.peak_at
            else:
                peak = 0.0 if isinstance(seg, (Line, ArcSegment)) else seg.length / 2
            at = loc.s_start + peak
            out.append(
                Violation(
                    ViolationKind.KAPPA_MAX, at, loc.piece, loc.segment,
                    f"|kappa| = {k:.9g} 1/m > kappa_max = {limits.kappa_max:.9g} 1/m",
                )
            )
        if path.pieces[loc.piece].smooth:
            kd = seg.max_abs_kappa_dot
            if kd > kd_bound:
                out.append(
                    Violation(
                        ViolationKind.KAPPA_DOT_MAX, loc.s_start, loc.piece, loc.segment,
                        f"|dkappa/ds| = {kd:.9g} 1/m^2 > kappa_dot_max = "
                        f"{limits.kappa_dot_max:.9g} 1/m^2 in the smooth piece",
                    )
                )


def _check_smooth_middle(path: Path, out: list[Violation], single: bool) -> None:
    starts = _piece_starts(path)
    smooth = [i for i, p in enumerate(path.pieces) if p.smooth]
    if not smooth:
        need = "exactly one" if single else "at least one"
        out.append(
            Violation(
                ViolationKind.SMOOTH_PIECE_COUNT, 0.0, None, None,
                f"no piece is marked smooth; {need} must be (of {len(path.pieces)} pieces)",
            )
        )
    elif single and len(smooth) > 1:
        out.append(
            Violation(
                ViolationKind.SMOOTH_PIECE_COUNT, starts[smooth[1]], smooth[1], None,
                f"{len(smooth)} pieces are marked smooth ({smooth}); exactly one must be",
            )
        )
    for i in smooth:
        if path.pieces[i].direction == -1:
            out.append(
                Violation(
                    ViolationKind.BACKWARD_SMOOTH_PIECE, starts[i], i, None,
                    "the smooth piece (S0 -> G0) is driven backward; it must be forward",
                )
            )


def _piece_starts(path: Path) -> list[float]:
    """Path position [m] of each piece's start, skipping non-finite segment lengths."""
    out = []
    s = 0.0
    for piece in path.pieces:
        out.append(s)
        s += sum(seg.length for seg in piece.segments if _finite_positive(seg.length))
    return out


def _proofs(world: WorldLike, locs: list[SegmentLocation], bound: float) -> list[bool]:
    """:meth:`WorldLike.clearance_proofs` of the segments of ``locs`` (``bound`` > 0 [m]):
    lines by their end points, arcs by the arc traced, spirals by the BR2 of the trace
    (driven backward, the mirrored spiral from the flipped start). Half-spirals are not
    in the compiled pass (False: their region is tested one by one)."""
    kinds = np.empty(len(locs), dtype=np.int64)
    geo = np.zeros((len(locs), 5))
    halves = []
    for k, loc in enumerate(locs):
        seg = loc.item
        if isinstance(seg, HalfSpiralSegment):
            # A zero-length line stands in; its proof is discarded below.
            halves.append(k)
            kinds[k] = curve_kernels.PROOF_LINE
            geo[k, :4] = (seg.start.x, seg.start.y, seg.start.x, seg.start.y)
        elif isinstance(seg, Line):
            a, b = seg.endpoints(loc.direction)
            kinds[k] = curve_kernels.PROOF_LINE
            geo[k, :4] = (a[0], a[1], b[0], b[1])
        elif isinstance(seg, ArcSegment):
            arc = seg.arc(loc.direction)
            kinds[k] = curve_kernels.PROOF_ARC
            geo[k] = (arc.cx, arc.cy, arc.radius, arc.start, arc.sweep)
        else:
            sp = seg.spiral
            start = seg.start if loc.direction > 0 else seg.start.flipped()
            kinds[k] = curve_kernels.PROOF_SPIRAL
            geo[k] = (start.x, start.y, start.theta, sp.d,
                      sp.alpha if loc.direction > 0 else -sp.alpha)
    if not len(locs):
        return []
    out = [bool(v) for v in world.clearance_proofs(kinds, geo, bound).tolist()]
    for k in halves:
        out[k] = False
    return out


def _check_clearance(
    world: WorldLike, locs: list[SegmentLocation], limits: Limits, tol: Tolerances,
    out: list[Violation],
) -> None:
    bound = limits.r0 - tol.clearance
    step = tol.sample_step
    # Segments proven clear need one point each in free space: asked all at once below.
    deferred: list[tuple[SegmentLocation, FloatArray]] = []
    ok_locs = [loc for loc in locs if _segment_ok(loc)]
    # The clearance proofs of all segments in one pass; a segment it does not prove clear
    # gets the exact clearance below (and its violation, if it has one).
    proofs = _proofs(world, ok_locs, bound) if bound > 0.0 else [False] * len(ok_locs)
    for loc, proof in zip(ok_locs, proofs, strict=True):
        seg = loc.item
        if proof:
            deferred.append((loc, np.array([[seg.start.x, seg.start.y]])))
            continue
        exact: float | None = None
        proven = False
        if isinstance(seg, Line):
            a, b = seg.endpoints(loc.direction)
            exact = float(world.segment_clearance(a, b))
            proven = exact >= bound
        elif isinstance(seg, ArcSegment):
            exact = float(world.arc_clearance(seg.arc(loc.direction)))
            proven = exact >= bound
        elif isinstance(seg, SpiralSegment) and bound > 0.0:
            # The spiral lies in its BR2 (proposition 4.10): a region clear by ``bound``
            # proves the spiral clear; otherwise the samples below find the worst point.
            # Driven backward, the trace is the mirrored spiral from the flipped start.
            trace = (br2(seg.spiral, seg.start) if loc.direction > 0 else
                     br2(CubicSpiral(seg.spiral.d, -seg.spiral.alpha), seg.start.flipped()))
            proven = world.region_is_clear(trace, bound)
        elif isinstance(seg, HalfSpiralSegment) and bound > 0.0:
            # The half lies in the triangle of its chord and end tangents (half_region).
            half = (half_region(seg.spiral, seg.start, seg.first) if loc.direction > 0 else
                    half_region(CubicSpiral(seg.spiral.d, -seg.spiral.alpha),
                                seg.start.flipped(), seg.first))
            proven = world.region_is_clear(half, bound)
        if proven and bound > 0.0:
            # A segment that keeps a positive distance from every wall never crosses one,
            # so it lies wholly in free space or wholly outside it: one point decides.
            # Its start (local position 0 in either direction).
            deferred.append((loc, np.array([[seg.start.x, seg.start.y]])))
            continue
        s_worst, d_worst, s, pts, proven = _worst_point(world, seg, loc.direction, step, bound)
        if exact is not None:
            how = "exact"
        else:
            exact = d_worst
            how = f"on samples {step} m apart, refined"
        if exact < bound:
            out.append(
                Violation(
                    ViolationKind.CLEARANCE, loc.s_start + s_worst, loc.piece, loc.segment,
                    f"clearance {exact:.9g} m ({how}) < r0 = {limits.r0:.9g} m; worst point "
                    f"({_point_text(seg, s_worst, loc.direction)})",
                )
            )
        if proven and bound > 0.0:
            # The refinement bounded the distance above 0 between the samples: as above.
            s, pts = s[:1], pts[:1]
        _check_inside(world, loc, s, pts, out)
    if deferred:
        inside = np.asarray(world.contains(np.vstack([pts for _, pts in deferred])),
                            dtype=bool)
        for (loc, pts), ok in zip(deferred, inside.tolist(), strict=True):
            if not ok:
                _outside(loc, np.zeros(1), pts, np.zeros(1, dtype=bool), out)


def _check_inside(world: WorldLike, loc: SegmentLocation, s: FloatArray, pts: FloatArray,
                  out: list[Violation]) -> None:
    """Every sample point ``pts`` (at local positions ``s`` [m]) lies in free space."""
    inside = np.asarray(world.contains(pts), dtype=bool)
    if not inside.all():
        _outside(loc, s, pts, inside, out)


def _outside(loc: SegmentLocation, s: FloatArray, pts: FloatArray, inside: NDArray[np.bool_],
             out: list[Violation]) -> None:
    """The violation of a segment whose samples ``pts`` are not all ``inside``."""
    k = int(np.argmin(inside))
    n_out = int((~inside).sum())
    out.append(
        Violation(
            ViolationKind.OUTSIDE_FREE_SPACE, loc.s_start + float(s[k]), loc.piece,
            loc.segment,
            f"{n_out} of {inside.size} samples lie outside free space, the first at "
            f"({pts[k, 0]:.9g}, {pts[k, 1]:.9g})",
        )
    )


def _point_text(seg: Segment, s_local: float, direction: int) -> str:
    """``"x, y"`` of the segment's point at local ``s_local`` [m], for messages."""
    p = seg.poses(s_local, direction)[0]
    return f"{p[0]:.9g}, {p[1]:.9g}"


def validate(
    path: Path,
    world: WorldLike,
    limits: Limits,
    *,
    require_smooth_middle: bool = True,
    single_smooth: bool = False,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
) -> list[Violation]:
    """Every violation of the path rules (see the module docstring), sorted by s.

    Parameters
    ----------
    path
        The path to check.
    world
        The world (:class:`planner.world.World`): distances, free space, exact clearances.
    limits
        r0 [m], kappa_max [1/m], kappa_dot_max [1/m^2].
    require_smooth_middle
        Whether some piece must be marked smooth (the S0 -> G0 part), every smooth piece
        forward.
    single_smooth
        With ``require_smooth_middle``: exactly one piece marked smooth.
    tolerances
        The fixed tolerances; the default is the contract.

    Returns
    -------
    list of Violation
        Empty for a valid path.
    """
    out: list[Violation] = []
    if not path.pieces:
        return [Violation(ViolationKind.BAD_SEGMENT, 0.0, None, None, "path has no pieces")]
    _check_structure(path, out)
    locs = _locations(path)
    _check_continuity(locs, tolerances, out)
    _check_limits(path, locs, limits, tolerances, out)
    if require_smooth_middle:
        _check_smooth_middle(path, out, single_smooth)
    _check_clearance(world, locs, limits, tolerances, out)
    order = {k: i for i, k in enumerate(ViolationKind)}
    return sorted(out, key=lambda v: (v.s, order[v.kind]))


def _locations(path: Path) -> list[SegmentLocation]:
    # Path.locations would propagate a NaN length into every later s; skip bad lengths.
    out = []
    s = 0.0
    for i, piece in enumerate(path.pieces):
        for j, seg in enumerate(piece.segments):
            out.append(SegmentLocation(i, j, s, 0.0, seg, piece.direction))
            if _finite_positive(seg.length):
                s += seg.length
    return out


def check(
    path: Path, world: WorldLike, limits: Limits, *, require_smooth_middle: bool = True,
    single_smooth: bool = False,
) -> None:
    """Raise :class:`PathInvariantError` (an ``InvariantError``) listing every violation."""
    violations = validate(path, world, limits, require_smooth_middle=require_smooth_middle,
                          single_smooth=single_smooth)
    if violations:
        raise PathInvariantError(violations)
