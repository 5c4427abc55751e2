"""The compiled range model equals the scalar model on ``World.ray_cast``, bit for bit."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import yamabico11_sonars
from planner.geometry import Pose
from planner.world import World, load_map
from tests.budget import examples
from yamabico.estimation import RangePrediction, SonarCorrector

MOUNTS = yamabico11_sonars()
_NO_JACOBIAN = (0.0, 0.0, 0.0)


def box(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


# An obstacle whose corners and a wall broken by a narrow slot give every reason.
ROOM = World.from_polygons(
    [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (3.1, 4.0), (3.1, 4.2), (3.0, 4.2), (3.0, 4.0),
     (0.0, 4.0)],
    [box(2.6, 1.2, 3.2, 1.8)],
)


def reference(c: SonarCorrector, pose: Pose) -> tuple[RangePrediction, ...]:
    """The range model in Python on ``World.ray_cast``: what ``predict_ranges`` computed
    before the model had a kernel."""
    walls = c.world.walls
    nx, ny = walls.normal[:, 0].tolist(), walls.normal[:, 1].tolist()
    ax, ay = walls.a[:, 0].tolist(), walls.a[:, 1].tolist()
    bx, by = walls.b[:, 0].tolist(), walls.b[:, 1].tolist()
    b = c.beam_half_width
    offsets = [0.0, -b, b] if b > 0.0 else [0.0]
    mounts = [(float(m.x), float(m.y), float(m.theta)) for m in c.mounts]
    x, y, th = float(pose.x), float(pose.y), float(pose.theta)
    co, si = math.cos(th), math.sin(th)
    p_l = [[x + co * mx - si * my, y + si * mx + co * my] for mx, my, _ in mounts]
    dp_l = [[-si * mx - co * my, co * mx - si * my] for mx, my, _ in mounts]
    phi_l = [th + mt for _, _, mt in mounts]
    k = len(offsets)
    hits = c.world.ray_cast(np.array([q for q in p_l for _ in offsets]),
                            np.array([f + o for f in phi_l for o in offsets]), c._cast_range)
    hit_l, wall_l = hits.hit.tolist(), hits.wall.tolist()
    out = []
    nan = math.nan
    for i in range(len(mounts)):
        p, dp, phi = p_l[i], dp_l[i], phi_l[i]
        wall = wall_l[i * k:(i + 1) * k]
        w = wall[0]
        if not all(hit_l[i * k:(i + 1) * k]):
            out.append(RangePrediction(i, nan, _NO_JACOBIAN, w, nan, "no wall in reach"))
            continue
        n0, n1, a0, a1 = nx[w], ny[w], ax[w], ay[w]
        h = n0 * (p[0] - a0) + n1 * (p[1] - a1)
        u0, u1 = math.cos(phi), math.sin(phi)
        g_axis = -(n0 * u0 + n1 * u1)
        if h <= 0.0 or g_axis <= 0.0:
            out.append(RangePrediction(i, nan, _NO_JACOBIAN, w, nan, "sensor behind the wall"))
            continue
        inc = math.acos(min(1.0, g_axis))
        tol = 1e-9 * max(1.0, h)
        if k > 1 and not all(nx[j] * n0 + ny[j] * n1 > 1.0 - 1e-9
                             and abs((ax[j] - a0) * n0 + (ay[j] - a1) * n1) <= tol
                             for j in wall[1:]):
            out.append(RangePrediction(i, nan, _NO_JACOBIAN, w, inc, "beam spans several walls"))
            continue
        turn = min(inc, b)
        phi_e = phi + math.copysign(turn, u1 * n0 - u0 * n1)
        e0, e1 = math.cos(phi_e), math.sin(phi_e)
        g = -(n0 * e0 + n1 * e1)
        r = h / g
        qx, qy = p[0] + r * e0, p[1] + r * e1

        def on(j: int, qx: float = qx, qy: float = qy) -> bool:
            ex, ey = bx[j] - ax[j], by[j] - ay[j]
            t = ((qx - ax[j]) * ex + (qy - ay[j]) * ey) / (ex * ex + ey * ey)
            return -1e-9 <= t <= 1.0 + 1e-9

        if k > 1 and not any(on(j) for j in wall):
            out.append(RangePrediction(i, r, _NO_JACOBIAN, w, inc,
                                       "beam meets a gap in the wall"))
        elif inc > c.max_incidence:
            out.append(RangePrediction(i, r, _NO_JACOBIAN, w, inc,
                                       "incidence above max_incidence"))
        elif not c.w_min <= r <= c.w_max:
            out.append(RangePrediction(i, r, _NO_JACOBIAN, w, inc,
                                       "expected range outside [w_min, w_max]"))
        else:
            dr0, dr1 = n0 / g, n1 / g
            dr_dphi = h * (n0 * -e1 + n1 * e0) / (g * g)
            out.append(RangePrediction(
                i, r, (dr0, dr1, dr0 * dp[0] + dr1 * dp[1] + dr_dphi), w, inc, None))
    return tuple(out)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def assert_identical(got: tuple[RangePrediction, ...], ref: tuple[RangePrediction, ...]) -> None:
    assert len(got) == len(ref)
    for g, r in zip(got, ref, strict=True):
        assert (g.index, g.wall, g.reason, g.jacobian) == (r.index, r.wall, r.reason,
                                                           r.jacobian), (g, r)
        assert _same(g.range, r.range) and _same(g.incidence, r.incidence), (g, r)


@settings(max_examples=examples(200))
@given(x=st.floats(0.3, 5.7), y=st.floats(0.3, 4.1), theta=st.floats(-7.0, 7.0),
       beam_deg=st.sampled_from([0.0, 2.0, 7.5, 15.0, 30.0]),
       incidence_deg=st.floats(0.0, 79.0), w_max=st.floats(0.6, 3.0))
def test_predictions_equal_the_scalar_model_bit_for_bit(
    x: float, y: float, theta: float, beam_deg: float, incidence_deg: float, w_max: float
) -> None:
    c = SonarCorrector(ROOM, MOUNTS, w_min=0.3, w_max=w_max,
                       beam_half_width=math.radians(beam_deg),
                       max_incidence=math.radians(incidence_deg))
    pose = Pose(x, y, theta)
    assert_identical(c.predict_ranges(pose), reference(c, pose))


def test_every_reason_occurs_in_the_room() -> None:
    # The property above compares every branch of the model only if the room reaches each.
    rng = np.random.default_rng(5)
    c = SonarCorrector(ROOM, MOUNTS, w_min=0.3, w_max=2.0)
    reasons = set()
    for _ in range(3000):
        pose = Pose(float(rng.uniform(0.3, 5.7)), float(rng.uniform(0.3, 4.1)),
                    float(rng.uniform(-math.pi, math.pi)))
        reasons |= {p.reason for p in c.predict_ranges(pose)}
    assert reasons == {None, "no wall in reach", "sensor behind the wall",
                       "beam spans several walls", "beam meets a gap in the wall",
                       "incidence above max_incidence", "expected range outside [w_min, w_max]"}


def test_predictions_on_the_office_equal_the_scalar_model() -> None:
    world = World(load_map("office"))
    c = SonarCorrector(world, MOUNTS, w_min=0.4, w_max=1.6)
    rng = np.random.default_rng(11)
    b = world.bounds
    checked = 0
    while checked < 300:
        x, y = float(rng.uniform(b.xmin, b.xmax)), float(rng.uniform(b.ymin, b.ymax))
        if not world.contains(np.array([x, y])) or world.distance(np.array([x, y])) < 0.3:
            continue
        pose = Pose(x, y, float(rng.uniform(-4.0, 4.0)))
        assert_identical(c.predict_ranges(pose), reference(c, pose))
        checked += 1
