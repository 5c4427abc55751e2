"""The query planner (thesis VI.F, VII, VIII.D): assembled plans, optimality, reasons.

Most of the time here is Procedure End Portions (seconds per query on these maps), so the
query counts are small; the seeded batch is the success-rate evidence, hypothesis adds a
few more random queries for the validation property.
"""

from __future__ import annotations

import heapq
import itertools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, example, given, note, settings
from hypothesis import strategies as st

from planner import parallel
from planner.config import LimitsSection, PlannerSection, RobotConfig, load_config
from planner.curves import Path, r_min_circle, validate
from planner.endportions import Entry
from planner.errors import InvariantError
from planner.geometry import Pose, wrap_angle
from planner.query import (
    CostModel,
    NetEnd,
    NoPathError,
    NoPathReason,
    QueryPlanner,
    QueryResult,
    check_plan_json,
    edge_costs,
)
from planner.query.bridges import dead_ends
from planner.roadmaps import DirectedSpine, EdgeKind, SmoothNet, build_smooth_net
from planner.roadmaps import directed_pose as directed_pose_on
from planner.world import MapWarning, OfficeLayout, Rect, World, load_map, synthetic_office_layout
from planner.world.office import office_layout
from tests.budget import examples

CFG = load_config(None)
LIMITS = CFG.limits()
R_MIN = r_min_circle(LIMITS.kappa_max)
#: Seeded room-to-room queries per generated office in the success-rate batch.
BATCH_PER_MAP = 10
MAP_SEEDS = (1, 2)


@dataclass(frozen=True)
class Office:
    layout: OfficeLayout
    world: World
    net: SmoothNet
    planner: QueryPlanner


def _office(n_rooms: int, seed: int) -> Office:
    layout = synthetic_office_layout(n_rooms, seed=seed)
    world = World(layout.to_map())
    net = build_smooth_net(world, CFG)
    return Office(layout, world, net, QueryPlanner(world, net, CFG))


@pytest.fixture(scope="module")
def offices() -> list[Office]:
    return [_office(3, seed) for seed in MAP_SEEDS]


def _clear_pose(world: World, rng: np.random.Generator, box: Rect) -> Pose | None:
    pts = np.column_stack([rng.uniform(box.x0, box.x1, 256), rng.uniform(box.y0, box.y1, 256)])
    ok = np.flatnonzero(world.is_clear(pts, R_MIN))
    if ok.size == 0:
        return None
    x, y = pts[ok[0]]
    return Pose(float(x), float(y), float(rng.uniform(-math.pi, math.pi)))


def room_queries(office: Office, n: int, seed: int) -> list[tuple[Pose, Pose]]:
    """``n`` seeded queries between two different rooms, S and G ``R_MIN`` clear."""
    rng = np.random.default_rng(seed)
    rooms = office.layout.rooms
    out: list[tuple[Pose, Pose]] = []
    while len(out) < n:
        i, j = rng.choice(len(rooms), size=2, replace=False)
        s = _clear_pose(office.world, rng, rooms[int(i)].interior)
        g = _clear_pose(office.world, rng, rooms[int(j)].interior)
        if s is not None and g is not None:
            out.append((s, g))
    return out


def _pose_gap(a: Pose, b: Pose) -> tuple[float, float]:
    return a.distance_to(b), abs(wrap_angle(a.theta - b.theta))


def _assert_good_path(office: Office, path: Path, start: Pose, goal: Pose, *,
                      bridged: bool = False) -> None:
    """Valid, from ``start`` to ``goal``, with one forward smooth piece (with ``bridged``:
    at least one, every one forward)."""
    assert [str(v) for v in validate(path, office.world, LIMITS)] == []
    for want, got in ((start, path.start), (goal, path.end)):
        dp, dt = _pose_gap(want, got)
        assert dp <= 1e-6 and dt <= 1e-6
    smooth = [p for p in path.pieces if p.smooth]
    assert smooth and all(p.direction == 1 for p in smooth)
    assert bridged or len(smooth) == 1


# --- cost models --------------------------------------------------------------------------


def test_cost_model_arguments() -> None:
    assert CostModel.length() == CostModel("length", 1.0, 1.0, 0.0, 0.0)
    model = CostModel.sonar(1.0, 3.0, turn_penalty=2.0, reversal_penalty=4.0)
    assert model.c_min == 1.0
    with pytest.raises(ValueError):
        CostModel.sonar(2.0, 1.0)  # c2 < c1
    with pytest.raises(ValueError):
        CostModel.sonar(0.0, 1.0)
    with pytest.raises(ValueError):
        CostModel.length(reversal_penalty=-1.0)


def test_edge_costs_follow_8_6(offices: list[Office]) -> None:
    net = offices[0].net
    model = CostModel.sonar(1.0, 3.0, turn_penalty=0.5)
    cost = edge_costs(net, model)
    run = net.edge_kind == EdgeKind.RUN
    turn = net.edge_kind == EdgeKind.TURN
    length = net.edge_length
    covered = net.edge_sonar[run] * length[run]
    assert np.allclose(cost[run], 1.0 * covered + 3.0 * (length[run] - covered))
    assert np.allclose(cost[turn], 3.0 * length[turn] + 0.5)
    assert np.all(cost[net.edge_kind == EdgeKind.EXIT] == 0.0)
    # Some runs follow walls in sonar range: the sonar model must see them.
    assert np.any(net.edge_sonar[run] > 0.5)
    assert np.allclose(edge_costs(net, CostModel.length()), length)
    # Cached per model: the planner gives back the same list.
    planner = offices[0].planner
    assert planner.edge_costs(model) is planner.edge_costs(model)
    assert planner.cost_model("sonar") == CostModel.sonar(
        CFG.cost.c1, CFG.cost.c2, turn_penalty=CFG.cost.turn_penalty,
        reversal_penalty=CFG.cost.reversal_penalty, stop_penalty=CFG.cost.stop_penalty,
    )
    # Without a cost the config's [cost] model: sonar by default.
    assert CFG.cost.model == "sonar"
    assert planner.cost_model(None) == planner.cost_model("sonar")
    with pytest.raises(ValueError):
        planner.cost_model("time")


# --- generated offices ----------------------------------------------------------------------


def test_seeded_batch_validates_and_mostly_succeeds(offices: list[Office]) -> None:
    ok = total = 0
    failures = []
    for k, office in enumerate(offices):
        for start, goal in room_queries(office, BATCH_PER_MAP, seed=100 + k):
            total += 1
            plan = office.planner.plan(start, goal, cost="length")
            if plan.status != "ok":
                failures.append(plan.reason)
                continue
            ok += 1
            assert plan.path is not None and plan.cost is not None
            _assert_good_path(office, plan.path, start, goal)
            # The length model's cost is the path's length.
            assert plan.cost == pytest.approx(plan.path.length, rel=1e-9, abs=1e-9)
            assert check_plan_json(plan.to_json()) == []
    rate = ok / total
    print(f"query planner success rate: {ok}/{total} = {rate:.0%}; failures: {failures}")
    assert rate >= 0.9


@st.composite
def office_queries(draw: st.DrawFn) -> tuple[int, int, int, tuple[float, ...], str]:
    m = draw(st.sampled_from(range(len(MAP_SEEDS))))
    i = draw(st.integers(0, 2))
    j = draw(st.integers(0, 1))
    unit = st.floats(0.0, 1.0, allow_nan=False)
    angle = st.floats(-math.pi, math.pi, allow_nan=False)
    coords = (draw(unit), draw(unit), draw(angle), draw(unit), draw(unit), draw(angle))
    return m, i, (i + 1 + j) % 3, coords, draw(st.sampled_from(["length", "sonar"]))


