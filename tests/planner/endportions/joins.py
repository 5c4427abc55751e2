"""Checks of where a path stops and how its segments join (shared by the tests)."""

from __future__ import annotations

import itertools

from planner.curves import CURVATURE_TOL, LIMIT_RTOL, Path
from planner.limits import Limits


def assert_stops_are_real_and_joins_c2(path: Path, limits: Limits) -> None:
    """Every stop between pieces driven the same way is at a real curvature jump (one the
    robot can only take at rest), and is counted; inside a piece every join keeps the
    curvature, and the smooth piece keeps kappa_dot_max."""
    jumps = 0
    for a, b in itertools.pairwise(path.pieces):
        ka = float(a.segments[-1].kappa(a.segments[-1].length)[0])
        kb = float(b.segments[0].kappa(0.0)[0])
        if a.direction == b.direction:
            assert abs(kb - ka) > CURVATURE_TOL, "a stop where the curvature is continuous"
            jumps += 1
    assert path.non_cusp_stops == jumps
    for piece in path.pieces:
        for x, y in itertools.pairwise(piece.segments):
            assert abs(float(x.kappa(x.length)[0]) - float(y.kappa(0.0)[0])) <= CURVATURE_TOL
        if piece.smooth:
            for seg in piece.segments:
                assert seg.max_abs_kappa_dot <= limits.kappa_dot_max * (1.0 + LIMIT_RTOL)
