"""Tests of the local smoothing layer (thesis V.D.2) against brute force and the thesis."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Polygon

from planner.curves import (
    F2,
    BoundingRegion,
    CubicSpiral,
    D,
    br1,
    br2,
    chain_starts,
    d_min,
    r_min_turn,
)
from planner.geometry import Arc, Point, Pose, arc_segment_distance, wrap_angle
from planner.limits import Limits
from planner.roadmaps import (
    DirectedSpine,
    Junction,
    RemovalReason,
    RemovedTurn,
    ScaledShape,
    SmoothingMethod,
    SmoothTurn,
    Spine,
    SpineKind,
    SpineNet,
    Turn,
    br1_shape,
    br2_shape,
    directed_heading,
    directed_param,
    directed_pose,
    radius_bounds,
    smooth_net,
    smooth_turn,
    subspiral_shape,
    turn_frame,
)
from planner.roadmaps.turnshapes import arc_segment_distances
from planner.world import World
from tests.budget import examples

# ----------------------------------------------------------------------------- fixtures


def cross_net(
    a0: tuple[float, float],
    b0: tuple[float, float],
    a1: tuple[float, float],
    b1: tuple[float, float],
) -> SpineNet:
    """Two crossing spines, their junction and all directed turns with 0 < |alpha| < pi."""
    spines = (
        Spine(0, Point(*a0), Point(*b0), SpineKind.WALL),
        Spine(1, Point(*a1), Point(*b1), SpineKind.WALL),
    )
    u0, u1 = spines[0].unit(), spines[1].unit()
    t0, t1 = np.linalg.solve(
        np.array([[u0[0], -u1[0]], [u0[1], -u1[1]]]), np.array([a1[0] - a0[0], a1[1] - a0[1]])
    )
    ts = (float(t0), float(t1))
    junction = Junction(0, 0, 1, spines[0].point_at(ts[0]), ts[0], ts[1])
    raw = []
    for si in (0, 1):
        so = 1 - si
        for fi in (True, False):
            for fo in (True, False):
                alpha = wrap_angle(
                    directed_heading(spines[so], fo) - directed_heading(spines[si], fi)
                )
                if not 0.0 < abs(alpha) < math.pi - 1e-9:
                    continue
                lg_in = directed_param(spines[si], fi, ts[si])
                lg_out = spines[so].length - directed_param(spines[so], fo, ts[so])
                raw.append((DirectedSpine(si, fi), DirectedSpine(so, fo), alpha, lg_in, lg_out))
    turns = []
    for i, (din, dout, alpha, lg_in, lg_out) in enumerate(raw):
        twin = next(
            j for j, r in enumerate(raw) if r[0] == dout.reversed() and r[1] == din.reversed()
        )
        turns.append(Turn(i, 0, din, dout, alpha, lg_in, lg_out, twin))
    return SpineNet(spines, (junction,), tuple(turns), "test")


def rect(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def plus_polygon(c: float, hw: float, hh: float, arm: float) -> list[tuple[float, float]]:
    """Two corridors crossing at (c, c): vertical of half width hw, horizontal of hh."""
    lo, hi = c - arm, c + arm
    return [
        (c - hw, lo), (c + hw, lo), (c + hw, c - hh), (hi, c - hh), (hi, c + hh),
        (c + hw, c + hh), (c + hw, hi), (c - hw, hi), (c - hw, c + hh), (lo, c + hh),
        (lo, c - hh), (c - hw, c - hh),
    ]  # fmt: skip


@dataclass(frozen=True)
class Case:
    world: World
    net: SpineNet
    limits: Limits


def _keep_obstacles(
    outline: Polygon, spines: list[LineString], boxes: list[Polygon], r0: float
) -> list[Polygon]:
    kept: list[Polygon] = []
    inner = outline.buffer(-0.02)
    for box in boxes:
        if not inner.contains(box):
            continue
        if any(s.distance(box) <= r0 + 1e-3 for s in spines):
            continue
        if any(k.distance(box) <= 0.02 for k in kept):
            continue
        kept.append(box)
    return kept


@st.composite
def cases(draw: st.DrawFn) -> Case:
    """Two crossing spines with obstacles near the corner: corridors or an open room."""
    r0 = draw(st.sampled_from([0.2, 0.25, 0.3]))
    limits = Limits(
        r0,
        draw(st.floats(0.4, 3.0)),
        draw(st.floats(0.5, 8.0)),
    )
    c = 8.0
    boxes: list[Polygon] = []
    if draw(st.booleans()):
        hw = draw(st.floats(0.6, 1.6))
        hh = draw(st.floats(0.6, 1.6))
        arm = draw(st.floats(2.5, 7.0))
        outline = Polygon(plus_polygon(c, hw, hh, arm))
        ends = ((c - arm + r0, c), (c + arm - r0, c), (c, c - arm + r0), (c, c + arm - r0))
        span = max(hw, hh) + 2.0
    else:
        outline = Polygon(rect(0.0, 0.0, 2 * c, 2 * c))
        phi0 = draw(st.sampled_from([0.0, math.pi / 2, draw(st.floats(0.0, math.pi))]))
        turn = draw(st.sampled_from([math.pi / 2, math.pi / 4, 3 * math.pi / 4]))
        phi1 = phi0 + draw(st.one_of(st.just(turn), st.floats(0.35, math.pi - 0.35)))
        lens = [draw(st.floats(0.8, 6.0)) for _ in range(4)]
        ends = (
            (c - lens[0] * math.cos(phi0), c - lens[0] * math.sin(phi0)),
            (c + lens[1] * math.cos(phi0), c + lens[1] * math.sin(phi0)),
            (c - lens[2] * math.cos(phi1), c - lens[2] * math.sin(phi1)),
            (c + lens[3] * math.cos(phi1), c + lens[3] * math.sin(phi1)),
        )
        span = 4.0
    if draw(st.integers(0, 2)) == 0:
        # A tight corner: spines just long enough, a pillar near where the inscribing arc of
        # the turn phi0 -> phi1 crosses its bisector at r_min (BR2 and sub-spiral cases).
        outline = Polygon(rect(0.0, 0.0, 2 * c, 2 * c))
        phi0 = draw(st.floats(0.0, math.pi))
        delta = draw(
            st.one_of(
                st.sampled_from([math.pi / 2, math.pi / 4, 3 * math.pi / 4]),
                st.floats(0.5, math.pi - 0.5),
            )
        )
        phi1 = phi0 + delta
        r_min = r_min_turn(delta, limits.kappa_max, limits.kappa_dot_max)
        lg = min(6.0, r_min * math.tan(0.5 * delta) * draw(st.floats(1.0, 1.4)))
        ends = (
            (c - lg * math.cos(phi0), c - lg * math.sin(phi0)),
            (c + lg * math.cos(phi0), c + lg * math.sin(phi0)),
            (c - lg * math.cos(phi1), c - lg * math.sin(phi1)),
            (c + lg * math.cos(phi1), c + lg * math.sin(phi1)),
        )
        bis = 0.5 * (phi0 + math.pi + phi1)
        dist = r_min * (1.0 / math.cos(0.5 * delta) - 1.0) - r0 - draw(st.floats(-0.05, 0.2))
        side = draw(st.floats(-0.15, 0.15))
        size = draw(st.floats(0.01, 0.1))
        px = c + (dist + size / 2) * math.cos(bis) - side * math.sin(bis)
        py = c + (dist + size / 2) * math.sin(bis) + side * math.cos(bis)
        boxes = [
            Polygon(
                rect(
                    round(px - size / 2, 4),
                    round(py - size / 2, 4),
                    round(px + size / 2, 4),
                    round(py + size / 2, 4),
                )
            )
        ]
    lines = [LineString([ends[0], ends[1]]), LineString([ends[2], ends[3]])]
    # Pillars in the corners: on a bisector of two spine directions, near the junction,
    # where they fall between the arc and the junction or across the arc.
    heads = [math.atan2(e[1] - c, e[0] - c) for e in ends]
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, 3))
        j = draw(st.sampled_from([k for k in range(4) if k // 2 != i // 2]))
        bis = math.atan2(
            math.sin(heads[i]) + math.sin(heads[j]), math.cos(heads[i]) + math.cos(heads[j])
        )
        dist = draw(st.floats(0.3, 2.5))
        side = draw(st.floats(-0.3, 0.3))
        px = c + dist * math.cos(bis) - side * math.sin(bis)
        py = c + dist * math.sin(bis) + side * math.cos(bis)
        size = draw(st.floats(0.02, 0.4))
        boxes.append(
            Polygon(
                rect(
                    round(px - size / 2, 4),
                    round(py - size / 2, 4),
                    round(px + size / 2, 4),
                    round(py + size / 2, 4),
                )
            )
        )
    for _ in range(draw(st.integers(0, 4))):
        x0 = c + draw(st.floats(-span, span))
        y0 = c + draw(st.floats(-span, span))
        w = draw(st.floats(0.03, 1.0))
        h = draw(st.floats(0.03, 1.0))
        boxes.append(Polygon(rect(round(x0, 4), round(y0, 4), round(x0 + w, 4), round(y0 + h, 4))))
    kept = _keep_obstacles(outline, lines, boxes, r0)
    world = World.from_polygons(
        list(outline.exterior.coords)[:-1], [list(k.exterior.coords)[:-1] for k in kept]
    )
    net = cross_net(ends[0], ends[1], ends[2], ends[3])
    return Case(world, net, limits)


# ----------------------------------------------------------------------------- helpers


def start_of(net: SpineNet, turn: Turn, r: float) -> Pose:
    """p1 of the turn's spiral of radius r, straight from the spine geometry."""
    return directed_pose(
        net.spines[turn.incoming.spine],
        turn.incoming.forward,
        turn.lg_in - r * math.tan(0.5 * abs(turn.alpha)),
    )


