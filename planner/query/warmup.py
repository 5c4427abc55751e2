"""Compile (or load from the on-disk cache) every kernel a query uses, up front.

A long-running planner (the daemon) calls :func:`warm_up` at start-up, through
:meth:`planner.query.QueryPlanner.prepare`, so that no query pays for compilation.
"""

from __future__ import annotations

import math

import numpy as np

from planner.curves.dubins import dubins_lengths
from planner.curves.kernels import (
    PROOF_ARC,
    PROOF_LINE,
    PROOF_SPIRAL,
    clearance_proofs,
    region_clear,
)
from planner.endportions.kernels import (
    UNDECIDED,
    WALL_CELL,
    circle_extent,
    departure_count,
    departure_size,
    final_radius,
    first_orders,
    join_clear,
    join_geometry,
    join_point,
    join_shape,
    level_triples,
    low_turn_grid,
    merge_checks,
    merge_geometry,
    merge_point,
    range_search,
    range_searches,
    rest_join_search,
    screen_merges,
    screen_merges_near,
    smooth_geometry,
    smooth_point,
    spiral_clear,
    wall_cells,
)
from planner.parallel import LAUNCH_LOCK
from planner.query.direct import join_candidates
from planner.query.geodesic import close_cells, grid_steps
from planner.query.search import astar_csr, extend_reached, strong_components
from planner.world.contact import _first_contacts
from planner.world.kernels import ray_walk


