"""`placemate arm recover`: the operator asks the arm to recover from its fault.

It publishes an `arm/recover` request and waits for the arm's answer on `arm/state`
(`recover_id` = the request's id), sending the request again every second until then:
a resend of an answered id is a no-op for the arm, so a request lost while the bus
links up costs nothing. Exit 0 when the arm reports no fault afterwards, 1 when it is
still faulted (the fault and why the recovery failed are printed) or did not answer,
2 for a bad deploy file.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Sequence

from placemate.runtime.client import Client
from placemate.runtime.config import ConfigError, load_deploy
from placemate.runtime.messages import ArmRecover, ArmState
from placemate.runtime.owners import publishers

RESEND_S = 1.0
FIRST_STATE_S = 15.0  # the arm publishes its state 20 times a second


def recover(deploy_path: str, sets: Sequence[str], timeout: float) -> int:
    deploy = load_deploy(deploy_path, sets)
    # a client of the router only, as `placemate status`: a peer would link to every process
    bus = dataclasses.replace(deploy.bus, mode="client", listen=()) if deploy.bus.mode == "peer" else deploy.bus
    rid = time.time_ns() // 1_000_000  # a new id per request: the arm ignores a repeat of the last
    deadline = time.monotonic() + timeout
    with Client(f"arm-recover-{os.getpid()}", deploy.ns, bus) as client:
        states = client.inbox(ArmState, sources=publishers(ArmState.KEY))
        wait = min(timeout, FIRST_STATE_S)
        try:
            before = states.get(timeout=wait)
        except TimeoutError:
            print(f"no arm state on {deploy.ns}/arm/state within {wait:g} s (is the robot up with this "
                  "deploy file?)", file=sys.stderr)
            return 1
        print(f"the arm reports {'no fault' if before.fault is None else 'the fault: ' + before.fault}; "
              f"asking it to recover (request {rid})")
        while True:
            client.publish(ArmRecover(rid))
            left = deadline - time.monotonic()
            try:
                answer = states.get(lambda s: s.recover_id == rid, timeout=max(0.0, min(RESEND_S, left)))
                break
            except TimeoutError:
                if left <= RESEND_S:
                    print(f"the arm did not answer recovery request {rid} within {timeout:g} s", file=sys.stderr)
                    return 1
    if answer.fault is not None:
        print(f"the arm is still faulted: {answer.fault}", file=sys.stderr)
        return 1
    print("recovered: the arm reports no fault" if before.fault is not None else
          "nothing to recover: the arm reports no fault")
    return 0


def cli(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="placemate arm", description="the operator's commands for the arm")
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    r = sub.add_parser("recover", help="recover the arm from its fault (a reflex, a lost connection)",
                       description="ask the arm to recover from its fault: it connects again if its link "
                                   "is gone and runs the arm's automatic error recovery (docs/arm.md)")
    r.add_argument("--deploy", default="sim", help="deploy file (TOML)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a deploy-file key")
    r.add_argument("--timeout", type=float, default=90.0,
                   help="seconds to wait for the arm's answer (a reconnect may take its connect_timeout)")
    a = p.parse_args(list(argv))
    if not a.timeout > 0:
        print(f"--timeout must be > 0 seconds; got {a.timeout}", file=sys.stderr)
        return 2
    try:
        return recover(a.deploy, a.set, a.timeout)
    except ConfigError as e:
        print(f"configuration error: {e}", file=sys.stderr)
        return 2
