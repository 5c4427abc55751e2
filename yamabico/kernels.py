"""Compiled loops of the onboard application: the sonar correction's range prediction,
its fusion of a scan's readings, and the reference's point at a time.

:func:`beam_predictions` is :meth:`yamabico.estimation.SonarCorrector.predict_ranges`'s
model (the estimation module's docstring derives it) for every transducer in one call:
the beam's rays walked through the world's wall grid
(:func:`planner.world.kernels.first_wall`, the walk of ``World.ray_cast``), then the
expected range of the nearest echo, its Jacobian and whether the reading is usable, in
the same arithmetic, operation for operation, as the scalar model it replaces. A scan is
a few dozen rays, where the fixed cost of a cast and of the model's Python per
transducer is most of the work; the outputs are arrays the caller keeps.

:func:`fuse_readings` is the rest of a correction on those arrays: the gate and the
sequential scalar Kalman updates of the readings (a scan's few readings cost the
interpreter a few dozen float operations each).

:func:`reference_at` is :meth:`yamabico.trajectory.Trajectory.at` (one grid interval's
speed, arc length, Hermite heading and Gauss-Legendre position) in one call: the control
loop asks for it every cycle, and in the interpreter the quadrature's few dozen float
operations cost several times the call.

Cached on disk (``cache=True``); numba keys a cached kernel on its own file only: after
editing this module or the world's kernels it calls, ``make clean-cache``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.world.kernels import first_wall

__all__ = [
    "BEHIND",
    "GAP",
    "INCIDENCE",
    "NO_WALL",
    "OK",
    "OUTSIDE",
    "REASONS",
    "SPANS",
    "beam_predictions",
    "fuse_readings",
    "reference_at",
    "warm_up",
]

#: Codes of :func:`beam_predictions`: usable, or why a transducer's reading is not.
OK, NO_WALL, BEHIND, SPANS, GAP, INCIDENCE, OUTSIDE = range(7)

#: Each code's reason (``None`` for usable), indexed by code.
REASONS: tuple[str | None, ...] = (
    None,
    "no wall in reach",
    "sensor behind the wall",
    "beam spans several walls",
    "beam meets a gap in the wall",
    "incidence above max_incidence",
    "expected range outside [w_min, w_max]",
)


@njit(cache=True, nogil=True)
def _on_walls(qx: float, qy: float, walls: np.ndarray, ax: np.ndarray, ay: np.ndarray,
              bx: np.ndarray, by: np.ndarray) -> bool:
    """Whether point ``q`` lies on one of the (collinear) walls ``walls``."""
    for j in walls:
        ex, ey = bx[j] - ax[j], by[j] - ay[j]
        t = ((qx - ax[j]) * ex + (qy - ay[j]) * ey) / (ex * ex + ey * ey)
        if -1e-9 <= t <= 1.0 + 1e-9:
            return True
    return False


@njit(cache=True, nogil=True)
def beam_predictions(
    x: float, y: float, th: float, mounts: np.ndarray, offsets: np.ndarray,
    cast_range: float, beam_half_width: float, max_incidence: float, w_min: float,
    w_max: float, walls: np.ndarray, rng: np.ndarray, jac: np.ndarray, wall_of: np.ndarray,
    inc_of: np.ndarray, code: np.ndarray, lo_x: float, lo_y: float, h: float, nx: int,
    ny: int, bin_start: np.ndarray, bin_walls: np.ndarray, rows: np.ndarray, scale: float,
) -> None:
    """Expected range, Jacobian and usability of every transducer from pose ``(x, y, th)``.

    Parameters
    ----------
    x, y, th
        The robot pose [m, m, rad].
    mounts
        ``(n, 3)``: each transducer's position on the robot [m] and direction [rad].
    offsets
        ``(k,)``: the beam's rays' directions from its axis [rad], the axis (0) first.
    cast_range
        The rays' reach [m].
    beam_half_width, max_incidence
        The beam's half width and the largest usable incidence [rad].
    w_min, w_max
        The usable expected ranges [m].
    walls
        ``(6, N)``: each wall's unit normal x, y, start x, y and end x, y [m].
    rng, jac, wall_of, inc_of, code
        Written, per transducer: the expected range [m] (NaN where there is none), the
        Jacobian ``dr/d(x, y, theta)`` ``(n, 3)`` [1, 1, m/rad] (zeros unless usable),
        the axis ray's wall (-1), the axis's incidence on it [rad] (NaN where not known)
        and the code (:data:`OK` or why not usable). The caller keeps them, so that a
        scan allocates nothing.
    lo_x, lo_y, h, nx, ny, bin_start, bin_walls, rows, scale
        The world's grid (:meth:`planner.world.RayGrid.args`).
    """
    n, k = mounts.shape[0], offsets.shape[0]
    rng[:] = np.nan
    jac[:, :] = 0.0
    wall_of[:] = -1
    inc_of[:] = np.nan
    code[:] = OK
    wnx, wny, wax, way, wbx, wby = walls[0], walls[1], walls[2], walls[3], walls[4], walls[5]
    beam = np.empty(k, dtype=np.intp)
    c, s = math.cos(th), math.sin(th)
    for i in range(n):
        mx, my, mt = mounts[i, 0], mounts[i, 1], mounts[i, 2]
        p0 = x + c * mx - s * my
        p1 = y + s * mx + c * my
        dp0 = -s * mx - c * my
        dp1 = c * mx - s * my
        phi = th + mt
        hit = True
        for q in range(k):
            a = phi + offsets[q]
            best, w = first_wall(p0, p1, math.cos(a), math.sin(a), cast_range, lo_x, lo_y,
                                 h, nx, ny, bin_start, bin_walls, rows, scale)
            if best <= cast_range:
                beam[q] = w
            else:
                beam[q] = -1
                hit = False
        w = beam[0]
        wall_of[i] = w
        if not hit:
            code[i] = NO_WALL
            continue
        n0, n1 = wnx[w], wny[w]
        a0, a1 = wax[w], way[w]
        hh = n0 * (p0 - a0) + n1 * (p1 - a1)
        u0, u1 = math.cos(phi), math.sin(phi)
        g_axis = -(n0 * u0 + n1 * u1)
        if hh <= 0.0 or g_axis <= 0.0:
            code[i] = BEHIND
            continue
        inc = math.acos(min(1.0, g_axis))
        inc_of[i] = inc
        if k > 1:
            # The whole beam must fall on the axis wall's line: at a corner the echo may
            # come from either wall.
            tol = 1e-9 * max(1.0, hh)
            spans = False
            for q in range(1, k):
                j = beam[q]
                same_dir = wnx[j] * n0 + wny[j] * n1 > 1.0 - 1e-9
                same_off = abs((wax[j] - a0) * n0 + (way[j] - a1) * n1) <= tol
                if not (same_dir and same_off):
                    spans = True
                    break
            if spans:
                code[i] = SPANS
                continue
        # The nearest echo travels along the beam ray closest to the normal.
        turn = min(inc, beam_half_width)
        toward_normal = u1 * n0 - u0 * n1  # cross(u, -n): > 0 when -n is to the left
        phi_e = phi + math.copysign(turn, toward_normal)
        e0, e1 = math.cos(phi_e), math.sin(phi_e)
        g = -(n0 * e0 + n1 * e1)
        r = hh / g
        rng[i] = r
        if k > 1 and not _on_walls(p0 + r * e0, p1 + r * e1, beam, wax, way, wbx, wby):
            code[i] = GAP
            continue
        if inc > max_incidence:
            code[i] = INCIDENCE
            continue
        if not w_min <= r <= w_max:
            code[i] = OUTSIDE
            continue
        dr0, dr1 = n0 / g, n1 / g
        dr_dphi = hh * (n0 * -e1 + n1 * e0) / (g * g)
        jac[i, 0] = dr0
        jac[i, 1] = dr1
        jac[i, 2] = dr0 * dp0 + dr1 * dp1 + dr_dphi


@njit(cache=True, nogil=True)
def fuse_readings(
    cov: np.ndarray, rng: np.ndarray, jac: np.ndarray, code: np.ndarray, index: np.ndarray,
    z: np.ndarray, var_r: float, gate: float, out: np.ndarray,
) -> tuple[float, float, float, int, int, int]:
    """Gate and fuse a scan's fresh readings against the model of :func:`beam_predictions`.

    A reading whose model is not usable (``code`` not :data:`OK`) or whose range is not
    finite is skipped; one whose innovation's squared Mahalanobis distance (against the
    prior ``cov``) exceeds ``gate`` is rejected; the others are fused one after another,
    each a scalar Kalman update in the Joseph form (``A P A^T + var_r K K^T`` with ``A = I
    - K h``, which stays symmetric positive definite under rounding). With independent
    readings (diagonal R) and every row linearised at the prior this is the batch update
    ``K = P H^T (H P H^T + R)^-1`` exactly (in exact arithmetic), without the ``m x m``
    solve: each reading's innovation is taken against the prior plus what the readings
    before it moved the state (``nu_j - H_j dx``), as the batch update's linear model has
    it.

    Parameters
    ----------
    cov
        The prior covariance, row-major ``(9,)`` [m^2, m rad, rad^2].
    rng, jac, code
        The model of every transducer (:func:`beam_predictions`'s outputs).
    index, z
        The fresh readings in scan order: transducer and range [m] (NaN for none).
    var_r
        Variance of a reading [m^2].
    gate
        Largest squared Mahalanobis distance of an innovation that is fused.
    out
        Written: the posterior covariance, row-major and symmetric ``(9,)`` (the prior
        when nothing is fused).

    Returns
    -------
    tuple
        The state change ``dx, dy, dtheta`` [m, m, rad] and the numbers of readings
        fused, rejected and skipped.
    """
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = (cov[0], cov[1], cov[2], cov[3], cov[4],
                                                    cov[5], cov[6], cov[7], cov[8])
    m = index.shape[0]
    take = np.empty(m, dtype=np.intp)
    nus = np.empty(m)
    n_take = 0
    rejected = 0
    skipped = 0
    for k in range(m):
        i = index[k]
        zk = z[k]
        if code[i] != OK or not math.isfinite(zk):
            skipped += 1
            continue
        nu = zk - rng[i]
        h0, h1, h2 = jac[i, 0], jac[i, 1], jac[i, 2]
        s = ((h0 * p00 + h1 * p10 + h2 * p20) * h0 + (h0 * p01 + h1 * p11 + h2 * p21) * h1
             + (h0 * p02 + h1 * p12 + h2 * p22) * h2) + var_r
        if nu * nu / s > gate:
            rejected += 1
            continue
        take[n_take] = i
        nus[n_take] = nu
        n_take += 1
    for q in range(9):
        out[q] = cov[q]
    d0 = d1 = d2 = 0.0
    if n_take == 0:
        return d0, d1, d2, 0, rejected, skipped
    for k in range(n_take):
        i = take[k]
        h0, h1, h2 = jac[i, 0], jac[i, 1], jac[i, 2]
        nu = nus[k]
        b0 = p00 * h0 + p01 * h1 + p02 * h2
        b1 = p01 * h0 + p11 * h1 + p12 * h2
        b2 = p02 * h0 + p12 * h1 + p22 * h2
        s = h0 * b0 + h1 * b1 + h2 * b2 + var_r
        k0, k1, k2 = b0 / s, b1 / s, b2 / s
        e = nu - (h0 * d0 + h1 * d1 + h2 * d2)
        d0 += k0 * e
        d1 += k1 * e
        d2 += k2 * e
        a00, a01, a02 = 1.0 - k0 * h0, -k0 * h1, -k0 * h2
        a10, a11, a12 = -k1 * h0, 1.0 - k1 * h1, -k1 * h2
        a20, a21, a22 = -k2 * h0, -k2 * h1, 1.0 - k2 * h2
        m00 = a00 * p00 + a01 * p01 + a02 * p02
        m01 = a00 * p01 + a01 * p11 + a02 * p12
        m02 = a00 * p02 + a01 * p12 + a02 * p22
        m10 = a10 * p00 + a11 * p01 + a12 * p02
        m11 = a10 * p01 + a11 * p11 + a12 * p12
        m12 = a10 * p02 + a11 * p12 + a12 * p22
        m20 = a20 * p00 + a21 * p01 + a22 * p02
        m21 = a20 * p01 + a21 * p11 + a22 * p12
        m22 = a20 * p02 + a21 * p12 + a22 * p22
        p00 = m00 * a00 + m01 * a01 + m02 * a02 + var_r * k0 * k0
        p01 = m00 * a10 + m01 * a11 + m02 * a12 + var_r * k0 * k1
        p02 = m00 * a20 + m01 * a21 + m02 * a22 + var_r * k0 * k2
        p11 = m10 * a10 + m11 * a11 + m12 * a12 + var_r * k1 * k1
        p12 = m10 * a20 + m11 * a21 + m12 * a22 + var_r * k1 * k2
        p22 = m20 * a20 + m21 * a21 + m22 * a22 + var_r * k2 * k2
    out[0], out[1], out[2] = p00, p01, p02
    out[3], out[4], out[5] = p01, p11, p12
    out[6], out[7], out[8] = p02, p12, p22
    return d0, d1, d2, n_take, rejected, skipped


@njit(cache=True, nogil=True)
def reference_at(
    t: float, t_nodes: np.ndarray, rows: np.ndarray, speed_end: float, gl_nodes: np.ndarray,
    gl_weights: np.ndarray,
) -> tuple[float, float, float, float, float, float, float, float, int, int]:
    """The reference at time ``t`` [s] on a trajectory's grid, clamped to its span.

    Parameters
    ----------
    t
        Time [s] (NaN reads as 0).
    t_nodes
        ``(n,)`` the grid's node times [s], ascending (equal at a piece boundary).
    rows
        ``(n - 1, 13)`` per grid interval: start arc length, length [m], start and end
        speed [m/s], acceleration [m/s^2], direction (+1 or -1), start heading and its
        change [rad], start and end curvature [1/m], start position x, y [m] and piece.
    speed_end
        The speed at the last node [m/s].
    gl_nodes, gl_weights
        The Gauss-Legendre rule on ``[0, 1]`` for the position inside an interval.

    Returns
    -------
    tuple
        ``(t, s, x, y, theta, v, omega, kappa, direction, piece)`` in the units of
        :class:`yamabico.trajectory.RefPoint`, theta wrapped to ``(-pi, pi]``.
    """
    t_end = t_nodes[-1]
    if math.isnan(t):
        tt = 0.0
    else:
        tt = t
        if tt < 0.0:
            tt = 0.0
        if t_end < tt:
            tt = t_end
    i = int(np.searchsorted(t_nodes, tt, side="right")) - 1
    if i < 0:
        i = 0
    last = rows.shape[0] - 1
    if last < i:
        i = last
    s0, h, u0, u1, a = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3], rows[i, 4]
    df, th0, dth, k0, k1 = rows[i, 5], rows[i, 6], rows[i, 7], rows[i, 8], rows[i, 9]
    x0, y0, piece = rows[i, 10], rows[i, 11], rows[i, 12]
    tau = tt - t_nodes[i]
    if tt >= t_end:
        sig, u = h, speed_end
    else:
        sig = u0 * tau + 0.5 * a * tau * tau
        if sig < 0.0:
            sig = 0.0
        if h < sig:
            sig = h
        u = u0 + a * tau
        lo_u = u1 if u1 < u0 else u0
        hi_u = u1 if u1 > u0 else u0
        if lo_u > u:
            u = lo_u
        if hi_u < u:
            u = hi_u
    hs = h if h > 0.0 else 1.0
    m0 = df * k0
    m1 = df * k1
    # The Hermite heading and its slope at sig, then the heading at every quadrature node
    # on [0, sig] (the module's _hermite_terms written out, in its order of operations).
    t1 = th0 + dth
    s0h = hs * m0
    s1h = hs * m1
    uu = sig / hs
    u2 = uu * uu
    u3 = u2 * uu
    theta = ((2.0 * u3 - 3.0 * u2 + 1.0) * th0 + (u3 - 2.0 * u2 + uu) * s0h
             + (-2.0 * u3 + 3.0 * u2) * t1 + (u3 - u2) * s1h)
    slope = ((6.0 * u2 - 6.0 * uu) * th0 + (3.0 * u2 - 4.0 * uu + 1.0) * s0h
             + (-6.0 * u2 + 6.0 * uu) * t1 + (3.0 * u2 - 2.0 * uu) * s1h) / hs
    cx = 0.0
    cy = 0.0
    for q in range(gl_nodes.shape[0]):
        uu = sig * gl_nodes[q] / hs
        u2 = uu * uu
        u3 = u2 * uu
        th_q = ((2.0 * u3 - 3.0 * u2 + 1.0) * th0 + (u3 - 2.0 * u2 + uu) * s0h
                + (-2.0 * u3 + 3.0 * u2) * t1 + (u3 - u2) * s1h)
        cx += gl_weights[q] * math.cos(th_q)
        cy += gl_weights[q] * math.sin(th_q)
    kappa = df * slope
    v = df * u + 0.0
    # planner.geometry.wrap_angle: (-pi, pi]
    w = np.fmod(theta + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return (tt, s0 + sig, x0 + df * sig * cx, y0 + df * sig * cy, w - math.pi, v,
            v * kappa + 0.0, kappa, int(df), int(piece))


def warm_up() -> None:
    """Compile :func:`beam_predictions`, :func:`fuse_readings` and :func:`reference_at`
    for the argument types the sonar correction and the trajectory pass (or load them from
    the on-disk cache)."""
    rows = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0], [1.0]])
    rows.setflags(write=False)  # the world's wall rows are read-only
    walls = np.array([[0.0], [1.0], [0.0], [0.0], [1.0], [0.0]])
    walls.setflags(write=False)  # and so are the corrector's
    out = (np.zeros(1), np.zeros((1, 3)), np.zeros(1, dtype=np.intp), np.zeros(1),
           np.zeros(1, dtype=np.intp))
    reference_at(0.5, np.array([0.0, 1.0]), np.zeros((1, 13)), 0.0, np.array([0.5]),
                 np.array([1.0]))
    beam_predictions(0.5, 0.5, 0.0, np.zeros((1, 3)), np.zeros(1), 1.0, 0.1, 0.3, 0.1, 1.0,
                     walls, *out, 0.0, 0.0, 1.0, 1, 1, np.array([0, 1], dtype=np.intp),
                     np.zeros(1, dtype=np.intp), rows, 1.0)
    fuse_readings(np.eye(3).reshape(-1), out[0], out[1], out[4], np.zeros(1, dtype=np.intp),
                  np.ones(1), 1e-4, 9.0, np.zeros(9))
