"""The mode table: every allowed transition, every refused one, history and logging."""

from __future__ import annotations

import logging

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.budget import examples
from yamabico.errors import YamabicoError
from yamabico.states import ALLOWED, Mode, StateMachine, TransitionError

ALL_PAIRS = [(a, b) for a in Mode for b in Mode]
ALLOWED_PAIRS = [(a, b) for a, b in ALL_PAIRS if b in ALLOWED[a]]
REFUSED_PAIRS = [(a, b) for a, b in ALL_PAIRS if b not in ALLOWED[a]]


def test_table_covers_every_mode() -> None:
    assert set(ALLOWED) == set(Mode)


@pytest.mark.parametrize(("source", "target"), ALLOWED_PAIRS, ids=lambda m: m.name)
def test_allowed_transition(source: Mode, target: Mode) -> None:
    sm = StateMachine(source, t=1.0)
    tr = sm.to(target, "because", t=2.5)
    assert sm.mode is target
    assert sm.reason == "because"
    assert sm.since == 2.5
    assert (tr.source, tr.target, tr.t, tr.reason) == (source, target, 2.5, "because")
    assert sm.history == (tr,)


@pytest.mark.parametrize(("source", "target"), REFUSED_PAIRS, ids=lambda m: m.name)
def test_refused_transition(source: Mode, target: Mode) -> None:
    sm = StateMachine(source, t=1.0)
    with pytest.raises(TransitionError) as info:
        sm.to(target, "why not", t=2.0)
    assert isinstance(info.value, YamabicoError)
    assert info.value.source is source and info.value.target is target
    assert source.name in str(info.value) and target.name in str(info.value)
    # Nothing changed.
    assert sm.mode is source and sm.history == () and sm.since == 1.0
    assert sm.try_to(target, "why not", 3.0) is False
    assert sm.mode is source


def test_key_rules_of_the_table() -> None:
    # Self-transitions are never transitions.
    assert all(m not in ALLOWED[m] for m in Mode)
    # An emergency stop is reachable from everywhere; a fault from everywhere but ESTOP.
    assert all(Mode.ESTOP in ALLOWED[m] for m in Mode if m is not Mode.ESTOP)
    assert all(Mode.FAULT in ALLOWED[m] for m in Mode if m not in (Mode.FAULT, Mode.ESTOP))
    # The only way out of FAULT/ESTOP is IDLE (via reset), besides FAULT -> ESTOP.
    assert ALLOWED[Mode.ESTOP] == {Mode.IDLE}
    assert ALLOWED[Mode.FAULT] == {Mode.IDLE, Mode.ESTOP}
    # FOLLOWING is reached only from PLANNING (a plan must exist).
    assert [m for m in Mode if Mode.FOLLOWING in ALLOWED[m]] == [Mode.PLANNING]
    assert [m for m in Mode if Mode.ARRIVED in ALLOWED[m]] == [Mode.FOLLOWING]


def test_transitions_are_logged(caplog: pytest.LogCaptureFixture) -> None:
    sm = StateMachine()
    with caplog.at_level(logging.INFO, logger="yamabico.states"):
        sm.to(Mode.PLANNING, "goal given", 0.5)
        sm.to(Mode.FAULT, "no wheel feedback", 0.7)
    msgs = [(r.levelno, r.getMessage()) for r in caplog.records]
    assert (logging.INFO, "t=0.500 s: IDLE -> PLANNING: goal given") in msgs
    assert (logging.ERROR, "t=0.700 s: PLANNING -> FAULT: no wheel feedback") in msgs


def test_history_limit() -> None:
    sm = StateMachine(history_limit=3)
    for i in range(5):
        sm.to(Mode.MANUAL if sm.mode is Mode.IDLE else Mode.IDLE, f"step {i}", float(i))
    assert [tr.reason for tr in sm.history] == ["step 2", "step 3", "step 4"]
    with pytest.raises(ValueError, match="history_limit"):
        StateMachine(history_limit=0)


@settings(max_examples=examples(100))
@given(st.lists(st.sampled_from(list(Mode)), max_size=40))
def test_random_requests_follow_the_table(targets: list[Mode]) -> None:
    sm = StateMachine()
    t = 0.0
    for target in targets:
        before = sm.mode
        t += 0.01
        ok = sm.try_to(target, "random", t)
        assert ok == (target in ALLOWED[before])
        assert sm.mode is (target if ok else before)
        assert sm.stopped == (sm.mode in (Mode.FAULT, Mode.ESTOP))
    for a, b in zip(sm.history, sm.history[1:], strict=False):
        assert a.target is b.source and b.t > a.t
    # Leaving ESTOP always went to IDLE.
    assert all(tr.target is Mode.IDLE for tr in sm.history if tr.source is Mode.ESTOP)
