"""The real-maps benchmark: absent maps are a row, and a small scanned map runs through."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tools.bench.realmaps import COLUMNS, MAPS, bench_realmaps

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
    res = bench_realmaps(1, maps_dir=tmp_path)
    assert res.columns == COLUMNS
    assert [r[0] for r in res.rows] == [name for name, _ in MAPS]
    assert all(r[6] == "0" for r in res.rows)
    assert sum("is absent" in n for n in res.notes) == len(MAPS)


def test_a_scanned_floor_is_imported_netted_and_planned(tmp_path: Path) -> None:
    _scan(tmp_path, MAPS[0][1])
    res = bench_realmaps(3, maps_dir=tmp_path)
    first = res.rows[0]
    assert first[6] == "3" and first[7].endswith("%") and first[1] != "-"
    assert int(first[5]) > 0  # smoothed turns
    assert any("0 of" in n and "failed re-validation" in n for n in res.notes)
