"""The zenoh session, built from a deploy file's `[bus]` section, and typed keys.

The default keeps every byte on loopback: multicast scouting is off, each process
listens on an ephemeral loopback port and connects to the supervisor's router on
a loopback port. Peers then find each other through the router (gossip) and talk
directly.

Secure mode (`bus.tls_dir`, see deploy/secure.toml and docs/security.md): every link is
mutual TLS with the certificates of `placemate certs`, each process proving its name, and
the router's access control admits puts, queryables, replies and liveliness tokens only
from their owners of `runtime.owners` (`bus.writers` may name a key's publishers instead).
The router can only filter what passes through it, so then every process is its client.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
from pathlib import Path
from typing import Any

import zenoh

from placemate.runtime import owners
from placemate.runtime.config import BusConfig
from placemate.runtime.tls import NAME_RE, OPERATOR_IDENTITY, ROUTER_IDENTITY, ca_path, cert_path, key_path

# What anyone of the robot may do under the namespace, and what only a key's owner may
# send into the router (the router forwards all of it once admitted).
OBSERVE_MESSAGES = ["declare_subscriber", "query", "liveliness_query", "declare_liveliness_subscriber"]
PUT_MESSAGES = ["put", "delete"]
SERVE_MESSAGES = ["declare_queryable", "reply"]
ALIVE_MESSAGES = ["liveliness_token"]
OWNED_MESSAGES = [*PUT_MESSAGES, *SERVE_MESSAGES, *ALIVE_MESSAGES]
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


def access_control(bus: BusConfig, ns: str, ids: owners.Identities) -> dict[str, Any]:
    """The router's rules: deny by default; any certificate of the robot's CA may subscribe
    and query under the namespace; each identity may put only on the keys it owns, declare
    only its own queryables (and reply only on them) and only its own liveliness token
    (`runtime.owners`, with `bus.writers` replacing a key's publishers) for the identities
    `ids` of the deploy file.
    Only what enters the router (ingress) is filtered; what it forwards has passed."""
    if not ns:
        raise ValueError("access control needs the robot's namespace")
    rules: list[dict[str, Any]] = [
        {"id": "observe", "permission": "allow", "flows": ["ingress", "egress"], "messages": OBSERVE_MESSAGES,
         "key_exprs": [f"{ns}/**"]},
        {"id": "forward", "permission": "allow", "flows": ["egress"], "messages": OWNED_MESSAGES,
         "key_exprs": [f"{ns}/**"]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "anyone"}]
    policies: list[dict[str, Any]] = [{"id": "everyone", "rules": ["observe", "forward"], "subjects": ["anyone"]}]
    for name, grant in owners.grants(ids, bus.writers).items():
        own: list[str] = []
        for kind, messages in (("put", PUT_MESSAGES), ("serve", SERVE_MESSAGES), ("alive", ALIVE_MESSAGES)):
            if grant[kind]:
                own.append(f"{name}-{kind}")
                rules.append({"id": own[-1], "permission": "allow", "flows": ["ingress"], "messages": messages,
                              "key_exprs": [f"{ns}/{k}" for k in grant[kind]]})
        if own:
            subjects.append({"id": name, "cert_common_names": [name]})
            policies.append({"id": f"{name}-owns", "rules": own, "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def zenoh_config(bus: BusConfig, name: str = "", ns: str = "", ids: owners.Identities | None = None) -> zenoh.Config:
    """The session config of process `name` (its certificate in secure mode) in namespace
    `ns`; a router of a secure bus enforces the owner table for the identities `ids`."""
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
    if bus.tls_dir and bus.mode == "router":
        conf.insert_json5("access_control", json.dumps(access_control(bus, ns, ids or owners.Identities())))
    return conf


# zenoh closes a dead TCP link with a 10 s linger that blocks the worker closing it; with
# the default 2 receive workers two cut links stall receiving from every host. More workers
# keep the rest flowing; ws/ links between hosts avoid the linger (docs/two-hosts.md).
# Set before the first session; a user's own ZENOH_RUNTIME wins.
os.environ.setdefault("ZENOH_RUNTIME", "(rx: (worker_threads: 8))")

M_ARENA_MAX = -8  # glibc's mallopt parameter


def _one_malloc_arena() -> None:
    """glibc gives each of zenoh's threads a malloc arena, and each keeps the buffers a large
    sample was reassembled in after the node rejected it: under 10 MB payloads a process grew
    by 40-50 MB with the default arenas and by ~30 MB with one (measured, see the flood test).
    A user's own MALLOC_ARENA_MAX wins; a no-op off glibc."""
    if "MALLOC_ARENA_MAX" in os.environ:
        return
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt(M_ARENA_MAX, 1)


_one_malloc_arena()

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


def open_session(bus: BusConfig, name: str = "", ns: str = "", ids: owners.Identities | None = None) -> zenoh.Session:
    return zenoh.open(zenoh_config(bus, name, ns, ids))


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
