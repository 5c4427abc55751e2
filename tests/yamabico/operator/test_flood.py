"""The operator link under a flood: the loop keeps its rate and an ESTOP still stops at once.

A flooder process writes well-framed DRIVEs with random tags into the operator port's pty
as fast as the pty takes them (the port's full speed: a pty has no line rate, so the
daemon's reading is what limits it), and in the middle one unauthenticated ESTOP. The
daemon runs as ``yamabico daemon --hal sim`` does: the in-process simulated robot in real
time, the host's monotonic clock, 100 Hz, driving (a manual twist), with ``[control]
realtime_priority`` as on a robot (without the privilege it runs as usual and the rate
then depends on what else the machine runs). The flooder is niced, as the far end of a
radio link would not share the robot's cores. Asked: the mean rate over the flood within
2 % of 100 Hz, and the ESTOP at the drive, the simulated motors' targets at zero, within
20 ms of its write into the port, where it waits behind whatever the flood filled the port
with (both processes read ``CLOCK_MONOTONIC``, one clock for the whole host).
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import time
import tty
from pathlib import Path
from typing import Any

import pytest

from hal.clock import MonotonicClock
from hal.types import WheelSetpoint
from planner.geometry import Pose
from planner.world import World, map_from_polygons
from tools.cli.mission import open_sim_backends
from yamabico.config import DaemonConfig, parse_daemon_config
from yamabico.daemon import Daemon
from yamabico.operator import OperatorLink
from yamabico.states import Mode
from yamabico.tracking import Twist

pytestmark = [pytest.mark.asyncio, pytest.mark.hil, pytest.mark.wallclock]

ROOT = Path(__file__).resolve().parents[3]
KEY = b"the operator's key"
FLOOD_S = 4.0  # how long the flood lasts [s]
ESTOP_AT = 3.0  # when, into the flood, the ESTOP is written [s]
RATE_TOL = 0.02  # the loop's mean rate over the flood, relative [-]
ESTOP_WITHIN = 0.020  # ESTOP in the port -> the drive stopped [s]
#: The daemon as a robot runs it: its loop's thread under SCHED_FIFO (where permitted), so
#: the other programs of a loaded test machine do not delay its cycles.
CONFIG = parse_daemon_config({"control": {"realtime_priority": 10}})

#: The flooder: garbage DRIVEs (random tags) as fast as the pty takes them, one ESTOP.
FLOODER = r"""
import os, sys, threading, time
from hal.framing import FrameDecoder, encode_frame
from yamabico.operator import MAX_PAYLOAD, Drive, Estop, LinkCodec, Role
fd, seconds, estop_at = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
os.nice(int(sys.argv[4]) if len(sys.argv) > 4 else 0)
op = LinkCodec(b"not the key", Role.OPERATOR, session=bytes(8))
payload = FrameDecoder(MAX_PAYLOAD).feed(op.seal(Drive(0.5, 0.0)).data)[0]
blob = b"".join(encode_frame(payload[:-32] + os.urandom(32)) for _ in range(1000))
stop = op.seal(Estop(), authenticate=False).data
def write_all(data):
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
def drain():  # what the daemon answers, read as an operator's end reads it
    while True:
        try:
            if not os.read(fd, 65536):
                return
        except OSError:
            return
threading.Thread(target=drain, daemon=True).start()
t0 = time.monotonic()
sent, stamp = 0, None
while time.monotonic() - t0 < seconds:
    if stamp is None and time.monotonic() - t0 >= estop_at:
        write_all(stop)  # now in the port, behind what the flood filled it with
        stamp = time.monotonic()
    write_all(blob)
    sent += len(blob)
print(stamp, sent, time.monotonic() - t0, flush=True)
"""


class Watch:
    """Wraps the drive: when the daemon's e-stop reached it and stopped the motors."""

    def __init__(self, be: Any) -> None:
        self.estop_at: float | None = None
        self.targets_after: tuple[float, float] | None = None
        estop = be.drive.estop

        async def watched_estop() -> None:
            await estop()
            if self.estop_at is None:
                self.estop_at = time.monotonic()
                self.targets_after = be.targets()  # what the simulated motors act on

        be.drive.estop = watched_estop


async def test_a_flood_keeps_the_rate_and_an_estop_stops_within_20_ms() -> None:
    data = map_from_polygons([(0, 0), (20, 0), (20, 6), (0, 6)], [], name="hall")
    world = World(data)
    start = Pose(1.0, 3.0, 0.0)
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        async with open_sim_backends("sim", world, start, DaemonConfig().robot_config,
                                     realtime=True) as be:
            watch = Watch(be)
            daemon = Daemon(CONFIG, world, lambda s, g: None, be.drive,  # type: ignore[arg-type, return-value]
                            be.sonars, MonotonicClock(), start=start, truth=be.truth)
            link = OperatorLink(os.ttyname(slave), daemon, KEY)
            marks: dict[str, tuple[float, int]] = {}

            async def drive_and_flood() -> tuple[str, str]:
                while daemon.cycles < 20:
                    await asyncio.sleep(0.01)
                proc = await asyncio.create_subprocess_exec(
                    sys.executable, "-c", FLOODER, str(master), str(FLOOD_S), str(ESTOP_AT),
                    "10", pass_fds=(master,), cwd=ROOT, stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE)
                t0 = time.monotonic()
                while time.monotonic() - t0 < FLOOD_S + 1.0 and daemon.state is not Mode.ESTOP:
                    # Driving until the ESTOP, the keep-alive given in process.
                    daemon.manual(Twist(0.3, 0.0))
                    now = time.monotonic() - t0
                    if "a" not in marks and now >= 0.5:
                        marks["a"] = (time.monotonic(), daemon.cycles)
                    if "b" not in marks and now >= ESTOP_AT - 0.2:
                        marks["b"] = (time.monotonic(), daemon.cycles)
                    await asyncio.sleep(0.05)
                out, err = await proc.communicate()
                daemon.stop()
                link.stop()
                return out.decode(), err.decode()

            _, _, (out, err) = await asyncio.gather(daemon.run(), link.run(),
                                                    drive_and_flood())
    finally:
        os.close(master)
        os.close(slave)
    assert out, err
    stamp_s, sent_s, _ = out.split()
    stamp, sent = float(stamp_s), int(sent_s)
    stats = link.stats()
    # It was a flood: megabytes, nearly all of it shed unchecked.
    assert sent > 1_000_000 and stats.shed > 10 * stats.frames, (sent, stats)
    (ta, ca), (tb, cb) = marks["a"], marks["b"]
    rate = (cb - ca) / (tb - ta)
    assert abs(rate - 100.0) <= 100.0 * RATE_TOL, (rate, daemon.stats())
    assert daemon.state is Mode.ESTOP
    assert daemon.transitions[-1].source is Mode.MANUAL  # it was driving
    assert stats.estops_unauthenticated == 1
    assert watch.estop_at is not None
    assert watch.estop_at - stamp <= ESTOP_WITHIN, watch.estop_at - stamp
    assert watch.targets_after == (0.0, 0.0)
    assert daemon.last_setpoint == WheelSetpoint(0.0, 0.0)
