"""The method table that build_smooth_net dispatches on."""

from __future__ import annotations

import pytest

from planner.config import METHODS, RobotConfig
from planner.roadmaps import NET_METHODS, build_smooth_net
from planner.world import World, synthetic_office


def test_the_table_holds_every_configurable_method() -> None:
    assert tuple(NET_METHODS) == METHODS
    assert all(m.name == key for key, m in NET_METHODS.items())


@pytest.mark.parametrize("method", ["sensor", "freeway", "nominal"])
def test_each_method_builds_its_own_net(method: str) -> None:
    world = World(synthetic_office(2, seed=3))
    net = build_smooth_net(world, RobotConfig(), method=method)
    assert net.method == method
    assert net.n_vertices > 0


def test_an_unknown_method_is_refused_with_the_choices() -> None:
    world = World(synthetic_office(2, seed=3))
    with pytest.raises(ValueError, match="'sensor', 'freeway', 'visibility', 'nominal'"):
        build_smooth_net(world, RobotConfig(), method="bogus")
