"""What v1.1 adds to the wire: optional fields a v1 message may leave out, and bad values of
the new fields named on decode."""

from __future__ import annotations

from typing import Any

import msgpack
import pytest

from placemate.runtime.messages import (
    Action,
    Expression,
    MessageError,
    Scene,
    TrialControl,
    TrialEvent,
    decode,
)

HEADER = {"v": 1, "stamp": 1765530000.25, "src": "client", "seq": 0}
SCENE = {"table": {"size": [1.135, 1.88], "grid": [9, 15]}, "objects": [], "held": "box"}


def wire(body: dict[str, Any]) -> bytes:
    return bytes(msgpack.packb({**HEADER, **body}, use_bin_type=True))


def test_v1_messages_without_the_new_fields_decode_as_before() -> None:
    _, a = decode(Action, wire({"trial": 1, "step": 0, "kind": "wait", "cell": None, "xy": None,
                                "question": None}))
    assert (a.say, a.unreachable) == (None, None)
    _, e = decode(TrialEvent, wire({"trial": 1, "kind": "placed", "step": 3, "xy": [0.4, 0.5], "duration": 2}))
    assert e.reason is None and e.duration == 2.0  # an integer for a float
    _, s = decode(Scene, wire(SCENE))
    assert s.grid == (9, 15)


def test_optional_fields_may_be_absent() -> None:
    _, x = decode(Expression, wire({"text": "yes", "affirm": True}))
    assert x.refs == ()
    _, c = decode(TrialControl, wire({"cmd": "start", "trial": 1, "config": "GY", "task": "simple"}))
    assert c.scenario is None


def test_the_scene_carries_its_grid_geometry_and_checks_it() -> None:
    s = Scene(size=(1.135, 1.88), grid=(9, 15), objects=(), held="box")
    table = s.to_wire()["table"]
    assert table["origin"] == [0.0, 0.0] and table["order"] == "row-major"
    assert table["cell"] == pytest.approx([1.135 / 9, 1.88 / 15])
    assert decode(Scene, wire({**SCENE, "table": {**SCENE["table"], "cell": [0.12611, 0.12533]}}))[1] == s


@pytest.mark.parametrize(("msg_type", "body", "field"), [
    (Scene, {**SCENE, "table": {**SCENE["table"], "cell": [0.2, 0.125]}}, "table.cell"),
    (Scene, {**SCENE, "table": {**SCENE["table"], "origin": [0.1, 0.0]}}, "table.origin"),
    (Scene, {**SCENE, "table": {**SCENE["table"], "order": "column-major"}}, "table.order"),
    (Action, {"trial": 1, "step": 0, "kind": "wait", "cell": None, "xy": None, "question": None,
              "unreachable": [6, 8]}, "unreachable"),
    (Action, {"trial": 1, "step": 0, "kind": "home", "cell": None, "xy": None, "question": None,
              "say": 3}, "say"),
    (TrialEvent, {"trial": 1, "kind": "placed", "step": 3, "xy": None, "duration": 1.0, "reason": "stop"},
     "reason"),
    (TrialEvent, {"trial": 1, "kind": "started", "step": 0, "xy": None, "duration": 0.0, "reason": "goal"},
     "reason"),
])
def test_bad_new_fields_are_named(msg_type: type, body: dict[str, Any], field: str) -> None:
    with pytest.raises(MessageError) as e:
        decode(msg_type, wire(body))
    assert e.value.field == field


def test_a_home_action_needs_no_cell() -> None:
    _, a = decode(Action, wire({"trial": 1, "step": 29, "kind": "home", "cell": None, "xy": None,
                                "question": None, "say": "I am taking it back."}))
    assert a.kind == "home" and a.say == "I am taking it back."
