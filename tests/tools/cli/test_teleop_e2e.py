"""``yamabico teleop`` against ``yamabico daemon --hal sim`` over pseudo-terminals.

One daemon runs for the module (a subprocess on a 6 m x 4 m room, the simulated robot in
real time, the host's monotonic clock) with its operator port on a pty. A relay thread in
the test joins it to further ptys, one per tool, the way a radio modem joins two serial
lines; the relay can record the tool's frames (for replays), inject bytes (noise), and cut
the tool's direction (a radio out of range). The tool is driven both in-process
(:class:`tools.cli.cmd_teleop.OperatorClient`) and as ``python -m tools.cli.main teleop``, and its
curses UI runs on a pty of its own whose screen is read back by a small VT100 model.

The daemon's clock is ``time.monotonic``, the same clock as this process's, so the
silent-link test compares the daemon's transition times with the test's send and receive
times; all such bounds come from the protocol (manual timeout, one control cycle), never
from how fast the machine is. Waits have generous limits and only guard against hangs.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import json
import math
import os
import random
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from planner.config import load_config
from planner.roadmaps import build_smooth_net, save_net
from planner.world import World, map_from_polygons, save_map
from tools.cli.cmd_teleop import OperatorClient, TeleopError
from yamabico.operator import (
    KEY_ENV,
    Ack,
    Drive,
    GoalOutcome,
    GoalResult,
    Goto,
    Message,
    Nack,
    Reset,
    RobotStatus,
    StatusReply,
    StatusRequest,
    Stop,
    WirePose,
)
from yamabico.telemetry import read_jsonl

pytestmark = pytest.mark.wallclock

ROOT = Path(__file__).resolve().parents[3]
WAIT = 20.0  # longest any wait may take before the test fails as hung [s]
START = (1.0, 1.5, 0.0)
GOAL = (4.0, 1.5, 0.0)  # a 5 m path at 1 m/s from START (no reversal)
RATE_HZ = 100.0  # the daemon's [control] rate_hz (the default)
KEY = b"a key only the robot and its operator know"
FAST = "[limits]\nv_cruise = 1.0\nv_reverse = 0.6\na_wheel_max = 2.0\n"


# ---------------------------------------------------------------------- the relay


def _raw_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line editing before pyserial opens it
    return master, slave, os.ttyname(slave)


class Relay:
    """Joins the daemon's pty to one pty per tool; records, injects, cuts."""

    def __init__(self) -> None:
        self.robot_master, self._robot_slave, self.robot_path = _raw_pty()
        self._tools: dict[int, tuple[int, bytearray]] = {}  # master -> (slave, partial)
        self._lock = threading.Lock()
        self.recorded: list[bytes] = []  # complete frames the tools sent, in order
        self.cut = False  # drop what the tools send
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)
        self._thread.start()

    def add_tool(self) -> str:
        master, slave, path = _raw_pty()
        # A tool that has gone stops reading: its pty fills up, and then drops what the
        # robot sends instead of blocking the relay.
        os.set_blocking(master, False)
        with self._lock:
            self._tools[master] = (slave, bytearray())
        return path

    def inject(self, data: bytes) -> None:
        with self._lock:
            os.write(self.robot_master, data)

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                fds = [self.robot_master, *self._tools]
            ready, _, _ = select.select(fds, [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    continue
                with self._lock:
                    if fd == self.robot_master:
                        for m in self._tools:
                            with contextlib.suppress(OSError):
                                os.write(m, data)
                        continue
                    # Whole frames only, so that two tools never interleave inside one.
                    buf = self._tools[fd][1]
                    buf += data
                    end = buf.rfind(b"\x00") + 1
                    frames, rest = bytes(buf[:end]), bytes(buf[end:])
                    buf[:] = rest
                    if not frames or self.cut:
                        continue
                    self.recorded += [f + b"\x00" for f in frames.split(b"\x00")[:-1]]
                    os.write(self.robot_master, frames)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for m, (s, _) in self._tools.items():
            os.close(m)
            os.close(s)
        os.close(self.robot_master)
        os.close(self._robot_slave)


@dataclass
class Robot:
    relay: Relay
    proc: subprocess.Popen[str]
    key_file: Path
    telemetry: Path
    tmp: Path

    def client(self, key: bytes | None = KEY) -> OperatorClient:
        return OperatorClient(self.relay.add_tool(), key)

    def cli(self, *args: str, key_file: Path | None = None,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
        kf = self.key_file if key_file is None else key_file
        argv = [sys.executable, "-m", "tools.cli.main", "teleop", "--port", self.relay.add_tool()]
        if kf.name != "-":
            argv += ["--key-file", str(kf)]
        full_env = {k: v for k, v in os.environ.items() if k != KEY_ENV}
        full_env.update(env or {})
        return subprocess.run([*argv, *args], capture_output=True, text=True, cwd=ROOT,
                              env=full_env, timeout=60)


def _write_key(path: Path, key: bytes) -> Path:
    path.write_bytes(key + b"\n")
    path.chmod(0o600)
    return path


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Robot]:
    tmp = tmp_path_factory.mktemp("teleop")
    cfg = tmp / "fast.toml"
    cfg.write_text(FAST)
    data = map_from_polygons([(0, 0), (6, 0), (6, 4), (0, 4)], [], name="room")
    map_file, net_file = tmp / "room.json", tmp / "room.net"
    save_map(data, map_file)
    save_net(build_smooth_net(World(data), load_config(cfg)), net_file)
    key_file = _write_key(tmp / "operator.key", KEY)
    telemetry = tmp / "daemon.jsonl"
    relay = Relay()
    log = (tmp / "daemon.log").open("w")
    env = {k: v for k, v in os.environ.items() if k != KEY_ENV}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli.main", "daemon", "--config", str(cfg), "--map",
         str(map_file), "--net", str(net_file), "--hal", "sim",
         "--start", ",".join(map(str, START)), "--operator-port", relay.robot_path,
         "--key-file", str(key_file), "--telemetry", str(telemetry)],
        stdout=subprocess.PIPE, stderr=log, text=True, cwd=ROOT, env=env)
    r = Robot(relay, proc, key_file, telemetry, tmp)
    try:
        c = r.client()
        try:
            c.handshake(WAIT)  # the daemon is up and serving
        finally:
            c.close()
        yield r
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
        log.close()
        relay.close()


