"""Compact records on a byte stream: what the loop's process sends the recorder's process.

The control loop's process hands each cycle's record to a recorder or live server running
in a process of its own (:mod:`yamabico.recording.process`). What crosses is a stream of
frames, each a header (payload length, kind) and a payload; making one costs the loop a
few ``struct`` packs, never a dict, a JSON document or a message of the record model.

Kinds:

- ``SPEC``: the worker's set-up (pickled), the stream's first frame;
- ``CYCLE``: one record, struct-packed: log time [ns], the daemon's clock [s], which
  optional poses are present, the estimate, reference, true and odometry poses
  (x [m], y [m], theta [rad]), the commanded and measured wheel speeds [m/s], the
  correction (dx [m], dy [m], dtheta [rad]), then the sonar ranges [m] with a mask of
  those that are valid (``None`` in the record);
- ``STATE``: the mode and its reason (UTF-8), sent before the first record that has them;
- ``PLAN``: the plan (pickled), sent before the first record that follows it;
- ``LOG`` and ``OPERATOR``: a log line and an operator event with their times (pickled:
  they are rare and come from any thread);
- ``FLUSH``: a token the worker answers once everything before it is written.

A record's mode, reason and plan ride in the frames before it, so :class:`CycleDecoder`
keeps the latest of each: the stream must be decoded in order and without gaps, which is
why :class:`RecordEncoder` makes a record and any ``STATE``/``PLAN`` it needs one unit, sent
whole or dropped whole.
"""

from __future__ import annotations

import enum
import math
import pickle
import struct
from dataclasses import dataclass
from typing import Any, TypeVar

from planner.geometry import Pose
from yamabico.recording.model import LogEntry
from yamabico.telemetry import Delta, OperatorEvent, TelemetryRecord, WheelSpeeds

__all__ = [
    "HEADER",
    "MAX_SONARS",
    "CycleDecoder",
    "Frame",
    "FrameReader",
    "Kind",
    "LogFrame",
    "OperatorFrame",
    "RecordEncoder",
    "frame",
]


class Kind(enum.IntEnum):
    """What a frame carries (module docstring)."""

    SPEC = 1
    CYCLE = 2
    STATE = 3
    PLAN = 4
    LOG = 5
    OPERATOR = 6
    FLUSH = 7


#: A frame's header: payload length [bytes], kind.
HEADER = struct.Struct("<IB")
#: Most transducers a record may carry (the width of the validity mask).
MAX_SONARS = 64
# log time, t, presence flags; est, ref, true, odom; v_cmd, v_meas; correction; n sonars,
# their validity mask.
_CYCLE = struct.Struct("<qdB" + "d" * 12 + "d" * 4 + "d" * 3 + "BQ")
_REF, _TRUE, _ODOM, _CORR = 1, 2, 4, 8
_FLUSH = struct.Struct("<Q")
_NAN3 = (math.nan, math.nan, math.nan)


def frame(kind: Kind, payload: bytes) -> bytes:
    """One frame: header and payload."""
    return HEADER.pack(len(payload), kind) + payload


@dataclass(frozen=True, slots=True)
class Frame:
    """A frame read back: its kind and payload."""

    kind: Kind
    payload: bytes


@dataclass(frozen=True, slots=True)
class LogFrame:
    """A log line and its log time [ns]."""

    log_time: int
    entry: LogEntry


@dataclass(frozen=True, slots=True)
class OperatorFrame:
    """An operator event, its log time [ns] and the daemon's clock [s] when it came."""

    log_time: int
    monotonic: float
    event: OperatorEvent


class RecordEncoder:
    """Packs records into frames (the loop's side; one encoder per stream, in order).

    Parameters
    ----------
    sonars
        The transducers a record carries at most (at most :data:`MAX_SONARS`).
    """

    def __init__(self, sonars: int) -> None:
        if not 0 <= sonars <= MAX_SONARS:
            raise ValueError(f"a record carries 0..{MAX_SONARS} sonar ranges, got {sonars}")
        self._sonars = sonars
        self._ranges = [struct.Struct(f"<{n}d") for n in range(sonars + 1)]
        self._state: tuple[str, str] | None = None
        self._plan: Any = None

    def cycle(self, log_time: int, rec: TelemetryRecord) -> bytes:
        """The unit of one record: any ``STATE`` and ``PLAN`` frames it needs, then its own.

        Call :meth:`sent` once the unit is on its way; until then the next unit repeats the
        state and plan.
        """
        out = b""
        state = (rec.mode, rec.reason)
        if state != self._state:
            out += frame(Kind.STATE, f"{rec.mode}\0{rec.reason}".encode())
        if rec.plan is not None and rec.plan is not self._plan:
            out += frame(Kind.PLAN, pickle.dumps(rec.plan, pickle.HIGHEST_PROTOCOL))
        flags = 0
        ref = rec.ref
        true = rec.true
        odom = rec.odom
        corr = rec.correction
        if ref is not None:
            flags |= _REF
        if true is not None:
            flags |= _TRUE
        if odom is not None:
            flags |= _ODOM
        if corr is not None:
            flags |= _CORR
        sonar = rec.sonar[:self._sonars]
        mask = 0
        ranges = []
        for i, r in enumerate(sonar):
            if r is None:
                ranges.append(0.0)
            else:
                mask |= 1 << i
                ranges.append(r)
        est = rec.est
        c, m = rec.v_cmd, rec.v_meas
        body = _CYCLE.pack(
            log_time, rec.t, flags, est.x, est.y, est.theta,
            *((ref.x, ref.y, ref.theta) if ref is not None else _NAN3),
            *((true.x, true.y, true.theta) if true is not None else _NAN3),
            *((odom.x, odom.y, odom.theta) if odom is not None else _NAN3),
            c.left, c.right, m.left, m.right,
            *((corr.dx, corr.dy, corr.dtheta) if corr is not None else _NAN3),
            len(sonar), mask) + self._ranges[len(sonar)].pack(*ranges)
        return out + HEADER.pack(len(body), Kind.CYCLE) + body

    def sent(self, rec: TelemetryRecord) -> None:
        """Note that the unit of ``rec`` went out: its state and plan need not be sent again."""
        self._state = (rec.mode, rec.reason)
        if rec.plan is not None:
            self._plan = rec.plan

    @staticmethod
    def log(log_time: int, entry: LogEntry) -> bytes:
        """The frame of a log line."""
        return frame(Kind.LOG, pickle.dumps(LogFrame(log_time, entry)))

    @staticmethod
    def operator(log_time: int, monotonic: float, event: OperatorEvent) -> bytes:
        """The frame of an operator event."""
        return frame(Kind.OPERATOR, pickle.dumps(OperatorFrame(log_time, monotonic, event)))

    @staticmethod
    def flush(token: int) -> bytes:
        """The frame of a flush request."""
        return frame(Kind.FLUSH, _FLUSH.pack(token))