@settings(max_examples=examples(3))
@given(office_queries())
def test_every_returned_path_validates(
    offices: list[Office], q: tuple[int, int, int, tuple[float, ...], str]
) -> None:
    m, i, j, (u0, v0, a0, u1, v1, a1), cost = q
    office = offices[m]
    rooms = office.layout.rooms
    ri, rj = rooms[i].interior, rooms[j].interior
    start = Pose(ri.x0 + u0 * ri.width, ri.y0 + v0 * ri.height, a0)
    goal = Pose(rj.x0 + u1 * rj.width, rj.y0 + v1 * rj.height, a1)
    clear = office.world.is_clear(np.array([[start.x, start.y], [goal.x, goal.y]]), R_MIN)
    if not clear.all():
        # Outside the property's domain; the planner must still answer with a reason.
        plan = office.planner.plan(start, goal, cost=cost)
        assert plan.status == "ok" or plan.reason
        return
    try:
        res = office.planner.query(start, goal, cost=cost)
    except NoPathError as exc:
        assert isinstance(exc.reason, NoPathReason) and exc.detail
        return
    _assert_good_path(office, res.path, start, goal)
    model = res.model
    # c(p) lies in [c1, c2]; penalties only add.
    turns = 0
    if res.search is not None:
        turns = sum(1 for e in res.search.edges if office.net.edge_kind[e] == EdgeKind.TURN)
    penalties = model.reversal_penalty * res.path.reversals + model.turn_penalty * turns
    assert res.cost >= model.c1 * res.path.length - 1e-9
    assert res.cost <= model.c2 * res.path.length + penalties + 1e-9


@settings(max_examples=examples(4))
@given(st.integers(0, 10_000), st.booleans(), st.floats(0.0, 1.0), st.booleans())
def test_start_and_goal_on_spines_start_and_end_the_smooth_piece(
    offices: list[Office], k: int, forward: bool, u: float, at_goal: bool
) -> None:
    # A pose exactly on a directed spine of the net needs no maneuver: the search gets a
    # way onto (off) the net right there, with only the short lead-in's cost.
    office = offices[k % len(offices)]
    spines = office.net.spine_net.spines
    sp = spines[k % len(spines)]
    on = directed_pose_on(sp, forward, 2e-3 + u * (sp.length - 4e-3))
    room = office.layout.rooms[k % len(office.layout.rooms)].interior
    other = Pose(room.x0 + 0.5 * room.width, room.y0 + 0.5 * room.height, 0.3)
    start, goal = (other, on) if at_goal else (on, other)
    try:
        res = office.planner.query(start, goal, cost="length")
    except NoPathError as exc:
        assert exc.reason is NoPathReason.DISCONNECTED, exc
        return
    _assert_good_path(office, res.path, start, goal)
    ds = DirectedSpine(sp.index, forward)
    ends = res.targets if at_goal else res.sources
    direct = [e for e in ends if e.ds == ds and not e.pieces and not e.reversed]
    assert direct, "no way onto the net at the pose on the spine"
    assert min(e.cost for e in direct) == pytest.approx(1e-3)  # the lead-in, length cost


@pytest.mark.parametrize("cost", ["length", "sonar"])
def test_prepared_landmarks_change_the_work_not_the_answer(offices: list[Office],
                                                          cost: str) -> None:
    office = offices[0]
    plain = QueryPlanner(office.world, office.net, CFG)
    prepared = QueryPlanner(office.world, office.net, CFG)
    model = prepared.prepare(cost)
    assert model in prepared._landmarks and not plain._landmarks
    rooms = office.layout.rooms
    for i, j in ((0, 1), (1, 2), (2, 0)):
        ri, rj = rooms[i].interior, rooms[j].interior
        start = Pose(ri.x0 + 0.5 * ri.width, ri.y0 + 0.5 * ri.height, 0.2)
        goal = Pose(rj.x0 + 0.5 * rj.width, rj.y0 + 0.5 * rj.height, -1.0)
        a = plain.query(start, goal, cost=cost)
        b = prepared.query(start, goal, cost=cost)
        assert b.cost == pytest.approx(a.cost, rel=1e-12, abs=1e-9)
        assert not plain._landmarks  # a one-off planner never builds them
        if a.search is not None and b.search is not None:
            assert b.search.expanded <= a.search.expanded


def _facing_wall(room: Rect, side: int, along: float, gap: float, tilt: float) -> Pose:
    """A pose ``gap`` [m] inside a room's side (0 west, 1 east, 2 south, 3 north), facing it."""
    x = room.x0 + along * room.width
    y = room.y0 + along * room.height
    if side == 0:
        return Pose(room.x0 + gap, y, math.pi + tilt)
    if side == 1:
        return Pose(room.x1 - gap, y, tilt)
    if side == 2:
        return Pose(x, room.y0 + gap, -math.pi / 2 + tilt)
    return Pose(x, room.y1 - gap, math.pi / 2 + tilt)


@settings(max_examples=examples(12))
@given(st.integers(0, 1), st.integers(0, 2), st.integers(1, 2),
       st.tuples(st.integers(0, 3), st.floats(0.1, 0.9), st.floats(0.27, 0.6),
                 st.floats(-0.3, 0.3)),
       st.tuples(st.integers(0, 3), st.floats(0.1, 0.9), st.floats(0.27, 0.6),
                 st.floats(-0.3, 0.3)))
def test_without_maneuvers_reversed_ends_still_validate(
    offices: list[Office], m: int, i: int, dj: int,
    s_at: tuple[int, float, float, float], g_at: tuple[int, float, float, float],
) -> None:
    # k = 0 and S facing a wall close by (G with its back to one): the reversed-start
    # refinement (VI.F) carries such queries, often at both ends at once.
    office = offices[m]
    planner = QueryPlanner(office.world, office.net,
                           RobotConfig(planner=PlannerSection(max_maneuvers=0)))
    rooms = office.layout.rooms
    start = _facing_wall(rooms[i].interior, *s_at)
    g = _facing_wall(rooms[(i + dj) % 3].interior, *g_at)
    goal = Pose(g.x, g.y, wrap_angle(g.theta + math.pi))
    try:
        res = planner.query(start, goal)
    except NoPathError as exc:
        assert isinstance(exc.reason, NoPathReason) and exc.detail
        return
    # Without maneuvers the net may be cut for these ends (a dead end beside a room's
    # spines, say); a bridged path has a smooth piece per leg.
    _assert_good_path(office, res.path, start, goal, bridged=True)
    assert next(p for p in res.path.pieces if p.smooth).length > 0.0


# --- optimality over the same candidates ------------------------------------------------------


def _dijkstra(net: SmoothNet, cost: np.ndarray, source: int) -> dict[int, float]:
    dist = {source: 0.0}
    heap = [(0.0, source)]
    done: set[int] = set()
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        done.add(u)
        for e in range(int(net.edge_start[u]), int(net.edge_start[u + 1])):
            v = int(net.edge_dst[e])
            nd = d + float(cost[e])
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                heapq.heappush(heap, (nd, v))
    return dist


def _run(net: SmoothNet, model: CostModel, ds: DirectedSpine, t0: float, t1: float) -> float:
    covered = net.sonar_length(ds, t0, t1)
    return model.c1 * covered + model.c2 * (t1 - t0 - covered)


def brute_force_cost(net: SmoothNet, res: QueryResult) -> float:
    """min over (source, target) of the source's cost, a plain Dijkstra, the target's cost."""
    model = res.model
    cost = np.zeros(net.n_edges)
    for e in range(net.n_edges):
        kind, length = net.edge_kind[e], float(net.edge_length[e])
        if kind == EdgeKind.RUN:
            cov = float(net.edge_sonar[e]) * length
            cost[e] = model.c1 * cov + model.c2 * (length - cov)
        elif kind == EdgeKind.TURN:
            cost[e] = model.c2 * length + model.turn_penalty
    best = math.inf
    for s in res.sources:
        nodes, pos = net.waypoints(s.ds)
        after = [k for k in range(len(pos)) if pos[k] >= s.t - 1e-9]
        dist: dict[int, float] = {}
        extra = 0.0
        if after:
            k = after[0]
            extra = _run(net, model, s.ds, s.t, max(float(pos[k]), s.t))
            dist = _dijkstra(net, cost, int(nodes[k]))
        for g in res.targets:
            if g.ds == s.ds and g.t >= s.t - 1e-9 and (g.t - s.t > 1e-9 or s.lead or g.lead):
                best = min(best, s.cost + _run(net, model, s.ds, s.t, max(g.t, s.t)) + g.cost)
            gnodes, gpos = net.waypoints(g.ds)
            before = [k for k in range(len(gpos)) if gpos[k] <= g.t + 1e-9]
            if before and dist:
                k = before[-1]
                d = dist.get(int(gnodes[k]), math.inf)
                tail = _run(net, model, g.ds, min(float(gpos[k]), g.t), g.t)
                best = min(best, s.cost + extra + d + tail + g.cost)
    return best


