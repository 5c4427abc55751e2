"""Where a path meets the net: an end portion's entry into (or exit out of) a directed
spine, with the end pieces and the lead-in (lead-out) built only once chosen.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

from planner.curves.path import Piece, Segment
from planner.endportions.candidates import DivergeCandidate, Entry, MergeCandidate
from planner.endportions.reversal import flip_pieces
from planner.roadmaps.spinenet import DirectedSpine

_MakeEnds = Callable[[], tuple[tuple[Piece, ...], tuple[Segment, ...]]]


@dataclass(frozen=True)
class NetEnd:
    """One way onto the net (a source of the search) or off it (a target).

    Attributes
    ----------
    ds
        The directed spine the smooth piece starts (source) or ends (target) on.
    t
        Where on ``ds`` it starts or ends [m from the directed spine's start]: ``S1`` /
        ``G1``, or for a reversed end the stop on the opposite directed spine.
    cost
        The initial cost ``S -> S0 -> (ds, t)`` or final cost ``(ds, t) -> G0 -> G``.
    reversed
        Whether this end uses the reversed-start refinement.
    make
        Assembles :attr:`pieces` and :attr:`lead` (on first use: the search needs only
        the costs, the path only its two ends' pieces).
    backing
        Length of the backing line along the spine of a reversed end [m] (0 if none); it
        is appended to (prepended to) the last (first) backward piece at assembly.
    """

    ds: DirectedSpine
    t: float
    cost: float
    reversed: bool
    make: _MakeEnds = field(compare=False, repr=False)
    backing: float = 0.0

    @cached_property
    def _built(self) -> tuple[tuple[Piece, ...], tuple[Segment, ...]]:
        return self.make()

    @property
    def pieces(self) -> tuple[Piece, ...]:
        """The end pieces ``S -> S0`` (``G0 -> G``), without the backing line."""
        return self._built[0]

    @property
    def lead(self) -> tuple[Segment, ...]:
        """Forward segments that belong to the smooth piece (lead-in / lead-out; empty for
        a reversed end)."""
        return self._built[1]

    @property
    def has_lead(self) -> bool:
        """Whether :attr:`lead` is not empty, known without assembling it: a forward end
        always has one (at least the final spiral, or the short lead of a pose on the
        spine), a reversed end never."""
        return not self.reversed


def _merge_ends(m: Entry[MergeCandidate]) -> tuple[tuple[Piece, ...], tuple[Segment, ...]]:
    c = m.candidate
    return c.end_pieces, c.lead_in


def _diverge_ends(d: Entry[DivergeCandidate]) -> tuple[tuple[Piece, ...],
                                                        tuple[Segment, ...]]:
    c = d.candidate
    return c.end_pieces, c.lead_out


def _merge_flipped(m: Entry[MergeCandidate]) -> tuple[Piece, ...]:
    c = m.candidate
    return flip_pieces((*c.end_pieces, Piece(1, c.lead_in)))


def _diverge_flipped(d: Entry[DivergeCandidate]) -> tuple[Piece, ...]:
    c = d.candidate
    return flip_pieces((Piece(1, c.lead_out), *c.end_pieces))


class _Flipped:
    """A reversed end's pieces, flipped once for all the net ends that share them."""

    def __init__(self, make: Callable[[], tuple[Piece, ...]]) -> None:
        self._make = make
        self._pieces: tuple[Piece, ...] | None = None

    def ends(self) -> tuple[tuple[Piece, ...], tuple[Segment, ...]]:
        if self._pieces is None:
            self._pieces = self._make()
        return self._pieces, ()


__all__ = [
    "NetEnd",
]
