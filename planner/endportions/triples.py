"""A level's (arc, final side, directed spine) triples as arrays, and their screening.

Per level of the merge search, every triple of the spines still searching is formed in
one kernel, the first descent in ``alpha`` of each is computed at once, and every try of
it gets the exact checks (the tangent line, then the final spiral's BR2) against the
walls near the configuration; a triple every try of which fails is dropped with its
failure counts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner import parallel
from planner.endportions import kernels
from planner.endportions.construction import (
    _SCREEN_WORDS,
    ALPHA_CAP,
    _alpha_grid,
    _Context,
    _Frame,
    _Targets,
)
from planner.endportions.maneuvers import _MIN_LENGTH, ArcArrays, ManeuverArc
from planner.geometry import FloatArray

#: Bisection tolerance on the boundary of a solution range [rad].
_ALPHA_TOL = 1e-9


#: Parts a bracket of the solution range's boundary is split into per search round: 2, a
#: bisection (fewest evaluations in the compiled descents; the plain search does the same).
_SPLIT_K = 2


#: Most exact checks spent descending one solution range (before the bisection).
_MAX_TRIES = 12


def _screen(ctx: _Context, arc: ManeuverArc, fr: _Frame, sigma: int, alphas: Sequence[float]
            ) -> dict[float, str]:
    """:func:`_screen_pairs` for the tries ``alphas`` of one (arc, final side) pair."""
    if not alphas:
        return {}
    one = _Orders(np.array([list(alphas)], dtype=float),
                  np.array([len(alphas)], dtype=np.int64))
    return _screen_pairs(ctx, _Pairs.of([(arc, sigma, fr)]), one, drop_dead=False).tries[0]


@dataclass(frozen=True)
class _Orders:
    """The tries of the first descents of a level's triples (:func:`_first_orders`): row
    ``i``'s are ``tries[i, :counts[i]]``, descending (none: nothing to try)."""

    tries: FloatArray
    counts: NDArray[np.int64]

    def of(self, i: int) -> list[float] | None:
        """Row ``i``'s tries, or None."""
        c = int(self.counts[i])
        return self.tries[i, :c].tolist() if c else None

    def rows(self) -> NDArray[np.intp]:
        """The rows with something to try."""
        return np.flatnonzero(self.counts)


class _Screen:
    """What :func:`_screen_pairs` decided.

    Attributes
    ----------
    live
        The pairs left to search (ascending): a try, and not every try failed.
    dead
        Pairs every try of which fails (left out of ``live`` with ``drop_dead``).
    dead_line, dead_spiral
        Their tries that fail on the tangent line, and on the final spiral.
    codes
        The code of every try, laid out as the orders' tries (``UNDECIDED`` where the
        screen did not decide; None when it did not run).
    """

    def __init__(self, live: NDArray[np.intp], orders: _Orders,
                 codes: NDArray[np.int64] | None = None,
                 dead: NDArray[np.intp] | None = None,
                 dead_line: NDArray[np.int64] | None = None,
                 dead_spiral: NDArray[np.int64] | None = None) -> None:
        none = np.zeros(0, dtype=np.int64)
        self.live, self.codes, self._orders = live, codes, orders
        self.dead = dead if dead is not None else none.astype(np.intp)
        self.dead_line = dead_line if dead_line is not None else none
        self.dead_spiral = dead_spiral if dead_spiral is not None else none
        self._tries: dict[int, dict[float, str]] | None = None

    @property
    def tries(self) -> dict[int, dict[float, str]]:
        """Live pair -> decided try -> the check it fails, or ``""`` for a try that passes
        them all (made on first use: the batched selection reads the codes instead)."""
        if self._tries is None:
            tries: dict[int, dict[float, str]] = {i: {} for i in self.live.tolist()}
            if self.codes is not None:
                o = self._orders
                for i in self.live.tolist():
                    row = tries[i]
                    for a, code in zip(o.tries[i, :o.counts[i]].tolist(),
                                       self.codes[i, :o.counts[i]].tolist(), strict=True):
                        if code != kernels.UNDECIDED:
                            row[a] = _SCREEN_WORDS[code]
            self._tries = tries
        return self._tries


def _screen_pairs(ctx: _Context, ps: _Pairs, orders: _Orders, drop_dead: bool = True
                  ) -> _Screen:
    """The exact checks of :func:`_passes` for the tries of every pair at once, on the
    local walls. Tries the local walls do not cover (and infeasible ones) are left out,
    for :func:`_passes` to decide on the world's walls."""
    listed = orders.rows()
    local = ctx.local
    if not listed.size or local is None:
        return _Screen(listed, orders)
    args = (ps.r, ps.cx, ps.cy, ps.mode, ps.dirn, ps.theta, ps.extent, ps.sigma, ps.t_lo,
            ps.phi, ps.e0, ps.u, ps.n, ps.length, orders.tries, orders.counts, local.a,
            local.b, local.px, local.py, local.cover)
    with parallel.LAUNCH_LOCK:
        if local.cells[3] > 0:
            codes, n_line, n_spiral = kernels.screen_merges_near(
                *args, local.cells, ctx.limits.r0, _MIN_LENGTH)
        else:
            codes, n_line, n_spiral = kernels.screen_merges(*args, ctx.limits.r0,
                                                            _MIN_LENGTH)
    if not drop_dead:
        return _Screen(listed, orders, codes)
    dead = (orders.counts > 0) & (n_line + n_spiral == orders.counts)
    gone = np.flatnonzero(dead)
    return _Screen(np.flatnonzero((orders.counts > 0) & ~dead), orders, codes, gone,
                   n_line[gone], n_spiral[gone])


