"""The Franka's kinematics and reach, from `pybullet_data`'s `franka_panda/panda.urdf`.

The FR3 keeps the Panda's kinematic chain (the same Denavit-Hartenberg parameters) with
tighter joint limits, so the Panda URDF gives the IK and the collision shapes, and the
FR3's published limits (below) bound the solutions. The robot's base stands at `mount`
(table frame, metres) turned by `mount_yaw` about the vertical; the table top is z = 0.

The clearance map for the Franka follows the Baxter rule (see `clearance.py`): a cell is
valid when the tool point reaches the hover and the release point over the cell's centre,
gripper down, within the IK tolerance and the FR3's limits, and neither pose nor the one
halfway between touches the table or an object. Cached on disk like Baxter's.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pybullet as pb
import pybullet_data

from placemate.drivers.arm.clearance import Clearance, cached, default_cache_dir, map_cells
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid

URDF = "franka_panda/panda.urdf"
JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
TOOL_LINK = "panda_grasptarget"
# Franka's "Robot and interface specifications" for the FR3 (docs/arm.md): joint position
# limits (rad) and joint velocity limits (rad/s).
FR3_LOWER = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
FR3_UPPER = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
FR3_VELOCITY = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])
# Where the arm carries the object between tasks: franky-sim's start pose, the tool
# 0.55 m in front of the base and 0.52 m above it, gripper down.
HOME_Q = (0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785)
# The tool's orientation in the robot's base frame at HOME_Q (x, y, z, w): pointing down.
TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)
TABLE_THICKNESS = 0.04
MAP_VERSION = 1


@dataclass(frozen=True)
class FrankaIK:
    tolerance: float = 0.005
    orientation_tolerance: float = 0.05
    rounds: int = 10
    iterations: int = 100
    residual: float = 1e-5
    limit_margin: float = 0.02  # rad kept clear of the FR3's limits


@dataclass(frozen=True)
class Mount:
    """The robot's base in the table frame: its origin (m) and its yaw (rad)."""

    xyz: tuple[float, float, float]
    yaw: float

    def to_base(self, p: tuple[float, float, float]) -> tuple[float, float, float]:
        """A table-frame point in the robot's base frame."""
        dx, dy, dz = p[0] - self.xyz[0], p[1] - self.xyz[1], p[2] - self.xyz[2]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (c * dx + s * dy, -s * dx + c * dy, dz)

    def orientation_to_table(self, q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        """A base-frame orientation (x, y, z, w) in the table frame: turned by the yaw."""
        x, y, z, w = q
        s, c = math.sin(self.yaw / 2), math.cos(self.yaw / 2)
        return (c * x - s * y, c * y + s * x, c * z + s * w, c * w - s * z)

    def to_table(self, p: tuple[float, float, float]) -> tuple[float, float, float]:
        """A base-frame point in the table frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (self.xyz[0] + c * p[0] - s * p[1], self.xyz[1] + s * p[0] + c * p[1], self.xyz[2] + p[2])


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray
    position_error: float
    orientation_error: float
    ok: bool


def within_limits(q: np.ndarray, margin: float = 0.0) -> bool:
    return bool(np.all(q >= FR3_LOWER + margin) and np.all(q <= FR3_UPPER - margin))


class FrankaModel:
    """A DIRECT pybullet world: the table, the scene's objects, the Panda on its mount."""

    def __init__(self, table: TableConfig, scene: SceneConfig, mount: Mount,
                 ik: FrankaIK | None = None) -> None:
        from placemate.drivers.arm.sim import DEFAULT_SHAPE, OBJECT_SHAPES

        self.mount = mount
        self.ik = ik or FrankaIK()
        c = self.client = pb.connect(pb.DIRECT)
        tx, ty = table.size
        half = (tx / 2, ty / 2, TABLE_THICKNESS / 2)
        self.bodies = {"table": self._static(pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half,
                                                                     physicsClientId=c),
                                             (tx / 2, ty / 2, -TABLE_THICKNESS / 2))}
        for o in scene.objects:
            shape, dims, height = OBJECT_SHAPES.get(o.name, DEFAULT_SHAPE)
            if shape == "cylinder":
                col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=dims[0], height=height,
                                              physicsClientId=c)
            else:
                col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(dims[0], dims[1], height / 2),
                                              physicsClientId=c)
            self.bodies[o.name] = self._static(col, (o.xy[0], o.xy[1], height / 2))
        orn = pb.getQuaternionFromEuler((0.0, 0.0, mount.yaw))
        self.robot = pb.loadURDF(str(Path(pybullet_data.getDataPath()) / URDF), basePosition=mount.xyz,
                                 baseOrientation=orn, useFixedBase=True, physicsClientId=c)
        by_joint, by_link, self.movable = {}, {}, []
        for i in range(pb.getNumJoints(self.robot, physicsClientId=c)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=c)
            by_joint[info[1].decode()] = i
            by_link[info[12].decode()] = i
            if info[2] != pb.JOINT_FIXED:
                self.movable.append(i)
        self.arm_joints = [by_joint[n] for n in JOINTS]
        self.tool_link = by_link[TOOL_LINK]
        self.slots = [self.movable.index(j) for j in self.arm_joints]
        self.lower = np.zeros(len(self.movable))
        self.upper = np.full(len(self.movable), 0.04)  # the fingers' travel
        self.lower[self.slots], self.upper[self.slots] = FR3_LOWER, FR3_UPPER
        self.rest = np.zeros(len(self.movable))
        self.rest[self.slots] = HOME_Q
        self.home_q = np.array(HOME_Q)
        self.set_arm(self.home_q)

    def _static(self, col: int, pos: tuple[float, float, float]) -> int:
        return int(pb.createMultiBody(0, col, -1, pos, physicsClientId=self.client))

    def set_arm(self, q: np.ndarray) -> None:
        for j, a in zip(self.arm_joints, q, strict=True):
            pb.resetJointState(self.robot, j, float(a), physicsClientId=self.client)

    def tool_pose(self) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """The tool point (between the fingertips) and its orientation, table frame."""
        s = pb.getLinkState(self.robot, self.tool_link, computeForwardKinematics=True,
                            physicsClientId=self.client)
        (x, y, z), (qx, qy, qz, qw) = s[4], s[5]
        return (x, y, z), (qx, qy, qz, qw)

    def down(self) -> tuple[float, float, float, float]:
        """The gripper pointing down, square to the base, in the table frame."""
        q = pb.multiplyTransforms((0, 0, 0), pb.getQuaternionFromEuler((0.0, 0.0, self.mount.yaw)),
                                  (0, 0, 0), TOOL_DOWN)[1]
        return (q[0], q[1], q[2], q[3])

    def solve_ik(self, xyz: tuple[float, float, float], seed: np.ndarray | None = None) -> IKSolution:
        """Joint angles putting the tool point at xyz (table frame), gripper down, within the
        FR3's limits (less `limit_margin`), checked by FK; the model's arm is left as it was."""
        s = self.ik
        before = np.array([st[0] for st in pb.getJointStates(self.robot, self.arm_joints,
                                                               physicsClientId=self.client)])
        q = self.home_q if seed is None else np.asarray(seed, dtype=float)
        orn = self.down()
        target = np.array(xyz)
        best = IKSolution(q, math.inf, math.inf, False)
        for _ in range(s.rounds):
            self.set_arm(q)
            sol = pb.calculateInverseKinematics(
                self.robot, self.tool_link, target.tolist(), orn,
                lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(),
                jointRanges=(self.upper - self.lower).tolist(), restPoses=self.rest.tolist(),
                maxNumIterations=s.iterations, residualThreshold=s.residual, physicsClientId=self.client)
            q = np.clip(np.array(sol)[self.slots], FR3_LOWER + s.limit_margin, FR3_UPPER - s.limit_margin)
            self.set_arm(q)
            pos, got = self.tool_pose()
            perr = float(np.linalg.norm(np.array(pos) - target))
            dot = abs(sum(a * b for a, b in zip(got, orn, strict=True)))
            oerr = 2.0 * math.acos(min(1.0, dot))
            improved = perr < best.position_error - 1e-4
            if perr < best.position_error:
                best = IKSolution(q, perr, oerr, perr <= s.tolerance and oerr <= s.orientation_tolerance)
            if best.ok or not improved:
                break
        self.set_arm(before)
        return best

    def touching(self, q: np.ndarray) -> list[str]:
        """What the arm at q touches: the table or an object. The base link (-1) stands on
        the table by design and is left out."""
        self.set_arm(q)
        return [name for name, body in self.bodies.items()
                if any(p[3] != -1 for p in pb.getClosestPoints(self.robot, body, 0.0,
                                                                physicsClientId=self.client))]

    def close(self) -> None:
        if pb.isConnected(self.client):
            pb.disconnect(self.client)


