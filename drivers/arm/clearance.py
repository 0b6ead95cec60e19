"""The clearance map (thesis §III-F3): which grid cells the holding arm can serve safely.

A cell is valid when the IK puts the tool point over the cell's centre at the hover
height and down at the release point, each within the IK tolerance (5 mm, inside the
issue's 1 cm) and within the joint limits, and neither pose nor the pose halfway between
touches the table or an object (the held box included). Computed once per scene, arm and
grid and cached on disk as `.npz` (with the joint solutions, which the pybullet driver
uses as fallback IK seeds), keyed by a hash of everything that decides the answer.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid

CACHE_ENV = "PLACEMATE_CACHE"
# Bump when the model or the validity rule changes in a way the hash cannot see.
MAP_VERSION = 1


@dataclass(frozen=True)
class Clearance:
    valid: np.ndarray  # (Gx, Gy) bool
    hover_q: np.ndarray  # (Gx, Gy, 7) joint angles, NaN where invalid
    release_q: np.ndarray  # (Gx, Gy, 7)
    error: np.ndarray  # (Gx, Gy) worst IK position error, metres

    @property
    def fraction(self) -> float:
        return float(self.valid.mean())


def default_cache_dir() -> Path:
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path(".placemate") / "cache"


def clearance_key(table: TableConfig, scene: SceneConfig, geometry: ArmGeometry) -> str:
    """A hash of the table, scene, arm model, IK settings and the map's rule."""
    from placemate.drivers.arm import sim
    from placemate.drivers.arm.urdf import baxter_urdf

    spec = {
        "version": MAP_VERSION,
        "table": asdict(table),
        "scene": asdict(scene),
        "geometry": asdict(geometry),
        "ik": asdict(sim.IKSettings()),
        "shapes": {k: list(v) for k, v in sorted(sim.OBJECT_SHAPES.items())},
        "default_shape": list(sim.DEFAULT_SHAPE),
        "urdf": hashlib.sha256(baxter_urdf().encode()).hexdigest(),
    }
    text = json.dumps(spec, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def compute_clearance(table: TableConfig, scene: SceneConfig,
                      geometry: ArmGeometry | None = None) -> Clearance:
    """Compute the map in a fresh DIRECT pybullet world (no cache)."""
    from placemate.drivers.arm.sim import BaxterSim

    g = geometry or ArmGeometry()
    world = BaxterSim(table, scene, g)
    try:
        return _compute(world, table)
    finally:
        world.close()


def _compute(world: object, table: TableConfig) -> Clearance:
    from placemate.drivers.arm.kinematics import LOWER, UPPER
    from placemate.drivers.arm.sim import BaxterSim

    assert isinstance(world, BaxterSim)
    grid = Grid(table.size, table.grid)
    gx, gy = grid.shape
    valid = np.zeros((gx, gy), dtype=bool)
    hover_q = np.full((gx, gy, 7), np.nan)
    release_q = np.full((gx, gy, 7), np.nan)
    error = np.full((gx, gy), np.inf)
    g = world.geometry
    for ix in range(gx):
        for iy in range(gy):
            xy = grid.center((ix, iy))
            hover = world.solve_ik(g.hover_point(xy), seed=world.home_pose)
            error[ix, iy] = hover.position_error
            if not hover.ok:
                continue
            release = world.solve_ik(g.release_point(xy), seed=hover.q)
            error[ix, iy] = max(hover.position_error, release.position_error)
            if not release.ok:
                continue
            poses = (hover.q, (hover.q + release.q) / 2, release.q)
            if any(np.any(q < LOWER) or np.any(q > UPPER) for q in poses):
                continue
            if any(_touches(world, q) for q in poses):
                continue
            valid[ix, iy] = True
            hover_q[ix, iy] = hover.q
            release_q[ix, iy] = release.q
    world.set_arm(world.home_pose)
    return Clearance(valid, hover_q, release_q, error)


def _touches(world: object, q: np.ndarray) -> bool:
    from placemate.drivers.arm.sim import BaxterSim

    assert isinstance(world, BaxterSim)
    world.set_arm(q)
    return bool(world.contacts())


def load_or_compute(table: TableConfig, scene: SceneConfig, geometry: ArmGeometry | None = None,
                    cache_dir: Path | None = None) -> Clearance:
    """The map from the cache if present, else computed and written there."""
    g = geometry or ArmGeometry()
    folder = cache_dir if cache_dir is not None else default_cache_dir()
    path = folder / f"clearance-{clearance_key(table, scene, g)}.npz"
    if path.is_file():
        try:
            with np.load(path) as data:
                cached = Clearance(data["valid"].astype(bool), data["hover_q"], data["release_q"],
                                   data["error"])
            if cached.valid.shape == tuple(table.grid):
                return cached
        except (OSError, ValueError, KeyError):
            pass  # a damaged cache file is recomputed and replaced
    result = compute_clearance(table, scene, g)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, valid=result.valid, hover_q=result.hover_q, release_q=result.release_q,
             error=result.error)
    tmp.replace(path)
    return result


def clearance_map(table: TableConfig, scene: SceneConfig, cache_dir: Path | None = None, *,
                  geometry: ArmGeometry | None = None) -> np.ndarray:
    """(Gx, Gy) bool: the cells the holding arm can hover over and place at safely."""
    return load_or_compute(table, scene, geometry, cache_dir).valid