@dataclass(frozen=True)
class _Pairs:
    """(arc, final side, directed spine) triples of one level, as arrays.

    Row ``i`` is the arc ``arcs[arc_i[i]]`` with final side ``sigma[i]`` against the
    directed spine whose frame fills the frame arrays' row ``i``.
    """

    arcs: tuple[ManeuverArc, ...]
    arrays: ArcArrays
    arc_i: NDArray[np.intp]
    r: FloatArray
    cx: FloatArray
    cy: FloatArray
    mode: FloatArray
    dirn: FloatArray
    theta: FloatArray
    extent: FloatArray
    sigma: FloatArray
    t_lo: FloatArray
    phi: FloatArray
    e0: FloatArray
    u: FloatArray
    n: FloatArray
    length: FloatArray

    def __len__(self) -> int:
        return int(self.arc_i.shape[0])

    def arc(self, i: int) -> ManeuverArc:
        """The arc of row ``i``."""
        return self.arcs[int(self.arc_i[i])]

    @classmethod
    def build(cls, arcs: Sequence[ManeuverArc], arc_i: NDArray[np.intp], sigma: FloatArray,
              tg: _Targets) -> _Pairs:
        """The triples of ``arcs[arc_i[i]]``, final side ``sigma[i]`` and row ``i`` of
        ``tg``."""
        aa = ArcArrays.of(arcs)
        cx, cy, r = aa.cx[arc_i], aa.cy[arc_i], aa.r[arc_i]
        t_c = (cx - tg.e0[:, 0]) * tg.u[:, 0] + (cy - tg.e0[:, 1]) * tg.u[:, 1]
        return cls(
            tuple(arcs), aa, arc_i, r, cx, cy, aa.mode[arc_i], aa.direction[arc_i],
            aa.theta[arc_i], aa.extent[arc_i], np.asarray(sigma, dtype=float),
            np.maximum(0.0, t_c - r), tg.phi, tg.e0, tg.u, tg.n, tg.length,
        )

    @classmethod
    def of(cls, pairs: Sequence[tuple[ManeuverArc, int, _Frame]]) -> _Pairs:
        """The arrays of explicit ``(arc, sigma, frame)`` triples."""
        return cls.build([a for a, _, _ in pairs], np.arange(len(pairs), dtype=np.intp),
                         np.array([s for _, s, _ in pairs], dtype=float),
                         _Targets.of([f for _, _, f in pairs]))


def _triple_of(ps: _Pairs, tg: _Targets, owner: NDArray[np.intp], i: int
               ) -> tuple[ManeuverArc, int, _Frame]:
    """Row ``i`` of ``ps`` as ``(arc, final side, frame)``, its target ``owner[i]``."""
    return ps.arc(i), int(ps.sigma[i]), tg.frame(int(owner[i]))


def _level_pairs(arcs: Sequence[ManeuverArc], tg: _Targets, pending: NDArray[np.intp],
                 arrays: ArcArrays | None = None) -> tuple[_Pairs, NDArray[np.intp]]:
    """The triples of one level for the targets ``pending`` (rows of ``tg``) and the target
    of each: for each target, each arc, the final sides of :func:`_sides` (``+1`` first),
    in that order (:func:`planner.endportions.kernels.level_triples`). ``arrays``: those
    of ``arcs`` (:meth:`Maneuvers.arrays`; made when not given)."""
    aa = arrays if arrays is not None else ArcArrays.of(arcs)
    (owner, arc_i, sigma, r, cx, cy, mode, dirn, theta, extent, t_lo, phi, e0, u, n,
     length) = kernels.level_triples(aa.cx, aa.cy, aa.r, aa.mode, aa.direction, aa.theta,
                                     aa.extent, tg.e0, tg.phi, tg.u, tg.n, tg.length,
                                     pending)
    return _Pairs(tuple(arcs), aa, arc_i, r, cx, cy, mode, dirn, theta, extent, sigma, t_lo,
                  phi, e0, u, n, length), owner


def _first_orders(ps: _Pairs, beta_: float) -> _Orders:
    """:func:`_descending` (feasibility only, no mask) for every pair of ``ps`` at once."""
    n = len(ps)
    if n == 0 or beta_ > ALPHA_CAP:
        return _Orders(np.zeros((n, _MAX_TRIES)), np.zeros(n, dtype=np.int64))
    with parallel.LAUNCH_LOCK:
        tries, counts = kernels.first_orders(
            ps.r, ps.cx, ps.cy, ps.mode, ps.dirn, ps.theta, ps.extent, ps.sigma, ps.t_lo,
            ps.phi, ps.e0, ps.u, ps.n, ps.length, _alpha_grid(beta_), beta_, ALPHA_CAP,
            _BOUND_SLACK, _ALPHA_TOL, _SPLIT_K, _MAX_TRIES)
    return _Orders(tries, counts)


#: Slack of the lower bounds of :func:`_key_bounds`: [m] on lengths, [rad] on angles. Far
#: above the rounding of the constructions (their chains close to :data:`_CHAIN_TOL`).
_BOUND_SLACK = 1e-6
