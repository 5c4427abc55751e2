"""The simulated Yamabico-11: PWS kinematics, wheel dynamics, encoders, sonars, collisions.

Kinematics (thesis VIII.B, 8.1 and 8.2): a power-wheeled-steering robot with half tread W
whose wheels' tread speeds are v_l, v_r moves at v = (v_l + v_r) / 2 with curvature
kappa = (v_r - v_l) / (2 W v), so v_l = (1 - W kappa) v and v_r = (1 + W kappa) v.

Modelling choices (the thesis gives no simulator; these are ours):

- Each wheel's controller tracks a velocity target with a first-order lag of time constant
  ``lag_tau`` whose rate is clipped to ``a_wheel_max``. Both are expressed in the
  encoders' frame: the speed the encoder reports (``wheel angular speed * nominal
  radius``). The lag-plus-clip ODE is solved in closed form per step, so the result does not
  depend on the step size.
- Within a step the pose moves along the arc given by each wheel's exact travel over the
  step (constant curvature); this is exact whenever the wheel speeds are constant and
  otherwise matches the wheel travels exactly.
- ``wheel_radius_error`` (relative, per wheel) makes the true travel ``(1 + e)`` times what
  the encoders count; ``slip_noise`` adds a random walk of ``slip_noise * sqrt(|d|)`` [m]
  to each wheel's true travel ``d`` [m] per step, so its statistics do not depend on the
  step size either.
- Encoders count ``encoder_resolution`` metres of nominal travel per count; the reported
  velocity is the controller's (unquantised) estimate of the encoder speed.
- Wheel faults (:class:`~sim_hal.faults.FaultSet`): a stalled motor or a jammed wheel holds
  still (the stall is reported by the controller, the jam is not); a stuck encoder freezes
  the feedback while the wheel turns on; during a slip burst the wheel spins
  ``1 / (1 - slip_ratio)`` times as fast as its controller drives it (encoder speed and
  counts) while the floor moves only as far as the controller meant. Steps are cut at the
  bursts' edges, so the result does not depend on the step size.
- Sonars: ``sonar_rays`` rays spread evenly across the full beam width ``sonar_cone``
  from each transducer; the nearest echo wins. A ray meeting its wall at an incidence
  (angle from the wall normal) above ``specular_angle`` reflects away: no echo from that
  ray. When every ray in range was specular, the reading is NO_ECHO, or with probability
  ``multipath_prob`` a wrong, longer range (the echo came back over a second wall).
  Nothing within ``sonar_max_range`` gives OUT_OF_RANGE. Valid ranges carry Gaussian noise
  of ``sonar_noise`` [m]; ``FaultSet.sonar_dropout`` drops readings (NO_ECHO).
- A collision is any moment the true centre comes closer than ``r0`` to a wall
  (``world.distance(p) < r0``); each entry into contact is logged once. Clearance is
  checked lazily: after a check at distance d the centre cannot touch before it travelled
  d - r0, so the world is asked again only then (exact, and cheap away from walls).

Everything random comes from one ``numpy.random.Generator`` seeded by ``seed``, so a run
is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hal.types import (
    SonarMount,
    SonarReading,
    SonarScan,
    SonarStatus,
    WheelState,
    yamabico11_sonars,
)
from planner.geometry import Pose, wrap_angle
from planner.world import RayGrid
from sim_hal.faults import FaultSet
from sim_hal.kernels import (
    READ_NO_ECHO,
    READ_OK,
    READ_OUT_OF_RANGE,
    classify_readings,
    scan_echoes,
)
from sim_hal.kernels import warm_up as warm_up_scan

FloatArray = NDArray[np.float64]

#: The status of each of :func:`sim_hal.kernels.classify_readings`'s codes.
_STATUSES: tuple[SonarStatus, ...] = tuple(
    {READ_OK: SonarStatus.OK, READ_NO_ECHO: SonarStatus.NO_ECHO,
     READ_OUT_OF_RANGE: SonarStatus.OUT_OF_RANGE}[c] for c in range(3))

__all__ = [
    "YAMABICO11_SONARS",
    "CollisionEvent",
    "SimConfig",
    "SimRobot",
    "WorldLike",
    "yamabico11_sonars",
]


class WorldLike(Protocol):
    """The part of ``planner.world.World`` the simulation uses."""

    def distance(self, points: ArrayLike) -> FloatArray:
        """Distance from each point ``(..., 2)`` to the nearest wall segment [m]."""
        ...

    @property
    def ray_grid(self) -> RayGrid:
        """The wall grid the sonars' rays walk (``World.ray_cast``'s walk)."""
        ...


YAMABICO11_SONARS: tuple[SonarMount, ...] = yamabico11_sonars()


@dataclass(frozen=True)
class SimConfig:
    """Parameters of the simulated robot; the defaults resemble Yamabico-11.

    Parameters
    ----------
    half_tread
        W, half the distance between the wheels [m].
    wheel_radius
        Nominal wheel radius [m] (for backends that talk in wheel turns).
    a_wheel_max
        Largest wheel acceleration the motor controllers produce [m/s^2].
    lag_tau
        Time constant of each wheel's velocity response [s].
    wheel_radius_error
        Relative error (left, right) of the true wheel radius against the nominal one.
    slip_noise
        Slip random walk of each wheel per square root of travel [sqrt(m)].
    encoder_resolution
        Nominal tread travel per encoder count [m].
    v_wheel_max
        Largest wheel speed the motors reach; targets are clipped to it [m/s].
    sonar_max_range
        Largest range a sonar reports [m].
    sonar_noise
        Standard deviation of a valid range [m].
    sonar_cone
        Full beam width of a transducer [rad].
    sonar_rays
        Rays traced across the beam.
    specular_angle
        Largest incidence (from the wall normal) that still echoes back [rad].
    multipath_prob
        Probability that an all-specular beam reports a wrong, longer range.
    multipath_extra
        The wrong range is the true one times ``1 + U(lo, hi)``.
    r0
        Radius of the robot's disc for the collision log [m].
    sonar_mount_radius
        Radius of the circle the transducers sit on [m].
    """

    half_tread: float = 0.165
    wheel_radius: float = 0.05
    a_wheel_max: float = 1.0
    lag_tau: float = 0.03
    wheel_radius_error: tuple[float, float] = (0.0, 0.0)
    slip_noise: float = 0.0
    encoder_resolution: float = 1e-4
    v_wheel_max: float = 1.5
    sonar_max_range: float = 3.0
    sonar_noise: float = 0.005
    sonar_cone: float = math.radians(15.0)
    sonar_rays: int = 5
    specular_angle: float = math.radians(40.0)
    multipath_prob: float = 0.3
    multipath_extra: tuple[float, float] = (0.3, 1.0)
    r0: float = 0.2
    sonar_mount_radius: float = 0.15

    def __post_init__(self) -> None:
        positive = ("half_tread", "wheel_radius", "a_wheel_max", "encoder_resolution",
                    "v_wheel_max", "sonar_max_range", "r0", "sonar_mount_radius")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"SimConfig.{name} must be positive and finite, got {v!r}")
        for name in ("lag_tau", "slip_noise", "sonar_noise", "sonar_cone"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"SimConfig.{name} must be >= 0 and finite, got {v!r}")
        if not 0.0 <= self.specular_angle <= math.pi / 2:
            raise ValueError(
                f"SimConfig.specular_angle must be in [0, pi/2], got {self.specular_angle!r}"
            )
        if not 0.0 <= self.multipath_prob <= 1.0:
            raise ValueError(
                f"SimConfig.multipath_prob must be in [0, 1], got {self.multipath_prob!r}"
            )
        if self.sonar_rays < 1:
            raise ValueError(f"SimConfig.sonar_rays must be >= 1, got {self.sonar_rays!r}")
        lo, hi = self.multipath_extra
        if not 0.0 <= lo <= hi:
            raise ValueError(
                f"SimConfig.multipath_extra must be 0 <= lo <= hi, got {self.multipath_extra!r}"
            )
        if len(self.wheel_radius_error) != 2 or any(e <= -1.0 for e in self.wheel_radius_error):
            raise ValueError(
                f"SimConfig.wheel_radius_error must be two relative errors > -1, got"
                f" {self.wheel_radius_error!r}"
            )


@dataclass(frozen=True, slots=True)
class CollisionEvent:
    """The true disc came within r0 of a wall.

    Parameters
    ----------
    time
        Simulated time contact began [s].
    pose
        True pose at that moment.
    clearance
        Distance from the centre to the nearest wall then [m] (below r0).
    """

    time: float
    pose: Pose
    clearance: float


@dataclass(slots=True)
class _Wheel:
    """One wheel: controller target, encoder-frame speed, true and counted travel."""

    radius_gain: float  # true travel per unit of encoder-frame travel (1 + error)
    target: float = 0.0
    speed: float = 0.0  # encoder-frame speed [m/s]
    counted: float = 0.0  # encoder-frame travel since zero [m] (before quantisation)
    frozen_at: float | None = None  # counted travel when the encoder got stuck
    spin: float = 1.0  # encoder turning per unit of driven travel (> 1 while slipping)


def _clip(x: float, bound: float) -> float:
    """``min(bound, max(-bound, x))``, in the builtins' order of comparison."""
    if not x > -bound:
        x = -bound
    return x if x < bound else bound


