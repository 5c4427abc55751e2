"""A simulated RoboClaw and sonar board on byte streams, driving a :class:`SimRobot`.

The devices speak the real wire protocols (:mod:`hal.roboclaw` packet serial, and COBS +
CRC16 frames of the sonar messages, :mod:`hal.framing`), so :class:`hal.serial_backend`
talks to them exactly as to the hardware. Each device sits behind a transport:

- :class:`PtyTransport`: a pseudo-terminal pair (``os.openpty``); the backend opens a
  stable symlink to the slave side, the way a udev ``/dev/serial/by-id/...`` link points at
  whichever ``ttyUSBn`` the adapter got, so a re-plugged port has the same URL;
- :class:`SocketTransport`: a TCP server on 127.0.0.1 for pyserial's ``socket://`` URLs.

:class:`SerialSimulation` wires a robot, both devices and their transports together, runs
one I/O thread per device and steps the physics: explicitly with :meth:`advance` (virtual
time, the default: the backends take ``clock=sim.clock`` so that their stamps and timers use
simulated time) or in step with the wall clock with ``start(realtime=True)``. Its clock,
a :class:`SerialStepClock`, is also the one an application's loop runs on in virtual time:
each of its sleeps steps the simulation.

Conventions kept from the hardware:

- RoboClaw: packets to another address are ignored; a valid write is acknowledged with
  0xFF, a bad one is not answered; the serial timeout (command 14) stops both motors when no
  valid packet arrived in time (any packet resets it, reads included); a stalled motor
  (``FaultSet.motor_stall``) shows as that channel's speed error in the status word (90).
  Speed commands ramp at the commanded acceleration (command 40) or jump (command 37).
- Sonar board: pings nothing until a ``Sonar_Config`` enables transducers; answers a
  config with a heartbeat and an immediate ping cycle, then pings every ping period and
  sends a heartbeat every heartbeat period (simulated time).
- Transport faults of the robot's :class:`~sim_hal.faults.FaultSet`: ``frame_loss`` loses
  a host packet (RoboClaw: no answer, the serial timeout is not reset) or a board frame;
  ``latency`` delays every answer [s] (wall clock, it is a wire delay); ``port_unplugged``
  closes both ports (pty or socket) until it is cleared.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import random
import select
import shutil
import socket
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from types import TracebackType
from typing import Any, Literal, Protocol, Self

from hal import can_codec
from hal.clock import Hold, Holds
from hal.framing import FrameDecoder, encode_frame
from hal.roboclaw import (
    DEFAULT_ADDRESS,
    INT32_MIN,
    Ack,
    DriveSpeeds,
    DriveSpeedsAccel,
    EncoderCount,
    EncoderPair,
    EncoderScale,
    EncoderSpeed,
    ReadEncoder,
    ReadEncoders,
    ReadSpeed,
    ReadSpeeds,
    ReadStatus,
    Reply,
    Request,
    RequestDecoder,
    SetSerialTimeout,
    SpeedPair,
    Status,
    StatusBit,
    encode_reply,
)
from hal.serial_backend import SerialDrive, SerialSonars, parse_sonar_payload, sonar_payload
from sim_hal.faults import FaultSet
from sim_hal.robot import SimRobot

__all__ = [
    "PtyTransport",
    "SerialSimulation",
    "SerialStepClock",
    "SimRoboClaw",
    "SimSerialDrive",
    "SimSerialSonars",
    "SimSonarBoard",
    "SocketTransport",
    "Transport",
]

_EPS = 1e-9


def _wrap32(count: int) -> int:
    """A counter value as the RoboClaw's 32-bit register holds it (read as signed)."""
    return (count - INT32_MIN) % 2**32 + INT32_MIN


