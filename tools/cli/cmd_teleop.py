"""``yamabico teleop``: drive a robot over its operator link (protocol: :mod:`yamabico.operator`).

``yamabico teleop --port URL [--key-file F]`` is a full-screen terminal UI (curses)::

    up / down arrow      forward speed v up / down by --v-step [m/s] (max --v-max)
    left / right arrow   curvature kappa up (left) / down (right) by --kappa-step [1/m]
    space                stop (v = kappa = 0, a STOP to the robot)
    e                    emergency stop (latched on the robot until r)
    r                    reset: leave FAULT or ESTOP once the cause is gone
    g                    type a goal X Y THETA_DEG in the prompt line, Enter sends, Esc cancels
    q                    stop and quit

The first arrow key starts driving: the tool sends DRIVE(v, kappa) at once and repeats it
at 10 Hz (the keep-alive: the daemon stops a robot whose DRIVEs lapse for 0.3 s) until
space, e, g or q. The screen shows the commanded v and kappa, the robot's mode, pose and
speeds (TELEMETRY at 10 Hz and a STATUS every second), the link quality (answered share
of the requests, round-trip time of the last answer, age of the last message, rejected
frames), the goal's outcome, the last fault and the last NACK.

``yamabico teleop --port URL [--key-file F] --cmd COMMAND`` sends one command for scripts:
``status`` (prints the status as one JSON line on stdout), ``estop``, ``reset``, ``stop``,
``drive V KAPPA`` (with ``--hold S``: repeated at 10 Hz for S seconds, then STOP),
``goto X Y THETA_DEG`` (waits for the planning outcome and prints it as JSON: exit 0 when
a path was planned). Exit code 0 when the robot ACKed (for goto: planned), 2 when it
NACKed, did not answer within ``--timeout``, or the input or the key was bad, with one
line on stderr.

The key comes from ``--key-file`` or the environment variable ``YAMABICO_OPERATOR_KEY``,
never from the command line. Without a key only ``--cmd estop`` works: it is sent
unauthenticated (the robot honours it) and the robot's ACK, which cannot be verified
without the key, is taken as the answer.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import serial

from hal.framing import FrameDecoder
from yamabico.operator import (
    MAX_PAYLOAD,
    Ack,
    Drive,
    Estop,
    GoalOutcome,
    GoalResult,
    Goto,
    Hello,
    HelloReply,
    HelloResult,
    Inbound,
    LinkCodec,
    Message,
    MsgType,
    Nack,
    OperatorKeyError,
    Rejection,
    Reset,
    RobotStatus,
    Role,
    StatusReply,
    StatusRequest,
    Stop,
    Subscribe,
    TelemetrySample,
    Unsubscribe,
    WirePose,
    load_key,
)
from yamabico.operator import Request as LinkRequest

from .common import fail as _fail

__all__ = [
    "REPEAT_HZ",
    "Command",
    "LinkQuality",
    "OperatorClient",
    "TeleopError",
    "TeleopPad",
    "TeleopStep",
    "TeleopView",
    "parse_command",
    "parse_goal_text",
    "register",
    "render",
    "run_command",
    "run_curses",
]

#: Rate at which DRIVE is repeated [1/s] (the keep-alive of MANUAL mode).
REPEAT_HZ = 10.0
#: A link with no verified message for this long is greeted again [s].
_REHELLO_AFTER = 1.5


class TeleopError(Exception):
    """The link cannot be used (no answer, wrong key, port failure); the message says why."""


# ------------------------------------------------------------------------- the link


@dataclass(frozen=True, slots=True)
class LinkQuality:
    """How well the link works, as the tool sees it.

    Parameters
    ----------
    sent
        Requests sent (not counting HELLOs).
    answered
        Of those, answered (ACK, NACK or STATUS_REPLY).
    nacks
        NACKs received.
    rtt
        Round-trip time of the last answer [s], ``None`` before any.
    age
        Time since the last verified message from the robot [s], ``None`` before any.
    rejected
        Frames from the robot that were rejected (bad MAC, replayed, malformed...).
    corrupted
        Frames that failed COBS or CRC.
    """

    sent: int
    answered: int
    nacks: int
    rtt: float | None
    age: float | None
    rejected: int
    corrupted: int

    @property
    def ratio(self) -> float | None:
        """Answered share of the requests, ``None`` before any."""
        return None if self.sent == 0 else self.answered / self.sent


PortFactory = Callable[[str], Any]


class OperatorClient:
    """The tool's end of the link: the port, a reader thread, the codec, reply matching.

    Parameters
    ----------
    url
        A :func:`serial.serial_for_url` URL.
    key
        The pre-shared key, ``None`` for none (only an unauthenticated ESTOP can be sent).
    baudrate
        Line speed for real serial ports [baud].
    opener
        Opens the port (default: :func:`serial.serial_for_url`); tests inject fakes.
    """

    def __init__(self, url: str, key: bytes | None, *, baudrate: int = 115200,
                 opener: PortFactory | None = None) -> None:
        self.url = url
        if opener is None:
            self._port: Any = serial.serial_for_url(url, baudrate=baudrate, timeout=0.05,
                                                    write_timeout=2.0)
        else:
            self._port = opener(url)
        self.codec = LinkCodec(key, Role.OPERATOR)
        self._decoder = FrameDecoder(MAX_PAYLOAD)
        self._inbox: queue.Queue[Inbound | None] = queue.Queue()
        self._backlog: collections.deque[Message] = collections.deque()
        self._closing = threading.Event()
        self._write_lock = threading.Lock()
        self._sent_at: dict[int, float] = {}
        self._sent = 0
        self._answered = 0
        self._nacks = 0
        self._rejected = 0
        self._rtt: float | None = None
        self._last_rx: float | None = None
        self._last_hello = -math.inf
        #: The last frame that failed verification, decoded anyway (diagnostics only).
        self.last_unverified: Inbound | None = None
        self.error: str | None = None
        self.session_ok = False
        self._thread = threading.Thread(target=self._read, name="teleop-read", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ I/O

    def _read(self) -> None:
        try:
            while not self._closing.is_set():
                data = bytes(self._port.read(1))
                if not data:
                    continue
                n = int(self._port.in_waiting)
                while n:
                    data += bytes(self._port.read(n))
                    n = int(self._port.in_waiting)
                for payload in self._decoder.feed(data):
                    self._inbox.put(self.codec.open(payload))
        except Exception as exc:
            if not self._closing.is_set():
                self.error = f"link lost: {exc}"
        finally:
            self._inbox.put(None)

    def send(self, msg: LinkRequest, *, authenticate: bool = True) -> int:
        """Write one request; its counter (the ``ref`` of its answer).

        Raises
        ------
        TeleopError
            The port failed.
        """
        out = self.codec.seal(msg, authenticate=authenticate)
        try:
            with self._write_lock:
                self._port.write(out.data)
                self._port.flush()
        except (serial.SerialException, OSError) as exc:
            raise TeleopError(f"{self.url}: write failed: {exc}") from exc
        if isinstance(msg, Hello):
            return out.counter  # answered by a HELLO_REPLY, not part of the quality
        if len(self._sent_at) > 1000:  # unanswered requests are forgotten, oldest first
            for k in sorted(self._sent_at)[:500]:
                del self._sent_at[k]
        self._sent_at[out.counter] = time.monotonic()
        self._sent += 1
        return out.counter

    def _take(self, inb: Inbound) -> Message | None:
        """Account for one opened frame; the message when it was accepted."""
        if inb.rejection is not None:
            self._rejected += 1
            self.last_unverified = inb
            return None
        msg = inb.message
        now = time.monotonic()
        self._last_rx = now
        if isinstance(msg, HelloReply) and msg.result is HelloResult.OK:
            self.session_ok = True
        ref = getattr(msg, "ref", None)
        if isinstance(msg, Ack | Nack | StatusReply) and ref in self._sent_at:
            self._rtt = now - self._sent_at.pop(ref)
            self._answered += 1
            if isinstance(msg, Nack):
                self._nacks += 1
        return msg

    def _next(self, timeout: float) -> Message | None:
        """The next accepted message within ``timeout`` [s] (``None`` when none)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                inb = self._inbox.get(timeout=max(0.0, left)) if left > 0 else \
                    self._inbox.get_nowait()
            except queue.Empty:
                return None
            if inb is None:
                self._inbox.put(None)  # stay closed for every later caller
                raise TeleopError(f"{self.url}: {self.error or 'link closed'}")
            msg = self._take(inb)
            if msg is not None:
                return msg

    def poll(self) -> list[Message]:
        """Every accepted message that arrived since the last call (never blocks)."""
        out = list(self._backlog)
        self._backlog.clear()
        while True:
            msg = self._next(0.0)
            if msg is None:
                return out
            out.append(msg)

    def wait_for(self, ref: int, timeout: float,
                 kinds: tuple[type, ...] = (Ack, Nack, StatusReply)) -> Message | None:
        """The answer of kind ``kinds`` to request ``ref`` within ``timeout`` [s].

        Other messages are kept for :meth:`poll`.
        """
        def wanted(m: Message) -> bool:
            return isinstance(m, kinds) and getattr(m, "ref", None) == ref

        for m in self._backlog:
            if wanted(m):
                self._backlog.remove(m)
                return m
        deadline = time.monotonic() + timeout
        while True:
            msg = self._next(max(0.0, deadline - time.monotonic()))
            if msg is None:
                return None
            if wanted(msg):
                return msg
            self._backlog.append(msg)

    def wait_unverified_ack(self, ref: int, timeout: float) -> bool:
        """Whether an ACK for ``ref`` came back, verified or not (a tool without a key)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                inb = self._inbox.get(timeout=left)
            except queue.Empty:
                return False
            if inb is None:
                self._inbox.put(None)
                return False
            msg = inb.message if inb.message is not None else inb.unverified
            if isinstance(msg, Ack) and msg.ref == ref:
                return True
        return False

    def hello(self) -> int:
        """Send a HELLO without waiting (the reply is taken up by :meth:`poll`)."""
        self._last_hello = time.monotonic()
        return self.send(self.codec.hello())

    def handshake(self, timeout: float = 2.0) -> HelloReply:
        """Greet the robot and learn its session and counter floor.

        Retries the HELLO every 0.5 s (a lost frame) until ``timeout`` [s].

        Raises
        ------
        TeleopError
            No answer, a refusal (unsupported version), or answers that fail
            authentication (a wrong key).
        """
        if not self.codec.has_key:
            raise TeleopError("no operator key: give --key-file F or set "
                              "YAMABICO_OPERATOR_KEY")
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            self.hello()
            end = time.monotonic() + min(0.5, left)
            while (wait := end - time.monotonic()) > 0:
                msg = self._next(wait)
                if isinstance(msg, HelloReply):
                    if msg.result is HelloResult.OK:
                        return msg
                    raise TeleopError(f"{self.url}: the robot refused the handshake: "
                                      f"{msg.result.name.lower().replace('_', ' ')}")
                if msg is not None:
                    self._backlog.append(msg)
        bad = self.last_unverified
        if bad is not None and bad.rejection is Rejection.BAD_MAC:
            raise TeleopError(f"{self.url}: the robot's answers fail authentication: wrong "
                              "operator key?")
        raise TeleopError(f"{self.url}: no answer to HELLO within {timeout:g} s (is the "
                          "daemon serving --operator-port on this line?)")

    def maybe_rehello(self, now: float) -> None:
        """Greet again when nothing verified came for a while (daemon restarted, link back)."""
        quiet = self._last_rx is None or now - self._last_rx > _REHELLO_AFTER
        if quiet and now - self._last_hello > _REHELLO_AFTER:
            self.hello()

    def quality(self) -> LinkQuality:
        """The link's quality so far."""
        age = None if self._last_rx is None else time.monotonic() - self._last_rx
        return LinkQuality(self._sent, self._answered, self._nacks, self._rtt, age,
                           self._rejected, self._decoder.counters.corrupted)

    def close(self) -> None:
        """Stop the reader and close the port."""
        self._closing.set()
        self._thread.join(timeout=2.0)
        with contextlib.suppress(Exception):
            self._port.close()