def ask(c: OperatorClient, req: Any, timeout: float = WAIT) -> Message:
    ref = c.send(req)
    msg = c.wait_for(ref, timeout)
    assert msg is not None, f"no answer to {req}"
    return msg


def status(c: OperatorClient) -> RobotStatus:
    msg = ask(c, StatusRequest())
    assert isinstance(msg, StatusReply)
    return msg.status


def wait_status(c: OperatorClient, cond: Callable[[RobotStatus], bool],
                what: str) -> RobotStatus:
    t_end = time.monotonic() + WAIT
    while True:
        s = status(c)
        if cond(s):
            return s
        assert time.monotonic() < t_end, f"timed out waiting for {what}: {s}"
        time.sleep(0.05)


@contextlib.contextmanager
def connected(robot: Robot) -> Iterator[OperatorClient]:
    c = robot.client()
    try:
        c.handshake(WAIT)
        yield c
    finally:
        c.close()


def idle(c: OperatorClient) -> RobotStatus:
    """Bring the robot to a standstill in IDLE (whatever a previous test left)."""
    s = status(c)
    if s.mode in ("estop", "fault"):
        assert isinstance(ask(c, Reset()), Ack)
    elif s.mode != "idle":
        assert isinstance(ask(c, Stop()), Ack)
    return wait_status(c, lambda s: s.mode == "idle" and s.wheels == (0.0, 0.0), "IDLE")


# ------------------------------------------------------------------------ the tests


