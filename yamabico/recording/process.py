"""The recorder and the live server in a process of their own, fed by the loop's process.

Building Foxglove messages, encoding them as JSON, compressing MCAP chunks and serving
websockets is Python work; in a thread of the loop's own process it holds the
interpreter when the control loop wants to run. So ``yamabico sim`` and ``yamabico
daemon`` run each :class:`~yamabico.recording.sink.ThreadedMessageSink` (the MCAP
recorder, the live server) in a worker process (:mod:`yamabico.recording.worker`), and
the loop's process holds a :class:`SinkProcess`: a proxy that packs each record into a
compact frame (:mod:`yamabico.recording.wire`: a few ``struct`` packs) and writes it to
the worker's pipe.

The pipe is written without blocking. A frame that does not fit waits in a bounded
backlog of the proxy's own, tried again on the next record; beyond ``max_backlog`` bytes
whole records are dropped and counted. With ``wait`` > 0 (a simulation in virtual time,
where nothing real waits on the loop) the proxy waits up to that long for room instead,
so that a fast simulation does not outrun its recorder.

Lifecycle. The worker is started when the proxy is made and reads its set-up (a
:class:`RecorderSpec` or :class:`LiveSpec`) from the pipe; :meth:`SinkProcess.ready`
waits until it serves. It ignores SIGINT, SIGTERM and SIGHUP (a Ctrl-C in a terminal
reaches the whole process group): the proxy ends it. :meth:`SinkProcess.close` hands over
what is backlogged and closes the pipe; the worker writes everything it read, closes
the sink (the MCAP file with its summary), answers with its counts and exits; the proxy
kills a worker that does not within its bounded wait. When the loop's process dies
(SIGKILL, a crash) its end of the pipe closes with it: the worker reads what the pipe
still holds, closes the file just the same and exits. Such a recording loses only the
records the proxy held in its backlog (none while the worker keeps up) and the log lines
the dying process had not handed over.

Counts: the worker counts what its sink wrote, dropped and could not encode and reports
them on its standard output (JSON lines: ``ready``, ``flushed`` with the counts so far,
the final counts); the proxy adds what it dropped itself. A worker that dies (killed,
out of memory) is noticed on the next write: one error line, then everything is dropped
and counted.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import json
import logging
import os
import pickle
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from yamabico.errors import YamabicoError
from yamabico.recording.model import LogEntry, RobotInfo, TimeBase
from yamabico.recording.sink import Encoded, ThreadedMessageSink
from yamabico.recording.wire import Kind, RecordEncoder, frame
from yamabico.telemetry import OperatorEvent, SinkStats, TelemetryRecord, check_target

__all__ = [
    "LiveSpec",
    "RecorderSpec",
    "SinkProcess",
    "SinkProcessError",
    "WorkerSpec",
    "live_process",
    "recorder_process",
]

_log = logging.getLogger(__name__)

#: The pipe's capacity asked for (Linux's default ceiling for unprivileged users) [bytes].
PIPE_SIZE = 1 << 20
_F_SETPIPE_SZ = 1031
#: Bytes of records a proxy holds while its worker's pipe is full (beyond: dropped).
MAX_BACKLOG = 32 << 20
#: Longest :meth:`SinkProcess.close` waits for its worker's account [s]: a backstop; the
#: worker's sink gives up by itself after its ``timeout`` without progress.
CLOSE_LIMIT = 30.0
#: The worker's niceness (it also runs under SCHED_IDLE where the system has it).
WORKER_NICE = 5


class SinkProcessError(YamabicoError):
    """A worker that could not be started or did not answer (the message says which)."""


@dataclass(frozen=True)
class RecorderSpec:
    """The set-up of a recorder's worker (an :class:`~.mcap_writer.McapRecorder`).

    Parameters
    ----------
    path
        The file.
    robot
        The robot.
    static
        The static messages, encoded.
    attachments
        Files to attach: name -> (media type, bytes).
    flush_every
        Longest a chunk stays open [s].
    max_pending, poll, timeout
        The sink's queue, poll period [s] and bounded waits [s].
    nice
        The worker's niceness increment.
    """

    path: str
    robot: RobotInfo
    static: tuple[Encoded, ...] = ()
    attachments: Mapping[str, tuple[str, bytes]] = field(default_factory=dict)
    flush_every: float = 1.0
    max_pending: int = 100_000
    poll: float = 0.05
    timeout: float = 2.0
    nice: int = WORKER_NICE

    def make(self) -> ThreadedMessageSink:
        """The recorder (in the worker)."""
        from yamabico.recording.mcap_writer import McapRecorder

        return McapRecorder(self.path, self.robot, self.static,
                            attachments=self.attachments, flush_every=self.flush_every,
                            max_pending=self.max_pending, poll=self.poll,
                            timeout=self.timeout)


@dataclass(frozen=True)
class LiveSpec:
    """The set-up of a live server's worker (a :class:`~.live.LiveServer`).

    Parameters
    ----------
    host, port
        The address the socket is bound to (for its name).
    fd
        The listening socket's file descriptor in the worker.
    robot
        The robot.
    static
        The static messages, encoded (latched for every client).
    client_frames, max_clients
        See :class:`~yamabico.recording.live.LiveServer`.
    max_pending, poll, timeout
        The sink's queue, poll period [s] and bounded waits [s].
    nice
        The worker's niceness increment.
    """

    host: str
    port: int
    fd: int
    robot: RobotInfo
    static: tuple[Encoded, ...] = ()
    client_frames: int = 2_000
    max_clients: int = 8
    max_pending: int = 10_000
    poll: float = 0.05
    timeout: float = 2.0
    nice: int = WORKER_NICE

    def make(self) -> ThreadedMessageSink:
        """The live server, on the socket the loop's process bound (in the worker)."""
        from yamabico.recording.live import LiveServer

        sock = socket.socket(fileno=self.fd)
        return LiveServer(self.host, self.port, self.robot, self.static,
                          client_frames=self.client_frames, max_clients=self.max_clients,
                          max_pending=self.max_pending, poll=self.poll,
                          timeout=self.timeout, sock=sock)


