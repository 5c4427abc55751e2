"""Reading a recording back: an MCAP file of :mod:`yamabico.recording`, whole or cut short.

:func:`read_recording` reads the file from its start, record by record (the ``mcap``
package's stream reader), so a file whose writer never finished (a crash, a full disk)
is read up to its last whole record: :attr:`Recording.complete` says whether it ended
with its summary, :attr:`Recording.note` what was missing.

:func:`records_from_jsonl` turns a JSON Lines telemetry file back into records, for the
tools that draw either kind of file.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from planner.geometry import Pose
from yamabico.errors import YamabicoError
from yamabico.recording.model import RobotInfo
from yamabico.telemetry import Delta, TelemetryRecord, WheelSpeeds, read_jsonl, validate_record

__all__ = [
    "RecordedMessage",
    "Recording",
    "RecordingError",
    "read_recording",
    "records_from_jsonl",
]


class RecordingError(YamabicoError):
    """A file that is not a readable recording (the message names it and says why)."""


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One message read back: topic, log time [ns], decoded JSON."""

    topic: str
    log_time: int
    data: dict[str, Any]


@dataclass
class Recording:
    """An MCAP recording read back.

    Attributes
    ----------
    path
        The file.
    schemas
        Each topic's schema name.
    messages
        Each topic's messages, in the file's order.
    counts
        Each topic's number of messages.
    metadata
        The metadata records by name.
    attachments
        The attachments by name: (media type, bytes).
    complete
        Whether the file ended with its summary and footer (the writer finished).
    note
        What was missing when it did not, else empty.
    """

    path: str
    schemas: dict[str, str] = field(default_factory=dict)
    messages: dict[str, list[RecordedMessage]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    complete: bool = False
    note: str = ""

    @property
    def counts(self) -> dict[str, int]:
        """Each topic's number of messages."""
        return {t: len(self.messages.get(t, ())) for t in self.schemas}

    def robot(self) -> RobotInfo:
        """The robot of the run (from the ``yamabico.robot`` metadata).

        Raises
        ------
        RecordingError
            When the file has none, or a bad one.
        """
        meta = self.metadata.get("yamabico.robot")
        if meta is None:
            raise RecordingError(f"{self.path}: no yamabico.robot metadata: not a recording "
                                 "of yamabico")
        try:
            return RobotInfo.from_metadata(meta)
        except ValueError as exc:
            raise RecordingError(f"{self.path}: {exc}") from exc

    def of(self, topic: str) -> list[RecordedMessage]:
        """The messages of ``topic`` (empty when it has none)."""
        return self.messages.get(topic, [])

    def all(self) -> Iterator[RecordedMessage]:
        """Every message, by log time (ties in the file's order)."""
        everything = [m for msgs in self.messages.values() for m in msgs]
        everything.sort(key=lambda m: m.log_time)
        return iter(everything)


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read an MCAP recording (module docstring).

    Raises
    ------
    RecordingError
        For a file that cannot be read, is not MCAP, or has a message that is not JSON.
    ImportError
        Without the ``mcap`` package.
    """
    from mcap.exceptions import EndOfFile, InvalidMagic, McapError
    from mcap.records import (
        Attachment,
        Channel,
        DataEnd,
        Footer,
        Message,
        Metadata,
        Schema,
    )
    from mcap.stream_reader import StreamReader

    p = Path(path)
    rec = Recording(str(p))
    schema_names: dict[int, str] = {}
    channels: dict[int, str] = {}
    try:
        f = p.open("rb")
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from None
    ended = False
    with f:
        try:
            for r in StreamReader(f, record_size_limit=1 << 30).records:
                if isinstance(r, Schema):
                    schema_names[r.id] = r.name
                elif isinstance(r, Channel):
                    channels[r.id] = r.topic
                    rec.schemas[r.topic] = schema_names.get(r.schema_id, "")
                    rec.messages.setdefault(r.topic, [])
                elif isinstance(r, Message):
                    topic = channels.get(r.channel_id)
                    if topic is None:
                        raise RecordingError(f"{p}: message on unknown channel {r.channel_id}")
                    try:
                        data = json.loads(r.data)
                    except (UnicodeDecodeError, ValueError) as exc:
                        raise RecordingError(f"{p}: a message on {topic} at {r.log_time} ns "
                                             f"is not JSON: {exc}") from None
                    rec.messages[topic].append(RecordedMessage(topic, r.log_time, data))
                elif isinstance(r, Metadata):
                    rec.metadata[r.name] = dict(r.metadata)
                elif isinstance(r, Attachment):
                    rec.attachments[r.name] = (r.media_type, bytes(r.data))
                elif isinstance(r, DataEnd):
                    ended = True
                elif isinstance(r, Footer):
                    rec.complete = ended
        except InvalidMagic:
            raise RecordingError(f"{p}: not an MCAP file") from None
        except (EndOfFile, McapError, EOFError, ValueError, KeyError) as exc:
            # Cut short (a crash, a full disk): everything before the cut is kept.
            rec.note = (f"the file ends inside a record ({type(exc).__name__}): its writer "
                        "did not finish; read up to the last whole record")
    if not rec.complete and not rec.note:
        rec.note = "the file has no summary: its writer did not finish"
    return rec


def _pose(v: Any) -> Pose | None:
    return None if v is None else Pose(float(v[0]), float(v[1]), float(v[2]))


def records_from_jsonl(path: str | os.PathLike[str]) -> list[TelemetryRecord]:
    """The records of a JSON Lines telemetry file (:class:`~yamabico.telemetry.JsonlTelemetry`).

    Raises
    ------
    RecordingError
        For an unreadable file or a line that is not a record, naming the line.
    """
    try:
        objs = read_jsonl(path)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise RecordingError(f"{path}: {exc}") from None
    out: list[TelemetryRecord] = []
    for i, obj in enumerate(objs, 1):
        problems = validate_record(obj)
        if problems:
            raise RecordingError(f"{path}: record {i}: {'; '.join(problems)}")
        est = _pose(obj["est"])
        assert est is not None
        c = obj["correction"]
        out.append(TelemetryRecord(
            t=float(obj["t"]), mode=str(obj["mode"]), ref=_pose(obj["ref"]), est=est,
            true=_pose(obj["true"]), v_cmd=WheelSpeeds(*map(float, obj["v_cmd"])),
            v_meas=WheelSpeeds(*map(float, obj["v_meas"])),
            sonar=tuple(None if r is None else float(r) for r in obj["sonar"]),
            correction=None if c is None else Delta(*map(float, c)),
        ))
    if not out:
        raise RecordingError(f"{path}: no records")
    if not all(math.isfinite(r.t) for r in out):
        raise RecordingError(f"{path}: a record's time is not finite")
    return out
