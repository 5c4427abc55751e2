"""Sonar correction EKF: measurement model, Jacobian, observability, gating, consistency."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import DriveFeedback, SonarReading, SonarScan, SonarStatus, yamabico11_sonars
from planner.geometry import Pose, wrap_angle
from planner.world import World
from sim_hal.robot import SimConfig, SimRobot
from tests.budget import examples
from yamabico.estimation import (
    Odometry,
    OdometryStep,
    ProcessNoise,
    SonarCorrector,
    arc_step,
)
from yamabico.kernels import NO_WALL, OK, fuse_readings

W = 0.165
W_MIN, W_MAX = 0.4, 1.6
MOUNTS = yamabico11_sonars()
FRONT, LEFT, RIGHT = 0, 1, 2


def box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


ROOM = World.from_polygons(box(0.0, 0.0, 4.0, 3.4), [box(2.6, 2.2, 3.2, 2.8)])
CORRIDOR = World.from_polygons(box(0.0, 0.0, 40.0, 2.0))


def corrector(world: World, pose: Pose, cov: np.ndarray, **kw: Any) -> SonarCorrector:
    return SonarCorrector(world, MOUNTS, w_min=W_MIN, w_max=W_MAX, pose=pose, covariance=cov,
                          **kw)


def scan_of(ranges: dict[int, float], stamp: float) -> SonarScan:
    """A scan with the given ranges valid and every other transducer silent."""
    return SonarScan(tuple(
        SonarReading(i, ranges[i], SonarStatus.OK, stamp) if i in ranges
        else SonarReading(i, None, SonarStatus.NO_ECHO, stamp)
        for i in range(len(MOUNTS))
    ))


def error(est: Pose, true: Pose) -> np.ndarray:
    return np.array([true.x - est.x, true.y - est.y, wrap_angle(true.theta - est.theta)])


# -- measurement model -------------------------------------------------------------------

poses = st.builds(
    Pose,
    st.floats(0.35, 3.65),
    st.floats(0.35, 3.05),
    st.floats(-math.pi, math.pi),
).filter(lambda p: float(ROOM.distance([p.x, p.y])) > 0.3)


@settings(max_examples=examples(60))
@given(pose=poses, beam=st.sampled_from([0.0, math.radians(7.5), math.radians(12.0)]))
def test_analytic_jacobian_matches_numerical_differentiation(pose: Pose, beam: float) -> None:
    ekf = corrector(ROOM, pose, np.eye(3), beam_half_width=beam, max_incidence=math.radians(35))
    eps = 1e-6
    for pr in ekf.predict_ranges(pose):
        if not pr.usable:
            continue
        num = np.empty(3)
        for k in range(3):
            d = np.zeros(3)
            d[k] = eps
            hi = ekf.predict_ranges(Pose(*(pose.as_array() + d)))[pr.index]
            lo = ekf.predict_ranges(Pose(*(pose.as_array() - d)))[pr.index]
            # The reference is only valid on one wall (the range jumps at wall changes).
            if hi.wall != pr.wall or lo.wall != pr.wall or not (hi.usable and lo.usable):
                break
            num[k] = (hi.range - lo.range) / (2 * eps)
        else:
            np.testing.assert_allclose(pr.jacobian, num, atol=1e-6, rtol=1e-6)


def test_jacobian_depends_on_the_beam_angle_off_the_normal() -> None:
    # A sensor looking 15 deg off a wall's normal, axis-ray model: the range moves with the
    # heading through the beam angle (dr/dphi = r tan(i)), and along the normal by 1/cos(i).
    pose = Pose(2.6, 1.0, math.radians(15.0))
    ekf = corrector(ROOM, pose, np.eye(3), beam_half_width=0.0)
    pr = ekf.predict_ranges(pose)[FRONT]
    assert pr.usable
    inc = math.radians(15.0)
    h = 4.0 - (2.6 + 0.15 * math.cos(inc))
    assert pr.range == pytest.approx(h / math.cos(inc))
    assert pr.jacobian[0] == pytest.approx(-1.0 / math.cos(inc))
    assert pr.jacobian[1] == pytest.approx(0.0, abs=1e-12)
    # The mount's lever arm (0.15 m ahead) moves the sensor along -x by 0.15 sin(i) per rad.
    lever = 0.15 * math.sin(inc) / math.cos(inc)
    assert pr.jacobian[2] == pytest.approx(pr.range * math.tan(inc) + lever)


@settings(max_examples=examples(40))
@given(pose=poses, seed=st.integers(0, 1000))
def test_expected_ranges_match_the_simulated_sonar(pose: Pose, seed: int) -> None:
    # The beam model against the simulator's noiseless five-ray sonar at the true pose.
    robot = SimRobot(ROOM, pose, SimConfig(sonar_noise=0.0), seed=seed)
    ekf = corrector(ROOM, pose, np.eye(3))
    for pr, rd in zip(ekf.predict_ranges(pose), robot.sonar_scan().readings, strict=True):
        if pr.usable:
            assert rd.range is not None
            assert rd.range == pytest.approx(pr.range, abs=1.5e-3)


# -- correction --------------------------------------------------------------------------


def test_standing_in_a_room_corrects_an_initial_position_error() -> None:
    true = Pose(1.2, 1.1, 0.0)
    world = World.from_polygons(box(0.0, 0.0, 2.3, 2.2))
    robot = SimRobot(world, true, seed=3)
    start = Pose(1.28, 1.04, 0.0)
    cov = np.diag([0.1**2, 0.1**2, math.radians(1.0) ** 2])
    ekf = corrector(world, start, cov)
    moved = np.zeros(3)
    for _ in range(20):
        robot.step(0.05)  # stands still; only the clock moves, so every scan is new
        before = ekf.pose.as_array()
        c = ekf.correct(robot.sonar_scan())
        assert c is not None and c.accepted >= 3  # front, left and right see walls
        np.testing.assert_allclose([c.dx, c.dy, c.dtheta], ekf.pose.as_array() - before,
                                   atol=1e-12)
        moved += [c.dx, c.dy, c.dtheta]
    e = error(ekf.pose, true)
    assert math.hypot(e[0], e[1]) < 0.005
    assert moved[0] == pytest.approx(-0.08, abs=0.005)
    assert ekf.accepted_total >= 60
    assert np.all(np.diag(ekf.covariance)[:2] < 0.01**2)


def corridor_run(
    start_error: tuple[float, float, float], cov: np.ndarray, seconds: float
) -> tuple[SonarCorrector, SimRobot, float]:
    """Drive 0.3 m/s down CORRIDOR from an estimate off by ``start_error``; sum of dx."""
    true = Pose(5.0, 1.0, 0.0)
    robot = SimRobot(CORRIDOR, true, seed=11)
    est = Pose(true.x + start_error[0], true.y + start_error[1], start_error[2])
    ekf = corrector(CORRIDOR, est, cov)
    odo = Odometry(W, est)
    odo.update(DriveFeedback(*robot.wheel_state()))
    robot.command(0.3, 0.3)
    along_correction = 0.0
    for k in range(round(seconds / 0.01)):
        robot.step(0.01)
        ekf.predict(odo.update(DriveFeedback(*robot.wheel_state())))
        if k % 5 == 4:
            c = ekf.correct(robot.sonar_scan())
            if c is not None:
                along_correction += c.dx
    return ekf, robot, along_correction


def test_corridor_corrects_across_the_track_but_not_along_it() -> None:
    # Only the side walls are within [w_min, w_max] and at small incidence: the position
    # along the corridor is unobservable, and the filter must not pretend otherwise.
    cov = np.diag([0.3**2, 0.1**2, math.radians(0.5) ** 2])
    ekf, robot, along = corridor_run((0.3, 0.08, 0.0), cov, seconds=8.0)
    e = error(ekf.pose, robot.true_pose)
    assert ekf.accepted_total > 100
    assert abs(e[1]) < 0.01
    assert abs(along) < 1e-3
    assert e[0] == pytest.approx(-0.3, abs=2e-3)  # the along-track error stays
    assert ekf.covariance[0, 0] >= 0.3**2  # and so does its variance


def test_driving_along_a_wall_corrects_the_heading() -> None:
    # No single range sees the heading (side sonars look along the wall normal), but the
    # lateral drift a wrong heading causes does, through the correlation odometry builds.
    cov = np.diag([0.05**2, 0.05**2, math.radians(3.0) ** 2])
    ekf, robot, _ = corridor_run((0.0, 0.0, math.radians(3.0)), cov, seconds=10.0)
    e = error(ekf.pose, robot.true_pose)
    assert abs(math.degrees(e[2])) < 1.0
    assert abs(e[1]) < 0.01


def test_an_echo_from_something_off_the_map_is_gated_out() -> None:
    true = Pose(1.2, 1.1, 0.0)
    world = World.from_polygons(box(0.0, 0.0, 2.3, 2.2))
    cov = np.diag([0.02**2, 0.02**2, math.radians(1.0) ** 2])
    ekf = corrector(world, true, cov)
    expect = {pr.index: pr.range for pr in ekf.predict_ranges() if pr.usable}
    assert set(expect) == {FRONT, LEFT, RIGHT}
    # A person 0.4 m in front of the left sonar: a gross outlier, alone first.
    assert ekf.correct(scan_of({LEFT: expect[LEFT] - 0.5}, 1.0)) is None
    assert ekf.rejected_total == 1
    assert ekf.accepted_total == 0
    assert ekf.pose == true
    # Then among good readings: the good ones are used, exactly as if it were absent.
    twin = corrector(world, true, cov)
    good = {FRONT: expect[FRONT] + 0.01, RIGHT: expect[RIGHT] - 0.01}
    c = ekf.correct(scan_of({**good, LEFT: expect[LEFT] - 0.5}, 2.0))
    c_twin = twin.correct(scan_of(good, 2.0))
    assert c is not None and c_twin is not None
    assert (c.accepted, c.rejected) == (2, 1)
    np.testing.assert_allclose(ekf.pose.as_array(), twin.pose.as_array(), atol=1e-12)


def test_an_unmapped_obstacle_in_the_simulation_is_rejected_not_fused() -> None:
    mapped = World.from_polygons(box(0.0, 0.0, 2.3, 2.2))
    # The real room has a box 0.5 m to the robot's left that the map lacks.
    real = World.from_polygons(box(0.0, 0.0, 2.3, 2.2), [box(0.9, 1.75, 1.5, 1.95)])
    true = Pose(1.2, 1.1, 0.0)
    robot = SimRobot(real, true, seed=5)
    ekf = corrector(mapped, true, np.diag([0.01**2, 0.01**2, math.radians(0.5) ** 2]))
    for _ in range(10):
        robot.step(0.05)
        ekf.correct(robot.sonar_scan())
    assert ekf.rejected_total == 10  # the left sonar, every scan
    assert ekf.accepted_total == 20  # front and right, every scan
    assert math.hypot(*error(ekf.pose, true)[:2]) < 0.005


def test_a_reading_is_used_once() -> None:
    true = Pose(1.2, 1.1, 0.0)
    world = World.from_polygons(box(0.0, 0.0, 2.3, 2.2))
    ekf = corrector(world, true, np.diag([0.02**2, 0.02**2, 1e-4]))
    expect = {pr.index: pr.range + 0.01 for pr in ekf.predict_ranges() if pr.usable}
    assert ekf.correct(scan_of(expect, 1.0)) is not None
    assert ekf.correct(scan_of(expect, 1.0)) is None  # the same scan delivered again
    assert ekf.accepted_total == 3
    assert ekf.correct(scan_of(expect, 1.1)) is not None
    assert ekf.accepted_total == 6


far_poses = st.builds(Pose, st.floats(2.0, 6.0), st.floats(2.0, 6.0), st.floats(-math.pi, math.pi))
BIG = World.from_polygons(box(0.0, 0.0, 8.0, 8.0))


@settings(max_examples=examples(40))
@given(pose=far_poses, seed=st.integers(0, 1000))
def test_no_correction_without_a_wall_in_the_sonar_window(pose: Pose, seed: int) -> None:
    # Every wall farther than w_max (+ the mount radius) from the robot: sonars reaching
    # 10 m report valid ranges, but nothing may be fused, even readings that agree.
    robot = SimRobot(BIG, pose, SimConfig(sonar_max_range=10.0), seed=seed)
    ekf = corrector(BIG, pose, np.diag([0.05**2, 0.05**2, 1e-3]))
    before = ekf.pose
    robot.step(0.01)
    scan = robot.sonar_scan()
    assert any(r.valid for r in scan.readings)
    assert ekf.correct(scan) is None
    assert ekf.accepted_total == 0 and ekf.rejected_total == 0
    assert ekf.pose == before


def test_no_correction_from_walls_closer_than_w_min() -> None:
    # 0.3 m from the wall on the left: the left sonar sits 0.15 m from it, below w_min.
    world = World.from_polygons(box(0.0, 0.0, 8.0, 8.0))
    pose = Pose(4.0, 7.7, 0.0)
    ekf = corrector(world, pose, np.diag([0.05**2, 0.05**2, 1e-3]))
    left = ekf.predict_ranges()[LEFT]
    assert not left.usable and left.range == pytest.approx(0.15)
    assert ekf.correct(scan_of({LEFT: 0.15}, 1.0)) is None
    assert ekf.accepted_total == 0


def test_predict_grows_the_covariance_with_distance_and_turn() -> None:
    q = ProcessNoise(k_s=0.01, k_theta_s=0.02, k_theta_theta=0.05)
    ekf = corrector(ROOM, Pose(1.0, 1.0, 0.0), np.zeros((3, 3)), process=q)
    ekf.predict(OdometryStep(Pose(0, 0, 0), 0.5, 0.0, 0.1))
    p = ekf.covariance
    assert ekf.pose.x == pytest.approx(1.5)
    assert p[0, 0] == pytest.approx(0.01**2 * 0.5)
    assert p[2, 2] == pytest.approx(0.02**2 * 0.5)
    # Heading noise integrates into lateral position: var(y) = var(theta) * 0.5^2 / 4 per
    # midpoint of the arc.
    assert p[1, 1] == pytest.approx(0.02**2 * 0.5 * 0.25**2)
    ekf.predict(OdometryStep(Pose(0, 0, 0), 0.0, 1.0, 0.1))  # turning in place
    assert ekf.covariance[2, 2] == pytest.approx(p[2, 2] + 0.05**2 * 1.0)
    assert ekf.pose.theta == pytest.approx(1.0)


@settings(max_examples=examples(30))
@given(ds=st.floats(-1.5, 1.5), dth=st.floats(-3.0, 3.0), theta=st.floats(-math.pi, math.pi),
       seed=st.integers(0, 2**32 - 1))
def test_a_prior_covariance_is_carried_through_the_arc(
    ds: float, dth: float, theta: float, seed: int
) -> None:
    # No process noise: P' = F P F^T with F the derivative of the arc's end pose by the
    # start pose, here by central differences.
    q = ProcessNoise(k_s=0.0, k_theta_s=0.0, k_theta_theta=0.0)
    a = np.random.default_rng(seed).normal(size=(3, 3))
    prior = a @ a.T * 1e-3
    start = Pose(1.0, 1.0, theta)
    ekf = corrector(ROOM, start, prior, process=q)
    ekf.predict(OdometryStep(start, ds, dth, 0.1))
    eps = 1e-6
    f = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        hi = arc_step(Pose(*(np.array([start.x, start.y, start.theta]) + d)), ds, dth)
        lo = arc_step(Pose(*(np.array([start.x, start.y, start.theta]) - d)), ds, dth)
        f[:, k] = [hi.x - lo.x, hi.y - lo.y, wrap_angle(hi.theta - lo.theta)]
    f /= 2 * eps
    np.testing.assert_allclose(ekf.covariance, f @ prior @ f.T, atol=1e-9)


@settings(max_examples=examples(30))
@given(ds=st.floats(-1.5, 1.5), dth=st.floats(-3.0, 3.0), theta=st.floats(-math.pi, math.pi))
def test_predicted_covariance_is_the_linearised_arc(ds: float, dth: float, theta: float) -> None:
    # Only heading noise per angle turned, from an exact start: P = g g^T var(dtheta) with
    # g the derivative of the arc's end pose by dtheta, here by central differences.
    q = ProcessNoise(k_s=0.0, k_theta_s=0.0, k_theta_theta=0.1)
    start = Pose(1.0, 1.0, theta)
    ekf = corrector(ROOM, start, np.zeros((3, 3)), process=q)
    ekf.predict(OdometryStep(start, ds, dth, 0.1))
    eps = 1e-6
    hi, lo = arc_step(start, ds, dth + eps), arc_step(start, ds, dth - eps)
    g = np.array([hi.x - lo.x, hi.y - lo.y, wrap_angle(hi.theta - lo.theta)]) / (2 * eps)
    np.testing.assert_allclose(ekf.covariance, np.outer(g, g) * 0.1**2 * abs(dth), atol=1e-9)


# -- consistency -------------------------------------------------------------------------


def nees_run(seed: int, process_scale: float, sigma_range: float, seconds: float = 20.0
             ) -> tuple[np.ndarray, SonarCorrector]:
    """Drive a circle in ROOM with slipping wheels; NEES of the estimate at every cycle."""
    alpha = 0.01  # per-wheel slip [sqrt(m)]
    start = Pose(2.0, 0.7, 0.0)
    robot = SimRobot(ROOM, start, SimConfig(slip_noise=alpha), seed=seed)
    rng = np.random.default_rng(seed + 1000)
    p0 = np.diag([0.03**2, 0.03**2, math.radians(1.5) ** 2])
    est = Pose(*(start.as_array() + rng.multivariate_normal(np.zeros(3), p0)))
    # The slip model in distance/turn terms (ProcessNoise's docstring).
    q = ProcessNoise(process_scale * alpha / math.sqrt(2),
                     process_scale * alpha / (math.sqrt(2) * W), 0.0)
    ekf = corrector(ROOM, est, p0, process=q, sigma_range=sigma_range)
    odo = Odometry(W, est)
    odo.update(DriveFeedback(*robot.wheel_state()))
    v, kappa = 0.3, 1.0
    robot.command((1 - W * kappa) * v, (1 + W * kappa) * v)  # 8.1, 8.2
    nees = []
    for k in range(round(seconds / 0.01)):
        robot.step(0.01)
        ekf.predict(odo.update(DriveFeedback(*robot.wheel_state())))
        if k % 5 == 4:
            ekf.correct(robot.sonar_scan())
        e = error(ekf.pose, robot.true_pose)
        nees.append(float(e @ np.linalg.solve(ekf.covariance, e)))
    return np.array(nees), ekf


# 99% quantile of chi-square with 3 degrees of freedom.
CHI2_3DOF_99 = 11.345


def consistent(nees: np.ndarray) -> bool:
    """Mean NEES near its expectation 3 and few excursions beyond the 99% quantile.

    The samples of one run are strongly correlated in time, so the band on the mean is
    wider than independent samples would allow.
    """
    return bool(1.5 <= nees.mean() <= 5.0 and (nees > CHI2_3DOF_99).mean() <= 0.05)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_filter_is_consistent_over_a_run(seed: int) -> None:
    # sigma_range 6 mm against the simulator's 5 mm noise and < 1 mm beam discretisation.
    nees, ekf = nees_run(seed, process_scale=1.0, sigma_range=0.006)
    assert ekf.accepted_total > 300  # it was corrected all along, not just predicting
    assert consistent(nees), (nees.mean(), (nees > CHI2_3DOF_99).mean())


def test_overconfident_filter_fails_the_consistency_check() -> None:
    # The check above can fail: a filter claiming five times less noise than there is.
    nees, _ = nees_run(0, process_scale=0.2, sigma_range=0.002)
    assert not consistent(nees)


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="w_min"):
        SonarCorrector(ROOM, MOUNTS, w_min=1.0, w_max=0.5)
    with pytest.raises(ValueError, match="covariance"):
        SonarCorrector(ROOM, MOUNTS, w_min=0.4, w_max=1.6, covariance=np.eye(2))
    ekf = SonarCorrector(ROOM, MOUNTS, w_min=0.4, w_max=1.6)
    with pytest.raises(ValueError, match="semi-definite"):
        ekf.reset(Pose(1, 1, 0), -np.eye(3))


def _batch_update(p: np.ndarray, hm: np.ndarray, nu: np.ndarray, var_r: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The textbook batch EKF update with the Joseph form, in numpy."""
    r_m = var_r * np.eye(len(hm))
    gain = np.linalg.solve(hm @ p @ hm.T + r_m, hm @ p).T
    ikh = np.eye(3) - gain @ hm
    return gain @ nu, ikh @ p @ ikh.T + gain @ r_m @ gain.T


