"""OMPL baseline of the query-planner benchmarks: Reeds-Shepp RRTConnect, RRT* and BIT*.

The same queries as our planner (:mod:`tools.bench.queries`) are planned with OMPL 2.0
(PyPI ``ompl``, nanobind bindings; the optional ``bench`` extra) for a car-like robot that
may reverse:

* **Curves.** ``ReedsSheppStateSpace`` with turning radius ``R_min = 1 / kappa_max`` and the
  world's bounding box as position bounds. Every motion OMPL builds is a Reeds-Shepp path:
  arcs of radius ``R_min`` and straight lines, with cusps where the gear changes.
* **Problem.** A state is valid when the disc of radius ``r0`` at it lies in free space,
  by the precomputed clearance grid of :mod:`tools.bench.clearance` (2 cm cells): a few
  arithmetic operations per state, no query of our Python world, and it never accepts a
  disc that reaches a wall. A motion is valid when its states at a spacing of at most 1 cm
  of arc length are (:data:`CHECK_STEP`; OMPL's own ``ReedsSheppMotionValidator``); a wall
  can then come at most 5 mm nearer than ``r0`` between two checked states, which the
  independent check below sees. The objective is path length.
* **Planner.** ``RRTConnect`` (returns its first solution), ``RRTstar`` or ``BITstar``
  (anytime: the result is the best path at the end of the budget), default settings.
* **Independent check.** Every returned path is sampled again every 2 mm
  (:data:`FINE_STEP`) and tested with :class:`planner.world.World`'s exact distances:
  a path with a sample in a wall or nearer than ``r0`` to one is *invalid* and counted
  apart from the valid ones.

Timing. The **time to first solution** is measured by the planner termination condition:
OMPL evaluates it in the planning thread once per planner iteration, and each evaluation
reads the planner's best cost (``bestCost()``, or for RRTConnect, which keeps none, the
problem's solution), which becomes finite as soon as the tree holds an exact solution. The
time is taken from the call to ``solve`` (planner setup excluded) to the first evaluation
that sees a solution, so it is late by at most one iteration. The same condition stops
the planner when the budget has elapsed.

Smoothness and stops. :func:`c2_bounded` says whether a sampled path is C2 with
``|kappa| <= kappa_max`` and ``|dkappa/ds| <= kappa_dot_max``, by finite differences of
the heading over arc length (see there for the tolerance). A Reeds-Shepp path joins arcs of
curvature ``1/R_min`` to lines of curvature 0, so its curvature jumps and it is not C2 -- the
check is expected to say False for nearly all OMPL paths, and it is computed, not assumed.
A robot within ``kappa_dot_max`` takes a curvature jump only standing still, so
:func:`curvature_stops` counts the jumps away from the cusps as *stops that are not
cusps*, as our paths' stops between pieces in the same direction are counted.

Lengths in [m], angles in [rad], times in [s].
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.curves import CLEARANCE_TOL
from planner.errors import InvariantError
from planner.geometry import Pose, wrap_angles
from planner.limits import Limits
from planner.world import World
from tools.bench.clearance import ClearanceGrid
from tools.bench.queries import Query

FloatArray = NDArray[np.float64]

PlannerName = Literal["rrtconnect", "rrtstar", "bitstar"]
PLANNERS: tuple[PlannerName, ...] = ("rrtconnect", "rrtstar", "bitstar")

#: Largest arc length between two states checked along a motion [m] (1 cm).
CHECK_STEP = 0.01
#: Sample spacing of the independent check of a returned path [m] (2 mm).
FINE_STEP = 0.002
#: Relative slack of :func:`c2_bounded` on both bounds [-]; see there.
C2_REL_TOL = 1e-3
#: Largest sample spacing :func:`c2_bounded` accepts [m].
C2_MAX_STEP = 0.02
#: Steps shorter than this are repeated samples and are dropped [m].
_MIN_STEP = 1e-9

_INSTALL_HINT = (
    "the OMPL baseline needs the PyPI package 'ompl' (>= 2.0), which comes with the "
    "optional 'bench' extra: pip install -e '.[bench]'"
)


class OmplUnavailableError(ImportError):
    """OMPL's Python bindings cannot be imported (the ``bench`` extra is not installed)."""


