"""Compiled loop of the simulated sonars: each transducer's nearest echoes in one call.

:func:`scan_echoes` walks every ray of every transducer's beam through the world's wall
grid (:func:`planner.world.kernels.first_wall`, the walk of ``World.ray_cast``) and
keeps, per transducer, the nearest hit whose incidence allows an echo and the nearest hit
at all: what :meth:`sim_hal.robot.SimRobot.sonar_scan` makes its readings from. A scan
is a few dozen rays, where the fixed cost of a cast and of a loop in Python over its
results is most of the work: one compiled call does both, and it places the rays at the
robot's pose and writes into arrays the caller keeps, so that a scan allocates nothing.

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
    mount_xy: np.ndarray, base_angle: np.ndarray, x: float, y: float, theta: float,
    n_mounts: int, specular: float, max_range: float, echo: np.ndarray, nearest: np.ndarray,
    lo_x: float, lo_y: float, h: float, nx: int, ny: int, bin_start: np.ndarray,
    bin_walls: np.ndarray, rows: np.ndarray, scale: float,
) -> None:
    """Per transducer, the nearest echo and the nearest hit of its beam's rays [m].

    Parameters
    ----------
    mount_xy, base_angle
        Per ray ``(M, 2)`` its transducer's position [m] and ``(M,)`` its direction
        [rad], in the robot's frame; transducer ``i`` owns rays ``i * M / n_mounts`` up
        to ``(i + 1) * M / n_mounts``.
    x, y, theta
        The robot's position [m] and heading [rad]: ray ``k`` starts at ``mount_xy[k]``
        turned by ``theta`` plus ``(x, y)`` (:func:`ray_origins`), in direction
        ``base_angle[k] + theta``.
    n_mounts
        Transducers (``M`` is a multiple of it).
    specular
        Largest incidence that still returns an echo [rad].
    max_range
        Rays stop past this range [m].
    echo, nearest
        ``(n_mounts,)`` each, written: the range of the nearest hit within ``max_range``
        whose incidence is at most ``specular``, and of the nearest hit within
        ``max_range`` at all [m]; inf where there is none.
    lo_x, lo_y, h, nx, ny, bin_start, bin_walls, rows, scale
        The world's grid (:meth:`planner.world.RayGrid.args`).
    """
    n_rays = mount_xy.shape[0] // n_mounts
    c, s = math.cos(theta), math.sin(theta)
    for i in range(n_mounts):
        best_echo = math.inf
        best_any = math.inf
        for k in range(i * n_rays, (i + 1) * n_rays):
            angle = base_angle[k] + theta
            u0, u1 = math.cos(angle), math.sin(angle)
            mx, my = mount_xy[k, 0], mount_xy[k, 1]
            d, w = first_wall((mx * c - my * s) + x, (mx * s + my * c) + y, u0, u1,
                              max_range, lo_x, lo_y, h, nx, ny, bin_start, bin_walls, rows,
                              scale)
            if d <= max_range:
                if d < best_any:
                    best_any = d
                if d < best_echo and incidence_of(u0, u1, w, rows) <= specular:
                    best_echo = d
        echo[i] = best_echo
        nearest[i] = best_any


def warm_up() -> None:
    """Compile :func:`scan_echoes` for the argument types the simulation passes (or load
    it from the on-disk cache)."""
    rows = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0], [1.0]])
    rows.setflags(write=False)  # the world's wall rows are read-only
    scan_echoes(np.array([[0.5, 1.0]]), np.zeros(1), 0.0, 0.0, 0.0, 1, 0.5, 1.0, np.zeros(1),
                np.zeros(1), 0.0, 0.0, 1.0, 1, 1, np.array([0, 1], dtype=np.intp),
                np.zeros(1, dtype=np.intp), rows, 1.0)
