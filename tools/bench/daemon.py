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
   The same run again with the MCAP recorder on; again with the recorder, the live
   server and a live-view client subscribed to every topic
   (:mod:`tools.bench.live_client`, in a process of its own at nice 10, as a viewer on
   the operator's computer would not share the robot's cores); and once with the JSON
   Lines telemetry (a writer thread in the loop's process). The recorder and the live
   server run in worker processes (:mod:`yamabico.recording.process`): the notes give
   their CPU share beside the loop's. All four with plain scheduling, then again with
   ``[control] realtime_priority`` (SCHED_FIFO for the loop's thread, where permitted):
   on a shared, loaded computer plain scheduling measures the other programs as much as
   the loop.
2. **virtual time**: the same mission through :func:`tools.mission.run_mission`, as
   ``yamabico sim`` runs it; reported: simulated seconds per wall second.
3. **flood**: the daemon at 100 Hz in real time as above, serving the operator link on a
   pty, driving (a manual twist given in process), while a writer process floods the pty
   with well-framed DRIVEs carrying random tags as fast as the pty takes them, and every
   second one unauthenticated ESTOP (the daemon is reset in process after each). Reported:
   the loop's mean rate over the flood, the p99 of its jitter, its overruns, the flood's
   size and how much of it the link shed unchecked, and the ESTOP latency from the moment
   the writer's ``write`` of it began (it goes into the port behind whatever the flood had
   filled the port with) to the drive's e-stop (both processes read ``CLOCK_MONOTONIC``;
   :func:`pair_estops`), with the ESTOPs never honoured.
   Twice: with plain scheduling and with ``[control] realtime_priority`` (SCHED_FIFO for
   the loop's thread, where permitted). The writer runs at nice 10
   (:data:`FAR_END_NICE`), as the far end of a radio link would not share the robot's
   cores. Goals: the rate within 2 % of 100 Hz,
   ESTOP within 20 ms.
4. **intake**: what one 64 KiB read costs the link's intake with its budget spent, for
   floods of random-tag DRIVEs, ESTOP look-alikes and ESTOPs (:func:`_intake_costs`).

The query is planned once, before either run, so that neither measures the planner.
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import dataclasses
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.clock import MonotonicClock
from planner.geometry import Pose
from planner.world import World, map_from_polygons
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
from tools.cli.sinks import make_sinks, robot_info
from yamabico.config import DaemonConfig, parse_daemon_config
from yamabico.daemon import Daemon
from yamabico.operator import OperatorLink
from yamabico.states import Mode
from yamabico.tracking import Twist

#: Speed goals of the loop: the p99 of its jitter [s], its share of one core [-].
JITTER_GOAL = 1e-3
CPU_GOAL = 0.10
#: Goals under a flood: the loop's rate within this of nominal [-], ESTOP latency [s].
FLOOD_RATE_GOAL = 0.02
FLOOD_ESTOP_GOAL = 0.020
#: The priority the flood's second run gives the loop's thread.
REALTIME_PRIORITY = 10
#: Niceness of the processes that stand for the far end (the flood's writer, the live
#: view's client): they would run on the operator's computer, not the robot's cores.
FAR_END_NICE = 10
_ROOT = Path(__file__).resolve().parents[2]
#: Bytes of one flood frame on the wire (a DRIVE with its tag, framed).
_FRAME_BYTES = 63


def flood_writer(fd: int, seconds: float, estop_every: float, nice: int = FAR_END_NICE
                 ) -> None:
    """Flood ``fd`` for ``seconds`` with garbage DRIVEs, an ESTOP every ``estop_every`` s.

    Run in a process of its own (``python -c``); prints, one line each, ``estop <before>
    <after>``: the ``time.monotonic()`` just before every ESTOP's write began and just after
    it returned (the ESTOP went into the port, behind what the flood filled it with,
    between the two), then ``bytes <n>``. What the daemon answers is read and thrown away,
    as an operator's end would read it.
    """
    import threading

    from hal.framing import FrameDecoder, encode_frame
    from yamabico.operator import MAX_PAYLOAD, Drive, Estop, LinkCodec, Role

    os.nice(nice)
    op = LinkCodec(b"not the robot's key", Role.OPERATOR, session=bytes(8))
    payload = FrameDecoder(MAX_PAYLOAD).feed(op.seal(Drive(0.5, 0.0)).data)[0]
    blob = b"".join(encode_frame(payload[:-32] + os.urandom(32)) for _ in range(1000))
    stop = op.seal(Estop(), authenticate=False).data

    def write_all(data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]

    def drain() -> None:
        while True:
            try:
                if not os.read(fd, 65536):
                    return
            except OSError:
                return

    threading.Thread(target=drain, daemon=True).start()
    t0 = time.monotonic()
    sent = 0
    due = t0 + estop_every
    while time.monotonic() - t0 < seconds:
        if time.monotonic() >= due:
            before = time.monotonic()
            write_all(stop)
            after = time.monotonic()
            # The reader may stop the drive before this (niced) process runs again: only
            # the stamp taken before the write is sure to precede the e-stop.
            print("estop", before, after, flush=True)
            due += estop_every
        write_all(blob)
        sent += len(blob)
    print("bytes", sent, flush=True)


async def _flood(config: DaemonConfig, seconds: float) -> dict[str, Any]:
    """One flood run (module docstring); its figures."""
    data = map_from_polygons([(0, 0), (40, 0), (40, 6), (0, 6)], [], name="hall")
    world = World(data)
    start = Pose(1.0, 3.0, 0.0)
    master, slave = os.openpty()
    tty.setraw(slave)
    estops: list[float] = []
    try:
        async with open_sim_backends("sim", world, start, config.robot_config,
                                     realtime=True) as be:
            estop = be.drive.estop

            async def watched_estop() -> None:
                await estop()
                estops.append(time.monotonic())

            be.drive.estop = watched_estop  # type: ignore[method-assign]
            clock = MonotonicClock()
            daemon = Daemon(config, world, lambda s, g: None, be.drive,  # type: ignore[arg-type, return-value]
                            be.sonars, clock, start=start, truth=be.truth)
            link = OperatorLink(os.ttyname(slave), daemon, b"the robot's key")
            code = ("import sys; from tools.bench.daemon import flood_writer; "
                    "flood_writer(int(sys.argv[1]), float(sys.argv[2]), 1.0)")
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-c", code, str(master), str(seconds), pass_fds=(master,),
                cwd=_ROOT, stdout=subprocess.PIPE)

            async def drive() -> None:
                while proc.returncode is None:
                    # Reset only once the e-stop reached the drive: a reset in between
                    # would clear it before it was sent, and the ESTOP would go unmeasured.
                    if daemon.state is Mode.ESTOP and be.drive.health().estopped:
                        await daemon.reset()
                    if daemon.state in (Mode.IDLE, Mode.MANUAL):
                        daemon.manual(Twist(0.2, 0.0))
                    await asyncio.sleep(0.05)

            async def stop_after() -> bytes:
                out, _ = await proc.communicate()
                daemon.stop()
                link.stop()
                return out

            t0, cpu0 = time.monotonic(), time.process_time()
            out, *_ = await asyncio.gather(stop_after(), daemon.run(), link.run(), drive())
            wall = time.monotonic() - t0
            cpu = (time.process_time() - cpu0) / wall
    finally:
        os.close(master)
        os.close(slave)
    writes: list[EstopWrite] = []
    sent = 0
    for line in out.decode().splitlines():
        word, *values = line.split()
        if word == "estop":
            writes.append(EstopWrite(float(values[0]), float(values[1])))
        elif word == "bytes":
            sent = int(values[0])
    latencies = pair_estops(writes, estops)
    # How often the drive stopped before the writer's stamp after its write.
    early = sum(w.before + lat < w.after for w, lat in zip(writes, latencies, strict=True))
    st, ls = daemon.stats(), link.stats()
    return {"stats": st, "rate": st.cycles / wall, "process_cpu": cpu, "mb": sent / 1e6,
            "seconds": wall, "frames": sent // _FRAME_BYTES, "shed": ls.shed,
            "checked": ls.frames, "latencies": latencies, "early": early,
            "state": daemon.state.value}


