"""Exact distances of planner.geometry against dense sampling, and pose algebra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.geometry import (
    Arc,
    Pose,
    PoseFormatError,
    arc_segment_distance,
    point_arc_distance,
    point_segment_distance,
    segment_segment_distance,
    segments_intersect,
    wrap_angle,
    wrap_angles,
)
from tests.budget import examples

coord = st.floats(-5.0, 5.0, allow_nan=False)
point = st.tuples(coord, coord).map(np.array)
angle = st.floats(-10.0, 10.0, allow_nan=False)


def _sample_segment(a: np.ndarray, b: np.ndarray, n: int = 4001) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a + t * (b - a)


@given(angle)
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)
    assert math.isclose(float(wrap_angles(a)), w, abs_tol=1e-12) or math.isclose(
        abs(w), math.pi, abs_tol=1e-12
    )


@given(point, point, point)
@settings(max_examples=examples(200))
def test_point_segment_distance_matches_sampling(
    p: np.ndarray, a: np.ndarray, b: np.ndarray
) -> None:
    exact = float(point_segment_distance(p, a, b))
    sampled = float(np.min(np.linalg.norm(_sample_segment(a, b) - p, axis=1)))
    step = float(np.linalg.norm(b - a)) / 4000
    assert exact <= sampled + 1e-12
    assert sampled <= exact + step


@given(point, point, point, point)
@settings(max_examples=examples(200))
def test_segment_segment_distance_matches_sampling(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
) -> None:
    exact = float(segment_segment_distance(a, b, c, d))
    pts = _sample_segment(a, b, 801)
    sampled = float(np.min(point_segment_distance(pts, c, d)))
    assert exact <= sampled + 1e-12
    assert sampled <= exact + float(np.linalg.norm(b - a)) / 800 + 1e-12
    if bool(segments_intersect(a, b, c, d)):
        assert exact == 0.0


@given(
    point,
    st.floats(0.05, 3.0),
    angle,
    st.floats(-7.0, 7.0).filter(lambda x: abs(x) > 1e-3),
    point,
    point,
)
@settings(max_examples=examples(300))
def test_arc_segment_distance_matches_sampling(
    c: np.ndarray, r: float, start: float, sweep: float, a: np.ndarray, b: np.ndarray
) -> None:
    arc = Arc(float(c[0]), float(c[1]), r, start, sweep)
    exact = float(arc_segment_distance(arc, a, b))
    phis = start + np.linspace(0.0, sweep, 4001)
    arc_pts = arc.point_at(phis)
    sampled = min(
        float(np.min(point_segment_distance(arc_pts, a, b))),
        float(np.min(point_arc_distance(_sample_segment(a, b), arc))),
    )
    assert exact <= sampled + 1e-9
    assert sampled <= exact + r * abs(sweep) / 4000 + float(np.linalg.norm(b - a)) / 4000 + 1e-9


def test_segments_crossing_and_touching() -> None:
    assert bool(segments_intersect([0, 0], [2, 2], [0, 2], [2, 0]))
    assert bool(segments_intersect([0, 0], [1, 0], [1, 0], [1, 1]))
    assert not bool(segments_intersect([0, 0], [1, 0], [0, 1], [1, 1]))
    assert float(segment_segment_distance([0, 0], [1, 0], [0, 1], [1, 1])) == 1.0


@given(coord, coord, angle, coord, coord, angle)
def test_pose_compose_relative_inverse(
    x: float, y: float, t: float, u: float, v: float, w: float
) -> None:
    base = Pose(x, y, t)
    other = Pose(u, v, w)
    back = base.compose(base.relative(other))
    assert math.isclose(back.x, other.x, abs_tol=1e-9)
    assert math.isclose(back.y, other.y, abs_tol=1e-9)
    assert math.isclose(wrap_angle(back.theta - other.theta), 0.0, abs_tol=1e-9)


def test_flipped_turns_heading_by_pi() -> None:
    p = Pose(1.0, 2.0, 0.25).flipped()
    assert (p.x, p.y) == (1.0, 2.0)
    assert math.isclose(p.theta, 0.25 + math.pi - 2 * math.pi * (0.25 + math.pi > math.pi))


segment_sets = st.integers(1, 6).flatmap(
    lambda n: st.tuples(*[st.tuples(coord, coord, coord, coord)] * n)
).map(lambda rows: np.array(rows, dtype=float).reshape(-1, 4))




@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-10.0, 10.0))
def test_pose_json_round_trip(x: float, y: float, theta: float) -> None:
    p = Pose(x, y, theta)
    assert Pose.from_json(p.to_json()) == p
    assert all(type(v) is float for v in p.to_json())


@pytest.mark.parametrize(("doc", "index"), [
    ([1.0, 2.0], None), ("1,2,3", None), ({"x": 1}, None), ([1.0, 2.0, 3.0, 4.0], None),
    ([1.0, float("nan"), 0.0], 1), ([1.0, 2.0, True], 2), (["1", 2.0, 0.0], 0),
    ([1.0, 2.0, float("inf")], 2),
])
def test_pose_from_json_names_the_bad_element(doc: object, index: int | None) -> None:
    with pytest.raises(PoseFormatError) as err:
        Pose.from_json(doc)
    assert err.value.index == index
    assert isinstance(err.value, ValueError)
