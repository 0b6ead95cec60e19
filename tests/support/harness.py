"""Real processes on a real zenoh bus, isolated per test.

A `System` picks a free loopback port and a unique namespace, writes a deploy file,
starts processes (`placemate run NAME`) or the supervisor (`placemate up`) as
subprocesses in their own process groups, and only then opens the test's own zenoh
session. Everything is waited on with deadlines (liveliness tokens, messages), never
with sleeps; `close()` kills every group it started.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import msgpack

from placemate.runtime.client import Client, Inbox
from placemate.runtime.config import BusConfig
from placemate.runtime.messages import Message
from placemate.runtime.node import Node

__all__ = ["REPO", "Inbox", "System", "free_port", "robot_deploy", "system", "to_toml"]

REPO = Path(__file__).resolve().parent.parent.parent
DATA = REPO / "tests" / "data"
TESTNODE = "tests.support.testnode"


def stop_groups(procs: Iterable[subprocess.Popen[bytes]], timeout: float) -> None:
    """SIGTERM each process's group, wait up to `timeout` for each, SIGKILL the group of any
    still running."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=5)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def to_toml(d: dict[str, Any], prefix: str = "") -> str:
    """A small TOML writer for the deploy dicts tests build (tables, arrays, scalars)."""
    lines: list[str] = []
    tables: list[tuple[str, dict[str, Any]]] = []
    arrays_of_tables: list[tuple[str, list[dict[str, Any]]]] = []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays_of_tables.append((k, v))
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + to_toml(v, f"{name}.")
    for k, items in arrays_of_tables:
        for item in items:
            out += f"\n[[{prefix}{k}]]\n" + to_toml(item, f"{prefix}{k}.")
    return out


def robot_deploy(file: str = "sim.toml", **process_overrides: dict[str, Any]) -> dict[str, Any]:
    """A shipped deploy file for a test (the System adds its own bus and namespace): the face
    on a free port, and `process_overrides` merged into the processes' tables."""
    import tomllib

    d = tomllib.loads((REPO / "deploy" / file).read_text())
    d.pop("bus", None)
    d.pop("robot", None)
    d["processes"]["face"]["port"] = 0
    for table in d["processes"].values():  # files beside the shipped deploy file, now read from tmp
        path = table.get("path")
        if isinstance(path, str) and (REPO / "deploy" / path).exists():
            table["path"] = str(REPO / "deploy" / path)
    for name, table in process_overrides.items():
        d["processes"].setdefault(name, {}).update(table)
    return d