def region_clear(case: Case, turn: Turn, r: float, which: str) -> bool:
    sp = CubicSpiral.from_radius(r, turn.alpha)
    make = br1 if which == "br1" else br2
    region = make(sp, start_of(case.net, turn, r))
    return region.is_clear(case.world.walls.a, case.world.walls.b, case.limits.r0)


def check_smooth_turn(st_: SmoothTurn, case: Case) -> None:
    """Limits, clearance sampled every 1 cm, end points on the spines, headings."""
    net, world, lim = case.net, case.world, case.limits
    turn = net.turns[st_.turn]
    r_min, r_max = radius_bounds(turn, lim)
    assert r_min * (1 - 1e-12) <= st_.radius <= r_max * (1 + 1e-12)
    assert math.isclose(sum(s.alpha for s in st_.spirals), turn.alpha, abs_tol=1e-12)
    for sp in st_.spirals:
        assert sp.meets(lim.kappa_max, lim.kappa_dot_max)
        assert math.isclose(sp.radius, st_.radius, rel_tol=1e-12)
    assert -1e-9 <= st_.exit_t <= turn.lg_in + 1e-9
    spine_out = net.spines[turn.outgoing.spine]
    assert st_.entry_t <= spine_out.length + 1e-9
    exp_start = directed_pose(net.spines[turn.incoming.spine], turn.incoming.forward, st_.exit_t)
    exp_end = directed_pose(spine_out, turn.outgoing.forward, st_.entry_t)
    for got, exp in ((st_.start, exp_start), (st_.end, exp_end)):
        assert math.hypot(got.x - exp.x, got.y - exp.y) < 1e-9
        assert abs(wrap_angle(got.theta - exp.theta)) < 1e-12
    starts = chain_starts(st_.spirals, st_.start)
    pts = []
    for sp, pose in zip(st_.spirals, starts, strict=True):
        s = np.linspace(0.0, sp.length, max(2, math.ceil(sp.length / 0.01) + 1))
        pts.append(sp.poses(pose, s)[:, :2])
    xy = np.vstack(pts)
    assert bool(np.all(world.contains(xy)))
    assert float(np.min(world.distance(xy))) >= lim.r0 - 1e-9
    last = st_.spirals[-1].end(starts[-1])
    assert math.hypot(last.x - st_.end.x, last.y - st_.end.y) < 1e-9
    assert abs(wrap_angle(last.theta - st_.end.theta)) < 1e-9


