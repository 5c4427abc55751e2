"""The daemon's ``robot.toml``: the planner's sections and ``[control]``, strictly checked."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import ConfigError, RobotConfig, parse_config
from tests.budget import examples
from yamabico.config import ControlSection, DaemonConfig, load_daemon_config, parse_daemon_config


@pytest.mark.parametrize(
    ("doc", "key", "words"),
    [
        ({"control": {"rate_hz": 0.0}}, "rate_hz", "[control] rate_hz = 0.0 must be > 0"),
        ({"control": {"goal_tolerance": 0.0}}, "goal_tolerance",
         "[control] goal_tolerance = 0.0 must be > 0"),
        ({"control": {"k_y": -1.0}}, "k_y", "[control] k_y = -1.0 must be > 0"),
        ({"control": {"k_x": "fast"}}, "k_x", "must be a number, got str"),
        ({"control": {"k_z": 1.0}}, "k_z", "unknown key [control] k_z (known keys: rate_hz, "),
        ({"robot": {"radius": 0.3}}, "radius", "unknown key [robot] radius"),
        ({"sonar": {"w_min": 0.2}}, "w_min", "must be greater than [robot] r0 = 0.25"),
        # Bounds from what the loop and the physics serve.
        ({"control": {"rate_hz": 1e9}}, "rate_hz", "[control] rate_hz = 1000000000.0 must be "
         "within [20, 1000]"),
        ({"control": {"rate_hz": 1e-9}}, "rate_hz", "must be within [20, 1000]"),
        ({"control": {"rate_hz": 50.0, "k_x": 60.0}}, "k_x",
         "[control] k_x = 60.0 is too fast for [control] rate_hz = 50.0"),
        ({"control": {"k_theta": 70.0}}, "k_theta", "k_theta * v_wheel_max / rate_hz"),
        ({"control": {"goal_heading_tolerance_deg": 200.0}}, "goal_heading_tolerance_deg",
         "must be at most 180"),
        ({"control": {"wheel_fault_time": 0.6}}, "wheel_fault_time",
         "must be within [2 / rate_hz, 0.5] = [0.02, 0.5] s"),
        ({"control": {"rate_hz": 40.0, "wheel_fault_time": 0.04}}, "wheel_fault_time",
         "[0.05, 0.5] s"),
        ({"control": {"wheel_response_time": 2.0}}, "wheel_response_time", "at most 0.5 s"),
        ({"control": {"wheel_speed_window": 0.3}}, "wheel_speed_window",
         "[1 / rate_hz, wheel_fault_time] = [0.01, 0.2] s"),
        ({"control": {"wheel_speed_tolerance": 0.0}}, "wheel_speed_tolerance", "must be > 0"),
        ({"control": {"wheel_speed_tolerance_rel": -0.1}}, "wheel_speed_tolerance_rel",
         "must be >= 0"),
        ({"control": {"sonar_reject_share": 1.5}}, "sonar_reject_share", "at most 1"),
        ({"control": {"sonar_min_readings": 2.5}}, "sonar_min_readings", "a whole number"),
        ({"control": {"rate_hz": 10**400}}, "rate_hz", "must be a finite number"),
        ({"control": {"realtime_priority": 99}}, "realtime_priority", "in [0, 98]"),
        ({"control": {"realtime_priority": 1.5}}, "realtime_priority", "in [0, 98]"),
    ],
)
def test_bad_values_name_the_file_and_the_key(doc: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_daemon_config(doc, "robot.toml")
    assert str(info.value).startswith("robot.toml: ") and words in str(info.value)
    assert info.value.key == key


def test_control_section_is_accepted_and_defaults_are_kept() -> None:
    cfg = parse_daemon_config({"control": {"rate_hz": 100, "k_x": 5.0, "k_y": 30.0,
                                           "k_theta": 8.0}})
    assert cfg.control == ControlSection(rate_hz=100.0, k_x=5.0, k_y=30.0, k_theta=8.0)
    assert isinstance(cfg.control.rate_hz, float)
    assert cfg.robot_config == RobotConfig()
    assert parse_daemon_config({}) == DaemonConfig() == load_daemon_config(None)
    assert DaemonConfig().control == ControlSection(
        rate_hz=100.0, k_x=10.0, k_y=64.0, k_theta=16.0, settle_timeout=3.0,
        goal_tolerance=0.03, goal_heading_tolerance_deg=2.0)


def test_one_file_configures_planner_and_daemon(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[robot]\nr0 = 0.2\n[control]\nsettle_timeout = 1.5\n")
    cfg = load_daemon_config(path)
    assert cfg.source == str(path) and cfg.robot_config.robot.r0 == 0.2
    assert cfg.control.settle_timeout == 1.5
    # [control] is the daemon's: it does not change the net's parameters.
    assert cfg.robot_config.digest() == parse_config({"robot": {"r0": 0.2}}).digest()
    # The planner alone refuses the section it does not know.
    with pytest.raises(ConfigError, match=r"unknown section \[control\]"):
        parse_config({"control": {"k_x": 3.0}}, str(path))
    path.write_text("[motors]\nx = 1\n")
    with pytest.raises(ConfigError, match=r"robot.toml: unknown section \[motors\] "
                                          r"\(known sections: .*cost, control\)"):
        load_daemon_config(path)
    with pytest.raises(ConfigError, match=r"nope.toml: no such file"):
        load_daemon_config(tmp_path / "nope.toml")


#: Values of every [control] key that the bounds accept together (rate_hz >= 100 keeps the
#: gains' and the fault time's bounds, which scale with the rate, out of the way).
_CONTROL_VALUES: dict[str, st.SearchStrategy[float]] = {
    "rate_hz": st.floats(100.0, 1000.0),
    "k_x": st.floats(0.001, 100.0),
    "k_y": st.floats(0.001, 1000.0),
    "k_theta": st.floats(0.001, 66.0),
    "settle_timeout": st.floats(0.001, 1000.0),
    "goal_tolerance": st.floats(0.001, 1.0),
    "goal_heading_tolerance_deg": st.floats(0.001, 180.0),
    "wheel_speed_tolerance": st.floats(0.001, 1.0),
    "wheel_speed_tolerance_rel": st.floats(0.0, 1.0),
    "wheel_fault_time": st.floats(0.05, 0.5),
    "wheel_response_time": st.floats(0.001, 0.5),
    "wheel_speed_window": st.floats(0.01, 0.02),
    "sonar_check_window": st.floats(0.001, 60.0),
    "sonar_reject_share": st.floats(0.001, 1.0),
    "sonar_min_readings": st.integers(1, 1000).map(float),
    "realtime_priority": st.integers(0, 98).map(float),
}


def test_the_round_trip_covers_every_key() -> None:
    assert set(_CONTROL_VALUES) == {f.name for f in dataclasses.fields(ControlSection)}


@settings(max_examples=examples(40))
@given(st.fixed_dictionaries({}, optional=_CONTROL_VALUES), st.floats(0.05, 0.35))
def test_to_toml_round_trips(control: dict[str, float], r0: float) -> None:
    cfg = parse_daemon_config({"robot": {"r0": r0}, "sonar": {"w_min": r0 + 0.1},
                               "control": control})
    assert parse_daemon_config(tomllib.loads(cfg.to_toml())) == cfg
