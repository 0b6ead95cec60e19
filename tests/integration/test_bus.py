"""Real processes on a real bus: every message type crosses it, bad payloads are rejected
and counted without changing the receiver's state, and namespaces keep tests apart."""

from __future__ import annotations

import math
import time
from pathlib import Path

import msgpack
import pytest

from placemate.runtime.messages import MESSAGE_TYPES, ArmCommand, Header
from tests.support.harness import System, system
from tests.support.samples import SAMPLES

pytestmark = pytest.mark.timeout(60)


def start_testnode(s: System) -> None:
    s.deploy["processes"]["testnode"] = {}
    s.start("testnode")
    s.open()
    s.wait_alive("testnode")


def test_every_message_type_crosses_the_bus(system: System) -> None:
    start_testnode(system)
    inboxes = {t: system.inbox(t, suffix=f"echo/{t.KEY}") for t in MESSAGE_TYPES}
    for msg in SAMPLES:
        system.publish(msg)
    for msg in SAMPLES:
        assert inboxes[type(msg)].get(lambda m, msg=msg: m == msg, timeout=10) == msg


def bad_payloads(key: str) -> list[bytes]:
    hdr = Header(stamp=1.0, src="fuzz", seq=0).to_wire()
    return [
        b"\xc1\xff not msgpack",
        b"",
        bytes(msgpack.packb([1, 2, 3])),
        bytes(msgpack.packb({**hdr})),
        bytes(msgpack.packb({**hdr, "id": "seven", "kind": 5, "xy": "here"})),
        bytes(msgpack.packb({**hdr, "confidence": math.nan, "target": [math.inf, 0.0]})),
        bytes(msgpack.packb({**hdr, "v": 99})),
    ]


def test_malformed_payloads_on_every_key_are_rejected_and_counted(system: System) -> None:
    start_testnode(system)
    echo = system.inbox(ArmCommand, suffix="echo/arm/command")
    good = ArmCommand(id=1, kind="hover", xy=(0.5, 0.5))
    system.publish(good)
    echo.get(lambda m: m == good)
    before = system.stats("testnode")
    sent = 0
    for t in MESSAGE_TYPES:
        for payload in bad_payloads(t.KEY):
            system.publish_raw(t.KEY, payload)
            sent += 1
    # A valid message sent after the garbage arrives in order, so all garbage has been handled.
    marker = ArmCommand(id=2, kind="home", xy=None)
    system.publish(marker)
    echo.get(lambda m: m == marker)
    after = system.stats("testnode")
    assert after["rejected_total"] - before["rejected_total"] == sent
    assert after["received"]["arm/command"] == 2
    assert after["state_digest"] != before["state_digest"]  # only the marker changed it
    assert system.procs["testnode"].poll() is None
    # the last valid command, not any of the garbage, is the node's state
    system.publish(good)
    echo.get(lambda m: m == good, start=len(echo) - 1)
    assert system.stats("testnode")["state_digest"] == before["state_digest"]


def test_two_systems_do_not_see_each_other(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with system(tmp_path / "a") as a, system(tmp_path / "b") as b:
        start_testnode(a)
        start_testnode(b)
        assert a.ns != b.ns and a.port != b.port
        echo_a = a.inbox(ArmCommand, suffix="echo/arm/command")
        echo_b = b.inbox(ArmCommand, suffix="echo/arm/command")
        a.publish(ArmCommand(id=11, kind="home", xy=None))
        b.publish(ArmCommand(id=22, kind="home", xy=None))
        assert echo_a.get().id == 11
        assert echo_b.get().id == 22
        # each saw exactly its own command
        assert a.stats("testnode")["received"] == {"arm/command": 1}
        assert b.stats("testnode")["received"] == {"arm/command": 1}


def test_subscription_accepts_only_named_sources(tmp_path: Path) -> None:
    from placemate.runtime.client import Client, Inbox
    from placemate.runtime.config import BusConfig
    from tests.support.harness import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = BusConfig(connect=(endpoint,), router_listen=(endpoint,))
    ns = f"placemate/test-{tmp_path.name}"
    with Client("arm", ns, bus.as_router()) as receiver, Client("planner", ns, bus) as planner, \
            Client("intruder", ns, bus) as intruder:
        got: Inbox[ArmCommand] = Inbox()
        receiver.node.subscribe(ArmCommand, got.put, sources=("planner",))
        for c in (planner, intruder):
            c.node.declare_alive()
        receiver.wait_alive(["planner", "intruder"])
        intruder.publish(ArmCommand(id=66, kind="home", xy=None))
        planner.publish(ArmCommand(id=1, kind="home", xy=None))
        assert got.get().id == 1
        deadline = time.monotonic() + 10
        while receiver.node.rejected[("intruder", "arm/command")] < 1:
            assert time.monotonic() < deadline, "the intruder's command was never seen"
            time.sleep(0.01)
        assert [m.id for m in got.messages()] == [1]


def test_handlers_run_on_the_loop_thread_and_a_full_queue_drops(tmp_path: Path) -> None:
    """Samples reach handlers only through the loop; past QUEUE_DEPTH they are dropped and
    counted, while `post()` is never dropped."""
    import threading

    from placemate.runtime.config import BusConfig
    from placemate.runtime.node import QUEUE_DEPTH, Node

    node = Node("solo", f"placemate/test-{tmp_path.name}", BusConfig(connect=(), listen=()))
    try:
        seen: list[tuple[int, threading.Thread]] = []
        node.subscribe(ArmCommand, lambda m, h: seen.append((m.id, threading.current_thread())))
        extra = 10
        for i in range(QUEUE_DEPTH + extra):  # no loop runs yet, so the queue fills
            node.publish(ArmCommand(id=i, kind="home", xy=None))
        deadline = time.monotonic() + 10
        while node.dropped < extra:
            assert time.monotonic() < deadline, f"dropped {node.dropped}, expected {extra}"
            time.sleep(0.01)
        node.post(node.stop)  # the queue is full, yet this runs: after everything queued before it
        loop = threading.Thread(target=node.run)
        loop.start()
        loop.join(timeout=10)
        assert not loop.is_alive()
        assert [i for i, _ in seen] == list(range(QUEUE_DEPTH))
        assert {t for _, t in seen} == {loop}
        assert node.stats()["dropped"] == extra
    finally:
        node.close()
