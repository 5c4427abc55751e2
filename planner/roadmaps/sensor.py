"""Sensor-oriented spines (thesis III.D.3, step 1 a-d).

Every wall's spine runs at ``w0`` from it on its free side, where the sonars see it;
walls facing each other closer than ``w_min + w0`` give their bisector instead (or as
well), walls closer than ``2 r0`` give nothing; each spine is extended along its line to
the walls, truncated where it comes within ``r0`` of a wall, and collinear pieces are
merged. How step 1 is read where figure 3.8 is lost: ``docs/roadmaps.md``.

Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from planner.errors import InvariantError
from planner.geometry import FloatArray, Point
from planner.roadmaps.junctions import _scale_tol
from planner.roadmaps.spinenet import Spine, SpineKind
from planner.world.model import World

# Blocked radius is r0 + this many tolerances, so rounding never leaves clearance < r0.
_MARGIN_TOLS = 4.0


@dataclass(frozen=True, slots=True)
class Span:
    """An interval ``[lo, hi]`` on a wall's along axis [m]."""

    lo: float
    hi: float

    @property
    def length(self) -> float:
        """Length [m]."""
        return self.hi - self.lo


@dataclass(frozen=True, slots=True)
class FacingPair:
    """Two parallel walls facing each other across free space (step 1 c).

    Parameters
    ----------
    low, high
        Wall indices; ``low``'s normal points +across (+y for horizontal walls, +x for
        vertical ones) towards ``high``, whose normal points back.
    horizontal
        Whether the two walls are horizontal.
    gap
        Distance between the two walls' lines [m].
    spans
        The common range: where every segment across from one wall to the other lies in
        free space, as disjoint intervals on the along axis in increasing order [m].
    """

    low: int
    high: int
    horizontal: bool
    gap: float
    spans: tuple[Span, ...]


@dataclass(frozen=True, slots=True)
class _Frames:
    """The world's walls split by orientation, in (along, across) coordinates."""

    horizontal: NDArray[np.bool_]
    lo: FloatArray
    hi: FloatArray
    across: FloatArray
    side: FloatArray


@dataclass(slots=True)
class _Candidates:
    """Spine candidates before extension and truncation, one row each."""

    horizontal: list[bool] = dataclasses.field(default_factory=list)
    across: list[float] = dataclasses.field(default_factory=list)
    lo: list[float] = dataclasses.field(default_factory=list)
    hi: list[float] = dataclasses.field(default_factory=list)
    bisector: list[bool] = dataclasses.field(default_factory=list)
    walls: list[tuple[int, ...]] = dataclasses.field(default_factory=list)

    def add(
        self,
        horizontal: bool,
        across: float,
        lo: float,
        hi: float,
        bisector: bool,
        walls: tuple[int, ...],
    ) -> None:
        self.horizontal.append(horizontal)
        self.across.append(across)
        self.lo.append(lo)
        self.hi.append(hi)
        self.bisector.append(bisector)
        self.walls.append(walls)


@dataclass(frozen=True, slots=True)
class _Piece:
    """A collision-free piece of a candidate on its line."""

    horizontal: bool
    across: float
    lo: float
    hi: float
    bisector: bool
    walls: tuple[int, ...]


def _frames(world: World, tol: float) -> _Frames:
    w = world.walls
    d = w.b - w.a
    horizontal = np.abs(d[:, 1]) <= tol
    vertical = np.abs(d[:, 0]) <= tol
    oblique = ~(horizontal | vertical)
    if np.any(oblique):
        k = int(np.flatnonzero(oblique)[0])
        raise ValueError(
            f"the sensor-oriented method needs a rectilinear world; wall {k} of "
            f"{world.name!r} from {tuple(w.a[k])} to {tuple(w.b[k])} is oblique"
        )
    along = np.where(horizontal, 0, 1)
    rows = np.arange(len(w))
    a_al, b_al = w.a[rows, along], w.b[rows, along]
    across = w.a[rows, 1 - along]
    side = np.sign(w.normal[rows, 1 - along])
    return _Frames(horizontal, np.minimum(a_al, b_al), np.maximum(a_al, b_al), across, side)


