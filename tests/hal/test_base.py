"""The lifecycle of hal.base and the lazy backend registry, on a minimal fake drive."""

from __future__ import annotations

import asyncio
import dataclasses
import subprocess
import sys

import pytest

import hal
from hal.base import Drive, LifecycleState
from hal.types import (
    ControllerStatus,
    DriveFeedback,
    DriveHealth,
    SonarReading,
    SonarStatus,
    WheelSetpoint,
    WheelState,
)


class FakeDrive(Drive):
    """Records the hooks it was asked to run."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[str] = []
        self.stopped = False

    async def _on_configure(self) -> None:
        self.calls.append("configure")

    async def _on_activate(self) -> None:
        self.calls.append("activate")

    async def _on_deactivate(self) -> None:
        self.calls.append("deactivate")

    async def _on_close(self) -> None:
        self.calls.append("close")

    async def _send(self, setpoint: WheelSetpoint) -> None:
        self.calls.append(f"send {setpoint.left} {setpoint.right}")

    async def _read(self) -> DriveFeedback:
        w = WheelState(0.0, 0.0, 0.0)
        return DriveFeedback(w, w)

    async def _estop(self) -> None:
        self.stopped = True

    async def _clear_faults(self) -> None:
        self.stopped = False

    def health(self) -> DriveHealth:
        return DriveHealth((ControllerStatus("left", True, None, 0.0),), estopped=self.stopped)


def test_lifecycle_order_and_refusals() -> None:
    async def run() -> None:
        d = FakeDrive()
        with pytest.raises(hal.HalStateError):
            await d.send(WheelSetpoint(0.1, 0.1))
        with pytest.raises(hal.HalStateError):
            await d.activate()
        await d.configure()
        assert d.state is LifecycleState.INACTIVE
        with pytest.raises(hal.HalStateError):
            await d.send(WheelSetpoint(0.1, 0.1))
        await d.activate()
        await d.send(WheelSetpoint(0.1, 0.2))
        await d.estop()
        assert not d.health().ok
        await d.clear_faults()
        assert d.health().ok
        await d.close()
        assert d.state is LifecycleState.CLOSED
        assert d.calls == ["configure", "activate", "send 0.1 0.2", "deactivate", "close"]
        with pytest.raises(hal.HalStateError):
            await d.estop()
        await d.close()  # idempotent

    asyncio.run(run())


def test_async_with_closes_after_an_error() -> None:
    async def run() -> FakeDrive:
        d = FakeDrive()
        with pytest.raises(RuntimeError):
            async with d:
                assert d.state is LifecycleState.ACTIVE
                raise RuntimeError("boom")
        return d

    d = asyncio.run(run())
    assert d.state is LifecycleState.CLOSED
    assert d.calls[-2:] == ["deactivate", "close"]


def test_health_reasons_name_every_fault() -> None:
    h = DriveHealth(
        (
            ControllerStatus("left", False, None, None),
            ControllerStatus("right", True, "overcurrent", 1.0),
        ),
        link_fault="bus-off",
        estopped=True,
    )
    assert not h.ok
    assert h.reasons() == [
        "link: bus-off",
        "emergency stop",
        "left: no heartbeat",
        "right: overcurrent",
    ]


def test_unknown_backend_is_a_value_error_listing_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown drive backend 'nope'.*can"):
        hal.open_drive("nope")


def test_import_hal_needs_neither_python_can_nor_pyserial() -> None:
    code = "import sys, hal; assert 'can' not in sys.modules and 'serial' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_hand_written_inits_set_exactly_the_fields_and_stay_frozen() -> None:
    ws = WheelState(0.25, 0.5, 1.0)
    rd = SonarReading(3, 1.5, SonarStatus.OK, 2.0)
    for obj, cls in ((ws, WheelState), (rd, SonarReading)):
        assert list(vars(obj)) == [f.name for f in dataclasses.fields(cls)]
        with pytest.raises(dataclasses.FrozenInstanceError):
            obj.stamp = 0.0  # type: ignore[misc]
    assert vars(ws) == {"position": 0.25, "velocity": 0.5, "stamp": 1.0}
    assert vars(rd) == {"index": 3, "range": 1.5, "status": SonarStatus.OK, "stamp": 2.0}
    assert rd == SonarReading(index=3, range=1.5, status=SonarStatus.OK, stamp=2.0)
    assert hash(ws) == hash(WheelState(0.25, 0.5, 1.0)) and rd.valid
