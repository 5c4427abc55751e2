"""Compiled loop of the simulated sonars: each transducer's nearest echoes in one call.

:func:`scan_echoes` walks every ray of every transducer's beam through the world's wall
grid (:func:`planner.world.kernels.first_wall`, the walk of ``World.ray_cast``) and
keeps, per transducer, the nearest hit whose incidence allows an echo and the nearest hit
at all: what :meth:`sim_hal.robot.SimRobot.sonar_scan` makes its readings from. A scan
is a few dozen rays, where the fixed cost of a cast and of a loop in Python over its
results is most of the work: one compiled call does both.

Cached on disk (``cache=True``); numba keys a cached kernel on its own file only: after
editing this module or the world's kernels it calls, ``make clean-cache``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.world.kernels import first_wall, incidence_of

__all__ = ["scan_echoes", "warm_up"]


@njit(cache=True, nogil=True)
def scan_echoes(
    o: np.ndarray, angle: np.ndarray, n_mounts: int, specular: float, max_range: float,
    lo_x: float, lo_y: float, h: float, nx: int, ny: int, bin_start: np.ndarray,
    bin_walls: np.ndarray, rows: np.ndarray, scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per transducer, the nearest echo and the nearest hit of its beam's rays [m].

    Parameters
    ----------
    o, angle
        Ray origins ``(M, 2)`` [m] and directions ``(M,)`` [rad]; transducer ``i`` owns
        rays ``i * M / n_mounts`` up to ``(i + 1) * M / n_mounts``.
    n_mounts
        Transducers (``M`` is a multiple of it).
    specular
        Largest incidence that still returns an echo [rad].
    max_range
        Rays stop past this range [m].
    lo_x, lo_y, h, nx, ny, bin_start, bin_walls, rows, scale
        The world's grid (:meth:`planner.world.RayGrid.args`).

    Returns
    -------
    tuple
        ``(n_mounts,)`` each: the range of the nearest hit within ``max_range`` whose
        incidence is at most ``specular``, and of the nearest hit within ``max_range`` at
        all [m]; inf where there is none.
    """
    n_rays = o.shape[0] // n_mounts
    echo = np.full(n_mounts, math.inf)
    nearest = np.full(n_mounts, math.inf)
    for i in range(n_mounts):
        best_echo = math.inf
        best_any = math.inf
        for k in range(i * n_rays, (i + 1) * n_rays):
            u0, u1 = math.cos(angle[k]), math.sin(angle[k])
            d, w = first_wall(o[k, 0], o[k, 1], u0, u1, max_range, lo_x, lo_y, h, nx, ny,
                              bin_start, bin_walls, rows, scale)
            if d <= max_range:
                if d < best_any:
                    best_any = d
                if d < best_echo and incidence_of(u0, u1, w, rows) <= specular:
                    best_echo = d
        echo[i] = best_echo
        nearest[i] = best_any
    return echo, nearest


def warm_up() -> None:
    """Compile :func:`scan_echoes` for the argument types the simulation passes (or load
    it from the on-disk cache)."""
    rows = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0], [1.0]])
    rows.setflags(write=False)  # the world's wall rows are read-only
    scan_echoes(np.array([[0.5, 1.0]]), np.zeros(1), 1, 0.5, 1.0, 0.0, 0.0, 1.0, 1, 1,
                np.array([0, 1], dtype=np.intp), np.zeros(1, dtype=np.intp), rows, 1.0)
