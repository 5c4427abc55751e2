"""The query-planner benchmark: a smoke run and the table's arithmetic (no timing asserts)."""

from __future__ import annotations

import re

import pytest

from planner.geometry import Pose
from tools.bench.ompl import ompl_available
from tools.bench.plan import COLUMNS, QueryOutcome, _row, bench_plan
from tools.bench.queries import Query


def _outcome(ok: bool, seconds: float, length: float | None = None,
             c2: bool | None = None, other_stops: int = 0) -> QueryOutcome:
    q = Query(Pose(0.0, 0.0, 0.0), Pose(1.0, 1.0, 0.0))
    return QueryOutcome(q, seconds, ok, None if ok else "no merge candidate", length,
                        c2 if ok else None, True if ok else None,
                        other_stops if ok else None)


def test_row_figures() -> None:
    outcomes = [
        _outcome(True, 0.010, 5.0, True),
        _outcome(True, 0.030, 7.0, False, other_stops=2),
        _outcome(False, 0.002),
        _outcome(True, 0.020, 9.0, True),
    ]
    row = _row("ours", outcomes)
    assert len(row) == len(COLUMNS)
    assert row[:3] == ["ours", "4", "75.0%"]
    assert row[3] == "15.0"  # median of 2, 10, 20, 30 ms
    assert float(row[4]) == pytest.approx(28.5, abs=0.05)  # p95, linear interpolation
    assert row[5] == "7.00"  # over the solved queries only
    assert row[6] == "67%"
    assert row[7] == "33%"  # one of the three paths stops without reversing
    assert _row("none", [_outcome(False, 0.001)])[5:] == ["-", "-", "-"]


def test_bench_plan_smoke() -> None:
    res = bench_plan(n_queries=3, seed=0, with_ompl=False)
    assert res.columns == COLUMNS
    assert [r[0] for r in res.rows] == ["ours (length cost)", "ours (sonar cost, the default)"]
    for row in res.rows:
        assert row[1] == "3"
        success = float(row[2].rstrip("%"))
        assert 0.0 <= success <= 100.0
        if success > 0:
            assert row[6] == "100%"  # every smooth piece is C2 with bounded curvature rate
            assert float(row[5]) > 0.0
    text = res.render()
    assert "OMPL baseline skipped (with_ompl=False)" in text
    for label in ("ours", "ours, sonar cost"):
        assert re.search(label + r", median query time: \d+\.\d ms \(goal <= 20 ms: "
                         r"(ok|MISSED)\)", text)
        assert re.search(label + r", p95 query time: \d+\.\d ms \(goal <= 50 ms: "
                         r"(ok|MISSED)\)", text)
    assert re.search(r"0 failed re-validation, 0 smooth pieces failed the C2 check", text)


@pytest.mark.skipif(not ompl_available(), reason="OMPL (the bench extra) missing")
def test_bench_plan_with_ompl_side_by_side() -> None:
    res = bench_plan(n_queries=1, seed=1, budget_s=0.2, with_ompl=True, n_ompl=1)
    labels = [r[0] for r in res.rows]
    assert labels[:3] == ["ours (length cost)", "ours (sonar cost, the default)",
                          "ours (length cost), on the 1 OMPL queries"]
    ompl_rows = [r for r in res.rows if r[0].startswith("OMPL")]
    assert ompl_rows, res.render()
    assert all(r[1] == "1" for r in ompl_rows)
    assert "OMPL ran the first 1 of the 1 queries" in res.render()


def test_bench_plan_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="n_queries"):
        bench_plan(n_queries=0, with_ompl=False)
    with pytest.raises(ValueError, match="n_ompl"):
        bench_plan(n_queries=1, n_ompl=-1, with_ompl=False)