def test_goto_plans_and_reaches_the_goal_and_no_path_is_reported(robot: Robot) -> None:
    # First, from the start pose, so the planned path is the short one.
    done = robot.cli("--cmd", f"goto {GOAL[0]} {GOAL[1]} {GOAL[2]}")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["outcome"] == "planned" and "plan of" in out["reason"]
    with connected(robot) as c:
        s = wait_status(c, lambda s: s.mode == "arrived", "ARRIVED")
        assert math.hypot(s.pose.x - GOAL[0], s.pose.y - GOAL[1]) < 0.1
        assert s.plan is not None and s.plan.outcome in ("planned", "arrived")
        assert s.plan.length is not None and s.plan.length > 3.0
        # A goal in the wall: the planner's reason comes back.
        ref = c.send(Goto(WirePose(0.05, 0.05, 0.0)))
        ack = c.wait_for(ref, WAIT)
        assert isinstance(ack, Ack)
        res = c.wait_for(ref, WAIT, kinds=(GoalResult,))
        assert isinstance(res, GoalResult) and res.outcome is GoalOutcome.FAILED, res
        assert "no path" in res.reason
        s = status(c)
        assert s.mode == "idle" and s.plan is not None and s.plan.outcome == "failed"
    bad = robot.cli("--cmd", "goto 0.05 0.05 0")
    assert bad.returncode == 2 and "goto failed" in bad.stderr and "no path" in bad.stderr


def test_drive_moves_the_robot_and_a_silent_link_stops_it_within_300_ms(
        robot: Robot) -> None:
    with connected(robot) as c:
        s0 = idle(c)
        assert s0.manual_timeout == pytest.approx(0.3)
        heading = math.radians(s0.pose.theta_deg)
        v = 0.15
        t_send = t_ack = 0.0
        for _ in range(10):  # 1 s of DRIVE at 10 Hz, each ACKed
            t_send = time.monotonic()
            a = ask(c, Drive(v, 0.0))
            t_ack = time.monotonic()
            assert isinstance(a, Ack), a
            time.sleep(max(0.0, t_send + 0.1 - time.monotonic()))
        robot.relay.cut = True  # the radio goes out of range; the tool goes on sending
        try:
            for _ in range(6):
                c.send(Drive(v, 0.0))
                time.sleep(0.1)
        finally:
            robot.relay.cut = False
        s = wait_status(c, lambda s: s.mode == "idle" and s.wheels == (0.0, 0.0), "IDLE")
        moved = (s.pose.x - s0.pose.x) * math.cos(heading) + \
            (s.pose.y - s0.pose.y) * math.sin(heading)
        assert moved > 0.05  # forward, along the heading
        t_leave = s.since
        assert "no teleoperation command for 0.3 s" in s.reason
    # The daemon's own record, cycle by cycle.
    records = _telemetry_until(robot, t_leave + 0.5)
    around = [r for r in records if t_leave - 0.1 <= r["t"] <= t_leave + 0.5]
    before = [r for r in around if r["t"] < t_leave - 1e-6]
    after = [r for r in around if r["t"] >= t_leave - 1e-6]
    assert before and all(r["mode"] == "manual" for r in before)
    assert after and after[0]["mode"] == "idle" and after[0]["t"] == pytest.approx(t_leave)
    # The last DRIVE was taken between t_send and t_ack (the daemon's clock is this
    # process's time.monotonic). MANUAL lasts 0.3 s after it, and ends at the first cycle
    # after that: the cycle before the change was still within 0.3 s of t_ack, so the
    # change came within 0.3 s plus one cycle (clock-compare slack 1 ms).
    cycle = t_leave - before[-1]["t"]
    assert t_send + 0.3 - 1e-3 <= t_leave
    assert before[-1]["t"] < t_ack + 0.3 + 1e-3
    assert t_leave <= t_ack + 0.3 + cycle + 1e-3
    period = 1.0 / RATE_HZ
    # The wheels brake to zero at once, within the wheel limiter's acceleration.
    speeds = [max(abs(r["v_cmd"][0]), abs(r["v_cmd"][1])) for r in after]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(speeds))
    a_max = 2.0  # the config's a_wheel_max [m/s^2]
    stopped_by = t_leave + v / a_max + 2 * period
    assert all(r["v_cmd"] == [0.0, 0.0] for r in after if r["t"] >= stopped_by)


