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
    node = system.node
    assert node is not None
    inboxes = {t: system.inbox(t, suffix=f"echo/{t.KEY}") for t in MESSAGE_TYPES}
    for msg in SAMPLES:
        system.publish(msg)
    for msg in SAMPLES:
        try:
            inboxes[type(msg)].get(lambda m, msg=msg: m == msg, timeout=10)
        except TimeoutError as e:
            # which way it was lost: did the test node get it, and did either side count a gap
            raise AssertionError(f"no echo of {msg!r}; the test node's stats: {system.stats('testnode')}; "
                                 f"gaps the test's node counted: {node.dropped}") from e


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
    """Samples reach handlers only through the loop; while the loop is busy, zenoh's ring
    keeps the newest QUEUE_DEPTH of them, the older ones are counted as dropped (from the
    gap in the publisher's seq, by a node that covers the namespace), and `post()` is never
    dropped."""
    import threading

    from placemate.runtime.config import BusConfig
    from placemate.runtime.node import QUEUE_DEPTH, Node

    node = Node("solo", f"placemate/test-{tmp_path.name}", BusConfig(connect=(), listen=()))
    try:
        seen: list[tuple[int, threading.Thread]] = []
        first = threading.Event()

        def on_command(m: ArmCommand, _h: Header) -> None:
            seen.append((m.id, threading.current_thread()))
            first.set()

        node.subscribe(ArmCommand, on_command)
        node.cover_namespace()  # counting drops needs every key of the publisher
        loop = threading.Thread(target=node.run)
        loop.start()
        node.publish(ArmCommand(id=0, kind="home", xy=None))
        assert first.wait(10)
        release = threading.Event()
        busy = threading.Event()

        def hold_the_loop() -> None:
            busy.set()
            release.wait()

        node.post(hold_the_loop)
        assert busy.wait(10)
        extra = 10
        for i in range(1, QUEUE_DEPTH + extra + 1):  # the loop is held, so the ring fills
            node.publish(ArmCommand(id=i, kind="home", xy=None))
        node.post(node.stop)  # its wake-up pushes one more sample out; it runs all the same
        release.set()
        loop.join(timeout=10)
        assert not loop.is_alive()
        ids = [i for i, _ in seen]
        assert ids == [0] + list(range(extra + 2, QUEUE_DEPTH + extra + 1))
        assert {t for _, t in seen} == {loop}
        assert node.stats()["dropped"] == extra + 1
    finally:
        node.close()
