"""A precomputed clearance grid: the OMPL baseline's fast and sound test of a robot state.

The grid covers the world's bounding box with square cells (2 cm by default) and holds,
at the centre ``c`` of every cell, the signed clearance ``s(c)``: the exact distance from
``c`` to the nearest wall, positive in free space and negative outside it, clamped to
``[-(r0 + cell), r0 + cell]`` (farther walls do not matter to a disc of radius ``r0``).
The signed distance to the walls changes by at most the distance moved, and so does its
clamped value ``v``; for a point ``p`` whose nearest centre is ``c``::

    v(p) >= v(c) - |p - c|

and since ``v(p) >= r0`` exactly where ``s(p) >= r0``, the test ``v(c) - |p - c| >= r0``
never accepts a disc that reaches a wall. It refuses only discs whose clearance is below
``r0 + 2 |p - c|`` (at most ``r0 + cell sqrt 2``), so it is exact to within the cell. One
test is a few arithmetic operations and one array read: no query of
:class:`planner.world.World` per state.

The distances are computed once per map, exactly, by the same point-to-segment formula as
the world's: every wall meets the cell centres within ``r0 + cell`` of it. Which centres
lie in free space follows from the walls' parity along each row of centres (the walls of a
map are axis-aligned: a ray to the left of a free point crosses the vertical walls an odd
number of times). Tested against :meth:`World.distance` and :meth:`World.contains`.

Lengths in [m].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.world import World

FloatArray = NDArray[np.float64]

#: Default cell size [m].
CELL = 0.02
#: Wall-and-centre pairs measured at once (bounds the memory of the build).
_PAIR_BUDGET = 4_000_000


@dataclass(frozen=True, eq=False)
class ClearanceGrid:
    """Signed clearance at the cell centres of a world's bounding box.

    Attributes
    ----------
    x0, y0
        Lower-left corner of the grid [m]; cell ``(j, i)`` has its centre at
        ``(x0 + (i + 1/2) cell, y0 + (j + 1/2) cell)``.
    cell
        Cell size [m].
    r0
        The disc radius the grid was made for [m]; values are capped at ``r0 + cell``.
    values
        ``(ny, nx)`` signed clearance of the centres [m]: distance to the nearest wall,
        negated outside free space, in ``[-(r0 + cell), r0 + cell]``.
    """

    x0: float
    y0: float
    cell: float
    r0: float
    values: FloatArray

    @classmethod
    def build(cls, world: World, r0: float, cell: float = CELL) -> ClearanceGrid:
        """The grid of ``world`` for a disc of radius ``r0`` [m] with cells of ``cell`` [m].

        Raises
        ------
        ValueError
            For a non-positive ``r0`` or ``cell``, or a world with a wall that is not
            axis-aligned (the free-side parity needs rectilinear walls).
        """
        for label, value in (("r0", r0), ("cell", cell)):
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{label} must be a positive finite length, got {value!r}")
        a, b = world.walls.a, world.walls.b
        vertical = a[:, 0] == b[:, 0]
        slanted = np.flatnonzero(~vertical & (a[:, 1] != b[:, 1]))
        if slanted.size:
            k = int(slanted[0])
            raise ValueError(f"{world.name}: wall {k} ({a[k].tolist()} -> {b[k].tolist()}) is "
                             "not axis-aligned; the clearance grid needs rectilinear walls")
        bounds = world.bounds
        x0, y0 = float(bounds.xmin), float(bounds.ymin)
        nx = max(1, math.ceil((bounds.xmax - x0) / cell))
        ny = max(1, math.ceil((bounds.ymax - y0) / cell))
        cap = r0 + cell
        dist = _wall_distances(a, b, x0, y0, cell, nx, ny, cap)
        free = _free_centres(a[vertical], b[vertical], x0, y0, cell, nx, ny)
        return cls(x0, y0, cell, float(r0), np.where(free, dist, -dist))

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        ny, nx = self.values.shape
        return int(ny), int(nx)

    def centres(self) -> FloatArray:
        """``(ny, nx, 2)`` cell centres [m]."""
        ny, nx = self.shape
        xs = self.x0 + (np.arange(nx) + 0.5) * self.cell
        ys = self.y0 + (np.arange(ny) + 0.5) * self.cell
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx, gy], axis=-1)

    def lower_bound(self, points: ArrayLike) -> FloatArray:
        """``v(c) - |p - c|`` for each ``(..., 2)`` point [m]: at most its clamped signed
        clearance (``-inf`` outside the grid)."""
        p = np.asarray(points, dtype=float)
        ny, nx = self.shape
        i = np.floor((p[..., 0] - self.x0) / self.cell).astype(np.int64)
        j = np.floor((p[..., 1] - self.y0) / self.cell).astype(np.int64)
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        ic, jc = np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)
        cx = self.x0 + (ic + 0.5) * self.cell
        cy = self.y0 + (jc + 0.5) * self.cell
        lb = self.values[jc, ic] - np.hypot(p[..., 0] - cx, p[..., 1] - cy)
        return np.where(inside, lb, -np.inf)

    def is_clear(self, points: ArrayLike) -> NDArray[np.bool_]:
        """The test of the module docstring for each ``(..., 2)`` point: True only where a
        disc of radius ``r0`` lies in free space."""
        return np.asarray(self.lower_bound(points) >= self.r0)

    def point_test(self) -> Callable[[float, float], bool]:
        """:meth:`is_clear` for one point ``(x, y)``, as plain arithmetic (a callback that
        OMPL calls for every state it checks)."""
        x0, y0, cell, r0 = self.x0, self.y0, self.cell, self.r0
        inv = 1.0 / cell
        ny, nx = self.shape
        values = self.values
        floor, hypot = math.floor, math.hypot

        def clear(x: float, y: float) -> bool:
            i = floor((x - x0) * inv)
            j = floor((y - y0) * inv)
            if not (0 <= i < nx and 0 <= j < ny):
                return False
            return bool(values[j, i] - hypot(x - (x0 + (i + 0.5) * cell),
                                             y - (y0 + (j + 0.5) * cell)) >= r0)

        return clear


def _index_range(lo: FloatArray, hi: FloatArray, origin: float, cell: float,
                 n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """First and one-past-last index of the centres ``origin + (i + 1/2) cell`` in
    ``[lo, hi]``, clipped to ``[0, n]``."""
    first = np.ceil((lo - origin) / cell - 0.5).astype(np.int64)
    last = np.floor((hi - origin) / cell - 0.5).astype(np.int64) + 1
    return np.clip(first, 0, n), np.clip(last, 0, n)


def _wall_distances(a: FloatArray, b: FloatArray, x0: float, y0: float, cell: float,
                    nx: int, ny: int, cap: float) -> FloatArray:
    """``(ny, nx)`` distance from each centre to the nearest wall, capped at ``cap``."""
    out = np.full(ny * nx, cap)
    lo, hi = np.minimum(a, b) - cap, np.maximum(a, b) + cap
    i0, i1 = _index_range(lo[:, 0], hi[:, 0], x0, cell, nx)
    j0, j1 = _index_range(lo[:, 1], hi[:, 1], y0, cell, ny)
    ni, nj = i1 - i0, j1 - j0
    counts = ni * nj
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    csum = np.cumsum(counts)
    k0 = 0
    while k0 < len(a):
        # Walls in chunks of about _PAIR_BUDGET (wall, centre) pairs.
        base = csum[k0 - 1] if k0 else 0
        k1 = max(k0 + 1, int(np.searchsorted(csum, base + _PAIR_BUDGET, side="right")))
        walls = np.arange(k0, k1)
        c = counts[walls]
        owner = np.repeat(walls, c)
        offset = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        i = i0[owner] + offset % np.maximum(ni[owner], 1)
        j = j0[owner] + offset // np.maximum(ni[owner], 1)
        px = x0 + (i + 0.5) * cell - a[owner, 0]
        py = y0 + (j + 0.5) * cell - a[owner, 1]
        t = np.clip((px * ab[owner, 0] + py * ab[owner, 1]) / den[owner], 0.0, 1.0)
        d = np.hypot(px - t * ab[owner, 0], py - t * ab[owner, 1])
        np.minimum.at(out, j * nx + i, d)
        k0 = k1
    return out.reshape(ny, nx)


def _free_centres(a: FloatArray, b: FloatArray, x0: float, y0: float, cell: float,
                  nx: int, ny: int) -> NDArray[np.bool_]:
    """``(ny, nx)`` whether each centre lies in free space, from the vertical walls
    ``a -> b``: an odd number of them cross the row to the left of a free centre (a wall
    covers the rows of centres in ``[y_low, y_high)``, so a vertex is counted once)."""
    toggles = np.zeros((ny, nx + 1), dtype=np.int64)
    y_lo, y_hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    j0 = np.clip(np.ceil((y_lo - y0) / cell - 0.5).astype(np.int64), 0, ny)
    j1 = np.clip(np.ceil((y_hi - y0) / cell - 0.5).astype(np.int64), 0, ny)
    # The first centre right of the wall: x0 + (i + 1/2) cell > x.
    col = np.clip(np.floor((a[:, 0] - x0) / cell - 0.5).astype(np.int64) + 1, 0, nx)
    rows = j1 - j0
    owner = np.repeat(np.arange(len(a)), rows)
    j = j0[owner] + np.arange(owner.size) - np.repeat(np.cumsum(rows) - rows, rows)
    np.add.at(toggles, (j, col[owner]), 1)
    return np.asarray(np.cumsum(toggles[:, :nx], axis=1) % 2 == 1)
