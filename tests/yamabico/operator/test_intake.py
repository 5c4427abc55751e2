"""The operator link's intake: a checking budget, shedding, and ESTOP found in a flood."""

from __future__ import annotations

import itertools
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.framing import FrameDecoder, encode_frame
from tests.budget import examples
from yamabico.operator import MAX_PAYLOAD, Drive, Estop, FrameIntake, LinkCodec, Role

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


@settings(max_examples=examples(40))
@given(n_before=st.integers(0, 400), n_after=st.integers(0, 50), auth=st.booleans(),
       cuts=st.lists(st.integers(0, 100_000), max_size=8))
def test_an_estop_is_found_among_the_frames_shed(n_before: int, n_after: int, auth: bool,
                                                 cuts: list[int]) -> None:
    flood = garbage_drive()
    stream = flood * n_before + estop(auth) + flood * n_after
    intake = FrameIntake(MAX_PAYLOAD, check_rate=1.0, check_burst=5.0)
    checked: list[bytes] = []
    found: list[bytes] = []
    shed = 0
    for chunk in cut(stream, cuts):
        batch = intake.feed(chunk, 0.0)  # no time passes: the budget is the burst
        checked += batch.payloads
        found += batch.estops
        shed += batch.shed
    total = n_before + 1 + n_after
    assert len(checked) == min(5, total)
    estops_checked = sum(p[1] == 0x05 for p in checked)
    assert estops_checked + len(found) == 1  # the ESTOP, checked or found, exactly once
    assert len(checked) + len(found) + shed == total
    assert intake.counters.shed == shed
    if found:
        inb = LinkCodec(KEY, Role.ROBOT, session=bytes(8)).open(found[0])
        assert isinstance(inb.message, Estop)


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
