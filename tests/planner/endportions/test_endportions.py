"""End portions (thesis VI): tangents, Procedure Merge, Diverge, End Portions."""

from __future__ import annotations

import concurrent.futures
import itertools
import math
import os
import subprocess
import sys
from collections.abc import Sequence
from typing import Any, TypeVar

import numba
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from planner.curves import (
    ALPHA_MAX,
    ArcSegment,
    ArcSpec,
    CubicSpiral,
    HalfSpiralSegment,
    Line,
    LineSpec,
    Path,
    PieceSpec,
    SpiralSegment,
    SpiralSpec,
    beta,
    br2,
    r_min_circle,
    validate,
)
from planner.endportions import (
    ALPHA_CAP,
    DEFAULT_MAX_MANEUVERS,
    DivergeCandidate,
    EndPortionResult,
    EndReason,
    Maneuvers,
    MergeCandidate,
    NoCandidate,
    SpineIndex,
    default_radius,
    diverge,
    diverge_portions,
    end_portions,
    flip_pieces,
    invert_pieces,
    merge,
    merge_candidates,
    reverse_pieces,
)
from planner.endportions.construction import _Context, _departure_spirals, join_spiral
from planner.geometry import Point, Pose, point_segment_distance
from planner.limits import Limits
from planner.roadmaps import Spine, SpineKind, directed_heading, directed_pose
from planner.world import OfficeLayout, World, synthetic_office_layout
from tests.budget import examples
from tests.planner.endportions.joins import assert_stops_are_real_and_joins_c2
from tests.planner.endportions.rooms import room_with_a_spine
from tests.planner.endportions.tangents import common_tangents

LIMITS = Limits(0.25, 2.0, 4.0)
R = r_min_circle(LIMITS.kappa_max)
BETA = beta(LIMITS.kappa_max, LIMITS.kappa_dot_max)

OPEN = World.from_polygons([[0, 0], [20, 0], [20, 12], [0, 12]], name="open")
OPEN_SPINE = Spine(0, Point(2.0, 6.0), Point(18.0, 6.0), SpineKind.WALL)
ROOM = World.from_polygons([[0, 0], [6, 0], [6, 4], [0, 4]], name="room")
ROOM_SPINE = Spine(0, Point(1.0, 2.0), Point(5.0, 2.0), SpineKind.WALL)


def _violations(path: Path, world: World) -> list[str]:
    return [str(v) for v in validate(path, world, LIMITS, require_smooth_middle=True)]


def _pose_close(a: Pose, b: Pose, tol: float = 1e-6) -> bool:
    return a.distance_to(b) <= tol and abs(math.remainder(a.theta - b.theta, 2 * math.pi)) <= tol


# --- tangents ---------------------------------------------------------------------------


def _brute_tangent(c1: Point, o1: int, c2: Point, o2: int, r: float) -> list[float]:
    """Headings psi where the contact points of both circles lie on one forward line."""

    def parts(psi: float) -> tuple[float, float]:
        ux, uy = math.cos(psi), math.sin(psi)
        rx, ry = uy, -ux
        dx = c2.x + o2 * r * rx - (c1.x + o1 * r * rx)
        dy = c2.y + o2 * r * ry - (c1.y + o1 * r * ry)
        return ux * dy - uy * dx, ux * dx + uy * dy

    # A full period, offset so that no round angle (where roots like 0 or pi lie) is a node.
    grid = np.linspace(-math.pi, math.pi, 4001) + 1.234e-4
    f = [parts(float(g))[0] for g in grid]
    roots: list[float] = []
    for k in range(len(grid) - 1):
        if (f[k] > 0.0) == (f[k + 1] > 0.0):
            continue
        lo, hi, flo = float(grid[k]), float(grid[k + 1]), f[k]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            fm = parts(mid)[0]
            if (fm > 0.0) == (flo > 0.0):
                lo, flo = mid, fm
            else:
                hi = mid
        if parts(lo)[1] > 0.0 and all(abs(math.remainder(lo - q, 2 * math.pi)) > 1e-6
                                      for q in roots):
            roots.append(lo)
    return roots


coords = st.floats(-5.0, 5.0)
orient = st.sampled_from([1, -1])


@settings(max_examples=examples(60))
@given(coords, coords, orient, coords, coords, orient, st.floats(0.3, 2.0))
def test_common_tangent_matches_brute_force(
    x1: float, y1: float, o1: int, x2: float, y2: float, o2: int, r: float
) -> None:
    c1, c2 = Point(x1, y1), Point(x2, y2)
    d = math.hypot(x2 - x1, y2 - y1)
    assume(d > 1e-2 and abs(d - 2 * r) > 1e-3)
    t = common_tangents(c1, o1, c2, o2, r)
    brute = _brute_tangent(c1, o1, c2, o2, r)
    if t is None:
        assert o1 != o2 and d < 2 * r
        assert brute == []
        return
    assert len(brute) == 1
    assert abs(math.remainder(t.heading - brute[0], 2 * math.pi)) < 1e-6
    u = np.array([math.cos(t.heading), math.sin(t.heading)])
    for c, o, q in ((c1, o1, t.p1), (c2, o2, t.p2)):
        rel = np.array([c.x - q.x, c.y - q.y])
        assert abs(np.linalg.norm(rel) - r) < 1e-9
        assert abs(rel @ u) < 1e-9
        # The centre lies o * r to the left of the heading.
        assert (u[0] * rel[1] - u[1] * rel[0]) * o > 0
    assert (np.array([t.p2.x - t.p1.x, t.p2.y - t.p1.y]) @ u) >= -1e-9


# --- extremities --------------------------------------------------------------------------


def _office() -> tuple[OfficeLayout, World]:
    layout = synthetic_office_layout(6, 1)
    return layout, World(layout.to_map())


OFFICE_LAYOUT, OFFICE = _office()


@settings(max_examples=examples(25))
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(-math.pi, math.pi),
       st.integers(0, 5))
def test_extremity_is_exact(u: float, v: float, theta: float, room_i: int) -> None:
    """The extremity keeps r0, and a little further along the arc does not, at every
    level."""
    room = OFFICE_LAYOUT.rooms[room_i]
    r = room.interior
    p = Pose(r.x0 + u * (r.x1 - r.x0), r.y0 + v * (r.y1 - r.y0), theta)
    assume(bool(OFFICE.is_clear(np.array([[p.x, p.y]]), LIMITS.r0)[0]))
    man = Maneuvers(p, OFFICE, LIMITS)
    for arc in (a for level in range(DEFAULT_MAX_MANEUVERS + 1) for a in man.level(level)):
        if arc.extent > 0.0:
            clear = OFFICE.arc_clearance(arc.segment(arc.extent).arc(arc.direction))
            assert clear >= LIMITS.r0 - 1e-12
        if not arc.full:
            beyond = OFFICE.arc_clearance(arc.segment(arc.extent + 1e-6).arc(arc.direction))
            assert beyond < LIMITS.r0
        else:
            assert OFFICE.arc_clearance(arc.segment(2 * math.pi).arc(arc.direction)) >= LIMITS.r0


@settings(max_examples=examples(25))
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(-math.pi, math.pi),
       st.integers(0, 5))
def test_extremities_on_all_walls_are_those_on_the_local_ones(u: float, v: float,
                                                              theta: float,
                                                              room_i: int) -> None:
    """Where the walls near p do not cover a circle, its extent comes from all the world's
    walls: the same at every level as from local walls that do."""
    from planner.endportions.maneuvers import _LocalWalls

    room = OFFICE_LAYOUT.rooms[room_i]
    r = room.interior
    p = Pose(r.x0 + u * (r.x1 - r.x0), r.y0 + v * (r.y1 - r.y0), theta)
    assume(bool(OFFICE.is_clear(np.array([[p.x, p.y]]), LIMITS.r0)[0]))
    near = Maneuvers(p, OFFICE, LIMITS)
    far = Maneuvers(p, OFFICE, LIMITS)
    far._local = _LocalWalls(OFFICE, np.array([p.x, p.y]), 0.1)  # covers no circle
    for level in range(DEFAULT_MAX_MANEUVERS + 1):
        for a, b in zip(near.level(level), far.level(level), strict=True):
            assert (a.full, a.extent) == (b.full, b.extent)


# --- the six relative configurations in an open world --------------------------------


#: Limits with a small beta (15 deg): with the default ones (beta = 124 deg) the O modes
#: have no forward merge below 180 deg, so they are exercised here.
LOW_BETA = Limits(0.25, 2.0, 40.0)


