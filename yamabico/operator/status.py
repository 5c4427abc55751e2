"""The daemon as the operator link sees it: :class:`DaemonLike` and its status.

:func:`status_of` turns the daemon's state (mode, estimate, commands, faults, health) and
the link's own records (the latest goal, the counters) into the :class:`RobotStatus` of a
STATUS_REPLY.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

from hal.types import DriveFeedback, DriveHealth, WheelSetpoint
from planner.geometry import Pose
from yamabico.operator.messages import FaultNote, PlanSummary, RobotStatus, WirePose
from yamabico.states import Mode, Transition
from yamabico.tracking import Twist

__all__ = ["DaemonLike", "status_of"]


class _HealthSource(Protocol):
    def health(self) -> DriveHealth: ...


class DaemonLike(Protocol):
    """What the link needs of the daemon (see :class:`yamabico.daemon.Daemon`)."""

    @property
    def state(self) -> Mode:
        """Current mode."""
        ...

    @property
    def state_reason(self) -> str:
        """Why the current mode was entered."""
        ...

    @property
    def transitions(self) -> tuple[Transition, ...]:
        """Transitions so far, oldest first."""
        ...

    @property
    def estimate(self) -> Pose:
        """Pose estimate."""
        ...

    @property
    def goal(self) -> Pose | None:
        """Current goal."""
        ...

    @property
    def plan(self) -> Any:
        """The plan being (or last) followed, ``None`` before any."""
        ...

    @property
    def fault_reason(self) -> str | None:
        """Why FAULT or ESTOP."""
        ...

    @property
    def reset_refusal(self) -> str | None:
        """Why the last reset was refused."""
        ...

    @property
    def manual_timeout(self) -> float:
        """How long a manual command holds [s]."""
        ...

    @property
    def speed(self) -> Twist:
        """The motion the last cycle commanded."""
        ...

    @property
    def last_setpoint(self) -> WheelSetpoint | None:
        """The wheel speeds the last cycle commanded."""
        ...

    @property
    def last_feedback(self) -> DriveFeedback | None:
        """The latest wheel feedback."""
        ...

    @property
    def drive(self) -> _HealthSource:
        """The drive (for its health)."""
        ...

    @property
    def clock(self) -> Any:
        """The daemon's clock (``now()`` [s])."""
        ...

    def request_goal(self, goal: Pose) -> None:
        """Ask for a mission."""
        ...

    def manual(self, twist: Twist) -> None:
        """One teleoperation command."""
        ...

    def estop(self, reason: str = ...) -> None:
        """Emergency stop."""
        ...

    async def reset(self) -> bool:
        """Leave FAULT/ESTOP if the cause is gone."""
        ...


def _last_fault(transitions: tuple[Transition, ...]) -> FaultNote | None:
    for tr in reversed(transitions):
        if tr.target in (Mode.FAULT, Mode.ESTOP):
            return FaultNote(tr.t, tr.target.value, tr.reason)
    return None


def status_of(daemon: DaemonLike, *, plan: PlanSummary | None = None,
              link: Mapping[str, int] | None = None) -> RobotStatus:
    """The daemon's state as the protocol reports it.

    Parameters
    ----------
    daemon
        The daemon.
    plan
        The link's record of the latest goal; when ``None`` it is made from the daemon's
        goal and plan alone.
    link
        The link's counters.
    """
    try:
        health = tuple(daemon.drive.health().reasons())
    except Exception as exc:  # a drive that cannot say is itself a health reason
        health = (f"health unavailable: {exc}",)
    goal = daemon.goal
    mode = daemon.state
    transitions = daemon.transitions
    since = transitions[-1].t if transitions else float(daemon.clock.now())
    path = getattr(daemon.plan, "path", None)
    length = None if path is None else float(path.length)
    reversals = None if path is None else int(path.reversals)
    if plan is None and goal is not None:
        plan = PlanSummary(WirePose.from_pose(goal), None, "", length, reversals)
    elif plan is not None:
        plan = PlanSummary(plan.goal, plan.outcome, plan.reason, length, reversals)
    sp = daemon.last_setpoint
    fb = daemon.last_feedback
    speed = daemon.speed
    return RobotStatus(
        t=float(daemon.clock.now()),
        mode=mode.value,
        since=float(since),
        reason=daemon.state_reason,
        pose=WirePose.from_pose(daemon.estimate),
        goal=None if goal is None else WirePose.from_pose(goal),
        v=float(speed.v),
        omega=float(speed.omega),
        wheels=(0.0, 0.0) if sp is None else (float(sp.left), float(sp.right)),
        wheels_measured=(None if fb is None
                         else (float(fb.left.velocity), float(fb.right.velocity))),
        fault=daemon.fault_reason if mode in (Mode.FAULT, Mode.ESTOP) else None,
        last_fault=_last_fault(transitions),
        health=health,
        plan=plan,
        manual_timeout=float(daemon.manual_timeout),
        link=dict(link or {}),
    )
