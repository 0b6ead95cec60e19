"""The franka driver's deploy-file fields, its mount frames, and what happens when its
packages are missing: a clear message naming the extra when chosen, nothing otherwise."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from placemate.drivers.arm import FrankaArmConfig, make_arm
from placemate.drivers.arm.franka_model import Mount
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.processes.franka_sim.main import FrankaSimOptions
from placemate.runtime.config import ConfigError, load_deploy

pytestmark = pytest.mark.timeout(60)


@pytest.mark.parametrize(("field", "value", "words"), [
    ("speed", 0.0, "speed must be in (0, 1]"),
    ("speed", 1.5, "speed must be in (0, 1]"),
    ("connect_timeout", -1.0, "connect_timeout"),
    ("hostname", "", "hostname"),
    ("mount", (0.0, math.nan, 0.0), "mount"),
    ("mount_yaw", math.inf, "mount_yaw"),
])
def test_bad_fields_are_named(field: str, value: object, words: str) -> None:
    with pytest.raises(ValueError) as e:
        FrankaArmConfig(**{field: value})  # type: ignore[arg-type]
    assert words in str(e.value)


def test_a_bad_field_in_the_deploy_file_names_its_key() -> None:
    with pytest.raises(ConfigError) as e:
        load_deploy("franka-sim", ["processes.arm.speed=2.0"])
    assert "processes.arm" in str(e.value) and "speed" in str(e.value)


@pytest.mark.parametrize("host", ["10.0.0.2", "localhost", "::1", "127.0.0"])
def test_the_simulator_serves_on_ipv4_loopback_only(host: str) -> None:
    with pytest.raises(ValueError, match="loopback"):
        FrankaSimOptions(host)


def test_mount_frames_are_inverse() -> None:
    mount = Mount((-0.2, 0.45, 0.05), 0.7)
    p = (0.31, 0.62, 0.17)
    back = mount.to_table(mount.to_base(p))
    assert math.dist(back, p) < 1e-12
    # Straight ahead of a base turned by 90 degrees is +y in the table frame.
    turned = Mount((0.0, 0.0, 0.0), math.pi / 2)
    assert math.dist(turned.to_table((1.0, 0.0, 0.0)), (0.0, 1.0, 0.0)) < 1e-12
    # The same turn applied to an orientation: identity becomes the 90 degree yaw.
    h = math.sqrt(0.5)
    assert math.dist(turned.orientation_to_table((0.0, 0.0, 0.0, 1.0)), (0.0, 0.0, h, h)) < 1e-12
    # Gripper down (pi about x) stays down, turned about the vertical.
    x, y, z, w = turned.orientation_to_table((1.0, 0.0, 0.0, 0.0))
    assert math.dist((x, y, z, w), (h, h, 0.0, 0.0)) < 1e-12


def test_without_franky_the_driver_says_which_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "franky", None)  # as if franky-control were not installed
    deploy = load_deploy("franka-sim")  # the deploy file still loads: nothing imports franky
    with pytest.raises(RuntimeError, match=r"placemate\[franka\]"):
        make_arm(deploy.processes["arm"].driver_config, table=deploy.table, scene=deploy.scene,
                 geometry=ArmGeometry(), run_dir=tmp_path)


def test_without_franky_sim_the_simulator_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    from placemate.processes.franka_sim.main import serve

    monkeypatch.setitem(sys.modules, "franky_sim", None)
    with pytest.raises(RuntimeError, match="pip install franky-sim"):
        serve("127.0.0.2")