@pytest.mark.parametrize(
    ("limits", "pose", "forward", "mode"),
    [
        (LIMITS, Pose(5.0, 6.2, 0.0), True, "LL"),
        (LIMITS, Pose(5.0, 5.8, 0.0), True, "RR"),
        (LIMITS, Pose(5.0, 9.0, 0.0), True, "LR"),
        (LIMITS, Pose(5.0, 3.0, 0.0), True, "RL"),
        (LOW_BETA, Pose(5.0, 7.0, 0.0), True, "LL"),
        (LOW_BETA, Pose(5.0, 5.0, 0.0), True, "RR"),
        (LOW_BETA, Pose(5.0, 7.0, math.pi), True, "LR"),
        (LOW_BETA, Pose(5.0, 7.0, 0.0), False, "RL"),
        (LOW_BETA, Pose(5.0, 5.0, 0.0), True, "OL"),
        (LOW_BETA, Pose(5.0, 7.0, 0.0), True, "OR"),
        (LOW_BETA, Pose(5.0, 5.5, 0.5), False, "OL"),
    ],
)
def test_modes_give_expected_structure(
    limits: Limits, pose: Pose, forward: bool, mode: str
) -> None:
    cands = merge_candidates(pose, OPEN_SPINE, forward, OPEN, limits, max_maneuvers=0)
    assert isinstance(cands, tuple), cands
    matching = [c for c in cands if c.mode == mode]
    assert matching, [c.mode for c in cands]
    r = r_min_circle(limits.kappa_max)
    b = beta(limits.kappa_max, limits.kappa_dot_max)
    for cand in matching:
        assert validate(cand.path(), OPEN, limits) == []
        # arc [-> line] -> spiral: at most one departure arc, the lead-in ends with the spiral.
        assert len(cand.end_pieces) <= 1
        assert all(len(p.segments) == 1 for p in cand.end_pieces)
        assert all(isinstance(p.segments[0], ArcSegment) for p in cand.end_pieces)
        kinds = [type(s).__name__ for s in cand.lead_in]
        assert kinds[-1] == "SpiralSegment" and "ArcSegment" not in kinds
        final = cand.lead_in[-1]
        assert isinstance(final, SpiralSegment)
        assert abs(abs(final.spiral.alpha) - cand.merge_deflection) < 1e-12
        assert b <= cand.merge_deflection <= ALPHA_CAP
        assert abs(final.spiral.radius - r) < 1e-9
        assert _pose_close(cand.s1, directed_pose(OPEN_SPINE, forward, cand.entry_t))
        # S1 in front of the projection of the circle.
        o = 1 if cand.mode[1] == "L" else -1
        centre = Point(pose.x - o * r * math.sin(pose.theta), pose.y + o * r * math.cos(pose.theta))
        phi = directed_heading(OPEN_SPINE, forward)
        start = directed_pose(OPEN_SPINE, forward, 0.0)
        t_c = (centre.x - start.x) * math.cos(phi) + (centre.y - start.y) * math.sin(phi)
        t_lo = max(0.0, t_c - r)
        assert cand.entry_t >= t_lo - 1e-9
        # Largest deflection: no entry point closer to the projection admits a tangent path
        # with beta <= alpha <= cap (brute force over entry points, classical tangents) --
        # except, for a forward departure that the smooth part starts with (step 6.4), closer
        # entries whose departure turn no spiral can make (below beta or above 280 deg), so
        # that the robot would stop there.
        nonstop_forward = cand.backward_arcs == 0 and not cand.end_pieces
        sigma = 1 if final.spiral.alpha > 0 else -1
        n = (-math.sin(phi), math.cos(phi))
        for t in np.linspace(t_lo, cand.entry_t, 400):
            if t > cand.entry_t - 1e-3:
                break
            s1 = directed_pose(OPEN_SPINE, forward, float(t))
            c2 = Point(s1.x + sigma * r * n[0], s1.y + sigma * r * n[1])
            tan = common_tangents(centre, o, c2, sigma, r)
            if tan is None:
                continue
            a = (sigma * (phi - tan.heading)) % (2 * math.pi)
            if not b + 1e-6 <= a <= ALPHA_CAP - 1e-6:
                continue
            delta = (o * (tan.heading - pose.theta)) % (2 * math.pi)
            assert nonstop_forward, (t, math.degrees(a))
            if b - 1e-6 <= delta <= ALPHA_MAX + 1e-6:
                # A departure spiral was possible there, but its bounding region is not clear.
                dep = CubicSpiral.from_radius(r, o * min(delta, ALPHA_MAX))
                region = br2(dep, pose)
                assert not region.is_clear(OPEN.walls.a, OPEN.walls.b, limits.r0), (
                    t, math.degrees(a), math.degrees(delta)
                )


@settings(max_examples=examples(20))
@given(st.floats(3.0, 17.0), st.floats(1.0, 11.0), st.floats(-math.pi, math.pi), st.booleans())
def test_open_world_merges_validate(x: float, y: float, theta: float, forward: bool) -> None:
    p = Pose(x, y, theta)
    res = merge(p, OPEN_SPINE, forward, OPEN, LIMITS)
    if isinstance(res, NoCandidate):
        assert res.reason in (EndReason.NO_MERGE, EndReason.SPINE_NOT_VISIBLE)
        return
    assert _violations(res.path(), OPEN) == []
    assert res.path().start == p or _pose_close(res.path().start, p)
    assert 0.0 <= res.entry_t <= OPEN_SPINE.length
    if isinstance(res.lead_in[-1], HalfSpiralSegment):
        # A rest join: it has no final turn (its deflection is its whole turn), no stop.
        assert res.non_cusp_stops == 0
        return
    if res.merge_deflection < BETA:
        # Only step 6.4's smooth and joined merges turn below beta, down to a floor.
        from planner.endportions.kernels import LOW_TURN_FRACTION

        assert res.non_cusp_stops == 0
        assert res.merge_deflection >= LOW_TURN_FRACTION * BETA - 1e-12
        return
    # The pruning radius of End Portions never hides a spine that gives a merge of the
    # thesis's final turn (the query planner examines spines by cost, not by radius).
    dist = point_segment_distance(
        np.array([x, y]), OPEN_SPINE.a.as_array(), OPEN_SPINE.b.as_array()
    )
    assert float(dist) <= default_radius(LIMITS, DEFAULT_MAX_MANEUVERS)


# --- maneuvers and selection -------------------------------------------------------------


def test_start_facing_wall_needs_backward_arc() -> None:
    p = Pose(3.0, 3.3, math.pi / 2)  # 0.7 m from the top wall, facing it
    cand = merge(p, ROOM_SPINE, True, ROOM, LIMITS)
    assert isinstance(cand, MergeCandidate)
    assert cand.backward_arcs >= 1
    assert cand.end_pieces[0].direction == -1
    assert _violations(cand.path(), ROOM) == []


def test_k_caps_the_maneuvers() -> None:
    p = Pose(3.0, 0.5, -math.pi / 2)  # facing the bottom wall
    none = merge(p, ROOM_SPINE, True, ROOM, LIMITS, max_maneuvers=0)
    assert isinstance(none, NoCandidate) and none.reason is EndReason.NO_MERGE
    one = merge(p, ROOM_SPINE, True, ROOM, LIMITS, max_maneuvers=1)
    assert isinstance(one, MergeCandidate)
    assert len(one.end_pieces) == 2  # an arc to its extremity, a cusp, the departure arc
    assert one.end_pieces[0].direction != one.end_pieces[1].direction
    assert _violations(one.path(), ROOM) == []
    many = merge(p, ROOM_SPINE, True, ROOM, LIMITS, max_maneuvers=3)
    assert isinstance(many, MergeCandidate) and len(many.end_pieces) == 2


def test_deep_maneuvers_in_a_small_room() -> None:
    p = Pose(0.5, 2.0, math.pi)  # at the left wall, facing it, on the spine's line
    assert isinstance(merge(p, ROOM_SPINE, False, ROOM, LIMITS, max_maneuvers=2), NoCandidate)
    cand = merge(p, ROOM_SPINE, False, ROOM, LIMITS, max_maneuvers=3)
    assert isinstance(cand, MergeCandidate)
    dirs = [piece.direction for piece in cand.end_pieces]
    # Three arcs to their extremities, then from the last cusp the smooth part starts at
    # once (its departure driven as spirals): every stop is a cusp.
    assert len(dirs) == 3 and all(a != b for a, b in itertools.pairwise([*dirs, 1]))
    assert cand.non_cusp_stops == 0 and cand.path().non_cusp_stops == 0
    assert _violations(cand.path(), ROOM) == []


def _key(c: MergeCandidate) -> tuple[int, int]:
    return (c.backward_arcs, c.arcs)


@pytest.mark.parametrize(
    ("world", "spine", "pose", "forward"),
    [
        (OPEN, OPEN_SPINE, Pose(5.0, 9.0, 0.0), True),
        (OPEN, OPEN_SPINE, Pose(5.0, 9.0, math.pi / 2), False),
        (ROOM, ROOM_SPINE, Pose(3.0, 3.3, math.pi / 2), True),
    ],
)
def test_selection_prefers_fewer_backward_arcs_then_fewer_arcs(
    world: World, spine: Spine, pose: Pose, forward: bool
) -> None:
    cands = merge_candidates(pose, spine, forward, world, LIMITS)
    assert isinstance(cands, tuple) and cands
    chosen = merge(pose, spine, forward, world, LIMITS)
    assert isinstance(chosen, MergeCandidate)
    assert _key(chosen) == min(_key(c) for c in cands)
    assert chosen == cands[0]
    for c in cands:
        assert _violations(c.path(), world) == []


def test_selection_has_alternatives_to_choose_from() -> None:
    cands = merge_candidates(Pose(5.0, 9.0, 0.0), OPEN_SPINE, True, OPEN, LIMITS)
    assert isinstance(cands, tuple)
    assert any(c.backward_arcs > 0 for c in cands)
    assert cands[0].backward_arcs == 0


# --- reasons -------------------------------------------------------------------------------


def test_start_not_free() -> None:
    res = merge(Pose(0.1, 2.0, 0.0), ROOM_SPINE, True, ROOM, LIMITS)
    assert isinstance(res, NoCandidate) and res.reason is EndReason.START_NOT_FREE
    ep = end_portions(Pose(0.1, 2.0, 0.0), [ROOM_SPINE], ROOM, LIMITS)
    assert not ep.merges and ep.reason is not None
    assert ep.reason.reason is EndReason.START_NOT_FREE


