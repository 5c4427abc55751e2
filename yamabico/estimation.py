"""Pose estimation: wheel odometry and an extended Kalman filter corrected by sonar ranges.

Both parts are plain synchronous code (DEVELOPERS.md, "Pure core, async edge"): feedback in,
estimate out; the control loop owns the clock and the I/O.

Odometry
--------
The encoders report the tread travelled by each wheel [m] (:class:`hal.types.WheelState`).
Between two feedbacks the wheels moved ``d_l`` and ``d_r``; as in thesis VIII.B (8.1, 8.2)
the reference point moved ``delta_s = (d_r + d_l) / 2`` and turned
``delta_theta = (d_r - d_l) / (2 W)``. The step is integrated as the arc of constant
curvature with those two values, which is exact whenever the wheel speeds were constant in
the step and in any case reproduces both wheels' travel: the chord has length
``delta_s sinc(delta_theta / 2)`` and direction ``theta + delta_theta / 2``.

Sonar correction (EKF on x, y, theta)
-------------------------------------
*Prediction.* The state follows the odometry step through the same arc. The step's errors
are modelled as independent, zero-mean and growing with what was travelled (a random walk,
as wheel slip and floor irregularities give)::

    var(delta_s)     = k_s^2 |delta_s|
    var(delta_theta) = k_theta_s^2 |delta_s| + k_theta_theta^2 |delta_theta|

and mapped to the state through the arc's Jacobian (:class:`ProcessNoise` has the
defaults and their reasons).

*Measurement model.* A transducer mounted at ``(m_x, m_y, m_theta)`` in the robot frame
sits, for a state ``(x, y, theta)``, at ``p = (x, y) + R(theta) (m_x, m_y)`` and looks along
``phi = theta + m_theta``. Against a wall on the line ``n . q = n . a`` (``n`` the unit
normal into free space, so the sensor's height over the line ``h = n . (p - a)`` is
positive) a ray of direction ``u(phi)`` meets the line at range::

    r = h / g,    g = -n . u(phi) = cos(incidence)

so ``dr/dp = n / g`` (linear in the position along the normal, independent of it along the
wall) and ``dr/dphi = h (n . u_perp(phi)) / g^2`` with ``u_perp = (-sin phi, cos phi)``.
With ``dp/dtheta = R'(theta) (m_x, m_y)`` and ``dphi/dtheta = 1`` the measurement Jacobian is::

    H = [n_x / g,  n_y / g,  (n / g) . dp/dtheta + h (n . u_perp) / g^2]

A sonar reports the *nearest* echo within its beam, not the range along its axis. For a
beam of half width ``b`` meeting a flat wall at incidence ``i`` the nearest echo travels
along the ray of the beam closest to the normal: the axis turned towards the normal by
``min(i, b)``. That ray (``phi_e``) is used in the formulas above; inside the cone it is the
normal itself, where ``n . u_perp = 0`` and the range is the perpendicular distance ``h``
(and ``phi_e`` does not move with ``theta``, which the vanishing term already accounts for).
``beam_half_width = 0`` gives the plain axis ray.

*Which ranges are used.* The expected range comes from rays cast as
:meth:`planner.world.World.ray_cast` casts them (its walk, compiled with the rest of this
model in :mod:`yamabico.kernels`) at the predicted sensor pose (the axis ray and, for a
beam, both edge rays: the whole beam must fall on one wall line, which rules out
corners, where the echo may come from either wall or from both). A reading is used only
when the expected range lies within ``[w_min, w_max]`` and the incidence on the wall is at
most ``max_incidence``; then its
innovation ``nu = z - r`` is gated on the Mahalanobis distance ``nu^2 / S``,
``S = H P H^T + sigma^2``, against a chi-square threshold with one degree of freedom, which
rejects specular and multipath returns (both come back longer than the wall) and echoes of
things that are not on the map. All readings that pass are fused in one update (the
Joseph form keeps the covariance symmetric positive definite). Each reading is used at most
once: a reading whose stamp is not newer than the last one used from that transducer is
skipped, so a scan delivered again by a slower sonar board is not counted twice. The scan
is taken to be simultaneous with the predicted state.

Units: lengths [m], angles [rad], times [s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hal.types import DriveFeedback, SonarMount, SonarScan
from planner.geometry import Pose, wrap_angle
from planner.world import World
from yamabico.kernels import REASONS, beam_predictions, fuse_readings

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = [
    "CHI2_1DOF_99",
    "Correction",
    "Odometry",
    "OdometryStep",
    "ProcessNoise",
    "RangePrediction",
    "SonarCorrector",
    "arc_step",
    "default_covariance",
]

# 99% quantile of the chi-square distribution with one degree of freedom.
CHI2_1DOF_99 = 6.6349


def _sinc(u: float) -> float:
    """sin(u) / u, exact to rounding near 0."""
    if abs(u) < 1e-4:
        return 1.0 - u * u / 6.0
    return math.sin(u) / u


def _dsinc(u: float) -> float:
    """d/du of sin(u) / u."""
    if abs(u) < 1e-4:
        return -u / 3.0
    return (u * math.cos(u) - math.sin(u)) / (u * u)


def arc_step(pose: Pose, delta_s: float, delta_theta: float) -> Pose:
    """The pose after moving ``delta_s`` [m] along an arc that turns by ``delta_theta`` [rad].

    Parameters
    ----------
    pose
        Pose at the start of the step.
    delta_s
        Signed distance travelled by the reference point [m] (negative backwards).
    delta_theta
        Heading change over the step [rad].

    Returns
    -------
    Pose
        The end pose, heading wrapped to (-pi, pi].
    """
    chord = delta_s * _sinc(0.5 * delta_theta)
    mid = pose.theta + 0.5 * delta_theta
    return Pose(
        pose.x + chord * math.cos(mid),
        pose.y + chord * math.sin(mid),
        wrap_angle(pose.theta + delta_theta),
    )


# ---------------------------------------------------------------------------- odometry


@dataclass(frozen=True, init=False)
class OdometryStep:
    """What the robot did between two wheel feedbacks.

    Parameters
    ----------
    pose
        Dead-reckoned pose after the step.
    delta_s
        Signed distance travelled by the reference point [m].
    delta_theta
        Heading change [rad].
    dt
        Time between the two feedbacks [s]; 0 for the first and for a stale feedback.
    d_left, d_right
        Tread travelled by each wheel over the step [m].
    """

    pose: Pose
    delta_s: float
    delta_theta: float
    dt: float
    d_left: float = 0.0
    d_right: float = 0.0

    def __init__(self, pose: Pose, delta_s: float, delta_theta: float, dt: float,
                 d_left: float = 0.0, d_right: float = 0.0) -> None:
        # The dataclass's own __init__, made every control cycle: a frozen dataclass sets
        # each field through object.__setattr__, and storing into the instance's dict is
        # several times cheaper (tests check it sets exactly the fields).
        d = self.__dict__
        d["pose"] = pose
        d["delta_s"] = delta_s
        d["delta_theta"] = delta_theta
        d["dt"] = dt
        d["d_left"] = d_left
        d["d_right"] = d_right


class Odometry:
    """Dead reckoning from the wheel encoders (exact arc integration per step).

    Parameters
    ----------
    half_tread
        W, half the distance between the wheels [m].
    pose
        Initial pose (the origin by default).

    Notes
    -----
    The first :meth:`update` only records the encoder positions (a zero step). A feedback is
    integrated once both wheels' stamps are newer than the last integrated ones; until then
    the step is zero and nothing is lost, since positions are cumulative. Encoder positions
    are float metres, so there is no wrap-around to handle.
    """

    def __init__(self, half_tread: float, pose: Pose | None = None) -> None:
        if not (math.isfinite(half_tread) and half_tread > 0.0):
            raise ValueError(f"half_tread must be positive and finite, got {half_tread!r}")
        self.half_tread = float(half_tread)
        self._pose = pose if pose is not None else Pose(0.0, 0.0, 0.0)
        # (left position, right position, left stamp, right stamp) of the last integration.
        self._last: tuple[float, float, float, float] | None = None

    @property
    def pose(self) -> Pose:
        """The dead-reckoned pose."""
        return self._pose

    @property
    def initialised(self) -> bool:
        """Whether a feedback has been recorded as the baseline of the next step."""
        return self._last is not None

    def reset(self, pose: Pose) -> None:
        """Set the pose; the encoder baseline is kept, so travel since the last feedback counts."""
        self._pose = Pose(float(pose.x), float(pose.y), wrap_angle(float(pose.theta)))

    def rebase(self) -> None:
        """Forget the encoder baseline: the next feedback initialises again (zero step).

        For when the encoders were zeroed behind our back (a motor controller restarted).
        """
        self._last = None

    def update(self, fb: DriveFeedback) -> OdometryStep:
        """Integrate one feedback of both wheels.

        Parameters
        ----------
        fb
            Latest wheel feedback: positions [m] of tread and stamps [s].

        Returns
        -------
        OdometryStep
            The step since the last integrated feedback and the resulting pose.
        """
        left, right = fb.left, fb.right
        if not (math.isfinite(left.position) and math.isfinite(right.position)
                and math.isfinite(left.stamp) and math.isfinite(right.stamp)):
            for name, value in (("left.position", left.position),
                                ("right.position", right.position),
                                ("left.stamp", left.stamp), ("right.stamp", right.stamp)):
                if not math.isfinite(value):
                    raise ValueError(f"wheel feedback {name} must be finite, got {value!r}")
        if self._last is None:
            self._last = (left.position, right.position, left.stamp, right.stamp)
            return OdometryStep(self._pose, 0.0, 0.0, 0.0)
        pl, pr, tl, tr = self._last
        if not (left.stamp > tl and right.stamp > tr):
            return OdometryStep(self._pose, 0.0, 0.0, 0.0)
        d_l = left.position - pl
        d_r = right.position - pr
        delta_s = 0.5 * (d_r + d_l)
        delta_theta = (d_r - d_l) / (2.0 * self.half_tread)
        # max(stamps) - max(last stamps), in the builtin's order of comparison.
        dt = ((right.stamp if right.stamp > left.stamp else left.stamp)
              - (tr if tr > tl else tl))
        self._last = (left.position, right.position, left.stamp, right.stamp)
        self._pose = arc_step(self._pose, delta_s, delta_theta)
        return OdometryStep(self._pose, delta_s, delta_theta, dt, d_l, d_r)


# ---------------------------------------------------------------------------- EKF


@dataclass(frozen=True, slots=True)
class ProcessNoise:
    """Odometry error growth: variances proportional to the distance travelled and turned.

    ``var(delta_s) = k_s^2 |delta_s|`` and
    ``var(delta_theta) = k_theta_s^2 |delta_s| + k_theta_theta^2 |delta_theta|``.

    Per-wheel slip of ``alpha sqrt(|d|)`` [m] on each wheel (the simulator's model) gives,
    driving forward, ``k_s = alpha / sqrt(2)`` and ``k_theta_s = alpha / (sqrt(2) W)``. The
    defaults correspond to ``alpha ~ 0.014 sqrt(m)``: about 1 cm of distance error and
    1.7 deg of heading error per metre at one sigma (the heading error a 1% wheel-radius
    mismatch gives on a W = 0.165 m robot), plus 1.7 deg per radian turned (wheel scrub).

    Parameters
    ----------
    k_s
        Distance noise [sqrt(m)].
    k_theta_s
        Heading noise per distance travelled [rad / sqrt(m)].
    k_theta_theta
        Heading noise per angle turned [sqrt(rad)].
    """

    k_s: float = 0.01
    k_theta_s: float = 0.03
    k_theta_theta: float = 0.03

    def __post_init__(self) -> None:
        for name in ("k_s", "k_theta_s", "k_theta_theta"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"ProcessNoise.{name} must be >= 0 and finite, got {v!r}")


def default_covariance() -> FloatArray:
    """Initial covariance of a pose given by hand: 5 cm and 2 deg at one sigma."""
    return np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])


@dataclass(frozen=True, slots=True)
class Correction:
    """What one :meth:`SonarCorrector.correct` applied to the state.

    Parameters
    ----------
    dx, dy
        Change of the position estimate [m].
    dtheta
        Change of the heading estimate [rad].
    accepted
        Readings fused.
    rejected
        Readings that qualified (wall within range, small incidence) but failed the gate.
    skipped
        Readings that did not qualify (invalid, stale, no single wall, out of the window).
    """

    dx: float
    dy: float
    dtheta: float
    accepted: int
    rejected: int
    skipped: int = 0


@dataclass(frozen=True, slots=True)
class RangePrediction:
    """The range one transducer should report from a given pose.

    Parameters
    ----------
    index
        Index of the transducer (mount order).
    range
        Expected range [m] (NaN when no single wall is in view).
    jacobian
        Derivative of the range with respect to ``(x, y, theta)`` [1, 1, m/rad] (zeros
        when unusable).
    wall
        Index of the wall in ``world.walls`` (-1 for none).
    incidence
        Angle between the beam axis and the wall normal [rad] (NaN for none).
    reason
        Why the reading cannot be used, ``None`` when it can.
    """

    index: int
    range: float
    jacobian: tuple[float, float, float]
    wall: int
    incidence: float
    reason: str | None

    @property
    def usable(self) -> bool:
        """Whether a reading of this transducer may correct the state."""
        return self.reason is None


class SonarCorrector:
    """An EKF on ``(x, y, theta)`` predicted by odometry and corrected by sonar ranges.

    See the module docstring for the models.

    Parameters
    ----------
    world
        The map the ranges are predicted from.
    mounts
        The transducers in the order of :attr:`hal.types.SonarReading.index`.
    w_min, w_max
        The window of expected ranges that are used [m] (``[sonar]`` of the config).
    sigma_range
        Standard deviation of a range reading [m].
    max_incidence
        Largest angle between beam axis and wall normal of a reading that is used [rad].
    beam_half_width
        Half the beam width [rad]; 0 models the beam as its axis ray.
    gate
        Threshold on the squared Mahalanobis distance of an innovation (chi-square, one
        degree of freedom; the default keeps 99% of the good readings).
    process
        Odometry error growth.
    pose, covariance
        Initial state and its ``(3, 3)`` covariance [m^2, m^2 rad, rad^2]
        (:func:`default_covariance` when omitted).
    """

    def __init__(
        self,
        world: World,
        mounts: Sequence[SonarMount],
        *,
        w_min: float,
        w_max: float,
        sigma_range: float = 0.01,
        max_incidence: float = math.radians(20.0),
        beam_half_width: float = math.radians(7.5),
        gate: float = CHI2_1DOF_99,
        process: ProcessNoise | None = None,
        pose: Pose | None = None,
        covariance: ArrayLike | None = None,
    ) -> None:
        if not (math.isfinite(w_min) and math.isfinite(w_max) and 0.0 <= w_min < w_max):
            raise ValueError(f"need 0 <= w_min < w_max, got w_min={w_min!r}, w_max={w_max!r}")
        if not (math.isfinite(sigma_range) and sigma_range > 0.0):
            raise ValueError(f"sigma_range must be positive, got {sigma_range!r}")
        if not 0.0 <= max_incidence < math.radians(80.0):
            raise ValueError(f"max_incidence must be in [0, 80 deg), got {max_incidence!r}")
        if not 0.0 <= beam_half_width <= math.radians(30.0):
            raise ValueError(f"beam_half_width must be in [0, 30 deg], got {beam_half_width!r}")
        if not (math.isfinite(gate) and gate > 0.0):
            raise ValueError(f"gate must be positive, got {gate!r}")
        if len(mounts) == 0:
            raise ValueError("need at least one sonar mount")
        self.world = world
        self.mounts = tuple(mounts)
        self.w_min = float(w_min)
        self.w_max = float(w_max)
        self.sigma_range = float(sigma_range)
        self.max_incidence = float(max_incidence)
        self.beam_half_width = float(beam_half_width)
        self.gate = float(gate)
        self.process = process if process is not None else ProcessNoise()
        b = self.beam_half_width
        # Each mount's pose on the robot [m, m, rad] and the beam's rays' offsets [rad].
        self._mounts_l: list[tuple[float, float, float]] = [
            (float(mt.x), float(mt.y), float(mt.theta)) for mt in self.mounts]
        self._offsets_l: list[float] = [0.0, -b, b] if b > 0.0 else [0.0]
        # A usable reading has h <= w_max and incidence <= max_incidence; its farthest beam
        # ray (incidence + b) then ends within this range.
        far = min(self.max_incidence + b, math.radians(85.0))
        self._cast_range = self.w_max / math.cos(far) * (1.0 + 1e-9) + 1e-9
        # Each mount's pose on the robot and the beam's offsets, the walls' normals, starts
        # and ends [m]: the arrays of the compiled range model (yamabico.kernels).
        self._mounts_a = np.array(self._mounts_l, dtype=float).reshape(-1, 3)
        self._offsets_a = np.array(self._offsets_l, dtype=float)
        walls = world.walls
        self._walls_a = np.ascontiguousarray(np.stack(
            [walls.normal[:, 0], walls.normal[:, 1], walls.a[:, 0], walls.a[:, 1],
             walls.b[:, 0], walls.b[:, 1]]), dtype=float)
        for arr in (self._mounts_a, self._offsets_a, self._walls_a):
            arr.setflags(write=False)
        self._grid = world.ray_grid.args()
        # What the range model writes: per mount the range, Jacobian, wall, incidence, code.
        n = len(self.mounts)
        self._model_out = (np.empty(n), np.empty((n, 3)), np.empty(n, dtype=np.intp),
                           np.empty(n), np.empty(n, dtype=np.intp))
        self._cov_out = np.empty(9)  # what a correction's fusion writes
        # The state and the covariance's rows as Python floats: they are 3-vectors and
        # 3 x 3 matrices, where numpy's per-call cost is many times the arithmetic.
        self._x: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._pose: Pose | None = None  # the state as a Pose, made when first asked for
        self._P: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        self._last_stamp: list[float] = [-math.inf] * len(self.mounts)
        self.accepted_total = 0
        self.rejected_total = 0
        self.reset(pose if pose is not None else Pose(0.0, 0.0, 0.0), covariance)
        # Compile the range model now (or load it from the cache), so that the first scan
        # of a run on the wall clock does not wait for it.
        self._model(*self._x)

    # ------------------------------------------------------------------ state

    @property
    def pose(self) -> Pose:
        """The estimated pose."""
        pose = self._pose
        if pose is None:
            pose = self._pose = Pose(*self._x)
        return pose

    @property
    def covariance(self) -> FloatArray:
        """A copy of the ``(3, 3)`` covariance of ``(x, y, theta)`` [m^2, m rad, rad^2]."""
        return np.array(self._P, dtype=float).reshape(3, 3)

    def reset(self, pose: Pose, cov: ArrayLike | None = None) -> None:
        """Restart the filter at ``pose`` with covariance ``cov`` (default
        :func:`default_covariance`); the totals and the stamps of used readings are cleared.
        """
        p = np.array(default_covariance() if cov is None else cov, dtype=float)
        if p.shape != (3, 3) or not np.all(np.isfinite(p)):
            raise ValueError(f"covariance must be a finite (3, 3) array, got shape {p.shape}")
        p = 0.5 * (p + p.T)
        if np.min(np.linalg.eigvalsh(p)) < 0.0:
            raise ValueError("covariance must be positive semi-definite")
        values = (pose.x, pose.y, pose.theta)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"pose must be finite, got {pose!r}")
        self._x = (float(pose.x), float(pose.y), wrap_angle(float(pose.theta)))
        self._pose = None
        self._P = tuple(p.reshape(-1).tolist())
        self._last_stamp = [-math.inf] * len(self.mounts)
        self.accepted_total = 0
        self.rejected_total = 0

    # ------------------------------------------------------------------ prediction

    def predict(self, step: OdometryStep) -> None:
        """Move the state by an odometry step and grow the covariance.

        Parameters
        ----------
        step
            The step's ``delta_s`` [m] and ``delta_theta`` [rad] are used; its pose is not
            (the filter integrates its own state).
        """
        ds, dth = float(step.delta_s), float(step.delta_theta)
        if not (math.isfinite(ds) and math.isfinite(dth)):
            raise ValueError(f"odometry step must be finite, got {step!r}")
        if ds == 0.0 and dth == 0.0:
            return
        x, y, theta = self._x
        u = 0.5 * dth
        c = _sinc(u)
        dc = _dsinc(u)
        mid = theta + u
        cm, sm = math.cos(mid), math.sin(mid)
        # F = [[1, 0, f0], [0, 1, f1], [0, 0, 1]]: the end pose's derivative by the start's.
        f0, f1 = -ds * c * sm, ds * c * cm
        # G's columns: derivatives of the end pose by delta_s and delta_theta.
        g00, g01 = c * cm, ds * (0.5 * dc * cm - 0.5 * c * sm)
        g10, g11 = c * sm, ds * (0.5 * dc * sm + 0.5 * c * cm)
        q = self.process
        var_s = q.k_s**2 * abs(ds)
        var_th = q.k_theta_s**2 * abs(ds) + q.k_theta_theta**2 * abs(dth)
        # arc_step's arithmetic, on the values already at hand.
        chord = ds * c
        self._x = (x + chord * cm, y + chord * sm, wrap_angle(theta + dth))
        self._pose = None
        # F P F^T + G diag(var_s, var_th) G^T, written out.
        p00, p01, p02, p10, p11, p12, p20, p21, p22 = self._P
        r00, r01, r02 = p00 + f0 * p20, p01 + f0 * p21, p02 + f0 * p22
        r10, r11, r12 = p10 + f1 * p20, p11 + f1 * p21, p12 + f1 * p22
        a00 = r00 + f0 * r02 + g00 * g00 * var_s + g01 * g01 * var_th
        a01 = r01 + f1 * r02 + g00 * g10 * var_s + g01 * g11 * var_th
        a02 = r02 + g01 * var_th
        a10 = r10 + f0 * r12 + g10 * g00 * var_s + g11 * g01 * var_th
        a11 = r11 + f1 * r12 + g10 * g10 * var_s + g11 * g11 * var_th
        a12 = r12 + g11 * var_th
        a20 = p20 + f0 * p22 + g01 * var_th
        a21 = p21 + f1 * p22 + g11 * var_th
        a22 = p22 + var_th
        o01, o02, o12 = 0.5 * (a01 + a10), 0.5 * (a02 + a20), 0.5 * (a12 + a21)
        self._P = (a00, o01, o02, o01, a11, o12, o02, o12, a22)

    # ------------------------------------------------------------------ measurement model

    def predict_ranges(self, pose: Pose | None = None) -> tuple[RangePrediction, ...]:
        """Expected range, Jacobian and usability of every transducer from ``pose``.

        Parameters
        ----------
        pose
            The robot pose to predict from (the current estimate by default).

        Returns
        -------
        tuple of RangePrediction
            One per mount, in mount order.
        """
        est = self.pose if pose is None else pose
        r, jac, wall, inc, code = self._model(float(est.x), float(est.y), float(est.theta))
        return tuple(
            RangePrediction(i, r[i], (jac[i][0], jac[i][1], jac[i][2]), wall[i], inc[i],
                            REASONS[code[i]])
            for i in range(len(self.mounts))
        )

    def _model(
        self, x: float, y: float, th: float
    ) -> tuple[list[float], list[list[float]], list[int], list[float], list[int]]:
        """The range model of every transducer from pose ``(x, y, th)`` [m, m, rad]: range
        [m], Jacobian rows, wall, incidence [rad] and code (:func:`yamabico.kernels.
        beam_predictions`), as Python values."""
        r, jac, wall, inc, code = self._predict(x, y, th)
        return r.tolist(), jac.tolist(), wall.tolist(), inc.tolist(), code.tolist()

    def _predict(self, x: float, y: float, th: float
                 ) -> tuple[FloatArray, FloatArray, IntArray, FloatArray, IntArray]:
        """:meth:`_model` as the buffers :func:`yamabico.kernels.beam_predictions` wrote
        (the next call overwrites them)."""
        r, jac, wall, inc, code = self._model_out
        beam_predictions(
            x, y, th, self._mounts_a, self._offsets_a, self._cast_range,
            self.beam_half_width, self.max_incidence, self.w_min, self.w_max,
            self._walls_a, r, jac, wall, inc, code, *self._grid)
        return r, jac, wall, inc, code

    # ------------------------------------------------------------------ correction

    def correct(self, scan: SonarScan) -> Correction | None:
        """Fuse the usable readings of a scan.

        Parameters
        ----------
        scan
            The latest reading of every transducer (``reading.index`` is the mount index).

        Returns
        -------
        Correction or None
            What was applied; ``None`` when no reading was accepted (the state is then
            unchanged; rejections still count in :attr:`rejected_total`).
        """
        index: list[int] = []
        ranges: list[float] = []
        skipped = 0
        n_mounts = len(self.mounts)
        last = self._last_stamp
        for rd in scan.readings:
            i = rd.index
            if not (rd.valid and 0 <= i < n_mounts) or not rd.stamp > last[i]:
                skipped += 1
                continue
            last[i] = rd.stamp
            index.append(i)
            ranges.append(rd.range)  # type: ignore[arg-type]  # valid: not None
        if not index:
            return None
        x, y, theta = self._x
        r, jac, _, _, code = self._predict(x, y, theta)
        cov = self._cov_out
        d0, d1, d2, fused, rejected, unusable = fuse_readings(
            np.array(self._P), r, jac, code, np.array(index, dtype=np.intp),
            np.array(ranges, dtype=float), self.sigma_range**2, self.gate, cov)
        skipped += unusable
        self.rejected_total += rejected
        if not fused:
            return None
        self._P = tuple(cov.tolist())
        self._x = (x + d0, y + d1, wrap_angle(theta + d2))
        self._pose = None
        self.accepted_total += fused
        return Correction(d0, d1, d2, fused, rejected, skipped)
