"""Procedure End Portions (thesis VI.F): merges from ``S`` and diverges into ``G``.

For a configuration, every directed spine within reach (from the :class:`SpineIndex`), or
those of the spines the caller names, is given Procedure Merge (or Diverge); the result
holds one candidate per spine (or its entry, assembled on first use) and, when there is
none, the reason. ``reverse=True`` plans for the configuration turned around (the
reversed-start refinement).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planner.endportions.candidates import (
    _C,
    DivergeCandidate,
    EndReason,
    Entry,
    MergeCandidate,
    NoCandidate,
)
from planner.endportions.index import SpineIndex
from planner.endportions.maneuvers import DEFAULT_MAX_MANEUVERS, Maneuvers, default_radius
from planner.endportions.merging import _invert_candidate, _MergeRun
from planner.geometry import Pose
from planner.limits import Limits
from planner.roadmaps.spinenet import Spine
from planner.world.model import World


@dataclass(frozen=True)
class EndPortionResult:
    """Candidates of Procedure End Portions for one configuration.

    Attributes
    ----------
    pose
        The configuration planned for (turned around with ``reverse=True``).
    merge_entries, diverge_entries
        The candidates, one per directed spine that has one, in the step-10 order, as
        entries (:class:`Entry`: what the graph search needs; the pieces are assembled on
        first use). :attr:`merges` and :attr:`diverges` are the candidates themselves.
    failures
        For each directed spine tried, ``(spine, forward)``, that gave none: why.
    reason
        Set when there is no candidate at all.
    """

    pose: Pose
    merge_entries: tuple[Entry[MergeCandidate], ...] = ()
    diverge_entries: tuple[Entry[DivergeCandidate], ...] = ()
    failures: dict[tuple[int, bool], NoCandidate] = field(default_factory=dict)
    reason: NoCandidate | None = None

    @property
    def merges(self) -> tuple[MergeCandidate, ...]:
        """The merge candidates (assembled on first use)."""
        return tuple(e.candidate for e in self.merge_entries)

    @property
    def diverges(self) -> tuple[DivergeCandidate, ...]:
        """The diverge candidates (assembled on first use)."""
        return tuple(e.candidate for e in self.diverge_entries)


def _overall_reason(pose: Pose, failures: dict[tuple[int, bool], NoCandidate], tried: int,
                    radius: float, no_candidate: EndReason) -> NoCandidate:
    if tried == 0:
        return NoCandidate(EndReason.NO_SPINE_NEAR, f"no spine within {radius:.3g} m of {pose}")
    reasons = {f.reason for f in failures.values()}
    for r in (EndReason.START_NOT_FREE, EndReason.START_BLOCKED):
        if r in reasons:
            return next(f for f in failures.values() if f.reason is r)
    if reasons == {EndReason.SPINE_NOT_VISIBLE}:
        return NoCandidate(EndReason.SPINE_NOT_VISIBLE,
                           f"none of the {tried} directed spines near {pose} is visible")
    return NoCandidate(no_candidate, f"none of the {tried} directed spines near {pose} "
                       f"gives a candidate ({len(failures)} tried)")


#: ``give_up(level, rows)`` of :func:`end_portions`: per spine of ``rows`` still searching,
#: whether to end its search before the level ``level``.
GiveUp = Callable[[int, NDArray[np.intp]], NDArray[np.bool_]]


class _EndPortionSearch:
    """Procedure End Portions (VI.F) for one configuration, level by level: the one
    implementation of :func:`end_portions` and :func:`diverge_portions`.

    Parameters
    ----------
    p
        The configuration (``S`` to merge from, or ``G`` to diverge into).
    spines, world, limits, index, max_maneuvers, radius, reverse, validated, rows, maneuvers
    give_up
        As :func:`end_portions`.
    diverge
        Diverge out of the spines into ``p`` (VI.D) instead of merging ``p`` into them.

    Attributes
    ----------
    pose
        The configuration planned for (turned around with ``reverse``).
    keys
        The directed spines tried, ``(spine index, forward)``: merged into, or diverged
        out of.
    """

    def __init__(
        self,
        p: Pose,
        spines: Sequence[Spine],
        world: World,
        limits: Limits,
        *,
        index: SpineIndex | None = None,
        max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
        radius: float | None = None,
        reverse: bool = False,
        diverge: bool = False,
        validated: bool = True,
        rows: NDArray[np.intp] | None = None,
        maneuvers: Maneuvers | None = None,
        give_up: GiveUp | None = None,
    ) -> None:
        self.pose = p.flipped() if reverse else p
        self._give_up = give_up
        self.diverge = diverge
        idx = index if index is not None else SpineIndex(spines)
        self.radius = default_radius(limits, max_maneuvers) if radius is None else radius
        # Diverging from (k, fwd) into G is merging G turned around into (k, not fwd).
        start = self.pose.flipped() if diverge else self.pose
        man = maneuvers if maneuvers is not None else Maneuvers(start, world, limits)
        if man.p != start:
            raise ValueError("maneuvers were built for another configuration")
        self._free = man.start_free
        self._converted: dict[int, Entry[DivergeCandidate]] = {}
        self._converted_join: dict[tuple[int, int], Entry[DivergeCandidate]] = {}
        if not self._free:
            rows = np.zeros(0, dtype=np.intp)
        elif rows is None:
            rows = idx.near_rows(self.pose.point, self.radius)
        #: Target j: the directed spine ``keys[j]`` (spine ``rows[j // 2]``), and the one
        #: merged into.
        self._rows = rows
        self._tried = idx.directed(rows)
        merged = idx.directed(rows, turned=diverge)
        if not self._free:
            self._run: _MergeRun | None = None
            return
        self._run = _MergeRun(start, merged, world, limits, max_maneuvers=max_maneuvers,
                              maneuvers=man, first_only=True, fast=True,
                              frames=merged.frames(), check=validated)

    @property
    def keys(self) -> list[tuple[int, bool]]:
        """The directed spines tried, ``(spine index, forward)``: merged into, or diverged
        out of."""
        return [(sp.index, fwd) for sp, fwd in self._tried]

    def step(self) -> bool:
        """Search the next level; whether there was one to search."""
        run = self._run
        if run is None:
            return False
        if self._give_up is not None and run.level > 0:
            pending = np.array(run.pending(), dtype=np.intp)
            if pending.size:
                stop = self._give_up(run.level, self._rows[pending // 2])
                level = run.level
                run.give_up(pending[stop].tolist(), NoCandidate(
                    EndReason.GIVEN_UP, f"not searched from level {level} on"))
        return run.step()

    def merge_entries(self) -> list[Entry[MergeCandidate]]:
        """The merge candidates found so far as entries, in the step-10 order (none when
        diverging)."""
        if self._run is None or self.diverge:
            return []
        run = self._run
        found = [run.entry(j) for j in run.found_rows()]
        found += [e for j in sorted(run.joins) for e in run.joins[j]]
        found.sort(key=_entry_key)
        return found

    def diverge_entries(self) -> list[Entry[DivergeCandidate]]:
        """The diverge candidates found so far as entries, in the step-10 order (none
        when merging)."""
        if self._run is None or not self.diverge:
            return []
        found: list[Entry[DivergeCandidate]] = []
        for j in self._run.found_rows():
            made = self._converted.get(j)
            if made is None:
                spine, fwd = self._tried[j]
                made = self._converted[j] = _inverted_entry(self._run.entry(j), spine, fwd)
            found.append(made)
        for j in sorted(self._run.joins):
            for k, join in enumerate(self._run.joins[j]):
                made = self._converted_join.get((j, k))
                if made is None:
                    spine, fwd = self._tried[j]
                    made = self._converted_join[(j, k)] = _inverted_entry(join, spine, fwd)
                found.append(made)
        found.sort(key=_entry_key)
        return found

    def merges(self) -> list[MergeCandidate]:
        """The merge candidates found so far, in the step-10 order (none when
        diverging)."""
        return [e.candidate for e in self.merge_entries()]

    def diverges(self) -> list[DivergeCandidate]:
        """The diverge candidates found so far, in the step-10 order (none when
        merging)."""
        return [e.candidate for e in self.diverge_entries()]

    def found(self) -> bool:
        """Whether a candidate has been found."""
        return self._run is not None and bool(self._run.found_rows() or self._run.joins)

    def finish(self, reasons: bool | None = True) -> EndPortionResult:
        """Search every level left; the result (``reasons`` as :meth:`result`)."""
        while self.step():
            pass
        return self.result(reasons)

    def result(self, reasons: bool | None = True) -> EndPortionResult:
        """The result so far (directed spines still pending count as having failed);
        without ``reasons`` the failures of the spines are left out when a candidate was
        found; with ``None`` always, and the overall reason of a search without any
        candidate says only whether the configuration is free, blocked, or has no merge
        (diverge) at all (no spine's reason is looked at)."""
        pose = self.pose
        no_candidate = EndReason.NO_DIVERGE if self.diverge else EndReason.NO_MERGE
        if self._run is None:
            free = NoCandidate(EndReason.START_NOT_FREE, f"{pose} is not at clearance >= r0")
            return EndPortionResult(pose, reason=free)
        failures: dict[tuple[int, bool], NoCandidate] = {}
        if not reasons and self.found():
            return EndPortionResult(pose, tuple(self.merge_entries()),
                                    tuple(self.diverge_entries()))
        if reasons is None:
            n = len(self._tried)
            if self._run.man.blocked():
                why = NoCandidate(EndReason.START_BLOCKED, f"no maneuvering arc of {pose} "
                                  "can move")
            elif not n:
                why = NoCandidate(EndReason.NO_SPINE_NEAR, f"no spine given near {pose}")
            else:
                why = NoCandidate(no_candidate, f"none of the {n} directed spines tried near "
                                  f"{pose} gives a candidate")
            return EndPortionResult(pose, reason=why)
        for key, res in zip(self.keys, self._run.outcomes(), strict=True):
            if isinstance(res, NoCandidate):
                if self.diverge and res.reason is EndReason.NO_MERGE:
                    res = NoCandidate(EndReason.NO_DIVERGE, res.detail)
                failures[key] = res
        reason = None if self.found() else _overall_reason(pose, failures, len(self.keys),
                                                           self.radius, no_candidate)
        return EndPortionResult(pose, tuple(self.merge_entries()),
                                tuple(self.diverge_entries()), failures=failures,
                                reason=reason)


def _entry_key(e: Entry[_C]) -> tuple[int, int, int, float, float]:
    return e.key


def _inverted_entry(m: Entry[MergeCandidate], spine: Spine, forward: bool
                    ) -> Entry[DivergeCandidate]:
    """The diverge entry of the inverted problem's merge entry (its pieces inverted on
    use): the end pieces run in the opposite order, each in its own direction."""
    return Entry(spine.index, forward, spine.length - m.t, m.length, m.directions[::-1],
                 m.backward_arcs, m.arcs, m.merge_deflection,
                 lambda: _invert_candidate(m.candidate, spine, forward), stops=m.stops)


def end_portions(
    p: Pose,
    spines: Sequence[Spine],
    world: World,
    limits: Limits,
    *,
    index: SpineIndex | None = None,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    radius: float | None = None,
    reverse: bool = False,
    validated: bool = True,
    reasons: bool | None = True,
    rows: NDArray[np.intp] | None = None,
    maneuvers: Maneuvers | None = None,
    give_up: GiveUp | None = None,
) -> EndPortionResult:
    """Procedure End Portions, merging side (VI.F steps 1-2) over the spines near ``p``.

    Parameters
    ----------
    p
        The start configuration ``S``.
    spines
        The net's spines; both directions of each are tried.
    index
        A :class:`SpineIndex` of ``spines`` (built when ``None``; build it once per net).
    max_maneuvers
        ``k``.
    radius
        Search radius [m]; default :func:`default_radius`.
    reverse
        Plan for ``p`` turned around (the reversed-start refinement); the candidates then
        start at ``p.flipped()`` and are driven from ``p`` with :func:`flip_pieces`.
    validated
        Pass every candidate through :func:`planner.curves.validate` (the step-10
        selection keeps the first that passes). With ``False`` the candidates are checked
        by construction only (every piece's exact clearance and limits): for a caller that
        validates what it makes of them, as the query planner validates its path.
    reasons
        Give every directed spine without a candidate its reason in ``failures``. With
        ``False`` they are left out when some candidate was found (the overall reason of
        a search without any is always given): for a caller that only uses the
        candidates. With ``None`` the overall reason is the cheap one of
        :meth:`_EndPortionSearch.result` (for a caller that tries many sets of spines).
    rows
        The spines to try, as positions in ``index.spines`` (both directions of each),
        instead of those within ``radius``: for a caller that chooses them itself (the
        query planner examines spines in the order of a bound on the path's cost).
    maneuvers
        The maneuvering arcs of the configuration planned for (``p``, or ``p`` turned
        around with ``reverse``), shared between calls for the same configuration.
    give_up
        Called before each level after the first (``maneuvers.level(level)``, its arcs
        after ``level`` cusps) with the spines still searching (positions in
        ``index.spines``, one per pending direction); the spines it marks are searched no
        further and have no candidate from that level on (reason
        :attr:`EndReason.GIVEN_UP`): for a caller that knows no candidate of theirs from
        there on could be of use (the query planner, from a lower bound on the cost of
        the paths through them). A spine's candidate, when it has one, is the one it
        would have had without it.
    """
    return _EndPortionSearch(p, spines, world, limits, index=index,
                             max_maneuvers=max_maneuvers, radius=radius, reverse=reverse,
                             validated=validated, rows=rows, maneuvers=maneuvers,
                             give_up=give_up).finish(reasons)


def diverge_portions(
    g: Pose,
    spines: Sequence[Spine],
    world: World,
    limits: Limits,
    *,
    index: SpineIndex | None = None,
    max_maneuvers: int = DEFAULT_MAX_MANEUVERS,
    radius: float | None = None,
    reverse: bool = False,
    validated: bool = True,
    reasons: bool | None = True,
    rows: NDArray[np.intp] | None = None,
    maneuvers: Maneuvers | None = None,
    give_up: GiveUp | None = None,
) -> EndPortionResult:
    """Procedure End Portions, diverging side (VI.F steps 3-4) over the spines near ``g``.

    ``reverse=True`` plans for ``g`` turned around (the robot then reverses into ``g``);
    ``validated``, ``reasons``, ``rows`` and ``give_up`` as in :func:`end_portions`;
    ``maneuvers`` must be built for the configuration the inverted merge starts from
    (``g`` turned around, or ``g`` itself with ``reverse``).
    """
    return _EndPortionSearch(g, spines, world, limits, index=index,
                             max_maneuvers=max_maneuvers, radius=radius, reverse=reverse,
                             diverge=True, validated=validated, rows=rows,
                             maneuvers=maneuvers, give_up=give_up).finish(reasons)


__all__ = [
    "EndPortionResult",
    "diverge_portions",
    "end_portions",
]
