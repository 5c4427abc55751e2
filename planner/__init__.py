"""Yamabico's planning library, after L. F. Tan's thesis (1992), one sub-package per layer.

The layers are stacked one way; each imports only the ones before it and the foundation
modules of this package (:mod:`planner.errors`, :mod:`planner.geometry`,
:mod:`planner.limits`, :mod:`planner.config`, :mod:`planner.parallel`):

1. :mod:`planner.curves`: cubic spirals (IV), their bounding regions, the path model and
   the validator every returned path passes.
2. :mod:`planner.world`: map files, the world's exact wall queries, ROS map import and
   synthetic offices (I.B).
3. :mod:`planner.roadmaps`: the global layer and local smoothing (III, V): spine nets by
   the sensor-oriented and freeway methods, the visibility and nominal-configuration nets,
   the smooth net every smooth path is a walk through, and its file.
4. :mod:`planner.endportions`: Procedure End Portions (VI): maneuvers from S onto the net
   and from the net to G.
5. :mod:`planner.query`: the graph search (VII), the query planner and the plan JSON.

A user starts from a few names, importable from here::

    import planner
    world = planner.World(planner.load_map("office"))
    config = planner.load_config("robot.toml")
    net = planner.build_smooth_net(world, config)
    plan = planner.QueryPlanner(world, net, config).plan(start, goal)

They load on first use, so ``import planner.geometry`` stays light (no numba, no
shapely). Pure library code: no plotting, no I/O beyond map, net and plan files, no other
Yamabico package.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from planner.errors import InvariantError, MapError, PlannerError
from planner.geometry import Pose
from planner.limits import Limits

if TYPE_CHECKING:
    from planner.config import RobotConfig, load_config
    from planner.curves.validator import validate
    from planner.query.plan_json import Plan
    from planner.query.planner import QueryPlanner
    from planner.query.warmup import warm_up
    from planner.roadmaps.methods import build_smooth_net
    from planner.roadmaps.netfile import load_net, save_net
    from planner.world.maps import load_map
    from planner.world.model import World

#: Where each lazily loaded name lives.
_LAZY = {
    "RobotConfig": "planner.config",
    "load_config": "planner.config",
    "validate": "planner.curves.validator",
    "Plan": "planner.query.plan_json",
    "QueryPlanner": "planner.query.planner",
    "warm_up": "planner.query.warmup",
    "build_smooth_net": "planner.roadmaps.methods",
    "load_net": "planner.roadmaps.netfile",
    "save_net": "planner.roadmaps.netfile",
    "load_map": "planner.world.maps",
    "World": "planner.world.model",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "InvariantError",
    "Limits",
    "MapError",
    "Plan",
    "PlannerError",
    "Pose",
    "QueryPlanner",
    "RobotConfig",
    "World",
    "build_smooth_net",
    "load_config",
    "load_map",
    "load_net",
    "save_net",
    "validate",
    "warm_up",
]
