"""``yamabico teleop``: the key logic, the screen layout, --cmd parsing, the key checks.

Everything here runs without a robot; the tool against ``yamabico daemon --hal sim`` over
pseudo-terminals, and the curses UI on a pseudo-terminal, are in ``test_teleop_e2e.py``.
"""

from __future__ import annotations

import argparse
import io
import math
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.budget import examples
from tools.cli import cmd_daemon, cmd_teleop
from tools.cli.cmd_teleop import (
    LinkQuality,
    TeleopPad,
    TeleopView,
    parse_command,
    parse_goal_text,
    render,
)
from yamabico.operator import (
    KEY_ENV,
    Drive,
    Estop,
    FaultNote,
    GoalOutcome,
    GoalResult,
    Goto,
    MsgType,
    Nack,
    Reset,
    RobotStatus,
    StatusReply,
    StatusRequest,
    Stop,
    TelemetrySample,
    WirePose,
)


def run(argv: list[str]) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser(prog="yamabico")
    sub = parser.add_subparsers()
    cmd_teleop.register(sub)
    cmd_daemon.register(sub)
    args = parser.parse_args(argv)
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code: int = args.func(args)
    return code, out.getvalue(), err.getvalue()


# ------------------------------------------------------------------------ the pad


def test_arrows_step_speed_and_curvature_and_drive_repeats_at_10_hz() -> None:
    pad = TeleopPad(0.05, 0.25, v_max=0.2, kappa_max=0.5)
    step = pad.key("up", 0.0)
    assert step.requests == (Drive(0.05, 0.0),) and pad.active
    pad.key("up", 0.01)
    pad.key("left", 0.02)
    assert (pad.v, pad.kappa) == (pytest.approx(0.1), 0.25)
    for _ in range(9):
        pad.key("up", 0.03)
        pad.key("left", 0.03)
    assert (pad.v, pad.kappa) == (pytest.approx(0.2), 0.5)  # clamped
    sent = [(t, r) for t in (0.03 + k * 0.01 for k in range(1, 101)) for r in pad.tick(t)]
    # The last key at 0.03: repeated every 0.1 s after it, ten times in a second.
    assert [r for _, r in sent] == [Drive(0.2, 0.5)] * 10
    assert all(math.isclose(t, 0.13 + 0.1 * k, abs_tol=0.011) for k, (t, _) in enumerate(sent))
    for _ in range(4):
        pad.key("down", 1.2)
    pad.key("right", 1.2)
    pad.key("right", 1.2)
    assert (pad.v, pad.kappa) == (0.0, 0.0)  # back on zero exactly (the step grid)
    for _ in range(20):
        pad.key("down", 1.3)
    assert pad.v == pytest.approx(-0.2)  # backwards, clamped
    step = pad.key("space", 1.4)
    assert step.requests == (Stop(),) and not pad.active and (pad.v, pad.kappa) == (0, 0)
    assert pad.tick(2.0) == () and pad.tick(5.0) == ()


def test_e_stops_r_resets_q_stops_and_quits() -> None:
    pad = TeleopPad()
    pad.key("up", 0.0)
    step = pad.key("e", 0.05)
    assert step.requests == (Estop(),) and not pad.active and "EMERGENCY" in (step.message or "")
    assert pad.tick(0.5) == ()
    assert pad.key("r", 0.6).requests == (Reset(),)
    pad.key("left", 0.7)
    step = pad.key("q", 0.8)
    assert step.quit and step.requests == (Stop(),)
    step = TeleopPad().key("q", 0.0)
    assert step.quit and step.requests == ()  # nothing to stop
    assert TeleopPad().key("x", 0.0).requests == ()


def test_g_stops_and_takes_a_typed_goal() -> None:
    pad = TeleopPad()
    pad.key("up", 0.0)
    step = pad.key("g", 0.2)
    assert step.requests == (Stop(),) and pad.goal_prompt == "" and not pad.active
    for ch in "1.5 -2 9x":
        key = "space" if ch == " " else ch
        assert pad.key(key, 0.3).requests == ()  # typing does not drive, even e/q/r
    pad.key("backspace", 0.4)
    assert pad.goal_prompt == "1.5 -2 9"
    pad.key("0", 0.4)
    step = pad.key("enter", 0.5)
    assert step.requests == (Goto(WirePose(1.5, -2.0, 90.0)),) and pad.goal_prompt is None
    pad.key("g", 1.0)
    for ch in "eq":
        pad.key(ch, 1.0)
    step = pad.key("enter", 1.1)
    assert step.requests == () and "X Y THETA_DEG" in (step.message or "")
    pad.key("g", 2.0)
    step = pad.key("esc", 2.1)
    assert step.requests == () and pad.goal_prompt is None and "cancelled" in (step.message or "")


@settings(max_examples=examples(100))
@given(st.lists(st.sampled_from(["up", "down", "left", "right", "space", "e", "r", "g",
                                 "enter", "esc", "1", "q"]), max_size=40))
def test_the_command_stays_within_its_limits(keys: list[str]) -> None:
    pad = TeleopPad(0.05, 0.25, v_max=0.3, kappa_max=1.0)
    for k, key in enumerate(keys):
        step = pad.key(key, 0.01 * k)
        for req in step.requests + pad.tick(0.01 * k + 0.005):
            if isinstance(req, Drive):
                assert abs(req.v) <= 0.3 + 1e-12 and abs(req.kappa) <= 1.0 + 1e-12
        if not pad.active:
            assert pad.tick(0.01 * k + 1.0) == ()


