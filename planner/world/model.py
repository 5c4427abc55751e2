"""The world model: the walls of free space and fast exact geometric queries on them.

A :class:`World` is built once per map. Its walls are the edges of every ring bounding
free space (outer wall, obstacle outlines, holes of merged obstacles), each with a unit
normal into free space. Queries go through a uniform grid over the walls with two
tables: the walls meeting each cell (queries along a curve: segment and arc clearance,
crossing, ray casting) and, per cell, every wall that can be the nearest of some point of
it (point queries in one gather). Results are exact; ``docs/world.md`` derives the tables.

Lengths in [m], angles in [rad].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from planner.curves import kernels
from planner.curves.regions import BoundingRegion
from planner.errors import InvariantError
from planner.geometry import (
    Arc,
    point_segment_distance,
)
from planner.world.distances import (
    _ABX,
    _ABY,
    _AX,
    _AY,
    _DEN,
    _NX,
    _NY,
    BoolArray,
    FloatArray,
    IntArray,
    _asd_min,
    _expand,
    _group_first,
    _psd,
    _ssd_min,
)
from planner.world.kernels import ray_walk
from planner.world.maps import Bounds, MapData, PolygonLike, map_from_polygons

# Pairs (point, wall) evaluated at once: bounds the memory of a query to some tens of MB.
_PAIR_BUDGET = 1 << 21


# Point queries with at most this many points take the small path.
_SMALL_POINTS = 32


# Curve queries gather the walls of the bounding box of the sample blocks when that box
# has at most this many cells (or few more than the blocks themselves).
_BOX_CELLS = 256


# Sample counts whose unit steps a world keeps (longer curves compute theirs).
_STEP_CACHE = 64


@dataclass(frozen=True, eq=False)
class Walls:
    """Wall segments of free space.

    Attributes
    ----------
    a, b
        ``(N, 2)`` end points [m]; free space lies on the left of ``a -> b``.
    normal
        ``(N, 2)`` unit normals pointing into free space.
    length
        ``(N,)`` lengths [m].
    ring
        ``(N,)`` index of the ring each wall belongs to (see :meth:`MapData.free_rings`).
    """

    a: FloatArray
    b: FloatArray
    normal: FloatArray
    length: FloatArray
    ring: IntArray

    def __len__(self) -> int:
        return int(self.a.shape[0])

    @property
    def midpoint(self) -> FloatArray:
        """``(N, 2)`` middle points [m]."""
        return np.asarray(0.5 * (self.a + self.b))

    @classmethod
    def from_rings(cls, rings: Sequence[FloatArray]) -> Walls:
        """Walls of rings oriented with free space on their left."""
        a = np.concatenate([r for r in rings]).astype(np.float64)
        b = np.concatenate([np.roll(r, -1, axis=0) for r in rings]).astype(np.float64)
        ring = np.concatenate([np.full(len(r), k, dtype=np.intp) for k, r in enumerate(rings)])
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
        for arr in (a, b, normal, length, ring):
            arr.setflags(write=False)
        return cls(a, b, normal, length, ring)


@dataclass(frozen=True, eq=False)
class NearestWall:
    """Result of :meth:`World.nearest_wall`: distance [m] and index of the nearest wall."""

    distance: FloatArray
    index: IntArray


@dataclass(frozen=True, eq=False)
class RayHits:
    """Result of :meth:`World.ray_cast`.

    Attributes
    ----------
    distance
        ``(M,)`` range to the first wall [m], ``max_range`` where nothing is hit.
    hit
        ``(M,)`` whether a wall was hit within ``max_range``.
    wall
        ``(M,)`` index of the wall hit, -1 for no hit.
    incidence
        ``(M,)`` angle between the ray and the hit wall's normal [rad], in [0, pi/2]
        (0 is head-on); NaN for no hit.
    """

    distance: FloatArray
    hit: BoolArray
    wall: IntArray
    incidence: FloatArray


@dataclass(frozen=True, eq=False)
class RayGrid:
    """The world's wall grid as plain values, for compiled code that walks rays.

    The arguments after the ray of :func:`planner.world.kernels.first_wall` (and of
    :func:`~planner.world.kernels.ray_walk`), in that order (:meth:`args`): a kernel
    given them walks rays exactly as :meth:`World.ray_cast` does. The arrays are
    read-only.

    Attributes
    ----------
    lo_x, lo_y
        The grid's lower corner [m].
    h
        A cell's side [m].
    nx, ny
        Cells along x and y.
    bin_start, bin_walls
        The walls of cell ``c`` are ``bin_walls[bin_start[c]:bin_start[c + 1]]``.
    rows
        ``(7, N)``: each wall's start x, y [m], its vector to the end x, y [m], its length
        [m] and its unit normal x, y (into free space).
    scale
        The world's coordinate scale [m] (collinearity tolerance).
    """

    lo_x: float
    lo_y: float
    h: float
    nx: int
    ny: int
    bin_start: IntArray
    bin_walls: IntArray
    rows: FloatArray
    scale: float

    def args(self) -> tuple[float, float, float, int, int, IntArray, IntArray, FloatArray,
                            float]:
        """The fields in the kernels' argument order."""
        return (self.lo_x, self.lo_y, self.h, self.nx, self.ny, self.bin_start,
                self.bin_walls, self.rows, self.scale)


