"""Physics sanity of the simulated robot: kinematics, wheels, encoders, sonars, collisions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import SonarStatus
from planner.geometry import Pose, wrap_angle
from planner.world import World, load_map
from sim_hal.faults import FaultSet
from sim_hal.robot import YAMABICO11_SONARS, SimConfig, SimRobot, _lag_step
from tests.budget import examples

# Wheels that follow their targets at once: the kinematics alone (8.1, 8.2).
INSTANT = SimConfig(a_wheel_max=1e9, lag_tau=0.0)
W = SimConfig().half_tread


def room(width: float = 10.0, height: float = 10.0) -> World:
    return World.from_polygons([(0.0, 0.0), (width, 0.0), (width, height), (0.0, height)])


def run(robot: SimRobot, seconds: float, dt: float = 1e-3) -> None:
    for _ in range(round(seconds / dt)):
        robot.step(dt)


def front(robot: SimRobot) -> tuple[SonarStatus, float | None]:
    r = robot.sonar_scan().readings[0]
    return r.status, r.range


# -- kinematics ---------------------------------------------------------------------------


@settings(max_examples=examples(30))
@given(
    v=st.floats(-1.0, 1.0).filter(lambda x: abs(x) > 1e-3),
    theta=st.floats(-math.pi, math.pi),
)
def test_equal_wheel_speeds_drive_straight(v: float, theta: float) -> None:
    robot = SimRobot(None, Pose(1.0, 2.0, theta), INSTANT)
    robot.command(v, v)
    run(robot, 1.0, dt=0.01)
    p = robot.true_pose
    dx, dy = p.x - 1.0, p.y - 2.0
    lateral = -math.sin(theta) * dx + math.cos(theta) * dy
    along = math.cos(theta) * dx + math.sin(theta) * dy
    assert abs(lateral) < 1e-9
    assert along == pytest.approx(v * 1.0, rel=1e-9)
    assert abs(wrap_angle(p.theta - theta)) < 1e-12


@settings(max_examples=examples(40))
@given(
    v=st.floats(0.05, 0.8),
    kappa=st.floats(-4.0, 4.0).filter(lambda k: abs(k) > 0.1),
    theta=st.floats(-math.pi, math.pi),
    dt=st.sampled_from([1e-3, 7e-3, 0.05]),
)
def test_wheel_speeds_8_1_8_2_drive_a_circle(
    v: float, kappa: float, theta: float, dt: float
) -> None:
    robot = SimRobot(None, Pose(0.0, 0.0, theta), INSTANT)
    robot.command((1.0 - W * kappa) * v, (1.0 + W * kappa) * v)
    # The circle's centre is 1/kappa to the left of the start heading.
    cx, cy = -math.sin(theta) / kappa, math.cos(theta) / kappa
    for _ in range(40):
        robot.step(dt)
        p = robot.true_pose
        assert math.hypot(p.x - cx, p.y - cy) == pytest.approx(1.0 / abs(kappa), abs=1e-9)
        # Heading is the tangent: perpendicular to the radius, turning with kappa's sign.
        rx, ry = p.x - cx, p.y - cy
        tangent = math.atan2(ry, rx) + math.copysign(math.pi / 2, kappa)
        assert abs(wrap_angle(p.theta - tangent)) < 1e-7
    travelled = v * 40 * dt
    assert wrap_angle(robot.true_pose.theta - theta) == pytest.approx(
        wrap_angle(kappa * travelled), abs=1e-7
    )


def test_steady_circle_with_wheel_dynamics() -> None:
    v, kappa = 0.3, 2.0
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0))
    robot.command((1.0 - W * kappa) * v, (1.0 + W * kappa) * v)
    run(robot, 1.0)
    # Once the wheels reached their targets the path curvature is kappa.
    th0, s0 = robot.true_pose.theta, robot.wheel_state()
    run(robot, 0.5)
    s1 = robot.wheel_state()
    ds = 0.5 * ((s1[0].position - s0[0].position) + (s1[1].position - s0[1].position))
    assert wrap_angle(robot.true_pose.theta - th0) / ds == pytest.approx(kappa, rel=1e-3)


# -- wheel dynamics -----------------------------------------------------------------------


@settings(max_examples=examples(40))
@given(
    targets=st.lists(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), min_size=1,
                     max_size=6),
    dt=st.sampled_from([1e-3, 4e-3, 0.02]),
)
def test_acceleration_never_exceeds_a_wheel_max(
    targets: list[tuple[float, float]], dt: float
) -> None:
    cfg = SimConfig()
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0), cfg)
    prev = robot.wheel_state()
    for left, right in targets:
        robot.command(left, right)
        for _ in range(round(0.3 / dt)):
            robot.step(dt)
            now = robot.wheel_state()
            for a, b in zip(prev, now, strict=True):
                assert abs(b.velocity - a.velocity) <= cfg.a_wheel_max * dt * (1 + 1e-9) + 1e-12
            prev = now


def test_wheels_reach_target_then_hold() -> None:
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0))
    robot.command(0.4, -0.2)
    run(robot, 0.2)
    assert robot.wheel_state()[0].velocity < 0.4 - 0.1  # still accelerating (limit 1 m/s^2)
    run(robot, 1.0)
    left, right = robot.wheel_state()
    assert left.velocity == pytest.approx(0.4, abs=1e-6)
    assert right.velocity == pytest.approx(-0.2, abs=1e-6)


@settings(max_examples=examples(40))
@given(
    u=st.floats(-1.5, 1.5), target=st.floats(-1.5, 1.5), total=st.floats(0.001, 0.5),
    n=st.integers(2, 50),
)
def test_lag_step_is_exact_whatever_the_step(u: float, target: float, total: float,
                                              n: int) -> None:
    a_max, tau = 1.0, 0.03
    one_speed, one_travel = _lag_step(u, target, total, a_max, tau)
    speed, travel = u, 0.0
    for _ in range(n):
        speed, d = _lag_step(speed, target, total / n, a_max, tau)
        travel += d
    assert speed == pytest.approx(one_speed, abs=1e-9)
    assert travel == pytest.approx(one_travel, abs=1e-9)


def test_lag_step_matches_numeric_integration() -> None:
    a_max, tau, target = 1.0, 0.03, 0.5
    speed, travel = _lag_step(0.0, target, 0.4, a_max, tau)
    u, x, h = 0.0, 0.0, 1e-6
    for _ in range(400_000):
        du = min(a_max, max(-a_max, (target - u) / tau))
        x += u * h + 0.5 * du * h * h
        u += du * h
    assert speed == pytest.approx(u, abs=1e-5)
    assert travel == pytest.approx(x, abs=1e-5)


# -- encoders and wheel radius ------------------------------------------------------------


@settings(max_examples=examples(20))
@given(v=st.floats(-1.0, 1.0), seconds=st.floats(0.05, 1.0),
       res=st.sampled_from([1e-4, 1e-3, 2.5e-3]))
def test_encoder_positions_are_quantised(v: float, seconds: float, res: float) -> None:
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0), SimConfig(encoder_resolution=res))
    robot.command(v, -v)
    run(robot, seconds, dt=0.01)
    for w in robot.wheel_state():
        counts = w.position / res
        assert abs(counts - round(counts)) < 1e-6
        assert w.stamp == pytest.approx(robot.time)
    # Quantisation only: within half a count of the travel the controller measured.
    travel = abs(robot.wheel_state()[0].position)
    exact = SimRobot(None, Pose(0.0, 0.0, 0.0), SimConfig(encoder_resolution=1e-12))
    exact.command(v, -v)
    run(exact, seconds, dt=0.01)
    assert abs(travel - abs(exact.wheel_state()[0].position)) <= res / 2 + 1e-12


def odometry(robot: SimRobot, start: Pose, dt: float, seconds: float) -> Pose:
    """Dead reckoning from the encoders with the nominal geometry."""
    x, y, th = start.x, start.y, start.theta
    prev = robot.wheel_state()
    for _ in range(round(seconds / dt)):
        robot.step(dt)
        now = robot.wheel_state()
        dl = now[0].position - prev[0].position
        dr = now[1].position - prev[1].position
        prev = now
        ds, dth = 0.5 * (dl + dr), (dr - dl) / (2 * robot.config.half_tread)
        x += ds * math.cos(th + dth / 2)
        y += ds * math.sin(th + dth / 2)
        th += dth
    return Pose(x, y, th)


@settings(max_examples=examples(15))
@given(e_left=st.floats(-0.03, 0.03), e_right=st.floats(-0.03, 0.03))
def test_radius_mismatch_makes_odometry_drift_the_expected_way(
    e_left: float, e_right: float
) -> None:
    cfg = SimConfig(wheel_radius_error=(e_left, e_right), encoder_resolution=1e-9)
    start = Pose(0.0, 0.0, 0.0)
    robot = SimRobot(None, start, cfg)
    robot.command(0.3, 0.3)
    odo = odometry(robot, start, 0.01, 3.0)
    true = robot.true_pose
    travel = robot.wheel_state()[0].position  # what both encoders counted
    # Odometry believes it drove straight; the robot turned by travel*(e_r - e_l)/(2W).
    assert abs(odo.theta) < 1e-9
    expected = travel * (e_right - e_left) / (2 * cfg.half_tread)
    assert true.theta == pytest.approx(expected, abs=1e-9)
    # And it went (1 + mean error) as far as the encoders say, along the turn.
    assert odo.x == pytest.approx(travel, rel=1e-9)
    mean_gain = 1 + 0.5 * (e_left + e_right)
    arc = travel * mean_gain
    chord = arc if abs(expected) < 1e-12 else 2 * arc / expected * math.sin(expected / 2)
    assert math.hypot(true.x, true.y) == pytest.approx(chord, rel=1e-6)


def test_slip_noise_spreads_heading_and_is_seeded() -> None:
    cfg = SimConfig(slip_noise=0.01)
    finals = []
    for seed in (1, 2, 3, 1):
        robot = SimRobot(None, Pose(0.0, 0.0, 0.0), cfg, seed=seed)
        robot.command(0.3, 0.3)
        run(robot, 2.0, dt=0.005)
        finals.append(robot.true_pose)
    assert finals[0] == finals[3]
    assert len({p.theta for p in finals[:3]}) == 3
    assert all(abs(p.theta) > 0.0 for p in finals)


def test_stuck_encoder_freezes_feedback_not_motion() -> None:
    faults = FaultSet()
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0), faults=faults)
    robot.command(0.3, 0.3)
    run(robot, 0.5)
    faults.stuck_encoder = "left"
    run(robot, 0.01)
    frozen = robot.wheel_state()[0]
    run(robot, 0.5)
    left, right = robot.wheel_state()
    assert left.position == frozen.position
    assert left.velocity == 0.0
    assert right.velocity == pytest.approx(0.3, abs=1e-6)
    assert robot.true_pose.x > frozen.position + 0.1  # the wheel kept turning


def test_motor_stall_holds_the_wheel_and_reports() -> None:
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0), faults=FaultSet(motor_stall="right"))
    robot.command(0.3, 0.3)
    run(robot, 0.5)
    left, right = robot.wheel_state()
    assert right.velocity == 0.0 and right.position == 0.0
    assert left.velocity > 0.2
    assert robot.controller_faults() == (None, "motor stalled")
    assert robot.true_pose.theta < -0.1  # pivots about the held right wheel


def test_jammed_wheel_holds_still_and_reports_nothing() -> None:
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0), faults=FaultSet(wheel_jam="left"))
    robot.command(0.3, 0.3)
    run(robot, 0.5)
    left, right = robot.wheel_state()
    assert left.velocity == 0.0 and left.position == 0.0 and right.velocity > 0.2
    assert robot.controller_faults() == (None, None)
    assert robot.true_pose.theta > 0.1  # pivots about the jammed left wheel


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.05])
def test_slip_bursts_spin_the_encoder_not_the_floor(dt: float) -> None:
    faults = FaultSet()
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0), faults=faults)
    robot.command(0.4, 0.4)
    run(robot, 1.0, dt=dt)
    x0, counted0 = robot.true_pose.x, robot.wheel_state()[1].position
    faults.wheel_slip, faults.slip_ratio = "right", 0.5
    faults.slip_burst, faults.slip_every = 0.3, 1.0
    run(robot, 0.2, dt=dt)
    right = robot.wheel_state()[1]
    assert right.velocity == pytest.approx(0.8)  # spinning: 1 / (1 - 0.5) times
    run(robot, 1.5, dt=dt)  # 1.7 s into the fault: bursts over [0, 0.3] and [1, 1.3]
    assert robot.wheel_state()[1].velocity == pytest.approx(0.4)
    # The floor moved 0.4 m/s all along; the right encoder counted 0.6 s at double speed.
    assert robot.true_pose.x - x0 == pytest.approx(0.68, abs=1e-6)
    assert robot.true_pose.theta == pytest.approx(0.0, abs=1e-9)
    counted = robot.wheel_state()[1].position - counted0
    assert counted == pytest.approx(0.68 + 0.6 * 0.4, abs=2e-4)


# -- sonars -------------------------------------------------------------------------------


def test_mount_layout() -> None:
    names = [m.name for m in YAMABICO11_SONARS]
    assert names[:3] == ["front", "left", "right"]
    assert len(YAMABICO11_SONARS) == 7
    angles = sorted(round(math.degrees(m.theta)) for m in YAMABICO11_SONARS)
    assert angles == [-135, -90, -45, 0, 45, 90, 135]
    for m in YAMABICO11_SONARS:
        assert math.hypot(m.x, m.y) == pytest.approx(0.15)
        assert math.atan2(m.y, m.x) == pytest.approx(m.theta)  # facing outwards


@settings(max_examples=examples(30))
@given(gap=st.floats(0.25, 2.8), seed=st.integers(0, 1000))
def test_sonar_range_to_a_wall_at_known_distance(gap: float, seed: int) -> None:
    cfg = SimConfig()
    # Facing the wall x = 10 from gap + 0.15 away: the front transducer sits gap from it.
    robot = SimRobot(room(), Pose(10.0 - gap - 0.15, 5.0, 0.0), cfg, seed=seed)
    status, rng = front(robot)
    assert status is SonarStatus.OK
    assert rng is not None
    assert abs(rng - gap) <= 5 * cfg.sonar_noise


def test_sonar_ranges_on_every_transducer() -> None:
    cfg = SimConfig(sonar_noise=0.0)
    # Near the corner (0, 0) of a 10 m room, heading +x.
    robot = SimRobot(room(), Pose(1.0, 0.8, 0.0), cfg)
    by_name = {m.name: r for m, r in zip(robot.mounts, robot.sonar_scan().readings, strict=True)}
    assert by_name["right"].status is SonarStatus.OK
    assert by_name["right"].range == pytest.approx(0.8 - 0.15, abs=1e-9)
    assert by_name["front"].status is SonarStatus.OUT_OF_RANGE  # 8.85 m away
    assert by_name["left"].status is SonarStatus.OUT_OF_RANGE
    # Back-right looks into the corner at 45 deg to both walls: only the cone's edge rays
    # (45 - 7.5 = 37.5 deg < 40 deg) echo; the nearer is the one towards the wall y = 0.
    br = by_name["back_right"]
    mount_y = 0.8 - 0.15 * math.sin(math.radians(45.0))
    assert br.status is SonarStatus.OK
    assert br.range == pytest.approx(mount_y / math.cos(math.radians(37.5)), abs=1e-9)


@settings(max_examples=examples(20))
@given(gap=st.floats(3.2, 8.0), seed=st.integers(0, 100))
def test_sonar_out_of_range(gap: float, seed: int) -> None:
    robot = SimRobot(room(20.0, 20.0), Pose(20.0 - gap - 0.15, 10.0, 0.0), seed=seed)
    status, rng = front(robot)
    assert status is SonarStatus.OUT_OF_RANGE
    assert rng is None


@pytest.mark.parametrize("seed", range(10))
def test_specular_dropout_at_grazing_incidence(seed: int) -> None:
    # Heading 60 deg away from the wall's normal: every ray of the 15 deg cone meets the
    # wall x = 10 at 52.5..67.5 deg, beyond the 40 deg specular angle.
    pose = Pose(9.0, 2.0, math.radians(60.0))
    quiet = SimRobot(room(), pose, SimConfig(multipath_prob=0.0), seed=seed)
    assert front(quiet) == (SonarStatus.NO_ECHO, None)
    echoing = SimRobot(room(), pose, SimConfig(multipath_prob=1.0), seed=seed)
    status, rng = front(echoing)
    # The nearest ray's true path; multipath reports it 1.3 to 2 times longer.
    near = (1.0 - 0.15 * math.cos(pose.theta)) / math.cos(math.radians(52.5))
    if status is SonarStatus.OK:
        assert rng is not None
        assert 1.3 * near - 0.05 <= rng <= 2.0 * near + 0.05
    else:
        assert status is SonarStatus.OUT_OF_RANGE  # the wrong range fell beyond 3 m
        assert 2.0 * near > 3.0


def test_head_on_wall_echoes_but_specular_wall_does_not() -> None:
    cfg = SimConfig(multipath_prob=0.0, sonar_noise=0.0)
    for deg, echo in ((0.0, True), (30.0, True), (46.0, True), (50.0, False), (80.0, False)):
        robot = SimRobot(room(), Pose(9.0, 5.0, math.radians(deg)), cfg)
        status, _ = front(robot)
        assert (status is SonarStatus.OK) == echo, deg


def test_sonar_dropout_fault() -> None:
    faults = FaultSet(sonar_dropout=1.0)
    robot = SimRobot(room(), Pose(9.0, 5.0, 0.0), faults=faults)
    assert all(r.status is SonarStatus.NO_ECHO for r in robot.sonar_scan().readings)
    faults.sonar_dropout = 0.0
    assert front(robot)[0] is SonarStatus.OK


def _echoes_by_ray_cast(
    world: World, origins: np.ndarray, angles: np.ndarray, n_mounts: int, specular: float,
    max_range: float,
) -> tuple[list[float], list[float]]:
    """Per transducer, the nearest echo and nearest hit, reduced in Python from
    ``World.ray_cast`` (what the scan computed before it had a kernel of its own)."""
    hits = world.ray_cast(origins, angles, max_range)
    n_rays = len(angles) // n_mounts
    echo, nearest = [], []
    for i in range(n_mounts):
        sl = slice(i * n_rays, (i + 1) * n_rays)
        d, hit, inc = hits.distance[sl], hits.hit[sl], hits.incidence[sl]
        nearest.append(float(d[hit].min()) if hit.any() else math.inf)
        ok = hit & (inc <= specular)
        echo.append(float(d[ok].min()) if ok.any() else math.inf)
    return echo, nearest


@settings(max_examples=examples(40))
@given(x=st.floats(0.4, 11.6), y=st.floats(0.4, 5.6), theta=st.floats(-math.pi, math.pi),
       specular_deg=st.floats(0.0, 90.0), rays=st.integers(1, 9))
def test_scan_echoes_equal_world_ray_cast_bit_for_bit(
    x: float, y: float, theta: float, specular_deg: float, rays: int
) -> None:
    world = World.from_polygons(
        [(0.0, 0.0), (12.0, 0.0), (12.0, 6.0), (0.0, 6.0)],
        [[(3.0, 2.0), (5.0, 2.0), (5.0, 4.0), (3.0, 4.0)]],
    )
    config = SimConfig(specular_angle=math.radians(specular_deg), sonar_rays=rays)
    robot = SimRobot(world, Pose(x, y, theta), config)
    origins, angles = robot._rays()
    # The kernel places the rays at the pose itself: the same numbers as _rays, so the
    # same walk and the same comparisons.
    echo, nearest = robot._echoes()
    ref = _echoes_by_ray_cast(world, origins, angles, len(robot.mounts),
                              config.specular_angle, config.sonar_max_range)
    # The same walk and the same comparisons: equal, not close.
    assert (echo, nearest) == ref


def test_scan_echoes_on_the_office_equal_world_ray_cast() -> None:
    world = World(load_map("office"))
    rng = np.random.default_rng(3)
    b = world.bounds
    lo, hi = np.array([b.xmin, b.ymin]), np.array([b.xmax, b.ymax])
    checked = 0
    while checked < 200:
        x, y = rng.uniform(lo, hi)
        if not world.contains(np.array([x, y])) or world.distance(np.array([x, y])) < 0.3:
            continue
        robot = SimRobot(world, Pose(float(x), float(y), float(rng.uniform(-4.0, 4.0))))
        origins, angles = robot._rays()
        cfg = robot.config
        assert robot._echoes() == _echoes_by_ray_cast(
            world, origins, angles, len(robot.mounts), cfg.specular_angle,
            cfg.sonar_max_range)
        checked += 1


# -- collisions, determinism --------------------------------------------------------------


def test_collision_log_fires_when_driven_into_a_wall() -> None:
    cfg = SimConfig()
    robot = SimRobot(room(), Pose(8.0, 5.0, 0.0), cfg)
    robot.command(0.5, 0.5)
    touched_at = None
    for _ in range(6000):
        robot.step(1e-3)
        if 10.0 - robot.true_pose.x < cfg.r0:
            touched_at = robot.time
            break
    assert touched_at is not None
    run(robot, 0.05)  # pressing on: still the same contact
    assert len(robot.collisions) == 1  # one contact, logged once
    event = robot.collisions[0]
    assert event.time == pytest.approx(touched_at)
    assert cfg.r0 - 0.5 * 1e-3 - 1e-9 <= event.clearance < cfg.r0
    assert robot.in_contact


def test_no_collision_when_clear_and_a_new_event_per_contact() -> None:
    robot = SimRobot(room(), Pose(5.0, 0.5, 0.0))
    robot.command(0.5, 0.5)
    run(robot, 4.0)  # along the wall y = 0 at 0.5 m: clear
    assert robot.collisions == []
    robot2 = SimRobot(room(), Pose(9.6, 5.0, 0.0))
    robot2.command(0.3, 0.3)
    run(robot2, 1.0)
    robot2.command(-0.3, -0.3)
    run(robot2, 3.0)
    robot2.command(0.3, 0.3)
    run(robot2, 3.0)
    assert len(robot2.collisions) == 2


def test_starting_in_contact_is_logged() -> None:
    robot = SimRobot(room(), Pose(0.1, 5.0, 0.0))
    assert len(robot.collisions) == 1
    assert robot.collisions[0].time == 0.0


def _trace(seed: int) -> list[object]:
    cfg = SimConfig(slip_noise=0.005, multipath_prob=0.5)
    robot = SimRobot(room(), Pose(2.0, 2.0, 0.3), cfg, seed=seed,
                     faults=FaultSet(sonar_dropout=0.2))
    out: list[object] = []
    for k in range(30):
        robot.command(0.3 + 0.01 * k, 0.25)
        run(robot, 0.05, dt=0.005)
        out.append(robot.true_pose)
        out.append(robot.sonar_scan())
    return out


def test_deterministic_per_seed() -> None:
    assert _trace(7) == _trace(7)
    assert _trace(7) != _trace(8)


def test_bad_arguments() -> None:
    robot = SimRobot(None, Pose(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        robot.command(math.nan, 0.0)
    with pytest.raises(ValueError, match="dt"):
        robot.step(-1.0)
    with pytest.raises(ValueError, match="half_tread"):
        SimConfig(half_tread=0.0)
    with pytest.raises(ValueError, match="specular_angle"):
        SimConfig(specular_angle=2.0)
    with pytest.raises(ValueError, match="wheel_radius_error"):
        SimConfig(wheel_radius_error=(-1.0, 0.0))
