"""The compiled merge kernels against the exact distances and the plain descents."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.curves import CubicSpiral, beta, br2
from planner.endportions import DEFAULT_MAX_MANEUVERS, Maneuvers, SpineIndex, default_radius
from planner.endportions import kernels as merge_kernels
from planner.endportions.construction import _alpha_grid, _Context, _frame, _geometry, _sides
from planner.endportions.maneuvers import _LocalWalls
from planner.endportions.merging import _descending
from planner.endportions.triples import _first_orders, _Pairs
from planner.geometry import Pose, point_segment_distance
from planner.limits import Limits
from planner.world import World, synthetic_office_layout
from tests.budget import examples
from tests.planner.curves.test_curve_kernels import coord
from tests.planner.endportions.test_endportions import office_spines
from tests.planner.world.test_world_kernels import _office

LIMITS = Limits(0.25, 2.0, 8.0)


def _construction(seed: int, draw: int
                  ) -> tuple[World, np.random.Generator, np.ndarray, float, float, float]:
    """A generated office, and a merge construction in it drawn from ``draw``: the line's
    start ``q`` (clear of the walls), heading, length and the final spiral's deflection
    (the generator goes on)."""
    world = _office(seed)
    rng = np.random.default_rng(draw)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    q = lo + rng.random(2) * (hi - lo)
    assume(bool(world.is_clear(q[None, :], LIMITS.r0)[0]))
    psi = float(rng.uniform(-math.pi, math.pi))
    lam = float(rng.choice([0.0, rng.uniform(0.0, 4.0)]))
    alpha = float(rng.choice([1.0, -1.0]) * rng.uniform(0.2, math.pi - 1e-3))
    return world, rng, q, psi, lam, alpha


@settings(max_examples=examples(60))
@given(st.integers(0, 50), st.integers(0, 2**32 - 1), st.floats(0.3, 1.5),
       st.booleans())
def test_merge_checks_answer_the_exact_distances(seed: int, draw: int, radius: float,
                                                 use_local: bool) -> None:
    """The code of the merge checks is the one the exact distances give: the line's ends
    and the line (exact segment clearance) first, then the final spiral's BR2 (exact
    region distance)."""
    world, rng, q, psi, lam, alpha = _construction(seed, draw)
    r0 = LIMITS.r0
    q2 = q + lam * np.array([math.cos(psi), math.sin(psi)])
    region = br2(CubicSpiral.from_radius(radius, alpha), Pose(float(q2[0]), float(q2[1]), psi))
    ends_ok = bool(np.all(world.distance(np.stack([q, q2])) >= r0))
    spiral_ok = bool(np.all(region.distance_to_segments(world.walls.a, world.walls.b) >= r0))
    line_ok = lam <= 1e-9 or float(world.segment_clearance(q, q2)) >= r0
    if not (ends_ok and line_ok):
        want = merge_kernels.LINE_BLOCKED
    elif not spiral_ok:
        want = merge_kernels.SPIRAL_BLOCKED
    else:
        want = merge_kernels.PASS
    local = _LocalWalls(world, q + rng.uniform(-2.0, 2.0, 2), 6.0) if use_local else None
    ctx = _Context(world, LIMITS, beta(LIMITS.kappa_max, LIMITS.kappa_dot_max), local)
    assert ctx.merge_checks(q, psi, lam, radius, alpha) == want
    assert ctx.spiral_clear(Pose(float(q2[0]), float(q2[1]), psi), radius, alpha) == spiral_ok


@settings(max_examples=examples(40))
@given(st.lists(st.tuples(*[st.floats(-20.0, 20.0)] * 4), min_size=0, max_size=40),
       st.tuples(*[st.floats(-25.0, 25.0)] * 4), st.sampled_from([0.3, 1.0, 4.0]))
def test_walls_in_a_box_are_every_wall_whose_box_meets_it_once(
        segs: list[tuple[float, float, float, float]],
        box: tuple[float, float, float, float], cell: float) -> None:
    """The walls the cells give for a box hold every wall whose box meets it, each once
    (those near it as well, but no wall twice)."""
    wa = np.array([[s[0], s[1]] for s in segs], dtype=float).reshape(-1, 2)
    wb = np.array([[s[2], s[3]] for s in segs], dtype=float).reshape(-1, 2)
    lox, hix = sorted(box[:2])
    loy, hiy = sorted(box[2:])
    cells = merge_kernels.wall_cells(wa, wb, cell)
    out_a, out_b = np.empty_like(wa), np.empty_like(wb)
    k = merge_kernels.walls_in_box(cells, wa, wb, lox, loy, hix, hiy, out_a, out_b)
    got = [tuple(x) for x in np.hstack([out_a[:k], out_b[:k]]).tolist()]
    want = [tuple(x) for x, a, b in zip(np.hstack([wa, wb]).tolist(), wa, wb, strict=True)
            if min(a[0], b[0]) <= hix and max(a[0], b[0]) >= lox
            and min(a[1], b[1]) <= hiy and max(a[1], b[1]) >= loy]
    every = [tuple(x) for x in np.hstack([wa, wb]).tolist()]
    for w in [*want, *got]:
        assert got.count(w) == every.count(w)


@settings(max_examples=examples(60))
@given(st.integers(0, 50), st.integers(0, 2**32 - 1), st.floats(0.3, 1.5),
       st.sampled_from([0.0, 0.5, 1.0, 3.0]))
def test_merge_checks_near_answer_as_on_all_the_walls_given(seed: int, draw: int,
                                                            radius: float,
                                                            cell: float) -> None:
    """The checks that scan only the walls of the cells near the construction answer as
    the checks on every wall given, the local walls of a configuration near it (without
    cells, ``cell = 0``, they scan them all)."""
    world, rng, q, psi, lam, alpha = _construction(seed, draw)
    local = _LocalWalls(world, q + rng.uniform(-2.0, 2.0, 2), 6.0)
    cells = merge_kernels.wall_cells(local.a, local.b, cell)
    buf_a, buf_b = np.empty_like(local.a), np.empty_like(local.b)
    args = (float(q[0]), float(q[1]), psi, lam, radius, alpha)
    want = merge_kernels.merge_checks(*args, local.a, local.b, local.px, local.py,
                                      local.cover, LIMITS.r0, 1e-9)
    got = merge_kernels.merge_checks_near(cells, *args, local.a, local.b, local.px,
                                          local.py, local.cover, LIMITS.r0, 1e-9, buf_a,
                                          buf_b)
    assert got == want


@settings(max_examples=examples(40))
@given(st.integers(0, 50), st.integers(0, 2**32 - 1), st.floats(0.3, 1.5),
       st.floats(0.0, 8.0))
def test_a_rows_walls_are_every_wall_within_its_disc(seed: int, draw: int, r: float,
                                                     length: float) -> None:
    """The walls a triple's questions are asked on are every wall of the world within
    their disc (or the local walls themselves, where the disc leaves their cover), and
    the disc holds the arc's circle and the spine."""
    world = _office(seed)
    rng = np.random.default_rng(draw)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    p = lo + rng.random(2) * (hi - lo)
    local = _LocalWalls(world, p, float(rng.uniform(3.0, 15.0)))
    c = p + rng.uniform(-3.0, 3.0, 2)
    e0 = p + rng.uniform(-6.0, 6.0, 2)
    phi = float(rng.uniform(-math.pi, math.pi))
    u = np.array([math.cos(phi), math.sin(phi)])
    t_lo = float(rng.uniform(0.0, length))
    buf_a, buf_b = np.empty_like(local.a), np.empty_like(local.b)
    cells = merge_kernels.wall_cells(local.a, local.b, merge_kernels.WALL_CELL)
    ra, rb, mx, my, rho = merge_kernels._row_walls(
        cells, local.a, local.b, local.px, local.py, local.cover, r, float(c[0]),
        float(c[1]), float(e0[0]), float(e0[1]), float(u[0]), float(u[1]), t_lo, length,
        buf_a, buf_b)
    if rho == local.cover:
        assert np.array_equal(ra, local.a) and (mx, my) == (local.px, local.py)
        return
    assert math.hypot(mx - local.px, my - local.py) + rho <= local.cover
    m = np.array([mx, my])
    for point in (c, e0 + t_lo * u, e0 + length * u):
        assert float(np.hypot(*(point - m))) <= rho
    assert float(np.hypot(*(c - m))) + r <= rho + 1e-9
    near = point_segment_distance(m, world.walls.a, world.walls.b) <= rho
    given_walls = {tuple(x) for x in np.hstack([ra, rb]).tolist()}
    for a, b in zip(world.walls.a[near], world.walls.b[near], strict=True):
        assert (*a.tolist(), *b.tolist()) in given_walls


