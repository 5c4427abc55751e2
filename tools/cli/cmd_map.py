"""``yamabico map``: import ROS occupancy-grid maps and check map files.

``yamabico map import MAP.yaml --out map.json`` turns a ROS ``map_server`` map (YAML and
its image: PGM, PNG, ...) into a Yamabico map file and prints a one-line summary;
``yamabico map check MAP`` loads a map file, a bundled map by name or a ROS YAML (imported
on the spot with the same options) and prints what the planner will see.

A laser-scanned map gives one wall per pixel edge. ``--cell-size M`` (a multiple of the
map's resolution) vectorises square cells of ``M`` metres instead, each free only if all
its pixels are free, and ``--close-gaps M`` fills free slits and notches narrower than
``M`` metres; both only ever turn free space occupied (see :mod:`planner.world`).

``--json`` prints one JSON line instead: for ``import`` ``{"out", "files", "name",
"width", "height", "cells_occupied", "cells_free", "cells_unknown", "walls",
"obstacles", "free_area_m2", "specks_dropped", "pinches_closed", "pockets_filled",
"cell_size_m", "resample_cells", "close_gaps_m", "gap_cells", "notes"}``; for ``check``
``{"name", "source", "walls", "free_area_m2", "bounds": [xmin, ymin, xmax, ymax],
"obstacles", "warnings"}`` (lengths [m], areas [m^2]).

Handlers return the exit code: 0 on success, 2 on bad input, with one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from planner.errors import MapError
from planner.world import MapData, import_ros_map_report, save_map

from .common import add_import_options, add_json_option, import_settings, json_line, read_map
from .common import fail as _fail


def _region_path(out: Path, index: int) -> Path:
    """``map.json``, ``map-2.json``, ``map-3.json``, ... for the kept free regions."""
    return out if index == 0 else out.with_name(f"{out.stem}-{index + 1}{out.suffix}")


def _cmd_import(args: argparse.Namespace) -> int:
    try:
        import_settings(args)
    except ValueError as exc:
        return _fail(str(exc))
    out = Path(args.out)
    try:
        with warnings.catch_warnings():
            # merges are reported through MapData.warnings; keep stderr to our own lines
            warnings.simplefilter("ignore")
            report = import_ros_map_report(
                args.yaml,
                unknown_is_free=args.unknown_free,
                min_speck_area=args.min_speck,
                name=args.name,
                keep="all" if args.keep_all else "largest",
                cell_size=args.cell_size,
                close_gaps=args.close_gaps,
            )
    except MapError as exc:
        return _fail(str(exc))
    written: list[Path] = []
    try:
        for index, region in enumerate(report.regions):
            path = _region_path(out, index)
            save_map(region, path)
            written.append(path)
    except OSError as exc:
        return _fail(f"{out}: cannot write the map ({exc.strerror or exc})")
    data = report.map_data
    if args.json:
        print(json_line({
            "out": str(out), "files": [str(p) for p in written], "name": data.name,
            "width": report.width, "height": report.height,
            "cells_occupied": report.cells_occupied, "cells_free": report.cells_free,
            "cells_unknown": report.cells_unknown, "walls": report.wall_count,
            "obstacles": len(data.obstacles), "free_area_m2": data.free_area,
            "specks_dropped": report.specks_dropped, "pinches_closed": report.pinches_closed,
            "pockets_filled": report.pockets_filled, "cell_size_m": report.cell_size,
            "resample_cells": report.resample_cells, "close_gaps_m": report.close_gaps,
            "gap_cells": report.gap_cells, "notes": list(report.notes),
        }))
        return 0
    for note in report.notes:
        print(f"note: {note}", file=sys.stderr)
    extra = ""
    if args.cell_size is not None:
        extra += (
            f", resampled to {report.cell_size:g} m cells "
            f"({report.resample_cells} free cells blocked)"
        )
    if args.close_gaps > 0.0:
        extra += (
            f", gaps below {report.close_gaps:g} m closed ({report.gap_cells} free cells filled)"
        )
    if len(written) > 1:
        extra += f", {len(written) - 1} more region(s) beside it"
    print(
        f"wrote {out}: map {data.name!r}, {report.width} x {report.height} cells "
        f"({report.cells_occupied} occupied, {report.cells_free} free, "
        f"{report.cells_unknown} unknown), {report.wall_count} walls, "
        f"{len(data.obstacles)} obstacles, free area {data.free_area:.2f} m^2, "
        f"{report.specks_dropped} specks dropped, {report.pinches_closed} pinches closed, "
        f"{report.pockets_filled} free pockets filled{extra}"
    )
    return 0


def _summary(data: MapData, walls: int) -> list[str]:
    b = data.bounds
    lines = [
        f"name: {data.name}",
        f"source: {data.source}",
        f"walls: {walls}",
        f"free area: {data.free_area:.3f} m^2",
        f"bounding box: x {b.xmin:g} .. {b.xmax:g} m, y {b.ymin:g} .. {b.ymax:g} m "
        f"({b.width:g} x {b.height:g} m)",
        f"obstacles: {len(data.obstacles)}",
        f"warnings: {len(data.warnings)}",
    ]
    lines.extend(f"  {w}" for w in data.warnings)
    return lines


def _cmd_check(args: argparse.Namespace) -> int:
    try:
        data = read_map(args.file, import_settings(args))
    except (MapError, ValueError) as exc:
        return _fail(str(exc))
    # The walls are the free rings' edges; the world's distance index is the planner's
    # business, not the check's (on some outlines it is far larger than the map).
    walls = sum(len(ring) for ring in data.free_rings())
    if args.json:
        b = data.bounds
        print(json_line({
            "name": data.name, "source": data.source, "walls": walls,
            "free_area_m2": data.free_area, "bounds": [b.xmin, b.ymin, b.xmax, b.ymax],
            "obstacles": len(data.obstacles), "warnings": [str(w) for w in data.warnings],
        }))
        return 0
    print("\n".join(_summary(data, walls)))
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``map`` command and its ``import`` and ``check`` sub-commands.

    Parameters
    ----------
    subparsers
        The sub-command table of the ``yamabico`` parser.
    """
    parser = subparsers.add_parser(
        "map",
        help="import ROS maps, check map files",
        description="Import ROS map_server maps and check Yamabico map files.",
    )
    sub = parser.add_subparsers(dest="map_command", metavar="SUBCOMMAND")
    sub.required = True

    imp = sub.add_parser(
        "import",
        help="convert a ROS map_server map (YAML + image) to a map file",
        description=(
            "Convert a ROS map_server occupancy grid (YAML + PGM, PNG, ...) into a rectilinear "
            "Yamabico map: the largest free region becomes the building, occupied islands "
            "inside it the obstacles. A laser-scanned map gives one wall per pixel edge; "
            "--cell-size and --close-gaps give fewer, longer walls and only ever turn free "
            "space occupied."
        ),
    )
    imp.add_argument("yaml", metavar="MAP.yaml", help="the map_server YAML file")
    imp.add_argument("--out", required=True, metavar="FILE", help="map file to write (JSON)")
    add_import_options(imp)
    imp.add_argument("--name", default=None, help="map name (default: the YAML file's stem)")
    imp.add_argument(
        "--keep-all",
        action="store_true",
        help="also write every other free region, as FILE-2.json, FILE-3.json, ...",
    )
    add_json_option(imp, "the summary")
    imp.set_defaults(func=_cmd_import)

    chk = sub.add_parser(
        "check",
        help="load a map and print its summary",
        description=("Load a map file, a bundled map by name or a ROS map_server YAML "
                     "(imported with the options below) and print its summary."),
    )
    chk.add_argument("file", metavar="MAP",
                     help="a map file, the name of a bundled map, or a ROS map_server YAML")
    add_import_options(chk)
    add_json_option(chk, "the summary")
    chk.set_defaults(func=_cmd_check)
