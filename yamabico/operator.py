"""The operator link: authenticated binary frames between the daemon and an operator's tool.

The daemon takes ``--operator-port URL``, any :func:`serial.serial_for_url` URL (a device
such as ``/dev/ttyUSB1`` on a radio modem, ``socket://host:port``, ``loop://``).
:class:`OperatorLink` serves this protocol on it for a :class:`~yamabico.daemon.Daemon`;
``yamabico teleop`` (``tools/cmd_teleop.py``) is the tool on the other end. Both ends share
the codec of this module (:class:`LinkCodec`).

Protocol, version 2
-------------------
Framing: :mod:`hal.framing`, the sonar board's framing: ``COBS(payload + CRC16) + 0x00``.
A frame that fails COBS or its CRC is counted (``corrupted``), never raised.

Payload, big-endian::

    version  u8    PROTOCOL_VERSION (2)
    type     u8    MsgType
    flags    u8    bit 0 (FLAG_AUTH): a 32-byte tag ends the payload; other bits must be 0
    counter  u64   the sender's message counter
    body     ...   per type (below)
    tag      32 B  HMAC-SHA256(key, session + version..body), only with FLAG_AUTH

``session`` is 8 bytes that are not sent: the daemon's session id (random, drawn when the
link is created, so new at every daemon start) for every message but the handshake
(``HELLO`` and ``HELLO_REPLY``), which use 8 zero bytes. Frames recorded before a daemon
restart therefore fail the MAC afterwards; within a session the counter does the rest.

Operator -> robot (types below 0x80)::

    HELLO        0x01  nonce 8 B, min_version u8, max_version u8
    DRIVE        0x02  v f64 [m/s], kappa f64 [1/m]: the twist (v, v kappa)
    GOTO         0x03  x f64 [m], y f64 [m], theta f64 [deg]: plan from the estimate, go
    STOP         0x04  -: stop now (a zero teleoperation twist; ends a mission)
    ESTOP        0x05  -: emergency stop, latched until RESET; honoured even unauthenticated
    RESET        0x06  -: leave FAULT/ESTOP once the cause is gone
    STATUS       0x07  -: ask for a STATUS_REPLY
    SUBSCRIBE    0x08  rate f64 [1/s] in (0, 50]: TELEMETRY at this rate until UNSUBSCRIBE
    UNSUBSCRIBE  0x09  -

Robot -> operator (types from 0x80)::

    HELLO_REPLY  0x81  nonce 8 B (the HELLO's), result u8 (0 ok, 1 unsupported version,
                       2 authentication failed), version u8, session 8 B, floor u64
    ACK          0x82  ref u64 (the request's counter), ref_type u8
    NACK         0x83  ref u64, ref_type u8, reason UTF-8 (at most MAX_TEXT bytes)
    STATUS_REPLY 0x84  ref u64, compact JSON (RobotStatus.to_json)
    TELEMETRY    0x85  t f64 [s], mode u8 (index in MODES), x, y [m], theta [deg],
                       v [m/s], omega [rad/s], left, right [m/s] (commanded wheels), f64 each
    GOAL_RESULT  0x86  ref u64 (the GOTO's counter), outcome u8 (index in GoalOutcome),
                       reason UTF-8

Every request but HELLO and STATUS gets exactly one ACK or NACK (STATUS gets its
STATUS_REPLY, HELLO its HELLO_REPLY); a NACK says why in words. The STATUS_REPLY is JSON
because it is variable (reasons, plan summary, link counters) and read by people and
scripts (``yamabico teleop --cmd status`` prints it); TELEMETRY is fixed binary because it
streams.

GOTO is ACKed once the daemon took the request; planning runs afterwards, so its outcome
comes later as GOAL_RESULT: ``planned`` (PLANNING -> FOLLOWING, with the plan's length),
``failed`` (PLANNING -> IDLE, with the planner's reason, e.g. ``no path: ...``),
``arrived``, ``interrupted`` (a DRIVE, STOP, fault or e-stop ended it) or ``superseded``
(a newer GOTO). The latest outcome is also in the STATUS_REPLY's ``"plan"``.

Authentication and replay
-------------------------
Every frame carries a counter and, except possibly ESTOP, the tag. The daemon accepts a
request only with a good tag and a counter above the highest it accepted in this session
(the *floor*); wrong tags (``bad_mac``), missing tags (``unauthenticated``), old or
replayed counters (``replayed``), corrupted frames, unknown types and bad bodies are
rejected and counted in :class:`LinkStats`; rejections are NACKed (at most ``nack_rate``
per second, so noise cannot make the robot flood the link). ESTOP is honoured whatever its
tag and counter (``estops_unauthenticated`` counts the ones without a good tag).

HELLO is exempt from the floor (it commands nothing): a tool that starts, or restarts,
sends HELLO with a fresh random nonce and learns the session and the floor from the
HELLO_REPLY, which echoes the nonce (a recorded reply does not match a new nonce). The tool
then numbers its messages ``max(previous + 1, time.time_ns(), floor + 1)``: above the
floor, and increasing across restarts of the tool even without the handshake as long as
the operator's clock does not step back. The daemon numbers its own messages 1, 2, ... per
session; the tool accepts them only increasing within the session it learnt.

The key is pre-shared: :func:`load_key` reads a key file (trailing whitespace stripped; an
empty key, or a file that group or others may access, is refused naming the file) or the
environment variable :data:`KEY_ENV`; never a command-line argument (other users can read
those in ``ps``).

Manual commands are a keep-alive
--------------------------------
DRIVE holds for the daemon's manual timeout (``"manual_timeout"`` in the status; the
daemon command sets 0.3 s when the link is served): the daemon enters MANUAL on the first
one and, when none came for that long, returns to IDLE and brakes to a stop through the
wheel limiter (``a_wheel_max``), like every command. ``yamabico teleop`` repeats DRIVE at
10 Hz, three times within 0.3 s. A lost link stops a teleoperated robot: the keep-alive
lapses whether or not the loss can be seen; when the port itself fails and the daemon is in
MANUAL the link also commands a zero twist at once. The link reopens the port with
exponential back-off (``reconnect_min`` doubling up to ``reconnect_max``).

Threads and clocks
------------------
Port I/O blocks, so it runs in two worker threads (one reads, one writes); the daemon is
only ever called from the event loop's thread. The link's own timing (telemetry rate,
back-off, goal watching) is the event loop's, i.e. wall time; the status's ``"t"`` is the
daemon's clock.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import enum
import hashlib
import hmac
import json
import logging
import math
import os
import secrets
import stat
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol

from hal.framing import FrameDecoder, encode_frame
from hal.types import DriveFeedback, DriveHealth, WheelSetpoint
from planner.geometry import Pose
from yamabico.errors import YamabicoError
from yamabico.states import Mode, Transition
from yamabico.tracking import Twist

__all__ = [
    "FLAG_AUTH",
    "KEY_ENV",
    "MAX_PAYLOAD",
    "MAX_TELEMETRY_HZ",
    "MAX_TEXT",
    "MODES",
    "NONCE_SIZE",
    "PROTOCOL_VERSION",
    "SESSION_SIZE",
    "TAG_SIZE",
    "Ack",
    "DaemonLike",
    "Drive",
    "Estop",
    "FaultNote",
    "GoalOutcome",
    "GoalResult",
    "Goto",
    "Hello",
    "HelloReply",
    "HelloResult",
    "Inbound",
    "LinkCodec",
    "LinkStats",
    "Message",
    "MsgType",
    "Nack",
    "OperatorKeyError",
    "OperatorLink",
    "Outbound",
    "PlanSummary",
    "ProtocolError",
    "RawFrame",
    "Rejection",
    "Request",
    "Reset",
    "RobotMessage",
    "RobotStatus",
    "Role",
    "StatusReply",
    "StatusRequest",
    "Stop",
    "Subscribe",
    "TelemetrySample",
    "Unsubscribe",
    "WirePose",
    "decode_body",
    "encode_body",
    "load_key",
    "split_payload",
    "status_of",
]

_log = logging.getLogger(__name__)

#: Version of the protocol this module speaks.
PROTOCOL_VERSION = 2
#: Longest payload (header, counter, body, tag) [bytes].
MAX_PAYLOAD = 4096
#: Size of the HMAC-SHA256 tag [bytes].
TAG_SIZE = 32
#: Size of a HELLO nonce [bytes].
NONCE_SIZE = 8
#: Size of the daemon's session id [bytes].
SESSION_SIZE = 8
#: Flag: the payload ends with a tag.
FLAG_AUTH = 0x01
#: Longest reason text in a NACK or GOAL_RESULT, and of each text in a status [bytes].
MAX_TEXT = 200
#: Highest telemetry rate a subscription may ask for [1/s].
MAX_TELEMETRY_HZ = 50.0
#: Environment variable holding the pre-shared key.
KEY_ENV = "YAMABICO_OPERATOR_KEY"
#: Modes by their TELEMETRY code.
MODES: tuple[str, ...] = tuple(m.value for m in Mode)

_HEADER = struct.Struct(">BBBQ")
_ZERO_SESSION = bytes(SESSION_SIZE)
_U64_MAX = 2**64 - 1


# ---------------------------------------------------------------------------- errors


class ProtocolError(YamabicoError):
    """Bytes that are not a valid message, with the reason in words."""


class OperatorKeyError(YamabicoError):
    """The pre-shared key cannot be used (missing, empty, or in an unsafe file)."""


def load_key(key_file: str | os.PathLike[str] | None = None,
             environ: Mapping[str, str] | None = None) -> bytes:
    """The operator link's pre-shared key, from ``key_file`` or else :data:`KEY_ENV`.

    Parameters
    ----------
    key_file
        A file holding the key; trailing whitespace (the newline an editor adds) is
        stripped. It must not be accessible to group or others (``chmod 600``).
    environ
        The environment (default :data:`os.environ`).

    Raises
    ------
    OperatorKeyError
        No key, an empty key, an unreadable file or one with group/other permissions; the
        message names the file or the variable.
    """
    env = os.environ if environ is None else environ
    if key_file is not None:
        path = Path(key_file)
        try:
            st = path.stat()
            if stat.S_IMODE(st.st_mode) & 0o077:
                raise OperatorKeyError(
                    f"{path}: the operator key file may be read by group or others (mode "
                    f"{stat.S_IMODE(st.st_mode):o}); make it private: chmod 600 {path}")
            key = path.read_bytes().rstrip()
        except OSError as exc:
            raise OperatorKeyError(f"{path}: cannot read the operator key file: "
                                   f"{exc.strerror or exc}") from exc
        if not key:
            raise OperatorKeyError(f"{path}: the operator key file is empty")
        return key
    text = env.get(KEY_ENV)
    if text is None:
        raise OperatorKeyError(f"no operator key: give a key file or set {KEY_ENV}")
    key = text.strip().encode("utf-8")
    if not key:
        raise OperatorKeyError(f"{KEY_ENV} is empty")
    return key


# ------------------------------------------------------------------------- messages


class MsgType(enum.IntEnum):
    """Message types; operator -> robot below 0x80, robot -> operator from 0x80."""

    HELLO = 0x01
    DRIVE = 0x02
    GOTO = 0x03
    STOP = 0x04
    ESTOP = 0x05
    RESET = 0x06
    STATUS = 0x07
    SUBSCRIBE = 0x08
    UNSUBSCRIBE = 0x09
    HELLO_REPLY = 0x81
    ACK = 0x82
    NACK = 0x83
    STATUS_REPLY = 0x84
    TELEMETRY = 0x85
    GOAL_RESULT = 0x86

    @property
    def from_operator(self) -> bool:
        """Whether the operator sends this type."""
        return self.value < 0x80


_HANDSHAKE = frozenset({MsgType.HELLO, MsgType.HELLO_REPLY})


class HelloResult(enum.IntEnum):
    """The daemon's answer to a HELLO."""

    OK = 0
    UNSUPPORTED_VERSION = 1
    AUTHENTICATION_FAILED = 2


