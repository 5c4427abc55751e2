"""The common part of the recorder and the live server: records in, messages out.

:class:`MessageSink` is what takes the daemon's records, log lines and operator events
for a recording or a live view: the in-process :class:`ThreadedMessageSink` here, or its
proxy in the loop's process when it runs in a process of its own
(:class:`~yamabico.recording.process.SinkProcess`, as ``yamabico sim`` and ``yamabico
daemon`` run them).

:class:`ThreadedMessageSink` is a :class:`~yamabico.telemetry.ThreadedSink` whose queue
holds those items, each stamped with its log time as it is handed over
(:class:`~yamabico.recording.model.TimeBase`), or with the time its sender stamped
(:meth:`ThreadedMessageSink.submit_at`); the writer thread turns them into messages
(:class:`~yamabico.recording.model.MessageBuilder`), encodes them as JSON and hands them
to the subclass (:meth:`ThreadedMessageSink._emit`).

:class:`LogForwarder` is a :class:`logging.Handler` that hands the application's log lines
to sinks (``/log``).
"""

from __future__ import annotations

import abc
import contextlib
import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from yamabico.recording.model import LogEntry, Message, MessageBuilder, RobotInfo, TimeBase
from yamabico.telemetry import OperatorEvent, TelemetryRecord, ThreadedSink

__all__ = ["Encoded", "LogForwarder", "MessageSink", "ThreadedMessageSink", "encode"]


@dataclass(frozen=True, slots=True)
class _Cycle:
    log_time: int
    record: TelemetryRecord


@dataclass(frozen=True, slots=True)
class _Log:
    log_time: int
    entry: LogEntry


@dataclass(frozen=True, slots=True)
class _Operator:
    log_time: int
    monotonic: float
    event: OperatorEvent


_Entry = _Cycle | _Log | _Operator


# One encoder for every message: making one per call costs more than many encodings.
_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True, slots=True)
class Encoded:
    """A message as bytes: topic, log time [ns], UTF-8 JSON."""

    topic: str
    log_time: int
    data: bytes


def encode(msg: Message) -> Encoded:
    """The message's JSON bytes.

    Raises
    ------
    ValueError
        For NaN or infinity (JSON has no such numbers).
    """
    return Encoded(msg.topic, msg.log_time, _ENCODER.encode(msg.data).encode())


class MessageSink(Protocol):
    """A recorder or a live view, as the daemon, the operator link and the logs see it.

    Besides the records of a :class:`~yamabico.telemetry.TelemetrySink`, it takes log
    lines and operator events; none of its methods blocks.
    """

    def bind_clock(self, now: Callable[[], float]) -> None:
        """Time log lines and operator events on this clock (the daemon's ``now``)."""
        ...

    def log(self, entry: LogEntry) -> None:
        """Take a log line (any thread); ``ValueError`` once closed."""
        ...

    def operator(self, event: OperatorEvent) -> None:
        """Take a request of the operator link and its answer."""
        ...


class ThreadedMessageSink(ThreadedSink[_Entry]):
    """Records, log lines and operator events to messages, off the loop (module docstring).

    Parameters
    ----------
    target
        Name of the target (a file, ``ws://host:port``), for messages and statistics.
    robot
        The robot, for the messages' frames and the wheels' curvature.
    static
        Messages to send first (:func:`~yamabico.recording.model.static_messages`),
        encoded here unless they come encoded.
    time_base
        How the daemon's clock becomes log time.
    clock
        The daemon's clock (``Clock.now``), for the time of log lines and operator events.
    every, max_pending, poll, timeout
        See :class:`~yamabico.telemetry.ThreadedSink`.
    """

    def __init__(
        self,
        target: str,
        robot: RobotInfo,
        static: Sequence[Message | Encoded] = (),
        *,
        time_base: TimeBase | None = None,
        clock: Callable[[], float] | None = None,
        every: int = 1,
        max_pending: int = 100_000,
        poll: float = 0.05,
        timeout: float = 2.0,
    ) -> None:
        super().__init__(target, every=every, max_pending=max_pending, poll=poll,
                         timeout=timeout)
        self.robot = robot
        # Encoded now, before the run: the net's scene is megabytes of JSON, and encoding
        # it in a writer thread while the loop runs would hold the interpreter for long.
        self.static = tuple(m if isinstance(m, Encoded) else encode(m) for m in static)
        self.time_base = time_base if time_base is not None else TimeBase()
        self._clock = clock
        self._builder = MessageBuilder(robot)

    def submit(self, record: TelemetryRecord) -> None:
        """Queue one cycle's record (never blocks)."""
        self._put(_Cycle(self.time_base.log_time(record.t), record))

    def submit_at(self, log_time: int, record: TelemetryRecord) -> None:
        """Queue a record its sender stamped with its log time [ns] (never blocks)."""
        self._put(_Cycle(log_time, record))

    def log_at(self, log_time: int, entry: LogEntry) -> None:
        """Queue a log line its sender stamped (never blocks)."""
        self._put(_Log(log_time, entry))

    def operator_at(self, log_time: int, monotonic: float, event: OperatorEvent) -> None:
        """Queue an operator event its sender stamped, with the daemon's clock [s]."""
        self._put(_Operator(log_time, monotonic, event))

    def bind_clock(self, now: Callable[[], float]) -> None:
        """Time log lines and operator events on this clock (the daemon's ``now``)."""
        self._clock = now

    def _now(self) -> float:
        return self._clock() if self._clock is not None else 0.0

    def log(self, entry: LogEntry) -> None:
        """Queue a log line (any thread; never blocks)."""
        self._put(_Log(self.time_base.log_time(self._now()), entry))

    def operator(self, event: OperatorEvent) -> None:
        """Queue a request of the operator link and its answer (never blocks)."""
        t = self._now()
        self._put(_Operator(self.time_base.log_time(t), t, event))

    @abc.abstractmethod
    def _emit(self, messages: list[Encoded]) -> None:
        """Write or send encoded messages (writer thread)."""

    def _emit_static(self) -> None:
        self._emit(list(self.static))

    def _write(self, items: list[_Entry]) -> int:
        b = self._builder
        out: list[Encoded] = []
        good = 0
        for item in items:
            if isinstance(item, _Cycle):
                msgs = b.cycle(item.log_time, item.record)
            elif isinstance(item, _Log):
                msgs = [b.log(item.log_time, item.entry)]
            else:
                msgs = [b.operator(item.log_time, item.monotonic, item.event)]
            ok = True
            for m in msgs:
                try:
                    out.append(encode(m))
                except ValueError:
                    ok = False  # NaN somewhere: skip that message, keep the others
            good += ok
        self._emit(out)
        return good


class LogForwarder(logging.Handler):
    """Hands log records to sinks as ``/log`` lines (attach it to the ``yamabico`` logger).

    Parameters
    ----------
    sinks
        The sinks (recorder, live server).
    level
        Lowest level forwarded.
    """

    def __init__(self, sinks: Sequence[MessageSink], level: int = logging.INFO) -> None:
        super().__init__(level)
        self.sinks = tuple(sinks)

    def emit(self, record: logging.LogRecord) -> None:
        """Forward one record (never blocks; a closed sink is skipped)."""
        try:
            entry = LogEntry(record.levelno, record.name, record.getMessage(),
                             record.pathname, record.lineno)
        except Exception:
            self.handleError(record)
            return
        for s in self.sinks:
            with contextlib.suppress(ValueError):  # closed: the run is over
                s.log(entry)