@dataclass(frozen=True)
class _Ompl:
    """The OMPL modules, imported on first use."""

    base: ModuleType
    geometric: ModuleType
    util: ModuleType


def _import_ompl() -> _Ompl:
    """Import OMPL's bindings lazily, so this module imports without them.

    Raises
    ------
    OmplUnavailableError
        When ``ompl`` (with its compiled ``base`` and ``geometric`` modules) is missing.
    """
    try:
        # importlib keeps the untyped bindings out of the type checker's sight: the
        # modules are Any to mypy, whether or not ompl is installed.
        base = importlib.import_module("ompl.base")
        geometric = importlib.import_module("ompl.geometric")
        util = importlib.import_module("ompl.util")
    except ImportError as exc:
        raise OmplUnavailableError(f"{_INSTALL_HINT} ({exc})") from exc
    return _Ompl(base, geometric, util)


def ompl_available() -> bool:
    """Whether OMPL's bindings can be imported."""
    try:
        _import_ompl()
    except OmplUnavailableError:
        return False
    return True


# --------------------------------------------------------------------------- smoothness


@dataclass(frozen=True, eq=False)
class CurvatureProfile:
    """Finite-difference curvature of a sampled path.

    Attributes
    ----------
    s
        ``(K,)`` arc length at the middle of each step [m].
    kappa
        ``(K,)`` curvature of each step, heading change over step length [1/m]; signed with
        the heading (counter-clockwise positive), whichever way the robot drives.
    kappa_dot
        ``(K - 1,)`` change of ``kappa`` between consecutive steps over the distance
        between their middles [1/m^2].
    forward
        ``(K,)`` whether each step goes along the heading (forward gear). A step that
        straddles a cusp is shorter than the motion it stands for, so its ``kappa`` is too
        large.
    cusps
        Number of gear changes (the motion turns from forward to backward or back).
    max_step
        Longest step between samples [m].
    backward_m
        Length of the steps against the heading (reverse gear) [m].
    """

    s: FloatArray
    kappa: FloatArray
    kappa_dot: FloatArray
    forward: NDArray[np.bool_]
    cusps: int
    max_step: float
    backward_m: float


def curvature_profile(samples: ArrayLike) -> CurvatureProfile:
    """Curvature and curvature rate of a sampled path by finite differences.

    Parameters
    ----------
    samples
        ``(M, 3)`` poses ``(x [m], y [m], theta [rad])`` along the path, in order.

    Returns
    -------
    CurvatureProfile
        Step lengths are chords (shorter than the arc by a relative ``(kappa ds)^2 / 24``);
        repeated samples are dropped first.

    Raises
    ------
    ValueError
        For a bad shape, non-finite values, or fewer than two distinct samples.
    """
    p = np.asarray(samples, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"samples must have shape (M, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("samples must be finite")
    step = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))
    keep = np.concatenate([[True], step > _MIN_STEP])
    p = p[keep]
    if len(p) < 2:
        raise ValueError("samples need at least two distinct points")
    d = np.diff(p[:, :2], axis=0)
    ds = np.hypot(d[:, 0], d[:, 1])
    dtheta = wrap_angles(np.diff(p[:, 2]))
    kappa = dtheta / ds
    # Forward when the step goes along the heading at its start; the sign flips at a cusp.
    forward = d[:, 0] * np.cos(p[:-1, 2]) + d[:, 1] * np.sin(p[:-1, 2]) >= 0.0
    cusps = int(np.count_nonzero(forward[1:] != forward[:-1]))
    s_mid = np.cumsum(ds) - 0.5 * ds
    kappa_dot = np.diff(kappa) / np.diff(s_mid)
    return CurvatureProfile(s_mid, kappa, kappa_dot, forward, cusps, float(ds.max()),
                            float(ds[~forward].sum()))