@settings(max_examples=examples(300))
@given(coord, coord, st.sampled_from([1.0, -1.0]), st.sampled_from([1.0, -1.0]),
       st.floats(0.0, 2.0), st.floats(-math.pi, math.pi), coord, coord,
       st.floats(0.0, 12.0), st.floats(0.05, 1.5), st.floats(0.05, 1.5))
def test_feasible_window_holds_every_feasible_deflection(
        cx: float, cy: float, mode: float, sigma: float, t_lo: float, phi: float, ex: float,
        ey: float, length: float, lo: float, width: float) -> None:
    """Every alpha whose construction (:func:`merge_kernels.merge_point`, departure unbounded)
    has a line of length >= 0 and S1 on the spine lies in the closed-form window (to
    1e-3 rad, well inside the scan's padding), and an empty window has none."""
    r = 0.75
    hi = min(lo + width, math.pi - 1e-6)
    assume(lo < hi)
    u = (math.cos(phi), math.sin(phi))
    nrm = (-u[1], u[0])
    w_lo, w_hi = merge_kernels.feasible_window(r, cx, cy, mode, sigma, t_lo, ex, ey, u[0], u[1],
                                         nrm[0], nrm[1], length, lo, hi)
    pad = 1e-3
    for alpha in np.linspace(lo, hi, 2001):
        ok = merge_kernels.merge_point(r, cx, cy, mode, 1.0, 0.0, 7.0, sigma, t_lo, phi, ex, ey,
                                 u[0], u[1], nrm[0], nrm[1], length, float(alpha))[6]
        if ok:
            assert w_lo <= w_hi, f"alpha {alpha} is feasible, the window is empty"
            assert w_lo - pad <= alpha <= w_hi + pad, (alpha, w_lo, w_hi)
    assert merge_kernels._WINDOW_PAD * math.radians(0.5) > 10 * pad