def test_start_blocked_in_a_slot() -> None:
    slot = World.from_polygons([[0.0, 0.0], [10.0, 0.0], [10.0, 0.5], [0.0, 0.5]], name="slot")
    spine = Spine(0, Point(1.0, 0.25), Point(9.0, 0.25), SpineKind.BISECTOR)
    # Turned off the spine's heading, no maneuvering arc can move in the slot.
    res = merge(Pose(5.0, 0.25, 0.3), spine, True, slot, LIMITS)
    assert isinstance(res, NoCandidate) and res.reason is EndReason.START_BLOCKED
    # Along the spine it is already on it and drives on.
    on = merge(Pose(5.0, 0.25, 0.0), spine, True, slot, LIMITS)
    assert isinstance(on, MergeCandidate) and on.mode == "ON"


def test_spine_behind_a_wall_is_not_visible() -> None:
    world = World.from_polygons(
        [[0, 0], [20, 0], [20, 12], [0, 12]], [[[0.2, 5.9], [19.8, 5.9], [19.8, 6.1], [0.2, 6.1]]]
    )
    spine = Spine(0, Point(2.0, 7.5), Point(18.0, 7.5), SpineKind.WALL)
    p = Pose(10.0, 4.5, math.pi / 2)
    # Without the wall the merge exists; the wall blocks every construction.
    assert isinstance(merge(p, spine, True, OPEN, LIMITS), MergeCandidate)
    res = merge(p, spine, True, world, LIMITS)
    assert isinstance(res, NoCandidate) and res.reason is EndReason.SPINE_NOT_VISIBLE


def test_no_spine_near() -> None:
    far = Spine(0, Point(17.0, 11.0), Point(18.0, 11.0), SpineKind.WALL)
    ep = end_portions(Pose(3.0, 1.0, 0.0), [far], OPEN, LIMITS, radius=2.0)
    assert ep.reason is not None and ep.reason.reason is EndReason.NO_SPINE_NEAR


# --- reversing -----------------------------------------------------------------------------


segment_specs = st.one_of(
    st.floats(0.05, 2.0).map(LineSpec),
    st.tuples(st.floats(0.05, 2.0), st.floats(0.3, 2.0), st.sampled_from([1, -1])).map(
        lambda t: ArcSpec(t[0], t[2] * t[1])
    ),
    st.tuples(st.floats(0.1, 2.0), st.floats(-2.5, 2.5)).filter(lambda t: t[1] != 0).map(
        lambda t: SpiralSpec(CubicSpiral(t[0], t[1]))
    ),
)
piece_specs = st.builds(
    PieceSpec,
    st.sampled_from([1, -1]),
    st.lists(segment_specs, min_size=1, max_size=3).map(tuple),
)


def _same_pieces(a: tuple, b: tuple) -> bool:
    if len(a) != len(b):
        return False
    for pa, pb in zip(a, b, strict=True):
        if pa.direction != pb.direction or len(pa.segments) != len(pb.segments):
            return False
        for sa, sb in zip(pa.segments, pb.segments, strict=True):
            if type(sa) is not type(sb) or not _pose_close(sa.start, sb.start, 1e-9):
                return False
            if abs(sa.length - sb.length) > 1e-9:
                return False
            if isinstance(sa, ArcSegment) and abs(sa.curvature - sb.curvature) > 1e-12:
                return False
            if isinstance(sa, SpiralSegment) and abs(sa.spiral.alpha - sb.spiral.alpha) > 1e-12:
                return False
    return True


BIG = World.from_polygons([[-100, -100], [100, -100], [100, 100], [-100, 100]], name="big")


@settings(max_examples=examples(25))
@given(st.lists(piece_specs, min_size=1, max_size=3), st.floats(-math.pi, math.pi))
def test_reverse_flip_invert(pieces: list[PieceSpec], theta: float) -> None:
    path = Path.from_segments(Pose(1.0, -2.0, theta), *pieces)
    ps = path.pieces
    for op in (reverse_pieces, flip_pieces, invert_pieces):
        assert _same_pieces(op(op(ps)), ps)
    samples = path.sample(0.05)
    rev = Path(reverse_pieces(ps))
    assert _pose_close(rev.start, path.end, 1e-9) and _pose_close(rev.end, path.start, 1e-9)
    # Played backwards: the same poses (heading kept), in the opposite order.
    back = rev.sample(0.05)
    assert np.allclose(back.x[::-1], samples.x, atol=1e-7)
    assert np.allclose(back.y[::-1], samples.y, atol=1e-7)
    assert np.allclose(np.cos(back.theta[::-1] - samples.theta), 1.0, atol=1e-9)
    flipped = Path(flip_pieces(ps)).sample(0.05)
    assert np.allclose(flipped.x, samples.x, atol=1e-7)
    assert np.allclose(flipped.y, samples.y, atol=1e-7)
    assert np.allclose(np.cos(flipped.theta - samples.theta), -1.0, atol=1e-9)
    inv = invert_pieces(ps)
    assert [p.direction for p in inv] == [p.direction for p in reversed(ps)]
    # The transforms keep a path's validity: the same rules hold or break (random chains may
    # jump curvature inside a piece).
    lim = Limits(0.1, 1e3, 1e6)

    def kinds(pth: Path) -> set[str]:
        return {v.kind.name for v in validate(pth, BIG, lim, require_smooth_middle=False)}

    assert kinds(path) <= {"CURVATURE_JUMP"}
    for variant in (rev, Path(flip_pieces(ps)), Path(inv)):
        assert kinds(variant) == kinds(path)


@pytest.mark.parametrize(
    ("world", "spine", "pose", "forward"),
    [
        (OPEN, OPEN_SPINE, Pose(5.0, 9.0, 0.0), True),
        (OPEN, OPEN_SPINE, Pose(12.0, 2.0, 2.0), False),
        (ROOM, ROOM_SPINE, Pose(3.0, 3.3, -math.pi / 2), True),
        (ROOM, ROOM_SPINE, Pose(3.0, 0.5, math.pi / 2), False),
    ],
)
def test_diverge_is_the_inverted_merge(
    world: World, spine: Spine, pose: Pose, forward: bool
) -> None:
    d = diverge(pose, spine, forward, world, LIMITS)
    assert isinstance(d, DivergeCandidate), d
    m = merge(pose.flipped(), spine, not forward, world, LIMITS)
    assert isinstance(m, MergeCandidate)
    assert _same_pieces(invert_pieces(d.path().pieces), m.path().pieces)
    assert _violations(d.path(), world) == []
    assert _pose_close(d.path().end, pose)
    assert _pose_close(d.g1, directed_pose(spine, forward, d.exit_t))
    assert abs(d.exit_t - (spine.length - m.entry_t)) < 1e-12
    assert d.backward_arcs == m.backward_arcs and d.arcs == m.arcs


# --- spatial index and End Portions on generated offices -------------------------------------


@settings(max_examples=examples(30))
@given(
    st.lists(st.tuples(*[st.floats(-20.0, 20.0)] * 4), min_size=1, max_size=30),
    st.floats(-25.0, 25.0),
    st.floats(-25.0, 25.0),
    st.floats(0.0, 15.0),
    st.sampled_from([None, 0.7, 5.0]),
)
# One of the other points, (1, -1), is at the radius from the spine up to rounding.
@example(segs=[(-2.318357697200943e-86, 0.0, -2.2250738585072014e-308, -2.0)],
         x=0.0, y=0.0, radius=1.0, cell=None)