def c2_bounded(
    samples: ArrayLike,
    kappa_max: float,
    kappa_dot_max: float,
    *,
    rel_tol: float = C2_REL_TOL,
    max_step: float = C2_MAX_STEP,
) -> bool:
    """Whether a sampled path is C2 with bounded curvature and curvature rate.

    The path passes when it has no cusp, every step's curvature satisfies
    ``|kappa| <= kappa_max (1 + rel_tol)`` and every finite-difference curvature rate
    ``|dkappa/ds| <= kappa_dot_max (1 + rel_tol)`` (see :func:`curvature_profile`).
    A bounded curvature rate makes the curvature continuous, hence the path C2.

    Tolerance. On an exact C2 path the finite differences are averages of the true
    curvature (rate) over a step, hence never larger than its peak, except for the chord
    standing in for the arc, a relative error ``(kappa ds)^2 / 24`` (2e-5 at 2 /m and
    1 cm); ``rel_tol = 1e-3`` covers it with room to spare, so a path built exactly at the
    bounds passes. Resolution. A curvature jump ``J`` shows as a rate ``J / ds``, so the
    check finds every jump larger than ``kappa_dot_max * max_step`` (0.08 /m for 4 /m^2 at
    2 cm) and cannot tell smaller ones from a steep ramp; hence the bound on the spacing.
    Averaging also means a rate peak is seen up to a step away from where it is: at the end
    of a cubic spiral of length ``l`` the measured peak rate is low by a relative
    ``2 ds / l`` (under 2.5 % for ``ds = 1 cm``, ``l >= 0.8 m``), so a spiral that breaks
    the rate bound by less than that can pass.

    Parameters
    ----------
    samples
        ``(M, 3)`` poses ``(x [m], y [m], theta [rad])`` along the path, spaced at most
        ``max_step`` apart.
    kappa_max
        Curvature bound [1/m].
    kappa_dot_max
        Curvature-rate bound [1/m^2].
    rel_tol
        Relative slack on both bounds [-].
    max_step
        Largest accepted spacing of the samples [m].

    Raises
    ------
    ValueError
        For bad samples (see :func:`curvature_profile`), non-positive bounds, or samples
        spaced more than ``max_step`` apart.
    """
    for label, value in (("kappa_max", kappa_max), ("kappa_dot_max", kappa_dot_max)):
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(f"{label} must be a positive finite number, got {value!r}")
    prof = curvature_profile(samples)
    if prof.max_step > max_step:
        raise ValueError(
            f"samples are up to {prof.max_step:.4g} m apart; the C2 check needs at most "
            f"{max_step:.4g} m to see curvature jumps"
        )
    slack = 1.0 + rel_tol
    return bool(
        prof.cusps == 0
        and np.all(np.abs(prof.kappa) <= kappa_max * slack)
        and np.all(np.abs(prof.kappa_dot) <= kappa_dot_max * slack)
    )


def curvature_stops(profile: CurvatureProfile, kappa_max: float) -> int:
    """Curvature jumps of a sampled path away from its cusps: the stops that are not cusps.

    A jump shows as a change of the step curvature of at least ``kappa_max / 2`` between
    consecutive steps (a Reeds-Shepp jump is ``kappa_max`` or ``2 kappa_max``; a step that
    straddles it splits it in two changes, the larger at least half of it); consecutive
    such changes are one jump. Jumps within two steps of a gear change belong to the cusp.

    Parameters
    ----------
    profile
        The path's :func:`curvature_profile`.
    kappa_max
        Curvature bound [1/m] (> 0).
    """
    if not math.isfinite(kappa_max) or kappa_max <= 0.0:
        raise ValueError(f"kappa_max must be a positive finite number, got {kappa_max!r}")
    k = len(profile.kappa)
    if k < 2:
        return 0
    jump = np.abs(np.diff(profile.kappa)) >= 0.5 * kappa_max
    # Boundary b lies between steps b and b + 1; near a gear change it is the cusp's.
    gear = np.flatnonzero(profile.forward[1:] != profile.forward[:-1])
    near = np.zeros(k - 1, dtype=bool)
    for off in range(-2, 3):
        idx = gear + off
        near[idx[(idx >= 0) & (idx < k - 1)]] = True
    jump &= ~near
    starts = jump & ~np.concatenate([[False], jump[:-1]])
    return int(np.count_nonzero(starts))


