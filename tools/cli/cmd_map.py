"""``yamabico map``: import ROS occupancy-grid maps and check map files.

``yamabico map import MAP.yaml --out map.json`` turns a ROS ``map_server`` map (YAML +
PGM) into a Yamabico map file and prints a one-line summary; ``yamabico map check FILE``
loads a map file (or a bundled map by name) and prints what the planner will see.

A laser-scanned map gives one wall per pixel edge. ``--cell-size M`` (a multiple of the
map's resolution) vectorises square cells of ``M`` metres instead, each free only if all
its pixels are free, and ``--close-gaps M`` fills free slits and notches narrower than
``M`` metres; both only ever turn free space occupied (see :mod:`planner.world`).

Handlers return the exit code: 0 on success, 2 on bad input, with one line on stderr.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

from planner.errors import MapError
from planner.world import MapData, import_ros_map_report, load_map, save_map
from tools.cli.common import fail as _fail


def _region_path(out: Path, index: int) -> Path:
    """``map.json``, ``map-2.json``, ``map-3.json``, ... for the kept free regions."""
    return out if index == 0 else out.with_name(f"{out.stem}-{index + 1}{out.suffix}")


def _cmd_import(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.min_speck) and args.min_speck >= 0.0):
        return _fail(f"--min-speck must be a number >= 0, got {args.min_speck}")
    if args.cell_size is not None and not (math.isfinite(args.cell_size) and args.cell_size > 0):
        return _fail(f"--cell-size must be positive, got {args.cell_size}")
    if not (math.isfinite(args.close_gaps) and args.close_gaps >= 0.0):
        return _fail(f"--close-gaps must be >= 0, got {args.close_gaps}")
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
    for note in report.notes:
        print(f"note: {note}", file=sys.stderr)
    data = report.map_data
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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # listed from MapData.warnings instead
            data = load_map(args.file)
    except MapError as exc:
        return _fail(str(exc))
    # The walls are the free rings' edges; the world's distance index is the planner's
    # business, not the check's (on some outlines it is far larger than the map).
    walls = sum(len(ring) for ring in data.free_rings())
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
        help="convert a ROS map_server map (YAML + PGM) to a map file",
        description=(
            "Convert a ROS map_server occupancy grid (YAML + PGM) into a rectilinear "
            "Yamabico map: the largest free region becomes the building, occupied islands "
            "inside it the obstacles. A laser-scanned map gives one wall per pixel edge; "
            "--cell-size and --close-gaps give fewer, longer walls and only ever turn free "
            "space occupied."
        ),
    )
    imp.add_argument("yaml", metavar="MAP.yaml", help="the map_server YAML file")
    imp.add_argument("--out", required=True, metavar="FILE", help="map file to write (JSON)")
    imp.add_argument(
        "--unknown-free",
        action="store_true",
        help="count unknown cells as free (default: occupied)",
    )
    imp.add_argument(
        "--min-speck",
        type=float,
        default=0.05,
        metavar="M2",
        help="drop occupied specks and free pockets below this area [m^2] (default 0.05)",
    )
    imp.add_argument(
        "--cell-size",
        type=float,
        default=None,
        metavar="M",
        help=(
            "vectorise square cells of M metres, a multiple of the map's resolution, "
            "aligned on its origin: a cell is free only if all its pixels are free "
            "(fewer, longer walls; default: the map's own cells)"
        ),
    )
    imp.add_argument(
        "--close-gaps",
        type=float,
        default=0.0,
        metavar="M",
        help=(
            "fill free slits and notches narrower than M metres (closing of the occupied "
            "cells with a square of M rounded up to whole cells; never frees a cell; "
            "default 0: off)"
        ),
    )
    imp.add_argument("--name", default=None, help="map name (default: the YAML file's stem)")
    imp.add_argument(
        "--keep-all",
        action="store_true",
        help="also write every other free region, as FILE-2.json, FILE-3.json, ...",
    )
    imp.set_defaults(func=_cmd_import)

    chk = sub.add_parser(
        "check",
        help="load a map file and print its summary",
        description="Load a map file (or a bundled map by name) and print its summary.",
    )
    chk.add_argument("file", metavar="FILE", help="a map file, or the name of a bundled map")
    chk.set_defaults(func=_cmd_check)
