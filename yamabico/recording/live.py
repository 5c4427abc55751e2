"""The live view: the recorded topics served over the Foxglove WebSocket protocol.

:class:`LiveServer` serves subprotocol ``foxglove.websocket.v1`` (websockets, the ``live``
extra) on a socket it binds when it is made (127.0.0.1 by default, so a bad address or a
port in use is a start-up error). On connecting, a client gets ``serverInfo`` (no
capabilities; the robot's :meth:`~yamabico.recording.model.RobotInfo.to_metadata` as
metadata) and one ``advertise`` of every topic (JSON encoding, JSON schema); it may
``subscribe`` and ``unsubscribe``, and receives binary message-data frames (opcode 1,
subscription id, log time [ns], the JSON payload). A latched topic (map, net, plan,
transducer frames, mode) sends its latest message at once to a new subscriber.

It is read-only: no capability that lets a client publish, set parameters or call
services is offered, every other request is answered with an error status and
ignored, and the server holds no reference to the daemon: nothing a client sends can
reach the robot.

The control loop's timing does not suffer: ``yamabico sim`` and ``yamabico daemon`` run
the server in a worker process (:mod:`yamabico.recording.process`) on a socket they bind;
there its event loop runs in a thread of its own, messages are built and encoded in that
thread (:class:`~yamabico.recording.sink.ThreadedMessageSink`), and each client has a
bounded queue of frames with a sender of its own: a client that reads too slowly loses
frames (counted), never delays the others or the robot.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from yamabico.recording.model import Message, RobotInfo, TimeBase, topics
from yamabico.recording.schemas import SCHEMAS
from yamabico.recording.sink import Encoded, ThreadedMessageSink

__all__ = ["DEFAULT_HOST", "SUBPROTOCOL", "LiveServer", "listen", "parse_listen"]

_log = logging.getLogger(__name__)

#: The WebSocket subprotocol of the Foxglove WebSocket protocol, version 1.
SUBPROTOCOL = "foxglove.websocket.v1"
#: Where the server listens unless told otherwise.
DEFAULT_HOST = "127.0.0.1"
_MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")
_STATUS_ERROR = 2


def parse_listen(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host is :data:`DEFAULT_HOST` when omitted.

    Raises
    ------
    ValueError
        For a port that is not a whole number in 0..65535 (0: any free port).
    """
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"--live must be [HOST:]PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"--live port must be in 0..65535, got {port}")
    return host, port


