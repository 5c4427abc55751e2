"""The operator link's intake: a checking budget, shedding, and every ESTOP found in any stream."""

from __future__ import annotations

import itertools
import os
import struct
from dataclasses import dataclass
from unittest.mock import patch

import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from hal.framing import FrameDecoder, encode_frame
from tests.budget import examples
from yamabico.operator import (
    FLAG_AUTH,
    MAX_PAYLOAD,
    PROTOCOL_VERSION,
    TAG_SIZE,
    Drive,
    Estop,
    EstopsFound,
    FrameIntake,
    LinkCodec,
    MsgType,
    Role,
)
from yamabico.operator import intake as intake_module

KEY = b"k" * 32


def operator() -> LinkCodec:
    return LinkCodec(KEY, Role.OPERATOR, session=bytes(8))


def garbage_drive() -> bytes:
    """A well-framed DRIVE whose tag is random: what a flood is made of."""
    frame = operator().seal(Drive(0.5, 0.0)).data
    payload = FrameDecoder(MAX_PAYLOAD).feed(frame)[0]
    return encode_frame(payload[:-32] + os.urandom(32))


def estop(authenticate: bool) -> bytes:
    return operator().seal(Estop(), authenticate=authenticate).data


def cut(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges) if b > a]


@settings(max_examples=examples(40))
@given(st.lists(st.binary(min_size=1, max_size=80), max_size=30),
       st.lists(st.integers(0, 10_000), max_size=12))
def test_within_the_budget_it_yields_what_the_decoder_does(
        payloads: list[bytes], cuts: list[int]) -> None:
    stream = b"".join(encode_frame(p) for p in payloads) + b"\x00\x00junk"
    intake = FrameIntake(MAX_PAYLOAD, check_rate=1e6, check_burst=1e6)
    got: list[bytes] = []
    for chunk in cut(stream, cuts):
        batch = intake.feed(chunk, 0.0)
        assert batch.shed == 0 and batch.estops == ()
        got += batch.payloads
    assert got == payloads
    assert intake.counters.frames == len(payloads)


# --- ESTOP in any stream -------------------------------------------------------------

ROBOT = LinkCodec(KEY, Role.ROBOT, session=bytes(8))
_DRIVE_PAYLOAD = FrameDecoder(MAX_PAYLOAD).feed(operator().seal(Drive(0.5, 0.0)).data)[0]


def is_estop(payload: bytes) -> bool:
    """The oracle: what the link does with the payload (an ESTOP is honoured whatever its
    tag and counter)."""
    return isinstance(ROBOT.open(payload).message, Estop)


def flip(frame: bytes, at: int, to: int) -> bytes:
    """``frame`` with one byte before its delimiter changed to another non-zero value."""
    i = at % (len(frame) - 1)
    value = to % 255 + 1
    if value == frame[i]:
        value = value % 255 + 1
    return frame[:i] + bytes([value]) + frame[i + 1:]


_counters = st.integers(0, 2**64 - 1)
_estop = st.builds(
    lambda auth, counter, tag: encode_frame(
        struct.pack(">BBBQ", PROTOCOL_VERSION, int(MsgType.ESTOP), FLAG_AUTH if auth else 0,
                    counter) + (tag if auth else b"")),
    st.booleans(), _counters, st.binary(min_size=TAG_SIZE, max_size=TAG_SIZE))
_pieces = st.one_of(
    _estop,
    # ESTOP look-alikes: a flipped byte (mostly a bad CRC), or the right start and a good
    # CRC but the wrong length (the codec refuses the body).
    st.builds(flip, _estop, st.integers(0, 99), st.integers(0, 254)),
    st.builds(lambda flags, body: encode_frame(
        bytes([PROTOCOL_VERSION, int(MsgType.ESTOP), flags]) + body),
        st.sampled_from([0, FLAG_AUTH]), st.binary(max_size=50)),
    # The flood: well-framed DRIVEs with random tags, some corrupted or cut short.
    st.builds(lambda tag: encode_frame(_DRIVE_PAYLOAD[:-TAG_SIZE] + tag),
              st.binary(min_size=TAG_SIZE, max_size=TAG_SIZE)),
    st.builds(lambda tag, at, to: flip(encode_frame(_DRIVE_PAYLOAD[:-TAG_SIZE] + tag), at, to),
              st.binary(min_size=TAG_SIZE, max_size=TAG_SIZE), st.integers(0, 99),
              st.integers(0, 254)),
    st.builds(lambda tag, n: encode_frame(_DRIVE_PAYLOAD[:-TAG_SIZE] + tag)[:n] + b"\x00",
              st.binary(min_size=TAG_SIZE, max_size=TAG_SIZE), st.integers(1, 60)),
    # Garbage (it may run into the next frame, which is then not an ESTOP any more) and
    # idle delimiters.
    st.binary(max_size=120),
    st.integers(1, 3).map(lambda n: b"\x00" * n),
)


@dataclass(frozen=True, slots=True)
class Feed:
    """One read: how many bytes, after how long [s], how many frames at most, and how many
    of the frames checked before it the link accepted (tokens given back)."""

    size: int
    dt: float
    max_frames: int | None
    refunds: int


_feeds = st.builds(Feed, st.one_of(st.integers(1, 80), st.integers(1, 3000)),
                   st.sampled_from([0.0, 1e-4, 2e-3, 0.05, 1.0]),
                   st.one_of(st.none(), st.integers(1, 4)), st.integers(0, 3))


