"""The host's reference timing."""

from __future__ import annotations

import pytest

from tools.bench import host


def test_reference_is_the_fastest_of_its_timings(monkeypatch: pytest.MonkeyPatch) -> None:
    ticks = iter([0.0, 0.004, 1.0, 1.003, 2.0, 2.005])
    monkeypatch.setattr(host.time, "perf_counter", lambda: next(ticks))
    assert host.reference_ms(repeats=3, iterations=10) == pytest.approx(3.0)


def test_reference_times_the_loop() -> None:
    assert 0.0 < host.reference_ms(repeats=1, iterations=1000) < 1e3


@pytest.mark.parametrize(("repeats", "iterations"), [(0, 10), (1, 0)])
def test_reference_refuses_no_work(repeats: int, iterations: int) -> None:
    with pytest.raises(ValueError, match="must be >= 1"):
        host.reference_ms(repeats=repeats, iterations=iterations)
