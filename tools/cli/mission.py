"""The wiring of a mission: map, net, planner, backends and daemon (``tools/`` only).

``yamabico/`` never imports the simulator and ``hal/`` knows nothing of the application;
this module is where they meet. It is used by ``yamabico sim`` (:mod:`tools.cli.cmd_sim`),
``yamabico daemon`` (:mod:`tools.cli.cmd_daemon`), the hardware-in-the-loop tests and the
daemon benchmark.

Inputs
------
:func:`load_inputs` loads the robot config (TOML), the map (a file or a bundled map's
name) and the smooth net: from a net file, which must match the map and the config (a
stale net raises :class:`~planner.roadmaps.NetMismatchError`, whose message says how to
rebuild), or built on the spot (with a progress bar on a terminal) when no file is given.

Simulated backends and their clocks
-----------------------------------
:func:`open_sim_backends` makes the simulated robot behind one of the three simulated
transports and the clock the daemon must run on:

``sim``
    The in-process backend (:mod:`sim_hal.inproc`). Virtual time: a
    :class:`~sim_hal.clock.VirtualClock` with a free-running :class:`SimRunner`, which
    steps the physics to the next sleeper's deadline whenever every task waits, so the
    daemon's loop and the physics advance together as fast as the host allows. Real time
    (``realtime=True``): the runner follows the wall clock.
``sim-serial``
    The RoboClaw and sonar board of :mod:`sim_hal.serial_devices` behind real
    pseudo-terminals, talked to by the serial backend. Virtual time: the backends and the
    daemon run on the simulation's clock (:class:`~sim_hal.serial_devices.SerialStepClock`),
    whose ``sleep(dt)`` steps the devices and the physics by ``dt`` and then waits (wall
    time) until the device threads have written what they queued. The bytes still cross
    the ptys in wall time, but no simulated time passes while they do: a lost packet's
    reply timeout costs wall time only. Real time: the simulation's physics thread follows
    the wall clock.
``sim-can``
    Two ODrive nodes and the sonar board of :mod:`sim_hal.can_nodes` on a python-can
    virtual bus. Virtual time: the simulation runs on a
    :class:`~sim_hal.clock.VirtualClock`, and the CAN backend on the same clock with
    ``poll_receive`` (frames are read from the bus in the loop's task rather than by a
    notifier's thread, whose hand-over the virtual clock could not see). The devices are
    configured and activated while the simulation free-runs; then the daemon runs on the
    :class:`~sim_hal.can_nodes.SimStepClock`, whose ``sleep(dt)`` steps the nodes, the
    physics and the backend's monitor tasks by ``dt`` (like ``sim-serial``). Real time:
    notifiers and the wall clock.

The simulated robot (:func:`sim_config_for`) has the config's half tread, wheel radius,
wheel-speed limit and disc radius r0 (collisions are counted against r0, the robot's body,
while the planner plans with ``r0 + delta_r + delta_e``); its motors can accelerate
:data:`MOTOR_ACCEL_FACTOR` times ``[limits] a_wheel_max``, so the measured wheel
accelerations test the limiter instead of the motors' own limit.

Plans in virtual time
---------------------
The daemon plans in a worker thread while its loop keeps cycling. On a free-running
virtual clock the loop runs much faster than real time, so seconds of planning would
become minutes of simulated standstill and make the mission's virtual duration depend on
the host. The daemon therefore holds its clock while it plans
(:class:`~yamabico.planning.PlanningWorker`), and every virtual clock here keeps its time
still while held: planning takes no simulated time. And so that the mission does not wait
for the planner at all, :func:`run_mission` plans its query from the start pose before
the loop starts; the :class:`PlanCache` answers the daemon's request (from its estimate,
already corrected by the first sonar scan, millimetres from the start) with that plan.

Lengths in [m], angles in [rad], times in [s] unless said otherwise.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hal.base import Drive, Sonars
from hal.clock import Clock, MonotonicClock
from hal.types import WheelSetpoint
from planner.config import RobotConfig
from planner.geometry import Pose, wrap_angle
from planner.query import Plan, QueryPlanner
from planner.roadmaps import SmoothNet, build_smooth_net, load_net
from planner.world import ImportSettings, MapData, World
from sim_hal.clock import VirtualClock
from sim_hal.config import SimSection
from sim_hal.faults import FaultSet
from sim_hal.inproc import SimRunner
from sim_hal.robot import SimConfig, SimRobot
from yamabico.config import DaemonConfig
from yamabico.core import SpeedProfileLimits, Trajectory
from yamabico.daemon import Daemon
from yamabico.recording.sink import MessageSink
from yamabico.states import Mode
from yamabico.telemetry import TelemetrySink

from .common import load_config, read_map

__all__ = [
    "DEFAULT_TIMEOUT",
    "MOTOR_ACCEL_FACTOR",
    "REALTIME_SWITCH_INTERVAL",
    "SIM_HALS",
    "MissionInputs",
    "MissionResult",
    "PlanCache",
    "SimBackends",
    "load_inputs",
    "open_sim_backends",
    "pose_error",
    "realtime_interpreter",
    "run_mission",
    "sim_config_for",
]

#: The simulated transports.
SIM_HALS = ("sim", "sim-serial", "sim-can")
#: The simulated motors reach this multiple of ``[limits] a_wheel_max`` [-].
MOTOR_ACCEL_FACTOR = 2.0
#: Default mission timeout after the reference ends [s of the daemon's clock].
DEFAULT_TIMEOUT = 60.0
#: Physics steps per second of the in-process simulation in real time [1/s].
_REALTIME_PHYSICS_RATE = 200.0
#: Longest physics step of the in-process simulation in virtual time: a step per cycle of
#: a 100 Hz loop [1/s].
_VIRTUAL_PHYSICS_RATE = 100.0
#: Mission timeout before any plan was adopted [s of the daemon's clock].
_PLANNING_TIMEOUT = 120.0
#: The interpreter's thread switch interval for a daemon on the wall clock [s].
REALTIME_SWITCH_INTERVAL = 2e-4


def realtime_interpreter() -> float:
    """Let the loop's thread take the interpreter within ``REALTIME_SWITCH_INTERVAL``.

    Threads beside the loop's run Python (the planner's, the recorder's and the live
    view's writers): when one holds the interpreter as the loop wakes, the loop waits
    until it lets go, by default up to 5 ms, which is half a cycle at 100 Hz. A program
    that runs the daemon on the wall clock calls this once; returns the previous interval.
    """
    previous = sys.getswitchinterval()
    sys.setswitchinterval(REALTIME_SWITCH_INTERVAL)
    return previous


# ------------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class MissionInputs:
    """Everything a mission needs before any backend is opened.

    Parameters
    ----------
    map_data
        The map.
    world
        Its world (walls, distances, ray casts).
    config
        The robot configuration with the daemon's ``[control]``.
    net
        The smooth net, matching ``map_data`` and ``config``.
    net_built_s
        Seconds spent building the net here [s] (0 when it was loaded).
    sim
        The file's ``[sim]``: the simulated robot's imperfections.
    """

    map_data: MapData
    world: World
    config: DaemonConfig
    net: SmoothNet
    net_built_s: float = 0.0
    sim: SimSection = field(default_factory=SimSection)

    def planner(self) -> QueryPlanner:
        """A query planner on this net."""
        return QueryPlanner(self.world, self.net, self.config.robot_config)


def load_inputs(
    map_source: str | Path,
    config_path: str | Path | None = None,
    net_path: str | Path | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    map_settings: ImportSettings | None = None,
) -> MissionInputs:
    """Load config, map and net (building the net when no file is given).

    Parameters
    ----------
    map_source
        A map file (JSON), a bundled map's name (``"office"``) or a ROS ``map_server``
        YAML (imported with ``map_settings``).
    config_path
        Robot configuration (TOML, with the daemon's ``[control]`` and the simulation's
        ``[sim]``); the defaults when ``None``.
    net_path
        A net file from ``yamabico build-net``; built now when ``None``.
    progress
        ``progress(done, total)`` while the net is built.
    map_settings
        How a ROS map is imported.

    Raises
    ------
    planner.config.ConfigError, planner.errors.MapError
        For a bad config or map (the message names the file and the element).
    planner.roadmaps.NetMismatchError
        For a net built for another map or other parameters (the message says how to
        rebuild it).
    planner.roadmaps.NetFileError
        For an unreadable or malformed net file.
    """
    file = load_config(config_path)
    config = file.daemon
    data = read_map(str(map_source), map_settings)
    world = World(data)
    if net_path is not None:
        return MissionInputs(data, world, config,
                             load_net(net_path, data, config.robot_config), sim=file.sim)
    t0 = time.perf_counter()
    robot = config.robot_config
    net = build_smooth_net(world, robot, robot.planner.method, progress=progress)
    return MissionInputs(data, world, config, net, time.perf_counter() - t0, sim=file.sim)


class PlanCache:
    """A planner that remembers its answers, and counts the queries it is working on.

    Thread-safe: the daemon calls :meth:`plan` from its worker thread. A query is
    answered from memory when its goal is a remembered plan's goal exactly and its start
    lies within ``start_tol`` [m] and ``heading_tol`` [rad] of that plan's start: the
    daemon plans from its *estimate*, which its first cycle has already corrected with
    the first sonar scan, a few millimetres from the start pose the plan was made for
    (the tracker absorbs such an offset at once). See the module docstring for why.

    Parameters
    ----------
    planner
        The query planner.
    cost
        The search cost (``"sonar"`` or ``"length"``; ``None``: the config's ``[cost]
        model``).
    start_tol, heading_tol
        Largest start offset answered from memory [m], [rad].
    """

    def __init__(
        self,
        planner: QueryPlanner,
        cost: str | None = None,
        *,
        start_tol: float = 0.02,
        heading_tol: float = math.radians(1.0),
    ) -> None:
        self.planner = planner
        # What every query shares (edge costs, search landmarks) is computed here, at
        # start-up, so that the first goal is not the slow one.
        self.cost = planner.prepare(cost)
        self.start_tol = start_tol
        self.heading_tol = heading_tol
        self._plans: list[Plan] = []
        self._lock = threading.Lock()
        self.asked = 0
        self.answered = 0
        self.computed = 0
        self.hits = 0
        self.seconds = 0.0

    def remember(self, plan: Plan) -> None:
        """Keep a plan made elsewhere (e.g. in another process) for its start and goal.

        It must come from the same planner inputs (map, net, config); planning is
        deterministic, so it is the plan :meth:`plan` would have made.
        """
        with self._lock:
            self._plans.append(plan)

    def _lookup(self, start: Pose, goal: Pose) -> Plan | None:
        for p in self._plans:
            if (p.goal == goal and math.hypot(p.start.x - start.x, p.start.y - start.y)
                    <= self.start_tol
                    and abs(wrap_angle(p.start.theta - start.theta)) <= self.heading_tol):
                return p
        return None

    @property
    def busy(self) -> bool:
        """Whether a query is being answered now."""
        with self._lock:
            return self.answered < self.asked

    def plan(self, start: Pose, goal: Pose) -> Plan:
        """The plan ``start -> goal``: from memory (see above), or planned now."""
        with self._lock:
            self.asked += 1
        try:
            with self._lock:
                hit = self._lookup(start, goal)
                if hit is not None:
                    self.hits += 1
                    return hit
            t0 = time.perf_counter()
            plan = self.planner.plan(start, goal, cost=self.cost)
            with self._lock:
                self.seconds += time.perf_counter() - t0
                self.computed += 1
                self._plans.append(plan)
            return plan
        finally:
            with self._lock:
                self.answered += 1


# ------------------------------------------------------------------------------- backends


def sim_config_for(
    config: RobotConfig,
    *,
    wheel_radius_error: tuple[float, float] = (0.0, 0.0),
    slip_noise: float = 0.0,
    encoder_resolution: float = 1e-4,
) -> SimConfig:
    """The simulated robot matching a robot config (see the module docstring).

    Parameters
    ----------
    config
        The robot configuration.
    wheel_radius_error
        Relative error (left, right) of the true wheel radii [-].
    slip_noise
        Slip random walk per square root of travel [sqrt(m)].
    encoder_resolution
        Tread travel per encoder count [m].
    """
    lim = config.limits_section
    return SimConfig(
        half_tread=config.robot.half_tread,
        wheel_radius=config.robot.wheel_radius,
        a_wheel_max=MOTOR_ACCEL_FACTOR * lim.a_wheel_max,
        v_wheel_max=lim.v_wheel_max,
        r0=config.robot.r0,
        wheel_radius_error=wheel_radius_error,
        slip_noise=slip_noise,
        encoder_resolution=encoder_resolution,
    )


@dataclass
class SimBackends:
    """A simulated robot behind one transport, opened (configured and activated).

    Parameters
    ----------
    hal
        ``"sim"``, ``"sim-serial"`` or ``"sim-can"``.
    robot
        The simulated robot (ground truth, collisions, faults).
    drive, sonars
        The host-side devices the daemon talks to.
    clock
        The clock the daemon must run on.
    realtime
        Whether ``clock`` is the wall clock.
    handle
        The transport's simulation object (``SimRunner``, ``SerialSimulation`` or
        ``SimCanRobot``), for tests that reach into it.
    """

    hal: str
    robot: SimRobot
    drive: Drive
    sonars: Sonars
    clock: Clock
    realtime: bool
    handle: Any
    _sync: Callable[[], None] = field(default=lambda: None, repr=False)

    def truth(self) -> Pose:
        """The robot's true pose now."""
        self._sync()
        return self.robot.true_pose

    def cut_feedback(self) -> None:
        """Make the left wheel's controller go silent (for ``sim-serial``: the RoboClaw).

        Feedback stops arriving, as when a cable is cut or a controller hangs.
        """
        if self.hal == "sim":
            self.handle.drive_silence("left")
        elif self.hal == "sim-serial":
            self.handle.roboclaw.silent = True
        else:
            self.handle.node("left").silent = True

    def targets(self) -> tuple[float, float]:
        """The wheel speed targets the simulated controllers act on now [m/s]."""
        self._sync()
        return self.robot.targets