class System:
    """A deploy file, the processes started from it, and the test's own bus node."""

    def __init__(self, tmp: Path, deploy: dict[str, Any] | None = None) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.ns = f"placemate/test-{uuid.uuid4().hex[:10]}"
        endpoint = f"tcp/127.0.0.1:{self.port}"
        self.deploy: dict[str, Any] = {
            "bus": {"connect": [endpoint], "router_listen": [endpoint]},
            "robot": {"namespace": self.ns},
            "processes": {},
        }
        for k, v in (deploy or {}).items():
            if isinstance(v, dict) and k in self.deploy:
                self.deploy[k].update(v)
            else:
                self.deploy[k] = v
        self.path = tmp / "deploy.toml"
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}
        self.node: Node | None = None
        self.client: Client | None = None
        self.run_dir = tmp / "run"
        self.state_dir = tmp / "state"
        self.supervised = False

    def write(self) -> Path:
        for name, table in self.deploy["processes"].items():
            if table.get("kind", name) == "testnode":  # not a process placemate installs
                table.setdefault("module", TESTNODE)
        self.path.write_text(to_toml(self.deploy))
        return self.path

    def _spawn(self, label: str, args: list[str]) -> subprocess.Popen[bytes]:
        self.write()
        log = self.tmp / f"{label}.log"
        self.logs[label] = log
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with open(log, "ab") as out:
            p = subprocess.Popen(
                [sys.executable, "-m", "placemate.app.cli", *args],
                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True, cwd=REPO, env=env,
            )
        self.procs[label] = p
        return p

    def start(self, name: str, *sets: str) -> subprocess.Popen[bytes]:
        """Start one process directly (no supervisor); the test's node is the router."""
        # --parent-pid (here and in `up`): it follows a test run killed before its teardown
        args = ["run", name, "--deploy", str(self.path), "--run-dir", str(self.run_dir),
                "--state-dir", str(self.state_dir), "--parent-pid", str(os.getpid())]
        for s in sets:
            args += ["--set", s]
        return self._spawn(name, args)

    def up(self, *sets: str) -> subprocess.Popen[bytes]:
        """Start the supervisor; it hosts the router and the test's node joins as a peer."""
        self.supervised = True
        args = ["up", str(self.path), "--run-dir", str(self.run_dir), "--state-dir", str(self.state_dir),
                "--parent-pid", str(os.getpid())]
        for s in sets:
            args += ["--set", s]
        return self._spawn("supervisor", args)

    def open(self) -> Node:
        """Open the test's node (after the processes are started) and run its loop."""
        bus = BusConfig(connect=tuple(self.deploy["bus"]["connect"]),
                        router_listen=tuple(self.deploy["bus"]["router_listen"]))
        self.client = Client("test", self.ns, bus if self.supervised else bus.as_router())
        self.node = self.client.node
        if self.supervised:
            self.wait_alive("supervisor")
        return self.node

    def _client(self) -> Client:
        assert self.client is not None, "open() the system first"
        return self.client

    def wait_alive(self, name: str, alive: bool = True, timeout: float = 30.0) -> None:
        label = "supervisor" if self.supervised else name
        self._client().wait_alive([name], alive, timeout,
                                  describe=lambda n: f"; log:\n{self.log_tail(label)}")

    def alive(self, name: str) -> bool:
        return self._client().alive(name)

    def inbox(self, msg_type: type[Any], suffix: str | None = None) -> Inbox[Any]:
        return self._client().inbox(msg_type, suffix)

    def publish(self, msg: Message) -> None:
        self._client().publish(msg)

    def publish_raw(self, suffix: str, payload: bytes) -> None:
        self._client().publish_raw(suffix, payload)

    def stats(self, process: str, timeout: float = 5.0) -> dict[str, Any]:
        assert self.node is not None
        for _, data in self.node.query(f"stats/{process}", timeout=timeout):
            out: dict[str, Any] = msgpack.unpackb(data, raw=False)
            return out
        raise TimeoutError(f"no stats from {process}")

    def log_tail(self, name: str, lines: int = 40) -> str:
        log = self.logs.get(name)
        if log is None or not log.exists():
            return "(no log)"
        return "\n".join(log.read_text(errors="replace").splitlines()[-lines:])

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        p = self.procs[name]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, sig)

    def close(self) -> None:
        stop_groups(self.procs.values(), timeout=5)
        for p in self.procs.values():
            # Children of the supervisor live in their own groups; make sure none is left.
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
        if self.client is not None:
            self.client.close()
        for name in self.logs:
            print(f"--- {name} log (tail) ---\n{self.log_tail(name)}")


def start_planner_with_file_arm(system: System, cache: Path, **planner: object) -> None:
    """The planner and the arm on its file driver, without a supervisor; the test plays the
    person's tracker and speech, publishing as "test"."""
    system.deploy["processes"]["planner"] = {"step_period": 0.3, "pointing_sources": ["tracking", "test"],
                                             "speech_sources": ["speech", "test"], **planner}
    system.deploy["processes"]["arm"] = {"driver": "file", "time_scale": 20.0, "cache_dir": str(cache),
                                         "path": str(system.tmp / "arm.jsonl")}
    system.start("arm")
    system.start("planner")
    system.open()
    system.wait_alive("arm", timeout=60)
    system.wait_alive("planner", timeout=60)


@contextlib.contextmanager
def system(tmp: Path, deploy: dict[str, Any] | None = None) -> Iterator[System]:
    s = System(tmp, deploy)
    try:
        yield s
    finally:
        s.close()