def _end_cost(model: CostModel, end: NetEnd, source: bool) -> float:
    """Cost of a forward end: c2 per metre of end pieces and lead, a penalty per cusp and
    per other stop between pieces."""
    length = sum(p.length for p in end.pieces) + sum(seg.length for seg in end.lead)
    dirs = [p.direction for p in end.pieces]
    dirs = [*dirs, 1] if source else [1, *dirs]
    cusps = sum(1 for a, b in itertools.pairwise(dirs) if a != b)
    stops = sum(1 for a, b in itertools.pairwise(dirs) if a == b)
    return model.c2 * length + model.reversal_penalty * cusps + model.stop_penalty * stops


def test_planner_threads_change_the_time_not_the_path(offices: list[Office]) -> None:
    import numba


    office = offices[0]
    one = QueryPlanner(office.world, office.net,
                       RobotConfig(planner=PlannerSection(threads=1)))
    assert one.threads == 1
    before = numba.get_num_threads()
    for start, goal in room_queries(office, 2, seed=43):
        want = office.planner.query(start, goal)
        got = one.query(start, goal)
        assert got.cost == want.cost and got.path == want.path
        assert numba.get_num_threads() == before  # the planning thread's count is restored
    with pytest.raises(ValueError, match="threads must be >= 0"), parallel.threads(-1):
        pass


def test_only_the_chosen_ends_are_assembled(offices: list[Office]) -> None:
    office = offices[0]
    results = [office.planner.query(start, goal)
               for start, goal in room_queries(office, 3, seed=31)]
    # A path that needs no net (a direct join, docs/query.md "Near goals") assembles no end.
    through_net = [res for res in results if res.search is not None]
    assert through_net
    for res in through_net:
        ends = (*res.sources, *res.targets)
        built = [e for e in ends if "_built" in vars(e)]
        assert len(ends) > 2 and len(built) == 2, (len(ends), built)
        # The search's costs and lead flags are those of the assembled pieces.
        for e in ends:
            assert bool(e.lead) == e.has_lead
            if not e.reversed:
                assert e.cost == pytest.approx(_end_cost(res.model, e, e in res.sources),
                                               rel=1e-12)


def test_reversed_end_costs_are_those_of_their_flipped_pieces(offices: list[Office]) -> None:
    """A reversed end's cost (from its entry: length and directions, the robot turned
    around) is c2 per metre plus the cusps of the flipped pieces it assembles."""
    import planner.query.planner as query_mod

    office = offices[0]
    planner = office.planner
    model = CostModel.sonar(1.0, 1.5, reversal_penalty=2.0)
    ends = query_mod._Ends()
    checked = 0
    for start, goal in room_queries(office, 3, seed=41):
        planner._add_sources(ends, model, planner._reversed_start(start, False).merge_entries,
                             reverse=True)
        planner._add_targets(ends, model, planner._reversed_goal(goal, False).diverge_entries,
                             reverse=True)
    for e, source in [(e, True) for e in ends.sources] + [(e, False) for e in ends.targets]:
        assert e.reversed and not e.lead and not e.has_lead
        if e.backing > 0.0:
            continue  # plus the run along the spine, which the search's tests cover
        dirs = [p.direction for p in e.pieces]
        dirs = [*dirs, 1] if source else [1, *dirs]
        cusps = sum(1 for a, b in itertools.pairwise(dirs) if a != b)
        want = model.c2 * sum(p.length for p in e.pieces) + model.reversal_penalty * cusps
        assert e.cost == pytest.approx(want, rel=1e-12)
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize("cost", ["length", "sonar"])
def test_cost_equals_brute_force_over_the_same_candidates(
    offices: list[Office], cost: str
) -> None:
    office = offices[0]
    start, goal = room_queries(office, 1, seed=7 if cost == "length" else 8)[0]
    res = office.planner.query(start, goal, cost=cost)
    assert len(res.sources) >= 1 and len(res.targets) >= 1
    for s in res.sources:
        if not s.reversed:
            assert s.cost == pytest.approx(_end_cost(res.model, s, True), rel=1e-12)
    for g in res.targets:
        if not g.reversed:
            assert g.cost == pytest.approx(_end_cost(res.model, g, False), rel=1e-12)
    assert res.cost == pytest.approx(brute_force_cost(office.net, res), rel=1e-9, abs=1e-9)
    _assert_good_path(office, res.path, start, goal)
    # The final check is what stands between a bug and a returned path.
    office.planner._check_path(res.path, start, goal)
    moved = Pose(goal.x + 1e-3, goal.y, goal.theta)
    with pytest.raises(InvariantError):
        office.planner._check_path(res.path, start, moved)


# --- the bundled office: reversing out of the start room, into the goal room ---------------------


@pytest.fixture(scope="module")
def bundled() -> Office:
    layout = office_layout()
    world = World(load_map("office"))
    net = build_smooth_net(world, CFG)
    # The office's rooms are roomy: with k = 3 a three-point turn always finds a forward
    # merge. With k = 0 a start in the open plan's south-west nook facing the south wall
    # has only a merge onto the last centimetres of a spine, which leads nowhere, so the
    # robot has to back out of the nook (and, mirrored, back into it as a goal).
    cfg0 = RobotConfig(planner=PlannerSection(max_maneuvers=0))
    return Office(layout, world, net, QueryPlanner(world, net, cfg0))


NOOK = (0.75, 0.35)


def _far_room_pose(layout: OfficeLayout) -> Pose:
    room = next(r for r in layout.rooms if r.name == "office N3")
    return Pose(room.free_point.x, room.free_point.y, 0.0)


def test_office_start_must_reverse_out_of_its_room(bundled: Office) -> None:
    start = Pose(*NOOK, -math.pi / 2)
    goal = _far_room_pose(bundled.layout)
    res = bundled.planner.query(start, goal)
    _assert_good_path(bundled, res.path, start, goal)
    assert res.start_reversed
    k = next(i for i, p in enumerate(res.path.pieces) if p.smooth)
    dirs = [p.direction for p in res.path.pieces[: k + 1]]
    assert sum(1 for a, b in itertools.pairwise(dirs) if a != b) >= 1
    assert res.path.pieces[k - 1].direction == -1  # the robot backs onto the net


def test_office_goal_must_be_reached_reversing_in(bundled: Office) -> None:
    start = _far_room_pose(bundled.layout)
    goal = Pose(*NOOK, math.pi / 2)
    plan = bundled.planner.plan(start, goal)
    assert plan.status == "ok" and plan.path is not None
    _assert_good_path(bundled, plan.path, start, goal)
    k = next(i for i, p in enumerate(plan.path.pieces) if p.smooth)
    dirs = [p.direction for p in plan.path.pieces[k:]]
    assert sum(1 for a, b in itertools.pairwise(dirs) if a != b) >= 1
    assert plan.path.pieces[k + 1].direction == -1  # the robot backs off the net into G
    assert plan.reason is not None and "goal" in plan.reason


# --- no path: reasons ----------------------------------------------------------------------------


def test_start_or_goal_not_free(offices: list[Office]) -> None:
    office = offices[0]
    rooms = office.layout.rooms
    furniture = next(r.furniture[0] for r in rooms if r.furniture)
    inside = Pose(furniture.centre.x, furniture.centre.y, 0.0)
    free = Pose(rooms[0].free_point.x, rooms[0].free_point.y, 0.0)
    for start, goal, reason in (
        (inside, free, NoPathReason.START_NOT_FREE),
        (free, inside, NoPathReason.GOAL_NOT_FREE),
    ):
        with pytest.raises(NoPathError) as err:
            office.planner.path(start, goal)
        assert err.value.reason is reason
        plan = office.planner.plan(start, goal)
        assert plan.status == "no_path" and plan.reason is not None
        assert plan.reason.startswith(reason.value)