# --------------------------------------------------------------------------- planning


@dataclass(frozen=True, eq=False)
class OmplResult:
    """Outcome of one OMPL query.

    Attributes
    ----------
    planner
        ``"rrtconnect"``, ``"rrtstar"`` or ``"bitstar"``.
    solved
        Whether OMPL returned a path at all (exact or approximate).
    exact
        Whether the path reaches the goal; an approximate path ends short of it and counts
        as a failure in :func:`bench_ompl`.
    time_to_first_solution_s
        Time from the start of ``solve`` to the first exact solution [s]; None without one.
    planning_time_s
        Time spent in ``solve`` [s]: until the first solution (RRTConnect), or the budget
        plus at most one iteration (RRT*, BIT*).
    length_m
        Length of the returned path [m]; None when nothing was returned.
    samples
        ``(M, 3)`` poses ``(x, y, theta)`` of the returned path at most :data:`CHECK_STEP`
        of arc length apart; ``(0, 3)`` when nothing was returned.
    cusps
        Gear changes along the returned path.
    backward_m
        Length of the returned path driven in reverse gear [m] (0 when nothing was
        returned).
    other_stops
        Curvature jumps away from the cusps (:func:`curvature_stops`).
    c2_bounded
        Whether the returned path is C2 within the curvature and curvature-rate bounds
        (:func:`c2_bounded`); False when nothing was returned.
    min_clearance_m
        Smallest signed clearance of the independent check's samples [m] (negative inside
        a wall); None when nothing was returned.
    valid
        Whether every sample of the independent check keeps ``r0`` from the walls in free
        space (to :data:`planner.curves.CLEARANCE_TOL`); None when nothing was returned.
    status
        OMPL's planner status, as text.
    """

    planner: str
    solved: bool
    exact: bool
    time_to_first_solution_s: float | None
    planning_time_s: float
    length_m: float | None
    samples: FloatArray
    cusps: int
    backward_m: float
    other_stops: int
    c2_bounded: bool
    min_clearance_m: float | None
    valid: bool | None
    status: str


def _reeds_shepp_space(ob: Any, world: World, turning_radius: float) -> Any:
    """The curves: Reeds-Shepp paths of the given radius [m] over the world's bounding box."""
    space = ob.ReedsSheppStateSpace(turning_radius)
    b = world.bounds
    rv = ob.RealVectorBounds(2)
    rv.setLow(0, b.xmin)
    rv.setHigh(0, b.xmax)
    rv.setLow(1, b.ymin)
    rv.setHigh(1, b.ymax)
    space.setBounds(rv)
    # Segment resolution is a fraction of the space's extent; this one makes it 1 cm.
    space.setLongestValidSegmentFraction(CHECK_STEP / space.getMaximumExtent())
    return space


def _set_pose(state: Any, pose: Pose) -> None:
    yaw = float(wrap_angles(pose.theta))
    # OMPL's SO2 bounds are [-pi, pi): BIT* discards a goal at +pi as out of bounds.
    state.setYaw(-math.pi if yaw >= math.pi else yaw)
    state.setX(pose.x)
    state.setY(pose.y)