def radius_grid(r_min: float, r_max: float, n: int) -> np.ndarray:
    """Interior points of [r_min, r_max] (the ends are contact radii in some cases)."""
    return np.linspace(r_min, r_max, n + 2)[1:-1]


# ----------------------------------------------------------------------------- the thesis


@pytest.mark.parametrize(
    ("kappa_max", "kappa_dot_max", "binding"),
    [(2.0, 4.0, "kappa_dot"), (1.0, 10.0, "kappa")],
)
def test_90_degree_turn_at_r_min_meets_4_13_with_equality(
    kappa_max: float, kappa_dot_max: float, binding: str
) -> None:
    world = World.from_polygons(plus_polygon(10.0, 2.0, 2.0, 10.0))
    net = cross_net((0.25, 10.0), (19.75, 10.0), (10.0, 0.25), (10.0, 19.75))
    limits = Limits(0.25, kappa_max, kappa_dot_max)
    result = smooth_net(net, world, limits)
    assert not result.removed and len(result.smoothed) == 8
    a = math.pi / 2
    term_k = 1.5 * a * D(a) / kappa_max
    term_kd = D(a) * math.sqrt(6.0 * a / kappa_dot_max)
    for s in result.smoothed:
        assert s.method == "br1"
        assert math.isclose(s.radius, r_min_turn(a, kappa_max, kappa_dot_max), rel_tol=1e-12)
        (sp,) = s.spirals
        assert math.isclose(sp.d, d_min(a, kappa_max, kappa_dot_max), rel_tol=1e-12)
        if binding == "kappa":
            assert term_k > term_kd and math.isclose(sp.d, term_k, rel_tol=1e-12)
            assert math.isclose(abs(sp.kappa_peak), kappa_max, rel_tol=1e-12)
        else:
            assert term_kd > term_k and math.isclose(sp.d, term_kd, rel_tol=1e-12)
            assert math.isclose(sp.kappa_dot_peak, kappa_dot_max, rel_tol=1e-12)
        assert not CubicSpiral(sp.d * (1 - 1e-6), sp.alpha).meets(kappa_max, kappa_dot_max)
        check_smooth_turn(s, Case(world, net, limits))