def test_start_within_r0_of_a_wall(offices: list[Office]) -> None:
    office = offices[0]
    room = office.layout.rooms[0]
    goal = Pose(office.layout.rooms[1].free_point.x, office.layout.rooms[1].free_point.y, 0.0)
    start = Pose(room.interior.x0 + 0.6 * LIMITS.r0, room.free_point.y, 0.0)
    assert office.world.contains(np.array([[start.x, start.y]]))[0]
    with pytest.raises(NoPathError) as err:
        office.planner.query(start, goal)
    assert err.value.reason is NoPathReason.START_TOO_CLOSE
    with pytest.raises(NoPathError) as err:
        office.planner.query(goal, start)
    assert err.value.reason is NoPathReason.GOAL_TOO_CLOSE


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def _planner(boundary: list[list[float]], obstacles: list[list[list[float]]],
             config: RobotConfig) -> QueryPlanner:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        world = World.from_polygons(boundary, obstacles, name="test")
    return QueryPlanner(world, build_smooth_net(world, config), config)


def test_goal_in_a_closed_room_is_disconnected() -> None:
    t = 0.12
    x0, y0, x1, y1 = 7.0, 1.0, 12.0, 7.0
    ring = [_rect(x0, y0, x1, y0 + t), _rect(x0, y1 - t, x1, y1), _rect(x0, y0, x0 + t, y1),
            _rect(x1 - t, y0, x1, y1)]
    planner = _planner(_rect(0.0, 0.0, 14.0, 8.0), ring, CFG)
    with pytest.raises(NoPathError) as err:
        planner.query(Pose(3.0, 4.0, 0.0), Pose(9.5, 4.0, math.pi / 2))
    assert err.value.reason is NoPathReason.DISCONNECTED


def test_k0_where_maneuvers_are_needed() -> None:
    # A bay 1.8 m wide and 3.5 m deep opening onto a room; the robot stands in it facing a
    # side wall: its four arcs turn it at most about 60 deg before they come within r0 of
    # the bay's walls, so no lead-in leaves the bay either way without maneuvers.
    boundary = _rect(0.0, 0.0, 10.0, 8.0)
    bay = [_rect(3.0, 0.0, 3.12, 3.5), _rect(4.92, 0.0, 5.04, 3.5)]
    start, goal = Pose(4.02, 1.2, 0.0), Pose(7.5, 5.5, 0.0)
    k0 = _planner(boundary, bay, RobotConfig(planner=PlannerSection(max_maneuvers=0)))
    with pytest.raises(NoPathError) as err:
        k0.query(start, goal)
    assert err.value.reason is NoPathReason.NO_MERGE
    assert "k = 0" in err.value.detail
    k3 = QueryPlanner(k0.world, k0.net, RobotConfig(planner=PlannerSection(max_maneuvers=3)))
    res = k3.query(start, goal)
    assert [str(v) for v in validate(res.path, k3.world, LIMITS)] == []
    assert res.path.reversals >= 1


def test_two_reversed_ends_at_one_junction_still_get_a_smooth_piece() -> None:
    # Found by the methods benchmark (office, nominal net, query 62): the start backs onto a
    # spine at a junction and the goal backs away from the same junction. The walk between
    # them (a run of length 0 between two waypoints at that point) gave a smooth piece
    # without segments, which the validator refused. The search now needs the smooth piece
    # to move; the answer is a path through a turn.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        world = World(load_map("office"))
    cfg = RobotConfig()
    planner = QueryPlanner(world, build_smooth_net(world, cfg, "nominal"), cfg)
    start = Pose(5.625621391930773, 6.42719072330293, 2.242175843205411)
    goal = Pose(2.5909825290789312, 17.0666705032799, 1.6573354419296127)
    # The sonar cost as the benchmark had it, without a penalty for stops that are not
    # cusps (which leads this query elsewhere).
    c = cfg.cost
    model = CostModel.sonar(c.c1, c.c2, reversal_penalty=c.reversal_penalty)
    res = planner.query(start, goal, cost=model)
    assert res.start_reversed and res.goal_reversed
    assert [str(v) for v in validate(res.path, world, cfg.limits())] == []
    smooth = next(p for p in res.path.pieces if p.smooth)
    assert smooth.length > 0.0
    assert res.search is not None and all(u < planner.net.n_nodes for u in res.search.nodes)


def test_a_refused_end_portion_is_planned_around_with_a_warning(
        offices: list[Office], monkeypatch: pytest.MonkeyPatch) -> None:
    """The query takes its end-portion candidates unvalidated (checked by construction) and
    validates the path it assembles. If that path breaks the validator because of a
    candidate, the query warns and plans again over validated candidates: it still
    returns a validated path."""
    import dataclasses

    import planner.query.planner as query_mod
    from planner.errors import PlannerWarning

    office = offices[0]
    start, goal = room_queries(office, 1, seed=7)[0]
    want = office.planner.path(start, goal)
    real = query_mod.end_portions
    calls: list[bool] = []

    def corrupt(*args: Any, validated: bool = True, **kw: Any) -> Any:
        calls.append(validated)
        res = real(*args, validated=validated, **kw)
        if validated:
            return res
        # Every unvalidated merge gets a 1 cm gap between its end pieces and its lead-in.
        bad = []
        for e in res.merge_entries:
            m = e.candidate
            first = m.lead_in[0]
            moved = dataclasses.replace(first, start=Pose(first.start.x + 0.01, first.start.y,
                                                          first.start.theta))
            broken = dataclasses.replace(m, lead_in=(moved, *m.lead_in[1:]))
            bad.append(Entry.of(broken))
        return dataclasses.replace(res, merge_entries=tuple(bad))

    monkeypatch.setattr(query_mod, "end_portions", corrupt)
    with pytest.warns(PlannerWarning, match="validated candidates"):
        got = office.planner.path(start, goal)
    _assert_good_path(office, got, start, goal)
    assert got.length == pytest.approx(want.length, rel=1e-9)
    assert calls[0] is False and True in calls


# --- non-stop from start to goal -------------------------------------------------------------

# A hall with a pillar: room everywhere for the departure and arrival spirals of a start or
# goal 2 m clear of every wall.
HALL = World.from_polygons([[0, 0], [20, 0], [20, 12], [0, 12]],
                           [[[8, 5], [12, 5], [12, 7], [8, 7]]], name="hall")
HALL_CLEARANCE = 2.0


@pytest.fixture(scope="module")
def hall() -> QueryPlanner:
    return QueryPlanner(HALL, build_smooth_net(HALL, CFG), CFG)


def _pose_close(a: Pose, b: Pose, tol: float = 1e-6) -> bool:
    return a.distance_to(b) <= tol and abs(wrap_angle(a.theta - b.theta)) <= tol


hall_poses = st.builds(Pose, st.floats(2.0, 18.0), st.floats(2.0, 10.0),
                       st.floats(-math.pi, math.pi))


@settings(max_examples=examples(10))
@given(hall_poses, hall_poses, st.sampled_from(["sonar", "length"]))
def test_a_robot_at_rest_drives_one_smooth_piece_to_the_goal(
    hall: QueryPlanner, start: Pose, goal: Pose, cost: str
) -> None:
    """At rest at S (curvature 0, a spiral's end) the robot leaves on the smooth piece's
    first spiral, and arrives at G on its last: the path never stops without reversing,
    and without a reversal it is one smooth piece from S to G. (A reversal is there only
    where the cost prefers it: backing up a little before a short join into G may cost
    less than a loop forward, even with the sonar cost's reversal penalty.)"""
    pts = np.array([[start.x, start.y], [goal.x, goal.y]])
    assume(bool(np.all(HALL.distance(pts) >= HALL_CLEARANCE)))
    res = hall.query(start, goal, cost=cost)
    assert [str(v) for v in validate(res.path, HALL, LIMITS)] == []
    assert res.path.non_cusp_stops == 0
    if res.path.reversals:
        assert len(res.path.pieces) == res.path.reversals + 1
        return
    (piece,) = res.path.pieces
    assert piece.smooth and piece.direction == 1
    assert _pose_close(piece.start, start) and _pose_close(piece.end, goal)


