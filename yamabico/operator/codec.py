"""The operator protocol's codec: bodies, frames, authentication, replay and the key.

:func:`encode_body` and :func:`decode_body` turn messages into bodies and back;
:func:`split_payload` cuts a frame's payload into header, body and tag; a
:class:`LinkCodec` is one end of the link (its key, the session, its counters): it seals
outgoing messages and opens incoming ones, rejecting what fails the MAC or replays an old
counter (see :mod:`yamabico.operator`, "Authentication and replay"). :func:`load_key`
reads the pre-shared key.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import json
import os
import secrets
import stat
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.framing import encode_frame
from yamabico.errors import YamabicoError
from yamabico.operator.messages import (
    FLAG_AUTH,
    MAX_PAYLOAD,
    MODES,
    NONCE_SIZE,
    PROTOCOL_VERSION,
    SESSION_SIZE,
    TAG_SIZE,
    Ack,
    Drive,
    Estop,
    GoalOutcome,
    GoalResult,
    Goto,
    Hello,
    HelloReply,
    HelloResult,
    Message,
    MsgType,
    Nack,
    ProtocolError,
    Reset,
    RobotStatus,
    StatusReply,
    StatusRequest,
    Stop,
    Subscribe,
    TelemetrySample,
    Unsubscribe,
    WirePose,
)

__all__ = [
    "HEADER_SIZE",
    "KEY_ENV",
    "Inbound",
    "LinkCodec",
    "OperatorKeyError",
    "Outbound",
    "RawFrame",
    "Rejection",
    "Role",
    "decode_body",
    "encode_body",
    "load_key",
    "split_payload",
]

#: Environment variable holding the pre-shared key.
KEY_ENV = "YAMABICO_OPERATOR_KEY"

_HEADER = struct.Struct(">BBBQ")
#: Bytes of a payload's header: version, type, flags, counter.
HEADER_SIZE = _HEADER.size
_ZERO_SESSION = bytes(SESSION_SIZE)
_HANDSHAKE = frozenset({MsgType.HELLO, MsgType.HELLO_REPLY})
_OUTCOMES: tuple[GoalOutcome, ...] = tuple(GoalOutcome)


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
