"""A Foxglove WebSocket client that subscribes to every channel and counts what arrives.

``python -m tools.bench.live_client URL SECONDS`` connects with subprotocol
``foxglove.websocket.v1``, subscribes to every advertised channel, reads for ``SECONDS``
and prints one JSON line: messages received per topic, the first and last log time
[ns] of each, and the server's name. The daemon benchmark runs it as the live view's
client in a process of its own (as Foxglove or a browser would be); tests use
:func:`watch` directly.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time
from dataclasses import dataclass, field
from typing import Any

SUBPROTOCOL = "foxglove.websocket.v1"


@dataclass
class Watched:
    """What a client saw.

    Attributes
    ----------
    server
        The server's ``serverInfo``.
    channels
        Advertised channels by id.
    counts
        Messages received per topic.
    first, last
        Log time [ns] of the first and last message per topic.
    samples
        The last decoded message per topic.
    statuses
        The status messages received.
    """

    server: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    first: dict[str, int] = field(default_factory=dict)
    last: dict[str, int] = field(default_factory=dict)
    samples: dict[str, Any] = field(default_factory=dict)
    statuses: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """Counts and times as a JSON-ready dict."""
        return {"server": self.server.get("name"), "counts": self.counts,
                "first": self.first, "last": self.last}


def watch(url: str, seconds: float, *, topics: list[str] | None = None,
          send: list[dict[str, Any]] | None = None, connect_timeout: float = 10.0) -> Watched:
    """Connect, subscribe (to ``topics``, default all), read for ``seconds`` [s].

    ``send`` are extra requests sent after subscribing (tests try requests the server must
    refuse).
    """
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    out = Watched()
    header = struct.Struct("<BIQ")
    deadline_connect = time.monotonic() + connect_timeout
    while True:
        try:
            ws = connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=5,
                         max_size=1 << 26, compression=None)
            break
        except OSError:
            if time.monotonic() > deadline_connect:
                raise
            time.sleep(0.1)
    with ws:
        subs: dict[int, str] = {}
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = ws.recv(timeout=max(0.01, end - time.monotonic()))
            except (TimeoutError, ConnectionClosed):
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg.get("op") == "serverInfo":
                    out.server = msg
                elif msg.get("op") == "advertise":
                    reqs = []
                    for ch in msg["channels"]:
                        out.channels[ch["id"]] = ch
                        if topics is None or ch["topic"] in topics:
                            sub = len(subs)
                            subs[sub] = ch["topic"]
                            reqs.append({"id": sub, "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": reqs}))
                    for extra in send or []:
                        ws.send(json.dumps(extra))
                elif msg.get("op") == "status":
                    out.statuses.append(msg)
                continue
            op, sub, log_time = header.unpack_from(raw)
            if op != 1 or sub not in subs:
                continue
            topic = subs[sub]
            out.counts[topic] = out.counts.get(topic, 0) + 1
            out.first.setdefault(topic, log_time)
            out.last[topic] = log_time
            out.samples[topic] = raw[header.size:]
    out.samples = {t: json.loads(b) for t, b in out.samples.items()}
    return out


def main(argv: list[str] | None = None) -> int:
    """Watch a live server and print what came (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m tools.bench.live_client")
    p.add_argument("url")
    p.add_argument("seconds", type=float)
    args = p.parse_args(argv)
    print(json.dumps(watch(args.url, args.seconds).to_json()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
