"""Properties of Kanayama's cubic spirals (thesis chapter IV)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.curves import (
    ALPHA_MAX,
    F1,
    F2,
    F3,
    F4,
    CubicSpiral,
    D,
    H,
    beta,
    beta_of_radius,
    chain_starts,
    d_min,
    r_min_circle,
    r_min_turn,
    split_parallel,
    subspiral_sequence,
    subspiral_sequence_equal,
)
from planner.geometry import Pose, wrap_angle
from tests.budget import examples

DEG = math.pi / 180.0

sizes = st.floats(0.05, 20.0)
deflections = st.floats(-ALPHA_MAX, ALPHA_MAX).filter(lambda a: abs(a) > 1e-6)
poses = st.builds(
    Pose, st.floats(-50.0, 50.0), st.floats(-50.0, 50.0), st.floats(-math.pi, math.pi)
)
kappa_maxes = st.floats(0.2, 20.0)
kappa_dot_maxes = st.floats(0.2, 50.0)


def simpson(values: np.ndarray, h: float) -> float:
    """Composite Simpson rule on an odd number of equally spaced samples."""
    return float(
        h / 3.0 * (values[0] + values[-1] + 4 * values[1:-1:2].sum() + 2 * values[2:-1:2].sum())
    )


def chord_frame(sp: CubicSpiral, pts: np.ndarray) -> np.ndarray:
    """Local points in the chord frame: x along the chord from its middle, y to its left."""
    u = np.array([math.cos(sp.alpha / 2), math.sin(sp.alpha / 2)])
    n = np.array([-u[1], u[0]])
    q = pts[:, :2] - 0.5 * sp.d * u
    return np.stack([q @ u, q @ n], axis=-1)


# D, H and the F functions ---------------------------------------------------------------


@pytest.mark.parametrize("deg", [0.0, 1.0, 30.0, 90.0, 179.0, 250.0, 280.0, 281.0, 300.0, 360.0])
def test_D_and_H_agree_with_simpson(deg: float) -> None:
    a = deg * DEG
    n = 20001
    t = np.linspace(0.0, 0.5, n)
    phase = a * (1.5 - 2.0 * t * t) * t
    h = 0.5 / (n - 1)
    assert abs(D(a) - 2.0 * simpson(np.cos(phase), h)) < 1e-12
    assert abs(H(a) - simpson(np.sin(phase), h)) < 1e-12


def test_D_H_vectorised_match_scalar() -> None:
    a = np.linspace(0.0, ALPHA_MAX, 37)
    assert np.allclose(D(a), [D(float(x)) for x in a], rtol=0, atol=1e-15)
    assert np.allclose(H(a), [H(float(x)) for x in a], rtol=0, atol=1e-15)
    assert isinstance(D(0.5), float)
    assert np.shape(D(a.reshape(1, -1, 1))) == (1, 37, 1)


def test_D_decreasing_with_zero_between_280_and_282_deg() -> None:
    a = np.linspace(1e-6, 281.0 * DEG, 5000)
    assert np.all(np.diff(D(a)) < 0.0)
    lo, hi = 270.0 * DEG, 290.0 * DEG
    assert D(lo) > 0.0 > D(hi)
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if D(mid) > 0.0 else (lo, mid)
    assert 280.0 * DEG < lo < 282.0 * DEG
    assert D(ALPHA_MAX) > 0.0


def test_F2_at_most_one_with_supremum_at_zero() -> None:
    a = np.linspace(1e-4, ALPHA_MAX, 5000)
    f2 = F2(a)
    assert np.all(f2 <= 1.0)
    assert np.all(np.diff(f2) < 0.0)
    assert F2(1e-7) == pytest.approx(1.0, abs=1e-12)
    assert F2(0.0) == 1.0


def test_F3_decreasing_on_0_to_280_and_F1_grows_without_bound() -> None:
    a = np.linspace(1e-4, ALPHA_MAX, 5000)
    assert np.all(np.diff(F3(a)) < 0.0)
    assert F3(1e-6) > 1e3
    f1 = np.asarray(F1(a))
    assert np.all(np.diff(f1[a > 0.5]) > 0.0)  # F1 -> inf towards 281 deg
    assert F1(ALPHA_MAX) > 100.0


def test_F4_non_decreasing_up_to_about_109_deg() -> None:
    a = np.linspace(0.0, 109.0 * DEG, 4000)
    assert np.all(np.diff(F4(a)) >= 0.0)
    # ... and not much further: it decreases from 111 deg on.
    b = np.linspace(111.0 * DEG, ALPHA_MAX, 2000)
    assert np.all(np.diff(F4(b)) < 0.0)


# Single spirals --------------------------------------------------------------------------


@settings(max_examples=examples(60))
@given(sizes, deflections)
def test_end_point_matches_closed_form(d: float, alpha: float) -> None:
    sp = CubicSpiral(d, alpha)
    end = sp.local_poses([sp.length])[0]
    exp = sp.end_local()
    assert math.hypot(end[0] - exp.x, end[1] - exp.y) < 1e-9 * d
    assert end[2] == pytest.approx(alpha, abs=1e-12)
    # Chord along alpha/2, of length d.
    assert math.hypot(end[0], end[1]) == pytest.approx(d, rel=1e-9)
    assert math.atan2(end[1], end[0]) == pytest.approx(wrap_angle(alpha / 2), abs=1e-9)


@settings(max_examples=examples(40))
@given(sizes, sizes, deflections)
def test_similarity_l_d_h(d1: float, d2: float, alpha: float) -> None:
    s1, s2 = CubicSpiral(d1, alpha), CubicSpiral(d2, alpha)
    # Heights measured from the integrated middle point, not from H.
    h1 = abs(chord_frame(s1, s1.local_poses([s1.length / 2]))[0, 1])
    h2 = abs(chord_frame(s2, s2.local_poses([s2.length / 2]))[0, 1])
    assert s1.length / s2.length == pytest.approx(d1 / d2, rel=1e-12)
    assert h1 / h2 == pytest.approx(d1 / d2, rel=1e-8)
    assert h1 == pytest.approx(s1.height, rel=1e-9, abs=1e-12)
    assert s1.length == pytest.approx(d1 / D(abs(alpha)), rel=1e-12)
    assert s1.height == pytest.approx(s1.length * H(abs(alpha)), rel=1e-12)


@settings(max_examples=examples(40))
@given(sizes, deflections)
def test_integral_of_kappa_is_alpha_and_theta_integrates_kappa(d: float, alpha: float) -> None:
    sp = CubicSpiral(d, alpha)
    n = 2001
    s = np.linspace(0.0, sp.length, n)
    k = sp.kappa(s)
    h = sp.length / (n - 1)
    assert simpson(k, h) == pytest.approx(alpha, rel=1e-10, abs=1e-12)
    # theta at every sample equals the running trapezoid integral of kappa.
    running = np.concatenate([[0.0], np.cumsum(0.5 * h * (k[1:] + k[:-1]))])
    assert np.allclose(sp.theta(s), running, atol=1e-5 * abs(alpha))
    assert k[0] == 0.0 and k[-1] == pytest.approx(0.0, abs=1e-12 * abs(sp.kappa_peak))


@settings(max_examples=examples(40))
@given(sizes, deflections)
def test_halves_mirror_about_chord_bisector(d: float, alpha: float) -> None:
    sp = CubicSpiral(d, alpha)
    s = np.linspace(0.0, sp.length / 2, 200)
    a = chord_frame(sp, sp.local_poses(s))
    b = chord_frame(sp, sp.local_poses(sp.length - s))
    # Mirror about the bisector: x -> -x, y unchanged.
    scale = max(d, sp.length)
    assert np.allclose(a[:, 0], -b[:, 0], atol=1e-10 * scale)
    assert np.allclose(a[:, 1], b[:, 1], atol=1e-10 * scale)
    # The spiral bulges to the outside of the turn: right of the chord for a left turn.
    assert np.all(a[1:, 1] * math.copysign(1.0, alpha) < 0.0)


@settings(max_examples=examples(40))
@given(sizes, deflections)
def test_kappa_and_kappa_dot_peaks_from_samples(d: float, alpha: float) -> None:
    sp = CubicSpiral(d, alpha)
    n = 4001
    s = np.linspace(0.0, sp.length, n)
    h = sp.length / (n - 1)
    pts = sp.local_poses(s)
    # Curvature from the integrated positions (finite differences), independent of 4.1.
    x, y = pts[:, 0], pts[:, 1]
    dx, dy = np.gradient(x, h), np.gradient(y, h)
    ddx, ddy = np.gradient(dx, h), np.gradient(dy, h)
    kappa_fd = (dx * ddy - dy * ddx) / (dx * dx + dy * dy) ** 1.5
    inner = slice(5, -5)
    peak = kappa_fd[inner][np.argmax(np.abs(kappa_fd[inner]))]
    assert peak == pytest.approx(1.5 * alpha / sp.length, rel=1e-4)
    assert sp.kappa_peak == pytest.approx(1.5 * alpha * D(abs(alpha)) / d, rel=1e-12)
    k = sp.kappa(s)
    kdot_fd = np.abs(np.diff(k)) / h
    assert kdot_fd.max() == pytest.approx(sp.kappa_dot_peak, rel=1e-3)
    assert np.max(np.abs(sp.kappa_dot(s))) == pytest.approx(sp.kappa_dot_peak, rel=1e-12)
    assert sp.kappa_dot_peak == pytest.approx(6 * abs(alpha) * D(abs(alpha)) ** 2 / d**2, rel=1e-12)


@settings(max_examples=examples(40))
@given(sizes, deflections)
def test_radius_matches_inscribing_circle(d: float, alpha: float) -> None:
    sp = CubicSpiral(d, alpha)
    r = sp.radius
    # Circle tangent to the start heading at the origin, on the turning side.
    centre = np.array([0.0, math.copysign(r, alpha)])
    end = sp.end_local()
    assert math.hypot(end.x - centre[0], end.y - centre[1]) == pytest.approx(r, rel=1e-9)
    back = CubicSpiral.from_radius(r, alpha)
    assert back.d == pytest.approx(d, rel=1e-12)
    assert back.alpha == alpha


def test_straight_line_is_supported() -> None:
    sp = CubicSpiral(2.5, 0.0)
    assert sp.length == 2.5
    assert sp.radius == math.inf
    assert sp.height == 0.0
    pts = sp.poses(Pose(1.0, 2.0, math.pi / 2), [0.0, 1.0, 2.5])
    assert np.allclose(
        pts, [[1.0, 2.0, math.pi / 2], [1.0, 3.0, math.pi / 2], [1.0, 4.5, math.pi / 2]]
    )
    assert np.all(sp.kappa([0.0, 1.0]) == 0.0)
    assert sp.meets(1e-9, 1e-9)


def test_bad_spirals_are_rejected() -> None:
    with pytest.raises(ValueError):
        CubicSpiral(0.0, 1.0)
    with pytest.raises(ValueError):
        CubicSpiral(1.0, math.radians(281.0))
    with pytest.raises(ValueError):
        CubicSpiral.from_radius(1.0, 0.0)
    sp = CubicSpiral(1.0, 1.0)
    with pytest.raises(ValueError):
        sp.kappa([sp.length * 1.01])


@settings(max_examples=examples(60))
@given(sizes, deflections, poses)
def test_from_poses_round_trip(d: float, alpha: float, start: Pose) -> None:
    sp = CubicSpiral(d, alpha)
    end = sp.end(start)
    wrapped_end = Pose(end.x, end.y, wrap_angle(end.theta))
    back = CubicSpiral.from_poses(start, wrapped_end)
    assert back.d == pytest.approx(d, rel=1e-9)
    assert back.alpha == pytest.approx(alpha, abs=1e-9)
    # The world poses agree with the placed local integration.
    placed = sp.poses(start, [sp.length])[0]
    assert math.hypot(placed[0] - end.x, placed[1] - end.y) < 1e-9 * max(1.0, d)


@settings(max_examples=examples(30))
@given(sizes, deflections, poses, st.floats(0.01, 1.0))
def test_from_poses_rejects_non_symmetric(d: float, alpha: float, start: Pose, skew: float) -> None:
    end = CubicSpiral(d, alpha).end(start)
    with pytest.raises(ValueError, match="not a symmetric pair"):
        CubicSpiral.from_poses(start, Pose(end.x, end.y, end.theta + skew))


# Limits ----------------------------------------------------------------------------------


@settings(max_examples=examples(60))
@given(deflections, kappa_maxes, kappa_dot_maxes)
def test_d_min_spirals_meet_the_limits_with_equality(
    alpha: float, kmax: float, kdot: float
) -> None:
    dm = d_min(alpha, kmax, kdot)
    sp = CubicSpiral(dm, alpha)
    assert sp.meets(kmax, kdot)
    k_ratio = abs(sp.kappa_peak) / kmax
    kd_ratio = sp.kappa_dot_peak / kdot
    assert max(k_ratio, kd_ratio) == pytest.approx(1.0, rel=1e-12)
    assert min(k_ratio, kd_ratio) <= 1.0 + 1e-12
    assert not CubicSpiral(dm * (1.0 - 1e-6), alpha).meets(kmax, kdot)
    r = r_min_turn(alpha, kmax, kdot)
    assert r == pytest.approx(dm / (2.0 * math.sin(abs(alpha) / 2)), rel=1e-15)
    assert CubicSpiral.from_radius(r, alpha).meets(kmax, kdot)


def test_r_min_turn_of_a_line_is_infinite() -> None:
    assert r_min_turn(0.0, 1.0, 1.0) == math.inf
    assert d_min(0.0, 1.0, 1.0) == 0.0


@settings(max_examples=examples(40))
@given(st.floats(0.5, 10.0), st.floats(0.01, 100.0))
def test_beta_makes_the_r_min_circle_partially_admissible(kmax: float, kdot: float) -> None:
    target = math.sqrt(1.5 * kdot) / kmax
    if target < F3(ALPHA_MAX):
        with pytest.raises(ValueError, match="no beta"):
            beta(kmax, kdot)
        return
    b = beta(kmax, kdot)
    assert 0.0 < b <= ALPHA_MAX
    r = r_min_circle(kmax)
    assert r == 1.5 / kmax
    assert r == pytest.approx(math.sqrt(3.0 / (2.0 * kdot)) * F3(b), rel=1e-9)
    above = np.linspace(b, ALPHA_MAX, 25)
    below = np.linspace(b * 1e-3, b * (1 - 1e-6), 25)
    for a in above:
        sp = CubicSpiral.from_radius(r, float(a))
        assert sp.kappa_dot_peak <= kdot * (1 + 1e-9)
        assert abs(sp.kappa_peak) <= kmax * (1 + 1e-12)  # fully kappa_max-admissible
    for a in below:
        assert CubicSpiral.from_radius(r, float(a)).kappa_dot_peak > kdot


def test_beta_error_names_the_numbers() -> None:
    with pytest.raises(ValueError, match=r"kappa_max = 100\.0.*kappa_dot_max = 1\.0"):
        beta(100.0, 1.0)


# Sub-spiral sequences --------------------------------------------------------------------


@settings(max_examples=examples(40))
@given(
    st.floats(0.1, 20.0),
    st.lists(st.floats(0.05, 1.6), min_size=1, max_size=6),
    st.sampled_from([1.0, -1.0]),
    poses,
    st.floats(1.0, 5.0),
)
def test_subspiral_sequence_is_c2_on_one_circle(
    kmax: float, parts: list[float], sign: float, start: Pose, slack: float
) -> None:
    r = r_min_circle(kmax) * slack
    defl = [sign * p for p in parts]
    seq = subspiral_sequence(r, defl)
    centre = np.array(
        [start.x - sign * r * math.sin(start.theta), start.y + sign * r * math.cos(start.theta)]
    )
    starts = chain_starts(seq, start)
    prev_end: np.ndarray | None = None
    for sp, p in zip(seq, starts, strict=True):
        assert sp.meets(kmax, 1e12)
        k = sp.kappa([0.0, sp.length])
        assert np.allclose(k, 0.0, atol=1e-12 * abs(sp.kappa_peak))  # C2 joints
        pts = sp.poses(p, [0.0, sp.length])
        if prev_end is not None:
            assert np.allclose(pts[0], prev_end, atol=1e-9 * r)
        prev_end = pts[1]
        # Both ends tangent to the circle.
        for q in pts:
            assert math.hypot(q[0] - centre[0], q[1] - centre[1]) == pytest.approx(r, rel=1e-9)
    total = sum(defl)
    assert prev_end is not None
    assert prev_end[2] == pytest.approx(start.theta + total, abs=1e-9)
    exp = (
        centre
        + r * np.array([math.sin(start.theta + total), -math.cos(start.theta + total)]) * sign
    )
    assert np.allclose(prev_end[:2], exp, atol=1e-9 * r)


def test_subspiral_sequence_equal_splits_the_deflection() -> None:
    seq = subspiral_sequence_equal(2.0, -2 * math.pi, 4)
    assert len(seq) == 4
    assert all(sp.alpha == pytest.approx(-math.pi / 2) for sp in seq)
    assert all(sp.radius == pytest.approx(2.0) for sp in seq)
    with pytest.raises(ValueError):
        subspiral_sequence(1.0, [0.5, -0.5])


def test_subspiral_below_r_min_breaks_kappa_max() -> None:
    # The bound is tight: just inside r_min a small sub-spiral exceeds kappa_max.
    kmax = 2.0
    sp = CubicSpiral.from_radius(r_min_circle(kmax) * 0.99, 1e-3)
    assert not sp.meets(kmax, 1e12)


# Split configuration ---------------------------------------------------------------------


@settings(max_examples=examples(50))
@given(poses, st.floats(0.05, 20.0), st.floats(-20.0, 20.0))
def test_split_parallel_joins_the_poses_c2(p1: Pose, dx: float, dy: float) -> None:
    p2 = p1.compose(Pose(dx, dy, 0.0))
    pair = split_parallel(p1, p2)
    a = pair.first.poses(p1, [0.0, pair.first.length])
    b = pair.second.poses(pair.split, [0.0, pair.second.length])
    scale = max(1.0, math.hypot(dx, dy))
    assert np.allclose(a[0], p1.as_array(), atol=1e-12 * scale)
    assert np.allclose(a[1], b[0], atol=1e-9 * scale)  # joint: position and heading
    assert np.allclose(b[1][:2], [p2.x, p2.y], atol=1e-9 * scale)
    assert b[1][2] == pytest.approx(p1.theta, abs=1e-12)
    for sp in (pair.first, pair.second):
        assert np.allclose(
            sp.kappa([0.0, sp.length]), 0.0, atol=1e-12 * max(1.0, abs(sp.kappa_peak))
        )
    assert pair.first.alpha == pytest.approx(-pair.second.alpha)


def test_split_parallel_rejects_non_parallel() -> None:
    with pytest.raises(NotImplementedError, match="non-parallel"):
        split_parallel(Pose(0, 0, 0), Pose(1, 1, 0.3))
    with pytest.raises(ValueError):
        split_parallel(Pose(0, 0, 0), Pose(-1, 0, 0))  # needs a 360 deg deflection


@settings(max_examples=examples(40))
@given(st.floats(0.5, 10.0), st.floats(1.0, 20.0))
def test_beta_is_beta_of_the_r_min_circle(kappa_max: float, kappa_dot_max: float) -> None:
    try:
        b = beta(kappa_max, kappa_dot_max)
    except ValueError:
        with pytest.raises(ValueError):
            beta_of_radius(r_min_circle(kappa_max), kappa_dot_max)
        return
    assert beta_of_radius(r_min_circle(kappa_max), kappa_dot_max) == pytest.approx(b, abs=1e-9)
    # A larger circle is admissible from a smaller deflection on.
    assert beta_of_radius(2.0 * r_min_circle(kappa_max), kappa_dot_max) < b