def test_spine_index_matches_brute_force(
    segs: list[tuple[float, float, float, float]], x: float, y: float, radius: float,
    cell: float | None,
) -> None:
    segs = [s for s in segs if math.hypot(s[2] - s[0], s[3] - s[1]) > 1e-3]
    assume(segs)
    spines = [Spine(10 + i, Point(s[0], s[1]), Point(s[2], s[3]), SpineKind.WALL)
              for i, s in enumerate(segs)]

    def distances(px: float, py: float) -> list[float]:
        return [float(point_segment_distance(np.array([px, py]), sp.a.as_array(),
                                             sp.b.as_array())) for sp in spines]

    def clear_of_radius(ds: list[float]) -> bool:
        # A spine at the radius up to rounding (or to underflow, at a distance of 1e-226 and
        # a radius of 0) may fall either way.
        return all(abs(d - radius) > 1e-9 for d in ds)

    dist = distances(x, y)
    assume(clear_of_radius(dist))
    expected = sorted(sp.index for sp, d in zip(spines, dist, strict=True) if d <= radius)
    index = SpineIndex(spines, cell)
    assert index.near(Point(x, y), radius) == expected
    # The positions, and both directed spines of each (turned or not) with their frames.
    rows = index.near_rows(Point(x, y), radius)
    assert [index.spines[i].index for i in rows.tolist()] == expected
    # Many points at once: each point's rows as it alone gets them, and as brute force
    # finds them (points with a spine at the radius up to rounding are not compared).
    others = np.array([[x, y], [y, x], [x + radius, y - 1.0], [x, y]])
    for p, got in zip(others, index.near_rows_of(others, radius), strict=True):
        ds = distances(*p.tolist())
        if not clear_of_radius(ds):
            continue
        np.testing.assert_array_equal(got, index.near_rows(Point(*p.tolist()), radius))
        assert sorted(index.spines[i].index for i in got.tolist()) == sorted(
            sp.index for sp, d in zip(spines, ds, strict=True) if d <= radius)
    for turned in (False, True):
        directed = index.directed(rows, turned)
        keys = [(k, fwd != turned) for k in expected for fwd in (True, False)]
        assert [(sp.index, fwd) for sp, fwd in directed] == keys
        assert len(directed) == len(keys) and list(directed[::2]) == list(directed)[::2]
        got, want = directed.frames(), index.frames(keys)
        for name in ("e0", "phi", "u", "n", "length"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        assert [got.frame(j) for j in range(len(keys))] == [want.frame(j)
                                                             for j in range(len(keys))]


def office_spines(layout: OfficeLayout, world: World) -> list[Spine]:
    """Hand-made spines: corridor centre lines and the centre lines of each room's clear area."""
    m = LIMITS.r0 + 0.3
    segs = []
    for c in layout.corridors:
        if c.x1 - c.x0 >= c.y1 - c.y0:
            yc = 0.5 * (c.y0 + c.y1)
            segs.append(((c.x0 + m, yc), (c.x1 - m, yc)))
        else:
            xc = 0.5 * (c.x0 + c.x1)
            segs.append(((xc, c.y0 + m), (xc, c.y1 - m)))
    for room in layout.rooms:
        r = room.clear or room.interior
        xc, yc = 0.5 * (r.x0 + r.x1), 0.5 * (r.y0 + r.y1)
        segs.append(((r.x0 + m, yc), (r.x1 - m, yc)))
        segs.append(((xc, r.y0 + m), (xc, r.y1 - m)))
    out: list[Spine] = []
    for a, b in segs:
        if math.dist(a, b) < 0.5 or world.segment_clearance(np.array(a), np.array(b)) < LIMITS.r0:
            continue
        out.append(Spine(len(out), Point(*a), Point(*b), SpineKind.WALL))
    return out


def _room_start(layout: OfficeLayout, world: World, rng: np.random.Generator) -> Pose | None:
    room = layout.rooms[int(rng.integers(len(layout.rooms)))]
    r = room.interior
    p = Pose(float(rng.uniform(r.x0, r.x1)), float(rng.uniform(r.y0, r.y1)),
             float(rng.uniform(-math.pi, math.pi)))
    if not bool(world.is_clear(np.array([[p.x, p.y]]), R)[0]):
        return None
    return p


@settings(max_examples=examples(6))
@given(st.integers(0, 10_000), st.integers(2, 6))
def test_end_portions_on_generated_offices_validate(seed: int, n_rooms: int) -> None:
    layout = synthetic_office_layout(n_rooms, seed)
    world = World(layout.to_map())
    spines = office_spines(layout, world)
    index = SpineIndex(spines)
    rng = np.random.default_rng(seed)
    p = None
    for _ in range(50):
        p = _room_start(layout, world, rng)
        if p is not None:
            break
    assume(p is not None)
    assert p is not None
    ep = end_portions(p, spines, world, LIMITS, index=index)
    for m in ep.merges:
        assert _violations(m.path(), world) == []
        assert _pose_close(m.path().start, p)
        assert _pose_close(m.s1, directed_pose(spines[m.spine], m.forward, m.entry_t))
    if not ep.merges:
        assert ep.reason is not None
    dp = diverge_portions(p, spines, world, LIMITS, index=index)
    for d in dp.diverges:
        assert _violations(d.path(), world) == []
        assert _pose_close(d.path().end, p)


def _office_starts(count: int, seed: int) -> list[Pose]:
    """``count`` seeded starts in the rooms of the shared office (:func:`_room_start`)."""
    rng = np.random.default_rng(seed)
    starts: list[Pose] = []
    while len(starts) < count:
        p = _room_start(OFFICE_LAYOUT, OFFICE, rng)
        if p is not None:
            starts.append(p)
    return starts


def test_without_reasons_the_candidates_are_the_same() -> None:
    layout, world = OFFICE_LAYOUT, OFFICE
    spines = office_spines(layout, world)
    index = SpineIndex(spines)
    for p in _office_starts(4, 11):
        for call in (end_portions, diverge_portions):
            full = call(p, spines, world, LIMITS, index=index)
            lean = call(p, spines, world, LIMITS, index=index, reasons=False)
            assert lean.merges == full.merges and lean.diverges == full.diverges
            if full.merges or full.diverges:
                assert not lean.failures and full.failures
            else:
                assert lean.reason == full.reason and lean.failures == full.failures
    # With no candidate at all the reasons are always given.
    blocked = end_portions(Pose(5.0, 9.0, 0.0), [], OPEN, LIMITS, reasons=False)
    assert blocked.reason is not None and blocked.reason.reason is EndReason.NO_SPINE_NEAR


def _candidates_of(starts: list[Pose]) -> list[tuple[object, ...]]:
    """Each start's merge and diverge candidates on the shared office."""
    spines = office_spines(OFFICE_LAYOUT, OFFICE)
    index = SpineIndex(spines)
    out: list[tuple[object, ...]] = []
    for p in starts:
        out.append(end_portions(p, spines, OFFICE, LIMITS, index=index).merges)
        out.append(diverge_portions(p, spines, OFFICE, LIMITS, index=index).diverges)
    return out


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread here")
def test_parallel_kernels_give_the_same_candidates_on_one_thread() -> None:
    starts = _office_starts(4, 19)
    many = _candidates_of(starts)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = _candidates_of(starts)
    finally:
        numba.set_num_threads(before)
    assert one == many
    assert any(many)


def _in_two_threads() -> None:
    """End portions in two threads at once, each equal to the same search alone (run by
    :func:`test_two_planning_threads_under_the_workqueue_layer` in a subprocess)."""
    starts = _office_starts(3, 23)
    alone = _candidates_of(starts)
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        runs = [pool.submit(_candidates_of, starts) for _ in range(4)]
        assert all(run.result() == alone for run in runs)


def test_two_planning_threads_under_the_workqueue_layer() -> None:
    # numba's workqueue layer aborts the process on concurrent parallel launches; the
    # planner takes turns for them (planner.parallel.LAUNCH_LOCK).
    env = {**os.environ, "NUMBA_THREADING_LAYER": "workqueue"}
    code = ("from tests.planner.endportions.test_endportions import _in_two_threads; "
            "_in_two_threads()")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]


def test_share_of_office_starts_with_candidates() -> None:
    layout, world = OFFICE_LAYOUT, OFFICE
    spines = office_spines(layout, world)
    index = SpineIndex(spines)
    starts = _office_starts(10, 7)
    with_merge = with_diverge = 0
    for p in starts:
        ep = end_portions(p, spines, world, LIMITS, index=index)
        dp = diverge_portions(p, spines, world, LIMITS, index=index)
        with_merge += bool(ep.merges)
        with_diverge += bool(dp.diverges)
        for m in ep.merges:
            assert _violations(m.path(), world) == []
        for d in dp.diverges:
            assert _violations(d.path(), world) == []
    print(
        f"\nend portions: {with_merge}/{len(starts)} starts with a merge, "
        f"{with_diverge}/{len(starts)} with a diverge candidate"
    )
    assert with_merge >= 8 and with_diverge >= 8


def test_reverse_plans_for_the_turned_pose() -> None:
    p = Pose(5.0, 9.0, 0.0)
    ep = end_portions(p, [OPEN_SPINE], OPEN, LIMITS, reverse=True)
    assert ep.merges
    for m in ep.merges:
        assert _pose_close(m.path().start, p.flipped())
        driven = Path(flip_pieces(m.path().pieces))
        assert _pose_close(driven.start, p)
        assert driven.pieces[-1].direction == -1


def test_lines_and_arcs_only_in_end_pieces() -> None:
    ep = end_portions(Pose(3.0, 3.3, math.pi / 2), [ROOM_SPINE], ROOM, LIMITS)
    assert ep.merges
    for m in ep.merges:
        for piece in m.end_pieces:
            assert len(piece.segments) == 1
            assert isinstance(piece.segments[0], (ArcSegment, Line))


def test_pruning_loses_no_candidate() -> None:
    layout, world = OFFICE_LAYOUT, OFFICE
    spines = office_spines(layout, world)
    index = SpineIndex(spines)
    for p in _office_starts(3, 11):
        pruned = end_portions(p, spines, world, LIMITS, index=index)
        everything = end_portions(p, spines, world, LIMITS, index=index, radius=1e6)
        assert len(everything.failures) + len(everything.merges) == 2 * len(spines)
        assert {(m.spine, m.forward) for m in pruned.merges} == {
            (m.spine, m.forward) for m in everything.merges
        }


def test_default_radius_bounds_every_merge() -> None:
    spine = Spine(0, Point(-3.0, 0.0), Point(3.0, 0.0), SpineKind.WALL)
    bound = default_radius(LIMITS, DEFAULT_MAX_MANEUVERS)
    rng = np.random.default_rng(3)
    farthest = 0.0
    merges = 0
    for _ in range(150):
        x, y = rng.uniform(-12.0, 12.0, 2)
        res = merge(Pose(x, y, rng.uniform(-math.pi, math.pi)), spine, bool(rng.integers(2)),
                    BIG, LIMITS)
        if isinstance(res, MergeCandidate):
            merges += 1
            d = float(point_segment_distance(np.array([x, y]), spine.a.as_array(),
                                             spine.b.as_array()))
            farthest = max(farthest, d)
            assert d <= bound
    print(f"\nfarthest merging start {farthest:.2f} m (bound {bound:.2f} m), {merges}/150")
    assert merges >= 10


# --- the fast search against the plain reference -----------------------------------------


def _same_candidate(a: MergeCandidate, b: MergeCandidate) -> bool:
    """Same choice: spine, structure and numbers (the range boundaries are found to 1e-9)."""
    return (
        (a.spine, a.forward, a.backward_arcs, a.arcs, a.mode, len(a.end_pieces), len(a.lead_in))
        == (b.spine, b.forward, b.backward_arcs, b.arcs, b.mode, len(b.end_pieces),
            len(b.lead_in))
        and abs(a.merge_deflection - b.merge_deflection) <= 1e-6
        and abs(a.entry_t - b.entry_t) <= 1e-6
        and abs(a.length - b.length) <= 1e-6
        and _pose_close(a.s0, b.s0)
    )


