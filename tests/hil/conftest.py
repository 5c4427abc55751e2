"""Maps, nets and plans of the hardware-in-the-loop missions.

A query takes the query planner seconds (mostly the end portions), so the few queries the
missions need are listed once in :data:`QUERIES` and all planned at the start of the
session in a pool of worker processes (one per core), while the first missions already
run. A worker builds the same net from the same map and config as the
test process does and planning is deterministic, so a worker's plan is the plan the
daemon's own planner would return; the missions hand it to the daemon through
:meth:`tools.mission.PlanCache.remember`. Every other query the daemon makes is planned
for real.
"""

from __future__ import annotations

import concurrent.futures
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache

import pytest

from planner.geometry import Pose
from planner.query import Plan
from planner.roadmaps import build_smooth_net
from planner.world import MapData, OfficeLayout, World, load_map, synthetic_office_layout
from planner.world.office import office_layout
from tools.cli.mission import MissionInputs, PlanCache
from yamabico.config import parse_daemon_config

#: The generated office of the long mission: 8 rooms 16 m wide in two bands.
LONG_OFFICE = (8, 0, (16.0, 5.0))

#: The robot of the missions: the defaults with a dead-reckoning bumper (VIII.E) of 3 cm.
#: Without it the planner's paths may graze the C-space margin (clearance exactly r0), and
#: a true pose a tracking error of a tenth of a millimetre off such a path touches a wall.
CONFIG_DOC = {"safety": {"delta_r": 0.03}}

#: The serial transport as a test parameter: its simulated controllers answer over real
#: ptys from threads, within reply timeouts of wall time, so its runs are ``wallclock``.
SIM_SERIAL = pytest.param("sim-serial", marks=pytest.mark.wallclock, id="sim-serial")


@dataclass(frozen=True)
class Query:
    """A mission's query: the map (``"office"`` or ``"long"``), start and goal."""

    map_name: str
    start: Pose
    goal: Pose


def _long_layout() -> OfficeLayout:
    n, seed, size = LONG_OFFICE
    return synthetic_office_layout(n, seed, room_size=size)


def _spot(layout: OfficeLayout, room: str | int, dx: float, dy: float, deg: float) -> Pose:
    """A pose ``(dx, dy)`` from a room's free point, heading ``deg`` [deg]."""
    rooms = layout.rooms
    r = rooms[room] if isinstance(room, int) else next(x for x in rooms if x.name == room)
    return Pose(r.free_point.x + dx, r.free_point.y + dy, math.radians(deg))


def _queries() -> dict[str, Query]:
    office = office_layout()
    long = _long_layout()
    return {
        # Room to room on the bundled office; the start faces away from the door.
        "office_rooms": Query(
            "office", _spot(office, "meeting room", 0.0, -1.75, -90.0),
            _spot(office, "office N5", 0.0, 2.0, 90.0),
        ),
        # Short: corridor into a room (run on every transport).
        "office_short": Query(
            "office", Pose(30.0, 9.6, 0.0), _spot(office, "office N6", 0.0, 1.0, 90.0)
        ),
        # Near: a goal 1.3 m away in the lobby's corner, reached by backing up and leaving
        # the cusp on a cusp turn (an arc of kappa_max, then a half-spiral).
        "office_cusp": Query(
            "office", Pose(0.761, 2.001, -1.1627), Pose(1.965, 1.578, -2.4658)
        ),
        # Over 60 m: first room to last room of the generated office.
        "long": Query(
            "long", _spot(long, 0, 0.0, 0.0, 17.0), _spot(long, -1, 0.0, 0.0, 115.0)
        ),
    }


QUERIES = _queries()


def map_data(name: str) -> MapData:
    """The map of a query."""
    return load_map("office") if name == "office" else _long_layout().to_map()


@cache
def _inputs(name: str) -> MissionInputs:
    config = parse_daemon_config(CONFIG_DOC, "tests/hil (delta_r 3 cm)")
    data = map_data(name)
    world = World(data)
    return MissionInputs(data, world, config, build_smooth_net(world, config.robot_config))


def _plan_in_worker(query: Query) -> Plan:
    return _inputs(query.map_name).planner().plan(query.start, query.goal)


class Plans:
    """The plans of :data:`QUERIES`, computed in a worker thread."""

    def __init__(self, pool: concurrent.futures.Executor) -> None:
        # In the order the tests need them (the file runs short missions first).
        order = ("office_short", "long", "office_rooms", "office_cusp")
        self._futures = {name: pool.submit(_plan_in_worker, QUERIES[name]) for name in order}

    def cache_for(self, name: str) -> tuple[MissionInputs, PlanCache, Query]:
        """Inputs of the query's map, a planner that knows the query's plan, the query."""
        query = QUERIES[name]
        inputs = _inputs(query.map_name)
        plan_cache = PlanCache(inputs.planner())
        plan_cache.remember(self._futures[name].result())
        return inputs, plan_cache, query


@pytest.fixture(scope="session")
def plans() -> Iterator[Plans]:
    # One planning thread: the queries are planned while the first missions run. A process
    # pool would need this module importable by name in the workers, which pytest's
    # conftest loading does not guarantee.
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        yield Plans(pool)


@pytest.fixture
def mission_for(plans: Plans) -> Callable[[str], tuple[MissionInputs, PlanCache, Query]]:
    return plans.cache_for
