"""The conversion of placemate messages to Foxglove channels, decoded with the schemas' own
protobuf descriptors (the schema each channel carries), as a viewer would."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Schema as McapSchema
from mcap_protobuf.decoder import DecoderFactory

from placemate.runtime.foxglove_channels import (
    BELIEF_TOPIC,
    FACE_TOPIC,
    LOG_TOPIC,
    SCENE_TOPIC,
    TF_TOPIC,
    FoxgloveView,
    Frames,
    quaternion_rpy,
)
from placemate.runtime.geometry import rotation_rpy
from placemate.runtime.messages import (
    Action,
    ArmState,
    Belief,
    Header,
    Pointing,
    Scene,
    SceneObject,
    Skeleton,
    TrialEvent,
    Utterance,
    encode,
)
from placemate.runtime.recording import Recorder

pytestmark = pytest.mark.timeout(60)

NS = "placemate/test"
SCENE = Scene(size=(1.135, 1.88), grid=(9, 15), objects=(SceneObject("bowl", (0.3, 0.45)),), held="box")
FRAMES = Frames((1.9, 0.94, 0.6), (0.0, 0.3, math.pi), (-0.25, 0.94, -0.1))


def _belief(rng: np.random.Generator) -> Belief:
    p = rng.random((9, 15)).astype("<f4")
    p /= p.sum()
    i = int(np.argmax(p))
    return Belief(trial=1, step=0, shape=(9, 15), probs=p.tobytes(), argmax=(i // 15, i % 15),
                  p_max=float(p.max()), entropy=4.0, confusion=100, committed=True)


def _record(messages: list[tuple[str, object]]) -> bytes:
    out = io.BytesIO()
    rec = Recorder(out, NS, FoxgloveView(SCENE, FRAMES, lambda emotion, degree: f"{emotion}{degree}".encode()))
    for i, (key, msg) in enumerate(messages):
        rec.add(f"{NS}/{key}", encode(msg, Header(stamp=1000.0 + i, src="x", seq=i)))  # type: ignore[arg-type]
    rec.finish()
    return out.getvalue()


def _decoded(data: bytes) -> dict[str, list[object]]:
    by_topic: dict[str, list[object]] = {}
    reader = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory()])
    for _schema, channel, message in reader.iter_messages():
        if channel.message_encoding == "protobuf":
            decoded = DecoderFactory().decoder_for("protobuf", _schema)(message.data)  # type: ignore[misc]
        elif channel.message_encoding == "json":
            decoded = json.loads(message.data)
        else:
            decoded = message.data
        by_topic.setdefault(channel.topic, []).append(decoded)
    return by_topic


def test_the_belief_grid_holds_the_belief_cell_for_cell() -> None:
    belief = _belief(np.random.default_rng(1))
    (grid,) = _decoded(_record([("planner/belief", belief)]))[BELIEF_TOPIC]
    assert grid.frame_id == "table" and grid.column_count == 9
    assert grid.cell_size.x == pytest.approx(1.135 / 9) and grid.cell_size.y == pytest.approx(1.88 / 15)
    cells = np.frombuffer(grid.data, dtype="<f4").reshape(15, 9)  # rows along the table's y
    probs = np.frombuffer(belief.probs, dtype="<f4").reshape(9, 15)
    assert cells.sum() == pytest.approx(1.0, abs=1e-5)
    assert np.array_equal(cells.T, probs)


def test_the_pointing_ray_ends_at_the_target_on_the_table() -> None:
    pointing = Pointing(arm="right", origin=(0.9, 0.5, 0.4), target=(0.4, 0.7), confidence=0.9)
    (update,) = _decoded(_record([("gesture/pointing", pointing)]))[SCENE_TOPIC][1:]
    (entity,) = update.entities
    assert entity.id == "pointing" and entity.frame_id == "table"
    first, last = entity.lines[0].points
    assert (first.x, first.y, first.z) == pytest.approx((0.9, 0.5, 0.4))
    assert (last.x, last.y, last.z) == pytest.approx((0.4, 0.7, 0.0))


def test_the_skeleton_has_its_joints_and_bones_in_the_kinect_frame() -> None:
    joints = {"head": (2.0, 0.1, 0.5), "neck": (2.0, 0.1, 0.3), "torso": (2.0, 0.1, 0.0),
              "right_shoulder": (2.0, -0.1, 0.3)}
    skeleton = Skeleton(user=1, joints=joints, confidence={k: 1.0 for k in joints})
    (update,) = _decoded(_record([("kinect/skeleton", skeleton)]))[SCENE_TOPIC][1:]
    (entity,) = update.entities
    assert entity.frame_id == "kinect" and len(entity.spheres) == 4
    assert len(entity.lines[0].points) == 2 * 3  # head-neck, neck-torso, neck-right_shoulder


def test_the_scene_names_its_objects_and_the_frames_form_a_tree() -> None:
    decoded = _decoded(_record([("scene", SCENE)]))
    names = {e.id for u in decoded[SCENE_TOPIC] for e in u.entities}
    assert {"table", "object/bowl"} <= names
    texts = [t.text for u in decoded[SCENE_TOPIC] for e in u.entities for t in e.texts]
    assert "bowl" in texts
    parents = {t.child_frame_id: t.parent_frame_id for t in decoded[TF_TOPIC]}
    assert parents == {"kinect": "table", "robot_base": "table"}


def test_the_quaternion_is_the_rotation_of_the_extrinsic() -> None:
    q = quaternion_rpy(0.2, 0.3, 2.5)
    schema = type(q).get_schema()
    mcap_schema = McapSchema(id=1, name=schema.name, encoding=schema.encoding, data=bytes(schema.data))
    decode = DecoderFactory().decoder_for("protobuf", mcap_schema)
    assert decode is not None
    d = decode(q.encode())
    x, y, z, w = d.x, d.y, d.z, d.w
    from_q = ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
              (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
              (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))
    assert np.allclose(from_q, rotation_rpy(0.2, 0.3, 2.5))


def test_actions_arm_faces_and_log_lines() -> None:
    rng = np.random.default_rng(2)
    messages: list[tuple[str, object]] = [
        ("speech/utterance", Utterance("to the left of the bowl", 0.8, 1.0, 2.0)),
        ("planner/belief", _belief(rng)),
        ("planner/belief", _belief(rng)),  # the same face: not sent again
        ("planner/action", Action(trial=1, step=1, kind="hover", cell=(3, 4), xy=(0.44, 0.56), question="Here?")),
        ("arm/state", ArmState(joints={"left_s0": 0.1}, ee=(0.5, 0.9, 0.2), holding=True, busy=False,
                               last_id=None, last_ok=True, error=None)),
        ("trial/event", TrialEvent(trial=1, kind="placed", step=2, xy=(0.44, 0.56), duration=3.0)),
    ]
    decoded = _decoded(_record(messages))
    assert [f.data for f in decoded[FACE_TOPIC]] == [b"confusion100", b"pleased0"]
    lines = [m.message for m in decoded[LOG_TOPIC]]
    assert lines[0] == 'heard "to the left of the bowl" (confidence 0.80)'
    assert any('hover cell [3, 4] at (0.44, 0.56): "Here?"' in line for line in lines)
    assert any("trial 1 placed at step 2" in line for line in lines)
    cells = [e for u in decoded[SCENE_TOPIC] for e in u.entities if e.id == "cell"]
    assert cells and cells[0].cubes[0].pose.position.x == pytest.approx(0.44)
    held = [e for u in decoded[SCENE_TOPIC] for e in u.entities if e.id == "held"]
    assert held and held[0].metadata[0].value == "box"
    (joints,) = decoded["/arm/joints"]
    assert joints.joints[0].name == "left_s0" and joints.joints[0].position == pytest.approx(0.1)
    (belief_json, _) = decoded["/json/planner/belief"]
    assert "probs" not in belief_json and belief_json["entropy"] == pytest.approx(4.0)
    assert len(decoded["planner/belief"]) == 2  # the msgpack channel beside, unchanged


def test_a_late_viewer_gets_the_frames_the_table_the_held_object_and_the_face() -> None:
    view = FoxgloveView(SCENE, FRAMES, lambda emotion, degree: b"face")
    view.convert_message("planner/belief", Header(1.0, "planner", 0), _belief(np.random.default_rng(3)))
    view.convert_message("arm/state", Header(1.0, "arm", 0), ArmState(
        joints={}, ee=(0.5, 0.9, 0.2), holding=True, busy=False, last_id=None, last_ok=True, error=None))
    topics = [o.topic for o in view.snapshot(2.0)]
    assert topics.count(TF_TOPIC) == 2 and topics.count(SCENE_TOPIC) == 2 and topics.count(FACE_TOPIC) == 1


@pytest.mark.parametrize(("override", "named"), [("processes.viz.port=70000", "port: must be 0..65535"),
                                                  ('processes.viz.bind=""', "bind: give an address"),
                                                  ("processes.viz.transforms_period_s=0", "transforms_period_s")])
def test_bad_live_view_options_are_named(override: str, named: str) -> None:
    from placemate.runtime.config import ConfigError, load_deploy

    with pytest.raises(ConfigError, match=named) as e:
        load_deploy("sim", [override])
    assert "processes.viz" in str(e.value)