def test_unit_shapes_scale_to_the_regions_of_every_radius() -> None:
    net = cross_net((1.0, 2.0), (9.0, 6.0), (3.0, 9.0), (6.0, 1.0))
    for turn in net.turns:
        frame = turn_frame(net, turn)
        for r in (0.3, 1.7, 4.2):
            sp = CubicSpiral.from_radius(r, turn.alpha)
            start = start_of(net, turn, r)
            for shape, region in (
                (br1_shape(frame), br1(sp, start)),
                (br2_shape(frame), br2(sp, start)),
            ):
                (scaled,) = shape.regions_at(frame.junction, r)
                assert np.allclose(scaled.vertices, region.vertices, atol=1e-12)
                assert scaled.arc is not None and region.arc is not None
                assert math.isclose(scaled.arc.cx, region.arc.cx, abs_tol=1e-12)
                assert math.isclose(scaled.arc.cy, region.arc.cy, abs_tol=1e-12)
                assert math.isclose(scaled.arc.radius, r, rel_tol=1e-12)
            # A sub-spiral sequence ends where the single spiral ends.
            seq_regions = subspiral_shape(frame, 3).regions_at(frame.junction, r)
            single_end = sp.end(start)
            assert np.allclose(seq_regions[-1].vertices[-1], [single_end.x, single_end.y])


