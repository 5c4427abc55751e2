"""Telemetry of the control loop: one record per cycle (or every Nth), and its sinks.

A record, in JSON (lengths [m], angles [rad], speeds [m/s], time [s])::

    {"t": 12.34, "mode": "following",
     "ref": [x, y, theta] | null, "est": [x, y, theta], "true": [x, y, theta] | null,
     "v_cmd": [vl, vr], "v_meas": [vl, vr], "sonar": [r | null, ...],
     "correction": [dx, dy, dtheta] | null}

``true`` is the simulator's ground truth (``null`` on a real robot), ``sonar`` the ranges of
the latest scan in mount order (``null`` for no echo), ``correction`` the sonar correction
applied in that cycle. A record also carries, for the recorders of
:mod:`yamabico.recording` but not in its JSON, the odometry-only pose, why the daemon is in
its mode and the plan it follows.

Sinks never stop or slow the loop. A sink that writes (:class:`JsonlTelemetry` here, the
MCAP recorder and the live server of :mod:`yamabico.recording`) is a
:class:`ThreadedSink`: :meth:`~ThreadedSink.submit` appends to a bounded queue and wakes
nobody; a writer thread of the sink's own opens the target, takes what is queued every
``poll`` seconds and writes it. So a slow disk, a full disk or a FIFO nobody reads costs
the loop nothing:

- beyond ``max_pending`` queued items, new ones are dropped and counted;
- on the first write failure (``OSError``: a full disk, ``/dev/full``, a closed pipe) the
  sink logs one error line naming its target and the reason, closes the target, and from
  then on drops and counts what it is given; the mission goes on;
- the target is opened in the writer thread, so a FIFO with no reader blocks that thread
  only; :meth:`~ThreadedSink.flush` waits at most ``timeout`` seconds [s] for it and
  :meth:`~ThreadedSink.close` as long as it writes and at most ``timeout`` without
  progress, then gives up and counts what was not written.

A target that cannot be a file (a folder, a path in a missing folder, one without write
permission) is refused when the sink is made, with :class:`SinkPathError`.
"""

from __future__ import annotations

import abc
import asyncio
import collections
import contextlib
import io
import json
import logging
import math
import os
import stat
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Generic, Protocol, Self, TextIO, TypeVar

from planner.geometry import Pose
from yamabico.errors import YamabicoError

__all__ = [
    "KEYS",
    "Delta",
    "JsonlTelemetry",
    "MemoryTelemetry",
    "OperatorEvent",
    "SinkPathError",
    "SinkStats",
    "TeeTelemetry",
    "TelemetryRecord",
    "TelemetrySink",
    "ThreadedSink",
    "WheelSpeeds",
    "check_target",
    "read_jsonl",
    "validate_record",
]

_log = logging.getLogger(__name__)

#: Keys of a record, in the order they are written.
KEYS = ("t", "mode", "ref", "est", "true", "v_cmd", "v_meas", "sonar", "correction")


@dataclass(frozen=True, slots=True)
class WheelSpeeds:
    """Tread speeds of both wheels [m/s]."""

    left: float
    right: float


@dataclass(frozen=True, slots=True)
class Delta:
    """A pose change applied by a correction: dx [m], dy [m], dtheta [rad]."""

    dx: float
    dy: float
    dtheta: float


