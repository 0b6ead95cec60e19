"""The zenoh session, built from a deploy file's `[bus]` section, and typed keys.

The default keeps every byte on loopback: multicast scouting is off, each process
listens on an ephemeral loopback port and connects to the supervisor's router on
a loopback port. Peers then find each other through the router (gossip) and talk
directly.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
MODES = ("peer", "client", "router")


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus. `router_listen` is where the supervisor's router listens."""

    mode: str = "peer"
    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    router_listen: tuple[str, ...] = (DEFAULT_ROUTER,)
    multicast: bool = False
    router_host: str = ""  # whose supervisor hosts the router ("" = any); see `placemate up --host`
    tls: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"bus.mode must be one of {', '.join(MODES)}; got {self.mode!r}")

    def as_router(self) -> BusConfig:
        """The config of the session that hosts the rendezvous point."""
        return BusConfig(
            mode="router",
            connect=(),
            listen=self.router_listen,
            router_listen=self.router_listen,
            multicast=self.multicast,
            router_host=self.router_host,
            tls=self.tls,
        )


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(bus.mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bus.multicast))
    # Retry a not-yet-running router quickly so start-up order does not matter.
    conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}')
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5("connect/exit_on_failure", "false")
    if bus.tls:
        conf.insert_json5("transport/link/tls", json.dumps(bus.tls))
    return conf


def open_session(bus: BusConfig) -> zenoh.Session:
    return zenoh.open(zenoh_config(bus))


def namespace(robot: str) -> str:
    return f"placemate/{robot}"


def key(ns: str, suffix: str) -> str:
    return f"{ns}/{suffix}"


def alive_key(ns: str, process: str) -> str:
    return f"{ns}/alive/{process}"


def stats_key(ns: str, process: str) -> str:
    return f"{ns}/stats/{process}"


STATUS_SUFFIX = "supervisor/status"


def payload_bytes(sample: Any) -> bytes:
    out: bytes = sample.payload.to_bytes()
    return out
