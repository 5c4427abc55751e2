"""The simulated Yamabico-11 behind the hal contracts.

- :mod:`sim_hal.robot`: the physics (PWS kinematics, wheels, encoders, sonars, collisions);
- :mod:`sim_hal.clock`: the virtual clock (the wall clock is :mod:`hal.clock`'s);
- :mod:`sim_hal.faults`: injectable faults;
- :mod:`sim_hal.inproc`: the in-process backend ``"sim"`` (:class:`SimDrive`,
  :class:`SimSonars`) around a shared :class:`SimRunner`.

The CAN and serial device simulations (``sim_hal.can_nodes``, ``sim_hal.serial_devices``)
import python-can and pyserial and are not imported here.
"""

from __future__ import annotations

from sim_hal.clock import VirtualClock
from sim_hal.faults import FaultSet
from sim_hal.inproc import SimDrive, SimRunner, SimSonars
from sim_hal.robot import YAMABICO11_SONARS, CollisionEvent, SimConfig, SimRobot

__all__ = [
    "YAMABICO11_SONARS",
    "CollisionEvent",
    "FaultSet",
    "SimConfig",
    "SimDrive",
    "SimRobot",
    "SimRunner",
    "SimSonars",
    "VirtualClock",
]