# ------------------------------------------------------------------ scripted commands


def parse_goal_text(text: str) -> WirePose:
    """``"X Y THETA_DEG"`` (spaces or commas) as a pose; ``ValueError`` with the reason."""
    parts = [p for p in text.replace(",", " ").split() if p]
    if len(parts) != 3:
        raise ValueError(f"a goal is X Y THETA_DEG, got {text!r}")
    try:
        x, y, th = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"a goal is three numbers X Y THETA_DEG, got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, y, th)):
        raise ValueError(f"a goal must be finite, got {text!r}")
    return WirePose(x, y, th)


@dataclass(frozen=True, slots=True)
class Command:
    """One ``--cmd``: its name and the request it sends."""

    name: str
    request: LinkRequest


def parse_command(text: str) -> Command:
    """``status``, ``estop``, ``reset``, ``stop``, ``drive V KAPPA``, ``goto X Y THETA_DEG``.

    Raises
    ------
    ValueError
        Anything else, with the reason.
    """
    words = text.split()
    if not words:
        raise ValueError("--cmd is empty; one of: status, estop, reset, stop, drive V KAPPA, "
                         "goto X Y THETA_DEG")
    name, args = words[0].lower(), words[1:]
    simple: dict[str, LinkRequest] = {"status": StatusRequest(), "estop": Estop(),
                                      "reset": Reset(), "stop": Stop()}
    if name in simple:
        if args:
            raise ValueError(f"--cmd {name} takes no arguments, got {' '.join(args)!r}")
        return Command(name, simple[name])
    if name == "drive":
        if len(args) != 2:
            raise ValueError(f"--cmd drive V KAPPA takes two numbers, got {' '.join(args)!r}")
        try:
            v, kappa = float(args[0]), float(args[1])
            return Command(name, Drive(v, kappa))
        except ValueError as exc:
            raise ValueError(f"--cmd drive V KAPPA: {exc}") from None
    if name == "goto":
        return Command(name, Goto(parse_goal_text(" ".join(args))))
    raise ValueError(f"--cmd {name!r} unknown; one of: status, estop, reset, stop, "
                     "drive V KAPPA, goto X Y THETA_DEG")


