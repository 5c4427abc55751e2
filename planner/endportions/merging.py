"""Procedure Merge and Procedure Diverge (thesis VI.C to VI.E).

The search over levels of maneuvers for one configuration and many directed spines: per
(arc, side) pair the largest feasible merging deflection whose construction passes its
checks (the limited solution range of VI.C.2, descended from ``alpha`` close to 180 deg),
step 6.4's search for a smooth merge (its departure driven as spirals, or its arc joined
to the line by a half-spiral; ours: below beta, with the least final spiral of its turn,
where nothing fits from beta up), and step 10's
selection (fewest backward arcs, fewest stops that are not cusps, fewest arcs, shortest,
larger ``alpha``), with lower bounds of the selection key so that candidates that cannot
come first are never built. Beside the levels' candidates, the rest joins of
:mod:`planner.endportions.restjoin` (ours) where a level gives a spine none or one that
stops on the way.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import partial
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from planner import parallel
from planner.curves.path import Line, Piece
from planner.curves.spiral import ALPHA_MAX
from planner.endportions import kernels, restjoin
from planner.endportions.candidates import (
    DivergeCandidate,
    EndReason,
    Entry,
    MergeCandidate,
    NoCandidate,
    _pieces_length,
)
from planner.endportions.construction import (
    _CHAIN_TOL,
    _SCREEN_CODES,
    ALPHA_CAP,
    ON_SPINE_TOL,
    TWO_PI,
    _alpha_grid,
    _assemble,
    _build,
    _Context,
    _d_of,
    _Frame,
    _frame,
    _Geometry,
    _geometry,
    _join_geometry,
    _low_turn_grid,
    _mode_name,
    _nonstop,
    _passes,
    _selection_key,
    _smooth_geometry,
    _Targets,
    _valid,
)
from planner.endportions.maneuvers import _MIN_LENGTH, DEFAULT_MAX_MANEUVERS, ManeuverArc, Maneuvers
from planner.endportions.reversal import invert_pieces
from planner.endportions.triples import (
    _ALPHA_TOL,
    _BOUND_SLACK,
    _MAX_TRIES,
    _SPLIT_K,
    _first_orders,
    _level_pairs,
    _Orders,
    _Pairs,
    _Screen,
    _screen,
    _screen_pairs,
    _triple_of,
)
from planner.errors import InvariantError
from planner.geometry import (
    FloatArray,
    Pose,
    point_segment_distance,
    wrap_angle,
)
from planner.limits import Limits
from planner.roadmaps.spinenet import Spine
from planner.world.model import World

_T = TypeVar("_T")


#: Resolution of the largest alpha that passes the exact checks [rad].
_PASS_TOL = 1e-4


#: Length of the lead-in of a configuration on its spine [m].
ON_SPINE_LEAD = 1e-3


#: Candidates of one spine whose compiled lengths differ by no more than this [m] are
#: ordered on their assembled lengths (the compiled ones agree with them to rounding).
_KEY_TOL = 1e-9


#: Largest gap between a candidate's compiled and assembled lengths before it is a bug [m].
_KEY_CHECK = 1e-7


def _descending(arc: ManeuverArc, fr: _Frame, sigma: int, grid: FloatArray,
                mask_of: Callable[[_Geometry], NDArray[np.bool_]], t_lo: float, t_hi: float,
                extra: Sequence[float],
                geometry: Callable[[FloatArray], _Geometry] | None = None,
                max_tries: int = _MAX_TRIES) -> list[float]:
    """Alphas to try, largest first: the exact top of the feasible set, the feasible grid
    points below it (spread over the range when there are more than ``max_tries``, at
    least 5) and ``extra`` ones.

    ``mask_of`` maps a :class:`_Geometry` to the boolean feasibility of its alphas;
    ``geometry`` gives the constructions of some alphas (default: the arc's merges,
    :func:`_geometry`).
    """
    def feasible(alphas: FloatArray) -> NDArray[np.bool_]:
        g = (_geometry(arc, fr, sigma, alphas, t_lo, t_hi) if geometry is None
             else geometry(alphas))
        return np.asarray(g.ok & mask_of(g))

    ok = feasible(grid)
    order: list[float] = []
    if ok.any():
        first = int(np.argmax(ok))
        lo_ok = float(grid[first])
        if first > 0:
            # The boundary of the range between the last infeasible and the first feasible
            # grid point (geometry only), by a search that splits the bracket into
            # _SPLIT_K parts per round, as the compiled descents do.
            hi_bad = float(grid[first - 1])
            while hi_bad - lo_ok > _ALPHA_TOL:
                sub = np.linspace(hi_bad, lo_ok, _SPLIT_K + 1)[1:-1]
                k_ok = feasible(sub)
                if k_ok.any():
                    j = int(np.argmax(k_ok))
                    lo_ok = float(sub[j])
                    if j > 0:
                        hi_bad = float(sub[j - 1])
                else:
                    hi_bad = float(sub[-1])
        order.append(lo_ok)
        order.extend(float(a) for a in grid[ok] if a < lo_ok)
    if extra:
        good = feasible(np.array(extra, dtype=float))
        order.extend(a for a, k in zip(extra, good, strict=True) if k)
    order = sorted(set(order), reverse=True)
    if len(order) > max_tries:
        # The first few (closest to the projection), then spread evenly over the range.
        idx = np.unique(
            np.concatenate([np.arange(4), np.linspace(4, len(order) - 1, max_tries - 4)])
        ).astype(int)
        order = [order[k] for k in idx]
    return order


def _first_passing(
    order: Sequence[float],
    attempt: Callable[[float], _T | None],
    accept: Callable[[_T | None], bool],
) -> _T | None:
    """The construction at the largest alpha of ``order`` that ``accept`` takes.

    ``order`` descends and may skip alphas (see :func:`_descending`); between the first
    accepted alpha and the rejected one tried just before it the boundary is found by
    bisection to :data:`_PASS_TOL`, so that the result is (close to) the largest passing
    alpha even where the tries are spread out.
    """
    rejected: float | None = None
    for a in order:
        cand = attempt(a)
        if not accept(cand):
            rejected = a
            continue
        if rejected is not None:
            lo, hi = a, rejected
            while hi - lo > _PASS_TOL:
                mid = 0.5 * (lo + hi)
                trial = attempt(mid)
                if accept(trial):
                    lo, cand = mid, trial
                else:
                    hi = mid
        return cand
    return None


def _range_candidate(ctx: _Context, arc: ManeuverArc, fr: _Frame, sigma: int,
                     spine: Spine, forward: bool, *, first_order: Sequence[float] | None = None,
                     blocked: dict[float, str] | None = None) -> MergeCandidate | None:
    """The largest-deflection construction of one limited solution range that passes.

    ``first_order`` (the tries of the first descent, from :func:`_first_orders`) and
    ``blocked`` (tries known to fail, from :func:`_screen_pairs`) skip work already done
    for all pairs of a level at once.
    """
    r = arc.radius
    c = arc.centre
    z_c = float((c - fr.e0) @ fr.n)
    t_c = float((c - fr.e0) @ fr.u)
    t_lo = max(0.0, t_c - r)
    t_hi = fr.length
    if t_lo > t_hi or ctx.beta > ALPHA_CAP:
        return None
    extra = []
    # alpha with q = start of the arc (no departure turn; step 6.3's p = q).
    a0 = float(np.mod(-sigma * (arc.start.theta - fr.phi), TWO_PI))
    if ctx.beta <= a0 <= ALPHA_CAP:
        extra.append(a0)
    mode = _mode_name(z_c, r, arc.mode)
    if blocked is None:
        blocked = {}

    def screen(order: Sequence[float]) -> list[float]:
        blocked.update(_screen(ctx, arc, fr, sigma, [a for a in order if a not in blocked]))
        return list(order)

    gargs = (float(r), float(c[0]), float(c[1]), float(arc.mode), float(arc.direction),
             float(arc.start.theta), float(arc.extent), float(sigma), float(t_lo),
             float(fr.phi), float(fr.e0[0]), float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]),
             float(fr.n[0]), float(fr.n[1]), float(t_hi))

    def geo(a: float) -> tuple[float, float, float, float, float, float, bool]:
        # _geometry of one alpha, without the arrays.
        return kernels.merge_point(*gargs, a)

    def attempt(a: float) -> MergeCandidate | None:
        why = blocked.get(a)
        if why:
            ctx.fail(why)
            return None
        psi, qx, qy, lam, t, delta, ok = geo(a)
        if not ok:
            return None
        return _build(ctx, arc, fr, sigma, a, psi, np.array([qx, qy]), lam, t, delta, spine,
                      forward, mode)

    def made(a: float, departure_clear: bool | None = None) -> MergeCandidate:
        psi, qx, qy, lam, t, delta, _ = geo(a)
        return _assemble(ctx, arc, fr, sigma, a, psi, np.array([qx, qy]), lam, t, delta,
                         spine, forward, mode, departure_clear)

    kdot = ctx.limits.kappa_dot_max

    def smooth_geo(a: float) -> tuple[float, float, float, float, float, float, bool]:
        st = arc.start
        return kernels.smooth_point(float(r), float(c[0]), float(c[1]), float(arc.mode),
                                    float(st.theta), float(st.x), float(st.y), float(sigma),
                                    float(t_lo), float(fr.phi), float(fr.e0[0]),
                                    float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]),
                                    float(fr.n[0]), float(fr.n[1]), float(t_hi), a,
                                    ctx.beta, kdot, _MIN_LENGTH)

    def made_smooth(a: float) -> MergeCandidate:
        psi, qx, qy, lam, t, delta, _ = smooth_geo(a)
        return _assemble(ctx, arc, fr, sigma, a, psi, np.array([qx, qy]), lam, t, delta,
                         spine, forward, mode, smooth=True)

    def attempt_smooth(a: float) -> MergeCandidate | None:
        psi, qx, qy, lam, t, delta, ok = smooth_geo(a)
        if not ok:
            return None
        q = np.array([qx, qy])
        if not _passes(ctx, arc, sigma, a, psi, q, lam):
            return None
        if delta * r > _MIN_LENGTH and not ctx.departure_count(arc, delta):
            return None
        return _assemble(ctx, arc, fr, sigma, a, psi, q, lam, t, delta, spine, forward, mode,
                         smooth=True)

    def join_geo(a: float) -> tuple[float, float, float, float, float, float, bool]:
        return kernels.join_point(float(r), float(c[0]), float(c[1]), float(arc.mode),
                                  float(arc.start.theta), float(arc.extent), float(sigma),
                                  float(t_lo), float(fr.phi), float(fr.e0[0]),
                                  float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]),
                                  float(fr.n[0]), float(fr.n[1]), float(t_hi), a, kdot,
                                  ALPHA_MAX, ctx.beta)

    def made_joined(a: float) -> MergeCandidate:
        psi, qx, qy, lam, t, delta, _ = join_geo(a)
        return _assemble(ctx, arc, fr, sigma, a, psi, np.array([qx, qy]), lam, t, delta,
                         spine, forward, mode, joined=True)

    def attempt_joined(a: float) -> MergeCandidate | None:
        psi, qx, qy, lam, t, delta, ok = join_geo(a)
        if not ok:
            return None
        q = np.array([qx, qy])
        if not _passes(ctx, arc, sigma, a, psi, q, lam):
            return None
        if not ctx.join_clear(arc, q, psi):
            return None
        return _assemble(ctx, arc, fr, sigma, a, psi, q, lam, t, delta, spine, forward, mode,
                         joined=True)

    def anything(g: _Geometry) -> NDArray[np.bool_]:
        return np.ones(g.alpha.shape, dtype=bool)

    def passes(c: MergeCandidate | None) -> bool:
        return c is not None

    if first_order is None:
        first_order = screen(_descending(arc, fr, sigma, _alpha_grid(ctx.beta), anything,
                                         t_lo, t_hi, extra))
    if ctx.fast:
        # The deflections alone decide (kernels.range_search: the first descent, then
        # step 6.4 where the merge would stop at q); only the chosen merge is assembled.
        codes = np.array([_SCREEN_CODES.get(blocked.get(a, "?"), kernels.UNDECIDED)
                          for a in first_order], dtype=np.int64)
        lw, walls = ctx.local, ctx.world.walls
        if lw is None:
            raise ValueError("the fast search needs the local walls")
        k_top, k_better, k_joined, n_line, n_spiral, status = kernels.range_search(
            *gargs, float(arc.start.x), float(arc.start.y),
            np.array(first_order, dtype=float), codes, lw.a, lw.b, lw.px, lw.py, lw.cover,
            walls.a, walls.b, ctx.limits.r0, _MIN_LENGTH, ctx.beta, ALPHA_MAX, kdot,
            _alpha_grid(ctx.beta), _ALPHA_TOL, _SPLIT_K, _MAX_TRIES, _PASS_TOL)
        if status == kernels.UNANSWERED:
            raise InvariantError(f"merge checks from {arc.start}: all the walls do not "
                                 "cover a construction")
        for what, count in (("tangent line", n_line), ("final spiral", n_spiral)):
            if count:
                ctx.failures[what] = ctx.failures.get(what, 0) + count
        if math.isnan(k_top):
            return None
        ways = []
        if not math.isnan(k_better):
            ways.append(made_smooth(k_better))
        if not math.isnan(k_joined):
            ways.append(made_joined(k_joined))
        return min(ways, key=_selection_key) if ways else made(k_top)
    stopping = _first_passing(first_order, attempt, passes)
    if stopping is None or arc.direction < 0 or _nonstop(stopping, arc):
        return stopping
    # Step 6.4: the robot would stop at q. Look for the largest alpha whose smooth merge
    # passes (its departure driven as spirals: docs/endportions.md), and for the largest
    # whose joined merge does (the arc, then a half-spiral onto the line), each over its
    # own range: both move q, so their S1 is not the arc's at the same alpha.
    top = stopping.merge_deflection

    def up_to_top(g: _Geometry) -> NDArray[np.bool_]:
        return np.asarray(g.alpha <= top)

    def above_top(g: _Geometry) -> NDArray[np.bool_]:
        return np.asarray(g.alpha > top)

    def smooth_geometry(alphas: FloatArray) -> _Geometry:
        return _smooth_geometry(arc, fr, sigma, alphas, t_lo, t_hi, ctx.beta, kdot)

    def join_geometry(alphas: FloatArray) -> _Geometry:
        return _join_geometry(arc, fr, sigma, alphas, t_lo, t_hi, ctx.beta, kdot)

    def highest_range_first(geometry: Callable[[FloatArray], _Geometry],
                     attempt: Callable[[float], MergeCandidate | None]
                     ) -> MergeCandidate | None:
        # From beta up to top first; below beta (the least final spirals) only when none
        # passes; above top only when none passes below it.
        for grid, tries, part in ((_alpha_grid(ctx.beta), _MAX_TRIES, up_to_top),
                                  (_low_turn_grid(ctx.beta), kernels.LOW_TURN_TRIES,
                                   up_to_top),
                                  (_alpha_grid(ctx.beta), _MAX_TRIES, above_top)):
            order = _descending(arc, fr, sigma, grid, part, t_lo, t_hi, (), geometry,
                                min(tries, _MAX_TRIES))
            found = _first_passing(order, attempt, passes)
            if found is not None:
                return found
        return None

    better = highest_range_first(smooth_geometry, attempt_smooth)
    joined = highest_range_first(join_geometry, attempt_joined)
    ways = [c for c in (better, joined) if c is not None]
    return min(ways, key=_selection_key) if ways else stopping


class _Contexts(dict[int, _Context]):
    """Target -> its :class:`_Context`, made by ``make()`` on first access."""

    def __init__(self, make: Callable[[], _Context]) -> None:
        super().__init__()
        self._make = make

    def __missing__(self, j: int) -> _Context:
        ctx = self[j] = self._make()
        return ctx


def _key_bounds(ps: _Pairs, rows: Sequence[int], orders: _Orders, beta_: float,
                kappa_dot_max: float) -> dict[int, tuple[int, int, int, float, float]]:
    """Lower bounds of the :func:`_selection_key` of each triple's candidate, per row.

    The arc's merge of a triple (if any) has its ``alpha`` in ``[beta, top]``, ``top`` the
    first try of its first descent (every later try and bisection point lies below it); step
    6.4's smooth and joined merges of a forward arc search their own ranges, up to
    ``ALPHA_CAP``. Over that interval the departure deflection ``delta`` moves linearly (mod
    2 pi) with slope ``-sigma * direction * mode``, which gives its smallest value; a
    departure that cannot vanish adds an arc (and a backward arc for a backward arc).
    Lengths: the prefix, then either the straight distance from the arc's start to the
    reachable part of the spine plus ``g(beta)`` (the final spiral is longer than its chord
    by ``g(alpha) = l(alpha) - d(alpha)``, increasing in ``alpha`` below 180 deg), or ``r
    delta_min`` (a departure arc, or the spiral replacing it, which is longer) plus the
    final spiral's length at ``beta`` (also increasing in ``alpha``). ``-alpha`` is bounded
    by ``-top`` (by ``-ALPHA_CAP`` for forward arcs). All bounds carry :data:`_BOUND_SLACK`.
    A stop that is not a cusp may always be avoided (a smooth departure): its bound is 0.
    The smooth departures of step 6.4 keep these bounds: their ``S1`` lies on the same part
    of the spine, and a spiral below beta is longer than the arc of the same deflection on
    the ``r_min`` circle; so are the joined departures, ``r (delta - eta) + l / 2 >= r
    delta`` since the half turns by ``eta = 2 (l / 2) / (3 r)``. The smooth and joined
    merges of a forward arc may also turn below beta, down to ``LOW_TURN_FRACTION beta``
    with the least final spiral of their turn
    (:func:`planner.endportions.kernels.final_radius`), whose length and excess over its
    chord also grow with the turn: for forward arcs the length bound is the smaller of the
    one above and the same bound over ``[LOW_TURN_FRACTION beta, ALPHA_CAP]``, and so is the
    count of arcs (a departure that vanishes there counts none).
    """
    out: dict[int, tuple[int, int, int, float, float]] = {}
    if not rows:
        return out
    idx = np.array(rows, dtype=np.intp)
    top = np.where(orders.counts[idx] > 0, orders.tries[idx, 0], beta_)
    r = ps.r[idx]
    sigma, mode, dirn = ps.sigma[idx], ps.mode[idx], ps.dirn[idx]
    rising = -sigma * dirn * mode > 0.0
    forward = dirn > 0.0
    # The largest alpha of any candidate of the triple: step 6.4's over their own ranges.
    hi = np.where(forward, ALPHA_CAP, top)

    def least_departure(lo: float) -> NDArray[np.float64]:
        # The smallest departure deflection over alpha in [lo, hi].
        psi = ps.phi[idx] - sigma * lo
        d_lo = np.mod((psi - ps.theta[idx]) * dirn * mode, TWO_PI)
        d_lo = np.where(d_lo > TWO_PI - 1e-9, 0.0, d_lo)
        span = np.maximum(hi - lo, 0.0)
        d = np.where(rising, np.where(d_lo + span >= TWO_PI - _BOUND_SLACK, 0.0, d_lo),
                     np.maximum(d_lo - span, 0.0))
        return np.asarray(np.maximum(d - _BOUND_SLACK, 0.0), dtype=float)

    d_min = least_departure(beta_)
    # Step 6.4's merges of forward arcs turn down to a_lo at the end.
    a_lo = kernels.LOW_TURN_FRACTION * beta_
    d_min_lo = least_departure(a_lo)
    departs = np.where(forward, d_min_lo, d_min) * r > _MIN_LENGTH
    # Distance from the arc's start to the part of the spine S1 can lie on.
    aa = ps.arrays
    of_arc = ps.arc_i[idx]
    starts = aa.start[of_arc]
    e0, u = ps.e0[idx], ps.u[idx]
    a = e0 + ps.t_lo[idx, None] * u
    b = e0 + ps.length[idx, None] * u
    dist = point_segment_distance(starts, a, b)
    s_b = math.sin(0.5 * beta_)
    d_b = _d_of(beta_)
    final = 2.0 * r * s_b / d_b
    excess = 2.0 * r * s_b * (1.0 / d_b - 1.0)
    rest = np.maximum(dist + excess, r * d_min + final)
    # Below beta the final spiral is the least of its turn (the length of the spiral of
    # a departure below beta, not r_min's).
    size_lo = float(kernels.departure_size(a_lo, 1.0, beta_, kappa_dot_max))
    final_lo = size_lo / _d_of(a_lo)
    excess_lo = final_lo - size_lo
    rest_lo = np.maximum(dist + excess_lo, r * d_min_lo + final_lo)
    rest = np.where(forward, np.minimum(rest, rest_lo), rest)
    back = aa.backward[of_arc]
    n_arcs = aa.n_prefix[of_arc]
    prefix = aa.prefix_length[of_arc]
    dep_back = departs & (ps.dirn[idx] < 0)
    keys = zip(rows, (back + dep_back).tolist(), (n_arcs + departs).tolist(),
               (prefix + rest - _BOUND_SLACK).tolist(), (-hi - _BOUND_SLACK).tolist(),
               strict=True)
    return {i: (b_k, 0, a_k, length, neg) for i, b_k, a_k, length, neg in keys}


def _triple_candidate(ctx: _Context, triple: Callable[[int], tuple[ManeuverArc, int, _Frame]],
                      target: tuple[Spine, bool], orders: _Orders,
                      blocked: dict[int, dict[float, str]], i: int) -> MergeCandidate | None:
    """:func:`_range_candidate` of triple ``i`` with its first descent and screen."""
    arc, sigma, fr = triple(i)
    return _range_candidate(ctx, arc, fr, sigma, target[0], target[1],
                            first_order=orders.of(i), blocked=blocked[i])


def _first_valid(rows: Sequence[int],
                 bounds: dict[int, tuple[int, int, int, float, float]],
                 compute: Callable[[int], MergeCandidate | None], world: World,
                 limits: Limits, ctx: _Context, check: bool = True) -> MergeCandidate | None:
    """The first validated candidate in step-10 order, building only what can come first.

    The same choice as building every triple's candidate, sorting them by
    ``(_selection_key, row)`` (the stable sort of the plain search) and validating in
    that order: triples are built in the order of their bounds, and a built candidate is
    validated as soon as no unbuilt triple can precede it. A validation failure is counted
    as in the plain search; when nothing passes every triple has been built. Without
    ``check`` the first built candidate in that order is taken unvalidated.
    """
    todo = sorted(rows, key=lambda i: (bounds[i], i))
    built: list[tuple[tuple[int, int, int, float, float], int, MergeCandidate]] = []
    k = 0
    while True:
        nxt = (bounds[todo[k]], todo[k]) if k < len(todo) else None
        while built:
            first = min(range(len(built)), key=lambda m: (built[m][0], built[m][1]))
            key, i, made = built[first]
            if nxt is not None and not (key, i) < nxt:
                break
            del built[first]
            if not check or _valid(made, world, limits):
                return made
            ctx.fail("validator")
        if nxt is None:
            return None
        cand = compute(todo[k])
        if cand is not None:
            built.append((_selection_key(cand), todo[k], cand))
        k += 1


def merge_candidates(
    p: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    maneuvers: Maneuvers | None = None,
    first_only: bool = False,
) -> tuple[MergeCandidate, ...] | NoCandidate:
    """Every validated candidate of the first level that has one, in the step-10 order.

    Parameters are those of :func:`merge`; with ``first_only`` the validation stops at the
    first candidate that passes (what :func:`merge` returns).
    """
    return _merge_candidates(p, spine, forward, world, limits, max_maneuvers=max_maneuvers,
                             maneuvers=maneuvers, first_only=first_only, fast=True)


def _merge_candidates(
    p: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int,
    maneuvers: Maneuvers | None,
    first_only: bool,
    fast: bool,
) -> tuple[MergeCandidate, ...] | NoCandidate:
    """:func:`merge_candidates`; ``fast=False`` is the plain reference search (one pair at a
    time, every check through the world's queries) that the tests compare with."""
    return _merge_many(p, [(spine, forward)], world, limits, max_maneuvers=max_maneuvers,
                       maneuvers=maneuvers, first_only=first_only, fast=fast)[0]


def _merge_many(
    p: Pose,
    targets: Sequence[tuple[Spine, bool]],
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int,
    maneuvers: Maneuvers | None,
    first_only: bool,
    fast: bool,
    frames: _Targets | None = None,
    check: bool = True,
) -> list[tuple[MergeCandidate, ...] | NoCandidate]:
    """:func:`merge_candidates` for many directed spines, one result per target.

    Each target is searched exactly as on its own (its own level loop, its own failure
    counts); with ``fast`` the first descents and the screens of a level are computed for
    all targets still searching at once. ``frames``: the targets' frames, row by row
    (from :meth:`SpineIndex.frames`; computed when not given). ``check=False`` (with
    ``first_only`` and ``fast``) leaves the constructed candidates unvalidated: see
    :func:`end_portions`.
    """
    run = _MergeRun(p, targets, world, limits, max_maneuvers=max_maneuvers,
                    maneuvers=maneuvers, first_only=first_only, fast=fast, frames=frames,
                    check=check)
    while run.step():
        pass
    return run.outcomes()


def _stops_on_way(res: object) -> bool:
    """Whether a target's candidate so far (a :class:`_MergeRun` result) stops on the
    way (not at a cusp)."""
    if isinstance(res, Entry):
        return res.stops > 0
    return isinstance(res, tuple) and bool(res) and res[0].non_cusp_stops > 0


class _MergeRun:
    """:func:`_merge_many` one level at a time (:meth:`step`). Arguments as
    :func:`_merge_many`."""

    def __init__(self, p: Pose, targets: Sequence[tuple[Spine, bool]], world: World,
                 limits: Limits, *, max_maneuvers: int, maneuvers: Maneuvers | None,
                 first_only: bool, fast: bool, frames: _Targets | None = None,
                 check: bool = True) -> None:
        if max_maneuvers < 0:
            raise ValueError(f"max_maneuvers must be >= 0, got {max_maneuvers!r}")
        man = maneuvers if maneuvers is not None else Maneuvers(p, world, limits)
        if man.p != p:
            raise ValueError("maneuvers were built for another configuration")
        self.p, self.targets, self.world, self.limits = p, targets, world, limits
        self.max_maneuvers, self.man = max_maneuvers, man
        self.first_only, self.fast, self.check = first_only, fast, check
        #: The next level to search.
        self.level = 0
        # A target's candidates; an entry (assembled on use) from the batched selection.
        self.results: list[tuple[MergeCandidate, ...] | Entry[MergeCandidate] | NoCandidate
                           | None] = [None] * len(targets)
        # Per target, the rest joins offered beside the levels' candidates (_join_at_rest).
        self.joins: dict[int, list[Entry[MergeCandidate]]] = {}
        # Per target, the compiled tries that failed on the line or on the spiral.
        self._line_fails = np.zeros(len(targets), dtype=np.int64)
        self._spiral_fails = np.zeros(len(targets), dtype=np.int64)
        # One context per target, made when the target first needs one (most never do).
        self.ctxs = _Contexts(partial(_Context, world, limits, man.beta,
                                      man.local if fast else None, fast))
        if not man.start_free:
            free = NoCandidate(EndReason.START_NOT_FREE, f"{p} is not at clearance >= r0")
            self.results = [free] * len(targets)
            self.level = max_maneuvers + 1
            self.tg = _Targets.of([])
            return
        tg = frames if frames is not None else _Targets.of(
            [_frame(spine, forward) for spine, forward in targets])
        if len(tg) != len(targets):
            raise ValueError(f"{len(tg)} frames for {len(targets)} targets")
        self.tg = tg
        for j in np.flatnonzero(tg.length <= 0.0).tolist():
            self.results[j] = NoCandidate(EndReason.SPINE_TOO_SHORT,
                                          f"spine {targets[j][0].index} has no length")
        for j in tg.on_line(p).tolist():
            spine, forward = targets[j]
            if self.results[j] is None:
                on = _on_spine(p, spine, forward, tg.frame(j))
                if on is not None and _valid(on, world, limits):
                    self.results[j] = (on,)

    def pending(self) -> list[int]:
        """The targets the next level would search (none when no level is left)."""
        if self.level > self.max_maneuvers or not self.man.level(self.level):
            return []
        return [j for j, res in enumerate(self.results) if res is None]

    def step(self) -> bool:
        """Search the next level for the pending targets; whether a level was searched."""
        pending = self.pending()
        if not pending:
            self.level = self.max_maneuvers + 1
            return False
        arcs = self.man.level(self.level)
        level = self.level
        self.level += 1
        self._search_level(arcs, level, pending)
        self._join_at_rest(arcs, level, pending)
        return True

    def _join_at_rest(self, arcs: Sequence[ManeuverArc], level: int, pending: list[int]
                      ) -> None:
        """Offer rest joins (:mod:`planner.endportions.restjoin`) beside this level's
        candidates: from ``S`` (level 0) onto every target the level gave no candidate
        or one that stops on the way (a forward departure arc met by its tangent line
        with a curvature jump); from the cusps that a deeper level's forward arcs start
        from onto the targets whose candidate of that level stops. The search of the
        levels goes on as without them; :attr:`joins` keeps them, checked with the
        validator when candidates are (``check``), for the caller's cost to choose."""
        rests: list[tuple[Pose, tuple[Piece, ...], int]]
        if level == 0:
            if not any(a.direction > 0 for a in arcs):
                return
            rests = [(self.p, (), 0)]
            results = self.results
            want = [j for j in pending
                    if (res := results[j]) is None or _stops_on_way(res)]
        else:
            rests = [(a.start, a.prefix, a.backward_count) for a in arcs if a.direction > 0]
            if not rests:
                return
            results = self.results
            want = [j for j in pending
                    if (res := results[j]) is not None and _stops_on_way(res)]
        if not want:
            return
        rows = np.array(want, dtype=np.intp)
        for start, prefix, back in rests:
            found = restjoin.search(start, self.tg, rows, self.man.local, self.world,
                                    self.limits)
            dirs = tuple(piece.direction for piece in prefix)
            for j, join in found.items():
                spine, forward = self.targets[j]
                build = partial(restjoin.assemble, start, prefix, back, join,
                                self.tg.frame(j), spine, forward, self.limits)
                if self.check:
                    cand = build()
                    if not _valid(cand, self.world, self.limits):
                        continue
                    entry = Entry.of(cand)
                else:
                    entry = Entry(spine.index, forward, join.t,
                                  _pieces_length(prefix) + join.length, dirs, back,
                                  len(prefix) + 1, join.turn, build)
                self.joins.setdefault(j, []).append(entry)

    def _search_level(self, arcs: Sequence[ManeuverArc], level: int, pending: list[int]
                      ) -> None:
        targets, ctxs, results = self.targets, self.ctxs, self.results
        world, limits, man, check = self.world, self.limits, self.man, self.check
        tg = self.tg
        ps, owner_a = _level_pairs(arcs, tg, np.array(pending, dtype=np.intp),
                                   self.man.arrays(level))
        triple = partial(_triple_of, ps, tg, owner_a)
        fast = self.fast and len(ps) > 0
        if fast:
            # The first descent of every triple and its screen, all at once; the screen
            # depends only on the shared local walls, not on the target.
            orders = _first_orders(ps, man.beta)
            screen = _screen_pairs(ctxs[0], ps, orders)
            # A triple every try of which fails gives nothing: count its failures now.
            self._count_fails(owner_a[screen.dead], screen.dead_line, screen.dead_spiral)
            if self.first_only and not check:
                self._first_of_all(ps, orders, screen, owner_a, triple)
                return
        found: dict[int, list[MergeCandidate]] = {j: [] for j in pending}
        owner = owner_a.tolist()
        if fast:
            blocked = screen.tries
            tried = list(blocked)
            if self.first_only:
                bounds = _key_bounds(ps, tried, orders, man.beta, limits.kappa_dot_max)
                rows_of: dict[int, list[int]] = {}
                for i in tried:
                    rows_of.setdefault(owner[i], []).append(i)
                for j, rows in rows_of.items():
                    compute = partial(_triple_candidate, ctxs[j], triple, targets[j], orders,
                                      blocked)
                    best = _first_valid(rows, bounds, compute, world, limits, ctxs[j],
                                        check)
                    if best is not None:
                        results[j] = (best,)
                return
            for i in tried:
                arc, sigma, fr = triple(i)
                j = owner[i]
                spine, forward = targets[j]
                cand = _range_candidate(ctxs[j], arc, fr, sigma, spine, forward,
                                        first_order=orders.of(i), blocked=blocked[i])
                if cand is not None:
                    found[j].append(cand)
        else:
            for i, j in enumerate(owner):
                arc, sigma, fr = triple(i)
                spine, forward = targets[j]
                cand = _range_candidate(ctxs[j], arc, fr, sigma, spine, forward)
                if cand is not None:
                    found[j].append(cand)
        for j in pending:
            good: list[MergeCandidate] = []
            for cand in sorted(found[j], key=_selection_key):
                if _valid(cand, world, limits):
                    good.append(cand)
                    if self.first_only:
                        break
                else:
                    ctxs[j].fail("validator")
            if good:
                results[j] = tuple(good)

    def _first_of_all(self, ps: _Pairs, orders: _Orders, screen: _Screen,
                      owner_a: NDArray[np.intp],
                      triple: Callable[[int], tuple[ManeuverArc, int, _Frame]]) -> None:
        """Step 10 for every target of a level with candidates left unvalidated (``check``
        off): the deflections of every live triple at once
        (:func:`planner.endportions.kernels.range_searches`), their selection keys from the
        construction's lengths, and for each target the first only is assembled. Where two
        keys are too close for the compiled lengths to order them, the target takes the
        lazy selection of :func:`_first_valid` over the assembled candidates instead."""
        rows = screen.live
        if not rows.size or screen.codes is None:
            return
        ctx0 = self.ctxs[0]
        lw, walls, man = ctx0.local, self.world.walls, self.man
        if lw is None:
            raise ValueError("the fast search needs the local walls")
        arcs, aa = ps.arcs, ps.arrays
        sx = np.ascontiguousarray(aa.start[ps.arc_i, 0])
        sy = np.ascontiguousarray(aa.start[ps.arc_i, 1])
        with parallel.LAUNCH_LOCK:
            alpha, kind, _, rest, at, n_line, n_spiral, status = kernels.range_searches(
                ps.r, ps.cx, ps.cy, ps.mode, ps.dirn, ps.theta, ps.extent, ps.sigma,
                ps.t_lo, ps.phi, ps.e0, ps.u, ps.n, ps.length, sx, sy, rows, orders.tries,
                orders.counts, screen.codes, lw.a, lw.b, lw.px, lw.py, lw.cover, lw.cells,
                walls.a, walls.b, self.limits.r0, _MIN_LENGTH, man.beta, ALPHA_MAX,
                self.limits.kappa_dot_max, _alpha_grid(man.beta), _ALPHA_TOL, _SPLIT_K,
                _MAX_TRIES, _PASS_TOL)
        if status == kernels.UNANSWERED:
            raise InvariantError(f"merge checks from {self.p}: all the walls do not cover a "
                                 "construction")
        owners = owner_a[rows]
        self._count_fails(owners, n_line, n_spiral)
        # The keys of the rows with a candidate only (few).
        got = np.flatnonzero(~np.isnan(alpha))
        if not got.size:
            return
        rows, owners = rows[got], owners[got]
        alpha, kind, rest, at = alpha[got], kind[got], rest[got], at[got]
        arc_of = ps.arc_i[rows]
        departs = kind == kernels.DEPARTURE_ARC
        back = aa.backward[arc_of] + (departs & (ps.dirn[rows] < 0))
        # A forward departure arc is a stop at q that is not a cusp.
        stops = (departs & (ps.dirn[rows] > 0)).astype(np.int64)
        # A departure turn counts as an arc whether it stays one or becomes spirals.
        turns = kind != kernels.NO_DEPARTURE
        n_arcs = aa.n_prefix[arc_of] + turns
        total = aa.prefix_length[arc_of] + rest
        keys = list(zip(back.tolist(), stops.tolist(), n_arcs.tolist(), total.tolist(),
                        (-alpha).tolist(), rows.tolist(), strict=True))
        by_target: dict[int, list[int]] = {}
        for k, j in enumerate(owners.tolist()):
            by_target.setdefault(j, []).append(k)
        for j, ks in by_target.items():
            ks.sort(key=keys.__getitem__)
            best = ks[0]
            b_back, b_stops, b_arcs, b_total, neg_alpha, b_row = keys[best]
            if len(ks) > 1:
                n_key = keys[ks[1]]
                if (n_key[:3] == keys[best][:3]
                        and abs(n_key[3] - b_total) <= _KEY_TOL):
                    self._first_exact(j, [keys[k][5] for k in ks], ps, orders, screen,
                                      triple)
                    continue
            arc = arcs[int(arc_of[best])]
            dirs = tuple(p.direction for p in arc.prefix)
            if kind[best] == kernels.DEPARTURE_ARC:
                dirs = (*dirs, arc.direction)
            spine, forward = self.targets[j]
            key = (b_back, b_stops, b_arcs, b_total)
            t_s1 = float(at[best])
            self.results[j] = Entry(
                spine.index, forward, t_s1, b_total, dirs, b_back, b_arcs, -neg_alpha,
                partial(self._made, j, b_row, -neg_alpha, int(kind[best]), triple, key, t_s1),
                stops=b_stops)

    def _first_exact(self, j: int, rows: list[int], ps: _Pairs, orders: _Orders,
                     screen: _Screen,
                     triple: Callable[[int], tuple[ManeuverArc, int, _Frame]]) -> None:
        """Target ``j``'s step 10 over its live triples ``rows`` by :func:`_first_valid`."""
        bounds = _key_bounds(ps, rows, orders, self.man.beta,
                             self.limits.kappa_dot_max)
        compute = partial(_triple_candidate, self.ctxs[j], triple, self.targets[j], orders,
                          screen.tries)
        best = _first_valid(rows, bounds, compute, self.world, self.limits, self.ctxs[j],
                            self.check)
        if best is not None:
            self.results[j] = (best,)

    def _made(self, j: int, i: int, alpha: float, kind: int,
              triple: Callable[[int], tuple[ManeuverArc, int, _Frame]],
              key: tuple[int, int, int, float], t_s1: float) -> MergeCandidate:
        """Target ``j``'s candidate from triple ``i`` at ``alpha`` with departure ``kind``,
        checked against the key its compiled lengths gave and against their entry point
        ``t_s1``. A departure driven as spirals is the smooth merge's construction (the
        same as the arc's where the departure reaches beta)."""
        arc, sigma, fr = triple(i)
        spine, forward = self.targets[j]
        c = arc.centre
        r = arc.radius
        t_lo = max(0.0, float((c - fr.e0) @ fr.u) - r)
        smooth = kind == kernels.DEPARTURE_SPIRAL
        joined = kind == kernels.DEPARTURE_JOINED
        if joined:
            psi, qx, qy, lam, t, delta, _ = kernels.join_point(
                float(r), float(c[0]), float(c[1]), float(arc.mode), float(arc.start.theta),
                float(arc.extent), float(sigma), t_lo, float(fr.phi), float(fr.e0[0]),
                float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]), float(fr.n[0]),
                float(fr.n[1]), float(fr.length), alpha, self.limits.kappa_dot_max,
                ALPHA_MAX, self.man.beta)
        elif smooth:
            st = arc.start
            psi, qx, qy, lam, t, delta, _ = kernels.smooth_point(
                float(r), float(c[0]), float(c[1]), float(arc.mode), float(st.theta),
                float(st.x), float(st.y), float(sigma), t_lo, float(fr.phi),
                float(fr.e0[0]), float(fr.e0[1]), float(fr.u[0]), float(fr.u[1]),
                float(fr.n[0]), float(fr.n[1]), float(fr.length), alpha, self.man.beta,
                self.limits.kappa_dot_max, _MIN_LENGTH)
        else:
            psi, qx, qy, lam, t, delta, _ = kernels.merge_point(
                float(r), float(c[0]), float(c[1]), float(arc.mode), float(arc.direction),
                float(arc.start.theta), float(arc.extent), float(sigma), t_lo,
                float(fr.phi), float(fr.e0[0]), float(fr.e0[1]), float(fr.u[0]),
                float(fr.u[1]), float(fr.n[0]), float(fr.n[1]), float(fr.length), alpha)
        clear = None if kind == kernels.NO_DEPARTURE else smooth
        mode = _mode_name(float((c - fr.e0) @ fr.n), r, arc.mode)
        cand = _assemble(self.ctxs[0], arc, fr, sigma, alpha, psi, np.array([qx, qy]), lam, t,
                         delta, spine, forward, mode, clear, smooth=smooth, joined=joined)
        got = _selection_key(cand)
        if (got[:3] != key[:3] or abs(got[3] - key[3]) > _KEY_CHECK
                or abs(cand.entry_t - t_s1) > _CHAIN_TOL):
            raise InvariantError(f"merge into spine {spine.index}: key {got} and entry "
                                 f"{cand.entry_t} built, {key} and {t_s1} computed")
        return cand

    def _count_fails(self, owners: NDArray[np.intp], n_line: NDArray[np.int64],
                     n_spiral: NDArray[np.int64]) -> None:
        """Add the failed line and spiral checks of triples to their targets'
        ``owners`` counts."""
        size = len(self.targets)
        if owners.size:
            self._line_fails += np.bincount(owners, n_line, size).astype(np.int64)
            self._spiral_fails += np.bincount(owners, n_spiral, size).astype(np.int64)

    def _failures(self, j: int) -> dict[str, int]:
        """Target ``j``'s failed checks by name (the compiled tries' first)."""
        out: dict[str, int] = {}
        if self._line_fails[j]:
            out["tangent line"] = int(self._line_fails[j])
        if self._spiral_fails[j]:
            out["final spiral"] = int(self._spiral_fails[j])
        ctx = self.ctxs.get(j)
        if ctx is not None:
            for what, c in ctx.failures.items():
                out[what] = out.get(what, 0) + c
        return out

    def give_up(self, targets: Sequence[int], why: NoCandidate) -> None:
        """End the search of the pending ``targets``: they get ``why`` instead of the
        levels left."""
        for j in targets:
            if self.results[j] is None:
                self.results[j] = why

    def outcomes(self) -> list[tuple[MergeCandidate, ...] | NoCandidate]:
        """Each target's candidates, or why it has none (the targets still pending are
        given their reasons as if the search had ended)."""
        out: list[tuple[MergeCandidate, ...] | NoCandidate] = []
        blocked_start = self.man.blocked() if self.man.start_free else False
        for j, res in enumerate(self.results):
            if res is None:
                res = _no_merge(self.p, self.targets[j], blocked_start, self._failures(j),
                                self.man.beta, self.max_maneuvers)
            elif isinstance(res, Entry):
                res = (res.candidate,)
            joins = [e.candidate for e in self.joins.get(j, ())]
            if joins:
                # The rest joins beside the levels' candidates, in the step-10 order.
                kept = [] if isinstance(res, NoCandidate) else list(res)
                both = sorted([*kept, *joins], key=_selection_key)
                res = tuple(both[:1] if self.first_only else both)
            out.append(res)
        return out

    def found_rows(self) -> list[int]:
        """The targets with a candidate so far, ascending."""
        return [j for j, res in enumerate(self.results)
                if res is not None and not isinstance(res, NoCandidate)]

    def entry(self, j: int) -> Entry[MergeCandidate]:
        """Target ``j``'s chosen candidate as an entry (one of :meth:`found_rows`)."""
        res = self.results[j]
        if isinstance(res, Entry):
            return res
        if isinstance(res, tuple):
            return Entry.of(res[0])
        raise ValueError(f"target {j} has no candidate")


