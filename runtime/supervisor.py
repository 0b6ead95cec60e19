"""The supervisor: starts, watches, restarts and stops the processes of a deploy file.

It hosts the bus's rendezvous router, starts each process as a child in its own
process group, counts it started when its liveliness token appears, restarts it by
its policy (never / on-failure / always, doubling delay, at most N restarts within a
window, then `failed`), prefixes each child's output with its name on the console
and copies it to `<run>/<name>.log`, and answers `ns/supervisor/status`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgpack
import zenoh

from placemate.runtime.bus import STATUS_SUFFIX, alive_key, key, stats_key
from placemate.runtime.checks import check
from placemate.runtime.config import ConfigError, Deploy, ProcessConfig, load_deploy
from placemate.runtime.node import Node
from placemate.runtime.owners import Identities
from placemate.runtime.process import STOP_DEADLINE_S, Shutdown, block_stop_signals, default_state_dir, setup_logging

log = logging.getLogger("placemate.supervisor")
POLL_S = 0.05
PROBE_S = 1.0  # how often the supervisor asks its children for their stats
NOT_ANSWERING = "not answering"
# Ask every process's queryable, and hand each reply over as it comes: by default zenoh may
# ask only one queryable, and holds replies back until all have answered (a stopped
# process never does).
EVERY_REPLY_AT_ONCE: dict[str, Any] = {"target": zenoh.QueryTarget.ALL, "consolidation": zenoh.ConsolidationMode.NONE}
KILL_WAIT_S = 2.0  # for a SIGKILLed child to be reaped


@dataclass
class Child:
    """One supervised process and its restart bookkeeping."""

    config: ProcessConfig
    state: str = "pending"  # pending, starting, running, backoff, stopped, exited, failed
    proc: subprocess.Popen[bytes] | None = None
    started_at: float = 0.0
    restarts: int = 0
    consecutive: int = 0
    restart_times: deque[float] = field(default_factory=deque)
    next_start: float = 0.0
    last_exit: int | None = None
    answered_at: float = 0.0  # when it last answered the supervisor's stats probe

    @property
    def name(self) -> str:
        return self.config.name

    def status(self) -> dict[str, Any]:
        alive = self.proc is not None and self.proc.poll() is None
        return {
            "state": self.state,
            "pid": self.proc.pid if alive and self.proc else None,
            "restarts": self.restarts,
            "uptime": round(time.monotonic() - self.started_at, 3) if alive else 0.0,
            "last_exit": self.last_exit,
            "answered_ago": round(time.monotonic() - self.answered_at, 3) if self.answered_at else None,
        }


class Supervisor:
    def __init__(self, deploy_path: str, sets: Sequence[str], deploy: Deploy, run_dir: Path,
                 host: str = "", state_dir: Path | None = None, parent_pid: int = 0) -> None:
        """`parent_pid`: stop when that process is gone (a test run that starts it)."""
        self.deploy_path = deploy_path
        self.sets = list(sets)
        self.deploy = deploy
        self.run_dir = run_dir
        self.state_dir = state_dir or default_state_dir(deploy)
        self.host = host
        self.parent_pid = parent_pid
        self.children = {n: Child(c) for n, c in deploy.processes.items()
                         if c.enabled and (not host or c.host in ("", host))}
        self.node: Node | None = None
        self._console_lock = threading.Lock()
        self.stopping = False

    # --- children ---

    def _spawn(self, child: Child) -> None:
        cmd = [sys.executable, "-m", "placemate.runtime.process", child.name, "--deploy", self.deploy_path,
               "--run-dir", str(self.run_dir), "--state-dir", str(self.state_dir), "--parent-pid", str(os.getpid())]
        for s in self.sets:
            cmd += ["--set", s]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        child.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True, env=env)
        child.started_at = time.monotonic()
        child.state = "starting"
        log.info("started %s (pid %d)", child.name, child.proc.pid)
        assert child.proc.stdout is not None
        threading.Thread(target=self._pump, args=(child.name, child.proc.stdout),
                         name=f"out-{child.name}", daemon=True).start()

    def _pump(self, name: str, stream: IO[bytes]) -> None:
        with open(self.run_dir / f"{name}.log", "ab") as logfile:
            for line in iter(stream.readline, b""):
                logfile.write(line)
                logfile.flush()
                text = line.decode(errors="replace").rstrip()
                with self._console_lock:
                    print(f"[{name:<8}] {text}", flush=True)

    def _on_alive(self, process: str, alive: bool) -> None:
        child = self.children.get(process)
        if child is None:
            return
        if alive and child.state == "starting":
            child.state = "running"
            log.info("%s is ready (%.2f s after start)", process, time.monotonic() - child.started_at)

    def _poll(self) -> None:
        now = time.monotonic()
        for child in self.children.values():
            if child.proc is not None and child.state in ("starting", "running"):
                code = child.proc.poll()
                if code is not None:
                    self._exited(child, code, now)
            elif child.state == "backoff" and now >= child.next_start and not self.stopping:
                self._spawn(child)
            if (child.state == "starting" and child.proc is not None
                    and now - child.started_at > child.config.restart.ready_timeout):
                log.error("%s did not become ready within %.0f s; killing it", child.name,
                          child.config.restart.ready_timeout)
                _kill_group(child.proc, signal.SIGKILL)

    def _exited(self, child: Child, code: int, now: float) -> None:
        child.last_exit = code
        policy = child.config.restart
        if self.stopping:
            child.state = "stopped"
            return
        failed = code != 0
        log.warning("%s exited with %s", child.name, _describe_exit(code))
        if policy.restart == "never" or (policy.restart == "on-failure" and not failed):
            child.state = "failed" if failed else "exited"
            return
        if now - child.started_at > policy.restart_window:
            child.consecutive = 0
        while child.restart_times and now - child.restart_times[0] > policy.restart_window:
            child.restart_times.popleft()
        if len(child.restart_times) >= policy.max_restarts:
            child.state = "failed"
            log.error("%s failed: %d restarts within %.0f s; giving up", child.name,
                      policy.max_restarts, policy.restart_window)
            return
        delay = min(policy.restart_delay * (2 ** child.consecutive), policy.max_restart_delay)
        child.consecutive += 1
        child.restarts += 1
        child.restart_times.append(now)
        child.next_start = now + delay
        child.state = "backoff"
        log.info("restarting %s in %.2f s (restart %d)", child.name, delay, child.restarts)

    def _probe(self) -> None:
        """Ask every child for its stats (answers land on zenoh's thread), so that `status`
        can say how long ago a process that stopped answering last did."""
        assert self.node is not None
        prefix = stats_key(self.node.ns, "")

        def on_reply(reply: Any) -> None:
            child = self.children.get(str(reply.ok.key_expr)[len(prefix):]) if reply.ok is not None else None
            if child is not None:
                child.answered_at = time.monotonic()

        self.node.session.get(prefix + "*", on_reply, timeout=PROBE_S, **EVERY_REPLY_AT_ONCE)

    def status(self) -> dict[str, Any]:
        return {name: c.status() for name, c in list(self.children.items())}

    def _status_payload(self) -> bytes:
        data: bytes = msgpack.packb(self.status(), use_bin_type=True)
        return data

    # --- lifecycle ---

    def run(self) -> int:
        for child in self.children.values():
            self._spawn(child)
        # The session opens after the first children are spawned (they retry until the
        # router is up); later restarts fork+exec at once, never touching zenoh in the child.
        bus = self.deploy.bus
        hosts_router = not self.host or bus.router_host in ("", self.host)
        name = f"supervisor-{self.host}" if self.host else "supervisor"
        ids = Identities.of(self.deploy.processes, (p.host for p in self.deploy.processes.values()))
        self.node = Node(name, self.deploy.ns, bus.as_router() if hosts_router else bus, ids)
        node = self.node
        node.watch_alive(self._on_alive)
        node.queryable(STATUS_SUFFIX, self._status_payload)
        node.every(POLL_S, self._poll)
        node.every(PROBE_S, self._probe)
        node.declare_alive()
        # Stop signals are blocked (see `up`); this thread takes them. Stopping the children
        # takes up to their stop timeouts plus a kill; past that the supervisor exits anyway
        # and the children follow it (they watch their parent).
        stop_wait = max((c.config.restart.stop_timeout for c in self.children.values()), default=0.0)
        Shutdown(node.stop, self.parent_pid, deadline=stop_wait + KILL_WAIT_S + STOP_DEADLINE_S)
        log.info("supervising %s; run folder %s; state folder %s; bus %s %s", ", ".join(self.children),
                 self.run_dir, self.state_dir, "router on" if hosts_router else "peer of",
                 ", ".join(bus.router_listen))
        try:
            node.run()
        finally:
            self.stop_all()
            node.close()
        return 0

    def stop_all(self) -> None:
        self.stopping = True
        running = [c for c in self.children.values() if c.proc is not None and c.proc.poll() is None]
        for c in running:
            assert c.proc is not None
            _kill_group(c.proc, signal.SIGTERM)
        for c in running:
            assert c.proc is not None
            try:
                c.proc.wait(timeout=c.config.restart.stop_timeout)
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop within %.1f s; killing it", c.name,
                            c.config.restart.stop_timeout)
                _kill_group(c.proc, signal.SIGKILL)
                c.proc.wait(timeout=KILL_WAIT_S)
            c.state = "stopped"
        log.info("all processes stopped")


def _kill_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)


def _describe_exit(code: int) -> str:
    if code < 0:
        return f"signal {signal.Signals(-code).name}"
    return f"code {code}"


def default_run_dir() -> Path:
    return Path(".placemate") / "runs" / time.strftime("%Y%m%d-%H%M%S")


def up(deploy_path: str, sets: Sequence[str], run_dir: str = "", host: str = "", state_dir: str = "",
       parent_pid: int = 0) -> int:
    block_stop_signals()
    setup_logging("supervisor")
    try:
        deploy = load_deploy(deploy_path, sets)
    except ConfigError as e:
        log.error("bad deploy file %s: %s", deploy_path, e)
        return 2
    rdir = Path(run_dir) if run_dir else default_run_dir()
    sdir = Path(state_dir) if state_dir else default_state_dir(deploy)
    unknown = host and not any(p.host == host for p in deploy.processes.values())
    if unknown:
        hosts = sorted({p.host for p in deploy.processes.values() if p.host})
        log.error("--host %s: no process of %s runs there; hosts: %s", host, deploy_path,
                  ", ".join(hosts) or "none (no process names a host)")
        return 2
    # what would fail once the children run is found before any of them starts
    findings = check(deploy, host, {"run": rdir, "state": sdir})
    for f in findings:
        (log.error if f.error else log.warning)("%s%s", "" if f.error else "warning: ", f)
    if any(f.error for f in findings):
        log.error("not starting: fix %s first (`placemate check %s` checks it again)", deploy_path, deploy_path)
        return 2
    rdir.mkdir(parents=True, exist_ok=True)
    return Supervisor(deploy_path, sets, deploy, rdir, host, sdir, parent_pid).run()


def query_status(node: Node, timeout: float = 3.0) -> dict[str, Any] | None:
    """The supervisor's status merged with each process's own stats (rejected counts), all
    within `timeout`: a running process whose stats do not come back in time (stopped,
    stuck) is marked "not answering", with the seconds since it last answered the
    supervisor (`answered_ago`)."""
    deadline = time.monotonic() + timeout
    replies = [r.ok for r in node.session.get(key(node.ns, STATUS_SUFFIX), timeout=timeout, **EVERY_REPLY_AT_ONCE)
               if r.ok is not None]
    if not replies:
        return None
    status: dict[str, Any] = {}
    for sample in replies:  # one supervisor per host, each for its own processes
        status.update(msgpack.unpackb(sample.payload.to_bytes(), raw=False))
    running = [n for n, s in status.items() if s.get("state") == "running"]
    _wait_for_tokens(node, running, max(0.0, deadline - time.monotonic()))
    answers = _ask_stats(node, running, max(0.1, deadline - time.monotonic()))
    for name, s in status.items():
        if name in answers:
            s.update({k: v for k, v in answers[name].items() if k not in s})
        elif name in running:
            s["state"] = NOT_ANSWERING
    return status


def _ask_stats(node: Node, names: Sequence[str], timeout: float) -> dict[str, dict[str, Any]]:
    """Each process's stats as they come, until all of `names` have answered or `timeout`."""
    prefix = f"{node.ns}/stats/"
    answers: dict[str, dict[str, Any]] = {}
    waiting = set(names)
    done = threading.Event()

    def on_reply(reply: Any) -> None:
        if reply.ok is None:
            return
        name = str(reply.ok.key_expr)[len(prefix):]
        with contextlib.suppress(Exception):
            answers[name] = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
        waiting.discard(name)
        if not waiting:
            done.set()

    if not waiting:
        return answers
    node.session.get(prefix + "*", on_reply, timeout=timeout, **EVERY_REPLY_AT_ONCE)
    done.wait(timeout)
    return dict(answers)


def _wait_for_tokens(node: Node, names: Sequence[str], timeout: float) -> None:
    """A new session learns the other processes' queryables as their declarations reach
    it; their liveliness tokens come with them, so wait for those before asking."""
    missing = set(names)
    done = threading.Event()

    def on_change(process: str, alive: bool) -> None:
        if alive:
            missing.discard(process)
        if not missing:
            done.set()

    if not missing:
        return
    prefix = alive_key(node.ns, "")
    sub = node.session.liveliness().declare_subscriber(
        prefix + "*", lambda s: on_change(str(s.key_expr)[len(prefix):], True), history=True)
    done.wait(timeout)
    sub.undeclare()
