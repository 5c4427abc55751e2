"""The daemon's operating modes and the table of transitions between them.

Modes::

    IDLE       standing still, no goal
    PLANNING   a query runs off the loop; the robot holds still
    FOLLOWING  tracking the reference of a planned path
    ARRIVED    the reference has ended at the goal; standing still
    MANUAL     teleoperation (a twist with its own timeout)
    FAULT      a watchdog tripped: wheels at zero until reset() once the cause is gone
    ESTOP      emergency stop: latched until an explicit reset()

Every transition is checked against :data:`ALLOWED`, recorded with its time and reason,
and logged. ESTOP can be entered from every mode; FAULT from every mode but ESTOP (an
emergency stop already holds the wheels, and leaving it needs the same reset and the same
health check); the only way out of FAULT and ESTOP is IDLE.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from yamabico.errors import YamabicoError

__all__ = ["ALLOWED", "Mode", "StateMachine", "Transition", "TransitionError"]

_log = logging.getLogger(__name__)


class Mode(enum.Enum):
    """Operating mode of the daemon."""

    IDLE = "idle"
    PLANNING = "planning"
    FOLLOWING = "following"
    ARRIVED = "arrived"
    MANUAL = "manual"
    FAULT = "fault"
    ESTOP = "estop"


_STOPPED = frozenset({Mode.FAULT, Mode.ESTOP})

#: Allowed transitions: mode -> modes it may go to. Self-transitions are not transitions.
ALLOWED: Mapping[Mode, frozenset[Mode]] = MappingProxyType({
    Mode.IDLE: frozenset({Mode.PLANNING, Mode.MANUAL, Mode.FAULT, Mode.ESTOP}),
    # IDLE: the query failed or was cancelled.
    Mode.PLANNING: frozenset({Mode.FOLLOWING, Mode.IDLE, Mode.MANUAL, Mode.FAULT, Mode.ESTOP}),
    # PLANNING: a new goal while moving replans from the current estimate.
    Mode.FOLLOWING: frozenset({
        Mode.ARRIVED, Mode.PLANNING, Mode.IDLE, Mode.MANUAL, Mode.FAULT, Mode.ESTOP,
    }),
    Mode.ARRIVED: frozenset({Mode.PLANNING, Mode.IDLE, Mode.MANUAL, Mode.FAULT, Mode.ESTOP}),
    Mode.MANUAL: frozenset({Mode.IDLE, Mode.PLANNING, Mode.FAULT, Mode.ESTOP}),
    Mode.FAULT: frozenset({Mode.IDLE, Mode.ESTOP}),
    Mode.ESTOP: frozenset({Mode.IDLE}),
})


class TransitionError(YamabicoError):
    """A transition that :data:`ALLOWED` does not contain was asked for.

    Parameters
    ----------
    source, target
        The current mode and the refused one.
    reason
        Why the transition was asked for.
    """

    def __init__(self, source: Mode, target: Mode, reason: str) -> None:
        self.source = source
        self.target = target
        self.reason = reason
        allowed = ", ".join(sorted(m.name for m in ALLOWED[source])) or "none"
        super().__init__(
            f"transition {source.name} -> {target.name} refused ({reason}); "
            f"allowed from {source.name}: {allowed}"
        )


@dataclass(frozen=True, slots=True)
class Transition:
    """One transition that happened.

    Parameters
    ----------
    t
        Time of the transition on the daemon's clock [s].
    source, target
        Modes before and after.
    reason
        Why, in words.
    """

    t: float
    source: Mode
    target: Mode
    reason: str


class StateMachine:
    """The current mode, the reason it was entered, and the history of transitions.

    Parameters
    ----------
    initial
        Starting mode.
    t
        Time of the start [s].
    logger
        Where transitions are logged (this module's logger by default).
    history_limit
        Transitions kept in :attr:`history` (the oldest are dropped first).
    """

    def __init__(
        self,
        initial: Mode = Mode.IDLE,
        t: float = 0.0,
        *,
        logger: logging.Logger | None = None,
        history_limit: int = 1000,
    ) -> None:
        if history_limit < 1:
            raise ValueError(f"history_limit must be >= 1, got {history_limit!r}")
        self._mode = initial
        # Asked several times a cycle; an enum's hash is Python code, a set lookup is not
        # free, and the mode changes only in to().
        self._stopped = initial in _STOPPED
        self._reason = "start"
        self._since = float(t)
        self._log = logger if logger is not None else _log
        self._limit = history_limit
        self._history: list[Transition] = []

    @property
    def mode(self) -> Mode:
        """The current mode."""
        return self._mode

    @property
    def reason(self) -> str:
        """Why the current mode was entered."""
        return self._reason

    @property
    def since(self) -> float:
        """Time the current mode was entered [s]."""
        return self._since

    @property
    def history(self) -> tuple[Transition, ...]:
        """Transitions so far, oldest first (at most ``history_limit``)."""
        return tuple(self._history)

    @property
    def stopped(self) -> bool:
        """Whether the mode holds the wheels at zero until a reset (FAULT or ESTOP)."""
        return self._stopped

    def can(self, target: Mode) -> bool:
        """Whether a transition from the current mode to ``target`` is allowed."""
        return target in ALLOWED[self._mode]

    def to(self, target: Mode, reason: str, t: float) -> Transition:
        """Go to ``target``; raise :class:`TransitionError` if the table forbids it.

        Parameters
        ----------
        target
            The new mode.
        reason
            Why, in words (logged and kept).
        t
            Time of the transition [s].
        """
        if not self.can(target):
            raise TransitionError(self._mode, target, reason)
        tr = Transition(float(t), self._mode, target, reason)
        self._mode = target
        self._stopped = target in _STOPPED
        self._reason = reason
        self._since = float(t)
        self._history.append(tr)
        if len(self._history) > self._limit:
            del self._history[0]
        level = logging.ERROR if target in _STOPPED else logging.INFO
        self._log.log(
            level, "t=%.3f s: %s -> %s: %s", tr.t, tr.source.name, tr.target.name, reason
        )
        return tr

    def try_to(self, target: Mode, reason: str, t: float) -> bool:
        """Like :meth:`to`, but return ``False`` instead of raising when refused."""
        if not self.can(target):
            return False
        self.to(target, reason, t)
        return True
