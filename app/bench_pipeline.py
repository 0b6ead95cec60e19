"""`placemate bench pipeline`: with every process of `deploy/sim.toml` running on this
machine, the latency from a skeleton frame to the preview belief that includes it.

A frame's time is the stamp of the pointing message the tracker derives from it (the
tracker publishes it first, before the frame's skeleton); the belief that includes it
is the first preview the planner publishes after that stamp. Beside it, measured in
the same run: the bus floor (that pointing message's own delivery to this client) and
the thesis's feedback period (5-10 Hz) for scale. The system runs twice in the same
run: without the viz process, then with it serving a Foxglove viewer (a WebSocket client
here, subscribed to every channel), so the live view's cost is measured against its own
baseline.
"""

from __future__ import annotations

import bisect
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from placemate.app.trials import wait_ready
from placemate.runtime.client import Client
from placemate.runtime.config import load_deploy
from placemate.runtime.messages import Belief, Goal, Header, Pointing, Scenario, TrialControl, TrialEvent

SECONDS = 12.0
DEPLOY = "sim"


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def isolated_sets() -> list[str]:
    """Overrides that give a run its own port, namespace and display port."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    return [f'bus.connect=["{endpoint}"]', f'bus.router_listen=["{endpoint}"]',
            f'robot.namespace="placemate/bench-{uuid.uuid4().hex[:8]}"', "processes.face.port=0"]


class FoxgloveViewer:
    """A WebSocket client subscribed to every channel the viz process advertises, counting
    the messages it receives (what a Foxglove window asks of the live view)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.received = 0
        self.connected = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        if not self.connected.wait(15):
            raise RuntimeError(f"no Foxglove viewer could connect to {url}")

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        with contextlib.suppress(ConnectionClosed), connect(self.url, subprotocols=["foxglove.sdk.v1"]) as ws:
            self._ws = ws
            self.connected.set()
            next_id = 1
            for frame in ws:
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op.get("op") == "advertise":
                        subs = [{"id": next_id + i, "channelId": c["id"]} for i, c in enumerate(op["channels"])]
                        next_id += len(subs)
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                else:
                    self.received += 1

    def close(self) -> None:
        self._ws.close()
        self._thread.join(timeout=5)


def bench() -> dict[str, Any]:
    without = measure(["processes.viz.enabled=false"], viewer=False)
    try:
        import websockets  # noqa: F401
    except ImportError:
        print("  (with the live view: no viewer connected; `pip install websockets` to connect one)")
        viewer = False
    else:
        viewer = True
    with_view = measure(["processes.viz.port=0"], viewer=viewer)
    cost = with_view["p50_ms"] / max(without["p50_ms"], 1e-6) - 1
    print(f"  the live view costs the pipeline {100 * cost:+.0f}% at p50 "
          f"({with_view['p50_ms']:.2f} ms with, {without['p50_ms']:.2f} ms without"
          + (f"; the viewer received {with_view['viewer_messages']} messages)" if viewer else ")"))
    return {"pipeline": without, "pipeline_with_live_view": with_view,
            "live_view_cost_p50": round(cost, 3)}


def measure(extra_sets: list[str], viewer: bool) -> dict[str, Any]:
    sets = isolated_sets() + extra_sets
    deploy = load_deploy(DEPLOY, sets)
    with_view = deploy.processes["viz"].enabled if "viz" in deploy.processes else False
    run_dir = Path(tempfile.mkdtemp(prefix="placemate-bench-pipeline-"))
    cmd = [sys.executable, "-m", "placemate.app.cli", "up", DEPLOY, "--run-dir", str(run_dir)]
    for s in sets:
        cmd += ["--set", s]
    with open(run_dir / "supervisor.log", "ab") as log:
        sup = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                               start_new_session=True)
    client = Client("bench-pipeline", deploy.ns, deploy.bus)
    live: FoxgloveViewer | None = None
    try:
        wait_ready(client, deploy, timeout=120)
        if with_view and viewer:
            live = FoxgloveViewer((run_dir / "viz.url").read_text().strip())
        events = client.inbox(TrialEvent)
        pointed: list[tuple[float, float]] = []  # (stamp, arrival)
        previews: list[tuple[float, float]] = []

        def on_pointing(m: Pointing, h: Header) -> None:
            pointed.append((h.stamp, time.time()))

        def on_belief(m: Belief, h: Header) -> None:
            if not m.committed:
                previews.append((h.stamp, time.time()))

        client.node.subscribe(Pointing, on_pointing)
        client.node.subscribe(Belief, on_belief)
        # A person who points all the time and never answers: the trial runs long enough.
        goal = (0.45, 0.8)
        scenario = Scenario(goals=(Goal(goal, 0),), seed=1,
                            person={"p_point": 1.0, "p_answer": 0.0, "p_refer": 0.0})
        client.publish(TrialControl(cmd="start", trial=1, config="G-HF", task="simple", scenario=scenario))
        events.get(lambda e: e.trial == 1 and e.kind == "started", timeout=30)
        shown = "with the live view" + (" and a viewer" if live else "") if with_view else "without the live view"
        print(f"pipeline: every process of {DEPLOY} running, {shown}; measuring for {SECONDS:.0f} s", flush=True)
        end = time.monotonic() + SECONDS
        while time.monotonic() < end and not any(e.kind != "started" for e in events.messages()):
            time.sleep(0.2)  # the measurement window itself
        client.publish(TrialControl(cmd="stop", trial=1, config="G-HF", task="simple"))
        p_items = list(pointed)
        b_items = list(previews)
    finally:
        if live is not None:
            live.close()
        client.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(sup.pid, signal.SIGTERM)
        sup.wait(timeout=20)
    belief_stamps = [s for s, _ in b_items]
    latencies = []
    floor = []
    for stamp, arrived in p_items:
        floor.append(arrived - stamp)
        i = bisect.bisect_left(belief_stamps, stamp)
        if i < len(b_items):
            latencies.append(b_items[i][1] - stamp)
    if not latencies:
        raise RuntimeError(f"no pointing reached a preview belief; logs in {run_dir}")
    lat = np.asarray(latencies) * 1e3
    fl = np.asarray(floor) * 1e3
    result = {"p50_ms": round(float(np.percentile(lat, 50)), 3),
              "p99_ms": round(float(np.percentile(lat, 99)), 3),
              "frames": len(latencies),
              "bus_floor_p50_ms": round(float(np.percentile(fl, 50)), 3),
              "preview_hz": round(len(b_items) / SECONDS, 1)}
    if live is not None:
        result["viewer_messages"] = live.received
    print(f"  frame -> preview belief  p50 {result['p50_ms']:7.2f} ms  p99 {result['p99_ms']:7.2f} ms "
          f"over {len(latencies)} frames (targets 5 / 20 ms)")
    print(f"  bus floor (pointing delivered to a client) p50 {result['bus_floor_p50_ms']:.2f} ms; "
          f"ratio {result['p50_ms'] / max(result['bus_floor_p50_ms'], 1e-6):.1f}x")
    print(f"  the thesis's feedback at 5-10 Hz: 100-200 ms per update, "
          f"{100 / result['p50_ms']:.0f}-{200 / result['p50_ms']:.0f}x slower; previews here at "
          f"{result['preview_hz']} Hz")
    return result
