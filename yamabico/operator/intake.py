"""The operator link's intake: frames cut from the port's bytes at a bounded cost.

Checking a frame (COBS, CRC, then the HMAC and the body in
:meth:`~yamabico.operator.codec.LinkCodec.open`) costs tens of microseconds of Python; a
port flooded with well-framed garbage carries hundreds of thousands of frames a second. So
the intake checks frames only as fast as a token bucket allows (``check_rate`` frames a
second, ``check_burst`` at once), and every frame the link accepts gives its token back:
only rejected traffic (wrong or missing tags, corruption) drains the bucket, and an
operator's own frames pass as long as no flood is on. Beyond the budget, frames are shed
without being looked at one by one: they are counted by their delimiters (C code, not a
loop per frame), and searched for ESTOP in bulk.

Finding ESTOP in a flood: the link honours an ESTOP whatever its tag and counter, so an
ESTOP frame is any frame whose payload the codec accepts as one: the header (version
:data:`~yamabico.operator.messages.PROTOCOL_VERSION`, type ESTOP, flags 0 or
:data:`~yamabico.operator.messages.FLAG_AUTH`, any counter), no body, the tag when the
flag says so, and a good CRC. Those payloads have two lengths, so their frames
(``COBS(payload + CRC) + 0x00``) have two, and the search takes every frame of the bytes
not checked one by one, picks those of an ESTOP's length, and decodes (COBS) and checks
(header, CRC) all of them at once as rows of a numpy array: five array operations per
byte of an ESTOP's frame, whatever the number of candidates. Nothing is capped, so no
flood, of ESTOP look-alikes or anything else, can hide an ESTOP. The bound on a batch's
search, an ESTOP-only flood included: O(its bytes) of C and numpy work (one pass to find
the delimiters, one row of 15 or 47 bytes per candidate) in at most about 600 numpy calls
(five per byte of the two frame lengths, and a few more), whatever the number of frames;
``python -m tools.bench daemon`` times it.

Every ESTOP is reported by the :meth:`FrameIntake.feed` that completes it: checked within
the budget (among the payloads, in order), or found among the frames shed, or found among
the whole frames left for the next call by ``max_frames``; these last are reported at once
(stop first) and checked again, in order, when their turn comes. A batch carries the first
ESTOP it found and how many it found (the daemon needs one: they all mean the same).

The intake is used by one thread (the link's reader); its counters may be read from any.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hal.framing import CRC_SIZE, DELIMITER, FrameDecoder
from yamabico.operator.codec import HEADER_SIZE
from yamabico.operator.messages import FLAG_AUTH, PROTOCOL_VERSION, TAG_SIZE, MsgType

__all__ = ["ESTOP_FRAME_SIZES", "EstopsFound", "FrameIntake", "IntakeBatch",
           "IntakeCounters", "find_estops"]

_U8 = npt.NDArray[np.uint8]

#: The flags byte of an ESTOP payload -> the length of its frame without the delimiter
#: [bytes]: COBS adds one code byte to a payload (plus CRC) under 254 bytes.
ESTOP_FRAME_SIZES: dict[int, int] = {
    0: HEADER_SIZE + CRC_SIZE + 1,
    FLAG_AUTH: HEADER_SIZE + TAG_SIZE + CRC_SIZE + 1,
}


def _crc_table() -> npt.NDArray[np.uint16]:
    # CRC16 XMODEM (hal.framing.crc16) one byte at a time: crc' = crc << 8 ^ T[crc >> 8 ^ b].
    table = np.zeros(256, np.uint16)
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else c << 1
        table[i] = c & 0xFFFF
    return table


_CRC_TABLE = _crc_table()


@dataclass(frozen=True, slots=True)
class EstopsFound:
    """What :func:`find_estops` found.

    Parameters
    ----------
    count
        ESTOP frames found.
    first
        The payload of the first of them (``None`` when none was).
    """

    count: int = 0
    first: bytes | None = None


def find_estops(frames: bytes) -> EstopsFound:
    """The ESTOP frames (module docstring) among whole frames, checked all at once.

    Parameters
    ----------
    frames
        Bytes that start where a frame starts and end with a delimiter (or are empty).

    Returns
    -------
    EstopsFound
        How many frames are ESTOPs, and the first one's payload.
    """
    if not frames:
        return EstopsFound()
    if frames[-1:] != DELIMITER:
        raise ValueError("find_estops needs whole frames: the bytes must end with a delimiter")
    data = np.frombuffer(frames, np.uint8)
    ends = np.flatnonzero(data == 0)
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    sizes = ends - starts
    count = 0
    first_at = len(frames)
    first: bytes | None = None
    for flags, size in ESTOP_FRAME_SIZES.items():
        at = starts[sizes == size]
        # Every ESTOP passes this (its first zero, the flags byte or later, comes after the
        # version and the type, so COBS copied them right behind a code byte >= 3); most
        # other frames do not, and the decoding below is for the rest.
        at = at[(data[at] >= 3) & (data[at + 1] == PROTOCOL_VERSION)
                & (data[at + 2] == int(MsgType.ESTOP))]
        if not at.size:
            continue
        body, whole = _cobs_decode(data[at[:, None] + np.arange(size)])
        payload = body[:, :-CRC_SIZE]
        crc = (body[:, -2].astype(np.uint16) << 8) | body[:, -1]
        good = (whole & (payload[:, 0] == PROTOCOL_VERSION)
                & (payload[:, 1] == int(MsgType.ESTOP)) & (payload[:, 2] == flags)
                & (_crc16(payload) == crc))
        hits = np.flatnonzero(good)
        count += int(hits.size)
        if hits.size and int(at[hits[0]]) < first_at:
            first_at = int(at[hits[0]])
            first = payload[hits[0]].tobytes()
    return EstopsFound(count, first)


def _cobs_decode(rows: _U8) -> tuple[_U8, npt.NDArray[np.bool_]]:
    """COBS-decode frames of one length (rows, no zero byte, no delimiter) at once.

    Returns the decoded rows (one byte shorter) and whether each row's chain of code bytes
    ends exactly at its end (else it is not COBS: the library raises for it). A group of
    254 bytes (code 0xFF) cannot fit in an ESTOP's frame, so every code byte after the
    first stands for a zero.
    """
    n, size = rows.shape
    out = np.empty((n, size - 1), np.uint8)
    code_at = rows[:, 0].astype(np.int64)
    for j in range(1, size):
        is_code = code_at == j
        out[:, j - 1] = np.where(is_code, 0, rows[:, j])
        code_at = np.where(is_code, j + rows[:, j], code_at)
    return out, code_at == size


def _crc16(rows: _U8) -> npt.NDArray[np.uint16]:
    """CRC16 XMODEM of every row at once (:func:`hal.framing.crc16`)."""
    crc = np.zeros(rows.shape[0], np.uint16)
    for j in range(rows.shape[1]):
        crc = (crc << 8) ^ _CRC_TABLE[(crc >> 8) ^ rows[:, j]]
    return crc


@dataclass(frozen=True, slots=True)
class IntakeCounters:
    """What the intake has seen since it was made.

    Parameters
    ----------
    frames, corrupted, dropped
        Frames checked with a good CRC; checked frames that failed COBS or the CRC; frames
        longer than the limit or cut short by a reset (:mod:`hal.framing`).
    shed
        Frames skipped unchecked beyond the budget (ESTOPs among them included).
    estops_found
        ESTOPs found among the frames not checked when they arrived (shed, or left for the
        next call, where they are checked again).
    """

    frames: int = 0
    corrupted: int = 0
    dropped: int = 0
    shed: int = 0
    estops_found: int = 0


@dataclass(frozen=True, slots=True)
class IntakeBatch:
    """The frames of one chunk of bytes.

    Parameters
    ----------
    payloads
        Payloads of the frames checked (good CRC), in the order they came.
    estops
        The payload of the first ESTOP found among the frames not checked in this call
        (shed, or left for the next call); at most one.
    shed
        Frames skipped unchecked (ESTOPs among them included).
    estops_found
        ESTOPs found among the frames not checked in this call (``estops`` holds the
        first).
    """

    payloads: tuple[bytes, ...] = ()
    estops: tuple[bytes, ...] = ()
    shed: int = 0
    estops_found: int = 0


class FrameIntake:
    """Cuts frames out of chunks of bytes, checking only as many as a budget allows.

    Parameters
    ----------
    max_payload
        Longest payload accepted [bytes].
    check_rate
        Frames checked per second in the long run [1/s].
    check_burst
        Frames checked at once after a quiet spell (the bucket's size).
    """

    def __init__(self, max_payload: int, *, check_rate: float = 500.0,
                 check_burst: float = 200.0) -> None:
        if not (math.isfinite(check_rate) and check_rate > 0.0):
            raise ValueError(f"FrameIntake check_rate must be positive, got {check_rate!r}")
        if not (math.isfinite(check_burst) and check_burst >= 1.0):
            raise ValueError(f"FrameIntake check_burst must be >= 1, got {check_burst!r}")
        self.check_rate = float(check_rate)
        self.check_burst = float(check_burst)
        self._decoder = FrameDecoder(max_payload)
        # Longest encoded frame the decoder takes: a partial frame beyond it is noise.
        self._max_encoded = max_payload + 2 + (max_payload + 2) // 254 + 1
        self._partial = b""
        self._overflow = False  # the partial frame grew too long: drop it at its end
        self._backlog = b""  # whole frames (and a partial one) left by max_frames
        self._searched = 0  # bytes of the backlog already searched for ESTOP
        self._tokens = self.check_burst
        self._stamp: float | None = None
        self._dropped = 0
        self._shed = 0
        self._estops = 0

    @property
    def counters(self) -> IntakeCounters:
        """Counts since creation."""
        fc = self._decoder.counters
        return IntakeCounters(fc.frames, fc.corrupted, fc.dropped + self._dropped,
                              self._shed, self._estops)

    @property
    def tokens(self) -> float:
        """Frames that may be checked now (before the next refill)."""
        return self._tokens

    def refund(self) -> None:
        """A checked frame was accepted: its token goes back into the bucket."""
        self._tokens = min(self.check_burst, self._tokens + 1.0)

    def reset(self) -> None:
        """Forget a partly received frame and any backlog (after the port was reopened)."""
        if self._partial or self._overflow or self._backlog:
            self._dropped += 1
        self._partial = b""
        self._overflow = False
        self._backlog = b""
        self._searched = 0

    @property
    def has_backlog(self) -> bool:
        """Whether frames the budget would pay for wait for the next :meth:`feed`."""
        return bool(self._backlog)

    def feed(self, chunk: bytes, now: float, max_frames: int | None = None) -> IntakeBatch:
        """Take the next bytes from the port, received at ``now`` [s] (any monotonic clock).

        Returns the frames checked within the budget and the ESTOPs among the others (the
        module docstring). With ``max_frames``, at most that many frames are checked in
        this call; whole frames beyond it that the budget would pay for are kept
        (:attr:`has_backlog`) for the next call, which may pass an empty ``chunk``, so a
        caller in a control loop's thread works in bounded batches and sheds nothing it
        could afford.

        The cost of a call is at most ``max_frames`` frames checked one by one (with
        ``max_frames=None``, as many as the budget pays for), plus C and numpy work in
        proportion to the bytes not searched before (each byte is searched for ESTOP once,
        whatever the calls it waits through) in a bounded number of numpy calls
        (:func:`find_estops`).
        """
        if max_frames is not None and max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {max_frames!r}")
        if self._stamp is not None and now > self._stamp:
            self._tokens = min(self.check_burst,
                               self._tokens + (now - self._stamp) * self.check_rate)
        self._stamp = now if self._stamp is None else max(self._stamp, now)
        data = bytes(chunk)
        searched = 0  # bytes at the start of ``data`` already searched for ESTOP
        if self._backlog:
            data = self._backlog + data
            searched = self._searched
            self._backlog = b""
            self._searched = 0
        elif self._overflow:
            # Inside a frame too long to be one: skip to its end.
            i = data.find(DELIMITER)
            if i < 0:
                return IntakeBatch()
            self._overflow = False
            self._dropped += 1
            data = data[i + 1:]
        elif self._partial:
            data = self._partial + data
            self._partial = b""
        last = data.rfind(DELIMITER)
        if last < 0:
            self._keep_partial(data)
            return IntakeBatch()
        # Whole frames, each with its delimiter, as many as the budget pays for.
        end = 0
        n = 0
        while self._tokens >= 1.0 and end <= last and (max_frames is None or n < max_frames):
            nxt = data.find(DELIMITER, end, last + 1)
            if nxt > end:  # back-to-back delimiters are idle filler, not frames
                self._tokens -= 1.0
                n += 1
            end = nxt + 1
        payloads = tuple(self._decoder.feed(data[:end])) if end else ()
        if end > last:
            self._keep_partial(data[last + 1:])
            return IntakeBatch(payloads)
        # The whole frames not checked now, from a frame's start (``end`` and ``searched``
        # both follow a delimiter) to the last delimiter, searched unless they were before.
        found = find_estops(data[max(end, searched):last + 1])
        self._estops += found.count
        estops = () if found.first is None else (found.first,)
        if self._tokens >= 1.0:
            # Stopped by max_frames, not by the budget: the rest waits for the next call
            # (its ESTOPs are reported now, and again when they are checked).
            self._backlog = data[end:]
            self._searched = last + 1 - end
            return IntakeBatch(payloads, estops, 0, found.count)
        self._keep_partial(data[last + 1:])
        zero = np.frombuffer(data, np.uint8, last + 1 - end, end) == 0
        # Frames, not delimiters: a delimiter right after another (or first) is idle filler.
        shed = int(np.count_nonzero(zero[1:] & ~zero[:-1]))
        self._shed += shed
        return IntakeBatch(payloads, estops, shed, found.count)

    def _keep_partial(self, tail: bytes) -> None:
        if len(tail) > self._max_encoded:
            self._partial = b""
            self._overflow = True
        else:
            self._partial = tail