def clearance_key(table: TableConfig, scene: SceneConfig, geometry: ArmGeometry, mount: Mount) -> str:
    urdf = (Path(pybullet_data.getDataPath()) / URDF).read_bytes()
    spec = {"version": MAP_VERSION, "arm": "franka", "table": asdict(table), "scene": asdict(scene),
            "hover": [geometry.hover_height, geometry.box_size, geometry.release_gap],
            "mount": asdict(mount), "ik": asdict(FrankaIK()), "home": list(HOME_Q),
            "limits": [FR3_LOWER.tolist(), FR3_UPPER.tolist()], "urdf": hashlib.sha256(urdf).hexdigest()}
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:20]


def compute_clearance(table: TableConfig, scene: SceneConfig, geometry: ArmGeometry, mount: Mount) -> Clearance:
    model = FrankaModel(table, scene, mount)
    try:
        return map_cells(Grid(table.size, table.grid), geometry,
                         lambda point, seed: model.solve_ik(point, seed=seed), model.home_q,
                         lambda q: bool(model.touching(q)))
    finally:
        model.close()


def load_or_compute(table: TableConfig, scene: SceneConfig, geometry: ArmGeometry, mount: Mount,
                    cache_dir: Path | None = None) -> Clearance:
    """The Franka's map from the cache if present, else computed and written there."""
    folder = cache_dir if cache_dir is not None else default_cache_dir()
    return cached(folder / f"clearance-franka-{clearance_key(table, scene, geometry, mount)}.npz",
                  tuple(table.grid), lambda: compute_clearance(table, scene, geometry, mount))
