"""Kanayama's cubic spirals (thesis chapter IV).

A cubic spiral of length ``l`` and deflection ``alpha`` has the curvature (4.1)

    kappa(s) = kappa_peak * s (l - s) / (l^2 / 4),    0 <= s <= l,

so its curvature is zero at both ends and a path of lines and cubic spirals is C2. Only
the part between the two zeros of the curvature is used. With ``sigma = s / l`` the
heading is ``theta(s) = alpha (3 sigma^2 - 2 sigma^3)`` (the integral of 4.1), and the
spiral is symmetric about the perpendicular bisector of its chord: the chord has length
``d = l D(alpha)`` and direction ``alpha / 2`` from the start heading, and the middle point
lies ``h = l H(alpha)`` from the chord (4.3). For ``alpha > 0`` (left turn) the spiral
bulges to the right of its chord, towards the outside of the turn.

Sign convention: the deflection ``alpha`` is signed, positive counter-clockwise (left).
The scalar functions of the chapter (``D``, ``H``, ``F1`` .. ``F4``, ``d_min``, ...) take the
deflection's magnitude, as in the thesis.

Equation 5.3 and V.B.3 print ``kappa_max`` in the second term of ``d_min`` / ``r_min``; the
derivation (4.12) needs the curvature-rate bound ``kappa_dot_max``, which is used here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.geometry import Pose, wrap_angle

FloatArray = NDArray[np.float64]

ALPHA_MAX = math.radians(280.0)
"""Largest deflection of a single cubic spiral [rad] (IV.B.7: D has its zero near 281 deg)."""

# Quadrature orders. D and H integrate a phase of at most |alpha| / 2 over [0, 1/2]; for
# |alpha| <= 2 pi a 48-point Gauss-Legendre rule is exact to rounding.
_DH_NODES = 48
# Positions along a spiral: the heading changes by at most ALPHA_MAX over the whole
# spiral, i.e. under 0.7 rad per panel with 8 panels, where 16 nodes are exact to rounding.
_PANELS = 8
_PANEL_NODES = 16

_REL_SLACK = 1e-12
"""Relative slack for limit checks, so that a spiral built at a bound meets it [-]."""


@lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[FloatArray, FloatArray]:
    """Read-only Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(n)
    nodes = 0.5 * (x + 1.0)
    weights = 0.5 * w
    nodes.setflags(write=False)
    weights.setflags(write=False)
    return nodes, weights


@overload
def _scalar_or_array(value: FloatArray, like: float) -> float: ...
@overload
def _scalar_or_array(value: FloatArray, like: ArrayLike) -> float | FloatArray: ...
def _scalar_or_array(value: FloatArray, like: ArrayLike) -> float | FloatArray:
    if np.ndim(like) == 0:
        return float(value)
    return value


def _phase(alpha: FloatArray, t: FloatArray) -> FloatArray:
    """Heading relative to the chord at ``t`` from the middle of a unit spiral [rad]."""
    return np.asarray(alpha[..., None] * (1.5 - 2.0 * t * t) * t)


@overload
def D(alpha: float) -> float: ...
@overload
def D(alpha: ArrayLike) -> float | FloatArray: ...
def D(alpha: ArrayLike) -> float | FloatArray:
    """Chord length of the unit-length cubic spiral of deflection ``alpha`` (4.4) [-].

    ``D(alpha) = 2 * int_0^1/2 cos(alpha (3/2 - 2 t^2) t) dt``, computed with a fixed
    Gauss-Legendre rule (exact to rounding for ``|alpha| <= 2 pi``).

    Parameters
    ----------
    alpha
        Deflection [rad], scalar or array. D is even in ``alpha``.
    """
    a = np.asarray(alpha, dtype=float)
    nodes, weights = _gauss_legendre(_DH_NODES)
    t = 0.5 * nodes
    value = np.asarray(np.cos(_phase(a, t)) @ weights)  # sum w/2 * 2 * cos
    return _scalar_or_array(value, alpha)


