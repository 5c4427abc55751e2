"""The pieces the daemon's update step is made of, as the small contracts it needs.

:class:`Components` holds the pure-core pieces of one cycle (odometry, the sonar EKF, the
tracking law, the wheel limiter, the reference generator, the settler); each is typed by
the protocol of what the daemon calls on it, so that tests inject fakes. The query planner
is either an object with ``plan(start, goal)`` (:class:`QueryPlannerLike`) or such a
function (:data:`PlanFunction`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from hal.base import Sonars
from hal.types import DriveFeedback, SonarScan, WheelSetpoint
from planner.curves import Path
from planner.geometry import Pose
from planner.query import Plan
from yamabico.config import DaemonConfig
from yamabico.core import (
    KanayamaTracker,
    RefPoint,
    SpeedProfileLimits,
    Trajectory,
    Twist,
    WheelLimiter,
)
from yamabico.estimation import Correction, Odometry, OdometryStep, SonarCorrector
from yamabico.tracking import SettleController

__all__ = [
    "Components",
    "CorrectorLike",
    "LimiterLike",
    "OdometryLike",
    "PlanFunction",
    "QueryPlannerLike",
    "TrackerLike",
    "TrajectoryFactory",
    "TrajectoryLike",
]


@runtime_checkable
class QueryPlannerLike(Protocol):
    """Anything with ``plan(start, goal) -> Plan`` (the query planner)."""

    def plan(self, start: Pose, goal: Pose) -> Plan:
        """Plan from ``start`` to ``goal``."""
        ...


PlanFunction = Callable[[Pose, Pose], Plan]
"""A planner as a plain function ``(start, goal) -> Plan``."""


class OdometryLike(Protocol):
    """Dead reckoning from the wheel encoders (see :class:`yamabico.estimation.Odometry`)."""

    def reset(self, pose: Pose) -> None:
        """Restart from ``pose``."""
        ...

    def update(self, fb: DriveFeedback) -> OdometryStep:
        """Integrate new feedback."""
        ...


class CorrectorLike(Protocol):
    """The EKF with sonar correction (see :class:`yamabico.estimation.SonarCorrector`)."""

    def reset(self, pose: Pose, cov: Any = None) -> None:
        """Restart from ``pose`` with covariance ``cov``."""
        ...

    def predict(self, step: OdometryStep) -> None:
        """Propagate with one odometry step."""
        ...

    def correct(self, scan: SonarScan) -> Correction | None:
        """Fuse a scan; the correction applied, ``None`` if none."""
        ...

    @property
    def pose(self) -> Pose:
        """Current estimate."""
        ...

    @property
    def accepted_total(self) -> int:
        """Readings fused so far (the plausibility check's evidence)."""
        ...

    @property
    def rejected_total(self) -> int:
        """Readings that qualified but failed the gate so far."""
        ...


class TrackerLike(Protocol):
    """A tracking law (see :class:`yamabico.core.KanayamaTracker`)."""

    def command(self, ref: RefPoint, est: Pose) -> Twist:
        """Twist that brings ``est`` onto ``ref``."""
        ...


class LimiterLike(Protocol):
    """The wheel-velocity limiter (see :class:`yamabico.core.WheelLimiter`)."""

    def limit(self, cmd: Twist, dt: float) -> WheelSetpoint:
        """Wheel setpoints for ``cmd`` within the limits, ``dt`` [s] after the last call."""
        ...

    def reset(self) -> None:
        """Forget the previous output (the wheels are known to stand still)."""
        ...


class TrajectoryLike(Protocol):
    """A time-parameterised reference (see :class:`yamabico.core.Trajectory`)."""

    @property
    def duration(self) -> float:
        """Duration [s]."""
        ...

    def at(self, t: float) -> RefPoint:
        """Reference at ``t`` [s] (clamped)."""
        ...

    @property
    def end(self) -> RefPoint:
        """The last reference point."""
        ...

    @property
    def stop_times(self) -> tuple[float, ...]:
        """Times [s] of the stops between pieces (start and end excluded), ascending."""
        ...


TrajectoryFactory = Callable[[Path], TrajectoryLike]


@dataclass
class Components:
    """The pure-core pieces the update step uses; :meth:`default` builds the real ones.

    Parameters
    ----------
    odometry
        Dead reckoning.
    corrector
        EKF with sonar correction, ``None`` to use odometry alone.
    tracker
        Tracking law.
    limiter
        Wheel-velocity limiter.
    trajectory
        Makes the reference of a planned path.
    settler
        Turns on the spot and nudges onto the pose of each stop and of the goal once the
        reference stands still there (Kanayama's law cannot steer at ``v_r = 0``).
    """

    odometry: OdometryLike
    corrector: CorrectorLike | None
    tracker: TrackerLike
    limiter: LimiterLike
    trajectory: TrajectoryFactory
    settler: SettleController = field(default_factory=SettleController)

    @classmethod
    def default(
        cls, config: DaemonConfig, world: Any, sonars: Sonars | None
    ) -> Components:
        """Odometry, SonarCorrector (when there are sonars and a world), Kanayama, limiter."""
        robot = config.robot_config
        lim = robot.limits_section
        profile = SpeedProfileLimits.from_config(robot)
        corrector: CorrectorLike | None = None
        if sonars is not None and world is not None:
            corrector = SonarCorrector(
                world, sonars.mounts, w_min=robot.sonar.w_min, w_max=robot.sonar.w_max
            )

        def trajectory(path: Path) -> TrajectoryLike:
            return Trajectory.from_path(path, profile)

        return cls(
            odometry=Odometry(robot.robot.half_tread),
            corrector=corrector,
            tracker=KanayamaTracker.from_config(config),
            limiter=WheelLimiter(robot.robot.half_tread, lim.v_wheel_max, lim.a_wheel_max),
            trajectory=trajectory,
        )