def _answer(client: OperatorClient, ref: int, what: str, timeout: float) -> Message:
    msg = client.wait_for(ref, timeout)
    if msg is None:
        raise TeleopError(f"{client.url}: no answer to {what} within {timeout:g} s")
    return msg


def run_command(client: OperatorClient, cmd: Command, *, timeout: float = 2.0,
                hold: float = 0.0, out: TextIO | None = None) -> int:
    """Carry out one ``--cmd`` over a connected ``client``; the exit code.

    Parameters
    ----------
    client
        The link (the handshake is done here unless the client has no key).
    cmd
        The command.
    timeout
        Longest wait for an answer [s] (for goto: for the planning outcome too).
    hold
        ``drive`` only: repeat the DRIVE at 10 Hz for this long [s], then STOP.
    out
        Where ``status`` and ``goto`` print their JSON line (stdout by default).
    """
    out = out if out is not None else sys.stdout
    req = cmd.request
    if not client.codec.has_key:
        if not isinstance(req, Estop):
            return _fail(f"--cmd {cmd.name} needs the operator key: give --key-file F or set "
                         "YAMABICO_OPERATOR_KEY (only estop works without)")
        ref = client.send(req, authenticate=False)
        if client.wait_unverified_ack(ref, timeout):
            print("estop: sent without a key; the robot's ACK could not be verified",
                  file=sys.stderr)
            return 0
        return _fail(f"{client.url}: no answer to the unauthenticated ESTOP within "
                     f"{timeout:g} s")
    client.handshake(timeout)
    if isinstance(req, Drive) and hold > 0.0:
        return _drive_for(client, req, hold, timeout)
    ref = client.send(req)
    msg = _answer(client, ref, cmd.name, timeout)
    if isinstance(msg, Nack):
        return _fail(f"{cmd.name} refused: {msg.reason}")
    if isinstance(msg, StatusReply):
        print(json.dumps(msg.status.to_json(), allow_nan=False), file=out, flush=True)
        return 0
    if isinstance(req, Goto):
        result = client.wait_for(ref, timeout, kinds=(GoalResult,))
        if not isinstance(result, GoalResult):
            return _fail(f"goto accepted, but no planning outcome within {timeout:g} s")
        print(json.dumps({"outcome": result.outcome.value, "reason": result.reason}),
              file=out, flush=True)
        if result.outcome in (GoalOutcome.PLANNED, GoalOutcome.ARRIVED):
            return 0
        return _fail(f"goto {result.outcome.value}: {result.reason}")
    return 0