class SimRoboClaw:
    """A two-channel RoboClaw in packet-serial mode: M1 drives the left wheel, M2 the right.

    Parameters
    ----------
    robot
        The robot whose wheels it drives (its ``faults`` are read at every packet).
    address
        Packet-serial address it answers to.
    counts_per_metre
        Encoder counts per metre [1/m]; default one count per ``encoder_resolution``.
    seed
        Seed of the frame-loss draws.

    Attributes
    ----------
    silent
        Set to make the controller deaf and mute (a dead UART): nothing is answered and the
        serial timeout runs out.
    extra_status
        Status bits (:class:`~hal.roboclaw.StatusBit`) a test adds to the status word.
    received
        The last 1000 requests obeyed, oldest first.
    """

    def __init__(
        self,
        robot: SimRobot,
        *,
        address: int = DEFAULT_ADDRESS,
        counts_per_metre: float | None = None,
        seed: int = 0,
    ) -> None:
        self.robot = robot
        self.address = address
        cpm = (
            counts_per_metre
            if counts_per_metre is not None
            else 1.0 / robot.config.encoder_resolution
        )
        self.scale = EncoderScale.from_counts_per_metre(cpm)
        self.silent = False
        self.extra_status = 0
        self.received: deque[Request] = deque(maxlen=1000)
        self.lost = 0
        self.timeouts = 0
        self._decoder = RequestDecoder()
        self._rng = random.Random(seed)
        self._serial_timeout = 0.0
        self._last_packet = robot.time
        self._target = (0.0, 0.0)
        self._command = (0.0, 0.0)
        self._accel: float | None = None
        self._timed_out = False

    @property
    def faults(self) -> FaultSet:
        """The robot's injected faults."""
        return self.robot.faults

    @property
    def serial_timeout(self) -> float:
        """The serial timeout in force [s]; 0 when disabled."""
        return self._serial_timeout

    @property
    def decoder(self) -> RequestDecoder:
        """The packet parser (its counters show skipped noise)."""
        return self._decoder

    def receive(self, data: bytes) -> bytes:
        """Take bytes from the host; return the answers to the packets they complete."""
        out = bytearray()
        for packet in self._decoder.feed(data):
            if packet.address != self.address or self.silent:
                continue
            if self._rng.random() < self.faults.frame_loss:
                self.lost += 1
                continue
            self._last_packet = self.robot.time
            self._timed_out = False
            self.received.append(packet.request)
            out += encode_reply(packet.request, self._execute(packet.request), self.address)
        return bytes(out)

    def drain(self) -> bytes:
        """Output not triggered by the host: none for a RoboClaw."""
        return b""

    def _counts(self) -> tuple[int, int]:
        left, right = self.robot.wheel_state()
        return (
            _wrap32(round(left.position * self.scale.counts_per_metre)),
            _wrap32(round(right.position * self.scale.counts_per_metre)),
        )

    def _speeds(self) -> tuple[int, int]:
        left, right = self.robot.wheel_state()
        return self.scale.to_counts(left.velocity), self.scale.to_counts(right.velocity)

    def status_bits(self) -> int:
        """The status word now: stalled motors as speed errors, plus ``extra_status``."""
        bits = self.extra_status
        left, right = self.robot.controller_faults()
        if left is not None:
            bits |= StatusBit.M1_SPEED_ERROR
        if right is not None:
            bits |= StatusBit.M2_SPEED_ERROR
        return int(bits)

    def _execute(self, request: Request) -> Reply:
        to_m = self.scale.to_metres
        match request:
            case SetSerialTimeout():
                self._serial_timeout = request.seconds
                return Ack()
            case DriveSpeeds(m1=m1, m2=m2):
                self._target, self._accel = (to_m(m1), to_m(m2)), None
                return Ack()
            case DriveSpeedsAccel(accel=accel, m1=m1, m2=m2):
                self._target = (to_m(m1), to_m(m2))
                self._accel = to_m(accel) if accel > 0 else None
                return Ack()
            case ReadEncoders():
                return EncoderPair(*self._counts())
            case ReadEncoder(motor=motor):
                count = self._counts()[motor - 1]
                speed = self._speeds()[motor - 1]
                return EncoderCount(count, 0x02 if speed < 0 else 0x00)
            case ReadSpeed(motor=motor):
                speed = self._speeds()[motor - 1]
                return EncoderSpeed(speed, 0x01 if speed < 0 else 0x00)
            case ReadSpeeds():
                return SpeedPair(*self._speeds())
            case ReadStatus():
                return Status(self.status_bits())
        raise TypeError(f"unhandled request {request!r}")  # pragma: no cover

    def update(self, dt: float) -> None:
        """Run the controller for ``dt`` [s] before the robot steps: watchdog and ramps."""
        now = self.robot.time
        if (
            self._serial_timeout > 0.0
            and not self._timed_out
            and now - self._last_packet > self._serial_timeout + _EPS
        ):
            self._timed_out = True
            self.timeouts += 1
            self._target = self._command = (0.0, 0.0)
        cmd = []
        for c, t in zip(self._command, self._target, strict=True):
            if self._accel is None:
                cmd.append(t)
            else:
                step = self._accel * dt
                cmd.append(min(t, c + step) if t >= c else max(t, c - step))
        self._command = (cmd[0], cmd[1])
        self.robot.command(*self._command)


