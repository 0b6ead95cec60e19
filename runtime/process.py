"""The common main loop of every placemate process.

`python -m placemate.runtime.process NAME --deploy FILE` (what the supervisor starts,
also `placemate run`) loads the deploy file, opens the node, lets the
process wire itself (`ProcessSpec.start`), declares liveliness once ready, and runs
the loop until SIGTERM/SIGINT. A fatal error is logged with its reason and exits 1;
a configuration error exits 2. A child of the supervisor exits by itself when the
supervisor dies, so no process is ever orphaned: stop signals are blocked in every thread
and taken by one `Shutdown` thread, which stops the loop and, if the process has not
ended 1.5 s later, ends it with os._exit. A process refuses to start while another of
its name holds its liveliness token.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import hashlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from placemate.runtime.bus import alive_key
from placemate.runtime.config import ConfigError, Deploy, ProcessConfig, load_deploy, process_spec
from placemate.runtime.node import Node

LOG_FORMAT = "%(asctime)s.%(msecs)03d %(procname)s %(levelname)s %(message)s"
LOG_DATE = "%H:%M:%S"
EXIT_FATAL = 1
EXIT_CONFIG = 2
PR_SET_PDEATHSIG = 1


@dataclass
class Context:
    """What a process gets to wire itself: its node, its config, the whole deploy, the run
    folder (logs and outputs of this `placemate up`) and the state folder (what must outlive
    a run: checkpoints, records of completed commands, caches; the same for every run of
    one deploy file and robot)."""

    name: str
    node: Node
    deploy: Deploy
    config: ProcessConfig
    log: logging.Logger
    run_dir: Path
    state_dir: Path

    @property
    def options(self) -> Any:
        return self.config.options

    @property
    def driver(self) -> Any:
        return self.config.driver_config


Stop = Callable[[], None]


@dataclass(frozen=True)
class ProcessSpec:
    """A process kind: its options dataclass, its drivers (name -> config dataclass,
    the first one the default) and the function that wires it to the node."""

    options: type
    drivers: Mapping[str, type]
    start: Callable[[Context], Stop | None]


def setup_logging(procname: str, level: int = logging.INFO) -> None:
    old_factory = logging.getLogRecordFactory()

    def factory(*args: Any, **kwargs: Any) -> logging.LogRecord:
        record = old_factory(*args, **kwargs)
        record.procname = procname
        return record

    logging.setLogRecordFactory(factory)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(LOG_FORMAT, LOG_DATE))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)


STOP_SIGNALS = {signal.SIGTERM, signal.SIGINT}
STOP_DEADLINE_S = 1.5  # from a stop request (or the parent's death) to os._exit at the latest
WATCH_PERIOD_S = 0.1


def block_stop_signals() -> None:
    """Block SIGTERM and SIGINT in this thread and every thread it starts from now on (zenoh's
    included), for the `Shutdown` thread to take with `sigtimedwait`: then no signal lands
    in a lock or a timed queue get. Call first thing on the main thread."""
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


class Shutdown:
    """The one thread that turns SIGTERM/SIGINT and the parent's death into `on_stop()`, and
    ends the process with os._exit if it has not ended `deadline` seconds later (a stop
    stuck in a driver, a lock, or zenoh). The parent's death also arrives as SIGTERM
    (PR_SET_PDEATHSIG); `getppid` is watched too, as the parent may be gone already.

    Threads started before the signals were blocked (numpy's, at import) may still take a
    signal; its handler only notes the signal number for this thread to act on."""

    def __init__(self, on_stop: Callable[[], None], parent_pid: int = 0, deadline: float = STOP_DEADLINE_S) -> None:
        self.on_stop = on_stop
        self.parent_pid = parent_pid
        self.deadline = deadline
        self.reason = ""
        self._since = 0.0
        self._caught = 0
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._note)
        if parent_pid:
            with contextlib.suppress(OSError):
                ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        threading.Thread(target=self._watch, name="shutdown", daemon=True).start()

    def _note(self, signum: int, _frame: Any) -> None:
        self._caught = signum

    def request(self, reason: str) -> None:
        """Stop as if signalled (a fatal error on another thread, a test)."""
        if not self.reason:
            self.reason = reason
            self._since = time.monotonic()
            # on its own thread: if stopping hangs, this one still keeps the deadline
            threading.Thread(target=self._stop, name="stop", daemon=True).start()

    def _stop(self) -> None:
        try:
            self.on_stop()
        except Exception as e:  # the deadline still ends the process
            _last_words(f"stopping failed ({e!r})")

    def _watch(self) -> None:
        while True:
            info = signal.sigtimedwait(STOP_SIGNALS, WATCH_PERIOD_S)
            # Only a stop signal counts: CPython's sigtimedwait, interrupted (a SIGSTOP then
            # SIGCONT) after its timeout passed, returns a siginfo it never filled in.
            signum = info.si_signo if info is not None else self._caught
            if signum not in STOP_SIGNALS:
                signum = self._caught
            if signum:
                self.request(signal.Signals(signum).name)
            elif self.parent_pid and os.getppid() != self.parent_pid:
                self.request("parent gone")
            if self.reason and time.monotonic() - self._since > self.deadline:
                _last_words(f"did not stop within {self.deadline} s of {self.reason}; exiting now")
                os._exit(EXIT_FATAL)


def _last_words(text: str) -> None:
    """Straight to stderr (a stuck thread may hold the logging lock), if it is still there:
    with the supervisor gone, its pipe is too."""
    with contextlib.suppress(OSError):
        os.write(2, f"{text}\n".encode())


# After reaching the router, how long to listen for its tokens (measured: they reach a new
# session within 10 ms of its connection, on a loaded machine).
TWIN_SETTLE_S = 0.2


def twin_holder(node: Node, connects: bool, connect_timeout: float = 10.0) -> str | None:
    """If another process of this name holds its liveliness token here, who (its pid as its
    stats say); None when there is none. A session that `connects` looks once it reaches a
    router (which knows every token), or after `connect_timeout` without one; the tokens
    then reach it within moments, so it listens for `TWIN_SETTLE_S`."""
    deadline = time.monotonic() + connect_timeout
    while connects and not list(node.session.info.routers_zid()) and time.monotonic() < deadline:
        time.sleep(0.05)
    seen = threading.Event()
    sub = node.session.liveliness().declare_subscriber(
        alive_key(node.ns, node.name), lambda s: seen.set() if s.kind == zenoh.SampleKind.PUT else None, history=True)
    try:
        if not seen.wait(TWIN_SETTLE_S):
            return None
    finally:
        sub.undeclare()
    for _, data in node.query(f"stats/{node.name}", timeout=2.0):
        with contextlib.suppress(Exception):
            return f"pid {msgpack.unpackb(data, raw=False)['pid']}"
    return "a process that did not say its pid"


def default_state_dir(deploy: Deploy) -> Path:
    """`.placemate/state/<deploy file>-<robot>-<digest of the deploy file's path>`: stable
    across runs, apart for two deploy files or robots."""
    digest = hashlib.sha256(deploy.source.encode()).hexdigest()[:8]
    robot = deploy.ns.replace("/", "_")
    return Path(".placemate") / "state" / f"{Path(deploy.source).stem or 'deploy'}-{robot}-{digest}"


def run(name: str, deploy_path: str, sets: Sequence[str] = (), run_dir: str = "",
        parent_pid: int = 0, state_dir: str = "") -> int:
    block_stop_signals()
    setup_logging(name)
    log = logging.getLogger(f"placemate.{name}")
    try:
        deploy = load_deploy(deploy_path, sets)
        if name not in deploy.processes:
            raise ConfigError(f"processes.{name}", f"not in {deploy_path}; has: {', '.join(deploy.processes)}")
        config = deploy.processes[name]
        spec = process_spec(config.module, f"processes.{name}")
    except ConfigError as e:
        log.error("bad configuration: %s", e)
        return EXIT_CONFIG
    try:
        node = Node(name, deploy.ns, deploy.bus)
    except ValueError as e:  # the bus section names something that is not there (certificates)
        log.error("bad configuration: %s", e)
        return EXIT_CONFIG

    shutdown = Shutdown(node.stop, parent_pid)
    holder = twin_holder(node, bool(deploy.bus.connect))
    if holder is not None:
        log.error("another %s is running here (%s); refusing to start a second one", name, holder)
        node.close()
        return EXIT_CONFIG
    rdir = Path(run_dir) if run_dir else Path(".placemate") / "runs" / "adhoc"
    sdir = Path(state_dir) if state_dir else default_state_dir(deploy)
    for what, folder in (("run", rdir), ("state", sdir)):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            log.error("bad configuration: cannot make the %s folder %s: %s", what, folder, e.strerror)
            node.close()
            return EXIT_CONFIG
    stop_fn: Stop | None = None
    code = 0
    try:
        ctx = Context(name, node, deploy, config, log, rdir, sdir)
        stop_fn = spec.start(ctx)
        node.serve_stats()
        node.declare_alive()
        log.info("ready (driver %s)", config.driver or "-")
        node.run()
        log.info("stopping (%s)", shutdown.reason or "asked to")
    except ConfigError as e:
        log.error("bad configuration: %s", e)
        code = EXIT_CONFIG
    except Exception as e:
        log.exception("fatal: %s", e)
        code = EXIT_FATAL
    finally:
        try:
            if stop_fn is not None:
                stop_fn()
        except Exception:
            log.exception("error while stopping")
            code = code or EXIT_FATAL
        try:
            node.close()
        except Exception:
            log.exception("error while closing the bus session")
            code = code or EXIT_FATAL
    return code


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m placemate.runtime.process",
                                description="run one process of a deploy file (what the supervisor starts)")
    p.add_argument("name", help="the process's name in the deploy file")
    p.add_argument("--deploy", required=True, help="deploy file: a path or a bundled name such as 'sim'")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a deploy-file key, e.g. processes.arm.driver=file")
    p.add_argument("--run-dir", default="", help="the run folder (logs, outputs)")
    p.add_argument("--state-dir", default="",
                   help="the state folder (checkpoints, caches; default .placemate/state/<deploy>-<robot>-<digest>)")
    p.add_argument("--parent-pid", type=int, default=0, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    return run(a.name, a.deploy, a.set, a.run_dir, a.parent_pid, a.state_dir)


if __name__ == "__main__":
    sys.exit(main())
