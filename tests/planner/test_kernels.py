"""The compiled kernels (planner.kernels) against the numpy geometry they replace."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from planner import kernels
from planner.endportions import (
    DEFAULT_MAX_MANEUVERS,
    Maneuvers,
    SpineIndex,
    _alpha_grid,
    _Context,
    _descending,
    _first_orders,
    _frame,
    _geometry,
    _LocalWalls,
    _Pairs,
    _sides,
    default_radius,
)
from planner.geometry import (
    Arc,
    Pose,
    arc_segment_distance,
    point_segment_distance,
    segment_segment_distance,
)
from planner.limits import Limits
from planner.regions import br2
from planner.spiral import ALPHA_MAX, CubicSpiral, D, H, beta
from planner.synthetic import synthetic_office_layout
from planner.world import World
from tests.planner.test_endportions import office_spines

coord = st.floats(-5.0, 5.0, allow_nan=False)
LIMITS = Limits(0.25, 2.0, 8.0)


@settings(max_examples=200, deadline=None)
@given(coord, coord, st.floats(0.05, 3.0), st.floats(-7.0, 7.0), st.floats(-7.0, 7.0),
       coord, coord, coord, coord)
def test_arc_segment_is_the_exact_distance(cx: float, cy: float, radius: float, start: float,
                                           sweep: float, ax: float, ay: float, bx: float,
                                           by: float) -> None:
    arc = Arc(cx, cy, radius, start, sweep)
    ref = float(arc_segment_distance(arc, np.array([ax, ay]), np.array([bx, by])))
    got = kernels.arc_segment(cx, cy, radius, start, sweep, ax, ay, bx, by)
    assert abs(got - ref) <= 1e-12 * (1.0 + ref)


@settings(max_examples=200, deadline=None)
@given(coord, coord, coord, coord, coord, coord)
def test_point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float,
                                by: float) -> None:
    ref = float(point_segment_distance(np.array([px, py]), np.array([ax, ay]),
                                       np.array([bx, by])))
    assert abs(kernels.psd(px, py, ax, ay, bx, by) - ref) <= 1e-12 * (1.0 + ref)


@settings(max_examples=300, deadline=None)
@given(coord, coord, coord, coord, coord, coord, coord, coord, st.floats(1e-3, 3.0))
def test_segment_closer_is_the_distance_test(p0x: float, p0y: float, p1x: float, p1y: float,
                                             q0x: float, q0y: float, q1x: float, q1y: float,
                                             rho: float) -> None:
    """``segment_closer`` answers ``segment_segment_distance < rho``, also at a clearance
    equal to the distance, where '<' decides; touching counts (below any clearance)."""
    args = (p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y)
    dist = float(segment_segment_distance(np.array([p0x, p0y]), np.array([p1x, p1y]),
                                          np.array([q0x, q0y]), np.array([q1x, q1y])))
    for r in (rho, dist * (1.0 + 1e-9), dist):
        if r > 0.0:
            assert kernels.segment_closer(*args, r) == (dist < r)
    if kernels.crosses(*args):
        assert dist == 0.0
    # A segment sharing an end point touches.
    assert kernels.segment_closer(p0x, p0y, p1x, p1y, p1x, p1y, q1x, q1y, 1e-15)


def test_crosses_is_strict() -> None:
    assert kernels.crosses(0.0, 0.0, 2.0, 2.0, 0.0, 2.0, 2.0, 0.0)
    # Touching at an end point is not a proper crossing, but it is closer than any clearance.
    assert not kernels.crosses(0.0, 0.0, 2.0, 2.0, 1.0, 1.0, 2.0, 0.0)
    assert kernels.segment_closer(0.0, 0.0, 2.0, 2.0, 1.0, 1.0, 2.0, 0.0, 1e-15)
    assert not kernels.segment_closer(0.0, 0.0, 2.0, 2.0, 3.0, 0.0, 4.0, 0.0, 1.0)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, ALPHA_MAX))
def test_spiral_dh_is_d_and_h_of_the_spiral_module(a: float) -> None:
    # A 16-node rule against the spiral module's 48 nodes: equal to rounding.
    d, h = kernels.spiral_dh(a)
    assert abs(d - D(a)) <= 4e-15
    assert abs(h - H(a)) <= 4e-15


@settings(max_examples=200, deadline=None)
@given(coord, coord, st.floats(-7.0, 7.0), st.floats(0.05, 3.0),
       st.floats(1e-3, ALPHA_MAX), st.sampled_from([1.0, -1.0]))
def test_spiral_region_is_br2(x: float, y: float, theta: float, d: float, a: float,
                              sign: float) -> None:
    sp = CubicSpiral(d, sign * a)
    ref = br2(sp, Pose(x, y, theta))
    v, has_arc, cx, cy, radius, start, sweep = kernels.spiral_region(x, y, theta, d, sign * a)
    assert v.shape == ref.vertices.shape
    np.testing.assert_allclose(v, ref.vertices, rtol=1e-12, atol=1e-12)
    assert has_arc == (ref.arc is not None)
    if ref.arc is not None:
        got = np.array([cx, cy, radius, start, sweep])
        want = np.array([ref.arc.cx, ref.arc.cy, ref.arc.radius, ref.arc.start, ref.arc.sweep])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def _office(seed: int) -> World:
    return World(synthetic_office_layout(3, seed).to_map())


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 50), st.integers(0, 2**32 - 1), st.floats(0.05, 1.0))
def test_clearance_proofs_are_the_exact_tests(seed: int, draw: int, clearance: float) -> None:
    """A line or an arc is proven clear exactly when its exact clearance is at least the
    bound, a spiral exactly when its BR2 is clear (the world's own exact tests)."""
    world = _office(seed)
    rng = np.random.default_rng(draw)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    kinds, rows, want = [], [], []
    for _ in range(30):
        p0 = lo + rng.random(2) * (hi - lo)
        kind = int(rng.integers(3))
        if kind == kernels.PROOF_LINE:
            p1 = p0 + rng.normal(0.0, 2.0, 2)
            row = [p0[0], p0[1], p1[0], p1[1], 0.0]
            exact = world.segment_clearance(p0, p1)
            if abs(exact - clearance) < 1e-9:
                continue
            ok = exact >= clearance
        elif kind == kernels.PROOF_ARC:
            arc = Arc(p0[0], p0[1], float(rng.uniform(0.2, 2.0)), float(rng.uniform(-7, 7)),
                      float(rng.uniform(-7, 7)))
            row = [arc.cx, arc.cy, arc.radius, arc.start, arc.sweep]
            exact = world.arc_clearance(arc)
            if abs(exact - clearance) < 1e-9:
                continue
            ok = exact >= clearance
        else:
            sp = CubicSpiral(float(rng.uniform(0.1, 3.0)), float(rng.uniform(-3.0, 3.0)))
            start = Pose(p0[0], p0[1], float(rng.uniform(-7, 7)))
            row = [start.x, start.y, start.theta, sp.d, sp.alpha]
            ok = world.region_is_clear(br2(sp, start), clearance)
        kinds.append(kind)
        rows.append(row)
        want.append(ok)
    got = world.clearance_proofs(np.array(kinds, dtype=np.int64), np.array(rows), clearance)
    assert got.tolist() == want
    # A spiral so straight that its half-sine rounds to 0 is left to the exact route.
    flat = np.array([[lo[0], lo[1], 0.0, 1.0, 5e-324]])
    assert world.clearance_proofs(np.array([kernels.PROOF_SPIRAL]), flat, clearance).tolist() \
        == [False]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 50), st.integers(0, 2**32 - 1), st.floats(0.3, 1.5),
       st.booleans())
