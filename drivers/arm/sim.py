"""The simulated world in pybullet: the table, the scene's objects, Baxter, the held box.

The world frame is the table frame (docs/architecture.md, Frames); the robot's base stands at
`ArmGeometry.base`. The arm is moved kinematically (joint states are set along the
trajectory); only the released box is simulated dynamically. Shared by the pybullet
driver and the clearance map so both mean the same thing by "reachable".
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from placemate.drivers.arm.kinematics import LOWER, MIRROR, NEUTRAL, TUCKED, UPPER, ArmGeometry, joint_names
from placemate.drivers.arm.urdf import baxter_urdf
from placemate.runtime.config import SceneConfig, TableConfig

TABLE_THICKNESS = 0.04
PHYSICS_DT = 1.0 / 240.0
BOX_MASS = 0.1
# Primitive stand-ins for the scene's objects: (shape, radius or half-extents, height).
OBJECT_SHAPES: dict[str, tuple[str, tuple[float, ...], float]] = {
    "bowl": ("cylinder", (0.08,), 0.06),
    "cup": ("cylinder", (0.04,), 0.10),
    "fork": ("box", (0.09, 0.012), 0.01),
    "spoon": ("box", (0.09, 0.02), 0.015),
}
DEFAULT_SHAPE: tuple[str, tuple[float, ...], float] = ("cylinder", (0.04,), 0.08)
# The gripper's turn about the vertical: the one yaw that reaches every reachable cell of
# the default scene from any seed (measured; see docs/arm.md).
GRIPPER_YAW = -math.pi / 2


@dataclass(frozen=True)
class IKSettings:
    """Settings for pybullet's damped IK, iterated (set the joints, solve again) and checked."""

    tolerance: float = 0.005
    orientation_tolerance: float = 0.05
    rounds: int = 10
    iterations: int = 100
    residual: float = 1e-5
    damping: float = 0.1
    yaw: float = GRIPPER_YAW


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray
    position_error: float
    orientation_error: float
    ok: bool


DOWN = pb.getQuaternionFromEuler((math.pi, 0.0, 0.0))


def down_orientation(yaw: float) -> tuple[float, float, float, float]:
    """The gripper pointing straight down, its fingers turned by yaw about the vertical."""
    q = pb.getQuaternionFromEuler((math.pi, 0.0, yaw))
    return (q[0], q[1], q[2], q[3])


