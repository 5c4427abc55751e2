"""A uniform grid of spine segments: the directed spines within reach of a configuration.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import overload

import numpy as np
from numpy.typing import NDArray

from planner.endportions.construction import _frame, _Targets
from planner.geometry import (
    FloatArray,
    Point,
    point_segment_distance,
)
from planner.roadmaps.spinenet import Spine


class SpineIndex:
    """A uniform grid of spine segments for "which spines come within ``radius``" queries.

    Parameters
    ----------
    spines
        The spines (their ``index`` fields are what :meth:`near` returns).
    cell
        Cell size [m]; default about twice the median spine length, at least 1 m.
    """

    def __init__(self, spines: Sequence[Spine], cell: float | None = None) -> None:
        self.spines = tuple(spines)
        n = len(self.spines)
        self._a = np.array([[s.a.x, s.a.y] for s in self.spines], dtype=float).reshape(n, 2)
        self._b = np.array([[s.b.x, s.b.y] for s in self.spines], dtype=float).reshape(n, 2)
        self._ids = np.array([s.index for s in self.spines], dtype=np.intp)
        if cell is None:
            lengths = np.hypot(*(self._b - self._a).T) if n else np.ones(1)
            cell = max(1.0, 2.0 * float(np.median(lengths)))
        if not cell > 0.0:
            raise ValueError(f"cell must be positive, got {cell!r}")
        self.cell = float(cell)
        self._frames: _Targets | None = None
        self._pos: dict[int, int] = {}
        self._bins: dict[tuple[int, int], list[int]] = {}
        for k in range(n):
            lo = np.floor(np.minimum(self._a[k], self._b[k]) / self.cell).astype(int)
            hi = np.floor(np.maximum(self._a[k], self._b[k]) / self.cell).astype(int)
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    self._bins.setdefault((i, j), []).append(k)

    def _all_frames(self) -> _Targets:
        # Row 2 i (2 i + 1) is spines[i] forward (backward); made once, on first use.
        if self._frames is None:
            self._pos = {int(k): i for i, k in enumerate(self._ids.tolist())}
            self._frames = _Targets.of([_frame(s, fwd) for s in self.spines
                                        for fwd in (True, False)])
        return self._frames

    def frames(self, keys: Sequence[tuple[int, bool]]) -> _Targets:
        """Frames of the directed spines ``(index, forward)``, row by row (every directed
        spine's frame is made once, on first use, and kept)."""
        every = self._all_frames()
        rows = np.array([2 * self._pos[k] + (0 if fwd else 1) for k, fwd in keys],
                        dtype=np.intp)
        return every.take(rows)

    def directed(self, rows: NDArray[np.intp], turned: bool = False) -> _DirectedSpines:
        """Both directed spines of each spine ``self.spines[rows[i]]`` (forward, then
        backward; each direction reversed with ``turned``) and their frames."""
        return _DirectedSpines(self, rows, turned)

    def near(self, point: Point, radius: float) -> list[int]:
        """Indices of the spines within ``radius`` [m] of ``point``, ascending."""
        return [int(k) for k in self._ids[self.near_rows(point, radius)].tolist()]

    def near_rows(self, point: Point, radius: float) -> NDArray[np.intp]:
        """:meth:`near` as positions in :attr:`spines` (in the order of :meth:`near`)."""
        if not radius >= 0.0:
            raise ValueError(f"radius must be >= 0, got {radius!r}")
        p = np.array([point.x, point.y])
        lo = np.floor((p - radius) / self.cell).astype(int)
        hi = np.floor((p + radius) / self.cell).astype(int)
        cand: set[int] = set()
        cells = (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1)
        if cells > len(self._bins):
            for ks in self._bins.values():
                cand.update(ks)
        else:
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    cand.update(self._bins.get((i, j), ()))
        if not cand:
            return np.zeros(0, dtype=np.intp)
        rows = np.array(sorted(cand), dtype=np.intp)
        d = point_segment_distance(p, self._a[rows], self._b[rows])
        kept = rows[d <= radius]
        return kept[np.argsort(self._ids[kept], kind="stable")]

    def near_rows_of(self, points: FloatArray, radius: float) -> list[NDArray[np.intp]]:
        """:meth:`near_rows` of each point ``(n, 2)`` [m], for many points at once: the
        points are taken in blocks of neighbours, and a block measures only the spines whose
        box, grown by ``radius``, meets the block's."""
        if not radius >= 0.0:
            raise ValueError(f"radius must be >= 0, got {radius!r}")
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        out: list[NDArray[np.intp]] = [np.zeros(0, dtype=np.intp)] * pts.shape[0]
        if not pts.shape[0] or not self._a.shape[0]:
            return out
        lo_seg = np.minimum(self._a, self._b) - radius
        hi_seg = np.maximum(self._a, self._b) + radius
        order = np.lexsort((pts[:, 1], np.floor(pts[:, 0] / max(4.0 * radius, self.cell))))
        for start in range(0, order.size, 64):
            idx = order[start:start + 64]
            block = pts[idx]
            rows = np.flatnonzero(np.all(lo_seg <= block.max(axis=0), axis=1)
                                  & np.all(hi_seg >= block.min(axis=0), axis=1))
            if not rows.size:
                continue
            d = point_segment_distance(block[:, None, :], self._a[rows], self._b[rows])
            for k, row in zip(idx.tolist(), d, strict=True):
                kept = rows[row <= radius]
                out[k] = kept[np.argsort(self._ids[kept], kind="stable")]
        return out


class _DirectedSpines(Sequence[tuple[Spine, bool]]):
    """Row ``2 i`` (``2 i + 1``) is the spine ``index.spines[rows[i]]`` forward (backward),
    each direction reversed with ``turned``, as ``(spine, forward)``
    (:meth:`SpineIndex.directed`)."""

    def __init__(self, index: SpineIndex, rows: NDArray[np.intp], turned: bool) -> None:
        self._spines = index.spines
        self._rows = rows.tolist()
        self._turned = turned
        first = 1 if turned else 0
        self.frame_rows = np.stack([2 * rows + first, 2 * rows + 1 - first], axis=1).ravel()
        self._index = index

    def __len__(self) -> int:
        return 2 * len(self._rows)

    @overload
    def __getitem__(self, j: int) -> tuple[Spine, bool]: ...

    @overload
    def __getitem__(self, j: slice) -> list[tuple[Spine, bool]]: ...

    def __getitem__(self, j: int | slice) -> tuple[Spine, bool] | list[tuple[Spine, bool]]:
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(len(self)))]
        size = 2 * len(self._rows)
        if not -size <= j < size:
            raise IndexError(j)
        j %= size
        return self._spines[self._rows[j // 2]], (j % 2 == 0) != self._turned

    def __iter__(self) -> Iterator[tuple[Spine, bool]]:
        return (self[j] for j in range(len(self)))

    def frames(self) -> _Targets:
        """The frames, row by row."""
        return self._index._all_frames().take(self.frame_rows)


__all__ = [
    "SpineIndex",
]
