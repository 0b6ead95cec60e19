"""Arm drivers: one config dataclass per driver and the `make_arm` factory.

The heavy driver modules (pybullet, franky) are imported only inside `make_arm` and
`load_clearance`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.drivers.arm.motion import DEFAULT_SPEED
from placemate.runtime.config import SceneConfig, TableConfig

if TYPE_CHECKING:
    from placemate.drivers.arm.clearance import Clearance
    from placemate.drivers.arm.interface import Arm


def _check_speed(time_scale: float, joint_speed: float) -> None:
    if time_scale <= 0:
        raise ValueError(f"time_scale must be > 0 (1 = real time, 10 = ten times faster); got {time_scale}")
    if not 0 < joint_speed <= 1:
        raise ValueError(f"joint_speed must be in (0, 1] (fraction of the velocity limits); got {joint_speed}")


@dataclass(frozen=True)
class PybulletArmConfig:
    """A simulated Baxter in pybullet (DIRECT unless `gui`)."""

    time_scale: float = 1.0
    joint_speed: float = DEFAULT_SPEED
    gui: bool = False

    def __post_init__(self) -> None:
        _check_speed(self.time_scale, self.joint_speed)


@dataclass(frozen=True)
class FileArmConfig:
    """No physics: every command and its modelled timing go to a JSON-lines file
    (relative paths are inside the run folder)."""

    path: str = "arm-commands.jsonl"
    time_scale: float = 1.0
    joint_speed: float = DEFAULT_SPEED

    def __post_init__(self) -> None:
        _check_speed(self.time_scale, self.joint_speed)
        if not self.path:
            raise ValueError("path must name the JSON-lines file to write, e.g. arm-commands.jsonl")


@dataclass(frozen=True)
class FrankaArmConfig:
    """A Franka FR3/Panda over libfranka's network protocol (franky; `placemate[franka]`).

    hostname: the arm's FCI address; connect_timeout: seconds to wait for it to answer;
    speed: fraction (0, 1] of the arm's velocity/acceleration/jerk limits, conservative by
    default; mount: the robot base's origin in the table frame (m); mount_yaw: its turn
    about the vertical (rad, 0 = facing +x, across the table)."""

    hostname: str = "172.16.0.2"
    connect_timeout: float = 5.0
    speed: float = 0.1
    mount: tuple[float, float, float] = (-0.1, 0.6, 0.0)
    mount_yaw: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.hostname, str) or not self.hostname:
            raise ValueError("hostname: the arm's FCI address, e.g. \"172.16.0.2\" (or franky-sim's 127.0.0.2)")
        if not (math.isfinite(self.connect_timeout) and 0 < self.connect_timeout <= 300):
            raise ValueError(f"connect_timeout must be in (0, 300] seconds; got {self.connect_timeout}")
        if not (math.isfinite(self.speed) and 0 < self.speed <= 1):
            raise ValueError(f"speed must be in (0, 1] (fraction of the arm's limits, e.g. 0.1); got {self.speed}")
        if len(self.mount) != 3 or not all(math.isfinite(v) for v in self.mount):
            raise ValueError(f"mount must be [x, y, z] in metres (table frame); got {list(self.mount)}")
        if not math.isfinite(self.mount_yaw):
            raise ValueError(f"mount_yaw must be a finite angle in radians; got {self.mount_yaw}")


ArmConfig = PybulletArmConfig | FileArmConfig | FrankaArmConfig


def load_clearance(config: ArmConfig | None, table: TableConfig, scene: SceneConfig, geometry: ArmGeometry,
                   cache_dir: Path | None = None) -> Clearance:
    """The clearance map of the arm the driver config names (the Franka's own, or Baxter's)."""
    if isinstance(config, FrankaArmConfig):
        from placemate.drivers.arm import franka_model

        mount = franka_model.Mount(config.mount, config.mount_yaw)
        return franka_model.load_or_compute(table, scene, geometry, mount, cache_dir)
    from placemate.drivers.arm.clearance import load_or_compute

    return load_or_compute(table, scene, geometry, cache_dir)


def make_arm(config: ArmConfig, *, table: TableConfig, scene: SceneConfig,
             geometry: ArmGeometry, run_dir: Path, clearance: Clearance | None = None) -> Arm:
    """The driver the config names. `clearance` gives the pybullet driver fallback IK seeds."""
    if isinstance(config, PybulletArmConfig):
        from placemate.drivers.arm.pybullet_arm import PybulletArm

        return PybulletArm(config, table=table, scene=scene, geometry=geometry, clearance=clearance)
    if isinstance(config, FileArmConfig):
        from placemate.drivers.arm.file_arm import FileArm

        path = Path(config.path)
        return FileArm(config, path if path.is_absolute() else run_dir / path, geometry=geometry)
    if isinstance(config, FrankaArmConfig):
        try:
            from placemate.drivers.arm.franka_arm import FrankaArm
        except ImportError as e:
            raise RuntimeError(f"the franka arm driver needs franky-control: pip install 'placemate[franka]' ({e})"
                               ) from e

        return FrankaArm(config, table=table, scene=scene, geometry=geometry, clearance=clearance)
    raise TypeError(f"no arm driver for {type(config).__name__}")