def test_merge_checks_answer_the_exact_distances(seed: int, draw: int, radius: float,
                                                 use_local: bool) -> None:
    """The code of the merge checks is the one the exact distances give: the line's ends
    and the line (exact segment clearance) first, then the final spiral's BR2 (exact
    region distance)."""
    world = _office(seed)
    rng = np.random.default_rng(draw)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    q = lo + rng.random(2) * (hi - lo)
    assume(bool(world.is_clear(q[None, :], LIMITS.r0)[0]))
    psi = float(rng.uniform(-math.pi, math.pi))
    lam = float(rng.choice([0.0, rng.uniform(0.0, 4.0)]))
    alpha = float(rng.choice([1.0, -1.0]) * rng.uniform(0.2, math.pi - 1e-3))
    r0 = LIMITS.r0
    q2 = q + lam * np.array([math.cos(psi), math.sin(psi)])
    region = br2(CubicSpiral.from_radius(radius, alpha), Pose(float(q2[0]), float(q2[1]), psi))
    ends_ok = bool(np.all(world.distance(np.stack([q, q2])) >= r0))
    spiral_ok = bool(np.all(region.distance_to_segments(world.walls.a, world.walls.b) >= r0))
    line_ok = lam <= 1e-9 or float(world.segment_clearance(q, q2)) >= r0
    if not (ends_ok and line_ok):
        want = kernels.LINE_BLOCKED
    elif not spiral_ok:
        want = kernels.SPIRAL_BLOCKED
    else:
        want = kernels.PASS
    local = _LocalWalls(world, q + rng.uniform(-2.0, 2.0, 2), 6.0) if use_local else None
    ctx = _Context(world, LIMITS, beta(LIMITS.kappa_max, LIMITS.kappa_dot_max), local)
    assert ctx.merge_checks(q, psi, lam, radius, alpha) == want
    assert ctx.spiral_clear(Pose(float(q2[0]), float(q2[1]), psi), radius, alpha) == spiral_ok


@settings(max_examples=300, deadline=None)
@given(coord, coord, st.sampled_from([1.0, -1.0]), st.sampled_from([1.0, -1.0]),
       st.floats(0.0, 2.0), st.floats(-math.pi, math.pi), coord, coord,
       st.floats(0.0, 12.0), st.floats(0.05, 1.5), st.floats(0.05, 1.5))