class SimSonarBoard:
    """The sonar board: one transducer per robot mount, COBS-framed sonar messages.

    Parameters
    ----------
    robot
        The robot whose sonar scans it reports.
    heartbeat_period
        Heartbeat period [s] of simulated time.
    seed
        Seed of the frame-loss draws.

    Attributes
    ----------
    silent
        Set to stop every output (a hung board).
    error_flags
        :class:`~hal.can_codec.SonarBoardError` bits a test sets; reported in heartbeats.
    configs
        Every ``Sonar_Config`` received, oldest first.
    """

    def __init__(self, robot: SimRobot, *, heartbeat_period: float = 0.1, seed: int = 0) -> None:
        if not (math.isfinite(heartbeat_period) and heartbeat_period > 0.0):
            raise ValueError(
                f"heartbeat_period must be finite and > 0 [s], got {heartbeat_period!r}"
            )
        self.robot = robot
        self.silent = False
        self.error_flags = 0
        self.configs: list[can_codec.SonarConfig] = []
        self.lost = 0
        self._count = len(robot.mounts)
        self._heartbeat_period = heartbeat_period
        self._decoder = FrameDecoder()
        self._rng = random.Random(seed)
        self._out = bytearray()
        self._enable = 0
        self._period = 0.1
        self._max_range_mm = min(0xFFFF, round(robot.config.sonar_max_range * 1000.0))
        self._next_ping = math.inf
        self._next_heartbeat = robot.time
        self._hb_seq = 0
        self._ping_seq = 0

    @property
    def decoder(self) -> FrameDecoder:
        """The frame decoder of host input (its counters show bad frames)."""
        return self._decoder

    @property
    def pinging(self) -> bool:
        """Whether any transducer is enabled."""
        return self._enable != 0

    def receive(self, data: bytes) -> bytes:
        """Take bytes from the host; return everything the board has to send now."""
        for payload in self._decoder.feed(data):
            msg = parse_sonar_payload(payload)
            if isinstance(msg, can_codec.SonarConfig):
                self._configure(msg)
        return self.drain()

    def drain(self) -> bytes:
        """Take the frames queued for the host."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def _configure(self, msg: can_codec.SonarConfig) -> None:
        self.configs.append(msg)
        if msg.ping_period_ms < 10:
            self.error_flags |= can_codec.SonarBoardError.CONFIG_REJECTED
            self._heartbeat()
            return
        self.error_flags &= ~can_codec.SonarBoardError.CONFIG_REJECTED
        self._enable = msg.enable_mask & ((1 << self._count) - 1)
        self._period = msg.ping_period_ms / 1000.0
        self._max_range_mm = msg.max_range_mm
        self._heartbeat()
        self._next_heartbeat = self.robot.time + self._heartbeat_period
        if self._enable:
            self._ping()
            self._next_ping = self.robot.time + self._period
        else:
            self._next_ping = math.inf

    def update(self) -> None:
        """Send what is due at the robot's current time (after the robot stepped)."""
        now = self.robot.time
        if now + _EPS >= self._next_heartbeat:
            self._heartbeat()
            self._next_heartbeat += self._heartbeat_period
            if self._next_heartbeat <= now:
                self._next_heartbeat = now + self._heartbeat_period
        if now + _EPS >= self._next_ping:
            self._ping()
            self._next_ping += self._period
            if self._next_ping <= now:
                self._next_ping = now + self._period

    def _emit(self, msg: can_codec.SonarMessage) -> None:
        if self.silent:
            return
        if self._rng.random() < self.robot.faults.frame_loss:
            self.lost += 1
            return
        self._out += encode_frame(sonar_payload(msg))

    def _heartbeat(self) -> None:
        flags = self.error_flags
        if flags & can_codec.SonarBoardError.TRANSDUCER_FAULT:
            state = can_codec.SonarBoardState.FAULT
        elif self._enable:
            state = can_codec.SonarBoardState.RUNNING
        else:
            state = can_codec.SonarBoardState.STOPPED
        self._emit(can_codec.SonarHeartbeat(state, flags, self._count, self._hb_seq))
        self._hb_seq = (self._hb_seq + 1) % 256

    def _ping(self) -> None:
        scan = self.robot.sonar_scan()
        for reading in scan.readings[: self._count]:
            if not self._enable & (1 << reading.index):
                continue
            status = can_codec.SonarRangeStatus[reading.status.name]
            range_mm = 0
            if reading.range is not None and status is can_codec.SonarRangeStatus.OK:
                range_mm = max(1, round(reading.range * 1000.0))
                if range_mm > self._max_range_mm:
                    status, range_mm = can_codec.SonarRangeStatus.OUT_OF_RANGE, 0
            self._emit(can_codec.SonarRange(reading.index, status, range_mm, self._ping_seq, 0))
        self._ping_seq = (self._ping_seq + 1) % 65536