# ----------------------------------------------------------------------------- brute force


@settings(max_examples=examples(25))
@given(cases())
def test_brute_force_over_radii(case: Case) -> None:
    result = smooth_net(case.net, case.world, case.limits)
    outcome = result.by_turn()
    assert sorted(outcome) == list(range(len(case.net.turns)))
    for turn in case.net.turns:
        out = outcome[turn.index]
        twin = outcome[turn.twin]
        r_min, r_max = radius_bounds(turn, case.limits)
        # The batched net path and the single-turn path decide alike (twins share the
        # computation of the first of the two, whose |alpha| may differ by an ulp).
        source = min(turn.index, turn.twin)
        alone = smooth_turn(case.net, source, case.world, case.limits)
        assert type(alone) is type(out)
        if isinstance(alone, RemovedTurn):
            assert isinstance(out, RemovedTurn) and alone.reason == out.reason
        else:
            assert isinstance(out, SmoothTurn) and alone.method == out.method
            assert math.isclose(alone.radius, out.radius, rel_tol=1e-9)
            assert len(alone.spirals) == len(out.spirals)
            if source == turn.index:
                assert alone.start.distance_to(out.start) < 1e-9
                assert math.isclose(alone.exit_t, out.exit_t, abs_tol=1e-9)
                assert math.isclose(alone.entry_t, out.entry_t, abs_tol=1e-9)
        if isinstance(out, RemovedTurn):
            assert isinstance(twin, RemovedTurn) and twin.reason == out.reason
            assert out.detail == twin.detail and out.detail
            if out.reason is RemovalReason.R_MAX_BELOW_R_MIN:
                assert r_max < r_min * (1 + 1e-12)  # twins: |alpha| may differ by an ulp
                continue
            for r in radius_grid(r_min, r_max, 60):
                assert not region_clear(case, turn, float(r), "br1"), (out, r)
                assert not region_clear(case, turn, float(r), "br2"), (out, r)
            continue
        assert isinstance(twin, SmoothTurn)
        check_smooth_turn(out, case)
        # The twin drives the same spiral(s) backwards.
        assert twin.radius == out.radius and len(twin.spirals) == len(out.spirals)
        assert twin.start.distance_to(out.end) < 1e-9 and twin.end.distance_to(out.start) < 1e-9
        assert abs(wrap_angle(twin.start.theta - out.end.theta - math.pi)) < 1e-9
        # No smaller radius has a clear BR1 or BR2 (steps 4-5 return the smallest).
        top = out.radius * (1 - 1e-6)
        for r in radius_grid(r_min, top, 60) if top > r_min else []:
            assert not region_clear(case, turn, float(r), "br1"), (out, r)
            assert not region_clear(case, turn, float(r), "br2"), (out, r)
        if out.method == SmoothingMethod.BR1.value:
            assert region_clear(case, turn, out.radius, "br1")
        elif out.method == SmoothingMethod.BR2.value:
            assert region_clear(case, turn, out.radius, "br2")
        else:
            for r in radius_grid(r_min, r_max, 60):
                assert not region_clear(case, turn, float(r), "br2"), (out, r)
            regions = subspiral_shape(turn_frame(case.net, turn), len(out.spirals)).regions_at(
                turn_frame(case.net, turn).junction, out.radius
            )
            assert all(
                reg.is_clear(case.world.walls.a, case.world.walls.b, case.limits.r0)
                for reg in regions
            )


def _arc_of(case: Case, turn: Turn, r: float) -> Arc:
    start = start_of(case.net, turn, r)
    sign = math.copysign(1.0, turn.alpha)
    return Arc(
        start.x - sign * r * math.sin(start.theta),
        start.y + sign * r * math.cos(start.theta),
        r,
        start.theta - sign * 0.5 * math.pi,
        turn.alpha,
    )