@dataclass(frozen=True, slots=True)
class TelemetryRecord:
    """One cycle's telemetry.

    Parameters
    ----------
    t
        Cycle time on the daemon's clock [s].
    mode
        The daemon's mode (``"idle"``, ``"following"``, ...).
    ref
        Reference pose of the trajectory at ``t``, ``None`` when not following.
    est
        Estimated pose.
    true
        Ground-truth pose (simulation only), else ``None``.
    v_cmd
        Commanded wheel speeds [m/s].
    v_meas
        Measured wheel speeds [m/s].
    sonar
        Ranges of the latest scan [m] in mount order, ``None`` where invalid.
    correction
        Sonar correction applied this cycle, ``None`` if none.
    odom
        The odometry-only pose (dead reckoning from the start, no sonar correction), for
        the ``odom`` frame of a recording; ``None`` when not known.
    reason
        Why the daemon entered its mode.
    plan
        The plan being followed (or last followed), ``None`` before the first; recorders
        publish it when it changes. Not part of the JSON.
    """

    t: float
    mode: str
    ref: Pose | None
    est: Pose
    true: Pose | None
    v_cmd: WheelSpeeds
    v_meas: WheelSpeeds
    sonar: tuple[float | None, ...]
    correction: Delta | None
    odom: Pose | None = None
    reason: str = ""
    plan: Any = None

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict with the keys of :data:`KEYS`."""
        return {
            "t": float(self.t),
            "mode": self.mode,
            "ref": _pose(self.ref),
            "est": _pose(self.est),
            "true": _pose(self.true),
            "v_cmd": [float(self.v_cmd.left), float(self.v_cmd.right)],
            "v_meas": [float(self.v_meas.left), float(self.v_meas.right)],
            "sonar": [None if r is None else float(r) for r in self.sonar],
            "correction": None if self.correction is None else [
                float(self.correction.dx), float(self.correction.dy),
                float(self.correction.dtheta),
            ],
        }


@dataclass(frozen=True, slots=True)
class OperatorEvent:
    """A request that came over the operator link, and the daemon's answer.

    Parameters
    ----------
    request
        The request's type (``"GOTO"``, ``"DRIVE"``, ``"ESTOP"``, ...).
    detail
        Its arguments as text (a goal, a twist), empty when it has none.
    accepted
        Whether the daemon ACKed it.
    answer
        The NACK's reason, empty for an ACK.
    authenticated
        Whether the frame carried a valid MAC (an ESTOP is honoured without one).
    """

    request: str
    detail: str
    accepted: bool
    answer: str = ""
    authenticated: bool = True


def _pose(p: Pose | None) -> list[float] | None:
    return None if p is None else [float(p.x), float(p.y), float(p.theta)]


class TelemetrySink(Protocol):
    """Where the daemon sends its records.

    The daemon builds a record only on cycles ``k`` with ``k % every == 0``, so decimation
    costs nothing on the other cycles. ``submit`` must not block.
    """

    @property
    def every(self) -> int:
        """Keep one cycle in ``every``."""
        ...

    def submit(self, record: TelemetryRecord) -> None:
        """Accept one record without blocking."""
        ...

    async def start(self) -> None:
        """Start background writing (idempotent); must not wait for the target."""
        ...

    async def flush(self) -> None:
        """Write everything submitted so far (or give up after a bounded wait)."""
        ...

    async def close(self) -> None:
        """Flush and release (idempotent)."""
        ...


def _check_every(every: int) -> int:
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"telemetry every must be a whole number >= 1, got {every!r}")
    return every


class MemoryTelemetry:
    """Keeps records in a list (tests, plots, summaries).

    Parameters
    ----------
    every
        Keep one cycle in ``every``.
    """

    def __init__(self, every: int = 1) -> None:
        self._every = _check_every(every)
        self.records: list[TelemetryRecord] = []

    @property
    def every(self) -> int:
        """Keep one cycle in ``every``."""
        return self._every

    def submit(self, record: TelemetryRecord) -> None:
        """Append the record."""
        self.records.append(record)

    async def start(self) -> None:
        """Nothing to start."""

    async def flush(self) -> None:
        """Nothing to flush."""

    async def close(self) -> None:
        """Nothing to close."""


class TeeTelemetry:
    """Hands every record to several sinks, each at its own ``every``.

    Parameters
    ----------
    sinks
        The sinks; the tee's ``every`` is the greatest common divisor of theirs, and a
        sink gets the records of the cycles its own ``every`` divides.
    """

    def __init__(self, sinks: Sequence[TelemetrySink]) -> None:
        if not sinks:
            raise ValueError("TeeTelemetry needs at least one sink")
        self.sinks = tuple(sinks)
        self._every = math.gcd(*(s.every for s in self.sinks))
        self._n = 0

    @property
    def every(self) -> int:
        """The greatest common divisor of the sinks' ``every``."""
        return self._every

    def submit(self, record: TelemetryRecord) -> None:
        """Give the record to each sink whose ``every`` divides this cycle."""
        cycle = self._n * self._every
        self._n += 1
        for s in self.sinks:
            if cycle % s.every == 0:
                s.submit(record)

    async def start(self) -> None:
        """Start every sink."""
        for s in self.sinks:
            await s.start()

    async def flush(self) -> None:
        """Flush every sink (their bounded waits run side by side)."""
        await asyncio.gather(*(s.flush() for s in self.sinks))

    async def close(self) -> None:
        """Close every sink."""
        await asyncio.gather(*(s.close() for s in self.sinks))


# ------------------------------------------------------------------- threaded sinks


class SinkPathError(YamabicoError):
    """A sink's target that cannot be written (the message names it and says why)."""