# ---------------------------------------------------------------------------------------
# Transports


class Transport(Protocol):
    """The device side of a byte stream that can be unplugged and plugged again."""

    @property
    def url(self) -> str:
        """pyserial URL the host opens."""
        ...

    @property
    def plugged(self) -> bool:
        """Whether the port exists now."""
        ...

    def plug(self) -> None:
        """Make the port appear."""
        ...

    def unplug(self) -> None:
        """Make the port disappear (the host's next I/O fails)."""
        ...

    def read(self, timeout: float, wake: int | None = None) -> bytes:
        """Bytes from the host, waiting at most ``timeout`` [s]; empty when none.

        A byte written to the pipe end ``wake`` (a file descriptor) cuts the wait short;
        the read empties that pipe.
        """
        ...

    def write(self, data: bytes) -> None:
        """Bytes to the host; dropped when nobody listens or the buffer is full."""
        ...


def _wait_readable(fds: list[Any], timeout: float, wake: int | None) -> list[Any]:
    """Which of ``fds`` became readable within ``timeout`` [s]; a byte on the pipe end
    ``wake`` ends the wait early (the pipe is emptied, and is not among the result)."""
    if wake is None:
        if not fds:
            time.sleep(timeout)
            return []
        ready, _, _ = select.select(fds, [], [], timeout)
        return ready
    ready, _, _ = select.select([*fds, wake], [], [], timeout)
    if wake in ready:
        with contextlib.suppress(BlockingIOError):
            os.read(wake, 4096)
        ready = [fd for fd in ready if fd != wake]
    return ready


class PtyTransport:
    """A pseudo-terminal pair; the host opens :attr:`url`, a symlink to the slave side.

    Parameters
    ----------
    directory
        Where the symlink lives.
    name
        Name of the symlink.
    """

    def __init__(self, directory: str, name: str) -> None:
        self._url = os.path.join(directory, name)
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self.dropped = 0

    @property
    def url(self) -> str:
        """Path of the symlink the host opens."""
        return self._url

    @property
    def plugged(self) -> bool:
        """Whether the pty exists."""
        return self._master is not None

    def plug(self) -> None:
        """Create a fresh pty pair in raw mode and point the symlink at it."""
        with self._lock:
            if self._master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            tmp = self._url + ".new"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self._url)
            # Holding the slave open keeps the master readable while the host reconnects.
            self._master, self._slave = master, slave

    def unplug(self) -> None:
        """Remove the symlink and close both ends: the host's next I/O fails."""
        with self._lock:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._url)
            for fd in (self._master, self._slave):
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = None

    def read(self, timeout: float, wake: int | None = None) -> bytes:
        """Bytes the host wrote, waiting at most ``timeout`` [s] or until ``wake``
        (:meth:`Transport.read`)."""
        with self._lock:
            master = self._master
            if master is not None:
                ready = _wait_readable([master], timeout, wake)
                if ready:
                    try:
                        return os.read(master, 4096)
                    except OSError:
                        return b""
                return b""
        _wait_readable([], timeout, wake)
        return b""

    def write(self, data: bytes) -> None:
        """Write to the host; what does not fit in the pty's buffer is dropped."""
        with self._lock:
            if self._master is None:
                self.dropped += len(data)
                return
            view = memoryview(data)
            while view:
                try:
                    n = os.write(self._master, view)
                except OSError:
                    self.dropped += len(view)
                    return
                view = view[n:]


