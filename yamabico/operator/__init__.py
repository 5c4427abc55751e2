"""The operator link: authenticated binary frames between the daemon and an operator's tool.

The daemon takes ``--operator-port URL``, any :func:`serial.serial_for_url` URL (a device
such as ``/dev/ttyUSB1`` on a radio modem, ``socket://host:port``, ``loop://``).
:class:`OperatorLink` serves this protocol on it for a :class:`~yamabico.daemon.Daemon`;
``yamabico teleop`` (``tools/cmd_teleop.py``) is the tool on the other end. Both ends share
the codec (:class:`LinkCodec`).

Modules
-------
- :mod:`yamabico.operator.messages`: the messages as dataclasses, with their checks, and
  the status object's JSON form;
- :mod:`yamabico.operator.codec`: bodies, frames, authentication and replay
  (:class:`LinkCodec`), and the pre-shared key (:func:`load_key`);
- :mod:`yamabico.operator.status`: what the link needs of the daemon (:class:`DaemonLike`)
  and the daemon's state as a status (:func:`status_of`);
- :mod:`yamabico.operator.intake`: frames cut from the port's bytes at a bounded cost
  (:class:`FrameIntake`);
- :mod:`yamabico.operator.link`: the serial server (:class:`OperatorLink`).

Every public name of these modules can be imported from this package.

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

Floods cost the daemon a bounded share of a core: frames are checked only as fast as a
token bucket allows (``check_rate`` a second, 500 by default, and ``check_burst``, 200, at
once), and every accepted frame gives its token back, so only rejected traffic is
rate-limited; frames beyond the budget are counted (``shed``) without being checked one by
one, and searched for ESTOP in bulk (:mod:`yamabico.operator.intake`), so an ESTOP gets
through any flood. An operator's own DRIVEs may be shed while a flood is on: the keep-alive
then lapses and the robot stops, which is what a lost link does too.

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
Writes block, so they run in a worker thread. A port with a file descriptor (a serial
device, a pty, a socket) is read from the event loop's own thread: the loop is told when
it is readable, reads what is there without blocking, and checks at most ``BATCH_FRAMES``
(16) frames per batch before it yields, so no other thread holds the interpreter's lock
when the control loop's deadline comes. Other ports (tests' fakes) are read, cut and
checked in a reader thread. Either way, after a read that had to shed the reader rests
``shed_pause`` (2 ms), so a flood cannot keep a core busy. The daemon is only ever called
from the event loop's thread. The link's own timing (telemetry rate, back-off, goal
watching) is the event loop's, i.e. wall time; the status's ``"t"`` is the daemon's clock.
"""

from __future__ import annotations

from yamabico.operator.codec import (
    HEADER_SIZE,
    KEY_ENV,
    Inbound,
    LinkCodec,
    OperatorKeyError,
    Outbound,
    RawFrame,
    Rejection,
    Role,
    decode_body,
    encode_body,
    load_key,
    split_payload,
)
from yamabico.operator.intake import (
    ESTOP_FRAME_SIZES,
    EstopsFound,
    FrameIntake,
    IntakeBatch,
    IntakeCounters,
    find_estops,
)
from yamabico.operator.link import (
    LinkStats,
    OperatorLink,
    PortOpener,
)
from yamabico.operator.messages import (
    FLAG_AUTH,
    MAX_PAYLOAD,
    MAX_TELEMETRY_HZ,
    MAX_TEXT,
    MODES,
    NONCE_SIZE,
    PROTOCOL_VERSION,
    SESSION_SIZE,
    TAG_SIZE,
    Ack,
    Drive,
    Estop,
    FaultNote,
    GoalOutcome,
    GoalResult,
    Goto,
    Hello,
    HelloReply,
    HelloResult,
    Message,
    MsgType,
    Nack,
    PlanSummary,
    ProtocolError,
    Request,
    Reset,
    RobotMessage,
    RobotStatus,
    StatusReply,
    StatusRequest,
    Stop,
    Subscribe,
    TelemetrySample,
    Unsubscribe,
    WirePose,
)
from yamabico.operator.status import (
    DaemonLike,
    status_of,
)

__all__ = [
    "ESTOP_FRAME_SIZES",
    "FLAG_AUTH",
    "HEADER_SIZE",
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
    "EstopsFound",
    "FaultNote",
    "FrameIntake",
    "GoalOutcome",
    "GoalResult",
    "Goto",
    "Hello",
    "HelloReply",
    "HelloResult",
    "Inbound",
    "IntakeBatch",
    "IntakeCounters",
    "LinkCodec",
    "LinkStats",
    "Message",
    "MsgType",
    "Nack",
    "OperatorKeyError",
    "OperatorLink",
    "Outbound",
    "PlanSummary",
    "PortOpener",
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
    "find_estops",
    "load_key",
    "split_payload",
    "status_of",
]