# --- no fixed reach ----------------------------------------------------------------------------

BIG_HALL = World.from_polygons([[0, 0], [60, 0], [60, 60], [0, 60]], name="big hall")


def test_a_start_in_the_middle_of_a_hall_larger_than_any_radius() -> None:
    """Every spine of a 60 x 60 m hall runs along its walls, 29 m from its middle: beyond
    the end portions' old reach, which left such a start without a path."""
    from planner.endportions import default_radius

    planner = QueryPlanner(BIG_HALL, build_smooth_net(BIG_HALL, CFG), CFG)
    start, goal = Pose(30.0, 30.0, 0.7), Pose(4.0, 50.0, math.pi / 2)
    spines = planner.spines
    nearest = min(float(np.hypot(*(np.array([start.x, start.y]) - _closest(sp, start))))
                  for sp in spines)
    assert nearest > default_radius(LIMITS, CFG.planner.max_maneuvers)
    for prepared in (False, True):
        if prepared:
            planner.prepare("sonar")
        res = planner.query(start, goal, cost="sonar")
        assert [str(v) for v in validate(res.path, BIG_HALL, LIMITS)] == []
        assert _pose_close(res.path.start, start) and _pose_close(res.path.end, goal)


def _closest(spine: Any, p: Pose) -> np.ndarray:
    a = np.array([spine.a.x, spine.a.y])
    b = np.array([spine.b.x, spine.b.y])
    u = b - a
    t = float(np.clip(np.dot(np.array([p.x, p.y]) - a, u) / np.dot(u, u), 0.0, 1.0))
    return a + t * u


@settings(max_examples=examples(8))
@given(st.integers(0, 10_000), st.integers(2, 4), st.sampled_from(["sonar", "length"]),
       st.booleans(), st.booleans())
# The net gave no path, only a near one, and the searches given up for it hid a forward
# one: the reversed ends must not join before those are finished.
@example(562, 2, "sonar", False, False)
def test_the_lazy_examination_finds_the_exhaustive_cost(seed: int, n_rooms: int, cost: str,
                                                        prepared: bool, defer: bool) -> None:
    """Examining the spines in the order of their bounds and stopping when none left can
    beat the best path gives the cost of examining every spine (both directions of each,
    both ends), on generated offices, with and without the landmark bounds, and with the
    start's round following the goal's before the next search (``defer``: as after any
    search, not only the large ones of a large net)."""
    import planner.query.planner as query_mod

    office = _office(n_rooms, seed)
    planner = office.planner
    model = planner.prepare(cost) if prepared else planner.cost_model(cost)
    (start, goal), = room_queries(office, 1, seed)
    # Few spines per round, so that the rounds and their bounds decide (an office of a few
    # rooms has a few dozen spines).
    first, batch, deferred = (query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH,
                              query_mod.DEFER_SEARCH)
    query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH = 2, 3
    if defer:
        query_mod.DEFER_SEARCH = 0
    try:
        lazy = planner._query(start, goal, model, validated=False)
    except NoPathError as exc:
        with pytest.raises(NoPathError) as info:
            planner._query(start, goal, model, validated=False, exhaustive=True)
        assert info.value.reason is exc.reason
        return
    finally:
        query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH = first, batch
        query_mod.DEFER_SEARCH = deferred
    every = planner._query(start, goal, model, validated=False, exhaustive=True)
    assert lazy.cost == pytest.approx(every.cost, rel=1e-12, abs=1e-9)
    assert [str(v) for v in validate(lazy.path, office.world, LIMITS)] == []


def _noting_kept_searches(kept: list[bool]) -> Any:
    """A patch of :meth:`QueryPlanner._nothing_better` that appends each answer to
    ``kept`` (a context manager)."""
    from unittest import mock

    import planner.query.planner as query_mod

    check = query_mod.QueryPlanner._nothing_better

    def counted(self: QueryPlanner, *args: Any) -> bool:
        out = check(self, *args)
        kept.append(out)
        return out

    return mock.patch.object(query_mod.QueryPlanner, "_nothing_better", counted)


@settings(max_examples=examples(6))
@given(st.integers(0, 10_000), st.integers(2, 3), st.sampled_from(["sonar", "length"]),
       st.booleans())
def test_a_round_whose_ends_cannot_win_keeps_the_last_search(
    seed: int, n_rooms: int, cost: str, prepared: bool
) -> None:
    """A round of examination whose new ends cannot beat the last search's path keeps
    that search instead of searching again: the same path and cost as searching in every
    round, on generated offices, with and without the landmark bounds."""
    from unittest import mock

    import planner.query.planner as query_mod

    office = _office(n_rooms, seed)
    planner = office.planner
    model = planner.prepare(cost) if prepared else planner.cost_model(cost)
    queries = room_queries(office, 2, seed)
    first, batch = query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH
    query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH = 2, 3
    kept: list[bool] = []
    try:
        for start, goal in queries:
            with _noting_kept_searches(kept):
                try:
                    lazy = planner._query(start, goal, model, validated=False)
                except NoPathError as exc:
                    lazy_err: NoPathError | None = exc
                else:
                    lazy_err = None
            with mock.patch.object(query_mod.QueryPlanner, "_nothing_better",
                                   lambda *args: False):
                try:
                    every = planner._query(start, goal, model, validated=False)
                except NoPathError as exc:
                    assert lazy_err is not None and lazy_err.reason is exc.reason
                    continue
            assert lazy_err is None
            assert lazy.cost == every.cost
            assert lazy.path.to_json() == every.path.to_json()
    finally:
        query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH = first, batch
    note(f"rounds that kept the last search: {sum(kept)} of {len(kept)}")


def test_some_rounds_keep_the_last_search(offices: list[Office]) -> None:
    """On an office with few spines a round, some rounds add ends that cannot beat the
    last search's path, and keep it."""

    import planner.query.planner as query_mod

    planner = offices[1].planner
    model = planner.prepare("sonar")
    kept: list[bool] = []
    first, batch = query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH
    query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH = 2, 3
    try:
        with _noting_kept_searches(kept):
            for start, goal in room_queries(offices[1], 6, 3):
                planner._query(start, goal, model, validated=False)
    finally:
        query_mod.FIRST_SPINES, query_mod.EXAMINE_BATCH = first, batch
    assert any(kept) and not all(kept)


# --- near goals ---------------------------------------------------------------------------


def test_a_goal_straight_ahead_is_a_straight_line(hall: QueryPlanner) -> None:
    """A goal 2 m straight ahead: the start runs along its own heading line into it, one
    smooth piece of 2 m, instead of a walk of the net."""
    start, goal = Pose(5.0, 3.0, 0.3), Pose(5.0 + 2.0 * math.cos(0.3), 3.0 + 2.0 * math.sin(0.3),
                                             0.3)
    res = hall.query(start, goal, cost="length")
    assert [str(v) for v in validate(res.path, HALL, LIMITS)] == []
    (piece,) = res.path.pieces
    assert piece.smooth and res.path.length == pytest.approx(2.0, abs=1e-6)
    assert res.search is None


@settings(max_examples=examples(10))
@given(st.integers(0, 10_000),
       st.lists(st.tuples(st.floats(1.0, 3.0), st.floats(-math.pi, math.pi)), min_size=8,
                max_size=8),
       st.floats(-math.pi, math.pi), st.sampled_from(["sonar", "length"]))
