"""The clearance map over the default grid: reached within 1 cm or marked invalid and
mapped to a valid neighbour; cached on disk by scene, arm and grid."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.arm.clearance import clearance_key, clearance_map, compute_clearance, load_or_compute
from placemate.drivers.arm.kinematics import LOWER, UPPER, ArmGeometry, endpoint_transform
from placemate.runtime.config import ObjectConfig, SceneConfig, TableConfig
from placemate.runtime.grid import Grid

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def default_map() -> object:
    return compute_clearance(TableConfig(), SceneConfig())


def test_every_cell_is_reached_within_1cm_or_mapped_to_a_valid_one(default_map: object) -> None:
    from placemate.drivers.arm.clearance import Clearance

    assert isinstance(default_map, Clearance)
    table, g = TableConfig(), ArmGeometry()
    grid = Grid(table.size, table.grid)
    valid = default_map.valid
    assert valid.shape == table.grid
    n_valid = int(valid.sum())
    print(f"\nclearance map: {n_valid} of {valid.size} cells valid ({100 * default_map.fraction:.1f}%)")
    assert n_valid > 0
    base = np.array(g.base)
    for ix, iy in np.ndindex(*valid.shape):
        if valid[ix, iy]:
            xy = grid.center((ix, iy))
            for q, point in ((default_map.hover_q[ix, iy], g.hover_point(xy)),
                             (default_map.release_q[ix, iy], g.release_point(xy))):
                assert np.all(q >= LOWER) and np.all(q <= UPPER)
                # Checked with the project's own FK, independent of pybullet.
                reached = endpoint_transform("left", q)[:3, 3] + base
                assert np.linalg.norm(reached - np.array(point)) <= 0.01
        else:
            near = grid.nearest_valid(valid, (ix, iy))
            assert valid[near]


def test_cells_under_objects_are_invalid(default_map: object) -> None:
    from placemate.drivers.arm.clearance import Clearance

    assert isinstance(default_map, Clearance)
    table = TableConfig()
    # The cup stands in the reachable part of the table: its cell must be excluded.
    cup = next(o for o in SceneConfig().objects if o.name == "cup")
    cell = Grid(table.size, table.grid).cell_of(cup.xy)
    assert not default_map.valid[cell]
    empty = compute_clearance(table, SceneConfig(objects=()))
    assert empty.valid[cell]
    assert empty.valid.sum() > default_map.valid.sum()


def test_map_is_cached_by_scene_arm_and_grid(tmp_path: Path) -> None:
    table, scene = TableConfig(), SceneConfig()
    first = clearance_map(table, scene, tmp_path)
    files = list(tmp_path.glob("clearance-*.npz"))
    assert len(files) == 1
    again = clearance_map(table, scene, tmp_path)
    assert np.array_equal(first, again)
    assert list(tmp_path.glob("clearance-*.npz")) == files
    moved = SceneConfig(objects=(ObjectConfig("cup", (0.2, 1.2)),))
    assert clearance_key(table, moved, ArmGeometry()) != clearance_key(table, scene, ArmGeometry())
    assert clearance_key(replace(table, grid=(6, 10)), scene, ArmGeometry()) != clearance_key(
        table, scene, ArmGeometry())
    coarse = clearance_map(replace(table, grid=(6, 10)), scene, tmp_path)
    assert coarse.shape == (6, 10)
    assert len(list(tmp_path.glob("clearance-*.npz"))) == 2


def test_damaged_cache_file_is_recomputed(tmp_path: Path) -> None:
    table, scene = TableConfig(grid=(3, 5)), SceneConfig()
    clearance_map(table, scene, tmp_path)
    (path,) = tmp_path.glob("clearance-*.npz")
    path.write_bytes(b"not a numpy file")
    result = load_or_compute(table, scene, None, tmp_path)
    assert result.valid.shape == (3, 5)
    assert np.load(path)["valid"].shape == (3, 5)
