"""The owner table is the one truth about who speaks on the bus: every key of the wire
contract has an owner, each process's code publishes and serves only what the table gives
it, each receiver's default sources are the table's, and docs/security.md prints it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from placemate.processes.arm.main import ArmOptions
from placemate.processes.face.main import FaceOptions
from placemate.processes.planner.main import PlannerOptions
from placemate.processes.speech.main import SpeechOptions
from placemate.processes.tracking.pointing import TrackingOptions
from placemate.runtime import messages, owners
from placemate.runtime.messages import BY_KEY

REPO = Path(__file__).resolve().parents[3]
PROCESSES = ("tracking", "speech", "planner", "arm", "face")


def test_every_key_of_the_wire_contract_has_an_owner() -> None:
    assert set(owners.PUBLISHERS) == set(BY_KEY)
    assert all(owners.PUBLISHERS.values())


def _message_key(name: str) -> str | None:
    """The key of a message class by name; None for other callables (factories)."""
    key: str | None = getattr(getattr(messages, name, None), "KEY", None)
    return key


@pytest.mark.parametrize("process", PROCESSES)
def test_a_process_publishes_and_serves_only_what_it_owns(process: str) -> None:
    source = "\n".join(p.read_text() for p in (REPO / "processes" / process).glob("*.py") if p.name != "bench.py")
    published = [k for cls in re.findall(r"\.publish\((\w+)\(", source) if (k := _message_key(cls))]
    for key in published:
        assert process in owners.publishers(key), f"{process} publishes {key}"
    for cls in re.findall(r"\.queryable\((\w+)\.KEY", source):
        key = _message_key(cls)
        assert key is not None and owners.SERVED[key] == process, f"{process} serves {cls}"


def test_receivers_take_each_key_from_its_owners_by_default() -> None:
    p = owners.publishers
    planner = PlannerOptions()
    assert planner.pointing_sources == p("gesture/pointing")
    assert planner.speech_sources == p("language/expression")
    assert planner.arm_sources == p("arm/state")
    assert ArmOptions().command_sources == p("arm/command")
    assert SpeechOptions().planner_sources == p("planner/action") == p("scene")
    assert TrackingOptions().action_sources == p("planner/action")
    face = FaceOptions()
    assert face.planner_sources == p("planner/belief") == p("trial/event")
    assert face.arm_sources == p("arm/state")


def test_each_identity_is_granted_its_own_token_and_stats_only() -> None:
    grants = owners.grants(owners.Identities.of(PROCESSES, ["b"]))
    for name in PROCESSES:
        assert grants[name]["alive"] == (f"alive/{name}",)
        assert f"stats/{name}" in grants[name]["serve"]
        assert "supervisor/status" not in grants[name]["serve"]
    assert grants["supervisor"]["serve"] == ("stats/supervisor", "supervisor/status")
    assert grants["supervisor-b"]["serve"] == ("stats/supervisor-b", "supervisor/status")
    assert grants["operator"] == {"put": ("arm/recover", "trial/control"), "serve": (), "alive": ()}
    assert owners.grants(owners.Identities.of(["arm", "face"], []), {"arm/state": ("arm", "face")})["face"]["put"] == \
        ("arm/state",)


def test_the_security_page_prints_the_table() -> None:
    page = (REPO / "docs" / "security.md").read_text()
    for key, who in owners.PUBLISHERS.items():
        assert f"| `{key}` | {', '.join(who)} |" in page, key
    for key, who in owners.SERVED.items():
        assert f"| `{key}` | {who} |" in page, key