class SocketTransport:
    """A TCP server on 127.0.0.1 that one pyserial ``socket://`` client connects to.

    Parameters
    ----------
    port
        TCP port; 0 picks a free one at the first :meth:`plug` and keeps it afterwards.
    """

    def __init__(self, port: int = 0) -> None:
        self._host = "127.0.0.1"
        self._port = port
        self._lock = threading.Lock()
        self._server: socket.socket | None = None
        self._client: socket.socket | None = None
        self.dropped = 0

    @property
    def url(self) -> str:
        """``socket://127.0.0.1:port``."""
        return f"socket://{self._host}:{self._port}"

    @property
    def plugged(self) -> bool:
        """Whether the server listens."""
        return self._server is not None

    def plug(self) -> None:
        """Listen on the port (the same one after an unplug)."""
        with self._lock:
            if self._server is not None:
                return
            server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            server.bind((self._host, self._port))
            server.listen(1)
            server.setblocking(False)
            self._port = server.getsockname()[1]
            self._server = server

    def unplug(self) -> None:
        """Drop the client and stop listening."""
        with self._lock:
            for s in (self._client, self._server):
                if s is not None:
                    with contextlib.suppress(OSError):
                        s.close()
            self._client = self._server = None

    def read(self, timeout: float, wake: int | None = None) -> bytes:
        """Accept a client if one knocks; bytes it sent, waiting at most ``timeout`` [s]
        or until ``wake`` (:meth:`Transport.read`)."""
        with self._lock:
            server, client = self._server, self._client
            if server is not None:
                waiting = [server] if client is None else [server, client]
                ready = _wait_readable(waiting, timeout, wake)
                if server in ready:
                    with contextlib.suppress(BlockingIOError):
                        new, _ = server.accept()
                        new.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                        if client is not None:
                            client.close()
                        self._client = client = new
                if client is not None and client in ready:
                    try:
                        data = client.recv(4096)
                    except OSError:
                        data = b""
                    if not data:
                        client.close()
                        self._client = None
                    return data
                return b""
        _wait_readable([], timeout, wake)
        return b""

    def write(self, data: bytes) -> None:
        """Send to the client; dropped when none is connected."""
        with self._lock:
            if self._client is None:
                self.dropped += len(data)
                return
            try:
                self._client.sendall(data)
            except OSError:
                self.dropped += len(data)


class _ByteDevice(Protocol):
    def receive(self, data: bytes) -> bytes: ...

    def drain(self) -> bytes: ...


class _Link:
    """The I/O thread of one device: host bytes in, answers and queued frames out."""

    def __init__(
        self,
        device: _ByteDevice,
        transport: Transport,
        lock: threading.RLock,
        faults: Callable[[], FaultSet],
        poll: float,
    ) -> None:
        self.device = device
        self.transport = transport
        self.forced_unplug = False
        self._lock = lock
        self._faults = faults
        self._poll = poll
        self._stop = threading.Event()
        # Iterations of the I/O loop begun and ended, and whether one was asked to drain
        # at once: wait_idle() waits for an iteration that began after a kick().
        self._cv = threading.Condition()
        self._begun = 0
        self._ended = 0
        self._kicked = False
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._thread = threading.Thread(target=self._run, name="sim-serial-link", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.kick()
        self._thread.join(timeout=2.0)
        if not self._thread.is_alive():
            for fd in (self._wake_r, self._wake_w):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def wanted_unplugged(self) -> bool:
        return self.forced_unplug or self._faults().port_unplugged

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._cv:
                self._begun += 1
                n = self._begun
                kicked, self._kicked = self._kicked, False
            unplugged = self.wanted_unplugged()
            if unplugged and self.transport.plugged:
                self.transport.unplug()
            elif not unplugged and not self.transport.plugged:
                self.transport.plug()
            # A kicked iteration only looks: what the step queued goes out without a poll.
            data = self.transport.read(0.0 if kicked else self._poll, self._wake_r)
            with self._lock:
                out = self.device.receive(data) if data else self.device.drain()
                latency = self._faults().latency
            if out:
                if latency > 0.0:
                    time.sleep(latency)
                self.transport.write(out)
            with self._cv:
                self._ended = n
                self._cv.notify_all()

    def kick(self) -> int:
        """Make the I/O loop drain the device now (its wait for host bytes is cut short);
        the first iteration that will have done so (for :meth:`wait_idle`)."""
        with self._cv:
            self._kicked = True
            target = self._begun + 1
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self._wake_w, b"\0")
        return target

    def wait_idle(self, timeout: float, target: int) -> bool:
        """Wait (wall clock, at most ``timeout`` [s]) until the iteration ``target`` of the
        I/O loop (:meth:`kick`'s) has written what the device had queued; whether it did
        in time."""
        with self._cv:
            return self._cv.wait_for(lambda: self._ended >= target, timeout)


