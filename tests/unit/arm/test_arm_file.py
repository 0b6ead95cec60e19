"""The file driver: one JSON line per command, its duration from the motion model, done
reported after the simulated duration (scaled)."""

from __future__ import annotations

import queue
import time
from pathlib import Path

import pytest

from placemate.drivers.arm import FileArmConfig, make_arm
from placemate.drivers.arm.file_arm import read_log
from placemate.drivers.arm.interface import MotionResult
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.drivers.arm.motion import motion_time
from placemate.runtime.config import SceneConfig, TableConfig

pytestmark = pytest.mark.timeout(30)
GEOMETRY = ArmGeometry()


def test_one_line_per_command_with_the_model_duration(tmp_path: Path) -> None:
    scale = 20.0
    arm = make_arm(FileArmConfig(time_scale=scale), table=TableConfig(), scene=SceneConfig(),
                   geometry=GEOMETRY, run_dir=tmp_path)
    done: queue.Queue[tuple[float, MotionResult]] = queue.Queue()

    def on_done(r: MotionResult) -> None:
        done.put((time.monotonic(), r))

    a, b = (0.2, 1.2), (0.35, 0.8)
    expected = []
    position = GEOMETRY.home_point
    try:
        for kind, xy in (("hover", a), ("place", a), ("home", None), ("hover", b)):
            end = GEOMETRY.home_point if xy is None else GEOMETRY.hover_point(xy)
            model = motion_time(kind, position, end)
            started = time.monotonic()
            if kind == "hover":
                arm.hover(xy, on_done)  # type: ignore[arg-type]
            elif kind == "place":
                arm.place(xy, on_done)  # type: ignore[arg-type]
            else:
                arm.move_to_neutral(on_done)
            finished, result = done.get(timeout=10)
            assert result.ok and result.duration == pytest.approx(model)
            # Reported done after the simulated duration at time_scale.
            assert finished - started >= model / scale * 0.95
            expected.append((kind, model))
            position = end
            if kind == "place":
                assert result.placed == xy and not arm.holding()
            if kind == "home":
                assert arm.holding()
        assert arm.endpoint_pose()[0] == pytest.approx(GEOMETRY.hover_point(b))
    finally:
        arm.close()
    records = read_log(tmp_path / "arm-commands.jsonl")
    assert [(r["kind"], r["duration"]) for r in records] == [
        (k, pytest.approx(d)) for k, d in expected]
    assert records[0]["xy"] == list(a) and records[2]["xy"] is None
    assert [r["n"] for r in records] == list(range(len(records)))


def test_stop_interrupts_and_is_logged(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    arm = make_arm(FileArmConfig(path=str(log), time_scale=1.0), table=TableConfig(),
                   scene=SceneConfig(), geometry=GEOMETRY, run_dir=tmp_path / "unused")
    done: queue.Queue[MotionResult] = queue.Queue()
    try:
        arm.hover((0.4, 0.6), done.put)
        with pytest.raises(queue.Empty):
            done.get(timeout=0.2)  # a multi-second motion at real time: still running
        arm.stop()
        r = done.get(timeout=0.1)
        assert not r.ok and r.error == "stopped"
        here = arm.endpoint_pose()[0]
        assert here != pytest.approx(GEOMETRY.home_point)
        assert here != pytest.approx(GEOMETRY.hover_point((0.4, 0.6)))
        arm.place((0.4, 0.6), done.put)
    finally:
        arm.close()
    kinds = [r["kind"] for r in read_log(log)]
    assert kinds == ["hover", "stop", "place"]
    assert read_log(log)[1]["interrupted"] == "hover"


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="time_scale"):
        FileArmConfig(time_scale=0)
    with pytest.raises(ValueError, match="joint_speed"):
        FileArmConfig(joint_speed=1.5)
    with pytest.raises(ValueError, match="path"):
        FileArmConfig(path="")
