"""The methods benchmark: the row arithmetic and a smoke run (no timing asserts)."""

from __future__ import annotations

from tools.bench.methods import COLUMNS, MethodRow, bench_methods


def test_row_figures() -> None:
    row = MethodRow("office", "sensor", 1.234, 4, 4, 3, (5.0, 7.0, 9.0), (6.0, 8.0, 20.0),
                    (0.1, 0.2, 0.3, 0.4))
    cells = row.cells()
    assert len(cells) == len(COLUMNS)
    assert cells[:5] == ["office", "sensor", "1.23", "4", "75%"]
    assert cells[5:8] == ["7.00", "8.00", "0.25"]
    # fewer queries run than asked (budget), and a row without a net
    assert MethodRow("m", "x", 0.5, 10, 2, 0, (), (), (0.1, 0.2)).cells()[3:6] == [
        "2/10", "0%", "-"
    ]
    empty = MethodRow("m", "nominal", None, 5, 0, 0, (), (), (), "not available: x").cells()
    assert empty[2:5] == ["-", "0/5", "-"]
    assert empty[-1] == "not available: x"


def test_smoke_on_a_small_office() -> None:
    res = bench_methods(2, rooms=(2,), office=False,
                        methods=("sensor", "visibility", "no-such-method"), budget=60.0)
    assert res.columns == COLUMNS
    assert [r[1] for r in res.rows] == ["sensor", "visibility", "no-such-method"]
    sensor, vis, bogus = res.rows
    assert sensor[3] == "2" and sensor[4].endswith("%")
    assert vis[2] != "-"  # built
    assert bogus[2] == "-" and bogus[-1].startswith("build failed: ValueError")
    assert any("2 queries per map" in n for n in res.notes)


def test_large_visibility_nets_are_a_row_not_a_wait() -> None:
    res = bench_methods(1, rooms=(2,), office=False, methods=("visibility",), quick=True,
                        max_circles=1)
    (row,) = res.rows
    assert row[2] == "-" and row[-1].startswith("not built:")
