"""`placemate`: one entry point, subcommands a robotics user would look for (docs/architecture.md)."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from placemate.runtime.config import ConfigError, load_deploy

# Subcommands that live beside the code they drive: module path of a `cli(argv) -> int`.
AREA_COMMANDS = {
    "eval": ("placemate.app.eval_cli", "run the thesis's evaluation (in-process or --runtime)"),
    "parse": ("placemate.processes.speech.cli", "what the language parser makes of a sentence"),
    "hear": ("placemate.processes.speech.cli", "recognise and parse one audio file"),
    "track": ("placemate.processes.tracking.cli", "pointing targets found in a skeleton recording or a video"),
    "calibrate": ("placemate.processes.tracking.calibrate", "the camera's pose on the table from an ArUco marker"),
    "faces": ("placemate.processes.face.cli", "render the face library (--sheet out.png)"),
    "certs": ("placemate.app.certs", "generate a CA and one TLS certificate per process (deploy/secure.toml)"),
    "arm": ("placemate.app.arm_cli", "the operator's commands for the arm: `arm recover` after a fault"),
}
BENCHES = {
    "bus": "placemate.app.bench_bus",
    "planner": "placemate.processes.planner.bench",
    "tracking": "placemate.processes.tracking.bench",
    "speech": "placemate.processes.speech.bench",
    "arm": "placemate.processes.arm.bench",
    "face": "placemate.processes.face.bench",
    "pipeline": "placemate.app.bench_pipeline",
}
DEFAULT_DEPLOY = "sim"


def _deploy_args(p: argparse.ArgumentParser, positional: bool = True) -> None:
    if positional:
        p.add_argument("deploy", nargs="?", default=DEFAULT_DEPLOY, help="deploy file (TOML)")
    else:
        p.add_argument("--deploy", default=DEFAULT_DEPLOY, help="deploy file (TOML)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a deploy-file key, e.g. processes.arm.driver=file")


def cmd_run(a: argparse.Namespace) -> int:
    from placemate.runtime.process import run

    return run(a.name, a.deploy, a.set, a.run_dir, a.parent_pid, a.state_dir)


def cmd_up(a: argparse.Namespace) -> int:
    from placemate.runtime.supervisor import up

    return up(a.deploy, a.set, a.run_dir, a.host, a.state_dir, a.parent_pid)


def cmd_check(a: argparse.Namespace) -> int:
    try:
        deploy = load_deploy(a.deploy, a.set)
    except ConfigError as e:
        print(f"{a.deploy}: {e}", file=sys.stderr)
        return 2
    from placemate.runtime.checks import check

    findings = check(deploy, a.host)
    for f in findings:
        print(f"{a.deploy}: {'' if f.error else 'warning: '}{f}", file=sys.stderr)
    if any(f.error for f in findings):
        return 2
    procs = ", ".join(f"{n} ({p.driver or '-'})" for n, p in deploy.processes.items())
    print(f"{a.deploy}: ok; namespace {deploy.ns}; processes: {procs}")
    return 0


def _client(deploy_path: str, sets: Sequence[str], name: str) -> Any:
    from placemate.runtime.node import Node

    deploy = load_deploy(deploy_path, sets)
    return Node(f"{name}-{os.getpid()}", deploy.ns, deploy.bus), deploy


def cmd_status(a: argparse.Namespace) -> int:
    import dataclasses

    from placemate.runtime.node import Node
    from placemate.runtime.supervisor import query_status

    deploy = load_deploy(a.deploy, a.set)
    # a client of the router only: a peer would also link to every process, and closing a
    # link to a stopped one takes seconds
    bus = dataclasses.replace(deploy.bus, mode="client", listen=()) if deploy.bus.mode == "peer" else deploy.bus
    node = Node(f"status-{os.getpid()}", deploy.ns, bus)
    try:
        status = query_status(node, timeout=a.timeout)
    finally:
        node.close()
    if status is None:
        print("no supervisor answered (is `placemate up` running with this deploy file?)",
              file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(status, indent=2))
        return 0
    print(f"{'process':<10} {'state':<13} {'pid':>7} {'restarts':>8} {'uptime':>8}  rejected")
    for name, s in status.items():
        rej = s.get("rejected_total", "-")
        line = (f"{name:<10} {s['state']:<13} {s['pid'] or '-':>7} {s['restarts']:>8} "
                f"{s['uptime']:>7.1f}s  {rej}")
        if s["state"] == "not answering":
            ago = s.get("answered_ago")
            line += "  (never answered)" if ago is None else f"  (last answered {ago:.1f} s ago)"
        print(line)
        for fault in s.get("faults", []):  # what a process reports it cannot do (a full disk)
            print(f"{'':<10} fault: {fault}")
    return 0


def cmd_echo(a: argparse.Namespace) -> int:
    from placemate.runtime.messages import BY_KEY, decode, to_plain

    if a.key not in BY_KEY:
        print(f"unknown key {a.key!r}; keys: {', '.join(BY_KEY)}", file=sys.stderr)
        return 2
    msg_type = BY_KEY[a.key]
    node, _ = _client(a.deploy, a.set, "echo")
    count = 0

    def show(key: str, data: bytes) -> None:
        nonlocal count
        try:
            header, msg = decode(msg_type, data)
        except ValueError as e:
            print(json.dumps({"rejected": str(e)}), flush=True)
            return
        print(json.dumps({**to_plain(msg), **header.to_wire()}), flush=True)
        count += 1
        if a.count and count >= a.count:
            node.stop()

    node.subscribe_raw(a.key, show)
    try:
        node.run()
    except KeyboardInterrupt:
        pass
    finally:
        node.close()
    return 0


def cmd_pub(a: argparse.Namespace) -> int:
    from placemate.runtime.messages import BY_KEY, MessageError, from_plain

    if a.key not in BY_KEY:
        print(f"unknown key {a.key!r}; keys: {', '.join(BY_KEY)}", file=sys.stderr)
        return 2
    try:
        body = json.loads(a.json)
        msg = from_plain(BY_KEY[a.key], body)
    except json.JSONDecodeError as e:
        print(f"not JSON: {e}", file=sys.stderr)
        return 2
    except MessageError as e:
        print(f"invalid {a.key} message: {e}", file=sys.stderr)
        return 2
    node, _ = _client(a.deploy, a.set, "pub")
    try:
        _wait_for_peers(node, a.wait)
        node.publish(msg)
        print(f"published on {node.ns}/{a.key}")
    finally:
        node.close()
    return 0


def _wait_for_peers(node: Any, timeout: float) -> None:
    """Give the new session a moment to learn its subscribers: wait for any liveliness."""
    seen = threading.Event()
    node.watch_alive(lambda process, alive: seen.set())
    t = threading.Thread(target=node.run, daemon=True)
    t.start()
    seen.wait(timeout)
    node.stop()
    t.join(timeout=1)


def cmd_bench(a: argparse.Namespace) -> int:
    mod = importlib.import_module(BENCHES[a.name])
    result: dict[str, Any] = mod.bench(driver=a.driver) if a.driver else mod.bench()
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=2)
        print(f"wrote {a.json}")
    return 0


def cmd_trial(a: argparse.Namespace) -> int:
    from placemate.app.trials import cli_trial

    return int(cli_trial(a))


def cmd_demo(a: argparse.Namespace) -> int:
    from placemate.app.demo import demo

    return int(demo(a))


def _face_drawer() -> Callable[[str, int], bytes] | None:
    """The face for the Foxglove `/face` channel, if the foxglove extra is installed."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        return None
    from placemate.processes.viz.face import FaceJpegs

    return FaceJpegs()


