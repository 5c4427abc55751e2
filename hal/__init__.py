"""Yamabico's hardware abstraction layer: device contracts and backends.

Backends are looked up by name and imported only when asked for, so ``import hal`` needs
neither python-can nor pyserial::

    drive = hal.open_drive("can", interface="socketcan", channel="can0", ...)
    async with drive:
        await drive.send(WheelSetpoint(0.2, 0.2))

Built-in backends are ``can`` and ``serial``. Other packages (the simulator) add theirs
through the ``yamabico.hal.drive`` and ``yamabico.hal.sonars`` entry-point groups, the way
python-can finds third-party interfaces, so this package never imports them.

Everything timed takes a clock of the one contract in :mod:`hal.clock`.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

from hal.base import Device, Drive, LifecycleState, Sonars
from hal.clock import Clock, MonotonicClock
from hal.errors import HalError, HalInitError, HalOperationError, HalStateError, HalTimeoutError
from hal.types import (
    ControllerStatus,
    DriveFeedback,
    DriveHealth,
    LinkCounters,
    SonarMount,
    SonarReading,
    SonarScan,
    SonarStatus,
    WheelSetpoint,
    WheelState,
)

__all__ = [
    "Clock",
    "ControllerStatus",
    "Device",
    "Drive",
    "DriveFeedback",
    "DriveHealth",
    "HalError",
    "HalInitError",
    "HalOperationError",
    "HalStateError",
    "HalTimeoutError",
    "LifecycleState",
    "LinkCounters",
    "MonotonicClock",
    "SonarMount",
    "SonarReading",
    "SonarScan",
    "SonarStatus",
    "Sonars",
    "WheelSetpoint",
    "WheelState",
    "drive_backends",
    "open_drive",
    "open_sonars",
    "sonar_backends",
]

_BUILTIN_DRIVES: dict[str, str] = {
    "can": "hal.can_backend:CanDrive",
    "serial": "hal.serial_backend:SerialDrive",
}
_BUILTIN_SONARS: dict[str, str] = {
    "can": "hal.can_backend:CanSonars",
    "serial": "hal.serial_backend:SerialSonars",
}
_DRIVE_GROUP = "yamabico.hal.drive"
_SONAR_GROUP = "yamabico.hal.sonars"


def _table(builtin: dict[str, str], group: str) -> dict[str, str]:
    table = dict(builtin)
    for ep in entry_points(group=group):
        table.setdefault(ep.name, ep.value)
    return table


def drive_backends() -> list[str]:
    """Names of every drive backend that can be opened."""
    return sorted(_table(_BUILTIN_DRIVES, _DRIVE_GROUP))


def sonar_backends() -> list[str]:
    """Names of every sonar backend that can be opened."""
    return sorted(_table(_BUILTIN_SONARS, _SONAR_GROUP))


def _load(table: dict[str, str], name: str, kind: str) -> Any:
    try:
        target = table[name]
    except KeyError:
        known = ", ".join(sorted(table))
        raise ValueError(f"unknown {kind} backend {name!r}; known: {known}") from None
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise HalInitError(
            f"{kind} backend {name!r} needs a library that is not installed: {exc}"
            " (install the project's 'can' or 'serial' extra)"
        ) from exc
    return getattr(module, attr)


def _open(
    table: dict[str, str], name: str, kind: str, base: type, options: dict[str, Any]
) -> Any:
    # ``base`` is abstract (Drive, Sonars): mypy takes no abstract class for a type[T].
    device = _load(table, name, kind)(**options)
    if not isinstance(device, base):
        raise HalInitError(f"{kind} backend {name!r} did not produce a hal.{base.__name__}")
    return device


def open_drive(name: str, **options: Any) -> Drive:
    """Create (not yet configure) the drive of backend ``name`` with its options."""
    return _open(_table(_BUILTIN_DRIVES, _DRIVE_GROUP), name, "drive", Drive, options)


def open_sonars(name: str, **options: Any) -> Sonars:
    """Create (not yet configure) the sonar ring of backend ``name`` with its options."""
    return _open(_table(_BUILTIN_SONARS, _SONAR_GROUP), name, "sonar", Sonars, options)
