"""Hardware-in-the-loop missions: the daemon against the simulated robot on every transport.

Every transport runs in virtual time: ``sim`` (in process), ``sim-can`` (ODrive nodes and
the sonar board on a python-can virtual bus, the CAN backend on the simulation's clock) and
``sim-serial`` (RoboClaw and sonar board behind real ptys). The plans come from
``conftest.py``'s planning thread.

A mission passes when the robot, by the simulator's ground truth, ends within 3 cm and
2 deg of G with no collision, the commanded wheel accelerations never exceed
``[limits] a_wheel_max``, and it reversed only where the plan's end portions do; and the
drive plausibility check's defaults stay clear of a fault with a margin (at most half the
wheel-speed tolerance, half the fault time, half the sonar rejection share): a healthy
mission never trips them.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import pytest

from planner.curves.path import ArcSegment
from sim_hal.faults import FaultSet
from tests.hil.conftest import SIM_SERIAL, Query
from tools.cli.mission import MissionInputs, MissionResult, PlanCache, run_mission, sim_config_for
from yamabico.states import Mode
from yamabico.telemetry import MemoryTelemetry

pytestmark = [pytest.mark.asyncio, pytest.mark.hil]

MissionFor = Callable[[str], tuple[MissionInputs, PlanCache, Query]]

#: Arrival tolerances [m], [deg]: [control] goal_tolerance and goal_heading_tolerance_deg.
POS_TOL = 0.03
HEAD_TOL = 2.0
#: Backward runs of the true motion shorter than this are tracking corrections at a stop,
#: not reversals [m].
MIN_RUN = 0.02
#: How close to a plausibility fault a healthy mission may come (1: a fault) [-].
PLAUSIBILITY_MARGIN = 0.5


def motion_reversals(records: Sequence[dict[str, Any]]) -> int:
    """How often the true motion changed direction (runs shorter than MIN_RUN ignored)."""
    runs: list[float] = []
    prev = None
    for r in records:
        p = r["true"]
        if prev is not None:
            ds = (p[0] - prev[0]) * math.cos(prev[2]) + (p[1] - prev[1]) * math.sin(prev[2])
            if abs(ds) > 1e-6:
                if runs and (runs[-1] > 0) == (ds > 0):
                    runs[-1] += ds
                else:
                    runs.append(ds)
        prev = p
    signs = [run > 0 for run in runs if abs(run) >= MIN_RUN]
    return sum(1 for a, b in itertools.pairwise(signs) if a != b)


def check_plausible(s: dict[str, Any]) -> None:
    """The plausibility check's defaults were nowhere near tripping (module docstring)."""
    for key in ("wheel_residual_peak", "wheel_off_peak", "sonar_reject_peak"):
        assert s[key] <= PLAUSIBILITY_MARGIN, (key, s[key], s)


def check_mission(result: MissionResult, records: Sequence[dict[str, Any]],
                  inputs: MissionInputs, *, measured_accel: bool = False) -> None:
    s = result.summary
    assert s["arrived"], (s, result.daemon.transitions[-3:])
    assert s["final_error_m"] <= POS_TOL, s
    assert s["final_heading_error_deg"] <= HEAD_TOL, s
    assert s["collisions"] == 0, result.backends.robot.collisions[:3]
    check_plausible(s)
    a_max = inputs.config.robot_config.limits_section.a_wheel_max
    assert s["max_wheel_accel"] <= a_max * (1.0 + 1e-9), s
    if measured_accel:
        # The simulated motors could do twice the limit: this is the limiter's doing.
        assert s["max_wheel_accel_measured"] <= a_max * (1.0 + 1e-6), s
    plan = result.plan
    assert plan is not None and plan.path is not None
    # Cusps only in the end portions: the smooth piece runs forward, and the robot
    # reversed exactly as often as the plan's end pieces say.
    assert all(p.direction == 1 for p in plan.path.pieces if p.smooth)
    assert s["reversals"] == plan.path.reversals
    assert motion_reversals(records) == plan.path.reversals, s


async def _run(mission_for: MissionFor, name: str, **kw: Any) -> tuple[
        MissionResult, list[dict[str, Any]], MissionInputs]:
    inputs, plan_cache, q = mission_for(name)
    tel = MemoryTelemetry()
    result = await run_mission(inputs, q.start, q.goal, planner=plan_cache, telemetry=tel, **kw)
    assert plan_cache.computed == 0 and plan_cache.hits == 2  # pre-plan + the daemon
    return result, [r.to_json() for r in tel.records], inputs


# ----------------------------------------------------------------------------- missions


@pytest.mark.parametrize("hal", ["sim", "sim-can", SIM_SERIAL])
async def test_short_mission_on_every_transport(mission_for: MissionFor, hal: str) -> None:
    result, records, inputs = await _run(mission_for, "office_short", hal=hal)
    check_mission(result, records, inputs, measured_accel=hal == "sim")
    assert result.summary["clock"] == "virtual"


