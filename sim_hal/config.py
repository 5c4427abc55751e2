"""``[sim]``: the simulated robot's imperfections, a section of the one ``robot.toml``.

::

    [sim]
    wheel_error_left = 0.01      # the true left wheel is 1 % larger than [robot] wheel_radius
    wheel_error_right = 0.0      # relative errors, may be negative (> -1)
    slip = 0.002                 # slip random walk per square root of travel [sqrt(m)]
    encoder_resolution = 0.0001  # tread travel per encoder count [m]

The defaults are an ideal robot. The file is read by the ``yamabico`` commands
(``sim``, ``daemon --hal sim*``); their options ``--wheel-error L,R``, ``--slip`` and
``--encoder-resolution`` override it. Only the simulation reads it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from planner.config import ExtraSection

__all__ = ["SIM_SECTION", "SimSection"]


@dataclass(frozen=True)
class SimSection:
    """``[sim]``: wheel-radius errors, wheel slip and encoder resolution of the simulation.

    Parameters
    ----------
    wheel_error_left, wheel_error_right
        Relative error of each true wheel radius against ``[robot] wheel_radius`` [-]: the
        wheel travels ``1 + e`` times what its encoder counts.
    slip
        Slip random walk of each wheel per square root of its travel [sqrt(m)].
    encoder_resolution
        Nominal tread travel per encoder count [m].
    """

    wheel_error_left: float = 0.0
    wheel_error_right: float = 0.0
    slip: float = 0.0
    encoder_resolution: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("wheel_error_left", "wheel_error_right"):
            e = getattr(self, name)
            if not (math.isfinite(e) and e > -1.0):
                raise ValueError(f"[sim] {name} must be a relative error > -1, got {e!r}")
        if not (math.isfinite(self.slip) and self.slip >= 0.0):
            raise ValueError(f"[sim] slip must be >= 0, got {self.slip!r}")
        if not (math.isfinite(self.encoder_resolution) and self.encoder_resolution > 0.0):
            raise ValueError(
                f"[sim] encoder_resolution must be > 0 [m], got {self.encoder_resolution!r}"
            )

    @property
    def wheel_radius_error(self) -> tuple[float, float]:
        """``(left, right)`` relative wheel-radius errors [-]."""
        return (self.wheel_error_left, self.wheel_error_right)

    @property
    def ideal(self) -> bool:
        """Whether the simulated robot is perfect (no radius error, no slip)."""
        return self.wheel_error_left == 0.0 and self.wheel_error_right == 0.0 \
            and self.slip == 0.0

    def replace(self, **changes: float) -> SimSection:
        """A copy with ``changes``."""
        return dataclasses.replace(self, **changes)


#: ``[sim]`` as :func:`planner.config.load_config_file` takes it.
SIM_SECTION = ExtraSection(
    SimSection, positive=frozenset({"encoder_resolution"}),
    signed=frozenset({"wheel_error_left", "wheel_error_right"}),
)