def warm_up() -> None:
    """Compile every kernel for the argument types the planner passes (or load them from
    the on-disk cache), so that no query pays for it: a long-running planner calls this at
    start-up (:meth:`planner.query.QueryPlanner.prepare` does)."""
    one = np.ones(1)
    two = np.ones((1, 2))
    walls_a = np.array([[0.0, 0.0]])
    walls_b = np.array([[1.0, 0.0]])
    ro_grid = np.array([1.0, 0.5])
    ro_grid.setflags(write=False)  # the alpha grid is one cached read-only array per beta
    cells = wall_cells(walls_a, walls_b, WALL_CELL)
    level_triples(one, one, one, one, one, one, one, two, one, two, two, one,
                  np.zeros(1, dtype=np.intp))
    with LAUNCH_LOCK:
        first_orders(one, one, one, one, one, one, one, one, one, one, two, two, two, one,
                     ro_grid, 0.5, 3.0, 1e-6, 1e-9, 32, 12)
        screen_merges(one, one, one, one, one, one, one, one, one, one, two, two, two, one,
                      np.ones((1, 12)), np.ones(1, dtype=np.int64), walls_a, walls_b, 0.0,
                      0.0, 1.0, 0.1, 1e-9)
        screen_merges_near(one, one, one, one, one, one, one, one, one, one, two, two, two,
                           one, np.ones((1, 12)), np.ones(1, dtype=np.int64), walls_a,
                           walls_b, 0.0, 0.0, 1.0, cells, 0.1, 1e-9)
    merge_checks(0.5, 1.0, 0.0, 1.0, 0.5, 1.0, walls_a, walls_b, 0.0, 0.0, 5.0, 0.1, 1e-9)
    merge_geometry(0.5, 0.0, 1.0, 1.0, 1.0, 0.0, 6.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
                   1.0, 5.0, one)
    merge_point(0.5, 0.0, 1.0, 1.0, 1.0, 0.0, 6.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0,
                5.0, 1.0)
    spiral_clear(0.0, 1.0, 0.0, 0.5, 1.0, walls_a, walls_b, 0.0, 0.0, 5.0, 0.1)
    circle_extent(0.0, 1.0, 0.5, 0.0, 1.0, walls_a, walls_b, 0.1, 0.0, 0.0, 5.0, 1e-9)
    # The world's own wall arrays are read-only (a second signature of the same kernels).
    ro_a, ro_b = walls_a.copy(), walls_b.copy()
    ro_a.setflags(write=False)
    ro_b.setflags(write=False)
    merge_checks(0.5, 1.0, 0.0, 1.0, 0.5, 1.0, ro_a, ro_b, 0.0, 0.0, math.inf, 0.1, 1e-9)
    spiral_clear(0.0, 1.0, 0.0, 0.5, 1.0, ro_a, ro_b, 0.0, 0.0, math.inf, 0.1)
    circle_extent(0.0, 1.0, 0.5, 0.0, 1.0, ro_a, ro_b, 0.1, 0.0, 0.0, math.inf, 1e-9)
    csr = (np.array([0, 1, 1], dtype=np.int64), np.array([1], dtype=np.int64), one,
           np.zeros(1, dtype=np.int64), np.zeros(1), np.array([np.nan, 0.0]))
    no_marks = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    astar_csr(*csr, np.zeros(2), np.zeros((2, 2)), 0.0, 0.0, 1.0, *no_marks)
    astar_csr(*csr, np.zeros(0), np.zeros((2, 2)), 0.0, 0.0, 1.0, *no_marks)
    # The search's reach test walks the net's own CSR arrays from Python.
    extend_reached(csr[0], csr[1], np.zeros(2, dtype=np.bool_), np.zeros(1, dtype=np.int64))
    strong_components(csr[0], csr[1])
    grid_steps(close_cells(walls_a, walls_b, -1.0, -1.0, 0.5, 6, 6, 0.1), 6, 6, 14, -1)
    codes = np.full((1, 1), UNDECIDED, dtype=np.int64)
    with LAUNCH_LOCK:
        range_searches(one, one, one, one, one, one, one, one, one, one, two, two, two, one,
                       one, one, np.zeros(1, dtype=np.intp), np.ones((1, 1)),
                       np.ones(1, dtype=np.int64), codes, walls_a, walls_b, 0.0, 0.0, 5.0,
                       cells, ro_a, ro_b, 0.1, 1e-9, 0.5, 4.9, 8.0, ro_grid, 1e-9, 32, 12, 1e-4)
    range_search(0.5, 0.0, 1.0, 1.0, 1.0, 0.0, 6.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
                 1.0, 5.0, 0.0, 0.0, one, np.full(1, UNDECIDED, dtype=np.int64), walls_a,
                 walls_b, 0.0, 0.0, 5.0, ro_a, ro_b, 0.1, 1e-9, 0.5, 4.9, 8.0, ro_grid, 1e-9,
                 32, 12, 1e-4)
    smooth_point(0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
                 1.0, 5.0, 1.0, 0.5, 8.0, 1e-9)
    smooth_geometry(0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
                    1.0, 5.0, one, 0.5, 8.0, 1e-9)
    for la, lb in ((walls_a, walls_b), (ro_a, ro_b)):
        departure_count(0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 0.5, 4.9, 8.0, la, lb, 0.0, 0.0, 5.0,
                        ro_a, ro_b, 0.1)
    departure_size(0.2, 0.5, 0.5, 8.0)
    join_shape(0.5, 8.0, 4.9)
    join_point(0.5, 0.0, 1.0, 1.0, 0.0, 6.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 5.0,
               1.0, 8.0, 4.9, 0.5)
    join_geometry(0.5, 0.0, 1.0, 1.0, 0.0, 6.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0,
                  5.0, one, 8.0, 4.9, 0.5)
    final_radius(0.2, 0.5, 0.5, 8.0)
    low_turn_grid(1.0, 0.1)
    ro_one = one.copy()
    ro_one.setflags(write=False)  # the rest joins' table of radii is read-only
    with LAUNCH_LOCK:
        rest_join_search(0.0, 0.0, 0.0, ro_one, ro_one, ro_one, ro_one, two, one, two, two,
                         one, np.zeros(1, dtype=np.intp), 8.0, 4.9, 0.1, walls_a, walls_b,
                         0.0, 0.0, 5.0, ro_a, ro_b, 1e-9, 1e-13)
    for la, lb in ((walls_a, walls_b), (ro_a, ro_b)):
        join_clear(0.0, 0.0, 0.0, 1.0, 1.0, 0.5, 0.1, la, lb, 0.0, 0.0, 5.0, ro_a, ro_b, 0.1)
    # The direct joins' pair bounds and shapes (their tables are plain arrays).
    dubins_lengths(np.zeros((1, 3)), np.ones((1, 3)), 1.0)
    for open_ in (np.zeros(0, dtype=bool), np.ones(4, dtype=bool)):
        join_candidates(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, np.ones(4), np.ones(4), np.ones(2), 1,
                        0.5, 4.9, 1e-9, 4, 1e-13, np.ones(8), True, True, open_, 0.0, 0.0,
                        1.0, 2, 2)
    proofs = np.array([[0.0, 1.0, 1.0, 1.0, 0.0], [0.0, 1.0, 0.5, 0.0, 1.0],
                       [0.0, 1.0, 0.0, 1.0, 0.5]])
    clearance_proofs(np.array([PROOF_LINE, PROOF_ARC, PROOF_SPIRAL], dtype=np.int64), proofs,
                     ro_a, ro_b, 0.1)
    v = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 2.0]])
    region_clear(v, False, 0.0, 0.0, 0.0, 0.0, 0.0, walls_a, walls_b, 0.1)
    v.setflags(write=False)  # regions keep their vertices read-only
    region_clear(v, True, 0.0, 1.5, 0.5, 0.0, 1.0, walls_a, walls_b, 0.1)
    # A heading line's first contact (the near paths), on the world's read-only walls.
    _first_contacts(two, two, ro_a, ro_b, 0.1)
    # The world's ray casts (the daemon's sonar correction); its wall rows are read-only.
    rows = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0], [1.0]])
    rows.setflags(write=False)
    ray_walk(np.array([[0.5, 1.0]]), np.zeros(1), 1.0, 0.0, 0.0, 1.0, 1, 1,
             np.array([0, 1], dtype=np.intp), np.zeros(1, dtype=np.intp), rows, 1.0)