@pytest.mark.parametrize("hal", [SIM_SERIAL, "sim-can"])
async def test_mission_arrives_with_5_percent_frame_loss(
    mission_for: MissionFor, hal: str
) -> None:
    # Three unanswered RoboClaw packets in a row latch a fault by default; at 5 % loss a
    # run of three comes every ~8000 packets (a couple of minutes at three packets a
    # cycle), so a link this lossy is configured to tolerate six (one in 4e7 packets).
    # The CAN backend counts a node dead after three heartbeat periods, i.e. after two lost
    # heartbeats in a row (one in 400 at 5 %, several a minute for two nodes): the host is
    # told to expect them at most every 0.2 s instead of 0.1 s (five lost in a row).
    # A lost packet costs the serial backend a reply timeout of wall time: the default
    # 20 ms (with a little slack for a loaded host) rather than the simulation's 40 ms.
    options: dict[str, Any] = (
        {"max_failures": 6, "reply_timeout": 0.025} if hal == "sim-serial"
        else {"heartbeat_period": 0.2}
    )
    result, records, inputs = await _run(
        mission_for, "office_short", hal=hal, faults=FaultSet(frame_loss=0.05), seed=5,
        drive_options=options,
    )
    check_mission(result, records, inputs)
    assert result.summary["clock"] == "virtual"
    # The loss really happened: unanswered RoboClaw packets, frames the CAN port dropped.
    if hal == "sim-serial":
        link = result.backends.drive.counters()
        assert link.dropped > 0, link
    else:
        assert result.backends.handle.port.frames_lost > 0


@pytest.mark.parametrize("hal", ["sim", SIM_SERIAL, "sim-can"])
async def test_feedback_cut_zeroes_the_wheels_and_faults(
    mission_for: MissionFor, hal: str
) -> None:
    cut: list[float] = []
    targets: list[tuple[float, float]] = []

    def hook(daemon: Any, backends: Any, t: float) -> bool:
        if not cut and t >= 2.0:
            assert daemon.state is Mode.FOLLOWING  # the robot is driving when it happens
            backends.cut_feedback()
            cut.append(daemon.clock.now())
        if cut and daemon.state is Mode.FAULT and not targets:
            targets.append(backends.targets())  # what the wheels act on after detection
        return bool(cut) and daemon.clock.now() - cut[0] > 1.0

    inputs, plan_cache, q = mission_for("office_short")
    tel = MemoryTelemetry()
    result = await run_mission(inputs, q.start, q.goal, hal=hal, planner=plan_cache,
                               telemetry=tel, hook=hook)
    d = result.daemon
    assert d.state is Mode.FAULT, d.transitions[-3:]
    last = d.transitions[-1]
    assert last.source is Mode.FOLLOWING and last.target is Mode.FAULT
    if hal == "sim":
        assert "no wheel feedback from left" in last.reason, last.reason
    fault_records = [r for r in tel.records if r.mode == "fault"]
    # The cycle that detected it commanded zero, and so did every later one.
    assert fault_records and fault_records[0].t == pytest.approx(last.t)
    assert all(r.v_cmd.left == 0.0 and r.v_cmd.right == 0.0 for r in fault_records)
    # Virtual time on every transport: within 100 ms of the cut, to the cycle.
    assert 0.0 < last.t - cut[0] <= 0.1 + 1e-6
    if hal == "sim":
        assert targets == [(0.0, 0.0)]


async def test_room_to_room_on_the_bundled_office(mission_for: MissionFor) -> None:
    result, records, inputs = await _run(mission_for, "office_rooms")
    check_mission(result, records, inputs, measured_accel=True)
    assert result.summary["clock"] == "virtual"
    assert result.summary["sonar_corrections"] > 0


async def test_a_near_goal_through_a_cusp_turn(mission_for: MissionFor) -> None:
    """A goal 1.3 m from the start that the plan reaches by backing up and leaving the
    cusp on an arc of kappa_max and a half-spiral (a cusp turn of a direct join): the
    robot takes the curvature jump at rest and drives the smooth piece without a stop."""
    result, records, inputs = await _run(mission_for, "office_cusp")
    plan = result.plan
    assert plan is not None and plan.path is not None
    smooth = next(p for p in plan.path.pieces if p.smooth)
    assert plan.path.reversals == 1 and isinstance(smooth.segments[0], ArcSegment)
    check_mission(result, records, inputs)
    assert result.summary["non_cusp_stops"] == 0


# ----------------------------------------------------------------------------- long mission


async def test_long_mission_on_a_generated_office(mission_for: MissionFor) -> None:
    result, records, inputs = await _run(mission_for, "long")
    assert result.summary["length_m"] > 60.0
    check_mission(result, records, inputs, measured_accel=True)


async def test_sonar_correction_on_a_long_generated_office(mission_for: MissionFor) -> None:
    # A left wheel 1 % larger than its nominal radius turns dead reckoning by about
    # 0.03 rad per metre; slip noise and a coarser encoder add random errors.
    inputs, _, _ = mission_for("long")
    sim = sim_config_for(inputs.config.robot_config, wheel_radius_error=(0.01, 0.0),
                         slip_noise=5e-4, encoder_resolution=2.5e-4)
    errors = {}
    for correction in (True, False):
        result, _, _ = await _run(
            mission_for, "long", sim_config=sim, sonar_correction=correction, seed=11,
        )
        s = result.summary
        assert s["length_m"] > 60.0
        if correction:
            assert s["arrived"] and s["collisions"] == 0, s
            assert s["sonar_corrections"] > 100
            check_plausible(s)
        else:
            assert s["sonar_corrections"] == 0
        errors[correction] = s["final_error_m"]
    assert errors[False] >= 3.0 * errors[True], errors
