"""RoboClaw packet-serial codec and COBS + CRC16 framing: vectors, round trips, fuzz."""

from __future__ import annotations

import math
import random
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import can_codec
from hal.framing import FrameDecoder, crc16, encode_frame
from hal.roboclaw import (
    ACK,
    DEFAULT_ADDRESS,
    INT32_MAX,
    INT32_MIN,
    UINT32_MAX,
    Ack,
    Command,
    DriveSpeeds,
    DriveSpeedsAccel,
    EncoderCount,
    EncoderPair,
    EncoderScale,
    EncoderSpeed,
    Packet,
    ReadEncoder,
    ReadEncoders,
    ReadSpeed,
    ReadSpeeds,
    ReadStatus,
    Reply,
    Request,
    RequestDecoder,
    SetSerialTimeout,
    SpeedPair,
    Status,
    StatusBit,
    decode_reply,
    encode_reply,
    encode_request,
    is_write,
    reply_length,
)
from hal.serial_backend import parse_sonar_payload, sonar_payload
from tests.budget import examples

int32 = st.integers(INT32_MIN, INT32_MAX)
byte = st.integers(0, 255)
addresses = st.integers(0x80, 0x87)

read_requests: st.SearchStrategy[Request] = st.one_of(
    st.builds(ReadEncoder, st.sampled_from([1, 2])),
    st.builds(ReadSpeed, st.sampled_from([1, 2])),
    st.just(ReadEncoders()),
    st.just(ReadSpeeds()),
    st.just(ReadStatus()),
)
requests: st.SearchStrategy[Request] = st.one_of(
    st.builds(SetSerialTimeout, byte),
    st.builds(DriveSpeeds, int32, int32),
    st.builds(DriveSpeedsAccel, st.integers(0, UINT32_MAX), int32, int32),
    read_requests,
)


def reply_for(request: Request) -> st.SearchStrategy[Reply]:
    """Every reply a controller may give to ``request``."""
    match request:
        case SetSerialTimeout() | DriveSpeeds() | DriveSpeedsAccel():
            return st.just(Ack())
        case ReadEncoder():
            return st.builds(EncoderCount, int32, byte)
        case ReadSpeed():
            # Signed speed with the direction bit agreeing with its sign.
            return int32.flatmap(
                lambda v: st.builds(
                    EncoderSpeed, st.just(v), byte.map(lambda b: (b & ~1) | (1 if v < 0 else 0))
                )
            )
        case ReadEncoders():
            return st.builds(EncoderPair, int32, int32)
        case ReadSpeeds():
            return st.builds(SpeedPair, int32, int32)
        case _:
            return st.builds(Status, st.integers(0, UINT32_MAX))


# -- CRC vectors ---------------------------------------------------------------------------


def test_crc16_known_vectors() -> None:
    # By hand (bit-wise algorithm of the RoboClaw manual): crc = 0x80 << 8 = 0x8000, then
    # 0x1021, 0x2042, 0x4084, 0x8108, 0x1231, 0x2462, 0x48C4, 0x9188 after the 8 shifts.
    assert crc16(b"\x80") == 0x9188
    # The catalogue check value of CRC-16/XMODEM.
    assert crc16(b"123456789") == 0x31C3
    assert crc16(b"") == 0x0000


def _crc_bitwise(data: bytes) -> int:
    crc = 0
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


@settings(max_examples=examples(200))
@given(st.binary(max_size=64))
def test_crc16_matches_the_manuals_algorithm(data: bytes) -> None:
    assert crc16(data) == _crc_bitwise(data)


def test_known_packets() -> None:
    # Set serial timeout to 1.0 s at 0x80: [0x80, 14, 10, CRC16 over those three].
    packet = encode_request(SetSerialTimeout(10))
    assert packet[:3] == bytes([0x80, 14, 10])
    assert int.from_bytes(packet[3:], "big") == _crc_bitwise(bytes([0x80, 14, 10]))
    # Reads carry no CRC.
    assert encode_request(ReadEncoders(), 0x81) == bytes([0x81, 78])
    # Command 40 layout: accel (u32), speed M1 (s32), speed M2 (s32), big-endian.
    p = encode_request(DriveSpeedsAccel(1000, -1, 256))
    assert p[1] == Command.DRIVE_SPEED_ACCEL_M1M2 == 40
    assert p[2:6] == (1000).to_bytes(4, "big")
    assert p[6:10] == b"\xff\xff\xff\xff"
    assert p[10:14] == b"\x00\x00\x01\x00"
    assert len(p) == 16


