"""The daemon against drives that lie, sonar rings that fail, and loops that cannot keep up.

The fakes of ``test_daemon`` (ideal wheels on a clock that jumps to each deadline).
"""

from __future__ import annotations

import asyncio
import logging
import math

import pytest

from hal.errors import HalOperationError
from hal.types import DriveFeedback, SonarScan, WheelState
from planner.geometry import Pose
from tests.yamabico.test_daemon import (
    ORIGIN,
    PERIOD,
    ZERO,
    FakeDrive,
    FakeSonars,
    line_planner,
    make,
    moving,
)
from yamabico.daemon import Daemon
from yamabico.ratelog import RateLimitedLog
from yamabico.states import Mode

pytestmark = pytest.mark.asyncio


class StuckDrive(FakeDrive):
    """Ideal wheels whose left encoder can get stuck: stamps advance, the count does not."""

    stuck_at: float | None = None

    async def _read(self) -> DriveFeedback:
        fb = await super()._read()
        if self.stuck_at is None:
            return fb
        return DriveFeedback(WheelState(self.stuck_at, 0.0, fb.left.stamp), fb.right)


async def test_a_stuck_encoder_zeroes_disarms_and_faults_within_the_fault_time() -> None:
    d, _drive, clock, _ = await make()
    stuck = StuckDrive(clock)
    await stuck.configure()
    await stuck.activate()
    d.drive = stuck
    stuck.mode_of = lambda: d.state
    d.request_goal(Pose(5.0, 0.0, 0.0))
    t_inj: list[float] = []

    def inject() -> None:
        stuck.stuck_at = stuck.pos[0]
        t_inj.append(clock.now())

    await d.run(moving(d, clock, 1.5, inject, lambda: d.state is Mode.FAULT))
    assert d.state is Mode.FAULT
    reason = d.fault_reason or ""
    assert reason.startswith("left wheel does not follow its setpoint"), reason
    t_fault = d.transitions[-1].t
    fault_time = d.config.control.wheel_fault_time
    assert 0.0 < t_fault - t_inj[0] <= fault_time + d.config.control.wheel_speed_window + PERIOD
    # Zero first (still FOLLOWING), then the drive's e-stop, then FAULT.
    first = next((t, sp, m) for t, sp, m in stuck.sends if t >= t_fault - 1e-12)
    assert first == (pytest.approx(t_fault), ZERO, Mode.FOLLOWING)
    assert stuck.estop_calls == 1 and stuck.v == (0.0, 0.0)
    assert d.summary()["wheel_off_peak"] >= 1.0
    # A reset is allowed (the drive is healthy by its own account); the check starts over.
    stuck.stuck_at = None
    clock.t += 1.0
    assert await d.reset() is True and d.state is Mode.IDLE and not stuck.estopped
    est = d.estimate  # dead reckoning ran on the stuck count: plan from what it believes
    d.request_goal(Pose(est.x + 0.5 * math.cos(est.theta), est.y + 0.5 * math.sin(est.theta),
                        est.theta))
    await d.run(lambda: d.arrived.is_set() or d.cycles > 20_000)
    assert d.state is Mode.ARRIVED, d.transitions[-3:]


class SilentSonars(FakeSonars):
    """A ring whose board stopped answering: every read fails, until it answers again."""

    silent = True
    reads = 0

    async def _read(self) -> SonarScan:
        self.reads += 1
        if self.silent:
            raise HalOperationError("sonar board: no answer")
        return await super()._read()


