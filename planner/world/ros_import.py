"""Import of ROS ``map_server`` occupancy grids (YAML + image) as rectilinear maps.

The import classifies the cells as ``map_server`` does, counts unknown cells as occupied,
repairs the grid (diagonal pinches closed, specks dropped, the largest free region kept),
optionally makes it coarser, never freer (``cell_size``, ``close_gaps``), and traces the
free region's outline into the boundary and obstacle rings of a map
(:func:`import_ros_map_report`, :class:`RosImport`). ``docs/world.md`` describes each step
and the exact cell geometry.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from planner.errors import InvariantError, MapError
from planner.geometry import Pose
from planner.world.grid import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    BoolGrid,
    classify_cells,
    close_pinches,
    close_slits,
    coarsen_grid,
    label_components,
    trace_rings,
)
from planner.world.maps import MapData, map_from_polygons
from planner.world.rosfiles import RosMapYaml, read_image, read_map_yaml

# World coordinates of cell corners are rounded to this many decimals of a metre.
_DECIMALS = 9


# Relative error of a ratio of lengths still read as a whole number: 0.15 / 0.05 is
# 3.0000000000000004 in floating point.
_MULTIPLE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class GridVectorization:
    """Result of :func:`vectorize_grid`.

    Parameters
    ----------
    regions
        One map per kept free region, largest first; ``regions[0]`` is the main one.
    pinches_closed
        Free cells occupied to break diagonal pinches.
    specks_dropped
        Occupied components removed for being smaller than the speck area.
    speck_cells
        Cells in those components.
    pockets_filled
        Free components that were not kept and became occupied.
    pocket_cells
        Cells in those components.
    cell_size
        Side of the cells that were vectorised [m] (the resolution unless resampled).
    closing_width
        Side of the closing square [cells of ``cell_size``]; 0 or 1 when nothing was
        closed.
    resample_cells
        Free cells (after the repairs at the map's resolution) that the resampling
        occupied because they share a coarse cell with an occupied one.
    gap_cells
        Free cells that the closing occupied.

    Notes
    -----
    Every cell count is in cells of the map's own grid (``resolution`` squared), also
    for repairs made on the coarse grid, so counts add up and times ``resolution ** 2``
    are areas. The repair counts include both passes when the grid was resampled or
    closed.
    """

    regions: tuple[MapData, ...]
    pinches_closed: int
    specks_dropped: int
    speck_cells: int
    pockets_filled: int
    pocket_cells: int
    cell_size: float
    closing_width: int = 0
    resample_cells: int = 0
    gap_cells: int = 0


@dataclass(frozen=True)
class RosImport:
    """What :func:`import_ros_map_report` built and how.

    Parameters
    ----------
    map_data
        The map (the main free region).
    regions
        Every kept free region as its own map, largest first (``regions[0] is map_data``).
    meta
        The YAML file's content.
    width, height
        Size of the image [cells].
    cells_occupied, cells_free, cells_unknown
        Classification of the image's cells before any repair.
    pinches_closed, specks_dropped, speck_cells, pockets_filled, pocket_cells
        See :class:`GridVectorization` (cells of the image).
    cell_size
        Side of the cells that were vectorised [m]: ``cell_size`` if given, else the
        resolution.
    close_gaps
        The gap width asked for [m] (0: no closing).
    closing_width
        Side of the closing square [cells of ``cell_size``].
    resample_cells, gap_cells
        Free image cells occupied by the resampling and by the closing; see
        :class:`GridVectorization`.
    notes
        Everything assumed or repaired, in words (image fall-back, snapped yaw, ...).
    """

    map_data: MapData
    regions: tuple[MapData, ...]
    meta: RosMapYaml
    width: int
    height: int
    cells_occupied: int
    cells_free: int
    cells_unknown: int
    pinches_closed: int
    specks_dropped: int
    speck_cells: int
    pockets_filled: int
    pocket_cells: int
    cell_size: float
    close_gaps: float = 0.0
    closing_width: int = 0
    resample_cells: int = 0
    gap_cells: int = 0
    notes: tuple[str, ...] = field(default=())

    @property
    def resolution(self) -> float:
        """Side of a cell [m]."""
        return self.meta.resolution

    @property
    def origin(self) -> Pose:
        """World pose of the grid's lower-left corner ([m], [m], [rad])."""
        return self.meta.origin

    @property
    def wall_count(self) -> int:
        """Number of wall segments of :attr:`map_data` (one per polygon vertex)."""
        data = self.map_data
        rings = [data.boundary] + [r for o in data.obstacles for r in (o.exterior, *o.holes)]
        return sum(len(r) for r in rings)


def _to_world(
    vertices: NDArray[np.int64], resolution: float, origin: Pose, turns: int
) -> NDArray[np.float64]:
    local = vertices.astype(np.float64) * resolution
    x, y = local[:, 0], local[:, 1]
    # integer rotation matrices keep the coordinates exact (no cos(pi/2) = 6e-17)
    if turns == 1:
        x, y = -y, x
    elif turns == 2:
        x, y = -x, -y
    elif turns == 3:
        x, y = y, -x
    # rounding to 1e-9 m writes 7 x 0.1 as 0.7, not 0.7000000000000001; equal grid lines
    # stay equal, so the polygons stay rectilinear
    world: NDArray[np.float64] = np.stack([origin.x + x, origin.y + y], axis=1)
    return world.round(_DECIMALS)


def cell_factor(cell_size: float, resolution: float) -> int:
    """Side of a cell of ``cell_size`` in cells of ``resolution``.

    Parameters
    ----------
    cell_size
        Side of the coarse cells [m].
    resolution
        Side of the map's cells [m].

    Returns
    -------
    int
        ``cell_size / resolution``, which must be a whole number (to 1e-9 relative).

    Raises
    ------
    ValueError
        ``cell_size`` is not positive and finite, or not a whole multiple of
        ``resolution``; the message gives both numbers.
    """
    if not (math.isfinite(cell_size) and cell_size > 0.0):
        raise ValueError(f"cell size must be positive, got {cell_size}")
    ratio = cell_size / resolution
    factor = round(ratio)
    if factor < 1 or abs(ratio - factor) > _MULTIPLE_TOLERANCE * ratio:
        raise ValueError(
            f"cell size {cell_size} m is not a multiple of the map's resolution "
            f"{resolution} m (ratio {ratio:.6g})"
        )
    return int(factor)


def closing_width(close_gaps: float, cell_size: float) -> int:
    """Side [cells] of the closing square for gaps narrower than ``close_gaps``.

    Parameters
    ----------
    close_gaps
        Gap width [m], ``>= 0``.
    cell_size
        Side of a cell [m].

    Returns
    -------
    int
        ``ceil(close_gaps / cell_size)`` (a ratio within 1e-9 of a whole number counts as
        that number): the square fills axis-parallel free gaps of ``n`` cells exactly when
        ``n cell_size < close_gaps``.
    """
    if not (math.isfinite(close_gaps) and close_gaps >= 0.0):
        raise ValueError(f"close_gaps must be >= 0, got {close_gaps}")
    ratio = close_gaps / cell_size
    whole = round(ratio)
    # 0.15 / 0.05 is 3.0000000000000004: still three cells
    if abs(ratio - whole) <= _MULTIPLE_TOLERANCE * max(ratio, 1.0):
        return int(whole)
    return math.ceil(ratio)


@dataclass(frozen=True)
class _Repair:
    """One pass of pinch closing, speck dropping and region choice over a padded grid."""

    regions: NDArray[np.int64]  # 1..count on the kept free regions, 0 elsewhere
    count: int
    pinches: int
    specks: int
    speck_cells: int
    pockets: int
    pocket_cells: int


def _repair(
    grid: BoolGrid,
    *,
    weight: int,
    min_cells: float,
    keep: Literal["largest", "all"],
    seed: tuple[int, int] | None,
    seed_point: tuple[float, float] | None,
    after: str,
    source: str | None,
) -> _Repair:
    """Repair a padded y-up grid; sizes and cell counts are in ``weight`` map cells per cell.

    ``seed`` is the ``(row, column)`` of the seed's cell in ``grid`` (padding included);
    ``after`` names what made the grid, for errors ("" for the map's own grid).
    """
    grid, pinches = close_pinches(grid)

    # specks: the component holding the padding is the outside and always stays
    occ_labels, n_occ = label_components(grid)
    sizes = np.bincount(occ_labels.ravel(), minlength=n_occ + 1) * weight
    small = sizes < min_cells
    small[0] = False
    small[occ_labels[0, 0]] = False
    specks = int(small.sum())
    speck_cells = int(sizes[small].sum())
    grid = grid & ~small[occ_labels]

    free_labels, n_free = label_components(~grid)
    if n_free == 0:
        reason = f"no free cell is left {after}" if after else "the map has no free cell"
        raise MapError(reason, source=source)
    free_sizes = np.bincount(free_labels.ravel(), minlength=n_free + 1) * weight
    free_sizes[0] = 0
    by_size = np.argsort(-free_sizes[1:], kind="stable") + 1
    if keep == "all":
        kept = [int(k) for k in by_size if free_sizes[k] >= min_cells]
        if not kept:
            kept = [int(by_size[0])]
    else:
        kept = [int(by_size[0])]
    if seed is not None:
        seeded = int(free_labels[seed])
        if seeded == 0:
            where = f"an occupied cell {after}" if after else "an occupied cell"
            raise MapError(f"seed point {seed_point} lies in {where}", source=source)
        kept = [seeded] + [k for k in kept if k != seeded]
    keep_mask = np.zeros(n_free + 1, dtype=bool)
    keep_mask[kept] = True
    region_of = np.zeros(n_free + 1, dtype=np.int64)
    region_of[kept] = np.arange(1, len(kept) + 1)
    return _Repair(
        regions=region_of[free_labels],
        count=len(kept),
        pinches=pinches * weight,
        specks=specks,
        speck_cells=speck_cells,
        pockets=n_free - len(kept),
        pocket_cells=int(free_sizes[~keep_mask].sum()),
    )


def vectorize_grid(
    occupied: BoolGrid,
    resolution: float,
    origin: Pose | None = None,
    *,
    quarter_turns: int = 0,
    min_speck_area: float = 0.05,
    keep: Literal["largest", "all"] = "largest",
    seed: tuple[float, float] | None = None,
    name: str = "map",
    source: str | None = None,
    cell_size: float | None = None,
    close_gaps: float = 0.0,
) -> GridVectorization:
    """Turn an occupancy raster into rectilinear polygon maps.

    Parameters
    ----------
    occupied
        ``(H, W)`` boolean grid, row 0 at the top (image order); cells outside the grid
        count as occupied.
    resolution
        Side of a cell [m].
    origin
        World pose of the lower-left corner of the grid ([m], [m]); its yaw is ignored in
        favour of ``quarter_turns``. Default: the world origin.
    quarter_turns
        Rotation of the grid in the world, in multiples of 90 deg counter-clockwise.
    min_speck_area
        Occupied components and free regions smaller than this are dropped [m^2].
    keep
        ``"largest"``: one map of the largest free region; ``"all"``: one map for every
        free region of at least ``min_speck_area``, largest first.
    seed
        A world point [m]; when given, the free region containing it is the main map
        (``regions[0]``), whatever its size.
    name
        Name of the main map; the others are named ``name-2``, ``name-3``, ...
    source
        Recorded in the maps and in errors.
    cell_size
        Vectorise square cells of this side [m], a whole multiple of ``resolution``, laid
        from the grid's lower-left corner (see :func:`coarsen_grid`); a coarse cell is free
        only if all its cells are free after the repairs at ``resolution``.
    close_gaps
        Fill free gaps narrower than this [m] by a morphological closing of the occupied
        cells with a square of :func:`closing_width` cells (:func:`close_slits`), after
        the resampling.

    Returns
    -------
    GridVectorization
        The maps and what was repaired.

    Raises
    ------
    MapError
        No free region is left, or ``seed`` is not in a free cell.
    ValueError
        A bad argument, e.g. a ``cell_size`` that is not a multiple of ``resolution``.

    Notes
    -----
    With ``cell_size`` or ``close_gaps`` the grid is first repaired at ``resolution``
    exactly as without them (pinches, specks, region choice); the kept free regions are
    then coarsened and closed, which only occupies cells, and repaired once more at the
    new size. So the free space of every map returned lies inside the free space of the
    maps returned without the two options.
    """
    if resolution <= 0.0 or not math.isfinite(resolution):
        raise ValueError(f"resolution must be positive, got {resolution}")
    if min_speck_area < 0.0:
        raise ValueError(f"min_speck_area must be >= 0, got {min_speck_area}")
    if keep not in ("largest", "all"):
        raise ValueError(f"keep must be 'largest' or 'all', got {keep!r}")
    factor = 1 if cell_size is None else cell_factor(cell_size, resolution)
    width = closing_width(close_gaps, factor * resolution)
    origin = origin if origin is not None else Pose(0.0, 0.0, 0.0)
    turns = quarter_turns % 4
    # flip to y-up and surround with one ring of occupied cells: the outside of the image
    # is unknown, hence occupied
    grid = np.pad(np.asarray(occupied, dtype=bool)[::-1], 1, constant_values=True)
    # speck and region sizes stay in cells of the map's own grid at every cell size, so
    # that a component is never judged smaller on a coarse grid than on the fine one
    min_cells = min_speck_area / (resolution * resolution)
    seed_cell = (
        None
        if seed is None
        else _seed_cell(seed, resolution, origin, turns, (grid.shape[0] - 2, grid.shape[1] - 2))
    )
    if seed is not None and seed_cell is None:
        raise MapError(f"seed point {seed} lies outside the map's image", source=source)

    def padded(cell: tuple[int, int] | None, scale: int) -> tuple[int, int] | None:
        return None if cell is None else (cell[0] // scale + 1, cell[1] // scale + 1)

    fine = _repair(
        grid,
        weight=1,
        min_cells=min_cells,
        keep=keep,
        seed=padded(seed_cell, 1),
        seed_point=seed,
        after="",
        source=source,
    )
    final = fine
    resample_cells = 0
    gap_cells = 0
    if factor > 1 or width > 1:
        fine_occupied = fine.regions[1:-1, 1:-1] == 0
        coarse = coarsen_grid(fine_occupied, factor)
        weight = factor * factor
        resample_cells = int((~fine_occupied).sum()) - weight * int((~coarse).sum())
        coarse, filled = close_slits(coarse, width)
        gap_cells = filled * weight
        done = []
        if factor > 1:
            done.append(f"resampling to {factor * resolution:g} m cells")
        if width > 1:
            done.append(f"closing gaps narrower than {close_gaps:g} m")
        final = _repair(
            np.pad(coarse, 1, constant_values=True),
            weight=weight,
            min_cells=min_cells,
            keep=keep,
            seed=padded(seed_cell, factor),
            seed_point=seed,
            after=f"after {' and '.join(done)}",
            source=source,
        )
    rings = trace_rings(final.regions[1:-1, 1:-1])

    maps: list[MapData] = []
    for index in range(1, final.count + 1):
        own = [r for r in rings if r.region == index]
        outer = [r for r in own if r.area > 0]
        if len(outer) != 1:
            raise InvariantError(f"free region {index} has {len(outer)} outer rings")
        # coarse corners are scaled to fine corners in integers first, so that they land
        # on exactly the same floats as the fine grid's corners
        boundary = _to_world(outer[0].vertices * factor, resolution, origin, turns)
        holes = sorted((r for r in own if r.area < 0), key=lambda r: r.area)
        # a hole traced with the free region on its left runs clockwise; as an obstacle
        # it is given counter-clockwise
        obstacles = [_to_world(r.vertices[::-1] * factor, resolution, origin, turns) for r in holes]
        map_name = name if index == 1 else f"{name}-{index}"
        maps.append(map_from_polygons(boundary, obstacles, name=map_name, source=source))
    stages = (fine,) if final is fine else (fine, final)
    return GridVectorization(
        regions=tuple(maps),
        pinches_closed=sum(s.pinches for s in stages),
        specks_dropped=sum(s.specks for s in stages),
        speck_cells=sum(s.speck_cells for s in stages),
        pockets_filled=sum(s.pockets for s in stages),
        pocket_cells=sum(s.pocket_cells for s in stages),
        cell_size=resolution if cell_size is None else cell_size,
        closing_width=width,
        resample_cells=resample_cells,
        gap_cells=gap_cells,
    )


def _seed_cell(
    seed: tuple[float, float],
    resolution: float,
    origin: Pose,
    turns: int,
    shape: tuple[int, int],
) -> tuple[int, int] | None:
    """``(row, column)`` of the seed's cell in the y-up grid, ``None`` outside it."""
    dx, dy = seed[0] - origin.x, seed[1] - origin.y
    # undo the grid's rotation to find the seed's cell
    for _ in range(turns):
        dx, dy = dy, -dx
    i = math.floor(dx / resolution)
    j = math.floor(dy / resolution)
    rows, cols = shape
    if not (0 <= i < cols and 0 <= j < rows):
        return None
    return j, i


def import_ros_map_report(
    yaml_path: str | os.PathLike[str],
    *,
    unknown_is_free: bool = False,
    min_speck_area: float = 0.05,
    name: str | None = None,
    keep: Literal["largest", "all"] = "largest",
    seed: tuple[float, float] | None = None,
    cell_size: float | None = None,
    close_gaps: float = 0.0,
) -> RosImport:
    """Import a ROS ``map_server`` map and report what was done.

    Parameters
    ----------
    yaml_path
        The map's YAML file.
    unknown_is_free
        Count unknown cells as free (default: occupied, the safe reading).
    min_speck_area
        Occupied specks and free pockets smaller than this are dropped [m^2].
    name
        Name of the map; default the YAML file's stem.
    keep, seed
        Which free regions become maps; see :func:`vectorize_grid`.
    cell_size
        Vectorise square cells of this side [m], a whole multiple of the map's
        resolution, aligned on the map's origin; a coarse cell is free only if every
        image cell in it is free (unknown cells following ``unknown_is_free``). Default:
        the map's own cells.
    close_gaps
        Fill free slits and notches narrower than this [m] (morphological closing of the
        occupied cells, after the resampling); 0 closes nothing.

    Returns
    -------
    RosImport
        The map, every kept region and the counts of what was classified and repaired.

    Raises
    ------
    MapError
        Bad YAML or image (naming the file and the reason), a ``cell_size`` that is not
        a multiple of the map's resolution, a ``cell_size`` or ``close_gaps`` larger than
        the map, or no free cell.
    ValueError
        ``cell_size`` not positive, ``close_gaps`` or ``min_speck_area`` negative or not
        finite.
    """
    if cell_size is not None and not (math.isfinite(cell_size) and cell_size > 0.0):
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    if not (math.isfinite(close_gaps) and close_gaps >= 0.0):
        raise ValueError(f"close_gaps must be >= 0, got {close_gaps}")
    if not (math.isfinite(min_speck_area) and min_speck_area >= 0.0):
        raise ValueError(f"min_speck_area must be >= 0, got {min_speck_area}")
    meta = read_map_yaml(yaml_path)
    if cell_size is not None:
        # checked before the image is read: the answer depends only on the YAML
        try:
            cell_factor(cell_size, meta.resolution)
        except ValueError as exc:
            raise MapError(str(exc), source=str(meta.source)) from None
    image = read_image(meta.image)
    # Cells or gaps beyond the map's own size say nothing about it (and would cost
    # memory in proportion to their square).
    extent = max(image.pixels.shape) * meta.resolution
    for what, value in (("cell_size", cell_size), ("close_gaps", close_gaps)):
        if value is not None and value > extent:
            raise MapError(f"{what} {value:g} m is larger than the map itself "
                           f"({image.pixels.shape[1]} x {image.pixels.shape[0]} cells of "
                           f"{meta.resolution:g} m: {extent:g} m across)",
                           source=str(meta.source))
    cells = classify_cells(
        image,
        negate=meta.negate,
        occupied_thresh=meta.occupied_thresh,
        free_thresh=meta.free_thresh,
        mode=meta.mode,
    )
    occupied = cells == OCCUPIED
    unknown = cells == UNKNOWN
    blocked = occupied if unknown_is_free else occupied | unknown
    result = vectorize_grid(
        blocked,
        meta.resolution,
        meta.origin,
        quarter_turns=meta.quarter_turns,
        min_speck_area=min_speck_area,
        keep=keep,
        seed=seed,
        name=name if name is not None else meta.source.stem,
        source=str(meta.source),
        cell_size=cell_size,
        close_gaps=close_gaps,
    )
    notes = list(meta.notes) + [f"{meta.image.name}: {note}" for note in image.notes]
    if meta.mode == "scale" and bool(unknown.any()):
        notes.append("scale mode: cells between the thresholds follow the unknown-cell policy")
    height, width = cells.shape
    return RosImport(
        map_data=result.regions[0],
        regions=result.regions,
        meta=meta,
        width=width,
        height=height,
        cells_occupied=int(occupied.sum()),
        cells_free=int((cells == FREE).sum()),
        cells_unknown=int(unknown.sum()),
        pinches_closed=result.pinches_closed,
        specks_dropped=result.specks_dropped,
        speck_cells=result.speck_cells,
        pockets_filled=result.pockets_filled,
        pocket_cells=result.pocket_cells,
        cell_size=result.cell_size,
        close_gaps=close_gaps,
        closing_width=result.closing_width,
        resample_cells=result.resample_cells,
        gap_cells=result.gap_cells,
        notes=tuple(notes),
    )


def import_ros_map(
    yaml_path: str | os.PathLike[str],
    *,
    unknown_is_free: bool = False,
    min_speck_area: float = 0.05,
    name: str | None = None,
    keep: Literal["largest", "all"] = "largest",
    seed: tuple[float, float] | None = None,
    cell_size: float | None = None,
    close_gaps: float = 0.0,
) -> MapData:
    """Import a ROS ``map_server`` map (YAML + image) as a rectilinear polygon map.

    The map of :func:`import_ros_map_report`, which documents the parameters and errors;
    use that function to learn what was repaired.
    """
    return import_ros_map_report(
        yaml_path,
        unknown_is_free=unknown_is_free,
        min_speck_area=min_speck_area,
        name=name,
        keep=keep,
        seed=seed,
        cell_size=cell_size,
        close_gaps=close_gaps,
    ).map_data


__all__ = [
    "GridVectorization",
    "RosImport",
    "cell_factor",
    "closing_width",
    "import_ros_map",
    "import_ros_map_report",
    "vectorize_grid",
]
