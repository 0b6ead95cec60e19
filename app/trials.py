"""Trials on a running system: `placemate trial`, and what `demo` and `eval --runtime` use.

A trial is a `trial/control start` carrying the simulated person's scenario; the sim
drivers act the person out, the planner runs the trial and ends it with a
`trial/event placed` (or `aborted`). Scenarios come from the evaluator, so a trial on
the bus and a trial in-process with the same seed face the same person.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from placemate.runtime.client import Client, Inbox
from placemate.runtime.config import Deploy, load_deploy
from placemate.runtime.messages import Action, Scenario, TrialControl, TrialEvent

SYSTEM_PROCESSES = ("planner", "tracking", "speech", "arm")


@dataclass(frozen=True)
class TrialJob:
    trial: int
    config: str
    task: str
    scenario: Scenario
    person: str = ""  # the person id the planner keeps a profile by ("": unknown)


@dataclass
class TrialOutcome:
    job: TrialJob
    event: TrialEvent | None  # None: no end within the timeout
    actions: list[Action] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def placed(self) -> bool:
        return self.event is not None and self.event.kind == "placed" and self.event.xy is not None

    @property
    def error_m(self) -> float:
        if not self.placed or self.event is None or self.event.xy is None:
            return math.nan
        return math.dist(self.job.scenario.goals[-1].xy, self.event.xy)


def connect(deploy: Deploy, name: str = "trials") -> Client:
    import os

    return Client(f"{name}-{os.getpid()}", deploy.ns, deploy.bus)


def wait_ready(client: Client, deploy: Deploy, timeout: float = 60.0) -> None:
    """Wait until every enabled process of the deploy file has declared liveliness."""
    names = [n for n, p in deploy.processes.items() if p.enabled]
    client.wait_alive(names, timeout=timeout,
                      describe=lambda n: f" (alive: {', '.join(client.alive_processes()) or 'none'})")


def run_trials(client: Client, jobs: Iterable[TrialJob], timeout_s: float = 120.0,
               on_action: Callable[[Action], None] | None = None) -> Iterator[TrialOutcome]:
    """Run trials one after another on the system `client` is connected to."""
    # only the planner runs trials: anyone else's events and actions are rejected
    events: Inbox[TrialEvent] = client.inbox(TrialEvent, sources=("planner",))
    actions: Inbox[Action] = client.inbox(Action, sources=("planner",))
    for job in jobs:
        started_at = time.monotonic()
        first_action = len(actions)
        first_event = len(events)
        client.publish(TrialControl(cmd="start", trial=job.trial, config=job.config, task=job.task,
                                    scenario=job.scenario, person=job.person))
        def ends(e: TrialEvent, trial: int = job.trial) -> bool:
            return e.trial == trial and e.kind in ("placed", "aborted")

        try:
            end: TrialEvent | None = events.get(ends, timeout=timeout_s, start=first_event)
        except TimeoutError:
            client.publish(TrialControl(cmd="stop", trial=job.trial, config=job.config, task=job.task))
            end = None
        mine = [a for a in actions.messages()[first_action:] if a.trial == job.trial]
        if on_action is not None:
            for a in mine:
                on_action(a)
        yield TrialOutcome(job, end, mine, time.monotonic() - started_at)


def make_jobs(deploy: Deploy, configs: Sequence[str], task_counts: Sequence[tuple[str, int]], seed: int,
              person: str = "", first_trial: int = 1, person_id: str = "") -> list[TrialJob]:
    """Trials with the evaluator's scenarios (same seeds as `placemate eval`)."""
    from placemate.app.evaluation import EvalSettings, Evaluator, reachable_cells
    from placemate.drivers.sim.person import PersonParams

    params = PersonParams.from_overrides(person) if person else PersonParams()
    settings = EvalSettings(configs=tuple(c.split("-")[0] for c in configs), seed=seed, person=params)
    arm = deploy.processes.get("arm")
    if arm is not None and arm.driver == "franka":  # goals the Franka reaches, from its own map
        from placemate.drivers.arm import load_clearance
        from placemate.drivers.arm.kinematics import ArmGeometry

        geometry = ArmGeometry(hover_height=arm.options.hover_height)
        valid = load_clearance(arm.driver_config, deploy.table, deploy.scene, geometry).valid
    else:
        valid, _ = reachable_cells(deploy.table, deploy.scene, None)
    evaluator = Evaluator(settings, deploy.table, deploy.scene, valid)
    jobs = []
    trial = first_trial
    for task, count in task_counts:
        for i in range(count):
            for config in configs:
                jobs.append(TrialJob(trial, config, task, evaluator.scenario(task, i), person_id))
                trial += 1
    return jobs


