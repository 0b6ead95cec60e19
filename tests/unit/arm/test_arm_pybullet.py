"""The pybullet driver: hover then place over valid cells puts the box down where asked,
the joints stay within their limits, and stop halts a running motion promptly."""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.arm import PybulletArmConfig, make_arm
from placemate.drivers.arm.clearance import Clearance, compute_clearance
from placemate.drivers.arm.interface import Arm, MotionResult
from placemate.drivers.arm.kinematics import LOWER, UPPER, ArmGeometry
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid

pytestmark = pytest.mark.timeout(60)
TABLE, SCENE, GEOMETRY = TableConfig(), SceneConfig(), ArmGeometry()
GRID = Grid(TABLE.size, TABLE.grid)


@pytest.fixture(scope="module")
def clearance() -> Clearance:
    return compute_clearance(TABLE, SCENE, GEOMETRY)


def open_arm(clearance: Clearance, time_scale: float) -> Arm:
    return make_arm(PybulletArmConfig(time_scale=time_scale), table=TABLE, scene=SCENE,
                    geometry=GEOMETRY, run_dir=Path("."), clearance=clearance)


@pytest.fixture
def fast_arm(clearance: Clearance) -> Iterator[Arm]:
    arm = open_arm(clearance, 1e6)
    yield arm
    arm.close()


class Results:
    def __init__(self) -> None:
        self.q: queue.Queue[tuple[float, MotionResult]] = queue.Queue()

    def __call__(self, result: MotionResult) -> None:
        self.q.put((time.monotonic(), result))

    def next(self, timeout: float = 20.0) -> tuple[float, MotionResult]:
        return self.q.get(timeout=timeout)


def within_limits(r: MotionResult) -> bool:
    return bool(np.all(np.array(r.q_min) >= LOWER - 1e-9) and np.all(np.array(r.q_max) <= UPPER + 1e-9))


def test_hover_then_place_puts_the_box_within_2cm(fast_arm: Arm, clearance: Clearance) -> None:
    done = Results()
    cells = [(int(c[0]), int(c[1])) for c in np.argwhere(clearance.valid)]
    rng = np.random.default_rng(7)
    picked = [cells[i] for i in rng.choice(len(cells), size=4, replace=False)]
    for cell in picked:
        xy = GRID.center(cell)
        fast_arm.hover(xy, done)
        _, hovered = done.next()
        assert hovered.ok, hovered.error
        assert within_limits(hovered)
        ee, _ = fast_arm.endpoint_pose()
        assert math.dist(ee, GEOMETRY.hover_point(xy)) <= 0.01
        fast_arm.place(xy, done)
        _, placed = done.next()
        assert placed.ok, placed.error
        assert within_limits(placed)
        assert placed.placed is not None
        error = math.dist(placed.placed, xy)
        print(f"\ncell {cell}: placed {error * 100:.2f} cm from {xy}")
        assert error <= 0.02
        assert not fast_arm.holding()
        # Without an object the arm cannot place again; home hands it a new one.
        fast_arm.place(xy, done)
        _, refused = done.next()
        assert not refused.ok and "not holding" in (refused.error or "")
        fast_arm.move_to_neutral(done)
        _, home = done.next()
        assert home.ok and fast_arm.holding()


def test_unreachable_and_unsafe_targets_are_refused(fast_arm: Arm) -> None:
    done = Results()
    before = fast_arm.joint_angles()
    fast_arm.hover((1.1, 0.05), done)
    _, r = done.next()
    assert not r.ok and "unreachable" in (r.error or "")
    assert fast_arm.joint_angles() == before
    cup = next(o.xy for o in SCENE.objects if o.name == "cup")
    fast_arm.place(cup, done)
    _, r = done.next()
    assert not r.ok and "cup" in (r.error or "")
    assert fast_arm.holding()


@pytest.mark.timeout(30)
def test_stop_halts_a_running_motion_within_100ms(clearance: Clearance) -> None:
    arm = open_arm(clearance, 1.0)
    try:
        done = Results()
        start = arm.joint_angles()
        far = GRID.center((3, 7))
        arm.hover(far, done)
        with pytest.raises(queue.Empty):  # a 1-2 s motion at real time: still running
            done.next(timeout=0.3)
        moved = max(abs(a - start[k]) for k, a in arm.joint_angles().items())
        assert moved > 0.005  # and really moving
        stopped_at = time.monotonic()
        arm.stop()
        when, r = done.next()
        assert not r.ok and r.error == "stopped"
        print(f"\nstop took {(when - stopped_at) * 1000:.1f} ms")
        assert when - stopped_at < 0.1
        here = arm.endpoint_pose()[0]
        assert math.dist(here, GEOMETRY.hover_point(far)) > 0.02  # it did not finish
        # And it is ready for the next motion.
        arm.move_to_neutral(done)
        _, home = done.next()
        assert home.ok
    finally:
        arm.close()


def test_motions_are_paced_to_time_scale(clearance: Clearance) -> None:
    scale = 20.0
    arm = open_arm(clearance, scale)
    try:
        done = Results()
        started = time.monotonic()
        arm.hover(GRID.center((2, 7)), done)
        finished, r = done.next()
        assert r.ok and r.duration > 0.5
        # Never faster than time_scale x real time (slower only if the machine is busy).
        assert finished - started >= r.duration / scale * 0.95
    finally:
        arm.close()


def test_gui_without_a_display_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="needs a display"):
        make_arm(PybulletArmConfig(gui=True), table=TABLE, scene=SCENE, geometry=GEOMETRY,
                 run_dir=Path("."))