class _InprocHandle:
    """The in-process runner plus the drive (whose ``silence`` cuts the feedback)."""

    def __init__(self, runner: SimRunner, drive: Any) -> None:
        self.runner = runner
        self.drive = drive

    def drive_silence(self, controller: str) -> None:
        self.drive.silence(controller)


def _wall_clock() -> Clock:
    # Plain asyncio sleeps, as the simulation's own wall-clock timers have.
    return MonotonicClock(finish=0.0)


def _faults(faults: FaultSet | str | None) -> FaultSet:
    if faults is None:
        return FaultSet()
    return FaultSet.parse(faults) if isinstance(faults, str) else faults


@contextlib.asynccontextmanager
async def open_sim_backends(
    hal: str,
    world: World,
    start: Pose,
    config: RobotConfig,
    *,
    sim_config: SimConfig | None = None,
    seed: int = 0,
    faults: FaultSet | str | None = None,
    realtime: bool = False,
    drive_options: Mapping[str, Any] | None = None,
    sonar_options: Mapping[str, Any] | None = None,
) -> AsyncIterator[SimBackends]:
    """Open the simulated robot behind ``hal`` (module docstring) and close it on exit.

    Parameters
    ----------
    hal
        ``"sim"``, ``"sim-serial"`` or ``"sim-can"``.
    world
        The walls the robot lives in.
    start
        The robot's true start pose.
    config
        The robot configuration (sizes and limits of the simulated robot).
    sim_config
        The simulated robot; :func:`sim_config_for` of ``config`` when ``None``.
    seed
        Seed of everything random in the simulation.
    faults
        Injected faults (a :class:`FaultSet` or its text form).
    realtime
        Run on the wall clock.
    drive_options, sonar_options
        Extra keyword arguments of the host-side devices.

    Raises
    ------
    ValueError
        For an unknown ``hal``.
    """
    if hal not in SIM_HALS:
        raise ValueError(f"unknown simulated hal {hal!r}; known: {', '.join(SIM_HALS)}")
    sc = sim_config if sim_config is not None else sim_config_for(config)
    robot = SimRobot(world, start, sc, seed=seed, faults=_faults(faults))
    d_opts = dict(drive_options or {})
    s_opts = dict(sonar_options or {})
    if hal == "sim":
        clock: Clock = _wall_clock() if realtime else VirtualClock()
        # The physics is exact for any step (closed-form wheel lag and travel, timers at
        # their instants, and the drive brings it up to date on every read and send); only
        # the pose between a step's ends is one arc. The setpoints change once per cycle,
        # so a step per cycle loses nothing that finer ones would give: in real time it
        # spares the daemon's loop the runner's competing wake-ups, in virtual time it
        # is most of the simulation's cost.
        rate = _REALTIME_PHYSICS_RATE if realtime else _VIRTUAL_PHYSICS_RATE
        runner = SimRunner(robot, clock, physics_rate=rate, free_run=not realtime)
        drive = runner.drive(**d_opts)
        ring = runner.sonars(**s_opts)
        async with runner, drive, ring:
            yield SimBackends(hal, robot, drive, ring, clock, realtime,
                              _InprocHandle(runner, drive), runner.sync)
        return
    if hal == "sim-serial":
        from sim_hal.serial_devices import SerialSimulation, SimSerialDrive, SimSerialSonars

        sim = SerialSimulation(robot, seed=seed)
        sim.start(realtime=realtime)
        try:
            # Stamps in the simulation's time, in real time too (then it follows the wall).
            d_opts.setdefault("clock", sim.clock)
            s_opts.setdefault("clock", sim.clock)
            d_opts.setdefault(
                "acceleration", MOTOR_ACCEL_FACTOR * config.limits_section.a_wheel_max
            )
            # The simulated controller is a Python thread on a loaded host: be generous.
            d_opts.setdefault("reply_timeout", 0.04)
            s_opts.setdefault("startup_timeout", 5.0)
            sdrive = SimSerialDrive(sim, **d_opts)
            sring = SimSerialSonars(sim, **s_opts)
            s_clock: Clock = _wall_clock() if realtime else sim.clock
            async with sdrive, sring:
                yield SimBackends(hal, robot, sdrive, sring, s_clock, realtime, sim)
        finally:
            await asyncio.to_thread(sim.close)
        return
    from sim_hal.can_nodes import SimCanRobot

    can_sim = SimCanRobot(robot, clock=_wall_clock() if realtime else VirtualClock())
    async with can_sim, contextlib.AsyncExitStack() as stack:
        cdrive = can_sim.drive(**d_opts)
        cring = can_sim.sonars(**s_opts)
        # A device that fails to activate (a fault at start) is configured: close it too,
        # or its bus is left open.
        stack.push_async_callback(cring.close)
        stack.push_async_callback(cdrive.close)
        async with cdrive, cring:
            if realtime:
                yield SimBackends(hal, robot, cdrive, cring, _wall_clock(), True, can_sim,
                                  can_sim.runner.sync)
                return
            async with can_sim.stepped() as c_clock:
                yield SimBackends(hal, robot, cdrive, cring, c_clock, False, can_sim,
                                  can_sim.runner.sync)


