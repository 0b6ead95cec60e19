"""The planner's trial checkpoint: a faithful round trip, atomic replacement, and a clear
error naming the field for a file it cannot use."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from placemate.processes.planner.checkpoint import (
    Checkpoint,
    CheckpointError,
    Pending,
    clear,
    load,
    save,
)
from placemate.processes.planner.solver import Decision
from placemate.runtime.messages import Goal, Scenario, TrialControl

SHAPE = (9, 15)


def sample() -> Checkpoint:
    rng = np.random.default_rng(1)
    b = rng.random(135)
    scenario = Scenario(goals=(Goal((0.4, 0.9), 0), Goal((0.7, 1.2), 3)), seed=7, person={"p_point": 1.0})
    return Checkpoint(TrialControl("start", 12, "GYR-HF", "complex", scenario), 1_700_000_000.5, 4,
                      b / b.sum(), Decision("hover", (3, 7), 1.25), (0.44, 0.94), False,
                      Pending(1797, "hover", (0.44, 0.94)), 1798)


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "planner-trial.json"
    assert load(path, SHAPE) is None
    cp = sample()
    save(path, cp)
    back = load(path, SHAPE)
    assert back is not None
    assert (back.control, back.started, back.step, back.last_action, back.held_xy, back.done,
            back.pending, back.next_id) == (cp.control, cp.started, cp.step, cp.last_action,
                                            cp.held_xy, cp.done, cp.pending, cp.next_id)
    assert np.array_equal(back.belief, cp.belief) and back.written > 0
    # Replaced in place: no temporary file is left, and a second save overwrites the first.
    save(path, Checkpoint(cp.control, cp.started, 5, cp.belief, None, None, False, None, 1798))
    assert [p.name for p in tmp_path.iterdir()] == ["planner-trial.json"]
    again = load(path, SHAPE)
    assert again is not None and again.step == 5 and again.pending is None and again.last_action is None
    clear(path)
    clear(path)  # nothing left to remove: fine
    assert load(path, SHAPE) is None


@pytest.mark.parametrize(("change", "field"), [
    ({"version": 2}, "version"),
    ({"belief": [0.5, 0.5]}, "belief"),
    ({"belief": [-1.0] * 135}, "belief"),
    ({"control": {"cmd": "start", "trial": 1, "config": "XYZ", "task": "simple", "scenario": None}},
     "control.config"),
    ({"last_action": {"kind": "hover", "cell": [9, 0], "value": 0.0}}, "last_action.cell"),
    ({"pending": {"id": "7", "kind": "hover", "xy": None}}, "pending"),
    ({"pending": {"id": 7, "kind": "hover", "xy": [0.1]}}, "pending.xy"),
    ({"step": -1}, "step"),
    ({"held_xy": [float("nan"), 0.0]}, "held_xy"),
    ({"done": 1}, "done"),
])
def test_bad_checkpoints_name_the_field(tmp_path: Path, change: dict[str, Any], field: str) -> None:
    path = tmp_path / "planner-trial.json"
    data = sample().to_json()
    data.update(change)
    path.write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match=field):
        load(path, SHAPE)


def test_missing_fields_and_torn_files_are_named(tmp_path: Path) -> None:
    path = tmp_path / "planner-trial.json"
    data = sample().to_json()
    del data["next_id"]
    path.write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match="next_id: missing"):
        load(path, SHAPE)
    path.write_text(json.dumps(sample().to_json())[:100])
    with pytest.raises(CheckpointError, match="not JSON"):
        load(path, SHAPE)
