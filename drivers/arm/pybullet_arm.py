"""The `pybullet` arm driver: a simulated Baxter carrying a box over the table.

All pybullet calls happen on the driver's own thread, which runs one motion at a time:
IK (iterated and checked, see `sim.BaxterSim.solve_ik`), then quintic joint-space moves
within the velocity limits, stepped every `CONTROL_DT` of simulated time and paced to
`time_scale` x real time. The loop thread only reads an immutable snapshot of the arm.
`stop()` wakes the pacing wait, so a motion halts within one control step. `pause()` makes
the next control step wait (nothing is stepped, so the arm and the world hold still) until
`resume()` or `stop()`; the pacing clock is shifted by the time held.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pybullet as pb

from placemate.drivers.arm import PybulletArmConfig
from placemate.drivers.arm.clearance import Clearance
from placemate.drivers.arm.interface import Done, MotionResult, Recovered, Refused, Stopped
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.drivers.arm.motion import GRIPPER_S, joint_move_time, joint_waypoints
from placemate.drivers.arm.sim import PHYSICS_DT, BaxterSim, IKResult
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid

CONTROL_DT = PHYSICS_DT
START_TIMEOUT_S = 60.0
SETTLE_SPEED = 0.005
SETTLE_STEPS = 24
SETTLE_MAX_S = 2.0
OVER_TOLERANCE = 0.01
log = logging.getLogger("placemate.arm.pybullet")


@dataclass(frozen=True)
class Snapshot:
    joints: tuple[float, ...]
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    holding: bool
    gripper: float


class PybulletArm:
    def __init__(self, config: PybulletArmConfig, *, table: TableConfig, scene: SceneConfig,
                 geometry: ArmGeometry, clearance: Clearance | None = None) -> None:
        self.side = geometry.side
        self.config = config
        self.table = table
        self.geometry = geometry
        self.clearance = clearance
        self._jobs: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._stop = threading.Event()
        self._pause = threading.Condition()
        self._paused = False
        self._ready = threading.Event()
        self._failure: Exception | None = None
        self._sim: BaxterSim | None = None
        self._snapshot: Snapshot | None = None
        self._names: tuple[str, ...] = ()
        self._thread = threading.Thread(target=self._run, args=(table, scene), name="pybullet-arm",
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S):
            raise RuntimeError("the pybullet world did not come up in time")
        if self._failure is not None:
            raise RuntimeError(f"the pybullet world failed to start: {self._failure}") from self._failure

    # --- the driver thread ---

    def _run(self, table: TableConfig, scene: SceneConfig) -> None:
        try:
            sim = BaxterSim(table, scene, self.geometry, gui=self.config.gui)
            # The box never collides with the gripper: it opens before the arm moves off.
            for link in range(-1, pb.getNumJoints(sim.robot, physicsClientId=sim.client)):
                pb.setCollisionFilterPair(sim.robot, sim.box_id, link, -1, 0,
                                          physicsClientId=sim.client)
            self._sim = sim
            self._names = sim.names
            self._publish_snapshot()
        except Exception as e:  # handed to the constructor, which raises it
            self._failure = e
            self._ready.set()
            return
        self._ready.set()
        try:
            while True:
                job = self._jobs.get()
                if job is None:
                    break
                job()
        finally:
            sim.close()

    @property
    def sim(self) -> BaxterSim:
        assert self._sim is not None
        return self._sim

    def _publish_snapshot(self) -> None:
        sim = self.sim
        pos, orn = sim.endpoint()
        self._snapshot = Snapshot(tuple(float(a) for a in sim.arm_angles()), pos, orn,
                                  sim.holding, 0.0 if sim.holding else 100.0)

    def _submit(self, kind: str, body: Callable[[_Motion], MotionResult], on_done: Done) -> None:
        self._stop.clear()
        self._set_paused(False)  # a pause holds the running motion only, never the next one

        def job() -> None:
            motion = _Motion(self)
            try:
                result = body(motion)
            except Stopped:
                result = MotionResult(kind, False, "stopped", duration=motion.elapsed)
            except Refused as e:
                result = MotionResult(kind, False, str(e), duration=motion.elapsed)
            except Exception as e:  # a driver bug must not leave the arm busy for ever
                log.exception("%s failed", kind)
                result = MotionResult(kind, False, f"driver error: {e}", duration=motion.elapsed)
            q_min, q_max = motion.extremes()
            result = replace(result, duration=motion.elapsed, q_min=q_min, q_max=q_max)
            self._publish_snapshot()
            on_done(result)

        self._jobs.put(job)

    # --- motions (run on the driver thread) ---

    def _solve(self, xyz: tuple[float, float, float], seeds: list[np.ndarray]) -> IKResult:
        best: IKResult | None = None
        for seed in seeds:
            r = self.sim.solve_ik(xyz, seed=seed)
            if r.ok:
                return r
            if best is None or r.position_error < best.position_error:
                best = r
        assert best is not None
        return best

    def _seeds(self, xy: tuple[float, float], which: str) -> list[np.ndarray]:
        """The current pose, home, and the clearance map's solution for the nearest cell."""
        seeds = [self.sim.arm_angles(), self.sim.home_pose]
        if self.clearance is not None and self.clearance.valid.any():
            grid = Grid(self.table.size, self.table.grid)
            near = grid.nearest_valid(self.clearance.valid, grid.cell_of(xy))
            solutions = self.clearance.hover_q if which == "hover" else self.clearance.release_q
            seeds.append(solutions[near])
        return seeds

    def _reach(self, xyz: tuple[float, float, float], seeds: list[np.ndarray]) -> np.ndarray:
        r = self._solve(xyz, seeds)
        where = f"({xyz[0]:.3f}, {xyz[1]:.3f}, {xyz[2]:.3f})"
        if not r.ok:
            raise Refused(f"unreachable: the IK gets within {r.position_error * 1000:.0f} mm of {where}"
                          f" (needs {self.sim.ik_settings.tolerance * 1000:.0f} mm)")
        sim = self.sim
        before = sim.arm_angles()
        sim.set_arm(r.q)
        touching = sim.contacts()
        sim.set_arm(before)
        if touching:
            raise Refused(f"unsafe: at {where} the arm would touch {', '.join(touching)}")
        return r.q

    def _is_over(self, xy: tuple[float, float]) -> bool:
        pos, _ = self.sim.endpoint()
        hz = self.geometry.hover_point(xy)[2]
        return math.hypot(pos[0] - xy[0], pos[1] - xy[1]) <= OVER_TOLERANCE and abs(pos[2] - hz) <= OVER_TOLERANCE

    def _hover(self, m: _Motion, xy: tuple[float, float]) -> MotionResult:
        q = self._reach(self.geometry.hover_point(xy), self._seeds(xy, "hover"))
        m.move(q)
        return MotionResult("hover", True, target=xy)

    def _place(self, m: _Motion, xy: tuple[float, float]) -> MotionResult:
        sim = self.sim
        if not sim.holding:
            raise Refused("not holding an object; send home first")
        over = self._reach(self.geometry.hover_point(xy), self._seeds(xy, "hover"))
        down = self._reach(self.geometry.release_point(xy), [over, *self._seeds(xy, "release")])
        if not self._is_over(xy):
            m.move(over)
        m.move(down)
        sim.release_box()
        m.wait(GRIPPER_S)
        m.move(over)
        m.settle()
        pos, _ = sim.box_state()
        return MotionResult("place", True, target=xy, placed=(pos[0], pos[1]))

    def _home(self, m: _Motion) -> MotionResult:
        m.move(self.sim.home_pose)
        if not self.sim.holding:
            m.wait(GRIPPER_S)
            self.sim.take_box()
        return MotionResult("home", True)

    # --- the Arm interface (called from the process's loop thread) ---

    def joint_names(self) -> tuple[str, ...]:
        return self._names

    def joint_angles(self) -> dict[str, float]:
        snap = self._snapshot
        assert snap is not None
        return dict(zip(self._names, snap.joints, strict=True))

    def endpoint_pose(self) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        snap = self._snapshot
        assert snap is not None
        return snap.position, snap.orientation

    def holding(self) -> bool:
        snap = self._snapshot
        return snap is not None and snap.holding

    def gripper_position(self) -> float:
        snap = self._snapshot
        return 100.0 if snap is None else snap.gripper

    def hover(self, xy: tuple[float, float], on_done: Done) -> None:
        self._submit("hover", lambda m: self._hover(m, xy), on_done)

    def place(self, xy: tuple[float, float], on_done: Done) -> None:
        self._submit("place", lambda m: self._place(m, xy), on_done)

    def move_to_neutral(self, on_done: Done) -> None:
        self._submit("home", self._home, on_done)

    def stop(self) -> None:
        self._stop.set()
        self._set_paused(False)

    def pause(self) -> None:
        self._set_paused(True)

    def resume(self) -> None:
        self._set_paused(False)

    def _set_paused(self, paused: bool) -> None:
        with self._pause:
            self._paused = paused
            self._pause.notify_all()

    def fault(self) -> str | None:
        return None  # the simulation raises no reflexes; a refused target is not a fault

    def recover(self, on_done: Recovered) -> None:
        on_done("nothing to recover: the simulated Baxter has no faults")

    def close(self) -> None:
        self._stop.set()
        self._set_paused(False)
        self._jobs.put(None)
        self._thread.join(timeout=5.0)