def _on_spine(p: Pose, spine: Spine, forward: bool, fr: _Frame) -> MergeCandidate | None:
    """The candidate of a configuration that already lies on the directed spine, or None.

    ``p`` on the spine's line within :data:`ON_SPINE_TOL` [m], with its heading within
    ``ON_SPINE_TOL`` [rad], before its last :data:`ON_SPINE_LEAD` [m]: no maneuver is
    needed, and Procedure Merge would find none (every merge turns by at least beta). The
    smooth piece then starts at ``S`` itself with a short line along the spine as its
    lead-in (mode ``"ON"``, deflection 0).
    """
    d = np.array([p.x, p.y]) - fr.e0
    t = float(d @ fr.u)
    if abs(float(d @ fr.n)) > ON_SPINE_TOL or abs(wrap_angle(p.theta - fr.phi)) > ON_SPINE_TOL:
        return None
    if not -ON_SPINE_TOL <= t <= fr.length - ON_SPINE_LEAD:
        return None
    return MergeCandidate(spine.index, forward, p, max(t, 0.0) + ON_SPINE_LEAD, (),
                          (Line(p, ON_SPINE_LEAD),), 0, 0, 0.0, "ON")


def _no_merge(p: Pose, target: tuple[Spine, bool], blocked: bool, failures: dict[str, int],
              beta_: float, max_maneuvers: int) -> NoCandidate:
    """Why the search of one directed spine found nothing (``blocked``: no maneuvering arc
    of ``p`` can move; ``failures``: the checks that failed, by name; ``beta_`` [rad])."""
    spine, forward = target
    name = f"spine {spine.index} ({'forward' if forward else 'backward'})"
    if blocked:
        return NoCandidate(EndReason.START_BLOCKED, f"no maneuvering arc of {p} can move")
    if failures and set(failures) <= {"tangent line", "final spiral"}:
        return NoCandidate(
            EndReason.SPINE_NOT_VISIBLE,
            f"{name}: every construction within {max_maneuvers} maneuvers is blocked "
            f"({failures})",
        )
    return NoCandidate(
        EndReason.NO_MERGE,
        f"{name}: no limited solution range within {max_maneuvers} maneuvers "
        f"(beta = {math.degrees(beta_):.1f} deg, failed checks: {failures or 'none'})",
    )