# ------------------------------------------------------------------------------- missions


def pose_error(pose: Pose, goal: Pose) -> tuple[float, float]:
    """Distance [m] and absolute heading error [deg] of ``pose`` from ``goal``."""
    return (math.hypot(pose.x - goal.x, pose.y - goal.y),
            abs(math.degrees(wrap_angle(pose.theta - goal.theta))))


@dataclass
class MissionResult:
    """What a simulated mission produced.

    Parameters
    ----------
    summary
        The JSON summary of ``yamabico sim`` (see :mod:`tools.cli.cmd_sim`).
    daemon
        The daemon after the run (modes, transitions, stats).
    plan
        The first plan adopted, ``None`` if none was.
    backends
        The (now closed) simulated backends.
    """

    summary: dict[str, Any]
    daemon: Daemon
    plan: Plan | None
    backends: SimBackends

    @property
    def ok(self) -> bool:
        """Arrived without a collision."""
        return bool(self.summary["arrived"]) and self.summary["collisions"] == 0


MissionHook = Callable[[Daemon, SimBackends, float], bool]
"""Called after every cycle with the time since the start [s]; ``True`` ends the mission."""


async def run_mission(
    inputs: MissionInputs,
    start: Pose,
    goal: Pose,
    *,
    hal: str = "sim",
    faults: FaultSet | str | None = None,
    sonar_correction: bool = True,
    telemetry: TelemetrySink | None = None,
    recorders: Sequence[MessageSink] = (),
    seed: int = 0,
    sim_config: SimConfig | None = None,
    planner: PlanCache | None = None,
    timeout: float = DEFAULT_TIMEOUT,
    hook: MissionHook | None = None,
    drive_options: Mapping[str, Any] | None = None,
    sonar_options: Mapping[str, Any] | None = None,
    stop_on_fault: bool = True,
) -> MissionResult:
    """Run the daemon and the simulated robot for one mission ``start -> goal``.

    The mission ends when the daemon arrives, when it stops in FAULT or ESTOP, when the
    planner finds no path, when ``hook`` says so, or at the timeout: ``timeout`` seconds
    after the reference of the adopted plan ends (or 120 s without any plan).

    Parameters
    ----------
    inputs
        Map, world, config and net.
    start, goal
        Start pose (the robot's true pose and the daemon's initial estimate) and goal.
    hal
        The simulated transport (``"sim"``, ``"sim-serial"``, ``"sim-can"``).
    faults
        Injected faults.
    sonar_correction
        Fuse sonar ranges into the estimate.
    telemetry
        Where the daemon's records go.
    recorders
        The recorders and live servers among them, whose log lines and events are then
        timed on the simulation's clock.
    seed
        Seed of the simulation.
    sim_config
        The simulated robot (:func:`sim_config_for` of the config when ``None``).
    planner
        The planner to use (a :class:`PlanCache`); one on ``inputs`` when ``None``.
        ``start -> goal`` is planned (or looked up) before the loop starts.
    timeout
        Slack after the reference's end [s of the daemon's clock].
    hook
        Called after every cycle (fault injection, extra stop conditions).
    stop_on_fault
        End the mission when the daemon enters FAULT or ESTOP; ``False`` leaves that to
        ``hook`` and the timeout (to watch what the daemon does in FAULT).
    drive_options, sonar_options
        Extra keyword arguments of the host-side devices.

    Returns
    -------
    MissionResult
        The summary, the daemon and the plan.
    """
    cache = planner if planner is not None else PlanCache(inputs.planner())
    wall0 = time.perf_counter()
    await asyncio.to_thread(cache.plan, start, goal)
    plan_s = time.perf_counter() - wall0
    async with open_sim_backends(
        hal, inputs.world, start, inputs.config.robot_config, sim_config=sim_config, seed=seed,
        faults=faults, drive_options=drive_options, sonar_options=sonar_options,
    ) as be:
        clock = be.clock
        daemon = Daemon(
            inputs.config, inputs.world, cache, be.drive, be.sonars, clock, start=start,
            telemetry=telemetry, sonar_correction=sonar_correction, truth=be.truth,
            # The loop's CPU time (two system calls a cycle) means something in real time
            # only, and nothing here reports it in virtual time.
            cpu_time=be.realtime,
        )
        for r in recorders:
            r.bind_clock(clock.now)
        profile = SpeedProfileLimits.from_config(inputs.config.robot_config)
        t0 = clock.now()
        wall1 = time.perf_counter()
        deadline = [t0 + _PLANNING_TIMEOUT]
        seen_plans = [0]
        timed_out = [False]
        # Asked after every control cycle: the lookups are made once.
        plans, arrived, stopped = daemon.plans, daemon.arrived, (Mode.FAULT, Mode.ESTOP)

        def until() -> bool:
            t = clock.now()
            if len(plans) != seen_plans[0]:
                seen_plans[0] = len(plans)
                path = plans[-1].path
                duration = 0.0 if path is None else Trajectory.from_path(path, profile).duration
                deadline[0] = t + duration + timeout
            if hook is not None and hook(daemon, be, t - t0):
                return True
            if arrived.is_set():
                return True
            if daemon.state in stopped:
                return stop_on_fault or t > deadline[0]
            if daemon.state is Mode.IDLE and daemon.transitions:
                return True  # the query found no path, or the planner failed
            if t > deadline[0]:
                timed_out[0] = True
                return True
            return False

        daemon.request_goal(goal)
        try:
            await daemon.run(until)
        finally:
            if telemetry is not None:
                await telemetry.close()
        virtual_s = clock.now() - t0
        wall_s = time.perf_counter() - wall1
        with contextlib.suppress(Exception):
            await be.drive.send(WheelSetpoint(0.0, 0.0))
        s = daemon.summary()
        truth = be.truth()
        err_m, err_deg = pose_error(truth, goal)
        if s["arrived"] and s["final_error_m"] is not None:
            err_m, err_deg = s["final_error_m"], s["final_heading_error_deg"]
        summary: dict[str, Any] = {
            "arrived": bool(s["arrived"]),
            "final_error_m": err_m,
            "final_heading_error_deg": err_deg,
            "collisions": len(be.robot.collisions),
            "max_cross_track_m": s["max_cross_track_m"],
            "rms_cross_track_m": s["rms_cross_track_m"],
            "max_wheel_accel": s["max_wheel_accel"],
            "sonar_corrections": s["sonar_corrections"],
            "reversals": s["reversals"],
            "non_cusp_stops": s["non_cusp_stops"],
            "virtual_s": virtual_s,
            "wall_s": wall_s,
            "hal": hal,
            "clock": "real" if be.realtime else "virtual",
            "mode": s["mode"],
            "reason": _end_reason(daemon, timed_out[0]),
            "max_wheel_accel_measured": s["max_wheel_accel_measured"],
            "length_m": (daemon.plans[0].path.length
                         if daemon.plans and daemon.plans[0].path else None),
            "plan_s": plan_s,
            "cycles": s["cycles"],
            "overruns": s["overruns"],
            "wheel_residual_peak": s["wheel_residual_peak"],
            "wheel_off_peak": s["wheel_off_peak"],
            "sonar_reject_peak": s["sonar_reject_peak"],
        }
        return MissionResult(summary, daemon, daemon.plans[0] if daemon.plans else None, be)


def _end_reason(daemon: Daemon, timed_out: bool) -> str:
    if daemon.arrived.is_set():
        return "arrived"
    if timed_out:
        return f"mission timeout in {daemon.state.value}"
    return f"{daemon.state.value}: {daemon.state_reason}"
