"""Lower bounds that order the spines a query examines (no fixed reach).

Procedure End Portions (VI.F) applies Procedure Merge to *every* directed spine; the
query planner examines the spines lazily instead, in the order of a lower bound on the
cost of any path that starts (ends) on them, and stops when no spine left unexamined can
beat the best path found (``docs/query.md``, "Reach"). For a spine ``d`` at distance
``a`` from ``S`` and ``b`` from ``G``, under a cost of at least ``c_min`` per metre and
``c2`` per metre of end portions:

- the end portion from ``S`` onto ``d`` is at least as long as ``a`` and costs ``c2`` per
  metre, plus the least penalty of its kind (a cusp for a reversed start);
- the rest of the path from ``d`` is at least ``c_min b`` long; it is either a run along
  ``d`` into one of its own exits and off to ``G`` (at least ``c2 b``), or a walk of the
  net from one of ``d``'s waypoints to a waypoint of some spine ``d'`` and an end portion
  from ``d'`` to ``G`` (at least ``c2 b(d')``). Treating *every* waypoint of every spine
  as a target of final cost ``c2 b(d')`` (a superset of the targets any examination can
  give, with lower costs) the landmark (ALT) bound of :mod:`planner.query.search` bounds
  that walk from below without examining anything.

The landmark terms need only each directed spine's least and greatest landmark distance
over its waypoints (:class:`SpineMarks`, once per net and model), so the bounds of every
spine of a query cost ``O(landmarks x spines)``. The goal side mirrors the start side with
every waypoint a source of initial cost ``c2 a(d)``.

Lengths in [m], costs in the model's units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.geometry import FloatArray, point_segment_distance
from planner.query.search import Landmarks


def spine_distances(a: FloatArray, b: FloatArray, x: float, y: float) -> FloatArray:
    """Distance [m] from the point ``(x, y)`` to each spine segment ``a[i] - b[i]``."""
    if not a.shape[0]:
        return np.zeros(0)
    return np.asarray(point_segment_distance(np.array([x, y]), a, b), dtype=float)


def range_extrema(values: FloatArray, starts: NDArray[np.intp], counts: NDArray[np.intp]
                  ) -> tuple[FloatArray, FloatArray]:
    """Least and greatest of ``values[:, starts[i]:starts[i] + counts[i]]`` along the last
    axis, per run ``i`` (``values`` is ``(L, N)``); ``+inf`` and ``-inf`` for an empty run."""
    n_rows = values.shape[0]
    lo = np.full((n_rows, counts.shape[0]), np.inf)
    hi = np.full((n_rows, counts.shape[0]), -np.inf)
    full = np.flatnonzero(counts > 0)
    if full.size and values.size:
        # Runs in order of their starts, each followed by the gap to the next one: the
        # reduction of a run stops at the next listed start.
        by = full[np.argsort(starts[full], kind="stable")]
        edges = np.stack([starts[by], starts[by] + counts[by]], axis=1).ravel()
        keep = edges < values.shape[1]
        red_lo = np.minimum.reduceat(values, edges[keep], axis=1)
        red_hi = np.maximum.reduceat(values, edges[keep], axis=1)
        # Every other reduction is a run (the others are the gaps between runs).
        pos = np.flatnonzero(keep)
        run_col = {int(p) // 2: k for k, p in enumerate(pos.tolist()) if p % 2 == 0}
        cols = np.array([run_col[i] for i in range(by.size)], dtype=np.intp)
        lo[:, by] = red_lo[:, cols]
        hi[:, by] = red_hi[:, cols]
    return lo, hi


@dataclass(frozen=True)
class SpineMarks:
    """Per landmark and directed spine (id ``2 spine + (0 forward, 1 backward)``), the
    least and greatest landmark distance over the spine's waypoints (``inf`` / ``-inf``
    for a directed spine without waypoints).

    Attributes
    ----------
    min_from, max_from
        Of ``d(L, v)`` over the waypoints ``v``, ``(landmarks, directed spines)``.
    min_to, max_to
        Of ``d(v, L)``.
    """

    min_from: FloatArray
    max_from: FloatArray
    min_to: FloatArray
    max_to: FloatArray

    @classmethod
    def of(cls, marks: Landmarks, wp_lo: NDArray[np.intp], wp_count: NDArray[np.intp]
           ) -> SpineMarks:
        """The extrema of ``marks`` over each directed spine's waypoints, which are the
        nodes ``wp_lo[k] .. wp_lo[k] + wp_count[k] - 1``."""
        if not marks.nodes:
            empty = np.zeros((0, wp_lo.shape[0]))
            return cls(empty, empty, empty, empty)
        min_from, max_from = range_extrema(marks.d_from, wp_lo, wp_count)
        min_to, max_to = range_extrema(marks.d_to, wp_lo, wp_count)
        return cls(min_from, max_from, min_to, max_to)


def _fmax_rows(x: FloatArray) -> FloatArray:
    """The largest of each column of ``x`` ignoring NaN (a term of two infinite
    distances, which says nothing); ``-inf`` for a column of NaN only."""
    if not x.shape[0]:
        return np.full(x.shape[1], -np.inf)
    with np.errstate(invalid="ignore"):
        out = np.fmax.reduce(x, axis=0)
    return np.where(np.isnan(out), -np.inf, out)


def walk_to_goal(sm: SpineMarks, final: FloatArray) -> FloatArray:
    """Per directed spine ``d``, a lower bound on the cost of a walk of the net from one
    of its waypoints to any waypoint of any directed spine ``d'`` plus ``final[d']``
    (``final``: a lower bound on the cost from ``d'`` to ``G``, per directed spine); 0
    without landmarks, ``inf`` where no such walk exists.

    With every waypoint ``t`` of ``d'`` a target of final cost ``final[d']``, the ALT terms
    are ``A_L = min_t (d(L, t) + f_t) = min_d' (min_from[L, d'] + final[d'])`` and ``B_L =
    max_d' (max_to[L, d'] - final[d'])``; the bound at a waypoint ``v`` of ``d`` is
    ``max_L (A_L - d(L, v), d(v, L) - B_L)``, at least ``max_L (A_L - max_from[L, d],
    min_to[L, d] - B_L)`` at every one of them.
    """
    if not sm.min_from.shape[0]:
        return np.zeros(final.shape[0])
    with np.errstate(invalid="ignore"):
        a = np.min(sm.min_from + final[None, :], axis=1)
        b = np.max(sm.max_to - final[None, :], axis=1)
        terms = np.concatenate([a[:, None] - sm.max_from, sm.min_to - b[:, None]])
    h = _fmax_rows(terms)
    # A directed spine without waypoints starts no walk.
    none = np.isinf(sm.max_from[0]) & (sm.max_from[0] < 0)
    return np.where(none, np.inf, np.maximum(h, 0.0))


def walk_from_start(sm: SpineMarks, initial: FloatArray) -> FloatArray:
    """Per directed spine ``d'``, a lower bound on ``initial[d]`` plus the cost of a walk
    from any waypoint of any directed spine ``d`` to one of ``d'``'s waypoints (the mirror
    of :func:`walk_to_goal`: ``d(s, v) >= d(L, v) - d(L, s)`` and ``>= d(s, L) -
    d(v, L)``)."""
    if not sm.min_from.shape[0]:
        return np.zeros(initial.shape[0])
    with np.errstate(invalid="ignore"):
        a = np.max(sm.max_from - initial[None, :], axis=1)
        b = np.min(sm.min_to + initial[None, :], axis=1)
        terms = np.concatenate([sm.min_from - a[:, None], b[:, None] - sm.max_to])
    g = _fmax_rows(terms)
    none = np.isinf(sm.max_from[0]) & (sm.max_from[0] < 0)
    return np.where(none, np.inf, np.maximum(g, 0.0))


def walk_to_nodes(sm: SpineMarks, marks: Landmarks, targets: dict[int, float]) -> FloatArray:
    """Per directed spine ``d``, a lower bound on the cost of a walk from one of its
    waypoints to any of the nodes ``targets`` plus its final cost (node -> cost): the ALT
    terms of those targets at the least favourable waypoint of ``d``; 0 without
    landmarks, ``inf`` without targets."""
    n_ids = sm.max_from.shape[1]
    if not targets:
        return np.full(n_ids, np.inf)
    if not sm.min_from.shape[0]:
        return np.zeros(n_ids)
    a, b = marks.terms(targets)
    with np.errstate(invalid="ignore"):
        terms = np.concatenate([a[:, None] - sm.max_from, sm.min_to - b[:, None]])
    h = _fmax_rows(terms)
    none = np.isinf(sm.max_from[0]) & (sm.max_from[0] < 0)
    return np.where(none, np.inf, np.maximum(h, 0.0))


def end_bounds(dist_mine: FloatArray, dist_other: FloatArray, c2: float, c_min: float,
               walk: FloatArray) -> FloatArray:
    """Per spine, a lower bound on the cost of any path with one end on it (both of its
    directions): ``c2 dist_mine + max(c_min dist_other, min(walk, c2 dist_other))``, with
    ``walk`` the per directed spine bound of :func:`walk_to_goal` (a start's end) or
    :func:`walk_from_start` (a goal's end), of which the smaller direction counts. A path
    that runs along the spine itself into (out of) its other end needs no walk: at least
    ``c2 dist_other``.
    """
    w = np.minimum(walk[0::2], walk[1::2])
    rest = np.maximum(c_min * dist_other, np.minimum(w, c2 * dist_other))
    return c2 * dist_mine + rest


__all__ = [
    "SpineMarks",
    "end_bounds",
    "range_extrema",
    "spine_distances",
    "walk_from_start",
    "walk_to_goal",
]
