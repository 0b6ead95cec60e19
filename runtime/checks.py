"""What `placemate up` would fail on, found before anything starts: the checks of
`placemate check`, which `up` runs too. Loading a deploy file (`runtime.config`) already
validated its keys, types and ranges; these look at the machine: files and folders the
file names, certificates, endpoints and whether their ports are free. Nothing is created
or changed.
"""

from __future__ import annotations

import dataclasses
import errno
import os
import re
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from placemate.runtime import bus as busmod
from placemate.runtime.config import DEPLOY_PATH, BusConfig, Deploy

# zenoh endpoints: PROTOCOL/HOST:PORT (an optional #metadata), or a unix socket's path
ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})(#.*)?$")
UNIX_RE = re.compile(r"^unixsock-stream/.+$")
ENCRYPTED = ("tls", "quic")
ANY_ADDRESS = ("0.0.0.0", "::", "[::]")


@dataclass(frozen=True)
class Finding:
    """One problem: `key` is the dotted deploy-file key at fault; an error stops `up`."""

    key: str
    message: str
    error: bool = True

    def __str__(self) -> str:
        return f"{self.key}: {self.message}"


def check(deploy: Deploy, host: str = "", folders: dict[str, Path] | None = None) -> list[Finding]:
    """Every finding about `deploy` as run on this machine (by `up --host host`), errors
    first; `folders` (what -> path) are folders the run will write, such as the run and
    state folders."""
    out: list[Finding] = []
    bus = deploy.bus
    out += _endpoints(bus)
    hosts_router = not host or bus.router_host in ("", host)
    if hosts_router and not any(f.key.startswith("bus.router_listen") for f in out):
        out += [f for e in bus.router_listen if (f := _port_free("bus.router_listen", e)) is not None]
    processes = {n: p for n, p in deploy.processes.items() if p.enabled and (not host or p.host in ("", host))}
    if bus.tls_dir:
        out += _certificates(bus, [*processes, "supervisor"], deploy.source)
    for name, p in processes.items():
        for part in (p.options, p.driver_config):
            if dataclasses.is_dataclass(part):
                out += _process_part(f"processes.{name}", part)
    for what, folder in (folders or {}).items():
        problem = _unwritable(folder)
        if problem:
            out.append(Finding(f"--{what}-dir", f"{folder}: {problem}"))
    out += _warnings(bus)
    return sorted(out, key=lambda f: not f.error)


def _endpoints(bus: BusConfig) -> list[Finding]:
    out = []
    for name in ("connect", "listen", "router_listen"):
        for i, e in enumerate(getattr(bus, name)):
            m = ENDPOINT_RE.match(e)
            if not (m and 0 <= int(m.group(3)) <= 65535) and not UNIX_RE.match(e):
                out.append(Finding(f"bus.{name}[{i}]", f"{e!r} is not an endpoint; write PROTOCOL/HOST:PORT, "
                                                       "e.g. tcp/127.0.0.1:7447 (protocols tcp, udp, tls, quic, ws)"))
    return out


def _host_port(endpoint: str) -> tuple[str, str, int] | None:
    m = ENDPOINT_RE.match(endpoint)
    if not m:
        return None
    return m.group(1), m.group(2).strip("[]"), int(m.group(3))


def _port_free(key: str, endpoint: str) -> Finding | None:
    """Can this machine listen on `endpoint` now? (zenoh listens with SO_REUSEADDR too.)"""
    parsed = _host_port(endpoint)
    if parsed is None or parsed[2] == 0:
        return None
    protocol, address, port = parsed
    kind = socket.SOCK_DGRAM if protocol in ("udp", "quic") else socket.SOCK_STREAM
    return _bind(key, address, port, kind, f"{endpoint!r}")


def _bind(key: str, address: str, port: int, kind: int, what: str) -> Finding | None:
    try:
        infos = socket.getaddrinfo(address or None, port, type=kind)
    except socket.gaierror as e:
        return Finding(key, f"{what}: cannot resolve {address!r} ({e.strerror})")
    family, _, _, _, sockaddr = infos[0]
    with socket.socket(family, kind) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(sockaddr)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                return Finding(key, f"{what}: port {port} is in use (another `placemate up`, or another "
                                    f"program: `ss -ltnup 'sport = :{port}'`); choose a free port")
            if e.errno == errno.EADDRNOTAVAIL:
                return Finding(key, f"{what}: {address} is not an address of this machine")
            return Finding(key, f"{what}: cannot listen on {address}:{port} ({e.strerror})")
    return None


def _certificates(bus: BusConfig, names: list[str], source: str) -> list[Finding]:
    folder = Path(bus.tls_dir)
    if not folder.is_dir():
        return [Finding("bus.tls_dir", f"{folder} is not a folder; make the robot's certificates with "
                                       f"`placemate certs {bus.tls_dir} --deploy {source or 'DEPLOY_FILE'}`")]
    out = []
    for name in names:
        try:
            busmod.tls_section(bus.as_router() if name == "supervisor" else bus, name)
        except ValueError as e:
            out.append(Finding("bus.tls_dir", str(e).removeprefix("bus.tls_dir: ")))
            continue
        if busmod.tls_identity(bus.as_router() if name == "supervisor" else bus, name) != name:
            # the operator's certificate would connect, but may not declare the process alive
            out.append(Finding("bus.tls_dir", f"no certificate of its own for {name!r} in {folder}; make one "
                                              f"with `placemate certs {bus.tls_dir} --name {name}`"))
    return list(dict.fromkeys(out))  # the CA's absence is the same finding for every name


def _process_part(where: str, part: Any) -> list[Finding]:
    """Files a process reads and folders it writes (the `DEPLOY_PATH` fields: `*_dir` is a
    folder it makes, any other an input), and the port it serves (`bind` and `port`)."""
    out = []
    for f in dataclasses.fields(part):
        value = getattr(part, f.name)
        if f.metadata != DEPLOY_PATH or not value:
            continue
        if f.name.endswith("_dir"):
            problem = _unwritable(Path(value))
            if problem:
                out.append(Finding(f"{where}.{f.name}", f"{value}: {problem}"))
        elif not Path(value).exists():
            out.append(Finding(f"{where}.{f.name}", f"{value} not found (relative paths are from the deploy "
                                                    "file's folder)"))
    bind, port = getattr(part, "bind", None), getattr(part, "port", None)
    if isinstance(bind, str) and isinstance(port, int):
        if port:
            found = _bind(f"{where}.port", "" if bind in ANY_ADDRESS else bind, port, socket.SOCK_STREAM,
                          f"{bind}:{port}")
            if found:
                out.append(found)
        if bind in ANY_ADDRESS:
            out.append(Finding(f"{where}.bind", f'"{bind}" serves on every network this machine is on, to '
                                                "anyone there; bind 127.0.0.1 unless it must be reached from "
                                                "elsewhere (docs/security.md)", error=False))
    return out


def _unwritable(folder: Path) -> str:
    """Why a folder cannot be made or written, or "" if it can."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        return f"cannot be made: {probe} is not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"cannot be {'written' if probe == folder else 'made'}: {probe} is not writable"
    return ""


def _warnings(bus: BusConfig) -> list[Finding]:
    out = []
    for name in ("connect", "listen", "router_listen"):
        for i, e in enumerate(getattr(bus, name)):
            parsed = _host_port(e)
            if parsed is None:
                continue
            protocol, address, _ = parsed
            if protocol not in ENCRYPTED and not address.startswith(busmod.LOOPBACK_HOSTS) and address != "::1":
                out.append(Finding(f"bus.{name}[{i}]", f"{e!r} is a link off this machine without encryption or "
                                                       "authentication: anyone on that network can read and "
                                                       "command the robot; use TLS as deploy/secure.toml does "
                                                       "(docs/security.md)", error=False))
    for w in busmod.link_warnings(bus):  # "bus.KEY: message"
        key, _, message = w.partition(": ")
        out.append(Finding(key, message, error=False))
    return out
