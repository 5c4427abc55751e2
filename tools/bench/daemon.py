"""The daemon benchmark: loop timing in real time, and ``yamabico sim``'s speed.

:func:`bench_daemon` drives the room-to-room mission of ``make demo`` (bundled office,
meeting room -> office N5) twice:

1. **real time**: the daemon at 100 Hz on the host's monotonic clock against the
   in-process simulated robot following the wall clock (:func:`tools.mission.open_sim_backends`
   with ``realtime=True``), for ``seconds`` of wall time. Reported: the cycle period's
   median, the 99th percentile of the jitter ``|period - 10 ms|``, the overruns, and the
   CPU share of one core the loop thread spends inside cycles (``time.thread_time``; the
   simulated physics the in-process drive steps when it is read is included, the
   planner's thread is not). Goal: p99 jitter <= 1 ms and CPU <= 10 % of a core.
   The same run again with the MCAP recorder and the live server on, and a live-view
   client subscribed to every topic (:mod:`tools.bench.live_client`, in a process of its
   own): the p99 jitter and the loop's CPU share with recording and a client.
2. **virtual time**: the same mission through :func:`tools.mission.run_mission`, as
   ``yamabico sim`` runs it; reported: simulated seconds per wall second.

The query is planned once, before either run, so that neither measures the planner.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hal.clock import MonotonicClock
from planner.geometry import Pose
from tools.bench.result import BenchResult
from tools.cli.cmd_demo import demo_mission
from tools.cli.mission import (
    MissionInputs,
    PlanCache,
    load_inputs,
    open_sim_backends,
    realtime_interpreter,
    run_mission,
)
from tools.cli.sinks import RunSinks, make_sinks, robot_info
from yamabico.daemon import Daemon

#: Speed goals of the loop: the p99 of its jitter [s], its share of one core [-].
JITTER_GOAL = 1e-3
CPU_GOAL = 0.10


async def _realtime(inputs: MissionInputs, cache: PlanCache, start: Pose, goal: Pose,
                    seconds: float, folder: Path | None) -> tuple[Daemon, float, float, str]:
    async with open_sim_backends("sim", inputs.world, start, inputs.config.robot_config,
                                 realtime=True) as be:
        clock = MonotonicClock()
        sinks = RunSinks()
        client: subprocess.Popen[str] | None = None
        if folder is not None:
            args = argparse.Namespace(telemetry=None, telemetry_every=1,
                                      record=str(folder / "bench.mcap"), live="127.0.0.1:0")
            sinks = make_sinks(args, inputs, robot_info(inputs, be.sonars.mounts, "bench"),
                               wall_clock=True)
            sinks.bind_clock(clock.now)
            # The live view's client is another program (Foxglove, a browser): another
            # process, as it would be.
            client = subprocess.Popen(
                [sys.executable, "-m", "tools.bench.live_client", sinks.live.url,
                 str(seconds + 1.0)], stdout=subprocess.PIPE, text=True)
        daemon = Daemon(inputs.config, inputs.world, cache, be.drive, be.sonars, clock,
                        start=start, truth=be.truth, rate_hz=100.0, telemetry=sinks.sink)
        daemon.request_goal(goal)
        t0, cpu0 = clock.now(), time.process_time()
        await daemon.run(lambda: clock.now() - t0 >= seconds)
        wall = clock.now() - t0
        process_cpu = (time.process_time() - cpu0) / wall
        await sinks.close()
        seen = ""
        if client is not None:
            out, _ = await asyncio.to_thread(client.communicate)
            counts = json.loads(out)["counts"] if out.strip() else {}
            st = sinks.stats()
            seen = (f"client received {counts.get('/pose/estimate', 0)} estimates of "
                    f"{daemon.cycles} cycles, {sum(counts.values())} messages; recorder "
                    f"wrote {st['record']['written']} records, dropped "
                    f"{st['record']['dropped']}; live server dropped "
                    f"{st['live']['dropped']} records and {sinks.live.frames_dropped} frames")
        return daemon, wall, process_cpu, seen


def bench_daemon(seconds: float = 60.0) -> BenchResult:
    """Daemon loop timing at 100 Hz in real time, and the virtual-time speed of a mission.

    Parameters
    ----------
    seconds
        Wall time of the real-time run [s].
    """
    inputs = load_inputs("office")
    start, goal = demo_mission()
    cache = PlanCache(inputs.planner())
    t0 = time.perf_counter()
    plan = cache.plan(start, goal)
    plan_s = time.perf_counter() - t0
    res = BenchResult(
        "daemon: 100 Hz loop on the in-process sim (real time), and yamabico sim's speed",
        ["run", "cycles", "period p50 ms", "jitter p99 ms", "overruns", "loop CPU",
         "process CPU", "sim s / wall s", "state"],
    )
    if plan.status != "ok":
        res.notes.append(f"no path for the demo mission: {plan.reason}")
        return res
    verdicts = []
    # As yamabico daemon runs it.
    previous = realtime_interpreter()
    with tempfile.TemporaryDirectory() as tmp:
        for label, folder in (("", None), (", recording + live client", Path(tmp))):
            daemon, wall, process_cpu, seen = asyncio.run(
                _realtime(inputs, cache, start, goal, seconds, folder))
            st = daemon.stats()
            res.rows.append([
                f"real time, {wall:.0f} s{label}", str(st.cycles),
                f"{1e3 * st.period_p50:.3f}", f"{1e3 * st.jitter_p99:.3f}", str(st.overruns),
                f"{100 * st.cpu_share:.1f} %", f"{100 * process_cpu:.1f} %", "1 (real time)",
                daemon.state.value,
            ])
            if seen:
                res.notes.append(seen)
            verdicts.append((label or ", nothing recorded", st))
    sys.setswitchinterval(previous)
    result = asyncio.run(run_mission(inputs, start, goal, planner=cache))
    s = result.summary
    vst = result.daemon.stats()
    res.rows.append([
        f"virtual, {s['virtual_s']:.0f} s sim", str(vst.cycles), "10.000 (virtual)", "0",
        str(vst.overruns), "-", "-", f"{s['virtual_s'] / s['wall_s']:.1f}",
        s["mode"],
    ])
    for label, st in verdicts:
        ok_j = st.jitter_p99 <= JITTER_GOAL
        ok_c = st.cpu_share <= CPU_GOAL
        res.notes.append(
            f"real time{label}: goal p99 jitter <= {1e3 * JITTER_GOAL:g} ms: "
            f"{'met' if ok_j else 'NOT met'}; goal loop CPU <= {100 * CPU_GOAL:g} % of a "
            f"core: {'met' if ok_c else 'NOT met'}")
    res.notes.append(
        f"mission: {plan.path.length if plan.path else 0.0:.1f} m, planned once in "
        f"{plan_s:.1f} s (not timed); virtual run arrived: {s['arrived']}, error "
        f"{100 * s['final_error_m']:.1f} cm; max lateness {1e3 * st.lateness_max:.2f} ms"
    )
    res.notes.append(
        "loop CPU: loop thread inside cycles (includes the in-process physics the drive "
        "steps on each read); process CPU: the whole process, physics task included"
    )
    return res
