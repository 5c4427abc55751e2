"""The real-maps benchmark: absent maps are a row, a small scanned map runs through every
planner on the same queries, and the row figures are what they say."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tools.bench.ompl import ompl_available
from tools.bench.realmaps import COLUMNS, MAPS, Outcome, bench_config, bench_realmaps, row

FREE, OCCUPIED = 254, 0


def _scan(folder: Path, rel: str) -> None:
    """A 12 m x 6 m two-room floor at 5 cm cells, with a door, as map_server writes it."""
    res = 0.05
    h, w = round(6.0 / res), round(12.0 / res)
    pixels = np.full((h + 8, w + 8), OCCUPIED, dtype=np.uint8)
    pixels[4:-4, 4:-4] = FREE
    wall = 4 + w // 2
    pixels[4:-4, wall - 2:wall + 2] = OCCUPIED
    pixels[4 + h // 2 - 12:4 + h // 2 + 12, wall - 2:wall + 2] = FREE  # a 1.2 m door
    yaml = folder / rel
    yaml.parent.mkdir(parents=True, exist_ok=True)
    image = yaml.with_suffix(".pgm")
    hh, ww = pixels.shape
    image.write_bytes(f"P5\n{ww} {hh}\n255\n".encode() + pixels.tobytes())
    yaml.write_text(f"image: {image.name}\nresolution: {res}\norigin: [0.0, 0.0, 0.0]\n"
                    "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")


def test_absent_maps_are_rows_saying_so(tmp_path: Path) -> None:
    res = bench_realmaps(1, maps_dir=tmp_path, office=False)
    assert res.columns == COLUMNS
    assert [r[0] for r in res.rows] == [name for name, _ in MAPS]
    assert all(r[1] == "0" for r in res.rows)
    assert sum("is absent" in n for n in res.notes) == len(MAPS)


def test_a_scanned_floor_is_planned_by_ours_and_by_ompl_on_the_same_queries(
    tmp_path: Path,
) -> None:
    _scan(tmp_path, MAPS[0][1])
    res = bench_realmaps(2, maps_dir=tmp_path, office=False, rrtconnect_s=2.0, rrtstar_s=0.2)
    mine = [r for r in res.rows if r[0] == MAPS[0][0]]
    planners = ["ours", "ours, sonar cost (default)", "ours, lanes 0.2 m",
                "ours, lanes 0.2 m, sonar cost (default)"] + (
        ["OMPL RRTConnect (2 s)", "OMPL RRT* (0.2 s)"] if ompl_available() else [])
    assert [(r[1], r[2]) for r in mine] == [(f"{s} 2", p) for s in ("anywhere", "near")
                                            for p in planners]
    for r in mine:
        solved, n = (int(x) for x in r[3].split("/"))
        assert n == 2 and 0 <= solved <= 2
        assert r[COLUMNS.index("invalid")] == "0"  # no path failed its independent check
        share = r[COLUMNS.index("backward %")]
        assert share == "-" if solved == 0 else 0 <= float(share) <= 100
    text = res.render()
    assert "prepare" in text and "turns" in text
    assert re.search(r"near, ours: paths with a stop that is not a cusp, with the cost the robot "
                     r"drives \(sonar\): \d+% \(goal <= 5%: (ok|MISSED)\)", text)
    assert re.search(r"near, ours, lanes 0.2 m / every spine, query by query, length cost: "
                     r"length ratio geometric mean [\d.]+, largest [\d.]+, on the \d+ "
                     r"queries", text)
    if ompl_available():
        assert "clearance grid" in text
        assert re.search(r"anywhere, ours: ours / RRTConnect median time [\d.e+-]+ on the",
                         text)
        assert re.search(r"anywhere, ours, lanes 0.2 m: ours / RRT\* median length [\d.]+ on "
                         r"the \d+ queries both solve .*; reversals per path there [\d.]+ vs "
                         r"[\d.]+, length driven backward \d+% vs \d+%", text)
    else:
        assert "OMPL skipped" in text


def _outcome(ok: bool, seconds: float, length: float | None = None, reversals: int = 0,
             other: int = 0, valid: bool | None = None, backward: float = 0.0) -> Outcome:
    return Outcome(ok, seconds, length, reversals, backward, other, valid,
                   None if ok else "no path")


def test_row_figures() -> None:
    outcomes = [_outcome(True, 0.1, 10.0, 2, 1, True, 4.0),
                _outcome(True, 0.3, 30.0, 0, 0, True, 1.0),
                _outcome(False, 0.2), _outcome(True, 0.4, 99.0, 1, 1, False, 99.0)]
    r = row("m", "near", "ours", outcomes)
    assert len(r) == len(COLUMNS)
    assert r[:4] == ["m", "near 4", "ours", "2/4"]
    assert float(r[4]) == pytest.approx(0.25)  # median of every query's time
    assert float(r[5]) == pytest.approx(float(np.percentile([0.1, 0.3, 0.2, 0.4], 95)),
                                        abs=5e-4)
    assert r[6] == "20.0"  # the valid paths only
    assert r[7] == "1.0"
    assert r[8] == "12"  # 5 of the valid paths' 40 m driven backward
    assert r[9] == "1 (50%)" and r[10] == "1"


def test_a_row_without_a_solved_query_has_no_backward_share() -> None:
    r = row("m", "near", "ours", [_outcome(False, 0.2)])
    assert r[COLUMNS.index("backward %")] == "-"


def test_the_benchmark_robot() -> None:
    config = bench_config()
    limits = config.limits()
    assert (limits.r0, limits.kappa_max, limits.kappa_dot_max) == (0.25, 2.0, 4.0)
    assert (config.sonar.w_min, config.sonar.w_max) == (0.3, 1.5)


def test_bad_query_counts_are_value_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="n_queries"):
        bench_realmaps(0, maps_dir=tmp_path, office=False)