def _subtract(
    lo: float, hi: float, cuts: Sequence[tuple[float, float]]
) -> list[tuple[float, float]]:
    """``[lo, hi]`` minus the union of ``cuts`` (any order, may overlap)."""
    out: list[tuple[float, float]] = []
    cur = lo
    for c0, c1 in sorted(cuts):
        if c1 <= cur:
            continue
        if c0 >= hi:
            break
        if c0 > cur:
            out.append((cur, c0))
        cur = max(cur, c1)
        if cur >= hi:
            break
    if cur < hi:
        out.append((cur, hi))
    return out


def facing_pairs(world: World, max_gap: float) -> list[FacingPair]:
    """All pairs of facing parallel walls closer than ``max_gap`` [m], with common ranges.

    Candidates come from an R-tree query per lower wall (a box ``max_gap`` deep on its free
    side); the common range is the lower envelope of the candidates (see the module
    docstring). Intervals shorter than the map's tolerance are dropped.

    Parameters
    ----------
    world
        A rectilinear world.
    max_gap
        Pairs with a gap ``>= max_gap`` are not reported [m].
    """
    if not max_gap > 0.0 or not math.isfinite(max_gap):
        raise ValueError(f"max_gap must be positive and finite, got {max_gap!r}")
    tol = _scale_tol(world)
    fr = _frames(world, tol)
    pairs: list[FacingPair] = []
    for horizontal in (True, False):
        pairs.extend(_facing_one_orientation(fr, horizontal, max_gap, tol))
    return pairs


def _facing_one_orientation(
    fr: _Frames, horizontal: bool, max_gap: float, tol: float
) -> list[FacingPair]:
    mine = fr.horizontal if horizontal else ~fr.horizontal
    lows = np.flatnonzero(mine & (fr.side > 0))
    highs = np.flatnonzero(mine & (fr.side < 0))
    if lows.size == 0 or highs.size == 0:
        return []
    # In (along, across) coordinates both orientations are the horizontal case.
    lines = shapely.linestrings(
        np.stack(
            [
                np.stack([fr.lo[highs], fr.across[highs]], axis=1),
                np.stack([fr.hi[highs], fr.across[highs]], axis=1),
            ],
            axis=1,
        )
    )
    tree = shapely.STRtree(lines)
    boxes = shapely.box(fr.lo[lows], fr.across[lows], fr.hi[lows], fr.across[lows] + max_gap)
    q_low, q_high = tree.query(boxes, predicate="intersects")
    f = lows[q_low]
    e = highs[q_high]
    gap = fr.across[e] - fr.across[f]
    overlap = np.minimum(fr.hi[e], fr.hi[f]) - np.maximum(fr.lo[e], fr.lo[f])
    keep = (gap > tol) & (gap < max_gap) & (overlap > tol)
    f, e, gap = f[keep], e[keep], gap[keep]
    order = np.lexsort((gap, f))
    f_l = f[order].tolist()
    e_l = e[order].tolist()
    g_l = gap[order].tolist()
    lo_l, hi_l = fr.lo.tolist(), fr.hi.tolist()
    out: list[FacingPair] = []
    k = 0
    n = len(f_l)
    while k < n:
        low = f_l[k]
        lo_f, hi_f = lo_l[low], hi_l[low]
        covered: list[tuple[float, float]] = []
        full = False
        while k < n and f_l[k] == low:
            # Walls on one line (within tol) do not hide each other: judge them together.
            g0 = g_l[k]
            group: list[tuple[int, float]] = []
            while k < n and f_l[k] == low and g_l[k] - g0 <= tol:
                group.append((e_l[k], g_l[k]))
                k += 1
            if full:
                continue
            added: list[tuple[float, float]] = []
            for high, g in group:
                o0, o1 = max(lo_f, lo_l[high]), min(hi_f, hi_l[high])
                vis = [(a, b) for a, b in _subtract(o0, o1, covered) if b - a > tol]
                if vis:
                    spans = tuple(Span(a, b) for a, b in vis)
                    out.append(FacingPair(low, high, horizontal, g, spans))
                added.append((o0, o1))
            covered = _union(covered + added)
            full = len(covered) == 1 and covered[0][0] <= lo_f and covered[0][1] >= hi_f
    return out


