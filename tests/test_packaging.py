"""The wheel as a new user gets it: installed into a fresh venv, run outside the repository.

One wheel is built and installed once per session, next to PyPI's ``tools`` package
(whose top-level ``tools`` would shadow ours if the wheel shipped one). First without
extras, where the jobs that need one exit 2 naming it; then with the ``plot`` extra, where
planning with a picture and a simulated mission exit 0.

The venv's numba cache is seeded from the repository's (the same kernel sources, compiled
by the rest of the suite or by ``warm_up`` here), so the test spends its time on the
packaging rather than on compiling the kernels a second time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The packages the wheel must hold, and what it must not.
SHIPPED = {"planner", "hal", "sim_hal", "yamabico", "yamabico_cli"}
POSE_S, POSE_G = "17.6,6.3,0", "20.6,6.3,0"


def _run(cmd: list[str], cwd: Path, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)


def _pip(venv: Path, *args: str) -> None:
    run = _run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", *args],
               cwd=venv, timeout=600.0)
    assert run.returncode == 0, run.stderr[-2000:]


def _seed_kernel_cache(venv: Path) -> None:
    """Copy the repository's compiled kernels into the venv's ``planner``, ``sim_hal`` and
    ``yamabico``.

    numba takes a cached kernel when its source file has the same modification time and
    size as when it was compiled, so the installed sources get the repository's times.
    """
    from planner.query import warm_up
    from sim_hal.kernels import warm_up as warm_up_sim
    from yamabico.kernels import warm_up as warm_up_daemon

    warm_up()  # the repository's cache, compiled or loaded
    warm_up_sim()
    warm_up_daemon()
    site = next((venv / "lib").glob("python*/site-packages"))
    for cache in [path for package in ("planner", "sim_hal", "yamabico")
                  for path in ROOT.glob(f"{package}/**/__pycache__")]:
        module_dir = cache.parent
        target = site / module_dir.relative_to(ROOT) / "__pycache__"
        files = [f for f in cache.iterdir() if f.suffix in (".nbi", ".nbc")]
        if not files:
            continue
        target.mkdir(parents=True, exist_ok=True)
        for f in files:
            shutil.copy2(f, target / f.name)
        for source in {f.name.split(".")[0] for f in files}:
            src = module_dir / f"{source}.py"
            dst = site / module_dir.relative_to(ROOT) / f"{source}.py"
            if src.is_file() and dst.is_file():
                st = src.stat()
                os.utime(dst, (st.st_atime, st.st_mtime))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Built from a copy: setuptools leaves a build/ folder in the tree it builds, whose
    # stale files would travel into later wheels.
    source = tmp_path_factory.mktemp("source") / "yamabico"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".venv", "build", ".git", "__pycache__", "*.egg-info", "out", ".*_cache",
        ".hypothesis", "*.net"))
    out = tmp_path_factory.mktemp("dist")
    run = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out),
                str(source)], cwd=out, timeout=600.0)
    assert run.returncode == 0, run.stderr[-2000:]
    return next(out.glob("yamabico-*.whl"))


def test_the_wheel_holds_the_libraries_and_the_command_only(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == SHIPPED
    assert "planner/data/office.json" in names
    assert "hal/yamabico.dbc" in names
    licence = [n for n in names if n.endswith(".dist-info/licenses/LICENSE")
               or n.endswith(".dist-info/LICENSE")]
    assert licence, "the LICENSE file travels with the wheel"


def test_a_new_user_installs_and_runs_the_command(
    wheel: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    venv = tmp_path_factory.mktemp("venv") / "v"
    assert _run([sys.executable, "-m", "venv", str(venv)], cwd=venv.parent).returncode == 0
    _pip(venv, str(wheel), "tools")
    _seed_kernel_cache(venv)
    work = tmp_path_factory.mktemp("elsewhere")
    (work / "tools").mkdir()  # a robot workspace's own tools/ folder
    yamabico = str(venv / "bin" / "yamabico")

    version = _run([yamabico, "--version"], cwd=work)
    assert version.returncode == 0 and version.stdout.startswith("yamabico "), version.stderr
    # PyPI's tools is the one installed, and our command does not need a tools of its own.
    which = _run([str(venv / "bin" / "python"), "-c",
                  "import tools, yamabico_cli; print(tools.__file__)"], cwd=venv)
    assert which.returncode == 0 and "site-packages" in which.stdout, which.stderr

    # Without extras: exit 2, one line naming the extra to install, before any work.
    for argv, extra in (
        (["plan", "--map", "office", "--start", POSE_S, "--goal", POSE_G, "--plot", "p.png"],
         "plot"),
        (["sim", "--hal", "sim-can", "--map", "office", "--start", POSE_S, "--goal", POSE_G],
         "can"),
        (["demo", "--out", "out"], "plot"),
    ):
        run = _run([yamabico, *argv], cwd=work)
        assert run.returncode == 2, (argv, run.stderr)
        assert run.stderr.count("\n") == 1, run.stderr
        assert f"'{extra}' extra" in run.stderr and f"yamabico[{extra}]" in run.stderr
    assert not (work / "p.png").exists() and not (work / "out").exists()

    # With the plot extra: a plan with its picture and a mission, both exit 0.
    _pip(venv, f"{wheel}[plot]")
    plan = _run([yamabico, "plan", "--map", "office", "--start", POSE_S, "--goal", POSE_G,
                 "--plot", "p.png", "--json"], cwd=work)
    assert plan.returncode == 0, plan.stderr
    assert (work / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "compiling" not in plan.stderr  # the seeded cache was taken
    sim = _run([yamabico, "sim", "--map", "office", "--start", POSE_S, "--goal", POSE_G],
               cwd=work)
    assert sim.returncode == 0, sim.stderr
    assert sim.stdout.startswith("arrived"), sim.stdout
    bad = _run([yamabico, "plan", "--map", "office", "--start", POSE_S, "--goal", POSE_G,
                "--plot", "p.jpgx"], cwd=work)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
    assert "jpgx" in bad.stderr
