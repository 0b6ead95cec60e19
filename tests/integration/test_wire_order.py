"""Messages from one publisher reach the receiver's loop in their order on the wire, across
keys: another process interleaves two keys as fast as it can, and the receiver checks the
`seq` of every message it handles. In the mixed case one key carries skeletons, which the
node publishes batched, between commands, which it publishes express."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest

from placemate.runtime.config import BusConfig
from placemate.runtime.messages import ArmCommand, Header, Skeleton
from placemate.runtime.node import Node
from tests.support.harness import REPO, free_port, stop_groups

pytestmark = pytest.mark.timeout(120)

MESSAGES = 20000

# The publisher: waits for the receiver's token, puts MESSAGES messages alternating between
# two keys (commands on both, or skeletons on the second), then one on a third key, and
# stays connected until its stdin closes.
PUBLISHER = """
import sys
from placemate.runtime.client import Client
from placemate.runtime.config import BusConfig
from placemate.runtime.messages import ArmCommand, Skeleton

ns, endpoint, n, mixed = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4] == "mixed"
with Client("talker", ns, BusConfig(connect=(endpoint,))) as c:
    c.wait_alive(["receiver"])
    for i in range(n):
        if i % 2 == 0:
            c.node.publish(ArmCommand(id=i, kind="home", xy=None), suffix="order/a")
        elif mixed:
            c.node.publish(Skeleton(user=i, joints={}, confidence={}), suffix="order/b")
        else:
            c.node.publish(ArmCommand(id=i, kind="home", xy=None), suffix="order/b")
    c.node.publish(ArmCommand(id=n, kind="home", xy=None), suffix="order/end")
    sys.stdin.read()
"""


@pytest.mark.parametrize("case", ["commands", "mixed"])
def test_one_publishers_messages_keep_their_order_across_keys(tmp_path: Path, case: str) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ns = f"placemate/test-{tmp_path.name}"
    node = Node("receiver", ns, BusConfig(connect=(), router_listen=(endpoint,)).as_router())
    got: list[tuple[str, int, int]] = []  # (key, seq, id) in the order the loop handled them
    end = threading.Event()
    node.subscribe(ArmCommand, lambda m, h: got.append(("order/a", h.seq, m.id)), suffix="order/a")
    if case == "mixed":
        node.subscribe(Skeleton, lambda m, h: got.append(("order/b", h.seq, m.user)), suffix="order/b")
    else:
        node.subscribe(ArmCommand, lambda m, h: got.append(("order/b", h.seq, m.id)), suffix="order/b")

    def on_end(_m: ArmCommand, _h: Header) -> None:
        end.set()

    node.subscribe(ArmCommand, on_end, suffix="order/end")
    node.cover_namespace()  # so that it counts what its ring drops
    loop = threading.Thread(target=node.run, daemon=True)
    loop.start()
    node.declare_alive()
    talker = subprocess.Popen([sys.executable, "-c", PUBLISHER, ns, endpoint, str(MESSAGES), case], cwd=REPO,
                              stdin=subprocess.PIPE, start_new_session=True)
    try:
        assert end.wait(90), "the publisher's last message never arrived"
        node.post(node.stop)
        loop.join(timeout=10)
        assert {k for k, _, _ in got} == {"order/a", "order/b"}
        out_of_order = [(a, b) for a, b in zip(got, got[1:], strict=False) if b[1] <= a[1] or b[2] <= a[2]]
        assert not out_of_order, f"{len(out_of_order)} messages overtook an earlier one, first {out_of_order[0]}"
        # whatever did not arrive was dropped by the ring and counted (none, on a quiet machine)
        assert len(got) + node.dropped == MESSAGES
    finally:
        if talker.stdin is not None:
            talker.stdin.close()
        stop_groups([talker], timeout=5)
        node.close()