def _exact_distance(case: Case, turn: Turn, r: float, which: str) -> float:
    a, b = case.world.walls.a, case.world.walls.b
    if which == "arc":
        return float(np.min(arc_segment_distance(_arc_of(case, turn, r), a, b)))
    sp = CubicSpiral.from_radius(r, turn.alpha)
    region: BoundingRegion = (br1 if which == "br1" else br2)(sp, start_of(case.net, turn, r))
    return float(np.min(region.distance_to_segments(a, b)))


def _bisected_roots(case: Case, turn: Turn, which: str, lo: float, hi: float) -> list[float]:
    r0 = case.limits.r0
    grid = np.linspace(lo, hi, 80)
    f = [_exact_distance(case, turn, float(r), which) - r0 for r in grid]
    roots = []
    for x0, x1, f0, f1 in zip(grid[:-1], grid[1:], f[:-1], f[1:], strict=True):
        if (f0 < 0.0) == (f1 < 0.0):
            continue
        a, b, fa = float(x0), float(x1), f0
        while b - a > 1e-10 * b:
            m = 0.5 * (a + b)
            fm = _exact_distance(case, turn, m, which) - r0
            if (fm < 0.0) == (fa < 0.0):
                a, fa = m, fm
            else:
                b = m
        roots.append(0.5 * (a + b))
    return roots


@settings(max_examples=examples(8))
@given(cases())
def test_critical_radii_agree_with_bisection(case: Case) -> None:
    seen = {}
    for turn in case.net.turns:
        if turn.twin in seen:
            continue
        seen[turn.index] = True
        frame = turn_frame(case.net, turn)
        r_max = min(turn.lg_in, turn.lg_out) / math.tan(0.5 * abs(turn.alpha))
        lo, hi = 0.05, min(r_max, 6.0)
        if hi <= lo:
            continue
        a, b = case.world.walls.a, case.world.walls.b
        shapes = {
            "arc": ScaledShape.inscribing_arc(frame),
            "br1": br1_shape(frame),
            "br2": br2_shape(frame),
        }
        for which, shape in shapes.items():
            analytic = shape.contact_radii(frame.junction, a, b, case.limits.r0)
            for root in _bisected_roots(case, turn, which, lo, hi):
                near = np.min(np.abs(analytic - root)) if analytic.size else math.inf
                assert near <= 1e-7 * max(1.0, root), (which, root, analytic)


def test_critical_radius_of_an_inner_corner_is_the_closed_form() -> None:
    # Corridors of half width h crossing at 90 deg: the inscribing arc (centre (-r, r) from
    # J for the left turn east -> north) meets the corner (-h, h) at sqrt(2)(r - h) = r - r0.
    h, r0, c = 1.0, 0.25, 10.0
    world = World.from_polygons(plus_polygon(c, h, h, 8.0))
    net = cross_net((c - 8 + r0, c), (c + 8 - r0, c), (c, c - 8 + r0), (c, c + 8 - r0))
    turn = next(t for t in net.turns if t.incoming == DirectedSpine(0, True) and t.alpha > 0)
    frame = turn_frame(net, turn)
    roots = ScaledShape.inscribing_arc(frame).contact_radii(
        frame.junction, world.walls.a, world.walls.b, r0
    )
    expected = (math.sqrt(2) * h - r0) / (math.sqrt(2) - 1)
    assert np.min(np.abs(roots - expected)) < 1e-9
    # With r_min above that radius every arc crosses the corner's walls.
    limits = Limits(r0, 1.5 * F2(math.pi / 2) / (expected * 1.05), 50.0)
    assert math.isclose(radius_bounds(turn, limits)[0], expected * 1.05)
    out = smooth_turn(net, turn, world, limits)
    assert isinstance(out, RemovedTurn)
    assert out.reason is RemovalReason.NO_FREE_INTERVAL
    # Below it, BR1 at r_min is clear.
    out = smooth_turn(net, turn.index, world, Limits(r0, 2.0, 4.0))
    assert isinstance(out, SmoothTurn) and out.method == "br1"