@dataclass(frozen=True, slots=True)
class EstopWrite:
    """One ESTOP the flood writer put into the port.

    Parameters
    ----------
    before, after
        ``time.monotonic()`` just before the write began and just after it returned [s].
    """

    before: float
    after: float


def pair_estops(writes: list[EstopWrite], stops: list[float]) -> list[float]:
    """Each write's latency to the drive's e-stop [s]; ``inf`` for one never honoured.

    Write ``k`` owns the first e-stop at or after its ``before`` and before the next
    write's ``before``: the ESTOP cannot act before its write began, and an e-stop after
    the next write began may be that one's. The latency is counted from ``before``, so it
    includes any wait for room in the port and is never below the true one; counting from
    ``after`` would pair a write with the next second's e-stop whenever the drive stopped
    before the (niced) writer ran again to take its stamp.
    """
    stops = sorted(stops)
    out: list[float] = []
    for k, w in enumerate(writes):
        limit = writes[k + 1].before if k + 1 < len(writes) else math.inf
        i = bisect.bisect_left(stops, w.before)
        out.append(stops[i] - w.before if i < len(stops) and stops[i] < limit else math.inf)
    return out


def _intake_costs(res: BenchResult, repeats: int = 50) -> None:
    """What one 64 KiB read costs the operator link's intake once its budget is spent.

    :meth:`~yamabico.operator.FrameIntake.feed` timed (``time.perf_counter``, the median
    and the longest of ``repeats``) on four floods cut to whole frames: random-tag DRIVEs,
    ESTOP look-alikes with a bad CRC, unauthenticated ESTOPs and ESTOPs with (wrong)
    tags; a note on ``res`` with the frames and ESTOPs found per read.
    """
    from hal.framing import FrameDecoder, encode_frame
    from yamabico.operator import MAX_PAYLOAD, Drive, Estop, FrameIntake, LinkCodec, Role

    op = LinkCodec(b"not the robot's key", Role.OPERATOR, session=bytes(8))
    drive = FrameDecoder(MAX_PAYLOAD).feed(op.seal(Drive(0.5, 0.0)).data)[0]
    real = op.seal(Estop(), authenticate=False).data
    # The last byte before the delimiter changed: the CRC no longer matches.
    fake = real[:-2] + bytes([real[-2] % 255 + 1]) + real[-1:]

    def read_of(make: Any) -> bytes:
        out = bytearray()
        while True:
            frame = make()
            if len(out) + len(frame) > 65536:
                return bytes(out)
            out += frame

    floods = {
        "random-tag DRIVEs": read_of(lambda: encode_frame(drive[:-32] + os.urandom(32))),
        "ESTOP look-alikes (bad CRC)": read_of(lambda: fake),
        "unauthenticated ESTOPs": read_of(
            lambda: op.seal(Estop(), authenticate=False).data),
        "ESTOPs with tags": read_of(lambda: op.seal(Estop()).data),
    }
    parts = []
    for name, data in floods.items():
        intake = FrameIntake(MAX_PAYLOAD, check_rate=1e-6, check_burst=1.0)
        intake.feed(data, 0.0)  # spends the one token; no time passes after
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            batch = intake.feed(data, 0.0)
            times.append(time.perf_counter() - t0)
        parts.append(f"{name}: {batch.shed:,} frames, {batch.estops_found:,} ESTOPs found, "
                     f"median {1e3 * statistics.median(times):.2f} ms, max "
                     f"{1e3 * max(times):.2f} ms")
    res.notes.append("intake, budget spent, one read of 64 KiB: " + "; ".join(parts))


