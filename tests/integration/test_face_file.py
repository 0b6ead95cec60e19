"""The face process with the file driver on a real bus: one MP4 frame per belief."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from placemate.runtime.messages import Belief, TrialControl
from tests.support.beliefs import belief_msg, hottest_box, inside, peaked
from tests.support.harness import System

pytestmark = pytest.mark.timeout(90)


def wait_lines(path: Path, count: int, timeout: float) -> list[dict[str, object]]:
    """The JSON lines of a file once it has `count` of them (polled until a deadline)."""
    deadline = time.monotonic() + timeout
    while True:
        lines = path.read_text().splitlines() if path.exists() else []
        if len(lines) >= count:
            return [json.loads(line) for line in lines]
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path} has {len(lines)} of {count} lines after {timeout} s")
        time.sleep(0.02)


def frames_in(video: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened(), f"{video} does not open as a video"
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames


def test_the_file_driver_writes_a_playable_mp4_with_a_frame_per_belief(system: System, tmp_path: Path) -> None:
    video = tmp_path / "out" / "session.mp4"
    system.deploy["processes"]["face"] = {"driver": "file", "path": str(video), "fps": 5.0}
    system.deploy["processes"]["face"]["planner_sources"] = ["test"]  # the test plays the planner
    proc = system.start("face")
    system.open()
    system.wait_alive("face")
    system.publish(TrialControl("start", 7, "GYR-HF", "simple"))
    cells = [(ix, (ix * 5) % 15) for ix in range(9)] + [(4, 7)] * 3
    for step, cell in enumerate(cells):
        system.publish(belief_msg(peaked((9, 15), cell, 0.2 + 0.06 * step), trial=7, step=step))
    index = wait_lines(video.with_suffix(".jsonl"), len(cells), timeout=30)
    assert [line["step"] for line in index] == list(range(len(cells)))
    assert all(line["trial"] == 7 and line["config"] == "GYR-HF" for line in index)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=15) == 0, system.log_tail("face")
    frames = frames_in(video)
    assert len(frames) == len(cells)
    assert frames[0].shape == (600, 1024, 3)
    # The picture follows the beliefs: the hottest cell moved between the first frames.
    assert not np.array_equal(frames[0], frames[1])


def test_a_bad_belief_is_counted_and_no_frame_is_written(system: System, tmp_path: Path) -> None:
    video = tmp_path / "v.mp4"
    system.deploy["processes"]["face"] = {"driver": "file", "path": str(video)}
    system.deploy["processes"]["face"]["planner_sources"] = ["test"]  # the test plays the planner
    system.start("face")
    system.open()
    system.wait_alive("face")
    good = belief_msg(peaked((9, 15), (1, 1)))
    nan = np.full(135, np.nan, dtype="<f4").tobytes()
    system.publish(Belief(**{**good.__dict__, "probs": nan}))
    system.publish(good)
    wait_lines(video.with_suffix(".jsonl"), 1, timeout=30)
    stats = system.stats("face")
    assert stats["rejected_total"] == 1
    assert any("planner/belief" in k for k in stats["rejected"])
    assert len(video.with_suffix(".jsonl").read_text().splitlines()) == 1


def test_a_bad_driver_field_is_a_configuration_error(system: System, tmp_path: Path) -> None:
    system.deploy["processes"]["face"] = {"driver": "file", "format": "gif"}
    system.deploy["processes"]["face"]["planner_sources"] = ["test"]  # the test plays the planner
    proc = system.start("face")
    assert proc.wait(timeout=30) == 2
    log = system.log_tail("face")
    assert "format" in log and "mp4" in log


def test_png_frames_follow_the_trials_configuration(system: System, tmp_path: Path) -> None:
    from placemate.faces.draw import BACKGROUND
    from placemate.processes.face.compose import FACE_PANEL_W

    folder = tmp_path / "frames"
    system.deploy["processes"]["face"] = {"driver": "file", "format": "png", "path": str(folder)}
    system.deploy["processes"]["face"]["planner_sources"] = ["test"]  # the test plays the planner
    system.start("face")
    system.open()
    system.wait_alive("face")
    system.publish(TrialControl("start", 1, "GY-H", "simple"))
    system.publish(belief_msg(peaked((9, 15), (3, 3)), trial=1, step=0))
    system.publish(TrialControl("start", 2, "GYR-HF", "complex"))
    system.publish(belief_msg(peaked((9, 15), (3, 3)), trial=2, step=0))
    system.publish(TrialControl("start", 3, "GYR", "simple"))
    system.publish(belief_msg(peaked((9, 15), (3, 3)), trial=3, step=0))
    index = wait_lines(folder / "index.jsonl", 3, timeout=30)
    assert [(line["trial"], line["mode"]) for line in index] == [(1, "H"), (2, "HF"), (3, "none")]
    shots = []
    for i in range(3):
        shot = cv2.imread(str(folder / f"frame_{i:06d}.png"))
        assert shot is not None and shot.shape == (600, 1024, 3)
        shots.append(shot)
    has_face = [tuple(s[5, FACE_PANEL_W // 2]) == BACKGROUND for s in shots]
    assert has_face == [False, True, True]
    heat = [int((s[:, :, 2].astype(int) - s[:, :, 1].astype(int)).max()) for s in shots]
    assert heat[0] > 100 and heat[1] > 100 and heat[2] < 60  # no heat map without -H


def test_a_placement_is_recorded_with_the_pleased_face(system: System, tmp_path: Path) -> None:
    from placemate.faces.library import Face, FaceLibrary
    from placemate.processes.face.compose import CAPTION_H, FACE_PANEL_W, SCREEN
    from placemate.runtime.messages import TrialEvent

    folder = tmp_path / "frames"
    system.deploy["processes"]["face"] = {"driver": "file", "format": "png", "path": str(folder),
                                          "transition_s": 0.0}
    system.deploy["processes"]["face"]["planner_sources"] = ["test"]  # the test plays the planner
    system.start("face")
    system.open()
    system.wait_alive("face")
    system.publish(TrialControl("start", 1, "GYR-HF", "simple"))
    system.publish(belief_msg(peaked((9, 15), (3, 3), 0.95), trial=1, step=0))
    system.publish(TrialEvent(1, "placed", 1, (0.44, 0.44), 3.0))
    index = wait_lines(folder / "index.jsonl", 2, timeout=30)
    assert [line["placed"] for line in index] == [False, True]
    shot = cv2.imread(str(folder / "frame_000001.png"))
    assert shot is not None
    pleased = FaceLibrary((FACE_PANEL_W, SCREEN[1] - CAPTION_H)).frame(Face("pleased"))
    assert np.array_equal(shot[: SCREEN[1] - CAPTION_H, :FACE_PANEL_W], pleased)


def test_a_new_scene_redraws_the_table(system: System, tmp_path: Path) -> None:
    from placemate.processes.face.compose import SCREEN, Composer
    from placemate.processes.face.heatmap import OBJECT
    from placemate.processes.face.state import DisplayState
    from placemate.runtime.messages import Scene, SceneObject

    folder = tmp_path / "frames"
    system.deploy["processes"]["face"] = {"driver": "file", "format": "png", "path": str(folder),
                                          "initial": "H"}
    system.deploy["processes"]["face"]["planner_sources"] = ["test"]  # the test plays the planner
    system.start("face")
    system.open()
    system.wait_alive("face")
    new = Scene((1.0, 2.0), (18, 30), (SceneObject("plate", (0.9, 0.2)),), "mug")
    system.publish(new)
    system.publish(belief_msg(peaked((18, 30), (17, 0)), trial=1, step=0))
    wait_lines(folder / "index.jsonl", 1, timeout=30)
    shot = cv2.imread(str(folder / "frame_000000.png"))
    assert shot is not None
    composer = Composer()
    hm = composer.heat_map(DisplayState(new, mode="H"), SCREEN[0])
    x, y = hm.to_px((0.9, 0.2))
    assert tuple(shot[y, x]) == OBJECT
    assert inside(hottest_box(shot), hm.cell_rect((17, 0)))
