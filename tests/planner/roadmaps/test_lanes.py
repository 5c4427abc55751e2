"""Lanes: parallel spines within ``lane_spacing`` of a longer kept one are left out."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path as FsPath

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import ConfigError, PlannerSection, RobotConfig, parse_config
from planner.geometry import Point, Pose
from planner.query import QueryPlanner
from planner.roadmaps import (
    NetMismatchError,
    Spine,
    SpineKind,
    build_smooth_net,
    load_net,
    save_net,
)
from planner.roadmaps.lanes import thin_lanes
from planner.roadmaps.sensor import sensor_oriented_spines
from planner.world import World, map_from_polygons
from tests.budget import examples
from tests.planner.conftest import world_specs

TOL = 1e-9


def lanes(spacing: float) -> RobotConfig:
    return RobotConfig(planner=PlannerSection(lane_spacing=spacing))


def seg_distance(p: Point, s: Spine) -> float:
    """Distance from ``p`` to the segment of ``s`` [m]."""
    a, b = np.array([s.a.x, s.a.y]), np.array([s.b.x, s.b.y])
    d = b - a
    t = float(np.clip(np.dot(np.array([p.x, p.y]) - a, d) / np.dot(d, d), 0.0, 1.0))
    return float(np.linalg.norm(a + t * d - np.array([p.x, p.y])))


def parallel(s: Spine, t: Spine) -> bool:
    ds = np.array([s.b.x - s.a.x, s.b.y - s.a.y])
    dt = np.array([t.b.x - t.a.x, t.b.y - t.a.y])
    cross = ds[0] * dt[1] - ds[1] * dt[0]
    return abs(cross) <= 1e-9 * float(np.linalg.norm(ds) * np.linalg.norm(dt))


def within(inner: Spine, outer: Spine, spacing: float) -> bool:
    """Every point of ``inner`` within ``spacing`` of ``outer`` (its two ends are)."""
    return (parallel(inner, outer) and seg_distance(inner.a, outer) <= spacing + 1e-7
            and seg_distance(inner.b, outer) <= spacing + 1e-7)


def same_line(s: Spine, t: Spine) -> bool:
    return (s.a, s.b, s.kind, s.walls) == (t.a, t.b, t.kind, t.walls)


# A ragged wall, as a laser map imported cell by cell gives it: the bottom of a 12 m
# corridor in steps of 0.1 m, every 1.5 m.
STEPS = 8


def ragged_corridor() -> World:
    ring: list[list[float]] = []
    for k in range(STEPS):
        y = 0.1 * (k % 2)
        ring += [[1.5 * k, y], [1.5 * (k + 1), y]]
    ring += [[12.0, 3.0], [0.0, 3.0]]
    return World(map_from_polygons(ring, [], name="ragged corridor"))


def test_a_ragged_wall_gives_one_lane_where_it_gave_one_spine_per_step() -> None:
    world = ragged_corridor()
    cfg = RobotConfig()
    limits = cfg.limits()
    spines = sensor_oriented_spines(world, r0=limits.r0, w0=cfg.sonar.w0, w_min=cfg.sonar.w_min)
    low = [s for s in spines if s.a.y == s.b.y and s.a.y < 1.5]
    # Each step's spine at w0 from it, on two lines 0.1 m apart.
    assert sorted({round(s.a.y, 6) for s in low}) == [1.0, 1.1]
    thinned = thin_lanes(spines, 0.2)
    low_kept = [s for s in thinned if s.a.y == s.b.y and s.a.y < 1.5]
    assert len(low_kept) == 1 and len(thinned) < len(spines)
    # Every spine left out lies within the spacing of a kept one; the kept ones are the
    # method's own spines, renumbered.
    for s in spines:
        if not any(same_line(s, k) for k in thinned):
            assert any(within(s, k, 0.2) for k in thinned), s
    assert [k.index for k in thinned] == list(range(len(thinned)))
    assert all(any(same_line(k, s) for s in spines) for k in thinned)
    # The net on the lanes has fewer turns and still joins the corridor's two ends.
    full = build_smooth_net(world, cfg)
    net = build_smooth_net(world, dataclasses.replace(cfg, planner=PlannerSection(
        lane_spacing=0.2)))
    assert net.n_vertices < full.n_vertices
    planner = QueryPlanner(world, net, dataclasses.replace(cfg, planner=PlannerSection(
        lane_spacing=0.2)))
    plan = planner.plan(Pose(1.0, 1.5, 0.0), Pose(11.0, 1.5, 0.0))
    assert plan.status == "ok"


def test_spacing_zero_keeps_every_spine_and_bad_spacings_are_refused() -> None:
    spines = [Spine(0, Point(0, 0), Point(4, 0), SpineKind.WALL),
              Spine(1, Point(0, 0.05), Point(3, 0.05), SpineKind.WALL)]
    assert thin_lanes(spines, 0.0) == spines
    assert len(thin_lanes(spines, 0.1)) == 1
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="spacing"):
            thin_lanes(spines, bad)


def test_a_spine_overhanging_its_neighbour_stays() -> None:
    long = Spine(0, Point(0, 0), Point(4, 0), SpineKind.WALL)
    # 0.1 m across and overhanging by 0.3 m: its end is 0.32 m from the long one.
    over = Spine(1, Point(1, 0.1), Point(4.3, 0.1), SpineKind.WALL)
    inside = Spine(2, Point(1, -0.1), Point(4.1, -0.1), SpineKind.BISECTOR)
    kept = thin_lanes([long, over, inside], 0.2)
    assert [(s.a, s.b) for s in kept] == [(long.a, long.b), (over.a, over.b)]
    # Across lines, whatever their distance, nothing is left out.
    cross = Spine(1, Point(2, -1), Point(2, 1), SpineKind.WALL)
    assert len(thin_lanes([long, cross], 0.5)) == 2


@st.composite
def spine_sets(draw: st.DrawFn) -> list[Spine]:
    """Spines on a few directions (axis-aligned, diagonal, and one a hair off vertical
    both ways), many close and parallel."""
    out: list[Spine] = []
    angles = [0.0, math.pi / 2, math.pi / 4, math.pi / 2 - 1e-12, -math.pi / 2 + 1e-12]
    for _ in range(draw(st.integers(0, 14))):
        angle = draw(st.sampled_from(angles))
        u = np.array([math.cos(angle), math.sin(angle)])
        n = np.array([-u[1], u[0]])
        offset = draw(st.integers(-6, 6)) * 0.05 + draw(st.sampled_from([0.0, 0.013]))
        lo = draw(st.integers(-10, 10)) * 0.1
        length = draw(st.integers(1, 30)) * 0.1
        a = offset * n + lo * u
        b = a + length * u
        if draw(st.booleans()):
            a, b = b, a
        ends = {(round(float(a[0]), 9), round(float(a[1]), 9)),
                (round(float(b[0]), 9), round(float(b[1]), 9))}
        if any(ends == {(round(t.a.x, 9), round(t.a.y, 9)), (round(t.b.x, 9), round(t.b.y, 9))}
               for t in out):
            continue  # one spine per segment, as a method gives them
        out.append(Spine(len(out), Point(float(a[0]), float(a[1])),
                         Point(float(b[0]), float(b[1])), SpineKind.WALL))
    return out


@settings(max_examples=examples(300))
@given(spine_sets(), st.sampled_from([0.0, 0.05, 0.1, 0.2, 0.5]))
def test_thinning_leaves_out_only_covered_spines_and_keeps_no_covered_one(
        spines: list[Spine], spacing: float) -> None:
    kept = thin_lanes(spines, spacing)
    # The kept spines are the given ones in their order, renumbered.
    pos = [next(i for i, s in enumerate(spines) if same_line(s, k)) for k in kept]
    assert pos == sorted(pos) and len(set(pos)) == len(pos)
    assert [k.index for k in kept] == list(range(len(kept)))
    # Every spine left out lies within the spacing of a kept one at least as long.
    for i, s in enumerate(spines):
        if i not in pos:
            assert any(within(s, k, spacing) and k.length >= s.length - 1e-12
                       for k in kept), (i, s)
    # No kept spine lies within the spacing of a longer kept one (the greedy rule keeps
    # the longest of a bundle first: a shorter one within its reach is left out).
    for k in kept:
        for other in kept:
            if other is not k and other.length > k.length + 1e-9:
                assert not within(k, other, spacing - 1e-6), (k, other)
    # Thinning again leaves out nothing more.
    again = thin_lanes(kept, spacing)
    assert len(again) == len(kept)


@settings(max_examples=examples(25), deadline=None)
@given(world_specs())
def test_the_lanes_net_is_the_methods_net_on_fewer_spines(spec) -> None:
    world = spec.world()
    cfg = RobotConfig()
    limits = cfg.limits()
    try:
        spines = sensor_oriented_spines(world, r0=limits.r0, w0=cfg.sonar.w0,
                                        w_min=cfg.sonar.w_min)
    except ValueError:
        return  # a world the robot does not fit
    try:
        net = build_smooth_net(world, lanes(0.3))
    except ConfigError:
        return  # a world the robot fits nowhere in
    ours = net.spine_net.spines
    assert all(any(same_line(k, s) for s in spines) for k in ours)
    for s in spines:
        if not any(same_line(s, k) for k in ours):
            assert any(within(s, k, 0.3) for k in ours)
    # Their clearance is the method's: every kept spine keeps r0 from the walls.
    for k in ours:
        xy = np.linspace([k.a.x, k.a.y], [k.b.x, k.b.y], 25)
        assert bool(np.all(world.is_clear(xy, limits.r0 * (1.0 - 1e-6))))


def test_the_spacing_shapes_the_net_file_and_its_digest(tmp_path: FsPath) -> None:
    base = RobotConfig()
    assert parse_config({"planner": {"lane_spacing": 0.0}}).digest() == base.digest()
    cfg = parse_config({"planner": {"lane_spacing": 0.2}}, "robot.toml")
    assert cfg.planner.lane_spacing == 0.2 and cfg.digest() != base.digest()
    assert cfg.net_parameters()["lane_spacing"] == 0.2
    assert "lane_spacing" not in base.net_parameters()
    world = ragged_corridor()
    save_net(build_smooth_net(world, cfg), tmp_path / "net")
    assert load_net(tmp_path / "net", world.map_data, cfg).params["lane_spacing"] == 0.2
    with pytest.raises(NetMismatchError, match=r"lane_spacing 0\.2 -> 0\.1"):
        load_net(tmp_path / "net", world.map_data,
                 parse_config({"planner": {"lane_spacing": 0.1}}))
    with pytest.raises(NetMismatchError, match=r"lane_spacing 0\.2 -> 0\.0"):
        load_net(tmp_path / "net", world.map_data, base)
