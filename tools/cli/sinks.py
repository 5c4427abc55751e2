"""The sinks of a run as ``yamabico sim`` and ``yamabico daemon`` make them.

``--telemetry FILE`` (JSON Lines, for scripts; a writer thread in the loop's process),
``--record FILE`` (MCAP, the ``record`` extra) and ``--live [HOST:]PORT`` (the Foxglove
WebSocket server, the ``live`` extra; on 127.0.0.1 unless a host is given; both in worker
processes of their own, :mod:`yamabico.recording.process`) each make one sink;
:class:`RunSinks` holds them, hands the daemon one sink for all (:attr:`RunSinks.sink`),
forwards the application's log lines to the recorder and the live view, and reports what
each sink did for the run's summary.

Everything that can be refused is refused before the run starts: a path no file can be
written to, a missing extra (:func:`check_arguments`), an address the live server cannot
bind (when the sinks are made).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from hal.types import SonarMount
from planner.world import MapData
from yamabico.recording.model import RobotInfo, TimeBase, static_messages
from yamabico.recording.process import SinkProcess
from yamabico.recording.sink import LogForwarder, MessageSink, encode
from yamabico.telemetry import (
    JsonlTelemetry,
    MemoryTelemetry,
    SinkStats,
    TeeTelemetry,
    TelemetrySink,
    check_target,
)
from yamabico.trajectory import cruise_speed

from .mission import MissionInputs

__all__ = ["MissingExtraError", "RunSinks", "add_arguments", "check_arguments", "make_sinks",
           "robot_info"]


#: Longest a simulation in virtual time waits for a worker to take a record [s].
VIRTUAL_WAIT = 2.0


class MissingExtraError(ValueError):
    """An option whose optional dependency is not installed (names the extra)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--record`` and ``--live`` to a command's parser."""
    p.add_argument("--record", metavar="FILE",
                   help="record the run to this MCAP file (Foxglove's schemas; "
                        "the 'record' extra)")
    p.add_argument("--live", metavar="[HOST:]PORT",
                   help="serve the live view over the Foxglove WebSocket protocol "
                        "(127.0.0.1 unless HOST is given; the 'live' extra)")


def _need(module: str, extra: str, option: str) -> None:
    try:
        __import__(module)
    except ImportError as exc:
        raise MissingExtraError(f"{option} needs the project's '{extra}' extra "
                           f"(pip install 'yamabico[{extra}]'): {exc}") from None


def check_arguments(args: argparse.Namespace) -> None:
    """Refuse now what the sinks could not do (bad paths, missing extras, bad --live).

    Raises
    ------
    yamabico.telemetry.SinkPathError
        For a path no file can be written to.
    MissingExtraError
        For ``--record`` without ``mcap`` or ``--live`` without ``websockets``.
    ValueError
        For a bad ``--live``.
    """
    if getattr(args, "telemetry", None):
        check_target(args.telemetry, "telemetry")
    if args.record:
        _need("mcap", "record", "--record")
        check_target(args.record, "recording")
    if args.live:
        from yamabico.recording.live import parse_listen

        _need("websockets", "live", "--live")
        parse_listen(args.live)


def robot_info(inputs: MissionInputs, mounts: Sequence[SonarMount], source: str) -> RobotInfo:
    """The robot of a run, for its recording and live view."""
    cfg = inputs.config.robot_config
    return RobotInfo(
        half_tread=cfg.robot.half_tread, r0=cfg.robot.r0, mounts=tuple(mounts),
        map_name=inputs.map_data.name, kappa_max=cfg.kappa_max, v_cruise=cruise_speed(cfg),
        v_reverse=cfg.limits_section.v_reverse, source=source)


