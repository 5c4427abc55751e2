"""Lower bounds on the length of any collision-free path, from a grid of open cells.

The spines a query examines are ordered by a lower bound on the cost of a path that ends
on them (:mod:`planner.query.reach`); its geometric part is the distance from ``S``
(``G``) to the spine. In a building that straight-line distance ignores the walls: the
spine of the next room is a metre away and a corridor's walk from it. Every path the
planner returns keeps the robot's disc clear of the walls, so its length from ``S`` to a
point of a spine is at least the *geodesic* distance through the free space of the disc's
centre. :class:`FreeGrid` bounds that from below (``docs/query.md``, "Reach"):

- cells of side ``h`` over the walls' extent; a cell is *open* when its centre is at
  least ``r0 - h / sqrt(2)`` from every wall. A point at clearance ``>= r0`` lies in an
  open cell (the distance to the walls changes by at most ``h / sqrt(2)`` within a cell);
- a path of length ``L`` through points at clearance ``>= r0``, cut into ``ceil(L / h)``
  parts of length at most ``h``, joins cells whose indices differ by at most 1 on each
  axis, all open: the breadth-first steps ``D`` between the cells of its ends over
  8-neighbours through open cells are at most ``ceil(L / h)``, so ``L >= h (D - 1)``;
- a spine's cells are those of points sampled every ``h / 4`` along it with their
  8-neighbours (every point of the spine lies within ``h / 8`` of a sample, hence in one
  of them), and the bound to the spine is ``h (min D - 1)`` over them; ``inf`` when no
  open path reaches any of them;
- the free space lies within its outline, which is made of walls: the grid covers the
  walls with a margin of two cells, and its border cells are closed.

Lengths in [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.geometry import FloatArray

#: Side of the grid's cells [m], at most, and at most 0.6 r0 (< r0 / sqrt(2)), so that
#: the closed cells along a wall leave no gap an open path could slip through.
CELL = 0.15


#: Most cells of a grid: beyond, the cells grow (the bound is weaker, still a bound).
MAX_CELLS = 4_000_000


#: Slack on the open cells' clearance [m] (rounding of the distances).
_TOL = 1e-9


@njit(cache=True, nogil=True)
def close_cells(wa: np.ndarray, wb: np.ndarray, x0: float, y0: float, h: float, nx: int,
                ny: int, rho: float) -> np.ndarray:
    """Per cell (row-major, ``ny x nx``), whether its centre is at least ``rho`` [m] from
    every wall segment ``wa[i] - wb[i]``: each wall closes the cells of its box grown by
    ``rho`` whose centres are closer."""
    open_ = np.ones(ny * nx, dtype=np.bool_)
    for i in range(wa.shape[0]):
        ax, ay, bx, by = wa[i, 0], wa[i, 1], wb[i, 0], wb[i, 1]
        dx, dy = bx - ax, by - ay
        den = dx * dx + dy * dy
        i0 = max(0, math.floor((min(ax, bx) - rho - x0) / h))
        i1 = min(nx - 1, math.floor((max(ax, bx) + rho - x0) / h))
        j0 = max(0, math.floor((min(ay, by) - rho - y0) / h))
        j1 = min(ny - 1, math.floor((max(ay, by) + rho - y0) / h))
        for j in range(j0, j1 + 1):
            cy = y0 + (j + 0.5) * h
            for k in range(i0, i1 + 1):
                cx = x0 + (k + 0.5) * h
                t = 0.0
                if den > 0.0:
                    t = ((cx - ax) * dx + (cy - ay) * dy) / den
                    t = min(1.0, max(0.0, t))
                ex, ey = ax + t * dx - cx, ay + t * dy - cy
                if ex * ex + ey * ey < rho * rho:
                    open_[j * nx + k] = False
    # The border stays closed: the breadth-first walk needs no bounds checks there.
    for k in range(nx):
        open_[k] = False
        open_[(ny - 1) * nx + k] = False
    for j in range(ny):
        open_[j * nx] = False
        open_[j * nx + nx - 1] = False
    return open_


@njit(cache=True, nogil=True)
def grid_steps(open_: np.ndarray, nx: int, ny: int, seed: int, limit: int) -> np.ndarray:
    """Breadth-first steps from cell ``seed`` to every cell over 8-neighbours through
    open cells (-1: not reached). The cells of the grid's border are never open.

    With ``limit >= 0`` the walk stops at ``limit`` steps: every open cell it did not
    reach gets ``limit + 1``, a lower bound on its steps (it is further, or unreachable).
    """
    n = nx * ny
    steps = np.full(n, -1, dtype=np.int32)
    if seed < 0 or seed >= n or not open_[seed]:
        return steps
    offsets = np.array([-nx - 1, -nx, -nx + 1, -1, 1, nx - 1, nx, nx + 1], dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    head, tail = 0, 1
    queue[0] = seed
    steps[seed] = 0
    while head < tail:
        c = queue[head]
        head += 1
        if limit >= 0 and steps[c] >= limit:
            continue
        s = steps[c] + 1
        for k in range(8):
            v = c + offsets[k]
            if open_[v] and steps[v] < 0:
                steps[v] = s
                queue[tail] = v
                tail += 1
    if limit >= 0:
        for c in range(n):
            if open_[c] and steps[c] < 0:
                steps[c] = limit + 1
    return steps


@dataclass(frozen=True)
class FreeGrid:
    """The open cells of a world for a disc of radius ``r0``, and every spine's cells
    (module docstring).

    Attributes
    ----------
    x0, y0
        The grid's lower left corner [m].
    h
        Cell side [m].
    nx, ny
        Cells per row and rows.
    open
        Per cell (row-major), whether it is open.
    cells
        The spines' cells, spine after spine (flat indices, repeats allowed).
    starts
        Where each spine's cells begin in ``cells``; each has at least one.
    """

    x0: float
    y0: float
    h: float
    nx: int
    ny: int
    open: NDArray[np.bool_]
    cells: NDArray[np.intp]
    starts: NDArray[np.intp]

    @classmethod
    def build(cls, walls_a: FloatArray, walls_b: FloatArray, r0: float,
              spines_a: FloatArray, spines_b: FloatArray, cell: float = CELL) -> FreeGrid:
        """The grid over the walls ``walls_a[i] - walls_b[i]`` and the spine segments
        ``spines_a[k] - spines_b[k]`` for a disc of radius ``r0`` [m], cells of side at
        most ``cell`` (and ``0.6 r0``) [m]."""
        if not r0 > 0.0 or not cell > 0.0:
            raise ValueError(f"r0 and cell must be > 0, got {r0!r} and {cell!r}")
        pts = np.concatenate([walls_a, walls_b, spines_a, spines_b]).reshape(-1, 2)
        h = min(cell, 0.6 * r0)
        if pts.shape[0]:
            lo, hi = pts.min(axis=0), pts.max(axis=0)
        else:
            lo = hi = np.zeros(2)
        lo, hi = lo - 2.0 * h, hi + 2.0 * h
        span = hi - lo
        h = max(h, math.sqrt(float(span[0] * span[1]) / MAX_CELLS))
        nx = max(1, math.ceil(float(span[0]) / h))
        ny = max(1, math.ceil(float(span[1]) / h))
        rho = max(r0 - h / math.sqrt(2.0) - _TOL, 0.0)
        # Own writable copies: one compiled signature whatever the world's arrays are.
        open_ = close_cells(np.array(walls_a, dtype=float).reshape(-1, 2),
                            np.array(walls_b, dtype=float).reshape(-1, 2), float(lo[0]),
                            float(lo[1]), h, nx, ny, rho)
        grid = cls(float(lo[0]), float(lo[1]), h, nx, ny, open_, np.zeros(0, dtype=np.intp),
                   np.zeros(0, dtype=np.intp))
        cells, starts = grid._spine_cells(spines_a, spines_b)
        return cls(grid.x0, grid.y0, h, nx, ny, open_, cells, starts)

    def _spine_cells(self, a: FloatArray, b: FloatArray
                     ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        m = a.shape[0]
        if not m:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        length = np.hypot(*(b - a).T)
        n = np.maximum(2, np.ceil(4.0 * length / self.h).astype(np.intp) + 1)
        owner = np.repeat(np.arange(m, dtype=np.intp), n)
        first = np.concatenate([[0], np.cumsum(n)[:-1]])
        s = ((np.arange(owner.size) - first[owner]) / (n - 1)[owner])[:, None]
        p = a[owner] + s * (b - a)[owner]
        i = np.floor((p[:, 0] - self.x0) / self.h).astype(np.intp)
        j = np.floor((p[:, 1] - self.y0) / self.h).astype(np.intp)
        # Each sample's cell and its 8-neighbours, clipped to the grid.
        d = np.array([-1, 0, 1], dtype=np.intp)
        ii = np.clip(i[:, None, None] + d[None, None, :], 0, self.nx - 1)
        jj = np.clip(j[:, None, None] + d[None, :, None], 0, self.ny - 1)
        cell = (jj * self.nx + ii).reshape(owner.size, 9)
        key = np.unique(owner[:, None] * (self.nx * self.ny) + cell)
        spine, cells = np.divmod(key, self.nx * self.ny)
        starts = np.searchsorted(spine, np.arange(m, dtype=np.intp)).astype(np.intp)
        return cells.astype(np.intp), starts

    def cell_of(self, x: float, y: float) -> int:
        """The flat index of the cell of ``(x, y)`` [m]; -1 outside the grid."""
        i = math.floor((x - self.x0) / self.h)
        j = math.floor((y - self.y0) / self.h)
        if not (0 <= i < self.nx and 0 <= j < self.ny):
            return -1
        return int(j * self.nx + i)

    def steps_from(self, x: float, y: float, up_to: float = math.inf
                   ) -> NDArray[np.int32] | None:
        """Breadth-first steps from the cell of ``(x, y)`` [m] to every cell (-1: not
        reached); None when that cell is off the grid or closed (the grid says nothing).

        With a finite ``up_to`` [m] the walk goes only as far as the bounds below need to
        reach ``up_to``: every open cell beyond (or unreachable) counts the steps that put
        its bounds at ``up_to`` or more.
        """
        seed = self.cell_of(x, y)
        if seed < 0 or not self.open[seed]:
            return None
        # A bound is h (D - 1): D = k + 1 with the least k such that h k >= up_to (in
        # floats: ceil(up_to / h) may fall an ulp short of it) puts it at up_to.
        limit = -1
        if math.isfinite(up_to):
            limit = max(math.ceil(up_to / self.h), 0)
            if self.h * limit < up_to:
                limit += 1
        return np.asarray(grid_steps(self.open, self.nx, self.ny, seed, limit))

    def spine_bounds(self, steps: NDArray[np.int32] | None, n_spines: int) -> FloatArray:
        """Per spine (of the ``n_spines`` the grid was built with), a lower bound [m] on
        the length of any path from the seed of ``steps`` (:meth:`steps_from`) to a point
        of the spine that keeps the disc clear of the walls: ``h (D - 1)`` (module
        docstring), at least 0; ``inf`` where none exists; 0 without ``steps``."""
        if steps is None or not self.cells.size:
            return np.zeros(n_spines)
        got = steps[self.cells].astype(float)
        got[got < 0] = np.inf
        least = np.minimum.reduceat(got, self.starts)
        return np.asarray(np.maximum(self.h * (least - 1.0), 0.0), dtype=float)

    def point_bound(self, steps: NDArray[np.int32] | None, x: float, y: float) -> float:
        """A lower bound [m] on the length of a path from the seed of ``steps`` to
        ``(x, y)`` that keeps the disc clear of the walls (``inf`` when none exists, 0
        without ``steps`` or off the grid)."""
        c = self.cell_of(x, y)
        if steps is None or c < 0:
            return 0.0
        s = int(steps[c])
        if s < 0:
            return math.inf if self.open[c] else 0.0
        return max(self.h * (s - 1), 0.0)


__all__ = [
    "CELL",
    "FreeGrid",
    "close_cells",
    "grid_steps",
]
