"""The worker process of a recorder or a live server (:mod:`yamabico.recording.process`).

``python -m yamabico.recording.worker`` reads frames (:mod:`yamabico.recording.wire`) on
its standard input: first its set-up (a pickled
:class:`~yamabico.recording.process.RecorderSpec` or
:class:`~yamabico.recording.process.LiveSpec`), then records, log lines, operator events
and flush requests, which it hands to the sink the set-up makes. It answers on its
standard output with JSON lines: ``{"ready": true}`` once the sink runs (or ``{"failed":
reason}``), ``{"flushed": token, "stats": {...}}`` for each flush request, and ``{"final":
true, "stats": {...}, "extra": {...}}`` as it exits. Its log lines (a full disk's one
error line) go to its standard error, which is the loop's process's.

Its input ends when the loop's process closes the pipe or dies: either way the worker
writes what it read, closes the sink and exits. It ignores SIGINT, SIGTERM and SIGHUP,
which a terminal or a service manager sends the whole process group: the loop's process
decides when it ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import pickle
import signal
import sys
from typing import IO, Any, NoReturn

# A PLAN frame's pickle names the planner's classes: importing them on the first plan, in
# the middle of the run, holds the worker for seconds on a loaded machine (the whole
# planner package) while no record is read; imported here, it costs the worker's start-up,
# before it says it is ready.
import planner.query  # noqa: F401
from yamabico.recording.sink import ThreadedMessageSink
from yamabico.recording.wire import (
    CycleDecoder,
    Frame,
    FrameReader,
    Kind,
    flush_token,
    unpickle_log,
    unpickle_operator,
)

__all__ = ["main", "serve"]

_log = logging.getLogger("yamabico.recording.worker")
_READ = 1 << 20


def _say(out: IO[str], **what: Any) -> None:
    # The loop's process may be gone: then nobody listens, and the file still gets closed.
    with contextlib.suppress(OSError, ValueError):
        out.write(json.dumps(what) + "\n")
        out.flush()


def _read_spec(fd: int, reader: FrameReader) -> tuple[Any, list[Any]]:
    """The set-up frame, and any frames read with it."""
    while True:
        data = os.read(fd, _READ)
        if not data:
            raise EOFError("the input ended before the set-up")
        frames = reader.feed(data)
        if frames:
            first, rest = frames[0], frames[1:]
            if first.kind is not Kind.SPEC:
                raise ValueError(f"the first frame is {first.kind.name}, not the set-up")
            return pickle.loads(first.payload), rest


async def _take(f: Frame, sink: ThreadedMessageSink, cycles: CycleDecoder, out: IO[str]
                ) -> None:
    if f.kind is Kind.CYCLE:
        sink.submit_at(*cycles.cycle(f.payload))
    elif f.kind is Kind.STATE:
        cycles.state(f.payload)
    elif f.kind is Kind.PLAN:
        cycles.plan(f.payload)
    elif f.kind is Kind.LOG:
        lf = unpickle_log(f.payload)
        sink.log_at(lf.log_time, lf.entry)
    elif f.kind is Kind.OPERATOR:
        of = unpickle_operator(f.payload)
        sink.operator_at(of.log_time, of.monotonic, of.event)
    elif f.kind is Kind.FLUSH:
        await sink.flush()
        _say(out, flushed=flush_token(f.payload), stats=sink.stats().to_json())
    else:
        raise ValueError(f"a second set-up frame ({f.kind.name})")


async def serve(fd: int, out: IO[str]) -> int:
    """Serve one sink from the frames on ``fd``, answering on ``out`` (module docstring).

    Returns
    -------
    int
        The exit code: 0, or 1 when the set-up failed.
    """
    # Below every ordinary task, before any thread exists (threads inherit it): a worker
    # gets the cores only when the control loop does not want them, and a waking loop
    # never waits behind it.
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    reader = FrameReader()
    try:
        spec, pending = await asyncio.to_thread(_read_spec, fd, reader)
        with contextlib.suppress(OSError):
            os.nice(int(spec.nice))
        sink: ThreadedMessageSink = spec.make()
        await sink.start()
    except Exception as exc:
        _say(out, failed=f"{type(exc).__name__}: {exc}")
        return 1
    _say(out, ready=True)
    cycles = CycleDecoder()
    try:
        while True:
            for f in pending:
                await _take(f, sink, cycles, out)
            data = await asyncio.to_thread(os.read, fd, _READ)
            if not data:
                break
            pending = reader.feed(data)
    except Exception:
        # A broken stream ends the input, not the recording: what came before is closed
        # into the file as on any other end.
        _log.exception("%s: the records' stream broke", sink.target)
    finally:
        await sink.close()
        extra = {k: getattr(sink, k) for k in ("frames_dropped", "clients_served")
                 if hasattr(sink, k)}
        _say(out, final=True, stats=sink.stats().to_json(), extra=extra)
    return 0


def main() -> NoReturn:
    """Run the worker on standard input and output (module docstring), then exit."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    logging.basicConfig(format="%(levelname)s %(name)s: %(message)s", level=logging.WARNING)
    code = asyncio.run(serve(sys.stdin.fileno(), sys.stdout))
    # The file is closed and the counts are told: what is left is the interpreter's
    # teardown (the planner's modules, the live server's thread), which for a niced
    # process on a loaded machine outlasts the loop's process's wait for the exit, after
    # which it kills the worker.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
