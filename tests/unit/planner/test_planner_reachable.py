"""The reachable cells as the planner gets them: the arm's `arm/clearance` reply and the
scene's `reachable` mask on the wire (validated by the one codec, documented), and what the
planner accepts as its arm's clearance map."""

from __future__ import annotations

import json
import re

import msgpack
import numpy as np
import pytest

from placemate.processes.planner.arm_link import reachable_cells
from placemate.runtime.messages import (
    ArmClearance,
    Header,
    MessageError,
    Scene,
    SceneObject,
    decode,
    encode,
    from_plain,
    mask_array,
    mask_bytes,
    to_plain,
)
from tests.support.harness import REPO

pytestmark = pytest.mark.timeout(30)

SHAPE = (9, 15)
HEADER = Header(stamp=1765530000.25, src="arm", seq=0)
VALID = np.zeros(SHAPE, dtype=bool)
VALID[1:6, 2:11] = True
VALID[0, 14] = True  # row-major: cell [0, 14] is byte 14
CLEARANCE = ArmClearance(shape=SHAPE, valid=mask_bytes(VALID))
SCENE = Scene(size=(1.135, 1.88), grid=SHAPE, objects=(SceneObject("bowl", (0.3, 0.45)),), held="box",
              reachable=mask_bytes(VALID))


def test_masks_are_one_byte_per_cell_row_major() -> None:
    data = mask_bytes(VALID)
    assert len(data) == 135 and data[14] == 1 and data[15] == 0 and data[1 * 15 + 2] == 1
    assert np.array_equal(mask_array(data, SHAPE), VALID)


@pytest.mark.parametrize("msg", [CLEARANCE, SCENE], ids=lambda m: type(m).__name__)
def test_round_trips_on_the_wire_and_as_plain_json(msg: ArmClearance | Scene) -> None:
    assert decode(type(msg), encode(msg, HEADER)) == (HEADER, msg)
    plain = to_plain(msg)
    assert from_plain(type(msg), json.loads(json.dumps(plain))) == msg


def test_a_scene_without_the_mask_still_decodes() -> None:
    m = {**SCENE.to_wire(), **HEADER.to_wire()}
    del m["reachable"]
    _, scene = decode(Scene, msgpack.packb(m, use_bin_type=True))
    assert scene.reachable is None


@pytest.mark.parametrize(("msg_type", "changes", "field"), [
    (ArmClearance, {"valid": b"\x01" * 134}, "valid"),
    (ArmClearance, {"valid": b"\x02" * 135}, "valid"),
    (ArmClearance, {"valid": [1] * 135}, "valid"),
    (ArmClearance, {"shape": [0, 15]}, "shape"),
    (ArmClearance, {"shape": [300, 300]}, "shape"),
    (Scene, {"reachable": b"\x01" * 136}, "reachable"),
    (Scene, {"reachable": "all"}, "reachable"),
])
def test_a_bad_mask_is_rejected_naming_the_field(msg_type: type, changes: dict[str, object],
                                                 field: str) -> None:
    msg = CLEARANCE if msg_type is ArmClearance else SCENE
    m = {**msg.to_wire(), **HEADER.to_wire(), **changes}
    with pytest.raises(MessageError) as e:
        decode(msg_type, msgpack.packb(m, use_bin_type=True))
    assert e.value.field == field


def test_plain_masks_take_only_zeros_and_ones() -> None:
    plain = {**to_plain(CLEARANCE), "valid": [2] * 135}
    with pytest.raises(MessageError, match=r"valid\[0\]"):
        from_plain(ArmClearance, plain)


@pytest.mark.parametrize("msg", [CLEARANCE, SCENE], ids=lambda m: type(m).__name__)
def test_docs_describe_every_field_with_an_example(msg: ArmClearance | Scene) -> None:
    doc = (REPO / "docs" / "messages.md").read_text()
    assert f"| `ns/{msg.KEY}` | `{type(msg).__name__}` |" in doc
    section = doc.split(f"### `{msg.KEY}` — `{type(msg).__name__}`", 1)[1].split("\n### ", 1)[0]
    for name in msg.to_wire():
        assert f"`{name}`" in section, f"{msg.KEY}: field {name} undocumented"
    example = json.loads(re.search(r"```json\n(.*?)```", section, re.S).group(1))  # type: ignore[union-attr]
    assert set(example) == set(msg.to_wire()) | {"v", "stamp", "src", "seq"}
    # The example's bytes are shown as "<n bytes>": with the real bytes it decodes.
    mask = "valid" if isinstance(msg, ArmClearance) else "reachable"
    assert example[mask] == f"<{len(VALID.ravel())} bytes>"
    example[mask] = bytes(len(VALID.ravel()))
    decode(type(msg), msgpack.packb(example, use_bin_type=True))


def test_the_planner_takes_its_arm_s_map_for_its_grid() -> None:
    assert np.array_equal(reachable_cells(HEADER, CLEARANCE, SHAPE, ("arm",)), VALID)
    assert np.array_equal(reachable_cells(HEADER, CLEARANCE, SHAPE, ()), VALID)  # anyone's


@pytest.mark.parametrize(("header", "reply", "says"), [
    (Header(1.0, "impostor", 0), CLEARANCE, r"src: 'impostor' is not one of arm_sources \(arm\)"),
    (HEADER, ArmClearance((15, 9), mask_bytes(VALID.T)), r"shape: \[15, 9\] is not the table's grid \[9, 15\]"),
    (HEADER, ArmClearance(SHAPE, bytes(135)), "the arm reaches no cell"),
])
def test_the_planner_refuses_a_map_that_is_not_its_arm_s(header: Header, reply: ArmClearance,
                                                         says: str) -> None:
    with pytest.raises(ValueError, match=says):
        reachable_cells(header, reply, SHAPE, ("arm",))