class World:
    """Free space of a map with exact, vectorised distance and visibility queries.

    Parameters
    ----------
    map_data
        A validated map (see :mod:`planner.world.maps`).
    """

    def __init__(self, map_data: MapData) -> None:
        self.map_data = map_data
        self.name = map_data.name
        self.bounds: Bounds = map_data.bounds
        self.walls = Walls.from_rings(map_data.free_rings())
        a, b = self.walls.a, self.walls.b
        lo = np.minimum(a.min(axis=0), b.min(axis=0))
        hi = np.maximum(a.max(axis=0), b.max(axis=0))
        self._scale = float(max(1.0, np.abs(lo).max(), np.abs(hi).max()))
        # Distances agree with the brute force to rounding: ties closer than this are ties.
        self._tol = 1e-12 * self._scale
        n = len(self.walls)
        extent = np.maximum(hi - lo, 1e-9 * self._scale)
        # About four cells per wall: a few candidates per cell, a table built in about a second
        # for tens of thousands of walls.
        h = math.sqrt(float(extent[0] * extent[1]) / max(4 * n, 16))
        h = max(h, float(extent.max()) / 2048.0)
        margin = 2.0 * h
        self._h = h
        self._origin = lo - margin
        shape = np.ceil((extent + 2.0 * margin) / h).astype(int) + 1
        self._nx, self._ny = int(shape[0]), int(shape[1])
        self._bin_start, self._bin_walls = self._build_bins()
        self._cand_start, self._cand_walls = self._build_candidates()
        ab = b - a
        den = ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1]
        if not bool(np.all(den > 0.0)):
            raise InvariantError("a wall of zero length")
        # One gather of this table gives every coordinate a small query needs.
        rows = [a[:, 0], a[:, 1], ab[:, 0], ab[:, 1], den, self.walls.normal[:, 0],
                self.walls.normal[:, 1], self.walls.length]
        self._table = np.ascontiguousarray(
            np.concatenate(
                [np.stack([*rows, a[:, 0], a[:, 1]]), np.stack([*rows, b[:, 0], b[:, 1]])],
                axis=1,
            )
        )
        self._table.setflags(write=False)
        self._ox, self._oy = float(self._origin[0]), float(self._origin[1])
        self._steps: dict[int, FloatArray] = {}
        # The rays' walk reads each wall's start, vector, length and normal from rows.
        self._rays = np.ascontiguousarray(
            np.stack([a[:, 0], a[:, 1], ab[:, 0], ab[:, 1], self.walls.length,
                      self.walls.normal[:, 0], self.walls.normal[:, 1]]))
        self._rays.setflags(write=False)
        #: The grid for compiled ray walks of other layers (:class:`RayGrid`).
        self.ray_grid = RayGrid(self._ox, self._oy, self._h, self._nx, self._ny,
                                self._bin_start, self._bin_walls, self._rays, self._scale)

    @classmethod
    def from_polygons(
        cls,
        boundary: PolygonLike,
        obstacles: Sequence[PolygonLike] = (),
        name: str = "world",
    ) -> World:
        """A world straight from polygons [m] (validated as map files are)."""
        return cls(map_from_polygons(boundary, obstacles, name=name))

    # ------------------------------------------------------------------ index build

    def _cell_range(self, lo: FloatArray, hi: FloatArray) -> tuple[IntArray, IntArray]:
        """Clipped cell index ranges ``[i0, i1]`` (per axis) of boxes ``lo .. hi``."""
        size = np.array([self._nx, self._ny])
        i0 = np.clip(np.floor((lo - self._origin) / self._h).astype(np.intp), 0, size - 1)
        i1 = np.clip(np.floor((hi - self._origin) / self._h).astype(np.intp), 0, size - 1)
        return i0, i1

    def _build_bins(self) -> tuple[IntArray, IntArray]:
        a, b = self.walls.a, self.walls.b
        # Padding registers a wall lying on a cell border in the cells on both sides.
        pad = 1e-9 * self._scale
        i0, i1 = self._cell_range(np.minimum(a, b) - pad, np.maximum(a, b) + pad)
        span = i1 - i0 + 1
        counts = span[:, 0] * span[:, 1]
        local, wall = _expand(np.zeros(len(counts), dtype=np.intp), counts)
        ix = i0[wall, 0] + local % span[wall, 0]
        iy = i0[wall, 1] + local // span[wall, 0]
        cell = iy * self._nx + ix
        order = np.argsort(cell, kind="stable")
        start = np.zeros(self._nx * self._ny + 1, dtype=np.intp)
        np.cumsum(np.bincount(cell, minlength=self._nx * self._ny), out=start[1:])
        return start, wall[order].astype(np.intp)

    def _build_candidates(self) -> tuple[IntArray, IntArray]:
        h = self._h
        iy, ix = np.divmod(np.arange(self._nx * self._ny, dtype=np.intp), self._nx)
        centres = self._origin + (np.stack([ix, iy], axis=1) + 0.5) * h
        lines = shapely.linestrings(np.stack([self.walls.a, self.walls.b], axis=1))
        tree = shapely.STRtree(lines)
        pts = shapely.points(centres)
        (_, _), nearest = tree.query_nearest(pts, return_distance=True, all_matches=False)
        # Slack covers rounding differences between GEOS's distances and ours.
        radius = nearest + math.sqrt(2.0) * h + 1e-9 * self._scale
        cell, wall = tree.query(pts, predicate="dwithin", distance=radius)
        order = np.lexsort((wall, cell))
        cell, wall = cell[order], wall[order]
        start = np.zeros(self._nx * self._ny + 1, dtype=np.intp)
        np.cumsum(np.bincount(cell, minlength=self._nx * self._ny), out=start[1:])
        if np.any(np.diff(start) == 0):
            raise InvariantError("a grid cell without a candidate wall")
        return start, wall.astype(np.intp)

    # ------------------------------------------------------------------ point queries

    def _cells_of(self, p: FloatArray) -> tuple[IntArray, BoolArray]:
        """Cell index of each point and whether the point lies on the grid."""
        ij = np.floor((p - self._origin) / self._h)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < self._nx) & (ij[:, 1] >= 0) & (ij[:, 1] < self._ny)
        ij = np.where(inside[:, None], ij, 0).astype(np.intp)
        return ij[:, 1] * self._nx + ij[:, 0], inside

    def _reduce(
        self, p: FloatArray, wall: IntArray, owner: IntArray, count: int, with_side: bool
    ) -> tuple[FloatArray, IntArray, BoolArray]:
        """Nearest wall of each point from (point ``owner``, ``wall``) pairs grouped by point.

        With ``with_side`` also whether each point is in free space: the point lies on the
        free side of its nearest wall. When several walls are nearest (a vertex is nearest),
        the one whose supporting line is farthest from the point decides; at a rectilinear
        vertex both incident walls agree whenever the vertex is strictly nearest.
        """
        q = p[owner]
        a = self.walls.a[wall]
        d = point_segment_distance(q, a, self.walls.b[wall])
        counts = np.bincount(owner, minlength=count)
        starts = (np.cumsum(counts) - counts).astype(np.intp)
        best = np.minimum.reduceat(d, starts)
        best_of = best[owner]
        index = wall[_group_first(d == best_of, owner)]
        if not with_side:
            return best, index, np.zeros(count, dtype=bool)
        side = np.einsum("ij,ij->i", q - a, self.walls.normal[wall])
        key = np.where(d <= best_of + self._tol, np.abs(side), -1.0)
        top = np.maximum.reduceat(key, starts)
        chosen = _group_first(key == top[owner], owner)
        free = (side[chosen] > 0.0) | (best <= self._tol)
        return best, index, free

    def _query_small(
        self, p: FloatArray, with_side: bool
    ) -> tuple[FloatArray, IntArray, BoolArray] | None:
        """:meth:`_reduce` over the candidate table for a few ``(M, 2)`` points.

        Same values as the batch path; ``None`` when a point is not finite or lies off the
        grid (the batch path deals with both).
        """
        m = p.shape[0]
        cs = self._cand_start
        if m == 1:
            x, y = p[0].tolist()
            fx = (x - self._ox) / self._h
            fy = (y - self._oy) / self._h
            # Also false for NaN.
            if not (0.0 <= fx < self._nx and 0.0 <= fy < self._ny):
                return None
            c = math.floor(fy) * self._nx + math.floor(fx)
            wall = self._cand_walls[cs[c] : cs[c + 1]]
            g = self._table.take(wall, axis=1)
            apx, apy, d = _psd(p[0, 0, ...], p[0, 1, ...], g[_AX], g[_AY], g[_ABX], g[_ABY],
                               g[_DEN])
            k = int(d.argmin())
            best = d[k : k + 1]
            index = wall[k : k + 1]
            if not with_side:
                return best, index, np.zeros(1, dtype=bool)
            d_min = float(best[0])
            near = d <= d_min + self._tol
            if np.count_nonzero(near) == 1:
                side = float(apx[k] * g[_NX, k] + apy[k] * g[_NY, k])
            else:
                sides = apx * g[_NX] + apy * g[_NY]
                side = float(sides[int(np.where(near, np.abs(sides), -1.0).argmax())])
            return best, index, np.full(1, side > 0.0 or d_min <= self._tol, dtype=bool)
        ij = np.floor((p - self._origin) / self._h)
        lo, hi = ij.min(axis=0).tolist(), ij.max(axis=0).tolist()
        # Also false for NaN.
        if not (lo[0] >= 0 and lo[1] >= 0 and hi[0] < self._nx and hi[1] < self._ny):
            return None
        cells = ij[:, 1].astype(np.intp) * self._nx + ij[:, 0].astype(np.intp)
        first = cs[cells]
        counts = cs[cells + 1] - first
        flat, owner = _expand(first, counts)
        wall = self._cand_walls[flat]
        g = self._table.take(wall, axis=1)
        apx, apy, d = _psd(p[:, 0][owner], p[:, 1][owner], g[_AX], g[_AY], g[_ABX], g[_ABY],
                           g[_DEN])
        starts = (np.cumsum(counts) - counts).astype(np.intp)
        best_m = np.minimum.reduceat(d, starts)
        best_of = best_m[owner]
        index_m = wall[_group_first(d == best_of, owner)]
        if not with_side:
            return best_m, index_m, np.zeros(m, dtype=bool)
        sides = apx * g[_NX] + apy * g[_NY]
        key = np.where(d <= best_of + self._tol, np.abs(sides), -1.0)
        top = np.maximum.reduceat(key, starts)
        chosen = _group_first(key == top[owner], owner)
        return best_m, index_m, (sides[chosen] > 0.0) | (best_m <= self._tol)

    def _query(self, points: ArrayLike, with_side: bool) -> tuple[FloatArray, IntArray, BoolArray]:
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"points must have shape (..., 2), got {p.shape}")
        lead = p.shape[:-1]
        p = p.reshape(-1, 2)
        m = p.shape[0]
        if 0 < m <= _SMALL_POINTS:
            small = self._query_small(p, with_side)
            if small is not None:
                d, w, f = small
                return d.reshape(lead), w.reshape(lead), f.reshape(lead)
        dist = np.empty(m)
        index = np.empty(m, dtype=np.intp)
        free = np.zeros(m, dtype=bool)
        if not np.all(np.isfinite(p)):
            raise ValueError("points must be finite")
        cells, on_grid = self._cells_of(p)
        grid_idx = np.flatnonzero(on_grid)
        counts_all = self._cand_start[cells + 1] - self._cand_start[cells]
        pos = 0
        while pos < grid_idx.size:
            # Chunks sized by pairs, not points, so the memory bound holds in clutter.
            csum = np.cumsum(counts_all[grid_idx[pos:]])
            stop = pos + max(1, int(np.searchsorted(csum, _PAIR_BUDGET)))
            idx = grid_idx[pos:stop]
            c = cells[idx]
            flat, owner = _expand(self._cand_start[c], counts_all[idx])
            d, w, f = self._reduce(p[idx], self._cand_walls[flat], owner, idx.size, with_side)
            dist[idx], index[idx], free[idx] = d, w, f
            pos = stop
        off_idx = np.flatnonzero(~on_grid)
        n = len(self.walls)
        step = max(1, _PAIR_BUDGET // n)
        for k in range(0, off_idx.size, step):
            idx = off_idx[k : k + step]
            owner = np.repeat(np.arange(idx.size, dtype=np.intp), n)
            wall = np.tile(np.arange(n, dtype=np.intp), idx.size)
            d, w, f = self._reduce(p[idx], wall, owner, idx.size, with_side)
            dist[idx], index[idx], free[idx] = d, w, f
        return dist.reshape(lead), index.reshape(lead), free.reshape(lead)

    def distance(self, points: ArrayLike) -> FloatArray:
        """Exact Euclidean distance from each point to the nearest wall [m].

        Parameters
        ----------
        points
            ``(..., 2)`` points [m].

        Returns
        -------
        FloatArray
            ``(...)`` distances [m].
        """
        return self._query(points, with_side=False)[0]

    def nearest_wall(self, points: ArrayLike) -> NearestWall:
        """Distance [m] to and index of the nearest wall of each ``(..., 2)`` point."""
        d, i, _ = self._query(points, with_side=False)
        return NearestWall(d, i)

    def contains(self, points: ArrayLike) -> BoolArray:
        """Whether each ``(..., 2)`` point lies in free space (walls count as free)."""
        return self._query(points, with_side=True)[2]

    def is_clear(self, points: ArrayLike, clearance: float) -> BoolArray:
        """Whether a disc of radius ``clearance`` [m] at each point lies in free space."""
        d, _, free = self._query(points, with_side=True)
        return np.asarray(free & (d >= clearance))

    # ------------------------------------------------------------------ curve queries

    def _bins_of(self, cells: IntArray) -> tuple[IntArray, IntArray]:
        """Positions in ``_bin_walls`` of the walls of each cell, and the owning cell's slot."""
        return _expand(self._bin_start[cells], self._bin_start[cells + 1] - self._bin_start[cells])

    def _unit_steps(self, n: int) -> FloatArray:
        """``np.linspace(0, 1, n + 1)``, kept per world for short curves."""
        steps = self._steps.get(n)
        if steps is None:
            steps = np.linspace(0.0, 1.0, n + 1)
            if n <= _STEP_CACHE:
                steps.setflags(write=False)
                self._steps[n] = steps
        return steps

    def _box_walls(self, i0: int, j0: int, i1: int, j1: int) -> IntArray:
        """Walls meeting the cells ``[i0, i1) x [j0, j1)``, a wall once per cell it meets."""
        nx, bs, bw = self._nx, self._bin_start, self._bin_walls
        if i0 == 0 and i1 == nx:
            return np.asarray(bw[bs[j0 * nx] : bs[j1 * nx]])
        # One contiguous run of bins per row of the box.
        if j1 - j0 <= 16:
            return np.concatenate(
                [bw[bs[r + i0] : bs[r + i1]] for r in range(j0 * nx, j1 * nx, nx)]
            )
        rows = np.arange(j0, j1, dtype=np.intp) * nx
        first = bs[rows + i0]
        flat, _ = _expand(first, bs[rows + i1] - first)
        return np.asarray(bw[flat])

    def _block_walls(self, xs: list[float], ys: list[float], radius: float) -> IntArray:
        """Walls meeting any cell within ``radius`` [m] (Chebyshev, in cells) of a sample.

        A point within ``radius`` of a sample lies in the block of cells ``ceil(radius/h)``
        around the sample's cell (``xs, ys``, see :meth:`_cells_xy`), so every wall within
        ``radius`` of a sample is returned, maybe with others and repeats: callers take
        minima or ``any``.
        """
        k = (math.ceil(radius / self._h)) if math.isfinite(radius) else self._nx + self._ny
        # The bounding box of the blocks, clipped: a superset of their union.
        i0, i1 = max(min(xs) - k, 0), min(max(xs) + k + 1, self._nx)
        j0, j1 = max(min(ys) - k, 0), min(max(ys) + k + 1, self._ny)
        if i1 <= i0 or j1 <= j0:
            return np.zeros(0, dtype=np.intp)
        i0, i1, j0, j1 = int(i0), int(i1), int(j0), int(j1)
        box = (i1 - i0) * (j1 - j0)
        if box <= _BOX_CELLS or box <= 2 * len(xs) * (2 * k + 1) ** 2:
            return self._box_walls(i0, j0, i1, j1)
        # Long curves: the exact union of the blocks by a difference array over the box.
        fx, fy = np.array(xs), np.array(ys)
        lo_x = np.clip(fx - k, 0, self._nx)
        hi_x = np.clip(fx + k + 1, 0, self._nx)
        lo_y = np.clip(fy - k, 0, self._ny)
        hi_y = np.clip(fy + k + 1, 0, self._ny)
        ok = (hi_x > lo_x) & (hi_y > lo_y)
        c_lo, c_hi = (lo_x[ok] - i0).astype(np.intp), (hi_x[ok] - i0).astype(np.intp)
        r_lo, r_hi = (lo_y[ok] - j0).astype(np.intp), (hi_y[ok] - j0).astype(np.intp)
        mark = np.zeros((j1 - j0 + 1, i1 - i0 + 1), dtype=np.int32)
        np.add.at(mark, (r_lo, c_lo), 1)
        np.add.at(mark, (r_lo, c_hi), -1)
        np.add.at(mark, (r_hi, c_lo), -1)
        np.add.at(mark, (r_hi, c_hi), 1)
        covered = np.cumsum(np.cumsum(mark, axis=0), axis=1)[: j1 - j0, : i1 - i0] > 0
        r, c = np.nonzero(covered)
        flat, _ = self._bins_of((r + j0) * self._nx + (c + i0))
        return np.unique(self._bin_walls[flat])

    def _cells_xy(self, x: FloatArray, y: FloatArray) -> tuple[list[float], list[float]]:
        """Cell coordinates ``floor((p - origin) / h)`` (possibly off the grid) of points."""
        ox, oy, h = self._ox, self._oy, self._h
        # Python floats round as numpy's float64 does: the same cells as the batch paths.
        xs = [float(math.floor((v - ox) / h)) for v in x.tolist()]
        ys = [float(math.floor((v - oy) / h)) for v in y.tolist()]
        return xs, ys

    def _min_distance(
        self, x: FloatArray, y: FloatArray
    ) -> tuple[float, list[float], list[float]]:
        """Smallest :meth:`distance` [m] over the finite points ``(x[i], y[i])``, their cells."""
        xs, ys = self._cells_xy(x, y)
        if not (
            min(xs) >= 0 and min(ys) >= 0 and max(xs) < self._nx and max(ys) < self._ny
        ):
            return float(self.distance(np.stack([x, y], axis=1)).min()), xs, ys
        cs, cw, nx = self._cand_start, self._cand_walls, self._nx
        ranges = [(int(cs[c]), int(cs[c + 1])) for c in
                  (int(j) * nx + int(i) for i, j in zip(xs, ys, strict=True))]
        wall = np.concatenate([cw[s:e] for s, e in ranges])
        counts = [e - s for s, e in ranges]
        g = self._table.take(wall, axis=1)
        px, py = np.repeat(x, counts), np.repeat(y, counts)
        d = _psd(px, py, g[_AX], g[_AY], g[_ABX], g[_ABY], g[_DEN])[2]
        # The minimum over all (point, candidate) pairs is the minimum of the minima.
        return float(d[d.argmin()]), xs, ys

    def walls_near(self, point: ArrayLike, radius: float) -> IntArray:
        """Indices (ascending) of the walls within ``radius`` [m] of ``point`` [m]."""
        p = np.asarray(point, dtype=np.float64).reshape(2)
        if not radius >= 0.0:
            raise ValueError(f"radius must be >= 0, got {radius!r}")
        x, y = p.tolist()
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"point must be finite, got {p.tolist()}")
        reach = radius + self._tol
        k = (math.ceil(reach / self._h)) if math.isfinite(reach) else self._nx + self._ny
        fx = math.floor((x - self._ox) / self._h)
        fy = math.floor((y - self._oy) / self._h)
        i0, i1 = min(max(fx - k, 0), self._nx), min(max(fx + k + 1, 0), self._nx)
        j0, j1 = min(max(fy - k, 0), self._ny), min(max(fy + k + 1, 0), self._ny)
        if i1 <= i0 or j1 <= j0:
            return np.zeros(0, dtype=np.intp)
        if i0 == 0 and j0 == 0 and i1 == self._nx and j1 == self._ny:
            cand = np.arange(len(self.walls), dtype=np.intp)
        else:
            cand = np.sort(self._box_walls(i0, j0, i1, j1))
            if cand.size > 1:
                keep = np.empty(cand.size, dtype=bool)
                keep[0] = True
                np.not_equal(cand[1:], cand[:-1], out=keep[1:])
                cand = cand[keep]
        g = self._table.take(cand, axis=1)
        d = _psd(p[0, ...], p[1, ...], g[_AX], g[_AY], g[_ABX], g[_ABY], g[_DEN])[2]
        return np.asarray(cand[d <= radius])

    def _may_meet(self, upper: float, half_step: float) -> bool:
        """Whether a curve whose samples, ``half_step`` [m] from any of its points, are at
        least ``upper`` [m] from the walls may meet (or come within 1e-12 m of) a wall."""
        return upper <= half_step + 2.0 * self._tol + 1e-12

    def _both_ends(self, walls: IntArray) -> FloatArray:
        """The wall table gathered at ``[walls, walls + N]`` (see ``_AX``)."""
        return np.asarray(
            self._table.take(np.concatenate([walls, walls + len(self.walls)]), axis=1)
        )

    def _segment_samples(
        self, a: ArrayLike, b: ArrayLike
    ) -> tuple[FloatArray, float, int, FloatArray, FloatArray]:
        """Ends ``[[x0, x1], [y0, y1]]``, length [m], intervals and samples of a segment.

        The samples are those of ``np.linspace``, at spacing ``<= h``.
        """
        p0 = np.asarray(a, dtype=np.float64).reshape(2)
        p1 = np.asarray(b, dtype=np.float64).reshape(2)
        x0, y0 = p0.tolist()
        x1, y1 = p1.tolist()
        ends = np.array([[x0, x1], [y0, y1]])
        if not all(math.isfinite(v) for v in (x0, y0, x1, y1)):
            raise ValueError(f"segment ends must be finite, got {p0.tolist()}, {p1.tolist()}")
        length = float(np.hypot(x1 - x0, y1 - y0))
        n = max(1, (math.ceil(length / self._h)))
        t = self._unit_steps(n)
        return ends, length, n, x0 + t * (x1 - x0), y0 + t * (y1 - y0)

    def segment_clearance(self, a: ArrayLike, b: ArrayLike) -> float:
        """Exact minimum distance from segment ``a``-``b`` to the walls [m] (0 if it meets one).

        Samples ``q_i`` at spacing ``delta <= h`` give an upper bound ``m = min d(q_i)``;
        the closest point of the segment is within ``delta/2`` of a sample, so its nearest
        wall is within ``m + delta/2`` of that sample: those walls get the exact test, whose
        minimum is returned. (The bound itself is not: a sample is off the segment by
        rounding, and so may be its distance.)
        """
        return self._segment_clearance(a, b, -math.inf)

    def _segment_clearance(self, a: ArrayLike, b: ArrayLike, need: float) -> float:
        """:meth:`segment_clearance`, or a value below ``need`` [m] when it is below."""
        ends, length, n, sx, sy = self._segment_samples(a, b)
        upper, xs, ys = self._min_distance(sx, sy)
        # The clearance is at most upper, up to rounding far below the tolerance.
        if upper + self._tol < need:
            return upper
        cand = self._block_walls(xs, ys, upper + 0.5 * length / n + self._tol)
        if cand.size == 0:
            return upper
        return _ssd_min(
            self._both_ends(cand), ends, False, self._may_meet(upper, 0.5 * length / n)
        )

    def arc_clearance(self, arc: Arc) -> float:
        """Exact minimum distance from ``arc`` to the walls [m] (0 if it meets one).

        Same scheme as :meth:`segment_clearance` with samples equally spaced in arc length
        (a chord is never longer than its arc).
        """
        return self._arc_clearance(arc, -math.inf)

    def _arc_clearance(self, arc: Arc, need: float) -> float:
        """:meth:`arc_clearance`, or a value below ``need`` [m] when it is below."""
        if not all(math.isfinite(v) for v in (arc.cx, arc.cy, arc.radius, arc.start, arc.sweep)):
            raise ValueError(f"arc must be finite, got {arc}")
        sweep = max(-2.0 * math.pi, min(2.0 * math.pi, arc.sweep))
        length = abs(arc.radius * sweep)
        n = max(1, (math.ceil(length / self._h)))
        phi = arc.start + sweep * self._unit_steps(n)
        sx = arc.cx + arc.radius * np.cos(phi)
        sy = arc.cy + arc.radius * np.sin(phi)
        upper, xs, ys = self._min_distance(sx, sy)
        if upper + self._tol < need:
            return upper
        cand = self._block_walls(xs, ys, upper + 0.5 * length / n + self._tol)
        if cand.size == 0:
            return upper
        return _asd_min(arc, self._both_ends(cand), self._may_meet(upper, 0.5 * length / n))

    def region_is_clear(self, region: BoundingRegion, clearance: float) -> bool:
        """Whether every point of ``region`` is at least ``clearance`` [m] from every wall
        (exact, :meth:`BoundingRegion.is_clear` on the walls near it). Says nothing about
        which side of the walls the region lies on."""
        v = region.vertices
        centre = v.mean(axis=0)
        reach = float(np.max(np.hypot(v[:, 0] - centre[0], v[:, 1] - centre[1])))
        arc = region.arc
        if arc is not None:
            reach = max(reach, math.hypot(arc.cx - centre[0], arc.cy - centre[1]) + arc.radius)
        idx = self.walls_near(centre, reach + clearance)
        return region.is_clear(self.walls.a[idx], self.walls.b[idx], clearance)

    def clearance_proofs(self, kinds: NDArray[np.int64], geometry: FloatArray,
                         clearance: float) -> NDArray[np.bool_]:
        """Whether each line, arc or spiral keeps at least ``clearance`` > 0 [m] from every
        wall, exactly, in one compiled pass (:func:`planner.world.World.clearance_proofs`:
        ``kinds`` and the ``(K, 5)`` rows of ``geometry`` as it describes them; a spiral
        by its BR2). Says nothing about which side of the walls a segment lies on."""
        if not clearance > 0.0:
            raise ValueError(f"clearance must be > 0, got {clearance!r}")
        return kernels.clearance_proofs(np.ascontiguousarray(kinds, dtype=np.int64),
                                        np.ascontiguousarray(geometry, dtype=np.float64),
                                        self.walls.a, self.walls.b, float(clearance))

    def segment_is_clear(self, a: ArrayLike, b: ArrayLike, clearance: float) -> bool:
        """Whether a disc of radius ``clearance`` > 0 [m] can sweep ``a``-``b`` in free space."""
        if not clearance > 0.0:
            raise ValueError(f"clearance must be > 0, got {clearance!r}")
        p0 = np.asarray(a, dtype=np.float64)
        p1 = np.asarray(b, dtype=np.float64)
        if not (bool(self.contains(p0)) and bool(self.contains(p1))):
            return False
        return self._segment_clearance(a, b, clearance) >= clearance

    def arc_is_clear(self, arc: Arc, clearance: float) -> bool:
        """Whether a disc of radius ``clearance`` > 0 [m] can sweep ``arc`` in free space."""
        if not clearance > 0.0:
            raise ValueError(f"clearance must be > 0, got {clearance!r}")
        phi = np.array([arc.start, arc.start + arc.sweep])
        # Arc.point_at of both ends, without its stack.
        ends = np.empty((2, 2))
        ends[:, 0] = arc.cx + arc.radius * np.cos(phi)
        ends[:, 1] = arc.cy + arc.radius * np.sin(phi)
        if not (bool(self.contains(ends[0])) and bool(self.contains(ends[1]))):
            return False
        return self._arc_clearance(arc, clearance) >= clearance

    def intersect_segment(self, a: ArrayLike, b: ArrayLike) -> bool:
        """Whether segment ``a``-``b`` meets (crosses or touches) a wall."""
        ends, _, _, sx, sy = self._segment_samples(a, b)
        xs, ys = self._cells_xy(sx, sy)
        # Every point of the segment is within h/2 of a sample, so in the sample's 3x3 block.
        cand = self._block_walls(xs, ys, 0.5 * self._h)
        if cand.size == 0:
            return False
        return _ssd_min(self._both_ends(cand), ends, stop_at_meet=True) == 0.0

    # ------------------------------------------------------------------ rays

    def ray_cast(self, origins: ArrayLike, angles: ArrayLike, max_range: float) -> RayHits:
        """Cast rays and report the first wall each one meets.

        Each ray walks the grid cell by cell (Amanatides-Woo traversal, a compiled loop:
        :func:`planner.world.kernels.ray_walk`); it stops when the nearest hit found is no
        farther than the exit of the current cell, because any wall met earlier lies in a
        cell already visited. Ties go to the earliest cell, then the lowest wall index.

        Parameters
        ----------
        origins
            ``(M, 2)`` ray origins [m].
        angles
            ``(M,)`` ray directions [rad].
        max_range
            Longest range reported [m].
        """
        o = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).reshape(-1, 2))
        # A fresh array: one argument type for the compiled walk, whatever the caller gave.
        ang = np.empty(o.shape[0])
        ang[:] = np.asarray(angles, dtype=np.float64)
        if not max_range > 0.0 or not math.isfinite(max_range):
            raise ValueError(f"max_range must be positive and finite, got {max_range!r}")
        distance, hit, wall, incidence = ray_walk(
            o, ang, float(max_range), self._ox,
            self._oy, self._h, self._nx, self._ny, self._bin_start, self._bin_walls,
            self._rays, self._scale)
        return RayHits(distance, hit, wall, incidence)


__all__ = [
    "NearestWall",
    "RayGrid",
    "RayHits",
    "Walls",
    "World",
]