_Cand = TypeVar("_Cand", MergeCandidate, DivergeCandidate)


def _first_per_spine(cands: Sequence[_Cand]) -> dict[tuple[int, bool], _Cand]:
    """The first candidate of each directed spine in the step-10 order of ``cands``
    (the rest joins sit beside the levels' choice of a spine)."""
    out: dict[tuple[int, bool], _Cand] = {}
    for c in cands:
        out.setdefault((c.spine, c.forward), c)
    return out


@settings(max_examples=examples(5))
@given(st.integers(0, 10_000), st.booleans())
def test_fast_search_matches_the_reference(seed: int, turned: bool) -> None:
    """The batched, screened search picks the reference search's candidates and reasons."""
    from planner.endportions.merging import _merge_candidates

    layout, world = OFFICE_LAYOUT, OFFICE
    spines = office_spines(layout, world)
    rng = np.random.default_rng(seed)
    p = None
    for _ in range(50):
        p = _room_start(layout, world, rng)
        if p is not None:
            break
    assume(p is not None)
    assert p is not None
    p = p.flipped() if turned else p
    index = SpineIndex(spines)
    ep = end_portions(p, spines, world, LIMITS, index=index)
    dp = diverge_portions(p, spines, world, LIMITS, index=index)
    by_key = _first_per_spine(ep.merges)
    first_diverge = _first_per_spine(dp.diverges)
    near = index.near(p.point, default_radius(LIMITS, DEFAULT_MAX_MANEUVERS))
    for q, merged in ((p, True), (p.flipped(), False)):
        man = Maneuvers(q, world, LIMITS)
        for k in near:
            for fwd in (True, False):
                ref = _merge_candidates(q, spines[k], fwd, world, LIMITS,
                                        max_maneuvers=DEFAULT_MAX_MANEUVERS, maneuvers=man,
                                        first_only=False, fast=False)
                if not merged:
                    # Diverging from (k, not fwd): the reference's first merge, inverted.
                    d_key = (k, not fwd)
                    if isinstance(ref, NoCandidate):
                        assert d_key in dp.failures and d_key not in {
                            (d.spine, d.forward) for d in dp.diverges}
                    else:
                        d = first_diverge[d_key]
                        assert abs(d.merge_deflection - ref[0].merge_deflection) <= 1e-6
                        assert abs(d.length - ref[0].length) <= 1e-6
                    continue
                fast = merge_candidates(q, spines[k], fwd, world, LIMITS, maneuvers=man)
                if isinstance(ref, NoCandidate):
                    assert isinstance(fast, NoCandidate)
                    assert fast.reason is ref.reason
                    assert ep.failures[(k, fwd)].reason is ref.reason
                    continue
                assert not isinstance(fast, NoCandidate)
                assert len(fast) == len(ref)
                assert all(_same_candidate(a, b) for a, b in zip(fast, ref, strict=True))
                assert _same_candidate(by_key[(k, fwd)], ref[0])


# --- the lazy selection and the screens of the fast search ----------------------------------

BENCH_LIMITS = Limits(0.25, 2.0, 8.0)  # the project default: beta about 72 deg


def _generated_start(seed: int, n_rooms: int, turned: bool = False
                     ) -> tuple[World, list[Spine], Pose]:
    """A generated office, its spines and a seeded start in a room (turned around with
    ``turned``); the hypothesis example is dropped when no room has one."""
    layout = synthetic_office_layout(n_rooms, seed)
    world = World(layout.to_map())
    rng = np.random.default_rng(seed)
    for _ in range(50):
        p = _room_start(layout, world, rng)
        if p is not None:
            return world, office_spines(layout, world), p.flipped() if turned else p
    assume(False)
    raise AssertionError("unreachable: assume(False) drops the example")


@settings(max_examples=examples(8))
@given(st.integers(0, 10_000), st.integers(2, 5), st.sampled_from([LIMITS, BENCH_LIMITS]),
       st.booleans(), st.booleans(), st.booleans())
def test_batched_selection_is_the_lazy_one(seed: int, n_rooms: int, limits: Limits,
                                           turned: bool, force_exact: bool,
                                           cells: bool) -> None:
    """Unvalidated candidates (every live triple's deflections at once, selection keys
    from the compiled lengths) are those of the lazy step-10 selection over assembled,
    validated candidates; so are they when every target with two candidates takes the
    exact fallback (``force_exact``), and with the local walls in cells."""
    import planner.endportions.kernels as ek
    import planner.endportions.merging as ep

    world, spines, p = _generated_start(seed, n_rooms, turned)
    index = SpineIndex(spines)
    saved = ep._KEY_TOL
    saved_cells = ek.CELLS_FROM, ek.SHORT_WALL
    try:
        ek.CELLS_FROM, ek.SHORT_WALL = (0, math.inf) if cells else (10**9, 0.0)
        if force_exact:
            ep._KEY_TOL = math.inf
        for call in (end_portions, diverge_portions):
            lazy = call(p, spines, world, limits, index=index)
            batched = call(p, spines, world, limits, index=index, validated=False)
            assert batched.merges == lazy.merges
            assert batched.diverges == lazy.diverges
            assert {k: f.reason for k, f in batched.failures.items()} == {
                k: f.reason for k, f in lazy.failures.items()}
    finally:
        ep._KEY_TOL = saved
        ek.CELLS_FROM, ek.SHORT_WALL = saved_cells


@settings(max_examples=examples(8))
@given(st.integers(0, 10_000), st.integers(2, 5), st.sampled_from([LIMITS, BENCH_LIMITS]),
       st.booleans(), st.integers(1, 3), st.integers(0, 2**32 - 1))
def test_giving_up_spines_keeps_the_others_candidates(seed: int, n_rooms: int,
                                                      limits: Limits, turned: bool,
                                                      level: int, pick: int) -> None:
    """Spines given up before a level have the candidates of the levels before it (and
    the rest joins offered up to it) or none (reason ``GIVEN_UP``); the others have
    exactly the candidates they have without it. Giving every spine up before level 1
    is searching level 0 alone."""
    world, spines, p = _generated_start(seed, n_rooms, turned)
    index = SpineIndex(spines)
    rng = np.random.default_rng(pick)
    marked = rng.random(len(spines)) < 0.5
    position = {sp.index: i for i, sp in enumerate(index.spines)}
    asked: list[tuple[int, list[int]]] = []

    def give_up(lvl: int, rows: np.ndarray) -> np.ndarray:
        asked.append((lvl, rows.tolist()))
        return marked[rows] & (lvl >= level)

    def every(lvl: int, rows: np.ndarray) -> np.ndarray:
        return np.ones(rows.shape[0], dtype=bool)

    def entries(r: EndPortionResult) -> dict[tuple[int, bool], list[tuple[Any, ...]]]:
        out: dict[tuple[int, bool], list[tuple[Any, ...]]] = {}
        for e in (*r.merge_entries, *r.diverge_entries):
            out.setdefault((e.spine, e.forward), []).append((e.t, e.length, e.directions))
        return {key: sorted(v) for key, v in out.items()}

    for call in (end_portions, diverge_portions):
        plain = call(p, spines, world, limits, index=index, validated=False)
        cut = call(p, spines, world, limits, index=index, validated=False, give_up=give_up)
        before, after = entries(plain), entries(cut)
        for key, got in after.items():
            if marked[position[key[0]]]:
                assert set(got) <= set(before[key])
            else:
                assert before[key] == got
        for key in before.keys() - after.keys():
            assert marked[position[key[0]]]
            assert cut.failures[key].reason is EndReason.GIVEN_UP
        assert all(lvl >= 1 for lvl, _ in asked)
        asked.clear()
        level0 = call(p, spines, world, limits, index=index, validated=False,
                      max_maneuvers=0)
        assert entries(call(p, spines, world, limits, index=index, validated=False,
                            give_up=every)) == entries(level0)


@settings(max_examples=examples(8))
@given(st.integers(0, 10_000), st.integers(2, 5), st.sampled_from([LIMITS, BENCH_LIMITS]),
       st.booleans(), st.booleans())
def test_entries_describe_their_assembled_candidates(seed: int, n_rooms: int,
                                                     limits: Limits, turned: bool,
                                                     validated: bool) -> None:
    """What the graph search takes from an entry before its pieces exist (spine, entry or
    exit point, length, directions, counts) is what the assembled candidate has."""
    world, spines, p = _generated_start(seed, n_rooms, turned)
    index = SpineIndex(spines)
    res = end_portions(p, spines, world, limits, index=index, validated=validated,
                       reasons=False)
    out = diverge_portions(p, spines, world, limits, index=index, validated=validated,
                           reasons=False)
    pairs = [(e, e.candidate, e.candidate.entry_t) for e in res.merge_entries]
    pairs += [(e, e.candidate, e.candidate.exit_t) for e in out.diverge_entries]
    for e, c, t in pairs:
        assert (e.spine, e.forward, e.backward_arcs, e.arcs) == (
            c.spine, c.forward, c.backward_arcs, c.arcs)
        assert e.directions == tuple(piece.direction for piece in c.end_pieces)
        assert e.merge_deflection == c.merge_deflection
        assert abs(e.length - c.length) <= 1e-9
        assert abs(e.t - t) <= 1e-9
    # The entries are in the step-10 order, as the candidates.
    for entries in (res.merge_entries, out.diverge_entries):
        keys = [e.key for e in entries]
        assert keys == sorted(keys)