# ----------------------------------------------------------------------------- constructed


def _room_case(lg: float, limits: Limits, pillars: list[list[tuple[float, float]]]) -> Case:
    j = 5.0
    world = World.from_polygons(rect(0.0, 0.0, 10.0, 10.0), pillars)
    net = cross_net((j - lg, j), (j + lg, j), (j, j - lg), (j, j + lg))
    return Case(world, net, limits)


def _quadrant_turns(case: Case) -> list[Turn]:
    """The two directed turns whose spiral bulges into the quadrant x < J, y > J."""
    return [
        t for t in case.net.turns
        if (t.incoming == DirectedSpine(0, True) and t.alpha > 0)
        or (t.incoming == DirectedSpine(1, False) and t.alpha < 0)
    ]  # fmt: skip


def _by_quadrant(case: Case) -> tuple[list[SmoothTurn | RemovedTurn], list[SmoothTurn]]:
    outcome = smooth_net(case.net, case.world, case.limits).by_turn()
    inside = _quadrant_turns(case)
    ins = [outcome[t.index] for t in inside]
    others = [o for i, o in outcome.items() if i not in {t.index for t in inside}]
    assert all(isinstance(o, SmoothTurn) and o.method == "br1" for o in others)
    return ins, [o for o in others if isinstance(o, SmoothTurn)]


def test_spines_too_short() -> None:
    case = _room_case(1.0, Limits(0.25, 1.0, 10.0), [])
    for turn in case.net.turns:
        out = smooth_turn(case.net, turn, case.world, case.limits)
        assert isinstance(out, RemovedTurn)
        assert out.reason is RemovalReason.R_MAX_BELOW_R_MIN
        assert out.reason.value == "r_max_below_r_min"
        assert "r_max = 1 m" in out.detail and "r_min = 1.426 m" in out.detail


def test_pillar_blocking_every_radius() -> None:
    # r in [1.426, 2]: the arc's point on the bisector sweeps (-0.42, 0.42) .. (-0.59, 0.59)
    # relative to J, inside the pillar.
    case = _room_case(2.0, Limits(0.25, 1.0, 10.0), [rect(4.25, 5.3, 4.7, 5.75)])
    ins, _ = _by_quadrant(case)
    for out in ins:
        assert isinstance(out, RemovedTurn)
        assert out.reason is RemovalReason.NO_FREE_INTERVAL
        assert "[r_min, r_max] = [1.426, 2] m" in out.detail


def test_pillar_between_the_arc_and_the_junction() -> None:
    # r in [2.85, 2.9]: the arc is clear of the pillar, BR1 and BR2 contain it or come
    # within r0, and sub-spirals of 45 deg need r >= 2.96.
    case = _room_case(2.9, Limits(0.25, 0.5, 10.0), [rect(4.377, 5.5, 4.5, 5.623)])
    assert r_min_turn(math.pi / 4, 0.5, 10.0) > 2.9
    ins, _ = _by_quadrant(case)
    for out in ins:
        assert isinstance(out, RemovedTurn)
        assert out.reason is RemovalReason.BOUNDING_REGIONS_COLLIDE, out.detail