class BaxterSim:
    """One pybullet client holding the whole scene."""

    def __init__(self, table: TableConfig, scene: SceneConfig, geometry: ArmGeometry, *,
                 gui: bool = False, ik: IKSettings | None = None) -> None:
        self.table = table
        self.scene = scene
        self.geometry = geometry
        self.ik_settings = ik or IKSettings()
        if gui and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # pybullet would exit the whole process ("cannot connect to X server").
            raise RuntimeError("gui = true needs a display (DISPLAY is not set); use gui = false")
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet could not connect (GUI already open in this process?)")
        c = self.client
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(PHYSICS_DT, physicsClientId=c)
        self.table_id = self._table()
        self.object_ids = {o.name: self._object(o.name, o.xy) for o in scene.objects}
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "baxter.urdf"
            path.write_text(baxter_urdf())
            self.robot = pb.loadURDF(str(path), basePosition=geometry.base, useFixedBase=True,
                                     flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        by_joint = {}
        by_link = {}
        self.movable: list[int] = []
        for i in range(pb.getNumJoints(self.robot, physicsClientId=c)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=c)
            by_joint[info[1].decode()] = i
            by_link[info[12].decode()] = i
            if info[2] != pb.JOINT_FIXED:
                self.movable.append(i)
        side = geometry.side
        other = "right" if side == "left" else "left"
        self.names = joint_names(side)
        self.arm_joints = [by_joint[n] for n in self.names]
        self.other_joints = [by_joint[n] for n in joint_names(other)]
        self.ee_link = by_link[f"{side}_gripper"]
        # Positions of the arm's joints within the list IK returns (one per movable joint).
        self.ik_slots = [self.movable.index(j) for j in self.arm_joints]
        park = np.array(TUCKED) * (np.array(MIRROR) if other == "right" else 1.0)
        for j, q in zip(self.other_joints, park, strict=True):
            pb.resetJointState(self.robot, j, float(q), physicsClientId=c)
        self._lower = np.zeros(len(self.movable))
        self._upper = np.zeros(len(self.movable))
        for k, j in enumerate(self.movable):
            info = pb.getJointInfo(self.robot, j, physicsClientId=c)
            self._lower[k], self._upper[k] = info[8], info[9]
        for j, q in zip(self.other_joints, park, strict=True):
            k = self.movable.index(j)
            self._lower[k] = self._upper[k] = float(q)
        self.home_point = geometry.home_point
        self.rest = np.zeros(len(self.movable))
        self.rest[[self.movable.index(j) for j in self.other_joints]] = park
        self.holding = False
        self.set_arm(np.zeros(7))
        home = self.solve_ik(self.home_point, seed=np.array(NEUTRAL))
        if not home.ok:
            raise RuntimeError(f"the home point {self.home_point} is out of reach from base {geometry.base}")
        self.home_pose = home.q
        self.rest[self.ik_slots] = self.home_pose
        self.set_arm(self.home_pose)
        self.box_id = self._box()
        self.take_box()

    # --- building the scene ---

    def _table(self) -> int:
        tx, ty = self.table.size
        half = (tx / 2, ty / 2, TABLE_THICKNESS / 2)
        c = self.client
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.8, 0.7, 0.5, 1),
                                   physicsClientId=c)
        return int(pb.createMultiBody(0, col, vis, (tx / 2, ty / 2, -TABLE_THICKNESS / 2),
                                      physicsClientId=c))

    def _object(self, name: str, xy: tuple[float, float]) -> int:
        shape, dims, height = OBJECT_SHAPES.get(name, DEFAULT_SHAPE)
        c = self.client
        if shape == "cylinder":
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=dims[0], height=height,
                                          physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=dims[0], length=height,
                                       rgbaColor=(0.2, 0.4, 0.8, 1), physicsClientId=c)
        else:
            half = (dims[0], dims[1], height / 2)
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.7, 0.7, 0.7, 1),
                                       physicsClientId=c)
        return int(pb.createMultiBody(0, col, vis, (xy[0], xy[1], height / 2), physicsClientId=c))

    def _box(self) -> int:
        half = (self.geometry.box_size / 2,) * 3
        c = self.client
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.1, 0.7, 0.2, 1),
                                   physicsClientId=c)
        box = int(pb.createMultiBody(BOX_MASS, col, vis, self.endpoint()[0], physicsClientId=c))
        pb.changeDynamics(box, -1, lateralFriction=0.8, physicsClientId=c)
        return box

    # --- the arm ---

    def set_arm(self, q: np.ndarray) -> None:
        for j, a in zip(self.arm_joints, q, strict=True):
            pb.resetJointState(self.robot, j, float(a), physicsClientId=self.client)
        if self.holding:
            self.attach_box()

    def arm_angles(self) -> np.ndarray:
        states = pb.getJointStates(self.robot, self.arm_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def endpoint(self) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        s = pb.getLinkState(self.robot, self.ee_link, computeForwardKinematics=True,
                            physicsClientId=self.client)
        (x, y, z), (qx, qy, qz, qw) = s[4], s[5]
        return (x, y, z), (qx, qy, qz, qw)

    def solve_ik(self, xyz: tuple[float, float, float], seed: np.ndarray | None = None) -> IKResult:
        """Joint angles that put the tool point at xyz (table frame), pointing down; the
        arm is left where it was. Within the joint limits by construction, checked by FK."""
        s = self.ik_settings
        c = self.client
        before = self.arm_angles()
        q = before if seed is None else seed
        orn = down_orientation(s.yaw)
        target = np.array(xyz)
        ranges = np.maximum(self._upper - self._lower, 1e-3)
        best = IKResult(q, math.inf, math.inf, False)
        holding, self.holding = self.holding, False
        for _ in range(s.rounds):
            self.set_arm(q)
            sol = pb.calculateInverseKinematics(
                self.robot, self.ee_link, target.tolist(), orn,
                lowerLimits=self._lower.tolist(), upperLimits=self._upper.tolist(),
                jointRanges=ranges.tolist(), restPoses=self.rest.tolist(),
                jointDamping=[s.damping] * len(self.movable),
                maxNumIterations=s.iterations, residualThreshold=s.residual, physicsClientId=c,
            )
            q = np.clip(np.array(sol)[self.ik_slots], LOWER, UPPER)
            self.set_arm(q)
            pos, got = self.endpoint()
            perr = float(np.linalg.norm(np.array(pos) - target))
            oerr = _angle_between(got, orn)
            improved = perr < best.position_error - 1e-4
            if perr < best.position_error:
                best = IKResult(q, perr, oerr, perr <= s.tolerance and oerr <= s.orientation_tolerance)
            # Stop when solved, or when another round no longer helps (an unreachable point).
            if best.ok or not improved:
                break
        self.holding = holding
        self.set_arm(before)
        return best

    # --- contacts ---

    def contacts(self, margin: float = 0.0) -> list[str]:
        """What touches: the robot with the table or an object, the held box with an object."""
        c = self.client
        out = []
        bodies = {"table": self.table_id, **self.object_ids}
        for name, body in bodies.items():
            if pb.getClosestPoints(self.robot, body, margin, physicsClientId=c):
                out.append(f"arm-{name}")
        if self.holding:
            for name, body in self.object_ids.items():
                if pb.getClosestPoints(self.box_id, body, margin, physicsClientId=c):
                    out.append(f"box-{name}")
        return out

    # --- the box ---

    def attach_box(self) -> None:
        """The box sits centred on the tool point, square to the gripper."""
        pos, orn = self.endpoint()
        pb.resetBasePositionAndOrientation(self.box_id, pos, orn, physicsClientId=self.client)
        pb.resetBaseVelocity(self.box_id, (0, 0, 0), (0, 0, 0), physicsClientId=self.client)

    def take_box(self) -> None:
        self.holding = True
        self.attach_box()

    def release_box(self) -> None:
        self.holding = False
        pb.resetBaseVelocity(self.box_id, (0, 0, 0), (0, 0, 0), physicsClientId=self.client)

    def box_state(self) -> tuple[tuple[float, float, float], float]:
        """The box's position and its speed (m/s)."""
        pos, _ = pb.getBasePositionAndOrientation(self.box_id, physicsClientId=self.client)
        lin, ang = pb.getBaseVelocity(self.box_id, physicsClientId=self.client)
        speed = float(np.linalg.norm(lin)) + float(np.linalg.norm(ang)) * self.geometry.box_size
        return (float(pos[0]), float(pos[1]), float(pos[2])), speed

    def step(self) -> None:
        pb.stepSimulation(physicsClientId=self.client)

    def close(self) -> None:
        if pb.isConnected(self.client):
            pb.disconnect(self.client)


def _angle_between(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    dot = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return 2.0 * math.acos(min(1.0, dot))
