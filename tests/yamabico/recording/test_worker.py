"""The worker process itself: taking a plan mid-run imports nothing."""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

from planner.config import RobotConfig
from planner.curves import ArcSpec, LineSpec, PieceSpec
from planner.curves import Path as PlanPath
from planner.geometry import Pose
from planner.query import Plan

ROOT = Path(__file__).resolve().parents[3]

_UNPICKLE = textwrap.dedent("""
    import pickle, sys
    import yamabico.recording.worker
    data = sys.stdin.buffer.read()
    before = set(sys.modules)
    pickle.loads(data)
    print(" ".join(sorted(set(sys.modules) - before)))
""")


def _plan() -> Plan:
    start = Pose(1.0, 1.0, 0.0)
    path = PlanPath.from_segments(
        start, PieceSpec(1, (LineSpec(1.0), ArcSpec(0.5, 1.0)), smooth=True),
        PieceSpec(-1, (LineSpec(0.5),)))
    return Plan.ok(start, path.end, start, path.end, path, path.length,
                   RobotConfig().limits())


def test_a_plan_frame_imports_nothing_in_the_worker() -> None:
    # The planner's modules load with the worker, before it says it is ready: loading
    # them on the first plan took seconds of a loaded machine mid-run, while the worker
    # read no record and a live client got none.
    data = pickle.dumps(_plan(), pickle.HIGHEST_PROTOCOL)
    out = subprocess.run([sys.executable, "-c", _UNPICKLE], input=data, cwd=ROOT,
                         capture_output=True, check=True)
    assert out.stdout.decode().split() == []
