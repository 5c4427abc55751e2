"""Freeway spines (thesis III.D.2, the variant of Brooks' method), step 1 (a)-(f).

For every pair of walls facing each other the bisector of the pair is built, extended to
the obstacles, cut where the disc robot would touch a wall, and the intervals that lie
between the two walls are kept as freeway spines; step 2 is :mod:`.junctions`. "Facing"
is read as seeing each other with nothing in between (``facing="nearest"``: the straight
edges of the walls' Voronoi diagram, decided exactly); ``"half-planes"`` is the literal
reading. ``docs/roadmaps.md`` reads every step where figure 3.6 is lost.

Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray

from planner.geometry import Point, segment_segment_distance
from planner.roadmaps.spinenet import Spine, SpineKind
from planner.world.model import Walls, World

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

Facing = Literal["nearest", "half-planes"]
"""How facing pairs are chosen (see ``docs/roadmaps.md``)."""

Candidates = Literal["auto", "all", "rays"]
"""How candidate pairs are found (see ``docs/roadmaps.md``)."""

#: Default cap on the distance between two facing walls [m]: none (``None``, the map's
#: diagonal), as in the thesis: a cap drops the freeway of every hall wider than it. The
#: candidate search needs none to stay fast (``docs/roadmaps.md``).
DEFAULT_MAX_GAP: float | None = None

# Spines are cut this much [m] inside the exact clearance bound so rounding cannot put a
# spine end closer than r0 to a wall.
_CLEARANCE_PAD = 1e-9
# Two pieces are on one line when their directions and offsets agree to this [m].
_LINE_RESOLUTION = 1e-6
# Candidate pairs the "all" search may produce before "auto" switches to rays.
_PAIR_BUDGET = 4_000_000
# Spacing of the ray origins along each wall in the "rays" search [m].
_RAY_SPACING = 0.1
# Walls whose normals' cross product is below this count as parallel; also the tolerance
# of a unit vector's component when directions are made canonical.
_ANGLE_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class FacingPair:
    """Two walls facing each other and their bisector's line.

    Parameters
    ----------
    e1, e2
        Wall indices into ``World.walls`` (``e1 < e2``).
    origin
        A point of the bisector [m]: for parallel walls the point of the mid line beside
        the start ``a`` of ``e1``, otherwise the lines' intersection ``X``.
    heading
        Direction of the bisector [rad]; for non-parallel walls it points into the free side.
    parallel
        Whether the walls are parallel (mid line) rather than meeting at an angle.
    projections
        Positions along the bisector [m] of the projected end points
        ``(a1, b1, a2, b2)`` of ``e1`` and ``e2``.
    """

    e1: int
    e2: int
    origin: Point
    heading: float
    parallel: bool
    projections: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class FreewayPiece:
    """One freeway spine of one facing pair, before duplicates are merged (step f).

    Parameters
    ----------
    pair
        The facing pair and its bisector.
    t0, t1
        The interval along the bisector [m], ``t0 < t1``, measured from ``pair.origin``
        along ``pair.heading``.
    a, b
        Its end points [m].
    """

    pair: FacingPair
    t0: float
    t1: float
    a: Point
    b: Point


@dataclass(frozen=True, eq=False)
class _Bisectors:
    """Bisector lines of many facing pairs at once (one row per pair)."""

    e1: IntArray
    e2: IntArray
    origin: FloatArray
    u: FloatArray
    parallel: BoolArray
    proj: FloatArray  # (P, 4): a1, b1, a2, b2

    def __len__(self) -> int:
        return int(self.e1.shape[0])

    def pair(self, k: int) -> FacingPair:
        """Row ``k`` as a :class:`FacingPair`."""
        pr = self.proj[k]
        return FacingPair(
            int(self.e1[k]),
            int(self.e2[k]),
            Point(float(self.origin[k, 0]), float(self.origin[k, 1])),
            math.atan2(float(self.u[k, 1]), float(self.u[k, 0])),
            bool(self.parallel[k]),
            (float(pr[0]), float(pr[1]), float(pr[2]), float(pr[3])),
        )

    def subset(self, keep: BoolArray) -> _Bisectors:
        """The rows where ``keep`` holds."""
        return _Bisectors(
            self.e1[keep],
            self.e2[keep],
            self.origin[keep],
            self.u[keep],
            self.parallel[keep],
            self.proj[keep],
        )


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.asarray(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])


def _dot(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("...i,...i->...", u, v))


def _wall_tree(world: World) -> shapely.STRtree:
    lines = shapely.linestrings(np.stack([world.walls.a, world.walls.b], axis=1))
    return shapely.STRtree(lines)


def _query_boxes(
    tree: shapely.STRtree, a: FloatArray, b: FloatArray, margin: float | FloatArray
) -> tuple[IntArray, IntArray]:
    """``(query, wall)`` pairs: walls whose box meets the box of ``a``-``b`` grown by ``margin``.

    Every wall within ``margin`` of the segment is among them (a box test is cheaper than
    the exact distance; the callers' interval arithmetic discards the rest).
    """
    m = np.broadcast_to(np.asarray(margin, dtype=float), (a.shape[0],))
    lo = np.minimum(a, b) - m[:, None]
    hi = np.maximum(a, b) + m[:, None]
    boxes = shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
    q, w = tree.query(boxes)
    return q.astype(np.intp), w.astype(np.intp)


def _map_diagonal(world: World) -> float:
    return math.hypot(world.bounds.width, world.bounds.height)


def _ray_candidates(world: World, max_gap: float) -> tuple[IntArray, IntArray]:
    """Pairs ``(i, j)``, ``i < j``: wall ``j`` is the first one seen from a point of wall
    ``i`` along its normal or at 45 deg to it (or the other way round).

    Two walls that are each other's nearest across a point ``p`` of their bisector touch
    an empty disc around ``p``; the chord between the touching points is free, and it
    runs along ``n1`` (parallel walls) or at 45 deg to it (perpendicular walls). Rays from
    samples :data:`_RAY_SPACING` apart find every such pair whose stretch of empty discs
    is wider than the spacing.
    """
    walls = world.walls
    n = len(walls)
    count = np.ceil(walls.length / _RAY_SPACING).astype(np.intp) + 1
    owner = np.repeat(np.arange(n, dtype=np.intp), count)
    first = np.cumsum(count) - count
    frac = (np.arange(owner.size) - first[owner]) / (count[owner] - 1)
    inset = np.minimum(1e-6, 0.25 * walls.length[owner]) / walls.length[owner]
    frac = np.clip(frac, inset, 1.0 - inset)
    a, b, nrm = walls.a[owner], walls.b[owner], walls.normal[owner]
    origin = a + frac[:, None] * (b - a) + 1e-6 * nrm
    base = np.arctan2(nrm[:, 1], nrm[:, 0])
    rays_i, rays_j = [], []
    for turn in (0.0, 0.25 * math.pi, -0.25 * math.pi):
        hits = world.ray_cast(origin, base + turn, 2.0 * max_gap)
        ok = hits.hit & (hits.wall != owner)
        rays_i.append(owner[ok])
        rays_j.append(hits.wall[ok])
    i = np.concatenate(rays_i)
    j = np.concatenate(rays_j)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    pairs = np.unique(lo.astype(np.int64) * n + hi)
    return (pairs // n).astype(np.intp), (pairs % n).astype(np.intp)


def _choose_candidates(world: World, max_gap: float, candidates: Candidates) -> Candidates:
    if candidates != "auto":
        return candidates
    n = len(world.walls)
    area = max(world.bounds.width * world.bounds.height, 1e-9)
    # Walls spread evenly: each meets about n / area * (2 max_gap)^2 boxes of others.
    expected = n * n / area * (2.0 * max_gap) ** 2
    return "all" if expected <= _PAIR_BUDGET else "rays"


def _facing_pairs(
    world: World,
    tree: shapely.STRtree,
    max_gap: float,
    facing: Facing,
    candidates: Candidates = "all",
) -> _Bisectors:
    """Candidate pairs within ``max_gap`` that face each other, with their bisectors."""
    walls = world.walls
    if _choose_candidates(world, max_gap, candidates) == "rays":
        i, j = _ray_candidates(world, max_gap)
    else:
        i, j = _query_boxes(tree, walls.a, walls.b, max_gap)
        keep = i < j
        i, j = i[keep].astype(np.intp), j[keep].astype(np.intp)
    a1, b1, n1 = walls.a[i], walls.b[i], walls.normal[i]
    a2, b2, n2 = walls.a[j], walls.b[j], walls.normal[j]
    scale = max(1.0, float(np.abs(walls.a).max()))
    tol = 1e-9 * scale
    sin12 = _cross(n1, n2)
    cos12 = _dot(n1, n2)
    parallel = np.abs(sin12) <= _ANGLE_EPS
    # Each wall in the other's closed free half-plane.
    side2 = np.minimum(_dot(a2 - a1, n1), _dot(b2 - a1, n1))
    side1 = np.minimum(_dot(a1 - a2, n2), _dot(b1 - a2, n2))
    gap = _dot(a2 - a1, n1)
    facing_par = parallel & (cos12 < 0.0) & (gap > tol)
    facing_ang = ~parallel & (side1 >= -tol) & (side2 >= -tol)
    ok = facing_par | facing_ang
    ok[ok] = segment_segment_distance(a1[ok], b1[ok], a2[ok], b2[ok]) <= max_gap
    i, j, parallel, gap = i[ok], j[ok], parallel[ok], gap[ok]
    a1, b1, n1, a2, b2, n2 = a1[ok], b1[ok], n1[ok], a2[ok], b2[ok], n2[ok]

    d1 = (b1 - a1) / walls.length[i][:, None]
    # Parallel: mid line directed like e1. Angle: ray from X along n1 + n2.
    origin_par = a1 + 0.5 * gap[:, None] * n1
    denom = np.where(parallel, 1.0, _dot(d1, n2))
    s = _dot(a2 - a1, n2) / denom
    origin_ang = a1 + s[:, None] * d1
    nsum = n1 + n2
    norm = np.hypot(nsum[:, 0], nsum[:, 1])
    u_ang = nsum / np.where(norm > 0.0, norm, 1.0)[:, None]
    origin = np.where(parallel[:, None], origin_par, origin_ang)
    u = np.where(parallel[:, None], d1, u_ang)
    verts = np.stack([a1, b1, a2, b2], axis=1)
    proj = _dot(verts - origin[:, None, :], u[:, None, :])
    # Vertices of a non-parallel pair project on the free ray (t >= 0) up to rounding.
    proj = np.where(parallel[:, None], proj, np.maximum(proj, 0.0))
    found = _Bisectors(i, j, origin, u, parallel, proj)
    if facing == "nearest":
        found = found.subset(_nearest_neighbours(world, tree, found, gap, tol))
    return found


def _nearest_neighbours(
    world: World, tree: shapely.STRtree, bis: _Bisectors, gap: FloatArray, tol: float
) -> BoolArray:
    """Which pairs have a point of their bisector whose nearest walls are both of them.

    On the bisector, where the feet of the point on both walls fall inside the walls
    (the interval ``I``), the distance to both is ``D(t) = r + c t`` (``r = g / 2, c = 0``
    for parallel walls, ``r = 0, c = sin`` of half the angle otherwise). Another wall is
    nearer on one open interval of ``t`` (a convex distance below an affine bound); the
    pair are neighbours when those intervals leave some of ``I`` uncovered. Ties do not
    count as nearer.
    """
    walls = world.walls
    p = len(bis)
    if p == 0:
        return np.zeros(0, dtype=bool)
    e1, e2, o, u = bis.e1, bis.e2, bis.origin, bis.u
    zero = np.zeros(p)
    s1, f1 = _slab(
        _dot(o - walls.a[e1], _unit_dir(walls, e1)),
        _dot(u, _unit_dir(walls, e1)),
        zero,
        walls.length[e1],
    )
    s2, f2 = _slab(
        _dot(o - walls.a[e2], _unit_dir(walls, e2)),
        _dot(u, _unit_dir(walls, e2)),
        zero,
        walls.length[e2],
    )
    i0 = np.maximum(s1, s2)
    i1 = np.minimum(f1, f2)
    i0 = np.where(bis.parallel, i0, np.maximum(i0, 0.0))
    r = np.where(bis.parallel, 0.5 * gap, 0.0)
    c = np.where(bis.parallel, 0.0, _dot(u, walls.normal[e1]))
    ok = i1 >= i0 - tol
    idx = np.flatnonzero(ok)
    idx = idx[~_surely_blocked(world, o[idx], u[idx], i0[idx], i1[idx], r[idx], c[idx], tol)]
    if idx.size == 0:
        return ok
    reach = r[idx] + c[idx] * i1[idx] + 2.0 * tol
    k, wall = _query_boxes(
        tree, o[idx] + i0[idx, None] * u[idx], o[idx] + i1[idx, None] * u[idx], reach
    )
    k = idx[k.astype(np.intp)]
    wall = wall.astype(np.intp)
    other = (wall != e1[k]) & (wall != e2[k])
    k, wall = k[other], wall[other]
    s, e = _line_cone_intervals(o[k], u[k], walls.a[wall], walls.b[wall], r[k] - tol, c[k])
    real = (s < e) & (e > i0[k] - tol) & (s < i1[k] + tol)
    k, s, e = k[real], s[real], e[real]
    owner = np.concatenate([k, idx, idx])
    start = np.concatenate([s, i0[idx] - 1.0, i1[idx] + tol])
    end = np.concatenate([e, i0[idx] - tol, i1[idx] + 1.0])
    g_owner, _, _ = _clear_gaps(owner, start, end)
    keep = np.zeros(p, dtype=bool)
    keep[g_owner] = True
    return keep


def _surely_blocked(
    world: World,
    o: FloatArray,
    u: FloatArray,
    i0: FloatArray,
    i1: FloatArray,
    r: FloatArray,
    c: FloatArray,
    tol: float,
) -> BoolArray:
    """Pairs whose walls are nowhere both nearest, shown by samples (a cheap first pass).

    ``f(t) = D(t) - clearance(t) >= 0`` is 2-Lipschitz in ``t`` (both terms are
    1-Lipschitz), so ``f > h`` at samples spaced ``h`` apart, the ends of ``I`` included,
    proves ``f > 0`` on all of ``I``. Pairs not proven blocked get the exact test.
    """
    length = np.maximum(i1 - i0, 0.0)
    # About 2 samples per D of length (most blocked pairs are far from a tie), at most 65.
    d_mid = r + c * 0.5 * (i0 + i1)
    count = np.clip(np.ceil(2.0 * length / np.maximum(d_mid, tol)), 1, 64).astype(np.intp) + 1
    owner = np.repeat(np.arange(o.shape[0], dtype=np.intp), count)
    first = np.cumsum(count) - count
    step = (np.arange(owner.size) - first[owner]) / (count[owner] - 1)
    t = i0[owner] + step * length[owner]
    pts = o[owner] + t[:, None] * u[owner]
    f = r[owner] + c[owner] * t - world.distance(pts)
    h = length / (count - 1)
    low = f <= h[owner] + tol
    return np.asarray(np.bincount(owner, weights=low, minlength=o.shape[0]) == 0)


def _unit_dir(walls: Walls, index: IntArray) -> FloatArray:
    return np.asarray((walls.b[index] - walls.a[index]) / walls.length[index][:, None])


def _halfline(k: FloatArray, m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The interval ``{t : k t < m}`` as ``(start, end)``; empty comes back start > end."""
    inf = np.full(np.broadcast(k, m).shape, np.inf)
    moving = np.abs(k) > 1e-15
    safe = np.where(moving, k, 1.0)
    root = m / safe
    start = np.where(moving & (k < 0.0), root, np.where(moving | (m > 0.0), -inf, inf))
    end = np.where(moving & (k > 0.0), root, np.where(moving | (m > 0.0), inf, -inf))
    return start, end


def _slab(
    c0: FloatArray, c1: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The interval ``{t : lo <= c0 + t c1 <= hi}`` as ``(start, end)``."""
    s1, e1 = _halfline(-c1, c0 - lo)
    s2, e2 = _halfline(c1, hi - c0)
    return np.maximum(s1, s2), np.minimum(e1, e2)


def _line_cone_intervals(
    o: FloatArray, u: FloatArray, a: FloatArray, b: FloatArray, r: FloatArray, c: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``(start, end)`` of ``{t >= t_min : dist(o + t u, [a, b]) < r + c t}`` per row.

    ``0 <= c < 1``; ``t_min = -r / c`` where ``c > 0`` (the bound must not be negative),
    ``-inf`` otherwise. With ``c = 0`` this is the line's chord through the stadium of
    radius ``r`` around the segment. The set is convex (a convex function below an
    affine one), so it is the hull of its parts in the segment's band and in the discs of
    its two end points. Empty sets come back with ``start > end``.
    """
    e = b - a
    length = np.hypot(e[:, 0], e[:, 1])
    ew = e / length[:, None]
    nw = np.stack([-ew[:, 1], ew[:, 0]], axis=1)
    w = o - a
    t_min = np.where(c > 0.0, -r / np.where(c > 0.0, c, 1.0), -np.inf)
    # Band: foot inside the segment and |across| < r + c t.
    s_al, e_al = _slab(_dot(w, ew), _dot(u, ew), np.zeros_like(length), length)
    wn, un = _dot(w, nw), _dot(u, nw)
    s_1, e_1 = _halfline(un - c, r - wn)
    s_2, e_2 = _halfline(-un - c, r + wn)
    start = np.maximum.reduce([s_al, s_1, s_2, t_min])
    end = np.minimum.reduce([e_al, e_1, e_2])
    quad = 1.0 - c * c
    for p in (a, b):
        wc = o - p
        half_b = _dot(u, wc) - r * c
        cc = _dot(wc, wc) - r * r
        disc = half_b * half_b - quad * cc
        hit = disc > 0.0
        root = np.sqrt(np.where(hit, disc, 0.0))
        t0 = np.maximum((-half_b - root) / quad, t_min)
        t1 = (-half_b + root) / quad
        hit &= t1 > t0
        empty = start > end
        start = np.where(hit, np.where(empty, t0, np.minimum(start, t0)), start)
        end = np.where(hit, np.where(empty, t1, np.maximum(end, t1)), end)
    return start, end


def _clear_gaps(
    owner: IntArray, start: FloatArray, end: FloatArray
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Gaps between the blocked intervals of each owner (vectorised sweep).

    Every owner must have sentinel intervals bounding its window on both sides, so each
    gap lies between two consecutive intervals of one owner. The running maximum of the
    ends is taken on integer keys ``owner * N + rank(end)`` so that it is exact and
    restarts with every owner.
    """
    order = np.lexsort((start, owner))
    owner, start, end = owner[order], start[order], end[order]
    n = end.size
    by_end = np.argsort(end, kind="stable")
    rank = np.empty(n, dtype=np.int64)
    rank[by_end] = np.arange(n, dtype=np.int64)
    key = owner.astype(np.int64) * n + rank
    best = np.maximum.accumulate(key)
    reach = end[by_end[best - owner.astype(np.int64) * n]]
    same = owner[1:] == owner[:-1]
    g0, g1 = reach[:-1], start[1:]
    gap = same & (g1 > g0)
    return owner[:-1][gap], g0[gap], g1[gap]


def _checked_gap(world: World, max_gap: float | None) -> float:
    gap = _map_diagonal(world) if max_gap is None else max_gap
    if not (math.isfinite(gap) and gap > 0.0):
        raise ValueError(f"max_gap must be a positive finite number [m] or None, got {max_gap!r}")
    return gap


def _checked_facing(facing: str) -> Facing:
    if facing == "nearest":
        return "nearest"
    if facing == "half-planes":
        return "half-planes"
    raise ValueError(f"facing must be 'nearest' or 'half-planes', got {facing!r}")


def _checked_candidates(candidates: str) -> Candidates:
    if candidates == "auto":
        return "auto"
    if candidates == "all":
        return "all"
    if candidates == "rays":
        return "rays"
    raise ValueError(f"candidates must be 'auto', 'all' or 'rays', got {candidates!r}")


def facing_pairs(
    world: World,
    *,
    max_gap: float | None = DEFAULT_MAX_GAP,
    facing: Facing = "nearest",
    candidates: Candidates = "auto",
) -> list[FacingPair]:
    """The pairs of walls facing each other (step 1a) and their bisectors.

    Parameters
    ----------
    world
        The map's free space.
    max_gap
        Largest distance between two facing walls considered [m]; ``None`` for every pair.
    facing
        ``"nearest"`` (default): walls that are each other's nearest across some point of
        their bisector; ``"half-planes"``: every pair in each other's free half-plane.
    candidates
        ``"all"``: every pair of walls whose boxes come within ``max_gap``; ``"rays"``:
        pairs seen from one another along a normal or at 45 deg to it; ``"auto"``
        (default): ``"all"`` unless the map is so dense that it would produce more than
        a few million pairs.

    Returns
    -------
    list[FacingPair]
        Ordered by ``(e1, e2)``.
    """
    tree = _wall_tree(world)
    bis = _facing_pairs(
        world,
        tree,
        _checked_gap(world, max_gap),
        _checked_facing(facing),
        _checked_candidates(candidates),
    )
    pairs = [bis.pair(k) for k in range(len(bis))]
    return sorted(pairs, key=lambda fp: (fp.e1, fp.e2))


def freeway_pieces(
    world: World,
    *,
    r0: float,
    max_gap: float | None = DEFAULT_MAX_GAP,
    facing: Facing = "nearest",
    candidates: Candidates = "auto",
) -> list[FreewayPiece]:
    """Freeway spines of every facing pair, one piece per pair and interval (step 1 a-f).

    Parameters
    ----------
    world
        The map's free space.
    r0
        Clearance every spine keeps from every wall [m] (the robot's planning radius).
    max_gap
        Largest distance between two facing walls considered [m]; ``None`` for every pair.
    facing, candidates
        Which pairs face each other and how they are found, see :func:`facing_pairs`.

    Returns
    -------
    list[FreewayPiece]
        Pieces ordered by pair then position; pieces of different pairs may coincide.
    """
    if not (math.isfinite(r0) and r0 > 0.0):
        raise ValueError(f"r0 must be a positive finite number [m], got {r0!r}")
    diagonal = _map_diagonal(world)
    tree = _wall_tree(world)
    bis = _facing_pairs(
        world,
        tree,
        _checked_gap(world, max_gap),
        _checked_facing(facing),
        _checked_candidates(candidates),
    )
    p = len(bis)
    if p == 0:
        return []
    r_cut = r0 + _CLEARANCE_PAD
    t_lo = bis.proj.min(axis=1)
    t_hi = bis.proj.max(axis=1)
    o, u = bis.origin, bis.u
    q_lo = o + t_lo[:, None] * u
    q_hi = o + t_hi[:, None] * u
    reach = 2.0 * diagonal + 1.0
    heading = np.arctan2(u[:, 1], u[:, 0])

    # Step b: extend each clear end of the span to the first wall along the bisector.
    def extension(q: FloatArray, angle: FloatArray) -> FloatArray:
        ext = np.zeros(p)
        clear = world.is_clear(q, r_cut)
        idx = np.flatnonzero(clear)
        if idx.size:
            hits = world.ray_cast(q[idx], angle[idx], reach)
            ext[idx] = hits.distance
        return ext

    w1 = t_hi + extension(q_hi, heading)
    w0 = t_lo - extension(q_lo, heading + math.pi)
    w0 = np.where(bis.parallel, w0, np.maximum(w0, 0.0))

    # Step e: every wall within r0 of the window blocks one chord of it.
    pa = o + w0[:, None] * u
    pb = o + w1[:, None] * u
    k, wall = _query_boxes(tree, pa, pb, r_cut * (1.0 + 1e-9))
    k, wall = k.astype(np.intp), wall.astype(np.intp)
    zero = np.zeros(k.size)
    s, e = _line_cone_intervals(
        o[k], u[k], world.walls.a[wall], world.walls.b[wall], zero + r_cut, zero
    )
    real = (s < e) & (e > w0[k]) & (s < w1[k])
    k, s, e = k[real], s[real], e[real]
    # Sentinels close every window on both sides.
    span = w1 - w0 + 1.0
    ids = np.arange(p, dtype=np.intp)
    owner = np.concatenate([k, ids, ids])
    start = np.concatenate([s, w0 - span, w1])
    end = np.concatenate([e, w0, w1 + span])
    g_owner, g0, g1 = _clear_gaps(owner, start, end)

    # Keep the clear intervals that meet the span of the projected vertices, in free space.
    tol = 1e-9 * max(1.0, diagonal)
    meets = (g1 - g0 > tol) & (g1 >= t_lo[g_owner] - tol) & (g0 <= t_hi[g_owner] + tol)
    g_owner, g0, g1 = g_owner[meets], g0[meets], g1[meets]
    uu = u[g_owner]
    mid = o[g_owner] + (0.5 * (g0 + g1))[:, None] * uu
    free = world.contains(mid) if g_owner.size else np.zeros(0, dtype=bool)
    g_owner, g0, g1, mid, uu = g_owner[free], g0[free], g1[free], mid[free], uu[free]

    # Step d: the obstacles cut the extended bisector into intervals; the one holding this
    # clear interval must hold a projected vertex of each wall.
    if g_owner.size:
        ang = np.arctan2(uu[:, 1], uu[:, 0])
        fwd = world.ray_cast(mid, ang, reach).distance
        bwd = world.ray_cast(mid, ang + math.pi, reach).distance
        tm = 0.5 * (g0 + g1)
        f0, f1 = tm - bwd, tm + fwd
        proj = bis.proj[g_owner]
        inside = (proj >= f0[:, None] - tol) & (proj <= f1[:, None] + tol)
        both = (inside[:, 0] | inside[:, 1]) & (inside[:, 2] | inside[:, 3])
        g_owner, g0, g1 = g_owner[both], g0[both], g1[both]

    pairs: dict[int, FacingPair] = {}
    pieces: list[FreewayPiece] = []
    for kk, t0, t1 in zip(g_owner.tolist(), g0.tolist(), g1.tolist(), strict=True):
        pair = pairs.get(kk)
        if pair is None:
            pair = pairs[kk] = bis.pair(kk)
        ox, oy, ux, uy = o[kk, 0], o[kk, 1], u[kk, 0], u[kk, 1]
        a = Point(float(ox + t0 * ux), float(oy + t0 * uy))
        b = Point(float(ox + t1 * ux), float(oy + t1 * uy))
        pieces.append(FreewayPiece(pair, float(t0), float(t1), a, b))
    return pieces


def merge_pieces(pieces: list[FreewayPiece]) -> list[Spine]:
    """Merge collinear pieces that overlap or touch into spines (kind FREEWAY).

    Each spine runs in its line's canonical direction (positive x, or positive y for
    vertical lines) and lists every wall of the pieces it merges, ascending.
    """
    groups: dict[tuple[int, int, int], list[tuple[float, float, Point, Point, set[int]]]] = {}
    for piece in pieces:
        dx, dy = piece.b.x - piece.a.x, piece.b.y - piece.a.y
        length = math.hypot(dx, dy)
        ux, uy = dx / length, dy / length
        a, b = piece.a, piece.b
        if ux < -_ANGLE_EPS or (abs(ux) <= _ANGLE_EPS and uy < 0.0):
            ux, uy, a, b = -ux, -uy, b, a
        offset = ux * a.y - uy * a.x
        key = (
            round(ux / _LINE_RESOLUTION),
            round(uy / _LINE_RESOLUTION),
            round(offset / _LINE_RESOLUTION),
        )
        s0 = ux * a.x + uy * a.y
        walls = {piece.pair.e1, piece.pair.e2}
        groups.setdefault(key, []).append((s0, s0 + length, a, b, walls))
    spines: list[Spine] = []
    for key in sorted(groups):
        items = sorted(groups[key], key=lambda it: it[0])
        _, cur_s1, cur_a, cur_b, cur_w = items[0]
        merged: list[tuple[Point, Point, set[int]]] = []
        for s0, s1, a, b, walls in items[1:]:
            if s0 <= cur_s1 + _LINE_RESOLUTION:
                if s1 > cur_s1:
                    cur_s1, cur_b = s1, b
                cur_w = cur_w | walls
            else:
                merged.append((cur_a, cur_b, cur_w))
                cur_s1, cur_a, cur_b, cur_w = s1, a, b, walls
        merged.append((cur_a, cur_b, cur_w))
        for a, b, walls in merged:
            spines.append(Spine(len(spines), a, b, SpineKind.FREEWAY, tuple(sorted(walls))))
    return spines


def freeway_spines(
    world: World,
    *,
    r0: float,
    max_gap: float | None = DEFAULT_MAX_GAP,
    facing: Facing = "nearest",
    candidates: Candidates = "auto",
) -> list[Spine]:
    """The freeway spines of a map (thesis III.D.2 step 1), duplicates merged.

    Parameters
    ----------
    world
        The map's free space.
    r0
        Clearance every spine keeps from every wall [m] (the robot's planning radius).
    max_gap
        Largest distance between two facing walls considered [m] (see the module
        docstring); ``None`` for every pair, as in the thesis.
    facing, candidates
        Which pairs face each other and how they are found, see :func:`facing_pairs`.

    Returns
    -------
    list[Spine]
        Spines of kind :attr:`SpineKind.FREEWAY`, indexed by position; each keeps
        clearance >= r0 over its whole length and runs at 0, 90 or +-45 deg in a
        rectilinear map.
    """
    pieces = freeway_pieces(world, r0=r0, max_gap=max_gap, facing=facing, candidates=candidates)
    return merge_pieces(pieces)


__all__ = [
    "DEFAULT_MAX_GAP",
    "Candidates",
    "Facing",
    "FacingPair",
    "FreewayPiece",
    "facing_pairs",
    "freeway_pieces",
    "freeway_spines",
    "merge_pieces",
]
