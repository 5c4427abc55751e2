"""Compiled loops of the simulated sonars: each transducer's nearest echoes, and its
reading, in one call each.

:func:`scan_echoes` walks every ray of every transducer's beam through the world's wall
grid (:func:`planner.world.kernels.first_wall`, the walk of ``World.ray_cast``) and
keeps, per transducer, the nearest hit whose incidence allows an echo and the nearest hit
at all: what :meth:`sim_hal.robot.SimRobot.sonar_scan` makes its readings from. A scan
is a few dozen rays, where the fixed cost of a cast and of a loop in Python over its
results is most of the work: one compiled call does both, and it places the rays at the
robot's pose and writes into arrays the caller keeps, so that a scan allocates nothing.
:func:`classify_readings` then turns each transducer's echoes and random draws into its
range and status (dropouts, multipath returns, noise, the range limit).

Cached on disk (``cache=True``); numba keys a cached kernel on its own file only: after
editing this module or the world's kernels it calls, ``make clean-cache``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.world.kernels import first_wall, incidence_of

__all__ = [
    "READ_NO_ECHO",
    "READ_OK",
    "READ_OUT_OF_RANGE",
    "classify_readings",
    "scan_echoes",
    "warm_up",
]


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


#: Codes of :func:`classify_readings`, indexed as :data:`sim_hal.robot`'s statuses.
READ_OK, READ_NO_ECHO, READ_OUT_OF_RANGE = range(3)


@njit(cache=True, nogil=True)
def classify_readings(
    echo: np.ndarray, nearest: np.ndarray, u: np.ndarray, noise: np.ndarray,
    dropout: float, multipath: float, extra_lo: float, extra_hi: float, sigma: float,
    max_range: float, rng: np.ndarray, code: np.ndarray,
) -> None:
    """Each transducer's reading from its nearest echo and hit, and its random draws.

    Parameters
    ----------
    echo, nearest
        ``(n,)`` :func:`scan_echoes`'s outputs [m] (inf for none).
    u
        ``(3 n,)`` uniform draws on ``[0, 1)``: per transducer a dropout, a multipath and
        an extra-path draw (the first, second and third ``n``).
    noise
        ``(n,)`` standard normal draws.
    dropout, multipath
        Probabilities of a dropped reading and of a multipath return where the beam has
        no specular echo.
    extra_lo, extra_hi
        A multipath return's extra path, as a share of the nearest hit's range.
    sigma
        The range noise's standard deviation [m].
    max_range
        Ranges past this read out of range [m].
    rng, code
        ``(n,)`` each, written: the range [m] (NaN where there is none) and the status
        (:data:`READ_OK`, :data:`READ_NO_ECHO` or :data:`READ_OUT_OF_RANGE`).
    """
    n = echo.shape[0]
    for i in range(n):
        best_echo, best_any = echo[i], nearest[i]
        r = math.nan
        if u[i] < dropout:
            status = READ_NO_ECHO
        elif best_echo != math.inf:
            status, r = READ_OK, best_echo + noise[i] * sigma
        elif best_any != math.inf:
            if u[n + i] < multipath:
                status = READ_OK
                r = (best_any * (1.0 + extra_lo + (extra_hi - extra_lo) * u[2 * n + i])
                     + noise[i] * sigma)
            else:
                status = READ_NO_ECHO
        else:
            status = READ_OUT_OF_RANGE
        if status == READ_OK:
            if r > max_range:
                status, r = READ_OUT_OF_RANGE, math.nan
            elif r < 1e-3:
                r = 1e-3  # noise cannot make a range non-positive
        rng[i] = r
        code[i] = status


def warm_up() -> None:
    """Compile :func:`scan_echoes` and :func:`classify_readings` for the argument types the
    simulation passes (or load them from the on-disk cache)."""
    one = np.ones(1)
    classify_readings(one, one, np.zeros(3), np.zeros(1), 0.0, 0.0, 0.1, 0.2, 0.0, 1.0,
                      np.zeros(1), np.zeros(1, dtype=np.intp))
    rows = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0], [1.0]])
    rows.setflags(write=False)  # the world's wall rows are read-only
    scan_echoes(np.array([[0.5, 1.0]]), np.zeros(1), 0.0, 0.0, 0.0, 1, 0.5, 1.0, np.zeros(1),
                np.zeros(1), 0.0, 0.0, 1.0, 1, 1, np.array([0, 1], dtype=np.intp),
                np.zeros(1, dtype=np.intp), rows, 1.0)
