"""What the operator link's tests share: the key, strategies, frames, a handshake, a daemon.

Imported by the tests of :mod:`yamabico.operator` (``tests.yamabico.operator.support``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from hypothesis import strategies as st

from hal.framing import FrameDecoder
from hal.types import ControllerStatus, DriveHealth, WheelSetpoint
from planner.geometry import Pose
from yamabico.operator import (
    MAX_PAYLOAD,
    MODES,
    Ack,
    Drive,
    Estop,
    FaultNote,
    GoalOutcome,
    GoalResult,
    Goto,
    Hello,
    HelloReply,
    HelloResult,
    LinkCodec,
    MsgType,
    Nack,
    PlanSummary,
    Reset,
    RobotStatus,
    Role,
    StatusReply,
    StatusRequest,
    Stop,
    Subscribe,
    TelemetrySample,
    Unsubscribe,
    WirePose,
)
from yamabico.states import Mode, Transition, TransitionError
from yamabico.tracking import Twist

WAIT = 10.0  # longest any wait may take before the test fails as hung [s]
KEY = b"correct horse battery staple"


# ------------------------------------------------------------------------ strategies

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
u64 = st.integers(0, 2**64 - 1)
text = st.text(max_size=40)
wposes = st.builds(WirePose, finite, finite, st.floats(-720, 720))
statuses = st.builds(
    RobotStatus,
    t=finite, mode=st.sampled_from(MODES), since=finite, reason=text, pose=wposes,
    goal=st.none() | wposes, v=finite, omega=finite, wheels=st.tuples(finite, finite),
    wheels_measured=st.none() | st.tuples(finite, finite), fault=st.none() | text,
    last_fault=st.none() | st.builds(FaultNote, finite, st.sampled_from(["fault", "estop"]),
                                     text),
    health=st.lists(text, max_size=3).map(tuple),
    plan=st.none() | st.builds(PlanSummary, st.none() | wposes,
                               st.none() | st.sampled_from([o.value for o in GoalOutcome]),
                               text, st.none() | finite, st.none() | st.integers(0, 9)),
    manual_timeout=st.floats(0.01, 10.0),
    link=st.dictionaries(st.sampled_from(["bad_mac", "replayed", "acks"]),
                         st.integers(0, 10**9)),
)
requests = st.one_of(
    st.builds(Hello, st.binary(min_size=8, max_size=8)),
    st.builds(Drive, finite, finite),
    st.builds(Goto, wposes),
    st.just(Stop()), st.just(Estop()), st.just(Reset()), st.just(StatusRequest()),
    st.builds(Subscribe, st.floats(0.01, 50.0)), st.just(Unsubscribe()),
)
request_types = st.sampled_from([t for t in MsgType if t.from_operator])
replies = st.one_of(
    st.builds(Ack, u64, request_types),
    st.builds(Nack, u64, request_types, st.text(min_size=1, max_size=60)),
    st.builds(StatusReply, u64, statuses),
    st.builds(TelemetrySample, finite, st.sampled_from(MODES), wposes, finite, finite,
              finite, finite),
    st.builds(GoalResult, u64, st.sampled_from(list(GoalOutcome)), text),
)


# ------------------------------------------------------------------------ helpers


def frames_of(data: bytes) -> list[bytes]:
    return FrameDecoder(MAX_PAYLOAD).feed(data)


def payload_of(data: bytes) -> bytes:
    (payload,) = frames_of(data)
    return payload


@dataclass
class Pair:
    robot: LinkCodec
    op: LinkCodec


def paired(key_robot: bytes = KEY, key_op: bytes = KEY) -> Pair:
    """A robot and an operator codec after a successful handshake."""
    robot, op = LinkCodec(key_robot, Role.ROBOT), LinkCodec(key_op, Role.OPERATOR)
    hello = op.hello()
    inb = robot.open(payload_of(op.seal(hello).data))
    assert inb.message == hello
    session = robot.session
    assert session is not None
    reply = robot.seal(HelloReply(hello.nonce, HelloResult.OK, 2, session, robot.floor))
    got = op.open(payload_of(reply.data))
    assert isinstance(got.message, HelloReply) and op.session == session
    return Pair(robot, op)



# --------------------------------------------------------------- the fake daemon


class FakeClock:
    def now(self) -> float:
        return time.monotonic()


class FakeDrive:
    def health(self) -> DriveHealth:
        return DriveHealth((ControllerStatus("left", True, None, 0.0),), None, False)


class FakeDaemon:
    """Records calls; refuses what the real daemon refuses in FAULT and ESTOP."""

    def __init__(self) -> None:
        self._state = Mode.IDLE
        self._history: list[Transition] = []
        self.estimate = Pose(1.0, 2.0, math.pi / 2)
        self.goal: Pose | None = None
        self.plan: Any = None
        self.fault_reason: str | None = None
        self.reset_refusal: str | None = None
        self.manual_timeout = 0.3
        self.speed = Twist(0.0, 0.0)
        self.last_setpoint: WheelSetpoint | None = None
        self.last_feedback = None
        self.drive = FakeDrive()
        self.clock = FakeClock()
        self.calls: list[tuple[str, Any]] = []
        self.reset_ok = True

    @property
    def state(self) -> Mode:
        return self._state

    @property
    def state_reason(self) -> str:
        return self._history[-1].reason if self._history else "start"

    @property
    def transitions(self) -> tuple[Transition, ...]:
        return tuple(self._history)

    def to(self, mode: Mode, reason: str) -> None:
        self._history.append(Transition(self.clock.now(), self._state, mode, reason))
        self._state = mode

    def _refuse_if_stopped(self, target: Mode) -> None:
        if self._state in (Mode.FAULT, Mode.ESTOP):
            raise TransitionError(self._state, target, "refused by the fake")

    def request_goal(self, goal: Pose) -> None:
        self._refuse_if_stopped(Mode.PLANNING)
        self.calls.append(("goal", goal))
        self.goal = goal

    def manual(self, twist: Twist) -> None:
        self._refuse_if_stopped(Mode.MANUAL)
        self.calls.append(("manual", twist))
        if self._state is not Mode.MANUAL:
            self.to(Mode.MANUAL, "teleoperation command")

    def estop(self, reason: str = "emergency stop requested") -> None:
        self.calls.append(("estop", reason))
        self.fault_reason = reason
        if self._state is not Mode.ESTOP:
            self.to(Mode.ESTOP, reason)

    async def reset(self) -> bool:
        self.calls.append(("reset", None))
        if self._state not in (Mode.FAULT, Mode.ESTOP):
            return True
        if not self.reset_ok:
            self.reset_refusal = "left: motor stalled"
            return False
        self.fault_reason = None
        self.to(Mode.IDLE, "reset")
        return True

