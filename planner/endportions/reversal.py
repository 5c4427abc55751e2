"""Pieces played backwards, inverted or driven turned around (thesis VI.D, VI.F).

:func:`invert_pieces` turns a merge into a diverge (order reversed, headings turned by
pi, directions kept); :func:`reverse_pieces` plays the same motion backwards; and
:func:`flip_pieces` drives the same trace with the robot turned around, which the
reversed-start refinement of VI.F uses.
"""

from __future__ import annotations

from collections.abc import Sequence

from planner.curves.path import ArcSegment, HalfSpiralSegment, Line, Piece, Segment, SpiralSegment
from planner.curves.spiral import CubicSpiral


def _flip_segment(seg: Segment) -> Segment:
    """The same trace with the heading turned by pi (driven in the other direction)."""
    start = seg.start.flipped()
    if isinstance(seg, Line):
        return Line(start, seg.length)
    if isinstance(seg, ArcSegment):
        return ArcSegment(start, seg.length, -seg.curvature)
    if isinstance(seg, HalfSpiralSegment):
        return HalfSpiralSegment(start, CubicSpiral(seg.spiral.d, -seg.spiral.alpha),
                                 seg.first)
    return SpiralSegment(start, CubicSpiral(seg.spiral.d, -seg.spiral.alpha))


def _reverse_segment(seg: Segment, direction: int) -> Segment:
    """The segment driven from its end back to its start, heading kept."""
    start = seg.end(direction)
    if isinstance(seg, Line):
        return Line(start, seg.length)
    if isinstance(seg, ArcSegment):
        return ArcSegment(start, seg.length, seg.curvature)
    if isinstance(seg, HalfSpiralSegment):
        # Played backwards the second half is the first half of the same spiral.
        return HalfSpiralSegment(start, seg.spiral, not seg.first)
    # A cubic spiral is symmetric: played backwards it is the same spiral from the end.
    return SpiralSegment(start, seg.spiral)


def flip_pieces(pieces: Sequence[Piece]) -> tuple[Piece, ...]:
    """The same trace, in the same order, with the robot turned around.

    Each heading turns by pi, each direction is negated and each curvature negated, so the
    positions are unchanged. Applied twice it is the identity (headings up to wrapping).
    """
    return tuple(
        Piece(-p.direction, tuple(_flip_segment(s) for s in p.segments), p.smooth)
        for p in pieces
    )


def reverse_pieces(pieces: Sequence[Piece]) -> tuple[Piece, ...]:
    """The same motion played backwards by the same robot.

    The order of pieces and of segments is reversed, each piece is driven in the opposite
    direction, headings and curvatures are kept. Applied twice it is the identity.
    """
    return tuple(
        Piece(
            -p.direction,
            tuple(_reverse_segment(s, p.direction) for s in reversed(p.segments)),
            p.smooth,
        )
        for p in reversed(pieces)
    )


def invert_pieces(pieces: Sequence[Piece]) -> tuple[Piece, ...]:
    """Procedure Diverge's inversion: order reversed, headings turned by pi, directions kept.

    ``reverse_pieces(flip_pieces(pieces))``: the path of the inverted problem becomes the
    path of the original one (forward pieces stay forward).
    """
    return reverse_pieces(flip_pieces(pieces))


__all__ = [
    "flip_pieces",
    "invert_pieces",
    "reverse_pieces",
]
