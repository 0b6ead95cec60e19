"""The test node: subscribes to every message type, keeps the last valid one of each as its
state, and republishes it under `echo/<key>`. Used by the foundation's bus tests only."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

from placemate.runtime.messages import MESSAGE_TYPES, Header, Message, encode
from placemate.runtime.process import Context, ProcessSpec, Stop


@dataclass(frozen=True)
class TestNodeOptions:
    echo: bool = True
    crash_at_start: bool = False


def start(ctx: Context) -> Stop | None:
    if ctx.options.crash_at_start:
        raise RuntimeError("configured to crash at start (crash_at_start = true)")
    last: dict[str, Message] = {}
    received: dict[str, int] = {}

    def make_handler(key: str) -> Any:
        def on_message(msg: Message, header: Header) -> None:
            last[key] = msg
            received[key] = received.get(key, 0) + 1
            if ctx.options.echo:
                ctx.node.publish_raw(f"echo/{key}", encode(msg, ctx.node.header()))

        return on_message

    for t in MESSAGE_TYPES:
        ctx.node.subscribe(t, make_handler(t.KEY))

    def state() -> dict[str, Any]:
        digest = hashlib.sha256(repr(sorted((k, repr(v)) for k, v in last.items())).encode())
        return {"received": dict(received), "state_digest": digest.hexdigest()}

    ctx.node.serve_stats(state)
    return None


SPEC = ProcessSpec(options=TestNodeOptions, drivers={}, start=start)