def cmd_record(a: argparse.Namespace) -> int:
    from placemate.runtime.recording import record

    return int(record(a, _face_drawer()))


def cmd_replay(a: argparse.Namespace) -> int:
    from placemate.runtime.recording import replay

    return int(replay(a))


def cmd_export(a: argparse.Namespace) -> int:
    from placemate.runtime.recording import export

    return int(export(a, _face_drawer() if a.foxglove else None))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="placemate", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, fn: Callable[[argparse.Namespace], int], help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(fn=fn)
        return p

    p = add("up", cmd_up, "run the supervisor and every process of a deploy file")
    _deploy_args(p)
    p.add_argument("--run-dir", default="", help="folder for this run's logs (default .placemate/runs/<time>)")
    p.add_argument("--state-dir", default="", help="folder for what outlives a run: checkpoints, caches "
                                                   "(default .placemate/state/<deploy>-<robot>-<digest>)")
    p.add_argument("--host", default=os.environ.get("PLACEMATE_HOST", ""),
                   help="run only the processes whose `host` is this (and those that name none)")
    p.add_argument("--parent-pid", type=int, default=0, help=argparse.SUPPRESS)
    p = add("run", cmd_run, "run one process (what the supervisor starts)")
    p.add_argument("name")
    _deploy_args(p, positional=False)
    p.add_argument("--run-dir", default="", help="the run folder (logs, outputs)")
    p.add_argument("--state-dir", default="", help="what outlives a run (checkpoints, caches); "
                                                   "default .placemate/state/<deploy>-<robot>-<digest>")
    p.add_argument("--parent-pid", type=int, default=0, help=argparse.SUPPRESS)
    p = add("check", cmd_check, "validate a deploy file and what it names on this machine (exit 2 naming the bad key)")
    _deploy_args(p)
    p.add_argument("--host", default=os.environ.get("PLACEMATE_HOST", ""),
                   help="check as `placemate up --host` would run here")
    p = add("status", cmd_status, "what the supervisor reports")
    _deploy_args(p, positional=False)
    p.add_argument("--json", action="store_true")
    p.add_argument("--timeout", type=float, default=3.0)
    p = add("echo", cmd_echo, "print decoded messages on a key as JSON lines")
    p.add_argument("key", help="a key under the namespace, e.g. planner/belief")
    p.add_argument("--count", type=int, default=0, help="stop after this many messages")
    _deploy_args(p, positional=False)
    p = add("pub", cmd_pub, "validate and publish one message given as JSON")
    p.add_argument("key")
    p.add_argument("json")
    p.add_argument("--wait", type=float, default=1.0, help="seconds to wait for peers first")
    _deploy_args(p, positional=False)
    p = add("bench", cmd_bench, "run a benchmark and print its figures")
    p.add_argument("name", choices=sorted(BENCHES))
    p.add_argument("--json", default="")
    p.add_argument("--driver", default="",
                   help="arm: pybullet (the default) or franka; tracking: sim (the default) or camera")
    p = add("trial", cmd_trial, "run trials with the simulated person on a running system")
    p.add_argument("--config", default="GYR-HF")
    p.add_argument("--task", default="simple", choices=["simple", "complex"])
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--person", default="", help="simulated person's parameters key=value,...")
    p.add_argument("--person-id", default="",
                   help="who the trials are with: the planner learns and keeps a profile per id")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per trial")
    p.add_argument("--json", default="")
    _deploy_args(p, positional=False)
    p = add("demo", cmd_demo, "bring up deploy/sim.toml, run trials, print results")
    p.add_argument("--keep", action="store_true", help="leave the system running afterwards")
    p.add_argument("--simple", type=int, default=5)
    p.add_argument("--complex", type=int, default=5)
    p.add_argument("--seed", type=int, default=1)
    _deploy_args(p, positional=False)
    p = add("record", cmd_record, "record every message under the namespace to MCAP")
    p.add_argument("out")
    p.add_argument("--duration", type=float, default=0.0, help="seconds (0 = until Ctrl-C)")
    p.add_argument("--export-json", default="", help="also write the recording as JSON lines")
    _deploy_args(p, positional=False)
    p = add("replay", cmd_replay, "republish an MCAP recording with its timing")
    p.add_argument("mcap")
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--only", action="append", default=[], help="replay only these keys")
    p.add_argument("--wait-for", action="append", default=[], metavar="PROCESS",
                   help="wait for this process's liveliness before replaying")
    _deploy_args(p, positional=False)
    p = add("export", cmd_export, "write an MCAP recording as JSON lines, or with Foxglove channels")
    p.add_argument("mcap")
    p.add_argument("out")
    p.add_argument("--foxglove", action="store_true",
                   help="write OUT as MCAP: the recording plus Foxglove channels (docs/foxglove.md)")
    _deploy_args(p, positional=False)
    for name, (_, help_) in AREA_COMMANDS.items():
        sub.add_parser(name, help=help_, add_help=False)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in AREA_COMMANDS:
        module = AREA_COMMANDS[args[0]][0]
        # `parse` and `hear` share one module, which needs the subcommand's name
        speech = module == "placemate.processes.speech.cli"
        code: int = importlib.import_module(module).cli(args if speech else args[1:])
        return code
    a = build_parser().parse_args(args)
    try:
        code = a.fn(a)
    except ConfigError as e:
        print(f"configuration error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return int(code)


if __name__ == "__main__":
    sys.exit(main())