@settings(max_examples=examples(60))
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 7),
       scale=st.sampled_from([1e-6, 1e-3, 1.0]))
def test_sequential_fusion_is_the_batch_update(seed: int, m: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3)) * math.sqrt(scale)
    p = a @ a.T + 1e-3 * scale * np.eye(3)
    hm = rng.normal(size=(m, 3))
    nu = rng.normal(size=m) * 0.05
    var_r = 0.01**2
    model = np.ones(m)
    out = np.empty(9)
    *dx, fused, _, _ = fuse_readings(p.reshape(-1).copy(), model, hm, np.full(m, OK),
                                     np.arange(m, dtype=np.intp), model + nu, var_r, math.inf,
                                     out)
    assert fused == m
    cov = out
    want_dx, want_p = _batch_update(p, hm, nu, var_r)
    # Normwise: one reading at a time and all at once round differently, and a small
    # component of the correction is the difference of terms of the largest's size.
    np.testing.assert_allclose(dx, want_dx, rtol=1e-9,
                               atol=1e-9 * float(np.abs(want_dx).max()))
    np.testing.assert_allclose(np.reshape(cov, (3, 3)), want_p, rtol=1e-8,
                               atol=1e-10 * float(np.abs(want_p).max()))


@settings(max_examples=examples(60))
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 8),
       scale=st.sampled_from([1e-6, 1e-3, 1.0]), gate=st.sampled_from([0.5, 9.0, math.inf]))
