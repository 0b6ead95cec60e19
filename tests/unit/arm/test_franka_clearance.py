"""The Franka's clearance map (deploy/franka-sim.toml's table, scene and mount) against
direct checks on a sample of cells: the map's joint solutions put the FR3's tool point on
the hover and release points by the FR3's own URDF (franky-sim's, through pinocchio, not
the Panda model the map was computed with), gripper down, within the FR3's limits; a
cell the map leaves out fails a direct IK or touches something; the map is cached."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.arm import franka_model
from placemate.drivers.arm.franka_model import FR3_LOWER, FR3_UPPER, FrankaModel, Mount
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.runtime.config import load_deploy
from placemate.runtime.grid import Grid

pytestmark = pytest.mark.timeout(120)
DEPLOY = load_deploy("franka-sim")
TABLE, SCENE = DEPLOY.table, DEPLOY.scene
ARM = DEPLOY.processes["arm"].driver_config
MOUNT = Mount(ARM.mount, ARM.mount_yaw)
GEOMETRY = ArmGeometry()
GRID = Grid(TABLE.size, TABLE.grid)


@pytest.fixture(scope="module")
def clearance(tmp_path_factory: pytest.TempPathFactory) -> franka_model.Clearance:
    return franka_model.load_or_compute(TABLE, SCENE, GEOMETRY, MOUNT, tmp_path_factory.mktemp("cache"))


def fr3_tool(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The FR3's tool point (fr3_hand_tcp) and its z axis in the table frame, by pinocchio."""
    pin = pytest.importorskip("pinocchio")
    franky_sim = pytest.importorskip("franky_sim")
    model = pin.buildModelFromUrdf(str(Path(franky_sim.__file__).parent / "assets" / "fr3.urdf"))
    data = model.createData()
    full = pin.neutral(model)
    full[:7] = q
    pin.framesForwardKinematics(model, data, full)
    pose = data.oMf[model.getFrameId("fr3_hand_tcp")]
    p = MOUNT.to_table(tuple(float(v) for v in pose.translation))
    return np.array(p), np.asarray(pose.rotation)[:, 2]


def sample(cells: np.ndarray, k: int) -> list[tuple[int, int]]:
    rng = random.Random(7)
    picked = rng.sample([tuple(int(v) for v in c) for c in cells], min(k, len(cells)))
    return [(a, b) for a, b in picked]


def test_the_map_covers_part_of_the_table_not_all(clearance: franka_model.Clearance) -> None:
    assert clearance.valid.shape == tuple(TABLE.grid)
    assert 0.3 < clearance.fraction < 1.0


def test_valid_cells_are_reached_by_the_fr3s_own_model(clearance: franka_model.Clearance) -> None:
    for cell in sample(np.argwhere(clearance.valid), 10):
        xy = GRID.center(cell)
        for q, target in ((clearance.hover_q[cell], GEOMETRY.hover_point(xy)),
                          (clearance.release_q[cell], GEOMETRY.release_point(xy))):
            assert np.all(q >= FR3_LOWER) and np.all(q <= FR3_UPPER), (cell, q)
            tool, z_axis = fr3_tool(q)
            # The FR3's hand sits a few mm from the Panda's; 1 cm is the arm's tolerance.
            assert math.dist(tool, target) <= 0.01, (cell, tool, target)
            assert z_axis[2] < -0.99, (cell, z_axis)  # the gripper points down


def test_left_out_cells_fail_a_direct_ik_check(clearance: franka_model.Clearance) -> None:
    model = FrankaModel(TABLE, SCENE, MOUNT)
    try:
        for cell in sample(np.argwhere(~clearance.valid), 8):
            xy = GRID.center(cell)
            hover = model.solve_ik(GEOMETRY.hover_point(xy))
            release = model.solve_ik(GEOMETRY.release_point(xy), seed=hover.q)
            reached = hover.ok and release.ok
            touching = reached and any(model.touching(q) for q in (hover.q, (hover.q + release.q) / 2, release.q))
            assert not reached or touching, cell
    finally:
        model.close()


def test_the_map_is_cached(tmp_path: Path, clearance: franka_model.Clearance) -> None:
    first = franka_model.load_or_compute(TABLE, SCENE, GEOMETRY, MOUNT, tmp_path)
    files = list(tmp_path.glob("clearance-franka-*.npz"))
    assert len(files) == 1
    again = franka_model.load_or_compute(TABLE, SCENE, GEOMETRY, MOUNT, tmp_path)
    assert np.array_equal(first.valid, again.valid) and np.array_equal(first.valid, clearance.valid)
    moved = franka_model.clearance_key(TABLE, SCENE, GEOMETRY, Mount((-0.25, 0.45, 0.0), 0.0))
    assert moved != files[0].stem.removeprefix("clearance-franka-")