def test_near_goals_cost_no_more_than_through_the_net(
    seed: int, places: list[tuple[float, float]], heading: float, cost: str
) -> None:
    """A goal 1-3 m from the start: the planner's path is valid and costs no more than
    the best path through the net alone."""
    office = _office(3, 1)
    planner = office.planner
    (start, _), = room_queries(office, 1, seed)
    # The first of the drawn (distance, bearing) places that is clear of the walls: most
    # single draws fall within R_MIN of a wall of these small rooms.
    pts = np.array([[start.x + r * math.cos(b), start.y + r * math.sin(b)] for r, b in places])
    ok = office.world.contains(pts) & office.world.is_clear(pts, R_MIN)
    assume(bool(ok.any()))
    x, y = pts[int(np.argmax(ok))]
    goal = Pose(float(x), float(y), heading)
    model = planner.cost_model(cost)
    try:
        through = planner._query(start, goal, model, validated=False).cost
    except NoPathError:
        through = math.inf
    from unittest import mock
    with mock.patch("planner.query.planner.near_path", lambda *args: None):
        try:
            net_only = planner._query(start, goal, model, validated=False).cost
        except NoPathError:
            net_only = math.inf
    assert through <= net_only + 1e-9
    if math.isfinite(through):
        res = planner.query(start, goal, cost=model)
        assert [str(v) for v in validate(res.path, office.world, LIMITS)] == []


# --- bridges over a cut net ----------------------------------------------------------------


def _two_corridors_cut_at_the_door(cw: float = 1.4, dw: float = 1.0
                                   ) -> tuple[World, SmoothNet, float, float]:
    """Two corridors joined by a door, its junctions' turns all taken out of the net; the
    world, that net, and the upper and lower corridor's walls ``y2``, ``y1`` [m]."""
    from planner.roadmaps.smoothnet import Removal

    y1, y2, y3 = cw, cw + 1.6, 2 * cw + 1.6
    world = World.from_polygons([[0, 0], [12, 0], [12, y1], [6 + dw / 2, y1], [6 + dw / 2, y2],
                                 [12, y2], [12, y3], [0, y3], [0, y2], [6 - dw / 2, y2],
                                 [6 - dw / 2, y1], [0, y1]], name="two corridors")
    net = build_smooth_net(world, CFG)
    sn = net.spine_net
    door = {j.index for j in sn.junctions if 5.0 <= j.point.x <= 7.0}
    assert door
    cut = SmoothNet.assemble(
        sn, [v for v in net.vertices if sn.turns[v.turn].junction not in door],
        [*net.removed, *(Removal(v.turn, "cut_by_the_test", "") for v in net.vertices
                         if sn.turns[v.turn].junction in door)], sonar=net.sonar)
    return world, cut, y2, y1


def test_bridges_join_a_net_cut_at_a_junction() -> None:
    """Two corridors joined by a door, its junctions' turns all taken out of the net: with
    the start's candidates on the upper corridor and the goal's on the lower one only, the
    net alone gives no path; bridges (stops and merges at the removed turns) give a valid
    one, a smooth piece per leg except where the robot drives through a bridge, every stop
    paid."""
    cw = 1.4
    world, cut, y2, y1 = _two_corridors_cut_at_the_door(cw)
    sn = cut.spine_net
    planner = QueryPlanner(world, cut, CFG)
    model = planner.cost_model("sonar")
    start, goal = Pose(1.0, y2 + cw / 2, 0.0), Pose(11.0, cw / 2, 0.0)
    flat = [k for k, sp in enumerate(sn.spines) if abs(sp.a.y - sp.b.y) < 1e-9]
    upper = np.array([k for k in flat if sn.spines[k].a.y > y2], dtype=np.intp)
    lower = np.array([k for k in flat if sn.spines[k].a.y < y1], dtype=np.intp)
    src, tgt, legs, total = _bridged_over(planner, model, start, goal, upper, lower)
    assert len(legs) > 1 and all(b is not None for _, b in legs[:-1])
    path = planner._assemble(src, tgt, legs)
    assert [str(v) for v in validate(path, world, LIMITS)] == []
    # One smooth piece per leg, but a bridge the robot drives through joins two.
    moving = sum(1 for _, b in legs[:-1] if b is not None and b.moving)
    smooth = sum(p.smooth for p in path.pieces)
    assert smooth == len(legs) - moving
    assert (validate(path, world, LIMITS, single_smooth=True) == []) == (smooth == 1)
    assert _pose_close(path.start, start) and _pose_close(path.end, goal)
    # The cost pays every stop between the pieces, cusp or not.
    stops = len(path.pieces) - 1
    assert total >= model.c1 * path.length + min(model.reversal_penalty,
                                                 model.stop_penalty) * stops - 1e-9


@pytest.mark.parametrize("cost", ["sonar", "length"])
def test_a_later_query_over_the_same_bridges_searches_the_same_graph(cost: str) -> None:
    """Bridges are kept from one query to the next, and so is the graph with them: a
    query that needs no new bridge searches the graph the last one made (its costs kept
    per model) and gets what a graph made afresh gives."""
    cw = 1.4
    world, cut, y2, y1 = _two_corridors_cut_at_the_door(cw)
    sn = cut.spine_net
    planner = QueryPlanner(world, cut, CFG)
    model = planner.cost_model(cost)
    flat = [k for k, sp in enumerate(sn.spines) if abs(sp.a.y - sp.b.y) < 1e-9]
    upper = np.array([k for k in flat if sn.spines[k].a.y > y2], dtype=np.intp)
    lower = np.array([k for k in flat if sn.spines[k].a.y < y1], dtype=np.intp)
    _bridged_over(planner, model, Pose(1.0, y2 + cw / 2, 0.0), Pose(11.0, cw / 2, 0.0),
                  upper, lower)
    memo = planner._overlay
    assert memo is not None and memo.bridges and model in memo.weights
    start, goal = Pose(2.0, y2 + cw / 2, 0.0), Pose(10.0, cw / 2, 0.0)
    src, tgt, legs, total = _bridged_over(planner, model, start, goal, upper, lower)
    assert planner._overlay is memo, "the same bridges: the same graph"
    planner._overlay = None
    src2, tgt2, legs2, total2 = _bridged_over(planner, model, start, goal, upper, lower)
    assert planner._overlay is not memo
    assert total == total2
    assert (planner._assemble(src, tgt, legs).to_json()
            == planner._assemble(src2, tgt2, legs2).to_json())


def _two_corridors_with_a_short_door_spine(short: float, cw: float = 1.4, dw: float = 1.0
                                           ) -> tuple[World, SmoothNet, float, float]:
    """Two corridors joined by a door, with hand-made spines: one along each corridor and
    one down the door from the upper corridor's spine, stopping ``short`` [m] before the
    lower one (no junction there, as where a scanned door's spine ends to the side)."""
    from planner.geometry import Point
    from planner.roadmaps.junctions import build_spine_net
    from planner.roadmaps.smoothing import smooth_net
    from planner.roadmaps.smoothnet import finish_net
    from planner.roadmaps.spinenet import Spine, SpineKind

    y1, y2, y3 = cw, cw + 1.6, 2 * cw + 1.6
    world = World.from_polygons([[0, 0], [12, 0], [12, y1], [6 + dw / 2, y1], [6 + dw / 2, y2],
                                 [12, y2], [12, y3], [0, y3], [0, y2], [6 - dw / 2, y2],
                                 [6 - dw / 2, y1], [0, y1]], name="two corridors")
    lo_y, up_y = cw / 2, y2 + cw / 2
    spines = [Spine(0, Point(0.5, up_y), Point(11.5, up_y), SpineKind.BISECTOR),
              Spine(1, Point(0.5, lo_y), Point(11.5, lo_y), SpineKind.BISECTOR),
              Spine(2, Point(6.0, up_y), Point(6.0, lo_y + short), SpineKind.BISECTOR)]
    sn = build_spine_net(world, spines, method="sensor", r0=LIMITS.r0)
    result = smooth_net(sn, world, LIMITS)
    return world, finish_net(sn, result.smoothed, result.removed, world, CFG, 0.0), lo_y, up_y


@pytest.mark.parametrize("which", [0, 1])
def test_dead_ends_are_the_spine_ends_no_junction_is_at(offices: list[Office],
                                                        which: int) -> None:
    """Checked against the junctions' points, on generated offices: a directed spine's
    end is dead exactly when no junction on that spine lies at it."""
    sn = offices[which].net.spine_net
    dead = {(e.ds.spine, e.ds.forward) for e in dead_ends(sn)}
    at: dict[int, list[tuple[float, float]]] = {}
    for j in sn.junctions:
        for k in (j.spine_i, j.spine_j):
            at.setdefault(k, []).append((j.point.x, j.point.y))
    for k, sp in enumerate(sn.spines):
        for fwd, end in ((True, sp.b), (False, sp.a)):
            near = any(math.hypot(x - end.x, y - end.y) <= 1e-6 for x, y in at.get(k, []))
            assert ((k, fwd) in dead) == (not near), (k, fwd)
    assert dead, "an office net has spines that end against a wall"