def _drive_for(client: OperatorClient, req: Drive, hold: float, timeout: float) -> int:
    period = 1.0 / REPEAT_HZ
    refs: list[int] = []
    t0 = time.monotonic()
    k = 0
    while (now := time.monotonic()) < t0 + hold:
        if now >= t0 + k * period:
            refs.append(client.send(req))
            k += 1
        time.sleep(min(0.01, max(0.0, t0 + k * period - now)))
    stop = client.send(Stop())
    answers = [client.wait_for(r, timeout if r == stop else 0.2) for r in (*refs, stop)]
    nacks = [a for a in answers if isinstance(a, Nack)]
    missing = sum(a is None for a in answers)
    if nacks:
        return _fail(f"drive refused: {nacks[0].reason}")
    if missing:
        return _fail(f"{client.url}: {missing} of {len(answers)} drive commands unanswered")
    return 0


# ------------------------------------------------------------------- interactive


@dataclass(frozen=True, slots=True)
class TeleopStep:
    """What one key asks of the tool: requests to send, a message, whether to quit."""

    requests: tuple[LinkRequest, ...] = ()
    message: str | None = None
    quit: bool = False


class TeleopPad:
    """The keyboard logic of the UI, with no terminal and no port (times passed in [s]).

    Parameters
    ----------
    v_step, kappa_step
        Change per arrow key: speed [m/s], curvature [1/m].
    v_max, kappa_max
        Largest magnitudes the keys reach: [m/s], [1/m].
    repeat_hz
        Rate of the repeated DRIVE [1/s].
    """

    def __init__(self, v_step: float = 0.05, kappa_step: float = 0.25, *, v_max: float = 0.5,
                 kappa_max: float = 2.0, repeat_hz: float = REPEAT_HZ) -> None:
        for name, value in (("v_step", v_step), ("kappa_step", kappa_step),
                            ("v_max", v_max), ("kappa_max", kappa_max),
                            ("repeat_hz", repeat_hz)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"teleop {name} must be a positive number, got {value!r}")
        self.v_step, self.kappa_step = float(v_step), float(kappa_step)
        self.v_max, self.kappa_max = float(v_max), float(kappa_max)
        self.period = 1.0 / float(repeat_hz)
        self.v = 0.0
        self.kappa = 0.0
        self.active = False
        self._next_send = math.inf
        self._goal_text: str | None = None

    @property
    def goal_prompt(self) -> str | None:
        """The goal being typed, ``None`` outside goal entry."""
        return self._goal_text

    def drive(self) -> Drive:
        """The current command."""
        return Drive(self.v, self.kappa)

    def tick(self, now: float) -> tuple[LinkRequest, ...]:
        """The repeated DRIVE when one is due at ``now`` [s]."""
        if not self.active or now < self._next_send:
            return ()
        # Stay on the grid of the first send; after a stall, resume from now.
        self._next_send += self.period
        if self._next_send <= now:
            self._next_send = now + self.period
        return (self.drive(),)

    def halt(self) -> None:
        """Stop repeating and set the command to zero (sends nothing)."""
        self.active = False
        self.v = self.kappa = 0.0
        self._next_send = math.inf

    def key(self, key: str, now: float) -> TeleopStep:
        """Handle one key (``"up"``, ``"space"``, ``"e"``, ``"enter"``...) at ``now`` [s]."""
        if self._goal_text is not None:
            return self._goal_key(key)
        steps = {"up": (self.v_step, 0.0), "down": (-self.v_step, 0.0),
                 "left": (0.0, self.kappa_step), "right": (0.0, -self.kappa_step)}
        if key in steps:
            dv, dk = steps[key]
            # Round to the step grid so that repeated steps land exactly on 0.
            self.v = max(-self.v_max, min(self.v_max, round((self.v + dv) / self.v_step)
                                          * self.v_step))
            self.kappa = max(-self.kappa_max, min(self.kappa_max, round(
                (self.kappa + dk) / self.kappa_step) * self.kappa_step))
            self.active = True
            self._next_send = now + self.period
            return TeleopStep((self.drive(),))
        if key == "space":
            self.halt()
            return TeleopStep((Stop(),), "stop")
        if key == "e":
            self.halt()
            return TeleopStep((Estop(),), "EMERGENCY STOP sent (r resets)")
        if key == "r":
            return TeleopStep((Reset(),), "reset sent")
        if key == "g":
            was = self.active
            self.halt()
            self._goal_text = ""
            return TeleopStep((Stop(),) if was else (),
                              "goal X Y THETA_DEG (Enter sends, Esc cancels)")
        if key == "q":
            was = self.active
            self.halt()
            return TeleopStep((Stop(),) if was else (), "bye", quit=True)
        return TeleopStep()

    def _goal_key(self, key: str) -> TeleopStep:
        text = self._goal_text or ""
        if key == "esc":
            self._goal_text = None
            return TeleopStep(message="goal cancelled")
        if key == "backspace":
            self._goal_text = text[:-1]
            return TeleopStep()
        if key == "enter":
            self._goal_text = None
            try:
                pose = parse_goal_text(text)
            except ValueError as exc:
                return TeleopStep(message=str(exc))
            return TeleopStep((Goto(pose),), f"goal ({pose.x:g}, {pose.y:g}, "
                                             f"{pose.theta_deg:g} deg) sent")
        if key == "space":
            key = " "
        if len(key) == 1 and len(text) < 64:
            self._goal_text = text + key
        return TeleopStep()