class FrameReader:
    """Cuts a byte stream into frames (the worker's side).

    Parameters
    ----------
    max_payload
        Largest payload accepted [bytes]; a larger length means a corrupt stream.
    """

    def __init__(self, max_payload: int = 1 << 30) -> None:
        self._buf = bytearray()
        self._max = max_payload

    def feed(self, data: bytes) -> list[Frame]:
        """The frames completed by ``data``.

        Raises
        ------
        ValueError
            For an unknown kind or a length beyond ``max_payload``.
        """
        buf = self._buf
        buf += data
        out: list[Frame] = []
        pos = 0
        while len(buf) - pos >= HEADER.size:
            n, kind = HEADER.unpack_from(buf, pos)
            if n > self._max:
                raise ValueError(f"a frame of {n} bytes: the stream is corrupt")
            end = pos + HEADER.size + n
            if end > len(buf):
                break
            out.append(Frame(Kind(kind), bytes(buf[pos + HEADER.size:end])))
            pos = end
        del buf[:pos]
        return out

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame held [bytes]."""
        return len(self._buf)


class CycleDecoder:
    """Turns ``CYCLE``, ``STATE`` and ``PLAN`` frames back into records (in stream order)."""

    def __init__(self) -> None:
        self._mode = ""
        self._reason = ""
        self._plan: Any = None

    def state(self, payload: bytes) -> None:
        """Take a ``STATE`` frame: the mode and reason of the records that follow."""
        self._mode, _, self._reason = payload.decode().partition("\0")

    def plan(self, payload: bytes) -> None:
        """Take a ``PLAN`` frame: the plan of the records that follow."""
        self._plan = pickle.loads(payload)

    def cycle(self, payload: bytes) -> tuple[int, TelemetryRecord]:
        """A ``CYCLE`` frame's log time [ns] and record."""
        v = _CYCLE.unpack_from(payload)
        log_time, t, flags = v[0], v[1], v[2]
        n, mask = v[-2], v[-1]
        ranges = struct.unpack_from(f"<{n}d", payload, _CYCLE.size)

        def pose(i: int) -> Pose:
            return Pose(v[i], v[i + 1], v[i + 2])

        return log_time, TelemetryRecord(
            t=t, mode=self._mode,
            ref=pose(6) if flags & _REF else None,
            est=pose(3),
            true=pose(9) if flags & _TRUE else None,
            v_cmd=WheelSpeeds(v[15], v[16]), v_meas=WheelSpeeds(v[17], v[18]),
            sonar=tuple(r if mask >> i & 1 else None for i, r in enumerate(ranges)),
            correction=Delta(v[19], v[20], v[21]) if flags & _CORR else None,
            odom=pose(12) if flags & _ODOM else None,
            reason=self._reason, plan=self._plan)


_F = TypeVar("_F")


def _unpickled(payload: bytes, kind: type[_F], frame: str) -> _F:
    """The ``kind`` object a ``frame`` frame's payload holds (ValueError for another)."""
    obj = pickle.loads(payload)
    if not isinstance(obj, kind):
        raise ValueError(f"{frame} frame holds a {type(obj).__name__}")
    return obj


def unpickle_log(payload: bytes) -> LogFrame:
    """A ``LOG`` frame's line.

    Raises
    ------
    ValueError
        When the payload is not a log line.
    """
    return _unpickled(payload, LogFrame, "a LOG")


def unpickle_operator(payload: bytes) -> OperatorFrame:
    """An ``OPERATOR`` frame's event.

    Raises
    ------
    ValueError
        When the payload is not an operator event.
    """
    return _unpickled(payload, OperatorFrame, "an OPERATOR")


def flush_token(payload: bytes) -> int:
    """A ``FLUSH`` frame's token."""
    token: int = _FLUSH.unpack(payload)[0]
    return token