def listen(host: str, port: int) -> socket.socket:
    """A TCP socket bound to ``host:port`` and listening (port 0: any free port).

    Raises
    ------
    OSError
        When the address cannot be bound (in use, not local).
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(16)
    except OSError:
        sock.close()
        raise
    return sock


@dataclass
class _Client:
    ws: Any
    peer: str
    subs: dict[int, int] = field(default_factory=dict)  # subscription id -> channel id
    by_channel: dict[int, int] = field(default_factory=dict)  # channel id -> subscription
    frames: collections.deque[bytes] = field(default_factory=collections.deque)
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    dropped: int = 0
    sent: int = 0


class LiveServer(ThreadedMessageSink):
    """The Foxglove WebSocket server of the live view (module docstring).

    Parameters
    ----------
    host, port
        Where to listen (port 0: any free port; :attr:`port` is the one bound).
    robot
        The robot; its transducers name the sonar channels.
    static
        The static messages, latched for every client.
    time_base, clock, every, max_pending, poll, timeout
        See :class:`~yamabico.recording.sink.ThreadedMessageSink`.
    client_frames
        Frames held per client while it reads too slowly; beyond, frames are dropped.
    max_clients
        Clients served at once; more are refused.
    sock
        A socket already listening (:func:`listen`) to serve instead of binding
        ``host:port`` (which then only name it); the server closes it.

    Raises
    ------
    OSError
        When the address cannot be bound (in use, not local).
    ImportError
        Without the ``websockets`` package.
    """

    def __init__(
        self,
        host: str,
        port: int,
        robot: RobotInfo,
        static: Sequence[Message | Encoded] = (),
        *,
        time_base: TimeBase | None = None,
        clock: Callable[[], float] | None = None,
        every: int = 1,
        max_pending: int = 10_000,
        poll: float = 0.05,
        timeout: float = 2.0,
        client_frames: int = 2_000,
        max_clients: int = 8,
        sock: socket.socket | None = None,
    ) -> None:
        import websockets.asyncio.server  # noqa: F401 (the extra must be there at start)

        if sock is None:
            sock = listen(host, port)
        sock.setblocking(False)
        self._sock = sock
        self.host = host
        self.port: int = sock.getsockname()[1]
        super().__init__(f"ws://{host}:{self.port}", robot, static, time_base=time_base,
                         clock=clock, every=every, max_pending=max_pending, poll=poll,
                         timeout=timeout)
        self._client_frames = client_frames
        self._max_clients = max_clients
        self._channels: dict[str, int] = {}
        self._advertise: list[dict[str, Any]] = []
        for i, topic in enumerate(topics(robot.mounts), 1):
            self._channels[topic.name] = i
            self._advertise.append({
                "id": i, "topic": topic.name, "encoding": "json",
                "schemaName": topic.schema, "schema": json.dumps(SCHEMAS[topic.schema]),
                "schemaEncoding": "jsonschema"})
        self._latched = {self._channels[t.name] for t in topics(robot.mounts) if t.latched}
        self._latest: dict[int, Encoded] = {}
        self._clients: list[_Client] = []
        self._session = str(time.time_ns())
        self.clients_served = 0
        self.frames_dropped = 0

    @property
    def url(self) -> str:
        """``ws://host:port`` of the server."""
        return self.target

    # ------------------------------------------------------------- the server's thread

    def _run(self) -> None:
        try:
            asyncio.run(self._serve())
        except OSError as exc:
            self._fail(exc)
        finally:
            self._sock.close()

    def _open(self) -> None:
        """Nothing: the socket is bound when the server is made."""

    def _close(self) -> None:
        """Nothing: :meth:`_serve` closes the clients and the socket."""

    async def _serve(self) -> None:
        from websockets.asyncio.server import serve
        from websockets.typing import Subprotocol

        async with serve(self._handle, sock=self._sock, subprotocols=[Subprotocol(SUBPROTOCOL)],
                         compression=None, max_size=1 << 16, max_queue=8):
            self._emit_static()
            while True:
                await asyncio.sleep(self._poll)
                stopping = self._stopping
                self._kick.clear()
                self._drain()
                if stopping or self._abandoned:
                    break
            # Half the sink's timeout: the thread ends before the sink's close gives up on
            # it for making no progress.
            await asyncio.gather(*(self._close_client(c, self._timeout / 2)
                                   for c in list(self._clients)))

    async def _close_client(self, c: _Client, bound: float) -> None:
        """Close a client's connection, waiting at most ``bound`` [s] for it.

        A client that reads nothing has a full socket buffer: the close frame would wait
        behind the frames it does not read (websockets bounds the handshake, not that
        wait), so after ``bound`` the connection is cut.
        """
        try:
            await asyncio.wait_for(c.ws.close(1001, "the run is over"), bound)
        except Exception as exc:  # a timeout, or a client already gone: cut it either way
            _log.debug("live client %s: closing: %r", c.peer, exc)
            c.ws.transport.abort()

    def _emit(self, messages: list[Encoded]) -> None:
        for m in messages:
            ch = self._channels[m.topic]
            if ch in self._latched:
                self._latest[ch] = m
            for c in self._clients:
                sub = c.by_channel.get(ch)
                if sub is None:
                    continue
                if len(c.frames) >= self._client_frames:
                    c.dropped += 1
                    self.frames_dropped += 1
                    continue
                c.frames.append(_HEADER.pack(_MESSAGE_DATA, sub, m.log_time) + m.data)
                c.wake.set()

    async def _handle(self, ws: Any) -> None:
        peer = str(ws.remote_address)
        if ws.subprotocol != SUBPROTOCOL:
            await ws.close(1002, f"this server speaks {SUBPROTOCOL} only")
            return
        if len(self._clients) >= self._max_clients:
            await ws.close(1013, f"at most {self._max_clients} clients")
            return
        client = _Client(ws, peer)
        await ws.send(json.dumps({
            "op": "serverInfo", "name": "yamabico", "capabilities": [],
            "supportedEncodings": [], "metadata": self.robot.to_metadata(),
            "sessionId": self._session}))
        await ws.send(json.dumps({"op": "advertise", "channels": self._advertise}))
        self._clients.append(client)
        self.clients_served += 1
        sender = asyncio.get_running_loop().create_task(self._sender(client))
        try:
            async for raw in ws:
                await self._request(client, raw)
        except Exception as exc:  # a client's fault ends that client only
            _log.debug("live client %s: %r", peer, exc)
        finally:
            self._clients.remove(client)
            sender.cancel()
            # A sender cut off mid-send (the connection closed under it) ends with
            # ConnectionClosed rather than cancelled: either way it is done.
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender

    async def _sender(self, c: _Client) -> None:
        while True:
            await c.wake.wait()
            c.wake.clear()
            while c.frames:
                frame = c.frames.popleft()
                # Waits while the client's socket buffer is full: the queue above fills
                # and drops instead of anything upstream waiting.
                await c.ws.send(frame)
                c.sent += 1

    async def _status(self, c: _Client, text: str) -> None:
        await c.ws.send(json.dumps({"op": "status", "level": _STATUS_ERROR,
                                    "message": text}))

    async def _request(self, c: _Client, raw: str | bytes) -> None:
        if isinstance(raw, bytes):
            await self._status(c, "read-only server: binary client messages are ignored")
            return
        try:
            req = json.loads(raw)
            op = req["op"]
        except (ValueError, TypeError, KeyError):
            await self._status(c, "a client message must be a JSON object with an 'op'")
            return
        if op == "subscribe":
            for s in req.get("subscriptions", []) if isinstance(req, dict) else []:
                sub, ch = s.get("id") if isinstance(s, dict) else None, (
                    s.get("channelId") if isinstance(s, dict) else None)
                if not (isinstance(sub, int) and isinstance(ch, int)
                        and 0 <= sub < 1 << 32 and 1 <= ch <= len(self._advertise)):
                    await self._status(c, f"bad subscription {s!r}")
                    continue
                if sub in c.subs or ch in c.by_channel:
                    await self._status(c, f"subscription {sub} or channel {ch} in use")
                    continue
                c.subs[sub] = ch
                c.by_channel[ch] = sub
                latest = self._latest.get(ch)
                if latest is not None:
                    c.frames.append(_HEADER.pack(_MESSAGE_DATA, sub, latest.log_time)
                                    + latest.data)
                    c.wake.set()
        elif op == "unsubscribe":
            for sub in req.get("subscriptionIds", []):
                ch = c.subs.pop(sub, None) if isinstance(sub, int) else None
                if ch is not None:
                    c.by_channel.pop(ch, None)
        else:
            await self._status(c, f"read-only server: {op!r} is not served "
                               "(subscribe and unsubscribe only)")

