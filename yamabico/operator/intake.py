"""The operator link's intake: frames cut from the port's bytes at a bounded cost.

Checking a frame (COBS, CRC, then the HMAC and the body in
:meth:`~yamabico.operator.codec.LinkCodec.open`) costs tens of microseconds of Python; a
port flooded with well-framed garbage carries hundreds of thousands of frames a second. So
the intake checks frames only as fast as a token bucket allows (``check_rate`` frames a
second, ``check_burst`` at once), and every frame the link accepts gives its token back:
only rejected traffic (wrong or missing tags, corruption) drains the bucket, and an
operator's own frames pass as long as no flood is on. Beyond the budget, frames are shed
without being looked at one by one: they are counted by their delimiters (C code, not a
loop per frame), and searched for ESTOP with one regular expression.

Finding ESTOP in a flood: a frame is ``COBS(payload + CRC) + 0x00`` and COBS copies the
bytes before the payload's first zero behind one code byte, so the encoded frame of every
payload that starts with ``PROTOCOL_VERSION, ESTOP`` starts with a code byte of at least 3
followed by those two bytes. Those candidates, and only those, are decoded and their CRC
checked; the first good ESTOP of a batch is kept (the daemon needs one), at most
:data:`MAX_ESTOP_CANDIDATES` are tried per batch. Everything else the bucket does not pay
for is dropped and counted as ``shed``.

The intake is used by one thread (the link's reader); its counters may be read from any.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from hal.framing import DELIMITER, FrameDecoder
from yamabico.operator.messages import PROTOCOL_VERSION, MsgType

__all__ = ["MAX_ESTOP_CANDIDATES", "FrameIntake", "IntakeBatch", "IntakeCounters"]

#: ESTOP candidates decoded per batch at most (each costs a COBS decode and a CRC).
MAX_ESTOP_CANDIDATES = 2000

_ESTOP_START = bytes([PROTOCOL_VERSION, int(MsgType.ESTOP)])
# A delimiter, then a COBS code byte >= 3 and the payload's first two bytes, then the rest
# of the frame up to (not including) its delimiter.
_ESTOP_FRAME = re.compile(b"\\x00([\\x03-\\xff]" + re.escape(_ESTOP_START) + b"[^\\x00]*)")


@dataclass(frozen=True, slots=True)
class IntakeCounters:
    """What the intake has seen since it was made.

    Parameters
    ----------
    frames, corrupted, dropped
        Frames checked with a good CRC; checked frames that failed COBS or the CRC; frames
        longer than the limit or cut short by a reset (:mod:`hal.framing`).
    shed
        Frames skipped unchecked beyond the budget (counted by their delimiters).
    estops_found
        ESTOPs found among the frames shed.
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
        Payloads of ESTOP frames found among those shed (good CRC); at most one.
    shed
        Frames skipped unchecked.
    """

    payloads: tuple[bytes, ...] = ()
    estops: tuple[bytes, ...] = ()
    shed: int = 0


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
        self._estop_decoder = FrameDecoder(max_payload)
        # Longest encoded frame the decoder takes: a partial frame beyond it is noise.
        self._max_encoded = max_payload + 2 + (max_payload + 2) // 254 + 1
        self._partial = b""
        self._overflow = False  # the partial frame grew too long: drop it at its end
        self._backlog = b""  # whole frames (and a partial one) left by max_frames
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

    @property
    def has_backlog(self) -> bool:
        """Whether frames the budget would pay for wait for the next :meth:`feed`."""
        return bool(self._backlog)

    def feed(self, chunk: bytes, now: float, max_frames: int | None = None) -> IntakeBatch:
        """Take the next bytes from the port, received at ``now`` [s] (any monotonic clock).

        Returns the frames checked within the budget and any ESTOP among those shed. With
        ``max_frames``, at most that many frames are checked in this call; whole frames
        beyond it that the budget would pay for are kept (:attr:`has_backlog`) for the
        next call, which may pass an empty ``chunk``, so a caller in a control loop's
        thread works in bounded batches and sheds nothing it could afford.
        """
        if max_frames is not None and max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {max_frames!r}")
        if self._stamp is not None and now > self._stamp:
            self._tokens = min(self.check_burst,
                               self._tokens + (now - self._stamp) * self.check_rate)
        self._stamp = now if self._stamp is None else max(self._stamp, now)
        data = bytes(chunk)
        if self._backlog:
            data = self._backlog + data
            self._backlog = b""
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
        if self._tokens >= 1.0:
            # Stopped by max_frames, not by the budget: the rest waits for the next call.
            self._backlog = data[end:]
            return IntakeBatch(payloads)
        self._keep_partial(data[last + 1:])
        rest = data[end:last + 1]
        shed = rest.count(DELIMITER)
        estops: list[bytes] = []
        # ``rest`` follows a delimiter (or starts the data): give the pattern its delimiter.
        for tried, m in enumerate(_ESTOP_FRAME.finditer(DELIMITER + rest)):
            if tried >= MAX_ESTOP_CANDIDATES:
                break
            found = self._estop_decoder.feed(m.group(1) + DELIMITER)
            if found and found[0][:2] == _ESTOP_START:
                estops.append(found[0])
                break
        self._shed += shed - len(estops)
        self._estops += len(estops)
        return IntakeBatch(payloads, tuple(estops), shed - len(estops))

    def _keep_partial(self, tail: bytes) -> None:
        if len(tail) > self._max_encoded:
            self._partial = b""
            self._overflow = True
        else:
            self._partial = tail