@settings(max_examples=examples(12))
@given(st.integers(0, 1), st.integers(0, 10_000), st.booleans())
def test_dead_end_bridges_on_generated_offices_are_valid_maneuvers(
    offices: list[Office], m: int, pick: int, into: bool
) -> None:
    """On generated offices, every bridge of a dead end (out of it into a spine nearby,
    or from a spine nearby into it) starts at a stop on its directed spine (a smooth
    bridge out of it may leave the spine up to ``DEPART_BACK`` before the end instead),
    lands on the spine it names with that spine's heading, and drives a path the
    validator passes."""
    from planner.query.bridges import (
        DEAD_END_REACH,
        DEPART_BACK,
        DEPART_STEP,
        STOP_BACK,
        dead_end_bridges,
        dead_start_bridges,
    )

    office = offices[m]
    sn = office.net.spine_net
    ends = dead_ends(sn)
    end = ends[pick % len(ends)]
    planner = office.planner
    near = planner.index.near_rows(end.point, DEAD_END_REACH)
    near = near[near != end.ds.spine]
    assume(near.size)
    if into:
        other = int(near[pick % near.size])
        bridges = dead_start_bridges(office.net, end, other, office.world, LIMITS,
                                     planner.index, planner.max_maneuvers)
        assert all(b.land_ds.spine == end.ds.spine and b.stop_ds.spine == other
                   for b in bridges)
    else:
        bridges = dead_end_bridges(office.net, end, near, office.world, LIMITS,
                                   planner.index, planner.max_maneuvers)
        length = sn.spines[end.ds.spine].length

        def at_a_stop(b: Any) -> bool:
            return min(abs(b.stop_t - length),
                       abs(b.stop_t - max(length - STOP_BACK, 0.0))) <= 1e-9

        def departs_earlier(b: Any) -> bool:
            back = length - b.stop_t
            steps = round(back / DEPART_STEP)
            return (b.merge.mode == "DJ" and 0.0 < back <= DEPART_BACK + 1e-9
                    and abs(back - steps * DEPART_STEP) <= 1e-9)

        assert all(b.stop_ds == end.ds and b.land_ds.spine in set(near.tolist())
                   and (at_a_stop(b) or departs_earlier(b)) for b in bridges)
    for b in bridges:
        stop = directed_pose_on(sn.spines[b.stop_ds.spine], b.stop_ds.forward, b.stop_t)
        path = b.merge.path()
        assert _pose_gap(path.start, stop)[0] <= 1e-6 and _pose_gap(path.start, stop)[1] <= 1e-6
        land = directed_pose_on(sn.spines[b.land_ds.spine], b.land_ds.forward, b.land_t)
        assert _pose_gap(path.end, land)[0] <= 1e-6 and _pose_gap(path.end, land)[1] <= 1e-6
        assert [str(v) for v in validate(path, office.world, LIMITS)] == []
        if b.merge.mode == "DJ":
            # A smooth bridge: one forward piece leaving the stop with the spine's
            # curvature 0, which the robot drives through without stopping.
            assert b.moving and b.stops == 0 and not b.end_pieces
            assert abs(float(b.lead_in[0].kappa([0.0])[0])) <= 1e-9
            assert [str(v) for v in validate(path, office.world, LIMITS,
                                             single_smooth=True)] == []


