"""The end-portions layer: Procedure End Portions (thesis VI).

A start ``S`` is brought onto a directed spine by end pieces (arcs driven forward or
backward, with a stop after each) and a forward C2 lead-in ``S0 -> S1`` that ends on the
spine with its heading and zero curvature (Procedure Merge, VI.C, VI.E); the last forward
departure is driven as spirals from rest wherever they fit (a sub-spiral sequence on the
``r_min`` circle, proposition 4.11, or one spiral on a larger admissible circle), so that
the robot stops only at cusps. Diverging out of a spine into a goal ``G`` is merging with
the problem inverted (VI.D). :func:`end_portions`
and :func:`diverge_portions` apply them to every directed spine the configuration can
reach (VI.F). ``docs/endportions.md`` has the geometry we rebuilt for the lost figures.
"""

from planner.endportions.candidates import (
    DivergeCandidate,
    EndReason,
    Entry,
    MergeCandidate,
    NoCandidate,
)
from planner.endportions.construction import (
    ALPHA_CAP,
)
from planner.endportions.index import (
    SpineIndex,
)
from planner.endportions.maneuvers import (
    DEFAULT_MAX_MANEUVERS,
    VISIBILITY_RANGE,
    ManeuverArc,
    Maneuvers,
    default_radius,
)
from planner.endportions.merging import (
    diverge,
    merge,
    merge_candidates,
)
from planner.endportions.procedure import (
    EndPortionResult,
    diverge_portions,
    end_portions,
)
from planner.endportions.reversal import (
    flip_pieces,
    invert_pieces,
    reverse_pieces,
)

__all__ = [
    "ALPHA_CAP",
    "DEFAULT_MAX_MANEUVERS",
    "VISIBILITY_RANGE",
    "DivergeCandidate",
    "EndPortionResult",
    "EndReason",
    "Entry",
    "ManeuverArc",
    "Maneuvers",
    "MergeCandidate",
    "NoCandidate",
    "SpineIndex",
    "default_radius",
    "diverge",
    "diverge_portions",
    "end_portions",
    "flip_pieces",
    "invert_pieces",
    "merge",
    "merge_candidates",
    "reverse_pieces",
]
