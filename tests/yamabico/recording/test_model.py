"""The record model: frames, transforms, messages on change, metadata, log times."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.types import SonarMount, yamabico11_sonars
from planner.geometry import Pose
from tests.budget import examples
from yamabico.recording.model import MessageBuilder, RobotInfo, TimeBase, topics
from yamabico.recording.schemas import SCHEMAS
from yamabico.telemetry import TelemetryRecord, WheelSpeeds

ROBOT = RobotInfo(0.165, 0.25, yamabico11_sonars(), "room", 2.0, 0.3, 0.1, "test")
angles = st.floats(-math.pi, math.pi)
coords = st.floats(-50.0, 50.0)
poses = st.builds(Pose, coords, coords, angles)


def record(t: float = 0.0, **kw: object) -> TelemetryRecord:
    base: dict[str, object] = dict(
        t=t, mode="following", ref=Pose(1.0, 1.0, 0.0), est=Pose(1.0, 1.0, 0.0), true=None,
        v_cmd=WheelSpeeds(0.2, 0.3), v_meas=WheelSpeeds(0.2, 0.3),
        sonar=(1.0,) * 7, correction=None, odom=Pose(1.0, 1.0, 0.0), reason="plan")
    base.update(kw)
    return TelemetryRecord(**base)  # type: ignore[arg-type]


def by_topic(msgs: list) -> dict:  # type: ignore[type-arg]
    return {m.topic: m.data for m in msgs}


def _yaw(q: dict) -> float:  # type: ignore[type-arg]
    return 2.0 * math.atan2(q["z"], q["w"])


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]
             ) -> tuple[float, float, float]:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


@settings(max_examples=examples(50))
@given(est=poses, odom=poses)
def test_map_odom_base_link_chain_is_the_estimate(est: Pose, odom: Pose) -> None:
    msgs = by_topic(MessageBuilder(ROBOT).cycle(10, record(est=est, odom=odom)))
    tf = {t["child_frame_id"]: t for t in msgs["/tf"]["transforms"]}
    assert tf["odom"]["parent_frame_id"] == "map"
    assert tf["base_link"]["parent_frame_id"] == "odom"

    def pose(t: dict) -> tuple[float, float, float]:  # type: ignore[type-arg]
        return (t["translation"]["x"], t["translation"]["y"], _yaw(t["rotation"]))

    x, y, th = _compose(pose(tf["odom"]), pose(tf["base_link"]))
    assert (x, y) == pytest.approx((est.x, est.y), abs=1e-9)
    assert math.remainder(th - est.theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    o = msgs["/odom"]
    assert o["frame_id"] == "odom" and o["pose"]["position"]["x"] == pytest.approx(odom.x)


def test_a_cycle_has_a_message_on_every_per_cycle_topic_with_its_schema() -> None:
    b = MessageBuilder(ROBOT)
    msgs = b.cycle(1_500_000_000, record(true=Pose(1.0, 1.01, 0.0)))
    names = {t.name: t.schema for t in topics(ROBOT.mounts)}
    got = by_topic(msgs)
    for topic in ("/cycle", "/tf", "/pose/estimate", "/pose/true", "/pose/reference",
                  "/odom", "/wheels", "/mode"):
        assert topic in got, topic
    for m in msgs:
        schema = SCHEMAS[names[m.topic]]
        missing = [k for k in schema["required"] if k not in m.data]
        assert not missing, (m.topic, missing)
        json.dumps(m.data, allow_nan=False)
    assert got["/pose/estimate"]["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    w = got["/wheels"]
    assert w["v_command"] == pytest.approx(0.25)
    assert w["kappa_command"] == pytest.approx(0.1 / (2 * 0.165 * 0.25))
    # Still: no curvature.
    still = by_topic(b.cycle(2, record(v_cmd=WheelSpeeds(0.0, 0.001))))
    assert still["/wheels"]["kappa_command"] is None


def test_sonar_ranges_are_published_when_they_change() -> None:
    b = MessageBuilder(ROBOT)
    first = [m for m in b.cycle(1, record()) if m.topic.startswith("/sonar/")]
    assert len(first) == 7
    assert [m for m in b.cycle(2, record()) if m.topic.startswith("/sonar/")] == []
    ranges = (1.0, None, 1.0, 1.0, 1.0, 1.0, 2.5)
    changed = {m.topic: m.data for m in b.cycle(3, record(sonar=ranges))
               if m.topic.startswith("/sonar/")}
    names = [m.name for m in ROBOT.mounts]
    assert set(changed) == {f"/sonar/{names[1]}", f"/sonar/{names[6]}"}
    assert changed[f"/sonar/{names[1]}"]["ranges"] == []  # no echo
    assert changed[f"/sonar/{names[6]}"]["ranges"] == [2.5]
    assert changed[f"/sonar/{names[6]}"]["frame_id"] == f"sonar_{names[6]}"


def test_mode_changes_and_faults_are_published_once() -> None:
    b = MessageBuilder(ROBOT)
    assert "/mode" in by_topic(b.cycle(1, record()))
    assert "/mode" not in by_topic(b.cycle(2, record()))
    fault = by_topic(b.cycle(3, record(mode="fault", reason="no wheel feedback from left")))
    assert fault["/mode"]["mode"] == "fault"
    assert fault["/faults"]["level"] == 4
    assert "no wheel feedback from left" in fault["/faults"]["message"]
    assert "/faults" not in by_topic(b.cycle(4, record(mode="fault",
                                                       reason="no wheel feedback from left")))


def test_robot_metadata_round_trips_and_bad_metadata_is_named() -> None:
    back = RobotInfo.from_metadata(ROBOT.to_metadata())
    assert back == ROBOT
    meta = ROBOT.to_metadata()
    meta["r0"] = "wide"
    with pytest.raises(ValueError, match="r0"):
        RobotInfo.from_metadata(meta)
    del meta["r0"]
    with pytest.raises(ValueError, match="missing 'r0'"):
        RobotInfo.from_metadata(meta)
    with pytest.raises(ValueError, match="mount"):
        RobotInfo.from_metadata({**ROBOT.to_metadata(), "mounts": "front,1"})


def test_virtual_time_is_shifted_to_the_wall_clock_start() -> None:
    tb = TimeBase(wall=False, epoch_ns=1_000_000_000_000)
    assert tb.log_time(5.0) == 1_000_000_000_000
    assert tb.log_time(6.25) == 1_000_000_000_000 + 1_250_000_000


def test_sonar_frames_are_safe_names() -> None:
    robot = RobotInfo(0.1, 0.2, (SonarMount("front left!", 0.1, 0.0, 0.0),))
    assert [t.name for t in topics(robot.mounts) if "sonar" in t.name] == ["/sonar/front_left_"]
