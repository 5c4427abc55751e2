"""Kanayama's stable tracking law (Kanayama, Kimura, Miyazaki, Noguchi 1990).

The error of the estimated pose ``est`` against the reference ``ref`` in the robot's frame
is ``e = R(-theta) (ref - est)``::

    e_x     =  cos(theta) (x_r - x) + sin(theta) (y_r - y)
    e_y     = -sin(theta) (x_r - x) + cos(theta) (y_r - y)
    e_theta =  wrap(theta_r - theta)

and the command is

    v     = v_r cos(e_theta) + K_x e_x
    omega = omega_r + v_r K_y e_y + |v_r| K_theta sin(e_theta)

For ``v_r >= 0`` this is Kanayama's law ``omega = omega_r + v_r (K_y e_y + K_theta sin
e_theta)``, stable for ``v_r > 0`` with the Lyapunov function
``V = (e_x^2 + e_y^2) / 2 + (1 - cos e_theta) / K_y``.

Backward motion (``v_r < 0``): the law is applied to the *flipped* robot, whose heading is
``theta + pi``, which drives forward at ``-v_r > 0`` with the same angular velocity. Flipping
both the robot and the reference negates ``e_x`` and ``e_y`` and keeps ``e_theta``; the
forward law for the flipped robot, turned back, gives ``v = v_r cos e_theta + K_x e_x``
(unchanged) and ``omega = omega_r + v_r K_y e_y - v_r K_theta sin e_theta``, i.e. the
heading term uses ``|v_r|``. The naive formula (``v_r`` in the heading term) is unstable
backwards.

At ``v_r = 0`` (the stops of a trajectory) only the along-track error is corrected; a
disc robot at rest cannot remove a lateral error without moving.

Settling at a stop
------------------
Kanayama's law steers through ``v_r``: once the reference stands still (a stop between
pieces, or the goal) a heading error left by a short or sharp last piece stays where it
is. :class:`SettleController` finishes the job the way a differential-drive robot can:
it turns on the spot, ``omega = clip(k_theta e_theta, omega_max)``, and nudges along its
own heading, ``v = clip(k_x e_x, v_max)``, until ``|e_theta| <= heading_tol`` and
``|e_x| <= along_tol`` with the wheels still, or until a time cap. Neither motion can
increase the distance to the target (a turn on the spot does not move the centre, and a
move by ``e_x`` along the heading ends at the foot of the perpendicular from the target),
and a disc turning on the spot sweeps no new ground, so settling is collision-free. What
it cannot remove is the lateral error ``e_y`` in the target's frame; the caller decides
what is close enough (the daemon's goal tolerances) and says so when it is not.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from planner.geometry import Pose, wrap_angle
from yamabico.config import DaemonConfig
from yamabico.trajectory import RefPoint


@dataclass(frozen=True, slots=True)
class Twist:
    """A velocity command of the robot.

    Attributes
    ----------
    v
        Signed forward speed [m/s], negative backwards.
    omega
        Angular velocity [rad/s], counter-clockwise positive.
    """

    v: float
    omega: float


@dataclass(frozen=True, slots=True)
class TrackingError:
    """The reference minus the estimate in the robot's frame.

    Attributes
    ----------
    x
        Along the robot's heading [m].
    y
        To the robot's left [m].
    theta
        Heading error ``wrap(theta_r - theta)`` [rad].
    """

    x: float
    y: float
    theta: float


def tracking_error(ref: RefPoint | Pose, est: Pose) -> TrackingError:
    """``e = R(-theta) (ref - est)``, the reference seen from the estimated pose."""
    c, s = math.cos(est.theta), math.sin(est.theta)
    dx, dy = ref.x - est.x, ref.y - est.y
    return TrackingError(c * dx + s * dy, -s * dx + c * dy, wrap_angle(ref.theta - est.theta))


class KanayamaTracker:
    """Kanayama's tracking law, stable forwards and backwards (module docstring).

    Parameters
    ----------
    k_x
        Along-track gain [1/s].
    k_y
        Cross-track gain [1/m^2].
    k_theta
        Heading gain [1/m]. Kanayama's critical damping is ``k_theta = 2 sqrt(k_y)``.
    """

    def __init__(self, k_x: float, k_y: float, k_theta: float) -> None:
        for name, value in (("k_x", k_x), ("k_y", k_y), ("k_theta", k_theta)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        self.k_x = float(k_x)
        self.k_y = float(k_y)
        self.k_theta = float(k_theta)

    @classmethod
    def from_config(cls, cfg: DaemonConfig) -> KanayamaTracker:
        """The tracker with the gains of ``[control]``."""
        c = cfg.control
        return cls(c.k_x, c.k_y, c.k_theta)

    def command(self, ref: RefPoint, est: Pose) -> Twist:
        """The velocity command that brings ``est`` onto ``ref``.

        Parameters
        ----------
        ref
            Reference point (pose, signed ``v`` [m/s], ``omega`` [rad/s]).
        est
            Estimated pose of the robot.
        """
        # tracking_error(ref, est), written out: this runs every cycle.
        c, s = math.cos(est.theta), math.sin(est.theta)
        dx, dy = ref.x - est.x, ref.y - est.y
        e_x = c * dx + s * dy
        e_y = -s * dx + c * dy
        e_theta = wrap_angle(ref.theta - est.theta)
        v_r = ref.v
        v = v_r * math.cos(e_theta) + self.k_x * e_x
        omega = ref.omega + v_r * self.k_y * e_y + abs(v_r) * self.k_theta * math.sin(e_theta)
        return Twist(v, omega)


class SettleStatus(enum.Enum):
    """Where a settle phase stands."""

    #: Still correcting (or braking after the last correction).
    SETTLING = "settling"
    #: Within the tolerances with the wheels still.
    SETTLED = "settled"
    #: The time cap ran out first.
    TIMED_OUT = "timed out"


@dataclass(frozen=True, slots=True)
class SettleStep:
    """One cycle of a settle phase.

    Attributes
    ----------
    twist
        The command [m/s], [rad/s] (zero once within the tolerances or timed out).
    status
        Whether the phase goes on.
    error
        The target seen from the estimate (:func:`tracking_error`).
    """

    twist: Twist
    status: SettleStatus
    error: TrackingError


def _clip(x: float, bound: float) -> float:
    return min(max(x, -bound), bound)


@dataclass(frozen=True)
class SettleController:
    """Turn on the spot and nudge along the heading onto a target pose at rest.

    See the module docstring. Plain synchronous code: the target, the estimate and the
    time spent so far in, a twist out; the caller passes it through the wheel-velocity
    limiter like any other command.

    Parameters
    ----------
    k_theta
        Heading gain [1/s].
    k_x
        Along-heading gain [1/s].
    omega_max
        Largest turn rate [rad/s].
    v_max
        Largest nudging speed [m/s].
    heading_tol
        Heading error [rad] within which the heading counts as reached.
    along_tol
        Along-heading error [m] within which the position counts as reached (the lateral
        error is not the controller's to remove).
    still_speed
        Wheel speed [m/s] below which the wheels count as still.
    """

    k_theta: float = 4.0
    k_x: float = 2.0
    omega_max: float = 0.6
    v_max: float = 0.05
    heading_tol: float = math.radians(0.25)
    along_tol: float = 0.002
    still_speed: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("k_theta", "k_x", "omega_max", "v_max", "heading_tol", "along_tol",
                     "still_speed"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")

    def within(self, e: TrackingError) -> bool:
        """Whether an error is within the heading and along-heading tolerances."""
        return abs(e.theta) <= self.heading_tol and abs(e.x) <= self.along_tol

    def command(self, target: Pose, est: Pose) -> Twist:
        """The bounded turn-and-nudge command towards ``target`` (no tolerance applied)."""
        return self._twist(tracking_error(target, est))

    def _twist(self, e: TrackingError) -> Twist:
        return Twist(_clip(self.k_x * e.x, self.v_max),
                     _clip(self.k_theta * e.theta, self.omega_max))

    def step(
        self, target: Pose, est: Pose, *, elapsed: float, timeout: float, wheels: float
    ) -> SettleStep:
        """One cycle of the settle phase.

        Parameters
        ----------
        target
            The pose to settle on (the reference's stop, or the goal).
        est
            The estimated pose.
        elapsed
            Time since the phase began [s].
        timeout
            The phase's time cap [s].
        wheels
            The largest wheel speed commanded in the previous cycle [m/s] (``0`` when
            unknown): the phase ends only with the wheels still.
        """
        e = tracking_error(target, est)
        zero = Twist(0.0, 0.0)
        if self.within(e):
            # Let the limiter brake to a stop before declaring the pose reached.
            done = abs(wheels) < self.still_speed
            return SettleStep(zero, SettleStatus.SETTLED if done else SettleStatus.SETTLING, e)
        if elapsed >= timeout:
            return SettleStep(zero, SettleStatus.TIMED_OUT, e)
        return SettleStep(self._twist(e), SettleStatus.SETTLING, e)


__all__ = [
    "KanayamaTracker",
    "SettleController",
    "SettleStatus",
    "SettleStep",
    "TrackingError",
    "Twist",
    "tracking_error",
]