def _telemetry_until(robot: Robot, t: float) -> list[dict[str, Any]]:
    """The daemon's telemetry once it covers time ``t`` (it is written in batches)."""
    t_end = time.monotonic() + WAIT
    while True:
        with contextlib.suppress(ValueError):  # a line being written
            records = read_jsonl(robot.telemetry)
            if records and records[-1]["t"] >= t:
                return records
        assert time.monotonic() < t_end, "the daemon's telemetry did not catch up"
        time.sleep(0.1)


def test_a_wrong_key_and_a_replayed_frame_are_rejected(robot: Robot) -> None:
    wrong = _write_key(robot.tmp / "wrong.key", b"guessed")
    with connected(robot) as c:
        before = idle(c)
        r = robot.cli("--cmd", "drive 0.3 0", key_file=wrong)
        assert r.returncode == 2 and "wrong operator key" in r.stderr, r.stderr
        s = status(c)
        assert s.link["bad_mac"] > before.link["bad_mac"]
        assert s.mode == "idle" and s.since == before.since  # nothing happened
        # A DRIVE is recorded on the line, then replayed once the robot stands again.
        n = len(robot.relay.recorded)
        assert isinstance(ask(c, Drive(0.2, 0.0)), Ack)
        frame = robot.relay.recorded[n]
        s1 = wait_status(c, lambda s: s.mode == "idle" and s.since > before.since
                         and s.wheels == (0.0, 0.0), "IDLE after the DRIVE")
        robot.relay.inject(frame)
        robot.relay.inject(frame)
        s2 = wait_status(c, lambda s: s.link["replayed"] >= s1.link["replayed"] + 2,
                         "the replays to be counted")
        assert s2.mode == "idle" and s2.since == s1.since
        time.sleep(0.3)
        s3 = status(c)
        assert s3.mode == "idle" and s3.since == s1.since and s3.wheels == (0.0, 0.0)


