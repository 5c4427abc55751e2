"""warm_up compiles every kernel signature a query uses."""

from __future__ import annotations

import math

import numpy as np

from planner.curves import dubins
from planner.curves import kernels as curve_kernels
from planner.endportions import kernels as merge_kernels
from planner.geometry import Pose
from planner.query import direct, search
from planner.query.warmup import warm_up
from planner.world import World, contact, synthetic_office_layout


def test_warm_up_covers_every_signature_a_query_uses() -> None:
    """After :func:`warm_up`, planning compiles nothing more: the wrappers pass the
    kernels the argument types it compiled for (so a daemon's first plan does not stall)."""
    from planner.config import RobotConfig
    from planner.query import QueryPlanner
    from planner.roadmaps import build_smooth_net

    warm_up()
    dispatchers = {f"{mod.__name__}.{name}": f
                   for mod in (curve_kernels, dubins, merge_kernels, search, direct, contact)
                   for name in dir(mod) if hasattr(f := getattr(mod, name), "signatures")}
    assert len(dispatchers) > 10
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
