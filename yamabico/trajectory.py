"""Trajectory generator: a planned :class:`~planner.curves.Path` in time (thesis VIII.B).

The generator gives every point of a path a speed and a time. The speed profile is built
on a grid in ``s`` (distance travelled) and then integrated into ``t(s)``.

Speed limit at a point
----------------------
With ``u = |v|`` the speed, ``kappa`` the curvature, ``kappa' = d(kappa)/ds`` and W the half
tread, the profile keeps, at every point,

- ``u <= v_cruise`` on forward pieces and ``u <= v_reverse`` on backward pieces;
- ``u <= sqrt(f_max / (mass |kappa|))``, no wheel slip (8.4); only when both ``f_max`` and
  ``mass`` are known, otherwise this bound is left out (the planner's kappa_max and the
  other bounds still hold);
- ``u <= sqrt(a_h / (W |kappa'|))`` (8.5), where ``a_h = headroom * a_wheel_max``;
- ``(1 + W |kappa|) u <= headroom * v_wheel_max``: the outer wheel's speed by 8.1/8.2;
- ``u = 0`` at every piece boundary (stops, cusps) and at every curvature jump inside a
  piece (8.1/8.2: the wheel speeds would jump otherwise).

Longitudinal acceleration
-------------------------
A wheel moves at ``(1 +- W kappa) v``, so its acceleration is
``(1 +- W kappa) a +- W kappa' u v`` with ``a = du/dt`` (signed ``v = direction * u``, and
``d(kappa)/dt = kappa' u``). Both wheels stay within ``a_h`` when

    (1 + W |kappa|) |a| + W |kappa'| u^2 <= a_h,

which is the bound the profile uses: on each grid interval the acceleration is constant
(``u^2`` is linear in ``s``) and ``|kappa|``, ``|kappa'|`` and ``u^2`` are replaced by their
largest values on the interval, so the bound holds at every point, not only at the grid.
The cubic spiral's middle is a grid node, so ``|kappa|`` is monotone on every interval and
its largest value is at an end; ``kappa'`` is linear, so the same holds for it. The
allowance shrinks as the speed nears the 8.5 bound (where it is zero: the speed there can
only be held), which is why the bound is state dependent; the forward pass evaluates it at
the start speed of an interval and the backward pass at the end speed, and the profile is
the smaller of the two passes, which keeps every interval within the bound.

Friction is checked for the centripetal force only (8.4, the thesis's constant-speed
assumption); the tangential force ``m a`` is small next to it at these accelerations.

``headroom`` (default 0.9) is the share of ``a_wheel_max`` and ``v_wheel_max`` the
reference may use; the rest is left to the tracking controller's corrections so that the
wheel-velocity limiter seldom has to bind.

Time
----
On a grid interval of length ``ds`` with end speeds ``u0``, ``u1`` the acceleration is
``a = (u1^2 - u0^2) / (2 ds)`` and the time ``dt = 2 ds / (u0 + u1)`` (exact for constant
acceleration). :meth:`Trajectory.at` evaluates ``s(t) = s0 + u0 tau + a tau^2 / 2`` on the
interval, so it is exact at the grid, ``s(t)`` is C1 and ``v(t)`` continuous.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from planner.config import RobotConfig
from planner.curves import Path, Segment, SpiralSegment, sample_positions
from planner.geometry import FloatArray, wrap_angles
from yamabico.errors import InvariantError
from yamabico.kernels import reference_at

#: A float or an array of floats: the Hermite formulas serve both.
_F = TypeVar("_F", float, FloatArray)

#: Cruise speed used when the config gives no ``[limits] v_cruise`` [m/s] (the example
#: value of the config's documentation).
DEFAULT_V_CRUISE = 0.3

#: Default share of the wheel speed and acceleration limits the reference may use [-].
DEFAULT_HEADROOM = 0.9

#: Default largest grid step of the speed profile [m].
DEFAULT_DS = 0.01

#: Curvature difference [1/m] across a joint inside a piece above which it is a jump
#: (and the robot stops there).
KAPPA_JUMP_TOL = 1e-9


def cruise_speed(cfg: RobotConfig) -> float:
    """The forward cruise speed of a config: ``[limits] v_cruise`` or the default [m/s]."""
    v = cfg.limits_section.v_cruise
    return DEFAULT_V_CRUISE if v is None else float(v)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class SpeedProfileLimits:
    """Everything the speed profile needs.

    Parameters
    ----------
    v_cruise
        Speed of forward pieces [m/s].
    v_reverse
        Speed (magnitude) of backward pieces [m/s].
    half_tread
        W, half the distance between the wheels [m].
    a_wheel_max
        Largest wheel acceleration [m/s^2].
    v_wheel_max
        Largest wheel speed [m/s].
    f_max
        Largest friction force wheels/floor [N], ``None`` when unknown.
    mass
        Robot mass [kg], ``None`` when unknown. 8.4 applies only when both are given.
    headroom
        Share of ``a_wheel_max`` and ``v_wheel_max`` the reference may use, in (0, 1].
    ds
        Largest grid step [m].
    """

    v_cruise: float
    v_reverse: float
    half_tread: float
    a_wheel_max: float
    v_wheel_max: float
    f_max: float | None = None
    mass: float | None = None
    headroom: float = DEFAULT_HEADROOM
    ds: float = DEFAULT_DS

    def __post_init__(self) -> None:
        for name in ("v_cruise", "v_reverse", "half_tread", "a_wheel_max", "v_wheel_max", "ds"):
            _positive(name, getattr(self, name))
        for name in ("f_max", "mass"):
            value = getattr(self, name)
            if value is not None:
                _positive(name, value)
        if not (math.isfinite(self.headroom) and 0.0 < self.headroom <= 1.0):
            raise ValueError(f"headroom must be in (0, 1], got {self.headroom!r}")

    @classmethod
    def from_config(
        cls,
        cfg: RobotConfig,
        *,
        headroom: float = DEFAULT_HEADROOM,
        ds: float = DEFAULT_DS,
    ) -> SpeedProfileLimits:
        """The limits of a robot config (cruise speed: :func:`cruise_speed`)."""
        lim = cfg.limits_section
        return cls(
            v_cruise=cruise_speed(cfg),
            v_reverse=float(lim.v_reverse),
            half_tread=float(cfg.robot.half_tread),
            a_wheel_max=float(lim.a_wheel_max),
            v_wheel_max=float(lim.v_wheel_max),
            f_max=None if lim.f_max is None else float(lim.f_max),
            mass=None if cfg.robot.mass is None else float(cfg.robot.mass),
            headroom=headroom,
            ds=ds,
        )

    @property
    def a_profile(self) -> float:
        """Wheel acceleration the reference may use, ``headroom * a_wheel_max`` [m/s^2]."""
        return self.headroom * self.a_wheel_max

    @property
    def v_wheel_profile(self) -> float:
        """Wheel speed the reference may use, ``headroom * v_wheel_max`` [m/s]."""
        return self.headroom * self.v_wheel_max

    def nominal_speed(self, direction: int) -> float:
        """``v_cruise`` forward, ``v_reverse`` backward [m/s]."""
        return self.v_cruise if direction > 0 else self.v_reverse

    def speed_limit(
        self, kappa_abs: FloatArray, kappa_dot_abs: FloatArray, direction: int
    ) -> FloatArray:
        """Largest speed [m/s] where ``|kappa|`` [1/m] and ``|dkappa/ds|`` [1/m^2] are given.

        The minimum of the nominal speed, 8.4 (when ``f_max`` and ``mass`` are known),
        8.5 with ``a_profile`` and the wheel-speed bound (see the module docstring).
        """
        k = np.abs(np.asarray(kappa_abs, dtype=float))
        kd = np.abs(np.asarray(kappa_dot_abs, dtype=float))
        w = self.half_tread
        out = np.full(np.broadcast(k, kd).shape, self.nominal_speed(direction))
        # A zero (or subnormal) curvature means no bound: inf, not a warning.
        with np.errstate(divide="ignore", over="ignore"):
            if self.f_max is not None and self.mass is not None:
                out = np.minimum(out, np.sqrt(self.f_max / (self.mass * k)))
            out = np.minimum(out, np.sqrt(self.a_profile / (w * kd)))
        return np.asarray(np.minimum(out, self.v_wheel_profile / (1.0 + w * k)))


@dataclass(frozen=True, init=False)
class RefPoint:
    """A point of the reference trajectory.

    Attributes
    ----------
    t
        Time from the trajectory's start [s].
    s
        Distance travelled along the path [m].
    x, y, theta
        Reference pose [m], [m], [rad] (theta is the heading, wrapped to (-pi, pi]).
    v
        Signed speed [m/s], negative on backward pieces.
    omega
        Angular velocity ``v * kappa`` [rad/s].
    kappa
        Curvature [1/m] (the path's convention: ``kappa = omega / v``).
    direction
        +1 forward, -1 backward.
    piece
        Index of the path piece.
    """

    t: float
    s: float
    x: float
    y: float
    theta: float
    v: float
    omega: float
    kappa: float
    direction: int
    piece: int

    def __init__(self, t: float, s: float, x: float, y: float, theta: float, v: float,
                 omega: float, kappa: float, direction: int, piece: int) -> None:
        # The dataclass's own __init__, made every control cycle: a frozen dataclass sets
        # each field through object.__setattr__, and storing into the instance's dict is
        # several times cheaper (tests check it sets exactly the fields).
        d = self.__dict__
        d["t"] = t
        d["s"] = s
        d["x"] = x
        d["y"] = y
        d["theta"] = theta
        d["v"] = v
        d["omega"] = omega
        d["kappa"] = kappa
        d["direction"] = direction
        d["piece"] = piece


@dataclass(frozen=True, slots=True)
class TimedStop:
    """A stop of the reference between two pieces.

    Attributes
    ----------
    t
        When the reference stands still there [s].
    s
        Where [m along the path].
    cusp
        Whether the direction changes there; otherwise the robot halts and goes on the
        same way (a curvature jump between two pieces, which it cannot take moving).
    """

    t: float
    s: float
    cusp: bool


@dataclass(frozen=True)
class TrajectoryGrid:
    """The speed profile on its grid; all arrays have the same length N.

    ``s`` [m] is non-decreasing and repeats at a piece boundary (end of one piece and start
    of the next, both at speed 0). ``kappa`` [1/m] and ``kappa_dot`` [1/m^2] are the path's
    at the node (from the later segment at a joint), ``v_limit`` [m/s] the pointwise speed
    bound the profile kept, ``speed`` [m/s] the profile, ``v`` [m/s] the signed speed and
    ``t`` [s] the time.
    """

    s: FloatArray
    t: FloatArray
    speed: FloatArray
    v: FloatArray
    v_limit: FloatArray
    kappa: FloatArray
    kappa_dot: FloatArray
    direction: NDArray[np.int64]
    piece: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.s.shape[0])


@dataclass(frozen=True)
class _Intervals:
    """Per-interval arrays (length N - 1) used by :meth:`Trajectory.at`.

    The pose, heading change and one-sided curvatures come from the segment that owns
    the interval, so that an interval never straddles a joint.
    """

    accel: FloatArray  # du/dt [m/s^2]
    x0: FloatArray  # pose at the interval's start [m], [m], [rad]
    y0: FloatArray
    th0: FloatArray
    dth: FloatArray  # unwrapped heading change over the interval [rad]
    k0: FloatArray  # curvature at the start and at the end [1/m]
    k1: FloatArray
    direction: NDArray[np.int64]
    piece: NDArray[np.int64]


@dataclass(frozen=True)
class _PieceNodes:
    s_local: FloatArray  # node positions from the piece start [m]
    kappa: FloatArray
    kappa_dot: FloatArray
    v_limit: FloatArray
    # per interval (length n - 1)
    k_abs: FloatArray
    kd_abs: FloatArray
    x0: FloatArray
    y0: FloatArray
    th0: FloatArray
    dth: FloatArray
    k0: FloatArray
    k1: FloatArray


def _segment_nodes(seg: Segment, ds: float) -> FloatArray:
    # At least two intervals: a segment of one interval between two forced stops (a
    # millimetre-long reversing arc of an end portion) would have speed 0 at both ends
    # and could never be driven.
    step = min(ds, 0.5 * seg.length) if seg.length > 0.0 else ds
    s = sample_positions(seg.length, step)
    if isinstance(seg, SpiralSegment):
        # The curvature peak as a node keeps |kappa| monotone on every interval. A node
        # within rounding of it (an even number of steps) is moved onto it rather than
        # leaving a sliver of an interval, whose acceleration (u1^2 - u0^2) / (2 ds)
        # would be mostly rounding.
        mid = 0.5 * seg.length
        k = int(np.argmin(np.abs(s - mid)))
        if 0 < k < s.size - 1 and abs(s[k] - mid) <= 1e-9 * (s[1] - s[0]):
            s = s.copy()
            s[k] = mid
        else:
            s = np.sort(np.concatenate([s, [mid]]))
    return s


def _piece_nodes(
    segments: tuple[Segment, ...], direction: int, limits: SpeedProfileLimits
) -> _PieceNodes:
    nodes: dict[str, list[FloatArray]] = {k: [] for k in ("s", "kappa", "kappa_dot")}
    per: dict[str, list[FloatArray]] = {
        k: [] for k in ("k_abs", "kd_abs", "x0", "y0", "th0", "dth", "k0", "k1")
    }
    jumps: list[int] = []
    offset = 0.0
    n_nodes = 0
    prev_end_kappa = 0.0
    for j, seg in enumerate(segments):
        s_loc = _segment_nodes(seg, limits.ds)
        k = seg.kappa(s_loc)
        kd = seg.kappa_dot(s_loc)
        poses = seg.poses(s_loc, direction)
        local_theta = seg.local_poses(s_loc)[:, 2]
        per["k_abs"].append(np.maximum(np.abs(k[:-1]), np.abs(k[1:])))
        per["kd_abs"].append(np.maximum(np.abs(kd[:-1]), np.abs(kd[1:])))
        per["x0"].append(poses[:-1, 0])
        per["y0"].append(poses[:-1, 1])
        per["th0"].append(poses[:-1, 2])
        per["dth"].append(direction * np.diff(local_theta))
        per["k0"].append(k[:-1])
        per["k1"].append(k[1:])
        if j > 0:
            # A joint is one node, valued from the later segment as Path.segment_at does.
            for key in nodes:
                nodes[key][-1] = nodes[key][-1][:-1]
            n_nodes -= 1
            if abs(prev_end_kappa - float(k[0])) > KAPPA_JUMP_TOL * max(1.0, abs(float(k[0]))):
                jumps.append(n_nodes)
        nodes["s"].append(offset + s_loc)
        nodes["kappa"].append(k)
        nodes["kappa_dot"].append(kd)
        n_nodes += s_loc.size
        prev_end_kappa = float(k[-1])
        offset += seg.length
    cat = {key: np.concatenate(val) for key, val in per.items()}
    lim = limits.speed_limit(cat["k_abs"], cat["kd_abs"], direction)
    # A node keeps the limits of both intervals next to it, so that with u^2 linear in s
    # the bound holds on the whole interval.
    v_limit = np.empty(n_nodes)
    v_limit[0] = 0.0
    v_limit[-1] = 0.0
    v_limit[1:-1] = np.minimum(lim[:-1], lim[1:])
    v_limit[jumps] = 0.0
    return _PieceNodes(
        s_local=np.concatenate(nodes["s"]),
        kappa=np.concatenate(nodes["kappa"]),
        kappa_dot=np.concatenate(nodes["kappa_dot"]),
        v_limit=v_limit,
        **cat,
    )


def _accel_allowance(
    u: float, k_abs: float, kd_abs: float, ds: float, w: float, a_h: float
) -> float:
    """Largest |du/dt| [m/s^2] on an interval whose speed^2 rises by at most 2 a ds from u^2.

    From ``(1 + W K) a + W K' (u^2 + 2 a ds) <= a_h`` (module docstring).
    """
    num = a_h - w * kd_abs * u * u
    if num <= 0.0:
        return 0.0
    return num / (1.0 + w * k_abs + 2.0 * w * kd_abs * ds)


def _profile(
    ds: FloatArray, v_limit: FloatArray, k_abs: FloatArray, kd_abs: FloatArray,
    w: float, a_h: float,
) -> FloatArray:
    """Forward and backward passes; the smaller of the two at each node [m/s]."""
    n = v_limit.shape[0]
    lim = v_limit.tolist()
    dsl = ds.tolist()
    kal = k_abs.tolist()
    kdl = kd_abs.tolist()
    fwd = [0.0] * n
    for i in range(n - 1):
        a = _accel_allowance(fwd[i], kal[i], kdl[i], dsl[i], w, a_h)
        fwd[i + 1] = min(lim[i + 1], math.sqrt(fwd[i] * fwd[i] + 2.0 * a * dsl[i]))
    bwd = [0.0] * n
    for i in range(n - 2, -1, -1):
        a = _accel_allowance(bwd[i + 1], kal[i], kdl[i], dsl[i], w, a_h)
        bwd[i] = min(lim[i], math.sqrt(bwd[i + 1] * bwd[i + 1] + 2.0 * a * dsl[i]))
    return np.minimum(np.asarray(fwd), np.asarray(bwd))


# Gauss-Legendre rule on [0, 1] for positions inside one grid interval: the heading is a
# cubic that turns by at most kappa * ds there, so five nodes are exact to rounding.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_NODES = 0.5 * (_GL_X + 1.0)
_GL_WEIGHTS = 0.5 * _GL_W


@dataclass(frozen=True)
class Trajectory:
    """A path in time: speed profile, times and reference points.

    Build it with :meth:`from_path`. Times run from 0 to :attr:`duration`; :meth:`at`
    clamps to that range.

    Between grid nodes the heading is the cubic Hermite interpolant of the node headings
    and curvatures, which is exact for lines, arcs and cubic spirals (their heading is a
    polynomial of degree at most 3 in ``s``), and the position its integral by
    Gauss-Legendre quadrature; so :meth:`at` agrees with ``path.pose_at(s)`` to rounding
    at a fraction of the cost of evaluating a spiral.
    """

    path: Path
    limits: SpeedProfileLimits
    grid: TrajectoryGrid
    _iv: _Intervals = field(repr=False)

    @classmethod
    def from_path(cls, path: Path, profile: SpeedProfileLimits) -> Trajectory:
        """The time-parameterised reference of ``path`` under ``profile``'s limits.

        Parameters
        ----------
        path
            The planned path (pieces of lines, arcs and cubic spirals).
        profile
            Speed, wheel and friction limits.

        Raises
        ------
        ValueError
            If the path has no piece.
        """
        if not path.pieces:
            raise ValueError("empty path")
        node_cols: dict[str, list[FloatArray]] = {
            k: [] for k in ("s", "kappa", "kappa_dot", "v_limit")
        }
        iv_cols: dict[str, list[FloatArray]] = {
            k: [] for k in ("k_abs", "kd_abs", "x0", "y0", "th0", "dth", "k0", "k1")
        }
        node_dir: list[NDArray[np.int64]] = []
        node_piece: list[NDArray[np.int64]] = []
        iv_dir: list[NDArray[np.int64]] = []
        iv_piece: list[NDArray[np.int64]] = []
        piece_start = 0.0
        for p_idx, piece in enumerate(path.pieces):
            nodes = _piece_nodes(piece.segments, piece.direction, profile)
            if p_idx > 0:
                # The zero-length interval between the two nodes of a piece boundary,
                # valued as the start of the new piece (it is never evaluated).
                for key in iv_cols:
                    value = getattr(nodes, key)[0] if key in ("x0", "y0", "th0") else 0.0
                    iv_cols[key].append(np.full(1, value))
                iv_dir.append(np.full(1, piece.direction, dtype=np.int64))
                iv_piece.append(np.full(1, p_idx, dtype=np.int64))
            node_cols["s"].append(piece_start + nodes.s_local)
            for key in ("kappa", "kappa_dot", "v_limit"):
                node_cols[key].append(getattr(nodes, key))
            for key in iv_cols:
                iv_cols[key].append(getattr(nodes, key))
            n = nodes.s_local.shape[0]
            node_dir.append(np.full(n, piece.direction, dtype=np.int64))
            node_piece.append(np.full(n, p_idx, dtype=np.int64))
            iv_dir.append(np.full(n - 1, piece.direction, dtype=np.int64))
            iv_piece.append(np.full(n - 1, p_idx, dtype=np.int64))
            piece_start += piece.length
        col = {key: np.concatenate(val) for key, val in node_cols.items()}
        ivc = {key: np.concatenate(val) for key, val in iv_cols.items()}
        s = col["s"]
        ds = np.diff(s)
        if np.any(ds < 0.0):
            raise InvariantError("trajectory grid is not sorted in s")
        speed = _profile(
            ds, col["v_limit"], ivc["k_abs"], ivc["kd_abs"], profile.half_tread,
            profile.a_profile,
        )
        usum = speed[:-1] + speed[1:]
        moving = ds > 0.0
        if np.any(moving & (usum <= 0.0)):
            raise InvariantError("speed profile is zero over an interval of positive length")
        dt = np.zeros_like(ds)
        dt[moving] = 2.0 * ds[moving] / usum[moving]
        t = np.concatenate([[0.0], np.cumsum(dt)])
        accel = np.zeros_like(ds)
        accel[moving] = (speed[1:][moving] ** 2 - speed[:-1][moving] ** 2) / (2.0 * ds[moving])
        direction = np.concatenate(node_dir)
        grid = TrajectoryGrid(
            s=s,
            t=t,
            speed=speed,
            v=direction * speed + 0.0,
            v_limit=col["v_limit"],
            kappa=col["kappa"],
            kappa_dot=col["kappa_dot"],
            direction=direction,
            piece=np.concatenate(node_piece),
        )
        iv = _Intervals(
            accel=accel,
            x0=ivc["x0"],
            y0=ivc["y0"],
            th0=ivc["th0"],
            dth=ivc["dth"],
            k0=ivc["k0"],
            k1=ivc["k1"],
            direction=np.concatenate(iv_dir),
            piece=np.concatenate(iv_piece),
        )
        traj = cls(path, profile, grid, iv)
        # The first call compiles (or loads) the kernel and builds at()'s arrays: here,
        # where the reference is made (the planner's thread), not in a control cycle.
        traj.at(0.0)
        return traj

    @property
    def duration(self) -> float:
        """Time from start to end [s]."""
        return float(self._t_nodes[-1])

    @property
    def length(self) -> float:
        """Distance travelled [m]."""
        return float(self.grid.s[-1])

    @property
    def end(self) -> RefPoint:
        """The last reference point (at rest at the path's end)."""
        return self.at(self.duration)

    @functools.cached_property
    def stop_times(self) -> tuple[float, ...]:
        """Times [s] of the stops between pieces (cusps and other piece ends), ascending.

        The reference stands still at each; the start and the end are not included.
        """
        piece = self.grid.piece
        starts = np.flatnonzero(piece[1:] != piece[:-1]) + 1
        return tuple(float(self.grid.t[i]) for i in starts)

    @functools.cached_property
    def stops(self) -> tuple[TimedStop, ...]:
        """The stops between pieces with their times, in order (:attr:`stop_times`), each
        marked as a cusp or as a stop that is not one."""
        return tuple(TimedStop(t, stop.s, stop.cusp)
                     for t, stop in zip(self.stop_times, self.path.stops(), strict=True))

    @property
    def non_cusp_stops(self) -> int:
        """How many stops between pieces are not cusps."""
        return self.path.non_cusp_stops

    def at(self, t: float) -> RefPoint:
        """The reference at time ``t`` [s], clamped to ``[0, duration]``.

        Scalar code path (the control loop calls this every cycle): one compiled call,
        :func:`yamabico.kernels.reference_at`, that computes the same numbers as
        :meth:`samples` in the same arithmetic.
        """
        return RefPoint(*reference_at(t, self._t_nodes, self._rows, self._speed_end,
                                      _GL_NODES, _GL_WEIGHTS))

    @functools.cached_property
    def _t_nodes(self) -> FloatArray:
        t: FloatArray = np.ascontiguousarray(self.grid.t, dtype=float)
        return t

    @functools.cached_property
    def _rows(self) -> FloatArray:
        """Per grid interval, what :meth:`at` reads (:func:`yamabico.kernels.reference_at`'s
        ``rows``): start s, length [m], end speeds [m/s], acceleration [m/s^2], direction,
        start heading and its change [rad], end curvatures [1/m], start position [m] and
        piece."""
        g = self.grid
        iv = self._iv
        rows: FloatArray = np.column_stack([
            g.s[:-1], np.diff(g.s), g.speed[:-1], g.speed[1:], iv.accel, iv.direction,
            iv.th0, iv.dth, iv.k0, iv.k1, iv.x0, iv.y0, iv.piece,
        ]).astype(float)
        return np.ascontiguousarray(rows)

    @functools.cached_property
    def _speed_end(self) -> float:
        return float(self.grid.speed[-1])

    def samples(self, dt: float) -> list[RefPoint]:
        """Reference points every ``dt`` [s] from 0, plus the end point."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        n = math.floor(self.duration / dt)
        times: FloatArray = np.arange(n + 1, dtype=float) * dt
        if times[-1] < self.duration:
            times = np.concatenate([times, [self.duration]])
        return self._evaluate(times)

    def _evaluate(self, times: FloatArray) -> list[RefPoint]:
        g = self.grid
        iv = self._iv
        tt = np.clip(np.nan_to_num(times, nan=0.0), 0.0, self.duration)
        last = len(g) - 1
        # "right": of the two nodes at a piece boundary (same time) the later one wins.
        i = np.clip(np.searchsorted(g.t, tt, side="right") - 1, 0, last - 1)
        tau = tt - g.t[i]
        u0 = g.speed[i]
        u1 = g.speed[i + 1]
        a = iv.accel[i]
        h = g.s[i + 1] - g.s[i]
        sig = np.clip(u0 * tau + 0.5 * a * tau * tau, 0.0, h)
        u = np.clip(u0 + a * tau, np.minimum(u0, u1), np.maximum(u0, u1))
        at_end = tt >= g.t[-1]
        # The end of the path is the end of the last interval.
        sig = np.where(at_end, h, sig)
        u = np.where(at_end, g.speed[-1], u)
        d = iv.direction[i].astype(float)
        hs = np.where(h > 0.0, h, 1.0)
        m0 = d * iv.k0[i]
        m1 = d * iv.k1[i]
        # Column 0 is the queried point, the others the quadrature nodes on [0, sig].
        where = sig[:, None] * np.concatenate([[1.0], _GL_NODES])[None, :]
        th, slope = _hermite(where, hs, iv.th0[i], iv.dth[i], m0, m1)
        x = iv.x0[i] + d * sig * (np.cos(th[:, 1:]) @ _GL_WEIGHTS)
        y = iv.y0[i] + d * sig * (np.sin(th[:, 1:]) @ _GL_WEIGHTS)
        kappa = d * slope[:, 0]
        theta = wrap_angles(th[:, 0])
        v = d * u + 0.0
        s = g.s[i] + sig
        return [
            RefPoint(
                t=t_k, s=s_k, x=x_k, y=y_k, theta=th_k, v=v_k, omega=v_k * k_k + 0.0,
                kappa=k_k, direction=d_k, piece=p_k,
            )
            for t_k, s_k, x_k, y_k, th_k, v_k, k_k, d_k, p_k in zip(
                tt.tolist(), s.tolist(), x.tolist(), y.tolist(), theta.tolist(), v.tolist(),
                kappa.tolist(), iv.direction[i].tolist(), iv.piece[i].tolist(), strict=True,
            )
        ]


def _hermite_terms(uu: _F, h: _F, t0: _F, t1: _F, s0: _F, s1: _F) -> tuple[_F, _F]:
    """Cubic Hermite value and slope at ``uu`` in [0, 1] on an interval of length ``h``.

    Plain arithmetic on floats or arrays; :meth:`Trajectory.at` writes the same out for
    one point.
    """
    u2 = uu * uu
    u3 = u2 * uu
    value = (
        (2 * u3 - 3 * u2 + 1) * t0 + (u3 - 2 * u2 + uu) * s0
        + (-2 * u3 + 3 * u2) * t1 + (u3 - u2) * s1
    )
    slope = (
        (6 * u2 - 6 * uu) * t0 + (3 * u2 - 4 * uu + 1) * s0
        + (-6 * u2 + 6 * uu) * t1 + (3 * u2 - 2 * uu) * s1
    ) / h
    return value, slope


def _hermite(
    sigma: FloatArray, h: FloatArray, th0: FloatArray, dth: FloatArray,
    m0: FloatArray, m1: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Cubic Hermite heading [rad] and its derivative [1/m] at ``sigma`` (M, K) [m].

    ``h`` [m], ``th0`` [rad], ``dth`` [rad] (change over the interval) and the end slopes
    ``m0``, ``m1`` [rad/m] are per row (M,).
    """
    hh = h[:, None]
    t0 = th0[:, None]
    value, slope = _hermite_terms(sigma / hh, hh, t0, t0 + dth[:, None], hh * m0[:, None],
                                  hh * m1[:, None])
    return np.asarray(value), np.asarray(slope)


__all__ = [
    "DEFAULT_DS",
    "DEFAULT_HEADROOM",
    "DEFAULT_V_CRUISE",
    "RefPoint",
    "SpeedProfileLimits",
    "Trajectory",
    "TrajectoryGrid",
    "cruise_speed",
]