class GoalOutcome(enum.Enum):
    """What became of a GOTO."""

    PLANNED = "planned"
    FAILED = "failed"
    ARRIVED = "arrived"
    INTERRUPTED = "interrupted"
    SUPERSEDED = "superseded"


_OUTCOMES: tuple[GoalOutcome, ...] = tuple(GoalOutcome)


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _counter(name: str, value: int) -> int:
    if isinstance(value, bool) or not 0 <= int(value) <= _U64_MAX:
        raise ValueError(f"{name} must be an unsigned 64-bit integer, got {value!r}")
    return int(value)


def _clip_text(text: str, limit: int = MAX_TEXT) -> str:
    """``text`` cut to at most ``limit`` UTF-8 bytes (never inside a character)."""
    data = text.encode("utf-8")
    if len(data) <= limit:
        return text
    return data[:limit].decode("utf-8", "ignore")


@dataclass(frozen=True, slots=True)
class WirePose:
    """A pose as it travels: position [m] and heading in degrees [deg].

    Parameters
    ----------
    x, y
        Position [m].
    theta_deg
        Heading [deg], counter-clockwise from +x.
    """

    x: float
    y: float
    theta_deg: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "theta_deg"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))

    @classmethod
    def from_pose(cls, pose: Pose) -> WirePose:
        """The wire form of ``pose`` (heading in [rad] converted to [deg])."""
        return cls(pose.x, pose.y, math.degrees(pose.theta))

    def to_pose(self) -> Pose:
        """The pose with its heading in [rad]."""
        return Pose(self.x, self.y, math.radians(self.theta_deg))

    def to_json(self) -> list[float]:
        """``[x, y, theta_deg]``."""
        return [self.x, self.y, self.theta_deg]


@dataclass(frozen=True, slots=True)
class Hello:
    """Handshake request: a fresh nonce and the versions the tool speaks."""

    nonce: bytes
    min_version: int = PROTOCOL_VERSION
    max_version: int = PROTOCOL_VERSION
    TYPE: ClassVar[MsgType] = MsgType.HELLO

    def __post_init__(self) -> None:
        if len(self.nonce) != NONCE_SIZE:
            raise ValueError(f"a HELLO nonce has {NONCE_SIZE} bytes, got {len(self.nonce)}")
        if not 0 <= self.min_version <= self.max_version <= 255:
            raise ValueError(f"bad HELLO version range {self.min_version}..{self.max_version}")


@dataclass(frozen=True, slots=True)
class Drive:
    """One teleoperation keep-alive: forward speed ``v`` [m/s], curvature ``kappa`` [1/m].

    The daemon drives the twist ``(v, v kappa)`` (negative ``v``: backwards; positive
    ``kappa``: turning left), through the same wheel limiter as planned motion.
    """

    v: float
    kappa: float
    TYPE: ClassVar[MsgType] = MsgType.DRIVE

    def __post_init__(self) -> None:
        object.__setattr__(self, "v", _finite("v", self.v))
        object.__setattr__(self, "kappa", _finite("kappa", self.kappa))

    def twist(self) -> Twist:
        """The command as the daemon takes it."""
        return Twist(self.v, self.v * self.kappa)


@dataclass(frozen=True, slots=True)
class Goto:
    """Plan from the current estimate to ``pose`` and follow the path."""

    pose: WirePose
    TYPE: ClassVar[MsgType] = MsgType.GOTO


@dataclass(frozen=True, slots=True)
class Stop:
    """Stop now: a zero teleoperation twist (which also ends a mission)."""

    TYPE: ClassVar[MsgType] = MsgType.STOP


@dataclass(frozen=True, slots=True)
class Estop:
    """Emergency stop, latched until :class:`Reset`; honoured even without a tag."""

    TYPE: ClassVar[MsgType] = MsgType.ESTOP


@dataclass(frozen=True, slots=True)
class Reset:
    """Leave FAULT or ESTOP once the cause is gone."""

    TYPE: ClassVar[MsgType] = MsgType.RESET