@dataclass
class TeleopView:
    """What the screen shows besides the pad (updated from the robot's messages)."""

    url: str
    status: RobotStatus | None = None
    sample: TelemetrySample | None = None
    sample_at: float | None = None
    last_nack: str | None = None
    goal: str | None = None
    messages: collections.deque[str] = field(
        default_factory=lambda: collections.deque(maxlen=3))

    def take(self, msg: Message, now: float) -> None:
        """Update from one message from the robot (received at ``now`` [s])."""
        if isinstance(msg, StatusReply):
            self.status = msg.status
        elif isinstance(msg, TelemetrySample):
            self.sample, self.sample_at = msg, now
        elif isinstance(msg, Nack):
            self.last_nack = f"{msg.ref_type.name}: {msg.reason}"
        elif isinstance(msg, GoalResult):
            self.goal = f"{msg.outcome.value}: {msg.reason}"


def render(pad: TeleopPad, view: TeleopView, quality: LinkQuality) -> list[str]:
    """The screen's lines (pure, so the layout is tested without a terminal)."""
    lines = [f"yamabico teleop  {view.url}"]
    state = "DRIVING (10 Hz)" if pad.active else "stopped"
    lines.append(f"command   v {pad.v:+.2f} m/s   kappa {pad.kappa:+.2f} 1/m   {state}")
    st, sm = view.status, view.sample
    mode = sm.mode if sm is not None else (st.mode if st is not None else "?")
    why = f": {st.reason}" if st is not None and st.mode == mode else ""
    lines.append(f"robot     {mode.upper()}{why}")
    pose = sm.pose if sm is not None else (st.pose if st is not None else None)
    if pose is None:
        lines.append("pose      (waiting for the robot)")
    else:
        lines.append(f"pose      x {pose.x:8.3f} m   y {pose.y:8.3f} m   "
                     f"theta {pose.theta_deg:7.1f} deg")
    if sm is not None:
        lines.append(f"speed     v {sm.v:+.2f} m/s   omega {sm.omega:+.2f} rad/s   "
                     f"wheels {sm.left:+.2f} {sm.right:+.2f} m/s")
    else:
        lines.append("speed     -")
    ratio = quality.ratio
    acks = "-" if ratio is None else f"{quality.answered}/{quality.sent} ({ratio:.0%})"
    rtt = "-" if quality.rtt is None else f"{quality.rtt * 1e3:.0f} ms"
    age = "-" if quality.age is None else f"{quality.age:.1f} s"
    lines.append(f"link      answered {acks}   rtt {rtt}   last message {age} ago   "
                 f"rejected {quality.rejected + quality.corrupted}")
    plan = view.goal
    if plan is None and st is not None and st.plan is not None and st.plan.outcome:
        plan = f"{st.plan.outcome}: {st.plan.reason}"
    lines.append(f"goal      {plan or '-'}")
    fault = "-"
    if st is not None and st.fault:
        fault = f"NOW {st.fault}"
    elif st is not None and st.last_fault is not None:
        fault = f"last {st.last_fault.mode} at t={st.last_fault.t:.1f} s: " \
                f"{st.last_fault.reason}"
    lines.append(f"fault     {fault}")
    lines.append(f"last NACK {view.last_nack or '-'}")
    lines.extend(f"> {m}" for m in view.messages)
    prompt = pad.goal_prompt
    if prompt is not None:
        lines.append(f"goal> {prompt}")
    lines.append("keys: arrows speed/curvature  space stop  e ESTOP  r reset  g goal  q quit")
    return lines


