"""`placemate eval --runtime`: the evaluator's trials through the multi-process system.

The system of a deploy file (its `sim` drivers acting the person out) is started with the
planner set to the evaluation's settings, or an already running one is used (`--attach`).
Each trial is a `trial/control start` carrying the in-process scenario
(`Evaluator.scenario`), so both modes face the same person with the same seeds; the
planner's `trial/event placed` gives the placed xy, the steps and the duration.

With sessions (`EvalSettings.session` N > 1) every session's trials carry one person id of
their own (unique to the run), so the running planner learns that person's profile between
them, as it would for a person who says who they are.

Simulated time runs `time_scale` times faster than real time: the planner's step period is
divided by it and the arm's motions are sped up by it, and durations are multiplied back.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from placemate.app.evaluation import EvalSettings, Evaluator, RowSummary, TrialResult, summarize
from placemate.app.trials import TrialJob, TrialOutcome, connect, run_trials, wait_ready
from placemate.runtime.config import Deploy, load_deploy

READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 10.0


def unscaled(deploy: Deploy) -> list[str]:
    """The enabled sim-driven processes whose driver cannot run faster than real time: no
    `time_scale`, and no reply `delay` to shorten either."""
    return [name for name in ("tracking", "speech")
            if name in deploy.processes and deploy.processes[name].enabled
            and deploy.processes[name].driver == "sim"
            and not _has_field(deploy, name, "time_scale")
            and not _has_field(deploy, name, "delay")]


def runtime_sets(settings: EvalSettings, deploy: Deploy, time_scale: float,
                 reachable_only: bool) -> list[str]:
    """The `--set` overrides that make the running planner and arm match the evaluation."""
    sets = [
        f"processes.planner.profile={settings.profile}",
        f"processes.planner.horizon={settings.horizon}",
        f"processes.planner.width={settings.width}",
        f"processes.planner.seed={settings.seed}",
        f"processes.planner.step_period={settings.step_period / time_scale}",
        f"processes.planner.reachable_only={'true' if reachable_only else 'false'}",
    ]
    for name in ("arm", "tracking", "speech"):
        if _has_field(deploy, name, "time_scale"):
            sets.append(f"processes.{name}.time_scale={time_scale}")
        elif _has_field(deploy, name, "delay"):
            # The sim speaker's reply delay is its only notion of time: shorten it.
            delay = float(deploy.processes[name].driver_config.delay) / time_scale
            sets.append(f"processes.{name}.delay={delay}")
    # The display plays no part in the trials, and its web port may be taken by a demo.
    if "face" in deploy.processes:
        sets.append("processes.face.enabled=false")
    return sets


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def _has_field(deploy: Deploy, process: str, name: str) -> bool:
    """Whether the process's chosen driver config (or its options) has a field `name`."""
    proc = deploy.processes.get(process)
    if proc is None:
        return False
    return any(dataclasses.is_dataclass(obj) and name in {f.name for f in dataclasses.fields(obj)}
               for obj in (proc.driver_config, proc.options))


@contextlib.contextmanager
def running_system(deploy_path: str, sets: Sequence[str], log_path: Path) -> Iterator[None]:
    """`placemate up` in its own process group for the duration; stopped with SIGTERM (then
    SIGKILL) at the end. Its output goes to `log_path`."""
    args = [sys.executable, "-m", "placemate.app.cli", "up", deploy_path]
    for s in sets:
        args += ["--set", s]
    log_path.parent.mkdir(parents=True, exist_ok=True)
    # A SIGTERM to the evaluation must still stop the system it started.
    previous = signal.signal(signal.SIGTERM, _exit_on_sigterm)
    with log_path.open("wb") as log:
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            yield
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            signal.signal(signal.SIGTERM, previous)


def run_runtime(
    settings: EvalSettings,
    evaluator: Evaluator,
    deploy_path: str,
    sets: Sequence[str],
    time_scale: float,
    trial_timeout_s: float,
    attach: bool,
    log_path: Path,
    progress: Callable[[int, int, str], None] | None = None,
) -> tuple[list[RowSummary], list[TrialResult]]:
    if not (math.isfinite(time_scale) and time_scale > 0):
        raise ValueError(f"time_scale: must be positive, got {time_scale}")
    base = load_deploy(deploy_path, list(sets))
    all_sets = [*sets, *runtime_sets(settings, base, time_scale, evaluator.valid is not None)]
    deploy = load_deploy(deploy_path, all_sets)  # validates the overrides before starting
    slow = unscaled(deploy)
    if time_scale != 1.0 and slow:
        raise ValueError(f"--time-scale {time_scale}: the sim driver of {', '.join(slow)} has no "
                         "time_scale and runs in real time; use --time-scale 1")
    n = settings.session
    run_id = time.strftime("%Y%m%d-%H%M%S")
    jobs = [
        TrialJob(trial=1 + (len(settings.configs) * settings.trials * ti
                            + settings.trials * ci + i) * n + k,
                 config=config, task=task, scenario=evaluator.scenario(task, i, k),
                 person=f"eval-{run_id}-{task}-{config}-{i}" if n > 1 else "")
        for ti, task in enumerate(settings.tasks)
        for ci, config in enumerate(settings.configs)
        for i in range(settings.trials)
        for k in range(n)
    ]
    system = contextlib.nullcontext() if attach else running_system(deploy_path, all_sets, log_path)
    rows: list[RowSummary] = []
    results: list[TrialResult] = []
    with system, connect(deploy, "eval") as client:
        wait_ready(client, deploy, timeout=READY_TIMEOUT_S)
        group: list[TrialResult] = []
        started = time.perf_counter()
        for done, outcome in enumerate(run_trials(client, jobs, timeout_s=trial_timeout_s), 1):
            job = outcome.job
            result = result_of(outcome, evaluator.grid.ade, time_scale)
            group.append(dataclasses.replace(result, index=(job.trial - 1) % n))
            if progress is not None:
                progress(done, len(jobs), f"{job.config} {job.task} (bus)")
            if len(group) == settings.trials * n:
                wall = time.perf_counter() - started
                if n == 1:
                    rows.append(summarize(group, wall))
                else:
                    rows.extend(summarize([r for r in group if r.index == k], wall / n, k)
                                for k in range(n))
                results.extend(group)
                group, started = [], time.perf_counter()
    return rows, results


def result_of(outcome: TrialOutcome, ade_m: float, time_scale: float) -> TrialResult:
    """A trial's metrics from the planner's end event. A trial that did not place (aborted, or
    no end within the timeout) counts as a failure, without an error, with the steps and the
    time it spent."""
    job, event = outcome.job, outcome.event
    goal = job.scenario.goals[-1].xy
    placed = outcome.placed and event is not None and event.xy is not None
    xy = event.xy if event is not None and event.xy is not None else (math.nan, math.nan)
    error = math.dist(goal, xy) if placed else math.nan
    duration = event.duration if event is not None else outcome.wall_s
    return TrialResult(
        config=job.config,
        task=job.task,
        trial=job.trial,
        placed=placed,
        success=placed and error <= ade_m + 1e-12,
        error_cm=100.0 * error,
        time_s=duration * time_scale,
        steps=event.step if event is not None else len(outcome.actions),
        goal_xy=goal,
        placed_xy=xy,
    )
