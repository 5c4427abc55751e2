"""The TOML robot configuration: defaults, partial files, physics, errors naming the key."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import (
    METHODS,
    ConfigError,
    ExtraSection,
    RobotConfig,
    SonarSection,
    load_config,
    load_config_file,
    parse_config,
    parse_config_file,
)
from planner.errors import PlannerError
from planner.limits import Limits
from tests.budget import examples


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_defaults_are_the_contract() -> None:
    cfg = load_config(None)
    assert cfg.robot.r0 == 0.25
    assert cfg.kappa_max == 2.0 and cfg.kappa_dot_max == 8.0
    assert (cfg.sonar.w_min, cfg.sonar.w_max, cfg.sonar.w0) == (0.4, 1.6, 1.0)
    assert (cfg.safety.delta_r, cfg.safety.delta_e) == (0.0, 0.0)
    assert (cfg.planner.method, cfg.planner.max_maneuvers, cfg.planner.threads) == (
        "sensor", 3, 0)
    assert (cfg.cost.model, cfg.cost.c1, cfg.cost.c2, cfg.cost.turn_penalty,
            cfg.cost.reversal_penalty, cfg.cost.stop_penalty) == ("sonar", 1.0, 2.0, 0.0, 5.0,
                                                                 5.0)
    assert cfg.limits() == Limits(0.25, 2.0, 8.0)
    assert cfg.limit_sources() == {"kappa_max": "default", "kappa_dot_max": "default"}
    assert cfg == RobotConfig()


def test_partial_file_keeps_the_other_defaults(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "[sonar]\nw_min = 0.5\nw_max = 2.5\n[robot]\nr0 = 0.3\n"))
    assert cfg.sonar.w0 == 1.5  # the middle of the given range
    assert cfg.robot.r0 == 0.3 and cfg.kappa_max == 2.0
    assert cfg.cost.c2 == 2.0
    assert cfg.source == str(tmp_path / "robot.toml")


def test_bumpers_grow_the_planning_radius() -> None:
    cfg = parse_config({"safety": {"delta_r": 0.05, "delta_e": 0.02}})
    assert cfg.limits().r0 == pytest.approx(0.32)
    assert cfg.robot.r0 == 0.25


def test_physics_derives_missing_bounds_and_the_tighter_wins() -> None:
    # 8.4: kappa = F / (m v^2) = 20 / (20 * 0.25) = 4; 8.5: kdot = a / (W v^2) = 1/(0.2*0.25)
    phys: dict[str, dict[str, float]] = {
        "robot": {"mass": 20.0, "half_tread": 0.2},
        "limits": {"v_cruise": 0.5, "f_max": 20.0},
    }
    cfg = parse_config(phys)
    assert cfg.kappa_max == pytest.approx(4.0)
    assert cfg.kappa_dot_max == pytest.approx(20.0)
    assert cfg.limit_sources() == {"kappa_max": "physics", "kappa_dot_max": "physics"}
    both = parse_config({**phys, "limits": {**phys["limits"], "kappa_max": 3.0,
                                            "kappa_dot_max": 30.0}})
    assert both.kappa_max == 3.0  # the file is tighter
    assert both.kappa_dot_max == pytest.approx(20.0)  # physics is tighter
    assert both.limit_sources() == {"kappa_max": "config", "kappa_dot_max": "physics"}
    # without mass and f_max only kappa_dot_max can be derived
    part = parse_config({"limits": {"v_cruise": 1.0}})
    assert part.kappa_max == 2.0
    assert part.kappa_dot_max == pytest.approx(1.0 / 0.165)
    # a faster cruise gives tighter bounds
    fast = parse_config({**phys, "limits": {**phys["limits"], "v_cruise": 1.0}})
    assert fast.kappa_max < cfg.kappa_max and fast.kappa_dot_max < cfg.kappa_dot_max


@pytest.mark.parametrize(
    ("doc", "key", "words"),
    [
        ({"sonar": {"w_min": 0.2}}, "w_min",
         "[sonar] w_min = 0.2 must be greater than [robot] r0 = 0.25"),
        ({"sonar": {"w_min": 0.3}, "safety": {"delta_r": 0.1}}, "w_min",
         "planning radius"),
        ({"sonar": {"w_max": 0.4}}, "w_max", "[sonar] w_max = 0.4 must be greater than"),
        ({"sonar": {"w0": 2.0}}, "w0", "[sonar] w0 = 2.0 must lie in the sonar range"),
        ({"sonar": {"w0": 0.3}}, "w0", "w0 = 0.3"),
        ({"robot": {"r0": -0.1}}, "r0", "[robot] r0 = -0.1 must be > 0"),
        ({"robot": {"r0": 0}}, "r0", "must be > 0"),
        ({"limits": {"kappa_max": float("nan")}}, "kappa_max",
         "kappa_max = nan must be a finite number"),
        ({"limits": {"kappa_dot_max": float("inf")}}, "kappa_dot_max", "finite"),
        ({"limits": {"kappa_max": "2"}}, "kappa_max", "must be a number, got str"),
        ({"limits": {"kappa_max": True}}, "kappa_max", "must be a number, got bool"),
        ({"safety": {"delta_r": -0.01}}, "delta_r", "must be >= 0"),
        ({"planner": {"method": "voronoi"}}, "method",
         "'sensor', 'freeway', 'visibility', 'nominal'"),
        ({"planner": {"max_maneuvers": 2.5}}, "max_maneuvers", "whole number"),
        ({"planner": {"max_maneuvers": -1}}, "max_maneuvers", "whole number"),
        ({"planner": {"threads": -1}}, "threads", "[planner] threads = -1 must be a whole"),
        ({"planner": {"threads": 1.5}}, "threads", "whole number"),
        ({"planner": {"threads": True}}, "threads", "whole number"),
        ({"cost": {"c1": 3.0}}, "c2", "[cost] c2 = 2.0 must be at least [cost] c1 = 3.0"),
        ({"cost": {"model": "time"}}, "model",
         "[cost] model = \"time\" must be one of 'sonar', 'length'"),
        ({"cost": {"model": 1}}, "model", "[cost] model = 1 must be one of"),
        ({"cost": {"stop_penalty": -1.0}}, "stop_penalty", "[cost] stop_penalty = -1.0 must be"),
        ({"robot": {"radius": 0.3}}, "radius", "unknown key [robot] radius"),
    ],
)
def test_bad_values_name_the_file_and_the_key(doc: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(doc, "robot.toml")
    message = str(info.value)
    assert message.startswith("robot.toml: ")
    assert words in message
    assert info.value.key == key
    assert isinstance(info.value, PlannerError)


def test_unknown_sections_and_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"robot.toml: unknown section \[motors\]"):
        load_config(write(tmp_path, "[motors]\nx = 1\n"))
    with pytest.raises(ConfigError, match=r"robot.toml: \[robot\] must be a table"):
        load_config(write(tmp_path, "robot = 3\n"))
    with pytest.raises(ConfigError, match=r"robot\.toml: malformed TOML"):
        load_config(write(tmp_path, "[robot\n"))
    with pytest.raises(ConfigError, match=r"nope\.toml: no such file"):
        load_config(tmp_path / "nope.toml")
    # TOML's own nan is refused too
    with pytest.raises(ConfigError, match=r"\[sonar\] w_max = nan"):
        load_config(write(tmp_path, "[sonar]\nw_max = nan\n"))


@dataclass(frozen=True)
class Motors:
    """A section another program might add."""

    current: float = 10.0
    offset: float = 0.0


MOTORS = {"motors": ExtraSection(Motors, frozenset({"current"}))}


def test_extra_sections_are_parsed_as_strictly_as_the_planners(tmp_path: Path) -> None:
    doc = {"robot": {"r0": 0.2}, "motors": {"current": 5}}
    parsed = parse_config_file(doc, "robot.toml", extra=MOTORS)
    assert parsed.config == parse_config({"robot": {"r0": 0.2}})
    assert parsed.extra["motors"] == Motors(current=5.0)
    assert parse_config_file({}, extra=MOTORS).extra["motors"] == Motors()  # defaults
    loaded = load_config_file(write(tmp_path, "[motors]\noffset = 0.5\n"), extra=MOTORS)
    assert loaded.extra["motors"] == Motors(offset=0.5)
    assert loaded.config.source == str(tmp_path / "robot.toml")
    for bad, words in (({"current": 0}, "[motors] current = 0 must be > 0"),
                       ({"offset": -1.0}, "[motors] offset = -1.0 must be >= 0"),
                       ({"torque": 1.0}, "unknown key [motors] torque (known keys: current, "
                                         "offset)")):
        with pytest.raises(ConfigError) as info:
            parse_config_file({"motors": bad}, "robot.toml", extra=MOTORS)
        assert str(info.value).startswith("robot.toml: ") and words in str(info.value)
        assert info.value.section == "motors"
    # The planner alone knows only its own sections, and lists the extra ones when asked.
    with pytest.raises(ConfigError, match=r"unknown section \[motors\] \(known sections: "
                                          r"robot, limits, sonar, safety, planner, cost\)"):
        parse_config({"motors": {"current": 5}}, "robot.toml")
    with pytest.raises(ConfigError, match=r"known sections: .*cost, motors\)"):
        parse_config_file({"gears": {}}, "robot.toml", extra=MOTORS)
    with pytest.raises(ValueError, match="planner's own"):
        parse_config_file({}, extra={"robot": ExtraSection(Motors)})
    with pytest.raises(ValueError, match="no keys"):
        ExtraSection(Motors, frozenset({"voltage"}))


def test_digest_covers_exactly_the_net_parameters() -> None:
    base = RobotConfig().digest()
    assert len(base) == 64
    for doc in (
        {"robot": {"r0": 0.3}},
        {"safety": {"delta_e": 0.01}},
        {"limits": {"kappa_max": 1.9}},
        {"limits": {"kappa_dot_max": 3.0}},
        {"sonar": {"w0": 1.2}},
        {"sonar": {"w_max": 1.7}},
        {"sonar": {"w_min": 0.45}},
        {"limits": {"v_cruise": 1.0}},  # derives a tighter kappa_dot_max
    ):
        assert parse_config(doc).digest() != base, doc
    same: tuple[dict[str, dict[str, object]], ...] = (
        {"cost": {"c2": 4.0}},
        {"cost": {"model": "length", "stop_penalty": 1.0}},
        {"planner": {"method": "freeway"}},
        {"limits": {"kappa_max": 2.0}},  # the default, written out
        {"sonar": {"w0": 1.0}},
        {"limits": {"v_wheel_max": 2.0}},
    )
    for doc2 in same:
        assert parse_config(doc2).digest() == base, doc2


@settings(max_examples=examples(60))
@given(
    st.fixed_dictionaries(
        {},
        optional={
            "r0": st.floats(0.05, 0.35),
            "w_min_extra": st.floats(0.01, 0.5),
            "span": st.floats(0.1, 2.0),
            "w0_frac": st.floats(0.0, 1.0),
            "kappa_max": st.floats(0.1, 10.0),
            "v_cruise": st.floats(0.05, 2.0),
            "mass": st.floats(1.0, 100.0),
            "f_max": st.floats(1.0, 200.0),
            "delta_r": st.floats(0.0, 0.05),
            "method": st.sampled_from(["sensor", "freeway", "visibility", "nominal"]),
            "k": st.integers(0, 6),
        },
    )
)
def test_to_toml_round_trips(values: dict) -> None:
    doc: dict = {}
    r0 = values.get("r0", 0.25)
    doc.setdefault("robot", {})["r0"] = r0
    if "mass" in values:
        doc["robot"]["mass"] = values["mass"]
    if "delta_r" in values:
        doc["safety"] = {"delta_r": values["delta_r"]}
    w_min = r0 + values.get("delta_r", 0.0) + values.get("w_min_extra", 0.2)
    w_max = w_min + values.get("span", 1.0)
    doc["sonar"] = {"w_min": w_min, "w_max": w_max}
    if "w0_frac" in values:
        doc["sonar"]["w0"] = min(w_max, max(w_min, w_min + values["w0_frac"] * (w_max - w_min)))
    limits = {k: values[k] for k in ("kappa_max", "v_cruise", "f_max") if k in values}
    if limits:
        doc["limits"] = limits
    if "method" in values or "k" in values:
        doc["planner"] = {k2: values[k1] for k1, k2 in (("method", "method"),
                                                        ("k", "max_maneuvers")) if k1 in values}
    cfg = parse_config(doc)
    back = parse_config(tomllib.loads(cfg.to_toml()))
    assert back == cfg
    assert back.digest() == cfg.digest()
    assert back.limits() == cfg.limits()
    assert math.isfinite(cfg.kappa_max) and cfg.kappa_max > 0


def test_sonar_section_w0_defaults_to_the_middle() -> None:
    assert SonarSection(w_min=0.5, w_max=1.5).w0 == 1.0
    assert SonarSection(w0=0.7).w0 == 0.7


@pytest.mark.parametrize("method", ["sensor", "freeway", "visibility", "nominal"])
def test_every_global_layer_method_is_accepted(method: str) -> None:
    assert parse_config({"planner": {"method": method}}).planner.method == method
    assert method in METHODS
