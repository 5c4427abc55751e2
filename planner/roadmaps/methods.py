"""The global-layer methods as a table, and :func:`build_smooth_net` that dispatches on it.

Each :class:`NetMethod` names a method of the thesis (sensor-oriented and freeway spine
nets, III.D; the visibility net, III.B; the nominal configuration net, III.C) and builds
its smooth net from a world and a robot configuration. ``[planner] method`` and
``--method`` take the table's keys.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from planner.config import METHODS, RobotConfig, load_config
from planner.roadmaps.freeway import freeway_spines
from planner.roadmaps.junctions import _scale_tol, build_spine_net
from planner.roadmaps.lanes import thin_lanes
from planner.roadmaps.nominal import nominal_net
from planner.roadmaps.sensor import sensor_oriented_spines
from planner.roadmaps.smoothing import smooth_net
from planner.roadmaps.smoothnet import SmoothNet, finish_net
from planner.roadmaps.spinenet import Spine
from planner.roadmaps.visibility_smoothing import visibility_net
from planner.world.maps import check_robot_fits
from planner.world.model import World

#: ``progress(done, total)`` while turns are smoothed.
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class NetMethod:
    """A global-layer method: its name, where the thesis gives it, and how it builds.

    Attributes
    ----------
    name
        The key of ``[planner] method`` and ``--method``.
    thesis
        The thesis's sections of its global layer and its smoothing.
    build
        ``build(world, config, progress)``: the method's smooth net.
    """

    name: str
    thesis: str
    build: Callable[[World, RobotConfig, Progress | None], SmoothNet]


def _spine_net_method(
    spines: Callable[[World, RobotConfig], list[Spine]], name: str
) -> Callable[[World, RobotConfig, Progress | None], SmoothNet]:
    """The build of a spine-net method: its spines, one per lane
    (:func:`planner.roadmaps.lanes.thin_lanes`), then the shared step 2 and V.D."""

    def build(world: World, cfg: RobotConfig, progress: Progress | None) -> SmoothNet:
        limits = cfg.limits()
        t0 = time.perf_counter()
        lanes = thin_lanes(spines(world, cfg), cfg.planner.lane_spacing, _scale_tol(world))
        net = build_spine_net(world, lanes, method=name, r0=limits.r0)
        result = smooth_net(net, world, limits, progress=progress)
        return finish_net(net, result.smoothed, result.removed, world, cfg, t0)

    return build


def _sensor_spines(world: World, cfg: RobotConfig) -> list[Spine]:
    return sensor_oriented_spines(world, r0=cfg.limits().r0, w0=cfg.sonar.w0,
                                  w_min=cfg.sonar.w_min)


def _freeway_spines(world: World, cfg: RobotConfig) -> list[Spine]:
    return freeway_spines(world, r0=cfg.limits().r0)


#: The methods by name, in the order of :data:`planner.config.METHODS`.
NET_METHODS: Mapping[str, NetMethod] = MappingProxyType({
    "sensor": NetMethod("sensor", "III.D.3, V.D", _spine_net_method(_sensor_spines, "sensor")),
    "freeway": NetMethod("freeway", "III.D.2, V.D",
                         _spine_net_method(_freeway_spines, "freeway")),
    "visibility": NetMethod("visibility", "III.B, V.B",
                            lambda w, c, p: visibility_net(w, c, progress=p)),
    "nominal": NetMethod("nominal", "III.C, V.C", lambda w, c, p: nominal_net(w, c, progress=p)),
})


def build_smooth_net(
    world: World,
    config: RobotConfig | None = None,
    method: str | None = None,
    progress: Progress | None = None,
) -> SmoothNet:
    """Build the smooth net of a world: spines, junctions and turns, smoothing, graph.

    Parameters
    ----------
    world
        The world.
    config
        Robot configuration (default: :func:`planner.config.load_config` defaults).
    method
        A key of :data:`NET_METHODS`; default: ``config.planner.method``.
    progress
        Called as ``progress(done, total)`` while turns are smoothed.

    Raises
    ------
    ValueError
        For a method that is not in the table.
    planner.config.ConfigError
        For a robot that fits nowhere in the world (:func:`planner.world.check_robot_fits`).
    """
    cfg = config if config is not None else load_config(None)
    check_robot_fits(world.map_data, cfg)
    how = method if method is not None else cfg.planner.method
    entry = NET_METHODS.get(how)
    if entry is None:
        raise ValueError(
            f"method must be one of {', '.join(repr(m) for m in METHODS)}, got {how!r}"
        )
    return entry.build(world, cfg, progress)


__all__ = [
    "NET_METHODS",
    "NetMethod",
    "build_smooth_net",
]
