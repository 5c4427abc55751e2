"""Robot configuration: the TOML file that gives the planner its robot and its limits.

Every key has a default for a Yamabico-11-like robot, so a file may give only some keys
(or none). The keys are a contract that users and the onboard application rely on::

    [robot]
    r0 = 0.25             # disc radius [m]
    half_tread = 0.165    # W, half the distance between the wheels [m]
    wheel_radius = 0.05   # [m]
    mass = 20.0           # [kg], only for deriving kappa_max (no default)

    [limits]
    kappa_max = 2.0       # [1/m]
    kappa_dot_max = 8.0   # [1/m^2]: wheel acceleration W v^2 kappa_dot = 0.2 m/s^2 at 0.4 m/s
    v_cruise = 0.3        # cruise speed [m/s], only for deriving the limits (no default)
    f_max = 30.0          # largest friction force wheels/floor [N] (no default)
    a_wheel_max = 1.0     # largest wheel acceleration [m/s^2]
    v_reverse = 0.2       # speed of backward pieces [m/s]
    v_wheel_max = 1.5     # largest wheel speed [m/s]

    [sonar]
    w_min = 0.4           # sonar range [m]
    w_max = 1.6
    w0 = 1.0              # distance of wall spines [m], default (w_min + w_max) / 2

    [safety]
    delta_r = 0.0         # dead-reckoning bumper (VIII.E) [m]
    delta_e = 0.0         # initial-configuration error bumper (VIII.E) [m]

    [planner]
    method = "sensor"     # or "freeway", "visibility", "nominal"
    max_maneuvers = 3     # k, the cap on maneuvers of an end portion
    threads = 0           # threads of the compiled loops while planning (0: one per core)
    lane_spacing = 0.0    # parallel spines closer than this are one lane [m] (0: all kept)

    [cost]
    model = "sonar"       # the search cost of plan, sim and daemon: "sonar" (8.6) or "length"
    c1 = 1.0              # cost per metre along a wall within sonar range (8.6)
    c2 = 2.0              # cost per metre elsewhere
    turn_penalty = 0.0    # per smoothed turn
    reversal_penalty = 5.0  # per cusp
    stop_penalty = 5.0    # per stop that is not a cusp (the robot halts and goes on)

Sections of other programs
--------------------------
The same file may carry sections that are not the planner's (the onboard daemon's
``[control]``). The program that reads them registers them with
:func:`parse_config_file` or :func:`load_config_file` (``extra``: a name and an
:class:`ExtraSection` each), which check their keys as strictly as the planner's and
return them with the :class:`RobotConfig` in a :class:`ConfigFile`; :func:`parse_config`
and :func:`load_config` know only the planner's sections and refuse any other.

Limits from physics (VIII.B)
----------------------------
With a cruise speed ``v = [limits] v_cruise``, equation 8.4 gives
``kappa_max = f_max / (mass v^2)`` (needs ``[robot] mass`` and ``[limits] f_max``) and
equation 8.5 gives ``kappa_dot_max = a_wheel_max / (half_tread v^2)``. A bound that the
file does not give comes from physics when physics can give it, else from the default;
where the file gives a bound and physics gives one too, the tighter (smaller) one wins
(reading notes, "World and robot"). Without ``v_cruise`` no bound is derived.

The planning radius is ``r0 + delta_r + delta_e`` (the bumpers of VIII.E); it is what
:meth:`RobotConfig.limits` returns as ``Limits.r0``.

Every number must be finite (an integer of hundreds of digits is not) and at most a
bound that the physics of an office robot leaves room for (``_UPPER``: lengths of the robot
10 m, sonar ranges 100 m, speeds 100 m/s, ``kappa_max`` 1e3 1/m, ``max_maneuvers`` 10,
...). Whether the robot fits the map is the net's check (:mod:`planner.roadmaps`).

Errors name the file and the key: ``robot.toml: [sonar] w_min = 0.2 must be greater than
[robot] r0 = 0.25``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from planner.errors import PlannerError
from planner.limits import Limits

#: Default bounds when neither the file nor physics gives them.
DEFAULT_KAPPA_MAX = 2.0
DEFAULT_KAPPA_DOT_MAX = 8.0

#: Planning methods of the global layer: the two spine nets (III.D), the kinematically
#: constrained visibility net (III.B, V.B) and the nominal configuration net (III.C, V.C).
METHODS = ("sensor", "freeway", "visibility", "nominal")


class ConfigError(PlannerError):
    """A robot configuration is invalid.

    Parameters
    ----------
    reason
        What is wrong, with the key and its value.
    source
        File (or other source) the configuration came from.
    section, key
        Where the bad value is, ``None`` when the whole file is concerned.
    """

    def __init__(
        self,
        reason: str,
        *,
        source: str | None = None,
        section: str | None = None,
        key: str | None = None,
    ) -> None:
        self.reason = reason
        self.source = source
        self.section = section
        self.key = key
        super().__init__(f"{source}: {reason}" if source else reason)


@dataclass(frozen=True)
class RobotSection:
    """``[robot]``: the disc robot and its drive.

    Parameters
    ----------
    r0
        Radius of the disc [m] (bumpers excluded).
    half_tread
        W, half the distance between the wheels [m].
    wheel_radius
        Wheel radius [m].
    mass
        Mass [kg], ``None`` when unknown (needed only to derive kappa_max by 8.4).
    """

    r0: float = 0.25
    half_tread: float = 0.165
    wheel_radius: float = 0.05
    mass: float | None = None


@dataclass(frozen=True)
class LimitsSection:
    """``[limits]``: curvature bounds as given, and the speeds that can derive them.

    The attribute of :class:`RobotConfig` is ``limits_section`` (``limits()`` is the
    :class:`~planner.limits.Limits` for planning). ``kappa_max`` and ``kappa_dot_max`` are
    ``None`` when the file does not give them;
    :meth:`RobotConfig.kappa_max` and :meth:`RobotConfig.kappa_dot_max` resolve them.

    Parameters
    ----------
    kappa_max
        Largest curvature [1/m], or ``None``.
    kappa_dot_max
        Largest curvature rate [1/m^2], or ``None``.
    v_cruise
        Cruise speed [m/s] for 8.4 and 8.5, or ``None`` (no derivation).
    f_max
        Largest friction force between wheels and floor [N], or ``None``.
    a_wheel_max
        Largest wheel acceleration [m/s^2].
    v_reverse
        Speed of backward pieces [m/s].
    v_wheel_max
        Largest wheel speed [m/s].
    """

    kappa_max: float | None = None
    kappa_dot_max: float | None = None
    v_cruise: float | None = None
    f_max: float | None = None
    a_wheel_max: float = 1.0
    v_reverse: float = 0.2
    v_wheel_max: float = 1.5


@dataclass(frozen=True)
class SonarSection:
    """``[sonar]``: the sonar range [w_min, w_max] [m] and the spine distance w0 [m].

    ``w0`` defaults to the middle of the range (thesis III.D.3).
    """

    w_min: float = 0.4
    w_max: float = 1.6
    w0: float = field(default=math.nan)

    def __post_init__(self) -> None:
        if isinstance(self.w0, float) and math.isnan(self.w0):
            object.__setattr__(self, "w0", 0.5 * (self.w_min + self.w_max))


@dataclass(frozen=True)
class SafetySection:
    """``[safety]``: the bumpers of VIII.E [m], added to r0 for planning."""

    delta_r: float = 0.0
    delta_e: float = 0.0


@dataclass(frozen=True)
class PlannerSection:
    """``[planner]``: the global layer's method, the cap k on end-portion maneuvers, the
    threads of the compiled loops while a query plans (``0``: one per core, numba's
    default; ``1`` leaves the other cores to the control loop), and the spacing below
    which parallel spines of the spine methods are one lane [m] (``0``: every spine;
    :mod:`planner.roadmaps.lanes`)."""

    method: str = "sensor"
    max_maneuvers: int = 3
    threads: int = 0
    lane_spacing: float = 0.0


#: The search costs ``[cost] model`` may name.
COST_MODELS = ("sonar", "length")


@dataclass(frozen=True)
class CostSection:
    """``[cost]``: the search cost, its weights (8.6) and per-event penalties.

    Parameters
    ----------
    model
        The cost every query plans with unless it names another: ``"sonar"`` (8.6 with
        ``c1``, ``c2`` and the penalties; the robot localises only where its sonars see
        walls, which is what the sensor-oriented net and this cost are for) or
        ``"length"`` (plain path length, no penalties).
    c1
        Cost per metre of straight runs parallel to a wall within sonar range.
    c2
        Cost per metre elsewhere (``c2 >= c1``; equal weights give plain length).
    turn_penalty
        Added per smoothed turn.
    reversal_penalty
        Added per change of direction (cusp).
    stop_penalty
        Added per stop that is not a cusp: the robot halts between two pieces driven the
        same way (a curvature jump it cannot take moving), which costs time as a cusp does.
    """

    model: str = "sonar"
    c1: float = 1.0
    c2: float = 2.0
    turn_penalty: float = 0.0
    reversal_penalty: float = 5.0
    stop_penalty: float = 5.0


_SECTIONS: Mapping[str, type[Any]] = MappingProxyType({
    "robot": RobotSection,
    "limits": LimitsSection,
    "sonar": SonarSection,
    "safety": SafetySection,
    "planner": PlannerSection,
    "cost": CostSection,
})

#: Keys that must be > 0 (the rest of the numbers must be >= 0).
_POSITIVE = frozenset({
    ("robot", "r0"), ("robot", "half_tread"), ("robot", "wheel_radius"), ("robot", "mass"),
    ("limits", "kappa_max"), ("limits", "kappa_dot_max"), ("limits", "v_cruise"),
    ("limits", "f_max"), ("limits", "a_wheel_max"), ("limits", "v_reverse"),
    ("limits", "v_wheel_max"),
    ("sonar", "w_min"), ("sonar", "w_max"), ("sonar", "w0"),
    ("cost", "c1"), ("cost", "c2"),
})


#: Largest values the physics of a robot in an office building leaves room for, with why;
#: beyond them a number is a typo, and squares of it overflow in the geometry.
_UPPER: Mapping[tuple[str, str], tuple[float, str]] = MappingProxyType({
    ("robot", "r0"): (10.0, "m: a disc robot that passes office doors"),
    ("robot", "half_tread"): (10.0, "m"),
    ("robot", "wheel_radius"): (10.0, "m"),
    ("robot", "mass"): (1e5, "kg"),
    ("limits", "kappa_max"): (1e3, "1/m: a turning radius of 1 mm"),
    ("limits", "kappa_dot_max"): (1e6, "1/m^2"),
    ("limits", "v_cruise"): (100.0, "m/s"),
    ("limits", "f_max"): (1e7, "N"),
    ("limits", "a_wheel_max"): (1e3, "m/s^2"),
    ("limits", "v_reverse"): (100.0, "m/s"),
    ("limits", "v_wheel_max"): (100.0, "m/s"),
    ("sonar", "w_min"): (100.0, "m: beyond any sonar's reach"),
    ("sonar", "w_max"): (100.0, "m: beyond any sonar's reach"),
    ("sonar", "w0"): (100.0, "m: beyond any sonar's reach"),
    ("safety", "delta_r"): (10.0, "m"),
    ("safety", "delta_e"): (10.0, "m"),
    ("planner", "max_maneuvers"): (10, "each level of maneuvers multiplies the end "
                                   "portions' work"),
    ("planner", "threads"): (1024, "threads"),
    ("planner", "lane_spacing"): (10.0, "m"),
    ("cost", "c1"): (1e6, "per metre"),
    ("cost", "c2"): (1e6, "per metre"),
    ("cost", "turn_penalty"): (1e6, "per turn"),
    ("cost", "reversal_penalty"): (1e6, "per reversal"),
})


#: The net parameters written only where they differ from these values (a net file
#: written before such a key existed was built with its value here).
NET_OPTIONAL: Mapping[str, float] = MappingProxyType({"lane_spacing": 0.0})


@dataclass(frozen=True)
class RobotConfig:
    """The whole configuration; build it with :func:`load_config` or :func:`parse_config`.

    Construct directly (``RobotConfig(sonar=SonarSection(w_min=0.5))``) only with values
    that :func:`check_config` accepts; :func:`parse_config` checks them.
    """

    robot: RobotSection = field(default_factory=RobotSection)
    limits_section: LimitsSection = field(default_factory=LimitsSection)
    sonar: SonarSection = field(default_factory=SonarSection)
    safety: SafetySection = field(default_factory=SafetySection)
    planner: PlannerSection = field(default_factory=PlannerSection)
    cost: CostSection = field(default_factory=CostSection)
    source: str | None = field(default=None, compare=False)

    # -------------------------------------------------------------- derived values

    @property
    def r_planning(self) -> float:
        """The planning radius ``r0 + delta_r + delta_e`` [m]."""
        return self.robot.r0 + self.safety.delta_r + self.safety.delta_e

    def kappa_max_physics(self) -> float | None:
        """kappa_max from 8.4 at the cruise speed [1/m], ``None`` without the inputs."""
        v, f, m = self.limits_section.v_cruise, self.limits_section.f_max, self.robot.mass
        if v is None or f is None or m is None:
            return None
        return f / (m * v * v)

    def kappa_dot_max_physics(self) -> float | None:
        """kappa_dot_max from 8.5 at the cruise speed [1/m^2], ``None`` without ``v_cruise``."""
        v = self.limits_section.v_cruise
        if v is None:
            return None
        return self.limits_section.a_wheel_max / (self.robot.half_tread * v * v)

    @property
    def kappa_max(self) -> float:
        """The effective curvature bound [1/m] (given, physics, the tighter, or default)."""
        return _resolve(self.limits_section.kappa_max, self.kappa_max_physics(), DEFAULT_KAPPA_MAX)

    @property
    def kappa_dot_max(self) -> float:
        """The effective curvature-rate bound [1/m^2] (as :attr:`kappa_max`)."""
        return _resolve(
            self.limits_section.kappa_dot_max, self.kappa_dot_max_physics(), DEFAULT_KAPPA_DOT_MAX
        )

    def limit_sources(self) -> dict[str, str]:
        """Where each effective bound comes from: ``"config"``, ``"physics"`` or ``"default"``."""
        out = {}
        for name, given, phys in (
            ("kappa_max", self.limits_section.kappa_max, self.kappa_max_physics()),
            ("kappa_dot_max", self.limits_section.kappa_dot_max, self.kappa_dot_max_physics()),
        ):
            if given is None:
                out[name] = "default" if phys is None else "physics"
            else:
                out[name] = "physics" if phys is not None and phys < given else "config"
        return out

    def limits(self) -> Limits:
        """Limits for planning: the planning radius and the effective bounds."""
        return Limits(self.r_planning, self.kappa_max, self.kappa_dot_max)

    # -------------------------------------------------------------- digest, TOML

    def net_parameters(self) -> dict[str, float]:
        """The parameters a spine net depends on (planning r0, bounds, sonar range, w0,
        and the lane spacing where it is not 0: a net built before the key existed is the
        net of spacing 0, and keeps its digest)."""
        out = {
            "r0": float(self.r_planning),
            "kappa_max": float(self.kappa_max),
            "kappa_dot_max": float(self.kappa_dot_max),
            "w_min": float(self.sonar.w_min),
            "w_max": float(self.sonar.w_max),
            "w0": float(self.sonar.w0),
        }
        for key, value in (("lane_spacing", self.planner.lane_spacing),):
            if value != NET_OPTIONAL[key]:
                out[key] = float(value)
        return out

    def digest(self) -> str:
        """sha256 (hex) of :meth:`net_parameters` in canonical form.

        Numbers are written with ``repr`` (shortest round-trip form), so two configs that
        give the same effective parameters, however they were written, share a digest.
        """
        canon = json.dumps(
            {k: repr(v) for k, v in sorted(self.net_parameters().items())},
            sort_keys=True,
            separators=(",", ":"),
        )
        return hashlib.sha256(canon.encode("utf-8")).hexdigest()

    def to_toml(self) -> str:
        """The configuration as TOML text; :func:`parse_config` reads it back equal.

        Bounds not given (``None``) are left out, so that they stay derived on reload.
        """
        return "\n".join(section_toml(name, getattr(self, _attr(name))) for name in _SECTIONS)


@dataclass(frozen=True)
class ExtraSection:
    """A section that another program adds to the file: a frozen dataclass of numbers.

    Parameters
    ----------
    cls
        The dataclass; its fields are the section's keys, with their defaults.
    positive
        Keys that must be > 0 (every other number must be >= 0, except ``signed`` ones).
    signed
        Keys that may be any finite number.
    """

    cls: type[Any]
    positive: frozenset[str] = frozenset()
    signed: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        if not dataclasses.is_dataclass(self.cls):
            raise ValueError(f"an extra section is a dataclass, got {self.cls!r}")
        unknown = (self.positive | self.signed) - {f.name for f in dataclasses.fields(self.cls)}
        if unknown:
            raise ValueError(f"{self.cls.__name__} has no keys {sorted(unknown)}")


@dataclass(frozen=True)
class ConfigFile:
    """A parsed file: the planner's configuration and the extra sections asked for.

    Parameters
    ----------
    config
        The planner's sections, checked.
    extra
        Every extra section asked for by its name: the file's values, or the defaults
        when the file does not have the section.
    """

    config: RobotConfig
    extra: Mapping[str, Any]


def section_toml(name: str, section: Any) -> str:
    """The TOML table ``[name]`` of a section dataclass, one line per key (keys whose value
    is ``None`` left out); :func:`parse_config_file` reads it back equal."""
    lines = [f"[{name}]"]
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if value is None:
            continue
        lines.append(f"{f.name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _resolve(given: float | None, physics: float | None, default: float) -> float:
    if given is None:
        return default if physics is None else physics
    return given if physics is None else min(given, physics)


def _attr(section: str) -> str:
    # ``limits`` is a method of RobotConfig (the Limits for planning), so the [limits]
    # section is the attribute ``limits_section``.
    return "limits_section" if section == "limits" else section


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    raise TypeError(f"cannot write {value!r} as TOML")


# ------------------------------------------------------------------ parsing, checks


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _fmt(value: object) -> str:
    text = json.dumps(value) if isinstance(value, str) else repr(value)
    if len(text) > 40:
        # An error message stays one readable line, whatever the file holds.
        text = f"{text[:20]}...{text[-8:]} ({len(text)} characters)"
    return text


def _upper(name: str, key: str, x: float, where: str, source: str | None) -> None:
    bound = _UPPER.get((name, key))
    if bound is not None and x > bound[0]:
        limit, why = bound
        raise ConfigError(f"{where} must be at most {limit:g} ({why})", source=source,
                          section=name, key=key)


def _parse_section(
    name: str, cls: type[Any], positive: frozenset[str], raw: object, source: str | None,
    signed: frozenset[str] = frozenset(),
) -> Any:
    if not isinstance(raw, dict):
        raise ConfigError(
            f"[{name}] must be a table, got {type(raw).__name__}", source=source, section=name
        )
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in fields:
            raise ConfigError(
                f"unknown key [{name}] {key} (known keys: {', '.join(fields)})",
                source=source, section=name, key=key,
            )
        where = f"[{name}] {key} = {_fmt(value)}"
        if (name, key) == ("planner", "method"):
            if not isinstance(value, str) or value not in METHODS:
                raise ConfigError(
                    f"{where} must be one of {', '.join(repr(m) for m in METHODS)}",
                    source=source, section=name, key=key,
                )
            kwargs[key] = value
            continue
        if (name, key) == ("cost", "model"):
            if not isinstance(value, str) or value not in COST_MODELS:
                raise ConfigError(
                    f"{where} must be one of {', '.join(repr(m) for m in COST_MODELS)}",
                    source=source, section=name, key=key,
                )
            kwargs[key] = value
            continue
        if (name, key) in (("planner", "max_maneuvers"), ("planner", "threads")):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ConfigError(
                    f"{where} must be a whole number >= 0", source=source, section=name, key=key
                )
            _upper(name, key, value, where, source)
            kwargs[key] = value
            continue
        if not _number(value):
            raise ConfigError(
                f"{where} must be a number, got {type(value).__name__}",
                source=source, section=name, key=key,
            )
        try:
            x = float(value)
        except OverflowError:  # an integer of hundreds of digits
            x = math.inf
        if not math.isfinite(x):
            raise ConfigError(
                f"{where} must be a finite number", source=source, section=name, key=key
            )
        if key in positive and x <= 0.0:
            raise ConfigError(f"{where} must be > 0", source=source, section=name, key=key)
        if x < 0.0 and key not in signed:
            raise ConfigError(f"{where} must be >= 0", source=source, section=name, key=key)
        _upper(name, key, x, where, source)
        kwargs[key] = x
    return cls(**kwargs)


def check_config(config: RobotConfig) -> None:
    """Check the relations between keys; raise :class:`ConfigError` naming the key.

    Single values are checked while parsing; this checks ``w_min > planning r0``,
    ``w_max > w_min``, ``w_min <= w0 <= w_max`` and ``c2 >= c1``.
    """
    src = config.source
    s = config.sonar
    r0 = config.r_planning
    if config.safety.delta_r or config.safety.delta_e:
        radius = f"the planning radius [robot] r0 + [safety] delta_r + delta_e = {r0!r}"
    else:
        radius = f"[robot] r0 = {config.robot.r0!r}"
    if not s.w_min > r0:
        raise ConfigError(
            f"[sonar] w_min = {s.w_min!r} must be greater than {radius}",
            source=src, section="sonar", key="w_min",
        )
    if not s.w_max > s.w_min:
        raise ConfigError(
            f"[sonar] w_max = {s.w_max!r} must be greater than [sonar] w_min = {s.w_min!r}",
            source=src, section="sonar", key="w_max",
        )
    if not s.w_min <= s.w0 <= s.w_max:
        raise ConfigError(
            f"[sonar] w0 = {s.w0!r} must lie in the sonar range [w_min, w_max] = "
            f"[{s.w_min!r}, {s.w_max!r}]",
            source=src, section="sonar", key="w0",
        )
    c = config.cost
    if not c.c2 >= c.c1:
        raise ConfigError(
            f"[cost] c2 = {c.c2!r} must be at least [cost] c1 = {c.c1!r} "
            "(runs along walls within sonar range are the cheaper ones)",
            source=src, section="cost", key="c2",
        )
    for name, value in (
        ("kappa_max", config.kappa_max), ("kappa_dot_max", config.kappa_dot_max)
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise ConfigError(
                f"[limits] {name} derived from physics is {value!r}; give it explicitly",
                source=src, section="limits", key=name,
            )


def parse_config(obj: object, source: str | None = None) -> RobotConfig:
    """Build a checked :class:`RobotConfig` from a decoded TOML document.

    Parameters
    ----------
    obj
        The decoded document (a dict of sections); only the planner's sections.
    source
        Where it came from, for error messages.
    """
    return parse_config_file(obj, source).config


def parse_config_file(
    obj: object, source: str | None = None, *, extra: Mapping[str, ExtraSection] | None = None
) -> ConfigFile:
    """Parse the planner's sections and the ``extra`` ones of a decoded TOML document.

    Parameters
    ----------
    obj
        The decoded document (a dict of sections).
    source
        Where it came from, for error messages.
    extra
        Sections of other programs that the document may have, by name (after the
        planner's in the list of known sections an unknown one is refused with).

    Raises
    ------
    ConfigError
        An unknown section, an unknown key, a bad value or relation; the message names
        the source, the section and the key.
    ValueError
        An extra section named like one of the planner's.
    """
    extras = dict(extra or {})
    clash = sorted(set(extras) & set(_SECTIONS))
    if clash:
        raise ValueError(f"extra sections {clash} are the planner's own")
    if not isinstance(obj, dict):
        raise ConfigError(f"a config must be a table, got {type(obj).__name__}", source=source)
    known = [*_SECTIONS, *extras]
    sections: dict[str, Any] = {}
    parsed: dict[str, Any] = {name: spec.cls() for name, spec in extras.items()}
    for name, raw in obj.items():
        if name in _SECTIONS:
            positive = frozenset(k for s, k in _POSITIVE if s == name)
            sections[_attr(name)] = _parse_section(name, _SECTIONS[name], positive, raw, source)
        elif name in extras:
            spec = extras[name]
            parsed[name] = _parse_section(name, spec.cls, spec.positive, raw, source,
                                          spec.signed)
        else:
            raise ConfigError(
                f"unknown section [{name}] (known sections: {', '.join(known)})",
                source=source, section=name,
            )
    config = RobotConfig(**sections, source=source)
    check_config(config)
    return ConfigFile(config, MappingProxyType(parsed))


def load_config(path: str | os.PathLike[str] | None = None) -> RobotConfig:
    """Load a TOML robot config (the planner's sections only), or the defaults for ``None``.

    Raises
    ------
    ConfigError
        If the file cannot be read, is not TOML, or has a bad key or value; the message
        names the file and the key.
    """
    return load_config_file(path).config


def load_config_file(
    path: str | os.PathLike[str] | None = None,
    *,
    extra: Mapping[str, ExtraSection] | None = None,
) -> ConfigFile:
    """Load a TOML robot config with the ``extra`` sections (:func:`parse_config_file`).

    The defaults of every section when ``path`` is ``None``.

    Raises
    ------
    ConfigError
        If the file cannot be read, is not TOML, or has a bad key or value; the message
        names the file and the key.
    """
    if path is None:
        return parse_config_file({}, None, extra=extra)
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ConfigError("no such file", source=source) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the file: {exc}", source=source) from exc
    try:
        obj = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed TOML: {exc}", source=source) from exc
    except RecursionError:
        raise ConfigError("malformed TOML: nested too deeply", source=source) from None
    except ValueError as exc:  # an integer of thousands of digits
        raise ConfigError(f"malformed TOML: {str(exc).split('; use sys.')[0]}",
                          source=source) from None
    return parse_config_file(obj, source, extra=extra)


__all__ = [
    "COST_MODELS",
    "DEFAULT_KAPPA_DOT_MAX",
    "DEFAULT_KAPPA_MAX",
    "METHODS",
    "NET_OPTIONAL",
    "ConfigError",
    "ConfigFile",
    "CostSection",
    "ExtraSection",
    "LimitsSection",
    "PlannerSection",
    "RobotConfig",
    "RobotSection",
    "SafetySection",
    "SonarSection",
    "check_config",
    "load_config",
    "load_config_file",
    "parse_config",
    "parse_config_file",
    "section_toml",
]
