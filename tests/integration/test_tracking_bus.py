"""The `bus` tracking driver on a real bus: an outside sensor's host publishes skeletons as
plain msgpack maps on `sensor/skeleton` (as the example client in docs/tracking.md does),
the tracking process turns a held point into pointings, and malformed frames are rejected,
counted, and change nothing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest

from placemate.drivers.kinect.sim import Body, pointing_pose, rest_pose
from placemate.processes.tracking.pointing import DEFAULT_SENSOR_RPY, DEFAULT_SENSOR_XYZ
from placemate.runtime.geometry import Extrinsic
from placemate.runtime.messages import Belief, Pointing, Skeleton, TrialControl
from tests.support.harness import System

pytestmark = pytest.mark.timeout(60)

EXTRINSIC = Extrinsic.from_pose(DEFAULT_SENSOR_XYZ, DEFAULT_SENSOR_RPY)
BODY = Body(height=1.75, table_height=0.75)
STAND = (1.135 + 0.25, 0.94)  # across the table from the robot
TARGET = (0.40, 0.70)


def kinect_v2(joints_table: dict[str, tuple[float, float, float]]) -> dict[str, list[float]]:
    """Table-frame joints as a Kinect v2 host reports them (camera space: X left, Y up, Z away)."""
    out = {}
    for name, p in joints_table.items():
        k = EXTRINSIC.to_kinect(p)
        out[name] = [k[1], k[2], k[0]]
    return out


def frame(t: float, joints: dict[str, list[float]], sensor_frame: str = "kinect_v2_camera") -> bytes:
    """One frame as any zenoh client packs it: the header fields, then the skeleton's."""
    return msgpack.packb({
        "v": 1, "stamp": time.time(), "src": "kinect-host", "seq": int(t * 30),
        "frame": sensor_frame, "t": t, "user": 1, "joints": joints,
        "confidence": {name: 1.0 for name in joints},
    })


def test_outside_skeletons_become_pointings_and_bad_ones_are_counted(system: System) -> None:
    system.deploy["processes"]["tracking"] = {"driver": "bus", "frame": "kinect_v2_camera"}
    system.start("tracking")
    system.open()
    skeletons = system.inbox(Skeleton)
    pointings = system.inbox(Pointing)
    system.wait_alive("tracking")

    rest = kinect_v2(rest_pose(BODY, STAND))
    point = kinect_v2(pointing_pose(BODY, STAND, "right", TARGET))
    t = 100.0  # the sensor's own clock
    for i in range(10):
        system.publish_raw("sensor/skeleton", frame(t + i / 30, rest))
    t += 10 / 30
    for i in range(30):
        system.publish_raw("sensor/skeleton", frame(t + i / 30, point))
    t += 30 / 30
    last = pointings.get(timeout=10, start=10)
    assert last.arm == "right" and math.dist(last.target, TARGET) < 0.02, last
    # The published skeleton is in the Kinect frame: the right hand raised toward the table,
    # nearer the sensor than the head.
    sk = skeletons.get(timeout=10, start=39)
    assert sk.joints["right_hand"][0] < sk.joints["head"][0]

    bad = [
        frame(t, point, sensor_frame="camera_optical"),  # not the frame the deploy file names
        frame(t - 5.0, point),  # back in time
        msgpack.packb({"v": 1, "stamp": time.time(), "src": "kinect-host", "seq": 1, "t": t, "user": 1,
                       "joints": point, "confidence": {}}),  # no frame
        frame(t, {**point, "tail": [0.0, 0.0, 0.0]}),  # a joint the contract does not know
        frame(t, {**point, "head": [math.nan, 0.0, 0.0]}),
        b"\xc1 not msgpack",
    ]
    for payload in bad:
        system.publish_raw("sensor/skeleton", payload)
    system.publish_raw("sensor/skeleton", frame(t + 1 / 30, point))  # a good one after them
    skeletons.get(timeout=10, start=40)
    stats = system.stats("tracking")
    assert stats["rejected_total"] == len(bad), stats
    assert stats["frames"] == 41
    log = system.log_tail("tracking", 80)
    assert "frame: the deploy file expects 'kinect_v2_camera', got 'camera_optical'" in log


def test_unknown_sensor_frame_is_a_deploy_error() -> None:
    from placemate.runtime.config import ConfigError, parse_deploy

    with pytest.raises(ConfigError, match="frame: must be one of openni, kinect_v2_camera, camera_optical"):
        parse_deploy({"processes": {"tracking": {"driver": "bus", "frame": "azure"}}})


def test_the_example_client_in_the_docs_feeds_the_tracker(system: System, tmp_path: Path) -> None:
    """docs/tracking.md's sensor-host client, run as written, with JSON lines on stdin."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "tracking.md").read_text()
    code = doc.split("<!-- sensor-host example")[1].split("```python\n")[1].split("```")[0]
    client = tmp_path / "sensor_host.py"
    client.write_text(code)
    system.deploy["processes"]["tracking"] = {"driver": "bus", "frame": "kinect_v2_camera",
                                              "sources": ["sensor-host"]}
    system.start("tracking")
    system.open()
    pointings = system.inbox(Pointing)
    system.wait_alive("tracking")
    point = kinect_v2(pointing_pose(BODY, STAND, "right", TARGET))
    lines = "".join(json.dumps({"t": i / 30, "user": 1, "joints": point,
                                "confidence": {n: 1.0 for n in point}}) + "\n" for i in range(45))
    done = subprocess.run([sys.executable, str(client), system.deploy["bus"]["connect"][0], system.ns,
                           "kinect_v2_camera"], input=lines, text=True, capture_output=True, timeout=30)
    assert done.returncode == 0, done.stderr
    got = pointings.get(timeout=10)
    assert got.arm == "right" and math.dist(got.target, TARGET) < 0.02
    assert system.stats("tracking")["rejected_total"] == 0


def test_outside_skeletons_reach_the_planner_as_pointings(system: System) -> None:
    """Tracking (bus driver) and the planner on one bus: a held point from the outside
    host, at the sensor's 30 Hz, moves the planner's belief to the pointed cell."""
    system.deploy["processes"]["tracking"] = {"driver": "bus", "frame": "kinect_v2_camera"}
    system.deploy["processes"]["planner"] = {"step_period": 0.4, "reachable_only": False}
    system.start("tracking")
    system.start("planner")
    system.open()
    beliefs = system.inbox(Belief)
    system.wait_alive("tracking")
    system.wait_alive("planner")
    cell = (int(TARGET[0] / (1.135 / 9)), int(TARGET[1] / (1.88 / 15)))
    point = kinect_v2(pointing_pose(BODY, STAND, "right", TARGET))
    stop = threading.Event()

    def sensor_host() -> None:
        i = 0
        while not stop.is_set():
            system.publish_raw("sensor/skeleton", frame(i / 30, point))
            i += 1
            stop.wait(1 / 30)  # the sensor's frame rate, not synchronisation

    host = threading.Thread(target=sensor_host, daemon=True)
    host.start()
    try:
        system.publish(TrialControl(cmd="start", trial=1, config="G", task="simple"))
        # Over ten times the uniform belief's 1/135, peaked at the pointed cell.
        belief = beliefs.get(lambda b: b.argmax == cell and b.p_max > 10 / 135, timeout=30)
    finally:
        stop.set()
        host.join(timeout=5)
    assert belief.argmax == cell
    assert system.stats("planner")["rejected_total"] == 0
