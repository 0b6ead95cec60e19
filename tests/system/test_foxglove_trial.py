"""The robot in Foxglove: a trial of deploy/sim.toml with the viz process on, watched live
by a WebSocket client speaking the Foxglove protocol and recorded by `placemate record`;
both read back with the schemas' own protobuf descriptors. And `export --foxglove` of the
bundled recording."""

from __future__ import annotations

import bisect
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from placemate.app.trials import make_jobs, run_trials
from placemate.runtime.config import load_deploy
from placemate.runtime.messages import Belief, Pointing
from tests.support.foxglove import (
    FoxgloveClient,
    check_recording,
    decoded_channels,
    grid_cells,
)
from tests.support.harness import REPO, System, robot_deploy

pytestmark = pytest.mark.timeout(240)

CLI = [sys.executable, "-m", "placemate.app.cli"]
LAYOUT = REPO / "docs" / "foxglove-layout.json"
def test_a_trial_watched_live_and_recorded_in_foxglove(system: System, tmp_path: Path) -> None:
    system.deploy.update(robot_deploy(viz={"port": 0}))
    system.up()
    system.open()
    deploy = load_deploy(system.path)
    for name in deploy.processes:
        system.wait_alive(name, timeout=90)
    mcap = tmp_path / "trial.mcap"
    recorder = subprocess.Popen([*CLI, "record", str(mcap), "--deploy", str(system.path)], cwd=REPO,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
    viewer = FoxgloveClient((system.run_dir / "viz.url").read_text().strip())
    try:
        assert recorder.stderr is not None
        assert recorder.stderr.readline().startswith("recording ")  # subscribed: the trial may start
        beliefs = system.inbox(Belief)
        pointings = system.inbox(Pointing)
        viewer.subscribe(["/belief", "/scene"])
        person = "p_point=1.0,point_sigma=0.04"
        (outcome,) = run_trials(system.client, make_jobs(deploy, ["G-HF"], [("simple", 1)], 3, person=person),
                                timeout_s=90)
        assert outcome.placed, outcome
        viewer.wait(lambda: len(viewer.messages.get("/belief", [])) >= 3)
        os.killpg(recorder.pid, signal.SIGTERM)
        assert recorder.wait(timeout=30) == 0, recorder.stderr.read()
        assert "Foxglove channels" in recorder.stderr.read()
    finally:
        viewer.close()
        if recorder.poll() is None:
            os.killpg(recorder.pid, signal.SIGKILL)
    # live: the grids and rays the viewer decoded are the bus's beliefs and pointings
    on_bus = sorted((h.stamp, np.frombuffer(b.probs, dtype="<f4").reshape(b.shape)) for b, h in beliefs.items)

    def bus_belief(grid: Any) -> np.ndarray | None:
        """The bus belief with the grid's stamp (to the microsecond), if the test saw it."""
        t = grid.timestamp.ToNanoseconds() / 1e9
        i = min(bisect.bisect_left([s for s, _ in on_bus], t), len(on_bus) - 1)
        near = [c for c in on_bus[max(0, i - 1):i + 1] if abs(c[0] - t) < 1e-6]
        return near[0][1] if near else None

    live_grids = viewer.messages["/belief"]
    known = [bus_belief(g) is not None for g in live_grids]
    assert True in known
    for g in live_grids[known.index(True):]:  # from when both were subscribed: every grid
        cells = bus_belief(g)
        assert cells is not None and np.array_equal(grid_cells(g), cells)
    targets = {tuple(round(v, 6) for v in p.target) for p, _ in pointings.items}
    rays = [e for u in viewer.messages["/scene"] for e in u.entities if e.id == "pointing"]
    assert rays and all((round(e.lines[0].points[-1].x, 6), round(e.lines[0].points[-1].y, 6)) in targets
                        for e in rays)
    # recorded: every channel decodes and agrees with the msgpack channels beside it
    channels = check_recording(mcap)
    assert {"/belief", "/arm/joints", "/arm/ee", "/face", "/json/planner/belief", "/json/trial/event"} <= set(channels)
    assert any(e.id == "pointing" for _, u in channels["/scene"] for e in u.entities)
    # (the recorder stops when the test has seen the placement: it may not have it yet)
    assert any(line.message.startswith("trial 1 started at step 0") for _, line in channels["/log"])
    assert all(img.format == "jpeg" and img.data[:2] == b"\xff\xd8" for _, img in channels["/face"])
    layout = json.loads(LAYOUT.read_text())
    assert layout_topics(layout) <= set(channels)


def layout_topics(node: Any) -> set[str]:
    """The topics a layout file names (3-D topics, image topic, log topic, plot paths)."""
    found: set[str] = set()
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "topics" and isinstance(v, dict):
                found |= set(v)
            elif k in ("imageTopic", "topicToRender") and isinstance(v, str):
                found.add(v)
            elif k == "value" and isinstance(v, str) and v.startswith("/"):
                found.add(v.split(".")[0])
            else:
                found |= layout_topics(v)
    elif isinstance(node, list):
        for v in node:
            found |= layout_topics(v)
    return found


def test_export_foxglove_of_the_bundled_recording(tmp_path: Path) -> None:
    out = tmp_path / "person-foxglove.mcap"
    done = subprocess.run([*CLI, "export", str(REPO / "deploy" / "recordings" / "person.mcap"), str(out),
                           "--foxglove"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    channels = check_recording(out)
    original = decoded_channels(REPO / "deploy" / "recordings" / "person.mcap")
    for topic in ("kinect/skeleton", "speech/utterance"):  # the msgpack channels, byte for byte
        assert channels[topic] == original[topic]
    skeletons = [e for _, u in channels["/scene"] for e in u.entities if e.id == "skeleton"]
    assert len(skeletons) == len(original["kinect/skeleton"]) and all(e.frame_id == "kinect" for e in skeletons)
    heard = [line.message for _, line in channels["/log"]]
    assert len(heard) == len(original["speech/utterance"]) and all(h.startswith("heard ") for h in heard)
