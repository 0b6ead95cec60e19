"""Load: skeleton frames at 10x the Kinect rate (300 Hz) for 60 s while trials run.

The load comes the way a 300 Hz sensor's would: the tracking process's sim Kinect driver
runs at `rate = 300`, so the tracker filters and classifies every frame and publishes
every skeleton and every pointing (300 a second while the person points), and the
planner takes every pointing into its step window. (Publishing extra frames from the
test would skip the tracker and put a second, disagreeing pointer on the bus.)

Checked: the tracker keeps up (it publishes >= 95% of 300 frames a second and its loop is
never more than a second of frames behind), no process drops a message off its queue,
pointing -> belief latency stays bounded (from a trial's first pointing), the planner's step decisions come on time (the
committed belief follows the end of its observation window), and every trial succeeds.
"""

from __future__ import annotations

import math
import os
import statistics
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from placemate.app.trials import TrialOutcome, ade_of, make_jobs, run_trials
from placemate.runtime.config import load_deploy
from placemate.runtime.messages import ArmCommand, ArmState, Belief, Header, Pointing, Skeleton, TrialEvent
from placemate.runtime.supervisor import query_status
from tests.support.harness import System
from tests.system.test_hostile import CONFIG, PERSON, PROCESSES, bring_up, describe, robot_deploy, trial_ok

RATE_HZ = 300.0
LOAD_SECONDS = 60.0


class Stamps:
    """Publish stamps (and the messages, for pointings and beliefs) as they arrive."""

    def __init__(self, keep: bool) -> None:
        self.keep = keep
        self.items: list[tuple[float, Any, str]] = []
        self.lock = threading.Lock()

    def __call__(self, msg: Any, header: Header) -> None:
        with self.lock:
            self.items.append((header.stamp, msg if self.keep else None, header.src))

    def since(self, t0: float) -> list[tuple[float, Any, str]]:
        with self.lock:
            return [x for x in self.items if x[0] >= t0]