@dataclass(frozen=True, slots=True)
class StatusRequest:
    """Ask for a :class:`StatusReply`."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS


@dataclass(frozen=True, slots=True)
class Subscribe:
    """Ask for :class:`TelemetrySample` messages at ``rate_hz`` [1/s] (0 < rate <= 50)."""

    rate_hz: float
    TYPE: ClassVar[MsgType] = MsgType.SUBSCRIBE

    def __post_init__(self) -> None:
        rate = _finite("rate_hz", self.rate_hz)
        if not 0.0 < rate <= MAX_TELEMETRY_HZ:
            raise ValueError(f"a telemetry rate is in (0, {MAX_TELEMETRY_HZ:g}] 1/s, "
                             f"got {rate!r}")
        object.__setattr__(self, "rate_hz", rate)


@dataclass(frozen=True, slots=True)
class Unsubscribe:
    """End a telemetry subscription."""

    TYPE: ClassVar[MsgType] = MsgType.UNSUBSCRIBE


@dataclass(frozen=True, slots=True)
class HelloReply:
    """The daemon's answer to a :class:`Hello`.

    Parameters
    ----------
    nonce
        The HELLO's nonce (so that a recorded reply does not answer a new HELLO).
    result
        Whether the handshake succeeded.
    version
        The protocol version the daemon speaks.
    session
        The daemon's session id (part of every later MAC).
    floor
        The highest counter the daemon accepted in this session: the tool continues above.
    """

    nonce: bytes
    result: HelloResult
    version: int
    session: bytes
    floor: int
    TYPE: ClassVar[MsgType] = MsgType.HELLO_REPLY

    def __post_init__(self) -> None:
        if len(self.nonce) != NONCE_SIZE or len(self.session) != SESSION_SIZE:
            raise ValueError("HELLO_REPLY nonce and session have 8 bytes each")
        object.__setattr__(self, "result", HelloResult(self.result))
        if not 0 <= self.version <= 255:
            raise ValueError(f"bad version {self.version!r}")
        object.__setattr__(self, "floor", _counter("floor", self.floor))


@dataclass(frozen=True, slots=True)
class Ack:
    """The request with counter ``ref`` (of type ``ref_type``) was carried out."""

    ref: int
    ref_type: MsgType
    TYPE: ClassVar[MsgType] = MsgType.ACK

    def __post_init__(self) -> None:
        object.__setattr__(self, "ref", _counter("ref", self.ref))
        object.__setattr__(self, "ref_type", MsgType(self.ref_type))


@dataclass(frozen=True, slots=True)
class Nack:
    """The request with counter ``ref`` was refused or rejected, and why."""

    ref: int
    ref_type: MsgType
    reason: str
    TYPE: ClassVar[MsgType] = MsgType.NACK

    def __post_init__(self) -> None:
        object.__setattr__(self, "ref", _counter("ref", self.ref))
        object.__setattr__(self, "ref_type", MsgType(self.ref_type))
        if not self.reason:
            raise ValueError("a NACK needs a reason")
        object.__setattr__(self, "reason", _clip_text(self.reason))


@dataclass(frozen=True, slots=True)
class FaultNote:
    """The last FAULT or ESTOP: when [s, daemon clock], which, and why."""

    t: float
    mode: str
    reason: str

    def to_json(self) -> dict[str, Any]:
        """``{"t", "mode", "reason"}``."""
        return {"t": self.t, "mode": self.mode, "reason": self.reason}


@dataclass(frozen=True, slots=True)
class PlanSummary:
    """The latest goal and what became of it.

    Parameters
    ----------
    goal
        The goal, ``None`` when unknown.
    outcome
        The latest :class:`GoalOutcome` value, ``None`` while the query runs (or when the
        goal did not come over this link).
    reason
        The daemon's words (the plan's length, the planner's no-path reason, ...).
    length
        Length of the path being (or last) followed [m], ``None`` without one.
    reversals
        Cusps on that path.
    """

    goal: WirePose | None
    outcome: str | None
    reason: str
    length: float | None = None
    reversals: int | None = None

    def to_json(self) -> dict[str, Any]:
        """The ``"plan"`` object of the status."""
        return {"goal": None if self.goal is None else self.goal.to_json(),
                "outcome": self.outcome, "reason": self.reason, "length": self.length,
                "reversals": self.reversals}


@dataclass(frozen=True, slots=True)
class RobotStatus:
    """What a :class:`StatusReply` carries (the JSON object ``--cmd status`` prints).

    Parameters
    ----------
    t
        Time on the daemon's clock [s].
    mode
        The mode's name (``"idle"``, ``"manual"``, ...).
    since
        When the mode was entered [s, daemon clock].
    reason
        Why the mode was entered.
    pose
        The pose estimate.
    goal
        The current goal, ``None`` before any.
    v, omega
        The motion the last cycle commanded: [m/s], [rad/s].
    wheels
        Commanded wheel speeds (left, right) [m/s].
    wheels_measured
        Measured wheel speeds (left, right) [m/s], ``None`` before any feedback.
    fault
        Why the daemon is in FAULT or ESTOP now, ``None`` otherwise.
    last_fault
        The last FAULT/ESTOP entered (also after a reset), ``None`` before any.
    health
        The drive's health reasons (empty when healthy).
    plan
        The latest goal and its outcome, ``None`` before any.
    manual_timeout
        How long one DRIVE holds [s].
    link
        The link's counters (:class:`LinkStats` as a mapping).
    """

    t: float
    mode: str
    since: float
    reason: str
    pose: WirePose
    goal: WirePose | None = None
    v: float = 0.0
    omega: float = 0.0
    wheels: tuple[float, float] = (0.0, 0.0)
    wheels_measured: tuple[float, float] | None = None
    fault: str | None = None
    last_fault: FaultNote | None = None
    health: tuple[str, ...] = ()
    plan: PlanSummary | None = None
    manual_timeout: float = 0.3
    link: Mapping[str, int] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the protocol."""
        return {
            "t": self.t, "mode": self.mode, "since": self.since,
            "reason": _clip_text(self.reason),
            "pose": self.pose.to_json(),
            "goal": None if self.goal is None else self.goal.to_json(),
            "v": self.v, "omega": self.omega, "wheels": list(self.wheels),
            "wheels_measured": (None if self.wheels_measured is None
                                else list(self.wheels_measured)),
            "fault": None if self.fault is None else _clip_text(self.fault),
            "last_fault": None if self.last_fault is None else {
                **self.last_fault.to_json(), "reason": _clip_text(self.last_fault.reason)},
            "health": [_clip_text(h) for h in self.health[:8]],
            "plan": None if self.plan is None else {
                **self.plan.to_json(), "reason": _clip_text(self.plan.reason)},
            "manual_timeout": self.manual_timeout,
            "link": dict(self.link),
        }

    @classmethod
    def from_json(cls, doc: Any) -> RobotStatus:
        """Parse the status object; :class:`ProtocolError` when it is not one."""
        d = _obj(doc, "status", {
            "t", "mode", "since", "reason", "pose", "goal", "v", "omega", "wheels",
            "wheels_measured", "fault", "last_fault", "health", "plan", "manual_timeout",
            "link"})
        lf = d["last_fault"]
        last_fault = None
        if lf is not None:
            f = _obj(lf, "status.last_fault", {"t", "mode", "reason"})
            last_fault = FaultNote(_num(f["t"], "last_fault.t"),
                                   _str(f["mode"], "last_fault.mode"),
                                   _str(f["reason"], "last_fault.reason"))
        pl = d["plan"]
        plan = None
        if pl is not None:
            p = _obj(pl, "status.plan", {"goal", "outcome", "reason", "length", "reversals"})
            rev = p["reversals"]
            if rev is not None and (isinstance(rev, bool) or not isinstance(rev, int)):
                raise ProtocolError("status.plan.reversals must be an integer or null")
            plan = PlanSummary(
                None if p["goal"] is None else _wpose(p["goal"], "plan.goal"),
                None if p["outcome"] is None else _str(p["outcome"], "plan.outcome"),
                _str(p["reason"], "plan.reason"),
                None if p["length"] is None else _num(p["length"], "plan.length"), rev)
        health = d["health"]
        if not isinstance(health, list) or not all(isinstance(h, str) for h in health):
            raise ProtocolError("status.health must be a list of strings")
        link = d["link"]
        if not isinstance(link, dict) or not all(
                isinstance(v, int) and not isinstance(v, bool) for v in link.values()):
            raise ProtocolError("status.link must map names to integers")
        fault = d["fault"]
        return cls(
            t=_num(d["t"], "t"), mode=_str(d["mode"], "mode"), since=_num(d["since"], "since"),
            reason=_str(d["reason"], "reason"), pose=_wpose(d["pose"], "pose"),
            goal=None if d["goal"] is None else _wpose(d["goal"], "goal"),
            v=_num(d["v"], "v"), omega=_num(d["omega"], "omega"),
            wheels=_pair(d["wheels"], "wheels"),
            wheels_measured=(None if d["wheels_measured"] is None
                             else _pair(d["wheels_measured"], "wheels_measured")),
            fault=None if fault is None else _str(fault, "fault"),
            last_fault=last_fault, health=tuple(health), plan=plan,
            manual_timeout=_num(d["manual_timeout"], "manual_timeout"),
            link={str(k): int(v) for k, v in link.items()},
        )