@settings(max_examples=examples(10))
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


@settings(max_examples=examples(20))
@given(st.integers(0, 3), st.integers(0, 10_000), st.lists(st.floats(0.0, 40.0), min_size=1,
                                                           max_size=4))
def test_a_grown_cover_holds_every_wall_within_it_nearest_first(seed: int, draw: int,
                                                                 reaches: list[float]) -> None:
    """As :meth:`Maneuvers.reach` grows the walls near ``p`` (each cover a prefix of the
    walls sorted once by distance), they are the walls a fresh fetch over the same cover
    gives, in the same order: every wall within the cover, nearest first."""
    world = _office(seed)
    rng = np.random.default_rng(draw)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    p = lo + rng.random(2) * (hi - lo)
    man = Maneuvers(Pose(float(p[0]), float(p[1]), 0.0), world, LIMITS)
    for reach in reaches:
        man.reach(reach)
        local = man.local
        fresh = _LocalWalls(world, p, local.cover)
        assert np.array_equal(local.a, fresh.a) and np.array_equal(local.b, fresh.b)
        d = point_segment_distance(p, local.a, local.b)
        assert bool(np.all(np.diff(d) >= 0.0)) and bool(np.all(d <= local.cover))
        assert int(np.sum(point_segment_distance(p, world.walls.a, world.walls.b)
                          <= local.cover)) == local.a.shape[0]
