"""Regenerate the bundled office map ``planner/data/office.json`` from its description.

The description is :func:`planner.world.office.office_layout`. ``python -m
tools.dev.make_office`` rewrites the file; ``--check`` only verifies that the file
matches the description (exit 1 when it does not).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from planner.world.maps import MapData
from planner.world.office import office_map


def default_path() -> Path:
    """Where the bundled office map lives in the source tree."""
    return Path(__file__).resolve().parents[2] / "planner" / "data" / "office.json"


def _ring_text(ring: list[list[float]]) -> str:
    return "[" + ", ".join(f"[{json.dumps(x)}, {json.dumps(y)}]" for x, y in ring) + "]"


def map_text(data: MapData) -> str:
    """The map file's text: the file format, one polygon per line, for readable diffs."""
    obj = data.to_json()
    lines = [
        "{",
        f'  "name": {json.dumps(obj["name"])},',
        f'  "units": {json.dumps(obj["units"])},',
        f'  "boundary": {_ring_text(obj["boundary"])},',
        '  "obstacles": [',
        ",\n".join(f"    {_ring_text(o)}" for o in obj["obstacles"]),
        "  ]",
        "}",
    ]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the office map; returns the exit code."""
    parser = argparse.ArgumentParser(prog="python -m tools.dev.make_office", description=__doc__)
    parser.add_argument("--out", type=Path, default=default_path(), help="map file to write")
    parser.add_argument(
        "--check", action="store_true", help="only compare the file with the description"
    )
    args = parser.parse_args(argv)
    text = map_text(office_map())
    if args.check:
        try:
            current = args.out.read_text(encoding="utf-8")
        except OSError as exc:
            sys.stderr.write(f"{args.out}: cannot read: {exc}\n")
            return 2
        if json.loads(current) != json.loads(text):
            sys.stderr.write(f"{args.out}: differs from the description; regenerate it\n")
            return 1
        return 0
    args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
