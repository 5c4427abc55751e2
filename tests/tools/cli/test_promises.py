"""What the ``yamabico`` command promises: poses, ``-v``, one-line errors, units, maps in,
paths out, many queries, extras, the daemon's start, the simulated robot's options."""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import re
import subprocess
import sys
import tomllib
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from planner.config import LimitsSection, RobotConfig
from planner.roadmaps import build_smooth_net, save_net
from planner.world import World, load_map
from sim_hal.config import SimSection
from tools.cli import cmd_warmup
from tools.cli.cmd_plan import user_units
from tools.cli.common import join_pose_words, load_config
from tools.cli.main import main
from yamabico.config import ControlSection

ROOT = Path(__file__).resolve().parents[3]
ROS_MAPS = ROOT / ".." / "shared" / "data" / "ros-maps"
WILLOW = ROS_MAPS / "willow" / "willow-full-0.05.yaml"
TURTLEBOT = ROS_MAPS / "turtlebot3_office" / "map_office_raw.yaml"
START, GOAL = "17.6,6.3,0", "24.5,14.5,-90"
IN_WALL = "21.18,4.0,0"


def yamabico(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:  # the parser's refusals
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def office_net(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("net") / "office.net"
    save_net(build_smooth_net(World(load_map("office")), RobotConfig()), path)
    return path


# ------------------------------------------------------------------ the command line


@pytest.mark.parametrize("words", [
    ["--start", "-1,2,-90"], ["--start=-1,2,-90"], ["--start", "-1", "2", "-90"],
])
def test_every_pose_form_reads_the_same(words: list[str]) -> None:
    assert join_pose_words(["plan", *words, "--goal", "1", "2", "3"]) == [
        "plan", "--start=-1,2,-90", "--goal=1,2,3"]


def test_words_after_a_double_dash_and_other_options_are_left_alone() -> None:
    argv = ["teleop", "--cmd", "goto -1 2 90", "--", "--start", "-1", "2", "3"]
    assert join_pose_words(argv) == argv
    assert join_pose_words(["net", "why", "--junction", "-1", "2"])[-1] == "--junction=-1,2"


def test_version_and_verbose_anywhere() -> None:
    code, out, _ = yamabico("--version")
    assert code == 0 and re.match(r"^yamabico \S+", out)
    code, out, _ = yamabico("map", "check", "office", "-v", "--json")
    assert code == 0 and json.loads(out)["name"] == "office"


def test_a_refused_command_line_is_one_line_and_exit_2() -> None:
    for argv in (["plan", "--map", "office"], ["nonsense"], ["sim", "--hal", "x"]):
        code, _, err = yamabico(*argv)
        assert code == 2, argv
        assert err.count("\n") == 1 and err.startswith("error: "), err


def test_a_picture_format_matplotlib_cannot_write_is_refused_first(office_net: Path) -> None:
    code, out, err = yamabico("plan", "--map", "office", "--net", str(office_net), "--start",
                              START, "--goal", GOAL, "--plot", "x.jpgx")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "jpgx" in err and "png" in err


def test_missing_extras_are_named_before_any_work() -> None:
    # A None entry in sys.modules makes an import fail as on an install without the extra.
    code = (
        "import sys\n"
        "sys.modules['matplotlib'] = None; sys.modules['can'] = None\n"
        "from tools.cli.main import main\n"
        "for argv in (['plan', '--map', 'office', '--start', '17.6,6.3,0', '--goal',"
        " '24.5,14.5,-90', '--plot', 'p.png'],"
        " ['sim', '--hal', 'sim-can', '--map', 'office', '--start', '17.6,6.3,0',"
        " '--goal', '24.5,14.5,-90'], ['demo', '--out', 'never']):\n"
        "    print(main(argv))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120, check=False)
    assert run.stdout.split() == ["2", "2", "2"], run.stderr
    lines = run.stderr.splitlines()
    assert len(lines) == 3
    for line, extra in zip(lines, ("plot", "can", "plot"), strict=True):
        assert f"'{extra}' extra" in line and f"pip install 'yamabico[{extra}]'" in line
    assert not (ROOT / "never").exists()


# ------------------------------------------------------------------ units


def test_planner_poses_in_messages_speak_degrees() -> None:
    text = "start Pose(x=21.18, y=4.0, theta=-1.5707963267948966) lies inside an obstacle"
    assert user_units(text) == "start (21.180, 4.000, -90.0 deg) lies inside an obstacle"
    wrapped = "goal Pose(x=np.float64(1.5), y=np.float64(-2.0), theta=np.float64(3.14159))"
    assert user_units(wrapped) == "goal (1.500, -2.000, 180.0 deg)"


def test_a_no_path_reason_names_the_typed_pose_in_degrees(office_net: Path) -> None:
    code, out, err = yamabico("plan", "--map", "office", "--net", str(office_net), "--start",
                              "21.18", "4.0", "-90", "--goal", GOAL, "--json")
    assert code == 2
    line = json.loads(out)
    assert line["status"] == "no_path" and line["start"] == [21.18, 4.0, -90.0]
    assert "(21.180, 4.000, -90.0 deg)" in line["reason"] and "Pose(" not in err
    # The first command of a process that finds kernels to compile says so first.
    said = [ln for ln in err.splitlines() if not ln.startswith("note: compiling")]
    assert said[0].startswith("no path: ") and "-90.0 deg" in said[0]


# ------------------------------------------------------------------ maps in


def _grid() -> np.ndarray:
    img = np.full((30, 40), 254, dtype=np.uint8)
    img[0, :] = img[-1, :] = img[:, 0] = img[:, -1] = 0
    img[10:16, 12:20] = 0  # a table
    img[20:24, 30:33] = 205  # unknown: occupied by default
    return img


def _write(folder: Path, name: str, image: str) -> Path:
    yaml = folder / f"{name}.yaml"
    yaml.write_text(f"image: {image}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return yaml


def test_a_png_map_imports_as_its_pgm_does(tmp_path: Path) -> None:
    grey = _grid()
    h, w = grey.shape
    (tmp_path / "a.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + grey.tobytes())
    Image.fromarray(grey, mode="L").save(tmp_path / "a.png")
    # A colour PNG of the same greys, with an alpha channel (which map_server ignores).
    rgba = np.dstack([grey, grey, grey, np.full_like(grey, 128)])
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "c.png")
    maps = {}
    for name, image in (("pgm", "a.pgm"), ("png", "a.png"), ("rgba", "c.png")):
        out = tmp_path / f"{name}.json"
        code, _, err = yamabico("map", "import", str(_write(tmp_path, name, image)),
                                "--out", str(out), "--name", "room")
        assert code == 0, err
        maps[name] = json.loads(out.read_text())
    assert maps["png"] == maps["pgm"] == maps["rgba"]
    assert len(maps["pgm"]["obstacles"]) == 2
    code, out, _ = yamabico("map", "check", str(tmp_path / "png.yaml"), "--json")
    assert code == 0 and json.loads(out)["obstacles"] == 2


def test_an_image_that_is_no_image_is_refused_naming_it(tmp_path: Path) -> None:
    (tmp_path / "bad.png").write_bytes(b"not an image at all")
    code, _, err = yamabico("map", "check", str(_write(tmp_path, "bad", "bad.png")))
    assert code == 2 and "bad.png" in err and err.count("\n") == 1
    code, _, err = yamabico("map", "check", str(tmp_path / "bad.png"))
    assert code == 2 and "YAML" in err


@pytest.mark.skipif(not WILLOW.is_file(), reason="../shared/data/ros-maps is absent")
def test_map_check_reads_the_willow_garage_yaml() -> None:
    code, out, err = yamabico("map", "check", str(WILLOW), "--cell-size", "0.1",
                              "--close-gaps", "0.15", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["walls"] > 1000 and summary["free_area_m2"] > 1000.0


@pytest.mark.skipif(not TURTLEBOT.is_file(), reason="../shared/data/ros-maps is absent")
def test_plan_and_build_net_take_a_ros_yaml(tmp_path: Path) -> None:
    opts = ["--cell-size", "0.1", "--close-gaps", "0.15"]
    net = tmp_path / "tb.net"
    assert yamabico("build-net", "--map", str(TURTLEBOT), *opts, "--out", str(net))[0] == 0
    code, out, err = yamabico("plan", "--map", str(TURTLEBOT), *opts, "--net", str(net),
                              "--start", "-0.9,-4.6,0", "--goal", "3.6,2.2,90", "--json")
    assert code == 0, err
    assert json.loads(out)["status"] == "ok"
    # The same YAML imported otherwise is another map: the net is refused, and why.
    code, _, err = yamabico("plan", "--map", str(TURTLEBOT), "--net", str(net), "--start",
                            "-0.9,-4.6,0", "--goal", "3.6,2.2,90")
    assert code == 2 and "--cell-size" in err and err.count("\n") == 1


# ------------------------------------------------------------------ paths out


def test_csv_and_nav_path_hold_the_same_samples_in_si_units(
    office_net: Path, tmp_path: Path
) -> None:
    base = ["plan", "--map", "office", "--net", str(office_net), "--start", START, "--goal",
            GOAL]
    plan_json = tmp_path / "p.json"
    assert yamabico(*base, "--out", str(plan_json))[0] == 0
    assert yamabico(*base, "--out", str(tmp_path / "p.csv"), "--format", "csv")[0] == 0
    assert yamabico(*base, "--out", str(tmp_path / "p.nav.json"), "--format", "nav-path",
                    "--frame-id", "floor2", "--stamp", "100.5")[0] == 0
    rows = list(csv.DictReader((tmp_path / "p.csv").open()))
    assert list(rows[0]) == ["t", "s", "x", "y", "theta", "kappa", "direction", "piece"]
    doc = json.loads(plan_json.read_text())
    x0, y0, th0 = doc["start"]
    assert (float(rows[0]["x"]), float(rows[0]["y"])) == pytest.approx((x0, y0))
    assert float(rows[0]["theta"]) == pytest.approx(th0, abs=1e-9)
    assert float(rows[-1]["s"]) == pytest.approx(doc["length"], rel=1e-9)
    t = [float(r["t"]) for r in rows]
    assert t[0] == 0.0 and all(b >= a for a, b in itertools.pairwise(t)) and t[-1] > 10
    ds = np.diff([float(r["s"]) for r in rows])
    assert ds.max() <= 0.05 + 1e-9
    nav = json.loads((tmp_path / "p.nav.json").read_text())
    assert nav["header"]["frame_id"] == "floor2"
    assert nav["header"]["stamp"] == {"sec": 100, "nanosec": 500_000_000}
    assert len(nav["poses"]) == len(rows)
    for pose, row in zip(nav["poses"], rows, strict=True):
        q = pose["pose"]["orientation"]
        assert math.hypot(q["x"], q["y"], q["z"], q["w"]) == pytest.approx(1.0)
        yaw = 2.0 * math.atan2(q["z"], q["w"])
        assert math.remainder(yaw - float(row["theta"]), math.tau) == pytest.approx(0, abs=1e-9)
        assert pose["pose"]["position"]["x"] == pytest.approx(float(row["x"]))
        stamp = pose["header"]["stamp"]
        assert stamp["sec"] + 1e-9 * stamp["nanosec"] == pytest.approx(100.5 + float(row["t"]),
                                                                       abs=1e-8)


# ------------------------------------------------------------------ many queries


def test_queries_plan_every_line_with_one_planner(office_net: Path, tmp_path: Path) -> None:
    queries = tmp_path / "q.txt"
    queries.write_text(f"# start goal\n{START} {GOAL}\n\n{IN_WALL} {GOAL}\n"
                       f"24.5,14.5,-90 17.6,6.3,180  # and back\n")
    out_dir = tmp_path / "plans"
    code, out, err = yamabico("plan", "--map", "office", "--net", str(office_net),
                              "--queries", str(queries), "--out-dir", str(out_dir))
    assert code == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert [(q["i"], q["line"], q["status"]) for q in lines] == [
        (0, 2, "ok"), (1, 4, "no_path"), (2, 5, "ok")]
    for q in lines:
        assert set(q) == {"i", "line", "status", "seconds", "plan", "reason"}
        assert Path(q["plan"]) == out_dir / f"{q['i']}.json"
        doc = json.loads(Path(q["plan"]).read_text())
        assert doc["status"] == q["status"]
        assert 0.0 < q["seconds"] < 60.0
    assert lines[0]["reason"] is None and "deg" in lines[1]["reason"]


def test_a_malformed_query_line_is_named_and_nothing_is_planned(
    office_net: Path, tmp_path: Path
) -> None:
    queries = tmp_path / "q.txt"
    queries.write_text(f"{START} {GOAL}\n{START} 24.5,14.5\n")
    out_dir = tmp_path / "plans"
    code, out, err = yamabico("plan", "--map", "office", "--net", str(office_net),
                              "--queries", str(queries), "--out-dir", str(out_dir))
    assert code == 2 and out == ""
    assert f"{queries}: line 2" in err and err.count("\n") == 1
    assert not list(out_dir.glob("*.json"))


# ------------------------------------------------------------------ daemon, sim, config


def test_the_daemon_refuses_a_start_in_a_wall() -> None:
    code, out, err = yamabico("daemon", "--map", "office", "--hal", "sim", "--duration", "1")
    assert code == 2 and out == ""
    assert "--start (0.000, 0.000, 0.0 deg)" in err and "r0 = 0.25 m" in err
    assert err.count("\n") == 1


def test_the_sim_section_and_its_options(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[sim]\nwheel_error_left = -0.02\nslip = 0.001\n")
    assert load_config(cfg).sim == SimSection(wheel_error_left=-0.02, slip=0.001)
    cfg.write_text("[sim]\nslip = -1.0\n")
    code, _, err = yamabico("sim", "--map", "office", "--config", str(cfg), "--start", START,
                            "--goal", GOAL)
    assert code == 2 and "[sim] slip" in err and str(cfg) in err
    for bad in (["--wheel-error", "0.01"], ["--wheel-error", "-1,0"], ["--slip", "-0.1"],
                ["--encoder-resolution", "0"]):
        code, _, err = yamabico("sim", "--map", "office", "--start", START, "--goal", GOAL,
                                *bad)
        assert code == 2 and bad[0] in err, bad


def test_the_readme_toml_block_has_every_key(tmp_path: Path) -> None:
    readme = (ROOT / "README.md").read_text()
    block = readme.split("```toml\n[robot]", 1)[1].split("```", 1)[0]
    text = "[robot]" + block
    uncommented = tomllib.loads(text)
    mentioned = set(re.findall(r"^#?\s*(\w+)\s*=", text, flags=re.M))
    sections = {"robot": None, "limits": LimitsSection, "control": ControlSection,
                "sim": SimSection}
    for name, cls in sections.items():
        assert name in uncommented
        if cls is not None:
            missing = {f.name for f in fields(cls)} - mentioned
            assert not missing, (name, missing)
    for method in ("sensor", "freeway", "visibility", "nominal"):
        assert f'"{method}"' in block
    # What is not commented out is a file the commands accept.
    path = tmp_path / "robot.toml"
    path.write_text(text)
    assert load_config(path).sim == SimSection()


# ------------------------------------------------------------------ first run


def test_the_compile_note_is_said_once(monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(cmd_warmup, "_noted", False)
    monkeypatch.setattr(cmd_warmup, "_cached", lambda dispatcher: False)
    cmd_warmup.note_if_compiling()
    cmd_warmup.note_if_compiling()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "yamabico warmup" in err
    monkeypatch.setattr(cmd_warmup, "_noted", False)
    monkeypatch.setattr(cmd_warmup, "_cached", lambda dispatcher: True)
    cmd_warmup.note_if_compiling()
    assert capsys.readouterr().err == ""


def test_warmup_reports_the_kernels() -> None:
    code, out, _ = yamabico("warmup", "--json")
    line = json.loads(out)
    assert code == 0 and line["kernels"] >= 40 and line["compiled"] >= 0
    assert cmd_warmup.uncached_kernels() == 0


def test_each_extra_names_only_modules_its_pyproject_requirements_bring() -> None:
    """The CLI's extras table must follow pyproject, or a clean install refuses a job."""
    from importlib.metadata import packages_distributions

    from packaging.requirements import Requirement

    from tools.cli.common import EXTRAS

    pyproject = tomllib.loads((Path(__file__).resolve().parents[3] / "pyproject.toml").read_text())
    extras = pyproject["project"]["optional-dependencies"]
    dists_of_module = packages_distributions()

    def canon(name: str) -> str:
        return re.sub(r"[-_.]+", "-", name).lower()

    for extra, modules in EXTRAS.items():
        required = {canon(Requirement(r).name) for r in extras[extra]}
        for module in modules:
            brought_by = {canon(d) for d in dists_of_module.get(module, [])}
            assert brought_by & required, (
                f"extra {extra!r} names module {module!r}, which none of {sorted(required)} "
                f"brings (it comes from {sorted(brought_by) or 'nothing installed'})")