@overload
def H(alpha: float) -> float: ...
@overload
def H(alpha: ArrayLike) -> float | FloatArray: ...
def H(alpha: ArrayLike) -> float | FloatArray:
    """Height (middle point to chord) of the unit-length cubic spiral (4.3) [-].

    ``H(alpha) = int_0^1/2 sin(alpha (3/2 - 2 t^2) t) dt``; odd in ``alpha``.

    Parameters
    ----------
    alpha
        Deflection [rad], scalar or array.
    """
    a = np.asarray(alpha, dtype=float)
    nodes, weights = _gauss_legendre(_DH_NODES)
    t = 0.5 * nodes
    value = np.asarray(0.5 * (np.sin(_phase(a, t)) @ weights))
    return _scalar_or_array(value, alpha)


def _half_sin(a: FloatArray) -> FloatArray:
    return np.asarray(np.sin(0.5 * a))


@overload
def F1(alpha: float) -> float: ...
@overload
def F1(alpha: ArrayLike) -> float | FloatArray: ...
def F1(alpha: ArrayLike) -> float | FloatArray:
    """``F1 = sin(alpha/2) / D(alpha)``: spiral length over inscribing diameter (prop. 4.3) [-]."""
    a = np.asarray(alpha, dtype=float)
    return _scalar_or_array(_half_sin(a) / np.asarray(D(a)), alpha)


@overload
def F2(alpha: float) -> float: ...
@overload
def F2(alpha: ArrayLike) -> float | FloatArray: ...
def F2(alpha: ArrayLike) -> float | FloatArray:
    """``F2 = D(alpha) (alpha/2) / sin(alpha/2)`` (4.14); ``F2 -> 1`` as ``alpha -> 0`` [-].

    Parameters
    ----------
    alpha
        Deflection [rad], ``0 < alpha < 2 pi``; ``alpha == 0`` returns the limit 1.
    """
    a = np.asarray(alpha, dtype=float)
    s = _half_sin(a)
    ratio = np.where(a == 0.0, 1.0, 0.5 * a / np.where(a == 0.0, 1.0, s))
    return _scalar_or_array(np.asarray(np.asarray(D(a)) * ratio), alpha)


@overload
def F3(alpha: float) -> float: ...
@overload
def F3(alpha: ArrayLike) -> float | FloatArray: ...
def F3(alpha: ArrayLike) -> float | FloatArray:
    """``F3 = sqrt(alpha) D(alpha) / sin(alpha/2)`` (4.16) [rad^-1/2]; unbounded as alpha -> 0.

    Parameters
    ----------
    alpha
        Deflection [rad], ``0 < alpha < 2 pi``.
    """
    a = np.asarray(alpha, dtype=float)
    return _scalar_or_array(np.sqrt(a) * np.asarray(D(a)) / _half_sin(a), alpha)


@overload
def F4(alpha: float) -> float: ...
@overload
def F4(alpha: ArrayLike) -> float | FloatArray: ...
def F4(alpha: ArrayLike) -> float | FloatArray:
    """``F4 = sqrt(alpha) D(alpha)`` (V.B.3, figure 5.3) [rad^1/2].

    Parameters
    ----------
    alpha
        Deflection [rad], ``alpha >= 0``.
    """
    a = np.asarray(alpha, dtype=float)
    return _scalar_or_array(np.sqrt(a) * np.asarray(D(a)), alpha)


def _check_limits(kappa_max: float, kappa_dot_max: float) -> None:
    for name, value in (("kappa_max", kappa_max), ("kappa_dot_max", kappa_dot_max)):
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _check_alpha(alpha: float, what: str = "deflection") -> float:
    """``|alpha|`` after checking it is a usable deflection [rad]."""
    if not math.isfinite(alpha):
        raise ValueError(f"{what} must be finite, got {alpha!r}")
    a = abs(alpha)
    if a > ALPHA_MAX * (1.0 + _REL_SLACK):
        raise ValueError(
            f"{what} {math.degrees(alpha):.6g} deg exceeds the cubic-spiral limit of 280 deg"
        )
    return a


