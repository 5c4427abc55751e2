"""check_limits / require_consistent: the planner's bounds against the speed limits."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import LimitsSection, RobotConfig, RobotSection, load_config, parse_config
from tests.budget import examples
from yamabico.core import ConfigConflict, YamabicoError, check_limits, require_consistent


def cfg_with(robot: dict[str, float] | None = None, **limits: float) -> RobotConfig:
    return parse_config({"robot": robot or {}, "limits": limits})


def test_defaults_are_consistent() -> None:
    assert check_limits(load_config()) == []
    assert check_limits(RobotConfig()) == []
    require_consistent(RobotConfig())


def test_documented_example_is_consistent() -> None:
    cfg = cfg_with(
        {"mass": 20.0},
        kappa_max=2.0, kappa_dot_max=8.0, v_cruise=0.3, f_max=30.0, a_wheel_max=1.0,
        v_reverse=0.2, v_wheel_max=1.5,
    )
    assert check_limits(cfg) == []


def test_friction_conflict_at_the_default_cruise_speed() -> None:
    # Without v_cruise the planner derives nothing, so kappa_max = 2 stays; at the default
    # 0.3 m/s, f_max / (m v^2) = 2 / (20 * 0.09) = 1.11 1/m.
    msgs = check_limits(cfg_with({"mass": 20.0}, f_max=2.0))
    assert len(msgs) == 1
    assert "8.4" in msgs[0] and "1.11111" in msgs[0] and "kappa_max = 2" in msgs[0]
    assert "default cruise speed 0.3" in msgs[0]


def test_friction_conflict_when_reversing() -> None:
    # v_cruise is fine (kappa_max derived from it), but backing up faster is not.
    cfg = cfg_with({"mass": 20.0}, f_max=9.0, v_cruise=0.3, v_reverse=0.5)
    assert cfg.kappa_max == pytest.approx(9.0 / (20.0 * 0.09))
    msgs = check_limits(cfg)
    assert len(msgs) == 1 and "v_reverse = 0.5" in msgs[0] and "8.4" in msgs[0]


def test_outer_wheel_too_fast_at_kappa_max() -> None:
    # (1 + 0.165 * 2) * 0.3 = 0.399 m/s > 0.35
    msgs = check_limits(cfg_with(v_cruise=0.3, v_wheel_max=0.35, v_reverse=0.2))
    assert len(msgs) == 1
    assert "0.399" in msgs[0] and "v_wheel_max = 0.35" in msgs[0] and "8.2" in msgs[0]
    msgs = check_limits(cfg_with(v_cruise=0.2, v_wheel_max=0.35, v_reverse=0.3))
    assert len(msgs) == 1 and "v_reverse = 0.3" in msgs[0]


def test_kappa_dot_max_needs_more_wheel_acceleration() -> None:
    # 0.165 * 0.3^2 * 50 = 0.7425 m/s^2 > 0.5
    msgs = check_limits(cfg_with(kappa_dot_max=50.0, a_wheel_max=0.5))
    assert len(msgs) == 1
    assert "0.7425" in msgs[0] and "a_wheel_max = 0.5" in msgs[0] and "8.5" in msgs[0]


def test_several_conflicts_are_all_reported_and_raised(tmp_path: Path) -> None:
    f = tmp_path / "robot.toml"
    f.write_text(
        "[robot]\nmass = 20.0\n[limits]\nf_max = 2.0\nkappa_dot_max = 50.0\n"
        "a_wheel_max = 0.5\nv_wheel_max = 0.35\n",
        encoding="utf-8",
    )
    cfg = load_config(f)
    assert len(check_limits(cfg)) == 3
    with pytest.raises(ConfigConflict) as info:
        require_consistent(cfg)
    err = info.value
    assert isinstance(err, YamabicoError)
    assert err.source == str(f) and len(err.messages) == 3
    assert str(f) in str(err) and "8.4" in str(err) and "8.5" in str(err)


@settings(max_examples=examples(60))
@given(
    st.floats(0.05, 2.0), st.floats(1.0, 100.0), st.floats(1.0, 200.0), st.floats(0.05, 0.4),
    st.floats(0.1, 3.0),
)
def test_bounds_derived_at_v_cruise_always_agree(
    v: float, mass: float, f_max: float, w: float, a: float
) -> None:
    """With v_cruise given the planner derives the bounds from 8.4 and 8.5 itself: those
    two checks must pass (to rounding), only the wheel-speed checks can object."""
    cfg = RobotConfig(
        robot=RobotSection(half_tread=w, mass=mass),
        limits_section=LimitsSection(
            v_cruise=v, f_max=f_max, a_wheel_max=a, v_reverse=min(v, 0.2)
        ),
    )
    assert [m for m in check_limits(cfg) if "(8.4)" in m or "(8.5)" in m] == []


@settings(max_examples=examples(60))
@given(st.floats(0.05, 1.5), st.floats(0.5, 5.0), st.floats(0.3, 3.0))
def test_wheel_speed_check_matches_its_formula(v: float, kappa: float, vmax: float) -> None:
    cfg = RobotConfig(
        limits_section=LimitsSection(
            kappa_max=kappa, v_cruise=v, v_wheel_max=vmax, v_reverse=0.01, a_wheel_max=100.0
        ),
    )
    expect = (1 + 0.165 * kappa) * v > vmax * (1 + 1e-9)
    assert bool(check_limits(cfg)) == expect
