"""The zenoh session, built from a deploy file's `[bus]` section, and typed keys.

The default keeps every byte on loopback: multicast scouting is off, each process
listens on an ephemeral loopback port and connects to the supervisor's router on
a loopback port. Peers then find each other through the router (gossip) and talk
directly.

Secure mode (`bus.tls_dir`, see deploy/secure.toml and docs/security.md): every link is
mutual TLS with the certificates of `placemate certs`, each process proving its name, and
`bus.writers` makes the router admit a put on a listed key only from the listed names.
The router can only filter what passes through it, so then every process is its client.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import zenoh

from placemate.runtime.config import BusConfig
from placemate.runtime.messages import BY_KEY
from placemate.runtime.tls import NAME_RE, OPERATOR_IDENTITY, ROUTER_IDENTITY, ca_path, cert_path, key_path

PUT_MESSAGES = ["put", "delete"]
OTHER_MESSAGES = ["declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                  "liveliness_query", "declare_liveliness_subscriber"]
log = logging.getLogger("placemate.bus")


def tls_identity(bus: BusConfig, name: str) -> str:
    """The certificate a process presents: its own name's, else (the router) the
    supervisor's, else the operator's (tools such as `placemate trial` and `status`)."""
    folder = Path(bus.tls_dir)
    candidates = [name] if NAME_RE.match(name) else []
    candidates += [ROUTER_IDENTITY] if bus.mode == "router" else [OPERATOR_IDENTITY]
    for c in candidates:
        if cert_path(folder, c).is_file() and key_path(folder, c).is_file():
            return c
    looked = ", ".join(str(cert_path(folder, c)) for c in candidates)
    raise ValueError(f"bus.tls_dir: no certificate for {name!r} (looked for {looked}); "
                     f"make one with `placemate certs {folder} --name {name}`")


def tls_section(bus: BusConfig, name: str) -> dict[str, Any]:
    """transport/link/tls for mutual TLS with `name`'s certificate from `bus.tls_dir`."""
    folder = Path(bus.tls_dir)
    if not ca_path(folder).is_file():
        raise ValueError(f"bus.tls_dir: {ca_path(folder)} not found; make the robot's certificates "
                         f"with `placemate certs {folder}`")
    identity = tls_identity(bus, name)
    if identity != name:
        log.info("%s presents the %s certificate", name, identity)
    cert, key = str(cert_path(folder, identity)), str(key_path(folder, identity))
    return {"root_ca_certificate": str(ca_path(folder)), "enable_mtls": True, "verify_name_on_connect": True,
            "connect_certificate": cert, "connect_private_key": key,
            "listen_certificate": cert, "listen_private_key": key}


def access_control(bus: BusConfig, ns: str) -> dict[str, Any]:
    """The router's rules: deny by default; anyone (with a certificate of the robot's CA)
    may subscribe, query, reply and declare liveliness under the namespace and put on the
    wire contract's keys; a key in `bus.writers` is put only by the names listed for it.
    Only what enters the router (ingress) is filtered; what it forwards has passed."""
    if not ns:
        raise ValueError("access control needs the robot's namespace")
    open_keys = [f"{ns}/{k}" for k in BY_KEY if k not in bus.writers]
    rules: list[dict[str, Any]] = [
        {"id": "observe", "permission": "allow", "flows": ["ingress", "egress"], "messages": OTHER_MESSAGES,
         "key_exprs": [f"{ns}/**"]},
        {"id": "forward", "permission": "allow", "flows": ["egress"], "messages": PUT_MESSAGES,
         "key_exprs": [f"{ns}/**"]},
        {"id": "publish", "permission": "allow", "flows": ["ingress"], "messages": PUT_MESSAGES,
         "key_exprs": open_keys},
    ]
    subjects: list[dict[str, Any]] = [{"id": "anyone"}]
    policies: list[dict[str, Any]] = [{"id": "everyone", "rules": ["observe", "forward", "publish"],
                                       "subjects": ["anyone"]}]
    for i, (k, names) in enumerate(sorted(bus.writers.items())):
        rules.append({"id": f"write-{i}", "permission": "allow", "flows": ["ingress"], "messages": PUT_MESSAGES,
                      "key_exprs": [f"{ns}/{k}"]})
        subjects.append({"id": f"writers-{i}", "cert_common_names": list(names)})
        policies.append({"id": f"writers-of-{i}", "rules": [f"write-{i}"], "subjects": [f"writers-{i}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def zenoh_config(bus: BusConfig, name: str = "", ns: str = "") -> zenoh.Config:
    """The session config of process `name` (its certificate in secure mode) in namespace
    `ns` (what the router's access control covers)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(bus.mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bus.multicast))
    conf.insert_json5("transport/link/tx/lease", str(int(bus.lease * 1000)))
    # Retry a not-yet-running router quickly so start-up order does not matter.
    conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}')
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5("connect/exit_on_failure", "false")
    tls: dict[str, Any] = tls_section(bus, name) if bus.tls_dir else {}
    tls.update(bus.tls)
    if tls:
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    if bus.writers and bus.mode == "router":
        conf.insert_json5("access_control", json.dumps(access_control(bus, ns)))
    return conf


# zenoh closes a dead TCP link with a 10 s linger that blocks the worker closing it; with
# the default 2 receive workers two cut links stall receiving from every host. More workers
# keep the rest flowing; ws/ links between hosts avoid the linger (docs/two-hosts.md).
# Set before the first session; a user's own ZENOH_RUNTIME wins.
os.environ.setdefault("ZENOH_RUNTIME", "(rx: (worker_threads: 8))")

LOOPBACK_HOSTS = ("127.", "localhost", "[::1]")


def link_warnings(bus: BusConfig) -> list[str]:
    """What in `bus` will make a cut link between hosts go unnoticed for ~11 s: tcp/
    endpoints off loopback, whose dead links zenoh closes with a 10 s linger (ws/, tls/ and
    quic/ links showed no such delay when measured: docs/two-hosts.md)."""
    warnings = []
    for name in ("connect", "listen", "router_listen"):
        for endpoint in getattr(bus, name):
            protocol, _, address = endpoint.partition("/")
            if protocol == "tcp" and not address.startswith(LOOPBACK_HOSTS):
                warnings.append(
                    f"bus.{name}: {endpoint!r} leaves this host over tcp: when the link is cut, zenoh closes "
                    f"it with a 10 s linger, and the other host's processes stay alive here for up to ~11 s "
                    f"instead of the lease; use ws/{address} (docs/two-hosts.md)")
    return warnings


def open_session(bus: BusConfig, name: str = "", ns: str = "") -> zenoh.Session:
    return zenoh.open(zenoh_config(bus, name, ns))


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
