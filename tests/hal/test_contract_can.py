"""The hal contract suite on the CAN backend, against simulated ODrive and sonar nodes.

CanDrive and CanSonars talk over python-can's ``virtual`` interface to the nodes of
:class:`sim_hal.can_nodes.SimCanRobot`; frames really cross the bus. Time is the
simulation's virtual clock, nodes and backends on it (``poll_receive``): letting time pass
is sleeping on it, and its runner moves it on whenever every task waits.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable

import pytest
import pytest_asyncio

from hal import Drive, Sonars
from sim_hal.can_nodes import SimCanRobot
from sim_hal.clock import VirtualClock
from tests.hal.contract import Advance, BreakLink, DriveContract, SilenceNode, SonarContract
from tests.hal.sim_room import ROOM_START, pillar_room

pytestmark = pytest.mark.asyncio


@pytest_asyncio.fixture
async def sim() -> AsyncIterator[SimCanRobot]:
    async with SimCanRobot(world=pillar_room(), start=ROOM_START, seed=3,
                           clock=VirtualClock()) as s:
        yield s


@pytest.fixture
def advance(sim: SimCanRobot) -> Advance:
    return sim.clock.sleep


class TestCanDriveContract(DriveContract):
    # Times of SimCanRobot's defaults (ODrive watchdog 0.25 s, heartbeat 0.1 s, so a silent
    # node is dead after 0.3 s), tighter than the contract's generic defaults.
    watchdog_timeout = 0.25
    heartbeat_timeout = 0.5
    link_fault_time = 0.5
    spin_up = 0.4
    stop_time = 0.4

    @pytest.fixture
    def make_drive(self, sim: SimCanRobot) -> Callable[[], Drive]:
        return sim.drive

    @pytest.fixture
    def silence_node(self, sim: SimCanRobot) -> SilenceNode:
        async def silence(name: str) -> None:
            sim.node(name).silent = True

        return silence

    @pytest.fixture
    def break_link(self, sim: SimCanRobot) -> BreakLink:
        async def bus_off() -> None:
            sim.faults.bus_off = True

        return bus_off


class TestCanSonarContract(SonarContract):
    @pytest.fixture
    def make_sonars(self, sim: SimCanRobot) -> Callable[[], Sonars]:
        return sim.sonars