class SerialSimulation:
    """A :class:`SimRobot` with a simulated RoboClaw and sonar board on serial ports.

    Parameters
    ----------
    robot
        The robot both devices act on.
    transport
        ``"pty"`` (default) or ``"socket"`` for both devices.
    address
        The RoboClaw's packet-serial address.
    counts_per_metre
        Encoder counts per metre [1/m]; default one count per ``encoder_resolution``. Give
        the backend the same value.
    heartbeat_period
        Sonar board heartbeat period [s].
    step
        Largest physics step [s].
    seed
        Seed of the transport fault draws.
    """

    def __init__(
        self,
        robot: SimRobot,
        *,
        transport: Literal["pty", "socket"] = "pty",
        address: int = DEFAULT_ADDRESS,
        counts_per_metre: float | None = None,
        heartbeat_period: float = 0.1,
        step: float = 0.005,
        seed: int = 0,
    ) -> None:
        if not (math.isfinite(step) and step > 0.0):
            raise ValueError(f"SerialSimulation: step must be finite and > 0 [s], got {step!r}")
        self.robot = robot
        self.lock = threading.RLock()
        self.roboclaw = SimRoboClaw(
            robot, address=address, counts_per_metre=counts_per_metre, seed=seed
        )
        self.sonar_board = SimSonarBoard(robot, heartbeat_period=heartbeat_period, seed=seed + 1)
        self._step = step
        self._dir: str | None = None
        if transport == "pty":
            self._dir = tempfile.mkdtemp(prefix="yamabico-serial-")
            drive_t: Transport = PtyTransport(self._dir, "roboclaw")
            sonar_t: Transport = PtyTransport(self._dir, "sonar")
        elif transport == "socket":
            drive_t, sonar_t = SocketTransport(), SocketTransport()
        else:
            raise ValueError(
                f"SerialSimulation: transport must be 'pty' or 'socket', got {transport!r}"
            )
        self._links = {
            "drive": _Link(self.roboclaw, drive_t, self.lock, lambda: robot.faults, 0.002),
            "sonar": _Link(self.sonar_board, sonar_t, self.lock, lambda: robot.faults, 0.002),
        }
        self._started = False
        self._realtime: threading.Thread | None = None
        self._stop_realtime = threading.Event()
        self._clock = SerialStepClock(self)

    @property
    def drive_url(self) -> str:
        """pyserial URL of the RoboClaw's port."""
        return self._links["drive"].transport.url

    @property
    def sonar_url(self) -> str:
        """pyserial URL of the sonar board's port."""
        return self._links["sonar"].transport.url

    @property
    def counts_per_metre(self) -> float:
        """Encoder counts per metre the RoboClaw uses [1/m]."""
        return self.roboclaw.scale.counts_per_metre

    def now(self) -> float:
        """Simulated time [s]."""
        with self.lock:
            return self.robot.time

    @property
    def clock(self) -> SerialStepClock:
        """The simulation's time as a :class:`hal.clock.Clock` (pass it to the backends)."""
        return self._clock

    @property
    def realtime(self) -> bool:
        """Whether the physics follows the wall clock (``start(realtime=True)``)."""
        return self._realtime is not None

    def start(self, *, realtime: bool = False) -> None:
        """Create the ports and start the I/O threads (and the physics, with ``realtime``)."""
        if self._started:
            return
        self._started = True
        for link in self._links.values():
            if not link.wanted_unplugged():
                link.transport.plug()
            link.start()
        if realtime:
            self._realtime = threading.Thread(
                target=self._run_realtime, name="sim-physics", daemon=True
            )
            self._realtime.start()

    def close(self) -> None:
        """Stop the threads and remove the ports."""
        self._stop_realtime.set()
        if self._realtime is not None:
            self._realtime.join(timeout=2.0)
        for link in self._links.values():
            link.stop()
            link.transport.unplug()
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def advance(self, dt: float) -> None:
        """Step the devices and the physics by ``dt`` [s] of simulated time."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"advance needs a finite dt >= 0, got {dt!r}")
        if dt == 0.0:
            return
        n = max(1, math.ceil(dt / self._step - _EPS))
        h = dt / n
        with self.lock:
            for _ in range(n):
                self._tick(h)

    def _tick(self, h: float) -> None:
        self.roboclaw.update(h)
        self.robot.step(h)
        self.sonar_board.update()

    def _run_realtime(self) -> None:
        last = time.monotonic()
        while not self._stop_realtime.wait(self._step):
            now = time.monotonic()
            with self.lock:
                self._tick(now - last)
            last = now

    def settle(self, timeout: float = 1.0) -> bool:
        """Wait (wall clock) until both I/O threads have written what was queued."""
        # Both threads drain at once; each wait is bounded by ``timeout`` alone.
        targets = [(link, link.kick()) for link in self._links.values()]
        return all([link.wait_idle(timeout, target) for link, target in targets])

    def unplug(self, device: Literal["drive", "sonar", "both"] = "both") -> None:
        """Pull the port(s) now; the host's next I/O on them fails."""
        for name, link in self._links.items():
            if device in (name, "both"):
                link.forced_unplug = True
                link.transport.unplug()

    def replug(self, device: Literal["drive", "sonar", "both"] = "both") -> None:
        """Plug the port(s) back (same URL); unless ``FaultSet.port_unplugged`` holds them."""
        for name, link in self._links.items():
            if device in (name, "both"):
                link.forced_unplug = False
                if not link.wanted_unplugged():
                    link.transport.plug()