def _union(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Union of intervals as sorted disjoint intervals."""
    out: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            if b > out[-1][1]:
                out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def sensor_oriented_spines(world: World, *, r0: float, w0: float, w_min: float) -> list[Spine]:
    """The spines of the sensor-oriented method, step 1 (a)-(d) of thesis III.D.3.

    See ``docs/roadmaps.md`` for how each step is read. Every returned spine is horizontal
    or vertical, runs in the +x or +y direction, and keeps a clearance of at least ``r0``
    from every wall over its whole length.

    Parameters
    ----------
    world
        A rectilinear world.
    r0
        Robot radius (the planning radius, bumpers included) [m], > 0.
    w0
        Distance of a wall's spine from the wall [m], > r0 (the middle of the sonar range).
    w_min
        Shortest sonar range [m], > r0.

    Returns
    -------
    list[Spine]
        Spines sorted by orientation (horizontal first), line and start; ``index`` is the
        position in the list.
    """
    for label, value in (("r0", r0), ("w0", w0), ("w_min", w_min)):
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(f"{label} must be a positive finite number, got {value!r}")
    if not w_min > r0:
        raise ValueError(f"w_min ({w_min}) must exceed r0 ({r0})")
    if not w0 > r0:
        raise ValueError(f"w0 ({w0}) must exceed r0 ({r0})")
    tol = _scale_tol(world)
    fr = _frames(world, tol)
    pairs = facing_pairs(world, w_min + w0)

    # Step 1 c: which parts of the walls seed no spine, and the bisectors.
    cand = _Candidates()
    removed: dict[int, list[tuple[float, float]]] = {}
    for p in pairs:
        spans = [(s.lo, s.hi) for s in p.spans]
        if p.gap <= r0 + w0 + tol:
            removed.setdefault(p.low, []).extend(spans)
            removed.setdefault(p.high, []).extend(spans)
        if p.gap > 2.0 * r0 + tol:
            middle = 0.5 * (fr.across[p.low] + fr.across[p.high])
            for lo, hi in spans:
                cand.add(p.horizontal, float(middle), lo, hi, True, (p.low, p.high))
    # Step 1 a: each wall's spine on its seed.
    hor = fr.horizontal.tolist()
    lo_l, hi_l = fr.lo.tolist(), fr.hi.tolist()
    line = (fr.across + w0 * fr.side).tolist()
    for k in range(len(world.walls)):
        for lo, hi in _subtract(lo_l[k], hi_l[k], removed.get(k, ())):
            if hi - lo > tol:
                cand.add(hor[k], line[k], lo, hi, False, (k,))
    if not cand.lo:
        return []
    pieces = _extend_and_cut(world, cand, r0 + _MARGIN_TOLS * tol, tol)
    return _merge(pieces, tol)


def _to_world(horizontal: NDArray[np.bool_], along: FloatArray, across: FloatArray) -> FloatArray:
    return np.where(
        horizontal[:, None],
        np.stack([along, across], axis=1),
        np.stack([across, along], axis=1),
    )


def _extend_and_cut(world: World, cand: _Candidates, radius: float, tol: float) -> list[_Piece]:
    """Steps 1 b and 1 d: extend every candidate to the walls, keep the parts >= radius clear."""
    hor = np.array(cand.horizontal, dtype=bool)
    across = np.array(cand.across, dtype=float)
    lo = np.array(cand.lo, dtype=float)
    hi = np.array(cand.hi, dtype=float)
    bis = np.array(cand.bisector, dtype=bool)
    n = hor.size

    # Step 1 b: one ray from each end, outwards along the line.
    b = world.bounds
    reach = 2.0 * math.hypot(b.width, b.height) + 1.0
    origins = np.concatenate([_to_world(hor, lo, across), _to_world(hor, hi, across)])
    ang_hi = np.where(hor, 0.0, 0.5 * math.pi)
    angles = np.concatenate([ang_hi + math.pi, ang_hi])
    hits = world.ray_cast(origins, angles, reach)
    if not bool(np.all(hits.hit)):
        k = int(np.flatnonzero(~hits.hit)[0]) % n
        raise InvariantError(f"a spine's extension from {tuple(origins[k])} meets no wall")
    ext_lo = lo - hits.distance[:n]
    ext_hi = hi + hits.distance[n:]

    # Walls within the blocked radius of each extended candidate (R-tree, one bulk query).
    w = world.walls
    tree = shapely.STRtree(shapely.linestrings(np.stack([w.a, w.b], axis=1)))
    segs = shapely.linestrings(
        np.stack([_to_world(hor, ext_lo, across), _to_world(hor, ext_hi, across)], axis=1)
    )
    q_c, q_w = tree.query(segs, predicate="dwithin", distance=radius)
    # Each axis-aligned wall is a (degenerate) box [p, q] x [u, v] in the candidate's frame;
    # a point (s, c) of the line is within radius of it iff dist(s, [p, q]) < half.
    h = hor[q_c]
    ax = np.where(h, 0, 1)
    rows = np.arange(q_w.size)
    wa, wb = w.a[q_w], w.b[q_w]
    p = np.minimum(wa[rows, ax], wb[rows, ax])
    q = np.maximum(wa[rows, ax], wb[rows, ax])
    u = np.minimum(wa[rows, 1 - ax], wb[rows, 1 - ax])
    v = np.maximum(wa[rows, 1 - ax], wb[rows, 1 - ax])
    c = across[q_c]
    dc = np.maximum(np.maximum(u - c, c - v), 0.0)
    near = dc < radius
    half = np.sqrt(np.maximum(radius * radius - dc * dc, 0.0))
    b_lo, b_hi = p - half, q + half
    parallel = (v - u) <= tol
    q_c, b_lo, b_hi, parallel = q_c[near], b_lo[near], b_hi[near], parallel[near]

    # Bisectors stop for good where they come within r0 of a parallel wall.
    start = ext_lo.copy()
    stop = ext_hi.copy()
    par = parallel & bis[q_c]
    if np.any(par):
        k, l0, l1 = q_c[par], b_lo[par], b_hi[par]
        right = l1 > hi[k]
        np.minimum.at(stop, k[right], np.maximum(l0[right], hi[k[right]]))
        left = l0 < lo[k]
        np.maximum.at(start, k[left], np.minimum(l1[left], lo[k[left]]))

    order = np.lexsort((b_lo, q_c))
    owner = q_c[order].tolist()
    blo = b_lo[order].tolist()
    bhi = b_hi[order].tolist()
    start_l, stop_l = start.tolist(), stop.tolist()
    pieces: list[_Piece] = []
    j = 0
    m = len(owner)
    for k in range(n):
        cuts: list[tuple[float, float]] = []
        while j < m and owner[j] == k:
            cuts.append((blo[j], bhi[j]))
            j += 1
        for s0, s1 in _subtract(start_l[k], stop_l[k], cuts):
            if s1 - s0 > tol:
                pieces.append(
                    _Piece(
                        cand.horizontal[k],
                        cand.across[k],
                        s0,
                        s1,
                        cand.bisector[k],
                        cand.walls[k],
                    )
                )
    return pieces


def _merge(pieces: list[_Piece], tol: float) -> list[Spine]:
    """Merge collinear pieces that overlap or touch; build the spines."""
    pieces.sort(key=lambda p: (not p.horizontal, p.across, p.lo))
    spines: list[Spine] = []
    k = 0
    n = len(pieces)
    while k < n:
        first = pieces[k]
        # One line: same orientation, across coordinate within tol of the line's first piece.
        end = k
        while (
            end < n
            and pieces[end].horizontal == first.horizontal
            and pieces[end].across - first.across <= tol
        ):
            end += 1
        group = sorted(pieces[k:end], key=lambda p: p.lo)
        k = end
        cur_lo, cur_hi = group[0].lo, group[0].hi
        walls: set[int] = set(group[0].walls)
        wall_kind = not group[0].bisector
        for piece in group[1:]:
            if piece.lo <= cur_hi + tol:
                cur_hi = max(cur_hi, piece.hi)
                walls.update(piece.walls)
                wall_kind = wall_kind or not piece.bisector
                continue
            spines.append(_spine(len(spines), first, cur_lo, cur_hi, wall_kind, walls))
            cur_lo, cur_hi = piece.lo, piece.hi
            walls = set(piece.walls)
            wall_kind = not piece.bisector
        spines.append(_spine(len(spines), first, cur_lo, cur_hi, wall_kind, walls))
    return spines


def _spine(
    index: int, line: _Piece, lo: float, hi: float, wall_kind: bool, walls: set[int]
) -> Spine:
    c = line.across
    a, b = (Point(lo, c), Point(hi, c)) if line.horizontal else (Point(c, lo), Point(c, hi))
    kind = SpineKind.WALL if wall_kind else SpineKind.BISECTOR
    return Spine(index, a, b, kind, tuple(sorted(walls)))


__all__ = [
    "FacingPair",
    "Span",
    "facing_pairs",
    "sensor_oriented_spines",
]