def _level_pairs(man: Maneuvers, targets: list[tuple[Spine, bool]], level: int
                 ) -> tuple[list, list[int]]:
    """The (arc, side, frame) triples of one level, as the search forms them."""
    from planner.endportions.construction import _frame, _sides

    triples, owner = [], []
    for j, (spine, fwd) in enumerate(targets):
        fr = _frame(spine, fwd)
        for arc in man.level(level):
            for sigma in _sides(float((arc.centre - fr.e0) @ fr.n), arc.radius):
                triples.append((arc, sigma, fr))
                owner.append(j)
    return triples, owner


@settings(max_examples=examples(6))
@given(st.integers(0, 10_000), st.integers(2, 4), st.booleans(), st.integers(0, 2**32 - 1))
def test_level_triples_are_the_explicit_ones(seed: int, n_rooms: int, turned: bool,
                                             draw: int) -> None:
    """The search's triples of a level (one kernel over the pending targets) are those
    of the loops over targets, arcs and sides, with the same arrays."""
    from planner.endportions.triples import _level_pairs as level_pairs
    from planner.endportions.triples import _Pairs

    world, spines, p = _generated_start(seed, n_rooms, turned)
    man = Maneuvers(p, world, LIMITS)
    index = SpineIndex(spines)
    rows = index.near_rows(p.point, default_radius(LIMITS, DEFAULT_MAX_MANEUVERS))
    directed = index.directed(rows)
    # Some of the targets are pending, in their order.
    keep = np.random.default_rng(draw).random(len(directed)) < 0.7
    pending = np.flatnonzero(keep).astype(np.intp)
    for level in range(DEFAULT_MAX_MANEUVERS + 1):
        arcs = man.level(level)
        if not arcs:
            break
        got, owner = level_pairs(arcs, directed.frames(), pending)
        triples, want_owner = _level_pairs(man, [directed[j] for j in pending.tolist()],
                                           level)
        assert owner.tolist() == [int(pending[j]) for j in want_owner]
        want = _Pairs.of(triples)
        assert got.arc_i.tolist() == [arcs.index(a) for a, _, _ in triples]
        for name in ("r", "cx", "cy", "mode", "dirn", "theta", "extent", "sigma", "t_lo",
                     "phi", "e0", "u", "n", "length"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name),
                                          err_msg=name)


@settings(max_examples=examples(6))
@given(st.integers(0, 10_000), st.integers(2, 4), st.sampled_from([LIMITS, BENCH_LIMITS]),
       st.booleans())
def test_key_bounds_bound_every_candidate(seed: int, n_rooms: int, limits: Limits,
                                          turned: bool) -> None:
    """The bounds the lazy selection orders by never exceed a built candidate's key."""
    from planner.endportions.construction import _Context, _selection_key
    from planner.endportions.merging import _key_bounds, _range_candidate
    from planner.endportions.triples import _first_orders, _Pairs

    world, spines, p = _generated_start(seed, n_rooms, turned)
    man = Maneuvers(p, world, limits)
    near = SpineIndex(spines).near(p.point, default_radius(limits, DEFAULT_MAX_MANEUVERS))
    targets = [(spines[k], fwd) for k in near for fwd in (True, False)]
    checked = 0
    for level in range(DEFAULT_MAX_MANEUVERS + 1):
        triples, owner = _level_pairs(man, targets, level)
        if not triples:
            break
        ps = _Pairs.of(triples)
        orders = _first_orders(ps, man.beta)
        tried = orders.rows().tolist()
        bounds = _key_bounds(ps, tried, orders, man.beta, limits.kappa_dot_max)
        ctx = _Context(world, limits, man.beta, man.local, True)
        for i in tried:
            arc, sigma, fr = triples[i]
            spine, fwd = targets[owner[i]]
            cand = _range_candidate(ctx, arc, fr, sigma, spine, fwd, first_order=orders.of(i))
            if cand is None:
                continue
            key, bound = _selection_key(cand), bounds[i]
            assert all(k >= b for k, b in zip(key, bound, strict=True)), (key, bound)
            checked += 1
    assume(checked > 0)


@settings(max_examples=examples(6))
@given(st.integers(0, 10_000), st.integers(2, 4), st.sampled_from([LIMITS, BENCH_LIMITS]),
       st.booleans())
def test_screen_gives_the_plain_checks_answers(seed: int, n_rooms: int,
                                                          limits: Limits, cells: bool) -> None:
    """Every try the screen decides gets the plain search's answer, with the same failure,
    with the local walls in cells or not."""
    import planner.endportions.kernels as ek
    from planner.endportions.construction import _Context, _geometry, _passes
    from planner.endportions.triples import _first_orders, _Pairs, _screen_pairs

    world, spines, p = _generated_start(seed, n_rooms)
    saved = ek.CELLS_FROM, ek.SHORT_WALL
    ek.CELLS_FROM, ek.SHORT_WALL = (0, math.inf) if cells else (10**9, 0.0)
    try:
        man = Maneuvers(p, world, limits)
        assert (man.local.cells[3] > 0) == cells
    finally:
        ek.CELLS_FROM, ek.SHORT_WALL = saved
    near = SpineIndex(spines).near(p.point, default_radius(limits, DEFAULT_MAX_MANEUVERS))
    targets = [(spines[k], fwd) for k in near for fwd in (True, False)]
    marked = 0
    for level in range(2):
        triples, _ = _level_pairs(man, targets, level)
        if not triples:
            break
        ps = _Pairs.of(triples)
        orders = _first_orders(ps, man.beta)
        screened = _screen_pairs(_Context(world, limits, man.beta, man.local, True), ps,
                                 orders, drop_dead=False).tries
        for i, blocked in screened.items():
            arc, sigma, fr = triples[i]
            for a, why in blocked.items():
                g = _geometry(arc, fr, sigma, np.array([a]), 0.0, math.inf)
                plain = _Context(world, limits, man.beta, None)
                passed = _passes(plain, arc, sigma, a, float(g.psi[0]), g.q[0],
                                 float(g.lam[0]))
                if why == "":
                    assert passed
                    assert plain.failures == {}
                    continue
                assert not passed
                assert plain.failures == {why: 1}
                marked += why == "final spiral"
    assume(marked > 0)


@settings(max_examples=examples(8))
@given(st.integers(0, 10_000), st.integers(2, 4), st.sampled_from([LIMITS, BENCH_LIMITS]),
       st.booleans())
def test_lazy_search_matches_the_reference_on_generated_offices(
    seed: int, n_rooms: int, limits: Limits, turned: bool
) -> None:
    """End Portions (lazy selection, screens) picks the plain search's first candidate."""
    from planner.endportions.merging import _merge_candidates

    world, spines, p = _generated_start(seed, n_rooms, turned)
    index = SpineIndex(spines)
    ep = end_portions(p, spines, world, limits, index=index)
    by_key = _first_per_spine(ep.merges)
    man = Maneuvers(p, world, limits)
    for k in index.near(p.point, default_radius(limits, DEFAULT_MAX_MANEUVERS)):
        for fwd in (True, False):
            ref = _merge_candidates(p, spines[k], fwd, world, limits,
                                    max_maneuvers=DEFAULT_MAX_MANEUVERS, maneuvers=man,
                                    first_only=True, fast=False)
            if isinstance(ref, NoCandidate):
                assert (k, fwd) not in by_key
                assert ep.failures[(k, fwd)].reason is ref.reason
            else:
                assert _same_candidate(by_key[(k, fwd)], ref[0])


@settings(max_examples=examples(40))
@given(st.floats(0.1, 2.0), st.floats(1e-3, ALPHA_MAX), st.floats(0.0, 1.0))
def test_spiral_facts_behind_the_key_bounds(r: float, delta: float, frac: float) -> None:
    """A spiral replacing an arc is longer than it; the final spiral's length and its excess
    over its chord grow with the deflection below 180 deg."""
    sp = CubicSpiral.from_radius(r, delta)
    assert sp.length >= r * delta * (1.0 - 1e-12)
    if delta < math.pi:
        lower = max(1e-3, frac * delta)
        lo, hi = CubicSpiral.from_radius(r, lower), sp
        assert hi.length >= lo.length * (1.0 - 1e-12)
        assert hi.length - hi.d >= (lo.length - lo.d) - 1e-12 * hi.length


# --- a configuration already on its spine ------------------------------------------------------

CORRIDOR = World.from_polygons([[0, 0], [10, 0], [10, 0.8], [0, 0.8]], name="corridor")
CORRIDOR_SPINE = Spine(0, Point(0.5, 0.4), Point(9.5, 0.4), SpineKind.WALL)


@settings(max_examples=examples(30))
@given(st.floats(0.0, 0.999), st.booleans())
def test_a_start_on_its_spine_needs_no_maneuver(u: float, forward: bool) -> None:
    # 0.8 m wide: no circle of radius r_min = 0.75 m fits, so no merge with a turn exists;
    # a start on the spine with its heading is already where a merge would end.
    sp = CORRIDOR_SPINE
    # at least the 1 mm lead-in from either end, so that both a merge and a diverge fit
    p = directed_pose(sp, forward, 2e-3 + u * (sp.length - 4e-3))
    res = merge(p, sp, forward, CORRIDOR, LIMITS)
    assert isinstance(res, MergeCandidate), res
    assert res.mode == "ON" and res.end_pieces == () and res.merge_deflection == 0.0
    assert _pose_close(res.s0, p, 1e-12)
    assert not _violations(res.path(), CORRIDOR)
    # the other direction of the same spine is behind the robot: nothing without maneuvers
    assert isinstance(merge(p, sp, not forward, CORRIDOR, LIMITS), NoCandidate)
    # diverging: G on the spine with its heading is reached along the spine
    out = diverge(p, sp, forward, CORRIDOR, LIMITS)
    assert isinstance(out, DivergeCandidate), out
    assert out.end_pieces == () and _pose_close(out.path().end, p)
    assert not _violations(out.path(), CORRIDOR)