def _key_name(ch: int) -> str:
    import curses

    names = {curses.KEY_UP: "up", curses.KEY_DOWN: "down", curses.KEY_LEFT: "left",
             curses.KEY_RIGHT: "right", curses.KEY_ENTER: "enter", 10: "enter", 13: "enter",
             curses.KEY_BACKSPACE: "backspace", 127: "backspace", 8: "backspace",
             27: "esc", 32: "space"}
    if ch in names:
        return names[ch]
    if 32 < ch < 127:
        return chr(ch).lower()
    return ""


def _ui(scr: Any, client: OperatorClient, pad: TeleopPad, view: TeleopView) -> int:
    import curses

    with contextlib.suppress(curses.error):
        curses.curs_set(0)
    scr.keypad(True)
    scr.timeout(20)  # getch waits at most 20 ms: the DRIVE repetition stays on time
    client.send(Subscribe(REPEAT_HZ))
    next_status = 0.0
    try:
        while True:
            ch = scr.getch()
            now = time.monotonic()
            if ch == curses.KEY_RESIZE:
                scr.clear()
            elif ch != -1:
                step = pad.key(_key_name(ch), now)
                for req in step.requests:
                    client.send(req)
                if step.message:
                    view.messages.append(step.message)
                if step.quit:
                    return 0
            for req in pad.tick(now):
                client.send(req)
            if now >= next_status:
                next_status = now + 1.0
                client.send(StatusRequest())
            client.maybe_rehello(now)
            for msg in client.poll():
                view.take(msg, now)
                if isinstance(msg, Nack) and msg.ref_type is MsgType.DRIVE and pad.active:
                    # Never resume driving on its own after the refusal (an e-stop from
                    # elsewhere, say) once the cause is gone: the operator starts again.
                    pad.halt()
                    view.messages.append("DRIVE refused: stopped (arrows drive again)")
                if isinstance(msg, HelloReply):
                    # Greeted again (a restarted daemon or a link back): stream again.
                    client.send(Subscribe(REPEAT_HZ))
            _draw(scr, render(pad, view, client.quality()))
    finally:
        # Never leave a robot driving on the last repeated command.
        with contextlib.suppress(TeleopError, ValueError):
            if pad.active:
                client.send(Stop())
            client.send(Unsubscribe())