def _allocate_planner(og: Any, si: Any, planner: str) -> Any:
    if planner == "rrtconnect":
        return og.RRTConnect(si)
    if planner == "rrtstar":
        return og.RRTstar(si)
    if planner == "bitstar":
        if not hasattr(og, "BITstar"):
            raise OmplUnavailableError(f"this OMPL build has no BITstar; {_INSTALL_HINT}")
        return og.BITstar(si)
    raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got {planner!r}")


def _apply_seed(ou: Any, seed: int) -> None:
    """Set OMPL's process-wide seed (a no-op once OMPL has drawn its first number)."""
    if not 0 <= seed < 2**32:
        raise ValueError(f"seed must lie in [0, 2**32), got {seed}")
    # OMPL reports a late seed as an error on stderr; the docstring of ompl_plan says it.
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    try:
        ou.RNG.setSeed(seed)
    finally:
        ou.setLogLevel(level)


def _states(path: Any) -> FloatArray:
    return np.array([[s.getX(), s.getY(), s.getYaw()] for s in path.getStates()])


def ompl_plan(
    world: World,
    query: Query,
    *,
    turning_radius: float,
    r0: float,
    kappa_dot_max: float,
    budget_s: float = 1.0,
    planner: PlannerName = "rrtstar",
    seed: int | None = None,
    stop_at_first: bool = False,
    grid: ClearanceGrid | None = None,
) -> OmplResult:
    """Plan one query with OMPL's Reeds-Shepp RRTConnect, RRT* or BIT* (module docstring).

    Parameters
    ----------
    world
        The map's world: position bounds, and the exact distances of the independent check.
    query
        Start and goal poses.
    turning_radius
        Reeds-Shepp turning radius ``R_min = 1 / kappa_max`` [m]; the C2 check uses
        ``kappa_max = 1 / turning_radius``.
    r0
        Clearance every checked state keeps from every wall [m].
    kappa_dot_max
        Curvature-rate bound of the C2 check [1/m^2].
    budget_s
        Planning time [s]; RRT* and BIT* run for all of it (anytime planning) unless
        ``stop_at_first``; RRTConnect stops at its first solution.
    planner
        ``"rrtconnect"``, ``"rrtstar"`` or ``"bitstar"``.
    seed
        OMPL's random seed. OMPL has one process-wide seed that can only be set before its
        first random number is drawn: only the first seeded query of a process is seeded,
        later seeds are ignored. Wall-clock budgets make runs irreproducible anyway.
    stop_at_first
        Stop at the first exact solution instead of refining it for the whole budget.
    grid
        The world's :class:`~tools.bench.clearance.ClearanceGrid` for ``r0``; made here
        when None (once per map is enough: pass it for many queries).

    Returns
    -------
    OmplResult
        The outcome; no path is a result (``solved`` False), not an error.

    Raises
    ------
    OmplUnavailableError
        When OMPL is not installed (the ``bench`` extra).
    ValueError
        For non-positive radii, bounds or budget, an unknown planner, or a grid made for
        another ``r0``.
    """
    for label, value in (
        ("turning_radius", turning_radius),
        ("r0", r0),
        ("kappa_dot_max", kappa_dot_max),
        ("budget_s", budget_s),
    ):
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(f"{label} must be a positive finite number, got {value!r}")
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got {planner!r}")
    if grid is None:
        grid = ClearanceGrid.build(world, r0)
    elif grid.r0 != r0:
        raise ValueError(f"the clearance grid is for r0 = {grid.r0:g} m, not {r0:g} m")
    om = _import_ompl()
    ob, og, ou = om.base, om.geometric, om.util
    previous_level = ou.getLogLevel()
    # OMPL logs every run's progress on stdout; library code keeps quiet.
    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    try:
        if seed is not None:
            _apply_seed(ou, seed)
        space = _reeds_shepp_space(ob, world, turning_radius)
        si = ob.SpaceInformation(space)
        clear = grid.point_test()
        si.setStateValidityChecker(lambda state: clear(state.getX(), state.getY()))
        si.setMotionValidator(ob.ReedsSheppMotionValidator(si))
        si.setup()
        if space.getLongestValidSegmentLength() > CHECK_STEP * (1.0 + 1e-9):
            raise InvariantError(
                f"OMPL checks motions every {space.getLongestValidSegmentLength():.4g} m, "
                f"not every {CHECK_STEP} m"
            )
        start, goal = si.allocState(), si.allocState()
        _set_pose(start, query.start)
        _set_pose(goal, query.goal)
        for label, state in (("start", start), ("goal", goal)):
            if not si.satisfiesBounds(state):
                raise ValueError(f"{label} of {query} lies outside {world.name}'s bounds")
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal)
        pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        algo = _allocate_planner(og, si, planner)
        algo.setProblemDefinition(pdef)
        algo.setup()

        first: list[float] = []
        t0 = time.perf_counter()
        # RRTConnect keeps no best cost; its problem holds the solution once found.
        found = (pdef.hasExactSolution if planner == "rrtconnect"
                 else lambda: math.isfinite(algo.bestCost().value()))

        def stop() -> bool:
            elapsed = time.perf_counter() - t0
            if not first and found():
                first.append(elapsed)
            return elapsed >= budget_s or (stop_at_first and bool(first))

        status = algo.solve(ob.PlannerTerminationCondition(stop))
        planning_time = time.perf_counter() - t0
        exact = bool(pdef.hasExactSolution())
        solved = exact or bool(pdef.hasApproximateSolution())
        if exact and not first:
            # The planner stopped on its own right after finding its first solution.
            first.append(planning_time)
        samples = np.zeros((0, 3))
        fine = np.zeros((0, 3))
        length: float | None = None
        if solved:
            path = pdef.getSolutionPath()
            length = float(path.length())
            check = og.PathGeometric(path)
            path.interpolate()
            samples = _states(path)
            check.interpolate(max(2, math.ceil(length / FINE_STEP) + 1))
            fine = _states(check)
    finally:
        ou.setLogLevel(previous_level)

    cusps, stops, smooth, backward = 0, 0, False, 0.0
    if len(samples) >= 2 and np.ptp(samples[:, :2], axis=0).max() > 0.0:
        # Unwrapped headings make the samples a continuous (x, y, theta) curve.
        samples[:, 2] = np.unwrap(samples[:, 2])
        prof = curvature_profile(samples)
        cusps = prof.cusps
        backward = prof.backward_m
        stops = curvature_stops(prof, 1.0 / turning_radius)
        smooth = c2_bounded(samples, 1.0 / turning_radius, kappa_dot_max)
    clearance: float | None = None
    valid: bool | None = None
    if len(fine):
        d = world.distance(fine[:, :2])
        signed = np.where(world.contains(fine[:, :2]), d, -d)
        clearance = float(signed.min())
        valid = clearance >= r0 - CLEARANCE_TOL
    return OmplResult(
        planner=planner,
        solved=solved,
        exact=exact,
        time_to_first_solution_s=first[0] if exact else None,
        planning_time_s=planning_time,
        length_m=length,
        samples=samples,
        cusps=cusps,
        backward_m=backward,
        other_stops=stops,
        c2_bounded=smooth,
        min_clearance_m=clearance,
        valid=valid,
        status=str(status),
    )