def _flood_rows(res: BenchResult, seconds: float) -> None:
    """Run the flood twice (module docstring, run 3); add its rows and notes to ``res``."""
    for label, cfg in (("plain", DaemonConfig()),
                       (f"SCHED_FIFO {REALTIME_PRIORITY}", parse_daemon_config(
                           {"control": {"realtime_priority": REALTIME_PRIORITY}}))):
        f = asyncio.run(_flood(cfg, seconds))
        st = f["stats"]
        lat = f["latencies"]
        res.rows.append([
            f"flood, {label}, {f['seconds']:.0f} s", str(st.cycles),
            f"{1e3 * st.period_p50:.3f}", f"{1e3 * st.jitter_p99:.3f}", str(st.overruns),
            f"{100 * st.cpu_share:.1f} %", f"{100 * f['process_cpu']:.1f} %",
            "1 (real time)", f["state"],
        ])
        ok_rate = abs(f["rate"] - 100.0) <= 100.0 * FLOOD_RATE_GOAL
        ok_estop = bool(lat) and max(lat) <= FLOOD_ESTOP_GOAL
        res.notes.append(
            f"flood, {label}: mean rate {f['rate']:.2f} Hz ({'met' if ok_rate else 'NOT met'}"
            f"); {f['mb'] / f['seconds']:.1f} MB/s of frames "
            f"({f['frames'] / f['seconds']:,.0f} a second), "
            f"{f['shed'] / max(f['shed'] + f['checked'], 1):.1%} of them shed unchecked; "
            f"{len(lat)} ESTOPs ({sum(math.isinf(x) for x in lat)} never honoured), from "
            f"the start of the write into the port to the drive's e-stop: median "
            + (f"{1e3 * statistics.median(lat):.1f} ms, max {1e3 * max(lat):.1f} ms"
               if lat else "-") + f" ({'met' if ok_estop else 'NOT met'}); "
            f"{f['early']} stopped before the writer's write returned")
    res.notes.append(
        f"flood goals: rate within {100 * FLOOD_RATE_GOAL:g} % of 100 Hz, every ESTOP "
        f"within {1e3 * FLOOD_ESTOP_GOAL:g} ms; load average of the host afterwards "
        f"{os.getloadavg()[0]:.1f} (2 cores)")


