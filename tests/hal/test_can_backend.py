"""CanDrive / CanSonars against the simulated ODrive and sonar nodes: the device rules.

Frames cross a python-can virtual bus; time is the simulation's virtual clock (nodes and
backend on it, ``poll_receive``), which its runner moves to the next deadline whenever
every task waits, so the tests wait for simulated spans at no wall-clock cost. The last
tests step that clock explicitly (:meth:`SimCanRobot.stepped`).
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator

import pytest
import pytest_asyncio

from hal import HalInitError, HalOperationError, WheelSetpoint
from hal.can_backend import CanDrive, CanSonars
from hal.can_codec import AxisError, AxisState
from hal.types import SonarMount
from sim_hal.can_nodes import SimCanDrive, SimCanRobot, SimStepClock
from sim_hal.clock import VirtualClock
from tests.hal.sim_room import ROOM_START, pillar_room

pytestmark = pytest.mark.asyncio

CRUISE = 0.2
PERIOD = 0.02


@pytest_asyncio.fixture
async def sim() -> AsyncIterator[SimCanRobot]:
    async with SimCanRobot(world=pillar_room(), start=ROOM_START, seed=5,
                           clock=VirtualClock()) as s:
        yield s


async def _hold(sim: SimCanRobot, drive: CanDrive, sp: WheelSetpoint, duration: float) -> None:
    for _ in range(round(duration / PERIOD)):
        await drive.send(sp)
        await sim.clock.sleep(PERIOD)


async def _hold_tolerant(
    sim: SimCanRobot, drive: CanDrive, sp: WheelSetpoint, duration: float
) -> int:
    refused = 0
    for _ in range(round(duration / PERIOD)):
        try:
            await drive.send(sp)
        except HalOperationError:
            refused += 1
        await sim.clock.sleep(PERIOD)
    return refused


async def test_watchdog_stops_the_simulated_axis_within_its_timeout(sim: SimCanRobot) -> None:
    async with sim.drive() as d:
        await _hold(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.3)
        assert sim.robot.true_speeds()[0] > 0.9 * CRUISE
        await sim.clock.sleep(0.6)
        for node in (sim.left, sim.right):
            assert node.axis_state is AxisState.IDLE
            assert node.axis_error == int(AxisError.WATCHDOG_TIMER_EXPIRED)
            assert node.disarmed_at is not None
            # Tripped after the timeout, at the node's next supervision tick (simulated time).
            waited = node.disarmed_at - node.fed_at
            assert node.watchdog_timeout is not None
            assert node.watchdog_timeout < waited <= node.watchdog_timeout + node.encoder_period
        assert sim.robot.targets == (0.0, 0.0)
        assert max(abs(v) for v in sim.robot.true_speeds()) < 1e-3
        # The application's own pause is no fault, and the next setpoints re-arm the axes.
        assert d.health().ok, d.health().reasons()
        await _hold(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.35)
        fb = await d.read()
        assert abs(fb.left.velocity - CRUISE) < 0.01
        assert abs(fb.right.velocity - CRUISE) < 0.01
        assert d.health().ok, d.health().reasons()


async def test_silent_node_is_a_fault_within_three_heartbeats_and_zero_comes_first() -> None:
    # Watchdogs far longer than the test: only the backend can stop the healthy wheel.
    async with (
        SimCanRobot(watchdog_timeout=5.0, clock=VirtualClock()) as sim,
        sim.drive(watchdog_timeout=5.0) as d,
    ):
        await _hold(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.3)
        assert sim.robot.targets == pytest.approx((CRUISE, CRUISE))
        silenced_at = sim.clock.now()
        sim.left.silent = True
        # 3 heartbeat periods, one period of slack for the last heartbeat's phase and
        # one monitor tick; nobody calls health() or send() meanwhile.
        await sim.clock.sleep(3 * sim.heartbeat_period + 1.5 * sim.heartbeat_period)
        assert sim.robot.targets[1] == 0.0  # commanded zero by the monitor itself
        h = d.health()
        left, right = h.controllers
        assert left.name == "left" and not left.alive and left.fault is not None
        # At most a heartbeat already in flight when the node fell silent arrived after.
        assert left.last_seen is not None
        assert left.last_seen < silenced_at + sim.heartbeat_period
        assert right.alive and right.fault is None
        assert h.link_fault is None and not h.ok
        with pytest.raises(HalOperationError, match="left"):
            await d.send(WheelSetpoint(CRUISE, CRUISE))
        # The fault latches: the node coming back does not resume motion unasked.
        sim.left.silent = False
        await sim.clock.sleep(2 * sim.heartbeat_period)
        assert d.health().controllers[0].alive
        assert not d.health().ok
        await d.clear_faults()
        assert d.health().ok, d.health().reasons()


async def test_watchdog_trip_while_setpoints_flow_is_reported(sim: SimCanRobot) -> None:
    async with sim.drive() as d:
        # Misconfigured controllers: their watchdog is shorter than the host's period.
        sim.left.watchdog_timeout = sim.right.watchdog_timeout = 0.05
        refused = 0
        for _ in range(8):
            try:
                await d.send(WheelSetpoint(CRUISE, CRUISE))
            except HalOperationError:
                refused += 1
            await sim.clock.sleep(0.1)
        reasons = d.health().reasons()
        assert any("setpoints kept coming" in r for r in reasons), reasons
        assert refused > 0


async def test_configure_names_the_silent_node(sim: SimCanRobot) -> None:
    sim.right.silent = True
    d = sim.drive()
    with pytest.raises(HalInitError, match=r"right motor controller \(node 1\)"):
        await d.configure()
    await d.close()


async def test_estop_frames_disarm_the_nodes_and_stay_latched(sim: SimCanRobot) -> None:
    async with sim.drive() as d:
        await _hold(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.2)
        await d.estop()
        await sim.clock.sleep(0.1)
        for node in (sim.left, sim.right):
            assert node.axis_state is AxisState.IDLE
            assert node.axis_error & int(AxisError.ESTOP_REQUESTED)
        assert await _hold_tolerant(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.2) > 0
        assert sim.robot.targets == (0.0, 0.0)
        assert d.health().estopped
        await d.clear_faults()
        assert sim.left.axis_state is AxisState.CLOSED_LOOP_CONTROL
        assert sim.left.axis_error == 0


async def test_bus_off_is_a_link_fault_until_it_recovers_and_is_cleared(
    sim: SimCanRobot,
) -> None:
    async with sim.drive() as d:
        await _hold(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.2)
        sim.faults.bus_off = True
        await _hold_tolerant(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.1)
        h = d.health()
        assert h.link_fault is not None and "bus-off" in h.link_fault
        with pytest.raises(HalOperationError):
            await d.clear_faults()  # the cause remains: nothing answers
        assert d.health().link_fault is not None
        sim.faults.bus_off = False
        await sim.clock.sleep(2 * sim.heartbeat_period)
        await d.clear_faults()
        h = d.health()
        assert h.ok, h.reasons()
        await _hold(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.35)
        fb = await d.read()
        assert abs(fb.left.velocity - CRUISE) < 0.01
        assert d.counters().corrupted >= 1  # the bus-off error frame


async def test_frame_loss_and_latency_are_tolerated() -> None:
    async with SimCanRobot(faults="frame_loss=0.05,latency=0.005", seed=11,
                           clock=VirtualClock()) as sim:
        async with sim.drive() as d:
            await _hold(sim, d, WheelSetpoint(CRUISE, -CRUISE), 0.6)
            fb = await d.read()
            h = d.health()
        assert h.ok, h.reasons()
        assert abs(fb.left.velocity - CRUISE) < 0.01
        assert abs(fb.right.velocity + CRUISE) < 0.01
        assert sim.port.frames_lost > 0


async def test_mirrored_motor_turns_backwards_for_forward_travel(sim: SimCanRobot) -> None:
    async with sim.drive() as d:
        await _hold(sim, d, WheelSetpoint(CRUISE, CRUISE), 0.4)
        fb = await d.read()
        assert sim.left.input_vel > 0.0 > sim.right.input_vel  # right_sign = -1
    assert fb.left.velocity > 0.0 and fb.right.velocity > 0.0
    assert sim.robot.true_pose.x > 1.0


async def test_sonar_ranges_map_to_mounts_in_metres(sim: SimCanRobot) -> None:
    async with sim.sonars() as s:
        await sim.clock.sleep(0.1)
        scan = await s.read()
        names = [m.name for m in s.mounts]
    by_name = {names[r.index]: r for r in scan.readings}
    # At (1.0, 1.5) facing +x in the 4 x 3 room; transducers sit 0.15 m from the centre.
    for name, want in (("left", 1.35), ("right", 1.35), ("front", 1.65)):
        r = by_name[name]
        assert r.valid and r.range is not None
        assert abs(r.range - want) < 0.03, (name, r.range)
    assert s.counters().frames_in > 0 and s.counters().corrupted == 0


async def test_sonar_board_with_too_few_transducers_is_refused(sim: SimCanRobot) -> None:
    mounts = [SonarMount(f"m{i}", 0.0, 0.0, 0.0) for i in range(8)]
    s = sim.sonars(mounts=mounts)
    with pytest.raises(HalInitError, match="7 transducers"):
        await s.configure()
    await s.close()


async def test_sim_can_backend_owns_its_simulation() -> None:
    # The simulation it makes runs on the wall clock: 0.2 s of it.
    d = SimCanDrive(world=pillar_room(), start=ROOM_START)
    async with d:
        await _hold(d.sim, d, WheelSetpoint(CRUISE, CRUISE), 0.2)
        assert d.health().ok
    assert d.sim.runner.running is False


async def test_bad_arguments_are_value_errors() -> None:
    with pytest.raises(ValueError, match="differ"):
        CanDrive(interface="virtual", channel="x", left_node=1, right_node=1)
    with pytest.raises(ValueError, match="heartbeat_period"):
        CanDrive(interface="virtual", channel="x", heartbeat_period=0.0)
    with pytest.raises(ValueError, match="interface/channel"):
        CanDrive()
    with pytest.raises(ValueError, match="ping_period"):
        CanSonars(interface="virtual", channel="x", mounts=[SonarMount("a", 0, 0, 0)],
                  ping_period=0.001)


async def test_unopenable_bus_is_an_init_error() -> None:
    d = CanDrive(interface="no-such-interface", channel="x")
    with pytest.raises(HalInitError, match="cannot open CAN bus"):
        await d.configure()
    await d.close()


async def test_registry_opens_the_can_backend_by_name(sim: SimCanRobot) -> None:
    import hal

    d = hal.open_drive("can", **sim.drive_options())
    s = hal.open_sonars("can", **sim.sonar_options())
    assert isinstance(d, CanDrive) and isinstance(s, CanSonars)
    async with d, s:
        assert d.health().ok, d.health().reasons()
        assert len((await s.read()).readings) == len(sim.robot.mounts)


# ----------------------------------------------------------------------------- stepped time
# The same nodes and backend, with time moved only by the step clock the application's
# loop would sleep on: the times below are exact, so these tests assert them.


@pytest_asyncio.fixture
async def vsim() -> AsyncIterator[SimCanRobot]:
    async with SimCanRobot(world=pillar_room(), start=ROOM_START, seed=5,
                           clock=VirtualClock()) as s:
        yield s


async def _vhold(d: CanDrive, clock: SimStepClock, sp: WheelSetpoint, duration: float) -> None:
    for _ in range(round(duration / 0.01)):
        await d.read()
        await d.send(sp)
        await clock.sleep(0.01)


async def test_virtual_time_drive_and_sonars_run_on_the_simulation_clock(
    vsim: SimCanRobot,
) -> None:
    async with vsim.drive() as d, vsim.sonars() as s, vsim.stepped() as clock:
        assert not vsim.runner.running  # only the step clock moves time now
        t0 = clock.now()
        x0 = vsim.robot.true_pose.x
        await _vhold(d, clock, WheelSetpoint(CRUISE, CRUISE), 2.0)
        assert clock.now() - t0 == pytest.approx(2.0, abs=1e-6)
        fb = await d.read()
        # Stamped on the simulation's clock: the encoder frame of the last 10 ms.
        for w in (fb.left, fb.right):
            assert clock.now() - 0.0101 <= w.stamp <= clock.now()
            assert w.velocity == pytest.approx(CRUISE, abs=1e-3)
        # 2 s at 0.2 m/s less the start-up (about 0.2 m/s over 2 * a_max).
        assert vsim.robot.true_pose.x - x0 == pytest.approx(2.0 * CRUISE, abs=0.03)
        scan = await s.read()
        assert len(scan.readings) == len(vsim.robot.mounts)
        assert all(clock.now() - 0.5 <= r.stamp <= clock.now() for r in scan.readings)
        assert d.health().ok and d.counters().corrupted == 0
    assert vsim.runner.running  # free-running again for the shut-down


async def test_virtual_time_silent_node_is_lost_after_three_heartbeats(
    vsim: SimCanRobot,
) -> None:
    async with vsim.drive() as d, vsim.stepped() as clock:
        await _vhold(d, clock, WheelSetpoint(0.0, 0.0), 0.3)
        vsim.node("left").silent = True
        t_cut = clock.now()
        while d.health().ok:
            with contextlib.suppress(HalOperationError):
                await d.send(WheelSetpoint(0.0, 0.0))
            await clock.sleep(0.01)
            assert clock.now() - t_cut < 1.0
        lost = clock.now() - t_cut
        # The last heartbeat came at most one period before the cut.
        period = vsim.heartbeat_period
        assert 2.0 * period - 0.011 <= lost <= 3.0 * period + 0.011, lost
        assert any("left" in r for r in d.health().reasons())


async def test_first_setpoint_long_after_activation_is_not_a_fault(vsim: SimCanRobot) -> None:
    # The loop starts late: the axes' watchdog (0.25 s) expires between activation and the
    # first setpoint, and the heartbeat saying so arrives just after that setpoint. The
    # pause is the application's, not lost frames: the setpoint re-arms, no fault.
    async with vsim.drive() as d, vsim.stepped() as clock:
        tripped = int(AxisError.WATCHDOG_TIMER_EXPIRED)
        while vsim.left.axis_error != tripped:
            await clock.sleep(0.001)
            assert clock.now() < 5.0
        assert d.health().ok  # the host has not heard of it yet
        await _vhold(d, clock, WheelSetpoint(CRUISE, CRUISE), 1.0)
        assert d.health().ok, d.health().reasons()
        assert vsim.left.axis_state is AxisState.CLOSED_LOOP_CONTROL
        assert vsim.robot.true_speeds()[0] == pytest.approx(CRUISE, abs=1e-3)


async def test_stepping_needs_a_started_virtual_simulation() -> None:
    real = SimCanRobot(world=pillar_room(), start=ROOM_START)
    with pytest.raises(RuntimeError, match="virtual time"):
        async with real.stepped():
            pass
    virtual = SimCanRobot(world=pillar_room(), start=ROOM_START, clock=VirtualClock())
    with pytest.raises(RuntimeError, match="started"):
        async with virtual.stepped():
            pass
    await real.stop()
    await virtual.stop()
