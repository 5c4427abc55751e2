"""Missions between random poses in a small room: the arrival tolerances hold everywhere.

In a small room the planner's end portions are short and sharp, and a short last piece
used to leave the robot up to 11 deg off G's heading (Kanayama's law cannot steer once
the reference stands still); the daemon now settles on the spot at every stop. Each
example plans a query for real (a fraction of a second in a room this size) and runs the
daemon against the in-process simulator in virtual time.
"""

from __future__ import annotations

import asyncio
import math
import warnings
from functools import cache

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.geometry import Pose
from planner.roadmaps import build_smooth_net
from planner.world import World, map_from_polygons
from tests.budget import examples
from tests.hil.conftest import CONFIG_DOC
from tests.hil.test_missions import check_plausible
from tools.cli.mission import MissionInputs, run_mission
from yamabico.config import parse_daemon_config

#: The room [m] and the margin of the poses from its walls [m].
pytestmark = pytest.mark.hil

ROOM = (5.0, 3.5)
MARGIN = 0.8
#: Arrival tolerances [m], [deg]: [control] goal_tolerance and goal_heading_tolerance_deg.
POS_TOL = 0.03
HEAD_TOL = 2.0


@cache
def room_inputs() -> MissionInputs:
    config = parse_daemon_config(CONFIG_DOC, "tests/hil (delta_r 3 cm)")
    w, h = ROOM
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = map_from_polygons([(0, 0), (w, 0), (w, h), (0, h)], [], name="small room")
    world = World(data)
    return MissionInputs(data, world, config, build_smooth_net(world, config.robot_config))


def poses() -> st.SearchStrategy[Pose]:
    w, h = ROOM
    return st.builds(
        Pose,
        st.floats(MARGIN, w - MARGIN),
        st.floats(MARGIN, h - MARGIN),
        st.floats(-math.pi, math.pi),
    )


@settings(max_examples=examples(8))
@given(start=poses(), goal=poses())
def test_missions_in_a_small_room_arrive_within_tolerance(start: Pose, goal: Pose) -> None:
    inputs = room_inputs()
    result = asyncio.run(run_mission(inputs, start, goal, hal="sim"))
    s = result.summary
    assert result.plan is not None and result.plan.status == "ok", s
    assert s["arrived"], (s, result.daemon.transitions[-2:])
    assert s["final_error_m"] <= POS_TOL, s
    assert s["final_heading_error_deg"] <= HEAD_TOL, s
    assert s["collisions"] == 0, result.backends.robot.collisions[:3]
    a_max = inputs.config.robot_config.limits_section.a_wheel_max
    assert s["max_wheel_accel"] <= a_max * (1 + 1e-9), s
    assert s["clock"] == "virtual"
    check_plausible(s)
