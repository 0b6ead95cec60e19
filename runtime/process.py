"""The common main loop of every placemate process.

`python -m placemate.runtime.process NAME --deploy FILE` (what the supervisor starts,
also `placemate run`) loads the deploy file, opens the node, lets the
process wire itself (`ProcessSpec.start`), declares liveliness once ready, and runs
the loop until SIGTERM/SIGINT. A fatal error is logged with its reason and exits 1;
a configuration error exits 2. A child of the supervisor exits by itself when the
supervisor dies, so no process is ever orphaned.
"""

from __future__ import annotations

import argparse
import ctypes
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

from placemate.runtime.config import ConfigError, Deploy, ProcessConfig, load_deploy, process_spec
from placemate.runtime.node import Node

LOG_FORMAT = "%(asctime)s.%(msecs)03d %(procname)s %(levelname)s %(message)s"
LOG_DATE = "%H:%M:%S"
EXIT_FATAL = 1
EXIT_CONFIG = 2
PR_SET_PDEATHSIG = 1


@dataclass
class Context:
    """What a process gets to wire itself: its node, its config, the whole deploy."""

    name: str
    node: Node
    deploy: Deploy
    config: ProcessConfig
    log: logging.Logger
    run_dir: Path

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


def _die_with_parent(parent_pid: int, on_parent_gone: Callable[[], None]) -> None:
    """Ask the kernel for SIGTERM when the parent dies, and watch for it too (the
    signal is tied to the parent thread, and the parent may already be gone)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                on_parent_gone()
                return
            time.sleep(0.2)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def run(name: str, deploy_path: str, sets: Sequence[str] = (), run_dir: str = "",
        parent_pid: int = 0) -> int:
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
    stop_fn: Stop | None = None

    def request_stop(*_: Any) -> None:
        node.stop()

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    def parent_gone() -> None:
        log.warning("supervisor gone; stopping")
        node.stop()

    if parent_pid:
        _die_with_parent(parent_pid, parent_gone)
    rdir = Path(run_dir) if run_dir else Path(".placemate") / "runs" / "adhoc"
    rdir.mkdir(parents=True, exist_ok=True)
    code = 0
    try:
        ctx = Context(name, node, deploy, config, log, rdir)
        stop_fn = spec.start(ctx)
        node.serve_stats()
        node.declare_alive()
        log.info("ready (driver %s)", config.driver or "-")
        node.run()
        log.info("stopping")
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
        node.close()
    return code


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m placemate.runtime.process",
                                description="run one process of a deploy file (what the supervisor starts)")
    p.add_argument("name", help="the process's name in the deploy file")
    p.add_argument("--deploy", required=True, help="deploy file: a path or a bundled name such as 'sim'")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a deploy-file key, e.g. processes.arm.driver=file")
    p.add_argument("--run-dir", default="", help="the run folder (logs, outputs)")
    p.add_argument("--parent-pid", type=int, default=0, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    return run(a.name, a.deploy, a.set, a.run_dir, a.parent_pid)


if __name__ == "__main__":
    sys.exit(main())
