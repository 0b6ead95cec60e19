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
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid

CACHE_ENV = "PLACEMATE_CACHE"
# Bump when the model or the validity rule changes in a way the hash cannot see.
MAP_VERSION = 1


class IK(Protocol):
    """What `map_cells` reads of an IK solution."""

    @property
    def ok(self) -> bool: ...

    @property
    def q(self) -> np.ndarray: ...

    @property
    def position_error(self) -> float: ...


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


def map_cells(grid: Grid, geometry: ArmGeometry, solve_ik: Callable[[tuple[float, float, float], np.ndarray], IK],
              home_q: np.ndarray, rejected: Callable[[np.ndarray], bool]) -> Clearance:
    """The map of any arm: each cell's hover pose (IK from `home_q`) and release pose (IK
    from the hover's), valid when both solve and `rejected` (joint limits, contacts) holds
    for none of the hover, halfway and release poses."""
    gx, gy = grid.shape
    valid = np.zeros((gx, gy), dtype=bool)
    hover_q = np.full((gx, gy, 7), np.nan)
    release_q = np.full((gx, gy, 7), np.nan)
    error = np.full((gx, gy), np.inf)
    for ix in range(gx):
        for iy in range(gy):
            xy = grid.center((ix, iy))
            hover = solve_ik(geometry.hover_point(xy), home_q)
            error[ix, iy] = hover.position_error
            if not hover.ok:
                continue
            release = solve_ik(geometry.release_point(xy), hover.q)
            error[ix, iy] = max(hover.position_error, release.position_error)
            if not release.ok:
                continue
            if any(rejected(q) for q in (hover.q, (hover.q + release.q) / 2, release.q)):
                continue
            valid[ix, iy] = True
            hover_q[ix, iy], release_q[ix, iy] = hover.q, release.q
    return Clearance(valid, hover_q, release_q, error)


def _compute(world: object, table: TableConfig) -> Clearance:
    from placemate.drivers.arm.kinematics import LOWER, UPPER
    from placemate.drivers.arm.sim import BaxterSim

    assert isinstance(world, BaxterSim)

    def rejected(q: np.ndarray) -> bool:
        return bool(np.any(q < LOWER) or np.any(q > UPPER)) or _touches(world, q)

    result = map_cells(Grid(table.size, table.grid), world.geometry,
                       lambda point, seed: world.solve_ik(point, seed=seed), world.home_pose, rejected)
    world.set_arm(world.home_pose)
    return result


def _touches(world: object, q: np.ndarray) -> bool:
    from placemate.drivers.arm.sim import BaxterSim

    assert isinstance(world, BaxterSim)
    world.set_arm(q)
    return bool(world.contacts())


def cached(path: Path, shape: tuple[int, ...], compute: Callable[[], Clearance]) -> Clearance:
    """The map in the `.npz` at `path` if it is there and of this grid's `shape`, else
    `compute()`d and written there (atomically: a damaged file is recomputed and replaced)."""
    if path.is_file():
        try:
            with np.load(path) as data:
                found = Clearance(data["valid"].astype(bool), data["hover_q"], data["release_q"],
                                  data["error"])
            if found.valid.shape == shape:
                return found
        except (OSError, ValueError, KeyError):
            pass  # recomputed below
    result = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, valid=result.valid, hover_q=result.hover_q, release_q=result.release_q,
             error=result.error)
    tmp.replace(path)
    return result


def load_or_compute(table: TableConfig, scene: SceneConfig, geometry: ArmGeometry | None = None,
                    cache_dir: Path | None = None) -> Clearance:
    """The map from the cache if present, else computed and written there."""
    g = geometry or ArmGeometry()
    folder = cache_dir if cache_dir is not None else default_cache_dir()
    return cached(folder / f"clearance-{clearance_key(table, scene, g)}.npz", tuple(table.grid),
                  lambda: compute_clearance(table, scene, g))


def clearance_map(table: TableConfig, scene: SceneConfig, cache_dir: Path | None = None, *,
                  geometry: ArmGeometry | None = None) -> np.ndarray:
    """(Gx, Gy) bool: the cells the holding arm can hover over and place at safely."""
    return load_or_compute(table, scene, geometry, cache_dir).valid