def _obj(doc: Any, what: str, keys: set[str]) -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise ProtocolError(f"{what} must be an object")
    if set(doc) != keys:
        missing, extra = sorted(keys - set(doc)), sorted(set(doc) - keys)
        raise ProtocolError(f"{what}: missing {missing}, unknown {extra}")
    return doc


def _num(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise ProtocolError(f"status.{what} must be a finite number")
    return float(x)


def _str(x: Any, what: str) -> str:
    if not isinstance(x, str):
        raise ProtocolError(f"status.{what} must be a string")
    return x


def _pair(x: Any, what: str) -> tuple[float, float]:
    if not isinstance(x, list) or len(x) != 2:
        raise ProtocolError(f"status.{what} must be [left, right]")
    return _num(x[0], what), _num(x[1], what)


def _wpose(x: Any, what: str) -> WirePose:
    if not isinstance(x, list) or len(x) != 3:
        raise ProtocolError(f"status.{what} must be [x, y, theta_deg]")
    return WirePose(*(_num(v, what) for v in x))


@dataclass(frozen=True, slots=True)
class StatusReply:
    """The answer to :class:`StatusRequest` with counter ``ref``."""

    ref: int
    status: RobotStatus
    TYPE: ClassVar[MsgType] = MsgType.STATUS_REPLY

    def __post_init__(self) -> None:
        object.__setattr__(self, "ref", _counter("ref", self.ref))


@dataclass(frozen=True, slots=True)
class TelemetrySample:
    """One streamed sample of the daemon's state.

    Parameters
    ----------
    t
        Daemon clock [s].
    mode
        The mode's name (one of :data:`MODES`).
    pose
        The estimate.
    v, omega
        Commanded motion [m/s], [rad/s].
    left, right
        Commanded wheel speeds [m/s].
    """

    t: float
    mode: str
    pose: WirePose
    v: float
    omega: float
    left: float
    right: float
    TYPE: ClassVar[MsgType] = MsgType.TELEMETRY

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}")
        for name in ("t", "v", "omega", "left", "right"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))


@dataclass(frozen=True, slots=True)
class GoalResult:
    """What became of the GOTO with counter ``ref``."""

    ref: int
    outcome: GoalOutcome
    reason: str
    TYPE: ClassVar[MsgType] = MsgType.GOAL_RESULT

    def __post_init__(self) -> None:
        object.__setattr__(self, "ref", _counter("ref", self.ref))
        object.__setattr__(self, "outcome", GoalOutcome(self.outcome))
        object.__setattr__(self, "reason", _clip_text(self.reason))


Request = (Hello | Drive | Goto | Stop | Estop | Reset | StatusRequest | Subscribe
           | Unsubscribe)
"""Anything the operator sends."""

RobotMessage = HelloReply | Ack | Nack | StatusReply | TelemetrySample | GoalResult
"""Anything the robot sends."""

Message = Request | RobotMessage
"""Any message of the protocol."""

_EMPTY: dict[MsgType, Callable[[], Message]] = {
    MsgType.STOP: Stop, MsgType.ESTOP: Estop, MsgType.RESET: Reset,
    MsgType.STATUS: StatusRequest, MsgType.UNSUBSCRIBE: Unsubscribe,
}
_HELLO = struct.Struct(">8sBB")
_DD = struct.Struct(">dd")
_DDD = struct.Struct(">ddd")
_D = struct.Struct(">d")
_HELLO_REPLY = struct.Struct(">8sBB8sQ")
_REF = struct.Struct(">QB")
_Q = struct.Struct(">Q")
_TELEMETRY = struct.Struct(">dBddddddd")


# ------------------------------------------------------------------------------ codec


def encode_body(msg: Message) -> bytes:
    """The body of ``msg`` (without header, counter or tag)."""
    if isinstance(msg, Stop | Estop | Reset | StatusRequest | Unsubscribe):
        return b""
    if isinstance(msg, Hello):
        return _HELLO.pack(msg.nonce, msg.min_version, msg.max_version)
    if isinstance(msg, Drive):
        return _DD.pack(msg.v, msg.kappa)
    if isinstance(msg, Goto):
        return _DDD.pack(msg.pose.x, msg.pose.y, msg.pose.theta_deg)
    if isinstance(msg, Subscribe):
        return _D.pack(msg.rate_hz)
    if isinstance(msg, HelloReply):
        return _HELLO_REPLY.pack(msg.nonce, int(msg.result), msg.version, msg.session,
                                 msg.floor)
    if isinstance(msg, Ack):
        return _REF.pack(msg.ref, int(msg.ref_type))
    if isinstance(msg, Nack):
        return _REF.pack(msg.ref, int(msg.ref_type)) + msg.reason.encode("utf-8")
    if isinstance(msg, StatusReply):
        text = json.dumps(msg.status.to_json(), allow_nan=False, separators=(",", ":"))
        return _Q.pack(msg.ref) + text.encode("utf-8")
    if isinstance(msg, TelemetrySample):
        p = msg.pose
        return _TELEMETRY.pack(msg.t, MODES.index(msg.mode), p.x, p.y, p.theta_deg, msg.v,
                               msg.omega, msg.left, msg.right)
    if isinstance(msg, GoalResult):
        return (_REF.pack(msg.ref, _OUTCOMES.index(msg.outcome))
                + msg.reason.encode("utf-8"))
    raise TypeError(f"not a message: {msg!r}")


def _unpack(s: struct.Struct, body: bytes, what: str, exact: bool = True) -> tuple[Any, ...]:
    if len(body) < s.size or (exact and len(body) != s.size):
        raise ProtocolError(f"{what} body has {len(body)} bytes, needs "
                            f"{'' if exact else 'at least '}{s.size}")
    return s.unpack_from(body)


def _text(data: bytes, what: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"{what} is not UTF-8: {exc.reason}") from None


def decode_body(msg_type: int, body: bytes) -> Message:
    """The message of type ``msg_type`` with ``body``; :class:`ProtocolError` if invalid."""
    try:
        t = MsgType(msg_type)
    except ValueError:
        raise ProtocolError(f"unknown message type 0x{msg_type:02x}") from None
    name = t.name
    try:
        if t in _EMPTY:
            if body:
                raise ProtocolError(f"{name} has no body, got {len(body)} bytes")
            return _EMPTY[t]()
        if t is MsgType.HELLO:
            nonce, lo, hi = _unpack(_HELLO, body, name)
            return Hello(nonce, lo, hi)
        if t is MsgType.DRIVE:
            return Drive(*_unpack(_DD, body, name))
        if t is MsgType.GOTO:
            return Goto(WirePose(*_unpack(_DDD, body, name)))
        if t is MsgType.SUBSCRIBE:
            return Subscribe(*_unpack(_D, body, name))
        if t is MsgType.HELLO_REPLY:
            nonce, result, version, session, floor = _unpack(_HELLO_REPLY, body, name)
            return HelloReply(nonce, HelloResult(result), version, session, floor)
        if t is MsgType.ACK:
            ref, rt = _unpack(_REF, body, name)
            return Ack(ref, MsgType(rt))
        if t is MsgType.NACK:
            ref, rt = _unpack(_REF, body, name, exact=False)
            return Nack(ref, MsgType(rt), _text(body[_REF.size:], "NACK reason"))
        if t is MsgType.STATUS_REPLY:
            (ref,) = _unpack(_Q, body, name, exact=False)
            text = _text(body[_Q.size:], "status")
            try:
                doc = json.loads(text, parse_constant=_no_constant)
            except (ValueError, RecursionError) as exc:
                raise ProtocolError(f"status is not JSON: {exc}") from None
            return StatusReply(ref, RobotStatus.from_json(doc))
        if t is MsgType.TELEMETRY:
            tt, mode, x, y, th, v, w, left, right = _unpack(_TELEMETRY, body, name)
            if mode >= len(MODES):
                raise ProtocolError(f"TELEMETRY mode code {mode} unknown")
            return TelemetrySample(tt, MODES[mode], WirePose(x, y, th), v, w, left, right)
        ref, oc = _unpack(_REF, body, name, exact=False)
        if oc >= len(_OUTCOMES):
            raise ProtocolError(f"GOAL_RESULT outcome code {oc} unknown")
        return GoalResult(ref, _OUTCOMES[oc], _text(body[_REF.size:], "GOAL_RESULT reason"))
    except ValueError as exc:  # a constructor's check: NaN, a bad range, an unknown enum
        raise ProtocolError(f"{name}: {exc}") from None


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number this protocol accepts")