def check_target(path: str | os.PathLike[str], what: str = "telemetry") -> Path:
    """Refuse at once a path no sink could write, without opening it.

    A FIFO is accepted without being opened (opening one blocks until it has a reader).

    Parameters
    ----------
    path
        The file to be written (created or truncated).
    what
        What will be written there, for the message.

    Raises
    ------
    SinkPathError
        For a folder, a path whose folder does not exist or is not a folder, or a file
        or folder without write permission.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        folder = p.parent
        if not folder.is_dir():
            raise SinkPathError(
                f"{p}: cannot write the {what} there: folder {folder} does not exist"
            ) from None
        if not os.access(folder, os.W_OK):
            raise SinkPathError(
                f"{p}: cannot write the {what} there: folder {folder} is not writable"
            ) from None
        return p
    except OSError as exc:
        raise SinkPathError(
            f"{p}: cannot write the {what} there: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise SinkPathError(f"{p}: cannot write the {what} there: it is a folder")
    if not os.access(p, os.W_OK):
        raise SinkPathError(f"{p}: cannot write the {what} there: permission denied")
    return p


@dataclass(frozen=True, slots=True)
class SinkStats:
    """What a sink did with what it was given.

    Parameters
    ----------
    target
        Its file (or stream) name.
    written
        Items written.
    dropped
        Items dropped: queue full, after a write failure, or not written when a bounded
        wait gave up.
    invalid
        Items that could not be encoded (e.g. NaN in JSON), skipped.
    error
        The write failure that closed the sink, ``None`` when there was none.
    """

    target: str
    written: int
    dropped: int
    invalid: int
    error: str | None

    def to_json(self) -> dict[str, Any]:
        """The counters as a JSON-ready dict."""
        return {"target": self.target, "written": self.written, "dropped": self.dropped,
                "invalid": self.invalid, "error": self.error}


T = TypeVar("T")


class ThreadedSink(abc.ABC, Generic[T]):
    """A bounded queue and a writer thread (module docstring).

    Subclasses open, write and close the target in the writer thread
    (:meth:`_open`, :meth:`_write`, :meth:`_close`) and queue with :meth:`_put`.

    Parameters
    ----------
    target
        Name of the target, for messages and :class:`SinkStats`.
    every
        Keep one cycle in ``every`` (the daemon's decimation).
    max_pending
        Items held while the writer is behind; beyond it new ones are dropped and counted.
    poll
        How often the writer thread takes what is queued [s].
    timeout
        Longest :meth:`flush` waits for the writer, and :meth:`close` for its progress [s].
    """

    def __init__(
        self,
        target: str,
        *,
        every: int = 1,
        max_pending: int = 100_000,
        poll: float = 0.05,
        timeout: float = 2.0,
    ) -> None:
        self._every = _check_every(every)
        if isinstance(max_pending, bool) or not isinstance(max_pending, int) or max_pending < 1:
            raise ValueError(f"max_pending must be a whole number >= 1, got {max_pending!r}")
        for name, value in (("poll", poll), ("timeout", timeout)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        self.target = target
        self._max_pending = max_pending
        self._poll = float(poll)
        self._timeout = float(timeout)
        self._queue: collections.deque[T] = collections.deque()
        self._kick = threading.Event()
        self._put_lock = threading.Lock()
        self._done_cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._stopping = False
        self._abandoned = False
        self._closed = False
        self._queued = 0  # items queued (loop's thread)
        self._done = 0  # items taken off the queue (writer thread)
        self._dropped_full = 0  # loop's thread
        self._dropped_late = 0  # writer thread, or close() once it gave up
        self._written = 0
        self._invalid = 0
        self._error: str | None = None

    # ------------------------------------------------------------------ the loop's side

    @property
    def every(self) -> int:
        """Keep one cycle in ``every``."""
        return self._every

    @property
    def written(self) -> int:
        """Items written so far."""
        return self._written

    @property
    def dropped(self) -> int:
        """Items dropped so far (queue full, after a failure, or given up on)."""
        return self._dropped_full + self._dropped_late

    @property
    def invalid(self) -> int:
        """Items that could not be encoded, skipped."""
        return self._invalid

    @property
    def error(self) -> str | None:
        """The failure that closed the sink, ``None`` while it works."""
        return self._error

    def stats(self) -> SinkStats:
        """The counters so far."""
        return SinkStats(self.target, self._written, self.dropped, self._invalid, self._error)

    def _put(self, item: T) -> None:
        """Queue one item (never blocks; drops and counts when full or failed).

        Safe from any thread: besides the loop's, log lines come from wherever they are
        logged.
        """
        if self._closed:
            raise ValueError(f"{self.target}: the sink is closed")
        with self._put_lock:
            if self._error is not None or len(self._queue) >= self._max_pending:
                self._dropped_full += 1
                return
            self._queue.append(item)
            self._queued += 1

    async def start(self) -> None:
        """Start the writer thread, which opens the target (idempotent, never waits)."""
        if self._closed:
            raise ValueError(f"{self.target}: the sink is closed")
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._run, name=f"yamabico-sink {self.target}", daemon=True)
            self._thread.start()

    async def flush(self) -> None:
        """Wait until everything submitted so far is written, for at most ``timeout``."""
        if self._closed:
            return
        await self.start()
        goal = self._queued
        self._kick.set()
        await asyncio.to_thread(self._wait_done, goal, self._timeout)

    async def close(self) -> None:
        """Write what is queued, close the target and stop the thread (idempotent).

        Waits while the writer makes progress and at most ``timeout`` without; when it
        does not finish (its target accepts nothing), logs one error line and counts what
        was not written as dropped.
        """
        if self._closed:
            return
        await self.start()
        self._stopping = True
        self._kick.set()
        thread = self._thread
        assert thread is not None
        done = self._done
        while True:
            # A writer that still makes progress (a backlog after a stall) gets to finish:
            # only one that takes nothing for ``timeout`` is given up on.
            await asyncio.to_thread(thread.join, self._timeout)
            if not thread.is_alive() or self._done == done:
                break
            done = self._done
        self._closed = True
        if thread.is_alive():
            self._abandoned = True
            with self._done_cond:
                lost = self._queued - self._done
                self._done = self._queued
            self._dropped_late += lost
            _log.error(
                "%s: gave up after %g s: the target accepts nothing (a FIFO nobody "
                "reads?); %d item(s) not written", self.target, self._timeout, lost)

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    def _wait_done(self, goal: int, timeout: float) -> bool:
        with self._done_cond:
            return self._done_cond.wait_for(lambda: self._done >= goal, timeout)

    # ------------------------------------------------------------------ the writer's side

    @abc.abstractmethod
    def _open(self) -> None:
        """Open the target (writer thread; may block, as on a FIFO)."""

    @abc.abstractmethod
    def _write(self, items: list[T]) -> int:
        """Write a batch (writer thread); return how many were encoded, skip the rest."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Finish and close the target (writer thread)."""

    def _abort(self) -> None:
        """Release the target after a failure, raising nothing (writer thread)."""

    def _run(self) -> None:
        opened = False
        try:
            self._open()
            opened = True
        except OSError as exc:
            self._fail(exc)
        while True:
            self._kick.wait(self._poll)
            self._kick.clear()
            stopping = self._stopping
            self._drain()
            if stopping or self._abandoned:
                break
        if opened and self._error is None:
            try:
                self._close()
            except OSError as exc:
                self._fail(exc)

    def _drain(self) -> None:
        q = self._queue
        while q:
            n = min(len(q), 1000)
            batch = [q.popleft() for _ in range(n)]
            if self._abandoned:
                return
            if self._error is None:
                try:
                    good = self._write(batch)
                except OSError as exc:
                    self._fail(exc)
                    self._dropped_late += n
                else:
                    self._written += good
                    self._invalid += n - good
            else:
                self._dropped_late += n
            with self._done_cond:
                self._done += n
                self._done_cond.notify_all()

    def _fail(self, exc: OSError) -> None:
        self._error = exc.strerror or str(exc)
        _log.error("%s: %s; the sink is closed and drops what it is given from now on "
                   "(%d item(s) written)", self.target, self._error, self._written)
        with contextlib.suppress(Exception):  # failing already: a second error adds nothing
            self._abort()


class JsonlTelemetry(ThreadedSink[TelemetryRecord]):
    """Writes records as JSON Lines from a writer thread (module docstring).

    Parameters
    ----------
    target
        A file path (checked now by :func:`check_target`, opened by the writer thread,
        truncated) or an open text stream (left open).
    every
        Keep one cycle in ``every``.
    batch
        Most records serialised and written at once.
    max_pending
        Records held while the writer is behind; beyond it new records are dropped and
        counted in :attr:`dropped`. Records with non-finite numbers are skipped and
        counted in :attr:`invalid` (JSON has no NaN).
    poll, timeout
        See :class:`ThreadedSink`.

    Raises
    ------
    SinkPathError
        For a path that cannot be written.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | TextIO,
        *,
        every: int = 1,
        batch: int = 100,
        max_pending: int = 100_000,
        poll: float = 0.05,
        timeout: float = 2.0,
    ) -> None:
        if isinstance(batch, bool) or not isinstance(batch, int) or not (
                1 <= batch <= max_pending):
            raise ValueError(
                f"need 1 <= batch <= max_pending, got batch={batch!r}, max_pending={max_pending!r}"
            )
        if isinstance(target, (str, os.PathLike)):
            self._path: Path | None = check_target(target)
            self._stream: TextIO | None = None
            name = str(target)
        else:
            self._path = None
            self._stream = target
            name = getattr(target, "name", None) or type(target).__name__
        super().__init__(str(name), every=every, max_pending=max_pending, poll=poll,
                         timeout=timeout)
        self._batch = batch

    def submit(self, record: TelemetryRecord) -> None:
        """Queue the record (never blocks; drops and counts when behind or failed)."""
        self._put(record)

    def _open(self) -> None:
        if self._path is not None:
            self._stream = self._path.open("w", encoding="utf-8")

    def _write(self, items: list[TelemetryRecord]) -> int:
        stream = self._stream
        assert stream is not None
        good = 0
        for i in range(0, len(items), self._batch):
            buf = io.StringIO()
            for rec in items[i:i + self._batch]:
                try:
                    line = json.dumps(rec.to_json(), separators=(",", ":"), allow_nan=False)
                except ValueError:
                    # NaN or infinity: JSON has no such numbers, and one bad record must not
                    # stop the telemetry of a running robot.
                    continue
                buf.write(line)
                buf.write("\n")
                good += 1
            stream.write(buf.getvalue())
            stream.flush()
        return good

    def _close(self) -> None:
        if self._path is not None and self._stream is not None:
            self._stream.close()

    def _abort(self) -> None:
        if self._path is not None and self._stream is not None:
            # A buffered stream whose flush failed fails again on close: drop the buffer.
            with contextlib.suppress(OSError):
                self._stream.close()


def read_jsonl(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read a telemetry file back as a list of dicts (one per line)."""
    out: list[dict[str, Any]] = []
    with Path(path).open(encoding="utf-8") as f:
        for i, line in enumerate(f, 1):
            if not line.strip():
                continue
            obj = json.loads(line)
            if not isinstance(obj, dict):
                raise ValueError(f"{path}:{i}: a telemetry line must be an object")
            out.append(obj)
    return out


def _num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _vec(v: object, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_num(x) for x in v)


def validate_record(obj: object, modes: Sequence[str] | None = None) -> list[str]:
    """What makes ``obj`` not a telemetry record (empty when it is one).

    Parameters
    ----------
    obj
        A decoded JSON line.
    modes
        Allowed mode names; any string when ``None``.
    """
    if not isinstance(obj, dict):
        return [f"a record must be an object, got {type(obj).__name__}"]
    out: list[str] = []
    missing = [k for k in KEYS if k not in obj]
    extra = sorted(set(obj) - set(KEYS))
    if missing:
        out.append(f"missing keys: {', '.join(missing)}")
    if extra:
        out.append(f"unknown keys: {', '.join(extra)}")
    if "t" in obj and not _num(obj["t"]):
        out.append(f"t must be a finite number, got {obj['t']!r}")
    if "mode" in obj and (
        not isinstance(obj["mode"], str) or (modes is not None and obj["mode"] not in modes)
    ):
        allowed = list(modes) if modes is not None else "strings"
        out.append(f"mode must be one of {allowed}, got {obj['mode']!r}")
    for key, nullable in (("ref", True), ("est", False), ("true", True), ("correction", True)):
        if key not in obj:
            continue
        v = obj[key]
        if v is None and nullable:
            continue
        if not _vec(v, 3):
            out.append(f"{key} must be [x, y, theta] of finite numbers"
                       f"{' or null' if nullable else ''}, got {v!r}")
    for key in ("v_cmd", "v_meas"):
        if key in obj and not _vec(obj[key], 2):
            out.append(f"{key} must be [left, right] of finite numbers, got {obj[key]!r}")
    if "sonar" in obj:
        s = obj["sonar"]
        if not isinstance(s, list) or not all(r is None or (_num(r) and r >= 0) for r in s):
            out.append(f"sonar must be a list of ranges >= 0 or null, got {s!r}")
    return out