@dataclass
class RunSinks:
    """The sinks of one run (module docstring).

    Attributes
    ----------
    telemetry
        The JSON Lines sink of ``--telemetry``.
    recorder
        The MCAP recorder of ``--record``.
    live
        The live server of ``--live``.
    memory
        Records kept in memory (for ``--plot``).
    """

    telemetry: JsonlTelemetry | None = None
    recorder: SinkProcess | None = None
    live: SinkProcess | None = None
    memory: MemoryTelemetry | None = None
    _forwarder: LogForwarder | None = field(default=None, repr=False)

    @property
    def message_sinks(self) -> list[MessageSink]:
        """The recorder and the live server (those that take log lines and events)."""
        return [s for s in (self.recorder, self.live) if s is not None]

    @property
    def sink(self) -> TelemetrySink | None:
        """One sink for the daemon: all of them, or ``None`` for none."""
        sinks: list[TelemetrySink] = [s for s in (self.telemetry, self.recorder, self.live,
                                                  self.memory) if s is not None]
        if not sinks:
            return None
        return sinks[0] if len(sinks) == 1 else TeeTelemetry(sinks)

    def bind_clock(self, now: Callable[[], float]) -> None:
        """Time log lines and operator events on the daemon's clock."""
        for s in self.message_sinks:
            s.bind_clock(now)

    def forward_logs(self) -> None:
        """Send the ``yamabico`` loggers' lines to the recorder and the live view."""
        if self.message_sinks and self._forwarder is None:
            self._forwarder = LogForwarder(self.message_sinks)
            logging.getLogger("yamabico").addHandler(self._forwarder)

    async def close(self) -> None:
        """Close every sink (their workers side by side) and stop forwarding log lines."""
        if self._forwarder is not None:
            logging.getLogger("yamabico").removeHandler(self._forwarder)
            self._forwarder = None
        await asyncio.gather(*(s.close() for s in (self.telemetry, self.recorder, self.live)
                               if s is not None))

    def stats(self) -> dict[str, Any]:
        """What each sink did, for the summary (``{"telemetry": {...}, ...}``)."""
        out: dict[str, Any] = {}
        for name, s in (("telemetry", self.telemetry), ("record", self.recorder),
                        ("live", self.live)):
            if s is not None:
                st: SinkStats = s.stats()
                out[name] = st.to_json()
        return out


def _map_attachment(map_data: MapData) -> dict[str, tuple[str, bytes]]:
    return {"map.json": ("application/json", json.dumps(map_data.to_json()).encode())}


def make_sinks(
    args: argparse.Namespace,
    inputs: MissionInputs,
    robot: RobotInfo,
    *,
    wall_clock: bool,
    keep_records: bool = False,
) -> RunSinks:
    """The sinks the arguments ask for (call :func:`check_arguments` first).

    Parameters
    ----------
    args
        The command's arguments (``telemetry``, ``telemetry_every``, ``record``, ``live``).
    inputs
        Map and net, for the static messages.
    robot
        The robot of the run.
    wall_clock
        Whether the daemon runs on the wall clock (else its virtual time is shifted to the
        wall-clock start for the log times: :class:`~yamabico.recording.model.TimeBase`;
        and the simulation waits for the recorder's worker rather than drop records:
        :class:`~yamabico.recording.process.SinkProcess`'s ``wait``).
    keep_records
        Also keep the records in memory.

    Raises
    ------
    OSError
        When the live server cannot bind its address.
    ValueError
        For a bad ``--telemetry-every``.
    yamabico.recording.process.SinkProcessError
        When a worker cannot be started.
    """
    every = args.telemetry_every
    out = RunSinks()
    if keep_records:
        out.memory = MemoryTelemetry(every=every)
    if args.telemetry:
        out.telemetry = JsonlTelemetry(args.telemetry, every=every)
    time_base = TimeBase(wall=wall_clock)
    # Encoded once for both workers, before the run (the net's scene is megabytes).
    static = ([encode(m) for m in static_messages(time_base.epoch_ns, inputs.map_data,
                                                  inputs.net, robot)]
              if args.record or args.live else [])
    wait = 0.0 if wall_clock else VIRTUAL_WAIT
    try:
        if args.record:
            from yamabico.recording.process import recorder_process

            out.recorder = recorder_process(args.record, robot, static,
                                            attachments=_map_attachment(inputs.map_data),
                                            time_base=time_base, every=every, wait=wait)
        if args.live:
            from yamabico.recording.live import parse_listen
            from yamabico.recording.process import live_process

            host, port = parse_listen(args.live)
            out.live = live_process(host, port, robot, static, time_base=time_base,
                                    every=every, wait=wait)
        for w in (out.recorder, out.live):
            if w is not None:
                w.ready()
    except BaseException:
        for w in (out.recorder, out.live):
            if w is not None:
                with contextlib.suppress(Exception):
                    w.close_now()
        raise
    return out