def test_feasible_window_holds_every_feasible_deflection(
        cx: float, cy: float, mode: float, sigma: float, t_lo: float, phi: float, ex: float,
        ey: float, length: float, lo: float, width: float) -> None:
    """Every alpha whose construction (:func:`kernels.merge_point`, departure unbounded)
    has a line of length >= 0 and S1 on the spine lies in the closed-form window (to
    1e-3 rad, well inside the scan's padding), and an empty window has none."""
    r = 0.75
    hi = min(lo + width, math.pi - 1e-6)
    assume(lo < hi)
    u = (math.cos(phi), math.sin(phi))
    nrm = (-u[1], u[0])
    w_lo, w_hi = kernels.feasible_window(r, cx, cy, mode, sigma, t_lo, ex, ey, u[0], u[1],
                                         nrm[0], nrm[1], length, lo, hi)
    pad = 1e-3
    for alpha in np.linspace(lo, hi, 2001):
        ok = kernels.merge_point(r, cx, cy, mode, 1.0, 0.0, 7.0, sigma, t_lo, phi, ex, ey,
                                 u[0], u[1], nrm[0], nrm[1], length, float(alpha))[6]
        if ok:
            assert w_lo <= w_hi, f"alpha {alpha} is feasible, the window is empty"
            assert w_lo - pad <= alpha <= w_hi + pad, (alpha, w_lo, w_hi)
    assert kernels._WINDOW_PAD * math.radians(0.5) > 10 * pad


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000), st.floats(-math.pi, math.pi))
def test_first_orders_are_the_plain_descents(seed: int, theta: float) -> None:
    """The compiled first descents of all triples are those of the plain search's
    :func:`_descending`, triple by triple."""
    layout = synthetic_office_layout(3, seed)
    world = World(layout.to_map())
    spines = office_spines(layout, world)
    rng = np.random.default_rng(seed)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    for _ in range(50):
        xy = lo + rng.random(2) * (hi - lo)
        if bool(world.is_clear(xy[None, :], 0.5)[0]):
            break
    else:
        assume(False)
    p = Pose(float(xy[0]), float(xy[1]), theta)
    man = Maneuvers(p, world, LIMITS)
    near = SpineIndex(spines).near(p.point, default_radius(LIMITS, DEFAULT_MAX_MANEUVERS))
    compared = 0
    for level in range(2):
        triples = []
        for k in near:
            for fwd in (True, False):
                fr = _frame(spines[k], fwd)
                for arc in man.level(level):
                    for sigma in _sides(float((arc.centre - fr.e0) @ fr.n), arc.radius):
                        triples.append((arc, sigma, fr))
        if not triples:
            break
        found = _first_orders(_Pairs.of(triples), man.beta)
        orders = [found.of(i) for i in range(len(triples))]
        for (arc, sigma, fr), got in zip(triples, orders, strict=True):
            r, c = arc.radius, arc.centre
            t_c = float((c - fr.e0) @ fr.u)
            t_lo = max(0.0, t_c - r)
            a0 = float(np.mod(-sigma * (arc.start.theta - fr.phi), 2.0 * math.pi))
            extra = [a0] if man.beta <= a0 <= math.pi - 1e-6 else []
            if t_lo > fr.length:
                assert got is None
                continue

            def anything(g: object) -> np.ndarray:
                return np.ones(np.shape(g.alpha), dtype=bool)  # type: ignore[attr-defined]

            want = _descending(arc, fr, sigma, _alpha_grid(man.beta), anything, t_lo,
                               fr.length, extra)
            if not want:
                assert got is None
                continue
            assert got is not None
            assert len(got) == len(want)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
            # Every try is feasible geometry.
            g = _geometry(arc, fr, sigma, np.array(got), t_lo, fr.length)
            assert bool(np.all(g.ok))
            compared += 1
    assume(compared > 0)


def test_warm_up_covers_every_signature_a_query_uses() -> None:
    """After :func:`kernels.warm_up`, planning compiles nothing more: the wrappers pass the
    kernels the argument types it compiled for (so a daemon's first plan does not stall)."""
    from planner.config import RobotConfig
    from planner.query import QueryPlanner
    from planner.roadmap import build_smooth_net

    kernels.warm_up()
    dispatchers = {name: f for name in dir(kernels)
                   if hasattr(f := getattr(kernels, name), "signatures")}
    before = {name: len(f.signatures) for name, f in dispatchers.items()}
    layout = synthetic_office_layout(3, 5)
    world = World(layout.to_map())
    config = RobotConfig()
    planner = QueryPlanner(world, build_smooth_net(world, config), config)
    rng = np.random.default_rng(5)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    poses = []
    while len(poses) < 6:
        xy = lo + rng.random(2) * (hi - lo)
        if bool(world.is_clear(xy[None, :], 0.75)[0]):
            poses.append(Pose(float(xy[0]), float(xy[1]), float(rng.uniform(-math.pi, math.pi))))
    for start, goal in zip(poses[::2], poses[1::2], strict=True):
        planner.plan(start, goal)
    after = {name: len(f.signatures) for name, f in dispatchers.items()}
    assert after == before
