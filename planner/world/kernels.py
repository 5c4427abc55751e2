"""Compiled loops of the world layer: the rays' walk through the wall grid.

:func:`ray_walk` is :meth:`planner.world.World.ray_cast`'s traversal (Amanatides-Woo,
cell by cell): per cell its walls are tested in the bin's order and a wall replaces the
best one only when strictly nearer (ties go to the earliest cell, then the earlier wall of
the bin), and a ray stops once its best range is no farther than the exit of the cell it
is in. :func:`first_wall` is that walk for one ray, for other compiled code: the
simulated sonars and the daemon's sonar correction walk their beams' few dozen rays with
it, given the world's grid as plain values (:class:`planner.world.RayGrid`).

Kernels are cached on disk (``cache=True``) and release the GIL (``nogil=True``); numba
keys a cached kernel on its own file only: after editing this module, ``make
clean-cache`` (which also clears the kernels of other packages that call these).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["first_wall", "incidence_of", "ray_walk"]

_EPS = 1e-12


@njit(cache=True, nogil=True)
def _wall_range(ox: float, oy: float, ux: float, uy: float, ax: float, ay: float, ex: float,
                ey: float, length: float, scale: float) -> float:
    """Range [m] at which the ray (o, unit u) first meets the wall a + [0, 1] e, or inf."""
    wx = ax - ox
    wy = ay - oy
    denom = ux * ey - uy * ex
    safe = denom if denom != 0.0 else 1.0
    t = (wx * ey - wy * ex) / safe
    w_u = wx * uy - wy * ux
    s = w_u / safe
    crossing = denom != 0.0 and t >= 0.0 and s >= -_EPS and s <= 1.0 + _EPS
    t = max(t, 0.0) if crossing else math.inf
    # A ray running along a wall meets it where it first reaches it.
    if abs(w_u) <= _EPS * max(length, 1.0) * scale and abs(denom) <= _EPS * length:
        ta = wx * ux + wy * uy
        tb = ta + (ex * ux + ey * uy)
        near, far = min(ta, tb), max(ta, tb)
        t_col = math.inf if far < 0.0 else max(near, 0.0)
        t = min(t, t_col)
    return t


@njit(cache=True, nogil=True)
def first_wall(
    o0: float, o1: float, u0: float, u1: float, max_range: float, lo_x: float, lo_y: float,
    h: float, nx: int, ny: int, bin_start: np.ndarray, bin_walls: np.ndarray, rows: np.ndarray,
    scale: float,
) -> tuple[float, int]:
    """The first wall of one ray: its range [m] (inf for none within reach) and index (-1).

    The walk of :func:`ray_walk` for a single ray, callable from other compiled code (the
    simulated sonars and the sonar correction walk their beams' rays with it).

    Parameters
    ----------
    o0, o1
        The ray's origin [m].
    u0, u1
        Its unit direction, ``(cos, sin)`` of its angle.
    max_range, lo_x, lo_y, h, nx, ny, bin_start, bin_walls, rows, scale
        As for :func:`ray_walk`.

    Returns
    -------
    tuple
        The range of the nearest wall met [m] (it may exceed ``max_range`` by up to a
        cell; inf when none was met) and that wall's index (-1).
    """
    best = math.inf
    best_wall = -1
    ax, ay, ex, ey, length = rows[0], rows[1], rows[2], rows[3], rows[4]
    hi_x = lo_x + nx * h
    hi_y = lo_y + ny * h
    # Where the ray enters and leaves the grid rectangle (slab method).
    inv0 = 1.0 / u0 if u0 != 0.0 else math.inf
    inv1 = 1.0 / u1 if u1 != 0.0 else math.inf
    if u0 != 0.0:
        t1, t2 = (lo_x - o0) * inv0, (hi_x - o0) * inv0
        tmin0, tmax0 = min(t1, t2), max(t1, t2)
    elif lo_x <= o0 <= hi_x:
        tmin0, tmax0 = -math.inf, math.inf
    else:
        tmin0, tmax0 = math.inf, -math.inf
    if u1 != 0.0:
        t1, t2 = (lo_y - o1) * inv1, (hi_y - o1) * inv1
        tmin1, tmax1 = min(t1, t2), max(t1, t2)
    elif lo_y <= o1 <= hi_y:
        tmin1, tmax1 = -math.inf, math.inf
    else:
        tmin1, tmax1 = math.inf, -math.inf
    t_in = max(max(tmin0, tmin1), 0.0)
    t_out = min(tmax0, tmax1)
    if t_in <= t_out and t_in <= max_range:
        i = int(min(max(math.floor((o0 + t_in * u0 - lo_x) / h), 0.0), nx - 1.0))
        j = int(min(max(math.floor((o1 + t_in * u1 - lo_y) / h), 0.0), ny - 1.0))
        step0 = 1 if u0 > 0.0 else (-1 if u0 < 0.0 else 0)
        step1 = 1 if u1 > 0.0 else (-1 if u1 < 0.0 else 0)
        next0 = ((lo_x + (i + (1 if step0 > 0 else 0)) * h - o0) * inv0 if step0
                 else math.inf)
        next1 = ((lo_y + (j + (1 if step1 > 0 else 0)) * h - o1) * inv1 if step1
                 else math.inf)
        delta0 = h * abs(inv0) if step0 else math.inf
        delta1 = h * abs(inv1) if step1 else math.inf
        while True:
            c = j * nx + i
            for k in range(bin_start[c], bin_start[c + 1]):
                w = bin_walls[k]
                t = _wall_range(o0, o1, u0, u1, ax[w], ay[w], ex[w], ey[w], length[w],
                                scale)
                if t < best:
                    best = t
                    best_wall = w
            exit_t = min(next0, next1)
            if next0 <= next1:
                i += step0
                next0 += delta0
                off = i < 0 or i >= nx
            else:
                j += step1
                next1 += delta1
                off = j < 0 or j >= ny
            if best <= exit_t or exit_t > max_range or off:
                break
    return best, best_wall


@njit(cache=True, nogil=True)
def incidence_of(u0: float, u1: float, wall: int, rows: np.ndarray) -> float:
    """The angle between the unit direction ``u`` and wall ``wall``'s normal [rad], in
    [0, pi/2] (``rows`` as for :func:`ray_walk`)."""
    cosine = abs(u0 * rows[5, wall] + u1 * rows[6, wall])
    return math.acos(min(max(cosine, 0.0), 1.0))


@njit(cache=True, nogil=True)
def ray_walk(
    o: np.ndarray, angle: np.ndarray, max_range: float, lo_x: float, lo_y: float, h: float,
    nx: int, ny: int, bin_start: np.ndarray, bin_walls: np.ndarray, rows: np.ndarray,
    scale: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The first wall of every ray: ``(distance, hit, wall, incidence)``.

    Parameters
    ----------
    o, angle
        Ray origins ``(M, 2)`` [m] and directions ``(M,)`` [rad].
    max_range
        Rays stop past this range [m].
    lo_x, lo_y, h, nx, ny
        The grid: lower corner [m], cell side [m], cells along x and y.
    bin_start, bin_walls
        The walls of cell ``c`` are ``bin_walls[bin_start[c]:bin_start[c + 1]]``.
    rows
        ``(7, N)``: each wall's start x, y [m], its vector to the end x, y [m], its length
        [m] and its unit normal x, y.
    scale
        The world's coordinate scale [m] (collinearity tolerance).

    Returns
    -------
    tuple
        Per ray: the range of its first wall [m] (``max_range`` for none), whether it met
        one within ``max_range``, the wall's index (-1), and the angle between the ray and
        the wall's normal [rad] (NaN).
    """
    m = o.shape[0]
    distance = np.empty(m)
    hit = np.zeros(m, dtype=np.bool_)
    wall = np.full(m, -1, dtype=np.intp)
    incidence = np.full(m, np.nan)
    for r in range(m):
        u0, u1 = math.cos(angle[r]), math.sin(angle[r])
        best, best_wall = first_wall(o[r, 0], o[r, 1], u0, u1, max_range, lo_x, lo_y, h, nx,
                                     ny, bin_start, bin_walls, rows, scale)
        if best <= max_range:
            distance[r] = best
            hit[r] = True
            wall[r] = best_wall
            incidence[r] = incidence_of(u0, u1, best_wall, rows)
        else:
            distance[r] = max_range
    return distance, hit, wall, incidence