def d_min(alpha: float, kappa_max: float, kappa_dot_max: float) -> float:
    """Smallest size of a spiral of deflection ``alpha`` that meets both bounds (4.13) [m].

    ``d_min = max(3 |alpha| D / (2 kappa_max), D sqrt(6 |alpha| / kappa_dot_max))``.

    Parameters
    ----------
    alpha
        Deflection [rad], ``|alpha| <= 280 deg``.
    kappa_max
        Curvature bound [1/m].
    kappa_dot_max
        Curvature-rate bound [1/m^2].
    """
    _check_limits(kappa_max, kappa_dot_max)
    a = _check_alpha(alpha)
    d_a = D(a)
    return max(1.5 * a * d_a / kappa_max, d_a * math.sqrt(6.0 * a / kappa_dot_max))


def r_min_circle(kappa_max: float) -> float:
    """Radius of the smallest fully kappa_max-admissible circle: 3 / (2 kappa_max) (4.15) [m]."""
    if not math.isfinite(kappa_max) or kappa_max <= 0.0:
        raise ValueError(f"kappa_max must be a positive finite number, got {kappa_max!r}")
    return 1.5 / kappa_max


def r_min_turn(alpha: float, kappa_max: float, kappa_dot_max: float) -> float:
    """Smallest inscribing radius of a turn of deflection ``alpha`` under both bounds (5.3) [m].

    ``r_min = d_min / (2 sin(|alpha|/2))`` with the curvature-rate bound in the second term
    of ``d_min`` (the thesis misprints it as kappa_max). A straight line (``alpha == 0``)
    has no finite inscribing circle: ``inf``.
    """
    dm = d_min(alpha, kappa_max, kappa_dot_max)
    if alpha == 0.0:
        return math.inf
    return dm / (2.0 * math.sin(0.5 * abs(alpha)))


def beta(kappa_max: float, kappa_dot_max: float) -> float:
    """Deflection at which the r_min circle becomes kappa_dot_max-admissible (4.17) [rad].

    Solves ``F3(beta) = sqrt(3/2 kappa_dot_max) / kappa_max`` by bisection (F3 decreases
    on (0, 280 deg]), to 1e-12 rad. Every symmetric pair of deflection ``>= beta`` on the
    circle of radius ``r_min_circle(kappa_max)`` then admits a spiral meeting
    ``kappa_dot_max``, and none below.

    Raises
    ------
    ValueError
        If even a 280 deg spiral on that circle breaks ``kappa_dot_max``.
    """
    _check_limits(kappa_max, kappa_dot_max)
    return _beta(float(kappa_max), float(kappa_dot_max))


@lru_cache(maxsize=64)
def _beta(kappa_max: float, kappa_dot_max: float) -> float:
    # Cached: every end-portion search asks for the same few limits, and each asks for it
    # many times; the bisection is not free.
    target = math.sqrt(1.5 * kappa_dot_max) / kappa_max
    f_hi = F3(ALPHA_MAX)
    if f_hi > target:
        raise ValueError(
            "no beta <= 280 deg: F3(280 deg) = "
            f"{f_hi:.6g} > sqrt(1.5 * kappa_dot_max) / kappa_max = {target:.6g} "
            f"(kappa_max = {kappa_max!r} 1/m, kappa_dot_max = {kappa_dot_max!r} 1/m^2)"
        )
    return _solve_f3(target)


def beta_of_radius(r: float, kappa_dot_max: float) -> float:
    """The ``beta`` at which a circle of radius ``r`` [m] is kappa_dot_max-admissible [rad].

    Solves ``sqrt(3 / (2 kappa_dot_max)) F3(beta) = r`` (4.16 at equality, 4.17);
    ``beta(kappa_max, kappa_dot_max)`` is the case ``r = r_min_circle(kappa_max)``.

    Raises
    ------
    ValueError
        If ``r`` or ``kappa_dot_max`` is not positive, or if even a 280 deg spiral on that
        circle breaks kappa_dot_max.
    """
    if not (math.isfinite(r) and r > 0.0 and math.isfinite(kappa_dot_max) and kappa_dot_max > 0):
        raise ValueError(f"need r > 0 and kappa_dot_max > 0, got {r!r}, {kappa_dot_max!r}")
    target = r / math.sqrt(1.5 / kappa_dot_max)
    if F3(ALPHA_MAX) > target:
        raise ValueError(
            f"no beta <= 280 deg for a circle of radius {r:.6g} m with kappa_dot_max = "
            f"{kappa_dot_max:.6g} 1/m^2"
        )
    return _solve_f3(target)