def merge(
    p: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    maneuvers: Maneuvers | None = None,
) -> MergeCandidate | NoCandidate:
    """Procedure Merge with the cubic-spiral final maneuver (VI.C, VI.E).

    Parameters
    ----------
    p
        The configuration to merge (``S``).
    spine, forward
        The directed spine ``e``.
    world, limits
        World and limits (``r0`` is the planning radius).
    max_maneuvers
        ``k``: the most cusps before the last maneuvering arc.
    maneuvers
        The maneuvering arcs of ``p``, to share between spines (built when ``None``).

    Returns
    -------
    MergeCandidate or NoCandidate
        The chosen candidate (step 10), validated; or why there is none.
    """
    res = merge_candidates(p, spine, forward, world, limits, max_maneuvers=max_maneuvers,
                           maneuvers=maneuvers, first_only=True)
    return res if isinstance(res, NoCandidate) else res[0]


def _invert_candidate(m: MergeCandidate, spine: Spine, forward: bool) -> DivergeCandidate:
    lead = Piece(1, m.lead_in, smooth=True)
    (out_piece,) = invert_pieces((lead,))
    end = invert_pieces(m.end_pieces)
    return DivergeCandidate(
        spine.index, forward, spine.length - m.entry_t, out_piece.segments,
        out_piece.end, end, m.backward_arcs, m.arcs, m.merge_deflection, m.mode,
    )


def diverge(
    g: Pose,
    spine: Spine,
    forward: bool,
    world: World,
    limits: Limits,
    *,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    maneuvers: Maneuvers | None = None,
) -> DivergeCandidate | NoCandidate:
    """Procedure Diverge (VI.D): merge ``g`` turned around into ``e`` reversed, then invert.

    ``maneuvers``, when given, must be built for ``g.flipped()``.
    """
    gi = g.flipped()
    res = merge(gi, spine, not forward, world, limits, max_maneuvers=max_maneuvers,
                maneuvers=maneuvers)
    return _diverge_of(res, spine, forward)


def _diverge_of(res: MergeCandidate | NoCandidate, spine: Spine, forward: bool
                ) -> DivergeCandidate | NoCandidate:
    """The diverge candidate of the inverted problem's merge result ``res``."""
    if isinstance(res, NoCandidate):
        reason = EndReason.NO_DIVERGE if res.reason is EndReason.NO_MERGE else res.reason
        return NoCandidate(reason, res.detail)
    # The merge was validated; the inversion is exact (the same trace driven the other
    # way), and the query validates the path it assembles from it again.
    return _invert_candidate(res, spine, forward)


__all__ = [
    "diverge",
    "merge",
    "merge_candidates",
]
