"""Byte-stream framing for the sonar board: COBS(payload + CRC16) followed by a 0x00 delimiter.

A serial line has no message boundaries, so each message is framed the usual way for small
boards: the payload and its CRC16 (CCITT polynomial 0x1021, initial value 0, big-endian,
the XMODEM configuration, the same CRC the RoboClaw uses) are
COBS-encoded, which removes every zero byte, and a single zero byte ends the frame. A
receiver that starts in the middle of a frame loses at most that frame: the next delimiter
puts it back in step.

:class:`FrameDecoder` takes chunks of any size (as ``serial.read`` returns them) and yields
the payloads of good frames. Bad input is counted, never raised: a frame that fails COBS
decoding or its CRC is *corrupted*; a frame longer than the decoder's limit, and the bytes
of a frame cut short by :meth:`FrameDecoder.reset` (after a reconnect), are *dropped*.
"""

from __future__ import annotations

import binascii
from collections.abc import Iterable
from dataclasses import dataclass

from cobs import cobs

DELIMITER = b"\x00"
CRC_SIZE = 2
# Seven sonars' worth of data with room to spare; a longer run without a delimiter is noise.
DEFAULT_MAX_PAYLOAD = 256

def crc16(data: bytes) -> int:
    """CRC16-CCITT (polynomial 0x1021, initial value 0, XMODEM) of ``data``.

    ``binascii.crc_hqx`` is this CRC (no reflection, no final xor) in C, so a flood of
    frames on a link cannot make checking their CRCs the bottleneck.
    """
    return binascii.crc_hqx(data, 0)


def encode_frame(payload: bytes) -> bytes:
    """Frame ``payload``: COBS(payload + CRC16 big-endian) + 0x00.

    Raises
    ------
    ValueError
        If the payload is empty (an empty frame is reserved as an idle filler).
    """
    if not payload:
        raise ValueError("encode_frame: the payload must not be empty")
    body = bytes(payload) + crc16(payload).to_bytes(CRC_SIZE, "big")
    return bytes(cobs.encode(body)) + DELIMITER


@dataclass(frozen=True, slots=True)
class FrameCounters:
    """What a :class:`FrameDecoder` has seen so far.

    Parameters
    ----------
    frames
        Good frames yielded.
    corrupted
        Frames that failed COBS decoding, were too short to hold a CRC, or failed the CRC.
    dropped
        Frames discarded unchecked: longer than the limit, or cut short by a reset.
    """

    frames: int = 0
    corrupted: int = 0
    dropped: int = 0


class FrameDecoder:
    """Streaming decoder of COBS + CRC16 frames; never raises on bad bytes.

    Parameters
    ----------
    max_payload
        Longest payload accepted [bytes]; a longer run without a delimiter is dropped whole
        (so noise cannot grow the buffer without bound).
    """

    def __init__(self, max_payload: int = DEFAULT_MAX_PAYLOAD) -> None:
        if max_payload < 1:
            raise ValueError(f"FrameDecoder: max_payload must be >= 1, got {max_payload}")
        # COBS adds one byte per 254 plus one; the CRC adds two.
        self._max_encoded = max_payload + CRC_SIZE + (max_payload + CRC_SIZE) // 254 + 1
        self._buffer = bytearray()
        self._overflow = False
        self._frames = 0
        self._corrupted = 0
        self._dropped = 0

    @property
    def counters(self) -> FrameCounters:
        """Counts of good, corrupted and dropped frames since creation."""
        return FrameCounters(self._frames, self._corrupted, self._dropped)

    def reset(self) -> None:
        """Forget a partly received frame (after the port was reopened), counting it dropped."""
        if self._buffer or self._overflow:
            self._dropped += 1
        self._buffer.clear()
        self._overflow = False

    def feed(self, chunk: bytes) -> list[bytes]:
        """Take the next bytes from the line; return the payloads of the frames they end."""
        out: list[bytes] = []
        start = 0
        data = bytes(chunk)
        while True:
            end = data.find(DELIMITER, start)
            if end < 0:
                self._append(data[start:])
                return out
            self._append(data[start:end])
            payload = self._finish()
            if payload is not None:
                out.append(payload)
            start = end + 1

    def iter_feed(self, chunks: Iterable[bytes]) -> Iterable[bytes]:
        """Feed several chunks, yielding good payloads as they complete."""
        for chunk in chunks:
            yield from self.feed(chunk)

    def _append(self, part: bytes) -> None:
        if self._overflow or not part:
            return
        if len(self._buffer) + len(part) > self._max_encoded:
            self._overflow = True
            self._buffer.clear()
            return
        self._buffer.extend(part)

    def _finish(self) -> bytes | None:
        if self._overflow:
            self._overflow = False
            self._dropped += 1
            return None
        if not self._buffer:
            return None  # back-to-back delimiters: idle filler, not a frame
        encoded = bytes(self._buffer)
        self._buffer.clear()
        try:
            body = bytes(cobs.decode(encoded))
        except cobs.DecodeError:
            self._corrupted += 1
            return None
        if len(body) <= CRC_SIZE:
            self._corrupted += 1
            return None
        payload, check = body[:-CRC_SIZE], body[-CRC_SIZE:]
        if crc16(payload) != int.from_bytes(check, "big"):
            self._corrupted += 1
            return None
        self._frames += 1
        return payload