def cpu_seconds(pid: int) -> float:
    """User plus system CPU time of a process so far (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(values: list[float], q: float) -> float:
    return sorted(values)[min(len(values) - 1, int(q * len(values)))]


def pointing_to_belief(starts: list[tuple[float, int]], pointings: list[float],
                       beliefs: list[tuple[float, Belief]]) -> list[float]:
    """Per trial: from the first pointing after the trial started to the first belief of the
    trial that is not uniform (the planner has taken that pointing in). Between trials the
    person rests, so no earlier pointing is still on its way: a planner lagging behind its
    queue by L seconds shows here as at least L."""
    out = []
    for t_start, trial in starts:
        p = next((t for t in pointings if t > t_start), None)
        if p is None:
            continue
        b = next((t for t, b in beliefs if t > p and b.trial == trial and b.p_max > 1.5 / math.prod(b.shape)),
                 None)
        if b is not None:
            out.append(b - p)
    return out


def step_overshoot(beliefs: list[tuple[float, Belief]], states: list[tuple[float, ArmState]],
                   commands: list[tuple[float, ArmCommand]], step_period: float) -> list[float]:
    """How late each committed belief came after its observation window closed: a window
    opens when the arm reports the planner's command done (or at once after a WAIT) and
    lasts `step_period`."""
    ids = {c.id for _, c in commands}
    opened: list[float] = []
    seen: set[int] = set()
    for t, s in states:
        if s.last_id in ids and not s.busy and s.last_id not in seen:
            seen.add(s.last_id)
            opened.append(t)
    committed = [(t, b) for t, b in beliefs if b.committed]
    out = []
    for k, (t, b) in enumerate(committed):
        start = max([o for o in opened if o < t], default=None)
        prev = committed[k - 1][0] if k > 0 and committed[k - 1][1].trial == b.trial else None
        if prev is not None and (start is None or prev > start):
            start = prev  # after a WAIT the next window opens at the commit
        if start is not None and t - start < 3 * step_period:
            out.append(t - start - step_period)
    return out


@dataclass
class LoadRun:
    """What a run of trials under a skeleton rate measured."""

    outcomes: list[TrialOutcome]
    status: dict[str, Any]
    seconds: float
    frame_rate: float
    pointing_rate: float
    belief_rate: float
    latency: list[float]  # pointing -> belief, s, one per trial
    overshoot: list[float]  # step decision after its window, s, one per step
    ade: float
    step_period: float
    cpu: dict[str, float]  # share of one core per process over the run

    def report(self) -> str:
        lat, over, st = self.latency, self.overshoot, self.status
        return "\n".join([
            f"{len(self.outcomes)} trials in {self.seconds:.1f} s; skeletons {self.frame_rate:.0f} Hz, "
            f"pointings {self.pointing_rate:.0f} Hz, beliefs {self.belief_rate:.0f} Hz",
            f"tracking: max backlog {st['tracking']['max_backlog']} frames; dropped: "
            + ", ".join(f"{n} {st[n]['dropped']}" for n in PROCESSES),
            f"pointing -> belief: p50 {1000 * statistics.median(lat):.0f} ms, p95 {1000 * pct(lat, 0.95):.0f} ms, "
            f"max {1000 * max(lat):.0f} ms ({len(lat)} trials)",
            f"step decision after its window: p50 {1000 * statistics.median(over):.0f} ms, p95 "
            f"{1000 * pct(over, 0.95):.0f} ms, max {1000 * max(over):.0f} ms ({len(over)} steps)",
            f"planner's own decision timing: {st['planner'].get('decide_ms', 'not reported')}",
            "CPU (share of one core): " + ", ".join(f"{n} {100 * c:.0f}%" for n, c in self.cpu.items()),
        ])


def run_under_load(system: System, rate_hz: float, seconds: float) -> LoadRun:
    """Bring the robot up with the sim Kinect at `rate_hz` and run trials for `seconds`."""
    system.deploy.update(robot_deploy(tracking={"rate": rate_hz}))
    bring_up(system)
    assert system.client is not None and system.node is not None
    deploy = load_deploy(str(system.path), [])
    step_period = float(deploy.processes["planner"].options.step_period)
    skeletons, pointings, beliefs = Stamps(False), Stamps(False), Stamps(True)
    states, commands, events = Stamps(True), Stamps(True), Stamps(True)
    for msg_type, stamps in ((Skeleton, skeletons), (Pointing, pointings), (Belief, beliefs),
                             (ArmState, states), (ArmCommand, commands), (TrialEvent, events)):
        system.node.subscribe(msg_type, stamps)

    before = query_status(system.node)
    assert before is not None, "the supervisor did not answer"
    pids = {n: int(before[n]["pid"]) for n in PROCESSES}
    jobs = make_jobs(deploy, [CONFIG], [("simple", 40)], seed=5, person=PERSON)
    outcomes: list[TrialOutcome] = []
    cpu0 = {n: cpu_seconds(pid) for n, pid in pids.items()}
    t0 = time.time()
    for o in run_trials(system.client, jobs, timeout_s=90):
        outcomes.append(o)
        print(describe(o), flush=True)
        if time.time() - t0 >= seconds:
            break
    took = time.time() - t0
    cpu = {n: (cpu_seconds(pid) - cpu0[n]) / took for n, pid in pids.items()}
    status = query_status(system.node)
    assert status is not None, "the supervisor did not answer"
    starts = [(t, e.trial) for t, e, src in events.since(t0) if src == "planner" and e.kind == "started"]
    latency = pointing_to_belief(starts, [t for t, _, _ in pointings.since(t0)],
                                 [(t, b) for t, b, _ in beliefs.since(t0)])
    overshoot = step_overshoot([(t, b) for t, b, _ in beliefs.since(t0)],
                               [(t, s) for t, s, src in states.since(t0) if src == "arm"],
                               [(t, c) for t, c, src in commands.since(t0) if src == "planner"], step_period)
    return LoadRun(outcomes, status, took, len(skeletons.since(t0)) / took, len(pointings.since(t0)) / took,
                   len(beliefs.since(t0)) / took, latency, overshoot, ade_of(deploy), step_period, cpu)


@pytest.mark.timeout(240)
def test_trials_succeed_under_300_hz_skeletons(system: System) -> None:
    run = run_under_load(system, RATE_HZ, LOAD_SECONDS)
    print(run.report())
    status = run.status
    for name in PROCESSES:
        assert status[name]["state"] == "running" and status[name]["restarts"] == 0, (name, status[name])
        assert status[name]["dropped"] == 0, (name, status[name])
    # The load really was there, and the tracker kept up with it.
    assert run.frame_rate >= 0.95 * RATE_HZ, run.frame_rate
    assert status["tracking"]["max_backlog"] <= RATE_HZ, status["tracking"]
    # Bounded, not tuned: a process falling behind would push these up without limit.
    lat, over = run.latency, run.overshoot
    assert len(lat) >= 2 and statistics.median(lat) < 0.25 and max(lat) < run.step_period, lat
    assert len(over) >= 10 and statistics.median(over) < 0.1 and max(over) < run.step_period, over
    bad = [describe(o) for o in run.outcomes if not trial_ok(o, run.ade)]
    assert len(run.outcomes) >= 2 and not bad, bad