def test_sub_spirals_pass_where_br2_collides() -> None:
    # The pillar sits between the arc and BR2's cap: the joint of two 45-deg sub-spirals
    # lies on the arc, so their union clears it once the arc does.
    case = _room_case(1.6, Limits(0.25, 1.0, 10.0), [rect(4.718, 5.262, 4.738, 5.282)])
    ins, _ = _by_quadrant(case)
    for out in ins:
        assert isinstance(out, SmoothTurn)
        assert out.method == "subspirals" and len(out.spirals) == 2
        check_smooth_turn(out, case)
        turn = case.net.turns[out.turn]
        r_min, r_max = radius_bounds(turn, case.limits)
        for r in radius_grid(r_min, r_max, 80):
            assert not region_clear(case, turn, float(r), "br2")
    with_one = smooth_turn(case.net, ins[0].turn, case.world, case.limits, max_subspirals=1)
    assert isinstance(with_one, RemovedTurn)
    assert with_one.reason is RemovalReason.BOUNDING_REGIONS_COLLIDE


def test_deflection_of_180_degrees_is_removed() -> None:
    case = _room_case(3.0, Limits(0.25, 1.0, 10.0), [])
    t = case.net.turns[0]
    bad = Turn(t.index, t.junction, t.incoming, DirectedSpine(0, False), math.pi, 3.0, 3.0)
    out = smooth_turn(case.net, bad, case.world, case.limits)
    assert isinstance(out, RemovedTurn) and out.reason is RemovalReason.DEFLECTION_TOO_LARGE


def test_progress_reports_every_turn() -> None:
    case = _room_case(3.0, Limits(0.25, 1.0, 10.0), [])
    calls: list[tuple[int, int]] = []
    result = smooth_net(
        case.net, case.world, case.limits, progress=lambda d, n: calls.append((d, n))
    )
    assert calls[-1] == (8, 8)
    assert all(n == 8 for _, n in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    assert len(result.smoothed) == 8 and result.reason_counts() == {}


@settings(max_examples=examples(60))
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
    st.floats(0.05, 3.0),
    st.floats(-math.pi, math.pi),
    st.floats(-1.95 * math.pi, 1.95 * math.pi).filter(lambda v: abs(v) > 1e-3),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
)
def test_vectorised_arc_distance_matches_geometry(
    seg: list[float], radius: float, start: float, sweep: float, cx: float, cy: float
) -> None:
    a = np.array([[seg[0], seg[1]]])
    b = np.array([[seg[2], seg[3]]])
    arc = Arc(cx, cy, radius, start, sweep)
    expected = float(arc_segment_distance(arc, a, b)[0])
    got = arc_segment_distances(
        np.array([[cx, cy]]), np.array([radius]), np.array([start]), np.array([sweep]), a, b
    )
    assert math.isclose(float(got[0]), expected, rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.parametrize("method", ["sensor", "freeway"])
@pytest.mark.parametrize("kappa", [(2.0, 4.0), (0.8, 1.5)])
def test_office_nets(method: str, kappa: tuple[float, float]) -> None:
    from planner.roadmaps import build_spine_net, freeway_spines, sensor_oriented_spines
    from planner.world import synthetic_office

    world = World(synthetic_office(6, seed=3))
    r0 = 0.25
    if method == "sensor":
        spines = sensor_oriented_spines(world, r0=r0, w0=1.0, w_min=0.4)
    else:
        spines = freeway_spines(world, r0=r0)
    net = build_spine_net(world, spines, method=method, r0=r0)
    limits = Limits(r0, *kappa)
    case = Case(world, net, limits)
    result = smooth_net(net, world, limits)
    assert len(result.smoothed) + len(result.removed) == len(net.turns)
    assert result.smoothed, "an office net has smoothable turns"
    for s in result.smoothed:
        check_smooth_turn(s, case)
    outcome = result.by_turn()
    for turn in net.turns[:: max(1, len(net.turns) // 25)]:
        alone = smooth_turn(net, min(turn.index, turn.twin), world, limits)
        out = outcome[turn.index]
        assert type(alone) is type(out)
        if isinstance(alone, SmoothTurn) and isinstance(out, SmoothTurn):
            assert math.isclose(alone.radius, out.radius, rel_tol=1e-9)
        elif isinstance(alone, RemovedTurn) and isinstance(out, RemovedTurn):
            assert alone.reason == out.reason
