"""Bounding regions BR1 and BR2 of cubic spirals (thesis IV.E)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.curves import (
    ALPHA_MAX,
    BoundingRegion,
    CubicSpiral,
    HalfSpiralSegment,
    br1,
    br2,
    half_region,
    r_min_circle,
    sequence_region,
    subspiral_sequence,
)
from planner.geometry import Pose, point_segment_distance
from tests.budget import examples

sizes = st.floats(0.1, 5.0)
poses = st.builds(
    Pose, st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.floats(-math.pi, math.pi)
)
below_180 = st.floats(1e-7, math.radians(179.9))
up_to_280 = st.floats(1e-7, ALPHA_MAX)
turn_sign = st.sampled_from([1.0, -1.0])


def boundary_samples(region: BoundingRegion, n: int = 4000) -> tuple[np.ndarray, float]:
    """Dense points along the region's boundary (edges and arc) and their largest spacing."""
    a, b = region.edges
    t = np.linspace(0.0, 1.0, n)[:, None, None]
    pts = (a[None] + t * (b - a)[None]).reshape(-1, 2)
    spacing = float(np.linalg.norm(b - a, axis=1).max()) / (n - 1)
    if region.arc is not None:
        arc = region.arc
        pts = np.vstack([pts, arc.point_at(arc.start + np.linspace(0.0, 1.0, n) * arc.sweep)])
        spacing = max(spacing, arc.radius * abs(arc.sweep) / (n - 1))
    return pts, spacing


def as_shapely(region: BoundingRegion, n: int = 20000) -> shapely.Polygon:
    """A fine polygonal approximation (for cross-checking `contains` away from the boundary)."""
    v = region.vertices
    if region.arc is None:
        return shapely.Polygon(v)
    arc = region.arc
    e0, _ = arc.endpoints()
    # Walk the chain, then the arc from vertices[-1] back to vertices[0].
    phis = arc.start + np.linspace(0.0, 1.0, n) * arc.sweep
    arc_pts = arc.point_at(phis)
    starts_at_chain_end = np.linalg.norm(e0 - v[-1]) < np.linalg.norm(e0 - v[0])
    back = arc_pts if starts_at_chain_end else arc_pts[::-1]
    return shapely.Polygon(np.vstack([v, back[1:-1]]))


def spiral_points(sp: CubicSpiral, start: Pose, n: int = 3000) -> np.ndarray:
    return sp.poses(start, np.linspace(0.0, sp.length, n))[:, :2]


@settings(max_examples=examples(40))
@given(sizes, below_180, turn_sign, poses)
def test_spiral_lies_in_br1(d: float, a: float, sign: float, start: Pose) -> None:
    sp = CubicSpiral(d, sign * a)
    assert np.all(br1(sp, start).contains(spiral_points(sp, start), tol=1e-9))


@settings(max_examples=examples(40))
@given(sizes, up_to_280, turn_sign, poses)
def test_spiral_lies_in_br2(d: float, a: float, sign: float, start: Pose) -> None:
    sp = CubicSpiral(d, sign * a)
    assert np.all(br2(sp, start).contains(spiral_points(sp, start), tol=1e-9))


@settings(max_examples=examples(25))
@given(sizes, below_180, turn_sign, poses, st.integers(0, 2**32 - 1))
def test_br2_inside_br1_and_contains_agrees_with_polygon(
    d: float, a: float, sign: float, start: Pose, seed: int
) -> None:
    sp = CubicSpiral(d, sign * a)
    r1, r2 = br1(sp, start), br2(sp, start)
    lo = r1.vertices.min(axis=0) - 0.2 * d
    hi = r1.vertices.max(axis=0) + 0.2 * d
    rng = np.random.default_rng(seed)
    pts = rng.uniform(lo, hi, size=(3000, 2))
    poly1, poly2 = as_shapely(r1), as_shapely(r2)
    for region, poly in ((r1, poly1), (r2, poly2)):
        # Away from the boundary the fine polygon decides without doubt.
        far = region.boundary_distance(pts) > 1e-6 * d
        ref = shapely.contains_xy(poly, pts[far, 0], pts[far, 1])
        assert np.array_equal(region.contains(pts[far]), ref)
    in2 = r2.contains(pts)
    assert np.all(r1.contains(pts[in2], tol=1e-12))
    # The cap cuts something off whenever BR1's corner lies above the spiral's middle.
    corner = r1.vertices[1]
    assert r1.contains(corner[None])[0] and not r2.contains(corner[None])[0]