def _draw(scr: Any, lines: list[str]) -> None:
    import curses

    height, width = scr.getmaxyx()
    scr.erase()
    for row, text in enumerate(lines[:height]):
        with contextlib.suppress(curses.error):  # the bottom-right cell cannot be written
            scr.addstr(row, 0, text[:max(0, width - 1)])
    scr.refresh()


def run_curses(client: OperatorClient, pad: TeleopPad) -> int:
    """The full-screen UI on the terminal (after the handshake); the exit code."""
    import curses

    view = TeleopView(client.url)
    with contextlib.suppress(AttributeError):
        curses.set_escdelay(25)  # Esc cancels the goal prompt without a second's wait
    code: int = curses.wrapper(_ui, client, pad, view)
    return code


# ------------------------------------------------------------------------ CLI


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _cmd_teleop(args: argparse.Namespace) -> int:
    cmd: Command | None = None
    if args.cmd is not None:
        try:
            cmd = parse_command(args.cmd)
        except ValueError as exc:
            return _fail(str(exc))
    try:
        key: bytes | None = load_key(args.key_file)
    except OperatorKeyError as exc:
        if cmd is None or not isinstance(cmd.request, Estop) or args.key_file is not None:
            return _fail(str(exc))
        key = None  # an ESTOP goes through unauthenticated
    if cmd is None and not (sys.stdin.isatty() and sys.stdout.isatty()):
        return _fail("the interactive teleop needs a terminal; use --cmd to script it")
    try:
        client = OperatorClient(args.port, key)
    except (serial.SerialException, OSError, ValueError) as exc:
        return _fail(f"{args.port}: cannot open the operator port: {exc}")
    try:
        if cmd is not None:
            return run_command(client, cmd, timeout=args.timeout, hold=args.hold)
        client.handshake(args.timeout)
        pad = TeleopPad(args.v_step, args.kappa_step, v_max=args.v_max,
                        kappa_max=args.kappa_max)
        return run_curses(client, pad)
    except TeleopError as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        with contextlib.suppress(Exception):
            client.send(Stop())
        return 2
    finally:
        client.close()