def test_reply_crc_covers_the_sent_address_and_command() -> None:
    raw = encode_reply(ReadStatus(), Status(0x12345678), 0x80)
    assert raw[:4] == bytes.fromhex("12345678")
    assert int.from_bytes(raw[4:], "big") == _crc_bitwise(bytes([0x80, 90]) + raw[:4])
    # The same bytes are not valid as the answer of a controller at another address.
    assert decode_reply(ReadStatus(), raw, 0x80) == Status(0x12345678)
    assert decode_reply(ReadStatus(), raw, 0x81) is None


# -- round trips ---------------------------------------------------------------------------


@settings(max_examples=examples(300))
@given(requests, addresses)
def test_every_request_round_trips_through_the_device_parser(
    request: Request, address: int
) -> None:
    decoder = RequestDecoder()
    assert decoder.feed(encode_request(request, address)) == [Packet(address, request)]
    assert decoder.corrupted == 0


@settings(max_examples=examples(300))
@given(st.data(), addresses)
def test_every_reply_round_trips(data: st.DataObject, address: int) -> None:
    request = data.draw(requests)
    reply = data.draw(reply_for(request))
    raw = encode_reply(request, reply, address)
    assert len(raw) == reply_length(request)
    assert decode_reply(request, raw, address) == reply


def test_speed_magnitude_with_direction_bit_decodes_negative() -> None:
    # Firmware that sends |speed| and the direction bit: still a negative speed.
    data = (500).to_bytes(4, "big") + b"\x01"
    raw = data + crc16(bytes([0x80, 18]) + data).to_bytes(2, "big")
    assert decode_reply(ReadSpeed(1), raw) == EncoderSpeed(-500, 1)


@settings(max_examples=examples(200))
@given(st.lists(requests, min_size=1, max_size=8), st.data())
def test_parser_takes_any_chunking(batch: list[Request], data: st.DataObject) -> None:
    stream = b"".join(encode_request(r) for r in batch)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    decoder = RequestDecoder()
    out: list[Packet] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += decoder.feed(stream[a:b])
    assert [p.request for p in out] == batch


def test_parser_resynchronises_after_noise() -> None:
    decoder = RequestDecoder()
    good = encode_request(DriveSpeeds(100, -100))
    bad = bytearray(encode_request(DriveSpeeds(5, 5)))
    bad[-1] ^= 0xFF  # CRC broken: no answer, skipped byte by byte
    out = decoder.feed(b"\x00\x13\x7f" + bytes(bad) + good)
    assert [p.request for p in out] == [DriveSpeeds(100, -100)]
    assert decoder.corrupted >= 4


@pytest.mark.parametrize(
    ("request_", "raw"),
    [
        (DriveSpeeds(0, 0), b""),  # timeout
        (DriveSpeeds(0, 0), b"\x00"),  # not an ack
        (DriveSpeeds(0, 0), bytes([ACK, ACK])),  # too long
        (ReadStatus(), b"\x00\x00\x00"),  # short
        (ReadStatus(), b"\x00\x00\x00\x00\x00\x00"),  # bad CRC
    ],
)
def test_bad_replies_decode_to_none(request_: Request, raw: bytes) -> None:
    assert decode_reply(request_, raw) is None


