"""Arm drivers: one config dataclass per driver and the `make_arm` factory.

The heavy driver modules (pybullet) are imported only inside `make_arm`.
"""

from __future__ import annotations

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


ArmConfig = PybulletArmConfig | FileArmConfig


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
    raise TypeError(f"no arm driver for {type(config).__name__}")