class SerialStepClock:
    """The time of a :class:`SerialSimulation`, moved by its sleeps in virtual time.

    ``now()`` is the simulation's time. In virtual time ``sleep(dt)`` steps the devices and
    the physics by ``dt`` and then lets the device threads write what the step queued (sonar
    frames, heartbeats), waiting at most ``settle`` seconds of wall time, so that the host's
    reader sees a frame in the cycle it was sent in; the bytes cross the ports in wall time,
    but no simulated time passes while they do. While a :meth:`hold` is held, such a sleep
    waits (wall time) for its release first. When the simulation runs in real time its
    physics thread moves time: ``sleep`` waits wall time and holds do nothing.

    Parameters
    ----------
    simulation
        The serial simulation.
    settle
        Longest wait for the device threads after a step [s, wall].
    """

    def __init__(self, simulation: SerialSimulation, settle: float = 0.05) -> None:
        if not (math.isfinite(settle) and settle > 0.0):
            raise ValueError(f"SerialStepClock: settle must be finite and > 0 [s], got {settle!r}")
        self.simulation = simulation
        self.settle = settle
        self._holds = Holds()

    def now(self) -> float:
        """Simulated time [s]."""
        return self.simulation.now()

    def hold(self) -> Hold:
        """Keep simulated time still until the hold is released (class docstring)."""
        if self.simulation.realtime:
            return Hold()
        return self._holds.hold()

    async def sleep(self, dt: float) -> None:
        """Let ``dt`` [s] of simulated time pass (yields once when ``dt <= 0``)."""
        if self.simulation.realtime:
            await asyncio.sleep(max(0.0, dt))
            return
        await self._holds.wait()
        if dt > 0.0:
            self.simulation.advance(dt)
            await asyncio.to_thread(self.simulation.settle, self.settle)
            # The host's sonar reader polls the pty; give it the bytes just written.
            await asyncio.sleep(0.001)
        else:
            await asyncio.sleep(0)


class SimSerialDrive(SerialDrive):
    """:class:`~hal.serial_backend.SerialDrive` on a simulation's RoboClaw ("sim-serial").

    The URL, the counts per metre and the clock (:attr:`SerialSimulation.clock`) come from
    ``simulation``; every other
    option is :class:`~hal.serial_backend.SerialDrive`'s.
    """

    def __init__(self, simulation: SerialSimulation, **options: Any) -> None:
        options.setdefault("counts_per_metre", simulation.counts_per_metre)
        options.setdefault("clock", simulation.clock)
        super().__init__(simulation.drive_url, **options)


class SimSerialSonars(SerialSonars):
    """:class:`~hal.serial_backend.SerialSonars` on a simulation's sonar board ("sim-serial")."""

    def __init__(self, simulation: SerialSimulation, **options: Any) -> None:
        options.setdefault("mounts", simulation.robot.mounts)
        options.setdefault("clock", simulation.clock)
        super().__init__(simulation.sonar_url, **options)
