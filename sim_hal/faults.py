"""Faults the simulation can inject, parsed from a short ``key=value,...`` text.

Transport faults (frame loss, latency, bus-off, unplugged port) are applied by the
simulated transports of the CAN and serial backends; robot faults (sonar dropout, stuck
encoder, motor stall, a jammed wheel, wheel slip) by :class:`sim_hal.robot.SimRobot`, so
they show the same on every transport. A :class:`FaultSet` is mutable so
a test can inject a fault in the middle of a run.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

WHEELS = ("left", "right")


@dataclass
class FaultSet:
    """Injected faults.

    Parameters
    ----------
    frame_loss
        Probability that a frame (CAN frame or serial packet) is lost, per frame [0, 1].
    latency
        Extra delay of every frame [s].
    sonar_dropout
        Probability that a sonar reading is lost (NO_ECHO), per reading [0, 1].
    stuck_encoder
        ``"left"`` or ``"right"``: that wheel's encoder stops counting (frozen feedback).
    motor_stall
        ``"left"`` or ``"right"``: that motor cannot turn; its controller reports a fault.
    bus_off
        The CAN controller went bus-off.
    port_unplugged
        The serial port disappeared.
    wheel_jam
        ``"left"`` or ``"right"``: that wheel is jammed (a brake that did not release, a
        blocked gearbox): it does not turn, and its controller reports nothing.
    wheel_slip
        ``"left"`` or ``"right"``: that wheel slips in bursts of ``slip_burst`` seconds,
        one starting every ``slip_every`` seconds from the first step the fault is seen.
    slip_ratio
        Longitudinal slip during a burst, ``1 - floor travel / wheel travel``, in (0, 1):
        the unloaded wheel spins ``1 / (1 - slip_ratio)`` times as fast as its controller
        drives it while the floor moves only as far as the controller meant.
    slip_burst, slip_every
        Length of a slip burst and the time between the starts of two bursts [s].
    """

    frame_loss: float = 0.0
    latency: float = 0.0
    sonar_dropout: float = 0.0
    stuck_encoder: str | None = None
    motor_stall: str | None = None
    bus_off: bool = False
    port_unplugged: bool = False
    wheel_jam: str | None = None
    wheel_slip: str | None = None
    slip_ratio: float = 0.5
    slip_burst: float = 0.3
    slip_every: float = 2.0

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field when a value is out of its domain."""
        for name in ("frame_loss", "sonar_dropout"):
            p = getattr(self, name)
            if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
                raise ValueError(f"fault {name} must be a probability in [0, 1], got {p!r}")
        if not (isinstance(self.latency, (int, float)) and math.isfinite(self.latency)
                and self.latency >= 0.0):
            raise ValueError(f"fault latency must be a finite delay >= 0 [s], got {self.latency!r}")
        if not (isinstance(self.slip_ratio, (int, float)) and 0.0 < self.slip_ratio < 1.0):
            raise ValueError(f"fault slip_ratio must be in (0, 1), got {self.slip_ratio!r}")
        for name in ("slip_burst", "slip_every"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"fault {name} must be a positive duration [s], got {v!r}")
        if self.slip_burst > self.slip_every:
            raise ValueError(f"fault slip_burst ({self.slip_burst!r} s) must not exceed "
                             f"slip_every ({self.slip_every!r} s)")
        for name in _WHEEL_KEYS:
            w = getattr(self, name)
            if w is not None and w not in WHEELS:
                raise ValueError(f"fault {name} must be 'left' or 'right', got {w!r}")
        for name in ("bus_off", "port_unplugged"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"fault {name} must be true or false, got {getattr(self, name)!r}")

    @classmethod
    def parse(cls, text: str) -> FaultSet:
        """Parse ``"frame_loss=0.05,stuck_encoder=left,bus_off"`` into a :class:`FaultSet`.

        Items are separated by commas; a bare flag name means true. Whitespace around items
        is ignored and an empty text gives no faults.

        Raises
        ------
        ValueError
            On an unknown key (the message lists the known ones), a repeated key, or a value
            that does not parse or is out of range.
        """
        fields = {f.name: f for f in dataclasses.fields(cls)}
        values: dict[str, object] = {}
        for raw in text.split(","):
            item = raw.strip()
            if not item:
                continue
            key, eq, value = (part.strip() for part in item.partition("="))
            if key not in fields:
                known = ", ".join(fields)
                raise ValueError(f"unknown fault {key!r} in {text!r}; known faults: {known}")
            if key in values:
                raise ValueError(f"fault {key!r} given twice in {text!r}")
            values[key] = _convert(key, value if eq else None, text)
        return cls(**values)  # type: ignore[arg-type]

    def format(self) -> str:
        """The faults that differ from the defaults, in :meth:`parse`'s syntax."""
        out: list[str] = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v == f.default:
                continue
            out.append(f.name if v is True else f"{f.name}={v}")
        return ",".join(out)


_FLOATS = ("frame_loss", "latency", "sonar_dropout", "slip_ratio", "slip_burst", "slip_every")
_WHEEL_KEYS = ("stuck_encoder", "motor_stall", "wheel_jam", "wheel_slip")


def _convert(key: str, value: str | None, text: str) -> object:
    if key in _FLOATS:
        if value is None:
            raise ValueError(f"fault {key!r} needs a number (e.g. {key}=0.1) in {text!r}")
        try:
            return float(value)
        except ValueError:
            raise ValueError(f"fault {key!r}: {value!r} is not a number in {text!r}") from None
    if key in _WHEEL_KEYS:
        if value not in WHEELS:
            raise ValueError(f"fault {key!r} needs left or right, got {value!r} in {text!r}")
        return value
    if value is None:
        return True
    lowered = value.lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"fault {key!r}: {value!r} is not true or false in {text!r}")
