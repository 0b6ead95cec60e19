"""docs/messages.md stays in step with the code: every field (nested ones too), every kind
and reason, the `src` each receiver expects by default and the option that sets it, the
grid arithmetic of its example, and no document outside the repository."""

from __future__ import annotations

import re
from typing import Any

import pytest

from placemate.drivers.kinect import BusKinectConfig
from placemate.processes.arm.main import ArmOptions
from placemate.processes.face.main import FaceOptions
from placemate.processes.planner.main import PlannerOptions
from placemate.processes.speech.main import SpeechOptions
from placemate.processes.tracking.pointing import TrackingOptions
from placemate.runtime.grid import Grid
from placemate.runtime.messages import (
    ABORTED_REASONS,
    ACTION_KINDS,
    PLACED_REASONS,
    TRIAL_EVENTS,
    Scene,
    to_plain,
)
from tests.support.harness import REPO
from tests.support.samples import SAMPLES

DOC = (REPO / "docs" / "messages.md").read_text()

# `processes.<name>.<option>` -> the options class that holds it
OPTIONS: dict[str, Any] = {"planner": PlannerOptions, "arm": ArmOptions, "speech": SpeechOptions,
                           "face": FaceOptions, "tracking": TrackingOptions}
DRIVER_OPTIONS: dict[str, Any] = {"processes.tracking.sources": BusKinectConfig}


def section(key: str) -> str:
    return DOC.split(f"### `{key}`", 1)[1].split("\n### ", 1)[0]


def fields(m: dict[str, Any], prefix: str = "") -> list[str]:
    """Every key of a wire map, nested maps' keys as well (`table.cell`)."""
    out = []
    for k, v in m.items():
        out.append(prefix + k)
        if isinstance(v, dict) and k not in ("joints", "confidence", "person"):  # maps keyed by name
            out += fields(v, f"{prefix}{k}.")
    return out


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_every_field_is_documented_in_its_key_section(msg: Any) -> None:
    text = section(type(msg).KEY)
    for name in fields(to_plain(msg)):
        assert f"`{name.rsplit('.', 1)[-1]}`" in text, f"{type(msg).KEY}: {name} undocumented"


def test_every_action_kind_and_trial_reason_is_documented() -> None:
    action, event = section("planner/action"), section("trial/event")
    for kind in ACTION_KINDS:
        assert f'"{kind}"' in action, kind
    for kind in TRIAL_EVENTS:
        assert f'"{kind}"' in event, kind
    for reason in (*PLACED_REASONS, *ABORTED_REASONS):
        assert f"`{reason}`" in event, reason


def who_may_publish() -> list[tuple[str, str, str, str]]:
    part = DOC.split("## Who may publish", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| ([^|]+) \| ([^|]+) \| ([^|]+) \| ([^|]+) \|$", part, re.M)
    return [tuple(c.strip() for c in r) for r in rows[2:]]  # type: ignore[misc]


def test_the_src_each_receiver_expects_is_its_option_default() -> None:
    rows = who_may_publish()
    assert len(rows) >= 10
    for receiver, key, expects, option in rows:
        names = re.findall(r"`processes\.(\w+)\.(\w+)`", option)
        if not names:
            continue  # no option: anyone (or anyone but a name) by design
        ((process, name),) = names
        path = f"processes.{process}.{name}"
        holder = DRIVER_OPTIONS.get(path, OPTIONS[process])
        default = holder.__dataclass_fields__[name].default
        expected = tuple(re.findall(r"`(\w+)`", expects)) if expects != "anyone" else ()
        assert default == expected, (receiver, key, path, default)


def test_the_planner_rejects_trial_control_under_its_own_name_as_the_doc_says() -> None:
    rows = {(r[0], r[1]): r[2] for r in who_may_publish()}
    assert rows[("planner", "`trial/control`")] == "anyone but `planner`"


def test_the_grid_example_is_the_grid_arithmetic() -> None:
    grid = Grid((1.135, 1.88), (9, 15))
    part = DOC.split("## The grid", 1)[1].split("\n## ", 1)[0]
    assert "cell [3, 4] is item 49" in part and grid.index((3, 4)) == 49
    x, y = grid.center((3, 4))
    assert f"({x:.2f}, {y:.2f})" in part
    dx, dy = grid.cell_size
    assert f"dx = {dx:.3f} m and dy = {dy:.3f} m" in part
    table = Scene(size=grid.size, grid=grid.shape, objects=(), held="box").to_wire()["table"]
    assert table["cell"] == [dx, dy] and table["origin"] == [0.0, 0.0] and f'`{table["order"]}`' in part


def test_the_doc_cites_only_documents_in_the_repository() -> None:
    assert "DESIGN" not in DOC and "../" not in DOC
    for path in re.findall(r"`((?:docs|deploy)/[\w./-]+)`", DOC):
        assert (REPO / path).exists(), path
