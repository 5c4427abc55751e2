"""Recording and live view of the robot, in Foxglove's well-known schemas.

- :mod:`yamabico.recording.model`: the topics, frames and messages (the record model);
- :mod:`yamabico.recording.schemas`: their JSON schemas;
- :mod:`yamabico.recording.sink`: records to messages off the loop, and the log forwarder;
- :mod:`yamabico.recording.mcap_writer`: the MCAP recorder (the ``record`` extra);
- :mod:`yamabico.recording.live`: the Foxglove WebSocket server (the ``live`` extra);
- :mod:`yamabico.recording.reader`: reading recordings (and JSON Lines telemetry) back;
- :mod:`yamabico.recording.process`, :mod:`yamabico.recording.worker`,
  :mod:`yamabico.recording.wire`: the recorder and the live server in worker processes,
  fed compact records through a pipe.

The recorder and the live server are :class:`~yamabico.telemetry.ThreadedSink` s run in a
worker process each; the control loop's process only packs records and writes them to a
pipe without blocking: nothing here can slow the loop, stop it, or move the robot.
"""

from yamabico.recording.model import (
    LogEntry,
    Message,
    MessageBuilder,
    RobotInfo,
    TimeBase,
    Topic,
    static_messages,
    topics,
)
from yamabico.recording.sink import LogForwarder, MessageSink

__all__ = [
    "LogEntry",
    "LogForwarder",
    "Message",
    "MessageBuilder",
    "MessageSink",
    "RobotInfo",
    "TimeBase",
    "Topic",
    "static_messages",
    "topics",
]
