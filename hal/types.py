"""Value types exchanged with devices: setpoints, feedback, health, sonar readings.

Units: wheel positions [m] of tread travelled, velocities [m/s], times [s] on the clock the
backend was given (monotonic by default), angles [rad], ranges [m].
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class WheelSetpoint:
    """Velocity setpoints of both wheels for one control cycle [m/s]."""

    left: float
    right: float


@dataclass(frozen=True, init=False)
class WheelState:
    """Encoder feedback of one wheel.

    Parameters
    ----------
    position
        Distance the wheel's tread has travelled since the encoder was zeroed [m].
    velocity
        Wheel surface speed [m/s].
    stamp
        Time the measurement was taken [s].
    """

    position: float
    velocity: float
    stamp: float

    def __init__(self, position: float, velocity: float, stamp: float) -> None:
        # The dataclass's own __init__ (two a control cycle): a frozen dataclass sets each
        # field through object.__setattr__, and storing into the instance's dict is
        # several times cheaper (tests check it sets exactly the fields).
        d = self.__dict__
        d["position"] = position
        d["velocity"] = velocity
        d["stamp"] = stamp


@dataclass(frozen=True, slots=True)
class DriveFeedback:
    """The latest feedback of both wheels."""

    left: WheelState
    right: WheelState


@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """Heartbeat and fault state of one motor controller.

    Parameters
    ----------
    name
        ``"left"`` or ``"right"`` (or a backend-specific name).
    alive
        A heartbeat (or any answer) arrived within the backend's timeout.
    fault
        Human-readable fault, ``None`` when healthy.
    last_seen
        Time of the last heartbeat or answer [s], ``None`` if never.
    """

    name: str
    alive: bool
    fault: str | None
    last_seen: float | None


@dataclass(frozen=True, slots=True)
class DriveHealth:
    """Health of the drive as a whole.

    ``link_fault`` is a bus-level or port-level fault (bus-off, port lost, ...).
    """

    controllers: tuple[ControllerStatus, ...]
    link_fault: str | None = None
    estopped: bool = False

    @property
    def ok(self) -> bool:
        """True when every controller is alive without fault, the link is up and no e-stop."""
        return (
            self.link_fault is None
            and not self.estopped
            and all(c.alive and c.fault is None for c in self.controllers)
        )

    def reasons(self) -> list[str]:
        """Every reason the drive is not ok, in words."""
        out: list[str] = []
        if self.link_fault is not None:
            out.append(f"link: {self.link_fault}")
        if self.estopped:
            out.append("emergency stop")
        for c in self.controllers:
            if not c.alive:
                out.append(f"{c.name}: no heartbeat")
            if c.fault is not None:
                out.append(f"{c.name}: {c.fault}")
        return out


@dataclass(frozen=True, slots=True)
class SonarMount:
    """Where a transducer sits on the robot, in the robot frame (x forward, y left)."""

    name: str
    x: float
    y: float
    theta: float


class SonarStatus(enum.Enum):
    """Validity of one sonar range."""

    OK = "ok"
    NO_ECHO = "no_echo"
    OUT_OF_RANGE = "out_of_range"


# Asked of every reading: reading a member off its Enum class is a slow attribute lookup.
_SONAR_OK = SonarStatus.OK


@dataclass(frozen=True, init=False)
class SonarReading:
    """One range of one transducer; ``range`` is ``None`` unless ``status`` is OK."""

    index: int
    range: float | None
    status: SonarStatus
    stamp: float

    def __init__(self, index: int, range: float | None, status: SonarStatus,
                 stamp: float) -> None:
        # The dataclass's own __init__ (a ring's worth every scan), as for WheelState.
        d = self.__dict__
        d["index"] = index
        d["range"] = range
        d["status"] = status
        d["stamp"] = stamp

    @property
    def valid(self) -> bool:
        """Whether the range may be used."""
        return self.status is _SONAR_OK and self.range is not None


@dataclass(frozen=True, slots=True)
class SonarScan:
    """The latest reading of every transducer, in mount order."""

    readings: tuple[SonarReading, ...] = field(default_factory=tuple)


@dataclass(frozen=True, slots=True)
class LinkCounters:
    """What a backend dropped or saw on its link, for telemetry and tests."""

    frames_in: int = 0
    frames_out: int = 0
    dropped: int = 0
    corrupted: int = 0
    reconnects: int = 0


def yamabico11_sonars(radius: float = 0.15) -> tuple[SonarMount, ...]:
    """The seven Yamabico-11 transducers on a circle of ``radius`` [m], facing outwards.

    Order: front, left, right, front_left (+45 deg), front_right (-45 deg), back_left
    (+135 deg), back_right (-135 deg): the order the sonar board reports them in.
    """
    layout = (
        ("front", 0.0),
        ("left", 90.0),
        ("right", -90.0),
        ("front_left", 45.0),
        ("front_right", -45.0),
        ("back_left", 135.0),
        ("back_right", -135.0),
    )
    return tuple(
        SonarMount(
            name,
            radius * math.cos(math.radians(d)),
            radius * math.sin(math.radians(d)),
            math.radians(d),
        )
        for name, d in layout
    )