@pytest.mark.parametrize(("dy", "dth"), [(1e-5, 0.0), (0.0, 1e-5), (0.05, 0.0)])
def test_a_start_beside_its_spine_is_not_on_it(dy: float, dth: float) -> None:
    p = Pose(3.0, 0.4 + dy, dth)
    res = merge(p, CORRIDOR_SPINE, True, CORRIDOR, LIMITS)
    assert isinstance(res, NoCandidate)


# --- smooth departures (VI.E with proposition 4.11) -----------------------------------------


@settings(max_examples=examples(40))
@given(st.floats(1e-4, 2.0 * math.pi - 1e-3), st.sampled_from([1, -1]),
       st.sampled_from([LIMITS, BENCH_LIMITS]), st.integers(0, 3),
       st.floats(-math.pi, math.pi), st.floats(0.3, 2.8))
def test_smooth_departures_meet_the_limits_and_end_where_the_merge_leaves(
    delta: float, mode: int, limits: Limits, extra: int, theta: float, alpha: float
) -> None:
    """A departure of any deflection from rest is C2 spirals within both limits (one
    below beta, of the least size kappa_dot_max allows; else equal sub-spirals on the r_min
    circle), whose end is the departure point of the smooth merge's construction, with its
    heading, and whose length the compiled search counts."""
    from planner.curves import Piece, chain_starts
    from planner.endportions import ManeuverArc
    from planner.endportions import kernels as k

    r = r_min_circle(limits.kappa_max)
    b = beta(limits.kappa_max, limits.kappa_dot_max)
    start = Pose(10.0, 6.0, theta)  # 6 m from every wall: room for every departure
    arc = ManeuverArc(start, mode, 1, r, 2.0 * math.pi, True, (), 0)
    ctx = _Context(OPEN, limits, b, None)
    if delta < b:
        count = 1
    else:
        least = 1 if delta <= ALPHA_MAX else math.ceil(delta / ALPHA_MAX)
        most = min(k.MAX_SUBSPIRALS, math.floor(delta / b))
        assume(least <= most)
        count = max(most - extra, least)
        # Spirals near 280 deg swing tens of metres out (F1 grows without bound): such a
        # departure is taken only where its region is clear, which OPEN is too small for.
        assume(delta / count <= math.radians(200.0))
    spirals = _departure_spirals(ctx, arc, delta, count)
    assert len(spirals) == count
    for sp in spirals:
        assert sp.meets(limits.kappa_max, limits.kappa_dot_max)
    assert sum(sp.alpha for sp in spirals) == pytest.approx(mode * delta, abs=1e-12)
    starts = chain_starts(spirals, start)
    end = spirals[-1].end(starts[-1])
    # The merge construction of any deflection alpha with the same departure heading.
    psi = theta + mode * delta
    phi = psi + alpha
    _, qx, qy, _, _, d_got, _ = k.smooth_point(r, *arc.centre, float(mode), theta, start.x,
                                               start.y, 1.0, 0.0, phi, 0.0, 0.0,
                                               math.cos(phi), math.sin(phi), -math.sin(phi),
                                               math.cos(phi), 10.0, alpha, b,
                                               limits.kappa_dot_max, 1e-9)
    assert d_got == pytest.approx(delta, abs=1e-9)
    assert math.hypot(end.x - qx, end.y - qy) <= 1e-9
    assert abs(math.remainder(end.theta - psi, 2.0 * math.pi)) <= 1e-9
    piece = Piece(1, tuple(SpiralSegment(s, sp) for s, sp in zip(starts, spirals,
                                                                   strict=True)), smooth=True)
    assert [str(v) for v in validate(Path((piece,)), OPEN, limits)] == []
    length = k.departure_length(r, delta, b, limits.kappa_dot_max, count)
    assert length == pytest.approx(sum(sp.length for sp in spirals), rel=1e-12)
    # The key bounds count a departure at least as long as the arc it replaces.
    assert length >= r * delta * (1.0 - 1e-12)


@settings(max_examples=examples(6))
@given(st.integers(0, 10_000), st.integers(2, 5), st.sampled_from([LIMITS, BENCH_LIMITS]),
       st.booleans())
def test_unvalidated_candidates_validate_and_stop_only_where_no_spiral_fits(seed: int, n_rooms: int,
                                                         limits: Limits, turned: bool) -> None:
    """The candidates the query planner takes (checked by construction, assembled from
    their entries) pass the validator; a stop that is not a cusp is never where the
    departure's own spirals would fit."""
    world, spines, p = _generated_start(seed, n_rooms, turned)
    index = SpineIndex(spines)
    ep = end_portions(p, spines, world, limits, index=index, validated=False)
    man = Maneuvers(p, world, limits)
    ctx = _Context(world, limits, man.beta, None)
    for m in ep.merges:
        assert [str(v) for v in validate(m.path(), world, limits)] == []
        assert_stops_are_real_and_joins_c2(m.path(), limits)
        if not m.non_cusp_stops:
            continue
        # The stop is after the last end piece, a forward departure arc.
        last = m.end_pieces[-1]
        seg = last.segments[0]
        assert last.direction == 1 and isinstance(seg, ArcSegment)
        (arc,) = [a for a in man.level(len(m.end_pieces) - 1)
                  if a.start == seg.start and a.direction == 1
                  and a.mode == (1 if seg.curvature > 0 else -1)]
        delta = seg.length / arc.radius
        if delta >= man.beta:
            # From beta on the spirals end where the arc does: they would not be clear.
            assert ctx.departure_count(arc, delta) == 0
    dp = diverge_portions(p, spines, world, limits, index=index, validated=False)
    for d in dp.diverges:
        assert [str(v) for v in validate(d.path(), world, limits)] == []
        assert_stops_are_real_and_joins_c2(d.path(), limits)


# --- joined departures: the arc, then half a cubic spiral onto the line -----------------------


@settings(max_examples=examples(40))
@given(st.floats(0.0, 2.0 * math.pi - 1e-3), st.sampled_from([1, -1]),
       st.sampled_from([LIMITS, BENCH_LIMITS]), st.floats(-math.pi, math.pi),
       st.floats(0.3, 2.8))
def test_joined_departures_are_c2_and_end_where_the_merge_leaves(
    delta: float, mode: int, limits: Limits, theta: float, alpha: float
) -> None:
    """A forward arc joined to its tangent line by the second half of a cubic spiral is
    C2 (the half starts at the arc's curvature with curvature rate 0 and ends at 0 with
    kappa_dot_max) and ends where the compiled construction puts the line's start, with
    its heading; its length is the compiled one and at least the arc's of the same
    deflection (the key bounds' fact). Below the half's own turn there is no join."""
    from planner.curves import Piece
    from planner.endportions import ManeuverArc
    from planner.endportions import kernels as k

    r = r_min_circle(limits.kappa_max)
    half = join_spiral(r, limits.kappa_dot_max)
    assert half is not None
    eta = 0.5 * half.alpha
    start = Pose(10.0, 6.0, theta)  # 6 m from every wall
    arc = ManeuverArc(start, mode, 1, r, 2.0 * math.pi, True, (), 0)
    psi = theta + mode * delta
    phi = psi + alpha
    _, qx, qy, lam, _, d_got, ok = k.join_point(
        r, *arc.centre, float(mode), theta, arc.extent, 1.0, -math.inf, phi, 0.0, 0.0,
        math.cos(phi), math.sin(phi), -math.sin(phi), math.cos(phi), math.inf, alpha,
        limits.kappa_dot_max, ALPHA_MAX, beta(limits.kappa_max, limits.kappa_dot_max))
    if delta < eta - 1e-9:
        assert not ok
        return
    assume(delta >= eta + 1e-9)
    assert d_got == pytest.approx(delta, abs=1e-9)
    segs: list = []
    pose = start
    if r * (delta - eta) > 1e-9:
        segs.append(arc.segment(delta - eta))
        pose = segs[-1].end(1)
    segs.append(HalfSpiralSegment(pose, CubicSpiral(half.d, mode * half.alpha), False))
    end = segs[-1].end(1)
    assert math.hypot(end.x - qx, end.y - qy) <= 1e-9
    assert abs(math.remainder(end.theta - psi, 2.0 * math.pi)) <= 1e-9
    hs = segs[-1]
    assert float(hs.kappa(0.0)[0]) == pytest.approx(mode / r, rel=1e-9)
    assert float(hs.kappa_dot(0.0)[0]) == pytest.approx(0.0, abs=1e-9)
    assert float(hs.kappa(hs.length)[0]) == pytest.approx(0.0, abs=1e-12)
    assert abs(float(hs.kappa_dot(hs.length)[0])) == pytest.approx(limits.kappa_dot_max,
                                                                    rel=1e-9)
    segs.append(Line(end, 1.0))
    path = Path((Piece(1, tuple(segs), smooth=True),))
    assert [str(v) for v in validate(path, OPEN, limits)] == []
    assert_stops_are_real_and_joins_c2(path, limits)
    length = k.join_departure_length(r, delta, limits.kappa_dot_max, ALPHA_MAX, 1e-9)
    assert length == pytest.approx(sum(s.length for s in segs[:-1]), rel=1e-12)
    assert length >= r * delta * (1.0 - 1e-12)
    assert lam >= 0.0