def outcome_line(o: TrialOutcome, ade_m: float) -> str:
    ev = o.event
    if ev is None:
        return f"trial {o.job.trial:3d} {o.job.config:<7} {o.job.task:<7}  no end within the timeout"
    if not o.placed:
        return f"trial {o.job.trial:3d} {o.job.config:<7} {o.job.task:<7}  aborted at step {ev.step}"
    ok = o.error_m <= ade_m + 1e-9
    return (f"trial {o.job.trial:3d} {o.job.config:<7} {o.job.task:<7}  steps {ev.step:3d}  "
            f"time {ev.duration:6.1f} s  error {100 * o.error_m:5.1f} cm  {'success' if ok else 'MISS'}")


def summary_rows(outcomes: Sequence[TrialOutcome], ade_m: float) -> list[Any]:
    """The evaluator's table rows for trials run on the bus."""
    from placemate.app.evaluation import TrialResult, summarize

    groups: dict[tuple[str, str], list[TrialResult]] = {}
    for o in outcomes:
        ev = o.event
        placed_xy = ev.xy if (ev is not None and ev.xy is not None) else (math.nan, math.nan)
        err = o.error_m
        groups.setdefault((o.job.config, o.job.task), []).append(TrialResult(
            config=o.job.config, task=o.job.task, trial=o.job.trial, placed=o.placed,
            success=o.placed and err <= ade_m + 1e-9,
            error_cm=100 * err if o.placed else math.nan,
            time_s=ev.duration if ev is not None else o.wall_s,
            steps=ev.step if ev is not None else 0,
            goal_xy=o.job.scenario.goals[-1].xy, placed_xy=placed_xy))
    return [summarize(rows) for rows in groups.values()]


def ade_of(deploy: Deploy) -> float:
    from placemate.runtime.grid import Grid

    return float(Grid(deploy.table.size, deploy.table.grid).ade)


def cli_trial(a: argparse.Namespace) -> int:
    from placemate.app.evaluation import format_table, results_json

    deploy = load_deploy(a.deploy, a.set)
    jobs = make_jobs(deploy, [a.config], [(a.task, a.trials)], a.seed, a.person,
                     person_id=a.person_id)
    ade = ade_of(deploy)
    with connect(deploy, "trial") as client:
        try:
            wait_ready(client, deploy, timeout=30)
        except TimeoutError as e:
            print(f"the system is not running: {e}. Start it with `placemate up {a.deploy}`.",
                  file=sys.stderr)
            return 1
        outcomes = []
        for o in run_trials(client, jobs, timeout_s=a.timeout):
            print(outcome_line(o, ade), flush=True)
            outcomes.append(o)
    rows = summary_rows(outcomes, ade)
    print(format_table(rows))
    if a.json:
        Path(a.json).write_text(json.dumps(results_json(_settings_for_json(a), rows, {"runtime": True}), indent=2))
        print(f"wrote {a.json}")
    return 0 if all(o.placed for o in outcomes) else 1


def _settings_for_json(a: argparse.Namespace) -> Any:
    from placemate.app.evaluation import EvalSettings
    from placemate.drivers.sim.person import PersonParams

    params = PersonParams.from_overrides(a.person) if a.person else PersonParams()
    return EvalSettings(configs=(a.config.split("-")[0],), tasks=(a.task,), seed=a.seed, person=params,
                        trials=max(1, a.trials))
