"""The operator protocol's messages: dataclasses that check what they hold.

Every message of :mod:`yamabico.operator` (the protocol's documentation) is a frozen
dataclass with its type code in ``TYPE``; a constructor refuses what the protocol cannot
carry (NaN, out-of-range counters and rates, unknown enum codes) with ``ValueError``, and
texts are cut to :data:`MAX_TEXT` bytes. The status object (:class:`RobotStatus`) also has
its JSON form here; bodies and frames are :mod:`yamabico.operator.codec`'s.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from planner.geometry import Pose
from yamabico.errors import YamabicoError
from yamabico.states import Mode
from yamabico.tracking import Twist

__all__ = [
    "FLAG_AUTH",
    "MAX_PAYLOAD",
    "MAX_TELEMETRY_HZ",
    "MAX_TEXT",
    "MODES",
    "NONCE_SIZE",
    "PROTOCOL_VERSION",
    "SESSION_SIZE",
    "TAG_SIZE",
    "Ack",
    "Drive",
    "Estop",
    "FaultNote",
    "GoalOutcome",
    "GoalResult",
    "Goto",
    "Hello",
    "HelloReply",
    "HelloResult",
    "Message",
    "MsgType",
    "Nack",
    "PlanSummary",
    "ProtocolError",
    "Request",
    "Reset",
    "RobotMessage",
    "RobotStatus",
    "StatusReply",
    "StatusRequest",
    "Stop",
    "Subscribe",
    "TelemetrySample",
    "Unsubscribe",
    "WirePose",
]

#: Version of the protocol this package speaks.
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
#: Modes by their TELEMETRY code.
MODES: tuple[str, ...] = tuple(m.value for m in Mode)

_U64_MAX = 2**64 - 1


class ProtocolError(YamabicoError):
    """Bytes that are not a valid message, with the reason in words."""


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