@settings(max_examples=examples(30))
@given(sizes, up_to_280, poses)
def test_left_and_right_regions_mirror(d: float, a: float, start: Pose) -> None:
    left = br2(CubicSpiral(d, a), Pose(0.0, 0.0, 0.0))
    right = br2(CubicSpiral(d, -a), Pose(0.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    span = float(np.abs(left.vertices).max()) + d
    pts = rng.uniform(-span, span, size=(2000, 2))
    mirrored = pts * np.array([1.0, -1.0])
    keep = left.boundary_distance(pts) > 1e-9 * span
    assert np.array_equal(left.contains(pts[keep]), right.contains(mirrored[keep]))


def test_region_excludes_circle_centre_and_chord() -> None:
    sp = CubicSpiral(1.0, math.radians(90.0))
    start = Pose(0.0, 0.0, 0.0)
    for region in (br1(sp, start), br2(sp, start)):
        assert region.arc is not None
        centre = np.array([[region.arc.cx, region.arc.cy]])
        chord_mid = np.array([[0.5 * sp.end_local().x, 0.5 * sp.end_local().y]])
        assert not region.contains(centre)[0]
        assert not region.contains(chord_mid)[0]
        assert region.contains(spiral_points(sp, start)[1500:1501])[0]


def test_br1_needs_alpha_below_180_deg() -> None:
    with pytest.raises(ValueError, match="180"):
        br1(CubicSpiral(1.0, math.pi), Pose(0.0, 0.0, 0.0))
    # BR2 of a large turn is the p1 -> Q1 -> Q2 -> p2 chain plus the arc.
    region = br2(CubicSpiral(1.0, math.radians(250.0)), Pose(0.0, 0.0, 0.0))
    assert region.vertices.shape == (4, 2)


def test_straight_spiral_region_is_its_segment() -> None:
    region = br2(CubicSpiral(2.0, 0.0), Pose(1.0, 1.0, 0.0))
    assert region.arc is None
    assert np.array_equal(
        region.contains(np.array([[2.0, 1.0], [2.0, 1.1]]), tol=1e-12), [True, False]
    )
    dist = region.distance_to_segments(np.array([[2.0, 2.0]]), np.array([[2.0, 3.0]]))
    assert dist[0] == pytest.approx(1.0)


def random_segments(
    region: BoundingRegion, rng: np.random.Generator, n: int
) -> tuple[np.ndarray, np.ndarray]:
    v = region.vertices
    lo = v.min(axis=0)
    hi = v.max(axis=0)
    if region.arc is not None:
        arc = region.arc
        lo = np.minimum(lo, [arc.cx - arc.radius, arc.cy - arc.radius])
        hi = np.maximum(hi, [arc.cx + arc.radius, arc.cy + arc.radius])
    pad = 0.5 * (hi - lo).max()
    a = rng.uniform(lo - pad, hi + pad, size=(n, 2))
    b = a + rng.normal(scale=0.3 * pad, size=(n, 2))
    return a, b


@settings(max_examples=examples(25))
@given(sizes, up_to_280, turn_sign, poses, st.integers(0, 2**32 - 1))
def test_distance_to_segments_agrees_with_sampled_boundary(
    d: float, a: float, sign: float, start: Pose, seed: int
) -> None:
    sp = CubicSpiral(d, sign * a)
    regions = [br2(sp, start)] + ([br1(sp, start)] if a < math.pi else [])
    rng = np.random.default_rng(seed)
    for region in regions:
        sa, sb = random_segments(region, rng, 60)
        exact = region.distance_to_segments(sa, sb)
        samples, spacing = boundary_samples(region)
        sampled = point_segment_distance(samples[None, :, :], sa[:, None, :], sb[:, None, :]).min(
            axis=1
        )
        inside = region.contains(sa) | region.contains(sb)
        outside = ~inside & (exact > 0.0)
        # Exact never exceeds any sampled boundary distance...
        assert np.all(exact[outside] <= sampled[outside] + 1e-9)
        # ... and the samples are fine enough to come close to it.
        assert np.all(sampled[outside] - exact[outside] <= spacing + 1e-9)
        assert np.all(exact[inside] == 0.0)


@settings(max_examples=examples(25))
@given(sizes, up_to_280, turn_sign, poses, st.floats(0.05, 0.95), st.floats(1e-3, 2.0))
def test_segments_inside_and_beyond_the_cap(
    d: float, a: float, sign: float, start: Pose, frac: float, clearance: float
) -> None:
    sp = CubicSpiral(d, sign * a)
    region = br2(sp, start)
    p = sp.poses(start, [frac * sp.length])[0]
    assert region.contains(p[None, :2], tol=1e-9)[0]
    pts = spiral_points(sp, start, 400)
    seg_a, seg_b = pts[:-1], pts[1:]  # the sampled spiral: a chain of segments in the region
    assert np.all(region.distance_to_segments(seg_a, seg_b) == 0.0)
    assert not region.is_clear(seg_a[:1], seg_b[:1], 1e-6)
    # A wall parallel to the cap, `clearance` beyond it and shorter than it: the whole
    # region lies on the chord's side of the cap line, so the distance is `clearance`.
    q1, q2 = region.vertices[1], region.vertices[2]
    out = np.array([q2[1] - q1[1], q1[0] - q2[0]]) / np.linalg.norm(q2 - q1)
    chord_mid = 0.5 * (region.vertices[0] + region.vertices[-1])
    if out @ (q1 - chord_mid) < 0.0:
        out = -out
    wall_a = (q1 + 0.25 * (q2 - q1) + clearance * out)[None]
    wall_b = (q1 + 0.75 * (q2 - q1) + clearance * out)[None]
    dist = region.distance_to_segments(wall_a, wall_b)[0]
    assert dist == pytest.approx(clearance, rel=1e-9, abs=1e-9)
    assert region.is_clear(wall_a, wall_b, clearance * (1.0 - 1e-6))
    assert not region.is_clear(wall_a, wall_b, clearance * (1.0 + 1e-6))


@settings(max_examples=examples(20))
@given(
    st.floats(0.2, 5.0),
    st.lists(st.floats(0.1, 1.5), min_size=1, max_size=5),
    turn_sign,
    poses,
)
def test_sequence_region_union_bounds_the_sequence(
    kmax: float, parts: list[float], sign: float, start: Pose
) -> None:
    seq = subspiral_sequence(r_min_circle(kmax), [sign * p for p in parts])
    regions = sequence_region(seq, start)
    assert len(regions) == len(seq)
    pose = start
    pts = []
    for sp in seq:
        pts.append(spiral_points(sp, pose, 800))
        pose = sp.end(pose)
    all_pts = np.vstack(pts)
    covered = np.zeros(len(all_pts), dtype=bool)
    for region in regions:
        covered |= region.contains(all_pts, tol=1e-9)
    assert np.all(covered)


@pytest.mark.parametrize("alpha", [1e-9, -1e-7, 5e-5, -2e-4])
def test_nearly_straight_spirals_are_bounded(alpha: float) -> None:
    start = Pose(3.0, -4.0, 2.0)
    for d in (0.01, 1.0, 20.0):
        sp = CubicSpiral(d, alpha)
        pts = spiral_points(sp, start)
        for region in (br1(sp, start), br2(sp, start)):
            assert np.all(region.contains(pts, tol=1e-9 * d))
            # Still a thin region: nothing a few widths off the chord is inside.
            end = sp.end(start)
            mid = 0.5 * np.array([start.x + end.x, start.y + end.y])
            normal = np.array(
                [-math.sin(start.theta + alpha / 2), math.cos(start.theta + alpha / 2)]
            )
            off = mid + (abs(alpha) * d + 1e-6 * d) * normal * np.array([[1.0], [-1.0]])
            assert not np.any(region.contains(off))


@settings(max_examples=examples(40))
@given(sizes, up_to_280, turn_sign, poses, st.integers(0, 2**32 - 1), st.floats(1e-3, 1.0))
def test_is_clear_is_the_distance_test(
    d: float, a: float, sign: float, start: Pose, seed: int, clearance: float
) -> None:
    """The early-exit ``is_clear`` answers ``all(distance_to_segments >= clearance)``."""
    sp = CubicSpiral(d, sign * a)
    regions = [br2(sp, start)] + ([br1(sp, start)] if a < math.pi else [])
    regions.append(BoundingRegion(regions[0].vertices, None))  # the chain as a polygon
    rng = np.random.default_rng(seed)
    for region in regions:
        sa, sb = random_segments(region, rng, 40)
        exact = region.distance_to_segments(sa, sb)
        # Clearances around the true distances too, where the tests meet.
        for k in range(0, 40, 4):
            part = slice(k, k + 4)
            # Also exactly at the smallest distance of the group, where '>=' decides.
            for c in (clearance, *np.quantile(exact, [0.1, 0.5, 0.9]), exact[part].min()):
                if c > 0.0:
                    expected = bool(np.all(exact[part] >= c))
                    assert region.is_clear(sa[part], sb[part], float(c)) == expected
        assert region.is_clear(sa[:0], sb[:0], clearance)


@settings(max_examples=examples(40))
@given(sizes, up_to_280, turn_sign, poses, st.booleans())
def test_half_spiral_lies_in_its_triangle_inside_br2(d: float, a: float, sign: float,
                                                     start: Pose, first: bool) -> None:
    """Each half of a spiral lies in the triangle of its chord and end tangents, which
    lies in the spiral's BR2."""
    sp = CubicSpiral(d, sign * a)
    seg = HalfSpiralSegment(start, sp, True)
    if not first:
        seg = HalfSpiralSegment(seg.end(1), sp, False)
    pts = seg.poses(np.linspace(0.0, seg.length, 2000))[:, :2]
    tri = half_region(sp, seg.start, first)
    assert tri.arc is None and tri.vertices.shape == (3, 2)
    assert np.all(tri.contains(pts, tol=1e-9))
    assert np.all(br2(sp, start).contains(tri.vertices, tol=1e-9))