def test_the_fusion_skips_unusable_readings_gates_on_the_prior_and_fuses_the_rest(
    seed: int, m: int, scale: float, gate: float
) -> None:
    """``fuse_readings`` skips the readings with no usable model or range, rejects those
    whose innovation is beyond the gate against the prior, and applies the batch update
    of the rest."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3)) * math.sqrt(scale)
    p = a @ a.T + 1e-3 * scale * np.eye(3)
    n = 8
    model = rng.uniform(0.4, 1.6, size=n)
    jac = rng.normal(size=(n, 3))
    code = np.where(rng.uniform(size=n) < 0.8, OK, NO_WALL).astype(np.intp)
    index = rng.choice(n, size=m, replace=False).astype(np.intp)
    z = model[index] + rng.normal(size=m) * 0.1
    z[rng.uniform(size=m) < 0.1] = math.nan
    var_r = 0.01**2
    rows, innov, rejected, skipped = [], [], 0, 0
    for i, zk in zip(index.tolist(), z.tolist(), strict=True):
        if code[i] != OK or not math.isfinite(zk):
            skipped += 1
            continue
        nu = zk - model[i]
        if nu * nu / float(jac[i] @ p @ jac[i] + var_r) > gate:
            rejected += 1
            continue
        rows.append(jac[i])
        innov.append(nu)
    out = np.empty(9)
    d0, d1, d2, fused, rej, skip = fuse_readings(p.reshape(-1).copy(), model, jac, code, index,
                                                 z, var_r, gate, out)
    assert (fused, rej, skip) == (len(rows), rejected, skipped)
    if not rows:
        assert (d0, d1, d2) == (0.0, 0.0, 0.0)
        np.testing.assert_array_equal(out, p.reshape(-1))
        return
    want_dx, want_p = _batch_update(p, np.array(rows), np.array(innov), var_r)
    # Normwise, as in the batch test above.
    np.testing.assert_allclose([d0, d1, d2], want_dx, rtol=1e-9,
                               atol=1e-9 * float(np.abs(want_dx).max()))
    np.testing.assert_allclose(out.reshape(3, 3), want_p, rtol=1e-8,
                               atol=1e-10 * float(np.abs(want_p).max()))