@dataclass(frozen=True, slots=True)
class RawFrame:
    """A payload cut into its parts (nothing checked but the layout).

    Parameters
    ----------
    msg_type
        The type byte.
    flags
        The flags byte.
    counter
        The sender's counter.
    body
        The body bytes.
    tag
        The tag, ``None`` without :data:`FLAG_AUTH`.
    signed
        The bytes the tag covers (after the session): header, counter and body.
    """

    msg_type: int
    flags: int
    counter: int
    body: bytes
    tag: bytes | None
    signed: bytes


def split_payload(payload: bytes) -> RawFrame:
    """Cut a frame's payload into header, body and tag.

    Raises
    ------
    ProtocolError
        Too short, another protocol version, unknown flags.
    """
    if len(payload) < _HEADER.size:
        raise ProtocolError(f"a frame has at least {_HEADER.size} bytes, got {len(payload)}")
    version, msg_type, flags, counter = _HEADER.unpack_from(payload)
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version}, this end speaks {PROTOCOL_VERSION}")
    if flags & ~FLAG_AUTH:
        raise ProtocolError(f"unknown flags 0x{flags:02x}")
    if flags & FLAG_AUTH:
        if len(payload) < _HEADER.size + TAG_SIZE:
            raise ProtocolError("an authenticated frame is too short for its tag")
        signed, tag = payload[:-TAG_SIZE], payload[-TAG_SIZE:]
    else:
        signed, tag = payload, None
    return RawFrame(msg_type, flags, counter, signed[_HEADER.size:], tag, signed)


class Role(enum.Enum):
    """Which end of the link a :class:`LinkCodec` is."""

    ROBOT = "robot"
    OPERATOR = "operator"


class Rejection(enum.Enum):
    """Why an incoming frame was not accepted (the :class:`LinkStats` counter's name)."""

    BAD_VERSION = "bad_version"
    MALFORMED = "malformed"
    UNKNOWN_TYPE = "unknown_type"
    BAD_MAC = "bad_mac"
    UNAUTHENTICATED = "unauthenticated"
    REPLAYED = "replayed"


@dataclass(frozen=True, slots=True)
class Inbound:
    """What :meth:`LinkCodec.open` made of one payload.

    Parameters
    ----------
    message
        The accepted message, ``None`` when rejected.
    counter
        The frame's counter (0 when the header could not be read).
    msg_type
        The type byte, ``None`` when the header could not be read.
    authenticated
        Whether the tag was good (an ESTOP may be accepted without).
    rejection
        Why it was rejected, ``None`` when accepted.
    detail
        The reason in words.
    unverified
        A rejected frame's message when its body could be read anyway (diagnostics only:
        e.g. a HELLO_REPLY saying the key is wrong, which a tool with that wrong key
        cannot verify).
    fresh
        Whether the counter was above the floor (and raised it).
    """

    message: Message | None
    counter: int = 0
    msg_type: int | None = None
    authenticated: bool = False
    rejection: Rejection | None = None
    detail: str = ""
    unverified: Message | None = None
    fresh: bool = False


@dataclass(frozen=True, slots=True)
class Outbound:
    """A sealed message: its counter and the framed bytes to write."""

    counter: int
    data: bytes


class LinkCodec:
    """One end's key, session and counters: seals outgoing messages, opens incoming ones.

    Thread-safe (the tool seals in its main thread and opens in its reader thread).

    Parameters
    ----------
    key
        The pre-shared key; ``None`` for a tool without one (it can then only send an
        unauthenticated ESTOP and verify nothing).
    role
        :attr:`Role.ROBOT` (the daemon) or :attr:`Role.OPERATOR` (the tool).
    session
        The robot's session id (random by default); an operator learns it by handshake.
    """

    def __init__(self, key: bytes | None, role: Role, *, session: bytes | None = None) -> None:
        if key is not None and not key:
            raise ValueError("the operator key must not be empty")
        if session is not None and len(session) != SESSION_SIZE:
            raise ValueError(f"a session id has {SESSION_SIZE} bytes")
        if role is Role.ROBOT and session is None:
            session = secrets.token_bytes(SESSION_SIZE)
        self.role = role
        self._key = key
        self._session = session
        self._lock = threading.Lock()
        self._sent = 0  # last counter sent
        self._floor = 0  # highest counter accepted from the peer (this session)
        self._hello_nonce: bytes | None = None

    @property
    def session(self) -> bytes | None:
        """The session id (``None`` for an operator before the handshake)."""
        return self._session

    @property
    def floor(self) -> int:
        """The highest counter accepted from the peer in this session."""
        return self._floor

    @property
    def has_key(self) -> bool:
        """Whether a key was given."""
        return self._key is not None

    def hello(self) -> Hello:
        """A new HELLO (operators): a fresh nonce, remembered to match the reply."""
        nonce = secrets.token_bytes(NONCE_SIZE)
        with self._lock:
            self._hello_nonce = nonce
        return Hello(nonce)

    def _tag(self, session: bytes, signed: bytes) -> bytes:
        assert self._key is not None
        return hmac.new(self._key, session + signed, hashlib.sha256).digest()

    def _session_for(self, msg_type: int) -> bytes | None:
        if msg_type in _HANDSHAKE:
            return _ZERO_SESSION
        return self._session

    def seal(self, msg: Message, *, authenticate: bool = True) -> Outbound:
        """Frame ``msg`` with the next counter (and the tag unless ``authenticate=False``).

        Raises
        ------
        ValueError
            The message goes the other way, there is no key to authenticate with, or an
            operator has no session yet (handshake first).
        """
        if msg.TYPE.from_operator != (self.role is Role.OPERATOR):
            raise ValueError(f"a {self.role.value} does not send {msg.TYPE.name}")
        body = encode_body(msg)
        with self._lock:
            if self.role is Role.OPERATOR:
                # Above the daemon's floor, and increasing across restarts of the tool.
                counter = max(self._sent + 1, time.time_ns())
            else:
                counter = self._sent + 1
            session = self._session_for(msg.TYPE)
            flags = FLAG_AUTH if authenticate else 0
            if authenticate and self._key is None:
                raise ValueError("no operator key: only an unauthenticated ESTOP can be sent")
            if authenticate and session is None:
                raise ValueError("no session yet: send HELLO first")
            self._sent = counter
            signed = _HEADER.pack(PROTOCOL_VERSION, int(msg.TYPE), flags, counter) + body
            payload = signed + (self._tag(session, signed)
                                if authenticate and session is not None else b"")
        if len(payload) > MAX_PAYLOAD:
            raise ValueError(f"{msg.TYPE.name} payload of {len(payload)} bytes exceeds "
                             f"{MAX_PAYLOAD}")
        return Outbound(counter, encode_frame(payload))

    def open(self, payload: bytes) -> Inbound:
        """Check and decode one frame's payload (from :class:`hal.framing.FrameDecoder`).

        Never raises: a rejected frame comes back with :attr:`Inbound.rejection` set.
        """
        try:
            raw = split_payload(payload)
        except ProtocolError as exc:
            kind = (Rejection.BAD_VERSION if payload and payload[0] != PROTOCOL_VERSION
                    else Rejection.MALFORMED)
            return Inbound(None, rejection=kind, detail=str(exc))
        mt, counter = raw.msg_type, raw.counter
        try:
            t = MsgType(mt)
        except ValueError:
            return Inbound(None, counter, mt, rejection=Rejection.UNKNOWN_TYPE,
                           detail=f"unknown message type 0x{mt:02x}")
        if t.from_operator != (self.role is Role.ROBOT):
            return Inbound(None, counter, mt, rejection=Rejection.UNKNOWN_TYPE,
                           detail=f"{t.name} does not travel this way")
        with self._lock:
            return self._open_locked(raw, t)

    def _open_locked(self, raw: RawFrame, t: MsgType) -> Inbound:
        counter = raw.counter
        good = False
        why = ""
        session = self._session_for(t)
        if raw.tag is None:
            why = "no authentication tag"
        elif self._key is None:
            why = "no key to check the tag with"
        elif session is None:
            why = "no session yet (no HELLO_REPLY)"
        else:
            good = hmac.compare_digest(raw.tag, self._tag(session, raw.signed))
            why = "" if good else "authentication failed (wrong key?)"
        if not good and t is not MsgType.ESTOP:
            try:
                unverified: Message | None = decode_body(t, raw.body)
            except ProtocolError:
                unverified = None
            kind = Rejection.UNAUTHENTICATED if raw.tag is None else Rejection.BAD_MAC
            return Inbound(None, counter, int(t), rejection=kind, detail=why,
                           unverified=unverified)
        fresh = False
        if good and t not in _HANDSHAKE:
            fresh = counter > self._floor
            if not fresh and t is not MsgType.ESTOP:
                return Inbound(None, counter, int(t), True, Rejection.REPLAYED,
                               f"counter {counter} is not above {self._floor} "
                               f"(replayed or old)")
            if fresh:
                self._floor = counter
        try:
            msg = decode_body(t, raw.body)
        except ProtocolError as exc:
            return Inbound(None, counter, int(t), good, Rejection.MALFORMED, str(exc),
                           fresh=fresh)
        if isinstance(msg, HelloReply):
            if msg.nonce != self._hello_nonce:
                return Inbound(None, counter, int(t), good, Rejection.REPLAYED,
                               "HELLO_REPLY to another HELLO (replayed or late)")
            self._hello_nonce = None
            if msg.result is HelloResult.OK:
                if msg.session != self._session:
                    # A new daemon session: its counters start over.
                    self._session = msg.session
                    self._floor = 0
                self._sent = max(self._sent, msg.floor)
        return Inbound(msg, counter, int(t), good, fresh=fresh)