def test_joined_departures_leave_forward_arcs_without_a_stop() -> None:
    """On the shared office with the tight robot (beta 124 deg, kappa_dot_max 4), some
    candidates leave a forward arc by a half-spiral: they stop nowhere but at cusps, the
    arc starts at rest (S or a cusp) and belongs to the smooth piece."""
    layout, world = OFFICE_LAYOUT, OFFICE
    spines = office_spines(layout, world)
    index = SpineIndex(spines)
    joined = 0
    for p in _office_starts(8, 11):
        ep = end_portions(p, spines, world, LIMITS, index=index, validated=False)
        for m in ep.merges:
            if not any(isinstance(s, HalfSpiralSegment) for s in m.lead_in):
                continue
            joined += 1
            assert m.non_cusp_stops == 0
            rest = m.end_pieces[-1].end if m.end_pieces else p
            assert _pose_close(m.s0, rest)
            assert isinstance(m.lead_in[0], (ArcSegment, HalfSpiralSegment))
            assert [str(v) for v in validate(m.path(), world, LIMITS)] == []
            assert_stops_are_real_and_joins_c2(m.path(), LIMITS)
    assert joined > 0


# --- step 6.4's merges over their own range -------------------------------------------------


#: A spine shorter than the reach of a final turn: where S1 may lie is a short window.
SHORT_SPINE = Spine(0, Point(9.0, 6.0), Point(10.0, 6.0), SpineKind.WALL)


def _departure_mode(m: MergeCandidate) -> tuple[int, int] | None:
    """``(mode, sigma)`` of a merge whose smooth part leaves ``S`` turning (a departure
    driven as spirals, or an arc joined by a half-spiral), None for any other."""
    if m.end_pieces or len(m.lead_in) < 2:
        return None
    first, final = m.lead_in[0], m.lead_in[-1]
    if not isinstance(final, SpiralSegment):
        return None
    if isinstance(first, ArcSegment | HalfSpiralSegment):
        k = float(first.kappa(0.0)[0])
    elif isinstance(first, SpiralSegment):
        k = float(first.spiral.alpha)
    else:
        return None
    return (1 if k > 0.0 else -1), (1 if final.spiral.alpha > 0.0 else -1)


def _arc_top(p: Pose, mode: int, sigma: int, spine: Spine, forward: bool) -> float:
    """The largest deflection at which the forward arc of ``p`` (a clear circle) has a
    merge into the directed spine at all (line >= 0, S1 on the spine), on the first
    descent's grid refined by bisection; -inf without one."""
    from planner.endportions import ManeuverArc
    from planner.endportions.construction import _alpha_grid, _frame, _geometry

    arc = ManeuverArc(p, mode, 1, R, 2.0 * math.pi, True, (), 0)
    fr = _frame(spine, forward)
    t_lo = max(0.0, float((arc.centre - fr.e0) @ fr.u) - R)

    def ok(a: float) -> bool:
        return bool(_geometry(arc, fr, sigma, np.array([a]), t_lo, fr.length).ok[0])

    grid = _alpha_grid(BETA)
    feasible = [float(a) for a in grid if ok(float(a))]
    if not feasible:
        return -math.inf
    lo = feasible[0]
    hi = min((float(a) for a in grid if a > lo), default=lo)
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def test_step_64_merges_may_turn_more_than_the_arc_can() -> None:
    """Starts 1.3 to 2.5 m beside a 1 m spine of the tight robot: a smooth or joined merge
    leaves the line from further along than the arc's point of the same deflection, so
    its range is not the arc's: some turn more at the end than any merge of the arc's
    own exists for (step 6.4's last part, above the arc's stopping deflection), where the
    arc's merge would stop at its departure point. They stop nowhere, validate and are
    C2."""
    world = OPEN
    above = 0
    for z, th in itertools.product((1.3, 1.6, 1.9, 2.2, 2.5),
                                   np.linspace(-math.pi, math.pi, 25)[:-1]):
        for side, x in itertools.product((1.0, -1.0), (8.0, 9.5, 11.0)):
            p = Pose(x, 6.0 + side * z, float(th))
            ep = end_portions(p, [SHORT_SPINE], world, LIMITS, validated=False)
            for m in ep.merges:
                turn = _departure_mode(m)
                if turn is None:
                    continue
                assert m.non_cusp_stops == 0
                if m.merge_deflection <= _arc_top(p, *turn, SHORT_SPINE, m.forward) + 1e-9:
                    continue
                above += 1
                assert [str(v) for v in validate(m.path(), world, LIMITS)] == []
                assert_stops_are_real_and_joins_c2(m.path(), LIMITS)
    assert above > 0


@settings(max_examples=examples(20))
@given(st.floats(4.0, 9.0), st.floats(3.0, 6.0), st.floats(0.3, 2.5), st.floats(0.0, 1.0),
       st.floats(0.0, 1.0), st.floats(-math.pi, math.pi), st.booleans())
def test_merges_into_short_spines_validate_and_match_the_reference(
    width: float, height: float, length: float, fx: float, fy: float, theta: float,
    forward: bool
) -> None:
    """In a generated room with a short spine (0.3 to 2.5 m) across its middle, where the
    smooth and joined merges of step 6.4 find their own ranges, every merge (checked by
    construction only, as the query planner takes them) validates with its stops real and
    its joins C2, and the fast search picks the plain reference's candidate."""
    x0 = 0.5 * (width - min(length, width - 1.6))
    world, spine, p = room_with_a_spine(width, height, x0, fx, fy, theta, LIMITS.r0)
    ep = end_portions(p, [spine], world, LIMITS, validated=False)
    for m in ep.merges:
        assert [str(v) for v in validate(m.path(), world, LIMITS)] == []
        assert_stops_are_real_and_joins_c2(m.path(), LIMITS)
    _assert_fast_is_the_reference(p, spine, forward, world)


def _assert_fast_is_the_reference(p: Pose, spine: Spine, forward: bool, world: World) -> None:
    """The fast search picks the plain reference's first candidate (or both have none)."""
    from planner.endportions.merging import _merge_candidates

    fast = merge_candidates(p, spine, forward, world, LIMITS, first_only=True)
    ref = _merge_candidates(p, spine, forward, world, LIMITS,
                            max_maneuvers=DEFAULT_MAX_MANEUVERS, maneuvers=None,
                            first_only=True, fast=False)
    assert isinstance(fast, NoCandidate) == isinstance(ref, NoCandidate)
    if not isinstance(fast, NoCandidate) and not isinstance(ref, NoCandidate):
        assert _same_candidate(fast[0], ref[0])


# --- step 6.4's merges whose final turn is below beta (the least spiral of its turn) ------


def _final_below_beta(m: MergeCandidate, b: float) -> bool:
    final = m.lead_in[-1]
    return isinstance(final, SpiralSegment) and abs(final.spiral.alpha) < b - 1e-9


@settings(max_examples=examples(20))
@given(st.floats(4.0, 9.0), st.floats(3.0, 6.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
       st.floats(-math.pi, math.pi), st.booleans())
def test_final_turns_below_beta_are_c2_within_the_limits_clear_and_the_reference(
    width: float, height: float, fx: float, fy: float, theta: float, forward: bool
) -> None:
    """In a generated room with a spine along its middle, every merge (checked by
    construction only, as the query planner takes them) validates, and one whose final
    turn is below beta is a smooth or joined merge of step 6.4: no stop, C2, its final
    spiral within kappa_max and kappa_dot_max and ending on the spine with its heading
    and curvature 0. The fast search picks the plain reference's candidate."""
    world, spine, p = room_with_a_spine(width, height, 0.8, fx, fy, theta, LIMITS.r0)
    ep = end_portions(p, [spine], world, LIMITS, validated=False)
    for m in ep.merges:
        assert [str(v) for v in validate(m.path(), world, LIMITS)] == []
        assert_stops_are_real_and_joins_c2(m.path(), LIMITS)
        if not _final_below_beta(m, BETA):
            continue
        assert m.non_cusp_stops == 0
        # The smooth part starts at rest: S, or the cusp after the last end piece.
        assert _pose_close(m.s0, m.end_pieces[-1].end if m.end_pieces else p)
        final = m.lead_in[-1]
        assert final.max_abs_kappa <= LIMITS.kappa_max
        assert final.max_abs_kappa_dot <= LIMITS.kappa_dot_max * (1.0 + 1e-9)
        end = final.end(1)
        assert abs(float(final.kappa(final.length)[0])) <= 1e-12
        assert abs(math.remainder(end.theta - directed_heading(spine, m.forward),
                                  2 * math.pi)) <= 1e-6
        assert point_segment_distance(np.array([[end.x, end.y]]),
                                      np.array([spine.a.x, spine.a.y]),
                                      np.array([spine.b.x, spine.b.y]))[0] <= 1e-6
    _assert_fast_is_the_reference(p, spine, forward, world)


def test_a_final_turn_below_beta_lets_a_join_fit_near_the_spine() -> None:
    """Starts 1.3 to 2 m beside a spine of the tight robot (beta 124 deg): where the arc's
    own merge at beta leaves less line than a half-spiral or a departure spiral takes,
    some merges turn below beta at the end, joined ones among them; they stop nowhere,
    validate, and are C2."""
    world = OPEN
    below = joined = 0
    for z, th in itertools.product((1.3, 1.5, 1.7, 2.0), np.linspace(-math.pi, math.pi, 13)):
        for side in (1.0, -1.0):
            p = Pose(8.0, 6.0 + side * z, float(th))
            ep = end_portions(p, [OPEN_SPINE], world, LIMITS, validated=False)
            for m in ep.merges:
                if not _final_below_beta(m, BETA):
                    continue
                below += 1
                joined += any(isinstance(s, HalfSpiralSegment) for s in m.lead_in)
                assert m.non_cusp_stops == 0
                assert [str(v) for v in validate(m.path(), world, LIMITS)] == []
                assert_stops_are_real_and_joins_c2(m.path(), LIMITS)
    assert joined > 0
    assert below > joined
