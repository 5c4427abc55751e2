"""Recordings and the live view of whole missions.

- the README's demo mission (``yamabico sim --map office --start 17.6,6.3,0 --goal
  22.45,13.5,90``) recorded with ``--record`` and opened with the ``mcap`` package's reader:
  every topic present with its schema name, message counts that match the daemon's cycles,
  log times increasing; its JSON Lines telemetry alongside;
- a client speaking the Foxglove WebSocket protocol subscribes to a daemon's live server
  and receives poses while the mission runs, and its requests to do anything else are
  refused; the same daemon records the run (its recorder's worker process on the wall
  clock), stopped by SIGTERM: a whole file with one message per cycle, and both worker
  processes gone.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

pytest.importorskip("mcap", reason="the 'record' extra is not installed")
pytest.importorskip("websockets", reason="the 'live' extra is not installed")

import itertools

from mcap.reader import make_reader

from hal.types import yamabico11_sonars
from tests.live_daemon import live_url
from tools.bench.live_client import watch
from tools.cli.main import main
from tools.cli.runs import load_run
from yamabico.recording.model import topics
from yamabico.recording.reader import read_recording

pytestmark = [pytest.mark.hil, pytest.mark.wallclock]
ROOT = Path(__file__).resolve().parents[2]
#: Topics with one message per cycle (the reference only while following).
PER_CYCLE = ("/cycle", "/tf", "/pose/estimate", "/pose/true", "/odom", "/wheels")


def test_the_demo_missions_recording_has_every_topic_and_cycle(tmp_path: Path) -> None:
    run, jsonl = tmp_path / "run.mcap", tmp_path / "telemetry.jsonl"
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(["sim", "--map", "office", "--start", "17.6,6.3,0",
                     "--goal", "22.45,13.5,90", "--record", str(run),
                     "--telemetry", str(jsonl), "--json"])
    assert code == 0, err.getvalue()
    summary = json.loads(out.getvalue())
    cycles = summary["cycles"]
    assert summary["sinks"]["record"]["dropped"] == 0
    assert summary["sinks"]["record"]["written"] >= cycles
    with run.open("rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        schema_of = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}
        counts = {s.channels[k].topic: n for k, n in s.statistics.channel_message_counts.items()}
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=False)]
        cycle_times = [m.log_time for _, _, m in reader.iter_messages(topics=["/cycle"])]
        follows = [json.loads(m.data)["mode"] == "following"
                   for _, _, m in reader.iter_messages(topics=["/cycle"])]
    assert schema_of == {t.name: t.schema for t in topics(yamabico11_sonars())}
    for topic in PER_CYCLE:
        assert counts[topic] == cycles, topic
    assert counts["/pose/reference"] == sum(follows) > 0
    for topic in ("/map", "/net", "/plan", "/plan/document", "/tf_static"):
        assert counts[topic] == 1, topic
    assert 0 < counts["/sonar/front"] <= cycles
    assert all(b > a for a, b in itertools.pairwise(cycle_times))
    # In the file's order too, within a chunk's few messages of one cycle.
    assert all(b >= a for a, b in itertools.pairwise(times))
    # A real second of the mission is a second of log time (virtual time, shifted).
    assert (cycle_times[-1] - cycle_times[0]) / 1e9 == pytest.approx(summary["virtual_s"],
                                                                        abs=0.02)
    assert len(jsonl.read_text().splitlines()) == cycles
    # yamabico plot reads the recording back as sim --plot's records.
    back, _ = load_run(run)
    assert len(back.records) == cycles and back.plan is not None
    assert back.plan.path is not None
    assert back.plan.path.length == pytest.approx(summary["length_m"])


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def test_a_live_client_receives_poses_and_cannot_command(tmp_path: Path) -> None:
    run = tmp_path / "run.mcap"
    room = tmp_path / "room.json"
    room.write_text(json.dumps({"name": "room", "units": "m",
                                "boundary": [[0, 0], [6, 0], [6, 4], [0, 4]],
                                "obstacles": []}))
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "daemon", "--map", str(room), "--hal", "sim",
         "--start", "1.2,1.2,0", "--goal", "4.5,2.8,90", "--duration", "30",
         "--live", "127.0.0.1:0", "--record", str(run), "--json"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 120
        url = live_url(proc, deadline)
        assert url is not None, "no live server"
        # The live server serves from the start; the poses come once the loop runs.
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line or "-> PLANNING" in line:
                break
        seen = watch(url, 4.0, topics=["/pose/estimate", "/pose/true", "/map", "/mode"],
                     send=[{"op": "advertise", "channels": [{"id": 1, "topic": "/cmd_vel",
                                                               "encoding": "json",
                                                               "schemaName": "x"}]},
                           {"op": "setParameters", "parameters": []}])
        workers = _children(proc.pid)
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    assert len(workers) == 2 and not any(Path(f"/proc/{w}").exists() for w in workers)
    assert seen.server["name"] == "yamabico" and seen.server["capabilities"] == []
    # 4 s at 100 Hz: hundreds of poses (a loaded host drops a few, never most).
    assert seen.counts["/pose/estimate"] > 200
    assert seen.counts["/map"] == 1  # latched: sent on subscribing
    assert seen.last["/pose/estimate"] > seen.first["/pose/estimate"]
    refused = [s for s in seen.statuses if s["level"] == 2]
    assert len(refused) == 2 and all("read-only" in s["message"] for s in refused)
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["sinks"]["live"]["error"] is None
    rec = summary["sinks"]["record"]
    assert rec["dropped"] == rec["invalid"] == 0 and rec["error"] is None
    back = read_recording(run)
    assert back.complete
    # Besides the records, the daemon's log lines (its mode changes).
    assert rec["written"] == summary["cycles"] + len(back.of("/log"))
    assert [m.data["cycle"] for m in back.of("/cycle")] == list(range(summary["cycles"]))
