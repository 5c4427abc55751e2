"""Yamabico's onboard application: pure control core and the asynchronous daemon.

The core (:mod:`yamabico.core`: trajectory generator, tracking law, wheel-velocity
limiter, configuration check; :mod:`yamabico.estimation`: odometry and sonar correction)
is plain synchronous code, unit-tested without an event loop; only the daemon awaits I/O.

- :mod:`yamabico.config`: the ``robot.toml`` as the daemon reads it (with ``[control]``);
- :mod:`yamabico.components`: the pieces of the update step, as the daemon's contracts;
- :mod:`yamabico.planning`: the worker that plans goals off the loop;
- :mod:`yamabico.daemon`: the loop, its modes and watchdogs
  (:mod:`yamabico.stats`: its timing);
- :mod:`yamabico.operator`: the operator link (protocol, codec, server).

This package never imports ``sim_hal``.
"""

from yamabico.errors import ConfigConflict, YamabicoError

__all__ = ["ConfigConflict", "YamabicoError"]
