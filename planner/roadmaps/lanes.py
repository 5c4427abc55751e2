"""Lanes: parallel spines closer together than ``lane_spacing`` kept once.

A wall scanned by a laser and imported cell by cell is a staircase of short walls, and
the sensor-oriented method gives each step its own spine at ``w0`` (III.D.3 step 1a): a
straight corridor becomes a bundle of parallel spines a cell apart. Each of them
crosses every spine across the corridor, so the junctions grow with the product of the
bundles, and most of their turns are removed again (V.D: a spiral needs room on both
spines of its junction, and a step's spine is short), although a robot cannot keep to
lanes a few centimetres apart.

Before the junctions are made (step 2), :func:`thin_lanes` keeps of every such bundle
the spines that carry it: a spine is left out when it lies, every point of it, within
``lane_spacing`` of a longer parallel spine that is kept. The kept spines are unchanged
(each keeps its clearance of at least ``r0`` and its place at sonar distance from the
walls it was made for), so the net is the method's own net on fewer lines. The price is
choice: an end portion has fewer lines to merge onto, and a path may keep to the outer
of two lanes at a corner. This is our extension of the thesis, which assumes walls drawn
as lines; ``lane_spacing = 0`` (the default) leaves every spine (``docs/roadmaps.md``,
"Lanes").

Lengths in [m].
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from planner.roadmaps.spinenet import Spine


@dataclass(frozen=True)
class _Line:
    """A spine in the frame of its direction family: its offset across and its
    interval along [m]."""

    pos: int
    spine: Spine
    offset: float
    lo: float
    hi: float


def _direction(spine: Spine) -> tuple[float, float]:
    """The unit vector of the spine's line, the one of its two senses that points to
    positive ``x`` (or to positive ``y`` for a line along ``y``)."""
    dx, dy = spine.b.x - spine.a.x, spine.b.y - spine.a.y
    norm = math.hypot(dx, dy)
    ux, uy = dx / norm, dy / norm
    if ux < 0.0 or (ux == 0.0 and uy < 0.0):
        ux, uy = -ux, -uy
    return ux, uy


def _angle(spine: Spine) -> float:
    """The angle of :func:`_direction` [rad], in ``(-pi / 2, pi / 2]``."""
    ux, uy = _direction(spine)
    return math.atan2(uy, ux)


def _families(spines: Sequence[Spine], tol: float) -> list[list[_Line]]:
    """The spines (by position) in families of parallel lines (directions within
    ``tol`` [rad]), each in the frame of its family's first direction."""
    angled = sorted((_angle(s), pos) for pos, s in enumerate(spines))
    groups: list[list[int]] = []
    last = -math.inf
    for angle, pos in angled:
        if angle - last > tol:
            groups.append([])
        groups[-1].append(pos)
        last = angle
    # The angles lie in (-pi / 2, pi / 2]: a line near -pi / 2 is parallel to one near
    # pi / 2, with its sense turned (a family split across the wrap joins the first).
    if (len(groups) > 1
            and _angle(spines[groups[-1][-1]]) - _angle(spines[groups[0][0]]) >= math.pi - tol):
        groups[0] = groups.pop() + groups[0]
    out: list[list[_Line]] = []
    for group in groups:
        ux, uy = _direction(spines[group[0]])
        nx, ny = -uy, ux
        lines = []
        for pos in group:
            s = spines[pos]
            ta, tb = s.a.x * ux + s.a.y * uy, s.b.x * ux + s.b.y * uy
            lines.append(_Line(pos, s, s.a.x * nx + s.a.y * ny, min(ta, tb), max(ta, tb)))
        out.append(lines)
    return out


def _within(inner: _Line, outer: _Line, spacing: float) -> bool:
    """Whether every point of ``inner`` lies within ``spacing`` of ``outer`` (both ends
    do: the points within a distance of a segment make a convex set)."""
    across = abs(inner.offset - outer.offset)
    if across > spacing:
        return False
    overhang = math.sqrt(max(spacing * spacing - across * across, 0.0))
    return inner.lo >= outer.lo - overhang and inner.hi <= outer.hi + overhang


def thin_lanes(spines: Sequence[Spine], spacing: float, tol: float = 1e-9) -> list[Spine]:
    """The spines left when every spine lying within ``spacing`` of a longer parallel
    kept one is left out (module docstring).

    Parameters
    ----------
    spines
        A method's spines.
    spacing
        Lanes closer than this are one [m], >= 0; 0 keeps every spine.
    tol
        Directions within this angle are parallel [rad]; offsets within it count as
        within ``spacing`` [m].

    Returns
    -------
    list[Spine]
        The kept spines in their given order, renumbered (``index`` is the position in
        the list), each otherwise the same.

    Notes
    -----
    The spines are taken longest first (ties in their order), so that a bundle keeps
    the spine that carries most of it and is decided by spines already kept; the result
    does not depend on the order of ``spines`` beyond those ties.
    """
    if not math.isfinite(spacing) or spacing < 0.0:
        raise ValueError(f"spacing must be a finite number >= 0, got {spacing!r}")
    if spacing == 0.0 or len(spines) < 2:
        return [dataclasses.replace(s, index=i) for i, s in enumerate(spines)]
    reach = spacing + tol
    dropped: set[int] = set()
    for lines in _families(spines, tol):
        lines.sort(key=lambda ln: (-ln.spine.length, ln.pos))
        # The kept lines of the family by offset, so that only those within ``reach``
        # across are compared.
        offsets: list[float] = []
        kept: list[_Line] = []
        for ln in lines:
            lo = bisect.bisect_left(offsets, ln.offset - reach)
            hi = bisect.bisect_right(offsets, ln.offset + reach)
            if any(_within(ln, k, reach) for k in kept[lo:hi]):
                dropped.add(ln.pos)
                continue
            at = bisect.bisect_left(offsets, ln.offset)
            offsets.insert(at, ln.offset)
            kept.insert(at, ln)
    left = [s for pos, s in enumerate(spines) if pos not in dropped]
    return [dataclasses.replace(s, index=i) for i, s in enumerate(left)]


__all__ = ["thin_lanes"]
