"""Smoke tests of the HAL benchmarks: tiny runs, sane figures, nothing left running.

No timing asserts: the figures only have to be positive and consistent with each other.
"""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import LinkCounters
from tests.budget import examples
from tools.bench.hal import (
    BACKENDS,
    FrameRate,
    bench_hal_frames,
    bench_sim_speed,
    measure_frames,
    measure_sim_speed,
)
from tools.bench.result import BenchResult

_FD_DIR = Path("/proc/self/fd")


def _open_fds() -> int | None:
    return len(os.listdir(_FD_DIR)) if _FD_DIR.is_dir() else None


def _number(cell: str) -> float:
    """A table cell like ``12,345`` or ``114x`` as a number."""
    return float(cell.replace(",", "").rstrip("x"))


@pytest.mark.parametrize("backend", BACKENDS)
def test_measure_frames_counts_cycles_and_frames_and_cleans_up(backend: str) -> None:
    threads = set(threading.enumerate())
    fds = _open_fds()
    run = measure_frames(backend, seconds=0.3)
    assert run.error is None
    assert run.backend == backend
    assert run.wall > 0.0
    assert run.cycles > 0
    c = run.counters
    # Every backend puts at least one frame on its link per setpoint.
    assert c.frames_out >= run.cycles
    assert c.frames_in > 0
    assert c.dropped >= 0 and c.corrupted >= 0
    assert run.has_transport == (backend != "sim")
    assert math.isclose(run.frames_per_second * run.wall, c.frames_in + c.frames_out)
    assert run.cycles_per_second > 0.0
    # Nothing the run started outlives it: threads, ptys, sockets, event-loop pipes.
    assert [t.name for t in threading.enumerate() if t not in threads] == []
    if fds is not None:
        assert _open_fds() == fds


def test_bench_hal_frames_reports_every_backend_with_positive_rates() -> None:
    res = bench_hal_frames(seconds=0.2)
    assert isinstance(res, BenchResult)
    assert [row[0] for row in res.rows] == list(BACKENDS)
    col = {name: i for i, name in enumerate(res.columns)}
    for row in res.rows:
        assert row[col["cycles"]] != "failed", res.render()
        for name in ("cycles", "cycles/s", "frames in/s", "frames out/s", "frames/s"):
            assert _number(row[col[name]]) > 0.0, (name, res.render())
        for name in ("dropped", "corrupted"):
            cell = row[col[name]]
            if row[0] == "sim":
                assert cell == "-"
            else:
                assert int(cell) >= 0
    # Error notes start with the backend's name and a colon; none is expected.
    assert not [n for n in res.notes if n.split(":")[0] in BACKENDS], res.render()
    assert "sim-can" in res.render()


def test_bench_sim_speed_reports_both_sonar_settings_and_the_goal() -> None:
    res = bench_sim_speed(seconds=0.5, repeats=1)
    assert len(res.rows) == 2
    col = {name: i for i, name in enumerate(res.columns)}
    for row in res.rows:
        median = _number(row[col["median sim s / wall s"]])
        worst = _number(row[col["worst"]])
        assert median > 0.0 and worst > 0.0
        assert worst <= median
        assert row[col["goal met"]] == ("yes" if median >= 100.0 else "no")
    assert "goal: at least 100x real time" in res.notes


def test_measure_sim_speed_gives_one_positive_ratio_per_repeat() -> None:
    ratios = measure_sim_speed(0.2, scan_period=0.0, repeats=2)
    assert len(ratios) == 2
    assert all(r > 0.0 and math.isfinite(r) for r in ratios)


@settings(max_examples=examples(20))
@given(st.one_of(st.floats(max_value=0.0), st.just(math.nan)))
def test_measure_frames_rejects_a_non_positive_duration(seconds: float) -> None:
    with pytest.raises(ValueError, match="seconds"):
        measure_frames("sim", seconds)


def test_bad_names_and_repeats_are_rejected() -> None:
    with pytest.raises(ValueError, match="unknown backend"):
        measure_frames("can", 0.1)
    with pytest.raises(ValueError, match="repeats"):
        measure_sim_speed(0.1, repeats=0)


@settings(max_examples=examples(50))
@given(
    wall=st.floats(min_value=1e-3, max_value=1e3),
    cycles=st.integers(0, 10**6),
    frames_in=st.integers(0, 10**6),
    frames_out=st.integers(0, 10**6),
)
def test_frame_rate_figures_are_counts_over_wall_time(
    wall: float, cycles: int, frames_in: int, frames_out: int
) -> None:
    run = FrameRate("sim", "in process", wall, cycles,
                    LinkCounters(frames_in=frames_in, frames_out=frames_out), False)
    assert run.frames == frames_in + frames_out
    assert math.isclose(run.cycles_per_second * wall, cycles, abs_tol=1e-9)
    assert math.isclose(run.frames_per_second * wall, frames_in + frames_out, abs_tol=1e-9)
    empty = FrameRate("sim", "in process", 0.0, 0, LinkCounters(), False, "failed")
    assert empty.frames_per_second == 0.0
