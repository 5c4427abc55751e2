"""The worker process itself: taking a plan mid-run imports nothing; a live server's
worker stops promptly with a client that reads and one that reads nothing."""

from __future__ import annotations

import base64
import json
import logging
import os
import pickle
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from hal.types import yamabico11_sonars
from planner.config import RobotConfig
from planner.curves import ArcSpec, LineSpec, PieceSpec
from planner.curves import Path as PlanPath
from planner.geometry import Pose
from planner.query import Plan
from yamabico.recording.model import RobotInfo, topics
from yamabico.recording.sink import Encoded
from yamabico.telemetry import TelemetryRecord, WheelSpeeds

pytestmark = pytest.mark.wallclock

ROOT = Path(__file__).resolve().parents[3]

_UNPICKLE = textwrap.dedent("""
    import pickle, sys
    import yamabico.recording.worker
    data = sys.stdin.buffer.read()
    before = set(sys.modules)
    pickle.loads(data)
    print(" ".join(sorted(set(sys.modules) - before)))
""")


def _plan() -> Plan:
    start = Pose(1.0, 1.0, 0.0)
    path = PlanPath.from_segments(
        start, PieceSpec(1, (LineSpec(1.0), ArcSpec(0.5, 1.0)), smooth=True),
        PieceSpec(-1, (LineSpec(0.5),)))
    return Plan.ok(start, path.end, start, path.end, path, path.length,
                   RobotConfig().limits())


def test_a_plan_frame_imports_nothing_in_the_worker() -> None:
    # The planner's modules load with the worker, before it says it is ready: loading
    # them on the first plan took seconds of a loaded machine mid-run, while the worker
    # read no record and a live client got none.
    data = pickle.dumps(_plan(), pickle.HIGHEST_PROTOCOL)
    out = subprocess.run([sys.executable, "-c", _UNPICKLE], input=data, cwd=ROOT,
                         capture_output=True, check=True)
    assert out.stdout.decode().split() == []


ROBOT = RobotInfo(0.165, 0.25, yamabico11_sonars(), "room", 2.0, 0.3, 0.1, "test")


def _record(i: int) -> TelemetryRecord:
    p = Pose(0.01 * i, 1.0, 0.0)
    return TelemetryRecord(
        t=0.01 * i, mode="following", ref=p, est=p, true=None, v_cmd=WheelSpeeds(1.0, 1.0),
        v_meas=WheelSpeeds(1.0, 1.0), sonar=(1.0,) * 7, correction=None, odom=p,
        reason="plan")


def _stalled_client(port: int, channels: int) -> socket.socket:
    """A client that opens the connection, subscribes to every channel and reads nothing."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               "Sec-WebSocket-Version: 13\r\n"
               "Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n").encode())
    reply = b""
    while b"\r\n\r\n" not in reply:
        reply += s.recv(1)  # byte by byte: nothing of the frames after it is read
    assert reply.startswith(b"HTTP/1.1 101"), reply
    payload = json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": i} for i in range(1, channels + 1)]}).encode()
    mask = os.urandom(4)
    masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    s.sendall(struct.pack("!BBH", 0x81, 0x80 | 126, len(payload)) + mask + masked)
    return s


@pytest.mark.asyncio
async def test_a_live_worker_stops_promptly_whatever_its_clients_read(
        caplog: pytest.LogCaptureFixture, capfd: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("websockets", reason="the 'live' extra is not installed")
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    from yamabico.recording.process import live_process

    # A latched scene far larger than the socket buffers: the stalled client's connection
    # is full as soon as it subscribes, and stays so.
    big = Encoded("/net", 0, json.dumps({"pad": "x" * (16 << 20)}).encode())
    live = live_process("127.0.0.1", 0, ROBOT, [big])
    live.ready()
    port = int(live.url.rsplit(":", 1)[1])
    stalled = _stalled_client(port, len(topics(ROBOT.mounts)))
    closed: list[int | None] = []

    def read() -> None:
        with connect(live.url, subprotocols=[Subprotocol("foxglove.websocket.v1")],
                     compression=None, max_size=1 << 26) as ws:
            ws.recv(timeout=10)  # serverInfo
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 0,
                                                                      "channelId": 1}]}))
            try:
                while True:
                    ws.recv(timeout=30)
            except ConnectionClosed as exc:
                closed.append(exc.rcvd.code if exc.rcvd is not None else None)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        for i in range(200):
            live.submit(_record(i))
        await live.flush()
        t0 = time.monotonic()
        with caplog.at_level(logging.ERROR, logger="yamabico.recording.process"):
            await live.close()
        took = time.monotonic() - t0
    finally:
        stalled.close()
    reader.join(10)
    # Bounded by the worker's own waits (a second for its clients, then its exit), far
    # below the proxy's backstop, after which it would be killed.
    assert took < 5.0
    assert live._proc.returncode == 0
    assert [r.getMessage() for r in caplog.records] == []
    st = live.stats()
    assert st.written == 200 and st.dropped == 0 and st.error is None
    assert closed == [1001]  # the reading client was told the run is over
    assert "gave up" not in capfd.readouterr().err