class _Motion:
    """One command's execution: steps the world, paces it, watches for stop."""

    def __init__(self, arm: PybulletArm) -> None:
        self.arm = arm
        self.sim = arm.sim
        self.elapsed = 0.0
        self.wall_start = time.monotonic()
        self.q_min = self.sim.arm_angles()
        self.q_max = self.q_min.copy()

    def extremes(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return tuple(float(a) for a in self.q_min), tuple(float(a) for a in self.q_max)

    def _tick(self) -> None:
        """Advance simulated time by one control step and keep to time_scale."""
        if not self.sim.holding:
            self.sim.step()
        self.elapsed += CONTROL_DT
        self.arm._publish_snapshot()
        ahead = self.elapsed / self.arm.config.time_scale - (time.monotonic() - self.wall_start)
        if ahead > 0.002:
            self.arm._stop.wait(ahead)
        if self.arm._paused:
            self._hold()
        if self.arm._stop.is_set():
            raise Stopped

    def _hold(self) -> None:
        """Wait while paused (stop() and close() unpause); the time held is not motion time."""
        began = time.monotonic()
        arm = self.arm
        with arm._pause:
            while arm._paused and not arm._stop.is_set():
                arm._pause.wait()
        self.wall_start += time.monotonic() - began

    def move(self, q: np.ndarray) -> None:
        q0 = self.sim.arm_angles()
        duration = joint_move_time(q0, q, self.arm.config.joint_speed)
        for qk in joint_waypoints(q0, q, duration, CONTROL_DT):
            self.sim.set_arm(qk)
            self.q_min = np.minimum(self.q_min, qk)
            self.q_max = np.maximum(self.q_max, qk)
            self._tick()

    def wait(self, seconds: float) -> None:
        for _ in range(max(1, round(seconds / CONTROL_DT))):
            self._tick()

    def settle(self) -> None:
        """Step until the released box is at rest (or SETTLE_MAX_S of simulated time)."""
        calm = 0
        for _ in range(round(SETTLE_MAX_S / CONTROL_DT)):
            _, speed = self.sim.box_state()
            calm = calm + 1 if speed < SETTLE_SPEED else 0
            if calm >= SETTLE_STEPS:
                return
            self._tick()
