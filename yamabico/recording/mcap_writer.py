"""The MCAP recorder: every topic on its own channel, written by a thread of its own.

:class:`McapRecorder` writes an MCAP file (the ``mcap`` package, the ``record`` extra)
with one channel per topic of :func:`~yamabico.recording.model.topics`, each with its
JSON schema, registered when the file is opened; then the static messages (map, net,
transducer frames), a ``yamabico.robot`` metadata record
(:meth:`~yamabico.recording.model.RobotInfo.to_metadata`), the attachments it was given
(the map's JSON document as ``map.json``), and the messages as they come.

Messages are grouped in compressed chunks, and the chunk in progress is closed and
written out (with the file flushed to the operating system) at least every
``flush_every`` seconds. So when the daemon crashes, the file holds every message up to
the last chunk written: what is lost is the chunk in progress (at most ``flush_every``
seconds), what was still queued (at most ``poll`` seconds of records) and the summary
section (chunk indexes, statistics), which only :meth:`close` writes. (Run in a worker
process, :mod:`yamabico.recording.process`, the recorder outlives a crash of the daemon
and closes the file whole; this is what a crash of the recorder's own process loses.)
:func:`~yamabico.recording.reader.read_recording` reads such a file to its last whole
record; ``mcap recover`` (the mcap command-line tool) rewrites it with a summary.

A write failure (a full disk) closes the recorder like any
:class:`~yamabico.telemetry.ThreadedSink`: one error line, then everything is dropped and
counted; what was written before stays readable.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from yamabico.recording.model import Message, RobotInfo, TimeBase, topics
from yamabico.recording.schemas import schema_bytes
from yamabico.recording.sink import Encoded, ThreadedMessageSink
from yamabico.telemetry import check_target

__all__ = ["PROFILE", "McapRecorder"]

#: The MCAP profile of our files (none of the registered ones: JSON messages).
PROFILE = ""
_LIBRARY = "yamabico"


class McapRecorder(ThreadedMessageSink):
    """Writes the run to an MCAP file (module docstring).

    Parameters
    ----------
    path
        The file (checked now by :func:`~yamabico.telemetry.check_target`, opened by the
        writer thread).
    robot
        The robot; its transducers name the sonar channels.
    static
        Messages written first.
    attachments
        Files to attach: name -> (media type, bytes).
    time_base, clock, every, max_pending, poll, timeout
        See :class:`~yamabico.recording.sink.ThreadedMessageSink`.
    flush_every
        Longest a chunk stays open [s] (wall time): bounds what a crash loses.
    chunk_size
        Uncompressed size at which a chunk is closed anyway [bytes].

    Raises
    ------
    SinkPathError
        For a path that cannot be written.
    ImportError
        Without the ``mcap`` package.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        robot: RobotInfo,
        static: Sequence[Message | Encoded] = (),
        *,
        attachments: Mapping[str, tuple[str, bytes]] | None = None,
        time_base: TimeBase | None = None,
        clock: Callable[[], float] | None = None,
        every: int = 1,
        max_pending: int = 100_000,
        poll: float = 0.05,
        timeout: float = 2.0,
        flush_every: float = 1.0,
        chunk_size: int = 1 << 20,
    ) -> None:
        import mcap.writer  # noqa: F401 (the extra must be there before the run starts)

        self.path: Path = check_target(path, "recording")
        super().__init__(str(path), robot, static, time_base=time_base, clock=clock,
                         every=every, max_pending=max_pending, poll=poll, timeout=timeout)
        if not (flush_every > 0.0):
            raise ValueError(f"flush_every must be a positive number of seconds, got "
                             f"{flush_every!r}")
        self.attachments = dict(attachments or {})
        self._flush_every = float(flush_every)
        self._chunk_size = int(chunk_size)
        self._file: IO[bytes] | None = None
        self._writer: Any = None
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._flushed_at = 0.0

    def _open(self) -> None:
        from mcap.writer import CompressionType, Writer

        self._file = self.path.open("wb")
        w = Writer(self._file, chunk_size=self._chunk_size,
                   compression=CompressionType.ZSTD)
        self._writer = w
        w.start(profile=PROFILE, library=_LIBRARY)
        schema_ids: dict[str, int] = {}
        for topic in topics(self.robot.mounts):
            if topic.schema not in schema_ids:
                schema_ids[topic.schema] = w.register_schema(
                    topic.schema, "jsonschema", schema_bytes(topic.schema))
            self._channels[topic.name] = w.register_channel(
                topic.name, "json", schema_ids[topic.schema])
        w.add_metadata("yamabico.robot", self.robot.to_metadata())
        now = time.time_ns()
        for name, (media, data) in self.attachments.items():
            w.add_attachment(create_time=now, log_time=now, name=name, media_type=media,
                             data=data)
        self._emit_static()
        w.flush()
        self._flushed_at = time.monotonic()

    def _emit(self, messages: list[Encoded]) -> None:
        w = self._writer
        for m in messages:
            self._sequence += 1
            w.add_message(self._channels[m.topic], log_time=m.log_time, data=m.data,
                          publish_time=m.log_time, sequence=self._sequence)
        now = time.monotonic()
        if now - self._flushed_at >= self._flush_every:
            w.flush()
            self._flushed_at = now

    def _close(self) -> None:
        assert self._writer is not None and self._file is not None
        self._writer.finish()
        self._file.close()

    def _abort(self) -> None:
        if self._file is not None:
            with contextlib.suppress(OSError):  # its buffer cannot be written either
                self._file.close()
