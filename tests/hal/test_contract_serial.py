"""The hal contract suite on the serial backend, against the simulated devices on ptys.

The RoboClaw and the sonar board run in :class:`sim_hal.serial_devices.SerialSimulation`
behind real pseudo-terminals; the backend talks to them through pyserial exactly as to the
hardware. Physics runs in simulated time (``clock=sim.clock``), stepped by ``advance``; only
the byte traffic takes wall time.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterator

import pytest

from hal import Drive, Sonars
from hal.serial_backend import SerialDrive, SerialSonars
from sim_hal.faults import FaultSet
from sim_hal.robot import SimRobot
from sim_hal.serial_devices import SerialSimulation
from tests.hal.contract import Advance, BreakLink, DriveContract, SilenceNode, SonarContract
from tests.hal.sim_room import ROOM_START, pillar_room

pytestmark = [pytest.mark.asyncio, pytest.mark.wallclock]


@pytest.fixture
def sim() -> Iterator[SerialSimulation]:
    robot = SimRobot(pillar_room(), ROOM_START, seed=3, faults=FaultSet())
    with SerialSimulation(robot) as s:
        yield s


class TestSerialDriveContract(DriveContract):
    @pytest.fixture
    def make_drive(self, sim: SerialSimulation) -> Callable[[], Drive]:
        def make() -> Drive:
            return SerialDrive(
                sim.drive_url,
                counts_per_metre=sim.counts_per_metre,
                watchdog_timeout=self.watchdog_timeout,
                # Generous: the simulated controller is a Python thread on a loaded machine.
                reply_timeout=0.04,
                clock=sim.clock,
            )

        return make

    @pytest.fixture
    def advance(self, sim: SerialSimulation) -> Advance:
        async def advance(dt: float) -> None:
            sim.advance(dt)
            await asyncio.sleep(0)  # let the reconnect task run

        return advance

    @pytest.fixture
    def silence_node(self, sim: SerialSimulation) -> SilenceNode:
        async def silence(name: str) -> None:
            # One RoboClaw drives both wheels: silencing "left" silences the unit.
            assert name in ("left", "right")
            sim.roboclaw.silent = True

        return silence

    @pytest.fixture
    def break_link(self, sim: SerialSimulation) -> BreakLink:
        async def unplug() -> None:
            sim.unplug("drive")

        return unplug


class TestSerialSonarContract(SonarContract):
    @pytest.fixture
    def make_sonars(self, sim: SerialSimulation) -> Callable[[], Sonars]:
        def make() -> Sonars:
            return SerialSonars(sim.sonar_url, mounts=sim.robot.mounts, clock=sim.clock)

        return make

    @pytest.fixture
    def advance(self, sim: SerialSimulation) -> Advance:
        async def advance(dt: float) -> None:
            sim.advance(dt)
            await asyncio.to_thread(sim.settle)
            # The reader thread needs a moment to take the written frames off the pty.
            await asyncio.sleep(0.02)

        return advance
