"""``yamabico build-net`` and ``yamabico net why``; the progress bar."""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

import pytest

from planner.config import RobotConfig
from planner.roadmaps import load_net
from planner.world import load_map, save_map, synthetic_office
from tools.cli.cmd_net import register
from tools.cli.progress import ProgressBar
from yamabico.config import load_daemon_config


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="yamabico")
    sub = parser.add_subparsers()
    register(sub)
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


@pytest.fixture
def office_file(tmp_path: Path) -> Path:
    path = tmp_path / "office3.json"
    save_map(synthetic_office(3, seed=1), path)
    return path


def test_build_net_json_line(
    office_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "office3.net"
    assert run(["build-net", "--map", str(office_file), "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 1
    doc = json.loads(lines[0])
    assert list(doc) == [
        "spines", "junctions", "turns", "turns_smoothed", "turns_removed", "seconds"
    ]
    assert doc["turns"] == doc["turns_smoothed"] + sum(doc["turns_removed"].values())
    assert doc["spines"] > 0 and doc["turns_smoothed"] > 0
    assert all(isinstance(k, str) and k == k.lower() for k in doc["turns_removed"])
    assert doc["seconds"] >= 0
    assert captured.err == ""  # no bar: stderr is not a terminal
    net = load_net(out, load_map(office_file), RobotConfig())
    st = net.stats()
    assert (st.spines, st.junctions, st.turns, st.turns_smoothed) == (
        doc["spines"], doc["junctions"], doc["turns"], doc["turns_smoothed"]
    )
    assert st.turns_removed == doc["turns_removed"]
    assert net.method == "sensor"


def test_build_net_summary_plot_config_and_method(
    office_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "robot.toml"
    # The daemon's [control] is part of the one robot.toml: accepted, and no net parameter.
    cfg.write_text("[limits]\nkappa_max = 1.5\n[planner]\nmethod = \"freeway\"\n"
                   "[control]\nrate_hz = 50.0\n")
    out = tmp_path / "net.json"
    png = tmp_path / "pics" / "net.png"
    code = run(["build-net", "--map", str(office_file), "--config", str(cfg), "--out", str(out),
                "--plot", str(png)])
    assert code == 0
    text = capsys.readouterr().out
    assert f"wrote {out}: freeway net" in text
    assert "kappa_max 1.5 1/m (config)" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    net = load_net(out, load_map(office_file), load_daemon_config(cfg).robot_config)
    assert net.method == "freeway"
    assert net.params["kappa_max"] == 1.5
    # --method overrides the config
    assert run(["build-net", "--map", str(office_file), "--config", str(cfg), "--method",
                "sensor", "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    assert load_net(out, load_map(office_file),
                    load_daemon_config(cfg).robot_config).method == "sensor"
    # A bad key of [control] is refused like any other, with the key named.
    cfg.write_text("[control]\nk_z = 1.0\n")
    assert run(["build-net", "--map", str(office_file), "--config", str(cfg), "--out",
                str(out)]) == 2
    assert "unknown key [control] k_z" in capsys.readouterr().err


def test_build_net_takes_a_bundled_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    assert run(["build-net", "--map", "office", "--out", str(tmp_path / "o.net"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["spines"] > 10


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--map", "no-such-map.json"], "no such file"),
        (["--config", "robot.toml"], "robot.toml: [sonar] w_min = 0.1 must be greater than"),
        (["--out", "missing-dir/x.net"], "cannot write the net"),
    ],
)
def test_build_net_bad_input_is_one_line_and_exit_2(
    office_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch, extra: list[str], words: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "robot.toml").write_text("[sonar]\nw_min = 0.1\n")
    argv = {"--map": str(office_file), "--out": str(tmp_path / "n.net")}
    argv.update(dict(zip(extra[::2], extra[1::2], strict=True)))
    flat = ["build-net"] + [x for kv in argv.items() for x in kv]
    assert run(flat) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ")
    assert words in err


def test_net_why_lists_the_turns_near_a_point(
    office_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "n.net"
    assert run(["build-net", "--map", str(office_file), "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    net = load_net(out, load_map(office_file))
    removal = net.removals()[0]
    j = net.spine_net.junctions[net.spine_net.turns[removal.turn].junction]
    point = f"{j.point.x},{j.point.y}"
    assert run(["net", "why", "--net", str(out), "--map", str(office_file), "--junction", point,
                "--radius", "0.01"]) == 0
    text = capsys.readouterr().out
    assert f"junction {j.index} at" in text
    assert f"turn {removal.turn}: " in text
    assert f"removed, {removal.reason}: {removal.detail}" in text
    assert text.count("\n  turn ") + text.startswith("  turn ") >= 2


def test_net_why_errors(office_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
                        ) -> None:
    out = tmp_path / "n.net"
    assert run(["build-net", "--map", str(office_file), "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    base = ["net", "why", "--net", str(out), "--map", str(office_file)]
    assert run([*base, "--junction", "1;2"]) == 2
    assert "X,Y" in capsys.readouterr().err
    assert run([*base, "--junction=-100,-100"]) == 2
    assert "no junction within 0.5 m of -100,-100; the nearest is at" in capsys.readouterr().err
    other = tmp_path / "other.json"
    save_map(synthetic_office(2, seed=4), other)
    assert run(["net", "why", "--net", str(out), "--map", str(other), "--junction", "1,1"]) == 2
    err = capsys.readouterr().err
    assert "another map" in err and "yamabico build-net --map" in err
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[robot]\nr0 = 0.3\n")
    assert run([*base, "--config", str(cfg), "--junction", "1,1"]) == 2
    err = capsys.readouterr().err
    assert "other parameters (r0 0.25 -> 0.3)" in err and f"--config {cfg}" in err


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_progress_bar_waits_then_draws_and_clears() -> None:
    clock = FakeClock()
    stream = io.StringIO()
    bar = ProgressBar("smoothing", stream=stream, enabled=True, delay=1.0, interval=0.1,
                      width=10, clock=clock)
    bar(1, 10)
    assert stream.getvalue() == ""  # quick builds print nothing
    clock.now = 1.5
    bar(5, 10)
    assert stream.getvalue() == "\rsmoothing [#####.....]  50%  5/10  1.5 s"
    clock.now = 1.55
    bar(6, 10)  # within the redraw interval: nothing new
    assert stream.getvalue().count("\r") == 1
    clock.now = 2.0
    bar(10, 10)
    assert stream.getvalue().endswith("[##########] 100%  10/10  2.0 s")
    bar.close()
    assert stream.getvalue().endswith("\r" + " " * len("smoothing [##########] 100%  10/10  2.0 s")
                                      + "\r")


def test_progress_bar_is_off_when_not_a_terminal() -> None:
    clock = FakeClock()
    stream = io.StringIO()  # isatty() is False
    with ProgressBar("x", stream=stream, clock=clock) as bar:
        clock.now = 10.0
        bar(1, 2)
    assert not bar.enabled and stream.getvalue() == ""

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    with ProgressBar("x", stream=tty, clock=clock, delay=0.0) as bar2:
        bar2(1, 2)
    assert bar2.enabled and "x [" in tty.getvalue()


def test_bench_net_reports_every_case_and_the_slopes() -> None:
    from tools.bench.net import bench_net, loglog_slope

    res = bench_net(rooms=(1, 3), repeat=1)
    assert [row[:2] for row in res.rows] == [
        ["sensor", "1"], ["freeway", "1"], ["sensor", "3"], ["freeway", "3"]
    ]
    assert sum("log-log slope" in n for n in res.notes) == 2
    assert loglog_slope([10.0, 100.0, 1000.0], [1.0, 100.0, 10000.0]) == pytest.approx(2.0)


def test_build_net_visibility_method(
    office_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "office3-vis.net"
    assert run(["build-net", "--map", str(office_file), "--method", "visibility", "--out",
                str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["turns"] == doc["turns_smoothed"] + sum(doc["turns_removed"].values())
    assert doc["spines"] > 0 and doc["turns_smoothed"] > 0
    net = load_net(out, load_map(office_file), RobotConfig())
    assert net.method == "visibility"
    assert net.stats().turns == doc["turns"]
    # the plain summary names the method
    assert run(["build-net", "--map", str(office_file), "--method", "visibility", "--out",
                str(out)]) == 0
    assert "visibility net of map" in capsys.readouterr().out


def test_build_net_method_choices(
    office_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        run(["build-net", "--map", str(office_file), "--method", "voronoi", "--out",
             str(tmp_path / "x.net")])
    assert "'sensor', 'freeway', 'visibility', 'nominal'" in capsys.readouterr().err