def test_random_and_corrupted_bytes_on_the_link_change_nothing(robot: Robot) -> None:
    rng = random.Random(11)
    with connected(robot) as c:
        s0 = idle(c)
        n = len(robot.relay.recorded)
        assert isinstance(ask(c, Goto(WirePose(*GOAL))), Ack)
        goto = robot.relay.recorded[n]
        wait_status(c, lambda s: s.mode in ("planning", "following"), "the mission")
        assert isinstance(ask(c, Stop()), Ack)  # ends the mission at once
        s1 = wait_status(c, lambda s: s.mode == "idle" and s.since > s0.since
                         and s.wheels == (0.0, 0.0), "IDLE after the STOP")
        noise = bytearray()
        for _ in range(30):
            noise += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120)))
            noise += b"\x00"
        for _ in range(60):  # the GOTO with one to three bits flipped
            bad = bytearray(goto)
            for _ in range(rng.randrange(1, 4)):
                bit = rng.randrange(8 * (len(bad) - 1))
                bad[bit // 8] ^= 1 << (bit % 8)
            noise += bad + b"\x00"
        noise += goto[: len(goto) // 2] + b"\x00"  # a frame cut short
        # Last, the GOTO itself, replayed: once it is counted, all the noise was read.
        robot.relay.inject(bytes(noise) + goto)
        asked = 0
        t_end = time.monotonic() + WAIT
        while True:
            s2 = status(c)
            asked += 1
            if s2.link["replayed"] > s1.link["replayed"]:
                break
            assert time.monotonic() < t_end, "the noise was not seen"
            time.sleep(0.05)
        assert s2.link["corrupted"] > s1.link["corrupted"] + 30
        time.sleep(0.3)
        s3 = status(c)
        asked += 1
        assert s3.mode == "idle" and s3.since == s1.since and s3.wheels == (0.0, 0.0)
        # Nothing accepted but this check's own status requests.
        assert s3.link["accepted"] - s1.link["accepted"] == asked
        assert s3.link["estops_unauthenticated"] == s1.link["estops_unauthenticated"]
        # Still in step: a DRIVE right after the noise is served.
        assert isinstance(ask(c, Drive(0.1, 0.0)), Ack)
        assert isinstance(ask(c, Stop()), Ack)


def test_estop_latches_until_reset(robot: Robot) -> None:
    with connected(robot) as c:
        idle(c)
        # Without any key: the ESTOP goes out unauthenticated and is honoured.
        r = robot.cli("--cmd", "estop", key_file=Path("-"))
        assert r.returncode == 0, r.stderr
        s = wait_status(c, lambda s: s.mode == "estop", "ESTOP")
        assert s.fault is not None and s.link["estops_unauthenticated"] >= 1
        n = ask(c, Drive(0.2, 0.0))
        assert isinstance(n, Nack) and "ESTOP" in n.reason
        n = ask(c, Goto(WirePose(*GOAL)))
        assert isinstance(n, Nack) and "ESTOP" in n.reason
        time.sleep(0.4)  # longer than any timeout: still latched
        s = status(c)
        assert s.mode == "estop" and s.wheels == (0.0, 0.0)
        assert robot.cli("--cmd", "reset").returncode == 0
        s = status(c)
        assert s.mode == "idle" and s.last_fault is not None and s.last_fault.mode == "estop"
        assert isinstance(ask(c, Drive(0.1, 0.0)), Ack)
        assert isinstance(ask(c, Stop()), Ack)


def test_status_prints_json_and_a_lost_daemon_answer_exits_2(robot: Robot) -> None:
    r = robot.cli("--cmd", "status")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["mode"] in ("idle", "manual") and len(doc["pose"]) == 3
    assert RobotStatus.from_json(doc).manual_timeout == pytest.approx(0.3)
    with connected(robot) as c:
        robot.relay.cut = True
        try:
            ref = c.send(StatusRequest())
            assert c.wait_for(ref, 0.5) is None  # no answer on a cut line
        finally:
            robot.relay.cut = False
    c2 = robot.client(key=b"wrong")
    try:
        with pytest.raises(TeleopError, match="wrong operator key"):
            c2.handshake(1.5)
    finally:
        c2.close()


# ----------------------------------------------------------------- the curses UI


class Screen:
    """Just enough of a VT100/xterm to read what ncurses draws."""

    def __init__(self, rows: int, cols: int) -> None:
        self.rows, self.cols = rows, cols
        self.grid = [[" "] * cols for _ in range(rows)]
        self.r = self.c = 0
        self._saved = (0, 0)
        self._last = " "
        self._pending = b""

    def text(self) -> str:
        return "\n".join("".join(row).rstrip() for row in self.grid)

    def _put(self, ch: str) -> None:
        if self.c >= self.cols:
            self.c = self.cols - 1
        if 0 <= self.r < self.rows:
            self.grid[self.r][self.c] = ch
        self._last = ch
        self.c = min(self.c + 1, self.cols)

    def _erase(self, r: int, c0: int, c1: int) -> None:
        if 0 <= r < self.rows:
            for c in range(max(0, c0), min(self.cols, c1)):
                self.grid[r][c] = " "

    def feed(self, data: bytes) -> None:
        buf = self._pending + data
        i = 0
        while i < len(buf):
            b = buf[i]
            if b == 0x1B:
                m = re.match(rb"\x1b\[([\x30-\x3f]*)([\x20-\x2f]*)([\x40-\x7e])", buf[i:])
                if m is None:
                    if len(buf) - i < 32 and (i + 1 >= len(buf) or buf[i + 1] == ord("[")):
                        break  # incomplete: wait for more
                    n = 3 if i + 1 < len(buf) and buf[i + 1] in b"()" else 2
                    if i + 1 < len(buf) and buf[i + 1] == ord("7"):
                        self._saved = (self.r, self.c)
                    elif i + 1 < len(buf) and buf[i + 1] == ord("8"):
                        self.r, self.c = self._saved
                    i += n
                    continue
                self._csi(m.group(1).decode(), m.group(3).decode())
                i += m.end()
                continue
            if b == 0x0D:
                self.c = 0
            elif b == 0x0A:
                self.r = min(self.r + 1, self.rows - 1)
            elif b == 0x08:
                self.c = max(0, self.c - 1)
            elif 0x20 <= b < 0x7F:
                self._put(chr(b))
            i += 1
        self._pending = buf[i:]

    def _csi(self, params: str, final: str) -> None:
        if params.startswith("?") or params.startswith(">"):
            return  # modes
        nums = [int(p) if p else 0 for p in params.split(";")] if params else []

        def arg(k: int, default: int = 1) -> int:
            return nums[k] if len(nums) > k and nums[k] else default

        if final in "Hf":
            self.r, self.c = arg(0) - 1, arg(1) - 1
        elif final == "A":
            self.r = max(0, self.r - arg(0))
        elif final == "B":
            self.r = min(self.rows - 1, self.r + arg(0))
        elif final == "C":
            self.c = min(self.cols - 1, self.c + arg(0))
        elif final == "D":
            self.c = max(0, self.c - arg(0))
        elif final == "G":
            self.c = arg(0) - 1
        elif final == "d":
            self.r = arg(0) - 1
        elif final == "K":
            mode = nums[0] if nums else 0
            lo, hi = {0: (self.c, self.cols), 1: (0, self.c + 1)}.get(mode, (0, self.cols))
            self._erase(self.r, lo, hi)
        elif final == "J":
            mode = nums[0] if nums else 0
            rows = range(self.r + 1, self.rows) if mode == 0 else range(self.rows)
            if mode == 0:
                self._erase(self.r, self.c, self.cols)
            for r in rows:
                self._erase(r, 0, self.cols)
        elif final == "X":
            self._erase(self.r, self.c, self.c + arg(0))
        elif final == "b":
            for _ in range(arg(0)):
                self._put(self._last)
        elif final == "P":
            row = self.grid[self.r]
            n = arg(0)
            row[self.c:] = row[self.c + n:] + [" "] * min(n, self.cols - self.c)
        elif final == "@":
            row = self.grid[self.r]
            n = arg(0)
            row[self.c:] = ([" "] * n + row[self.c:])[: self.cols - self.c]


def test_the_curses_ui_shows_the_commanded_speed_change_with_the_arrow_keys(
        robot: Robot) -> None:
    with connected(robot) as c:
        idle(c)
    rows, cols = 24, 100
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in (KEY_ENV, "LINES", "COLUMNS")}
    env["TERM"] = "xterm"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli.main", "teleop", "--port", robot.relay.add_tool(),
         "--key-file", str(robot.key_file)],
        stdin=slave, stdout=slave, stderr=slave, cwd=ROOT, env=env, start_new_session=True)
    os.close(slave)
    screen = Screen(rows, cols)

    def read_until(cond: Callable[[str], bool], what: str) -> str:
        t_end = time.monotonic() + WAIT
        while not cond(screen.text()):
            assert time.monotonic() < t_end, f"timed out waiting for {what}:\n{screen.text()}"
            ready, _, _ = select.select([master], [], [], 0.05)
            if ready:
                with contextlib.suppress(OSError):
                    screen.feed(os.read(master, 65536))
        return screen.text()

    def command_line(text: str) -> str:
        return next((ln for ln in text.splitlines() if ln.startswith("command")), "")

    try:
        read_until(lambda t: "v +0.00 m/s" in command_line(t) and "IDLE" in t, "the UI")
        # Arrows as xterm sends them in keypad mode (terminfo kcuu1, kcud1, kcub1).
        os.write(master, b"\x1bOA")  # up
        os.write(master, b"\x1bOA")
        text = read_until(lambda t: "v +0.10 m/s" in command_line(t), "v = 0.10")
        assert "DRIVING" in command_line(text)
        read_until(lambda t: "MANUAL" in t, "the robot in MANUAL")
        os.write(master, b"\x1bOB")  # down
        os.write(master, b"\x1bOD")  # left: curvature up
        text = read_until(lambda t: "v +0.05 m/s   kappa +0.25 1/m" in command_line(t),
                          "v = 0.05, kappa = 0.25")
        os.write(master, b" ")
        read_until(lambda t: "v +0.00 m/s   kappa +0.00 1/m   stopped" in command_line(t),
                   "the stop")
        os.write(master, b"q")
        assert proc.wait(timeout=WAIT) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    with connected(robot) as c:
        s = wait_status(c, lambda s: s.mode == "idle", "IDLE after the UI")
        assert "teleoperation" in s.reason  # the UI drove it, and it stopped