async def test_a_silent_sonar_board_is_logged_first_then_counted(
    caplog: pytest.LogCaptureFixture,
) -> None:
    d, _drive, clock, _ = await make()
    ring = SilentSonars(clock)
    await ring.configure()
    await ring.activate()
    d.sonars = ring
    t0 = clock.now()
    with caplog.at_level(logging.WARNING, logger="yamabico.daemon"):
        await d.run(lambda: clock.now() - t0 >= 10.5)
        await d.run(lambda: clock.now() - t0 >= 11.0)
        ring.silent = False
        await d.run(lambda: clock.now() - t0 >= 12.0)
    lines = [r.getMessage() for r in caplog.records if "sonar read failed" in r.getMessage()]
    assert ring.reads > 1000
    # The first failure, one count every 5 s, what was left when the loop stopped, and the
    # end of it: not a line per cycle.
    assert len(lines) == 6, lines
    assert lines[0] == "t=10.000 s: sonar read failed: sonar board: no answer"
    assert lines[1].startswith("sonar read failed: 500 more time(s) in the last 5.0 s")
    assert lines[2].startswith("sonar read failed: 500 more time(s) in the last 5.0 s")
    assert lines[3].startswith("sonar read failed: 50 more time(s) until t=20.500 s, when "
                               "the loop stopped")
    assert lines[4].startswith("t=20.500 s: sonar read failed")  # the next run: at once
    assert "when the loop stopped" in lines[5]  # and the board answering again is quiet
    assert d.state is Mode.IDLE  # a silent ring only loses corrections


@pytest.mark.filterwarnings("ignore::pytest.PytestWarning")
def test_rate_limited_log_counts_between_lines(caplog: pytest.LogCaptureFixture) -> None:
    log = RateLimitedLog(logging.getLogger("test.ratelog"), "it failed", interval=5.0)
    with caplog.at_level(logging.WARNING, logger="test.ratelog"):
        assert log.warn(0.0, "first")
        assert not any(log.warn(0.01 * k, f"again {k}") for k in range(1, 500))
        assert log.warn(5.0, "at five")  # 500 occurrences since the first line
        assert not log.warn(5.5, "after")
        assert log.clear(6.0)
        assert not log.clear(7.0)  # nothing pending, not active
        assert log.warn(8.0, "new episode")
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs[0] == "first"
    assert msgs[1].startswith("it failed: 500 more time(s) in the last 5.0 s; the latest: "
                              "at five")
    assert msgs[2].startswith("it failed: 1 more time(s) until t=6.000 s")
    assert msgs[3] == "new episode"
    assert log.total == 503 and log.lines == 4
    with pytest.raises(ValueError, match="interval"):
        RateLimitedLog(logging.getLogger("x"), "x", interval=0.0)


async def test_a_loop_that_cannot_keep_up_still_lets_other_tasks_run() -> None:
    # Every cycle takes three periods: the loop never sleeps a positive time, yet a task
    # waiting on the event loop (a signal handler, a --duration timer) gets its turn.
    d, _drive, _clock, lim = await make()
    lim.slow = {i: 3 * PERIOD for i in range(10_000)}
    ticks = 0
    stop = asyncio.Event()

    async def other() -> None:
        nonlocal ticks
        while not stop.is_set():
            ticks += 1
            await asyncio.sleep(0)

    task = asyncio.create_task(other())
    await d.run(lambda: d.cycles >= 200)
    stop.set()
    await task
    st = d.stats()
    assert st.overruns >= 190
    assert ticks >= 190  # at least once per cycle


async def test_stop_from_another_task_ends_a_loop_that_overruns() -> None:
    d, _drive, _clock, lim = await make()
    lim.slow = {i: 2 * PERIOD for i in range(100_000)}

    async def stopper() -> None:
        for _ in range(50):
            await asyncio.sleep(0)
        d.stop()

    task = asyncio.create_task(stopper())
    await asyncio.wait_for(d.run(), timeout=30.0)
    await task
    assert 0 < d.cycles < 100_000


async def test_the_daemon_refuses_a_rate_it_cannot_serve() -> None:
    d, drive, clock, _ = await make()
    for rate in (1e9, 1e-9, 5.0):
        with pytest.raises(ValueError, match=r"rate_hz must be within \[20, 1000\]"):
            Daemon(d.config, None, line_planner(), drive, None, clock, start=ORIGIN,
                   rate_hz=rate)
