"""The simulated missions do what they did when ``tests/hil/data/sim_identity.json`` was
recorded (from main, before the simulation and the daemon's cycle were made faster).

The fingerprints of :mod:`tools.dev.sim_identity`: the demo mission with and without a
telemetry sink, and a mission on the TurtleBot3 office where ``../shared/data/ros-maps``
is present. A change that makes the simulation faster must not change what it simulates,
but it may round differently (a sum in another order), and these missions amplify
rounding: an encoder count that rounds the other way moves the estimate and the tracker
answers. How much, main itself shows: with the simulated robot's true start one ulp east
(``python -m tools.dev.sim_identity --nudge``) 100 of the fingerprints' numbers differ
from the recording by more than 1e-4 (relative and absolute), 28 by more than 1e-3, and
a mission's cycle count moves by one. So every number here must agree within 1e-4, below
that floor: counts (cycles, corrections, collisions) exactly, poses to 0.1 mm, and every
word (mode, reason) exactly. Re-record with ``python -m tools.dev.sim_identity --out
tests/hil/data/sim_identity.json`` only for a change that is meant to change the missions.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest

from tools.cli.cmd_demo import demo_mission
from tools.cli.mission import load_inputs
from tools.dev.sim_identity import compare, fingerprint, real_map_inputs, real_map_path

pytestmark = pytest.mark.hil

RECORDED = Path(__file__).parent / "data" / "sim_identity.json"
#: Below the missions' own floating-point noise (module docstring) [-].
TOL = 1e-4


def _recorded() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(RECORDED.read_text())
    return data


def test_demo_mission_is_unchanged() -> None:
    inputs = load_inputs("office")
    start, goal = demo_mission()
    old = _recorded()
    for name, telemetry in (("demo", True), ("demo_no_sink", False)):
        new = asyncio.run(fingerprint(inputs, start, goal, telemetry=telemetry))
        diffs = compare(old[name], new, rel=TOL, abs_tol=TOL, where=name)
        assert not diffs, "\n".join(diffs[:20])


@pytest.mark.skipif(not real_map_path().is_file(), reason="../shared/data/ros-maps is absent")
def test_turtlebot_office_mission_is_unchanged() -> None:
    inputs, start, goal = real_map_inputs()
    new = asyncio.run(fingerprint(inputs, start, goal))
    diffs = compare(_recorded()["turtlebot3_office"], new, rel=TOL, abs_tol=TOL,
                    where="turtlebot3_office")
    assert not diffs, "\n".join(diffs[:20])


def test_compare_sees_a_difference() -> None:
    old = {"a": [1.0, {"b": None}], "m": "arrived"}
    assert compare(old, {"a": [1.0 + 1e-12, {"b": None}], "m": "arrived"}) == []
    assert compare(old, {"a": [1.001, {"b": None}], "m": "arrived"}) == [".a[0]: 1.0 -> 1.001"]
    assert compare(old, {"a": [1.0, {"b": 0.0}], "m": "idle"}) == [
        ".a[1].b: None -> 0.0", ".m: 'arrived' -> 'idle'"]
