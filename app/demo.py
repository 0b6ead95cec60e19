"""`placemate demo`: the whole simulated robot, brought up and put through trials.

Starts the supervisor on `deploy/sim.toml`, waits for every process, prints the
display's address, runs simple and complex GYR-HF trials with the simulated person
(a line per trial, then the summary table) and stops everything, or with `--keep`
stays up until Ctrl-C for a person to watch or drive with `placemate pub`.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from placemate.app.trials import ade_of, connect, make_jobs, outcome_line, run_trials, summary_rows, wait_ready
from placemate.runtime.config import Deploy, load_deploy
from placemate.runtime.supervisor import default_run_dir

CONFIG = "GYR-HF"
READY_TIMEOUT = 120.0


def _display_address(deploy: Deploy, run_dir: Path, timeout: float = 10.0) -> str:
    """The face's web address as the face process wrote it (it may have picked a port)."""
    url_file = run_dir / "face.url"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if url_file.exists() and url_file.read_text().strip():
            return url_file.read_text().strip()
        time.sleep(0.1)  # polling for a file another process writes
    face = deploy.processes.get("face")
    if face is not None and face.driver == "web":
        return f"http://{face.driver_config.bind}:{face.driver_config.port}/"
    return "(no web display in this deploy file)"


def demo(a: argparse.Namespace) -> int:
    deploy = load_deploy(a.deploy, a.set)
    run_dir = default_run_dir()
    run_dir.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "placemate.app.cli", "up", a.deploy, "--run-dir", str(run_dir)]
    for s in a.set:
        cmd += ["--set", s]
    print(f"placemate demo: bringing up {a.deploy} (logs in {run_dir}/)", flush=True)
    with open(run_dir / "supervisor.log", "ab") as log:
        sup = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                               start_new_session=True)
    client = None
    try:
        client = connect(deploy, "demo")
        started = time.monotonic()
        try:
            wait_ready(client, deploy, timeout=READY_TIMEOUT)
        except TimeoutError as e:
            print(f"the system did not come up: {e}\nsee {run_dir}/*.log", file=sys.stderr)
            return 1
        print(f"all {len(deploy.processes)} processes up in {time.monotonic() - started:.1f} s: "
              f"{', '.join(deploy.processes)}", flush=True)
        print(f"display: {_display_address(deploy, run_dir)}", flush=True)
        jobs = make_jobs(deploy, [CONFIG], [("simple", a.simple), ("complex", a.complex)], a.seed)
        ade = ade_of(deploy)
        print(f"running {len(jobs)} {CONFIG} trials with the simulated person "
              f"(success: placed within {100 * ade:.1f} cm of the goal)", flush=True)
        outcomes = []
        for o in run_trials(client, jobs, timeout_s=120.0):
            print(outcome_line(o, ade), flush=True)
            outcomes.append(o)
        from placemate.app.evaluation import format_table

        print()
        print(format_table(summary_rows(outcomes, ade)))
        if a.keep:
            print(f"\nthe system keeps running (namespace {deploy.ns}); try\n"
                  f"  placemate echo planner/action\n  placemate status\n"
                  f"Ctrl-C stops it.", flush=True)
            stop = threading.Event()
            signal.signal(signal.SIGINT, lambda *_: stop.set())
            signal.signal(signal.SIGTERM, lambda *_: stop.set())
            while not stop.wait(1.0) and sup.poll() is None:
                pass
        return 0 if all(o.placed for o in outcomes) else 1
    finally:
        if client is not None:
            client.close()
        if sup.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(sup.pid, signal.SIGTERM)
            try:
                sup.wait(timeout=15)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(sup.pid, signal.SIGKILL)
                sup.wait(timeout=5)
        print("stopped every process", flush=True)