def register(subparsers: Any) -> None:
    """Add ``teleop`` to the ``yamabico`` command."""
    p = subparsers.add_parser(
        "teleop",
        help="drive a robot over its operator link (full-screen UI, or one --cmd)",
        description="Drive a robot over the daemon's --operator-port link: a curses UI "
                    "(arrows, space, e, r, g, q), or one command with --cmd. The key comes "
                    "from --key-file or YAMABICO_OPERATOR_KEY.",
    )
    p.add_argument("--port", required=True,
                   help="pyserial URL of the link: /dev/ttyUSB0, socket://HOST:PORT, ...")
    p.add_argument("--key-file", metavar="F", default=None,
                   help="file holding the pre-shared key (mode 600); default: "
                        "$YAMABICO_OPERATOR_KEY")
    p.add_argument("--cmd", metavar="COMMAND", default=None,
                   help="one command: status, estop, reset, stop, 'drive V KAPPA', "
                        "'goto X Y THETA_DEG'")
    p.add_argument("--hold", type=_positive, default=0.0, metavar="S",
                   help="--cmd drive: repeat at 10 Hz for S seconds, then stop")
    p.add_argument("--timeout", type=_positive, default=3.0, metavar="S",
                   help="longest wait for an answer (and for goto's planning outcome) (3)")
    p.add_argument("--v-step", type=_positive, default=0.05, help="speed step [m/s] (0.05)")
    p.add_argument("--kappa-step", type=_positive, default=0.25,
                   help="curvature step [1/m] (0.25)")
    p.add_argument("--v-max", type=_positive, default=0.5, help="largest speed [m/s] (0.5)")
    p.add_argument("--kappa-max", type=_positive, default=2.0,
                   help="largest curvature [1/m] (2.0)")
    p.set_defaults(func=_cmd_teleop)
