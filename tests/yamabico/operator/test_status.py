"""The daemon's state as the operator link reports it (:func:`status_of`)."""

from __future__ import annotations

from typing import Any

from planner.geometry import Pose
from tests.yamabico.operator.support import FakeDaemon
from yamabico.operator.messages import RobotStatus, WirePose
from yamabico.operator.status import DaemonLike, status_of
from yamabico.states import Mode


def test_the_real_daemon_is_what_the_link_expects() -> None:
    from hal.clock import MonotonicClock
    from planner.world import World
    from sim_hal.inproc import SimRunner
    from sim_hal.robot import SimRobot
    from yamabico.config import DaemonConfig
    from yamabico.daemon import Daemon

    world = World.from_polygons([(0.0, 0.0), (6.0, 0.0), (6.0, 3.0), (0.0, 3.0)])
    start = Pose(2.0, 1.5, 0.5)
    runner = SimRunner(SimRobot(world, start), MonotonicClock(finish=0.0))

    def no_plan(s: Pose, g: Pose) -> Any:
        raise AssertionError("not planning here")

    daemon = Daemon(DaemonConfig(), world, no_plan, runner.drive(), runner.sonars(),
                    runner.clock, start=start, manual_timeout=0.3)
    typed: DaemonLike = daemon  # checked by mypy
    st_ = status_of(typed, link={"acks": 0})
    assert st_.mode == "idle" and st_.pose == WirePose.from_pose(start)
    assert (st_.v, st_.omega, st_.wheels, st_.wheels_measured) == (0.0, 0.0, (0.0, 0.0), None)
    assert st_.manual_timeout == 0.3 and st_.plan is None and st_.last_fault is None
    assert RobotStatus.from_json(st_.to_json()) == st_


def test_status_of_the_real_daemon_shape() -> None:
    d = FakeDaemon()
    d.to(Mode.FAULT, "left: no heartbeat")
    d.fault_reason = "left: no heartbeat"
    st_ = status_of(d, link={"acks": 1})
    assert st_.mode == "fault" and st_.fault == "left: no heartbeat"
    assert st_.last_fault is not None and st_.last_fault.reason == "left: no heartbeat"
    assert st_.link == {"acks": 1} and st_.plan is None
    assert RobotStatus.from_json(st_.to_json()) == st_