# --------------------------------------------------------------------------- benchmark


@dataclass(frozen=True, eq=False)
class OmplSummary:
    """Figures of :func:`bench_ompl` over a query set.

    Attributes
    ----------
    planner
        ``"rrtconnect"``, ``"rrtstar"`` or ``"bitstar"``.
    n_queries
        Queries run.
    success_rate
        Share of queries with an exact solution that passed the independent check [-].
    invalid
        Exact solutions that failed the independent check (not counted as solved).
    median_time_to_first_s, p95_time_to_first_s
        Median and 95th percentile of the time to first solution over the solved queries
        [s]; None when none was solved.
    median_length_m
        Median length of the solved queries' paths [m]; None when none was solved.
    c2_share
        Share of the solved queries' paths that are C2 with bounded curvature rate [-];
        None when none was solved.
    budget_s
        Planning budget per query [s].
    results
        The per-query results, in query order.
    """

    planner: str
    n_queries: int
    success_rate: float
    invalid: int
    median_time_to_first_s: float | None
    p95_time_to_first_s: float | None
    median_length_m: float | None
    c2_share: float | None
    budget_s: float
    results: tuple[OmplResult, ...] = field(repr=False)

    def as_row(self) -> dict[str, str]:
        """The figures as table cells: times in [ms], lengths in [m], shares in [%]."""

        def ms(value: float | None) -> str:
            return "-" if value is None else f"{1e3 * value:.1f}"

        solved = [r for r in self.results if solved_ok(r)]

        return {
            "planner": f"OMPL {self.planner} ({self.budget_s:g} s)",
            "queries": str(self.n_queries),
            "success": f"{100.0 * self.success_rate:.1f}%",
            "median first ms": ms(self.median_time_to_first_s),
            "p95 first ms": ms(self.p95_time_to_first_s),
            "median length m": "-"
            if self.median_length_m is None
            else f"{self.median_length_m:.2f}",
            "C2 bounded": "-" if self.c2_share is None else f"{100.0 * self.c2_share:.0f}%",
            "non-cusp stops": "-" if not solved
            else f"{100.0 * sum(r.other_stops > 0 for r in solved) / len(solved):.0f}%",
        }