# ----------------------------------------------------------------------- the link


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of an :class:`OperatorLink`.

    Parameters
    ----------
    connections, open_failures, disconnects
        Times the port was opened, failed to open, failed while open.
    frames
        Frames with a good CRC.
    corrupted, dropped
        Frames that failed COBS/CRC; overlong or cut-short frames (:mod:`hal.framing`).
    bad_version, malformed, unknown_type, bad_mac, unauthenticated, replayed
        Frames rejected (:class:`Rejection`).
    accepted
        Requests accepted (authenticated, fresh, well-formed; ESTOPs whatever their tag).
    refused
        Accepted requests the daemon refused (NACKed with its reason).
    estops_unauthenticated
        ESTOPs honoured without a good tag or with an old counter.
    hellos
        Handshakes answered.
    acks, nacks, status_replies, telemetry, goal_results
        Messages handed to the port.
    connected
        Whether the port is open now.
    """

    connections: int = 0
    open_failures: int = 0
    disconnects: int = 0
    frames: int = 0
    corrupted: int = 0
    dropped: int = 0
    bad_version: int = 0
    malformed: int = 0
    unknown_type: int = 0
    bad_mac: int = 0
    unauthenticated: int = 0
    replayed: int = 0
    accepted: int = 0
    refused: int = 0
    estops_unauthenticated: int = 0
    hellos: int = 0
    acks: int = 0
    nacks: int = 0
    status_replies: int = 0
    telemetry: int = 0
    goal_results: int = 0
    connected: bool = False

    def to_json(self) -> dict[str, int]:
        """The counters (not ``connected``) by name."""
        return {k: int(getattr(self, k)) for k in self.__dataclass_fields__
                if k != "connected"}


_COUNTERS = tuple(k for k in LinkStats.__dataclass_fields__
                  if k not in ("frames", "corrupted", "dropped", "connected"))


class _LinkLostError(Exception):
    """The open port failed."""


PortOpener = Callable[[str], Any]
"""Opens a URL and returns a pyserial-like port (``read``, ``write``, ``in_waiting``...)."""


def _serial_module() -> Any:
    """pyserial, imported when a link is made (the ``serial`` extra), not with this module."""
    try:
        import serial
    except ImportError as exc:
        raise ImportError(
            "the operator link needs pyserial: install the project's 'serial' extra"
        ) from exc
    return serial


class _HealthSource(Protocol):
    def health(self) -> DriveHealth: ...


class DaemonLike(Protocol):
    """What the link needs of the daemon (see :class:`yamabico.daemon.Daemon`)."""

    @property
    def state(self) -> Mode:
        """Current mode."""
        ...

    @property
    def state_reason(self) -> str:
        """Why the current mode was entered."""
        ...

    @property
    def transitions(self) -> tuple[Transition, ...]:
        """Transitions so far, oldest first."""
        ...

    @property
    def estimate(self) -> Pose:
        """Pose estimate."""
        ...

    @property
    def goal(self) -> Pose | None:
        """Current goal."""
        ...

    @property
    def plan(self) -> Any:
        """The plan being (or last) followed, ``None`` before any."""
        ...

    @property
    def fault_reason(self) -> str | None:
        """Why FAULT or ESTOP."""
        ...

    @property
    def reset_refusal(self) -> str | None:
        """Why the last reset was refused."""
        ...

    @property
    def manual_timeout(self) -> float:
        """How long a manual command holds [s]."""
        ...

    @property
    def speed(self) -> Twist:
        """The motion the last cycle commanded."""
        ...

    @property
    def last_setpoint(self) -> WheelSetpoint | None:
        """The wheel speeds the last cycle commanded."""
        ...

    @property
    def last_feedback(self) -> DriveFeedback | None:
        """The latest wheel feedback."""
        ...

    @property
    def drive(self) -> _HealthSource:
        """The drive (for its health)."""
        ...

    @property
    def clock(self) -> Any:
        """The daemon's clock (``now()`` [s])."""
        ...

    def request_goal(self, goal: Pose) -> None:
        """Ask for a mission."""
        ...

    def manual(self, twist: Twist) -> None:
        """One teleoperation command."""
        ...

    def estop(self, reason: str = ...) -> None:
        """Emergency stop."""
        ...

    async def reset(self) -> bool:
        """Leave FAULT/ESTOP if the cause is gone."""
        ...


def _last_fault(transitions: tuple[Transition, ...]) -> FaultNote | None:
    for tr in reversed(transitions):
        if tr.target in (Mode.FAULT, Mode.ESTOP):
            return FaultNote(tr.t, tr.target.value, tr.reason)
    return None


def status_of(daemon: DaemonLike, *, plan: PlanSummary | None = None,
              link: Mapping[str, int] | None = None) -> RobotStatus:
    """The daemon's state as the protocol reports it.

    Parameters
    ----------
    daemon
        The daemon.
    plan
        The link's record of the latest goal; when ``None`` it is made from the daemon's
        goal and plan alone.
    link
        The link's counters.
    """
    try:
        health = tuple(daemon.drive.health().reasons())
    except Exception as exc:  # a drive that cannot say is itself a health reason
        health = (f"health unavailable: {exc}",)
    goal = daemon.goal
    mode = daemon.state
    transitions = daemon.transitions
    since = transitions[-1].t if transitions else float(daemon.clock.now())
    path = getattr(daemon.plan, "path", None)
    length = None if path is None else float(path.length)
    reversals = None if path is None else int(path.reversals)
    if plan is None and goal is not None:
        plan = PlanSummary(WirePose.from_pose(goal), None, "", length, reversals)
    elif plan is not None:
        plan = PlanSummary(plan.goal, plan.outcome, plan.reason, length, reversals)
    sp = daemon.last_setpoint
    fb = daemon.last_feedback
    speed = daemon.speed
    return RobotStatus(
        t=float(daemon.clock.now()),
        mode=mode.value,
        since=float(since),
        reason=daemon.state_reason,
        pose=WirePose.from_pose(daemon.estimate),
        goal=None if goal is None else WirePose.from_pose(goal),
        v=float(speed.v),
        omega=float(speed.omega),
        wheels=(0.0, 0.0) if sp is None else (float(sp.left), float(sp.right)),
        wheels_measured=(None if fb is None
                         else (float(fb.left.velocity), float(fb.right.velocity))),
        fault=daemon.fault_reason if mode in (Mode.FAULT, Mode.ESTOP) else None,
        last_fault=_last_fault(transitions),
        health=health,
        plan=plan,
        manual_timeout=float(daemon.manual_timeout),
        link=dict(link or {}),
    )


@dataclass
class _GoalWatch:
    """A GOTO whose outcome is still to be reported."""

    ref: int
    goal: WirePose
    mark: Transition | None  # the last transition before the request
    phase: str = "requested"  # -> "planning" -> "following"