def test_parse_goal_text_and_commands() -> None:
    assert parse_goal_text(" 1, 2 ,-45") == WirePose(1.0, 2.0, -45.0)
    for bad in ("1,2", "1 2 3 4", "a b c", "1 2 nan", ""):
        with pytest.raises(ValueError):
            parse_goal_text(bad)
    assert parse_command("status").request == StatusRequest()
    assert parse_command("ESTOP").request == Estop()
    assert parse_command("reset").request == Reset()
    assert parse_command("stop").request == Stop()
    assert parse_command("drive 0.2 -0.5").request == Drive(0.2, -0.5)
    assert parse_command("goto 12 4 90").request == Goto(WirePose(12.0, 4.0, 90.0))
    for bad, needle in (("", "empty"), ("fly", "unknown"), ("status now", "no arguments"),
                        ("drive 1", "two numbers"), ("drive a b", "drive"),
                        ("drive inf 0", "finite"), ("goto 1 2", "X Y THETA_DEG")):
        with pytest.raises(ValueError, match=needle):
            parse_command(bad)


# ------------------------------------------------------------------------ the screen


def test_the_screen_shows_command_robot_link_goal_fault_and_nack() -> None:
    pad = TeleopPad()
    view = TeleopView("socket://robot:7000")
    q0 = LinkQuality(0, 0, 0, None, None, 0, 0)
    lines = render(pad, view, q0)
    assert any(line.startswith("command   v +0.00 m/s   kappa +0.00 1/m   stopped")
               for line in lines)
    assert "(waiting for the robot)" in "\n".join(lines)
    pad.key("up", 0.0)
    pad.key("left", 0.0)
    status = RobotStatus(10.0, "estop", 9.0, "emergency stop from the operator link",
                         WirePose(1.0, 2.0, 90.0), fault="emergency stop from the operator link",
                         last_fault=FaultNote(9.0, "estop", "emergency stop"))
    view.take(StatusReply(1, status), 0.0)
    view.take(TelemetrySample(10.0, "manual", WirePose(1.5, 2.5, 45.0), 0.05, 0.0125, 0.048,
                              0.052), 0.0)
    view.take(Nack(3, MsgType.DRIVE, "ESTOP -> MANUAL refused"), 0.0)
    view.take(GoalResult(4, GoalOutcome.FAILED, "no path: goal in an obstacle"), 0.0)
    text = "\n".join(render(pad, view, LinkQuality(20, 19, 1, 0.004, 0.1, 2, 1)))
    assert "command   v +0.05 m/s   kappa +0.25 1/m   DRIVING" in text
    assert "robot     MANUAL" in text  # the telemetry is newer than the status
    assert "x    1.500 m" in text and "theta    45.0 deg" in text
    assert "wheels +0.05 +0.05 m/s" in text
    assert "answered 19/20 (95%)   rtt 4 ms" in text and "rejected 3" in text
    assert "goal      failed: no path: goal in an obstacle" in text
    assert "fault     NOW emergency stop from the operator link" in text
    assert "last NACK DRIVE: ESTOP -> MANUAL refused" in text


# ------------------------------------------------------------------------ the key


def test_teleop_needs_a_good_key_except_for_estop(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    code, out, err = run(["teleop", "--port", "loop://", "--cmd", "status"])
    assert code == 2 and out == "" and KEY_ENV in err and len(err.splitlines()) == 1
    key = tmp_path / "op.key"
    key.write_text("k\n")
    key.chmod(0o644)
    code, _, err = run(["teleop", "--port", "loop://", "--key-file", str(key), "--cmd",
                        "estop"])
    assert code == 2 and str(key) in err and "chmod 600" in err
    code, _, err = run(["teleop", "--port", "loop://", "--cmd", "fly"])
    assert code == 2 and "unknown" in err
    # Without a key, an ESTOP goes out unauthenticated; loop:// echoes it, no ACK comes.
    code, _, err = run(["teleop", "--port", "loop://", "--cmd", "estop", "--timeout", "0.2"])
    assert code == 2 and "no answer to the unauthenticated ESTOP" in err


def test_interactive_teleop_needs_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(KEY_ENV, "k")
    code, _, err = run(["teleop", "--port", "loop://"])
    assert code == 2 and "needs a terminal" in err and "--cmd" in err


def test_status_with_a_key_but_no_robot_times_out(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(KEY_ENV, "k")
    code, out, err = run(["teleop", "--port", "loop://", "--cmd", "status", "--timeout",
                          "0.3"])
    assert code == 2 and out == "" and "no answer to HELLO within 0.3 s" in err


def test_the_daemon_refuses_an_operator_port_without_a_key(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    argv = ["daemon", "--map", "nowhere.json", "--hal", "sim", "--operator-port", "loop://"]
    code, out, err = run(argv)
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert "--operator-port needs the operator key" in err and KEY_ENV in err
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    empty.chmod(0o600)
    code, _, err = run([*argv, "--key-file", str(empty)])
    assert code == 2 and f"{empty}: the operator key file is empty" in err
    code, _, err = run(["daemon", "--map", "x", "--hal", "sim", "--key-file", str(empty)])
    assert code == 2 and "needs --operator-port" in err
