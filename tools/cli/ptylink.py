"""A local serial link for trying the operator link without hardware or ``socat``.

``yamabico ptylink`` (or ``python -m tools.cli.ptylink`` in the repository) opens two
pseudo-terminals, prints their device names and copies bytes between them until
interrupted: give one to ``yamabico daemon --operator-port`` and the other to ``yamabico
teleop --port``, as a radio modem pair would be. (With ``socat`` installed, ``socat -d -d
pty,raw,echo=0 pty,raw,echo=0`` does the same.) POSIX only.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import sys
import threading
import tty
from collections.abc import Sequence
from dataclasses import dataclass, field


@dataclass
class PtyLink:
    """Two raw pseudo-terminals whose slave ends are joined through their masters.

    Attributes
    ----------
    names
        Device paths of the two ends (``/dev/pts/N``): open them like serial ports.
    """

    names: tuple[str, str] = ("", "")
    _masters: tuple[int, int] = (-1, -1)
    _slaves: tuple[int, int] = (-1, -1)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def open(self) -> PtyLink:
        """Create both terminals (raw mode, so no byte is translated) and start copying."""
        ends = [os.openpty(), os.openpty()]
        for _master, slave in ends:
            tty.setraw(slave)
        self._masters = (ends[0][0], ends[1][0])
        # The slaves stay open here so that a side closing its port does not hang up
        # the terminal for the next open.
        self._slaves = (ends[0][1], ends[1][1])
        self.names = (os.ttyname(ends[0][1]), os.ttyname(ends[1][1]))
        self._thread = threading.Thread(target=self._run, name="ptylink", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        a, b = self._masters
        peer = {a: b, b: a}
        while not self._stop.is_set():
            ready, _, _ = select.select([a, b], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue  # nobody has that end open right now
                if data:
                    with contextlib.suppress(OSError):
                        os.write(peer[fd], data)

    def close(self) -> None:
        """Stop copying and close both terminals."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for fd in (*self._masters, *self._slaves):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)

    def __enter__(self) -> PtyLink:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve() -> int:
    """Print the two device names and copy bytes until Ctrl-C."""
    with PtyLink() as link:
        robot, operator = link.names
        print(f"robot side:    yamabico daemon ... --operator-port {robot}", flush=True)
        print(f"operator side: yamabico teleop --port {operator}", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tools.cli.ptylink``: :func:`serve`."""
    argparse.ArgumentParser(prog="python -m tools.cli.ptylink",
                            description=__doc__.splitlines()[0]).parse_args(argv)
    return serve()


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``ptylink`` command."""
    p = subparsers.add_parser(
        "ptylink",
        help="open two joined pseudo-terminals, like a pair of radio modems (POSIX)",
        description=__doc__.splitlines()[0],
    )
    p.set_defaults(func=lambda args: serve())


if __name__ == "__main__":
    sys.exit(main())
