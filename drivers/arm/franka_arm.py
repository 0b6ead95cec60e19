"""The `franka` arm driver: a Franka FR3/Panda over libfranka's network protocol (franky).

The same arm interface as the pybullet Baxter. Every target is checked first against the
Franka's own model (`franka_model`: IK within the FR3's limits, no contact with the table
or the scene), so an unreachable or unsafe command is refused before the arm moves. Hover
and place are Cartesian motions of the tool point (gripper down) in the robot's base frame;
home is a joint motion to `HOME_Q`. franky limits every motion to `speed` x the arm's
published velocity, acceleration and jerk limits.

Motions run one at a time on the driver's thread; a state thread reads the robot's own
state at `STATE_HZ` for the arm process to publish. `pause()` stops the running motion
where it is (the robot brakes along its path) and `resume()` sends its remaining steps
again (every target is absolute, so a resumed motion ends where it would have).

A reflex or error on the arm (collision, joint limit, lost connection) ends the motion
with `fault: ...` and latches, as do errors the arm reports when the driver connects:
later motions are refused with the fault until the arm is recovered. Recovery happens
only when the operator asks (`placemate arm recover`, on the driver thread, between
motions): a link that no longer answers is connected again, then franky's automatic error
recovery runs if the arm reports errors.
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from placemate.drivers.arm import FrankaArmConfig
from placemate.drivers.arm.clearance import Clearance
from placemate.drivers.arm.franka_model import FR3_LOWER, FR3_UPPER, HOME_Q, TOOL_DOWN, FrankaModel, Mount
from placemate.drivers.arm.interface import Done, MotionResult, Recovered, Refused, Stopped
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.drivers.arm.motion import GRIPPER_S
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid

STATE_HZ = 50.0
POLL_S = 0.01
GRIPPER_SPEED = 0.05  # m/s, the Franka Hand's top finger speed
OVER_TOLERANCE = 0.01
MOTION_RETRIES = 2
log = logging.getLogger("placemate.arm.franka")


@dataclass(frozen=True)
class Snapshot:
    joints: tuple[float, ...]
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]


def import_franky() -> Any:
    try:
        import franky
    except ImportError as e:
        raise RuntimeError("the franka arm driver needs franky: pip install 'placemate[franka]' "
                           f"(franky-control) ({e})") from e
    return franky


def connect(hostname: str, timeout: float) -> tuple[Any, Any]:
    """franky's Robot and Gripper for `hostname`, retrying a refused connection (a simulator
    still starting) until `timeout`; a host that does not answer fails within `timeout`."""
    franky = import_franky()
    deadline = time.monotonic() + timeout
    result: dict[str, Any] = {}

    def attempt() -> None:
        try:
            robot = franky.Robot(hostname, realtime_config=franky.RealtimeConfig.Ignore)
            result["arm"] = (robot, franky.Gripper(hostname))
        except Exception as e:  # handed back to the caller below
            result["error"] = e

    while True:
        result.clear()
        # libfranka's own connect can block far longer than `timeout` on a silent host.
        t = threading.Thread(target=attempt, name="franka-connect", daemon=True)
        t.start()
        t.join(max(0.1, deadline - time.monotonic()))
        if "arm" in result:
            robot, gripper = result["arm"]
            return robot, gripper
        error = result.get("error")
        if time.monotonic() >= deadline or (error is not None and "refused" not in str(error).lower()):
            why = f"{error}" if error is not None else "no answer"
            raise RuntimeError(f"hostname {hostname!r}: cannot connect to the Franka within {timeout:g} s "
                               f"({why}); check the address, the network link and that FCI is enabled in Desk")
        time.sleep(0.2)


class FrankaArm:
    def __init__(self, config: FrankaArmConfig, *, table: TableConfig, scene: SceneConfig,
                 geometry: ArmGeometry, clearance: Clearance | None = None) -> None:
        self._franky = import_franky()
        self.side = geometry.side
        self.config = config
        self.table = table
        self.geometry = geometry
        self.clearance = clearance
        self.mount = Mount(config.mount, config.mount_yaw)
        self.model = FrankaModel(table, scene, self.mount)
        try:
            self.robot, self.gripper = connect(config.hostname, config.connect_timeout)
        except RuntimeError:
            self.model.close()
            raise
        self.robot.relative_dynamics_factor = config.speed
        self._fault: str | None = None  # what faulted the arm
        self._recovery_failed: str | None = None  # why the last recovery did not clear it
        # The state thread's readings against a reconnect swapping the robot under it.
        self._link = threading.Lock()
        if self.robot.has_errors:
            self._set_fault(f"the arm reported errors when connecting: {self.robot.state.current_errors}")
        self._holding = True  # the person hands the object over before the arm starts
        self._stop = threading.Event()
        self._pause = threading.Condition()
        self._paused = False
        self._closing = threading.Event()
        self._jobs: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._snapshot = self._read_state()
        self._range: tuple[np.ndarray, np.ndarray] | None = None  # joints covered by the running motion
        self._state_thread = threading.Thread(target=self._poll_state, name="franka-state", daemon=True)
        self._state_thread.start()
        self._thread = threading.Thread(target=self._run, name="franka-arm", daemon=True)
        self._thread.start()

    # --- the robot's state ---

    def _read_state(self) -> Snapshot:
        joints = tuple(float(a) for a in self.robot.current_joint_state.position)
        pose = self.robot.current_cartesian_state.pose.end_effector_pose
        t = pose.translation
        position = self.mount.to_table((float(t[0]), float(t[1]), float(t[2])))
        q = pose.quaternion
        orientation = self.mount.orientation_to_table((float(q[0]), float(q[1]), float(q[2]), float(q[3])))
        return Snapshot(joints, position, orientation)

    def _poll_state(self) -> None:
        while not self._closing.wait(1.0 / STATE_HZ):
            with self._link:
                try:
                    self._snapshot = snap = self._read_state()
                except Exception as e:  # the link is gone: the state keeps its last reading
                    self._set_fault(f"lost connection: {e}")
                    continue
            covered = self._range
            if covered is not None:
                np.minimum(covered[0], snap.joints, out=covered[0])
                np.maximum(covered[1], snap.joints, out=covered[1])

    def _set_fault(self, why: str) -> None:
        if self._fault is None:
            log.error("arm fault: %s (placemate arm recover clears it)", why)
            self._fault = why

    # --- the driver thread ---

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            job()

    def _submit(self, kind: str, body: Callable[[], MotionResult], on_done: Done) -> None:
        self._stop.clear()
        self._set_paused(False)

        def job() -> None:
            began = time.monotonic()
            joints = np.array(self._snapshot.joints)
            self._range = covered = (joints.copy(), joints.copy())
            try:
                if self._fault is not None:
                    raise Refused(f"arm fault: {self.fault()}; recover it with `placemate arm recover`")
                result = body()
            except Stopped:
                result = MotionResult(kind, False, "stopped")
            except Refused as e:
                result = MotionResult(kind, False, str(e))
            except self._franky.Exception as e:
                self._set_fault(f"{type(e).__name__}: {e}")
                result = MotionResult(kind, False, f"fault: {self._fault}")
            except Exception as e:  # a driver bug must not leave the arm busy for ever
                log.exception("%s failed", kind)
                result = MotionResult(kind, False, f"driver error: {e}")
            self._range = None
            q_min, q_max = (tuple(float(a) for a in q) for q in covered)
            on_done(MotionResult(result.kind, result.ok, result.error, result.target, result.placed,
                                 time.monotonic() - began, q_min, q_max))

        self._jobs.put(job)

    # --- motions (run on the driver thread) ---

    def _check(self, xyz: tuple[float, float, float], seeds: list[np.ndarray]) -> None:
        """Refuse a target the Franka cannot reach gripper-down or where it would touch something."""
        best = None
        for seed in seeds:
            r = self.model.solve_ik(xyz, seed=seed)
            if r.ok:
                touching = self.model.touching(r.q)
                self.model.set_arm(self.model.home_q)
                if touching:
                    raise Refused(f"unsafe: at ({xyz[0]:.3f}, {xyz[1]:.3f}, {xyz[2]:.3f}) the arm would "
                                  f"touch {', '.join(touching)}")
                return
            if best is None or r.position_error < best.position_error:
                best = r
        assert best is not None
        raise Refused(f"unreachable: the IK gets within {best.position_error * 1000:.0f} mm of "
                      f"({xyz[0]:.3f}, {xyz[1]:.3f}, {xyz[2]:.3f}) (needs {self.model.ik.tolerance * 1000:.0f} mm)")

    def _seeds(self, xy: tuple[float, float], which: str) -> list[np.ndarray]:
        seeds = [np.clip(np.array(self._snapshot.joints), FR3_LOWER, FR3_UPPER), self.model.home_q]
        if self.clearance is not None and self.clearance.valid.any():
            grid = Grid(self.table.size, self.table.grid)
            near = grid.nearest_valid(self.clearance.valid, grid.cell_of(xy))
            seeds.append((self.clearance.hover_q if which == "hover" else self.clearance.release_q)[near])
        return seeds

    def _cartesian(self, xyz: tuple[float, float, float]) -> Any:
        f = self._franky
        return f.CartesianMotion(f.Affine(list(self.mount.to_base(xyz)), list(TOOL_DOWN)),
                                 f.ReferenceType.Absolute)

    def _run_motion(self, make: Callable[[], Any]) -> None:
        """Run one motion to its end, braking on stop() or pause() (then sent again on resume)."""
        failures = 0
        while True:
            self._wait_unpaused()
            try:
                self.robot.move(make(), asynchronous=True)
                while not self.robot.join_motion(POLL_S):
                    if self._stop.is_set() or self._paused:
                        self._brake()
                        break
                else:
                    return
            except self._franky.Exception:
                raise  # the arm's own error: a fault
            except RuntimeError as e:
                # franky's trajectory generator can fail to plan from the state it reads (seen
                # on an overloaded machine); the arm reports nothing, so plan again from here.
                failures += 1
                if failures > MOTION_RETRIES:
                    raise Refused(f"motion error: {e}") from e
                log.warning("motion planning failed (%s); planning again from the current state", e)

    def _brake(self) -> None:
        self.robot.stop()
        # The motion franky preempted reports being stopped: that was the point.
        with contextlib.suppress(self._franky.ControlException):
            self.robot.join_motion()
        self._wait_unpaused()

    def _wait_unpaused(self) -> None:
        with self._pause:
            while self._paused and not self._stop.is_set():
                self._pause.wait()
        if self._stop.is_set():
            raise Stopped

    def _is_over(self, xy: tuple[float, float]) -> bool:
        pos = self._snapshot.position
        hz = self.geometry.hover_point(xy)[2]
        return math.hypot(pos[0] - xy[0], pos[1] - xy[1]) <= OVER_TOLERANCE and abs(pos[2] - hz) <= OVER_TOLERANCE

    def _hover(self, xy: tuple[float, float]) -> MotionResult:
        over = self.geometry.hover_point(xy)
        self._check(over, self._seeds(xy, "hover"))
        self._run_motion(lambda: self._cartesian(over))
        return MotionResult("hover", True, target=xy)

    def _place(self, xy: tuple[float, float]) -> MotionResult:
        if not self._holding:
            raise Refused("not holding an object; send home first")
        over, down = self.geometry.hover_point(xy), self.geometry.release_point(xy)
        self._check(over, self._seeds(xy, "hover"))
        self._check(down, self._seeds(xy, "release"))
        if not self._is_over(xy):
            self._run_motion(lambda: self._cartesian(over))
        self._run_motion(lambda: self._cartesian(down))
        # Where the object is let go, from the robot's own reading of its tool point.
        self._snapshot = self._read_state()
        placed = self._snapshot.position
        self._release()
        self._run_motion(lambda: self._cartesian(over))
        return MotionResult("place", True, target=xy, placed=(placed[0], placed[1]))

    def _release(self) -> None:
        if not self.gripper.move(self.gripper.max_width, GRIPPER_SPEED):
            raise Refused("the gripper did not open")
        self._holding = False

    def _home(self) -> MotionResult:
        f = self._franky
        self._run_motion(lambda: f.JointWaypointMotion([f.JointWaypoint(list(HOME_Q))]))
        if not self._holding:
            # The person hands a new object over: close on it.
            if self._stop.wait(GRIPPER_S):
                raise Stopped
            self.gripper.move(self.geometry.box_size, GRIPPER_SPEED)
            self._holding = True
        return MotionResult("home", True)

    # --- recovery (on the driver thread, between motions) ---

    def _recover(self) -> str:
        """Clear the fault: connect again if the link does not answer, then run franky's
        automatic error recovery if the arm reports errors. What was done, in words."""
        was = self._fault
        steps = []
        try:
            with self._link:
                if not self._answers():
                    self._reconnect()
                    steps.append("connected again")
                if self.robot.has_errors:
                    if not self.robot.recover_from_errors():
                        raise RuntimeError("franky's automatic error recovery did not clear the arm's errors "
                                           "(it may need a manual recovery in Desk)")
                    steps.append("ran the automatic error recovery")
                self._snapshot = self._read_state()
        except Exception as e:  # reported in the state and the log; the fault stays
            why = f"{type(e).__name__}: {e}"
            if self._fault is None:
                self._set_fault(why)
            else:
                self._recovery_failed = why
            return f"recovery failed: {why}"
        self._fault = self._recovery_failed = None
        if was is None and not steps:
            return "nothing to recover: the arm reports no fault and no errors"
        return f"recovered from {was or 'the errors the arm reported'}: {', '.join(steps) or 'nothing left to clear'}"

    def _answers(self) -> bool:
        """Whether the link reads the robot's state (a broken one raises)."""
        try:
            self.robot.state  # noqa: B018 (one reading over the link)
        except Exception:
            return False
        return True

    def _reconnect(self) -> None:
        # Drop the old link first: the arm and its gripper take one client each.
        self.robot = self.gripper = None
        robot, gripper = connect(self.config.hostname, self.config.connect_timeout)
        robot.relative_dynamics_factor = self.config.speed
        self.robot, self.gripper = robot, gripper

    # --- the Arm interface (called from the process's loop thread) ---

    def fault(self) -> str | None:
        if self._fault is None or self._recovery_failed is None:
            return self._fault
        return f"{self._fault}; recovery failed: {self._recovery_failed}"

    def recover(self, on_done: Recovered) -> None:
        self._jobs.put(lambda: on_done(self._recover()))

    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"fr3_joint{i}" for i in range(1, 8))

    def joint_angles(self) -> dict[str, float]:
        return dict(zip(self.joint_names(), self._snapshot.joints, strict=True))

    def endpoint_pose(self) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        return self._snapshot.position, self._snapshot.orientation

    def holding(self) -> bool:
        return self._holding

    def gripper_position(self) -> float:
        return 0.0 if self._holding else 100.0

    def hover(self, xy: tuple[float, float], on_done: Done) -> None:
        self._submit("hover", lambda: self._hover(xy), on_done)

    def place(self, xy: tuple[float, float], on_done: Done) -> None:
        self._submit("place", lambda: self._place(xy), on_done)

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

    def close(self) -> None:
        self.stop()
        self._closing.set()
        self._jobs.put(None)
        self._thread.join(timeout=5.0)
        self._state_thread.join(timeout=2.0)
        self.model.close()
