"""The test's eyes on one host of tests/test_two_hosts.py.

Run inside a host's network namespace (`ip netns exec NS python -m tests.support.two_host_probe
DEPLOY`), it joins the bus there as a peer and prints what it sees as JSON lines on stdout:
liveliness changes, arm states, planner actions, committed beliefs, trial events and, with `--trials N`, the
outcome of each trial it runs. Lines carry CLOCK_MONOTONIC, which every namespace of the
machine shares, so the test can line up what both hosts saw. Runs until SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from placemate.app.trials import make_jobs, run_trials, wait_ready
from placemate.runtime.client import Client
from placemate.runtime.config import load_deploy
from placemate.runtime.messages import Action, ArmState, Belief, Header, TrialEvent

_print_lock = threading.Lock()


def emit(kind: str, **fields: Any) -> None:
    line = json.dumps({"t": time.monotonic(), "kind": kind, **fields})
    with _print_lock:
        print(line, flush=True)


def on_arm(msg: ArmState, header: Header) -> None:
    emit("arm", busy=msg.busy, last_id=msg.last_id, last_ok=msg.last_ok, error=msg.error,
         joints=[msg.joints[name] for name in sorted(msg.joints)])


def on_action(msg: Action, header: Header) -> None:
    emit("action", trial=msg.trial, step=msg.step, action=msg.kind)


def on_belief(msg: Belief, header: Header) -> None:
    if msg.committed:
        emit("belief", trial=msg.trial, step=msg.step, argmax=list(msg.argmax), p_max=msg.p_max)


def on_event(msg: TrialEvent, header: Header) -> None:
    emit("event", trial=msg.trial, event=msg.kind, step=msg.step, duration=msg.duration)


def main(argv: Sequence[str]) -> int:
    ap = argparse.ArgumentParser(prog="two_host_probe", description=__doc__)
    ap.add_argument("deploy")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--name", default="probe")
    ap.add_argument("--trials", type=int, default=0, help="run this many trials, then keep watching")
    ap.add_argument("--config", default="GYR-HF")
    ap.add_argument("--task", default="simple")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per trial")
    a = ap.parse_args(argv)
    deploy = load_deploy(a.deploy, a.set)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    client = Client(f"{a.name}-{os.getpid()}", deploy.ns, deploy.bus)
    client.node.watch_alive(lambda process, up: emit("alive", process=process, up=up))
    client.node.subscribe(ArmState, on_arm)
    client.node.subscribe(Action, on_action)
    client.node.subscribe(TrialEvent, on_event)
    client.node.subscribe(Belief, on_belief)
    emit("ready")
    try:
        if a.trials:
            wait_ready(client, deploy, timeout=90.0)
            jobs = make_jobs(deploy, [a.config], [(a.task, a.trials)], a.seed)
            for o in run_trials(client, jobs, timeout_s=a.timeout):
                emit("outcome", trial=o.job.trial, placed=o.placed, error_m=o.error_m,
                     steps=o.event.step if o.event else None, wall_s=o.wall_s)
            emit("finished")
        stop.wait()
    finally:
        client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
