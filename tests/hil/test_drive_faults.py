"""Hardware-in-the-loop: drive faults that keep the feedback coming are caught by plausibility.

A stuck encoder, a jammed wheel (its controller reports nothing) and a wheel slipping in
bursts are injected into the simulated robot two seconds into the short mission, while it
drives, on every transport (the faults are the robot's, so they show the same over the CAN
and serial links). Each must put the daemon in FAULT within 0.5 s of the injection (virtual
time, to the cycle), with the wheel named in the reason, every later cycle commanding zero
and the simulated controllers' targets at zero. A slip below the wheels' threshold is
caught later, by the estimate's disagreement with the sonars.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from tests.hil.conftest import SIM_SERIAL, Query
from tools.cli.mission import MissionInputs, PlanCache, SimBackends, run_mission
from yamabico.daemon import Daemon
from yamabico.states import Mode
from yamabico.telemetry import MemoryTelemetry

pytestmark = [pytest.mark.asyncio, pytest.mark.hil]

MissionFor = Callable[[str], tuple[MissionInputs, PlanCache, Query]]

#: When the fault is injected, after the start [s of the daemon's clock].
INJECT_AT = 2.0
#: The detection budget [s].
DETECT_WITHIN = 0.5
HALS = ("sim", "sim-can", SIM_SERIAL)


class Injector:
    """A mission hook that injects ``faults`` once the robot follows, and watches after."""

    def __init__(self, **faults: Any) -> None:
        self.faults = faults
        self.at: float | None = None
        self.detected: float | None = None
        self.targets: list[tuple[float, float]] = []

    def __call__(self, daemon: Daemon, backends: SimBackends, t: float) -> bool:
        now = daemon.clock.now()
        if self.at is None and t >= INJECT_AT:
            assert daemon.state is Mode.FOLLOWING  # driving when it happens
            for name, value in self.faults.items():
                setattr(backends.robot.faults, name, value)
            self.at = now
        if self.at is not None and daemon.state is Mode.FAULT:
            if self.detected is None:
                self.detected = now
            self.targets.append(backends.targets())
        # Run on a little after the detection: the zero must hold, not just happen once.
        return self.detected is not None and now - self.detected > 0.3


def check_caught(result: Any, tel: MemoryTelemetry, hook: Injector, words: str) -> None:
    d = result.daemon
    assert hook.at is not None, result.summary
    assert d.state is Mode.FAULT, (result.summary, d.transitions[-3:])
    last = d.transitions[-1]
    assert last.source is Mode.FOLLOWING and last.target is Mode.FAULT
    assert words in last.reason, last.reason
    assert 0.0 < last.t - hook.at <= DETECT_WITHIN + 1e-6, (last.t - hook.at, last.reason)
    fault_records = [r for r in tel.records if r.mode == "fault"]
    assert fault_records and fault_records[0].t == pytest.approx(last.t)
    assert all(r.v_cmd.left == 0.0 and r.v_cmd.right == 0.0 for r in fault_records)
    # What the simulated controllers act on: zero by the end (the drive was e-stopped).
    assert hook.targets and hook.targets[-1] == (0.0, 0.0), hook.targets[-3:]


async def _mission(mission_for: MissionFor, hal: str, hook: Injector,
                   **kw: Any) -> tuple[Any, MemoryTelemetry]:
    inputs, plan_cache, q = mission_for("office_short")
    tel = MemoryTelemetry()
    result = await run_mission(inputs, q.start, q.goal, hal=hal, planner=plan_cache,
                               telemetry=tel, hook=hook, stop_on_fault=False, **kw)
    return result, tel


@pytest.mark.parametrize("hal", HALS)
async def test_stuck_encoder_faults_within_half_a_second(mission_for: MissionFor,
                                                         hal: str) -> None:
    hook = Injector(stuck_encoder="left")
    result, tel = await _mission(mission_for, hal, hook)
    check_caught(result, tel, hook, "left wheel does not follow its setpoint")


@pytest.mark.parametrize("hal", HALS)
async def test_jammed_wheel_faults_within_half_a_second(mission_for: MissionFor,
                                                        hal: str) -> None:
    hook = Injector(wheel_jam="right")
    result, tel = await _mission(mission_for, hal, hook)
    # The controller reports nothing: only the comparison can tell.
    assert result.backends.drive.health().controllers[1].fault is None
    check_caught(result, tel, hook, "right wheel does not follow its setpoint")


@pytest.mark.parametrize("hal", HALS)
async def test_slip_burst_faults_within_half_a_second(mission_for: MissionFor,
                                                      hal: str) -> None:
    hook = Injector(wheel_slip="left", slip_ratio=0.5)
    result, tel = await _mission(mission_for, hal, hook)
    check_caught(result, tel, hook, "left wheel turns faster than commanded")


async def test_slip_below_the_wheel_threshold_is_caught_by_the_sonars(
    mission_for: MissionFor,
) -> None:
    # 20 % slip is within the wheel-speed tolerance; dead reckoning drifts on regardless
    # until the sonars no longer agree with the estimate.
    hook = Injector(wheel_slip="left", slip_ratio=0.2, slip_burst=2.0, slip_every=2.0)
    result, _ = await _mission(mission_for, "sim", hook)
    d = result.daemon
    assert hook.at is not None
    assert d.state is Mode.FAULT, result.summary
    last = d.transitions[-1]
    assert "the estimate disagrees with the sonars" in last.reason, last.reason
    assert result.summary["wheel_off_peak"] < 1.0
    assert hook.targets and hook.targets[-1] == (0.0, 0.0)