def _departures(office: Office, pick: int, kind: str
                ) -> list[tuple[DirectedSpine, float, list[Any], list[Any]]]:
    """The bridges of a gap of ``office``'s net, the ``pick``-th (cyclically) of its
    ``kind``: a removed turn's (``"turn"``), a dead end's into every spine near it
    (``"end"``), or those into a dead end's spine from a spine near it (``"start"``). Per
    directed spine they stop on: the stop nearest the gap [m], the smooth bridges that
    depart before it, and the directed spines a bridge from the stops lands on but no
    smooth one does."""
    from planner.query.bridges import (
        DEAD_END_REACH,
        STOP_BACK,
        dead_end_bridges,
        dead_start_bridges,
        turn_bridges,
    )

    planner, sn, lim = office.planner, office.net.spine_net, office.planner.limits
    stops: dict[DirectedSpine, float] = {}
    bridges: tuple[Any, ...] = ()
    if kind == "turn":
        removed = planner._removed_turns()[0]
        assert removed.size, "the tight office's net has removed turns"
        k = int(removed[pick % removed.size])
        ds = sn.turns[k].incoming
        stops[ds] = min(max(sn.turns[k].lg_in, 0.0), sn.spines[ds.spine].length)
        bridges = turn_bridges(office.net, [k], office.world, lim, planner.index,
                               planner.max_maneuvers)
    else:
        ends = dead_ends(sn)
        end = ends[pick % len(ends)]
        near = planner.index.near_rows(end.point, DEAD_END_REACH)
        near = near[near != end.ds.spine]
        if not near.size:
            return []
        if kind == "end":
            stops[end.ds] = sn.spines[end.ds.spine].length
            bridges = dead_end_bridges(office.net, end, near, office.world, lim,
                                       planner.index, planner.max_maneuvers)
        else:
            other = int(near[(pick // len(ends)) % near.size])
            sp = sn.spines[other]
            t_a = min(max(sp.param_of(end.point), 0.0), sp.length)
            for fwd in (True, False):
                stops[DirectedSpine(other, fwd)] = t_a if fwd else sp.length - t_a
            bridges = dead_start_bridges(office.net, end, other, office.world, lim,
                                         planner.index, planner.max_maneuvers)
    out = []
    for ds, t_end in stops.items():
        mine = [b for b in bridges if b.stop_ds == ds]
        at = (t_end, max(t_end - STOP_BACK, 0.0)) if kind != "start" else (t_end,)
        at_stops = [b for b in mine if min(abs(b.stop_t - t) for t in at) <= 1e-9]
        smooth = {b.land_ds for b in at_stops if b.merge.mode == "DJ"}
        lands = [d for d in dict.fromkeys(b.land_ds for b in at_stops) if d not in smooth]
        out.append((ds, t_end, [b for b in mine if b not in at_stops], lands))
    assert all(b.stop_ds in stops for b in bridges)
    return out


@settings(max_examples=examples(8))
@given(st.integers(0, 10_000), st.sampled_from(["turn", "end", "start"]))
def test_a_smooth_bridge_departs_at_the_nearest_point_before_a_gap_that_fits(
    tight_office: Office, pick: int, kind: str
) -> None:
    """On a generated office with the tight robot, at a removed turn, out of a dead end or
    into one: where the stops give a merge onto a directed spine but no smooth bridge
    onto it, the gap's bridges include the smooth bridge from the nearest of the points
    ``DEPART_STEP`` apart before the stop at the gap (up to ``DEPART_BACK``) from which
    a direct join onto that spine is valid (checked point by point), and none where no
    point has one; it leaves the spine with curvature 0 and its path passes the
    validator as one smooth piece, driven without stopping."""
    from planner.query.bridges import DEPART_BACK, DEPART_STEP, STOP_BACK, _smooth_bridge

    sn = tight_office.net.spine_net
    lim = tight_office.planner.limits
    for ds, t_end, earlier, lands in _departures(tight_office, pick, kind):
        by_land = {b.land_ds: b for b in earlier}
        assert len(by_land) == len(earlier) and set(by_land) <= set(lands)
        spine = sn.spines[ds.spine]
        for land in lands:
            expect = None
            for k in range(1, round(DEPART_BACK / DEPART_STEP) + 1):
                t = t_end - k * DEPART_STEP
                if t < 0.0:
                    break
                if kind != "start" and abs(t - (t_end - STOP_BACK)) <= 1e-9:
                    continue  # a stop of its own
                pose = directed_pose_on(spine, ds.forward, t)
                if _smooth_bridge(None, ds, t, pose, land, sn.spines[land.spine],
                                  tight_office.world, lim, None) is not None:
                    expect = t
                    break
            if expect is None:
                assert land not in by_land
                continue
            b = by_land[land]
            assert abs(b.stop_t - expect) <= 1e-9
            assert b.moving and b.stops == 0 and b.merge.mode == "DJ"
            path = b.merge.path()
            start = directed_pose_on(spine, ds.forward, expect)
            assert _pose_gap(path.start, start)[0] <= 1e-6
            assert [str(v) for v in validate(path, tight_office.world, lim,
                                             single_smooth=True)] == []


@pytest.mark.parametrize("kind", ["turn", "end", "start"])
def test_some_gap_of_the_tight_office_departs_early(tight_office: Office, kind: str) -> None:
    """The generated office of the departure test has a removed turn, a dead end and a
    spine beside one whose smooth bridge departs before its stops (that test is not
    vacuous there)."""
    n = (tight_office.planner._removed_turns()[0].size if kind == "turn"
         else 4 * len(dead_ends(tight_office.net.spine_net)))
    assert any(any(e for _, _, e, _ in _departures(tight_office, k, kind)) for k in range(n))


def _bridged_over(planner: QueryPlanner, model: CostModel, start: Pose, goal: Pose,
                  start_rows: np.ndarray, goal_rows: np.ndarray) -> tuple[Any, Any, Any, float]:
    """What :meth:`QueryPlanner._bridged` gives when the start's candidates are on
    ``start_rows`` only and the goal's on ``goal_rows`` only, where the net alone joins
    none of them: the source, the target, the legs and the cost."""
    import planner.query.planner as query_mod

    ends = query_mod._Ends()
    d_s = query_mod.spine_distances(planner._seg_a, planner._seg_b, start.x, start.y)
    d_g = query_mod.spine_distances(planner._seg_a, planner._seg_b, goal.x, goal.y)
    b_s, b_g = planner._end_bounds(model, d_s, d_g)
    side_s = planner._side(start, d_s, b_s, goal=False, reverse=False, model=model)
    side_g = planner._side(goal, d_g, b_g, goal=True, reverse=False, model=model)
    planner._examine(side_s, start, goal, start_rows, ends, model, False)
    planner._examine(side_g, start, goal, goal_rows, ends, model, False)
    assert ends.sources and ends.targets
    assert planner._search(ends, model, goal) is None
    src, tgt, legs, total, _ = planner._bridged(ends, model, start, goal)
    return src, tgt, legs, total


def _bridged_between(planner: QueryPlanner, start: Pose, goal: Pose, from_spine: int,
                     to_spine: int) -> Path:
    """The path bridged from spine ``from_spine`` to spine ``to_spine`` over dead ends
    (:func:`_bridged_over`), every stop paid."""
    model = planner.cost_model("length")
    src, tgt, legs, total = _bridged_over(planner, model, start, goal,
                                          np.array([from_spine], dtype=np.intp),
                                          np.array([to_spine], dtype=np.intp))
    assert len(legs) > 1 and all(b is not None and b.junction is None for _, b in legs[:-1])
    path = planner._assemble(src, tgt, legs)
    # One smooth piece per leg, but a bridge the robot drives through joins two.
    moving = sum(1 for _, b in legs[:-1] if b is not None and b.moving)
    assert sum(p.smooth for p in path.pieces) == len(legs) - moving
    stops = len(path.pieces) - 1
    assert total >= path.length + min(model.reversal_penalty, model.stop_penalty) * stops - 1e-9
    return path


def test_a_door_spine_that_stops_short_is_bridged_at_its_dead_end() -> None:
    """The door's spine ends 0.35 m above the lower corridor's spine, beside no junction
    (corridors and door 2.4 m wide, room for the merge up the door as well as down):
    the net cannot go from one corridor to the other there, and no turn was removed; with
    the start's candidates on the upper corridor and the goal's on the lower one, bridges
    at the dead end join them, down the door (from the dead end, the end portions' merge)
    and up it (from the lower spine beside the dead end, the merge into the door's
    spine): valid paths, every stop paid."""
    world, net, lo_y, up_y = _two_corridors_with_a_short_door_spine(0.35, cw=2.4, dw=2.4)
    sn = net.spine_net
    assert not any({j.spine_i, j.spine_j} == {1, 2} for j in sn.junctions)
    assert DirectedSpine(2, True) in {e.ds for e in dead_ends(sn)}
    planner = QueryPlanner(world, net, CFG)
    upper, lower = Pose(1.5, up_y, 0.0), Pose(10.5, lo_y, 0.0)
    # Up the door to a goal facing west: the door's turn into the upper spine leads to it.
    upper_west = Pose(1.5, up_y, math.pi)
    for start, goal, a, b in ((upper, lower, 0, 1), (lower, upper_west, 1, 0)):
        path = _bridged_between(planner, start, goal, a, b)
        assert [str(v) for v in validate(path, world, LIMITS)] == []
        assert _pose_close(path.start, start) and _pose_close(path.end, goal)
    # The plain query needs no bridge, and with a door spine that reaches the lower one
    # there is no dead end beside it.
    plan = planner.plan(upper, lower, cost="length")
    assert plan.status == "ok" and plan.path is not None
    assert [str(v) for v in validate(plan.path, world, LIMITS)] == []
    _, joined, _, _ = _two_corridors_with_a_short_door_spine(0.0, cw=2.4, dw=2.4)
    assert DirectedSpine(2, True) not in {e.ds for e in dead_ends(joined.spine_net)}


def test_a_smooth_bridge_drives_up_a_door_whose_spine_stops_short() -> None:
    """The door of the dead-end test, taken from the lower corridor up to a goal facing
    west: the merges from the lower spine into the door's spine stop beside the dead end
    and back up; the smooth bridge there (a direct join from the lower spine's line onto
    the door's) turns up the door without stopping, so the path's only stops are
    cusps and it is shorter."""
    world, net, lo_y, up_y = _two_corridors_with_a_short_door_spine(0.35, cw=2.4, dw=2.4)
    planner = QueryPlanner(world, net, CFG)
    start, goal = Pose(10.5, lo_y, 0.0), Pose(1.5, up_y, math.pi)
    path = _bridged_between(planner, start, goal, 1, 0)
    assert [str(v) for v in validate(path, world, LIMITS)] == []
    assert path.non_cusp_stops == 0
    from unittest import mock
    with mock.patch("planner.query.bridges._smooth_bridge", lambda *args: None):
        merges_only = _bridged_between(QueryPlanner(world, net, CFG), start, goal, 1, 0)
    assert merges_only.non_cusp_stops > 0
    assert path.length < merges_only.length


# --- stops: only at real curvature jumps -------------------------------------------------------

TIGHT = RobotConfig(limits_section=LimitsSection(kappa_max=2.0, kappa_dot_max=4.0))


@pytest.fixture(scope="module")
def tight_office() -> Office:
    layout = synthetic_office_layout(3, seed=5)
    world = World(layout.to_map())
    net = build_smooth_net(world, TIGHT)
    return Office(layout, world, net, QueryPlanner(world, net, TIGHT))


@settings(max_examples=examples(8))
@given(st.integers(0, 10_000), st.sampled_from(["sonar", "length"]))
def test_paths_stop_only_at_cusps_and_curvature_jumps(tight_office: Office, seed: int,
                                                      cost: str) -> None:
    """On a generated office with the tight robot (kappa_dot_max 4), every returned path
    passes the validator, stops without reversing only where the curvature really jumps
    (each such stop counted), and joins its segments (arcs, half-spirals, spirals, lines)
    with continuous curvature, within kappa_dot_max in the smooth piece."""
    from tests.planner.endportions.joins import assert_stops_are_real_and_joins_c2

    ((start, goal),) = room_queries(tight_office, 1, seed)
    plan = tight_office.planner.plan(start, goal, cost=cost)
    assert plan.status == "ok" or plan.reason
    if plan.path is None:
        return
    limits = TIGHT.limits()
    assert [str(v) for v in validate(plan.path, tight_office.world, limits)] == []
    assert_stops_are_real_and_joins_c2(plan.path, limits)
