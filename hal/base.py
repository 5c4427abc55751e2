"""Device contracts: an explicit lifecycle and one small abstract class per device kind.

Modelled on ros2_control's lifecycle (configure, activate, deactivate, close) and on
python-can's split of a small contract with shared logic in the base class and one module
per backend. Commands are refused unless the device is active; the e-stop is accepted in
every state but closed, because refusing a stop is never safer than obeying it.
"""

from __future__ import annotations

import abc
import enum
from types import TracebackType
from typing import Self

from hal.errors import HalStateError
from hal.types import DriveFeedback, DriveHealth, LinkCounters, SonarMount, SonarScan, WheelSetpoint


class LifecycleState(enum.Enum):
    """Lifecycle states of a device."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    CLOSED = "closed"


# The states every control cycle checks, looked up once: reading a member off its Enum class
# is a slow attribute lookup.
_ACTIVE, _INACTIVE = LifecycleState.ACTIVE, LifecycleState.INACTIVE


class Device(abc.ABC):
    """Lifecycle shared by every device.

    Subclasses implement the ``_on_*`` hooks; the public methods enforce the order
    unconfigured -> configure -> inactive -> activate -> active -> deactivate -> inactive
    -> close -> closed. ``async with device:`` configures and activates on entry and
    deactivates and closes on exit, whatever happened inside.
    """

    def __init__(self) -> None:
        self._state = LifecycleState.UNCONFIGURED

    @property
    def state(self) -> LifecycleState:
        """Current lifecycle state."""
        return self._state

    async def configure(self) -> None:
        """Open the link and check the devices answer (unconfigured -> inactive)."""
        self._expect(LifecycleState.UNCONFIGURED, "configure")
        await self._on_configure()
        self._state = LifecycleState.INACTIVE

    async def activate(self) -> None:
        """Enable the devices for commands (inactive -> active)."""
        self._expect(LifecycleState.INACTIVE, "activate")
        await self._on_activate()
        self._state = LifecycleState.ACTIVE

    async def deactivate(self) -> None:
        """Stop and disable the devices (active -> inactive)."""
        self._expect(LifecycleState.ACTIVE, "deactivate")
        try:
            await self._on_deactivate()
        finally:
            self._state = LifecycleState.INACTIVE

    async def close(self) -> None:
        """Release the link; deactivates first when still active. Idempotent."""
        if self._state is LifecycleState.CLOSED:
            return
        if self._state is LifecycleState.ACTIVE:
            await self.deactivate()
        try:
            await self._on_close()
        finally:
            self._state = LifecycleState.CLOSED

    async def __aenter__(self) -> Self:
        if self._state is LifecycleState.UNCONFIGURED:
            await self.configure()
        if self._state is LifecycleState.INACTIVE:
            await self.activate()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    def _expect(self, state: LifecycleState, action: str) -> None:
        if self._state is not state:
            raise HalStateError(
                f"{type(self).__name__}: cannot {action} in state {self._state.value}"
                f" (needs {state.value})"
            )

    def _require_active(self, action: str) -> None:
        self._expect(LifecycleState.ACTIVE, action)

    @abc.abstractmethod
    async def _on_configure(self) -> None: ...

    @abc.abstractmethod
    async def _on_activate(self) -> None: ...

    @abc.abstractmethod
    async def _on_deactivate(self) -> None: ...

    @abc.abstractmethod
    async def _on_close(self) -> None: ...

    def counters(self) -> LinkCounters:
        """Link counters (frames, drops, corruptions, reconnects); zeros by default."""
        return LinkCounters()


class Drive(Device):
    """Two wheel motors of a PWS robot, commanded together once per cycle.

    Setpoints must keep coming: the controllers (real and simulated) stop the wheels when no
    setpoint arrived within their watchdog timeout.
    """

    async def send(self, setpoint: WheelSetpoint) -> None:
        """Command both wheel velocities [m/s] for this cycle (active only)."""
        if self._state is not _ACTIVE:  # _require_active, asked every cycle
            self._require_active("send a setpoint")
        await self._send(setpoint)

    async def read(self) -> DriveFeedback:
        """The latest encoder feedback of both wheels (active or inactive)."""
        state = self._state
        if state is not _ACTIVE and state is not _INACTIVE:
            raise HalStateError(f"{type(self).__name__}: cannot read in state {self._state.value}")
        return await self._read()

    async def estop(self) -> None:
        """Stop both wheels now and latch the stop until :meth:`clear_faults`."""
        if self._state is LifecycleState.CLOSED:
            raise HalStateError(f"{type(self).__name__}: cannot e-stop a closed device")
        await self._estop()

    async def clear_faults(self) -> None:
        """Clear latched faults and the e-stop once their cause is gone."""
        if self._state not in (LifecycleState.ACTIVE, LifecycleState.INACTIVE):
            raise HalStateError(
                f"{type(self).__name__}: cannot clear faults in state {self._state.value}"
            )
        await self._clear_faults()

    @abc.abstractmethod
    def health(self) -> DriveHealth:
        """Heartbeat and fault state of every controller and of the link (no I/O)."""

    @abc.abstractmethod
    async def _send(self, setpoint: WheelSetpoint) -> None: ...

    @abc.abstractmethod
    async def _read(self) -> DriveFeedback: ...

    @abc.abstractmethod
    async def _estop(self) -> None: ...

    @abc.abstractmethod
    async def _clear_faults(self) -> None: ...


class Sonars(Device):
    """A ring of ultrasonic range finders with known mounting poses."""

    @property
    @abc.abstractmethod
    def mounts(self) -> tuple[SonarMount, ...]:
        """Mounting pose of every transducer, in reading order."""

    async def read(self) -> SonarScan:
        """The latest range of every transducer (active only)."""
        if self._state is not _ACTIVE:  # _require_active, asked every cycle
            self._require_active("read sonars")
        return await self._read()

    @abc.abstractmethod
    async def _read(self) -> SonarScan: ...
