"""A bare bus member for tests/test_two_hosts.py's repeated link cuts.

`python -m tests.support.link_cut_peer DEPLOY NAME RATE [--router]` joins the bus of DEPLOY as NAME
(as the router with `--router`) with the session config every process gets, declares its
liveliness token, publishes RATE raw messages a second under `test/load/NAME` (traffic in
flight is what makes a closing TCP link linger) and prints every liveliness change it sees
as a JSON line stamped with CLOCK_MONOTONIC. Runs until SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence

from placemate.runtime.config import load_deploy
from placemate.runtime.node import Node

PAYLOAD = bytes(300)  # about an arm state's size
_print_lock = threading.Lock()


def main(argv: Sequence[str]) -> int:
    ap = argparse.ArgumentParser(prog="link_cut_peer", description=__doc__)
    ap.add_argument("deploy")
    ap.add_argument("name")
    ap.add_argument("rate", type=float, help="messages a second (0: none)")
    ap.add_argument("--router", action="store_true")
    a = ap.parse_args(argv)
    deploy = load_deploy(a.deploy)
    node = Node(a.name, deploy.ns, deploy.bus.as_router() if a.router else deploy.bus)

    def on_alive(process: str, up: bool) -> None:
        line = json.dumps({"t": time.monotonic(), "kind": "alive", "me": a.name, "process": process, "up": up})
        with _print_lock:
            print(line, flush=True)

    node.watch_alive(on_alive)
    node.subscribe_raw("test/load/*", lambda key, data: None)
    node.declare_alive()
    if a.rate > 0:
        node.every(1.0 / a.rate, lambda: node.publish_raw(f"test/load/{a.name}", PAYLOAD))
    signal.signal(signal.SIGTERM, lambda *_: node.stop())
    try:
        node.run()
    finally:
        node.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
