"""Trajectory generator: speed bounds (8.4, 8.5, wheels), accelerations, stops, poses, time."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import LimitsSection, RobotConfig, RobotSection
from planner.curves import ArcSpec, CubicSpiral, LineSpec, Path, PieceSpec, SegmentSpec, SpiralSpec
from planner.geometry import Pose, wrap_angles
from tests.budget import examples
from yamabico.core import DEFAULT_V_CRUISE, RefPoint, SpeedProfileLimits, Trajectory

# ----------------------------------------------------------------------- strategies


@st.composite
def segment_specs(draw: st.DrawFn) -> SegmentSpec:
    kind = draw(st.sampled_from(["line", "arc", "spiral"]))
    if kind == "line":
        return LineSpec(draw(st.floats(0.02, 2.0)))
    if kind == "arc":
        k = draw(st.floats(0.2, 4.0)) * draw(st.sampled_from([-1.0, 1.0]))
        return ArcSpec(draw(st.floats(0.02, 1.5)), k)
    alpha = draw(st.floats(-2.6, 2.6))
    return SpiralSpec(CubicSpiral.from_size(draw(st.floats(0.1, 2.0)), alpha))


@st.composite
def paths(draw: st.DrawFn, max_pieces: int = 3) -> Path:
    start = Pose(draw(st.floats(-5, 5)), draw(st.floats(-5, 5)), draw(st.floats(-math.pi, math.pi)))
    n = draw(st.integers(1, max_pieces))
    pieces = [
        PieceSpec(
            draw(st.sampled_from([1, -1])),
            tuple(draw(st.lists(segment_specs(), min_size=1, max_size=3))),
        )
        for _ in range(n)
    ]
    return Path.from_segments(start, *pieces)


@st.composite
def profile_limits(draw: st.DrawFn) -> SpeedProfileLimits:
    with_friction = draw(st.booleans())
    return SpeedProfileLimits(
        v_cruise=draw(st.floats(0.15, 1.2)),
        v_reverse=draw(st.floats(0.1, 0.6)),
        half_tread=draw(st.floats(0.08, 0.3)),
        a_wheel_max=draw(st.floats(0.2, 2.0)),
        v_wheel_max=draw(st.floats(0.3, 2.0)),
        f_max=draw(st.floats(2.0, 60.0)) if with_friction else None,
        mass=draw(st.floats(5.0, 40.0)) if with_friction else None,
        headroom=draw(st.sampled_from([1.0, 0.9, 0.7])),
    )


FAST = settings(max_examples=examples(30))

# ------------------------------------------------------------------------ helpers


@dataclass(frozen=True)
class Queries:
    """Points inside the grid intervals, with the profile's speed there and the path's
    curvature there from the segment that owns the point (both segments at a joint)."""

    u2: np.ndarray
    accel: np.ndarray
    kappa: np.ndarray
    kappa_dot: np.ndarray
    direction: np.ndarray


def interval_queries(traj: Trajectory, *, owner_only: bool = False) -> Queries:
    """Five points per interval. With ``owner_only`` a point is valued by the segment that
    holds its interval only (its joint end not by the next segment too)."""
    fractions = (0.0, 0.25, 0.5, 0.75, 1.0)
    g = traj.grid
    ds = np.diff(g.s)
    idx = np.nonzero(ds > 0)[0]
    f = np.asarray(fractions)
    i = np.repeat(idx, f.size)
    ff = np.tile(f, idx.size)
    s_q = g.s[i] + ff * ds[i]
    u2 = g.speed[i] ** 2 + ff * (g.speed[i + 1] ** 2 - g.speed[i] ** 2)
    acc = (g.speed[i + 1] ** 2 - g.speed[i] ** 2) / (2 * ds[i])
    piece_q = g.piece[i]
    out_u2, out_a, out_k, out_kd, out_d = [], [], [], [], []
    for loc in traj.path.locations():
        seg = loc.item
        lo, hi = loc.s_start, loc.s_start + seg.length
        tol = 1e-9
        mask = (piece_q == loc.piece) & (s_q >= lo - tol) & (s_q <= hi + tol)
        if owner_only:
            mid = g.s[i] + 0.5 * ds[i]
            mask &= (mid > lo) & (mid < hi)
        if not mask.any():
            continue
        s_local = np.clip(s_q[mask] - lo, 0.0, seg.length)
        out_u2.append(u2[mask])
        out_a.append(acc[mask])
        out_k.append(seg.kappa(s_local))
        out_kd.append(seg.kappa_dot(s_local))
        out_d.append(np.full(int(mask.sum()), loc.direction))
    return Queries(*(np.concatenate(x) for x in (out_u2, out_a, out_k, out_kd, out_d)))


def piece_boundary_times(traj: Trajectory) -> list[float]:
    g = traj.grid
    change = np.nonzero(np.diff(g.piece) != 0)[0]
    return [float(g.t[k]) for k in change]


# -------------------------------------------------------------------------- tests


@FAST
@given(paths(), profile_limits())
def test_speed_bounds_hold_on_the_whole_path(path: Path, lim: SpeedProfileLimits) -> None:
    traj = Trajectory.from_path(path, lim)
    q = interval_queries(traj)
    u = np.sqrt(np.maximum(q.u2, 0.0))
    w = lim.half_tread
    slack = 1 + 1e-9
    nominal = np.where(q.direction > 0, lim.v_cruise, lim.v_reverse)
    assert np.all(u <= nominal * slack + 1e-12)
    # 8.5 with the profile's share of a_wheel_max
    assert np.all(w * np.abs(q.kappa_dot) * q.u2 <= lim.headroom * lim.a_wheel_max * slack + 1e-12)
    # outer wheel speed (8.1, 8.2)
    assert np.all((1 + w * np.abs(q.kappa)) * u <= lim.headroom * lim.v_wheel_max * slack + 1e-12)
    if lim.f_max is not None and lim.mass is not None:
        # 8.4
        assert np.all(lim.mass * np.abs(q.kappa) * q.u2 <= lim.f_max * slack + 1e-12)


@FAST
@given(paths(), profile_limits())
def test_wheel_accelerations_within_the_limit(path: Path, lim: SpeedProfileLimits) -> None:
    traj = Trajectory.from_path(path, lim)
    q = interval_queries(traj, owner_only=True)
    assert q.u2.size == 5 * int(np.count_nonzero(np.diff(traj.grid.s) > 0))
    w = lim.half_tread
    # d/dt (1 +- W kappa) v = (1 +- W kappa) a +- W kappa' u v, for both signs
    for sign in (1.0, -1.0):
        wheel_acc = (1 + sign * w * q.kappa) * q.accel + sign * w * q.kappa_dot * q.u2
        assert np.all(np.abs(wheel_acc) <= lim.headroom * lim.a_wheel_max * (1 + 1e-9) + 1e-12)


@FAST
@given(paths(), profile_limits(), st.sampled_from([0.01, 0.02, 0.05]))
def test_sampled_wheel_speeds_change_within_the_limit(
    path: Path, lim: SpeedProfileLimits, dt: float
) -> None:
    traj = Trajectory.from_path(path, lim)
    refs = traj.samples(dt)
    t = np.array([r.t for r in refs])
    v = np.array([r.v for r in refs])
    omega = np.array([r.omega for r in refs])
    w = lim.half_tread
    for wheel in (v - w * omega, v + w * omega):
        assert np.all(np.abs(wheel) <= lim.headroom * lim.v_wheel_max * (1 + 1e-9))
        rate = np.abs(np.diff(wheel)) / np.diff(t)
        assert np.all(rate <= lim.headroom * lim.a_wheel_max * (1 + 1e-6) + 1e-9)


@FAST
@given(paths(), profile_limits())
def test_stops_at_piece_boundaries_and_curvature_jumps(path: Path, lim: SpeedProfileLimits) -> None:
    traj = Trajectory.from_path(path, lim)
    assert traj.at(0.0).v == 0.0
    assert traj.end.v == 0.0
    times = piece_boundary_times(traj)
    assert len(times) == len(path.pieces) - 1
    for t in times:
        ref = traj.at(t)
        assert ref.v == 0.0 and ref.omega == 0.0
    # Every stop is marked a cusp exactly where the direction changes.
    assert [x.t for x in traj.stops] == pytest.approx(times)
    assert [x.cusp for x in traj.stops] == [
        a.direction != b.direction for a, b in itertools.pairwise(path.pieces)]
    assert traj.non_cusp_stops == sum(not x.cusp for x in traj.stops)
    # Starts of the pieces in s are where the grid repeats s.
    for k, s0 in enumerate(path.piece_starts()[1:], start=1):
        nodes = np.nonzero(np.isclose(traj.grid.s, s0, atol=1e-12) & (traj.grid.piece >= k - 1))
        assert np.all(traj.grid.speed[nodes] == 0.0)
    for loc in path.locations():
        if loc.segment == 0:
            continue
        prev = path.pieces[loc.piece].segments[loc.segment - 1]
        jump = abs(float(prev.kappa(prev.length)[0]) - float(loc.item.kappa(0.0)[0]))
        if jump > 1e-6:
            k = int(np.argmin(np.abs(traj.grid.s - loc.s_start)))
            assert traj.grid.speed[k] == 0.0


@FAST
@given(paths(), profile_limits(), st.sampled_from([0.02, 0.037]))
def test_reference_pose_is_the_path_pose(path: Path, lim: SpeedProfileLimits, dt: float) -> None:
    traj = Trajectory.from_path(path, lim)
    refs = traj.samples(dt)
    # path.pose_at is slow on spirals: check at most ~120 points, including the end.
    for ref in [*refs[:: max(1, len(refs) // 120)], refs[-1]]:
        pose = path.pose_at(min(ref.s, path.length))
        assert ref.x == pytest.approx(pose.x, abs=1e-9)
        assert ref.y == pytest.approx(pose.y, abs=1e-9)
        assert abs(float(wrap_angles(ref.theta - pose.theta))) <= 1e-9
        loc = path.segment_at(min(ref.s, path.length))
        assert ref.direction == path.pieces[ref.piece].direction
        # At a joint the owning segment of the interval may be the earlier one.
        if loc.piece == ref.piece:
            k_path = float(loc.item.kappa(loc.s_local)[0])
            if abs(loc.s_local) > 1e-9 and abs(loc.s_local - loc.item.length) > 1e-9:
                assert ref.kappa == pytest.approx(k_path, abs=1e-8)
        assert ref.omega == pytest.approx(ref.v * ref.kappa, abs=1e-12)
        assert ref.v * ref.direction >= 0.0


@FAST
@given(paths(), profile_limits())
def test_time_and_distance_are_consistent(path: Path, lim: SpeedProfileLimits) -> None:
    traj = Trajectory.from_path(path, lim)
    assert traj.duration == pytest.approx(float(traj.grid.t[-1]))
    assert traj.end.s == pytest.approx(path.length, abs=1e-9)
    assert np.all(np.diff(traj.grid.t) >= 0.0)
    steps = np.diff(traj.grid.s)
    assert np.count_nonzero(steps == 0.0) == len(path.pieces) - 1  # the piece boundaries
    assert np.all(steps <= lim.ds)
    dt = 0.02
    refs = traj.samples(dt)
    s = np.array([r.s for r in refs])
    u = np.abs(np.array([r.v for r in refs]))
    h = np.diff(np.array([r.t for r in refs]))
    assert np.all(np.diff(s) >= -1e-12)
    # s is the integral of the speed; the trapezoid rule errs by at most L h^2 / 4 for a
    # speed that is L-Lipschitz in time (L <= a_wheel_max).
    trapezoid = 0.5 * (u[1:] + u[:-1]) * h
    assert np.all(np.abs(np.diff(s) - trapezoid) <= lim.a_wheel_max * h**2 / 4 + 1e-9)
    # No faster than the fastest nominal speed.
    assert traj.duration >= path.length / max(lim.v_cruise, lim.v_reverse) * (1 - 1e-9)


@FAST
@given(paths(), profile_limits())
def test_at_is_exact_at_the_grid_and_continuous(path: Path, lim: SpeedProfileLimits) -> None:
    traj = Trajectory.from_path(path, lim)
    g = traj.grid
    for k in range(0, len(g), max(1, len(g) // 50)):
        ref = traj.at(float(g.t[k]))
        # Of two nodes at the same time (a piece boundary) the later one is returned.
        kk = int(np.searchsorted(g.t, g.t[k], side="right")) - 1
        assert ref.s == g.s[kk]
        assert ref.v == g.v[kk]
    eps = 1e-6
    for t in np.linspace(0, traj.duration, 37):
        a, b = traj.at(float(t)), traj.at(float(t) + eps)
        assert abs(b.v - a.v) <= lim.a_wheel_max * eps * 1.001 + 1e-12
        assert 0.0 <= b.s - a.s <= max(lim.v_cruise, lim.v_reverse) * eps * 1.001 + 1e-12
    # The vectorised samples and the scalar at() agree.
    for ref in traj.samples(traj.duration / 7.3):
        one = traj.at(ref.t)
        for name in ("s", "x", "y", "v", "omega", "kappa"):
            assert getattr(one, name) == pytest.approx(getattr(ref, name), abs=1e-12)
        # Headings are angles: pi and -pi are the same heading.
        assert abs(math.remainder(one.theta - ref.theta, 2.0 * math.pi)) <= 1e-12
        assert (one.direction, one.piece) == (ref.direction, ref.piece)


@settings(max_examples=examples(40))
@given(
    st.floats(0.05, 8.0), st.floats(0.1, 1.0), st.floats(0.2, 2.0), st.sampled_from([1, -1])
)
def test_duration_of_a_straight_line_is_exact(
    length: float, v: float, a: float, direction: int
) -> None:
    lim = SpeedProfileLimits(
        v_cruise=v, v_reverse=v, half_tread=0.165, a_wheel_max=a, v_wheel_max=5.0, headroom=1.0
    )
    path = Path.from_segments(Pose(0, 0, 0.3), PieceSpec(direction, (LineSpec(length),)))
    traj = Trajectory.from_path(path, lim)
    if length >= v * v / a:
        expected = length / v + v / a  # accelerate, cruise, brake
        if length >= v * v / a + 2 * lim.ds:  # a node where the optimum cruises
            assert traj.grid.speed.max() == pytest.approx(v, rel=1e-12)
    else:
        expected = 2.0 * math.sqrt(length / a)  # accelerate to the middle, brake
    # Never faster than the bang-bang optimum; slower only by the grid: the speed on the
    # interval holding a switch point is below the optimum's (at most ds / u lost there).
    assert traj.duration >= expected * (1 - 1e-12)
    u_switch = min(v, math.sqrt(a * length))
    assert traj.duration <= expected + 2 * lim.ds / u_switch
    assert all(r.v * direction >= 0 for r in traj.samples(0.05))


def test_backward_piece_runs_at_the_reverse_speed() -> None:
    lim = SpeedProfileLimits(
        v_cruise=0.4, v_reverse=0.15, half_tread=0.165, a_wheel_max=1.0, v_wheel_max=1.5
    )
    path = Path.from_segments(
        Pose(0, 0, 0), PieceSpec(1, (LineSpec(2.0),)), PieceSpec(-1, (LineSpec(2.0),))
    )
    traj = Trajectory.from_path(path, lim)
    refs = traj.samples(0.01)
    fwd = [r.v for r in refs if r.piece == 0]
    bwd = [r.v for r in refs if r.piece == 1]
    assert max(fwd) == pytest.approx(0.4) and min(fwd) >= 0.0
    assert min(bwd) == pytest.approx(-0.15) and max(bwd) <= 0.0
    # Backing up along the line brings the robot back to x = 0 facing +x.
    assert traj.end.x == pytest.approx(0.0, abs=1e-12)
    assert traj.end.theta == pytest.approx(0.0, abs=1e-12)


def test_spiral_ends_run_at_the_8_5_bound() -> None:
    lim = SpeedProfileLimits(
        v_cruise=1.0, v_reverse=0.2, half_tread=0.165, a_wheel_max=0.5, v_wheel_max=3.0,
        headroom=1.0,
    )
    spiral = CubicSpiral.from_size(1.0, math.pi / 2)
    path = Path.from_segments(
        Pose(0, 0, 0), PieceSpec(1, (LineSpec(5.0), SpiralSpec(spiral), LineSpec(5.0)))
    )
    g = Trajectory.from_path(path, lim).grid
    bound_85 = math.sqrt(lim.a_wheel_max / (lim.half_tread * spiral.kappa_dot_peak))
    assert bound_85 < 1.0  # the test needs the spiral bound to bind
    k_entry = int(np.argmin(np.abs(g.s - 5.0)))
    k_exit = int(np.argmin(np.abs(g.s - (5.0 + spiral.length))))
    assert g.speed[k_entry] == pytest.approx(bound_85, rel=1e-9)
    assert g.speed[k_exit] == pytest.approx(bound_85, rel=1e-9)
    # Inside the spiral |kappa'| falls towards the middle, and the robot speeds up.
    k_mid = int(np.argmin(np.abs(g.s - (5.0 + spiral.length / 2))))
    assert g.speed[k_mid] > 1.05 * bound_85


def test_arcs_run_at_the_8_4_bound() -> None:
    lim = SpeedProfileLimits(
        v_cruise=1.0, v_reverse=0.9, half_tread=0.165, a_wheel_max=0.5, v_wheel_max=3.0,
        f_max=10.0, mass=20.0, headroom=1.0,
    )
    for direction in (1, -1):
        path = Path.from_segments(Pose(0, 0, 0), PieceSpec(direction, (ArcSpec(4.0, 1.0),)))
        g = Trajectory.from_path(path, lim).grid
        bound_84 = math.sqrt(10.0 / (20.0 * 1.0))  # f_max / (mass kappa): 0.707 m/s
        assert g.speed.max() == pytest.approx(bound_84, rel=1e-9)
        # Without f_max and mass, only the other bounds apply.
        free = SpeedProfileLimits(1.0, 0.9, 0.165, 0.5, 3.0, headroom=1.0)
        assert Trajectory.from_path(path, free).grid.speed.max() == pytest.approx(
            0.9 if direction < 0 else 1.0, rel=1e-9
        )


def test_from_config_uses_the_config_and_the_default_cruise_speed() -> None:
    cfg = RobotConfig(
        robot=RobotSection(half_tread=0.2, mass=15.0),
        limits_section=LimitsSection(v_cruise=0.5, f_max=20.0, v_reverse=0.1, v_wheel_max=1.2),
    )
    lim = SpeedProfileLimits.from_config(cfg, headroom=0.8, ds=0.02)
    assert (lim.v_cruise, lim.v_reverse, lim.half_tread) == (0.5, 0.1, 0.2)
    assert (lim.f_max, lim.mass, lim.v_wheel_max) == (20.0, 15.0, 1.2)
    assert (lim.headroom, lim.ds) == (0.8, 0.02)
    assert SpeedProfileLimits.from_config(RobotConfig()).v_cruise == DEFAULT_V_CRUISE


def test_bad_arguments_are_value_errors() -> None:
    with pytest.raises(ValueError, match="v_cruise"):
        SpeedProfileLimits(0.0, 0.2, 0.165, 1.0, 1.5)
    with pytest.raises(ValueError, match="headroom"):
        SpeedProfileLimits(0.3, 0.2, 0.165, 1.0, 1.5, headroom=1.5)
    with pytest.raises(ValueError, match="empty"):
        Trajectory.from_path(Path(()), SpeedProfileLimits(0.3, 0.2, 0.165, 1.0, 1.5))
    traj = Trajectory.from_path(
        Path.from_segments(Pose(0, 0, 0), PieceSpec(1, (LineSpec(1.0),))),
        SpeedProfileLimits(0.3, 0.2, 0.165, 1.0, 1.5),
    )
    with pytest.raises(ValueError, match="dt"):
        traj.samples(0.0)
    assert traj.at(-5.0).t == 0.0 and traj.at(1e9).t == traj.duration


def test_refpoint_init_sets_exactly_its_fields_and_stays_frozen() -> None:
    names = [f.name for f in dataclasses.fields(RefPoint)]
    values = [0.5 + i for i in range(len(names))]
    ref = RefPoint(*values)  # type: ignore[arg-type]
    assert vars(ref) == dict(zip(names, values, strict=True))
    assert ref == RefPoint(**dict(zip(names, values, strict=True)))  # type: ignore[arg-type]
    assert dataclasses.replace(ref, x=9.0).x == 9.0 and ref.x == values[names.index("x")]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ref.x = 1.0  # type: ignore[misc]