class OperatorLink:
    """Serves the operator protocol on a pyserial URL for a daemon.

    Run it next to the daemon in the same event loop::

        link = OperatorLink(url, daemon, key)
        await asyncio.gather(daemon.run(), link.run())

    Parameters
    ----------
    url
        A :func:`serial.serial_for_url` URL; an unknown scheme raises ``ValueError`` here.
    daemon
        The daemon to command.
    key
        The pre-shared key (:func:`load_key`); must not be empty.
    baudrate
        Line speed for real serial ports [baud].
    read_timeout
        Longest a blocking read waits before the reader thread checks for :meth:`stop`
        [s]: bounds how long :meth:`stop` takes.
    write_timeout
        Longest a write may block [s]; a write that takes longer counts as a lost link.
    reconnect_min, reconnect_max
        First and longest wait before reopening the port [s]: ``reconnect_min`` after a
        loss or a first failed open, doubling after each further failed attempt up to
        ``reconnect_max``; a successful open starts the sequence over.
    tick
        Period of the link's own work: goal outcomes, telemetry [s].
    nack_rate
        Most NACKs per second sent for rejected frames (refusals of accepted requests are
        always answered).
    session
        The session id (random by default; tests fix it).
    opener
        Opens the port (default: :func:`serial.serial_for_url` with the options above);
        tests inject fakes.
    """

    def __init__(
        self,
        url: str,
        daemon: DaemonLike,
        key: bytes,
        *,
        baudrate: int = 115200,
        read_timeout: float = 0.1,
        write_timeout: float = 1.0,
        reconnect_min: float = 0.1,
        reconnect_max: float = 5.0,
        tick: float = 0.02,
        nack_rate: float = 20.0,
        session: bytes | None = None,
        opener: PortOpener | None = None,
    ) -> None:
        for name, value in (("read_timeout", read_timeout), ("write_timeout", write_timeout),
                            ("reconnect_min", reconnect_min),
                            ("reconnect_max", reconnect_max), ("tick", tick),
                            ("nack_rate", nack_rate)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"OperatorLink {name} must be a positive number, got {value!r}")
        if reconnect_max < reconnect_min:
            raise ValueError("OperatorLink reconnect_max must be >= reconnect_min")
        if not key:
            raise ValueError("OperatorLink needs a non-empty key")
        if opener is None:
            # Resolve the URL now, without opening: a typo in the scheme is a start-up
            # error, not a reconnect loop.
            _serial_module().serial_for_url(url, do_not_open=True)
        self.url = url
        self.daemon = daemon
        self.codec = LinkCodec(bytes(key), Role.ROBOT, session=session)
        self.baudrate = int(baudrate)
        self.read_timeout = float(read_timeout)
        self.write_timeout = float(write_timeout)
        self.reconnect_min = float(reconnect_min)
        self.reconnect_max = float(reconnect_max)
        self.tick = float(tick)
        self.nack_rate = float(nack_rate)
        self._opener = opener if opener is not None else self._open_serial
        self._stopping = asyncio.Event()
        self._stop_requested = False
        self._counts: dict[str, int] = dict.fromkeys(_COUNTERS, 0)
        self._decoder = FrameDecoder(MAX_PAYLOAD)
        self._port: Any = None
        self._write_lock = asyncio.Lock()
        self._telemetry_period: float | None = None
        self._telemetry_due = 0.0
        self._watch: _GoalWatch | None = None
        self._plan: PlanSummary | None = None
        self._nack_tokens = self.nack_rate
        self._nack_time = time.monotonic()
        self.last_error: str | None = None

    # ------------------------------------------------------------------ public API

    def stats(self) -> LinkStats:
        """The counters so far."""
        fc = self._decoder.counters
        return LinkStats(**self._counts, frames=fc.frames, corrupted=fc.corrupted,
                         dropped=fc.dropped, connected=self._port is not None)

    @property
    def connected(self) -> bool:
        """Whether the port is open."""
        return self._port is not None

    @property
    def plan_summary(self) -> PlanSummary | None:
        """The latest goal that came over the link and what became of it."""
        return self._plan

    def stop(self) -> None:
        """Make :meth:`run` close the port and return (within about ``read_timeout``).

        Call it from the event loop's thread (e.g. a signal handler installed with
        ``loop.add_signal_handler``), like every other method.
        """
        self._stop_requested = True
        self._stopping.set()
        port = self._port
        if port is not None:
            # Real serial ports can abort a blocking read; sockets just time out.
            with contextlib.suppress(Exception):
                port.cancel_read()

    async def run(self) -> None:
        """Open the port and serve the protocol until :meth:`stop`.

        Reopens the port with back-off whenever it cannot be opened or fails.
        """
        reader = concurrent.futures.ThreadPoolExecutor(1, "yamabico-operator-read")
        writer = concurrent.futures.ThreadPoolExecutor(1, "yamabico-operator-write")
        loop = asyncio.get_running_loop()
        backoff = self.reconnect_min
        try:
            while not self._stop_requested:
                try:
                    port = await loop.run_in_executor(writer, self._opener, self.url)
                except Exception as exc:
                    self._counts["open_failures"] += 1
                    self._note_error(f"cannot open {self.url}: {exc}")
                    await self._wait(backoff)
                    backoff = min(2.0 * backoff, self.reconnect_max)
                    continue
                backoff = self.reconnect_min
                self._counts["connections"] += 1
                self._port = port
                self._decoder.reset()
                self._telemetry_period = None
                self.last_error = None
                _log.info("operator link open on %s", self.url)
                try:
                    await self._serve(port, reader, writer)
                except _LinkLostError as exc:
                    self._counts["disconnects"] += 1
                    self._note_error(f"operator link on {self.url} lost: {exc}")
                finally:
                    self._port = None
                    await loop.run_in_executor(writer, _close_quietly, port)
                    self._link_lost()
                if not self._stop_requested:
                    await self._wait(backoff)
                    backoff = min(2.0 * backoff, self.reconnect_max)
        finally:
            self._port = None
            # Ready for another run().
            self._stop_requested = False
            self._stopping.clear()
            reader.shutdown(wait=False, cancel_futures=True)
            writer.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ internals

    def _open_serial(self, url: str) -> Any:
        return _serial_module().serial_for_url(
            url, baudrate=self.baudrate, timeout=self.read_timeout,
            write_timeout=self.write_timeout,
        )

    def _note_error(self, text: str) -> None:
        # One log line per change of cause: a robot without its radio retries for hours.
        if text != self.last_error:
            _log.warning("%s", text)
        self.last_error = text

    async def _wait(self, dt: float) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._stopping.wait(), dt)

    def _link_lost(self) -> None:
        """A lost link stops a teleoperated robot now (the timeout would, later)."""
        d = self.daemon
        if d.state is not Mode.MANUAL:
            return
        try:
            d.manual(Twist(0.0, 0.0))
        except Exception as exc:
            _log.error("could not stop the teleoperated robot: %s", exc)
        else:
            _log.warning("operator link closed in MANUAL: commanded zero")

    def _read_chunk(self, port: Any) -> bytes:
        """Block until some bytes arrive or ``read_timeout`` passes (worker thread)."""
        try:
            data = bytes(port.read(1))
            if data:
                more = int(port.in_waiting)
                while more and len(data) < 65536:
                    data += bytes(port.read(more))
                    more = int(port.in_waiting)
        except Exception as exc:
            raise _LinkLostError(str(exc) or type(exc).__name__) from exc
        return data

    def _write_blocking(self, port: Any, data: bytes) -> None:
        try:
            port.write(data)
            port.flush()
        except Exception as exc:
            raise _LinkLostError(f"write failed: {exc}") from exc

    async def _send(self, port: Any, writer: concurrent.futures.Executor,
                    msg: RobotMessage) -> None:
        try:
            out = self.codec.seal(msg)
        except ValueError as exc:  # a message too long for a frame: a bug, not a lost link
            _log.error("cannot send %s: %s", msg.TYPE.name, exc)
            return
        loop = asyncio.get_running_loop()
        async with self._write_lock:
            await loop.run_in_executor(writer, self._write_blocking, port, out.data)
        name = {Ack: "acks", Nack: "nacks", StatusReply: "status_replies",
                TelemetrySample: "telemetry", GoalResult: "goal_results"}.get(type(msg))
        if name is not None:
            # Counted as handed to the port: a failed write loses the link anyway.
            self._counts[name] += 1

    async def _serve(self, port: Any, reader: concurrent.futures.Executor,
                     writer: concurrent.futures.Executor) -> None:
        loop = asyncio.get_running_loop()
        ticker = loop.create_task(self._ticker(port, writer))
        pending: asyncio.Future[bytes] | None = None
        try:
            while not self._stop_requested:
                pending = loop.run_in_executor(reader, self._read_chunk, port)
                # Wait for bytes, or for the ticker to find the port dead.
                waits: set[asyncio.Future[Any]] = {pending, ticker}
                await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
                if ticker.done():
                    pending_done, pending = pending, None
                    await _drain(pending_done)
                    ticker.result()  # raises _LinkLostError
                    raise _LinkLostError("the link's ticker ended")
                data, pending = pending.result(), None
                for payload in self._decoder.feed(data):
                    await self._handle(port, writer, payload)
        finally:
            ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError, _LinkLostError):
                await ticker
            if pending is not None:
                # The reader thread returns within read_timeout; close only after it did.
                await _drain(pending)

    async def _ticker(self, port: Any, writer: concurrent.futures.Executor) -> None:
        while True:
            await asyncio.sleep(self.tick)
            for result in self._watch_goal():
                await self._send(port, writer, result)
            period = self._telemetry_period
            now = time.monotonic()
            if period is not None and now >= self._telemetry_due:
                # Stay on the rate's grid; after a stall, resume from now.
                self._telemetry_due = max(self._telemetry_due + period, now)
                try:
                    sample = self._sample()
                except Exception as exc:
                    _log.error("telemetry sample failed: %s", exc)
                    continue
                await self._send(port, writer, sample)

    def _sample(self) -> TelemetrySample:
        d = self.daemon
        sp = d.last_setpoint
        speed = d.speed
        return TelemetrySample(
            float(d.clock.now()), d.state.value, WirePose.from_pose(d.estimate),
            float(speed.v), float(speed.omega),
            0.0 if sp is None else float(sp.left), 0.0 if sp is None else float(sp.right))

    def _status(self) -> RobotStatus:
        return status_of(self.daemon, plan=self._plan, link=self.stats().to_json())

    # ------------------------------------------------------------------ goals

    def _start_watch(self, ref: int, goal: WirePose,
                     mark: Transition | None) -> list[GoalResult]:
        """Watch the goal of request ``ref`` from the transitions after ``mark``."""
        out: list[GoalResult] = []
        old = self._watch
        if old is not None:
            out.append(GoalResult(old.ref, GoalOutcome.SUPERSEDED,
                                  f"superseded by the goal of request {ref}"))
        self._watch = _GoalWatch(ref, goal, mark)
        self._plan = PlanSummary(goal, None, "planning")
        return out

    def _watch_goal(self) -> list[GoalResult]:
        w = self._watch
        if w is None:
            return []
        trs = self.daemon.transitions
        new: list[Transition] = []
        for tr in reversed(trs):
            if tr is w.mark:
                break
            new.append(tr)
        new.reverse()
        out: list[GoalResult] = []
        for tr in new:
            w.mark = tr
            outcome: GoalOutcome | None = None
            if w.phase == "requested":
                if tr.target is Mode.PLANNING:
                    w.phase = "planning"
                else:
                    outcome = GoalOutcome.INTERRUPTED
            elif w.phase == "planning":
                if tr.target is Mode.FOLLOWING:
                    w.phase = "following"
                    out.append(self._result(w, GoalOutcome.PLANNED, tr.reason))
                elif tr.target is Mode.IDLE:
                    outcome = GoalOutcome.FAILED
                elif tr.target is not Mode.PLANNING:
                    outcome = GoalOutcome.INTERRUPTED
            elif tr.target is Mode.ARRIVED:
                outcome = GoalOutcome.ARRIVED
            elif tr.target is Mode.PLANNING:
                w.phase = "planning"  # replanned on the way
            else:
                outcome = GoalOutcome.INTERRUPTED
            if outcome is not None:
                out.append(self._result(w, outcome,
                                        f"{tr.source.value} -> {tr.target.value}: {tr.reason}"))
                self._watch = None
                break
        return out

    def _result(self, w: _GoalWatch, outcome: GoalOutcome, reason: str) -> GoalResult:
        self._plan = PlanSummary(w.goal, outcome.value, reason)
        return GoalResult(w.ref, outcome, reason)

    # ------------------------------------------------------------------ requests

    def _may_nack(self) -> bool:
        now = time.monotonic()
        self._nack_tokens = min(self.nack_rate,
                                self._nack_tokens + (now - self._nack_time) * self.nack_rate)
        self._nack_time = now
        if self._nack_tokens < 1.0:
            return False
        self._nack_tokens -= 1.0
        return True

    async def _handle(self, port: Any, writer: concurrent.futures.Executor,
                      payload: bytes) -> None:
        inb = self.codec.open(payload)
        if inb.rejection is not None:
            self._counts[inb.rejection.value] += 1
            _log.debug("operator frame rejected (%s): %s", inb.rejection.value, inb.detail)
            if inb.msg_type is None or not self._may_nack():
                return
            if isinstance(inb.unverified, Hello) and inb.rejection is Rejection.BAD_MAC:
                # The tool cannot verify this either; it only tells it why nothing works.
                await self._send(port, writer, HelloReply(
                    inb.unverified.nonce, HelloResult.AUTHENTICATION_FAILED,
                    PROTOCOL_VERSION, _ZERO_SESSION, 0))
                return
            with contextlib.suppress(ValueError):
                rt = MsgType(inb.msg_type)
                if rt.from_operator:
                    await self._send(port, writer, Nack(inb.counter, rt,
                                                        f"rejected: {inb.detail}"))
            return
        msg = inb.message
        assert msg is not None
        if isinstance(msg, Hello):
            self._counts["hellos"] += 1
            ok = msg.min_version <= PROTOCOL_VERSION <= msg.max_version
            session = self.codec.session
            assert session is not None
            await self._send(port, writer, HelloReply(
                msg.nonce, HelloResult.OK if ok else HelloResult.UNSUPPORTED_VERSION,
                PROTOCOL_VERSION, session, self.codec.floor))
            return
        self._counts["accepted"] += 1
        if isinstance(msg, Estop) and not (inb.authenticated and inb.fresh):
            self._counts["estops_unauthenticated"] += 1
        # The goal's watch starts from the transitions before the request: the daemon may
        # take the goal (and even fail it) while the ACK is being sent.
        trs = self.daemon.transitions
        mark = trs[-1] if trs else None
        reply = await self._execute(inb.counter, msg, inb.authenticated)
        if isinstance(reply, Nack):
            self._counts["refused"] += 1
        await self._send(port, writer, reply)
        if isinstance(msg, Goto) and isinstance(reply, Ack):
            for result in self._start_watch(inb.counter, msg.pose, mark):
                await self._send(port, writer, result)

    async def _execute(self, ref: int, msg: Message, authenticated: bool) -> RobotMessage:
        d = self.daemon
        t = msg.TYPE
        try:
            if isinstance(msg, Estop):
                d.estop("emergency stop from the operator link"
                        + ("" if authenticated else " (unauthenticated)"))
            elif isinstance(msg, Drive):
                d.manual(msg.twist())
            elif isinstance(msg, Stop):
                if d.state not in (Mode.FAULT, Mode.ESTOP):  # there the wheels are at zero
                    d.manual(Twist(0.0, 0.0))
            elif isinstance(msg, Goto):
                d.request_goal(msg.pose.to_pose())
            elif isinstance(msg, Reset):
                if not await d.reset():
                    return Nack(ref, t, d.reset_refusal or "reset refused")
            elif isinstance(msg, StatusRequest):
                return StatusReply(ref, self._status())
            elif isinstance(msg, Subscribe):
                self._telemetry_period = 1.0 / msg.rate_hz
                self._telemetry_due = time.monotonic()
            elif isinstance(msg, Unsubscribe):
                self._telemetry_period = None
            else:
                return Nack(ref, t, f"{t.name} is not a request")
        except (YamabicoError, ValueError) as exc:
            return Nack(ref, t, str(exc) or type(exc).__name__)
        except Exception as exc:
            # The daemon must survive whatever an operator sends; this is a bug, logged.
            _log.exception("operator request %r failed", msg)
            return Nack(ref, t, f"internal error: {exc!r}")
        return Ack(ref, t)


async def _drain(fut: asyncio.Future[Any]) -> None:
    with contextlib.suppress(Exception, asyncio.CancelledError):
        await fut


def _close_quietly(port: Any) -> None:
    with contextlib.suppress(Exception):
        port.close()