def expected_estops(stream: bytes, max_payload: int) -> list[tuple[int, bytes]]:
    """Every ESTOP frame of the stream: its delimiter's offset and its payload."""
    out = []
    start = 0
    while (end := stream.find(b"\x00", start)) >= 0:
        found = FrameDecoder(max_payload).feed(stream[start:end + 1])
        if found and is_estop(found[0]):
            out.append((end, found[0]))
        start = end + 1
    return out


@settings(max_examples=examples(150))
@given(pieces=st.lists(_pieces, max_size=80), feeds=st.lists(_feeds, min_size=1, max_size=30),
       rate=st.sampled_from([1.0, 50.0, 500.0]), burst=st.sampled_from([1.0, 3.0, 20.0, 200.0]),
       max_payload=st.sampled_from([64, MAX_PAYLOAD]))
def test_every_estop_is_reported_by_the_batch_that_completes_it(
        pieces: list[bytes], feeds: list[Feed], rate: float, burst: float,
        max_payload: int) -> None:
    stream = b"".join(pieces)
    estops = expected_estops(stream, max_payload)
    # Told apart by their payloads (a twin would be indistinguishable from a re-report).
    assume(len({p for _, p in estops}) == len(estops))
    intake = FrameIntake(max_payload, check_rate=rate, check_burst=burst)
    at, now = 0, 0.0
    searched = 0
    real_find = intake_module.find_estops

    def counting_find(frames: bytes) -> EstopsFound:
        nonlocal searched
        searched += len(frames)
        return real_find(frames)

    with patch.object(intake_module, "find_estops", counting_find):
        k = 0
        while at < len(stream) or intake.has_backlog:
            f = feeds[k % len(feeds)]
            k += 1
            chunk = stream[at:at + f.size]
            now += f.dt
            batch = intake.feed(chunk, now, f.max_frames)
            done = [p for end, p in estops if at <= end < at + len(chunk)]
            at += len(chunk)
            checked = {p for p in batch.payloads if is_estop(p)}
            missed = [p for p in done if p not in checked]
            # Completed now and not checked now: found, all of them, the first reported.
            assert batch.estops_found == len(missed)
            assert batch.estops == tuple(missed[:1])
            if missed:
                event("an ESTOP found " + ("in the backlog" if intake.has_backlog else
                                           "among the frames shed"))
            if f.max_frames is not None:
                assert len(batch.payloads) <= f.max_frames
            for _ in range(f.refunds):
                intake.refund()
    # Each byte was searched at most once, however many calls its frame waited through.
    assert searched <= len(stream)
    # And every frame was checked, shed or dropped (idle delimiters are no frames).
    c = intake.counters
    whole = stream[:stream.rfind(b"\x00") + 1]
    assert c.frames + c.corrupted + c.dropped + c.shed == len(
        [f for f in whole.split(b"\x00") if f])


def test_an_estop_only_flood_is_searched_in_bulk() -> None:
    """A flood of ESTOP look-alikes (bad CRCs) with one real ESTOP at its end: found, with
    nothing capped, and the real ones of an ESTOP-only flood all counted."""
    real = estop(False)
    fake = flip(real, len(real) - 2, real[-2])  # the CRC's last byte changed
    intake = FrameIntake(MAX_PAYLOAD, check_rate=1.0, check_burst=1.0)
    batch = intake.feed(fake * 4000 + real, 0.0)
    assert intake.counters.corrupted == 1  # the budget: one frame checked
    assert batch.estops_found == 1 and is_estop(batch.estops[0])
    assert batch.shed == 4000
    batch = intake.feed(estop(True) * 3000, 0.0)
    assert batch.estops_found == 3000 and batch.shed == 3000


def test_the_bucket_refills_at_its_rate_and_accepted_frames_refund() -> None:
    flood = garbage_drive()
    intake = FrameIntake(MAX_PAYLOAD, check_rate=100.0, check_burst=10.0)
    assert len(intake.feed(flood * 50, 0.0).payloads) == 10
    assert len(intake.feed(flood * 50, 0.05).payloads) == 5  # 100/s for 50 ms
    assert len(intake.feed(flood * 50, 0.05).payloads) == 0
    intake.refund()
    intake.refund()
    assert len(intake.feed(flood * 50, 0.05).payloads) == 2
    assert intake.counters.shed == 50 * 4 - 17
    for _ in range(100):
        intake.refund()
    assert intake.tokens == 10.0  # never above the burst


def test_overlong_and_cut_frames_are_dropped_and_the_stream_resyncs() -> None:
    good = encode_frame(b"hello")
    intake = FrameIntake(64, check_rate=1e6, check_burst=1e6)
    batch = intake.feed(b"\x01" * 300, 0.0)  # no delimiter, longer than any frame
    assert batch.payloads == ()
    assert intake.feed(b"\x01" * 10 + b"\x00" + good, 0.0).payloads == (b"hello",)
    assert intake.counters.dropped == 1
    intake.feed(good[:3], 0.0)
    intake.reset()  # the port was reopened mid-frame
    assert intake.feed(good, 0.0).payloads == (b"hello",)
    assert intake.counters.dropped == 2


def test_bad_budgets_are_refused() -> None:
    with pytest.raises(ValueError, match="check_rate"):
        FrameIntake(64, check_rate=0.0)
    with pytest.raises(ValueError, match="check_burst"):
        FrameIntake(64, check_burst=0.5)