def _solve_f3(target: float) -> float:
    """The deflection where the decreasing F3 falls to ``target`` (F3(280 deg) <= target)."""
    if F3(ALPHA_MAX) == target:
        return ALPHA_MAX
    lo, hi = 0.0, ALPHA_MAX  # F3(lo) > target (F3 -> inf at 0), F3(hi) <= target
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        if F3(mid) > target:
            lo = mid
        else:
            hi = mid
    return hi


def _unit_positions(alpha: float, sigma: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``int_0^sigma (cos, sin)(alpha (3u^2 - 2u^3)) du`` for a unit-length spiral."""
    nodes, weights = _gauss_legendre(_PANEL_NODES)
    width = 1.0 / _PANELS

    def heading(u: FloatArray) -> FloatArray:
        return np.asarray(alpha * u * u * (3.0 - 2.0 * u))

    # Integrals over whole panels, accumulated, then the partial panel of each sigma.
    starts = np.arange(_PANELS) * width
    th = heading(starts[:, None] + width * nodes[None, :])
    cum_x = np.concatenate([[0.0], np.cumsum(width * (np.cos(th) @ weights))])
    cum_y = np.concatenate([[0.0], np.cumsum(width * (np.sin(th) @ weights))])
    k = np.clip(np.floor(sigma * _PANELS).astype(int), 0, _PANELS - 1)
    lo = k * width
    span = sigma - lo
    th_p = heading(lo[:, None] + span[:, None] * nodes[None, :])
    x = cum_x[k] + span * (np.cos(th_p) @ weights)
    y = cum_y[k] + span * (np.sin(th_p) @ weights)
    return np.asarray(x), np.asarray(y)


@dataclass(frozen=True)
class CubicSpiral:
    """A cubic spiral between a symmetric pair of configurations (IV.B).

    Parameters
    ----------
    d
        Size: chord length between the two end points [m], ``> 0``.
    alpha
        Signed deflection [rad], positive for a left (counter-clockwise) turn,
        ``|alpha| <= 280 deg``. ``alpha == 0`` is a straight line of length ``d``.
    """

    d: float
    alpha: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.d) or self.d <= 0.0:
            raise ValueError(f"CubicSpiral size d must be positive and finite, got {self.d!r}")
        _check_alpha(self.alpha, "CubicSpiral deflection")

    # Constructors -------------------------------------------------------------------
    @classmethod
    def from_size(cls, d: float, alpha: float) -> CubicSpiral:
        """The spiral of size ``d`` [m] and signed deflection ``alpha`` [rad]."""
        return cls(float(d), float(alpha))

    @classmethod
    def from_radius(cls, r: float, alpha: float) -> CubicSpiral:
        """The spiral circumscribing a circle of radius ``r`` [m] with deflection ``alpha`` (4.8).

        Its size is ``d = 2 r sin(|alpha|/2)``. ``alpha`` must be non-zero.
        """
        if not math.isfinite(r) or r <= 0.0:
            raise ValueError(f"inscribing radius must be positive and finite, got {r!r}")
        if alpha == 0.0:
            raise ValueError("a straight line (alpha == 0) has no inscribing circle")
        a = _check_alpha(alpha)
        return cls(2.0 * r * math.sin(0.5 * a), float(alpha))

    @classmethod
    def from_poses(cls, p1: Pose, p2: Pose, tol: float = 1e-9) -> CubicSpiral:
        """The spiral joining the symmetric pair ``p1 -> p2`` (4.2).

        The deflection is the heading change ``p1 -> p2`` taken in (-2 pi, 2 pi): of the
        candidates ``wrap(theta2 - theta1) + 2 pi k`` the one whose half points along the
        chord, ``theta1 + alpha/2 = direction(p1 -> p2)``, since a spiral with
        ``D(alpha) > 0`` always advances along its chord.

        Parameters
        ----------
        p1, p2
            Start and end configurations.
        tol
            Largest accepted mismatch between ``theta1 + alpha/2`` and the chord direction
            [rad].

        Raises
        ------
        ValueError
            If the points coincide, the pair is not symmetric, or ``|alpha| > 280 deg``.
        """
        dx, dy = p2.x - p1.x, p2.y - p1.y
        d = math.hypot(dx, dy)
        if d == 0.0:
            raise ValueError(f"from_poses: p1 and p2 are at the same point ({p1.x}, {p1.y})")
        phi = math.atan2(dy, dx)
        delta = wrap_angle(p2.theta - p1.theta)
        candidates = [delta]
        if delta > 0.0:
            candidates.append(delta - 2.0 * math.pi)
        elif delta < 0.0:
            candidates.append(delta + 2.0 * math.pi)
        best = min(candidates, key=lambda a: abs(wrap_angle(p1.theta + 0.5 * a - phi)))
        mismatch = abs(wrap_angle(p1.theta + 0.5 * best - phi))
        if mismatch > tol:
            raise ValueError(
                f"from_poses: {p1} -> {p2} is not a symmetric pair: the mean heading misses "
                f"the chord direction by {mismatch:.3g} rad (tolerance {tol:.3g})"
            )
        return cls(d, best)

    # Properties ---------------------------------------------------------------------
    @cached_property
    def length(self) -> float:
        """Arc length ``l = d / D(|alpha|)`` (4.3) [m] (computed once: a quadrature)."""
        return self.d / D(abs(self.alpha))

    @property
    def kappa_peak(self) -> float:
        """Signed curvature at the middle, ``3 alpha / (2 l)`` (4.5) [1/m]."""
        return 1.5 * self.alpha / self.length

    @property
    def kappa_dot_peak(self) -> float:
        """Largest ``|dkappa/ds|``, at the ends: ``6 |alpha| / l^2`` (4.7) [1/m^2]."""
        return 6.0 * abs(self.alpha) / self.length**2

    @property
    def radius(self) -> float:
        """Radius of the inscribing circle ``d / (2 sin(|alpha|/2))`` (4.8) [m]; inf for a line."""
        if self.alpha == 0.0:
            return math.inf
        return self.d / (2.0 * math.sin(0.5 * abs(self.alpha)))

    @property
    def height(self) -> float:
        """Distance of the middle point from the chord, ``d H / D`` (4.18) [m]."""
        a = abs(self.alpha)
        return self.d * H(a) / D(a)

    # Curves along arc length ----------------------------------------------------------
    def _sigma(self, s: ArrayLike) -> FloatArray:
        s_ = np.atleast_1d(np.asarray(s, dtype=float))
        length = self.length
        slack = 1e-12 * length
        if s_.size and (np.min(s_) < -slack or np.max(s_) > length + slack):
            raise ValueError(
                f"arc length outside [0, {length:.9g}] m: "
                f"[{float(np.min(s_)):.9g}, {float(np.max(s_)):.9g}]"
            )
        return np.asarray(np.clip(s_ / length, 0.0, 1.0))

    def kappa(self, s: ArrayLike) -> FloatArray:
        """Curvature at arc lengths ``s`` [m] (4.1) [1/m]."""
        sig = self._sigma(s)
        return np.asarray(4.0 * self.kappa_peak * sig * (1.0 - sig))

    def kappa_dot(self, s: ArrayLike) -> FloatArray:
        """Signed ``dkappa/ds`` at arc lengths ``s`` [m] [1/m^2]."""
        sig = self._sigma(s)
        return np.asarray(4.0 * self.kappa_peak * (1.0 - 2.0 * sig) / self.length)

    def theta(self, s: ArrayLike) -> FloatArray:
        """Heading relative to the start, ``alpha (3 sigma^2 - 2 sigma^3)``, sigma = s/l [rad]."""
        sig = self._sigma(s)
        return np.asarray(self.alpha * sig * sig * (3.0 - 2.0 * sig))

    def local_poses(self, s: ArrayLike) -> FloatArray:
        """Poses ``(x [m], y [m], theta [rad])`` at arc lengths ``s``, shape ``(M, 3)``.

        In the frame where the spiral starts at the origin with heading 0. Positions come
        from piecewise Gauss-Legendre integration of the heading (8 panels of 16 nodes),
        exact to rounding for ``|alpha| <= 280 deg``.
        """
        sig = self._sigma(s)
        x, y = _unit_positions(self.alpha, sig)
        length = self.length
        th = self.alpha * sig * sig * (3.0 - 2.0 * sig)
        return np.stack([length * x, length * y, th], axis=-1)

    def end_local(self) -> Pose:
        """End configuration in the start frame, closed form: chord ``d`` along ``alpha/2``."""
        half = 0.5 * self.alpha
        return Pose(self.d * math.cos(half), self.d * math.sin(half), self.alpha)

    def middle_local(self) -> Pose:
        """Middle configuration (the curvature peak) in the start frame, closed form.

        By the symmetry about the perpendicular bisector of the chord: half the chord
        along it (direction ``alpha/2``) and the height ``h`` (4.18) to the outside of
        the turn, with the chord's heading. Seen from the middle, the end lies half the
        chord ahead and ``h`` to the inside, with the same heading change ``alpha/2``.
        """
        half = 0.5 * self.alpha
        h = math.copysign(self.height, self.alpha)
        c, sn = math.cos(half), math.sin(half)
        hd = 0.5 * self.d
        return Pose(c * hd + sn * h, sn * hd - c * h, half)

    def end(self, start: Pose) -> Pose:
        """End configuration when the spiral starts at ``start`` (heading not wrapped)."""
        return start.compose(self.end_local())

    def poses(self, start: Pose, s: ArrayLike) -> FloatArray:
        """Poses at arc lengths ``s`` with the spiral placed at ``start``, shape ``(M, 3)``.

        Headings are ``start.theta + theta(s)``, not wrapped, so they are continuous.
        """
        local = self.local_poses(s)
        c, sn = math.cos(start.theta), math.sin(start.theta)
        x = start.x + c * local[:, 0] - sn * local[:, 1]
        y = start.y + sn * local[:, 0] + c * local[:, 1]
        return np.stack([x, y, start.theta + local[:, 2]], axis=-1)

    def meets(self, kappa_max: float, kappa_dot_max: float) -> bool:
        """Whether ``|kappa| <= kappa_max`` and ``|dkappa/ds| <= kappa_dot_max`` everywhere.

        A relative slack of 1e-12 lets a spiral built exactly at a bound (``d_min``) pass.
        """
        _check_limits(kappa_max, kappa_dot_max)
        slack = 1.0 + _REL_SLACK
        return bool(
            abs(self.kappa_peak) <= kappa_max * slack
            and self.kappa_dot_peak <= kappa_dot_max * slack
        )


def subspiral_sequence(r: float, deflections: Sequence[float]) -> tuple[CubicSpiral, ...]:
    """Consecutive spirals circumscribing one circle of radius ``r`` (proposition 4.11).

    Each spiral joins two symmetric configurations tangent to the circle, so the sequence
    follows the circle from one tangent configuration to another, with zero curvature at
    every joint (C2). On a circle with ``r >= r_min_circle(kappa_max)`` every sub-spiral
    meets ``kappa_max`` (proposition 4.6).

    Parameters
    ----------
    r
        Radius of the inscribing circle [m].
    deflections
        Signed deflections of the sub-spirals [rad], all non-zero, of one sign, each
        ``<= 280 deg`` in magnitude.
    """
    if not deflections:
        raise ValueError("subspiral_sequence needs at least one deflection")
    signs = {math.copysign(1.0, a) for a in deflections}
    if any(a == 0.0 for a in deflections) or len(signs) != 1:
        raise ValueError(
            f"sub-spiral deflections must be non-zero and of one sign, got {list(deflections)}"
        )
    return tuple(CubicSpiral.from_radius(r, float(a)) for a in deflections)


def subspiral_sequence_equal(r: float, alpha: float, n: int) -> tuple[CubicSpiral, ...]:
    """``n`` equal sub-spirals of deflection ``alpha / n`` on a circle of radius ``r`` [m].

    Proposition 4.11's proof speaks of ``n - 1`` arc parts but of ``n`` spirals of
    ``alpha / n`` each; the spirals are what counts: ``n`` of them.
    """
    if n < 1:
        raise ValueError(f"number of sub-spirals must be >= 1, got {n}")
    return subspiral_sequence(r, [alpha / n] * n)


def chain_starts(spirals: Sequence[CubicSpiral], start: Pose) -> list[Pose]:
    """Start configuration of each spiral when they are driven one after the other."""
    out: list[Pose] = []
    pose = start
    for sp in spirals:
        out.append(pose)
        pose = sp.end(pose)
    return out


@dataclass(frozen=True)
class SplitPair:
    """Two cubic spirals joined at a split configuration (non-symmetric pair, V.C.1).

    Parameters
    ----------
    first
        Spiral from the start configuration to ``split``.
    second
        Spiral from ``split`` to the goal configuration.
    split
        The split configuration [m, m, rad].
    """

    first: CubicSpiral
    second: CubicSpiral
    split: Pose


def split_parallel(p1: Pose, p2: Pose, tol: float = 1e-9) -> SplitPair:
    """Join a parallel pair (same heading) with two cubic spirals through a split pose.

    In ``p1``'s frame let ``p2 = (dx, dy)`` and ``gamma = atan2(dy, dx)``. The split
    configuration is the midpoint ``(dx/2, dy/2)`` with heading ``2 gamma``:

    - ``p1 -> q``: the chord points along ``gamma`` and the mean heading is
      ``(0 + 2 gamma) / 2 = gamma``, so the pair is symmetric (4.2) with deflection
      ``2 gamma``;
    - ``q -> p2``: the chord again points along ``gamma`` and the mean heading is
      ``(2 gamma + 0) / 2 = gamma``: symmetric, deflection ``-2 gamma``.

    Both spirals have size ``|p1 p2| / 2``; the path is the point reflection of itself
    about the midpoint, and the curvature is zero at the joint, so it is C2. A pair on one
    line (``dy == 0``) gives two straight halves.

    Parameters
    ----------
    p1, p2
        Start and goal configurations with equal headings (within ``tol`` [rad]).

    Raises
    ------
    ValueError
        If the points coincide or ``|2 gamma| > 280 deg`` (the goal lies too far behind).
    NotImplementedError
        For a non-parallel, non-symmetric pair (the thesis defers it to Kanayama and
        Hartman; not implemented here).
    """
    if abs(wrap_angle(p2.theta - p1.theta)) > tol:
        raise NotImplementedError(
            "split configuration of a non-parallel non-symmetric pair is not implemented "
            f"(headings {p1.theta!r} and {p2.theta!r} rad differ)"
        )
    rel = p1.relative(p2)
    if rel.x == 0.0 and rel.y == 0.0:
        raise ValueError(f"split_parallel: p1 and p2 are at the same point ({p1.x}, {p1.y})")
    gamma = math.atan2(rel.y, rel.x)
    half = 0.5 * math.hypot(rel.x, rel.y)
    first = CubicSpiral(half, 2.0 * gamma)
    second = CubicSpiral(half, -2.0 * gamma)
    split = p1.compose(Pose(0.5 * rel.x, 0.5 * rel.y, 2.0 * gamma))
    return SplitPair(first, second, split)


__all__ = [
    "ALPHA_MAX",
    "F1",
    "F2",
    "F3",
    "F4",
    "CubicSpiral",
    "D",
    "H",
    "SplitPair",
    "beta",
    "beta_of_radius",
    "chain_starts",
    "d_min",
    "r_min_circle",
    "r_min_turn",
    "split_parallel",
    "subspiral_sequence",
    "subspiral_sequence_equal",
]
