"""The compiled distance, spiral and region kernels against the numpy geometry and spirals."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.curves import ALPHA_MAX, CubicSpiral, D, H, br2
from planner.curves import kernels as curve_kernels
from planner.geometry import (
    Arc,
    Pose,
    arc_segment_distance,
    point_segment_distance,
    segment_segment_distance,
)
from tests.budget import examples

coord = st.floats(-5.0, 5.0, allow_nan=False)


@settings(max_examples=examples(200))
@given(coord, coord, st.floats(0.05, 3.0), st.floats(-7.0, 7.0), st.floats(-7.0, 7.0),
       coord, coord, coord, coord)
def test_arc_segment_is_the_exact_distance(cx: float, cy: float, radius: float, start: float,
                                           sweep: float, ax: float, ay: float, bx: float,
                                           by: float) -> None:
    arc = Arc(cx, cy, radius, start, sweep)
    ref = float(arc_segment_distance(arc, np.array([ax, ay]), np.array([bx, by])))
    got = curve_kernels.arc_segment(cx, cy, radius, start, sweep, ax, ay, bx, by)
    assert abs(got - ref) <= 1e-12 * (1.0 + ref)


@settings(max_examples=examples(200))
@given(coord, coord, coord, coord, coord, coord)
def test_point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float,
                                by: float) -> None:
    ref = float(point_segment_distance(np.array([px, py]), np.array([ax, ay]),
                                       np.array([bx, by])))
    assert abs(curve_kernels.psd(px, py, ax, ay, bx, by) - ref) <= 1e-12 * (1.0 + ref)


@settings(max_examples=examples(300))
@given(coord, coord, coord, coord, coord, coord, coord, coord, st.floats(1e-3, 3.0))
def test_segment_closer_is_the_distance_test(p0x: float, p0y: float, p1x: float, p1y: float,
                                             q0x: float, q0y: float, q1x: float, q1y: float,
                                             rho: float) -> None:
    """``segment_closer`` answers ``segment_segment_distance < rho``, also at a clearance
    equal to the distance, where '<' decides; touching counts (below any clearance)."""
    args = (p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y)
    dist = float(segment_segment_distance(np.array([p0x, p0y]), np.array([p1x, p1y]),
                                          np.array([q0x, q0y]), np.array([q1x, q1y])))
    for r in (rho, dist * (1.0 + 1e-9), dist):
        if r > 0.0:
            assert curve_kernels.segment_closer(*args, r) == (dist < r)
    if curve_kernels.crosses(*args):
        assert dist == 0.0
    # A segment sharing an end point touches.
    assert curve_kernels.segment_closer(p0x, p0y, p1x, p1y, p1x, p1y, q1x, q1y, 1e-15)


def test_crosses_is_strict() -> None:
    assert curve_kernels.crosses(0.0, 0.0, 2.0, 2.0, 0.0, 2.0, 2.0, 0.0)
    # Touching at an end point is not a proper crossing, but it is closer than any clearance.
    assert not curve_kernels.crosses(0.0, 0.0, 2.0, 2.0, 1.0, 1.0, 2.0, 0.0)
    assert curve_kernels.segment_closer(0.0, 0.0, 2.0, 2.0, 1.0, 1.0, 2.0, 0.0, 1e-15)
    assert not curve_kernels.segment_closer(0.0, 0.0, 2.0, 2.0, 3.0, 0.0, 4.0, 0.0, 1.0)


@settings(max_examples=examples(100))
@given(st.floats(0.0, ALPHA_MAX))
def test_spiral_dh_is_d_and_h_of_the_spiral_module(a: float) -> None:
    # A 16-node rule against the spiral module's 48 nodes: equal to rounding.
    d, h = curve_kernels.spiral_dh(a)
    assert abs(d - D(a)) <= 4e-15
    assert abs(h - H(a)) <= 4e-15


@settings(max_examples=examples(200))
@given(coord, coord, st.floats(-7.0, 7.0), st.floats(0.05, 3.0),
       st.floats(1e-3, ALPHA_MAX), st.sampled_from([1.0, -1.0]))
def test_spiral_region_is_br2(x: float, y: float, theta: float, d: float, a: float,
                              sign: float) -> None:
    sp = CubicSpiral(d, sign * a)
    ref = br2(sp, Pose(x, y, theta))
    v, has_arc, cx, cy, radius, start, sweep = curve_kernels.spiral_region(x, y, theta, d, sign * a)
    assert v.shape == ref.vertices.shape
    np.testing.assert_allclose(v, ref.vertices, rtol=1e-12, atol=1e-12)
    assert has_arc == (ref.arc is not None)
    if ref.arc is not None:
        got = np.array([cx, cy, radius, start, sweep])
        want = np.array([ref.arc.cx, ref.arc.cy, ref.arc.radius, ref.arc.start, ref.arc.sweep])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
