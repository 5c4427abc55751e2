"""Rest joins: one arc and a half-spiral from a pose at rest onto a spine."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.curves import ArcSegment, HalfSpiralSegment, validate
from planner.curves.spiral import ALPHA_MAX, CubicSpiral
from planner.endportions import end_portions, kernels, restjoin
from planner.endportions.candidates import MergeCandidate
from planner.endportions.construction import _frame
from planner.endportions.restjoin import REST_JOIN_RHO_MAX, rest_joins
from planner.geometry import Point, Pose, wrap_angle
from planner.limits import Limits
from planner.roadmaps import Spine, SpineKind
from planner.world import World
from tests.budget import examples
from tests.planner.endportions.joins import assert_stops_are_real_and_joins_c2
from tests.planner.endportions.rooms import room_with_a_spine

LIMITS = Limits(0.25, 2.0, 4.0)
OPEN = World.from_polygons([[0, 0], [40, 0], [40, 30], [0, 30]], name="open")


def _is_rest_join(c: MergeCandidate) -> bool:
    return isinstance(c.lead_in[-1], HalfSpiralSegment)


def _end_offset(start: Pose, mode: int, rho: float, spine: Spine, forward: bool
                ) -> tuple[float, float, float] | None:
    """The rest join's shape on radius ``rho`` assembled from its segments (not from the
    closed form the module solves): the end's offset from the spine's line [m], its
    position along it [m] and the arc's sweep [rad]; None when the half-spiral exceeds
    ALPHA_MAX."""
    _, alpha, d, _, _, _ = kernels.join_shape(rho, LIMITS.kappa_dot_max, ALPHA_MAX)
    if math.isnan(alpha):
        return None
    fr = _frame(spine, forward)
    sweep = ((fr.phi - start.theta) * mode) % (2.0 * math.pi) - 0.5 * alpha
    arc = ArcSegment(start, rho * max(sweep, 0.0) + 1e-12, mode / rho)
    half = HalfSpiralSegment(arc.end(1), CubicSpiral(d, mode * alpha), False)
    end = half.end(1)
    rel = np.array([end.x, end.y]) - fr.e0
    return float(rel @ fr.n), float(rel @ fr.u), sweep


def _crossing(start: Pose, mode: int, lo: float, hi: float, spine: Spine, forward: bool
              ) -> tuple[float, tuple[float, float, float]] | None:
    """The radius [m] in ``[lo, hi]`` where the assembled end's offset from the spine's
    line changes sign, to 1e-12 relative, and the shape there (bisection; None where a
    radius between has no half-spiral)."""
    low = _end_offset(start, mode, lo, spine, forward)
    if low is None:
        return None
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        at = _end_offset(start, mode, mid, spine, forward)
        if at is None:
            return None
        if (at[0] > 0.0) == (low[0] > 0.0):
            lo, low = mid, at
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return lo, low


@settings(max_examples=examples(25))
@given(st.floats(-3.0, 3.0), st.floats(-2.0, 8.0), st.floats(-math.pi, math.pi),
       st.floats(0.5, 6.0), st.booleans())
def test_rest_joins_end_on_the_spine_c2_within_the_limits_and_miss_none(
    left: float, along: float, theta: float, length: float, forward: bool
) -> None:
    """From a pose beside a spine in open space, the rest join leaves the pose on an arc
    of at most kappa_max, ends on the spine with its heading and zero curvature, is C2
    within the limits and clear; and a dense scan of the radius, with the shape assembled
    from its segments and each sign change of its offset refined by bisection, finds no
    join that the search misses or that is shorter than the search's."""
    spine = Spine(0, Point(12.0, 15.0), Point(12.0 + length, 15.0), SpineKind.WALL)
    start = Pose(12.0 + along, 15.0 + left, theta)
    c = rest_joins(start, spine, forward, OPEN, LIMITS)
    if c is not None:
        assert c.s0 == start and c.end_pieces == () and c.non_cusp_stops == 0
        first = c.lead_in[0]
        assert abs(float(first.kappa([0.0])[0])) <= LIMITS.kappa_max + 1e-12
        s1 = c.s1
        assert abs(s1.y - 15.0) <= 1e-7
        assert abs(wrap_angle(s1.theta - (0.0 if forward else math.pi))) <= 1e-7
        assert min(spine.a.x, spine.b.x) - 1e-9 <= s1.x <= max(spine.a.x, spine.b.x) + 1e-9
        assert [str(v) for v in validate(c.path(), OPEN, LIMITS)] == []
        assert_stops_are_real_and_joins_c2(c.path(), LIMITS)
    rhos = np.geomspace(1.0 / LIMITS.kappa_max, REST_JOIN_RHO_MAX, 800)
    shortest = math.inf
    for mode in (1, -1):
        shapes = [_end_offset(start, mode, float(r), spine, forward) for r in rhos]
        for k in range(len(rhos) - 1):
            a, b = shapes[k], shapes[k + 1]
            if a is None or b is None or (a[0] > 0.0) == (b[0] > 0.0):
                continue
            root = _crossing(start, mode, float(rhos[k]), float(rhos[k + 1]), spine, forward)
            if root is None:
                continue
            rho, (_, at, sweep) = root
            # A clear crossing, well inside the spine and on a forward sweep.
            if not (0.05 < at < length - 0.05 and sweep > 0.05):
                continue
            half = kernels.join_shape(rho, LIMITS.kappa_dot_max, ALPHA_MAX)[0]
            shortest = min(shortest, rho * sweep + half)
    if math.isfinite(shortest):
        assert c is not None and c.length <= shortest + 1e-6, (c, shortest)


#: Rooms of ``room_with_a_spine`` (width, height, x0, fx, fy, theta) and the direction
#: merged into, where the merge procedure's level-0 choice stops on the way (its arc
#: meets the tangent line with a curvature jump) and a rest join exists.
STOPPING_ROOMS = [
    ((5.0659, 3.7212, 0.8, 0.5622, 0.2589, -1.6231), False),
    ((5.1349, 2.9628, 1.0129, 0.6065, 0.4333, 0.4661), True),
    ((3.4674, 4.6062, 0.8078, 0.2755, 0.1206, 2.8027), True),
    ((4.451, 3.6341, 1.5089, 0.4992, 0.3702, -1.0565), True),
]


@pytest.mark.parametrize(("room", "forward"), STOPPING_ROOMS)
def test_a_merge_that_would_stop_on_the_way_gets_a_rest_join_beside_it(
    room: tuple[float, ...], forward: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The spine's merge of the levels stops on the way; beside it the end portions offer
    rest joins onto the same spine (from S, or from a cusp), with no stop, valid and C2,
    for the cost to choose. Without rest joins only the stopping merge is there."""
    world, spine, p = room_with_a_spine(*room, LIMITS.r0)
    ep = end_portions(p, [spine], world, LIMITS, validated=False)
    mine = [e for e in ep.merge_entries if e.forward == forward]
    joins = [e for e in mine if _is_rest_join(e.candidate)]
    assert joins and all(e.stops == 0 for e in joins)
    assert any(e.stops > 0 and not _is_rest_join(e.candidate) for e in mine)
    for e in joins:
        assert [str(v) for v in validate(e.candidate.path(), world, LIMITS)] == []
        assert_stops_are_real_and_joins_c2(e.candidate.path(), LIMITS)

    monkeypatch.setattr(restjoin, "search", lambda *args, **kwargs: {})
    without = end_portions(p, [spine], world, LIMITS, validated=False)
    mine = [e for e in without.merge_entries if e.forward == forward]
    assert len(mine) == 1 and mine[0].stops > 0