def solved_ok(result: OmplResult) -> bool:
    """Whether an OMPL result counts as solved: exact, and valid by the independent check."""
    return result.exact and bool(result.valid)


def bench_ompl(
    queries: Sequence[Query],
    world: World,
    limits: Limits,
    budget_s: float = 1.0,
    *,
    planner: PlannerName = "rrtstar",
    seed: int | None = None,
    grid: ClearanceGrid | None = None,
) -> OmplSummary:
    """Run every query through :func:`ompl_plan` and summarise.

    Parameters
    ----------
    queries
        The query set (:func:`tools.bench.queries.random_queries`).
    world
        The map's world.
    limits
        ``r0``, ``kappa_max`` (turning radius ``1 / kappa_max``) and ``kappa_dot_max``.
    budget_s
        Planning time per query [s].
    planner
        ``"rrtconnect"``, ``"rrtstar"`` or ``"bitstar"``.
    seed
        OMPL's seed, applied before the first query (see :func:`ompl_plan`).
    grid
        The world's clearance grid for ``limits.r0``; made once here when None.

    Returns
    -------
    OmplSummary
        Success rate, time to first solution, length and C2 share; only exact solutions
        that pass the independent check count as solved.
    """
    if grid is None:
        grid = ClearanceGrid.build(world, limits.r0)
    results: list[OmplResult] = []
    for k, q in enumerate(queries):
        results.append(
            ompl_plan(
                world,
                q,
                turning_radius=limits.r_turn_min,
                r0=limits.r0,
                kappa_dot_max=limits.kappa_dot_max,
                budget_s=budget_s,
                planner=planner,
                seed=seed if k == 0 else None,
                grid=grid,
            )
        )
    solved = [r for r in results if solved_ok(r)]
    ttfs = np.array([r.time_to_first_solution_s for r in solved], dtype=float)
    lengths = np.array([r.length_m for r in solved], dtype=float)
    n = len(results)
    return OmplSummary(
        planner=planner,
        n_queries=n,
        success_rate=len(solved) / n if n else 0.0,
        invalid=sum(1 for r in results if r.exact and not r.valid),
        median_time_to_first_s=float(np.median(ttfs)) if solved else None,
        p95_time_to_first_s=float(np.percentile(ttfs, 95.0)) if solved else None,
        median_length_m=float(np.median(lengths)) if solved else None,
        c2_share=sum(r.c2_bounded for r in solved) / len(solved) if solved else None,
        budget_s=budget_s,
        results=tuple(results),
    )