@settings(max_examples=examples(150))
@given(st.data())
def test_any_single_bit_flip_in_a_reply_is_caught(data: st.DataObject) -> None:
    request = data.draw(read_requests)
    assert not is_write(request)
    reply = data.draw(reply_for(request))
    raw = bytearray(encode_reply(request, reply))
    bit = data.draw(st.integers(0, 8 * len(raw) - 1))
    raw[bit // 8] ^= 1 << (bit % 8)
    assert decode_reply(request, bytes(raw)) is None


def test_encoders_refuse_values_the_wire_cannot_carry() -> None:
    with pytest.raises(ValueError):
        DriveSpeeds(INT32_MAX + 1, 0)
    with pytest.raises(ValueError):
        DriveSpeedsAccel(-1, 0, 0)
    with pytest.raises(ValueError):
        SetSerialTimeout(256)
    with pytest.raises(ValueError):
        ReadEncoder(3)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        encode_request(ReadStatus(), 0x7F)
    with pytest.raises(TypeError):
        encode_reply(ReadStatus(), Ack())


def test_serial_timeout_rounds_up_to_tenths() -> None:
    assert SetSerialTimeout.from_seconds(0.5).ticks == 5
    assert SetSerialTimeout.from_seconds(0.51).ticks == 6
    assert SetSerialTimeout.from_seconds(0.0).ticks == 0
    assert math.isclose(SetSerialTimeout(25).seconds, 2.5)
    with pytest.raises(ValueError):
        SetSerialTimeout.from_seconds(30.0)


def test_status_word_faults_per_channel() -> None:
    s = Status(int(StatusBit.M1_DRIVER_FAULT | StatusBit.M2_OVER_CURRENT_WARNING))
    assert s.m1_fault() == "m1 driver fault"
    assert s.m2_fault() is None  # a warning is not a fault
    both = Status(int(StatusBit.TEMPERATURE_ERROR))
    assert both.m1_fault() == both.m2_fault() == "temperature error"
    assert Status(0).m1_fault() is None


@settings(max_examples=examples(200))
@given(
    st.floats(1.0, 1e5),
    st.floats(0.01, 1.0),
    st.floats(0.1, 100.0),
    st.floats(-3.0, 3.0),
)
def test_encoder_scale(counts: float, radius: float, gear: float, speed: float) -> None:
    scale = EncoderScale(counts, radius, gear)
    assert math.isclose(scale.counts_per_metre, counts * gear / (2 * math.pi * radius))
    qpps = scale.to_counts(speed)
    # Rounding to a whole count per second is the only loss.
    assert abs(scale.to_metres(qpps) - speed) <= 0.5 / scale.counts_per_metre + 1e-12
    assert EncoderScale.from_counts_per_metre(1e4).to_counts(0.2) == 2000


# -- framing -------------------------------------------------------------------------------


@settings(max_examples=examples(300))
@given(st.lists(st.binary(min_size=1, max_size=64), min_size=1, max_size=6), st.data())
def test_frames_round_trip_in_any_chunking(payloads: list[bytes], data: st.DataObject) -> None:
    stream = b"".join(encode_frame(p) for p in payloads)
    assert stream.count(0) == len(payloads)  # COBS: the delimiter is the only zero
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    decoder = FrameDecoder()
    out: list[bytes] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += decoder.feed(stream[a:b])
    assert out == payloads
    assert decoder.counters.frames == len(payloads)
    assert decoder.counters.corrupted == decoder.counters.dropped == 0


sonar_messages: st.SearchStrategy[can_codec.SonarMessage] = st.one_of(
    st.builds(
        can_codec.SonarHeartbeat,
        st.sampled_from(list(can_codec.SonarBoardState)),
        byte,
        st.integers(0, 16),
        byte,
    ),
    st.builds(
        lambda i, s, r, q, a: can_codec.SonarRange(
            i, s, r if s is can_codec.SonarRangeStatus.OK else 0, q, a
        ),
        st.integers(0, 15),
        st.sampled_from(list(can_codec.SonarRangeStatus)),
        st.integers(0, 0xFFFF),
        st.integers(0, 0xFFFF),
        st.integers(0, 0xFFFF),
    ),
    st.builds(
        can_codec.SonarConfig,
        st.integers(0, 0xFFFF),
        st.integers(0, 0xFFFF),
        st.integers(0, 0xFFFF),
    ),
)


@settings(max_examples=examples(300))
@given(sonar_messages)
def test_every_sonar_message_round_trips_in_a_frame(msg: can_codec.SonarMessage) -> None:
    decoder = FrameDecoder()
    [payload] = decoder.feed(encode_frame(sonar_payload(msg)))
    assert parse_sonar_payload(payload) == msg


def test_partial_and_corrupted_frames_are_counted() -> None:
    good = encode_frame(b"\x01\x02\x03")
    decoder = FrameDecoder()
    # Joining mid-frame: the tail of a frame before the first delimiter fails its CRC.
    out = decoder.feed(good[3:] + good)
    assert out == [b"\x01\x02\x03"]
    assert decoder.counters.corrupted == 1
    flipped = bytearray(good)
    flipped[1] ^= 0x40
    assert decoder.feed(bytes(flipped)) == []
    assert decoder.counters.corrupted == 2
    # Too long without a delimiter: dropped whole, then back in step.
    small = FrameDecoder(max_payload=8)
    assert small.feed(b"\x05" * 40 + b"\x00" + good) == [b"\x01\x02\x03"]
    assert small.counters.dropped == 1
    # A frame cut short by a reset (port reopened) is dropped.
    decoder.feed(good[:4])
    decoder.reset()
    assert decoder.counters.dropped == 1
    assert decoder.feed(good) == [b"\x01\x02\x03"]
    with pytest.raises(ValueError):
        encode_frame(b"")


def test_fuzz_decoders_never_raise_and_count_bad_input() -> None:
    """100,000 random and corrupted chunks through every decoder; nothing escapes."""
    rng = random.Random(1234)
    frames = FrameDecoder()
    packets = RequestDecoder()
    good_frames = [
        encode_frame(
            sonar_payload(can_codec.SonarRange(i, can_codec.SonarRangeStatus.OK, 100 + i, i, 0))
        )
        for i in range(7)
    ]
    good_packets = [encode_request(DriveSpeeds(i, -i)) for i in range(7)]
    reads: list[Request] = [
        ReadEncoders(),
        ReadSpeeds(),
        ReadStatus(),
        ReadEncoder(1),
        ReadSpeed(2),
    ]
    sent_frames = 0
    decoded_frames = 0
    decoded_packets = 0
    for i in range(100_000):
        kind = i % 4
        if kind == 0:  # pure noise
            chunk = rng.randbytes(rng.randint(0, 32))
        elif kind == 1:  # good frame, maybe corrupted or cut
            frame = bytearray(rng.choice(good_frames))
            sent_frames += 1
            if rng.random() < 0.5:
                frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
            if rng.random() < 0.2:
                frame = frame[: rng.randrange(len(frame))]
            chunk = bytes(frame)
        elif kind == 2:  # good packet, maybe corrupted
            packet = bytearray(rng.choice(good_packets))
            if rng.random() < 0.5:
                packet[rng.randrange(len(packet))] ^= 1 << rng.randrange(8)
            chunk = bytes(packet)
        else:  # a reply of random bytes of about the right length
            request = rng.choice(reads)
            chunk = rng.randbytes(reply_length(request) + rng.choice((-1, 0, 0, 1)))
            reply = decode_reply(request, chunk, DEFAULT_ADDRESS)
            assert reply is None or isinstance(
                reply, EncoderPair | SpeedPair | Status | EncoderCount | EncoderSpeed
            )
        for payload in frames.feed(chunk):
            decoded_frames += 1
            parse_sonar_payload(payload)  # must not raise either
        decoded_packets += len(packets.feed(chunk))
    c = frames.counters
    assert c.frames == decoded_frames > 0
    assert c.corrupted > 1000  # bad input is counted, not raised
    assert decoded_frames < sent_frames  # corrupted ones were not passed on
    assert packets.corrupted > 1000
    assert decoded_packets > 0


def test_import_hal_does_not_import_serial() -> None:
    code = (
        "import sys, hal; "
        "bad = [m for m in ('serial', 'can', 'cobs', 'crc') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    root = Path(__file__).resolve().parents[2]
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=root
    )
    assert result.returncode == 0, result.stdout + result.stderr