WorkerSpec = RecorderSpec | LiveSpec


@dataclass
class _Account:
    """What the worker said last (its reader thread writes, the proxy reads)."""

    ready: bool = False
    failed: str | None = None
    flushed: int = 0
    stats: dict[str, Any] = field(default_factory=dict)
    final: bool = False
    gone: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def over(self) -> bool:
        """Whether nothing more will come: the final counts, or the worker's output ended."""
        return self.final or self.gone


class SinkProcess:
    """The loop's side of a sink in a worker process (module docstring).

    Parameters
    ----------
    target
        The sink's name (its file, ``ws://host:port``), for messages and statistics.
    spec
        The worker's set-up.
    robot
        The robot (its transducers bound the sonar ranges a record carries).
    time_base
        How the daemon's clock becomes log time (stamped here, as records are handed
        over).
    clock
        The daemon's clock, for the time of log lines and operator events.
    every
        Keep one cycle in ``every``.
    wait
        Longest a record waits for room in the pipe [s]; 0: never (drop and count).
    max_backlog
        Bytes held while the pipe is full; beyond, records are dropped and counted.
    timeout
        Longest :meth:`flush` waits, and :meth:`close` for the backlog to go [s].
    pass_fds
        File descriptors the worker inherits (the live server's socket).

    Raises
    ------
    SinkProcessError
        When the worker cannot be started or does not take its set-up.
    """

    def __init__(
        self,
        target: str,
        spec: WorkerSpec,
        robot: RobotInfo,
        *,
        time_base: TimeBase | None = None,
        clock: Callable[[], float] | None = None,
        every: int = 1,
        wait: float = 0.0,
        max_backlog: int = MAX_BACKLOG,
        timeout: float = 2.0,
        pass_fds: Sequence[int] = (),
    ) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"telemetry every must be a whole number >= 1, got {every!r}")
        if not (wait >= 0.0 and timeout > 0.0 and max_backlog > 0):
            raise ValueError(f"need wait >= 0, timeout > 0 and max_backlog > 0, got "
                             f"{wait!r}, {timeout!r}, {max_backlog!r}")
        self.target = target
        self.time_base = time_base if time_base is not None else TimeBase()
        self._clock = clock
        self._every = every
        self._wait = float(wait)
        self._max_backlog = int(max_backlog)
        self._timeout = float(timeout)
        self._encoder = RecordEncoder(len(robot.mounts))
        self._lock = threading.Lock()
        self._backlog = bytearray()
        self._sent = 0
        self._dropped = 0
        self._error: str | None = None
        self._closed = False
        self._token = 0
        self._account = _Account()
        self._said = threading.Condition()
        # The package's root, for a worker started from a source tree.
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "yamabico.recording.worker"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, pass_fds=tuple(pass_fds), env=env)
        except OSError as exc:
            raise SinkProcessError(f"{target}: cannot start its worker: {exc}") from exc
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._pipe: IO[bytes] = self._proc.stdin
        self._fd = self._pipe.fileno()
        self._reader = threading.Thread(target=self._listen, args=(self._proc.stdout,),
                                        name=f"yamabico-worker {target}", daemon=True)
        self._reader.start()
        with contextlib.suppress(OSError):  # a smaller pipe only means an earlier backlog
            fcntl.fcntl(self._fd, _F_SETPIPE_SZ, PIPE_SIZE)
        try:
            # Before the run: the set-up (megabytes with the net's scene) may block.
            self._pipe.write(frame(Kind.SPEC, pickle.dumps(spec, pickle.HIGHEST_PROTOCOL)))
            self._pipe.flush()
        except OSError as exc:
            self._kill()
            raise SinkProcessError(f"{target}: its worker did not take its set-up: "
                                   f"{exc.strerror or exc}") from exc
        os.set_blocking(self._fd, False)

    # ------------------------------------------------------------------ the loop's side

    @property
    def every(self) -> int:
        """Keep one cycle in ``every``."""
        return self._every

    @property
    def url(self) -> str:
        """The target's name (``ws://host:port`` for a live server)."""
        return self.target

    @property
    def pid(self) -> int:
        """The worker's process id."""
        return self._proc.pid

    @property
    def frames_dropped(self) -> int:
        """Frames a live server dropped for slow clients (known once it is closed)."""
        return int(self._account.extra.get("frames_dropped", 0))

    def ready(self, timeout: float = 60.0) -> None:
        """Wait until the worker serves (its sink is made and started) [s].

        Raises
        ------
        SinkProcessError
            When it failed (its reason), exited or did not answer in time.
        """
        with self._said:
            self._said.wait_for(lambda: self._account.ready or self._account.failed
                                is not None or self._account.over, timeout)
            acc = self._account
        if acc.ready:
            return
        reason = acc.failed or ("it exited" if self._proc.poll() is not None
                                else f"no answer in {timeout:g} s")
        self._kill()
        raise SinkProcessError(f"{self.target}: its worker did not start: {reason}")

    def bind_clock(self, now: Callable[[], float]) -> None:
        """Time log lines and operator events on this clock (the daemon's ``now``)."""
        self._clock = now

    def _now(self) -> float:
        return self._clock() if self._clock is not None else 0.0

    def submit(self, record: TelemetryRecord) -> None:
        """Hand one cycle's record over (never blocks unless ``wait`` > 0)."""
        unit = self._encoder.cycle(self.time_base.log_time(record.t), record)
        with self._lock:
            if self._send(unit):
                self._encoder.sent(record)

    def log(self, entry: LogEntry) -> None:
        """Hand a log line over (any thread; never blocks unless ``wait`` > 0)."""
        if self._closed:
            raise ValueError(f"{self.target}: the sink is closed")
        unit = RecordEncoder.log(self.time_base.log_time(self._now()), entry)
        with self._lock:
            self._send(unit)

    def operator(self, event: OperatorEvent) -> None:
        """Hand a request of the operator link and its answer over."""
        t = self._now()
        unit = RecordEncoder.operator(self.time_base.log_time(t), t, event)
        with self._lock:
            self._send(unit)

    def _send(self, unit: bytes, items: int = 1) -> bool:
        """Write a unit whole, backlog it, or drop and count it (lock held)."""
        if self._error is not None or self._closed:
            self._dropped += items
            return False
        written = 0
        if self._backlog:
            self._push()
        if not self._backlog and self._error is None:
            written = self._write(unit)
            if written == len(unit):
                self._sent += items
                return True
        if self._error is not None:
            self._dropped += items
            return False
        if written == 0 and len(self._backlog) + len(unit) > self._max_backlog:
            self._dropped += items
            return False
        # A unit begun in the pipe must be finished there, whatever the backlog holds.
        self._backlog += memoryview(unit)[written:]
        self._sent += items
        if self._wait > 0.0:
            self._push(time.monotonic() + self._wait)
        return True

    def _write(self, data: bytes | bytearray | memoryview) -> int:
        try:
            return os.write(self._fd, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            self._lost(exc)
            return 0

    def _push(self, deadline: float | None = None) -> None:
        """Move backlog into the pipe: what fits now, or all of it until ``deadline``."""
        while self._backlog and self._error is None:
            n = self._write(self._backlog)
            del self._backlog[:n]
            if not self._backlog or deadline is None:
                return
            left = deadline - time.monotonic()
            if left <= 0.0:
                return
            with contextlib.suppress(OSError):
                select.select([], [self._fd], [], left)

    def _lost(self, exc: OSError) -> None:
        code = self._proc.poll()
        self._error = (f"its worker ended (exit code {code})" if code is not None
                       else f"its worker's pipe failed: {exc.strerror or exc}")
        lost = len(self._backlog)
        self._backlog.clear()
        _log.error("%s: %s; what it is given is dropped and counted from now on "
                   "(%d byte(s) backlogged lost)", self.target, self._error, lost)

    async def start(self) -> None:
        """Nothing to start: the worker runs since the proxy was made (checks it is open)."""
        if self._closed:
            raise ValueError(f"{self.target}: the sink is closed")

    async def flush(self) -> None:
        """Wait until the worker wrote everything handed over so far, for at most ``timeout``."""
        if self._closed:
            return
        await asyncio.to_thread(self._flush_now)

    def _flush_now(self) -> None:
        deadline = time.monotonic() + self._timeout
        with self._lock:
            self._token += 1
            token = self._token
            self._send(RecordEncoder.flush(token), items=0)
            self._push(deadline)
        with self._said:
            self._said.wait_for(lambda: self._account.flushed >= token or self._account.over,
                                max(0.0, deadline - time.monotonic()))

    async def close(self) -> None:
        """Hand over the backlog, end the worker and collect its counts (idempotent).

        Waits at most ``timeout`` for the backlog to go into the pipe, then for the
        worker's counts while its sink writes (the sink gives up after its ``timeout``
        without progress; :data:`CLOSE_LIMIT` bounds the whole); a worker still running
        then is killed, and what it did not account for is counted as dropped.
        """
        if self._closed:
            return
        await asyncio.to_thread(self.close_now)

    def close_now(self) -> None:
        """:meth:`close`, for callers without an event loop (blocks as long)."""
        if self._closed:
            return
        with self._lock:
            self._push(time.monotonic() + self._timeout)
            self._closed = True
            if self._backlog:
                _log.error("%s: its worker took nothing for %g s; %d byte(s) of records "
                           "not handed over", self.target, self._timeout, len(self._backlog))
                self._backlog.clear()
        with contextlib.suppress(OSError):
            self._pipe.close()  # the worker's end of input: it finishes and answers
        with self._said:
            told = self._said.wait_for(lambda: self._account.over, CLOSE_LIMIT)
        try:
            self._proc.wait(self._timeout)
        except subprocess.TimeoutExpired:
            if told:
                _log.error("%s: its worker did not exit %g s after its account; killed",
                           self.target, self._timeout)
            else:
                _log.error("%s: its worker gave no account in %g s; killed", self.target,
                           CLOSE_LIMIT + self._timeout)
            self._kill()
        self._reader.join(self._timeout)

    def _kill(self) -> None:
        with contextlib.suppress(OSError):
            self._proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._proc.wait(self._timeout)
        with contextlib.suppress(OSError):
            self._pipe.close()

    async def __aenter__(self) -> SinkProcess:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ------------------------------------------------------------------ accounts

    def _listen(self, out: IO[bytes]) -> None:
        """Read the worker's answers (a thread that sleeps in ``read`` between them)."""
        for line in out:
            try:
                said = json.loads(line)
            except ValueError:
                continue
            with self._said:
                acc = self._account
                if "ready" in said:
                    acc.ready = True
                if "failed" in said:
                    acc.failed = str(said["failed"])
                if "stats" in said:
                    acc.stats = dict(said["stats"])
                if "flushed" in said:
                    acc.flushed = int(said["flushed"])
                if said.get("final"):
                    acc.final = True
                    acc.extra = dict(said.get("extra", {}))
                self._said.notify_all()
        with self._said:
            self._account.gone = True
            self._said.notify_all()

    def stats(self) -> SinkStats:
        """The counts: the worker's, with what was dropped here (module docstring).

        Once closed, what the worker did not account for (it died, or was killed) is
        counted as dropped.
        """
        with self._said:
            acc = self._account
            st = dict(acc.stats)
            final = acc.final
        written = int(st.get("written", 0))
        dropped = int(st.get("dropped", 0)) + self._dropped
        invalid = int(st.get("invalid", 0))
        error = self._error or st.get("error")
        if self._closed and not final:
            dropped += max(0, self._sent - written - int(st.get("dropped", 0)) - invalid)
            error = error or "its worker gave no account of the run"
        return SinkStats(self.target, written, dropped, invalid, error)


def recorder_process(
    path: str | os.PathLike[str],
    robot: RobotInfo,
    static: Sequence[Encoded] = (),
    *,
    attachments: Mapping[str, tuple[str, bytes]] | None = None,
    time_base: TimeBase | None = None,
    every: int = 1,
    wait: float = 0.0,
    flush_every: float = 1.0,
    max_backlog: int = MAX_BACKLOG,
    nice: int = WORKER_NICE,
) -> SinkProcess:
    """An MCAP recorder in a worker process (module docstring).

    Parameters
    ----------
    path
        The file (checked now; the worker opens it).
    robot, static, attachments, flush_every
        See :class:`~yamabico.recording.mcap_writer.McapRecorder`.
    time_base, every, wait, max_backlog
        See :class:`SinkProcess`.
    nice
        The worker's niceness increment.

    Raises
    ------
    SinkPathError
        For a path that cannot be written.
    SinkProcessError
        When the worker cannot be started.
    """
    p = check_target(path, "recording")
    spec = RecorderSpec(str(p), robot, tuple(static), dict(attachments or {}),
                        flush_every=flush_every, nice=nice)
    return SinkProcess(str(path), spec, robot, time_base=time_base, every=every, wait=wait,
                       max_backlog=max_backlog)


def live_process(
    host: str,
    port: int,
    robot: RobotInfo,
    static: Sequence[Encoded] = (),
    *,
    time_base: TimeBase | None = None,
    every: int = 1,
    wait: float = 0.0,
    max_backlog: int = MAX_BACKLOG,
    nice: int = WORKER_NICE,
) -> SinkProcess:
    """A live server in a worker process, on a socket bound here (module docstring).

    Parameters
    ----------
    host, port
        Where to listen (port 0: any free port); bound now, so a bad address or a port in
        use fails here.
    robot, static
        See :class:`~yamabico.recording.live.LiveServer`.
    time_base, every, wait, max_backlog
        See :class:`SinkProcess`.
    nice
        The worker's niceness increment.

    Raises
    ------
    OSError
        When the address cannot be bound.
    SinkProcessError
        When the worker cannot be started.
    """
    from yamabico.recording.live import listen

    sock = listen(host, port)
    try:
        bound = sock.getsockname()[1]
        spec = LiveSpec(host, bound, sock.fileno(), robot, tuple(static), nice=nice)
        return SinkProcess(f"ws://{host}:{bound}", spec, robot, time_base=time_base,
                           every=every, wait=wait, max_backlog=max_backlog,
                           pass_fds=(sock.fileno(),))
    finally:
        sock.close()  # the worker holds its own copy