def _lag_step(u: float, target: float, dt: float, a_max: float, tau: float) -> tuple[float, float]:
    """Exact solution of du/dt = clip((target - u) / tau, -a_max, a_max) over ``dt``.

    Returns the speed at the end [m/s] and the travel over the step [m].
    """
    err = target - u
    if err == 0.0:
        return u, u * dt
    sign = 1.0 if err > 0.0 else -1.0
    ramp_until = abs(err) - a_max * tau  # error left when the clip stops binding
    t_ramp = ramp_until / a_max if ramp_until > 0.0 else 0.0
    if dt <= t_ramp:
        return u + sign * a_max * dt, u * dt + 0.5 * sign * a_max * dt * dt
    travel = u * t_ramp + 0.5 * sign * a_max * t_ramp * t_ramp
    e1 = err - sign * a_max * t_ramp  # |e1| <= a_max * tau: the lag governs from here
    rest = dt - t_ramp
    if tau == 0.0:
        return target, travel + target * rest
    decay = math.exp(-rest / tau)
    travel += target * rest - e1 * tau * (1.0 - decay)
    left = e1 * decay
    # Below this the lag is over for any purpose; snapping lets the runner take long steps.
    if abs(left) < 1e-12:
        return target, travel
    return target - left, travel


class SimRobot:
    """A simulated PWS robot in a world, stepped explicitly.

    Parameters
    ----------
    world
        The walls (``planner.world.World`` or anything with its ``distance`` and
        ``ray_grid``); ``None`` for an empty plane (no echoes, no collisions).
    start
        True initial pose.
    config
        Robot parameters.
    seed
        Seed of the random generator (slip, sonar noise, multipath, dropouts).
    faults
        Injected faults; mutable, read at every step and scan.
    """

    def __init__(
        self,
        world: WorldLike | None,
        start: Pose,
        config: SimConfig | None = None,
        seed: int = 0,
        faults: FaultSet | None = None,
    ) -> None:
        self.config = config if config is not None else SimConfig()
        self.world = world
        self.faults = faults if faults is not None else FaultSet()
        self.mounts: tuple[SonarMount, ...] = yamabico11_sonars(self.config.sonar_mount_radius)
        self.time = 0.0
        self.collisions: list[CollisionEvent] = []
        self._rng = np.random.default_rng(seed)
        self._x, self._y, self._theta = float(start.x), float(start.y), float(start.theta)
        e_l, e_r = self.config.wheel_radius_error
        self._left = _Wheel(1.0 + e_l)
        self._right = _Wheel(1.0 + e_r)
        self._wheels = (("left", self._left), ("right", self._right))
        self._in_contact = False
        # Slip bursts: whether one is on, and the time left until the next edge [s].
        self._slip: tuple[bool, float] | None = None
        self._wall_cache: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._clear_budget = 0.0  # travel left before the clearance must be checked again
        half = 0.5 * self.config.sonar_cone
        n = self.config.sonar_rays
        offsets = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
        self._ray_mount = np.repeat(np.arange(len(self.mounts)), n)
        self._ray_offsets = np.tile(offsets, len(self.mounts))
        m = np.array([[mt.x, mt.y, mt.theta] for mt in self.mounts], dtype=float)
        # Per ray: its transducer's position in the robot frame and its direction there.
        self._ray_mount_xy = m[self._ray_mount, :2]
        self._ray_base_angle = m[self._ray_mount, 2] + self._ray_offsets
        # The kernels' outputs, kept from scan to scan.
        self._echo_out = np.empty(len(self.mounts))
        self._nearest_out = np.empty(len(self.mounts))
        self._range_out = np.empty(len(self.mounts))
        self._code_out = np.empty(len(self.mounts), dtype=np.intp)
        self._check_clearance()
        if world is not None:
            # Compile the scan's kernels now (or load them from the cache), so that the
            # first scan of a run on the wall clock does not wait for them.
            warm_up_scan()

    @classmethod
    def from_options(
        cls,
        world: WorldLike | None = None,
        start: Pose | None = None,
        config: SimConfig | None = None,
        seed: int = 0,
        faults: FaultSet | str | None = None,
    ) -> SimRobot:
        """The robot a simulated backend makes from its keyword options.

        As the constructor, but ``start`` defaults to the origin and ``faults`` may be the
        text :meth:`FaultSet.parse` reads (as backend options on a command line are).
        """
        fs = FaultSet.parse(faults) if isinstance(faults, str) else faults
        return cls(world, start if start is not None else Pose(0.0, 0.0, 0.0), config, seed, fs)

    # -- commands ----------------------------------------------------------------------

    def command(self, left: float, right: float) -> None:
        """Set the wheel velocity targets [m/s] (clipped to ``v_wheel_max``)."""
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"wheel targets must be finite, got ({left!r}, {right!r})")
        vmax = self.config.v_wheel_max
        self._left.target = _clip(float(left), vmax)
        self._right.target = _clip(float(right), vmax)

    def stop(self) -> None:
        """Set both targets to zero; the wheels decelerate at most at ``a_wheel_max``."""
        self._left.target = 0.0
        self._right.target = 0.0

    def steady_horizon(self) -> float:
        """How long [s] one :meth:`step` may be without losing anything.

        While both wheels run at their targets (or a stalled motor holds still) the motion
        over a step is one exact arc, so a long step is as good as many short ones. It is
        cut where the clearance has to be checked again, so collisions are logged in time.
        Zero when the wheels are changing speed.
        """
        held = self._held_wheels()
        for name, w in self._wheels:
            if w.speed != w.target and name not in held:
                return 0.0
        if self._in_contact:
            return 0.0
        v = max(abs(self._left.speed) * self._left.radius_gain,
                abs(self._right.speed) * self._right.radius_gain)
        horizon = math.inf if v == 0.0 else max(self._clear_budget, 0.0) / v
        edge = self._next_slip_edge()
        return horizon if edge is None else min(horizon, edge)

    def _held_wheels(self) -> tuple[str | None, ...]:
        """The wheels that cannot turn: a stalled motor, a jammed wheel."""
        return self.faults.motor_stall, self.faults.wheel_jam

    def _slip_phase(self) -> tuple[bool, float] | None:
        """Whether a slip burst is on now and the time left until its next edge [s].

        ``None`` without the slip fault. The phase is kept as the time left in it rather
        than taken modulo the period, so no rounding can leave a step of a few ulps at an
        edge.
        """
        f = self.faults
        if f.wheel_slip is None:
            self._slip = None
            return None
        if self._slip is None:
            self._slip = (True, f.slip_burst)
        on, left = self._slip
        while left <= 1e-12:
            on = not on
            left += f.slip_burst if on else f.slip_every - f.slip_burst
        self._slip = (on, left)
        return self._slip

    def _next_slip_edge(self) -> float | None:
        phase = self._slip_phase()
        return None if phase is None else phase[1]

    @property
    def targets(self) -> tuple[float, float]:
        """Current (left, right) velocity targets [m/s]."""
        return self._left.target, self._right.target

    # -- physics -----------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """Advance the physics by ``dt`` [s]."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"step needs a finite dt >= 0, got {dt!r}")
        while dt > 0.0:
            phase = self._slip_phase()
            if phase is None:
                self._step(dt, None)
                return
            slipping, left = phase
            part = min(dt, left)
            self._step(part, self.faults.wheel_slip if slipping else None)
            self._slip = (slipping, left - part)
            dt -= part

    def _step(self, dt: float, slipping: str | None) -> None:
        """One step of ``dt`` [s] within which no slip burst begins or ends."""
        cfg = self.config
        held = self._held_wheels()
        travels = []
        for name, w in self._wheels:
            if name in held:
                # A stalled motor's rotor or a jammed wheel is held: no speed, no travel.
                w.speed, driven = 0.0, 0.0
            else:
                w.speed, driven = _lag_step(w.speed, w.target, dt, cfg.a_wheel_max, cfg.lag_tau)
            w.spin = 1.0 / (1.0 - self.faults.slip_ratio) if slipping == name else 1.0
            w.counted += driven * w.spin
            true = driven * w.radius_gain
            if cfg.slip_noise > 0.0 and true != 0.0:
                true += cfg.slip_noise * math.sqrt(abs(true)) * float(self._rng.standard_normal())
            travels.append(true)
        d_l, d_r = travels
        ds = 0.5 * (d_l + d_r)
        dtheta = (d_r - d_l) / (2.0 * cfg.half_tread)
        if abs(dtheta) < 1e-9:
            mid = self._theta + 0.5 * dtheta
            self._x += ds * math.cos(mid)
            self._y += ds * math.sin(mid)
        else:
            r = ds / dtheta
            self._x += r * (math.sin(self._theta + dtheta) - math.sin(self._theta))
            self._y -= r * (math.cos(self._theta + dtheta) - math.cos(self._theta))
        self._theta = wrap_angle(self._theta + dtheta)
        self.time += dt
        if self.faults.stuck_encoder is not None or self._left.frozen_at is not None \
                or self._right.frozen_at is not None:
            self._track_encoder_faults()
        # The centre moved at most the arc length |ds| (a chord is never longer).
        self._clear_budget -= abs(ds)
        if self._clear_budget <= 0.0 or self._in_contact:
            self._check_clearance()

    def _track_encoder_faults(self) -> None:
        stuck = self.faults.stuck_encoder
        for name, w in self._wheels:
            if stuck == name:
                if w.frozen_at is None:
                    w.frozen_at = w.counted
            elif w.frozen_at is not None:
                # The encoder works again but lost the counts while stuck, as a real one does.
                w.counted = w.frozen_at
                w.frozen_at = None

    def _check_clearance(self) -> None:
        if self.world is None:
            self._clear_budget = math.inf
            return
        d = float(np.asarray(self.world.distance(np.array([self._x, self._y]))).reshape(-1)[0])
        r0 = self.config.r0
        if d < r0:
            if not self._in_contact:
                self.collisions.append(CollisionEvent(self.time, self.true_pose, d))
            self._in_contact = True
            self._clear_budget = 0.0
        else:
            self._in_contact = False
            self._clear_budget = d - r0

    # -- observation -------------------------------------------------------------------

    @property
    def true_pose(self) -> Pose:
        """Ground-truth pose of the robot."""
        return Pose(self._x, self._y, self._theta)

    @property
    def in_contact(self) -> bool:
        """Whether the true disc is within r0 of a wall now."""
        return self._in_contact

    def true_speeds(self) -> tuple[float, float]:
        """True tread speeds (left, right) [m/s], radius errors included, slip excluded."""
        return (self._left.speed * self._left.radius_gain,
                self._right.speed * self._right.radius_gain)

    def wheel_state(self) -> tuple[WheelState, WheelState]:
        """Encoder feedback (left, right): quantised position [m], speed [m/s], stamp [s].

        A stuck encoder reports a frozen position and zero speed; a slipping wheel reports
        its spinning.
        """
        res = self.config.encoder_resolution
        now = self.time
        left, right = self._left, self._right
        return (
            WheelState(round(left.frozen_at / res) * res, 0.0, now)
            if left.frozen_at is not None
            else WheelState(round(left.counted / res) * res, left.speed * left.spin, now),
            WheelState(round(right.frozen_at / res) * res, 0.0, now)
            if right.frozen_at is not None
            else WheelState(round(right.counted / res) * res, right.speed * right.spin, now),
        )

    def controller_faults(self) -> tuple[str | None, str | None]:
        """Fault each motor controller reports (left, right); ``None`` when healthy."""
        stall = self.faults.motor_stall
        return (
            "motor stalled" if stall == "left" else None,
            "motor stalled" if stall == "right" else None,
        )

    def _rays(self) -> tuple[FloatArray, FloatArray]:
        """Every transducer's rays from the true pose: origins ``(M, 2)`` [m], angles [rad].

        What :meth:`_echoes` casts, in the same arithmetic (its kernel turns the mounts by
        the heading and adds the position ray by ray).
        """
        c, s = math.cos(self._theta), math.sin(self._theta)
        mx, my = self._ray_mount_xy[:, 0], self._ray_mount_xy[:, 1]
        origins = np.column_stack([(mx * c - my * s) + self._x, (mx * s + my * c) + self._y])
        return origins, self._ray_base_angle + self._theta

    def _echo_arrays(self) -> tuple[FloatArray, FloatArray]:
        """Per transducer, the nearest echo and the nearest hit of its rays from the true
        pose [m] (inf for none), against the world's walls
        (:func:`sim_hal.kernels.scan_echoes`), in buffers the next scan overwrites."""
        world = self.world
        assert world is not None
        cfg = self.config
        echo, nearest = self._echo_out, self._nearest_out
        scan_echoes(self._ray_mount_xy, self._ray_base_angle, self._x, self._y,
                    self._theta, len(self.mounts), cfg.specular_angle, cfg.sonar_max_range,
                    echo, nearest, *world.ray_grid.args())
        return echo, nearest

    def _echoes(self) -> tuple[list[float], list[float]]:
        """:meth:`_echo_arrays` as lists."""
        echo, nearest = self._echo_arrays()
        return echo.tolist(), nearest.tolist()

    def sonar_scan(self) -> SonarScan:
        """One reading per transducer, in mount order, stamped with the current time."""
        cfg = self.config
        n_mounts = len(self.mounts)
        if self.world is None:
            return SonarScan(tuple(
                SonarReading(i, None, SonarStatus.OUT_OF_RANGE, self.time) for i in range(n_mounts)
            ))
        echo, nearest = self._echo_arrays()
        # Draw every random number every scan, so one fault or config change does not shift
        # the random stream of everything after it: per transducer a dropout, a multipath
        # and an extra-path draw (the stream of a (3, n) array, row by row) and a noise.
        lo, hi = cfg.multipath_extra
        rng, code = self._range_out, self._code_out
        classify_readings(echo, nearest, self._rng.random(3 * n_mounts),
                          self._rng.standard_normal(n_mounts), self.faults.sonar_dropout,
                          cfg.multipath_prob, lo, hi, cfg.sonar_noise, cfg.sonar_max_range,
                          rng, code)
        now = self.time
        statuses, ok = _STATUSES, READ_OK
        return SonarScan(tuple([
            SonarReading(i, r if c == ok else None, statuses[c], now)
            for i, (r, c) in enumerate(zip(rng.tolist(), code.tolist(), strict=True))
        ]))

