"""Occupancy-grid operations of the ROS import: cells, components, repairs, rings.

Classifying cells as ``map_server`` does, labelling 4-connected components, closing
diagonal pinches, resampling to coarser cells and closing narrow slits (both only ever
turn free cells occupied), and tracing the cell edges between free and occupied cells
into rings. Plain numpy: components by a vectorised union-find on horizontal runs, rings
by pointer jumping. ``docs/world.md`` gives the cell geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.errors import InvariantError
from planner.world.rosfiles import _DEFAULT_FREE_THRESH, _DEFAULT_OCCUPIED_THRESH, _MODES, PgmImage

BoolGrid = NDArray[np.bool_]


IntArray = NDArray[np.int64]


#: Cell classes of :func:`classify_cells`, as in a ROS ``OccupancyGrid`` (0, 100, -1).
FREE = 0


OCCUPIED = 100


UNKNOWN = -1


def classify_cells(
    image: PgmImage,
    *,
    negate: bool = False,
    occupied_thresh: float = _DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = _DEFAULT_FREE_THRESH,
    mode: str = "trinary",
) -> NDArray[np.int8]:
    """Classify an image's cells as ``map_server`` does.

    Parameters
    ----------
    image
        The image.
    negate
        White means occupied.
    occupied_thresh, free_thresh
        Probability thresholds (no unit).
    mode
        ``"trinary"`` and ``"scale"``: with ``v`` the grey level scaled to 0..255
        (``v * 255 / maxval``, the identity for 8-bit files) and negated if asked,
        ``p = (255 - v) / 255``; occupied if ``p > occupied_thresh``, free if
        ``p < free_thresh``, unknown otherwise. ``map_server``'s scale mode gives the
        cells between the thresholds a graded probability instead of "unknown"; a world
        of polygons has no grades, so they follow the unknown-cell policy here too.
        ``"raw"``: the (negated) grey level is the occupancy value itself, 0..100, and
        anything above 100 (255 is -1 in the grid) is unknown; ``p = v / 100`` meets the
        same thresholds.

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` int8 array of :data:`FREE`, :data:`OCCUPIED` and :data:`UNKNOWN`, row 0
        at the top like the image.
    """
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
    v = image.pixels.astype(np.float64)
    if image.maxval != 255:
        v = v * (255.0 / image.maxval)
    if negate:
        v = 255.0 - v
    out = np.full(v.shape, UNKNOWN, dtype=np.int8)
    if mode == "raw":
        known = v <= 100.0
        p = v / 100.0
        out[known & (p > occupied_thresh)] = OCCUPIED
        out[known & (p < free_thresh)] = FREE
        return out
    # the same double-precision expression as map_server, so the thresholds cut alike
    p = (255.0 - v) / 255.0
    out[p > occupied_thresh] = OCCUPIED
    out[p < free_thresh] = FREE
    return out


def _union_find(n: int, u: IntArray, v: IntArray) -> IntArray:
    """Root (smallest member) of every node's component, for an undirected edge list."""
    parent = np.arange(n, dtype=np.int64)
    if len(u) == 0:
        return parent
    while True:
        pu = parent[u]
        pv = parent[v]
        differ = pu != pv
        if not differ.any():
            return parent
        hi = np.maximum(pu[differ], pv[differ])
        lo = np.minimum(pu[differ], pv[differ])
        # hooking a root only onto smaller roots keeps the forest acyclic
        np.minimum.at(parent, hi, lo)
        while True:
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand


def label_components(mask: BoolGrid) -> tuple[NDArray[np.int64], int]:
    """Label the 4-connected components of a boolean grid.

    Parameters
    ----------
    mask
        ``(H, W)`` boolean array.

    Returns
    -------
    labels, count
        ``labels`` is ``(H, W)``, 0 outside ``mask`` and ``1..count`` inside, numbered in
        the raster order of each component's first cell.
    """
    mask = np.asarray(mask, dtype=bool)
    height, width = mask.shape
    labels = np.zeros((height, width), dtype=np.int64)
    if not mask.any():
        return labels, 0
    step = np.diff(np.pad(mask.astype(np.int8), ((0, 0), (1, 1))), axis=1)
    run_row, run_start = np.nonzero(step == 1)
    _, run_end = np.nonzero(step == -1)
    n = len(run_row)
    stride = width + 2
    start_key = run_row * stride + run_start
    end_key = run_row * stride + run_end
    # runs of the next row overlapping run k form one contiguous index range [lo, hi)
    lo = np.searchsorted(end_key, (run_row + 1) * stride + run_start, side="right")
    hi = np.searchsorted(start_key, (run_row + 1) * stride + run_end, side="left")
    count = np.maximum(hi - lo, 0)
    edge_u = np.repeat(np.arange(n, dtype=np.int64), count)
    offsets = np.arange(int(count.sum()), dtype=np.int64) - np.repeat(
        np.cumsum(count) - count, count
    )
    edge_v = np.repeat(lo, count) + offsets
    root = _union_find(n, edge_u, edge_v)
    # roots are the smallest run of each component, so their order is raster order
    _, run_label = np.unique(root, return_inverse=True)
    run_label = run_label.astype(np.int64) + 1
    paint = np.zeros((height, width + 1), dtype=np.int64)
    np.add.at(paint, (run_row, run_start), run_label)
    np.add.at(paint, (run_row, run_end), -run_label)
    labels = np.cumsum(paint[:, :width], axis=1)
    return labels, int(run_label.max())


def close_pinches(occupied: BoolGrid) -> tuple[BoolGrid, int]:
    """Occupy free cells until no two occupied cells touch only at a corner.

    In every 2 x 2 block shaped like a checkerboard one of the two free cells becomes
    occupied: the one with more occupied 4-neighbours (it bulges the obstacle least),
    ties going to the cell of the smaller row index. Filling can make a new checkerboard next
    to the block, so the pass repeats until none is left.

    Parameters
    ----------
    occupied
        ``(H, W)`` boolean grid.

    Returns
    -------
    grid, filled
        The repaired grid (a new array) and the number of cells occupied.
    """
    grid = np.array(occupied, dtype=bool, copy=True)
    filled = 0
    while True:
        a = grid[:-1, :-1]
        b = grid[:-1, 1:]
        c = grid[1:, :-1]
        d = grid[1:, 1:]
        main = a & d & ~b & ~c  # b and c free
        anti = b & c & ~a & ~d  # a and d free
        if not (main.any() or anti.any()):
            return grid, filled
        padded = np.pad(grid.astype(np.int8), 1)
        neighbours = padded[:-2, 1:-1] + padded[2:, 1:-1] + padded[1:-1, :-2] + padded[1:-1, 2:]
        new = np.zeros_like(grid)
        rows, cols = np.nonzero(main)
        take_b = neighbours[rows, cols + 1] >= neighbours[rows + 1, cols]
        new[np.where(take_b, rows, rows + 1), np.where(take_b, cols + 1, cols)] = True
        rows, cols = np.nonzero(anti)
        take_a = neighbours[rows, cols] >= neighbours[rows + 1, cols + 1]
        new[np.where(take_a, rows, rows + 1), np.where(take_a, cols, cols + 1)] = True
        filled += int(new.sum())
        grid |= new


def coarsen_grid(occupied: BoolGrid, factor: int) -> BoolGrid:
    """Resample an occupancy grid to cells ``factor`` times larger, conservatively.

    Parameters
    ----------
    occupied
        ``(H, W)`` boolean grid in grid order (row 0 at the *bottom*, as in
        :func:`trace_rings`).
    factor
        Side of a coarse cell in fine cells, ``>= 1``.

    Returns
    -------
    numpy.ndarray
        ``(ceil(H / factor), ceil(W / factor))`` boolean grid: coarse cell ``(I, J)``
        covers the fine columns ``factor I .. factor I + factor - 1`` and rows ``factor J
        .. factor J + factor - 1``, so both grids share their lower-left corner, and it is
        free only if every fine cell in it is free. Fine cells beyond the grid count as
        occupied, so a block cut by the top or right edge is occupied.
    """
    if factor < 1:
        raise ValueError(f"factor must be >= 1, got {factor}")
    grid = np.asarray(occupied, dtype=bool)
    if factor == 1:
        return grid.copy()
    height, width = grid.shape
    rows = -(-height // factor)
    cols = -(-width // factor)
    padded = np.pad(
        grid, ((0, rows * factor - height), (0, cols * factor - width)), constant_values=True
    )
    blocks = padded.reshape(rows, factor, cols, factor).any(axis=(1, 3))
    return np.asarray(blocks, dtype=bool)


def _window_any(mask: BoolGrid, width: int, axis: int, ahead: bool) -> BoolGrid:
    """OR of ``mask`` over ``width`` consecutive cells along ``axis``.

    Behind: cells ``p - width + 1 .. p``; ahead: ``p .. p + width - 1``. Cells beyond the
    array count as False. Running sums make it O(cells) whatever the width.
    """
    m = np.moveaxis(mask, axis, 0).astype(np.int32)
    n = m.shape[0]
    pad = [(width, width)] + [(0, 0)] * (m.ndim - 1)
    # csum[q] = sum of the padded array's first q cells; original cell p is padded p + width
    csum = np.concatenate(
        [np.zeros((1, *m.shape[1:]), dtype=np.int64), np.cumsum(np.pad(m, pad), axis=0)]
    )
    start = np.arange(n) + (width if ahead else 1)
    count = csum[start + width] - csum[start]
    out: BoolGrid = np.moveaxis(count > 0, 0, axis)
    return out


def close_slits(occupied: BoolGrid, width: int) -> tuple[BoolGrid, int]:
    """Morphological closing of the occupied cells with a ``width`` x ``width`` square.

    A free cell stays free only if some ``width`` x ``width`` square of free cells holds
    it; every other free cell becomes occupied. So free slits and notches narrower than
    ``width`` cells along a grid axis are filled (diagonal ones up to about ``sqrt(2)
    width``), and free space at least ``width`` cells wide keeps its exact shape. Cells
    beyond the grid count as occupied. Closing never frees a cell.

    Parameters
    ----------
    occupied
        ``(H, W)`` boolean grid (either row order).
    width
        Side of the square [cells]; 0 and 1 change nothing.

    Returns
    -------
    grid, filled
        The closed grid (a new array) and the number of cells it occupied.
    """
    if width < 0:
        raise ValueError(f"width must be >= 0, got {width}")
    grid = np.asarray(occupied, dtype=bool)
    if width <= 1:
        return grid.copy(), 0
    # a margin of occupied cells as wide as the square stands for the outside, so slits
    # between the edge of the grid and a wall close like any other
    padded = np.pad(grid, width, constant_values=True)
    # dilation and erosion by the same square, each separable into rows and columns;
    # dilating behind and eroding ahead makes the pair adjoint, so the closing contains
    # the grid
    dilated = _window_any(_window_any(padded, width, 0, ahead=False), width, 1, ahead=False)
    # beyond the array ~dilated reads False, i.e. the outside stays occupied
    eroded_free = _window_any(_window_any(~dilated, width, 0, ahead=True), width, 1, ahead=True)
    closed = ~eroded_free[width:-width, width:-width]
    return closed, int(closed.sum() - grid.sum())


@dataclass(frozen=True)
class Ring:
    """A closed rectilinear ring traced on the cell grid.

    Parameters
    ----------
    vertices
        ``(K, 2)`` integer grid corners ``(i, j)`` (x right, y up), corners only (no two
        consecutive edges are collinear), not repeated at the end.
    region
        Label of the region on the ring's left.
    area
        Signed area [cells]: positive for an outer (counter-clockwise) ring, negative for
        a hole (clockwise).
    """

    vertices: NDArray[np.int64]
    region: int
    area: int


def trace_rings(labels: NDArray[np.int64]) -> list[Ring]:
    """Trace the outlines of the labelled regions of a grid along cell edges.

    Parameters
    ----------
    labels
        ``(H, W)`` integer grid, ``labels[j, i]`` for the cell ``[i, i+1] x [j, j+1]`` (row
        0 at the *bottom*); 0 is outside every region, positive values are regions. No
        2 x 2 block may be a checkerboard of inside and outside cells, and two regions
        must not share an edge (both hold after :func:`close_pinches` and the region
        choice of :func:`vectorize_grid`).

    Returns
    -------
    list of Ring
        Every region's rings, with the region on the left of every edge: one outer ring
        counter-clockwise per region, and one clockwise ring per hole.

    Raises
    ------
    InvariantError
        A corner has more than one outgoing edge (a checkerboard block).
    """
    inside = np.pad(np.asarray(labels) > 0, 1)
    lab = np.pad(np.asarray(labels, dtype=np.int64), 1)
    hp, wp = inside.shape
    # horizontal edges at y = j (between cells j-1 and j), for every column i
    h_diff = inside[1:, :] != inside[:-1, :]
    hj, hi = np.nonzero(h_diff)
    hj = hj + 1
    up = inside[hj, hi]
    h_sx = np.where(up, hi, hi + 1)
    h_ex = np.where(up, hi + 1, hi)
    h_cell = np.where(up, lab[hj, hi], lab[hj - 1, hi])
    h_dir = np.where(up, 0, 2)  # 0 = +x, 1 = +y, 2 = -x, 3 = -y
    # vertical edges at x = i (between cells i-1 and i), for every row j
    v_diff = inside[:, 1:] != inside[:, :-1]
    vj, vi = np.nonzero(v_diff)
    vi = vi + 1
    right = inside[vj, vi]
    v_sy = np.where(right, vj + 1, vj)
    v_ey = np.where(right, vj, vj + 1)
    v_cell = np.where(right, lab[vj, vi], lab[vj, vi - 1])
    v_dir = np.where(right, 3, 1)

    sx = np.concatenate([h_sx, vi]).astype(np.int64)
    sy = np.concatenate([hj, v_sy]).astype(np.int64)
    ex = np.concatenate([h_ex, vi]).astype(np.int64)
    ey = np.concatenate([hj, v_ey]).astype(np.int64)
    region = np.concatenate([h_cell, v_cell]).astype(np.int64)
    direction = np.concatenate([h_dir, v_dir]).astype(np.int64)
    n = len(sx)
    if n == 0:
        return []
    stride = wp + 1
    start_id = sy * stride + sx
    end_id = ey * stride + ex
    out_edge = np.full(stride * (hp + 1), -1, dtype=np.int64)
    if np.bincount(start_id).max() > 1:
        raise InvariantError("a grid corner starts two outline edges (a diagonal pinch)")
    out_edge[start_id] = np.arange(n, dtype=np.int64)
    nxt = out_edge[end_id]
    if (nxt < 0).any():
        raise InvariantError("an outline edge ends where no edge starts")

    # ring id: the smallest edge index on the cycle, by doubling
    ring = np.arange(n, dtype=np.int64)
    jump = nxt.copy()
    while True:
        new_ring = np.minimum(ring, ring[jump])
        if np.array_equal(new_ring, ring):
            break
        ring = new_ring
        jump = jump[jump]
    # position in the ring: cut each cycle before its root and rank the list by jumping
    last = nxt == ring
    succ = np.where(last, np.arange(n), nxt)
    dist = np.where(last, 0, 1).astype(np.int64)
    while True:
        further = succ[succ]
        if np.array_equal(further, succ):
            break
        # the last edge points at itself with distance 0, so adding past it is harmless
        dist = dist + dist[succ]
        succ = further
    order = np.lexsort((-dist, ring))

    pred = np.empty(n, dtype=np.int64)
    pred[nxt] = np.arange(n)
    corner = direction != direction[pred]
    order = order[corner[order]]
    ring_of = ring[order]
    breaks = np.flatnonzero(np.diff(ring_of)) + 1
    cross = sx * ey - ex * sy
    twice_area = np.zeros(n, dtype=np.int64)
    np.add.at(twice_area, ring, cross)
    rings: list[Ring] = []
    for chunk in np.split(order, breaks):
        root = int(ring[chunk[0]])
        vertices = np.stack([sx[chunk] - 1, sy[chunk] - 1], axis=1)  # undo the padding
        rings.append(Ring(vertices, int(region[root]), int(twice_area[root]) // 2))
    return rings


__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Ring",
    "classify_cells",
    "close_pinches",
    "close_slits",
    "coarsen_grid",
    "label_components",
    "trace_rings",
]
