"""The page of ``yamabico view``, for real: a live simulated run in headless Chromium.

A daemon on the simulated robot (``yamabico daemon --hal sim --live``) runs a short
mission in a small room; the view server serves the page live; Debian's Chromium
(installed by ``make test`` where it can be) loads it headless and is driven over the
DevTools protocol. The assertions read the page itself: its DOM state (plan pieces, the
robot's position) and its canvas pixels (the smooth piece's colour).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("websockets", reason="the 'live' extra is not installed")

from websockets.sync.client import connect

from tests.live_daemon import live_url
from tools.cli.viewer.server import ViewServer

pytestmark = pytest.mark.wallclock

ROOT = Path(__file__).resolve().parents[3]
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync",
                  "--remote-debugging-port=0", "--window-size=1100,900"]
ROOM = {"name": "room", "units": "m", "boundary": [[0, 0], [6, 0], [6, 4], [0, 4]],
        "obstacles": []}


def _browser() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("no Chromium here and none could be installed (make test installs "
                "Debian's chromium as root)")


class Page:
    """One tab of a headless Chromium, driven over the DevTools protocol."""

    def __init__(self, url: str) -> None:
        self._profile = tempfile.TemporaryDirectory(ignore_cleanup_errors=True)
        self.proc = subprocess.Popen(
            [_browser(), *CHROMIUM_FLAGS, f"--user-data-dir={self._profile.name}",
             "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self._profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (port_file.exists() and port_file.read_text().strip()):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError("Chromium did not start its DevTools server")
            time.sleep(0.1)
        port = port_file.read_text().split()[0]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            target = next(t for t in json.load(r) if t["type"] == "page")
        self._conn = connect(target["webSocketDebuggerUrl"], max_size=1 << 26, open_timeout=10)
        self.ws = self._conn.__enter__()
        self._id = 0
        self.call("Page.navigate", url=url)

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=30))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))

    def js(self, expr: str) -> Any:
        res = self.call("Runtime.evaluate", expression=expr, returnByValue=True)
        return res.get("result", {}).get("value")

    def state(self) -> dict[str, str]:
        return dict(self.js("Object.assign({}, document.body.dataset)") or {})

    def close(self) -> None:
        self._conn.__exit__(None, None, None)
        self.proc.kill()
        self.proc.wait()
        self._profile.cleanup()


@pytest.fixture
def live_run(tmp_path: Path) -> Iterator[str]:
    """A daemon on the simulated robot with its live server; yields the server's URL."""
    room = tmp_path / "room.json"
    room.write_text(json.dumps(ROOM))
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "daemon", "--map", str(room), "--hal", "sim",
         "--start", "1.2,1.2,0", "--goal", "4.5,2.8,90", "--duration", "40",
         "--live", "127.0.0.1:0"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        url = live_url(proc, deadline)
        assert url, "the daemon did not start its live server"
        yield url
    finally:
        proc.terminate()
        proc.communicate(timeout=30)


def test_the_page_draws_the_plan_and_follows_the_robot(live_run: str) -> None:
    view = ViewServer(live=live_run)
    view.start()
    page = Page(view.url)
    try:
        deadline = time.monotonic() + 60
        first: dict[str, str] = {}
        while time.monotonic() < deadline:
            st = page.state()
            if int(st.get("planPieces") or 0) > 0 and st.get("robotX"):
                first = st
                break
            time.sleep(0.2)
        assert first, f"no plan or robot on the page: {page.state()}"
        assert int(first["walls"]) >= 1
        # The smooth piece's blue is on the canvas itself.
        assert page.js("viewer.countColour('#1f77b4')") > 50
        moved = 0.0
        while time.monotonic() < deadline and moved < 0.3:
            time.sleep(0.3)
            st = page.state()
            moved = ((float(st["robotX"]) - float(first["robotX"])) ** 2
                     + (float(st["robotY"]) - float(first["robotY"])) ** 2) ** 0.5
        assert moved >= 0.3, (first, page.state())
        assert page.state()["mode"] in ("following", "arrived")
        shot = os.environ.get("YAMABICO_VIEW_SCREENSHOT")
        if shot:  # how the README's picture is made
            import base64

            data = page.call("Page.captureScreenshot", format="png")["data"]
            Path(shot).write_bytes(base64.b64decode(data))
    finally:
        page.close()
        view.close()
