"""The local server of ``yamabico view``: the page's static files and the run it shows.

:class:`ViewServer` serves, on 127.0.0.1 by default, the page shipped as package data
(``tools/cli/viewer/static``: nothing is downloaded at run time), ``config.json`` (live or
replay) and, for a replay, ``recording.json``: the messages the page draws, from an MCAP
recording (:func:`~yamabico.recording.reader.read_recording`) or from a JSON Lines
telemetry file with its map (and net), turned into the same messages by the record
model. For a live view the page connects itself to the daemon's Foxglove WebSocket
server.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any

from yamabico.recording.model import (
    MessageBuilder,
    RobotInfo,
    TimeBase,
    static_messages,
)
from yamabico.recording.reader import read_recording, records_from_jsonl

from ..mission import MissionInputs

__all__ = ["PAGE_TOPICS", "ViewServer", "jsonl_replay", "mcap_replay"]

#: The topics the page draws (and the sonar ones).
PAGE_TOPICS = ("/map", "/net", "/plan", "/tf_static", "/pose/estimate", "/pose/true",
               "/wheels", "/mode")
_STATIC = {"index.html": "text/html", "viewer.js": "text/javascript",
           "viewer.css": "text/css"}


def _wanted(topic: str) -> bool:
    return topic in PAGE_TOPICS or topic.startswith("/sonar/")


def mcap_replay(path: str | Path) -> dict[str, Any]:
    """The page's replay document of an MCAP recording.

    Raises
    ------
    yamabico.recording.reader.RecordingError
        For a file that is not a readable recording.
    """
    rec = read_recording(path)
    robot = rec.robot()
    msgs = [{"topic": m.topic, "t": m.log_time / 1e9, "data": m.data}
            for m in rec.all() if _wanted(m.topic)]
    note = "" if rec.complete else f" ({rec.note})"
    return {"source": f"{path}{note}", "robot": {"r0": robot.r0}, "messages": msgs}


def jsonl_replay(path: str | Path, inputs: MissionInputs, robot: RobotInfo) -> dict[str, Any]:
    """The page's replay document of a JSON Lines telemetry file, on its map and net.

    Raises
    ------
    yamabico.recording.reader.RecordingError
        For a file that is not telemetry.
    """
    records = records_from_jsonl(path)
    tb = TimeBase(wall=False, epoch_ns=0)
    builder = MessageBuilder(robot)
    msgs = [{"topic": m.topic, "t": m.log_time / 1e9, "data": m.data}
            for m in static_messages(0, inputs.map_data, inputs.net, robot)]
    for r in records:
        ns = tb.log_time(r.t)
        msgs += [{"topic": m.topic, "t": m.log_time / 1e9, "data": m.data}
                 for m in builder.cycle(ns, r) if _wanted(m.topic)]
    return {"source": str(path), "robot": {"r0": robot.r0}, "messages": msgs}


@dataclass(frozen=True)
class _Content:
    config: bytes
    recording: bytes | None


class ViewServer:
    """Serves the page (module docstring) from a thread of its own.

    Parameters
    ----------
    host, port
        Where to listen (port 0: any free port; :attr:`url` tells).
    live
        The daemon's live server (``ws://host:port``) for a live view, or ``None``.
    replay
        The replay document (:func:`mcap_replay`, :func:`jsonl_replay`) otherwise.

    Raises
    ------
    OSError
        When the address cannot be bound.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, live: str | None = None,
                 replay: dict[str, Any] | None = None) -> None:
        if (live is None) == (replay is None):
            raise ValueError("a view shows either a live server or a replay")
        config = {"mode": "live", "url": live} if live is not None else {"mode": "replay"}
        content = _Content(json.dumps(config).encode(),
                           None if replay is None else json.dumps(replay).encode())
        files = resources.files(__package__) / "static"
        pages = {name: (files / name).read_bytes() for name in _STATIC}

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                name = self.path.split("?")[0].lstrip("/") or "index.html"
                if name in pages:
                    self._send(200, _STATIC[name], pages[name])
                elif name == "config.json":
                    self._send(200, "application/json", content.config)
                elif name == "recording.json" and content.recording is not None:
                    self._send(200, "application/json", content.recording)
                else:
                    self._send(404, "text/plain", b"not found")

            def _send(self, code: int, kind: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: Any) -> None:
                """Quiet: the command prints its one line."""

        self._httpd = ThreadingHTTPServer((host, port), Handler)
        self._httpd.daemon_threads = True
        self.url = f"http://{host}:{self._httpd.server_address[1]}/"
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Serve from a thread until :meth:`close`."""
        self._thread = threading.Thread(target=self._httpd.serve_forever,
                                        name="yamabico-view", daemon=True)
        self._thread.start()

    def serve_forever(self) -> None:
        """Serve in this thread (until interrupted)."""
        self._httpd.serve_forever()

    def close(self) -> None:
        """Stop serving."""
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(5.0)
        self._httpd.server_close()