@dataclasses.dataclass(frozen=True)
class _Sinks:
    """What a real-time run records: the MCAP file, the live view (with a client), JSONL."""

    label: str
    record: bool = False
    live: bool = False
    jsonl: bool = False


#: The real-time runs, in order (module docstring).
_REALTIME_RUNS = (
    _Sinks("nothing recorded"),
    _Sinks("recording", record=True),
    _Sinks("recording + live client", record=True, live=True),
    _Sinks("JSON Lines telemetry", jsonl=True),
)


def _worker_cpu(pid: int) -> float:
    """CPU time a worker process used so far [s] (Linux's /proc; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _niced() -> None:
    """In a far-end child process before it runs: lower its priority."""
    os.nice(FAR_END_NICE)


async def _realtime(inputs: MissionInputs, cache: PlanCache, start: Pose, goal: Pose,
                    seconds: float, folder: Path, what: _Sinks
                    ) -> tuple[Daemon, float, float, str]:
    async with open_sim_backends("sim", inputs.world, start, inputs.config.robot_config,
                                 realtime=True) as be:
        clock = MonotonicClock()
        client: subprocess.Popen[str] | None = None
        args = argparse.Namespace(
            telemetry=str(folder / "bench.jsonl") if what.jsonl else None, telemetry_every=1,
            record=str(folder / "bench.mcap") if what.record else None,
            live="127.0.0.1:0" if what.live else None)
        sinks = make_sinks(args, inputs, robot_info(inputs, be.sonars.mounts, "bench"),
                           wall_clock=True)
        sinks.bind_clock(clock.now)
        if sinks.live is not None:
            # The live view's client is another program (Foxglove, a browser) on the
            # operator's computer: another process, niced as the flood's writer is.
            client = subprocess.Popen(
                [sys.executable, "-m", "tools.bench.live_client", sinks.live.url,
                 str(seconds + 1.0)], stdout=subprocess.PIPE, text=True,
                preexec_fn=_niced)
        workers = [w for w in (sinks.recorder, sinks.live) if w is not None]
        daemon = Daemon(inputs.config, inputs.world, cache, be.drive, be.sonars, clock,
                        start=start, truth=be.truth, rate_hz=100.0, telemetry=sinks.sink)
        daemon.request_goal(goal)
        t0, cpu0 = clock.now(), time.process_time()
        w0 = [_worker_cpu(w.pid) for w in workers]
        await daemon.run(lambda: clock.now() - t0 >= seconds)
        wall = clock.now() - t0
        process_cpu = (time.process_time() - cpu0) / wall
        worker_cpu = [(_worker_cpu(w.pid) - c) / wall for w, c in zip(workers, w0, strict=True)]
        await sinks.close()
        st = sinks.stats()
        seen = []
        for name, share in zip(("recorder", "live server"), worker_cpu, strict=False):
            seen.append(f"{name}'s worker {100 * share:.1f} % of a core")
        if "record" in st:
            seen.append(f"recorder wrote {st['record']['written']} records, dropped "
                        f"{st['record']['dropped']}")
        if client is not None and sinks.live is not None:
            out, _ = await asyncio.to_thread(client.communicate)
            counts = json.loads(out)["counts"] if out.strip() else {}
            seen.append(f"client received {counts.get('/pose/estimate', 0)} estimates of "
                        f"{daemon.cycles} cycles, {sum(counts.values())} messages; live "
                        f"server dropped {st['live']['dropped']} records and "
                        f"{sinks.live.frames_dropped} frames")
        if "telemetry" in st:
            seen.append(f"JSON Lines wrote {st['telemetry']['written']} records, dropped "
                        f"{st['telemetry']['dropped']}")
        return daemon, wall, process_cpu, f"{what.label}: " + "; ".join(seen)


def bench_daemon(seconds: float = 20.0, flood_seconds: float = 10.0) -> BenchResult:
    """Daemon loop timing at 100 Hz in real time, the virtual-time speed of a mission, and
    the loop and ESTOP under a flood on the operator port.

    Parameters
    ----------
    seconds
        Wall time of each real-time run [s].
    flood_seconds
        Wall time of each flood run [s].
    """
    inputs = load_inputs("office")
    start, goal = demo_mission()
    cache = PlanCache(inputs.planner())
    t0 = time.perf_counter()
    plan = cache.plan(start, goal)
    plan_s = time.perf_counter() - t0
    res = BenchResult(
        "daemon: 100 Hz loop on the in-process sim (real time), yamabico sim's speed, and "
        "the loop under a flood on the operator port",
        ["run", "cycles", "period p50 ms", "jitter p99 ms", "overruns", "loop CPU",
         "process CPU", "sim s / wall s", "state"],
    )
    if plan.status != "ok":
        res.notes.append(f"no path for the demo mission: {plan.reason}")
        return res
    verdicts = []
    # As yamabico daemon runs it.
    previous = realtime_interpreter()
    fifo = dataclasses.replace(inputs, config=dataclasses.replace(
        inputs.config, control=dataclasses.replace(inputs.config.control,
                                                   realtime_priority=REALTIME_PRIORITY)))
    with tempfile.TemporaryDirectory() as tmp:
        for sched, run_inputs in (("plain", inputs), (f"SCHED_FIFO {REALTIME_PRIORITY}", fifo)):
            for what in _REALTIME_RUNS:
                daemon, wall, process_cpu, seen = asyncio.run(
                    _realtime(run_inputs, cache, start, goal, seconds, Path(tmp), what))
                st = daemon.stats()
                label = f"{sched}, {what.label}"
                res.rows.append([
                    f"real time, {wall:.0f} s, {label}", str(st.cycles),
                    f"{1e3 * st.period_p50:.3f}", f"{1e3 * st.jitter_p99:.3f}",
                    str(st.overruns), f"{100 * st.cpu_share:.1f} %",
                    f"{100 * process_cpu:.1f} %", "1 (real time)", daemon.state.value,
                ])
                if what != _REALTIME_RUNS[0]:
                    res.notes.append(f"real time, {sched}, {seen}")
                verdicts.append((f", {label}", st))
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
    _flood_rows(res, flood_seconds)
    _intake_costs(res)
    return res
